"""The preregistered calibration and confirmation of the fidelity study.

Both read a preregistration file (:mod:`gaavoid_cosim.experiments.preregistration`):

* :func:`calibrate_preregistered` searches the file's space on its calibration block
  (Optuna TPE, seeded; the budget counts readings measured), each reading scored in every
  Eq. 10 form of the file's ``[space.metric]`` from the same runs, by the file's loss
  (:func:`~gaavoid_cosim.experiments.fidelity.prereg_loss`) under its constraints;
* :func:`confirm_preregistered` runs the frozen preset and the compared readings on the
  confirmation block and judges every claim of the file: the paper's number, each
  reading's estimate and 95 % interval, and whether the paper's number lies inside.

Every run is kept in a run cache (``RESULTS/calibration.jsonl``,
``RESULTS/confirmation.jsonl``), so either step resumes after an interruption and a
finished one is read back without running anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core.paper_numbers import TABLE2, TABLE3
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.executor import Executor, progress_bar
from gaavoid_cosim.experiments.fidelity import (
    PreregEstimates,
    PreregLoss,
    PreregTargets,
    RunCache,
    distinct_runs,
    form_key,
    measure_run_forms,
    prereg_loss,
    prereg_measure,
    run_configs,
)
from gaavoid_cosim.experiments.intervals import wilson
from gaavoid_cosim.experiments.preregistration import (
    CLAIMS,
    Preregistration,
    PreregistrationError,
    block_configs,
)
from gaavoid_cosim.experiments.readings import OPTIONS, PRESETS, Reading, load_reading
from gaavoid_cosim.experiments.stability_window import inside_window
from gaavoid_cosim.studies.paper_stats import alpha_growth, cell_stats, relative_change

__all__ = [
    "DEFAULT_PREREG_RESULTS",
    "ClaimRow",
    "Confirmation",
    "PreregTrial",
    "calibrate_preregistered",
    "confirm_preregistered",
    "judge",
    "rank_trials",
]

DEFAULT_PREREG_RESULTS = Path("runs") / "fidelity" / "preregistered"


@dataclass(frozen=True)
class PreregTrial:
    """One reading the preregistered search measured, in its best Eq. 10 form.

    ``reading`` holds the run options and the chosen metric options; ``loss`` is the
    file's loss in that form; ``violation`` the total constraint violation (0: feasible).
    """

    number: int
    reading: Reading
    estimates: PreregEstimates
    loss: PreregLoss
    violation: float

    @property
    def feasible(self) -> bool:
        """Whether every constraint of the preregistration holds."""
        return self.violation == 0.0


def rank_trials(trials: Sequence[PreregTrial]) -> list[PreregTrial]:
    """The preregistered ranking: feasible first by loss; then by violation, then loss."""

    def key(t: PreregTrial) -> tuple[bool, float, float]:
        total = t.loss.total if math.isfinite(t.loss.total) else math.inf
        return (not t.feasible, t.violation, total)

    return sorted(trials, key=key)


def _results(results: str | Path | None, prereg: Preregistration) -> Path:
    root = Path(results) if results is not None else DEFAULT_PREREG_RESULTS
    return root / prereg.name


def _score(
    rows: Mapping[str, Sequence[Mapping[str, Any]]],
    prereg: Preregistration,
    targets: PreregTargets,
) -> tuple[dict[str, str], PreregEstimates, PreregLoss, float]:
    """The best metric form of ``rows`` by the preregistered ranking, and its scores."""
    best: tuple[tuple[float, float], dict[str, str], PreregEstimates, PreregLoss, float] | None
    best = None
    first: PreregEstimates | None = None
    for form in prereg.metric_forms():
        est = prereg_measure(rows, form_key(form), like=first)
        first = first if first is not None else est
        lo = prereg_loss(est, targets, prereg.weight_of, prereg.arrival_per_set)
        v = lo.violation(left_plane=prereg.left_plane, measurable=prereg.measurable)
        rank = (v, lo.total if math.isfinite(lo.total) else math.inf)
        if best is None or rank < best[0]:
            best = (rank, form, est, lo, v)
    assert best is not None
    return best[1], best[2], best[3], best[4]


def calibrate_preregistered(
    prereg: Preregistration,
    *,
    jobs: int = 2,
    results: str | Path | None = None,
    plant: str | Path | None = None,
    progress: bool = False,
    run: bool = True,
    worker: Callable[[RunConfig], dict[str, Any]] = measure_run_forms,
) -> list[PreregTrial]:
    """Search the preregistration's space on its calibration block (module doc).

    Parameters
    ----------
    prereg : Preregistration
    jobs : int
        Worker processes.
    results : path, optional
        Root of the run caches (default ``runs/fidelity/preregistered``); the file's
        runs go to ``RESULTS/<name>/calibration.jsonl``.
    plant : path, optional
        FMU (default: the reference plant).
    progress : bool
        Progress bars on stderr.
    run : bool
        False: replay from the run cache only, stopping at the first reading whose runs
        are not all in it (a report never starts a calibration).
    worker : callable
        What runs one configuration (default
        :func:`~gaavoid_cosim.experiments.fidelity.measure_run_forms`; a fake in tests).

    Returns
    -------
    list of PreregTrial
        In the order measured (rank them with :func:`rank_trials`).  The same file
        gives the same trials: the sampler is seeded and the runs are cached.
    """
    import optuna

    targets = PreregTargets.from_paper()
    cache = RunCache(_results(results, prereg) / "calibration.jsonl")
    space = dict(prereg.options)
    optuna.logging.set_verbosity(optuna.logging.WARNING)

    sampler = optuna.samplers.TPESampler(
        seed=prereg.sampler_seed, n_startup_trials=min(10, prereg.trials)
    )
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for text in prereg.start:
        r = load_reading(text)
        study.enqueue_trial({n: OPTIONS[n].text(r[n]) for n in space})
    out: list[PreregTrial] = []
    asks = 0
    with (
        Executor(jobs) as executor,
        progress_bar(prereg.trials, "calibration", unit="trial", enabled=progress) as bar,
    ):
        while len(out) < prereg.trials and asks < prereg.max_asks:
            asks += 1
            trial = study.ask()
            chosen = {n: trial.suggest_categorical(n, list(vs)) for n, vs in space.items()}
            reading = Reading().with_values(**chosen)
            if prereg.in_window and not inside_window(reading):
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                continue
            configs = block_configs(
                prereg, reading, prereg.calibration_first_seed, prereg.calibration_seeds, plant
            )
            flat = [c for cs in configs.values() for c in cs]
            if not run and any(cache.get(c) is None for c in flat):
                break
            done = run_configs(flat, executor=executor, cache=cache, worker=worker)
            rows: dict[str, list[dict[str, Any]]] = {}
            i = 0
            for name, cs in configs.items():
                rows[name] = done[i : i + len(cs)]
                i += len(cs)
            form, est, lo, violation = _score(rows, prereg, targets)
            # Feasible (<= 0) when every constraint holds; TPE models the infeasible apart.
            trial.set_constraint("violation", violation)
            study.tell(trial, lo.total if math.isfinite(lo.total) else 1e12)
            out.append(PreregTrial(len(out), reading.with_values(**form), est, lo, violation))
            bar.update(1)
    return out


# ----------------------------------------------------------------------------- confirmation


@dataclass(frozen=True)
class ClaimRow:
    """One judged claim of the confirmation table.

    Attributes
    ----------
    claim : str
        The claim's name (``docs/fidelity.md``); ``label`` its row label (e.g. the cell).
    paper : float
        The paper's number (NaN: the paper gives none).
    values : dict
        Reading label -> (estimate, low, high) of the 95 % interval (NaN: not measurable).
    inside : dict
        Reading label -> whether the paper's number lies in the interval (None: no
        paper number or no interval); for a target (plane exits, arrival) whether it is met.
    method : str
        How the interval is made.
    """

    claim: str
    label: str
    paper: float
    values: dict[str, tuple[float, float, float]]
    inside: dict[str, bool | None]
    method: str


@dataclass(frozen=True)
class Confirmation:
    """The confirmation: the preregistration, the readings compared, the judged claims."""

    prereg: Preregistration
    readings: dict[str, Reading]
    rows: tuple[ClaimRow, ...]
    runs: dict[str, int]


def _interval_inside(paper: float, low: float, high: float) -> bool | None:
    if not (math.isfinite(paper) and math.isfinite(low) and math.isfinite(high)):
        return None
    return low <= paper <= high


def _t(values: Sequence[float]) -> tuple[float, float, float]:
    s = cell_stats([v for v in values if math.isfinite(v)])
    return s.mean, s.low, s.high


def _num(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def judge(
    rows_by_reading: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
    forms: Mapping[str, str],
    claims: Sequence[tuple[str, str]],
) -> tuple[ClaimRow, ...]:
    """The confirmation table from each reading's annotated rows (sweep -> rows).

    Parameters
    ----------
    rows_by_reading : mapping
        Reading label -> sweep name -> rows
        (:func:`~gaavoid_cosim.experiments.fidelity.run_configs`).
    forms : mapping
        Reading label -> the Eq. 10 column it scores (:func:`form_key`).
    claims : sequence of (claim, interval)
        The preregistration's claims.
    """
    out: list[ClaimRow] = []
    labels = list(rows_by_reading)

    def ok(label: str, sweep: str) -> list[Mapping[str, Any]]:
        return [r for r in rows_by_reading[label].get(sweep, ()) if r.get("status") == "ok"]

    def t3(label: str) -> list[Mapping[str, Any]]:
        return [r for r in ok(label, "table3") if r.get("set") is not None]

    def add(claim: str, label: str, paper: float, values: dict, method: str, target=None):
        inside = {
            k: (target(v) if target is not None else _interval_inside(paper, v[1], v[2]))
            for k, v in values.items()
        }
        out.append(ClaimRow(claim, label, paper, values, inside, method))

    for claim, _interval in claims:
        if claim in ("table3_control_error", "table3_travel_time"):
            idx = 0 if claim == "table3_control_error" else 1
            for (p, k), cell_paper in sorted(TABLE3.items()):
                values = {}
                for lab in labels:
                    cell = [r for r in t3(lab) if (r["period"], r["set"]) == (p, k)]
                    if idx == 0:
                        values[lab] = _t([_num(r, forms[lab]) for r in cell])
                    else:
                        values[lab] = _t([_num(r, "travel_time") for r in cell if r.get("success")])
                add(claim, f"period {p}, set {k}", cell_paper[idx], values, "t-interval over runs")
        elif claim == "set_travel_time":
            for k in sorted(TABLE2):
                set_paper = float(np.mean([TABLE3[(p, k)][1] for p in (5, 10, 15, 30, 50)]))
                values = {
                    lab: _t(
                        [
                            _num(r, "travel_time")
                            for r in t3(lab)
                            if r["set"] == k and r.get("success")
                        ]
                    )
                    for lab in labels
                }
                add(claim, f"set {k}", set_paper, values, "t-interval over arrived runs")
        elif claim in ("period_change", "travel_time_trend"):
            values = {}
            for lab in labels:
                rows = t3(lab)
                by = {(r["period"], r["seed"], r["set"]): r for r in rows}
                units = sorted({(r["seed"], r["set"]) for r in rows})
                key = forms[lab] if claim == "period_change" else "travel_time"
                before, after = [], []
                for u in units:
                    a, b = by.get((5, *u)), by.get((50, *u))
                    if a is None or b is None:
                        continue
                    if claim == "travel_time_trend" and not (a.get("success") and b.get("success")):
                        continue
                    before.append(_num(a, key))
                    after.append(_num(b, key))
                e = relative_change(before, after)
                values[lab] = (e.estimate, e.low, e.high)
            add(claim, "period 5 → 50", float(CLAIMS[claim]), values, "BCa over (seed, set) pairs")
        elif claim == "pid_change":
            values = {}
            for lab in labels:
                rows = ok(lab, "table5")
                fixed = {r["seed"]: r for r in rows if r["pid"] == "fixed"}
                adapt = {r["seed"]: r for r in rows if r["pid"] == "adaptive"}
                seeds = sorted(set(fixed) & set(adapt))
                e = relative_change(
                    [_num(fixed[s], forms[lab]) for s in seeds],
                    [_num(adapt[s], forms[lab]) for s in seeds],
                )
                values[lab] = (e.estimate, e.low, e.high)
            add(claim, "fixed → adaptive", float(CLAIMS[claim]), values, "BCa over seeds (pairs)")
        elif claim == "alpha_growth":
            values = {}
            for lab in labels:
                rows = ok(lab, "alpha")
                e = alpha_growth(
                    [r["alpha"] for r in rows],
                    [_num(r, "travel_time") if r.get("success") else math.nan for r in rows],
                    seeds=[r["seed"] for r in rows],
                )
                values[lab] = (e.estimate, e.low, e.high)
            add(claim, "per +0.1 α", float(CLAIMS[claim]), values, "BCa over seeds")
        elif claim in ("contacts_per_run", "wall_contacts"):
            key = "collisions" if claim == "contacts_per_run" else "wall_contacts"
            values = {lab: _t([_num(r, key) for r in t3(lab)]) for lab in labels}
            number = CLAIMS[claim]
            add(
                claim,
                "per Table 3 run",
                float(number) if not isinstance(number, str) else math.nan,
                values,
                "t-interval over runs",
            )
        elif claim == "left_plane":
            values = {}
            for lab in labels:
                every = distinct_runs([r for s in rows_by_reading[lab] for r in ok(lab, s)])
                k = sum(1 for r in every if r.get("left_plane"))
                lo, hi = wilson(k, len(every))
                values[lab] = (float(k), lo * len(every), hi * len(every))
            add(
                claim,
                "distinct runs (all sweeps)",
                0.0,
                values,
                "count; Wilson interval of the share × runs",
                target=lambda v: v[0] == 0,
            )
        elif claim == "arrival_per_set":
            for k in sorted(TABLE2):
                values = {}
                for lab in labels:
                    # every run of the set, a failed one (plant fault) counted as not arrived
                    cell = [r for r in rows_by_reading[lab].get("table3", ()) if r.get("set") == k]
                    n = sum(1 for r in cell if r.get("status") == "ok" and r.get("success"))
                    lo, hi = wilson(n, len(cell)) if cell else (math.nan, math.nan)
                    values[lab] = (n / len(cell) if cell else math.nan, lo, hi)
                add(
                    claim,
                    f"set {k}",
                    1.0,
                    values,
                    "share; Wilson interval; target ≥ 95 %",
                    target=lambda v: bool(v[0] >= 0.95) if math.isfinite(v[0]) else None,
                )
    return tuple(out)


def confirm_preregistered(
    prereg: Preregistration,
    *,
    jobs: int = 2,
    results: str | Path | None = None,
    plant: str | Path | None = None,
    progress: bool = False,
    run: bool = True,
) -> Confirmation:
    """Run (what is missing of) the confirmation block and judge the claims.

    Parameters
    ----------
    prereg : Preregistration
    jobs : int
        Worker processes.
    results : path, optional
        Root of the run caches; the runs go to ``RESULTS/<name>/confirmation.jsonl``.
    plant : path, optional
        FMU (default: the reference plant).
    progress : bool
        Progress bars on stderr.
    run : bool
        False: judge only what the cache holds (a reading with missing runs is refused).

    Raises
    ------
    PreregistrationError
        The preset the file names has not been frozen in ``readings.PRESETS`` yet.
    """
    if prereg.preset not in PRESETS:
        raise PreregistrationError(
            f"preregistration {prereg.path}: calibration.preset {prereg.preset!r} is not a preset "
            "yet: run --stage calibrate and freeze its best reading in readings.PRESETS first"
        )
    readings = {label: load_reading(label) for label in prereg.compare}
    readings[prereg.preset] = load_reading(prereg.preset)
    cache = RunCache(_results(results, prereg) / "confirmation.jsonl")
    rows_by: dict[str, dict[str, list[dict[str, Any]]]] = {}
    forms: dict[str, str] = {}
    runs: dict[str, int] = {}
    with Executor(jobs) as executor:
        for label, reading in readings.items():
            configs = block_configs(
                prereg, reading, prereg.confirmation_first_seed, prereg.confirmation_seeds, plant
            )
            flat = [c for cs in configs.values() for c in cs]
            missing = [c for c in flat if cache.get(c) is None]
            if missing and not run:
                raise PreregistrationError(
                    f"confirmation of {prereg.path}: {len(missing)} runs of {label!r} are not in "
                    f"{cache.path}; run --stage confirm"
                )
            done = run_configs(
                flat,
                executor=executor,
                cache=cache,
                progress=f"confirm {label}" if progress else None,
            )
            rows_by[label], i = {}, 0
            for name, cs in configs.items():
                rows_by[label][name] = done[i : i + len(cs)]
                i += len(cs)
            metric = reading.metric_options()
            forms[label] = form_key({k: OPTIONS[k].text(v) for k, v in metric.values})
            runs[label] = len(set(flat))
    return Confirmation(prereg, readings, judge(rows_by, forms, prereg.claims), runs)
