"""Statistics of the paper's study: cells, paired relative changes, the alpha fit, verdicts.

- A **cell** (e.g. one period x weight set) is summarised by the mean, the sample standard
  deviation (``ddof = 1``) and a 95 % confidence interval of the mean from Student's t
  (``scipy.stats.t``, ``n - 1`` degrees of freedom); with ``n = 1`` only the mean is known.
- **Relative changes** are ratios of means minus one over *paired* units, with a 95 % BCa
  bootstrap interval over those units (``scipy.stats.bootstrap``, :data:`N_RESAMPLES`
  resamples, seeded by :data:`BOOTSTRAP_SEED`: the same results give the same numbers).
- **Travel time vs alpha**: least squares of ``log(travel time)`` on alpha (with one intercept
  per group of the other settings), as the growth per 0.1 alpha, ``exp(0.1 b) - 1``; its
  interval is a BCa bootstrap over seeds (a seed's runs are resampled together).
- **Verdicts** (:func:`judge`): *reproduced* when the interval excludes 0 on the paper's side
  and contains the paper's value; *direction reproduced, size differs* when it excludes 0 on
  the paper's side but not the paper's value; *not reproduced: no clear effect* when it
  contains 0; *contradicted* when it excludes 0 on the other side; *inconclusive* without an
  interval (too few units).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaavoid_cosim.core.paper_numbers import TABLE2, TABLE3

__all__ = [
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "N_RESAMPLES",
    "CellStats",
    "Effect",
    "Verdict",
    "alpha_growth",
    "cell_stats",
    "judge",
    "paired_difference",
    "paper_alpha_growth",
    "relative_change",
    "set_label",
    "set_number",
]

#: Level of every confidence interval.
CONFIDENCE = 0.95
#: Resamples of each bootstrap interval.
N_RESAMPLES = 9999
#: Seed of the bootstrap resampling (the numbers are a function of the results alone).
BOOTSTRAP_SEED = 20240101


def set_label(alpha: float, beta: float, gamma: float) -> str:
    """``"Set 3"`` for a Table 2 weight set, else ``"α 0.4 β 0.6 γ 0"``."""
    k = set_number(alpha, beta, gamma)
    return f"Set {k}" if k is not None else f"α {alpha:g} β {beta:g} γ {gamma:g}"


def set_number(alpha: float, beta: float, gamma: float) -> int | None:
    """The Table 2 set of these weights, or None."""
    for k, w in TABLE2.items():
        if np.allclose(w, (alpha, beta, gamma), atol=1e-9):
            return k
    return None


@dataclass(frozen=True)
class CellStats:
    """Mean, spread and 95 % t-interval of one cell.

    Attributes
    ----------
    n : int
        Finite values.
    mean, std : float
        Sample mean and standard deviation (``ddof = 1``; NaN for ``n < 2``).
    low, high : float
        Confidence interval of the mean (NaN for ``n < 2``).
    """

    n: int
    mean: float
    std: float
    low: float
    high: float

    def text(self, digits: int = 3) -> str:
        """``"0.123 ± 0.010 [0.110, 0.136]"`` (``"n/a"`` without values)."""
        if self.n == 0:
            return "n/a"
        if self.n == 1:
            return f"{self.mean:.{digits}f} (n=1)"
        return (
            f"{self.mean:.{digits}f} ± {self.std:.{digits}f} "
            f"[{self.low:.{digits}f}, {self.high:.{digits}f}]"
        )


def cell_stats(values: Sequence[float] | np.ndarray, confidence: float = CONFIDENCE) -> CellStats:
    """Summarise the finite values of one cell (NaN/None are dropped).

    Parameters
    ----------
    values : sequence of float
        One number per run.
    confidence : float
        Level of the t-interval of the mean, in (0, 1).
    """
    from scipy import stats

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    x = np.array([np.nan if v is None else v for v in values], dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return CellStats(0, math.nan, math.nan, math.nan, math.nan)
    mean = float(np.mean(x))
    if n == 1:
        return CellStats(1, mean, math.nan, math.nan, math.nan)
    std = float(np.std(x, ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * std / math.sqrt(n)
    return CellStats(n, mean, std, mean - half, mean + half)


@dataclass(frozen=True)
class Effect:
    """A measured effect with its interval.

    Attributes
    ----------
    estimate : float
        Relative change (0.1 = +10 %) or growth per 0.1 alpha.
    low, high : float
        95 % interval (NaN when there are too few units).
    units : int
        Independent units the interval is over (pairs or seeds).
    method : str
        How the interval was made.
    """

    estimate: float
    low: float
    high: float
    units: int
    method: str

    def text(self) -> str:
        """``"-12.3 % [-20.1, -4.0] %"``."""
        if not math.isfinite(self.estimate):
            return "n/a"
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return f"{100 * self.estimate:+.1f} % (no interval: {self.method})"
        return f"{100 * self.estimate:+.1f} % [{100 * self.low:+.1f}, {100 * self.high:+.1f}] %"


def _bootstrap(
    data: tuple[np.ndarray, ...], statistic: Callable, *, paired: bool, vectorized: bool
):
    """BCa interval; percentile when BCa is degenerate; (nan, nan) when both fail."""
    from scipy import stats

    n_resamples = N_RESAMPLES  # read at call time, so it can be lowered (tests)
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = stats.bootstrap(
                    data,
                    statistic,
                    paired=paired,
                    vectorized=vectorized,
                    n_resamples=n_resamples,
                    confidence_level=CONFIDENCE,
                    method=method,
                    random_state=np.random.default_rng(BOOTSTRAP_SEED),
                )
            except (ValueError, FloatingPointError, ZeroDivisionError):
                continue
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(low) and math.isfinite(high):
            return low, high, method
    return math.nan, math.nan, "none"


def relative_change(
    before: Sequence[float] | np.ndarray, after: Sequence[float] | np.ndarray
) -> Effect:
    """``mean(after) / mean(before) - 1`` over paired units, with a bootstrap interval.

    Pairs with a non-finite member are dropped.
    """
    b = np.asarray(before, dtype=float)
    a = np.asarray(after, dtype=float)
    if b.shape != a.shape:
        raise ValueError(f"paired samples need equal shapes, got {b.shape} and {a.shape}")
    keep = np.isfinite(b) & np.isfinite(a)
    b, a = b[keep], a[keep]
    n = int(b.size)
    if n == 0 or np.mean(b) == 0:
        return Effect(math.nan, math.nan, math.nan, n, "no pairs")
    estimate = float(np.mean(a) / np.mean(b) - 1.0)
    if n < 3:
        return Effect(estimate, math.nan, math.nan, n, "too few pairs for an interval")

    def stat(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(y, axis=axis) / np.mean(x, axis=axis) - 1.0

    low, high, method = _bootstrap((b, a), stat, paired=True, vectorized=True)
    if method == "none":
        return Effect(estimate, low, high, n, f"bootstrap degenerate over {n} pairs")
    return Effect(estimate, low, high, n, f"{method} bootstrap over {n} pairs")


def paired_difference(
    before: Sequence[float] | np.ndarray, after: Sequence[float] | np.ndarray
) -> CellStats:
    """Mean of ``after - before`` over pairs with a t-interval (pairs with a NaN are dropped)."""
    b = np.asarray(before, dtype=float)
    a = np.asarray(after, dtype=float)
    return cell_stats(a - b)


def _log_slope(alpha: np.ndarray, log_t: np.ndarray, groups: np.ndarray) -> float:
    """Slope of ``log_t`` on ``alpha`` with one intercept per group."""
    labels = np.unique(groups)
    columns = [alpha] + [(groups == g).astype(float) for g in labels]
    design = np.column_stack(columns)
    if np.linalg.matrix_rank(design) < design.shape[1]:
        return math.nan
    coef = np.linalg.lstsq(design, log_t, rcond=None)[0]
    return float(coef[0])


def alpha_growth(
    alpha: Sequence[float] | np.ndarray,
    travel_time: Sequence[float] | np.ndarray,
    seeds: Sequence[int] | np.ndarray | None = None,
    groups: Sequence[Any] | None = None,
    per: float = 0.1,
) -> Effect:
    """Growth of travel time per ``per`` of alpha from a log-linear fit.

    Parameters
    ----------
    alpha : sequence of float
        Alpha of each run.
    travel_time : sequence of float
        Travel time of each run, s (NaN: did not arrive; left out).
    seeds : sequence of int, optional
        Seed of each run; the interval resamples seeds (clusters).  Without
        seeds there is no interval.
    groups : sequence, optional
        Other settings of each run (e.g. period and gamma); each group gets its own intercept.
    per : float
        Step of alpha the growth is given for.

    Returns
    -------
    Effect
        ``exp(per * slope) - 1``.
    """
    a = np.asarray(alpha, dtype=float)
    t = np.asarray(travel_time, dtype=float)
    g = np.zeros(a.size) if groups is None else np.asarray([str(x) for x in groups])
    keep = np.isfinite(a) & np.isfinite(t) & (t > 0)
    if seeds is not None:
        s = np.asarray(seeds)
        s = s[keep]
    a, t, g = a[keep], np.log(t[keep]), g[keep]
    if a.size < 2:
        return Effect(math.nan, math.nan, math.nan, 0, "too few arrivals")
    slope = _log_slope(a, t, g)
    estimate = math.exp(per * slope) - 1.0 if math.isfinite(slope) else math.nan
    if seeds is None:
        return Effect(estimate, math.nan, math.nan, 1, "no seeds given")
    unique = np.unique(s)
    if unique.size < 3 or not math.isfinite(estimate):
        return Effect(estimate, math.nan, math.nan, int(unique.size), "too few seeds")
    rows_of = {seed: np.flatnonzero(s == seed) for seed in unique}

    def stat(sample: np.ndarray) -> float:
        idx = np.concatenate([rows_of[x] for x in sample])
        b = _log_slope(a[idx], t[idx], g[idx])
        return math.exp(per * b) - 1.0 if math.isfinite(b) else math.nan

    low, high, method = _bootstrap((unique,), stat, paired=False, vectorized=False)
    method = (
        f"bootstrap degenerate over {unique.size} seeds"
        if method == "none"
        else f"{method} bootstrap over {unique.size} seeds"
    )
    return Effect(estimate, low, high, int(unique.size), method)


def paper_alpha_growth(per: float = 0.1) -> float:
    """The estimator of :func:`alpha_growth` applied to the paper's Table 3 travel times.

    One intercept per (period, gamma) group: the slope is measured within the
    sets 1-3 (gamma 0) and within the sets 4-6 (gamma 0.15) of each period.
    """
    alpha, tt, groups = [], [], []
    for (period, k), (_, travel, _) in TABLE3.items():
        alpha.append(TABLE2[k][0])
        tt.append(travel)
        groups.append(f"{period}/{TABLE2[k][2]}")
    return alpha_growth(alpha, tt, groups=groups, per=per).estimate


# ----------------------------------------------------------------------------- verdicts


@dataclass(frozen=True)
class Verdict:
    """One claim of the paper against our measurement.

    Attributes
    ----------
    claim : str
        The claim, as the paper makes it.
    paper_value : float
        The paper's size of the effect (relative).
    measured : Effect
        Ours.
    outcome : str
        See :func:`judge`.
    explanation : str
        Why ours differs (or what supports it).
    """

    claim: str
    paper_value: float
    measured: Effect
    outcome: str
    explanation: str = ""

    def line(self) -> str:
        """One line: claim, outcome, sizes."""
        return (
            f"{self.claim}: {self.outcome} (ours {self.measured.text()}, "
            f"paper {100 * self.paper_value:+.1f} %)"
        )


def judge(effect: Effect, paper_value: float) -> str:
    """The outcome of a claim whose size is ``paper_value`` (its sign is the direction)."""
    if not math.isfinite(effect.estimate):
        return "not measured"
    if not (math.isfinite(effect.low) and math.isfinite(effect.high)):
        return "inconclusive (too few runs for an interval)"
    if effect.low <= 0.0 <= effect.high:
        return "not reproduced: no clear effect"
    if math.copysign(1.0, effect.estimate) != math.copysign(1.0, paper_value):
        return "contradicted"
    if effect.low <= paper_value <= effect.high:
        return "reproduced"
    return "direction reproduced, size differs"
