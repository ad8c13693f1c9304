"""``gaavoid report fidelity``: which reading of the paper reproduces its numbers.

Runs what is missing of the fidelity study (:mod:`gaavoid_cosim.experiments.fidelity`)
-- the screen, the calibration, the held-out sweeps, the rollout check -- and
writes one self-contained HTML page and its Markdown twin:

1. the options and their plausible values (:data:`~gaavoid_cosim.experiments.readings.OPTIONS`);
2. the screen: which option moves which claim, by how much;
3. the calibration: the loss, the space searched, the budget, the best readings;
4. today's reading and the packaged ``paper-calibrated`` reading on held-out
   seeds (from seed 40 on, seeds no step of the study chose with; the named
   sweeps ``table3``/``table5``/``alpha`` and their ``-calibrated`` twins):
   Table 3 cell by cell, the three claims with the paper report's statistics
   and verdicts, what still does not match;
5. the rollout planner under the calibrated reading when it changes a torque
   limit or the brake rule.

Every run is cached (``RESULTS/runs.jsonl`` for the study, the sweeps'
``results.csv``), so the report resumes after an interruption and rebuilds in
seconds once everything has run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.fidelity import (
    ARRIVAL_TARGET,
    CLAIM_TERMS,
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
from gaavoid_cosim.experiments.stability_window import (
    StabilityWindow,
    inside_window,
    stability_window,
)
from gaavoid_cosim.experiments.sweep import (
    SweepResults,
    SweepSpec,
    holds_results_of,
    load_sweep,
    run_sweep,
)
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.fidelity_bound import add_ratio_bound_section
from gaavoid_cosim.reports.paper import (
    PAPER_PID_CHANGE_ABSTRACT,
    PAPER_PID_CHANGE_TABLE5,
    PAPER_TABLE3,
    PaperReport,
    Verdict,
    build_paper_report,
)

__all__ = [
    "FidelityConfig",
    "FidelityReport",
    "build_fidelity_report",
    "paper_targets",
    "select_space",
]

DEFAULT_OUT = Path("analysis") / "reports" / "fidelity"
DEFAULT_RESULTS = Path("runs") / "fidelity"
DEFAULT_SWEEPS = Path("runs") / "fidelity" / "held-out"

#: Claim labels of the loss terms, for tables and figures.
TERM_LABELS = {
    "cell_control_error": "control error (cells)",
    "cell_travel_time": "travel time (cells)",
    "cell_collisions": "collisions (cells)",
    "period_change": "period 5→50",
    "pid_change": "fixed→adaptive",
    "alpha_growth": "per 0.1 α",
    "arrival": "arrival ≥ 95 %",
}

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
        PAPER_TABLE3,
        pid_change=PAPER_PID_CHANGE_TABLE5,
        pid_change_se=abs(PAPER_PID_CHANGE_TABLE5 - PAPER_PID_CHANGE_ABSTRACT),
    )


@dataclass(frozen=True)
class FidelityConfig:
    """What the fidelity report runs.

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
class FidelityReport:
    """What :func:`build_fidelity_report` wrote and found.

    ``best`` is the study's best reading by its loss, ``preset`` the packaged
    ``paper-calibrated``, ``claims`` the second candidate (the arriving
    reading closest to the paper's three claims alone; None when none
    arrived), ``verdicts`` the paper report's verdicts per reading held out.
    """

    html: Path
    markdown: Path
    figures: list[Path]
    best: Reading
    preset: Reading
    verdicts: dict[str, list[Verdict]] = field(default_factory=dict)
    claims: Reading | None = None


def _by_set(res: SweepResults) -> list[tuple[int, list[dict[str, Any]]]]:
    """``(Table 2 set, its finished runs)`` of a Table 3 sweep, sets without runs left out."""
    out = []
    for k in sorted(TABLE2):
        cell = [r for r in res.ok() if np.allclose((r["alpha"], r["beta"], r["gamma"]), TABLE2[k])]
        if cell:
            out.append((k, cell))
    return out


def _set_shares(res: SweepResults) -> list[tuple[int, float]]:
    """``(Table 2 set, share of its runs that reached the goal)`` of a Table 3 sweep."""
    return [(k, sum(1 for r in cell if r["success"]) / len(cell)) for k, cell in _by_set(res)]


def _seeds_text(seeds: range) -> str:
    return f"{seeds.start}–{seeds.stop - 1}" if len(seeds) > 1 else str(seeds.start)


def select_space(entries: Sequence[ScreenEntry], threshold: float) -> list[str]:
    """Options for which some value moves the screen's loss by more than ``threshold``."""
    base = next(e for e in entries if not e.option)
    picked = []
    for name in OPTIONS:
        moved = [abs(e.loss - base.loss) for e in entries if e.option == name]
        if moved and max(moved) > threshold:
            picked.append(name)
    return picked


# ----------------------------------------------------------------------------- figures


from gaavoid_cosim.reports.render import fixed as _fmt  # noqa: E402
from gaavoid_cosim.reports.render import png as _png  # noqa: E402


def _screen_figure(entries: Sequence[ScreenEntry], targets: PaperTargets) -> bytes:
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


def _calibration_figure(
    searches: Sequence[tuple[str, Sequence[Trial]]], today_loss: float
) -> bytes:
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


def _cells_figure(today: SweepResults | None, best: SweepResults | None) -> bytes:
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


def _alpha_figure(today: SweepResults | None, best: SweepResults | None) -> bytes:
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


# ----------------------------------------------------------------------------- steps


def _held_out_dir(name: str, config: FidelityConfig, reading: Reading | None) -> Path:
    """Where a held-out sweep goes; a reading other than the sweep's own gets its own folder.

    So does a Table 5 sweep at another condition than period 10, set 1.
    """
    if name.startswith("table5") and (config.table5_period, config.table5_set) != (10, 1):
        name = f"{name}-period{config.table5_period}-set{config.table5_set}"
    if reading is None:
        return config.sweeps / name
    tag = hashlib.sha256(reading.spec.encode()).hexdigest()[:10]
    return config.sweeps / f"reading-{tag}" / name


def _table5_condition(name: str, spec: SweepSpec, config: FidelityConfig) -> SweepSpec:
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


def _held_out(
    name: str, config: FidelityConfig, plant: Path, reading: Reading | None = None
) -> SweepResults:
    """The named sweep on the held-out seeds (under ``reading`` instead of its own if given)."""
    spec = load_sweep(
        name, seeds=list(config.held_out_seed_range(name)), duration=config.held_out_duration
    )
    if reading is not None:
        spec = spec.replaced(reading=reading.spec)
    spec = _table5_condition(name, spec, config)
    out = _held_out_dir(name, config, reading)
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


def _load_held_out(
    name: str, config: FidelityConfig, reading: Reading | None = None
) -> SweepResults | None:
    from gaavoid_cosim.experiments.sweep import read_results

    path = _held_out_dir(name, config, reading)
    return read_results(path) if (path / "results.csv").is_file() else None


def _rollout_check(
    config: FidelityConfig, preset: Reading, executor: Executor, cache: RunCache, plant: Path
) -> list[list[str]]:
    from gaavoid_cosim.experiments.config import RunConfig

    rows = []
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
        rows.append(
            [
                label,
                f"{sum(1 for r in ok if r.get('success'))}/{len(configs)}",
                f"{sum(1 for o in onsets if o == 0)}/{len(configs)}",
                f"{np.mean(onsets):.2f}" if onsets else "n/a",
                f"{sum(1 for r in ok if r.get('left_plane'))}/{len(configs)}",
                f"{np.mean([r['travel_time'] for r in ok if r.get('success')]):.2f}"
                if any(r.get("success") for r in ok)
                else "n/a",
                f"{np.nanmin([r.get('min_clearance') or np.nan for r in ok]):.3f}" if ok else "n/a",
            ]
        )
    return rows


def _verdicts(
    table3: SweepResults | None,
    table5: SweepResults | None,
    alpha: SweepResults | None,
    out: Path,
) -> PaperReport | None:
    if table3 is None and table5 is None and alpha is None:
        return None
    root = out / "_empty"
    return build_paper_report(root, out, table3=table3, table5=table5, alpha=alpha)


# ----------------------------------------------------------------------------- the report


def _cell_rows(
    today: SweepResults | None, best: SweepResults | None, targets: PaperTargets
) -> list[list[str]]:
    """Table 3 cell by cell: the paper, today's and the calibrated means, the calibrated z."""
    if today is None and best is None:
        return []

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
    for (p, k), (ce_p, tt_p, co_p) in sorted(PAPER_TABLE3.items()):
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
        t_arr = f" ({sum(1 for r in t_rows if r['success'])}/{len(t_rows)})" if t_rows else ""
        out.append(
            [
                str(p),
                f"Set {k}",
                f"{ce_p:.3f}",
                _fmt(ce_t),
                _fmt(ce_b),
                f"{z_ce:+.1f}" if math.isfinite(z_ce) else "n/a",
                f"{tt_p:.1f}",
                _fmt(tt_t, 1) + t_arr,
                _fmt(tt_b, 1) + f" ({arrived}/{len(b_rows)})",
                f"{z_tt:+.1f}" if math.isfinite(z_tt) else "n/a",
                f"{co_p:.1f}",
                _fmt(co_t, 1),
                _fmt(co_b, 1),
                f"{z_co:+.1f}" if math.isfinite(z_co) else "n/a",
            ]
        )
    return out


def _mismatch_notes(
    measured: Sequence[tuple[Reading, Estimates]], targets: PaperTargets, preset: Reading
) -> list[str]:
    """Evidence on the claims no measured reading reaches: the best value over all of them."""
    from gaavoid_cosim.controllers.stack import REFERENCE_SENSITIVITY

    notes = []
    n = len({r for r, _ in measured})
    ce = [(e.control_error, r) for r, e in measured if math.isfinite(e.control_error)]
    if ce:
        low, who = min(ce, key=lambda x: x[0])
        brake = [e.extra.get("steer_brake_fraction", math.nan) for _, e in measured]
        brake = [b for b in brake if math.isfinite(b)]
        pooled = [e.extra.get("ce_pooled", math.nan) for _, e in measured]
        pooled = [p for p in pooled if math.isfinite(p)]
        b_d = REFERENCE_SENSITIVITY
        uncut = [
            (e.control_error, r)
            for r, e in measured
            if math.isfinite(e.control_error) and float(r["creep_speed"]) == math.inf
        ]
        uncut_note = ""
        if uncut:
            low_u, who_u = min(uncut, key=lambda x: x[0])
            uncut_note = (
                " The cut alone is not what holds it up: with the drive never cut "
                f"(`creep_speed=inf`, brake and drive together) the lowest is {low_u:.3f}"
                + (" (the reading above)." if who_u == who else f" (`{who_u.spec}`).")
            )
        notes.append(
            f"**Control error level (Eq. 10)**: the paper's cells are 0.085–0.211; the lowest of "
            f"the {n} readings measured is {low:.3f} (`{who.spec}`), the pooled form "
            f"Σ|e′|/Σ|e| no lower than {min(pooled):.3f}. Two mechanisms hold it near 1: the "
            f"steering brake fires in {100 * min(brake):.0f}–{100 * max(brake):.0f} % of the "
            "frames, and while it brakes (with the drive cut, today's rule) the error left one "
            "frame later is at least the error before (ratio ≥ 1); and the plant's one-frame "
            "gain is small — a newton-metre of total torque changes the speed by "
            f"{b_d:.4f} m/s per frame, so even a pure proportional step with Table 4's Kp "
            f"leaves |1 − b_d Kp| = {abs(1 - b_d * 20):.2f} of the error (total-torque gains) or "
            f"{abs(1 - b_d * 80):.2f} (per-wheel gains), before torque limits.{uncut_note} The "
            "paper's 0.11–0.21 needs a loop that removes 80–90 % of the error every frame; no "
            "reading of the options here produces that."
            if pooled and brake
            else f"Control error: lowest {low:.3f}."
        )
    arriving = [(r, e) for r, e in measured if arrival_shortfall(e) == 0.0]
    z_of = {r: zscores(e, targets) for r, e in arriving}
    explain = {
        "alpha_growth": " Readings in which R takes every perceived obstacle within today's 4 m "
        "leave high-α runs stuck (Eq. 2's S is a cosine: a far obstacle repels as much as a "
        "near one, and with α > β the robot backs away); limiting R to 2 m "
        "(`perception_range=2` or `repulsion_obstacles=2`) is what lets them arrive.",
        "period_change": " With an Eq. 10 ratio near 1 there is little to fall.",
        "pid_change": "",
    }
    labels = {
        "period_change": "Control error vs period (5 → 50)",
        "pid_change": "Fixed → adaptive (Table 5)",
        "alpha_growth": "Travel time vs α",
    }
    for term in CLAIM_TERMS:
        # Estimates and PaperTargets name each claim (and its standard error) by its term.
        label, paper = labels[term], getattr(targets, term)

        def value(e: Estimates, term: str = term) -> float:
            return getattr(e, term)

        def se(e: Estimates, term: str = term) -> float:
            return getattr(e, f"{term}_se")

        every = [(value(e), r) for r, e in measured if math.isfinite(value(e))]
        own = [(r, e) for r, e in arriving if math.isfinite(value(e))]
        if not every:
            notes.append(f"**{label}**: not measurable in any reading.")
            continue
        nearest, who_x = min(every, key=lambda x: abs(x[0] - paper))
        text = (
            f"**{label}** (paper {_fmt(paper, pct=True)}): over the {n} readings measured the "
            f"nearest is {_fmt(nearest, pct=True)} (`{who_x.spec}`)"
        )
        if own:
            r, e = min(own, key=lambda x: abs(z_of[x[0]][term]))
            z = z_of[r][term]
            text += (
                f"; among those whose every set arrives, the closest is {_fmt(value(e), pct=True)} "
                f"± {100 * se(e):.1f} % (z = {z:+.1f}, `{r.spec}`), so a reading "
                + ("reaches it on the screen design." if abs(z) < 2 else "does not reach it.")
            )
        else:
            text += "; no reading whose every set arrives measured it."
        notes.append(text + explain[term])
    joint = [r for r in z_of if all(abs(z_of[r][t]) < 2 for t in CLAIM_TERMS)]
    if arriving:
        notes.append(
            "**The three claims together**: "
            + (
                f"{len(joint)} of the {len(arriving)} arriving readings have all three within "
                f"2 z on the screen design (e.g. `{joint[0].spec}`)."
                if joint
                else f"none of the {len(arriving)} readings whose every set arrives has all "
                "three within 2 z of the paper on the screen design; a reading that reaches one "
                "claim misses another (the second candidate above is the closest on the three)."
            )
        )
    return notes


def _options_section(doc: ReportDocument) -> None:
    doc.h(2, "The options")
    doc.p(
        "Each choice the paper's text leaves open, as a named option of "
        "`gaavoid_cosim.experiments.readings` (settable as `RunConfig(reading=...)`, "
        "`gaavoid run --reading`, `gaavoid sweep --reading` or a sweep grid's `reading` axis). "
        "Today's value is the project's default reading (docs/decisions.md)."
    )
    doc.table(
        ["option", "decision", "today", "plausible values", "why"],
        [
            [
                f"`{o.name}`",
                o.decision,
                o.text(o.default) + (f" {o.unit}" if o.unit else ""),
                ", ".join(o.text(v) for v in o.plausible),
                o.why,
            ]
            for o in OPTIONS.values()
        ],
    )


#: The PID readings the stability-window section shows: (label, reading).
WINDOW_READINGS = (
    ("today (total torque, per second)", "today"),
    ("per-wheel gains", "gain_basis=per-wheel"),
    ("per-frame PID", "pid_time=frame"),
    ("per-frame PID, per-wheel gains", "pid_time=frame,gain_basis=per-wheel"),
)
#: Wheel radii marked in the window figure, m.
WINDOW_RADII = (0.05, 0.08, 0.1, 0.2)


def _window_figure(windows: Sequence[tuple[str, StabilityWindow]]) -> bytes:
    from matplotlib.figure import Figure

    from gaavoid_cosim.experiments.stability_window import plant_gain

    fig = Figure(figsize=(10.5, 3.8))
    left, right = fig.subplots(1, 2)
    for label, w in windows:
        (line,) = left.semilogx(w.b, w.radius, label=label)
        inside = w.b < w.b_max
        right.semilogx(w.b[inside], w.second[inside], color=line.get_color(), label=label)
    for ax in (left, right):
        for r in WINDOW_RADII:
            b = plant_gain(r)[1]
            ax.axvline(b, color="0.6", lw=0.8, ls=":")
            ax.text(
                b,
                0.03,
                f"r_w={r:g} m ",
                transform=ax.get_xaxis_transform(),
                fontsize=7,
                rotation=90,
                ha="right",
                va="bottom",
                color="0.4",
            )
        ax.set_xlim(1e-4, 0.2)
        ax.set_xlabel("plant gain b_d, m/s per N.m of total torque per frame")
    left.axhline(1.0, color="k", lw=0.8)
    left.set_ylim(0.85, 1.3)
    left.set_ylabel("largest closed-loop pole |z|")
    left.set_title("Stable where the largest pole is below 1")
    right.set_ylabel("second-largest pole |z| (stable gains only)")
    right.set_title("The slow poles inside the window")
    left.legend(fontsize=7, loc="upper left")
    return _png(fig)


def _window_section(doc: ReportDocument) -> None:
    """The speed loop's stability window for the PID readings (wheel radius, gain units)."""
    windows = [(label, stability_window(spec)) for label, spec in WINDOW_READINGS]
    doc.h(2, "The speed loop's stability window")
    doc.p(
        "Which plants Table 4's PID keeps stable depends on the reading of its units. At a "
        "cruise of 1 m/s the reference plant's speed obeys v(k+1) = a_d v(k) + b_d u(k) over a "
        "frame, u the total drive torque, with b_d = (1 − a_d) / (b_v r_w) ≈ h / (r_w m_eff): "
        "the speed one newton-metre buys in one frame (0.0083 m/s with today's 0.1 m wheels, "
        "0.0145 with 0.05 m). With the PID exactly as implemented (per-wheel gains 4×; per "
        "frame Ki/h and Kd·h with no derivative filter), limits off, the closed loop's poles "
        "are the roots of D(z⁻¹)(1 − a_d z⁻¹) + b_d z⁻¹ N(z⁻¹). The window is the range "
        "0 < b_d < b_max over which every pole is inside the unit circle, found on a "
        "logarithmic grid of 400 gains from 1e-4 to 1 and refined by bisection "
        "(`gaavoid_cosim.experiments.stability_window.stability_window`): measured "
        "numerically, not proven. A smaller wheel raises b_d, so each window is also a "
        "smallest stable wheel radius; torque limits do not enter the linear loop (they bound "
        "an unstable loop's swing, they do not stabilise it). The section *Proof where "
        "reproduction fails* certifies the total-torque windows with Jury's conditions "
        "(0.02254 per second, 0.05485 per frame, as here); this one adds the per-wheel "
        "readings and each window's wheel radii, and is the test `--in-window` searches with."
    )
    doc.table(
        [
            "reading",
            "Kp, Ki, Kd (SI, total)",
            "T_f, s",
            "b_max",
            "Kp·b_max",
            "smallest stable r_w, m",
            "today's r_w = 0.1 m",
            "second pole inside",
        ],
        [
            [
                label,
                f"{w.kp:g}, {w.ki:g}, {w.kd:.3g}",
                f"{w.tf:g}",
                _fmt(w.b_max, 4),
                _fmt(w.kp_b_max, 3),
                _fmt(w.radius_min, 3) if math.isfinite(w.radius_min) else "none in 0.03-0.2",
                "stable" if w.stable else "**unstable**",
                f"{_fmt(w.slow_poles[0], 3)}–{_fmt(w.slow_poles[1], 3)}",
            ]
            for label, w in windows
        ],
    )
    doc.figure(
        "stability_window",
        _window_figure(windows),
        "Left: the largest closed-loop pole modulus of the speed loop against the plant gain "
        "b_d for each reading of the PID's units; the loop is stable below the black line. "
        "Dotted: b_d of four wheel radii. Right: inside each window, the second-largest pole: "
        "with the per-second PID two poles stay near 1 at every stable gain, so the error a "
        "frame leaves decays slowly whatever the wheels.",
    )


def _estimate_row(label: str, est: Estimates, total: float) -> list[str]:
    return [
        label,
        _fmt(est.control_error),
        _fmt(est.period_change, pct=True),
        _fmt(est.pid_change, pct=True),
        _fmt(est.alpha_growth, pct=True),
        f"{100 * est.arrival:.0f} %" if math.isfinite(est.arrival) else "n/a",
        _fmt(est.travel_time, 1),
        _fmt(est.collisions, 2),
        _fmt(est.extra.get("ce_pooled", math.nan)),
        _fmt(est.extra.get("steer_brake_fraction", math.nan), 2),
        f"{total:.1f}",
    ]


_ESTIMATE_HEADER = [
    "reading",
    "control error",
    "period 5→50",
    "fixed→adaptive",
    "per 0.1 α",
    "arrived",
    "travel time s",
    "collisions",
    "Eq. 10 pooled",
    "steer-brake frames",
    "loss",
]


def _paper_row(targets: PaperTargets) -> list[str]:
    ce = float(np.mean([v[0] for v in targets.table3.values()]))
    tt = float(np.mean([v[1] for v in targets.table3.values()]))
    co = float(np.mean([v[2] for v in targets.table3.values()]))
    return [
        "**paper**",
        _fmt(ce),
        _fmt(targets.period_change, pct=True),
        _fmt(targets.pid_change, pct=True),
        _fmt(targets.alpha_growth, pct=True),
        "100 %",
        _fmt(tt, 1),
        _fmt(co, 2),
        "–",
        "–",
        "–",
    ]


def build_fidelity_report(config: FidelityConfig | None = None) -> FidelityReport:
    """Run what is missing of the fidelity study and write the report.

    Parameters
    ----------
    config : FidelityConfig, optional
        Budgets, seeds and paths; default :class:`FidelityConfig()`.

    Returns
    -------
    FidelityReport
    """
    from gaavoid_cosim.experiments.runner import default_plant_path

    config = config if config is not None else FidelityConfig()
    started = time.perf_counter()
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
            confirmed.append((loss_of(est, targets)[0], reading, est))
        # The arrival target first (on all four seeds), then the loss.
        confirmed.sort(key=lambda x: (arrival_shortfall(x[2]) > 0, x[0]))
        best = confirmed[0][1] if confirmed else base.reading
        held: dict[str, SweepResults | None] = {}
        for name in ("table3", "table5", "alpha"):
            for suffix in ("", "-calibrated"):
                key = name + suffix
                held[key] = (
                    _held_out(key, config, plant)
                    if config.held_out
                    else _load_held_out(key, config)
                )
        # The second candidate: the reading closest to the paper's three claims alone.
        claims_confirmed = []
        measured = so_far + [(t.reading, t.estimates) for t in claims_trials]
        for reading in claims_ranking(measured, targets)[: config.confirm]:
            est = on_both_seed_sets(reading)
            claims_confirmed.append((claims_loss(est, targets), reading, est))
        claims_confirmed.sort(key=lambda x: (arrival_shortfall(x[2]) > 0, x[0]))
        claims = next((r for _, r, e in claims_confirmed if arrival_shortfall(e) == 0.0), None)
        if claims is not None and claims != preset:
            for name in ("table3", "table5", "alpha"):
                held[f"{name}-claims"] = (
                    _held_out(name, config, plant, claims)
                    if config.held_out
                    else _load_held_out(name, config, claims)
                )
        rollout_rows = (
            _rollout_check(config, preset, executor, cache, plant)
            if config.rollout_seeds > 0
            else []
        )

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    today_report = _verdicts(held["table3"], held["table5"], held["alpha"], out / "today")
    best_report = _verdicts(
        held["table3-calibrated"],
        held["table5-calibrated"],
        held["alpha-calibrated"],
        out / "calibrated",
    )
    claims_report = _verdicts(
        held.get("table3-claims"),
        held.get("table5-claims"),
        held.get("alpha-claims"),
        out / "claims-closest",
    )

    doc = ReportDocument()
    doc.h(1, "Which reading of the paper reproduces its numbers?")
    doc.p(
        "The paper leaves several choices open (the units of its PID gains, the torque limits, "
        "the brake rule's gain, trigger and drive cut, the VO's size, the GA's size, which "
        "obstacles enter the "
        "repulsion and how its safety term S reads, the perception, the obstacles' "
        "speeds, the plant's losses). Each is an option here; a *reading* is one value for each. "
        "This report screens every option against the paper's published numbers, calibrates "
        "the combination closest to them, and compares today's reading with the calibrated one "
        "on seeds held out of both steps."
    )
    verdict_slot = len(doc.blocks)
    _options_section(doc)
    _window_section(doc)

    # -- method
    doc.h(2, "Method and loss")
    doc.p(
        f"Screen and calibration design: periods {', '.join(map(str, config.periods))} × "
        f"Table 2 sets {', '.join(map(str, config.sets))} × fixed and adaptive PID × seeds "
        f"{', '.join(map(str, config.screen_seeds))} = {len(design)} runs per reading, each "
        f"cut at {config.horizon:g} s (the paper's longest travel time is 23 s; a run still on "
        "its way counts as not arrived). Held-out comparison: the named sweeps on seeds "
        f"{_seeds_text(config.held_out_seed_range('table3'))} (Table 3) and "
        f"{_seeds_text(config.held_out_seed_range('alpha'))} (Table 5, α), which no step of the "
        "study used, with the full 60 s. Table 5 runs at period "
        f"{config.table5_period} with weight set {config.table5_set} (the paper does not say "
        "which; `--table5-period`, `--table5-set`)."
    )
    doc.p(
        "Loss: the squared distance of each claim to the paper in units of the combined "
        "uncertainty, z = (ours − paper) / √(se_ours² + se_paper²), averaged over six claims — "
        "the control error, travel time and collisions of every Table 3 cell of the design "
        "(log scale for the first two), the control-error change from period 5 to 50, the "
        "change from fixed to adaptive gains and the travel-time growth per 0.1 α — plus "
        "((0.95 − arrived)/0.05)² when the worst Table 2 set has fewer than 95 % of its runs "
        "reaching the goal (the target is stated per set; the calibration also treats it as a "
        "constraint). The paper "
        "gives no spread; its own scatter stands for it: a Table 3 cell's residual about a "
        f"period + set model is {targets.cell_log_sd_error:.3f} in log control error, "
        f"{targets.cell_log_sd_time:.3f} in log travel time and "
        f"{targets.cell_sd_collisions:.2f} collisions; the period change's standard error over "
        f"its six sets is {targets.period_change_se:.3f}; the α growth's "
        f"({_fmt(targets.alpha_growth, pct=True)} by our estimator on its Table 3; the abstract "
        f"says +9.54 %) {targets.alpha_growth_se:.3f} over its periods; Table 5's "
        f"{_fmt(targets.pid_change, pct=True)} gets {targets.pid_change_se:.3f}, its gap to the "
        "abstract's −13.6 %. A reading the paper is consistent with scores about 1 per term; "
        "why squared z: it weighs each claim by how precisely both sides know it, and a claim "
        "we cannot measure (no arrival to time) counts z = 10."
    )

    # -- screen
    doc.h(2, "Screen: which option moves which claim")
    doc.p(
        "Each row changes one option from today's reading. Columns: the measured claims "
        "(means over the design's adaptive runs; changes as ratios of paired means), the "
        "share of runs arriving within the horizon, the pooled Eq. 10 ratio "
        "(Σ|e′|/Σ|e|, the error left per unit of error), the share of frames in which the "
        "steering brake fires, and the loss."
    )
    doc.table(
        _ESTIMATE_HEADER,
        [_paper_row(targets)]
        + [
            _estimate_row(f"{e.option}={e.value}" if e.option else "**today**", e.estimates, e.loss)
            for e in entries
        ],
    )
    doc.figure(
        "screen",
        _screen_figure(entries, targets),
        "Signed distance of each claim to the paper (z) for today's reading and each "
        "one-option change; blue below the paper, red above, |z| clipped at 10. A cell in "
        "which no run arrives counts +10 in travel time (slower than any), an α growth that "
        "cannot be fitted because no high-α run arrives +10, arrival the shortfall below 95 % "
        "in units of 5 %.",
    )
    movers = []
    for term in LOSS_TERMS:
        z0 = zscores(base.estimates, targets)[term]
        shifts = sorted(
            ((abs(zscores(e.estimates, targets)[term]) - abs(z0), e) for e in entries if e.option),
            key=lambda x: x[0],
        )
        if shifts and shifts[0][0] < -1.0:
            d, e = shifts[0]
            movers.append(
                f"{TERM_LABELS[term]}: `{e.option}={e.value}` brings it closest "
                f"(|z| {abs(z0):.1f} → {abs(z0) + d:.1f})"
            )
        else:
            movers.append(f"{TERM_LABELS[term]}: no single option brings it closer by 1 z")
    doc.items(movers)

    # -- calibration
    doc.h(2, "Calibration")
    if trials:
        size = math.prod(len(v) for v in space.values())
        coverage = 100 * len({t.reading for t in trials}) / size
        doc.p(
            f"Space: the options that moved the screen's loss by more than "
            f"{config.space_threshold:g} — "
            + ", ".join(
                f"`{n}` ∈ {{{', '.join(OPTIONS[n].text(v) for v in space[n])}}}"
                for n in space_names
            )
            + f" ({size} combinations); the others keep "
            + (
                "today's value; only readings whose speed loop lies inside its stability "
                "window were run (`--in-window`; the others were told to the sampler as "
                "pruned, each costing a trial). "
                if config.in_window
                else "today's value. "
            )
            + f"Optuna TPE (seed {config.calibration_seed}), {len(trials)} trials "
            f"(the budget), the first one the combination of each option's best screen value. "
            f"The {len(confirmed)} best distinct readings by the loss — of this search and of "
            "the second one below, on the same design — were then re-measured on seeds "
            f"{', '.join(map(str, config.confirm_seeds))} as well, and among those whose every "
            "Table 2 set arrives in ≥ 95 % of the runs over both seed sets, the lowest loss "
            "picked (against the winner's curse of a small design; the sampler is told the "
            "arrival shortfall as a constraint, and trials that meet it rank first). This is a "
            "partial "
            f"search: it covers {coverage:.2g} % of the space."
        )
        doc.figure(
            "calibration",
            _calibration_figure(
                [("search on the loss", trials), ("search on the claims", rescored)], base.loss
            ),
            "Loss of each trial of the two searches on the screen seeds (the second search "
            "minimised the three claims; its trials are shown by their loss) and the best so far "
            "of each. The preset is picked after the confirmation seeds, below.",
        )
        doc.table(
            _ESTIMATE_HEADER,
            [_estimate_row(f"`{r.spec}` (confirmed)", est, total) for total, r, est in confirmed]
            + [
                _estimate_row(f"`{t.reading.spec}`", t.estimates, t.loss)
                for t in [
                    t
                    for i, t in enumerate(ranked)
                    if t.reading not in [u.reading for u in ranked[:i]]
                ][:5]
            ],
        )
    else:
        doc.p("No calibration ran (empty space or no budget).")
    same = best == preset
    doc.p(
        f"Best reading of this study: `{best.spec}`. The packaged preset `paper-calibrated` is "
        f"`{preset.spec}`"
        + (
            " — the same."
            if same
            else " — a different reading (the preset is what the named sweeps run; rerun the study "
            "with the preset's budget to reproduce it, or update the preset)."
        )
    )

    # -- the second candidate
    doc.h(2, "A second candidate: closest to the three claims alone")
    if claims_confirmed:
        preset_claims = next(
            (claims_loss(est, targets) for _, r, est in confirmed if r == preset), math.nan
        )
        doc.p(
            "The loss weighs Table 3's levels (control error, travel time, collisions per cell) "
            "as much as the paper's three claims; the claims alone are what the paper states in "
            "words. A second search minimised them alone: Optuna TPE over the same space with "
            f"the same seed and arrival constraint, {len(claims_trials)} trials, the first the "
            "arriving reading closest to the claims so far, the objective the mean squared z of "
            "the three claims. Among every reading measured (screen and both searches) whose "
            "every set arrived, the "
            f"{len(claims_confirmed)} closest to the three claims (mean squared z of the period, "
            "fixed → adaptive and α claims) were re-measured on the confirmation seeds too, and "
            "the closest over the four seeds among those still arriving is run on the held-out "
            "seeds beside the preset. It is chosen by a rule on the calibration seeds alone; it "
            "is not the preset, because the study's loss ranks the readings."
        )
        doc.table(
            ["reading", "claims z² (4 seeds)", *_ESTIMATE_HEADER[1:]],
            [
                [f"`{r.spec}`", f"{c:.1f}", *_estimate_row("", est, loss_of(est, targets)[0])[1:]]
                for c, r, est in claims_confirmed
            ],
        )
        doc.p(
            f"Picked: `{claims.spec}`"
            + (
                " — the preset itself."
                if claims == preset
                else f"; the preset's claims z² over the same four seeds is {preset_claims:.1f}."
            )
            if claims is not None
            else "None of them arrived on the confirmation seeds."
        )
    else:
        doc.p("No reading measured had every set arriving: no second candidate.")

    # -- held-out comparison
    doc.h(2, "Held-out comparison: today's reading and paper-calibrated")
    if best_report is None and today_report is None:
        doc.p("The held-out sweeps have not run (`--no-held-out`).")
    rows_v = []
    columns = [("today", today_report), ("paper-calibrated", best_report)]
    if claims_report is not None:
        columns.append(("claims-closest", claims_report))
    header_v = ["claim", "paper"] + [f"{label} (held out)" for label, _ in columns]
    if today_report is not None or best_report is not None:
        by_label = {
            label: {v.claim: v for v in (rep.verdicts if rep else [])} for label, rep in columns
        }
        for claim in list(dict.fromkeys(c for vs in by_label.values() for c in vs)):
            found = [vs[claim] for vs in by_label.values() if claim in vs]
            cells = []
            for label, _ in columns:
                v = by_label[label].get(claim)
                cells.append(f"{v.measured.text()} — {v.outcome}" if v else "n/a")
            rows_v.append([claim, _fmt(found[0].paper_value, pct=True), *cells])
        doc.table(header_v, rows_v)
        for label, rep in columns:
            if rep is not None:
                doc.p(
                    f"The full paper report under {label}'s reading: `{rep.html.relative_to(out)}`."
                )
    arrival_rows = []
    for key, label in (
        ("table3", "today"),
        ("table3-calibrated", "paper-calibrated"),
        ("table3-claims", "claims-closest"),
    ):
        res = held.get(key)
        if res is None:
            continue
        for k, cell in _by_set(res):
            arrived = [r for r in cell if r["success"]]
            arrival_rows.append(
                [
                    label,
                    f"Set {k}",
                    f"{len(arrived)}/{len(cell)}",
                    f"{100 * len(arrived) / len(cell):.0f} %",
                    _fmt(float(np.mean([r["travel_time"] for r in arrived])), 1)
                    if arrived
                    else "n/a",
                    _fmt(
                        float(
                            np.mean(
                                [
                                    r["control_error_paper"]
                                    for r in cell
                                    if r["control_error_paper"] is not None
                                ]
                            )
                        )
                    ),
                    _fmt(float(np.mean([r["collisions"] for r in cell])), 2),
                    _fmt(float(np.mean([r.get("wall_contacts") or 0 for r in cell])), 2),
                    f"{sum(1 for r in cell if r.get('left_plane'))}/{len(cell)}",
                ]
            )
    if arrival_rows:
        doc.p(
            "Table 3 per weight set (all periods, held-out seeds): the target is ≥ 95 % of "
            "the runs reaching the goal within 60 s. Collisions and wall contacts are onsets "
            "per run (obstacles and the plane's walls, counted apart); left plane: runs whose "
            "centre went through a wall (each a failure, ended there)."
        )
        doc.table(
            [
                "reading",
                "set",
                "arrived",
                "share",
                "travel time s",
                "control error",
                "collisions",
                "wall contacts",
                "left plane",
            ],
            arrival_rows,
        )
    cell_rows = _cell_rows(held.get("table3"), held.get("table3-calibrated"), targets)
    if cell_rows:
        doc.p(
            "Table 3 cell by cell (held-out seeds): the paper's value, today's and the calibrated "
            "reading's means, and the calibrated reading's distance z to the paper (control error "
            "and travel time on the log scale, with the paper's cell uncertainty and ours; "
            "travel time over the arrived runs, arrived/runs beside it)."
        )
        doc.table(
            [
                "period",
                "set",
                "control error paper",
                "today",
                "calibrated",
                "z",
                "travel time paper",
                "today",
                "calibrated",
                "z",
                "collisions paper",
                "today",
                "calibrated",
                "z",
            ],
            cell_rows,
        )
    if held.get("table3") is not None or held.get("table3-calibrated") is not None:
        doc.figure(
            "cells",
            _cells_figure(held.get("table3"), held.get("table3-calibrated")),
            "Table 3 cell means against the paper's: today's reading and the calibrated "
            f"one (held-out seeds {_seeds_text(config.held_out_seed_range('table3'))}). On the "
            "diagonal, a cell equals the paper's.",
        )
    if held.get("alpha") is not None or held.get("alpha-calibrated") is not None:
        doc.figure(
            "alpha",
            _alpha_figure(held.get("alpha"), held.get("alpha-calibrated")),
            "Travel time vs alpha, held-out seeds "
            f"{_seeds_text(config.held_out_seed_range('alpha'))}, and the paper's Table 3.",
        )

    # -- what does not match
    doc.h(2, "What still does not match, and why")
    doc.items(_mismatch_notes(measured, targets, preset))
    add_ratio_bound_section(doc)  # the proof where reproduction fails (Eq. 10 ratio)

    # -- rollout
    doc.h(2, "The rollout planner under the calibrated reading")
    changed = [o for o in SAFETY_OPTIONS if o in dict(preset.values)]
    perceives = [k for k, _ in preset.values if k.startswith("perception")]
    what = (
        f"`paper-calibrated` changes {', '.join(f'`{o}`' for o in changed)} (torque limits or "
        "the brake rule, which the rollout planner's closed loop and its predictions share; "
        "its emergency brake uses the brake limit)"
        + (
            f" and what the planners perceive ({', '.join(f'`{o}`' for o in perceives)})"
            if perceives
            else ""
        )
        if changed
        else "`paper-calibrated` changes no torque limit and not the brake rule, but it changes "
        "what the planners perceive"
        if perceives
        else "`paper-calibrated` changes no torque limit, brake rule or perception"
    )
    if rollout_rows:
        doc.p(
            f"{what}. The dynamics-aware `rollout` planner on the paper scenario, seeds "
            f"0–{config.rollout_seeds - 1} (60 s), under both readings:"
        )
        doc.table(
            [
                "reading",
                "reached",
                "no contact",
                "onsets/run",
                "left plane",
                "travel time s",
                "min clearance m",
            ],
            rollout_rows,
        )
    else:
        doc.p(f"{what}; the rollout check did not run (`--rollout-seeds 0`).")

    # -- verdict summary up front
    summary = ReportDocument()
    summary.h(2, "Summary")
    summary.p(
        f"Best reading of this study: `{best.spec}` (loss {confirmed[0][0]:.1f} over the "
        f"screen and confirmation seeds; today's reading {base.loss:.1f} on the screen seeds). "
        f"The packaged preset `paper-calibrated`: `{preset.spec}`"
        + (" (the same)." if best == preset else " (a different one).")
        if confirmed
        else f"Today's reading on the screen design: loss {base.loss:.1f}."
    )
    if rows_v:
        summary.table(header_v, rows_v)

    targets_notes = []
    t3b = held.get("table3-calibrated")
    if t3b is not None:
        shares = _set_shares(t3b)
        short = [f"Set {k} {100 * sh:.0f} %" for k, sh in shares if sh < 0.95]
        targets_notes.append(
            "Arrival within 60 s under `paper-calibrated`, held-out Table 3: "
            + ", ".join(f"Set {k} {100 * sh:.0f} %" for k, sh in shares)
            + (
                " — target (≥ 95 % for every set) met."
                if not short
                else f" — target (≥ 95 % for every set) **not met** for {', '.join(short)}."
            )
        )
    if best_report is not None:
        hit = [v for v in best_report.verdicts if v.outcome == "reproduced"]
        targets_notes.append(
            f"Claims whose 95 % interval holds the paper's number under `paper-calibrated`: "
            f"{len(hit)} of {len(best_report.verdicts)}"
            + (
                f" ({'; '.join(v.claim for v in hit)})."
                if hit
                else ". None of the three sizes is reached: the section *What still does not "
                "match* names the paper numbers no reading of these options produces, with "
                "the best value any measured reading gave."
            )
        )
    if claims_report is not None and claims is not None:
        hit_c = [v for v in claims_report.verdicts if v.outcome == "reproduced"]
        t3c = held.get("table3-claims")
        short_c = (
            [k for k, sh in _set_shares(t3c) if sh < ARRIVAL_TARGET] if t3c is not None else []
        )
        targets_notes.append(
            f"The second candidate (closest to the three claims alone, `{claims.spec}`): "
            f"{len(hit_c)} of {len(claims_report.verdicts)} claims' intervals hold the paper's "
            "number held out"
            + (f" ({'; '.join(v.claim for v in hit_c)})" if hit_c else "")
            + (
                f"; arrival below 95 % for set(s) {', '.join(map(str, short_c))}."
                if short_c
                else "; every set arrives in ≥ 95 % of its runs."
            )
        )
    if len(rollout_rows) == 2:
        today_row, cal_row = rollout_rows
        worse = (
            float(cal_row[3]) > float(today_row[3])
            if "n/a" not in (cal_row[3], today_row[3])
            else True
        )
        targets_notes.append(
            (
                f"Its price in safety: the rollout planner runs without contact in {cal_row[2]} "
                f"seeds under `paper-calibrated` ({cal_row[3]} contact onsets per run), in "
                f"{today_row[2]} under today's reading — a reading for comparing with the paper, "
                "not a setting to drive with (section *The rollout planner*)."
            )
            if worse
            else (
                f"Safety: the rollout planner runs without contact in {cal_row[2]} seeds under "
                f"`paper-calibrated` ({cal_row[3]} contact onsets per run) and {today_row[2]} "
                "under today's reading: the reading's brake rule costs it nothing on this check "
                "(section *The rollout planner*)."
            )
        )
    summary.items(targets_notes)
    doc.blocks[verdict_slot:verdict_slot] = summary.blocks
    doc.h(2, "Reproduce")
    doc.p(
        f"`gaavoid report fidelity --jobs {config.jobs} --trials {config.trials}` (this report; "
        f"{time.perf_counter() - started:.0f} s this time, most runs cached), "
        "`gaavoid sweep table3-calibrated`, `gaavoid sweep table5-calibrated`, "
        "`gaavoid sweep alpha-calibrated`, `gaavoid run --reading paper-calibrated`."
    )

    html_path, md_path, figures = doc.write(
        out, "Which reading of the paper reproduces its numbers?"
    )
    verdicts = {
        "today": today_report.verdicts if today_report else [],
        "paper-calibrated": best_report.verdicts if best_report else [],
    }
    if claims_report is not None:
        verdicts["claims-closest"] = claims_report.verdicts
    return FidelityReport(html_path, md_path, figures, best, preset, verdicts, claims)
