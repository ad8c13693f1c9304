"""The paper's study: Tables 3 and 5 and the abstract's three claims, measured from sweep results.

Inputs are the results of the named sweeps (:mod:`gaavoid_cosim.experiments.sweep`):
``RESULTS/table3``, ``RESULTS/table5`` and ``RESULTS/alpha`` (and their ``*-calibrated``
twins, run under the reading ``paper-calibrated``).  Each section's function
(:func:`table3_study`, :func:`table5_study`, :func:`alpha_study`) returns a frozen
dataclass of numbers, with the claim's :class:`~gaavoid_cosim.studies.paper_stats.Verdict`;
:func:`paper_study` runs all three.  The statistics are those of
:mod:`gaavoid_cosim.studies.paper_stats`; the paper's values come from
:mod:`gaavoid_cosim.core.paper_numbers`.  Nothing here writes a file or formats a document:
:mod:`gaavoid_cosim.reports.paper` renders these.

Control error and collisions average every run that finished without error; travel time
averages the runs that reached the goal (their count is kept beside).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core.paper_numbers import (
    ABSTRACT_ALPHA_GROWTH,
    ABSTRACT_PERIOD_CHANGE,
    ABSTRACT_PID_CHANGE,
    TABLE3,
    TABLE3_PERIODS,
    TABLE5,
    TABLE5_PID_CHANGE,
)
from gaavoid_cosim.experiments.sweep import ResultsFileError, SweepResults, read_results
from gaavoid_cosim.studies.paper_stats import (
    CellStats,
    Effect,
    Verdict,
    alpha_growth,
    cell_stats,
    judge,
    paired_difference,
    paper_alpha_growth,
    relative_change,
    set_label,
    set_number,
)

__all__ = [
    "CLAIM_ALPHA",
    "CLAIM_PERIOD",
    "CLAIM_PID",
    "TABLE5_METRICS",
    "AlphaCell",
    "AlphaStudy",
    "CalibratedPresets",
    "PaperStudy",
    "Provenance",
    "SetChange",
    "Table3Cell",
    "Table3Study",
    "Table5Metric",
    "Table5Study",
    "alpha_study",
    "calibrated_presets",
    "calibrated_verdicts",
    "load_results",
    "paper_study",
    "provenance",
    "quoted",
    "require_some",
    "table3_study",
    "table5_study",
]


def quoted(change: float) -> str:
    """A relative change as the paper prints it: ``"−29.9 %"``, ``"+9.54 %"`` (3 digits)."""
    return ("−" if change < 0 else "+") + f"{abs(100 * change):.3g} %"


#: The claims, as the paper makes them (the keys of the verdicts).
CLAIM_PERIOD = (
    f"Control error falls with the period (paper: {quoted(ABSTRACT_PERIOD_CHANGE)} from period "
    f"{TABLE3_PERIODS[0]} to {TABLE3_PERIODS[-1]})"
)
CLAIM_PID = (
    f"The self-tuning PID beats the fixed gains (paper Table 5: {TABLE5['fixed']:.5f} → "
    f"{TABLE5['adaptive']:.5f}, {quoted(TABLE5_PID_CHANGE)}; "
    f"the abstract says {quoted(ABSTRACT_PID_CHANGE)})"
)
CLAIM_ALPHA = f"Travel time grows with alpha (paper: {quoted(ABSTRACT_ALPHA_GROWTH)} per 0.1 alpha)"

#: The measures Table 5 compares, in table order (results columns).
TABLE5_METRICS: tuple[str, ...] = (
    "control_error_paper",
    "mean_abs_error",
    "rmse",
    "travel_time",
    "collisions",
)

_OTHER_MEASURES = (("mean_abs_error", "mean |e|"), ("rmse", "RMSE"), ("iae", "IAE"))
_NAN_EFFECT = Effect(math.nan, math.nan, math.nan, 0, "")


# ----------------------------------------------------------------------------- rows


def _values(rows: Sequence[dict[str, Any]], name: str) -> np.ndarray:
    return np.array([np.nan if r[name] is None else float(r[name]) for r in rows], dtype=float)


def _weights_key(row: dict[str, Any]) -> tuple[float, float, float]:
    return (row["alpha"], row["beta"], row["gamma"])


def _row_set(row: dict[str, Any]) -> int | None:
    return set_number(*_weights_key(row))


@dataclass(frozen=True)
class Provenance:
    """What one sweep's results hold.

    Attributes
    ----------
    sweep : str
        The sweep's name.
    recorded, planned, failed : int
        Runs recorded, runs the sweep plans, recorded runs that failed.
    seeds : tuple of int
        The seeds recorded, sorted.
    finished, arrived : int
        Runs that finished without error; of them, runs that reached the goal in time.
    touched_walls, wall_onsets, left_plane : int
        Finished runs that touched a wall of the plane; wall contact onsets summed over
        them; finished runs whose centre left the plane.
    first_failure : str or None
        The first failed run's error.
    """

    sweep: str
    recorded: int
    planned: int
    failed: int
    seeds: tuple[int, ...]
    finished: int
    arrived: int
    touched_walls: int
    wall_onsets: int
    left_plane: int
    first_failure: str | None


def provenance(results: SweepResults) -> Provenance:
    """The :class:`Provenance` of ``results``."""
    failed = results.failed()
    ok = results.ok()
    return Provenance(
        sweep=results.spec.name,
        recorded=len(results),
        planned=len(results.spec),
        failed=len(failed),
        seeds=tuple(sorted({r["seed"] for r in results.rows})),
        finished=len(ok),
        arrived=sum(1 for r in ok if r["success"]),
        touched_walls=sum(1 for r in ok if r.get("wall_contacts")),
        wall_onsets=sum(int(r.get("wall_contacts") or 0) for r in ok),
        left_plane=sum(1 for r in ok if r.get("left_plane")),
        first_failure=str(failed[0]["error"]) if failed else None,
    )


# ----------------------------------------------------------------------------- Table 3


@dataclass(frozen=True)
class Table3Cell:
    """One period x weight set of the Table 3 sweep, beside the paper's cell.

    Attributes
    ----------
    period : int
        Reference-filter period, frames.
    weights : tuple of float
        (alpha, beta, gamma).
    label : str
        ``"Set k"`` or the weights.
    paper : tuple of float or None
        The paper's (control error, travel time s, collisions); None off Table 2.
    control_error, travel_time, collisions : CellStats
        Ours (Eq. 10 ratio; s over the arrived runs; contact onsets per run).
    arrived, runs : int
        Runs that reached the goal; runs that finished.
    wall_onsets, exits : int
        Wall contact onsets summed over the cell; runs that left the plane.
    """

    period: int
    weights: tuple[float, float, float]
    label: str
    paper: tuple[float, float, float] | None
    control_error: CellStats
    travel_time: CellStats
    collisions: CellStats
    arrived: int
    runs: int
    wall_onsets: int
    exits: int


@dataclass(frozen=True)
class SetChange:
    """The control error's change from the smallest to the largest period, one weight set.

    ``paper_change`` is the paper's own change for the set (NaN unless the periods are 5
    and 50 and the set is in Table 2).
    """

    label: str
    weights: tuple[float, float, float]
    change: Effect
    paper_change: float


@dataclass(frozen=True)
class Table3Study:
    """The Table 3 sweep measured.

    Attributes
    ----------
    provenance : Provenance
    periods : tuple of int
        Periods with finished runs, sorted (empty: no run finished).
    sets : tuple
        Weight sets, gamma then alpha order.
    cells : tuple of Table3Cell
        Every period x set, period-major.
    change : Effect
        Control error, first to last period, paired by (seed, weight set).
    per_set : tuple of SetChange
        The same per weight set.
    other_measures : tuple of (str, Effect)
        The same change of mean ``|e|``, RMSE and IAE over the same pairs.
    change_vs_first : tuple of Effect
        Per period, the change relative to the first period (0 for the first).
    first, last : CellStats
        Control error over every run at the first and at the last period.
    verdict : Verdict
        The claim (explanation empty: the report writes it).
    """

    provenance: Provenance
    periods: tuple[int, ...]
    sets: tuple[tuple[float, float, float], ...]
    cells: tuple[Table3Cell, ...]
    change: Effect
    per_set: tuple[SetChange, ...]
    other_measures: tuple[tuple[str, Effect], ...]
    change_vs_first: tuple[Effect, ...]
    first: CellStats
    last: CellStats
    verdict: Verdict

    def cell(self, period: int, weights: tuple[float, float, float]) -> Table3Cell:
        """The cell of ``period`` and ``weights``."""
        return next(c for c in self.cells if c.period == period and c.weights == weights)


def table3_study(results: SweepResults) -> Table3Study:
    """Measure the Table 3 sweep: the cells and the control error's change with the period."""
    prov = provenance(results)
    rows = results.ok()
    periods = sorted({r["period"] for r in rows})
    sets = sorted({_weights_key(r) for r in rows}, key=lambda w: (w[2], w[0]))
    empty = cell_stats([])
    if not periods:
        verdict = Verdict(CLAIM_PERIOD, ABSTRACT_PERIOD_CHANGE, _NAN_EFFECT, "not measured")
        return Table3Study(prov, (), (), (), _NAN_EFFECT, (), (), (), empty, empty, verdict)

    by_cell: dict[tuple[int, tuple], list[dict]] = {}
    for r in rows:
        by_cell.setdefault((r["period"], _weights_key(r)), []).append(r)
    cells = []
    for p in periods:
        for w in sets:
            cell = by_cell.get((p, w), [])
            k = _row_set(cell[0]) if cell else None
            cells.append(
                Table3Cell(
                    period=p,
                    weights=w,
                    label=set_label(*w),
                    paper=TABLE3.get((p, k)) if k else None,
                    control_error=cell_stats(_values(cell, "control_error_paper")),
                    travel_time=cell_stats(_values(cell, "travel_time")),
                    collisions=cell_stats(_values(cell, "collisions")),
                    arrived=sum(1 for r in cell if r["success"]),
                    runs=len(cell),
                    wall_onsets=sum(int(r.get("wall_contacts") or 0) for r in cell),
                    exits=sum(1 for r in cell if r.get("left_plane")),
                )
            )

    # The claim: period min -> max, paired by (seed, weight set).
    p0, p1 = periods[0], periods[-1]
    effect = Effect(math.nan, math.nan, math.nan, 0, "one period only")
    per_set: list[SetChange] = []
    other: list[tuple[str, Effect]] = []
    vs_first: list[Effect] = []
    if p1 != p0:
        by_unit = {(r["period"], r["seed"], _weights_key(r)): r for r in rows}
        units = sorted({(r["seed"], _weights_key(r)) for r in rows})
        candidates = [(by_unit.get((p0, *u)), by_unit.get((p1, *u))) for u in units]
        pairs = [(a, b) for a, b in candidates if a is not None and b is not None]
        before = _values([a for a, _ in pairs], "control_error_paper")
        after = _values([b for _, b in pairs], "control_error_paper")
        effect = relative_change(before, after)
        for w in sets:
            sel = [(a, b) for a, b in pairs if _weights_key(a) == w]
            eff = relative_change(
                _values([a for a, _ in sel], "control_error_paper"),
                _values([b for _, b in sel], "control_error_paper"),
            )
            k = _row_set(sel[0][0]) if sel else None
            paper_change = (
                TABLE3[(50, k)][0] / TABLE3[(5, k)][0] - 1.0
                if k and (p0, p1) == (5, 50)
                else math.nan
            )
            per_set.append(SetChange(set_label(*w), w, eff, paper_change))
        for metric, label in _OTHER_MEASURES:
            other.append(
                (
                    label,
                    relative_change(
                        _values([a for a, _ in pairs], metric),
                        _values([b for _, b in pairs], metric),
                    ),
                )
            )
        missing = {"control_error_paper": None}
        ce_0 = _values([by_unit.get((p0, *u)) or missing for u in units], "control_error_paper")
        for p in periods:
            ce_p = _values([by_unit.get((p, *u)) or missing for u in units], "control_error_paper")
            vs_first.append(
                relative_change(ce_0, ce_p) if p != p0 else Effect(0.0, 0.0, 0.0, 0, "")
            )

    first = cell_stats(_values([r for r in rows if r["period"] == p0], "control_error_paper"))
    last = cell_stats(_values([r for r in rows if r["period"] == p1], "control_error_paper"))
    verdict = Verdict(
        CLAIM_PERIOD, ABSTRACT_PERIOD_CHANGE, effect, judge(effect, ABSTRACT_PERIOD_CHANGE)
    )
    return Table3Study(
        prov,
        tuple(periods),
        tuple(sets),
        tuple(cells),
        effect,
        tuple(per_set),
        tuple(other),
        tuple(vs_first),
        first,
        last,
        verdict,
    )


# ----------------------------------------------------------------------------- Table 5


@dataclass(frozen=True)
class Table5Metric:
    """One measure under the fixed gains and under the self-tuning PID, over paired runs.

    Attributes
    ----------
    name : str
        The results column (:data:`TABLE5_METRICS`).
    fixed, adaptive : CellStats
        Ours under each PID.
    change : Effect
        Adaptive vs fixed, ratio of means - 1, paired bootstrap interval.
    difference : CellStats
        Mean paired difference adaptive - fixed (for counts mostly 0, whose ratio says little).
    """

    name: str
    fixed: CellStats
    adaptive: CellStats
    change: Effect
    difference: CellStats


@dataclass(frozen=True)
class Table5Study:
    """The Table 5 sweep measured.

    Attributes
    ----------
    provenance : Provenance
    units : int
        Paired runs (same seed and settings under both PIDs).
    metrics : tuple of Table5Metric
        In :data:`TABLE5_METRICS` order.
    fixed_error, adaptive_error : tuple of float
        The paired runs' control errors (Eq. 10 ratio), unit by unit.
    periods : tuple of int
        The periods of the finished runs.
    set_labels : tuple of str
        Their weight sets, sorted.
    verdict : Verdict
    """

    provenance: Provenance
    units: int
    metrics: tuple[Table5Metric, ...]
    fixed_error: tuple[float, ...]
    adaptive_error: tuple[float, ...]
    periods: tuple[int, ...]
    set_labels: tuple[str, ...]
    verdict: Verdict

    def metric(self, name: str) -> Table5Metric:
        """The :class:`Table5Metric` of the results column ``name``."""
        return next(m for m in self.metrics if m.name == name)


def table5_study(results: SweepResults) -> Table5Study:
    """Measure the Table 5 sweep: fixed gains against the self-tuning PID, paired by run."""
    prov = provenance(results)
    rows = results.ok()

    def key(r: dict[str, Any]) -> tuple:
        return (r["seed"], r["period"], _weights_key(r), r["scenario"])

    fixed = {key(r): r for r in rows if r["pid"] == "fixed"}
    adaptive = {key(r): r for r in rows if r["pid"] == "adaptive"}
    units = sorted(set(fixed) & set(adaptive))
    metrics = []
    for name in TABLE5_METRICS:
        f = _values([fixed[u] for u in units], name)
        a = _values([adaptive[u] for u in units], name)
        metrics.append(
            Table5Metric(
                name, cell_stats(f), cell_stats(a), relative_change(f, a), paired_difference(f, a)
            )
        )
    f = _values([fixed[u] for u in units], "control_error_paper")
    a = _values([adaptive[u] for u in units], "control_error_paper")
    effect = metrics[0].change
    verdict = Verdict(CLAIM_PID, TABLE5_PID_CHANGE, effect, judge(effect, TABLE5_PID_CHANGE))
    return Table5Study(
        prov,
        len(units),
        tuple(metrics),
        tuple(float(x) for x in f),
        tuple(float(x) for x in a),
        tuple(sorted({r["period"] for r in rows})),
        tuple(sorted({set_label(*_weights_key(r)) for r in rows})),
        verdict,
    )


# ----------------------------------------------------------------------------- alpha


@dataclass(frozen=True)
class AlphaCell:
    """The runs of one alpha of the alpha sweep.

    Attributes
    ----------
    alpha : float
    runs, arrived, left_plane : int
        Finished runs; of them, runs that reached the goal and runs that left the plane.
    travel_time : CellStats
        Travel time, s (runs that did not arrive have none).
    arrived_travel_time : CellStats
        Travel time over the arrived runs only, s.
    collisions : CellStats
        Contact onsets per run.
    min_clearance : CellStats
        Smallest clearance of a run, m.
    """

    alpha: float
    runs: int
    arrived: int
    left_plane: int
    travel_time: CellStats
    arrived_travel_time: CellStats
    collisions: CellStats
    min_clearance: CellStats


@dataclass(frozen=True)
class AlphaStudy:
    """The alpha sweep measured.

    Attributes
    ----------
    provenance : Provenance
    settings : tuple of (str, tuple)
        The values of ``alpha``, ``gamma``, ``period`` and ``pid`` the runs used, sorted.
    cells : tuple of AlphaCell
        Per alpha, ascending.
    growth : Effect
        Growth of travel time per 0.1 alpha (log-linear fit, one intercept per period,
        gamma and PID; bootstrap over seeds).
    censored : Effect
        The same fit with the runs that did not arrive counted as arriving at the time
        limit (a lower bound).
    table3_growth : Effect or None
        The same fit on the Table 3 sweep (within each period and gamma), when given.
    paper_fit : float
        The same fit on the paper's Table 3 travel times.
    fit_intercept : float
        Mean intercept of the fit over the arrived runs (NaN without a fit), for drawing it.
    time_limit : float
        The longest time limit of the runs, s (NaN if unknown).
    verdict : Verdict
    """

    provenance: Provenance
    settings: tuple[tuple[str, tuple[Any, ...]], ...]
    cells: tuple[AlphaCell, ...]
    growth: Effect
    censored: Effect
    table3_growth: Effect | None
    paper_fit: float
    fit_intercept: float
    time_limit: float
    verdict: Verdict

    @property
    def alphas(self) -> tuple[float, ...]:
        """The alphas, ascending."""
        return tuple(c.alpha for c in self.cells)


def alpha_study(results: SweepResults, table3: SweepResults | None = None) -> AlphaStudy:
    """Measure the alpha sweep: the growth of travel time with alpha."""
    prov = provenance(results)
    rows = results.ok()
    alphas = sorted({r["alpha"] for r in rows})
    groups = [f"{r['period']}/{r['gamma']}/{r['pid']}" for r in rows]
    seeds = [r["seed"] for r in rows]
    effect = alpha_growth(_values(rows, "alpha"), _values(rows, "travel_time"), seeds, groups)
    cells = []
    for a in alphas:
        cell = [r for r in rows if r["alpha"] == a]
        arrived = [r for r in cell if r["success"]]
        cells.append(
            AlphaCell(
                alpha=a,
                runs=len(cell),
                arrived=len(arrived),
                left_plane=sum(1 for r in cell if r.get("left_plane")),
                travel_time=cell_stats(_values(cell, "travel_time")),
                arrived_travel_time=cell_stats(_values(arrived, "travel_time")),
                collisions=cell_stats(_values(cell, "collisions")),
                min_clearance=cell_stats(_values(cell, "min_clearance")),
            )
        )
    t3 = None
    if table3 is not None:
        r3 = table3.ok()
        t3 = alpha_growth(
            _values(r3, "alpha"),
            _values(r3, "travel_time"),
            [r["seed"] for r in r3],
            [f"{r['period']}/{r['gamma']}" for r in r3],
        )
    # Sensitivity: count a run that did not arrive as arriving at the timeout (a lower bound).
    timeout = [r["travel_time"] if r["success"] else r["duration"] or _timeout(r) for r in rows]
    censored = alpha_growth(_values(rows, "alpha"), timeout, seeds, groups)
    intercept = limit = math.nan
    arrived_rows = [r for r in rows if r["travel_time"] is not None]
    if math.isfinite(effect.estimate) and arrived_rows:
        b = math.log1p(effect.estimate) / 0.1
        lt = np.log(_values(arrived_rows, "travel_time"))
        intercept = float(np.mean(lt - b * _values(arrived_rows, "alpha")))
    if rows:
        limit = max((_timeout(r) if r["duration"] is None else r["duration"]) for r in rows)
    settings = tuple(
        (key, tuple(sorted({r[key] for r in rows}))) for key in ("alpha", "gamma", "period", "pid")
    )
    verdict = Verdict(
        CLAIM_ALPHA, ABSTRACT_ALPHA_GROWTH, effect, judge(effect, ABSTRACT_ALPHA_GROWTH)
    )
    return AlphaStudy(
        prov,
        settings,
        tuple(cells),
        effect,
        censored,
        t3,
        paper_alpha_growth(),
        intercept,
        float(limit),
        verdict,
    )


def _timeout(row: dict[str, Any]) -> float:
    """The time limit a run that did not arrive ran to, s."""
    return _scenario_timeout(row["scenario"])


@functools.lru_cache(maxsize=32)
def _scenario_timeout(scenario: str) -> float:
    from gaavoid_cosim.experiments.runner import resolve_scenario

    try:
        return resolve_scenario(scenario).run.timeout
    except (OSError, ValueError):
        return math.nan


# ----------------------------------------------------------------------------- calibrated


@dataclass(frozen=True)
class CalibratedPresets:
    """Which options ``paper-calibrated`` stood for when the ``*-calibrated`` sweeps ran.

    Attributes
    ----------
    now : str
        The preset's options today.
    recorded : frozenset of str or None
        The options each sweep recorded (None: a sweep that records none, an earlier version).
    """

    now: str
    recorded: frozenset[str | None]


def load_results(results_dir: str | os.PathLike[str], name: str) -> SweepResults | None:
    """The results of sweep ``name`` under ``results_dir``, or None when it was not run.

    Raises
    ------
    ResultsFileError
        The results file is corrupt.
    """
    path = Path(results_dir) / name
    if not path.exists():
        return None
    return read_results(path)


def calibrated_verdicts(root: str | os.PathLike[str]) -> dict[str, Verdict]:
    """The claims under the ``paper-calibrated`` reading, by claim, from ``ROOT/*-calibrated``."""
    found = {n: load_results(root, f"{n}-calibrated") for n in ("table3", "table5", "alpha")}
    out = []
    if found["table3"] is not None:
        out.append(table3_study(found["table3"]).verdict)
    if found["table5"] is not None:
        out.append(table5_study(found["table5"]).verdict)
    if found["alpha"] is not None:
        out.append(alpha_study(found["alpha"], found["table3"]).verdict)
    return {v.claim: v for v in out}


def calibrated_presets(root: str | os.PathLike[str]) -> CalibratedPresets:
    """What ``paper-calibrated`` stands for now and stood for in the ``*-calibrated`` sweeps."""
    from gaavoid_cosim.experiments.readings import load_reading

    now = load_reading("paper-calibrated").spec
    found = [load_results(root, f"{n}-calibrated") for n in ("table3", "table5", "alpha")]
    recorded = frozenset((r.readings or {}).get("paper-calibrated") for r in found if r is not None)
    return CalibratedPresets(now, recorded)


# ----------------------------------------------------------------------------- all


@dataclass(frozen=True)
class PaperStudy:
    """The three sections and the calibrated column.

    Attributes
    ----------
    table3, table5, alpha : study or None
        None: that sweep was not run.
    calibrated : dict
        Claim -> verdict under ``paper-calibrated`` (empty: none of those sweeps ran).
    presets : CalibratedPresets or None
        What ``paper-calibrated`` stood for (None when ``calibrated`` is empty).
    """

    table3: Table3Study | None
    table5: Table5Study | None
    alpha: AlphaStudy | None
    calibrated: dict[str, Verdict] = field(default_factory=dict)
    presets: CalibratedPresets | None = None

    @property
    def verdicts(self) -> list[Verdict]:
        """The claims measured, in section order (explanations empty)."""
        return [s.verdict for s in (self.table3, self.table5, self.alpha) if s is not None]


def paper_study(
    results_dir: str | os.PathLike[str],
    *,
    table3: SweepResults | None = None,
    table5: SweepResults | None = None,
    alpha: SweepResults | None = None,
) -> PaperStudy:
    """Measure every section from ``results_dir`` (or the results given).

    Raises
    ------
    ResultsFileError
        No results at all, or a corrupt results file.
    """
    root = Path(results_dir)
    table3, table5, alpha = (
        given if given is not None else load_results(root, name)
        for given, name in ((table3, "table3"), (table5, "table5"), (alpha, "alpha"))
    )
    require_some(root, table3, table5, alpha)
    calibrated = calibrated_verdicts(root)
    return PaperStudy(
        table3_study(table3) if table3 is not None else None,
        table5_study(table5) if table5 is not None else None,
        alpha_study(alpha, table3) if alpha is not None else None,
        calibrated,
        calibrated_presets(root) if calibrated else None,
    )


def require_some(root: Path, *results: SweepResults | None) -> None:
    """Raise :class:`ResultsFileError` naming the sweeps to run when every one is missing."""
    if all(r is None for r in results):
        raise ResultsFileError(
            f"no sweep results in {root} (expected table3/, table5/ or alpha/): run "
            "`gaavoid sweep table3`, `gaavoid sweep table5` and `gaavoid sweep alpha` first"
        )
