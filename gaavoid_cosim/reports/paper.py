"""The paper's tables and claims, re-measured from sweep results, as one HTML + Markdown report.

The numbers come from :mod:`gaavoid_cosim.studies.paper` (and its statistics,
:mod:`gaavoid_cosim.studies.paper_stats`); the paper's values from
:mod:`gaavoid_cosim.core.paper_numbers`.  This module only renders them.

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

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaavoid_cosim.core.paper_numbers import ABSTRACT_ALPHA_GROWTH as PAPER_ALPHA_GROWTH
from gaavoid_cosim.core.paper_numbers import ABSTRACT_PERIOD_CHANGE as PAPER_PERIOD_CHANGE
from gaavoid_cosim.core.paper_numbers import ABSTRACT_PID_CHANGE as PAPER_PID_CHANGE_ABSTRACT
from gaavoid_cosim.core.paper_numbers import RUNS_PER_CELL, TABLE3_PERIODS
from gaavoid_cosim.core.paper_numbers import TABLE2 as PAPER_TABLE2
from gaavoid_cosim.core.paper_numbers import TABLE3 as PAPER_TABLE3
from gaavoid_cosim.core.paper_numbers import TABLE5 as PAPER_TABLE5
from gaavoid_cosim.core.paper_numbers import TABLE5_PID_CHANGE as PAPER_PID_CHANGE_TABLE5
from gaavoid_cosim.experiments.executor import progress_bar
from gaavoid_cosim.experiments.sweep import SweepResults
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import pct as _pct
from gaavoid_cosim.reports.render import png as _png
from gaavoid_cosim.studies import paper_stats
from gaavoid_cosim.studies.paper import (
    AlphaStudy,
    CalibratedPresets,
    Provenance,
    Table3Study,
    Table5Study,
    alpha_study,
    calibrated_presets,
    calibrated_verdicts,
    load_results,
    quoted,
    require_some,
    table3_study,
    table5_study,
)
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
)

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

_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]

# ----------------------------------------------------------------------------- sections


def _provenance(doc: ReportDocument, label: str, prov: Provenance) -> None:
    seeds = prov.seeds
    text = (
        f"{label}: sweep `{prov.sweep}`, {prov.recorded} of {prov.planned} runs "
        f"recorded, {prov.failed} failed; seeds {seeds[0]}–{seeds[-1]} ({len(seeds)})."
        if seeds
        else f"{label}: sweep `{prov.sweep}` has no recorded runs."
    )
    if prov.finished:
        text += (
            f" {prov.arrived} of the {prov.finished} runs that finished reached the goal "
            "before the time limit."
        )
        text += (
            f" Walls: {prov.touched_walls} of them touched a wall of the plane "
            f"({prov.wall_onsets} wall contact onsets, not "
            f"counted as collisions) and {prov.left_plane} left the plane (each a failure, "
            "ended there)."
        )
    if prov.first_failure is not None:
        text += " First failure: " + prov.first_failure
    doc.p(text)


def _not_run(doc: ReportDocument, sweep: str) -> None:
    doc.p(f"Not run yet: `gaavoid sweep {sweep}`, then `gaavoid report paper` again.")


def _table3_section(doc: ReportDocument, study: Table3Study) -> Verdict:
    _provenance(doc, "Data", study.provenance)
    if not study.periods:
        doc.p("No run finished without error.")
        return study.verdict
    table = [
        [
            str(c.period),
            c.label,
            c.control_error.text(3),
            f"{c.paper[0]:.3f}" if c.paper else "–",
            f"{c.travel_time.text(2)} ({c.arrived}/{c.runs})",
            f"{c.paper[1]:.2f}" if c.paper else "–",
            c.collisions.text(2),
            f"{c.paper[2]:.1f}" if c.paper else "–",
            f"{c.wall_onsets} / {c.exits}",
        ]
        for c in study.cells
    ]
    doc.p(
        "Each cell: mean ± standard deviation [95 % t-interval of the mean] over the seeds. "
        "Control error is the paper's Eq. 10 ratio (fraction of the previous frame's speed "
        "error left one frame later, frames with |e| < 0.05 m/s skipped). Travel time over the "
        "runs that reached the goal (arrived/runs); collisions are contact onsets with obstacles. "
        "Walls: wall contact onsets summed over the cell's runs / runs whose centre left the "
        "plane (a failure; the paper reports neither). The paper's values are means of "
        f"{RUNS_PER_CELL} runs, without spread."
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
    doc.figure(
        "control_error_vs_period",
        _fig_table3(study),
        "Control error vs reference-filter period per weight set: ours (left, 95 % CI "
        "bands) and the paper's Table 3 (right). Note the different y scales.",
    )
    p0, p1 = study.periods[0], study.periods[-1]
    if p1 != p0:
        effect = study.change
        doc.h(3, f"Control error, period {p0} → {p1}")
        doc.table(
            ["Weight set", f"ours, change {p0}→{p1} [95 % CI]", "paper"],
            [[s.label, s.change.text(), _pct(s.paper_change)] for s in study.per_set],
        )
        doc.p(
            f"All sets (paired by seed and set, {effect.units} pairs): {effect.text()} "
            f"({effect.method}); paper {quoted(PAPER_PERIOD_CHANGE)} (mean over the six sets). "
            "Other speed-error "
            "measures over the same pairs:"
        )
        doc.table(
            ["measure", f"ours, change {p0}→{p1} [95 % CI]"],
            [[label, eff.text()] for label, eff in study.other_measures],
        )
        doc.figure(
            "control_error_change_vs_period",
            _fig_change(study),
            f"Change of the mean control error relative to period {p0}, ours (paired "
            "bootstrap 95 % CI) and the paper's.",
        )
    return _explained(study.verdict, _explain_period(study))


def _explained(verdict: Verdict, explanation: str) -> Verdict:
    return Verdict(
        verdict.claim, verdict.paper_value, verdict.measured, verdict.outcome, explanation
    )


def _fig_table3(study: Table3Study) -> bytes:
    """Control error vs period per set, ours and the paper's."""
    from matplotlib.figure import Figure

    periods = list(study.periods)
    fig = Figure(figsize=(11, 4.2))
    ax_ours, ax_paper = fig.subplots(1, 2)
    for i, w in enumerate(study.sets):
        color = _COLORS[i % len(_COLORS)]
        st = [study.cell(p, w).control_error for p in periods]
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
        title=f"paper, Table 3 (means of {RUNS_PER_CELL} runs)",
        xlabel="period M (frames)",
        ylabel="control error (Eq. 10 ratio)",
    )
    for ax in (ax_ours, ax_paper):
        ax.grid(alpha=0.3)
        ax.set_xticks(periods)
        ax.legend(fontsize=8)
    return _png(fig)


def _fig_change(study: Table3Study) -> bytes:
    """The control error relative to the smallest period, ours and the paper's."""
    from matplotlib.figure import Figure

    periods = list(study.periods)
    p0 = periods[0]
    fig = Figure(figsize=(6.5, 4.2))
    ax = fig.subplots()
    rel = np.array([e.estimate for e in study.change_vs_first])
    lo = np.array([e.low for e in study.change_vs_first])
    hi = np.array([e.high for e in study.change_vs_first])
    ax.plot(periods, 100 * rel, "o-", label="ours (all sets), 95 % CI")
    if np.all(np.isfinite(lo)):
        ax.fill_between(periods, 100 * lo, 100 * hi, alpha=0.2)
    paper_means = {
        p: np.mean([PAPER_TABLE3[(p, k)][0] for k in PAPER_TABLE2]) for p in TABLE3_PERIODS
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
    return _png(fig)


def _explain_period(study: Table3Study) -> str:
    outcome, m0, m1 = study.verdict.outcome, study.first, study.last
    p0, p1 = study.periods[0], study.periods[-1]
    first, last = TABLE3_PERIODS[0], TABLE3_PERIODS[-1]
    paper_first = float(np.mean([PAPER_TABLE3[(first, k)][0] for k in PAPER_TABLE2]))
    paper_last = float(np.mean([PAPER_TABLE3[(last, k)][0] for k in PAPER_TABLE2]))
    per_set = {
        k: PAPER_TABLE3[(last, k)][0] / PAPER_TABLE3[(first, k)][0] - 1 for k in PAPER_TABLE2
    }
    low_set, high_set = min(per_set, key=per_set.__getitem__), max(per_set, key=per_set.__getitem__)
    low, high = per_set[low_set], per_set[high_set]
    parts = [
        f"Our control error is {m0.mean:.3f} at period {p0} and {m1.mean:.3f} at period {p1} "
        f"(the paper's: {paper_first:.3f} and {paper_last:.3f}, means over the sets)."
    ]
    if outcome == "reproduced":
        parts.append(f"Our interval contains the paper's {quoted(PAPER_PERIOD_CHANGE)}.")
    if math.isfinite(m0.mean) and m0.mean > 0.5:
        parts.append(
            f"Our ratio is near 1: our speed loop removes about {100 * (1 - m0.mean):.0f} % of "
            "the speed error per frame, the paper's Unity robot 80–90 % (a ratio of 0.1–0.2). "
            "The Eq. 10 ratio is set mainly by the speed loop (gains, torque limit, 38 kg on "
            "0.1 m wheels) and only indirectly by how smooth the reference is, which is the "
            "likely reason the period moves ours less."
        )
    note = _other_measures_note(dict(study.other_measures), [PAPER_PERIOD_CHANGE])
    if note:
        parts.append(note)
    if outcome != "reproduced":
        parts.append(
            f"The paper's own per-set changes from 5 to 50 range from {quoted(low)} (set "
            f"{low_set}) to {quoted(high)} (set {high_set}) and are not monotone in the period "
            f"(set 4 rises to {PAPER_TABLE3[(15, 4)][0]:.3f} at period 15, set 6 to "
            f"{PAPER_TABLE3[(10, 6)][0]:.3f} at period 10), from {RUNS_PER_CELL} runs per cell "
            f"without a spread: its {quoted(PAPER_PERIOD_CHANGE)} "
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


#: Table 5's measures: results column -> (label, digits).
_T5_LABELS = {
    "control_error_paper": ("control error (Eq. 10)", 4),
    "mean_abs_error": ("mean |e| (m/s)", 4),
    "rmse": ("RMSE (m/s)", 4),
    "travel_time": ("travel time (s)", 2),
    "collisions": ("collisions", 2),
}


def _table5_section(doc: ReportDocument, study: Table5Study) -> Verdict:
    _provenance(doc, "Data", study.provenance)
    table = []
    for m in study.metrics:
        label, digits = _T5_LABELS[m.name]
        paper = PAPER_TABLE5 if m.name == "control_error_paper" else None
        # A count that is mostly 0 has no useful ratio: give the mean paired difference.
        change = (
            f"{m.difference.text(2)} per run (difference)"
            if m.name == "collisions"
            else m.change.text()
        )
        table.append(
            [
                label,
                m.fixed.text(digits),
                m.adaptive.text(digits),
                change,
                f"{paper['fixed']:.5f}" if paper else "–",
                f"{paper['adaptive']:.5f}" if paper else "–",
                _pct(PAPER_PID_CHANGE_TABLE5) if paper else "–",
            ]
        )
    doc.p(
        f"{study.units} paired runs (same seed and settings under both PIDs). Cells: mean ± std "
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
    doc.figure(
        "pid_fixed_vs_adaptive",
        _fig_table5(study),
        "Control error with the fixed Table-4 gains and with the self-tuning PID: ours "
        "per seed (left) and the paper's Table 5 (right). Note the different y scales.",
    )
    return _explained(study.verdict, _explain_pid(study))


def _fig_table5(study: Table5Study) -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4))
    ax_ours, ax_paper = fig.subplots(1, 2)
    f, a = study.fixed_error, study.adaptive_error
    for x0, x1 in zip(f, a, strict=True):
        ax_ours.plot([0, 1], [x0, x1], color="gray", alpha=0.35, lw=0.8)
    ce = study.metric("control_error_paper")
    for i, (st, label) in enumerate(((ce.fixed, "fixed"), (ce.adaptive, "adaptive"))):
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
        title=f"ours ({study.units} seeds; lines pair a seed)",
        ylabel="control error (Eq. 10 ratio)",
    )
    ax_ours.legend(fontsize=8)
    ax_paper.bar(
        [0, 1], [PAPER_TABLE5["fixed"], PAPER_TABLE5["adaptive"]], color=_COLORS[:2], width=0.5
    )
    ax_paper.set_xticks([0, 1], ["fixed", "adaptive"])
    ax_paper.set(title="paper, Table 5", ylabel="control error (Eq. 10 ratio)")
    for ax in (ax_ours, ax_paper):
        ax.grid(alpha=0.3, axis="y")
    return _png(fig)


def _explain_pid(study: Table5Study) -> str:
    ce = study.metric("control_error_paper")
    settings = f"period {', '.join(map(str, study.periods))}, {', '.join(study.set_labels)}"
    level = (
        f"Our control error is {ce.fixed.mean:.4f} fixed and {ce.adaptive.mean:.4f} adaptive "
        f"(paper {PAPER_TABLE5['fixed']:.5f} and {PAPER_TABLE5['adaptive']:.5f}). The paper "
        f"does not say which period and weight set Table 5 used; ours: {settings}. Its "
        f"abstract's {quoted(PAPER_PID_CHANGE_ABSTRACT)} does not match its own Table 5 "
        f"({quoted(PAPER_PID_CHANGE_TABLE5)}); we compare with Table 5."
    )
    note = _other_measures_note(
        {
            _T5_LABELS[name][0].split(" (")[0]: study.metric(name).change
            for name in ("mean_abs_error", "rmse")
        },
        [PAPER_PID_CHANGE_TABLE5, PAPER_PID_CHANGE_ABSTRACT],
    )
    if study.verdict.outcome == "reproduced":
        return f"{level} {note}"
    return (
        f"{level} {note} The self-tuning rule "
        "(MIT rule on J = ½ (e/e_scale)², e the next frame's speed error) shrinks it; "
        "how much that moves the Eq. 10 ratio depends on the gain bounds and step sizes "
        "η, which the paper does not give, and on the plant's torque limit, which caps "
        "what any gain can do."
    )


def _settings_text(study: AlphaStudy) -> str:
    def values(seen: Sequence[object]) -> str:
        return ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in seen)

    s = dict(study.settings)
    return (
        f"alpha {values(s['alpha'])}; gamma {values(s['gamma'])}, beta = 1 − alpha − gamma; "
        f"period {values(s['period'])}; {values(s['pid'])} PID"
    )


def _alpha_section(doc: ReportDocument, study: AlphaStudy) -> Verdict:
    _provenance(doc, "Data", study.provenance)
    effect, censored, t3 = study.growth, study.censored, study.table3_growth
    table = []
    previous = math.nan
    for c in study.cells:
        tt = c.travel_time
        table.append(
            [
                f"{c.alpha:g}",
                tt.text(2),
                _pct(tt.mean / previous - 1.0),
                f"{c.arrived}/{c.runs}",
                c.collisions.text(2),
                c.min_clearance.text(3),
                f"{c.left_plane}/{c.runs}",
            ]
        )
        previous = tt.mean
    doc.p(
        f"Settings: {_settings_text(study)}. Travel time over the runs that reached the "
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
    doc.p(
        f"Fit of log(travel time) on alpha: {effect.text()} per 0.1 alpha ({effect.method}); "
        f"counting the runs that did not arrive as arriving at the timeout: {censored.text()}. "
        f"Paper: {quoted(PAPER_ALPHA_GROWTH)} (its method is not stated; the same fit on the "
        "paper's Table 3, within "
        f"each period and gamma, gives {_pct(study.paper_fit)})."
        + (
            f" The same fit on our Table 3 sweep (within each period and gamma): {t3.text()}."
            if t3 is not None
            else ""
        )
    )
    doc.figure(
        "travel_time_vs_alpha",
        _fig_alpha(study),
        "Travel time vs alpha: ours (alpha sweep, with the log-linear fit) and the "
        "paper's Table 3 travel times averaged over the periods.",
    )
    return _explained(study.verdict, _explain_alpha(study))


def _fig_alpha(study: AlphaStudy) -> bytes:
    from matplotlib.figure import Figure

    alphas = list(study.alphas)
    effect = study.growth
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.subplots()
    st = [c.travel_time for c in study.cells]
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
    if math.isfinite(study.fit_intercept):
        b = math.log1p(effect.estimate) / 0.1
        grid = np.linspace(min(alphas), max(alphas), 50)
        curve = np.exp(study.fit_intercept + b * grid)
        limit = study.time_limit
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
        ys = [np.mean([PAPER_TABLE3[(p, k)][1] for p in TABLE3_PERIODS]) for k in k_set]
        ax.plot(
            xs,
            ys,
            marker + "--",
            color="k",
            alpha=0.7,
            label=f"paper Table 3, γ {gamma:g} (mean over periods)",
        )
    for c in study.cells:
        if math.isfinite(c.travel_time.mean):
            ax.annotate(
                f"{c.arrived}/{c.runs}",
                (c.alpha, c.travel_time.mean),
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
    return _png(fig)


def _explain_alpha(study: AlphaStudy) -> str:
    effect, censored, cells = study.growth, study.censored, study.cells
    if not cells:
        return "No runs."
    parts = []
    for c in (cells[0], cells[-1]):
        tt = c.arrived_travel_time
        parts.append(
            f"at alpha {c.alpha:g} {c.arrived}/{c.runs} runs arrive"
            + (f", in {tt.mean:.1f} s on average" if tt.n else "")
        )
    text = f"Ours {effect.text()} per 0.1 alpha; " + "; ".join(parts) + "."
    means = [c.travel_time.mean for c in cells]
    alphas = study.alphas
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
    if study.verdict.outcome == "reproduced":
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


def _calibrated_provenance(presets: CalibratedPresets) -> str:
    """Which options ``paper-calibrated`` stood for when the ``*-calibrated`` sweeps ran."""
    now, recorded = presets.now, presets.recorded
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

    The numbers are those of :mod:`gaavoid_cosim.studies.paper`; this function renders them.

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
    table3 = table3 if table3 is not None else load_results(root, "table3")
    table5 = table5 if table5 is not None else load_results(root, "table5")
    alpha = alpha if alpha is not None else load_results(root, "alpha")
    require_some(root, table3, table5, alpha)
    doc = ReportDocument()
    doc.h(1, "The paper's experiments, re-measured")
    doc.p(
        "Kim, Kim and Jo, *Genetic Algorithm based Obstacle Avoidance for 4-Wheeled Robot*: "
        "Tables 3 and 5 and the abstract's three claims, re-run on the co-simulation "
        "(GA planner, reference filter, self-tuning PID, steering and brake rule, the "
        "reference plant FMU) with spread and confidence intervals. Methods at the end."
    )
    verdict_slot = len(doc.blocks)

    def section(
        heading: str,
        sweep: str,
        results: SweepResults | None,
        render: Callable[[SweepResults], Verdict],
    ) -> Verdict | None:
        doc.h(2, heading)
        if results is None:
            _not_run(doc, sweep)
            return None
        return render(results)

    sections: list[tuple[str, Callable[[], Verdict | None]]] = [
        (
            "table 3",
            lambda: section(
                "Table 3: period × weight set",
                "table3",
                table3,
                lambda r: _table3_section(doc, table3_study(r)),
            ),
        ),
        (
            "table 5",
            lambda: section(
                "Table 5: fixed vs self-tuning PID",
                "table5",
                table5,
                lambda r: _table5_section(doc, table5_study(r)),
            ),
        ),
        (
            "alpha",
            lambda: section(
                "Travel time vs alpha",
                "alpha",
                alpha,
                lambda r: _alpha_section(doc, alpha_study(r, table3)),
            ),
        ),
    ]
    verdicts = []
    with progress_bar(len(sections), "paper report", unit="section", enabled=progress) as bar:
        for name, run_section in sections:
            bar.set_postfix_str(name)
            verdict = run_section()
            if verdict is not None:
                verdicts.append(verdict)
            bar.update(1)
    summary = ReportDocument()
    summary.h(2, "Verdicts")
    calibrated = calibrated_verdicts(root)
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
            + _calibrated_provenance(calibrated_presets(root))
        )
    summary.items([f"**{v.outcome}** — {v.claim}. {v.explanation}" for v in verdicts])
    doc.blocks[verdict_slot:verdict_slot] = summary.blocks
    doc.h(2, "Methods")
    doc.p(
        "Cells: mean, sample standard deviation and a 95 % Student-t interval of the mean over "
        "the seeds. Relative changes: ratio of means − 1 over paired units, 95 % BCa bootstrap "
        f"({paper_stats.N_RESAMPLES} resamples, fixed seed). Alpha: least squares of "
        "log(travel time) on "
        "alpha with one intercept per group of the other settings, growth per 0.1 alpha = "
        "exp(0.1 b) − 1, BCa bootstrap over seeds. Verdict: reproduced if the interval excludes "
        "0 on the paper's side and contains the paper's value; direction reproduced if it "
        "excludes 0 on the paper's side only; no clear effect if it contains 0; contradicted "
        "if it excludes 0 on the other side."
    )

    html_path, md_path, figures = doc.write(out_dir, "The paper's experiments, re-measured")
    return PaperReport(html_path, md_path, figures, verdicts)
