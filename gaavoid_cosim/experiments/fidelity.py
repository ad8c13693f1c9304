r"""The fidelity study: which reading of the paper reproduces its numbers?

Three steps, each a batch of co-simulated runs through
:class:`~gaavoid_cosim.experiments.executor.Executor`, each run remembered in a
cache file so an interrupted study resumes where it stopped:

1. **Screen** (:func:`screen`): every option of
   :mod:`~gaavoid_cosim.experiments.readings` at each of its plausible values,
   one at a time from today's reading, measured on a small design
   (:class:`Design`): which option moves which claim, by how much.
2. **Calibration** (:func:`calibrate`): Optuna's TPE sampler (seeded) searches
   the combinations of the options that the screen found to matter, for the
   reading with the smallest :func:`loss` (or another objective, such as
   :func:`claims_loss`, the paper's three claims alone), on the same design
   and seeds, with the arrival target as a constraint.
3. **Held-out comparison**: the best reading is run on the paper's full
   designs with seeds the screen and calibration never saw (the named sweeps
   ``table3-calibrated``, ``table5-calibrated``, ``alpha-calibrated``; the
   report does this part).

The claims and the loss
-----------------------
:func:`measure` reduces the runs of one reading to the paper's quantities,
each with a standard error (:class:`Estimates`): the control error, travel
time and collisions of every Table-3 cell of the design (adaptive PID), the
change of the control error from the smallest to the largest period, the
change from fixed to adaptive gains, the growth of travel time per 0.1 alpha
and the share of runs that reach the goal, per Table 2 set.  :func:`loss` compares them with
the paper's numbers (:class:`PaperTargets`) as squared z-scores,

.. math::

    z = \frac{\text{ours} - \text{paper}}{\sqrt{se_\text{ours}^2 + se_\text{paper}^2}},

where ``se_paper`` is the paper's own uncertainty: a Table 3 cell is a mean
of 5 runs whose spread the paper does not give, so its scatter about a
period + set additive model (on the log scale for control error and travel
time) stands for it; the claims' uncertainties come from the same table
(period change, alpha growth) or, for Table 5, from the gap between its
table (-18.5 %) and its abstract (-13.6 %).  The cell terms are averaged
over cells.  The loss is the mean of the six terms (cell control error,
cell travel time, cell collisions, period change, PID change, alpha growth)
plus an arrival penalty ``((0.95 - arrived) / 0.05)^2`` when fewer than 95 %
of some Table 2 set's runs reach the goal (``arrived``: the worst set's share;
the paper's robot always arrives, and the target is stated per set).  The
calibration also treats that shortfall as a constraint
(:func:`arrival_shortfall`): a reading with a set below 95 % ranks after every
reading without one, whatever its loss.  Each ``|z|`` is
clipped at 10, the value a claim that cannot be measured gets (no high-alpha
run arrives: no travel-time growth): otherwise a reading that measures a
claim badly would score worse than one that cannot measure it.  A reading
the paper's numbers are consistent with scores about 1 per term; the log
scale keeps a factor of two as far from the paper whichever side it lies.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core.paper_numbers import TABLE2
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.executor import Executor, TaskFailed, progress_bar
from gaavoid_cosim.experiments.metrics import ControlErrorForm, control_error
from gaavoid_cosim.experiments.readings import OPTIONS, Reading, load_reading

__all__ = [
    "ALL_FORMS",
    "ARRIVAL_TARGET",
    "PREREG_TERMS",
    "PreregEstimates",
    "PreregLoss",
    "PreregTargets",
    "distinct_runs",
    "form_key",
    "measure_run_forms",
    "prereg_loss",
    "prereg_measure",
    "run_configs",
    "CONTROL_ERROR_EXTRAS",
    "CLAIM_TERMS",
    "TABLE2",
    "Design",
    "Estimates",
    "PaperTargets",
    "RunCache",
    "ScreenEntry",
    "Trial",
    "arrival_shortfall",
    "best_first",
    "calibrate",
    "claims_loss",
    "claims_ranking",
    "loss",
    "measure",
    "measure_run",
    "run_design",
    "screen",
    "screen_variants",
    "table_alpha_growth",
    "zscores",
]


#: Required share of runs that reach the goal (the paper's robot always does).
ARRIVAL_TARGET = 0.95
#: Resamples of the quick bootstrap of the claims' standard errors.
BOOTSTRAP = 200
_BOOTSTRAP_SEED = 12345


# ----------------------------------------------------------------------------- targets


@dataclass(frozen=True)
class PaperTargets:
    """The paper's numbers and their uncertainty (see the module doc).

    Parameters
    ----------
    table3 : mapping
        ``(period, set) -> (control error, travel time s, collisions)``.
    period_change, period_change_se : float
        Control-error change from period 5 to 50 (relative) and its standard error.
    pid_change, pid_change_se : float
        Control-error change from fixed to adaptive gains (Table 5) and its
        standard error.
    alpha_growth, alpha_growth_se : float
        Travel-time growth per 0.1 alpha and its standard error.
    cell_log_sd_error, cell_log_sd_time, cell_sd_collisions : float
        Uncertainty of one Table 3 cell: log control error, log travel time,
        collisions per run.
    """

    table3: Mapping[tuple[int, int], tuple[float, float, float]]
    period_change: float
    period_change_se: float
    pid_change: float
    pid_change_se: float
    alpha_growth: float
    alpha_growth_se: float
    cell_log_sd_error: float
    cell_log_sd_time: float
    cell_sd_collisions: float

    @classmethod
    def from_table3(
        cls,
        table3: Mapping[tuple[int, int], tuple[float, float, float]],
        *,
        pid_change: float,
        pid_change_se: float,
    ) -> PaperTargets:
        """Targets with the uncertainties estimated from Table 3 itself.

        Parameters
        ----------
        table3 : mapping
            The paper's Table 3, ``(period, set) -> (control error, travel time, collisions)``.
        pid_change, pid_change_se : float
            Table 5's change and the uncertainty granted to it.
        """
        periods = sorted({p for p, _ in table3})
        sets = sorted({k for _, k in table3})
        arr = np.array([[table3[(p, k)] for k in sets] for p in periods], dtype=float)

        def residual_sd(x: np.ndarray) -> float:
            r = x - x.mean(0) - x.mean(1, keepdims=True) + x.mean()
            dof = (x.shape[0] - 1) * (x.shape[1] - 1)
            return float(np.sqrt((r**2).sum() / dof))

        ce = arr[..., 0]
        change = ce[-1] / ce[0] - 1.0
        rng = np.random.default_rng(_BOOTSTRAP_SEED)
        boots = []
        for _ in range(BOOTSTRAP):
            pick = rng.integers(0, len(periods), size=len(periods))
            boots.append(table_alpha_growth(table3, [periods[i] for i in pick]))
        return cls(
            table3=dict(table3),
            period_change=float(np.mean(ce[-1]) / np.mean(ce[0]) - 1.0),
            period_change_se=float(np.std(change, ddof=1) / math.sqrt(len(sets))),
            pid_change=pid_change,
            pid_change_se=pid_change_se,
            alpha_growth=table_alpha_growth(table3, periods),
            alpha_growth_se=float(np.nanstd(boots, ddof=1)),
            cell_log_sd_error=residual_sd(np.log(ce)),
            cell_log_sd_time=residual_sd(np.log(arr[..., 1])),
            cell_sd_collisions=residual_sd(arr[..., 2]),
        )


def table_alpha_growth(
    table3: Mapping[tuple[int, int], tuple[float, float, float]], periods: Sequence[int]
) -> float:
    """Travel-time growth per 0.1 alpha fitted to a Table 3 (rows of ``periods``, repeats kept).

    The same estimator as :func:`measure` applies to runs: least squares of
    log(travel time) on alpha with one intercept per period (each occurrence
    in ``periods`` its own) and gamma.
    """
    alpha, log_t, groups = [], [], []
    for i, p in enumerate(periods):
        for k, w in TABLE2.items():
            if (p, k) in table3:
                alpha.append(w[0])
                log_t.append(math.log(table3[(p, k)][1]))
                groups.append(f"{i}/{w[2]}")
    slope = log_slope(np.array(alpha), np.array(log_t), groups)
    return math.exp(0.1 * slope) - 1.0 if math.isfinite(slope) else math.nan


# ----------------------------------------------------------------------------- the design


@dataclass(frozen=True)
class Design:
    """The runs that measure one reading: periods x weight sets x PID modes x seeds.

    Parameters
    ----------
    periods : tuple of int
        Reference-filter periods (the smallest and largest give the period claim).
    sets : tuple of int
        Table 2 weight sets (pairs of equal gamma give the alpha claim).
    pids : tuple of str
        PID modes (``fixed`` and ``adaptive`` give the Table 5 claim).
    seeds : tuple of int
        Seeds; keep them apart from the held-out ones.
    scenario : str
        Scenario name or file.
    duration : float, optional
        Time limit per run, s (None: the scenario's, 60 s).
    """

    periods: tuple[int, ...] = (5, 50)
    sets: tuple[int, ...] = (1, 3, 4, 6)
    pids: tuple[str, ...] = ("fixed", "adaptive")
    seeds: tuple[int, ...] = (1000, 1001, 1002)
    scenario: str = "paper"
    duration: float | None = None

    def __post_init__(self) -> None:
        for name in ("periods", "sets", "pids", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"Design.{name} must not be empty")
        bad = [k for k in self.sets if k not in TABLE2]
        if bad:
            raise ValueError(f"Design.sets: {bad} are not Table 2 sets (1-6)")

    def configs(self, reading: Reading, plant: str | os.PathLike[str] | None) -> list[RunConfig]:
        """The runs of this design under ``reading``, in a fixed order."""
        spec = None if reading.is_default else reading.spec
        return [
            RunConfig(
                scenario=self.scenario,
                seed=seed,
                period=period,
                weights=TABLE2[k],
                pid=pid,
                planner="paper",
                plant=None if plant is None else Path(plant),
                duration=self.duration,
                reading=spec,
            )
            for period in self.periods
            for k in self.sets
            for pid in self.pids
            for seed in self.seeds
        ]

    def __len__(self) -> int:
        return len(self.periods) * len(self.sets) * len(self.pids) * len(self.seeds)


# ----------------------------------------------------------------------------- one run


def _set_of(weights: Sequence[float]) -> int | None:
    for k, w in TABLE2.items():
        if np.allclose(w, weights, atol=1e-9):
            return k
    return None


#: Extra columns of :func:`measure_run`: other forms of Eq. 10 on the same log.
CONTROL_ERROR_EXTRAS: dict[str, ControlErrorForm] = {
    "ce_signed": ControlErrorForm("ratio-signed"),
    "ce_pooled": ControlErrorForm("ratio-pooled"),
    "ce_reference": ControlErrorForm("reference"),
    "ce_vmax": ControlErrorForm("vmax"),
    "ce_raw": ControlErrorForm("ratio-abs", reference="raw"),
    "ce_no_brake": ControlErrorForm("ratio-abs", brake="exclude"),
}


def measure_run(config: RunConfig) -> dict[str, Any]:
    """Run ``config`` and return its metrics plus the extra control-error forms.

    Besides :class:`~gaavoid_cosim.experiments.metrics.RunMetrics`, the row
    holds the other forms of Eq. 10 on the same log (:data:`CONTROL_ERROR_EXTRAS`):
    ``ce_signed`` (the ratio averaged with its sign), ``ce_pooled``
    (``sum |e'_t| / sum |e_t-1|`` over the same frames: the error left per unit
    of error), ``ce_reference`` (the error over the reference speed),
    ``ce_vmax`` (over v_max), ``ce_raw`` (today's ratio to the planner's
    unsmoothed output), ``ce_no_brake`` (today's ratio without the steering
    brake's frames), and ``steer_brake_fraction`` (share of frames the steering
    brake fired).  Never raises for a failed run: the row has ``status =
    "failed"`` and ``error``.
    """
    from gaavoid_cosim.experiments.runner import run

    row: dict[str, Any] = {
        "seed": config.seed,
        "period": config.period,
        "set": _set_of(config.weights),
        "pid": config.pid,
        "reading": config.reading or "today",
        "status": "ok",
        "error": "",
    }
    t0 = time.perf_counter()
    try:
        result = run(config)
        metrics = result.metrics().to_dict()
        row.update(
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in metrics.items()
            }
        )
        log = result.log
        for key, form in CONTROL_ERROR_EXTRAS.items():
            value = control_error(log, form)[0]
            row[key] = value if math.isfinite(value) else None
        row["steer_brake_fraction"] = float(np.mean(np.asarray(log["steer_brake"], dtype=float)))
        if result.error:
            row["status"], row["error"] = "failed", f"plant fault: {result.error}"
    except Exception as exc:  # noqa: BLE001 - recorded, the study goes on
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def _config_key(config: RunConfig) -> str:
    data = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if f.name not in ("plant",)
    }
    text = json.dumps(data, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class RunCache:
    """Finished runs by configuration, in a JSON-lines file (appended as runs finish).

    Parameters
    ----------
    path : path or None
        The file (created with its directory); None keeps the runs in memory only.
    """

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = Path(path) if path is not None else None
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path is not None and self.path.is_file():
            with self.path.open(encoding="utf-8") as fh:
                for line in fh:
                    try:
                        item = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a torn last line after a kill
                    self.rows[item["key"]] = item["row"]

    def get(self, config: RunConfig) -> dict[str, Any] | None:
        """The recorded row of ``config``, if any."""
        return self.rows.get(_config_key(config))

    def put(self, config: RunConfig, row: Mapping[str, Any]) -> None:
        """Record ``row`` as the result of ``config``."""
        key = _config_key(config)
        self.rows[key] = dict(row)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a", encoding="utf-8") as fh:
                fh.write(json.dumps({"key": key, "row": dict(row)}) + "\n")
                fh.flush()


def _run_into_cache(
    executor: Executor,
    cache: RunCache,
    todo: Sequence[RunConfig],
    worker: Callable[[RunConfig], dict[str, Any]],
    progress: str | None,
) -> None:
    """Run ``worker`` on every config of ``todo`` and keep each row in ``cache`` (a failed
    task's row says so)."""
    if not todo:
        return
    bar = progress_bar(len(todo), progress or "", unit="run", enabled=progress is not None)
    with bar:
        for i, value in executor.imap_unordered(worker, [(c,) for c in todo]):
            if isinstance(value, TaskFailed):
                value = {"status": "failed", "error": f"{value.error}"}
            cache.put(todo[i], value)
            bar.update(1)


def run_design(
    reading: Reading,
    design: Design,
    *,
    executor: Executor,
    cache: RunCache,
    plant: str | os.PathLike[str] | None = None,
    progress: str | None = None,
) -> list[dict[str, Any]]:
    """The rows of every run of ``design`` under ``reading`` (cached runs are not rerun)."""
    configs = design.configs(reading, plant)
    todo = [c for c in configs if cache.get(c) is None]
    _run_into_cache(executor, cache, todo, measure_run, progress)
    rows = []
    for c in configs:
        row = cache.get(c)
        assert row is not None
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- estimates


@dataclass(frozen=True)
class Estimates:
    """The paper's quantities measured on one reading's runs (NaN: not measurable).

    Attributes
    ----------
    cells : dict
        ``(period, set) -> dict`` with ``control_error``, ``travel_time``,
        ``collisions`` (means over the adaptive runs), ``arrived``, ``runs``.
    period_change, period_change_se : float
        Control-error change from the smallest to the largest period.
    pid_change, pid_change_se : float
        Control-error change from fixed to adaptive gains.
    alpha_growth, alpha_growth_se : float
        Travel-time growth per 0.1 alpha (arrived runs, one intercept per
        period, gamma and PID).
    arrival : float
        Share of runs that reached the goal.
    arrival_by_set : dict
        Table 2 set -> share of its runs (every period and PID mode) that
        reached the goal.
    runs, failed : int
        Runs measured, and those that failed (not counted).
    control_error, travel_time, collisions : float
        Means over all adaptive runs (travel time: arrived runs).
    extra : dict
        Means of the other control-error forms (:data:`CONTROL_ERROR_EXTRAS`)
        and of ``mean_abs_error`` and ``steer_brake_fraction``.
    """

    cells: dict[tuple[int, int], dict[str, float]]
    period_change: float
    period_change_se: float
    pid_change: float
    pid_change_se: float
    alpha_growth: float
    alpha_growth_se: float
    arrival: float
    runs: int
    failed: int
    control_error: float
    travel_time: float
    collisions: float
    extra: dict[str, float] = field(default_factory=dict)
    arrival_by_set: dict[int, float] = field(default_factory=dict)


def arrival_shortfall(est: Estimates) -> float:
    """How far the worst Table 2 set's arrival falls below 95 % (0: every set meets it).

    Returns
    -------
    float
        ``max(0, 0.95 - min over sets of the share arrived)``, a fraction;
        1 when nothing was measured.
    """
    shares = [v for v in est.arrival_by_set.values() if math.isfinite(v)]
    if not shares:
        shares = [est.arrival] if math.isfinite(est.arrival) else [0.0]
    return max(0.0, ARRIVAL_TARGET - min(shares))


def _num(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _ratio_change(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    keep = np.isfinite(before) & np.isfinite(after)
    b, a = before[keep], after[keep]
    if b.size < 2 or np.mean(b) == 0:
        return math.nan, math.nan
    est = float(np.mean(a) / np.mean(b) - 1.0)
    rng = np.random.default_rng(_BOOTSTRAP_SEED)
    idx = rng.integers(0, b.size, size=(BOOTSTRAP, b.size))
    boots = np.mean(a[idx], axis=1) / np.mean(b[idx], axis=1) - 1.0
    return est, float(np.std(boots, ddof=1))


def log_slope(alpha: np.ndarray, log_t: np.ndarray, groups: Sequence[str]) -> float:
    """Least-squares slope of ``log_t`` on ``alpha`` with one intercept per group."""
    labels = sorted(set(groups))
    g = np.asarray(groups)
    design = np.column_stack([alpha] + [(g == x).astype(float) for x in labels])
    if design.shape[0] <= design.shape[1] or np.linalg.matrix_rank(design) < design.shape[1]:
        return math.nan
    return float(np.linalg.lstsq(design, log_t, rcond=None)[0][0])


def _growth_with_se(
    arrived: Sequence[Mapping[str, Any]], alpha: np.ndarray, groups: Sequence[str]
) -> tuple[float, float]:
    """Travel-time growth per 0.1 alpha, ``exp(0.1 b) - 1`` of the log travel time's slope
    ``b`` on alpha (one intercept per group), and its standard error from a bootstrap that
    resamples seeds (NaN with fewer than two seeds)."""
    log_t = np.log([_num(r, "travel_time") for r in arrived])
    slope = log_slope(alpha, log_t, groups)
    if not math.isfinite(slope):
        return math.nan, math.nan
    est = math.exp(0.1 * slope) - 1.0
    seeds = sorted({r["seed"] for r in arrived})
    if len(seeds) < 2:
        return est, math.nan
    by_seed = {s: [i for i, r in enumerate(arrived) if r["seed"] == s] for s in seeds}
    rng = np.random.default_rng(_BOOTSTRAP_SEED)
    boots = []
    for _ in range(BOOTSTRAP):
        idx = np.concatenate([by_seed[s] for s in rng.choice(seeds, size=len(seeds))])
        b = log_slope(alpha[idx], log_t[idx], [groups[i] for i in idx])
        if math.isfinite(b):
            boots.append(math.exp(0.1 * b) - 1.0)
    return est, float(np.std(boots, ddof=1)) if len(boots) > 1 else math.nan


def _alpha_growth(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
    arrived = [r for r in rows if r.get("success") and math.isfinite(_num(r, "travel_time"))]
    if len(arrived) < 3:
        return math.nan, math.nan
    alpha = np.array([TABLE2[r["set"]][0] for r in arrived])
    groups = [f"{r['period']}/{TABLE2[r['set']][2]}/{r['pid']}" for r in arrived]
    return _growth_with_se(arrived, alpha, groups)


def _mean(values: Iterable[float]) -> float:
    x = np.array([v for v in values if math.isfinite(v)], dtype=float)
    return float(np.mean(x)) if x.size else math.nan


def measure(rows: Sequence[Mapping[str, Any]]) -> Estimates:
    """The paper's quantities from the rows of one reading's runs (:func:`run_design`)."""
    ok = [r for r in rows if r.get("status") == "ok" and r.get("set") is not None]
    failed = len(rows) - len(ok)
    adaptive = [r for r in ok if r["pid"] == "adaptive"]
    cells: dict[tuple[int, int], dict[str, float]] = {}
    for r in adaptive:
        cells.setdefault((r["period"], r["set"]), {})
    for key in cells:
        cell = [r for r in adaptive if (r["period"], r["set"]) == key]
        cells[key] = {
            "control_error": _mean(_num(r, "control_error_paper") for r in cell),
            "log_sd_error": float(np.std(np.log([_num(r, "control_error_paper") for r in cell])))
            if len(cell) > 1 and all(_num(r, "control_error_paper") > 0 for r in cell)
            else math.nan,
            "travel_time": _mean(_num(r, "travel_time") for r in cell if r.get("success")),
            "collisions": _mean(_num(r, "collisions") for r in cell),
            "arrived": float(sum(1 for r in cell if r.get("success"))),
            "runs": float(len(cell)),
        }
    periods = sorted({r["period"] for r in ok})
    period_change = period_se = math.nan
    if len(periods) >= 2:
        p0, p1 = periods[0], periods[-1]
        by = {(r["period"], r["seed"], r["set"], r["pid"]): r for r in ok}
        units = sorted({(r["seed"], r["set"], r["pid"]) for r in ok})
        pairs = [(by.get((p0, *u)), by.get((p1, *u))) for u in units]
        pairs_ = [(a, b) for a, b in pairs if a is not None and b is not None]
        period_change, period_se = _ratio_change(
            np.array([_num(a, "control_error_paper") for a, _ in pairs_]),
            np.array([_num(b, "control_error_paper") for _, b in pairs_]),
        )
    by_pid = {(r["pid"], r["period"], r["seed"], r["set"]): r for r in ok}
    units_pid = sorted({(r["period"], r["seed"], r["set"]) for r in ok})
    fixed = [by_pid.get(("fixed", *u)) for u in units_pid]
    adapt = [by_pid.get(("adaptive", *u)) for u in units_pid]
    pid_pairs = [(f, a) for f, a in zip(fixed, adapt, strict=True) if f and a]
    pid_change, pid_se = _ratio_change(
        np.array([_num(f, "control_error_paper") for f, _ in pid_pairs]),
        np.array([_num(a, "control_error_paper") for _, a in pid_pairs]),
    )
    growth, growth_se = _alpha_growth(ok)
    extra = {
        key: _mean(_num(r, key) for r in adaptive)
        for key in (*CONTROL_ERROR_EXTRAS, "mean_abs_error", "steer_brake_fraction")
    }
    return Estimates(
        cells=cells,
        period_change=period_change,
        period_change_se=period_se,
        pid_change=pid_change,
        pid_change_se=pid_se,
        alpha_growth=growth,
        alpha_growth_se=growth_se,
        arrival=float(np.mean([bool(r.get("success")) for r in ok])) if ok else math.nan,
        arrival_by_set={
            k: float(np.mean([bool(r.get("success")) for r in ok if r["set"] == k]))
            for k in sorted({r["set"] for r in ok})
        },
        runs=len(ok),
        failed=failed,
        control_error=_mean(_num(r, "control_error_paper") for r in adaptive),
        travel_time=_mean(_num(r, "travel_time") for r in adaptive if r.get("success")),
        collisions=_mean(_num(r, "collisions") for r in adaptive),
        extra=extra,
    )


#: Names of the loss terms, in order.
LOSS_TERMS = (
    "cell_control_error",
    "cell_travel_time",
    "cell_collisions",
    "period_change",
    "pid_change",
    "alpha_growth",
    "arrival",
)

#: z-score given to a claim that cannot be measured (e.g. no run arrived), and the largest
#: |z| any claim counts: a claim 30 z away is as wrong as one we cannot measure.
_MISSING_Z = 10.0


def _z(ours: float, ours_se: float, paper: float, paper_se: float) -> float:
    """The z-score, clipped to +-_MISSING_Z (so a claim we cannot measure is as far as any)."""
    if not math.isfinite(ours):
        return _MISSING_Z
    se = math.hypot(ours_se if math.isfinite(ours_se) else 0.0, paper_se)
    return max(-_MISSING_Z, min(_MISSING_Z, (ours - paper) / se))


def zscores(est: Estimates, targets: PaperTargets) -> dict[str, float]:
    """Signed distance of each claim to the paper, in units of the combined uncertainty.

    The cell claims (``cell_control_error``, ``cell_travel_time``,
    ``cell_collisions``) are the root mean square of the cells' z-scores with
    the sign of their mean; ``arrival`` is the worst Table 2 set's shortfall
    below 95 % (:func:`arrival_shortfall`) in units of 5 %.  :data:`_MISSING_Z`
    stands for a claim that cannot be measured.
    """
    cells: dict[str, list[float]] = {"ce": [], "tt": [], "co": []}
    for (period, k), cell in est.cells.items():
        paper = targets.table3.get((period, k))
        if paper is None:
            continue
        n = max(cell["runs"], 1.0)
        sd = cell["log_sd_error"]
        own = (sd if math.isfinite(sd) else targets.cell_log_sd_error) / math.sqrt(n)
        ce = cell["control_error"]
        cells["ce"].append(
            _z(math.log(ce), own, math.log(paper[0]), targets.cell_log_sd_error)
            if ce > 0
            else _MISSING_Z
        )
        arrived = max(cell["arrived"], 1.0)
        tt = cell["travel_time"]
        cells["tt"].append(
            _z(
                math.log(tt),
                targets.cell_log_sd_time / math.sqrt(arrived),
                math.log(paper[1]),
                targets.cell_log_sd_time,
            )
            if math.isfinite(tt)
            else _MISSING_Z
        )
        co = cell["collisions"]
        co_se = math.sqrt(max(co, 0.5) / n) if math.isfinite(co) else 0.0
        cells["co"].append(_z(co, co_se, paper[2], targets.cell_sd_collisions))

    def rms(z: list[float]) -> float:
        if not z:
            return _MISSING_Z
        return math.copysign(math.sqrt(float(np.mean(np.square(z)))), float(np.mean(z)))

    shortfall = arrival_shortfall(est)
    return {
        "cell_control_error": rms(cells["ce"]),
        "cell_travel_time": rms(cells["tt"]),
        "cell_collisions": rms(cells["co"]),
        "period_change": _z(
            est.period_change,
            est.period_change_se,
            targets.period_change,
            targets.period_change_se,
        ),
        "pid_change": _z(
            est.pid_change, est.pid_change_se, targets.pid_change, targets.pid_change_se
        ),
        "alpha_growth": _z(
            est.alpha_growth, est.alpha_growth_se, targets.alpha_growth, targets.alpha_growth_se
        ),
        "arrival": -shortfall / (1.0 - ARRIVAL_TARGET),
    }


def loss(est: Estimates, targets: PaperTargets) -> tuple[float, dict[str, float]]:
    """The distance of ``est`` to the paper (module doc) and its terms (squared z-scores).

    Returns
    -------
    total : float
        Mean of the six claim terms plus the arrival penalty.
    terms : dict
        Each term of :data:`LOSS_TERMS`: the square of :func:`zscores`.
    """
    terms = {k: v * v for k, v in zscores(est, targets).items()}
    claims = [terms[k] for k in LOSS_TERMS[:-1]]
    return float(np.mean(claims) + terms["arrival"]), terms


#: The paper's three claims, the terms of :func:`claims_loss`.
CLAIM_TERMS = ("period_change", "pid_change", "alpha_growth")


def claims_loss(est: Estimates, targets: PaperTargets) -> float:
    """Mean squared z of the paper's three claims alone (period, fixed vs adaptive, alpha).

    The distance a reading has to the claims the paper makes in words, without
    Table 3's levels: the report's second candidate is the reading that
    minimises it among those whose every set arrives (:func:`claims_ranking`).
    """
    z = zscores(est, targets)
    return float(np.mean([z[k] ** 2 for k in CLAIM_TERMS]))


def claims_ranking(
    measured: Iterable[tuple[Reading, Estimates]], targets: PaperTargets
) -> list[Reading]:
    """The distinct readings of ``measured`` that meet the arrival target, closest claims first.

    Parameters
    ----------
    measured : iterable of (Reading, Estimates)
        Readings measured on one design (the screen's and the calibration's).
    targets : PaperTargets

    Returns
    -------
    list of Reading
        Those with no :func:`arrival_shortfall`, by :func:`claims_loss`.
    """
    pool = {r: e for r, e in measured if arrival_shortfall(e) == 0.0}
    return sorted(pool, key=lambda r: claims_loss(pool[r], targets))


# ----------------------------------------------------------------------------- screen


@dataclass(frozen=True)
class ScreenEntry:
    """One reading of the screen: an option at one value, measured.

    Attributes
    ----------
    option, value : str
        The option changed from today's reading ("" for today's reading itself).
    reading : Reading
    estimates : Estimates
    loss : float
    terms : dict
    """

    option: str
    value: str
    reading: Reading
    estimates: Estimates
    loss: float
    terms: dict[str, float]


def screen_variants(
    base: Reading | None = None, options: Sequence[str] | None = None
) -> list[tuple[str, str, Reading]]:
    """``(option, value, reading)``: ``base`` itself, then each option at each other value.

    ``options`` defaults to every option but the metric ones (they score a run, they do
    not change it: :data:`CONTROL_ERROR_EXTRAS`).
    """
    base = base if base is not None else Reading()
    out = [("", "", base)]
    # The metric options do not change a run: every run's row holds each form of Eq. 10
    # already (CONTROL_ERROR_EXTRAS), so the screen does not rerun the design for them.
    default = [n for n, o in OPTIONS.items() if o.target != "metric"]
    for name in options if options is not None else default:
        opt = OPTIONS[name]
        for value in opt.plausible:
            if value == base[name]:
                continue
            out.append((name, opt.text(value), base.with_values(**{name: value})))
    return out


def screen(
    targets: PaperTargets,
    design: Design,
    *,
    executor: Executor,
    cache: RunCache,
    base: Reading | None = None,
    options: Sequence[str] | None = None,
    plant: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> list[ScreenEntry]:
    """Measure ``base`` and every one-option change of it (:func:`screen_variants`)."""
    variants = screen_variants(base, options)
    entries = []
    for option, value, reading in variants:
        label = f"screen {option}={value}" if option else "screen today"
        rows = run_design(
            reading,
            design,
            executor=executor,
            cache=cache,
            plant=plant,
            progress=label if progress else None,
        )
        est = measure(rows)
        total, terms = loss(est, targets)
        entries.append(ScreenEntry(option, value, reading, est, total, terms))
    return entries


# ----------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class Trial:
    """One reading the calibration measured (``loss``: the value of the search's objective)."""

    number: int
    reading: Reading
    estimates: Estimates
    loss: float
    terms: dict[str, float]

    @property
    def meets_arrival(self) -> bool:
        """Whether every Table 2 set of the design arrived in >= 95 % of its runs."""
        return arrival_shortfall(self.estimates) == 0.0


def best_first(trials: Iterable[Trial]) -> list[Trial]:
    """``trials`` ranked: those meeting the arrival target first, then by loss."""
    return sorted(trials, key=lambda t: (not t.meets_arrival, t.loss))


def calibrate(
    targets: PaperTargets,
    design: Design,
    space: Mapping[str, Sequence[Any]],
    *,
    trials: int,
    executor: Executor,
    cache: RunCache,
    base: Reading | None = None,
    seed: int = 0,
    start: Sequence[Reading] = (),
    plant: str | os.PathLike[str] | None = None,
    progress: bool = False,
    objective: Callable[[Estimates, PaperTargets], float] | None = None,
    admissible: Callable[[Reading], bool] | None = None,
) -> list[Trial]:
    """Search ``space`` for the reading with the smallest :func:`loss` (Optuna TPE, seeded).

    The arrival target is a constraint of the search as well as a term of the
    loss: the sampler is told each trial's :func:`arrival_shortfall` and
    prefers readings in which every Table 2 set arrives (rank the result with
    :func:`best_first`).

    Parameters
    ----------
    targets : PaperTargets
    design : Design
        Runs per trial (the same seeds for every trial: readings are compared
        on common random numbers).
    space : mapping
        Option name -> the values to search (categorical).
    trials : int
        Readings to measure (the budget), including ``start``.
    executor, cache
        Where the runs go, and the runs already made (a repeated calibration
        with the same seed replays its trials from the cache).
    base : Reading, optional
        Values of the options outside ``space``; default today's.
    seed : int
        Seed of the sampler.
    start : sequence of Reading
        Readings measured first (enqueued), e.g. the screen's best.
    objective : callable, optional
        What the search minimises, ``objective(estimates, targets)``; default
        :func:`loss` (e.g. :func:`claims_loss` for the paper's three claims
        alone).  ``Trial.loss`` holds its value, ``Trial.terms`` the terms of
        :func:`loss` either way.
    admissible : callable, optional
        ``admissible(reading)`` false: the sampled reading is not run; the
        trial is told pruned (it costs one trial of the budget, no runs, and
        is not in the result).  E.g.
        :func:`~gaavoid_cosim.experiments.stability_window.inside_window`
        searches only readings whose speed loop is stable.  Default: every
        reading is run.

    Returns
    -------
    list of Trial
        In the order measured.
    """
    try:
        import optuna
    except ImportError as exc:
        raise ImportError(
            "the calibration needs Optuna: pip install 'gaavoid-cosim[fidelity]' "
            f"(or pip install optuna); {exc}"
        ) from None

    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials!r}")
    for name, values in space.items():
        if name not in OPTIONS:
            raise ValueError(f"calibration space: unknown option {name!r}")
        if not values:
            raise ValueError(f"calibration space: option {name!r} has no values")
    base = base if base is not None else Reading()
    texts = {
        name: [OPTIONS[name].text(OPTIONS[name].parse(v)) for v in vs] for name, vs in space.items()
    }
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, trials))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for reading in start:
        study.enqueue_trial({name: OPTIONS[name].text(reading[name]) for name in space})
    out: list[Trial] = []
    with progress_bar(trials, "calibration", unit="trial", enabled=progress) as bar:
        for number in range(trials):
            trial = study.ask()
            chosen = {name: trial.suggest_categorical(name, texts[name]) for name in space}
            reading = base.with_values(**chosen)
            if admissible is not None and not admissible(reading):
                study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                bar.update(1)
                continue
            rows = run_design(reading, design, executor=executor, cache=cache, plant=plant)
            est = measure(rows)
            total, terms = loss(est, targets)
            if objective is not None:
                total = float(objective(est, targets))
            # Feasible (<= 0) when every set arrives; TPE models the infeasible apart.
            trial.set_constraint("arrival_shortfall", arrival_shortfall(est))
            study.tell(trial, total)
            out.append(Trial(number, reading, est, total, terms))
            bar.update(1)
            bar.set_postfix_str(f"best {min(t.loss for t in out):.2f}")
    return out


def reading_from(spec: str | Reading | None) -> Reading:
    """A :class:`Reading` from a text, a reading or None (today's)."""
    return load_reading(spec)


# ----------------------------------------------------------------------------- preregistered


def form_key(form: Mapping[str, str]) -> str:
    """Row column of one Eq. 10 form: ``"ce:ratio-abs/filtered/include"``."""
    return (
        f"ce:{form.get('control_error', 'ratio-abs')}/"
        f"{form.get('control_error_reference', 'filtered')}/"
        f"{form.get('control_error_brake', 'include')}"
    )


#: Every combination of the three Eq. 10 options (5 x 2 x 2), as option -> value.
ALL_FORMS: tuple[dict[str, str], ...] = tuple(
    {"control_error": f, "control_error_reference": r, "control_error_brake": b}
    for f in ("ratio-abs", "ratio-signed", "ratio-pooled", "reference", "vmax")
    for r in ("filtered", "raw")
    for b in ("include", "exclude")
)


def measure_run_forms(config: RunConfig) -> dict[str, Any]:
    """:func:`measure_run` plus every form of :data:`ALL_FORMS` (columns :func:`form_key`).

    The preregistered calibration scores each run in every Eq. 10 form it searches
    without running it again.
    """
    from gaavoid_cosim.experiments.runner import run

    row: dict[str, Any] = {"status": "ok", "error": ""}
    t0 = time.perf_counter()
    try:
        result = run(config)
        metrics = result.metrics().to_dict()
        for k in ("success", "travel_time", "collisions", "wall_contacts", "left_plane"):
            v = metrics.get(k)
            row[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        for form in ALL_FORMS:
            value = control_error(
                result.log,
                ControlErrorForm(
                    form["control_error"],
                    reference=form["control_error_reference"],
                    brake=form["control_error_brake"],
                ),
            )[0]
            row[form_key(form)] = value if math.isfinite(value) else None
        if result.error:
            row["status"], row["error"] = "failed", f"plant fault: {result.error}"
    except Exception as exc:  # noqa: BLE001 - recorded, the calibration goes on
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}"
    row["wall_time"] = time.perf_counter() - t0
    return row


def run_configs(
    configs: Sequence[RunConfig],
    *,
    executor: Executor,
    cache: RunCache,
    worker: Callable[[RunConfig], dict[str, Any]] = measure_run_forms,
    progress: str | None = None,
) -> list[dict[str, Any]]:
    """The rows of ``configs`` (cached ones not rerun; duplicates run once), each annotated.

    Each row gets the run's ``seed``, ``period``, ``alpha``, ``gamma``, ``pid`` and Table 2
    ``set`` (None off Table 2) from its configuration.
    """
    todo: list[RunConfig] = []
    seen: set[str] = set()
    for c in configs:
        key = _config_key(c)
        if cache.get(c) is None and key not in seen:
            todo.append(c)
            seen.add(key)
    _run_into_cache(executor, cache, todo, worker, progress)
    rows = []
    for c in configs:
        row = dict(cache.get(c) or {"status": "failed", "error": "not run"})
        row.update(
            seed=c.seed,
            period=c.period,
            alpha=float(c.weights[0]),
            gamma=float(c.weights[2]),
            pid=c.pid,
            set=_set_of(c.weights),
        )
        rows.append(row)
    return rows


@dataclass(frozen=True)
class PreregEstimates:
    """The preregistered loss's quantities on one reading's runs, in one Eq. 10 form.

    Attributes
    ----------
    form : str
        The Eq. 10 column scored (:func:`form_key`).
    cells : dict
        ``(period, set) -> dict`` over the Table 3 runs: ``control_error``, ``log_se_error``
        (standard error of the mean log control error), ``travel_time`` (arrived runs),
        ``log_se_time``, ``collisions``, ``se_collisions``, ``runs``, ``arrived``.
    claims : dict
        ``name -> (estimate, standard error)`` for ``period_change``, ``pid_change``,
        ``alpha_growth``, ``contacts_per_run``, ``travel_time_trend`` (NaN: not measurable).
    arrival_by_set : dict
        Table 2 set -> share of its Table 3 runs that reached the goal (a failed run
        did not).
    left_plane : int
        Distinct runs of the sweeps whose centre left the plane.
    runs, failed : int
        Distinct runs counted, and failed rows (not counted).
    """

    form: str
    cells: dict[tuple[int, int], dict[str, float]]
    claims: dict[str, tuple[float, float]]
    arrival_by_set: dict[int, float]
    left_plane: int
    runs: int
    failed: int


def distinct_runs(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """``rows`` with each run once: a Table 3 run that is also a Table 5 or alpha run (same
    seed, period, weights and PID mode) appears in each sweep's rows."""
    seen: dict[tuple[Any, ...], Mapping[str, Any]] = {}
    for r in rows:
        seen.setdefault((r["seed"], r["period"], r["alpha"], r["gamma"], r["pid"]), r)
    return list(seen.values())


def _log_mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and the standard error of the mean log (NaN when a value is <= 0 or fewer than 2)."""
    x = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    mean = float(np.mean(x))
    if x.size < 2 or np.any(x <= 0):
        return mean, math.nan
    return mean, float(np.std(np.log(x), ddof=1) / math.sqrt(x.size))


def prereg_measure(
    rows: Mapping[str, Sequence[Mapping[str, Any]]],
    form: str,
    like: PreregEstimates | None = None,
) -> PreregEstimates:
    """The quantities of the preregistered loss (:class:`PreregEstimates`).

    Parameters
    ----------
    rows : mapping
        Sweep name (``table3``, ``table5``, ``alpha``) -> its annotated rows
        (:func:`run_configs`).
    form : str
        The Eq. 10 column to score (:func:`form_key`).
    like : PreregEstimates, optional
        The same rows measured in another form: its claims that do not depend on the form
        (the alpha growth and the travel-time trend, both bootstrapped) are taken from it.
    """
    every = [r for rs in rows.values() for r in rs]
    ok_all = [r for r in every if r.get("status") == "ok"]
    t3_all = [r for r in rows.get("table3", ()) if r.get("set") is not None]
    t3 = [r for r in t3_all if r.get("status") == "ok"]
    cells: dict[tuple[int, int], dict[str, float]] = {}
    for key in sorted({(r["period"], r["set"]) for r in t3}):
        cell = [r for r in t3 if (r["period"], r["set"]) == key]
        ce, ce_se = _log_mean_se([_num(r, form) for r in cell])
        arrived = [_num(r, "travel_time") for r in cell if r.get("success")]
        tt, tt_se = _log_mean_se(arrived)
        co = np.array([_num(r, "collisions") for r in cell], dtype=float)
        cells[key] = {
            "control_error": ce,
            "log_se_error": ce_se,
            "travel_time": tt,
            "log_se_time": tt_se,
            "collisions": float(np.mean(co)),
            "se_collisions": float(np.std(co, ddof=1) / math.sqrt(co.size))
            if co.size > 1
            else math.nan,
            "runs": float(len(cell)),
            "arrived": float(len(arrived)),
        }
    claims: dict[str, tuple[float, float]] = {}
    periods = sorted({r["period"] for r in t3})
    by = {(r["period"], r["seed"], r["set"]): r for r in t3}
    units = sorted({(r["seed"], r["set"]) for r in t3})
    if len(periods) >= 2:
        p0, p1 = periods[0], periods[-1]
        pairs = [(by.get((p0, *u)), by.get((p1, *u))) for u in units]
        both = [(a, b) for a, b in pairs if a is not None and b is not None]
        claims["period_change"] = _ratio_change(
            np.array([_num(a, form) for a, _ in both]), np.array([_num(b, form) for _, b in both])
        )
        reached = [(a, b) for a, b in both if a.get("success") and b.get("success")]
        claims["travel_time_trend"] = (
            like.claims["travel_time_trend"]
            if like is not None
            else _ratio_change(
                np.array([_num(a, "travel_time") for a, _ in reached]),
                np.array([_num(b, "travel_time") for _, b in reached]),
            )
        )
    else:
        claims["period_change"] = claims["travel_time_trend"] = (math.nan, math.nan)
    t5 = [r for r in rows.get("table5", ()) if r.get("status") == "ok"]
    fixed = {r["seed"]: r for r in t5 if r["pid"] == "fixed"}
    adaptive = {r["seed"]: r for r in t5 if r["pid"] == "adaptive"}
    seeds5 = sorted(set(fixed) & set(adaptive))
    claims["pid_change"] = _ratio_change(
        np.array([_num(fixed[s], form) for s in seeds5]),
        np.array([_num(adaptive[s], form) for s in seeds5]),
    )
    al = [r for r in rows.get("alpha", ()) if r.get("status") == "ok"]
    claims["alpha_growth"] = (
        like.claims["alpha_growth"] if like is not None else (_growth_over_alpha(al))
    )
    co = np.array([_num(r, "collisions") for r in t3], dtype=float)
    claims["contacts_per_run"] = (
        (float(np.mean(co)), float(np.std(co, ddof=1) / math.sqrt(co.size)))
        if co.size > 1
        else (math.nan, math.nan)
    )
    return PreregEstimates(
        form=form,
        cells=cells,
        claims=claims,
        # A failed run (a plant fault) is a run that did not reach the goal.
        arrival_by_set={
            k: float(
                np.mean(
                    [
                        r.get("status") == "ok" and bool(r.get("success"))
                        for r in t3_all
                        if r["set"] == k
                    ]
                )
            )
            for k in sorted({r["set"] for r in t3_all})
        },
        left_plane=sum(1 for r in distinct_runs(ok_all) if r.get("left_plane")),
        runs=len(distinct_runs(ok_all)),
        failed=len(every) - len(ok_all),
    )


def _growth_over_alpha(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
    """Travel-time growth per 0.1 alpha of arrived runs (one intercept per gamma and period)."""
    arrived = [r for r in rows if r.get("success") and math.isfinite(_num(r, "travel_time"))]
    if len({r["alpha"] for r in arrived}) < 2:
        return math.nan, math.nan
    alpha = np.array([r["alpha"] for r in arrived])
    groups = [f"{r['period']}/{r['gamma']}" for r in arrived]
    return _growth_with_se(arrived, alpha, groups)


#: The preregistered loss's terms (a preregistration weighs a subset).
PREREG_TERMS = (
    "cell_control_error",
    "cell_travel_time",
    "cell_collisions",
    "period_change",
    "pid_change",
    "alpha_growth",
    "contacts_per_run",
    "travel_time_trend",
)


@dataclass(frozen=True)
class PreregTargets:
    """The paper's numbers for the preregistered loss, each with the uncertainty granted it.

    Attributes
    ----------
    table3 : PaperTargets
        Table 3 and its cell uncertainties (:meth:`PaperTargets.from_table3`).
    claims : dict
        ``name -> (paper, paper's standard error)`` for the scalar claims of
        :data:`PREREG_TERMS`.
    """

    table3: PaperTargets
    claims: dict[str, tuple[float, float]]

    @classmethod
    def from_paper(cls) -> PreregTargets:
        """From :mod:`gaavoid_cosim.core.paper_numbers` (see ``docs/fidelity.md``).

        The period change is the abstract's -29.9 % with Table 3's set-to-set standard
        error; Table 5's -18.5 % gets the gap to the abstract's -13.6 %; the alpha growth is
        the abstract's +9.54 % with Table 3's bootstrap error; contacts per run 1.36 (Table 3's
        mean) with the cells' spread over the square root of their number; the travel-time
        trend, period 5 -> 50 (-25.2 %), with its set-to-set standard error.
        """
        from gaavoid_cosim.core.paper_numbers import (
            ABSTRACT_ALPHA_GROWTH,
            ABSTRACT_PERIOD_CHANGE,
            ABSTRACT_PID_CHANGE,
            TABLE3,
            TABLE5_PID_CHANGE,
        )

        base = PaperTargets.from_table3(
            TABLE3,
            pid_change=TABLE5_PID_CHANGE,
            pid_change_se=abs(TABLE5_PID_CHANGE - ABSTRACT_PID_CHANGE),
        )
        sets = sorted(TABLE2)
        t5 = np.array([TABLE3[(5, k)][1] for k in sets])
        t50 = np.array([TABLE3[(50, k)][1] for k in sets])
        trend_se = float(np.std(t50 / t5 - 1.0, ddof=1) / math.sqrt(len(sets)))
        co = np.array([v[2] for v in TABLE3.values()])
        return cls(
            table3=base,
            claims={
                "period_change": (ABSTRACT_PERIOD_CHANGE, base.period_change_se),
                "pid_change": (TABLE5_PID_CHANGE, base.pid_change_se),
                "alpha_growth": (ABSTRACT_ALPHA_GROWTH, base.alpha_growth_se),
                "contacts_per_run": (
                    float(np.mean(co)),
                    float(np.std(co, ddof=1) / math.sqrt(co.size)),
                ),
                "travel_time_trend": (float(np.mean(t50) / np.mean(t5) - 1.0), trend_se),
            },
        )


def _z_raw(ours: float, ours_se: float, paper: float, paper_se: float) -> float:
    """Unclipped z; NaN when ``ours`` is not measurable (an own NaN error counts as 0)."""
    if not math.isfinite(ours):
        return math.nan
    se = math.hypot(ours_se if math.isfinite(ours_se) else 0.0, paper_se)
    return (ours - paper) / se


def prereg_zscores(est: PreregEstimates, targets: PreregTargets) -> dict[str, float]:
    """Each term's z-score, unclipped; a cell term is the root mean square over the cells.

    NaN for a term that cannot be measured (a cell term: when any Table 3 cell of the
    paper's cannot be; e.g. no run of the cell arrived, or its mean control error is <= 0).
    """
    t3 = targets.table3
    cells: dict[str, list[float]] = {"ce": [], "tt": [], "co": []}
    for key, (ce_p, tt_p, co_p) in sorted(t3.table3.items()):
        cell = est.cells.get(key)
        if cell is None:
            for v in cells.values():
                v.append(math.nan)
            continue
        ce = cell["control_error"]
        cells["ce"].append(
            _z_raw(math.log(ce), cell["log_se_error"], math.log(ce_p), t3.cell_log_sd_error)
            if ce > 0
            else math.nan
        )
        tt = cell["travel_time"]
        tt_se = cell["log_se_time"]
        if not math.isfinite(tt_se) and cell["arrived"] > 0:
            tt_se = t3.cell_log_sd_time / math.sqrt(cell["arrived"])
        cells["tt"].append(
            _z_raw(math.log(tt), tt_se, math.log(tt_p), t3.cell_log_sd_time)
            if math.isfinite(tt) and tt > 0
            else math.nan
        )
        cells["co"].append(
            _z_raw(cell["collisions"], cell["se_collisions"], co_p, t3.cell_sd_collisions)
        )

    def rms(z: list[float]) -> float:
        if not z or not all(math.isfinite(x) for x in z):
            return math.nan
        return math.copysign(math.sqrt(float(np.mean(np.square(z)))), float(np.mean(z)))

    out = {
        "cell_control_error": rms(cells["ce"]),
        "cell_travel_time": rms(cells["tt"]),
        "cell_collisions": rms(cells["co"]),
    }
    for name, (paper, paper_se) in targets.claims.items():
        ours, ours_se = est.claims.get(name, (math.nan, math.nan))
        out[name] = _z_raw(ours, ours_se, paper, paper_se)
    return out


@dataclass(frozen=True)
class PreregLoss:
    """The preregistered loss of one reading in one Eq. 10 form.

    Attributes
    ----------
    total : float
        Weighted mean of the measurable terms' ``z^2`` (NaN when none is measurable).
    z : dict
        Each term's z-score (NaN: not measurable).
    terms : dict
        Each term's weighted contribution ``w z^2 / sum(w)`` (NaN: not measurable); they sum
        to ``total``.
    shares : dict
        Each term's share of ``total`` (0-1; NaN: not measurable).
    unmeasured : tuple of str
        Terms that cannot be measured.
    arrival_shortfall : float
        ``max(0, target - worst set's share)``.
    left_plane : int
        Runs whose centre left the plane.
    """

    total: float
    z: dict[str, float]
    terms: dict[str, float]
    shares: dict[str, float]
    unmeasured: tuple[str, ...]
    arrival_shortfall: float
    left_plane: int
    runs: int

    def violation(self, *, left_plane: int = 0, measurable: bool = True) -> float:
        """Total constraint violation: arrival shortfall + share of runs off the plane beyond
        ``left_plane`` + unmeasured terms (when ``measurable``); 0 when every constraint holds.
        """
        exits = max(0, self.left_plane - left_plane) / max(self.runs, 1)
        missing = float(len(self.unmeasured)) if measurable else 0.0
        return self.arrival_shortfall + exits + missing


def prereg_loss(
    est: PreregEstimates,
    targets: PreregTargets,
    weights: Mapping[str, float],
    arrival_target: float = ARRIVAL_TARGET,
) -> PreregLoss:
    """The preregistered loss (``docs/fidelity.md``): no clipping, no constant for a gap.

    A term that cannot be measured is left out of the mean and named in
    ``unmeasured`` (the preregistration makes that a constraint), so it adds no
    constant; every other term enters as its unclipped ``z^2``, and its share of the
    total is returned so that a dominating term is seen.

    Parameters
    ----------
    est : PreregEstimates
    targets : PreregTargets
    weights : mapping
        Term -> weight (> 0); the terms of the loss.
    arrival_target : float
        Least share of each set's runs that reach the goal.
    """
    bad = [k for k in weights if k not in PREREG_TERMS]
    if bad:
        raise ValueError(f"prereg_loss: unknown terms {bad} (known: {', '.join(PREREG_TERMS)})")
    z = prereg_zscores(est, targets)
    z = {k: z[k] for k in weights}
    measured = {k: w for k, w in weights.items() if math.isfinite(z[k])}
    wsum = sum(measured.values())
    terms = {k: (weights[k] * z[k] ** 2 / wsum if k in measured else math.nan) for k in weights}
    total = float(sum(terms[k] for k in measured)) if measured else math.nan
    shares = {k: (terms[k] / total if k in measured and total > 0 else math.nan) for k in weights}
    shares_ok = [v for v in est.arrival_by_set.values() if math.isfinite(v)]
    shortfall = max(0.0, arrival_target - min(shares_ok)) if shares_ok else 1.0
    return PreregLoss(
        total=total,
        z=z,
        terms=terms,
        shares=shares,
        unmeasured=tuple(k for k in weights if k not in measured),
        arrival_shortfall=shortfall,
        left_plane=est.left_plane,
        runs=est.runs,
    )
