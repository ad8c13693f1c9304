"""The fidelity report's figures: the screen, the calibration, Table 3's cells, travel time vs α.

Each function renders data of :class:`~gaavoid_cosim.studies.fidelity.FidelityStudy`
(screen entries, trials, held-out sweep results) as PNG bytes; nothing is computed
here beyond what a plot needs (cell means, z of each claim) and nothing is written.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gaavoid_cosim.core.paper_numbers import TABLE3 as PAPER_TABLE3
from gaavoid_cosim.experiments.fidelity import (
    LOSS_TERMS,
    TABLE2,
    PaperTargets,
    ScreenEntry,
    Trial,
    zscores,
)
from gaavoid_cosim.experiments.sweep import SweepResults
from gaavoid_cosim.reports.fidelity_tables import TERM_LABELS
from gaavoid_cosim.reports.render import png as _png

__all__ = ["alpha_figure", "calibration_figure", "cells_figure", "screen_figure"]


def screen_figure(entries: Sequence[ScreenEntry], targets: PaperTargets) -> bytes:
    from matplotlib.figure import Figure

    labels = ["today"] + [f"{e.option}={e.value}" for e in entries if e.option]
    z = np.array([[zscores(e.estimates, targets)[k] for k in LOSS_TERMS] for e in entries])
    fig = Figure(figsize=(10.5, 0.32 * len(entries) + 1.8))
    ax = fig.subplots()
    clipped = np.clip(z, -12, 12)
    im = ax.imshow(clipped, cmap="RdBu_r", vmin=-12, vmax=12, aspect="auto")
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            ax.text(j, i, f"{z[i, j]:+.1f}", ha="center", va="center", fontsize=6.5)
    ax.set_xticks(
        range(len(LOSS_TERMS)),
        [TERM_LABELS[k] for k in LOSS_TERMS],
        rotation=20,
        ha="right",
        fontsize=8,
    )
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_title("Screen: signed distance to the paper per claim (z; 0 = the paper's value)")
    fig.colorbar(im, ax=ax, shrink=0.6, label="z (clipped at ±12)")
    return _png(fig)


def calibration_figure(searches: Sequence[tuple[str, Sequence[Trial]]], today_loss: float) -> bytes:
    """Loss of every trial of each search (all on the loss), and the best so far of each."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.8))
    ax = fig.subplots()
    for (label, trials), colour in zip(searches, ("C0", "C2"), strict=False):
        if not trials:
            continue
        losses = np.array([t.loss for t in trials])
        ax.semilogy(range(len(losses)), losses, "o", ms=4, color=colour, label=f"{label}: trial")
        ax.semilogy(
            range(len(losses)),
            np.minimum.accumulate(losses),
            "-",
            color=colour,
            label=f"{label}: best so far",
        )
    ax.axhline(today_loss, color="gray", ls=":", label="today's reading")
    ax.set(
        xlabel="trial",
        ylabel="loss (mean squared z), screen seeds",
        title="Calibration (Optuna TPE)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


def cells_figure(today: SweepResults | None, best: SweepResults | None) -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2)
    for ax, metric, idx, label in (
        (axes[0], "control_error_paper", 0, "control error (Eq. 10)"),
        (axes[1], "travel_time", 1, "travel time (s)"),
    ):
        for res, color, name in ((today, "#1f77b4", "today"), (best, "#d62728", "calibrated")):
            if res is None:
                continue
            xs, ys = [], []
            for (p, k), paper in PAPER_TABLE3.items():
                cell = [
                    r
                    for r in res.ok()
                    if r["period"] == p
                    and np.allclose((r["alpha"], r["beta"], r["gamma"]), TABLE2[k])
                ]
                vals = [r[metric] for r in cell if r[metric] is not None]
                if vals:
                    xs.append(paper[idx])
                    ys.append(float(np.mean(vals)))
            ax.plot(xs, ys, "o", color=color, alpha=0.75, label=f"{name} reading")
        lims = [min(ax.get_xlim()[0], ax.get_ylim()[0]), max(ax.get_xlim()[1], ax.get_ylim()[1])]
        ax.plot(lims, lims, "k--", lw=0.8, label="equal to the paper")
        ax.set(xlabel=f"paper, {label}", ylabel=f"ours, {label}", title=f"Table 3 cells: {label}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _png(fig)


def alpha_figure(today: SweepResults | None, best: SweepResults | None) -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 4.2))
    ax = fig.subplots()
    for res, color, name in ((today, "#1f77b4", "today"), (best, "#d62728", "calibrated")):
        if res is None:
            continue
        rows = res.ok()
        alphas = sorted({r["alpha"] for r in rows})
        means, labels = [], []
        for a in alphas:
            cell = [r for r in rows if r["alpha"] == a]
            tt = [r["travel_time"] for r in cell if r["success"]]
            means.append(float(np.mean(tt)) if tt else math.nan)
            labels.append(f"{len(tt)}/{len(cell)}")
        ax.plot(alphas, means, "o-", color=color, label=f"{name} reading (arrived runs)")
        for a, m, text in zip(alphas, means, labels, strict=True):
            if math.isfinite(m):
                ax.annotate(
                    text,
                    (a, m),
                    textcoords="offset points",
                    xytext=(4, -11),
                    fontsize=7,
                    color=color,
                )
    for gamma, marker, k_set in ((0.0, "s", (1, 2, 3)), (0.15, "^", (4, 5, 6))):
        xs = [TABLE2[k][0] for k in k_set]
        ys = [np.mean([PAPER_TABLE3[(p, k)][1] for p in (5, 10, 15, 30, 50)]) for k in k_set]
        ax.plot(
            xs,
            ys,
            marker + "--",
            color="k",
            alpha=0.7,
            label=f"paper Table 3, γ {gamma:g} (mean over periods)",
        )
    ax.set(
        xlabel="alpha",
        ylabel="travel time (s)",
        title="Travel time vs alpha (labels: arrived/runs)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)
