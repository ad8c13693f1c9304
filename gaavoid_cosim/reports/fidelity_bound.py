"""The fidelity report's section on the Eq. 10 ratio reading and the speed loop's poles.

:func:`add_ratio_bound_section` renders a
:class:`~gaavoid_cosim.analysis.ratio_bound.RatioBound` (computed by
:func:`~gaavoid_cosim.analysis.ratio_bound.ratio_bound`) into a report document:
what is certified (the stability windows in ``b``, the spectral-radius floor),
what it proves about the ratio and where it stops (short transients), the
computed step readings against the paper's Table 3 range, and one figure.
"""

from __future__ import annotations

import math

from gaavoid_cosim.analysis.ratio_bound import PID_TIME_FORMS, FormBound, RatioBound, ratio_bound
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import png, sig

__all__ = ["add_ratio_bound_section", "ratio_bound_figure"]

_FORM_TEXT = {"second": "per second (T_f = 0.1 s)", "frame": "per frame (no filter)"}


def ratio_bound_figure(bound: RatioBound) -> bytes:
    """PNG: per PID time base, the pole moduli and the ratio readings against ``b``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.2))
    axes = fig.subplots(1, len(PID_TIME_FORMS), sharey=True)
    lo, hi = bound.paper_range
    for ax, form in zip(axes, PID_TIME_FORMS, strict=True):
        fb = bound.forms[form]
        ax.axhspan(lo, hi, color="tab:green", alpha=0.18, label="paper, Table 3 range")
        ax.plot(fb.b, fb.rho, color="k", lw=2, label="largest pole modulus ρ(b)")
        ax.plot(fb.b, fb.rho2, color="0.45", lw=1.2, label="second pole modulus")
        ax.axhline(fb.radius_floor, color="k", ls=":", lw=1, label="certified floor of ρ")
        ax.plot(fb.b, fb.first_ratio, color="tab:red", lw=1, label="first frame |1 − b n₀|")
        for step, style in zip(sorted(bound.steps)[-3:], ("--", "-.", "-"), strict=False):
            ax.plot(
                fb.b,
                fb.step_mean[step],
                ls=style,
                lw=1.2,
                label=f"guarded step reading, {step:g} m/s",
            )
        for r_w, basis, b, inside, _ in bound.plants:
            if inside[form]:
                ax.axvline(b, color="tab:blue", lw=0.6, alpha=0.6)
                ax.text(
                    b,
                    0.3,
                    f" r_w {r_w:g}, {basis}",
                    rotation=90,
                    fontsize=6,
                    va="bottom",
                    ha="right",
                )
        ax.set_xlim(0, fb.window.hi)
        ax.set_ylim(0, 1.25)
        ax.set_xlabel("b seen by the PID, m/s per N.m per frame")
        ax.set_title(f"PID {_FORM_TEXT[form]}: window b < {fb.window.hi:.5f}", fontsize=9)
    axes[0].set_ylabel("ratio (Eq. 10) / pole modulus")
    handles, labels = axes[-1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="upper center", ncol=4, bbox_to_anchor=(0.5, 0.0))
    return png(fig)


def _down(x: float, digits: int = 4) -> str:
    """``x`` rounded down (a lower bound stays a lower bound when printed)."""
    scale = 10**digits
    return f"{math.floor(x * scale) / scale:.{digits}f}"


def _form_row(fb: FormBound, kp: float) -> list[str]:
    n0 = fb.loop.coefficients()[0][0]
    return [
        _FORM_TEXT[fb.loop.pid_time],
        sig(n0, 4),
        f"0 < b < {fb.window.hi:.6f}",
        f"{kp * fb.window.hi:.3f}",
        _down(fb.radius_floor, 5),
        f"{fb.rho2.min():.3f}–{fb.rho2.max():.3f}",
        f"{fb.deadbeat_b:.5f}",
    ]


def add_ratio_bound_section(
    doc: ReportDocument, bound: RatioBound | None = None, level: int = 2
) -> None:
    """Append the ratio-bound section to ``doc``.

    Parameters
    ----------
    doc : ReportDocument
    bound : RatioBound, optional
        From :func:`~gaavoid_cosim.analysis.ratio_bound.ratio_bound`; None: computed here
        for the reference plant (about a second).
    level : int
        Heading level of the section.
    """
    if bound is None:
        bound = ratio_bound()
    lo, hi = bound.paper_range
    second = bound.forms["second"]
    frame = bound.forms["frame"]
    kp = second.loop.kp
    if not (second.excited and frame.excited):
        raise ArithmeticError("a closed-loop pole cancels in the step response; the text is wrong")
    inside = [f for f in PID_TIME_FORMS if bound.forms[f].deadbeat_inside]
    deadbeat = (
        "inside both windows"
        if len(inside) == len(PID_TIME_FORMS)
        else f"inside the window of the {', '.join(inside)} form"
        if inside
        else "outside the windows"
    )
    doc.h(level, "Proof where reproduction fails: the Eq. 10 ratio and the speed loop's poles")
    doc.p(
        "The linear speed loop: Table 4's PID (limits off, no steering brake) around the "
        "plant's exact one-frame model v′ = a v + b u, a = exp(−b_v h / m_eff), "
        "b = (1 − a) / (b_v r_w) ≈ h / (m_eff r_w) in m/s per N.m of total torque per frame "
        f"(×4 with per-wheel gains); a = {second.loop.plant_pole:.5f} for the reference plant. "
        "Its characteristic polynomial is a cubic whose coefficients are affine in b, so "
        "Jury's conditions are polynomial inequalities of degree ≤ 2 in b: the windows "
        "below are solved in exact rational arithmetic (certified for the binary64 values "
        "of a and the gains), and so is the floor of the spectral radius ρ over each window "
        "(no b of the window has every pole inside |z| < floor). The second modulus is "
        f"computed on a grid of {bound.grid} points."
    )
    doc.table(
        [
            "PID time base",
            "n₀ (N.m per m/s)",
            "stable window in b (certified)",
            "b·Kp at the edge",
            "min ρ(b) (certified)",
            "second pole modulus (grid)",
            "b = 1/n₀",
        ],
        [_form_row(bound.forms[f], kp) for f in PID_TIME_FORMS],
    )
    shown = [s for s in (1.0, max(bound.steps)) if s in bound.steps]

    def reading(ins: bool, vals: dict[float, float]) -> str:
        if not ins:
            return "unstable"
        return ", ".join(f"{vals[s]:.3f}" for s in shown)

    doc.p(
        "The plant's wheel radii (the `wheel_radius` option) and gain bases: the b the PID "
        "sees, and the guarded ratio reading of a reference step of "
        f"{' and '.join(f'{s:g}' for s in shown)} m/s from an equilibrium (computed; "
        "`unstable`: outside that form's window)."
    )
    doc.table(
        ["wheel radius m", "gain basis", "b seen by the PID", "per second", "per frame"],
        [
            [
                f"{r_w:g}",
                basis,
                f"{b:.5f}",
                reading(ins["second"], vals["second"]),
                reading(ins["frame"], vals["frame"]),
            ]
            for r_w, basis, b, ins, vals in bound.plants
        ],
    )
    doc.p("What this proves about the ratio reading (the proofs are in `docs/fidelity.md`):")
    doc.items(
        [
            "**Proved, exact:** over n consecutive counted frames with the reference held "
            "constant, the mean ratio is at least (|e_end| / |e_start|)^(1/n) (arithmetic ≥ "
            "geometric mean; the ratio's numerator is then e_t).",
            "**Proved, asymptotic:** after a reference step from an equilibrium every pole is "
            "excited, so limsup (|e_n| / |e_0|)^(1/n) = ρ(b) ≥ "
            f"{_down(second.radius_floor)} (per second) and ≥ {_down(frame.radius_floor)} "
            f"(per frame) at every stable b. On long counted stretches the mean ratio cannot "
            f"stay in the paper's {lo:.3f}–{hi:.3f}. The guard (|e| ≥ 0.05 m/s) ends every "
            "stretch of a stable loop, so this covers only errors large against 0.05 m/s.",
            "**Not a bound on short transients:** the first frame after a step from an "
            "equilibrium leaves exactly |1 − b n₀| of the error, 0 at b = 1/n₀, which lies "
            f"{deadbeat}. With one or two counted frames the reading can be near 0: "
            "the poles alone do not exclude the paper's values.",
        ]
    )
    rows = []
    for step in bound.steps:
        row = [f"{step:g}"]
        for form in PID_TIME_FORMS:
            val, at = bound.forms[form].min_step_mean(step)
            row.append(f"{val:.3f} (b = {at:.4f})")
        rows.append(row)
    doc.p(
        "Computed, not certified: the guarded ratio reading of one reference step from an "
        f"equilibrium, held {bound.frames} frames, minimum over the {bound.grid}-point grid "
        f"of each window (paper's Table 3 cells: {lo:.3f}–{hi:.3f}):"
    )
    doc.table(["step m/s", "min, per second", "min, per frame"], rows)
    doc.figure(
        "ratio_bound",
        ratio_bound_figure(bound),
        "Pole moduli and the guarded step readings over each stability window in b; the "
        "green band is the paper's Table 3 range, blue lines the b of the plant's wheel radii "
        "(m) and gain bases that are stable.",
    )
