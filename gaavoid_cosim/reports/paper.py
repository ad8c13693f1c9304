"""The paper's tables and claims, re-measured from sweep results, as one HTML + Markdown report.

Inputs are the results directories of the named sweeps (:mod:`gaavoid_cosim.experiments.sweep`):
``RESULTS/table3``, ``RESULTS/table5`` and ``RESULTS/alpha``; a missing one leaves its
section saying how to produce it.

Statistics
----------
- A **cell** (e.g. one period x weight set) is summarised by the mean, the sample standard
  deviation (``ddof = 1``) and a 95 % confidence interval of the mean from Student's t
  (``scipy.stats.t``, ``n - 1`` degrees of freedom); with ``n = 1`` only the mean is shown.
  Control error and collisions average every run that finished without error; travel time
  averages the runs that reached the goal (their count is shown).
- **Relative changes** (control error from the smallest to the largest period; adaptive vs
  fixed PID) are ratios of means minus one over *paired* units (the same seed, and weight set,
  under both conditions), with a 95 % BCa bootstrap interval over those units
  (``scipy.stats.bootstrap``, 9999 resamples, seeded: the same results give the same report).
- **Travel time vs alpha**: least squares of ``log(travel time)`` on alpha (with one intercept
  per group of the other settings), reported as the growth per 0.1 alpha,
  ``exp(0.1 b) - 1``; its interval is a BCa bootstrap over seeds (a seed's runs are resampled
  together).  Runs that time out have no travel time and are left out; the success rate per
  alpha is shown beside.
- **Verdicts**: *reproduced* when the interval excludes 0 on the paper's side and contains the
  paper's value; *direction reproduced, size differs* when it excludes 0 on the paper's side but
  not the paper's value; *not reproduced: no clear effect* when it contains 0; *contradicted*
  when it excludes 0 on the other side; *inconclusive* without an interval (too few units).
"""

from __future__ import annotations

import functools
import io
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.experiments.executor import progress_bar
from gaavoid_cosim.experiments.sweep import ResultsFileError, SweepResults, read_results
from gaavoid_cosim.reports.document import ReportDocument

__all__ = [
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE5",
    "CellStats",
    "Effect",
    "PaperReport",
    "Verdict",
    "alpha_growth",
    "build_paper_report",
    "cell_stats",
    "judge",
    "paired_difference",
    "paper_alpha_growth",
    "relative_change",
    "set_label",
]

DEFAULT_RESULTS = Path("runs") / "sweeps"
DEFAULT_OUT = Path("analysis") / "reports" / "paper"
CONFIDENCE = 0.95
N_RESAMPLES = 9999
#: Seed of the bootstrap resampling (the report is a function of the results alone).
BOOTSTRAP_SEED = 20240101

# ----------------------------------------------------------------------------- the paper

#: Table 2: weight set -> (alpha, beta, gamma).
PAPER_TABLE2: dict[int, tuple[float, float, float]] = {
    1: (0.3, 0.7, 0.0),
    2: (0.5, 0.5, 0.0),
    3: (0.7, 0.3, 0.0),
    4: (0.225, 0.625, 0.15),
    5: (0.425, 0.425, 0.15),
    6: (0.625, 0.225, 0.15),
}

#: Table 3: (period, set) -> (control error, travel time s, collisions), means of 5 runs.
PAPER_TABLE3: dict[tuple[int, int], tuple[float, float, float]] = {
    (5, 1): (0.162112, 14.9577, 2.0),
    (5, 2): (0.190858, 16.06577, 2.6),
    (5, 3): (0.147255, 17.25478, 1.4),
    (5, 4): (0.140882, 16.23653, 1.8),
    (5, 5): (0.17074, 17.97266, 1.2),
    (5, 6): (0.179045, 22.78789, 1.2),
    (10, 1): (0.157811, 10.98864, 0.4),
    (10, 2): (0.129879, 13.92514, 0.6),
    (10, 3): (0.148420, 15.76225, 2.2),
    (10, 4): (0.17398, 15.3909, 1.6),
    (10, 5): (0.111902, 16.31062, 0.8),
    (10, 6): (0.210888, 20.81502, 2.6),
    (15, 1): (0.143786, 9.6153, 0.2),
    (15, 2): (0.132887, 10.83767, 0.6),
    (15, 3): (0.148263, 15.18906, 1.8),
    (15, 4): (0.192443, 14.17479, 0.6),
    (15, 5): (0.134359, 15.85427, 1.0),
    (15, 6): (0.127579, 18.11844, 0.8),
    (30, 1): (0.141737, 8.943877, 0.4),
    (30, 2): (0.169434, 10.29256, 1.4),
    (30, 3): (0.110606, 13.36603, 2.2),
    (30, 4): (0.134479, 13.94875, 1.0),
    (30, 5): (0.110192, 15.07059, 2.0),
    (30, 6): (0.117533, 19.04097, 2.0),
    (50, 1): (0.116489, 8.960921, 0.4),
    (50, 2): (0.128591, 10.31191, 0.2),
    (50, 3): (0.110706, 14.24613, 3.2),
    (50, 4): (0.117635, 12.34133, 0.8),
    (50, 5): (0.13614, 15.19542, 2.6),
    (50, 6): (0.08479, 17.69625, 1.2),
}

#: Table 5: control error with the fixed Table-4 gains and with the self-tuning PID.
PAPER_TABLE5: dict[str, float] = {"fixed": 0.35569, "adaptive": 0.29003}

#: The abstract's numbers.
PAPER_PERIOD_CHANGE = -0.299  # control error, period 5 -> 50
PAPER_ALPHA_GROWTH = 0.0954  # travel time per 0.1 alpha
PAPER_PID_CHANGE_ABSTRACT = -0.136  # adaptive vs fixed, as the abstract states it
PAPER_PID_CHANGE_TABLE5 = PAPER_TABLE5["adaptive"] / PAPER_TABLE5["fixed"] - 1.0  # -18.5 %


def set_label(alpha: float, beta: float, gamma: float) -> str:
    """``"Set 3"`` for a Table 2 weight set, else ``"α 0.4 β 0.6 γ 0"``."""
    for k, w in PAPER_TABLE2.items():
        if np.allclose(w, (alpha, beta, gamma), atol=1e-9):
            return f"Set {k}"
    return f"α {alpha:g} β {beta:g} γ {gamma:g}"


def _set_number(row: dict[str, Any]) -> int | None:
    for k, w in PAPER_TABLE2.items():
        if np.allclose(w, (row["alpha"], row["beta"], row["gamma"]), atol=1e-9):
            return k
    return None


# ----------------------------------------------------------------------------- statistics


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
    for (period, k), (_, travel, _) in PAPER_TABLE3.items():
        alpha.append(PAPER_TABLE2[k][0])
        tt.append(travel)
        groups.append(f"{period}/{PAPER_TABLE2[k][2]}")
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


# ----------------------------------------------------------------------------- document


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]

# ----------------------------------------------------------------------------- sections


def _ok_rows(results: SweepResults) -> list[dict[str, Any]]:
    return results.ok()


def _values(rows: Sequence[dict[str, Any]], name: str) -> np.ndarray:
    return np.array([np.nan if r[name] is None else float(r[name]) for r in rows], dtype=float)


def _weights_key(row: dict[str, Any]) -> tuple[float, float, float]:
    return (row["alpha"], row["beta"], row["gamma"])


def _provenance(doc: ReportDocument, label: str, results: SweepResults) -> None:
    failed = results.failed()
    seeds = sorted({r["seed"] for r in results.rows})
    text = (
        f"{label}: sweep `{results.spec.name}`, {len(results)} of {len(results.spec)} runs "
        f"recorded, {len(failed)} failed; seeds {seeds[0]}–{seeds[-1]} ({len(seeds)})."
        if seeds
        else f"{label}: sweep `{results.spec.name}` has no recorded runs."
    )
    ok = results.ok()
    if ok:
        arrived = sum(1 for r in ok if r["success"])
        text += (
            f" {arrived} of the {len(ok)} runs that finished reached the goal before the "
            "time limit."
        )
        walls = sum(1 for r in ok if r.get("wall_contacts"))
        exits = sum(1 for r in ok if r.get("left_plane"))
        text += (
            f" Walls: {walls} of them touched a wall of the plane "
            f"({sum(int(r.get('wall_contacts') or 0) for r in ok)} wall contact onsets, not "
            f"counted as collisions) and {exits} left the plane (each a failure, ended there)."
        )
    if failed:
        text += " First failure: " + str(failed[0]["error"])
    doc.p(text)


def _table3_section(doc: ReportDocument, results: SweepResults | None) -> Verdict | None:
    claim = "Control error falls with the period (paper: −29.9 % from period 5 to 50)"
    doc.h(2, "Table 3: period × weight set")
    if results is None:
        doc.p("Not run yet: `gaavoid sweep table3`, then `gaavoid report paper` again.")
        return None
    _provenance(doc, "Data", results)
    rows = _ok_rows(results)
    periods = sorted({r["period"] for r in rows})
    sets = sorted({_weights_key(r) for r in rows}, key=lambda w: (w[2], w[0]))
    if not periods:
        doc.p("No run finished without error.")
        return Verdict(
            claim, PAPER_PERIOD_CHANGE, Effect(math.nan, math.nan, math.nan, 0, ""), "not measured"
        )

    cells: dict[tuple[int, tuple], list[dict]] = {}
    for r in rows:
        cells.setdefault((r["period"], _weights_key(r)), []).append(r)

    table = []
    for p in periods:
        for w in sets:
            cell = cells.get((p, w), [])
            k = _set_number(cell[0]) if cell else None
            paper = PAPER_TABLE3.get((p, k)) if k else None
            ce = cell_stats(_values(cell, "control_error_paper"))
            tt = cell_stats(_values(cell, "travel_time"))
            col = cell_stats(_values(cell, "collisions"))
            arrived = sum(1 for r in cell if r["success"])
            walls = sum(int(r.get("wall_contacts") or 0) for r in cell)
            exits = sum(1 for r in cell if r.get("left_plane"))
            table.append(
                [
                    str(p),
                    set_label(*w),
                    ce.text(3),
                    f"{paper[0]:.3f}" if paper else "–",
                    f"{tt.text(2)} ({arrived}/{len(cell)})",
                    f"{paper[1]:.2f}" if paper else "–",
                    col.text(2),
                    f"{paper[2]:.1f}" if paper else "–",
                    f"{walls} / {exits}",
                ]
            )
    doc.p(
        "Each cell: mean ± standard deviation [95 % t-interval of the mean] over the seeds. "
        "Control error is the paper's Eq. 10 ratio (fraction of the previous frame's speed "
        "error left one frame later, frames with |e| < 0.05 m/s skipped). Travel time over the "
        "runs that reached the goal (arrived/runs); collisions are contact onsets with obstacles. "
        "Walls: wall contact onsets summed over the cell's runs / runs whose centre left the "
        "plane (a failure; the paper reports neither). The paper's values are means of 5 runs, "
        "without spread."
    )
    doc.table(
        [
            "Period",
            "Set",
            "Control error (ours)",
            "paper",
            "Travel time s (ours, arrived/runs)",
            "paper",
            "Collisions (ours)",
            "paper",
            "Walls: contacts / exits",
        ],
        table,
    )

    # Figure: control error vs period per set, ours and the paper's.
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    ax_ours, ax_paper = fig.subplots(1, 2)
    for i, w in enumerate(sets):
        color = _COLORS[i % len(_COLORS)]
        st = [cell_stats(_values(cells.get((p, w), []), "control_error_paper")) for p in periods]
        mean = np.array([s.mean for s in st])
        low = np.array([s.low for s in st])
        high = np.array([s.high for s in st])
        label = set_label(*w)
        ax_ours.plot(periods, mean, "o-", color=color, label=label)
        if np.all(np.isfinite(low)):
            ax_ours.fill_between(periods, low, high, color=color, alpha=0.12)
        k = next((k for k, pw in PAPER_TABLE2.items() if np.allclose(pw, w)), None)
        if k is not None:
            pp = sorted(p for (p, kk) in PAPER_TABLE3 if kk == k)
            ax_paper.plot(
                pp, [PAPER_TABLE3[(p, k)][0] for p in pp], "s--", color=color, label=label
            )
    ax_ours.set(
        title="ours: mean and 95 % CI band",
        xlabel="period M (frames)",
        ylabel="control error (Eq. 10 ratio)",
    )
    ax_paper.set(
        title="paper, Table 3 (means of 5 runs)",
        xlabel="period M (frames)",
        ylabel="control error (Eq. 10 ratio)",
    )
    for ax in (ax_ours, ax_paper):
        ax.grid(alpha=0.3)
        ax.set_xticks(periods)
        ax.legend(fontsize=8)
    doc.figure(
        "control_error_vs_period",
        _png(fig),
        "Control error vs reference-filter period per weight set: ours (left, 95 % CI "
        "bands) and the paper's Table 3 (right). Note the different y scales.",
    )

    # The claim: period min -> max, paired by (seed, weight set).
    p0, p1 = periods[0], periods[-1]
    effect = Effect(math.nan, math.nan, math.nan, 0, "one period only")
    per_set = []
    other_effects: dict[str, Effect] = {}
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
            k = _set_number(sel[0][0]) if sel else None
            paper_change = (
                PAPER_TABLE3[(50, k)][0] / PAPER_TABLE3[(5, k)][0] - 1.0
                if k and (p0, p1) == (5, 50)
                else math.nan
            )
            per_set.append([set_label(*w), eff.text(), _pct(paper_change)])
        for metric, label in (("mean_abs_error", "mean |e|"), ("rmse", "RMSE"), ("iae", "IAE")):
            other_effects[label] = relative_change(
                _values([a for a, _ in pairs], metric), _values([b for _, b in pairs], metric)
            )
        other = [[label, eff.text()] for label, eff in other_effects.items()]
        doc.h(3, f"Control error, period {p0} → {p1}")
        doc.table(["Weight set", f"ours, change {p0}→{p1} [95 % CI]", "paper"], per_set)
        doc.p(
            f"All sets (paired by seed and set, {effect.units} pairs): {effect.text()} "
            f"({effect.method}); paper −29.9 % (mean over the six sets). Other speed-error "
            "measures over the same pairs:"
        )
        doc.table(["measure", f"ours, change {p0}→{p1} [95 % CI]"], other)

        # Figure: relative to the smallest period.
        fig = Figure(figsize=(6.5, 4.2))
        ax = fig.subplots()
        rel, lo, hi = [], [], []
        for p in periods:
            ce_p = _values(
                [by_unit.get((p, *u)) or {"control_error_paper": None} for u in units],
                "control_error_paper",
            )
            ce_0 = _values(
                [by_unit.get((p0, *u)) or {"control_error_paper": None} for u in units],
                "control_error_paper",
            )
            e = relative_change(ce_0, ce_p) if p != p0 else Effect(0.0, 0.0, 0.0, 0, "")
            rel.append(e.estimate)
            lo.append(e.low)
            hi.append(e.high)
        ax.plot(periods, 100 * np.array(rel), "o-", label="ours (all sets), 95 % CI")
        if np.all(np.isfinite(lo)):
            ax.fill_between(periods, 100 * np.array(lo), 100 * np.array(hi), alpha=0.2)
        paper_means = {
            p: np.mean([PAPER_TABLE3[(p, k)][0] for k in PAPER_TABLE2]) for p in (5, 10, 15, 30, 50)
        }
        ax.plot(
            list(paper_means),
            [100 * (v / paper_means[5] - 1) for v in paper_means.values()],
            "s--",
            color="k",
            label="paper (mean of the six sets)",
        )
        ax.axhline(0, color="gray", lw=0.8)
        ax.set(
            xlabel="period M (frames)",
            ylabel=f"change of control error vs period {p0} (%)",
            title="Control error relative to the smallest period",
        )
        ax.set_xticks(periods)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        doc.figure(
            "control_error_change_vs_period",
            _png(fig),
            f"Change of the mean control error relative to period {p0}, ours (paired "
            "bootstrap 95 % CI) and the paper's.",
        )

    outcome = judge(effect, PAPER_PERIOD_CHANGE)
    mean0 = cell_stats(_values([r for r in rows if r["period"] == p0], "control_error_paper"))
    mean1 = cell_stats(_values([r for r in rows if r["period"] == p1], "control_error_paper"))
    explanation = _explain_period(outcome, effect, mean0, mean1, other_effects, p0, p1)
    return Verdict(claim, PAPER_PERIOD_CHANGE, effect, outcome, explanation)


def _explain_period(
    outcome: str,
    effect: Effect,
    m0: CellStats,
    m1: CellStats,
    other: dict[str, Effect],
    p0: int,
    p1: int,
) -> str:
    parts = [
        f"Our control error is {m0.mean:.3f} at period {p0} and {m1.mean:.3f} at period {p1} "
        "(the paper's: 0.165 and 0.116, means over the sets)."
    ]
    if outcome == "reproduced":
        parts.append("Our interval contains the paper's −29.9 %.")
    if math.isfinite(m0.mean) and m0.mean > 0.5:
        parts.append(
            f"Our ratio is near 1: our speed loop removes about {100 * (1 - m0.mean):.0f} % of "
            "the speed error per frame, the paper's Unity robot 80–90 % (a ratio of 0.1–0.2). "
            "The Eq. 10 ratio is set mainly by the speed loop (gains, torque limit, 38 kg on "
            "0.1 m wheels) and only indirectly by how smooth the reference is, which is the "
            "likely reason the period moves ours less."
        )
    note = _other_measures_note(other, [PAPER_PERIOD_CHANGE])
    if note:
        parts.append(note)
    if outcome != "reproduced":
        parts.append(
            "The paper's own per-set changes from 5 to 50 range from −52.6 % (set 6) to −16.5 % "
            "(set 4) and are not monotone in the period (set 4 rises to 0.192 at period 15, "
            "set 6 to 0.211 at period 10), from 5 runs per cell without a spread: its −29.9 % "
            "is uncertain by about the size of these swings."
        )
    return " ".join(parts)


def _other_measures_note(other: dict[str, Effect], paper_values: Sequence[float]) -> str:
    """The other error measures' changes, naming those whose interval holds a paper value."""
    if not other:
        return ""
    listed = ", ".join(f"{label} {eff.text()}" for label, eff in other.items())
    text = f"Over the same pairs the speed error itself changes by: {listed}."
    hits = [
        label
        for label, eff in other.items()
        if math.isfinite(eff.estimate) and any(eff.low <= v <= eff.high for v in paper_values)
    ]
    if hits:
        held = [v for v in paper_values if any(other[h].low <= v <= other[h].high for h in hits)]
        shown = " / ".join(_pct(v) for v in held)
        text += (
            f" The interval of {' and of '.join(hits)} contains the paper's {shown}: the "
            "claim holds for the size of the speed error, not for the Eq. 10 ratio as we "
            "compute it."
        )
    return text


def _table5_section(doc: ReportDocument, results: SweepResults | None) -> Verdict | None:
    claim = (
        "The self-tuning PID beats the fixed gains (paper Table 5: 0.35569 → 0.29003, −18.5 %; "
        "the abstract says −13.6 %)"
    )
    doc.h(2, "Table 5: fixed vs self-tuning PID")
    if results is None:
        doc.p("Not run yet: `gaavoid sweep table5`, then `gaavoid report paper` again.")
        return None
    _provenance(doc, "Data", results)
    rows = _ok_rows(results)
    key = lambda r: (r["seed"], r["period"], _weights_key(r), r["scenario"])  # noqa: E731
    fixed = {key(r): r for r in rows if r["pid"] == "fixed"}
    adaptive = {key(r): r for r in rows if r["pid"] == "adaptive"}
    units = sorted(set(fixed) & set(adaptive))
    metrics = [
        ("control_error_paper", "control error (Eq. 10)", 4),
        ("mean_abs_error", "mean |e| (m/s)", 4),
        ("rmse", "RMSE (m/s)", 4),
        ("travel_time", "travel time (s)", 2),
        ("collisions", "collisions", 2),
    ]
    table, effects = [], {}
    for name, label, digits in metrics:
        f = _values([fixed[u] for u in units], name)
        a = _values([adaptive[u] for u in units], name)
        eff = relative_change(f, a)
        effects[name] = eff
        paper = PAPER_TABLE5 if name == "control_error_paper" else None
        # A count that is mostly 0 has no useful ratio: give the mean paired difference.
        change = (
            f"{paired_difference(f, a).text(2)} per run (difference)"
            if name == "collisions"
            else eff.text()
        )
        table.append(
            [
                label,
                cell_stats(f).text(digits),
                cell_stats(a).text(digits),
                change,
                f"{paper['fixed']:.5f}" if paper else "–",
                f"{paper['adaptive']:.5f}" if paper else "–",
                _pct(PAPER_PID_CHANGE_TABLE5) if paper else "–",
            ]
        )
    doc.p(
        f"{len(units)} paired runs (same seed and settings under both PIDs). Cells: mean ± std "
        "[95 % t-interval]; change: adaptive vs fixed, ratio of means − 1 with a paired "
        "bootstrap 95 % interval."
    )
    doc.table(
        [
            "metric",
            "fixed (ours)",
            "adaptive (ours)",
            "change (ours)",
            "fixed (paper)",
            "adaptive (paper)",
            "change (paper)",
        ],
        table,
    )
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4))
    ax_ours, ax_paper = fig.subplots(1, 2)
    f = _values([fixed[u] for u in units], "control_error_paper")
    a = _values([adaptive[u] for u in units], "control_error_paper")
    for x0, x1 in zip(f, a, strict=True):
        ax_ours.plot([0, 1], [x0, x1], color="gray", alpha=0.35, lw=0.8)
    for i, (vals, label) in enumerate(((f, "fixed"), (a, "adaptive"))):
        st = cell_stats(vals)
        ax_ours.errorbar(
            [i],
            [st.mean],
            yerr=[[st.mean - st.low], [st.high - st.mean]] if math.isfinite(st.low) else None,
            fmt="o",
            color=_COLORS[i],
            capsize=6,
            ms=8,
            label=f"{label}: mean, 95 % CI",
        )
    ax_ours.set_xticks([0, 1], ["fixed", "adaptive"])
    ax_ours.set(
        title=f"ours ({len(units)} seeds; lines pair a seed)", ylabel="control error (Eq. 10 ratio)"
    )
    ax_ours.legend(fontsize=8)
    ax_paper.bar(
        [0, 1], [PAPER_TABLE5["fixed"], PAPER_TABLE5["adaptive"]], color=_COLORS[:2], width=0.5
    )
    ax_paper.set_xticks([0, 1], ["fixed", "adaptive"])
    ax_paper.set(title="paper, Table 5", ylabel="control error (Eq. 10 ratio)")
    for ax in (ax_ours, ax_paper):
        ax.grid(alpha=0.3, axis="y")
    doc.figure(
        "pid_fixed_vs_adaptive",
        _png(fig),
        "Control error with the fixed Table-4 gains and with the self-tuning PID: ours "
        "per seed (left) and the paper's Table 5 (right). Note the different y scales.",
    )

    effect = effects["control_error_paper"]
    outcome = judge(effect, PAPER_PID_CHANGE_TABLE5)
    st_f, st_a = cell_stats(f), cell_stats(a)
    level = (
        f"Our control error is {st_f.mean:.4f} fixed and {st_a.mean:.4f} adaptive "
        f"(paper 0.35569 and 0.29003). The paper does not say which period and weight set "
        f"Table 5 used; ours: {_settings_text(rows)}. Its abstract's −13.6 % does not match its "
        "own Table 5 (−18.5 %); we compare with Table 5."
    )
    note = _other_measures_note(
        {label.split(" (")[0]: effects[name] for name, label, _ in metrics[1:3]},
        [PAPER_PID_CHANGE_TABLE5, PAPER_PID_CHANGE_ABSTRACT],
    )
    if outcome == "reproduced":
        explanation = f"{level} {note}"
    else:
        explanation = (
            f"{level} {note} The self-tuning rule "
            "(MIT rule on J = ½ (e/e_scale)², e the next frame's speed error) shrinks it; "
            "how much that moves the Eq. 10 ratio depends on the gain bounds and step sizes "
            "η, which the paper does not give, and on the plant's torque limit, which caps "
            "what any gain can do."
        )
    return Verdict(claim, PAPER_PID_CHANGE_TABLE5, effect, outcome, explanation)


def _alpha_settings_text(rows: Sequence[dict[str, Any]]) -> str:
    def values(key: str) -> str:
        seen = sorted({r[key] for r in rows})
        return ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in seen)

    return (
        f"alpha {values('alpha')}; gamma {values('gamma')}, beta = 1 − alpha − gamma; "
        f"period {values('period')}; {values('pid')} PID"
    )


def _settings_text(rows: Sequence[dict[str, Any]]) -> str:
    periods = sorted({r["period"] for r in rows})
    sets = sorted({set_label(*_weights_key(r)) for r in rows})
    return f"period {', '.join(map(str, periods))}, {', '.join(sets)}"


def _alpha_section(
    doc: ReportDocument, results: SweepResults | None, table3: SweepResults | None
) -> Verdict | None:
    claim = "Travel time grows with alpha (paper: +9.54 % per 0.1 alpha)"
    doc.h(2, "Travel time vs alpha")
    paper_fit = paper_alpha_growth()
    if results is None:
        doc.p("Not run yet: `gaavoid sweep alpha`, then `gaavoid report paper` again.")
        return None
    _provenance(doc, "Data", results)
    rows = _ok_rows(results)
    alphas = sorted({r["alpha"] for r in rows})
    groups = [f"{r['period']}/{r['gamma']}/{r['pid']}" for r in rows]
    effect = alpha_growth(
        _values(rows, "alpha"), _values(rows, "travel_time"), [r["seed"] for r in rows], groups
    )
    table = []
    previous = math.nan
    for a in alphas:
        cell = [r for r in rows if r["alpha"] == a]
        arrived = sum(1 for r in cell if r["success"])
        tt = cell_stats(_values(cell, "travel_time"))
        table.append(
            [
                f"{a:g}",
                tt.text(2),
                _pct(tt.mean / previous - 1.0),
                f"{arrived}/{len(cell)}",
                cell_stats(_values(cell, "collisions")).text(2),
                cell_stats(_values(cell, "min_clearance")).text(3),
                f"{sum(1 for r in cell if r.get('left_plane'))}/{len(cell)}",
            ]
        )
        previous = tt.mean
    doc.p(
        f"Settings: {_alpha_settings_text(rows)}. Travel time over the runs that reached the "
        "goal; mean ± std [95 % t-interval]; the step column compares the mean with the "
        "previous alpha's."
    )
    doc.table(
        [
            "alpha",
            "travel time s",
            "step",
            "arrived/runs",
            "collisions",
            "min clearance m",
            "left plane/runs",
        ],
        table,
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
    censored = alpha_growth(_values(rows, "alpha"), timeout, [r["seed"] for r in rows], groups)
    doc.p(
        f"Fit of log(travel time) on alpha: {effect.text()} per 0.1 alpha ({effect.method}); "
        f"counting the runs that did not arrive as arriving at the timeout: {censored.text()}. "
        f"Paper: +9.54 % (its method is not stated; the same fit on the paper's Table 3, within "
        f"each period and gamma, gives {_pct(paper_fit)})."
        + (
            f" The same fit on our Table 3 sweep (within each period and gamma): {t3.text()}."
            if t3 is not None
            else ""
        )
    )

    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.subplots()
    st = [cell_stats(_values([r for r in rows if r["alpha"] == a], "travel_time")) for a in alphas]
    mean = np.array([s.mean for s in st])
    err = np.array([[s.mean - s.low, s.high - s.mean] for s in st]).T
    ax.errorbar(
        alphas,
        mean,
        yerr=np.where(np.isfinite(err), err, 0),
        fmt="o",
        capsize=4,
        color=_COLORS[0],
        label="ours: mean, 95 % CI (arrived runs)",
    )
    arrived_rows = [r for r in rows if r["travel_time"] is not None]
    if math.isfinite(effect.estimate) and arrived_rows:
        a_arr = _values(arrived_rows, "alpha")
        lt = np.log(_values(arrived_rows, "travel_time"))
        b = math.log1p(effect.estimate) / 0.1
        c = float(np.mean(lt - b * a_arr))
        grid = np.linspace(min(alphas), max(alphas), 50)
        curve = np.exp(c + b * grid)
        limit = max((_timeout(r) if r["duration"] is None else r["duration"]) for r in rows)
        if math.isfinite(limit):
            curve = np.where(curve <= limit, curve, np.nan)  # no fit beyond the time limit
            ax.axhline(limit, color="gray", ls=":", lw=1, label=f"time limit {limit:g} s")
        ax.plot(
            grid,
            curve,
            "-",
            color=_COLORS[0],
            alpha=0.7,
            label=f"ours: fit, {_pct(effect.estimate)} per 0.1 α",
        )
    for gamma, marker, k_set in ((0.0, "s", (1, 2, 3)), (0.15, "^", (4, 5, 6))):
        xs = [PAPER_TABLE2[k][0] for k in k_set]
        ys = [np.mean([PAPER_TABLE3[(p, k)][1] for p in (5, 10, 15, 30, 50)]) for k in k_set]
        ax.plot(
            xs,
            ys,
            marker + "--",
            color="k",
            alpha=0.7,
            label=f"paper Table 3, γ {gamma:g} (mean over periods)",
        )
    for a, s_ in zip(alphas, st, strict=True):
        cell = [r for r in rows if r["alpha"] == a]
        if math.isfinite(s_.mean):
            ax.annotate(
                f"{sum(1 for r in cell if r['success'])}/{len(cell)}",
                (a, s_.mean),
                textcoords="offset points",
                xytext=(6, -12),
                fontsize=7,
                color=_COLORS[0],
            )
    ax.set(
        xlabel="alpha (safety weight)",
        ylabel="travel time (s)",
        title="Travel time vs alpha (labels: arrived/runs)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    doc.figure(
        "travel_time_vs_alpha",
        _png(fig),
        "Travel time vs alpha: ours (alpha sweep, with the log-linear fit) and the "
        "paper's Table 3 travel times averaged over the periods.",
    )

    outcome = judge(effect, PAPER_ALPHA_GROWTH)
    explanation = _explain_alpha(outcome, effect, rows, alphas, censored)
    return Verdict(claim, PAPER_ALPHA_GROWTH, effect, outcome, explanation)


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


def _explain_alpha(
    outcome: str,
    effect: Effect,
    rows: list[dict[str, Any]],
    alphas: list[float],
    censored: Effect,
) -> str:
    if not alphas:
        return "No runs."
    parts = []
    for a in (alphas[0], alphas[-1]):
        cell = [r for r in rows if r["alpha"] == a]
        arrived = [r for r in cell if r["success"]]
        tt = cell_stats(_values(arrived, "travel_time"))
        parts.append(
            f"at alpha {a:g} {len(arrived)}/{len(cell)} runs arrive"
            + (f", in {tt.mean:.1f} s on average" if tt.n else "")
        )
    text = f"Ours {effect.text()} per 0.1 alpha; " + "; ".join(parts) + "."
    means = [
        cell_stats(_values([r for r in rows if r["alpha"] == a], "travel_time")).mean
        for a in alphas
    ]
    steps = [
        (alphas[i], alphas[i + 1], means[i + 1] / means[i] - 1.0)
        for i in range(len(alphas) - 1)
        if math.isfinite(means[i]) and math.isfinite(means[i + 1]) and means[i] > 0
    ]
    if len(steps) >= 2:
        lo = min(steps, key=lambda x: x[2])
        hi = max(steps, key=lambda x: x[2])
        if hi[2] - lo[2] > 0.25:
            text += (
                f" The growth is far from a constant rate: {_pct(hi[2])} from alpha {hi[0]:g} "
                f"to {hi[1]:g} but {_pct(lo[2])} from {lo[0]:g} to {lo[1]:g} (the step column); "
                "the arrived runs' times saturate below the time limit as fewer runs arrive, so "
                "the single rate is a summary, not a model."
            )
    if outcome == "reproduced":
        return text
    if math.isfinite(effect.estimate) and effect.estimate > PAPER_ALPHA_GROWTH:
        text += (
            " Our travel time grows much faster than the paper's. A likely reason is in Eq. 2 as "
            "printed: S is a cosine, so the repulsion of an obstacle at the edge of the 4 m "
            "sensing range weighs as much as that of a near one, and once alpha approaches "
            "beta (= 1 − alpha here) the robot turns away from every obstacle it senses instead "
            "of driving to the goal. The paper may scale or limit S in a way it does not state."
        )
    elif math.isfinite(effect.estimate):
        text += (
            " Our travel time grows more slowly than the paper's: the planner's feasibility test "
            "prunes unsafe velocities before the weights are consulted, which leaves alpha less "
            "to decide."
        )
    text += (
        " Runs that do not arrive are left out of the fit; counting them as arriving at the "
        f"timeout gives {censored.text()}, a lower bound."
    )
    return text


# ----------------------------------------------------------------------------- the report


def _calibrated_verdicts(root: Path) -> dict[str, Verdict]:
    """The claims under the ``paper-calibrated`` reading, by claim, from ``ROOT/*-calibrated``."""
    found = {n: _load(root, f"{n}-calibrated") for n in ("table3", "table5", "alpha")}
    if all(v is None for v in found.values()):
        return {}
    scratch = ReportDocument()
    out = [
        _table3_section(scratch, found["table3"]),
        _table5_section(scratch, found["table5"]),
        _alpha_section(scratch, found["alpha"], found["table3"]),
    ]
    return {v.claim: v for v in out if v is not None}


def _calibrated_provenance(root: Path) -> str:
    """Which options ``paper-calibrated`` stood for when the ``*-calibrated`` sweeps ran."""
    from gaavoid_cosim.experiments.readings import load_reading

    now = load_reading("paper-calibrated").spec
    found = [_load(root, f"{n}-calibrated") for n in ("table3", "table5", "alpha")]
    recorded = {(r.readings or {}).get("paper-calibrated") for r in found if r is not None}
    if recorded == {now}:
        return f"The preset then and now: `{now}`."
    if None in recorded:
        return (
            "**Some of these sweeps do not record which options `paper-calibrated` stood for "
            f"when they ran** (an earlier version); the preset is now `{now}`: run them again "
            "(`gaavoid sweep table3-calibrated --overwrite`, ...) to be sure of this column."
        )
    old = ", ".join(f"`{spec}`" for spec in sorted(r for r in recorded - {now} if r is not None))
    return (
        f"**These sweeps ran with another `paper-calibrated`** ({old}); the preset is now "
        f"`{now}`: run them again (`--overwrite`) for the column to be the preset's."
    )


@dataclass(frozen=True)
class PaperReport:
    """Files written by :func:`build_paper_report` and the verdicts in them."""

    html: Path
    markdown: Path
    figures: list[Path]
    verdicts: list[Verdict]


def _load(results_dir: Path, name: str) -> SweepResults | None:
    path = results_dir / name
    if not path.exists():
        return None
    return read_results(path)


def build_paper_report(
    results_dir: str | os.PathLike[str] = DEFAULT_RESULTS,
    out_dir: str | os.PathLike[str] = DEFAULT_OUT,
    *,
    table3: SweepResults | None = None,
    table5: SweepResults | None = None,
    alpha: SweepResults | None = None,
    progress: bool = False,
) -> PaperReport:
    """Write ``report.html`` (figures embedded), ``report.md`` and ``figures/*.png``.

    Parameters
    ----------
    results_dir : path
        Holds the results directories ``table3``, ``table5``, ``alpha`` (any may be missing).
    out_dir : path
        Where the report goes (created).
    table3, table5, alpha : SweepResults, optional
        Results to use instead of reading them from ``results_dir``.
    progress : bool
        Show a progress bar of the sections on stderr.

    Raises
    ------
    ResultsFileError
        No results at all, or a corrupt results file.
    """
    root = Path(results_dir)
    table3 = table3 if table3 is not None else _load(root, "table3")
    table5 = table5 if table5 is not None else _load(root, "table5")
    alpha = alpha if alpha is not None else _load(root, "alpha")
    if table3 is None and table5 is None and alpha is None:
        raise ResultsFileError(
            f"no sweep results in {root} (expected table3/, table5/ or alpha/): run "
            "`gaavoid sweep table3`, `gaavoid sweep table5` and `gaavoid sweep alpha` first"
        )
    doc = ReportDocument()
    doc.h(1, "The paper's experiments, re-measured")
    doc.p(
        "Kim, Kim and Jo, *Genetic Algorithm based Obstacle Avoidance for 4-Wheeled Robot*: "
        "Tables 3 and 5 and the abstract's three claims, re-run on the co-simulation "
        "(GA planner, reference filter, self-tuning PID, steering and brake rule, the "
        "reference plant FMU) with spread and confidence intervals. Methods at the end."
    )
    verdict_slot = len(doc.blocks)
    sections: list[tuple[str, Callable[[], Verdict | None]]] = [
        ("table 3", lambda: _table3_section(doc, table3)),
        ("table 5", lambda: _table5_section(doc, table5)),
        ("alpha", lambda: _alpha_section(doc, alpha, table3)),
    ]
    verdicts = []
    with progress_bar(len(sections), "paper report", unit="section", enabled=progress) as bar:
        for name, section in sections:
            bar.set_postfix_str(name)
            verdict = section()
            if verdict is not None:
                verdicts.append(verdict)
            bar.update(1)
    summary = ReportDocument()
    summary.h(2, "Verdicts")
    calibrated = _calibrated_verdicts(root)
    header = ["claim", "verdict", "ours [95 % CI]", "paper"]
    if calibrated:
        header += ["paper-calibrated reading [95 % CI], verdict"]
    summary.table(
        header,
        [
            [v.claim, v.outcome, v.measured.text(), _pct(v.paper_value)]
            + (
                [
                    f"{calibrated[v.claim].measured.text()} — {calibrated[v.claim].outcome}"
                    if v.claim in calibrated
                    else "not run"
                ]
                if calibrated
                else []
            )
            for v in verdicts
        ],
    )
    if calibrated:
        summary.p(
            "Last column: the same claims under the reading `paper-calibrated` of the paper's "
            "open decisions (sweeps `table3-calibrated`, `table5-calibrated`, `alpha-calibrated`; "
            "`gaavoid report fidelity` says how it was found and what it changes). "
            + _calibrated_provenance(root)
        )
    summary.items([f"**{v.outcome}** — {v.claim}. {v.explanation}" for v in verdicts])
    doc.blocks[verdict_slot:verdict_slot] = summary.blocks
    doc.h(2, "Methods")
    doc.p(
        "Cells: mean, sample standard deviation and a 95 % Student-t interval of the mean over "
        "the seeds. Relative changes: ratio of means − 1 over paired units, 95 % BCa bootstrap "
        f"({N_RESAMPLES} resamples, fixed seed). Alpha: least squares of log(travel time) on "
        "alpha with one intercept per group of the other settings, growth per 0.1 alpha = "
        "exp(0.1 b) − 1, BCa bootstrap over seeds. Verdict: reproduced if the interval excludes "
        "0 on the paper's side and contains the paper's value; direction reproduced if it "
        "excludes 0 on the paper's side only; no clear effect if it contains 0; contradicted "
        "if it excludes 0 on the other side."
    )

    html_path, md_path, figures = doc.write(out_dir, "The paper's experiments, re-measured")
    return PaperReport(html_path, md_path, figures, verdicts)
