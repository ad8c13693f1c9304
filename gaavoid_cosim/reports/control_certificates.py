"""The control report's certificate section: regional absolute stability and certified Ms.

Renders :class:`gaavoid_cosim.studies.control_certificates.CertificateStudy`
into a :class:`~gaavoid_cosim.reports.document.ReportDocument` and gives the
claims table its rows.  The study is computed once per report (cached), for
the gain sets of the report's robustness half; without that half there is
nothing to certify and both functions add nothing.
"""

from __future__ import annotations

import math
from typing import Any

from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import general as _g
from gaavoid_cosim.studies.control_certificates import (
    CertificateConfig,
    CertificateStudy,
    certificate_study,
)

__all__ = ["claim_rows", "study_for", "write_sections"]

#: Label of the section in the claims table (its number depends on the report's layout).
SECTION = "certificates"


def study_for(an: Any, config: CertificateConfig | None = None) -> CertificateStudy | None:
    """The certificate study of a :class:`~gaavoid_cosim.reports.control.ControlAnalysis`.

    ``an`` is typed ``Any``: this module is imported by the control report and
    imports nothing of it back.  None when the analysis has no robustness half.
    """
    r = getattr(an, "robust", None)
    if r is None:
        return None
    if config is None and getattr(r, "certificates", None) is not None:
        return r.certificates  # computed with the analysis, with the default settings
    gain_sets = tuple(
        (str(name), (float(g[0]), float(g[1]), float(g[2]))) for name, g in r.gain_sets.items()
    )
    return certificate_study(
        gain_sets,
        r.config.plant_box,
        (float(an.speed.u_min), float(an.speed.u_max)),
        config or CertificateConfig(),
    )


def _box_text(st: CertificateStudy) -> str:
    b = st.box
    return (
        f"every plant with mass {b.mass[0]:g}-{b.mass[1]:g} kg, wheel radius "
        f"{b.wheel_radius[0]:g}-{b.wheel_radius[1]:g} m, viscous loss {b.viscous_loss[0]:g}-"
        f"{b.viscous_loss[1]:g} N.s/m, latency {b.latency[0]:g}-{b.latency[1]:g} frame "
        f"(continuous ranges), {b.frame_rate[0]:g} Hz, T_f {b.derivative_time_constant[0]:g} s"
    )


def claim_rows(an: Any) -> list[list[str]]:
    """``[claim, domain, method, section]`` rows for the claims table."""
    st = study_for(an)
    if st is None:
        return []
    worst = "; ".join(
        f"{n} {_g(m.bound)} (attained {_g(m.attained)})" for n, m in st.ms_box.items()
    )
    gaps = max(m.gap for m in st.ms_box.values())
    rows = [
        [
            f"Ms <= certified bound over the plant box: {worst}; closed loop stable at "
            "every plant of the box"
            if all(m.stable for m in st.ms_box.values())
            else f"Ms <= certified bound over the plant box: {worst}",
            f"{_box_text(st)}; all frequencies; each gain set's fixed gains; linear loop; "
            f"bound within {_g(100 * gaps, 2)} % of a value attained in the box",
            "certified numerical bound",
            SECTION,
        ]
    ]
    mt = st.ms_theta
    if mt is not None:
        rows.append(
            [
                f"Ms <= {_g(mt.bound)} over Theta x the plant box (attained {_g(mt.attained)})",
                f"every gain in Theta and {_box_text(st)}; all frequencies; gains fixed in time",
                "certified numerical bound",
                SECTION,
            ]
        )
    if not st.lmi:
        rows.append(
            [
                "Invariant ellipsoid of the saturated loop (regional absolute stability)",
                "skipped: cvxpy not installed (extra 'lmi')",
                "not computed",
                SECTION,
            ]
        )
        return rows
    ok = {n: e for n, e in st.ellipsoid_nominal.items() if e.feasible}
    steps = "; ".join(f"{n} {_g(e.step, 3)} m/s" for n, e in ok.items())
    failed = [n for n, e in st.ellipsoid_nominal.items() if not e.feasible]
    c = st.config
    rows.append(
        [
            "With the torque limits, every set-point step up to "
            f"({steps}) and every load step up to {_g(c.load_reserve, 3)} N.m converges to "
            "its set point; the state never leaves an invariant ellipsoid"
            + (f" (not found for: {', '.join(failed)})" if failed else ""),
            f"nominal plant, fixed gains, set points {c.speeds[0]:g}-{c.speeds[1]:g} m/s, torque "
            "limits of the stack, integrator running in saturation (anti_windup 'none'); "
            "linear plant (speeds far above v_eps)",
            "certified numerical bound",
            SECTION,
        ]
    )
    rows += _new_rows(st)
    e = st.ellipsoid_box
    if e is not None:
        rows.append(
            [
                f"The same over the continuous plant box (Table 4 gains): steps up to "
                f"{_g(e.step, 3)} m/s, V halves within {_g(e.halving_time, 3)} s"
                if e.feasible
                else "Invariant ellipsoid over the plant box (Table 4 gains): not found",
                f"{_box_text(st)}; one Lyapunov matrix per cell of (loss pole, latency), "
                f"{len(e.cells)} cells, each proven over its whole cell",
                "certified numerical bound",
                SECTION,
            ]
        )
    return rows


def _step_text(step: float, speeds: tuple[float, float]) -> str:
    """A covered step, or 'every step of the set-point range' when it covers the range."""
    span = speeds[1] - speeds[0]
    if math.isfinite(step) and step >= span:
        return (
            f"every step of the range ({_g(span, 3)} m/s; {_g(step, 3)} m/s for the linear plant)"
        )
    return f"{_g(step, 3)} m/s"


def _new_rows(st: CertificateStudy) -> list[list[str]]:
    """Rows of the Lur'e regions and the rate-bounded certificates."""
    rows: list[list[str]] = []
    c = st.config
    ok = {n: lq[0] for n, lq in st.lure.items() if lq[0].feasible}
    if ok:
        better = [
            n
            for n, (lu, qu) in st.lure.items()
            if lu.feasible and not (qu.feasible and qu.summary()["eps"][0] <= lu.eps)
        ]
        rows.append(
            [
                "With the torque limits, set-point steps up to ("
                + "; ".join(
                    f"{n} {_step_text(e.step, c.speeds)} at eps {_g(e.eps, 2)}"
                    for n, e in ok.items()
                )
                + ") converge to their set point inside an invariant region of a Lur'e-"
                "Postnikov function with a slope multiplier"
                + (
                    f"; a smaller eps than the quadratic ellipsoid's for: {', '.join(better)}"
                    if better
                    else "; no smaller eps than the quadratic ellipsoid's on the list tried"
                ),
                f"nominal plant, fixed gains, set points {c.speeds[0]:g}-{c.speeds[1]:g} m/s, "
                "torque limits of the stack, integrator running in saturation, linear plant "
                f"(speeds far above v_eps); eps from {', '.join(_g(e, 2) for e in c.lure_eps)}",
                "certified numerical bound",
                SECTION,
            ]
        )
    for name, r in st.rate.items():
        tracking = r.gains.ki[0] == r.gains.ki[1]
        rows.append(
            [
                (
                    f"Moving gains ({name}) under the law's rate bound, with the torque limits: "
                    + (
                        f"set-point steps up to {_g(r.step, 3)} m/s converge"
                        if tracking
                        else "the deviation decays with the equilibrium held (no tracking)"
                    )
                    if r.feasible
                    else f"Moving gains ({name}) under the rate bound with the torque limits: "
                    "not certified"
                ),
                f"nominal plant, gains inside Kp {_g(r.gains.kp[0])}-{_g(r.gains.kp[1])}, Ki "
                f"{_g(r.gains.ki[0])}-{_g(r.gains.ki[1])}, Kd {_g(r.gains.kd[0])}-"
                f"{_g(r.gains.kd[1])} moving <= {', '.join(_g(x, 3) for x in r.delta)} per "
                f"frame (speed error <= {_g(r.e_max, 3)} m/s), sector eps {_g(r.eps or 0, 2)}",
                "certified numerical bound",
                SECTION,
            ]
        )
    g = st.rate_grid
    if g is not None:
        rows.append(
            [
                f"Moving gains in Kp {_g(g.gains.kp[0])}-{_g(g.gains.kp[1])} under the rate "
                "bound: the unsaturated deviation decays at every plant-box grid point where "
                "arbitrary switching fails"
                if g.feasible
                else "Moving gains in the enlarged box under the rate bound: not certified at "
                f"{len(g.failed)} grid points",
                "grid points of the plant box only (loss pole x latency, both extremes of b), "
                f"rate bound at speed error <= {_g(c.rate_e_max, 3)} m/s, no saturation, "
                "equilibrium held",
                "certified numerical bound",
                SECTION,
            ]
        )
    return rows


def write_sections(doc: ReportDocument, an: Any, start: int) -> int:
    """Add the certificate section to ``doc`` as number ``start``; return the next number."""
    st = study_for(an)
    if st is None:
        return start
    n = start
    doc.h(2, f"{n}. Certificates: absolute stability with the torque limit, Ms as a bound")
    t = st.timings
    doc.p(
        "Two results that the sections above only measure, stated with their domains. "
        f"Computed in {sum(t.values()):.1f} s (Ms bounds {t.get('ms_bound', 0.0):.1f} s, "
        f"ellipsoids {t.get('ellipsoid_nominal', 0.0) + t.get('ellipsoid_box', 0.0):.1f} s, "
        f"Lur'e regions {t.get('lure', 0.0):.1f} s"
        + (f", rate-bounded {t['rate_bounded']:.1f} s" if "rate_bounded" in t else "")
        + ")."
    )
    _ms_part(doc, st, n)
    _ellipsoid_part(doc, st, n)
    _lure_part(doc, st, n)
    _rate_part(doc, st, n)
    return n + 1


def _ms_part(doc: ReportDocument, st: CertificateStudy, n: int) -> None:
    doc.h(3, f"{n}.1 Ms over the plant box: a certified upper bound")
    doc.p(
        "Branch and bound over mass x wheel radius x viscous loss x latency x frequency "
        "(continuous ranges, 0 <= omega h <= pi): every quantity of the loop is enclosed in "
        "a disk of the complex plane over a cell, which bounds |S| from above on the whole "
        "cell; cells are halved until the largest bound is within the gap of a value of |S| "
        "attained at a point of the box. A finite bound also proves the loop stable at every "
        "plant of the box (no closed-loop pole can cross the unit circle, and the centre "
        f"is stable). Target gap {_g(100 * st.config.ms_gap, 2)} %; the grid values of the "
        "robustness section are samples of the same box and lie below the bound."
    )
    doc.table(
        ["gains", "Kp, Ki, Kd", "nominal bound", "box bound", "attained", "gap", "at", "cells"],
        [
            [
                name,
                ", ".join(_g(x, 4) for x in m.gains),
                _g(st.ms_nominal[name].bound),
                _g(m.bound),
                _g(m.attained),
                f"{100 * m.gap:.2f} %" + ("" if m.converged else " (budget reached)"),
                ", ".join(f"{k} {_g(v, 3)}" for k, v in m.attained_at.items()),
                m.cells,
            ]
            for name, m in st.ms_box.items()
        ],
    )
    mt = st.ms_theta
    if mt is not None:
        doc.p(
            f"Over the projected law's gain box Theta x the plant box (gains as three more "
            f"coordinates): Ms <= {_g(mt.bound)}, attained {_g(mt.attained)} at "
            + ", ".join(f"{k} {_g(v, 3)}" for k, v in mt.attained_at.items())
            + f" ({100 * mt.gap:.2f} % gap, {mt.cells} cells)."
        )


def _ellipsoid_part(doc: ReportDocument, st: CertificateStudy, n: int) -> None:
    doc.h(3, f"{n}.2 The saturated loop: an invariant ellipsoid (regional absolute stability)")
    doc.p(
        "Every speed loop here has an integrator, so no global (sector [0, 1]) result "
        "exists: with the torque at its limit the integrator winds up. The circle-criterion "
        "column of the saturation section is a frequency condition for a sector [k1, 1]; it "
        "becomes a stability result only with a region that keeps the command inside that "
        "sector. This is that region: an LMI (cvxpy, every answer rechecked with numpy "
        "eigenvalues) finds V = x' P x that decreases by rho^2 per frame wherever the "
        "saturation keeps at least the fraction eps of the command, and an ellipsoid "
        "V <= 1 inside that zone, so it is invariant. Set-point and load steps whose "
        "initial state lies inside are covered: they converge to their set point, "
        "saturation included."
    )
    if not st.lmi:
        doc.p("Skipped: cvxpy is not installed (pip install 'gaavoid-cosim[lmi]').")
        return
    c = st.config
    rows = []
    for name, e in st.ellipsoid_nominal.items():
        rows.append(
            [
                name,
                "nominal",
                "yes" if e.feasible else "no",
                _g(e.summary()["eps"][0] if e.feasible else math.nan, 2),
                _g(e.step, 3),
                _g(e.load, 3),
                _g(e.speed_peak, 3),
                _g(e.halving_time, 3),
                _g(e.transient_bound, 3),
            ]
        )
    eb = st.ellipsoid_box
    if eb is not None:
        e = eb
        eps = e.summary()["eps"]
        rows.append(
            [
                "fixed (Table 4)",
                f"plant box, {len(e.cells)} cells",
                "yes" if e.feasible else "no",
                ", ".join(_g(x, 2) for x in eps) or "n/a",
                _g(e.step, 3),
                _g(e.load, 3),
                _g(e.speed_peak, 3),
                _g(e.halving_time, 3),
                _g(e.transient_bound, 3),
            ]
        )
    doc.table(
        [
            "gains",
            "plant",
            "certified",
            "eps",
            "set-point step (m/s)",
            "load step (N.m)",
            "speed error peak (per m/s of step)",
            "V halves within (s)",
            "sqrt(cond P)",
        ],
        rows,
    )
    e0 = next(iter(st.ellipsoid_nominal.values()), None)
    head = f"{_g(e0.headroom, 3)} N.m" if e0 is not None else "n/a"
    doc.items(
        [
            f"Domain: set points {c.speeds[0]:g}-{c.speeds[1]:g} m/s (equilibrium torque over "
            f"them and the plant), symmetric torque headroom {head} after {_g(c.load_reserve, 3)}"
            " N.m kept for load steps; fixed gains; latency as stated; the integrator runs "
            "in saturation (anti_windup 'none': the stack's conditional integration is not "
            "covered); the plant is linear (rolling resistance a constant force: speeds far "
            "above v_eps; the speed-error peak column bounds how far a covered step goes).",
            "Decay: V halves within the time given, against runs of 7-18 s: over one run the "
            "certificate gives boundedness and slow convergence, not a settling time (the "
            "loops' slowest pole, set by Ki/Kp, is itself that slow). sqrt(cond P) bounds "
            "the growth of the (scaled) state.",
            "Over the plant box the Lyapunov matrix is one per cell of (loss pole, latency), "
            "each proven over its whole cell by convexity (the loop is multi-affine in the "
            "plant's discrete coefficients, which are monotone in the loss pole and the "
            "latency), cells halved until the LMI holds; inside a cell the input gain b may "
            "vary from frame to frame.",
            "Moving gains (adaptation) are not covered by this table: the integrator's "
            "equilibrium u*/Ki moves with Ki, so convergence to the set point is claimed for "
            "fixed gains here; the rate-bounded part below covers moving gains where it says.",
        ]
    )
    if st.ellipsoid_box is None:
        doc.p(
            "The plant-box ellipsoid is not computed by default (24 LMI solves, about 30 s): "
            "`certificate_study(..., CertificateConfig(box_ellipsoid=True))` of "
            "gaavoid_cosim.studies.control_certificates computes it (docs/control.md)."
        )


def _lure_part(doc: ReportDocument, st: CertificateStudy, n: int) -> None:
    doc.h(3, f"{n}.3 A less conservative test: a Lur'e-Postnikov function with a slope multiplier")
    doc.p(
        "The saturation is monotone with slope in [0, 1], not only in a sector. After the "
        "loop transformation that closes the loop with the full command (the integrator "
        "inside the stable closed loop, the deadzone as the nonlinearity), V = xi' P xi with "
        "xi = (x, deadzone output) -- the discrete Lur'e-Postnikov function behind the "
        "Tsypkin and Jury-Lee criteria -- must decrease by rho^2 per frame under the sector "
        "conditions at two consecutive frames and the slope condition between them "
        "(S-procedure, cvxpy, every answer rechecked with numpy eigenvalues). Its region is "
        "{|command| <= headroom/eps, V <= 1}, invariant because the LMI also puts the next "
        "command inside the slab. A smaller eps means that the sector holds for larger "
        "commands (1/eps times the headroom), so larger steps are covered. Both forms are "
        "tried on the same eps list, smallest first, at the same rho, nominal plant."
    )
    if not st.lmi:
        doc.p("Skipped: cvxpy is not installed (pip install 'gaavoid-cosim[lmi]').")
        return
    if not st.lure:
        doc.p("Not computed: CertificateConfig(lure_eps=()) turned it off.")
        return
    rows = []
    for name, (lu, qu) in st.lure.items():
        qe = qu.summary()["eps"]
        rows.append(
            [
                name,
                _g(lu.eps, 2) if lu.feasible else "none",
                _step_text(lu.step, st.config.speeds) if lu.feasible else "n/a",
                _g(lu.speed_peak, 3),
                _g(lu.halving_time, 3),
                _g(qe[0], 2) if qu.feasible else "none",
                _step_text(qu.step, st.config.speeds) if qu.feasible else "n/a",
            ]
        )
    doc.table(
        [
            "gains",
            "Lur'e: smallest eps",
            "set-point step (m/s)",
            "speed error bound (per m/s of step)",
            "V halves within (s)",
            "quadratic: smallest eps",
            "set-point step (m/s)",
        ],
        rows,
    )
    c = st.config
    doc.items(
        [
            f"eps tried: {', '.join(_g(e, 2) for e in c.lure_eps)} (smallest first); rho per "
            "gain set from the linear loop's slowest pole (as the ellipsoids above). 'none': "
            "no eps of the list was certified.",
            "Domain: nominal plant, fixed gains, set points "
            f"{c.speeds[0]:g}-{c.speeds[1]:g} m/s with {_g(c.load_reserve, 3)} N.m kept for "
            "loads, the integrator running in saturation (anti_windup 'none'), the plant "
            "linear. Steps whose speed error bound reaches low speeds leave the linear "
            "plant's validity (v_eps); the step column is then a result for the linear "
            "plant only.",
            "Decay: V halves within the time given (the linear loop's slowest pole sets it), "
            "against 7-18 s runs: boundedness with slow convergence over one run.",
        ]
    )


def _rate_part(doc: ReportDocument, st: CertificateStudy, n: int) -> None:
    doc.h(3, f"{n}.4 Moving gains: the adaptation's rate bound")
    doc.p(
        "The projected law moves its gains by at most sigma_i gamma |e| / (2 sqrt(c)) per "
        "frame, so while the speed error stays below e_max the gains are rate bounded. "
        "A Lyapunov function P(theta) affine in the gains, with a slack matrix, must "
        "decrease at every vertex of the polytope of (gains now, gains next) allowed by the "
        "box and the rate bound (216 vertices; the condition is jointly affine in both), "
        "and its level sets must keep the speed error below e_max, where the rate bound "
        "holds. With the saturation, one LMI combines the gain polytope with the sector "
        "[eps, 1] and an ellipsoid inside the slab. Every answer is rechecked with numpy."
    )
    if not st.lmi:
        doc.p("Skipped: cvxpy is not installed (pip install 'gaavoid-cosim[lmi]').")
        return
    c = st.config
    if not st.rate and st.rate_grid is None:
        doc.p(
            "Not computed by default (about 1 min for the nominal cases, 10-15 min for the "
            "plant-box grid): CertificateConfig(rate_bounded=True) and "
            "CertificateConfig(rate_box=True) of gaavoid_cosim.studies.control_certificates "
            "compute them (docs/control.md)."
        )
        return
    if st.rate:
        rows = []
        for name, r in st.rate.items():
            sw = st.rate_switching.get(name)
            rows.append(
                [
                    name,
                    f"{_g(r.gains.kp[0])}-{_g(r.gains.kp[1])}, {_g(r.gains.ki[0])}-"
                    f"{_g(r.gains.ki[1])}, {_g(r.gains.kd[0])}-{_g(r.gains.kd[1])}",
                    ", ".join(_g(x, 3) for x in r.delta),
                    "yes" if r.feasible else "no",
                    _g(r.step, 3),
                    "yes" if sw is not None and sw.feasible else "no",
                    _g(sw.step, 3) if sw is not None else "n/a",
                    _g(r.halving_time, 3),
                ]
            )
        doc.table(
            [
                "gain box",
                "Kp, Ki, Kd",
                "rate bound per frame",
                "rate-bounded certified",
                "set-point step (m/s)",
                "arbitrary switching certified",
                "set-point step (m/s)",
                "V halves within (s)",
            ],
            rows,
        )
        doc.p(
            f"Nominal plant, saturation sector eps {_g(c.rate_eps, 2)}, rho {_g(c.rate_rho, 5)}"
            f", e_max {_g(c.rate_e_max_saturated, 3)} m/s (the covered step is at most e_max). "
            "Tracking (convergence to the set point) is covered where Ki is a point: moving "
            "Kp and Kd leave the equilibrium in place. Where Ki moves, the integrator's "
            "equilibrium u*/Ki moves with it and that shift is not covered: the result is the "
            "decay of the deviation with the equilibrium held (exact for u* = 0), and no step "
            "is given."
        )
    g = st.rate_grid
    if g is not None:
        cm = st.rate_common
        n_fail = len(cm.failed) if cm is not None else 0
        doc.p(
            f"Enlarged box Kp {_g(g.gains.kp[0])}-{_g(g.gains.kp[1])}, Ki {_g(g.gains.ki[0])}-"
            f"{_g(g.gains.ki[1])}, Kd {_g(g.gains.kd[0])}-{_g(g.gains.kd[1])}, unsaturated, "
            f"over the plant-box grid: arbitrary switching (one P per grid point) fails at "
            f"{n_fail} of {cm.groups if cm is not None else 0} grid points; under the rate "
            f"bound (e_max {_g(c.rate_e_max, 3)} m/s) "
            + (
                f"all {len(g.points)} of them are certified"
                if g.feasible
                else f"{len(g.points) - len(g.failed)} of {len(g.points)} are certified"
            )
            + ". As for the switching certificate, nothing is certified between grid points; "
            "the deviation with the equilibrium held, not tracking."
        )
