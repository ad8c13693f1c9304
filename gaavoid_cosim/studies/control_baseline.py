"""The control study's comparisons without confounds: fixed-gain arms and a robust fixed PID.

The three-way comparison (Table 4, the MIT rule, the projected law) mixes two
things: where each law's gains start and end, and whether they move. This
module separates them with fixed-gain arms on the same seeds:

* ``projected start``: fixed at the projected law's starting gains (the
  projection of Table 4 onto its gain set, ``(20, 0.8, 1)`` by default);
* ``MIT finals`` and ``projected finals``: fixed at the median over the seeds
  of each law's last-frame gains;
* ``robust fixed PID``: the baseline, a fixed-structure PID tuned over the
  plant box (:func:`tune_robust_pid`).

Every comparison is paired by seed (same scenario, seed and set-point period),
with a 95 % Student-t interval of the mean paired difference (:func:`paired_interval`).
The co-simulations are seeded and deterministic, so the numbers do not depend on
the machine's load or on the number of worker processes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import robust
from gaavoid_cosim.controllers.adaptation import GainSet

__all__ = [
    "ARM_METRICS",
    "BaselineComparison",
    "PairedInterval",
    "RobustPid",
    "paired_interval",
    "tune_robust_pid",
    "verdict_of",
]

#: The metrics of the arms' comparison: key of a run's metrics, unit, what it is.
ARM_METRICS: tuple[tuple[str, str, str], ...] = (
    ("charge_rmse", "m/s", "RMSE with the PID in charge"),
    ("travel_time", "s", "travel time to the goal (runs that reach it)"),
    ("contacts", "", "contact onsets, obstacles and walls"),
)


@dataclass(frozen=True)
class PairedInterval:
    """Mean paired difference ``b - a`` over seeds with a 95 % Student-t interval.

    Attributes
    ----------
    pairs : int
        Seeds where both values are finite.
    a_mean, b_mean : float
        Means of each side over those seeds (units of the metric).
    mean_difference : float
        Mean of ``b - a``.
    low, high : float
        95 % interval of the mean difference (Student t, ``pairs - 1`` degrees
        of freedom); NaN with fewer than two pairs. Equal to the mean when every
        difference is the same.
    """

    pairs: int
    a_mean: float
    b_mean: float
    mean_difference: float
    low: float
    high: float

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready fields."""
        return {
            "pairs": self.pairs,
            "a_mean": self.a_mean,
            "b_mean": self.b_mean,
            "mean_difference": self.mean_difference,
            "low": self.low,
            "high": self.high,
        }


def paired_interval(a: Sequence[float], b: Sequence[float]) -> PairedInterval:
    """The 95 % interval of the mean of ``b - a``, paired by position (seed).

    Parameters
    ----------
    a, b : sequence of float
        One value per seed, same order; pairs with a non-finite side are dropped.

    Returns
    -------
    PairedInterval
    """
    from scipy.stats import t as student_t

    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired_interval: {x.size} values against {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(x.size)
    if n == 0:
        return PairedInterval(0, math.nan, math.nan, math.nan, math.nan, math.nan)
    d = y - x
    mean = float(np.mean(d))
    if n < 2:
        low = high = math.nan
    else:
        half = float(student_t.ppf(0.975, n - 1) * np.std(d, ddof=1) / math.sqrt(n))
        low, high = mean - half, mean + half
    return PairedInterval(n, float(np.mean(x)), float(np.mean(y)), mean, low, high)


def verdict_of(interval: PairedInterval) -> str:
    """``"lower"``, ``"higher"`` or ``"not resolved"``: where the interval of ``b - a`` lies."""
    if interval.pairs < 2 or not (math.isfinite(interval.low) and math.isfinite(interval.high)):
        return "not resolved"
    if interval.high < 0:
        return "lower"
    if interval.low > 0:
        return "higher"
    return "not resolved"


@dataclass(frozen=True)
class RobustPid:
    """The baseline's tuning: a fixed PID over the plant box.

    Attributes
    ----------
    gains : tuple of float
        ``(K_p, K_i, K_d)`` chosen (N.m per m/s, N.m per m, N.m.s per m/s).
    ms : float
        Worst Ms of ``gains`` over the plant box (``n_theta`` 1200, peaks refined).
    ms_minimum : float
        The smallest worst Ms found (the optimiser's answer, same evaluation).
    ms_minimum_gains : tuple of float
        Where it was found.
    tolerance : float
        Relative slack on the minimum within which the largest ``K_i`` is taken.
    bounds : tuple of tuple of float
        ``(low, high)`` of each gain: the adaptation's gain set.
    evaluations : int
        Worst-Ms evaluations over the box spent by the search.
    grid : int
        Grid points per gain of the search's start.
    """

    gains: tuple[float, float, float]
    ms: float
    ms_minimum: float
    ms_minimum_gains: tuple[float, float, float]
    tolerance: float
    bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    evaluations: int
    grid: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "gains": list(self.gains),
            "ms": self.ms,
            "ms_minimum": self.ms_minimum,
            "ms_minimum_gains": list(self.ms_minimum_gains),
            "tolerance": self.tolerance,
            "bounds": [list(b) for b in self.bounds],
            "evaluations": self.evaluations,
            "grid": self.grid,
        }


def tune_robust_pid(
    gain_set: GainSet,
    box: robust.UncertaintyBox = robust.PLANT_BOX,
    *,
    grid: int = 5,
    tolerance: float = 0.01,
    n_theta: int = 300,
) -> RobustPid:
    """A fixed PID with the smallest worst-case Ms over the plant box, inside ``gain_set``.

    Worst Ms over the box is nearly flat in ``K_i`` here (the integral acts
    below the loop's crossover), so its minimum alone would pick the weakest
    integral action the bounds allow. The rule is therefore: minimise the worst
    Ms (a ``grid^3`` grid, then a bounded Nelder-Mead from its best point), then
    at that ``(K_p, K_d)`` take the largest ``K_i`` whose worst Ms stays within
    ``tolerance`` of the minimum (bisection on ``K_i``; the integral gain is
    the load-disturbance rejection of MIGO-style tuning).

    Parameters
    ----------
    gain_set : GainSet
        Bounds of the search (the adaptation's gain set) and the timing.
    box : UncertaintyBox
        Plant box at the gain set's timing.
    grid : int
        Grid points per gain of the start (>= 2).
    tolerance : float
        Relative slack on the minimum worst Ms for the ``K_i`` step (>= 0).
    n_theta : int
        Frequency grid of the search; the answer is re-evaluated on 1200.

    Returns
    -------
    RobustPid
        Measured on the box's grid of plant points: nothing is bounded between them.
    """
    from scipy.optimize import minimize

    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise ValueError(f"tune_robust_pid: grid must be an integer >= 2, got {grid!r}")
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tune_robust_pid: tolerance must be >= 0, got {tolerance!r}")
    pts = robust.plant_points(box)
    bounds = (tuple(gain_set.kp), tuple(gain_set.ki), tuple(gain_set.kd))
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    calls = 0

    def worst(g: Sequence[float], nt: int = n_theta) -> float:
        nonlocal calls
        calls += 1
        x = np.clip(np.asarray(g, dtype=float), lo, hi)
        return robust.robust_margins((x[0], x[1], x[2]), pts, n_theta=nt).ms_max

    axes = [np.linspace(a, b, grid) for a, b in zip(lo, hi, strict=True)]
    cands = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    values = np.array([worst(g) for g in cands])
    start = cands[int(np.argmin(values))]
    scale = np.where(hi > lo, hi - lo, 1.0)

    def objective(z: np.ndarray) -> float:
        return worst(lo + z * scale)

    x0: np.ndarray = (start - lo) / scale
    res = minimize(
        objective,
        x0,
        method="Nelder-Mead",
        bounds=((0.0, 1.0), (0.0, 1.0), (0.0, 1.0)),
        options={"xatol": 1e-3, "fatol": 1e-5, "maxfev": 200},
    )
    best = np.clip(lo + np.asarray(res.x) * scale, lo, hi)
    if worst(best) > float(np.min(values)):
        best = start
    ms_min = worst(best, 1200)
    limit = ms_min * (1.0 + tolerance)
    # the largest Ki at the optimum's (Kp, Kd) whose worst Ms stays within the slack
    ki_lo, ki_hi = float(best[1]), float(hi[1])
    if worst((best[0], ki_hi, best[2]), 1200) <= limit:
        ki = ki_hi
    else:
        for _ in range(20):
            mid = 0.5 * (ki_lo + ki_hi)
            if worst((best[0], mid, best[2]), 1200) <= limit:
                ki_lo = mid
            else:
                ki_hi = mid
        ki = ki_lo
    gains = (float(best[0]), float(ki), float(best[2]))
    return RobustPid(
        gains=gains,
        ms=worst(gains, 1200),
        ms_minimum=ms_min,
        ms_minimum_gains=(float(best[0]), float(best[1]), float(best[2])),
        tolerance=float(tolerance),
        bounds=(
            (float(lo[0]), float(hi[0])),
            (float(lo[1]), float(hi[1])),
            (float(lo[2]), float(hi[2])),
        ),
        evaluations=calls,
        grid=grid,
    )


@dataclass(frozen=True)
class BaselineComparison:
    """Fixed-gain arms beside the adaptive laws, paired by seed.

    Attributes
    ----------
    seeds : tuple of int
        The seeds every arm ran (the block of the report's comparison).
    tuning : RobustPid
        How the baseline's gains were found.
    arms : dict
        ``name -> {"gains": [kp, ki, kd] or None, "kind": "fixed" | "adaptive",
        "per_seed": [{metric: value}]}`` for every arm (the adaptive laws and
        Table 4 included, from the report's own runs).
    intervals : dict
        ``"law vs arm" -> {metric: PairedInterval}``: ``b`` is the law, ``a``
        the fixed arm; a negative difference is the law lower.
    verdict : dict
        ``"law vs arm" -> {metric: "lower" | "higher" | "not resolved"}``.
    ms : dict
        ``arm -> worst Ms over the plant box`` of each fixed arm (measured on
        the box's grid).
    """

    seeds: tuple[int, ...]
    tuning: RobustPid
    arms: dict[str, dict[str, Any]]
    intervals: dict[str, dict[str, PairedInterval]]
    verdict: dict[str, dict[str, str]]
    ms: dict[str, float] = field(default_factory=dict)

    def numbers(self) -> dict[str, Any]:
        """JSON-ready numbers."""
        return {
            "seeds": list(self.seeds),
            "tuning": self.tuning.as_dict(),
            "arms": self.arms,
            "intervals": {
                k: {m: iv.as_dict() for m, iv in v.items()} for k, v in self.intervals.items()
            },
            "verdict": self.verdict,
            "ms": self.ms,
        }


def arm_row(metrics: dict[str, Any]) -> dict[str, float]:
    """The compared metrics of one run (travel time NaN when the goal was not reached)."""
    success = bool(metrics.get("success"))
    travel = float(metrics.get("travel_time", math.nan)) if success else math.nan
    contacts = float(metrics.get("collisions", 0) or 0) + float(
        metrics.get("wall_contacts", 0) or 0
    )
    return {
        "charge_rmse": float(metrics.get("charge_rmse", math.nan)),
        "travel_time": travel,
        "contacts": contacts,
    }


def compare_arms(
    seeds: Sequence[int],
    tuning: RobustPid,
    arms: dict[str, dict[str, Any]],
    laws: Sequence[str],
    fixed_arms: Sequence[str],
    ms: dict[str, float],
) -> BaselineComparison:
    """Paired intervals and verdicts of every law against every fixed arm.

    Parameters
    ----------
    seeds : sequence of int
    tuning : RobustPid
    arms : dict
        ``name -> {"gains", "kind", "per_seed": [arm_row(...)]}``, rows in ``seeds`` order.
    laws, fixed_arms : sequence of str
        Names in ``arms`` of the adaptive laws and of the fixed arms.
    ms : dict
        Worst plant-box Ms of each fixed arm.
    """
    intervals: dict[str, dict[str, PairedInterval]] = {}
    verdict: dict[str, dict[str, str]] = {}
    for law in laws:
        for arm in fixed_arms:
            key = f"{law} vs {arm}"
            intervals[key] = {}
            verdict[key] = {}
            for metric, _unit, _what in ARM_METRICS:
                a = [r[metric] for r in arms[arm]["per_seed"]]
                b = [r[metric] for r in arms[law]["per_seed"]]
                iv = paired_interval(a, b)
                intervals[key][metric] = iv
                verdict[key][metric] = verdict_of(iv)
    return BaselineComparison(
        seeds=tuple(int(s) for s in seeds),
        tuning=tuning,
        arms=arms,
        intervals=intervals,
        verdict=verdict,
        ms=dict(ms),
    )
