"""``gaavoid report fidelity``: which reading of the paper reproduces its numbers.

Renders the fidelity study (:func:`gaavoid_cosim.studies.fidelity.fidelity_study`,
which runs what is missing of the screen, the calibration, the held-out sweeps and
the rollout check) as one self-contained HTML page and its Markdown twin:

1. the options and their plausible values (:data:`~gaavoid_cosim.experiments.readings.OPTIONS`);
2. the screen: which option moves which claim, by how much;
3. the calibration: the loss, the space searched, the budget, the best readings;
4. today's reading and the packaged ``paper-calibrated`` reading on held-out
   seeds (from seed 40 on, seeds no step of the study chose with; the named
   sweeps ``table3``/``table5``/``alpha`` and their ``-calibrated`` twins):
   Table 3 cell by cell, the three claims with the paper report's statistics
   and verdicts (the paper report of each reading is written beside this one),
   what still does not match;
5. the rollout planner under the calibrated reading when it changes a torque
   limit or the brake rule.

The study caches every run, so the report resumes after an interruption and
rebuilds in seconds once everything has run.  The study's names
(:class:`FidelityConfig`, :func:`paper_targets`, :func:`select_space`, ...) are
importable from here as well.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gaavoid_cosim.experiments.fidelity import (
    ARRIVAL_TARGET,
    claims_loss,
)
from gaavoid_cosim.experiments.fidelity import loss as loss_of
from gaavoid_cosim.experiments.readings import OPTIONS, Reading
from gaavoid_cosim.experiments.stability_window import StabilityWindow, stability_window
from gaavoid_cosim.experiments.sweep import SweepResults
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.fidelity_bound import add_ratio_bound_section
from gaavoid_cosim.reports.fidelity_figures import (
    alpha_figure,
    calibration_figure,
    cells_figure,
    screen_figure,
)
from gaavoid_cosim.reports.fidelity_tables import (
    ESTIMATE_HEADER,
    TERM_LABELS,
    cell_rows,
    estimate_row,
    mismatch_notes,
    options_section,
    paper_row,
)
from gaavoid_cosim.reports.paper import PaperReport, Verdict, build_paper_report
from gaavoid_cosim.reports.render import fixed as _fmt
from gaavoid_cosim.reports.render import png as _png
from gaavoid_cosim.studies.fidelity import (
    DEFAULT_OUT,
    DEFAULT_RESULTS,
    DEFAULT_SWEEPS,
    SAFETY_OPTIONS,
    FidelityConfig,
    FidelityStudy,
    RolloutCheck,
    fidelity_study,
    paper_targets,
    select_space,
    set_shares,
)
from gaavoid_cosim.studies.fidelity import held_out_dir as _held_out_dir
from gaavoid_cosim.studies.fidelity import load_held_out as _load_held_out
from gaavoid_cosim.studies.fidelity import run_held_out as _held_out
from gaavoid_cosim.studies.fidelity import table5_condition as _table5_condition

__all__ = [
    "DEFAULT_OUT",
    "DEFAULT_RESULTS",
    "DEFAULT_SWEEPS",
    "SAFETY_OPTIONS",
    "TERM_LABELS",
    "FidelityConfig",
    "FidelityReport",
    "FidelityStudy",
    "build_fidelity_report",
    "fidelity_study",
    "paper_targets",
    "select_space",
]

# Kept importable from here under the names they had when the report computed them.
_REEXPORTED = (_held_out, _held_out_dir, _load_held_out, _table5_condition)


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


def _seeds_text(seeds: range) -> str:
    return f"{seeds.start}–{seeds.stop - 1}" if len(seeds) > 1 else str(seeds.start)


def _verdicts(
    table3: SweepResults | None,
    table5: SweepResults | None,
    alpha: SweepResults | None,
    out: Path,
) -> PaperReport | None:
    """The paper report of one reading's held-out sweeps, written under ``out``."""
    if table3 is None and table5 is None and alpha is None:
        return None
    root = out / "_empty"
    return build_paper_report(root, out, table3=table3, table5=table5, alpha=alpha)


def _rollout_row(check: RolloutCheck) -> list[str]:
    """A row of the rollout table: counts out of the runs, means, or "n/a"."""
    n = check.runs
    return [
        check.label,
        f"{check.reached}/{n}",
        f"{check.no_contact}/{n}",
        f"{check.onsets:.2f}" if check.onsets is not None else "n/a",
        f"{check.left_plane}/{n}",
        f"{check.travel_time:.2f}" if check.travel_time is not None else "n/a",
        f"{check.min_clearance:.3f}" if check.min_clearance is not None else "n/a",
    ]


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


def build_fidelity_report(config: FidelityConfig | None = None) -> FidelityReport:
    """Run what is missing of the fidelity study (:func:`fidelity_study`) and write the report.

    Parameters
    ----------
    config : FidelityConfig, optional
        Budgets, seeds and paths; default :class:`FidelityConfig()`.

    Returns
    -------
    FidelityReport
    """
    config = config if config is not None else FidelityConfig()
    started = time.perf_counter()
    study = fidelity_study(config)
    targets, preset, best, claims = study.targets, study.preset, study.best, study.claims
    entries, base, design = study.entries, study.base, config.design
    space, space_names = study.space, study.space_names
    trials, claims_trials, rescored = study.trials, study.claims_trials, study.rescored
    confirmed, claims_confirmed = study.confirmed, study.claims_confirmed
    held, measured = study.held, study.measured
    rollout_rows = [_rollout_row(c) for c in study.rollout]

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
    options_section(doc)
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
        ESTIMATE_HEADER,
        [paper_row(targets)]
        + [
            estimate_row(f"{e.option}={e.value}" if e.option else "**today**", e.estimates, e.loss)
            for e in entries
        ],
    )
    doc.figure(
        "screen",
        screen_figure(entries, targets),
        "Signed distance of each claim to the paper (z) for today's reading and each "
        "one-option change; blue below the paper, red above, |z| clipped at 10. A cell in "
        "which no run arrives counts +10 in travel time (slower than any), an α growth that "
        "cannot be fitted because no high-α run arrives +10, arrival the shortfall below 95 % "
        "in units of 5 %.",
    )
    movers = [
        f"{TERM_LABELS[m.term]}: `{m.entry.option}={m.entry.value}` brings it closest "
        f"(|z| {abs(m.z_today):.1f} → {m.z_moved:.1f})"
        if m.entry is not None
        else f"{TERM_LABELS[m.term]}: no single option brings it closer by 1 z"
        for m in study.movers
    ]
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
            calibration_figure(
                [("search on the loss", trials), ("search on the claims", rescored)], base.loss
            ),
            "Loss of each trial of the two searches on the screen seeds (the second search "
            "minimised the three claims; its trials are shown by their loss) and the best so far "
            "of each. The preset is picked after the confirmation seeds, below.",
        )
        doc.table(
            ESTIMATE_HEADER,
            [
                estimate_row(f"`{c.reading.spec}` (confirmed)", c.estimates, c.score)
                for c in confirmed
            ]
            + [
                estimate_row(f"`{t.reading.spec}`", t.estimates, t.loss)
                for t in study.distinct_ranked(5)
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
            (claims_loss(c.estimates, targets) for c in confirmed if c.reading == preset),
            math.nan,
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
            ["reading", "claims z² (4 seeds)", *ESTIMATE_HEADER[1:]],
            [
                [
                    f"`{c.reading.spec}`",
                    f"{c.score:.1f}",
                    *estimate_row("", c.estimates, loss_of(c.estimates, targets)[0])[1:],
                ]
                for c in claims_confirmed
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
    arrival_rows = [
        [
            label,
            f"Set {a.set}",
            f"{a.arrived}/{a.runs}",
            f"{100 * a.share:.0f} %",
            _fmt(a.travel_time, 1) if a.travel_time is not None else "n/a",
            _fmt(a.control_error),
            _fmt(a.collisions, 2),
            _fmt(a.wall_contacts, 2),
            f"{a.left_plane}/{a.runs}",
        ]
        for key, label in (
            ("table3", "today"),
            ("table3-calibrated", "paper-calibrated"),
            ("table3-claims", "claims-closest"),
        )
        for a in study.arrival.get(key, ())
    ]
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
    by_cell = cell_rows(study.cells)
    if by_cell:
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
            by_cell,
        )
    if held.get("table3") is not None or held.get("table3-calibrated") is not None:
        doc.figure(
            "cells",
            cells_figure(held.get("table3"), held.get("table3-calibrated")),
            "Table 3 cell means against the paper's: today's reading and the calibrated "
            f"one (held-out seeds {_seeds_text(config.held_out_seed_range('table3'))}). On the "
            "diagonal, a cell equals the paper's.",
        )
    if held.get("alpha") is not None or held.get("alpha-calibrated") is not None:
        doc.figure(
            "alpha",
            alpha_figure(held.get("alpha"), held.get("alpha-calibrated")),
            "Travel time vs alpha, held-out seeds "
            f"{_seeds_text(config.held_out_seed_range('alpha'))}, and the paper's Table 3.",
        )

    # -- what does not match
    doc.h(2, "What still does not match, and why")
    doc.items(mismatch_notes(measured, targets, preset))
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
        f"Best reading of this study: `{best.spec}` (loss {confirmed[0].score:.1f} over the "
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
        shares = set_shares(t3b)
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
        short_c = [k for k, sh in set_shares(t3c) if sh < ARRIVAL_TARGET] if t3c is not None else []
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
