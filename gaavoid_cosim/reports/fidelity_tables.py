"""The fidelity report's tables and notes: rows of estimates, Table 3 cell by cell, mismatches.

Each function turns data of :class:`~gaavoid_cosim.studies.fidelity.FidelityStudy`
into table rows or sentences for :class:`~gaavoid_cosim.reports.document.ReportDocument`;
the z of a Table 3 cell and the nearest value of a claim over the readings measured
are the only numbers derived here, from what the study measured.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gaavoid_cosim.experiments.fidelity import (
    CLAIM_TERMS,
    Estimates,
    PaperTargets,
    arrival_shortfall,
    zscores,
)
from gaavoid_cosim.experiments.readings import OPTIONS, Reading
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import fixed as _fmt
from gaavoid_cosim.studies.fidelity import CellComparison

__all__ = [
    "ESTIMATE_HEADER",
    "TERM_LABELS",
    "cell_rows",
    "estimate_row",
    "mismatch_notes",
    "options_section",
    "paper_row",
]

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


def cell_rows(cells: Sequence[CellComparison]) -> list[list[str]]:
    """Table 3 cell by cell: the paper, today's and the calibrated means, the calibrated z."""

    def z(value: float) -> str:
        return f"{value:+.1f}" if math.isfinite(value) else "n/a"

    out = []
    for c in cells:
        (ce_p, tt_p, co_p), (ce_t, tt_t, co_t) = c.paper, c.today
        (ce_b, tt_b, co_b), (z_ce, z_tt, z_co) = c.calibrated, c.z
        t_arr = f" ({c.today_arrived}/{c.today_runs})" if c.today_runs else ""
        out.append(
            [
                str(c.period),
                f"Set {c.set}",
                f"{ce_p:.3f}",
                _fmt(ce_t),
                _fmt(ce_b),
                z(z_ce),
                f"{tt_p:.1f}",
                _fmt(tt_t, 1) + t_arr,
                _fmt(tt_b, 1) + f" ({c.calibrated_arrived}/{c.calibrated_runs})",
                z(z_tt),
                f"{co_p:.1f}",
                _fmt(co_t, 1),
                _fmt(co_b, 1),
                z(z_co),
            ]
        )
    return out


def mismatch_notes(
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


def options_section(doc: ReportDocument) -> None:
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


def estimate_row(label: str, est: Estimates, total: float) -> list[str]:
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


ESTIMATE_HEADER = [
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


def paper_row(targets: PaperTargets) -> list[str]:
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
