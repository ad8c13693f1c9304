"""``gaavoid report fidelity --preregistration FILE``: the preregistered confirmation, as a report.

Renders, as one HTML page and its Markdown twin:

1. the preregistration: the file's name and sha256, its blocks, loss, constraints, space;
2. the calibration on its block (when run): the trials ranked by the preregistered rule, the
   best reading's loss term by term with each term's share;
3. the confirmation table: each claim with the paper's number, today's reading and the
   frozen preset (estimate and 95 % interval), and whether the paper's number lies inside;
   the targets (plane exits, arrival per set) met or not;
4. the proof section of the Eq. 10 ratio reading (:mod:`gaavoid_cosim.reports.fidelity_bound`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from gaavoid_cosim.experiments.preregistration import Preregistration
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.fidelity_bound import add_ratio_bound_section
from gaavoid_cosim.studies.fidelity_prereg import (
    ClaimRow,
    Confirmation,
    PreregTrial,
    rank_trials,
)

__all__ = [
    "PreregReport",
    "build_prereg_report",
    "claim_table",
    "preregistration_lines",
    "summary_lines",
    "trial_table",
]

#: Claims shown as percentages.
_PERCENT = {"period_change", "pid_change", "alpha_growth", "travel_time_trend", "arrival_per_set"}


@dataclass(frozen=True)
class PreregReport:
    """What :func:`build_prereg_report` wrote."""

    html: Path
    markdown: Path
    sha256: str
    summary: tuple[str, ...]


def _num(claim: str, x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    if claim in _PERCENT:
        return f"{100 * x:+.1f} %" if claim != "arrival_per_set" else f"{100 * x:.0f} %"
    if claim == "left_plane":
        return f"{x:.0f}"
    return f"{x:.3g}"


def _value(claim: str, v: tuple[float, float, float]) -> str:
    est, lo, hi = v
    if not math.isfinite(est):
        return "n/a"
    if claim == "left_plane":
        return f"{est:.0f}"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{_num(claim, est)} (no interval)"
    if claim in _PERCENT and claim != "arrival_per_set":
        return f"{100 * est:+.1f} % [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    if claim == "arrival_per_set":
        return f"{100 * est:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    return f"{est:.3g} [{lo:.3g}, {hi:.3g}]"


def _inside(x: bool | None) -> str:
    return "n/a" if x is None else ("yes" if x else "**no**")


def preregistration_lines(prereg: Preregistration) -> list[str]:
    """The preregistration in a few lines (file, hash, blocks, loss, constraints, space)."""
    space = ", ".join(f"{n} {{{', '.join(v)}}}" for n, v in prereg.options)
    metric = ", ".join(f"{n} {{{', '.join(v)}}}" for n, v in prereg.metric)
    cal, conf = prereg.calibration_block, prereg.confirmation_block
    return [
        f"file `{prereg.path.name}` ({prereg.path}), sha256 `{prereg.sha256}`",
        f"name {prereg.name}, fixed {prereg.date}",
        f"design: sweeps {', '.join(prereg.sweeps)} (their grids, 60 s runs); Table 5 at period "
        f"{prereg.table5_period}, set {prereg.table5_set}",
        f"calibration block: seeds {cal.start}–{cal.stop - 1} per cell; budget {prereg.trials} "
        f"readings measured (TPE, seed {prereg.sampler_seed}; starts {', '.join(prereg.start)}); "
        f"frozen as `{prereg.preset}`",
        f"confirmation block: seeds {conf.start}–{conf.stop - 1} per cell, run once; compared: "
        f"{', '.join(prereg.compare)}",
        "loss: weighted mean of unclipped z² over "
        + ", ".join(f"{t} (w {w:g})" for t, w in zip(prereg.terms, prereg.weights, strict=True)),
        f"constraints: every Table 2 set arrives in ≥ {100 * prereg.arrival_per_set:.0f} % of its "
        f"Table 3 runs; ≤ {prereg.left_plane} runs leave the plane"
        + ("; every loss term measurable" if prereg.measurable else ""),
        f"space: {space}; Eq. 10 forms scored from each run's row: {metric}; "
        f"{'readings outside the speed loop stability window pruned' if prereg.in_window else ''}",
    ]


def trial_table(trials: Sequence[PreregTrial], top: int = 12) -> list[list[str]]:
    """Rows of the calibration's ranked trials (rank, trial, feasible, loss, arrival, exits)."""
    rows = []
    for i, t in enumerate(rank_trials(trials)[:top], start=1):
        worst = min(t.estimates.arrival_by_set.values(), default=math.nan)
        rows.append(
            [
                str(i),
                str(t.number),
                "yes" if t.feasible else f"no ({t.violation:.3g})",
                f"{t.loss.total:.2f}" if math.isfinite(t.loss.total) else "n/a",
                f"{100 * worst:.0f} %" if math.isfinite(worst) else "n/a",
                f"{t.loss.left_plane}/{t.loss.runs}",
                t.reading.spec,
            ]
        )
    return rows


def claim_table(rows: Sequence[ClaimRow], labels: Sequence[str]) -> list[list[str]]:
    """Rows of the confirmation table: claim, which, paper, each reading and whether inside."""
    out = []
    for r in rows:
        line = [r.claim, r.label, _num(r.claim, r.paper) if math.isfinite(r.paper) else "none"]
        for lab in labels:
            line += [_value(r.claim, r.values[lab]), _inside(r.inside[lab])]
        out.append(line)
    return out


def summary_lines(conf: Confirmation) -> list[str]:
    """Per reading: how many judged rows hold the paper's number, and the targets."""
    out = []
    for lab in conf.readings:
        judged = [r for r in conf.rows if r.claim not in ("left_plane", "arrival_per_set")]
        held = sum(1 for r in judged if r.inside[lab])
        countable = sum(1 for r in judged if r.inside[lab] is not None)
        exits = next((r for r in conf.rows if r.claim == "left_plane"), None)
        sets = [r for r in conf.rows if r.claim == "arrival_per_set"]
        met = sum(1 for r in sets if r.inside[lab])
        exit_text = (
            f"{exits.values[lab][0]:.0f} plane exits" if exits is not None else "exits not judged"
        )
        out.append(
            f"{lab}: the paper's number inside the 95 % interval in {held} of {countable} "
            f"judged rows; {exit_text}; {met} of {len(sets)} sets arrive in ≥ 95 % of runs"
        )
    return out


def build_prereg_report(
    prereg: Preregistration,
    out: str | Path,
    *,
    confirmation: Confirmation | None,
    trials: Sequence[PreregTrial] = (),
) -> PreregReport:
    """Write the preregistered report into ``out`` (module doc).

    Parameters
    ----------
    prereg : Preregistration
    out : path
        The report folder.
    confirmation : Confirmation or None
        The judged claims (None: the confirmation has not run; the report says so).
    trials : sequence of PreregTrial
        The calibration's trials (empty: not shown).
    """
    doc = ReportDocument()
    doc.h(1, "The preregistered confirmation of the fidelity study")
    doc.h(2, "Preregistration")
    doc.items([x for x in preregistration_lines(prereg) if x])
    doc.p(
        "Every entry above was fixed in the file before any run on either block; the hash "
        "identifies the exact text. A changed file is a new preregistration with new blocks."
    )
    if trials:
        doc.h(2, "Calibration")
        doc.p(
            f"{len(trials)} readings measured on the calibration block, ranked by the "
            "preregistered rule: readings meeting every constraint first, by loss; then by "
            "the total violation (arrival shortfall + share of runs off the plane + "
            "unmeasured terms), then loss. Each reading is scored in the Eq. 10 form of the "
            "space with the best rank (the form is part of the reading shown)."
        )
        doc.table(
            ["rank", "trial", "feasible", "loss", "worst set arrives", "left plane", "reading"],
            trial_table(trials),
        )
        best = rank_trials(trials)[0]
        doc.p(f"Best: `{best.reading.spec}`. Its loss, term by term (no term is clipped):")
        doc.table(
            ["term", "z", "w z² / Σw", "share of the loss"],
            [
                [
                    k,
                    f"{best.loss.z[k]:+.2f}" if math.isfinite(best.loss.z[k]) else "unmeasured",
                    f"{best.loss.terms[k]:.2f}" if math.isfinite(best.loss.terms[k]) else "—",
                    f"{100 * best.loss.shares[k]:.1f} %"
                    if math.isfinite(best.loss.shares[k])
                    else "—",
                ]
                for k in prereg.terms
            ],
        )
    doc.h(2, "Confirmation")
    summary: tuple[str, ...] = ()
    if confirmation is None:
        doc.p(
            "Not run yet: `gaavoid report fidelity --preregistration FILE --stage confirm` runs "
            "it once the preset is frozen."
        )
    else:
        labels = list(confirmation.readings)
        doc.p(
            "Readings on the confirmation block: "
            + "; ".join(
                f"`{lab}` = `{r.spec}` ({confirmation.runs[lab]} runs)"
                for lab, r in confirmation.readings.items()
            )
            + ". Each claim's interval is the preregistered one; *inside* says whether the "
            "paper's number lies in it (for plane exits and arrival: whether the target is met)."
        )
        header = ["claim", "which", "paper"]
        for lab in labels:
            header += [lab, "inside"]
        doc.table(header, claim_table(confirmation.rows, labels))
        summary = tuple(summary_lines(confirmation))
        doc.items(list(summary))
    doc.h(2, "Proof where reproduction fails")
    add_ratio_bound_section(doc, level=3)
    out = Path(out)
    html, md, _ = doc.write(out, "Preregistered fidelity confirmation")
    return PreregReport(html, md, prereg.sha256, summary)
