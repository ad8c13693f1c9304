"""The fidelity study: which reading of the paper's open choices reproduces its numbers.

Runs what is missing of the study (:mod:`gaavoid_cosim.experiments.fidelity`) and
returns its results as one frozen :class:`FidelityStudy`:

1. the screen: today's reading and every one-option change, measured on the design;
2. the calibration: the space searched, the two searches (on the loss and on the
   paper's three claims alone), the best readings re-measured on the confirmation
   seeds, the best reading and the second candidate;
3. the held-out sweeps (``table3``/``table5``/``alpha`` and their ``-calibrated``
   twins, from seed 40 on, and the second candidate's when it is not the preset);
4. the rollout planner's check under today's reading and ``paper-calibrated``.

Every run is cached (``RESULTS/runs.jsonl`` for the study, each held-out sweep's
``results.csv`` under ``SWEEPS``), so the study resumes after an interruption.
Those caches are the only files it writes; :mod:`gaavoid_cosim.reports.fidelity`
renders the study.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core.paper_numbers import ABSTRACT_PID_CHANGE, TABLE3, TABLE5_PID_CHANGE
from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.fidelity import (
    LOSS_TERMS,
    TABLE2,
    Design,
    Estimates,
    PaperTargets,
    RunCache,
    ScreenEntry,
    Trial,
    arrival_shortfall,
    best_first,
    calibrate,
    claims_loss,
    claims_ranking,
    measure,
    measure_run,
    run_design,
    screen,
    zscores,
)
from gaavoid_cosim.experiments.fidelity import loss as loss_of
from gaavoid_cosim.experiments.readings import OPTIONS, Reading, load_reading
from gaavoid_cosim.experiments.stability_window import inside_window
from gaavoid_cosim.experiments.sweep import (
    SweepResults,
    SweepSpec,
    holds_results_of,
    load_sweep,
    read_results,
    run_sweep,
)

__all__ = [
    "DEFAULT_OUT",
    "DEFAULT_RESULTS",
    "DEFAULT_SWEEPS",
    "HELD_OUT_SWEEPS",
    "SAFETY_OPTIONS",
    "CellComparison",
    "Confirmed",
    "FidelityConfig",
    "FidelityStudy",
    "Mover",
    "RolloutCheck",
    "SetArrival",
    "by_set",
    "cell_comparison",
    "fidelity_study",
    "held_out_dir",
    "load_held_out",
    "paper_targets",
    "rollout_check",
    "run_held_out",
    "screen_movers",
    "select_space",
    "set_arrival",
    "set_shares",
    "table5_condition",
]

DEFAULT_OUT = Path("analysis") / "reports" / "fidelity"
DEFAULT_RESULTS = Path("runs") / "fidelity"
DEFAULT_SWEEPS = Path("runs") / "fidelity" / "held-out"

#: The named sweeps run on the held-out seeds (each also as its ``-calibrated`` twin).
HELD_OUT_SWEEPS = ("table3", "table5", "alpha")

#: Options that change a torque limit or the brake rule (safety-relevant: rollout check).
SAFETY_OPTIONS = (
    "drive_torque_max",
    "brake_torque_max",
    "brake_gain",
    "brake_trigger",
    "creep_speed",
)


def paper_targets() -> PaperTargets:
    """The paper's numbers as the study's targets (Table 3 uncertainties from its scatter).

    Table 5's change (-18.5 %) is granted a standard error of 0.05, the gap
    between the table and the abstract's -13.6 % for the same comparison.
    """
    return PaperTargets.from_table3(
        TABLE3,
        pid_change=TABLE5_PID_CHANGE,
        pid_change_se=abs(TABLE5_PID_CHANGE - ABSTRACT_PID_CHANGE),
    )


@dataclass(frozen=True)
class FidelityConfig:
    """What the fidelity study runs, and where its report goes.

    Parameters
    ----------
    out : path
        Where the report goes.
    results : path
        The study's run cache (``runs.jsonl``).
    sweeps : path
        Results root of the held-out sweeps (``table3``, ``table3-calibrated``, ...).
    jobs : int
        Worker processes.
    screen_seeds, confirm_seeds : tuple of int
        Seeds of the screen and calibration design, and of the confirmation of
        the best trials (all apart from the held-out seeds).
    horizon : float
        Time limit of the screen and calibration runs, s (the paper's longest
        travel time is 23 s; a run still on its way at the limit counts as
        not arrived).
    periods, sets : tuple of int
        The design's periods and Table 2 weight sets.
    options : tuple of str, optional
        Options screened (default: all).
    space : tuple of str, optional
        Options searched by the calibration; None: those the screen found to
        move the loss by more than ``space_threshold``.
    space_threshold : float
        Least change of the loss (squared z units) that selects an option.
    trials : int
        Calibration budget (readings measured).
    claims_trials : int, optional
        Budget of the second search, whose objective is the paper's three
        claims alone (:func:`~gaavoid_cosim.experiments.fidelity.claims_loss`);
        None: the same as ``trials``.
    confirm : int
        Best trials re-measured on ``confirm_seeds`` before one is picked.
    calibration_seed : int
        Seed of the TPE sampler.
    held_out : bool
        Run the held-out sweeps (today's and ``paper-calibrated``).
    held_out_seeds : int, optional
        Seeds per cell of the held-out sweeps (None: the sweeps' own: 5 for
        Table 3, 20 for Table 5 and alpha).
    held_out_first_seed : int
        First seed of the held-out sweeps: seeds ``first .. first + n - 1``.
        40 by default: seeds 0-19 are the named sweeps' own and an earlier
        preset was compared on them; 20-39 were used while the study's
        selection rules were last revised (``docs/fidelity.md``).  A block
        once looked at while choosing is no longer held out.
    held_out_duration : float, optional
        Time limit of the held-out runs, s (None: the scenario's 60 s; shorter
        only for quick checks of the machinery).
    rollout_seeds : int
        Seeds of the rollout planner's check under the calibrated reading.
    in_window : bool
        Search only readings whose speed loop is stable at their own wheel
        radius (:func:`~gaavoid_cosim.experiments.stability_window.inside_window`);
        default False, the search as the packaged preset was found.
    table5_period, table5_set : int
        The condition the held-out Table 5 sweeps run at: the reference
        filter's period, frames (>= 1), and the Table 2 weight set (1-6).  The
        paper does not say; default period 10, set 1 (the named sweeps').
    plant : path, optional
        FMU (default: the reference plant).
    progress : bool
        Progress bars on stderr.
    """

    out: Path = DEFAULT_OUT
    results: Path = DEFAULT_RESULTS
    sweeps: Path = DEFAULT_SWEEPS
    jobs: int = 2
    screen_seeds: tuple[int, ...] = (1000, 1001)
    confirm_seeds: tuple[int, ...] = (1002, 1003)
    horizon: float = 30.0
    periods: tuple[int, ...] = (5, 50)
    sets: tuple[int, ...] = (1, 3, 4, 6)
    options: tuple[str, ...] | None = None
    space: tuple[str, ...] | None = None
    space_threshold: float = 1.0
    trials: int = 24
    claims_trials: int | None = None
    confirm: int = 3
    calibration_seed: int = 0
    held_out: bool = True
    held_out_seeds: int | None = None
    held_out_first_seed: int = 40
    held_out_duration: float | None = None
    rollout_seeds: int = 10
    in_window: bool = False
    table5_period: int = 10
    table5_set: int = 1
    plant: Path | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.table5_period, bool) or not (
            isinstance(self.table5_period, int) and self.table5_period >= 1
        ):
            raise ValueError(
                f"FidelityConfig.table5_period must be an integer >= 1 frame, got "
                f"{self.table5_period!r}"
            )
        if self.table5_set not in TABLE2:
            raise ValueError(
                f"FidelityConfig.table5_set must be a Table 2 set (1-6), got {self.table5_set!r}"
            )
        if self.held_out_first_seed < 0:
            raise ValueError(
                f"FidelityConfig.held_out_first_seed must be >= 0, got {self.held_out_first_seed}"
            )
        chosen = set(self.screen_seeds) | set(self.confirm_seeds)
        for name in ("table3", "table5", "alpha"):
            clash = chosen & set(self.held_out_seed_range(name))
            if clash:
                raise ValueError(
                    f"FidelityConfig: seeds {sorted(clash)} are both calibration and held-out "
                    f"seeds ({name}); a held-out comparison needs seeds the study never used"
                )

    def held_out_seed_range(self, name: str) -> range:
        """The seeds of the held-out sweep ``name`` (``table3``, ``alpha-calibrated``, ...)."""
        n = self.held_out_seeds
        if n is None:
            grid = dict(load_sweep(name).grid)
            n = len(grid["seed"]) if "seed" in grid else 1
        return range(self.held_out_first_seed, self.held_out_first_seed + n)

    @property
    def claims_budget(self) -> int:
        """Trials of the second search (``claims_trials``, else ``trials``)."""
        return self.trials if self.claims_trials is None else self.claims_trials

    @property
    def design(self) -> Design:
        """The screen and calibration design."""
        return Design(
            self.periods, self.sets, ("fixed", "adaptive"), self.screen_seeds, duration=self.horizon
        )


@dataclass(frozen=True)
class Confirmed:
    """A reading re-measured on the screen and the confirmation seeds together.

    ``score`` is what it was ranked by: the study's loss (squared z units) for the
    first search, the mean squared z of the three claims for the second.
    """

    score: float
    reading: Reading
    estimates: Estimates


@dataclass(frozen=True)
class RolloutCheck:
    """The rollout planner on the paper scenario under one reading (seeds ``0 .. runs - 1``).

    Counts are of runs; a mean is None when no run qualifies for it (``onsets`` and
    ``min_clearance`` over the runs that finished, ``travel_time`` over those that
    reached the goal).

    Attributes
    ----------
    label : str
        ``"today"`` or ``"paper-calibrated"``.
    runs, reached, no_contact, left_plane : int
        Runs, runs that reached the goal, finished runs without any contact onset,
        runs whose centre left the plane.
    onsets : float or None
        Mean contact onsets per finished run.
    travel_time : float or None
        Mean travel time of the runs that reached the goal, s.
    min_clearance : float or None
        Least clearance to an obstacle over the finished runs, m (NaN when none was recorded).
    """

    label: str
    runs: int
    reached: int
    no_contact: int
    onsets: float | None
    left_plane: int
    travel_time: float | None
    min_clearance: float | None


@dataclass(frozen=True)
class CellComparison:
    """One Table 3 cell held out: the paper's value, today's and the calibrated reading's means.

    Each triple is (control error (Eq. 10), travel time s, collisions per run); a mean is
    NaN when no run gives it (travel time averages the runs that reached the goal).  ``z``
    is the calibrated reading's distance to the paper (control error and travel time on the
    log scale), with the paper's cell uncertainty and ours; NaN when not measurable.
    """

    period: int
    set: int
    paper: tuple[float, float, float]
    today: tuple[float, float, float]
    calibrated: tuple[float, float, float]
    z: tuple[float, float, float]
    today_runs: int
    today_arrived: int
    calibrated_runs: int
    calibrated_arrived: int


@dataclass(frozen=True)
class SetArrival:
    """One Table 2 set of a held-out Table 3 sweep, over all its periods.

    ``travel_time`` (s) averages the runs that reached the goal (None when none did);
    ``control_error`` (NaN when no run has one), ``collisions`` and ``wall_contacts``
    (onsets per run) average every finished run.
    """

    set: int
    runs: int
    arrived: int
    travel_time: float | None
    control_error: float
    collisions: float
    wall_contacts: float
    left_plane: int

    @property
    def share(self) -> float:
        """Share of the runs that reached the goal."""
        return self.arrived / self.runs


@dataclass(frozen=True)
class Mover:
    """The one-option change of the screen that brings a loss term closest to the paper.

    ``entry`` is None when no single change brings the term's ``|z|`` down by more than 1.
    """

    term: str
    z_today: float
    entry: ScreenEntry | None
    z_moved: float


@dataclass(frozen=True)
class FidelityStudy:
    """Every result of the fidelity study, as :func:`fidelity_study` found it.

    Attributes
    ----------
    config : FidelityConfig
        What ran.
    targets : PaperTargets
        The paper's numbers and their uncertainties.
    preset : Reading
        The packaged ``paper-calibrated`` reading.
    entries : tuple of ScreenEntry
        The screen: today's reading first, then each one-option change.
    space : dict
        Option name -> values searched by the calibration (empty: no calibration).
    trials : tuple of Trial
        The search on the loss, in trial order.
    claims_trials : tuple of Trial
        The search on the three claims alone, in trial order (scored by its objective).
    rescored : tuple of Trial
        ``claims_trials`` scored by the loss.
    ranked : tuple of Trial
        Both searches' trials by the loss, best first.
    confirmed : tuple of Confirmed
        The best distinct readings by the loss on both seed sets, the pick first.
    best : Reading
        The study's best reading (today's when nothing was confirmed).
    claims_confirmed : tuple of Confirmed
        The arriving readings closest to the three claims on both seed sets, the pick first.
    claims : Reading or None
        The second candidate; None when none of them arrived.
    measured : tuple of (Reading, Estimates)
        Every reading measured on the screen design (screen and both searches).
    held : dict
        Held-out sweep results by key (``table3``, ``table3-calibrated``,
        ``table3-claims``, ...); None for a sweep that has not run.
    rollout : tuple of RolloutCheck
        Today's reading and the preset (empty when ``rollout_seeds`` is 0).
    movers : tuple of Mover
        For each loss term, the screen's change that brings it closest to the paper.
    cells : tuple of CellComparison
        Held-out Table 3 cell by cell, today's reading and ``paper-calibrated``.
    arrival : dict
        Per held-out Table 3 sweep run (``table3``, ``table3-calibrated``,
        ``table3-claims``), its sets' arrival and means.
    """

    config: FidelityConfig
    targets: PaperTargets
    preset: Reading
    entries: tuple[ScreenEntry, ...]
    space: dict[str, tuple[Any, ...]]
    trials: tuple[Trial, ...]
    claims_trials: tuple[Trial, ...]
    rescored: tuple[Trial, ...]
    ranked: tuple[Trial, ...]
    confirmed: tuple[Confirmed, ...]
    best: Reading
    claims_confirmed: tuple[Confirmed, ...]
    claims: Reading | None
    measured: tuple[tuple[Reading, Estimates], ...]
    held: dict[str, SweepResults | None]
    rollout: tuple[RolloutCheck, ...]
    movers: tuple[Mover, ...]
    cells: tuple[CellComparison, ...]
    arrival: dict[str, tuple[SetArrival, ...]]

    @property
    def base(self) -> ScreenEntry:
        """Today's reading on the screen design."""
        return self.entries[0]

    @property
    def space_names(self) -> list[str]:
        """The options searched, in the order chosen."""
        return list(self.space)

    def distinct_ranked(self, n: int) -> list[Trial]:
        """The first ``n`` trials of ``ranked`` with a reading not seen earlier in it."""
        out: list[Trial] = []
        for t in self.ranked:
            if t.reading not in [u.reading for u in out]:
                out.append(t)
        return out[:n]


def by_set(res: SweepResults) -> list[tuple[int, list[dict[str, Any]]]]:
    """``(Table 2 set, its finished runs)`` of a Table 3 sweep, sets without runs left out."""
    out = []
    for k in sorted(TABLE2):
        cell = [r for r in res.ok() if np.allclose((r["alpha"], r["beta"], r["gamma"]), TABLE2[k])]
        if cell:
            out.append((k, cell))
    return out


def set_shares(res: SweepResults) -> list[tuple[int, float]]:
    """``(Table 2 set, share of its runs that reached the goal)`` of a Table 3 sweep."""
    return [(k, sum(1 for r in cell if r["success"]) / len(cell)) for k, cell in by_set(res)]


def select_space(entries: Sequence[ScreenEntry], threshold: float) -> list[str]:
    """Options for which some value moves the screen's loss by more than ``threshold``."""
    base = next(e for e in entries if not e.option)
    picked = []
    for name in OPTIONS:
        moved = [abs(e.loss - base.loss) for e in entries if e.option == name]
        if moved and max(moved) > threshold:
            picked.append(name)
    return picked


def screen_movers(entries: Sequence[ScreenEntry], targets: PaperTargets) -> tuple[Mover, ...]:
    """Per loss term, the one-option change that lowers its ``|z|`` the most (by more than 1)."""
    base = entries[0]
    movers = []
    for term in LOSS_TERMS:
        z0 = zscores(base.estimates, targets)[term]
        shifts = sorted(
            ((abs(zscores(e.estimates, targets)[term]) - abs(z0), e) for e in entries if e.option),
            key=lambda x: x[0],
        )
        if shifts and shifts[0][0] < -1.0:
            d, e = shifts[0]
            movers.append(Mover(term, z0, e, abs(z0) + d))
        else:
            movers.append(Mover(term, z0, None, math.nan))
    return tuple(movers)


def set_arrival(res: SweepResults) -> tuple[SetArrival, ...]:
    """Arrival and means of each Table 2 set of a Table 3 sweep (sets without runs left out)."""
    out = []
    for k, cell in by_set(res):
        arrived = [r for r in cell if r["success"]]
        out.append(
            SetArrival(
                set=k,
                runs=len(cell),
                arrived=len(arrived),
                travel_time=float(np.mean([r["travel_time"] for r in arrived]))
                if arrived
                else None,
                control_error=float(
                    np.mean(
                        [
                            r["control_error_paper"]
                            for r in cell
                            if r["control_error_paper"] is not None
                        ]
                    )
                ),
                collisions=float(np.mean([r["collisions"] for r in cell])),
                wall_contacts=float(np.mean([r.get("wall_contacts") or 0 for r in cell])),
                left_plane=sum(1 for r in cell if r.get("left_plane")),
            )
        )
    return tuple(out)


def cell_comparison(
    today: SweepResults | None, best: SweepResults | None, targets: PaperTargets
) -> tuple[CellComparison, ...]:
    """Table 3 cell by cell: the paper, today's and the calibrated means, the calibrated z."""
    if today is None and best is None:
        return ()

    def cell(res: SweepResults | None, p: int, k: int) -> list[dict[str, Any]]:
        if res is None:
            return []
        return [
            r
            for r in res.ok()
            if r["period"] == p and np.allclose((r["alpha"], r["beta"], r["gamma"]), TABLE2[k])
        ]

    def mean(rows: list[dict[str, Any]], key: str) -> float:
        vals = [r[key] for r in rows if r[key] is not None]
        return float(np.mean(vals)) if vals else math.nan

    out = []
    for (p, k), (ce_p, tt_p, co_p) in sorted(TABLE3.items()):
        t_rows, b_rows = cell(today, p, k), cell(best, p, k)
        if not t_rows and not b_rows:
            continue
        ce_t, ce_b = mean(t_rows, "control_error_paper"), mean(b_rows, "control_error_paper")
        tt_t, tt_b = mean(t_rows, "travel_time"), mean(b_rows, "travel_time")
        co_t, co_b = mean(t_rows, "collisions"), mean(b_rows, "collisions")
        n = max(len(b_rows), 1)
        arrived = sum(1 for r in b_rows if r["success"])
        sd, sdt = targets.cell_log_sd_error, targets.cell_log_sd_time
        z_ce = (
            (math.log(ce_b) - math.log(ce_p)) / math.hypot(sd, sd / math.sqrt(n))
            if ce_b > 0
            else math.nan
        )
        z_tt = (
            (math.log(tt_b) - math.log(tt_p)) / math.hypot(sdt, sdt / math.sqrt(max(arrived, 1)))
            if math.isfinite(tt_b)
            else math.nan
        )
        z_co = (
            (co_b - co_p) / math.hypot(targets.cell_sd_collisions, math.sqrt(max(co_b, 0.5) / n))
            if math.isfinite(co_b)
            else math.nan
        )
        out.append(
            CellComparison(
                period=p,
                set=k,
                paper=(ce_p, tt_p, co_p),
                today=(ce_t, tt_t, co_t),
                calibrated=(ce_b, tt_b, co_b),
                z=(z_ce, z_tt, z_co),
                today_runs=len(t_rows),
                today_arrived=sum(1 for r in t_rows if r["success"]),
                calibrated_runs=len(b_rows),
                calibrated_arrived=arrived,
            )
        )
    return tuple(out)


def held_out_dir(name: str, config: FidelityConfig, reading: Reading | None) -> Path:
    """Where a held-out sweep goes; a reading other than the sweep's own gets its own folder.

    So does a Table 5 sweep at another condition than period 10, set 1.
    """
    if name.startswith("table5") and (config.table5_period, config.table5_set) != (10, 1):
        name = f"{name}-period{config.table5_period}-set{config.table5_set}"
    if reading is None:
        return config.sweeps / name
    tag = hashlib.sha256(reading.spec.encode()).hexdigest()[:10]
    return config.sweeps / f"reading-{tag}" / name


def table5_condition(name: str, spec: SweepSpec, config: FidelityConfig) -> SweepSpec:
    """The Table 5 sweep ``spec`` at the configured period and weight set (others unchanged).

    The named sweeps' own condition (period 10, set 1) leaves the spec as it is, so the
    held-out folders of earlier reports are still theirs.
    """
    if not name.startswith("table5"):
        return spec
    base = dict(spec.base)
    weights = TABLE2[config.table5_set]
    changes: dict[str, Any] = {}
    if base.get("period") != config.table5_period:
        changes["period"] = config.table5_period
    if tuple(base.get("weights", ())) != weights:
        changes["weights"] = weights
    return spec.replaced(**changes) if changes else spec


def run_held_out(
    name: str, config: FidelityConfig, plant: Path, reading: Reading | None = None
) -> SweepResults:
    """The named sweep on the held-out seeds (under ``reading`` instead of its own if given)."""
    spec = load_sweep(
        name, seeds=list(config.held_out_seed_range(name)), duration=config.held_out_duration
    )
    if reading is not None:
        spec = spec.replaced(reading=reading.spec)
    spec = table5_condition(name, spec, config)
    out = held_out_dir(name, config, reading)
    # The study's own cache: results of another grid (other seeds) or of a preset that has
    # since been re-calibrated are stale, and started again rather than refused.
    stale = (out / "results.csv").is_file() and not holds_results_of(out, spec)
    if stale:
        print(f"{out}: held another grid or reading than now; started again", file=sys.stderr)
    return run_sweep(
        spec,
        out,
        jobs=config.jobs,
        resume=not stale,
        overwrite=stale,
        plant=plant,
        progress=config.progress,
    )


def load_held_out(
    name: str, config: FidelityConfig, reading: Reading | None = None
) -> SweepResults | None:
    """The held-out sweep ``name`` as an earlier study left it, None if it has not run."""
    path = held_out_dir(name, config, reading)
    return read_results(path) if (path / "results.csv").is_file() else None


def rollout_check(
    config: FidelityConfig, preset: Reading, executor: Executor, cache: RunCache, plant: Path
) -> tuple[RolloutCheck, ...]:
    """The rollout planner on seeds ``0 .. rollout_seeds - 1``: today's reading, then ``preset``."""
    from gaavoid_cosim.experiments.config import RunConfig

    checks = []
    for label, reading in (("today", Reading()), ("paper-calibrated", preset)):
        configs = [
            RunConfig(
                seed=s,
                planner="rollout",
                plant=plant,
                duration=config.held_out_duration,
                reading=None if reading.is_default else reading.spec,
            )
            for s in range(config.rollout_seeds)
        ]
        todo = [c for c in configs if cache.get(c) is None]
        for i, value in executor.imap_unordered(measure_run, [(c,) for c in todo]):
            cache.put(todo[i], value if isinstance(value, dict) else {"status": "failed"})
        res = [cache.get(c) or {} for c in configs]
        ok = [r for r in res if r.get("status") == "ok"]
        onsets = [r.get("collisions") or 0 for r in ok]
        arrived = [r["travel_time"] for r in ok if r.get("success")]
        checks.append(
            RolloutCheck(
                label=label,
                runs=len(configs),
                reached=sum(1 for r in ok if r.get("success")),
                no_contact=sum(1 for o in onsets if o == 0),
                onsets=float(np.mean(onsets)) if onsets else None,
                left_plane=sum(1 for r in ok if r.get("left_plane")),
                travel_time=float(np.mean(arrived)) if arrived else None,
                min_clearance=float(np.nanmin([r.get("min_clearance") or np.nan for r in ok]))
                if ok
                else None,
            )
        )
    return tuple(checks)


def fidelity_study(config: FidelityConfig | None = None) -> FidelityStudy:
    """Run what is missing of the fidelity study and return its results.

    Parameters
    ----------
    config : FidelityConfig, optional
        Budgets, seeds and paths; default :class:`FidelityConfig()`.  ``config.out`` is
        not used here (it is where the report goes).

    Returns
    -------
    FidelityStudy
        Writes nothing but the run cache ``config.results / "runs.jsonl"`` and the
        held-out sweeps' folders under ``config.sweeps``.
    """
    from gaavoid_cosim.experiments.runner import default_plant_path

    config = config if config is not None else FidelityConfig()
    plant = Path(config.plant) if config.plant is not None else default_plant_path()
    targets = paper_targets()
    cache = RunCache(Path(config.results) / "runs.jsonl")
    design = config.design
    preset = load_reading("paper-calibrated")
    with Executor(config.jobs) as executor:
        entries = screen(
            targets,
            design,
            executor=executor,
            cache=cache,
            options=config.options,
            plant=plant,
            progress=config.progress,
        )
        base = entries[0]
        space_names = (
            list(config.space)
            if config.space is not None
            else select_space(entries, config.space_threshold)
        )
        space = {name: OPTIONS[name].plausible for name in space_names}
        # Start the search from the best value of each selected option in the screen.
        start_values = {}
        for name in space_names:
            own = [e for e in entries if e.option == name]
            best_own = min(own, key=lambda e: e.loss)
            if best_own.loss < base.loss:
                start_values[name] = best_own.reading[name]
        start = [Reading(tuple(start_values.items()))] if start_values else []

        def search(budget: int, first: Sequence[Reading], objective: Any = None) -> list[Trial]:
            if not space or budget <= 0:
                return []
            return calibrate(
                targets,
                design,
                space,
                trials=budget,
                executor=executor,
                cache=cache,
                seed=config.calibration_seed,
                start=first,
                plant=plant,
                progress=config.progress,
                objective=objective,
                admissible=inside_window if config.in_window else None,
            )

        trials = search(config.trials, start)
        # The second search: the same space, the paper's three claims alone as the objective.
        so_far = [(e.reading, e.estimates) for e in entries]
        so_far += [(t.reading, t.estimates) for t in trials]
        claims_trials = search(
            config.claims_budget, claims_ranking(so_far, targets)[:1], claims_loss
        )
        # The best by the loss is taken over both searches: the second one's trials were
        # measured on the same design, so they are candidates like the first one's.
        rescored = [
            dataclasses.replace(t, loss=loss_of(t.estimates, targets)[0]) for t in claims_trials
        ]
        ranked = best_first([*trials, *rescored])
        seen: list[Reading] = []
        for t in ranked:
            if t.reading not in seen:
                seen.append(t.reading)
        confirm_design = Design(
            config.periods,
            config.sets,
            ("fixed", "adaptive"),
            config.confirm_seeds,
            duration=config.horizon,
        )

        def on_both_seed_sets(reading: Reading) -> Estimates:
            """``reading`` measured on the screen seeds and the confirmation seeds together."""
            rows = run_design(reading, design, executor=executor, cache=cache, plant=plant)
            rows += run_design(reading, confirm_design, executor=executor, cache=cache, plant=plant)
            return measure(rows)

        confirmed = []
        for reading in seen[: config.confirm]:
            est = on_both_seed_sets(reading)
            confirmed.append(Confirmed(loss_of(est, targets)[0], reading, est))
        # The arrival target first (on all four seeds), then the loss.
        confirmed.sort(key=lambda c: (arrival_shortfall(c.estimates) > 0, c.score))
        best = confirmed[0].reading if confirmed else base.reading
        held: dict[str, SweepResults | None] = {}
        for name in HELD_OUT_SWEEPS:
            for suffix in ("", "-calibrated"):
                key = name + suffix
                held[key] = (
                    run_held_out(key, config, plant)
                    if config.held_out
                    else load_held_out(key, config)
                )
        # The second candidate: the reading closest to the paper's three claims alone.
        claims_confirmed = []
        measured = so_far + [(t.reading, t.estimates) for t in claims_trials]
        for reading in claims_ranking(measured, targets)[: config.confirm]:
            est = on_both_seed_sets(reading)
            claims_confirmed.append(Confirmed(claims_loss(est, targets), reading, est))
        claims_confirmed.sort(key=lambda c: (arrival_shortfall(c.estimates) > 0, c.score))
        claims = next(
            (c.reading for c in claims_confirmed if arrival_shortfall(c.estimates) == 0.0), None
        )
        if claims is not None and claims != preset:
            for name in HELD_OUT_SWEEPS:
                held[f"{name}-claims"] = (
                    run_held_out(name, config, plant, claims)
                    if config.held_out
                    else load_held_out(name, config, claims)
                )
        rollout = (
            rollout_check(config, preset, executor, cache, plant)
            if config.rollout_seeds > 0
            else ()
        )
    return FidelityStudy(
        config=config,
        targets=targets,
        preset=preset,
        entries=tuple(entries),
        space=space,
        trials=tuple(trials),
        claims_trials=tuple(claims_trials),
        rescored=tuple(rescored),
        ranked=tuple(ranked),
        confirmed=tuple(confirmed),
        best=best,
        claims_confirmed=tuple(claims_confirmed),
        claims=claims,
        measured=tuple(measured),
        held=held,
        rollout=rollout,
        movers=screen_movers(entries, targets),
        cells=cell_comparison(held.get("table3"), held.get("table3-calibrated"), targets),
        arrival={
            key: set_arrival(res)
            for key in ("table3", "table3-calibrated", "table3-claims")
            if (res := held.get(key)) is not None
        },
    )
