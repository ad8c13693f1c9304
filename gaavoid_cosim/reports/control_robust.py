"""The control report's second half: saturation, robustness over the plant box, three laws.

Renders :class:`~gaavoid_cosim.studies.control_robust.RobustAnalysis` (computed
by :func:`gaavoid_cosim.studies.control_robust.analyse_robustness`):
:func:`write_sections` adds its sections to the document and
:func:`verdict_lines` gives its lines of the verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ, ProjectedGradientConfig
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.reports.control_common import drawn, png
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import sig as _fmt
from gaavoid_cosim.studies.control_robust import (
    MS_TARGET,
    RobustAnalysis,
    RobustReportConfig,
    analyse_robustness,
)

__all__ = [
    "RobustAnalysis",
    "RobustReportConfig",
    "analyse_robustness",
    "figure_tasks",
    "verdict_lines",
    "write_sections",
]


# ================================================================================ figures


_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")


def _fig_large_steps(an: RobustAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    lin_drawn = False
    for i, s in enumerate(an.large_steps):
        c = _COLORS[i % len(_COLORS)]
        ax.plot(
            s.t,
            s.cosim,
            "-",
            color=c,
            lw=2.2,
            alpha=0.6,
            label=f"step {s.dv:g} m/s: co-simulation (rise {_fmt(s.rise_cosim)} s, "
            f"{s.saturated_frames} saturated frames)",
        )
        ax.plot(s.t, s.nlsys, ":", color="k", lw=0.8)
        if not lin_drawn:
            ax.plot(
                s.t,
                s.linear,
                "k--",
                lw=1.5,
                label=f"linear prediction, any step (rise {_fmt(s.rise_linear)} s)",
            )
            lin_drawn = True
    ax.set_xlim(0, 3.0)
    ax.set_xlabel("time since the step (s)")
    ax.set_ylabel("speed change / step (-)")
    ax.set_title("Reference steps with the torque limits on (dotted: nonlinear loop model)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="lower right")
    return png(fig)


def _fig_circle(an: RobustAnalysis, speed: SpeedConfig) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    lin = linear.linearise_casadi(2.0)
    picks = [c for c in an.circle if c["name"] in ("fixed (Table 4)", "MIT rule, median final")]
    fails = [c for c in an.circle if not c["every_k1_pass"]][:2]
    for ax, rows, title, lim in (
        (axes[0], picks, "passing loops: Re L > -1 everywhere", (-3, 1.5, -2.5, 1.5)),
        (
            axes[1],
            fails,
            "failing corners (low Kp, high Ki); off the plot Re L -> min Re L as w -> 0",
            (-8, 3, -7, 3),
        ),
    ):
        for i, c in enumerate(rows):
            loop = linear.speed_loop(linear.with_gains(speed, *c["gains"]), lin)
            w = np.r_[np.logspace(-5, math.log10(loop.nyquist_frequency), 4000)]
            lv = loop.loop_response(w)
            g = tuple(round(x, 3) for x in c["gains"])
            lab = f"{c['name']} {g}: min Re L {_fmt(c['min_real'])}"
            if not c["every_k1_pass"]:
                lab += f", passes for sector [{_fmt(c['k1'])}, 1]"
            ax.plot(lv.real, lv.imag, color=_COLORS[i], label=lab)
            if not c["every_k1_pass"] and math.isfinite(c["k1"]) and c["k1"] < 1:
                k1 = c["k1"]
                th = np.linspace(0, 2 * np.pi, 400)
                cc, rr = -0.5 * (1 / k1 + 1), 0.5 * (1 / k1 - 1)
                ax.plot(cc + rr * np.cos(th), rr * np.sin(th), "--", color=_COLORS[i], lw=1)
        ax.axvline(-1, color="k", lw=1)
        ax.plot([-1], [0], "k+", ms=10)
        ax.set_xlim(lim[0], lim[1])
        ax.set_ylim(lim[2], lim[3])
        ax.grid(alpha=0.3)
        ax.set_xlabel("Re L")
        ax.set_ylabel("Im L")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle(
        "Circle criterion for the saturation: the line Re L = -1 (sector [0, 1]) and "
        "the disk of the smallest passing sector (dashed)",
        fontsize=10,
    )
    return png(fig)


def _fig_robust(an: RobustAnalysis) -> bytes:
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    names = list(an.gain_sets)
    for i, name in enumerate(names):
        c = _COLORS[i % len(_COLORS)]
        cur = an.rate_curves[name]
        ms_r = np.minimum(np.array(cur["ms_by_rate"], dtype=float), 20)
        ms_l = np.minimum(np.array(cur["ms_by_latency"], dtype=float), 20)
        axes[0].plot(cur["rates"], ms_r, "o-", color=c, label=name)
        axes[1].plot(cur["latencies"], ms_l, "o-", color=c, label=name)
    for ax in axes[:2]:
        ax.axhline(MS_TARGET, color="k", ls=":", lw=1)
        ax.set_ylim(1.0, None)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("worst Ms over the plant box (capped at 20)")
    axes[0].set_xlabel("frame rate (Hz); no latency, T_f 0.1 s")
    axes[1].set_xlabel("latency (frames) at 30 Hz")
    axes[0].legend(fontsize=7)
    x = np.arange(len(names))
    pb = [min(an.margins[n]["plant_box"]["ms_max"], 50) for n in names]
    fb = [min(an.margins[n]["full_box"]["ms_max"], 50) for n in names]
    axes[2].bar(x - 0.2, pb, 0.4, label="plant box (30 Hz)")
    axes[2].bar(x + 0.2, fb, 0.4, label="full box (15-60 Hz, T_f range)")
    axes[2].axhline(MS_TARGET, color="k", ls=":", lw=1)
    axes[2].set_yscale("log")
    axes[2].yaxis.set_major_formatter(ScalarFormatter())
    axes[2].yaxis.set_minor_formatter(NullFormatter())
    axes[2].set_xticks(x, [n.replace(", ", ",\n") for n in names], fontsize=7)
    axes[2].set_ylabel("worst Ms (capped at 50; unstable = 50)")
    axes[2].legend(fontsize=7)
    axes[2].grid(alpha=0.3, which="both", axis="y")
    fig.suptitle("Robustness over the uncertainty box (dotted: Ms = 2)")
    return png(fig)


def _fig_laws(an: RobustAnalysis) -> bytes:
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    colors = {"fixed": _COLORS[0], "mit": _COLORS[1], "projected": _COLORS[2]}
    labels = {"fixed": "fixed (Table 4)", "mit": "MIT rule", "projected": "projected (on Theta)"}
    seen = set()
    for s in an.laws.get("series", []):
        law = s["law"]
        if law in ("mit_env", "projected_env"):
            base = law.split("_")[0]
            axes[2].plot(s["t"], s["ms"], color=colors[base], lw=0.8, alpha=0.7)
            continue
        lab = labels[law] if law not in seen else None
        seen.add(law)
        axes[3].plot(
            s["t"], np.minimum(s["box_ms"], 20), color=colors[law], lw=0.9, alpha=0.8, label=lab
        )
        if law != "fixed":
            axes[0].plot(s["t_all"], s["kp"], color=colors[law], lw=0.8, alpha=0.8, label=lab)
            axes[1].plot(s["t_all"], s["kd"], color=colors[law], lw=0.8, alpha=0.8)
    axes[0].set_ylabel("Kp (N.m.s/m)")
    axes[1].set_ylabel("Kd (N.m.s2/m)")
    axes[2].set_ylabel("Ms, nominal plant")
    axes[3].set_ylabel("worst Ms over the\nplant box (cap 20)")
    axes[3].set_yscale("log")
    axes[3].yaxis.set_major_formatter(ScalarFormatter())
    axes[3].yaxis.set_minor_formatter(NullFormatter())
    axes[3].axhline(MS_TARGET, color="k", ls=":", lw=1)
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    axes[3].legend(fontsize=7)
    axes[0].set_title("Gains and margins over time, every seed: fixed, MIT rule, projected law")
    return png(fig)


def _fig_eq10(an: RobustAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    s = an.eq10["series"]
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    axes[0].plot(s["t"], s["kp"], label="Kp")
    axes[0].plot(s["t"], s["kd"], label="Kd")
    axes[0].plot(s["t"], s["ki"], label="Ki")
    axes[0].set_ylabel("gains")
    axes[0].legend(fontsize=8)
    axes[1].plot(s["t"], s["rho"], color="k")
    axes[1].axhline(1.0, color="r", lw=1)
    axes[1].set_ylabel("frozen-loop\nspectral radius")
    axes[2].plot(s["t"], s["r"], "k:", label="set point")
    axes[2].plot(s["t"], s["v"], color=_COLORS[1], label="speed")
    axes[2].set_ylabel("m/s")
    axes[2].legend(fontsize=8)
    axes[3].plot(s["t"], s["u"], color=_COLORS[3])
    axes[3].set_ylabel("torque (N.m)")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(
        f"Eq. 10-11 as printed (nonlinear loop, gains unbounded; {an.eq10['source']})",
        fontsize=10,
    )
    return png(fig)


# ================================================================================ document


def figure_tasks(
    an: RobustAnalysis, speed: SpeedConfig
) -> list[tuple[Callable[..., bytes], tuple[Any, ...]]]:
    """The figures of this half with their arguments, in the order the sections draw them."""
    tasks: list[tuple[Callable[..., bytes], tuple[Any, ...]]] = [
        (_fig_large_steps, (an,)),
        (_fig_circle, (an, speed)),
        (_fig_robust, (an,)),
    ]
    if "comparison" in an.laws:
        tasks.append((_fig_laws, (an,)))
    if an.eq10:
        tasks.append((_fig_eq10, (an,)))
    return tasks


def verdict_lines(an: RobustAnalysis) -> list[str]:
    """Bullets for the report's verdict: saturation, the box, the three laws (sections 8-11)."""
    out = []
    v = an.validity.get(f"{an.config.large_step_speed:g}")
    big = max(an.large_steps, key=lambda s: s.dv) if an.large_steps else None
    if v is not None and big is not None:
        out.append(
            f"Saturation (section 8): the linear step metrics hold for steps up to "
            f"{_fmt(v['step_up'], 3)} m/s, for Table 4's gains on the nominal plant stepping "
            f"from the equilibrium at {an.config.large_step_speed:g} m/s (the first frame asks "
            f"{_fmt(v['first_frame'], 4)} N.m per m/s against {v['u_max']:g} N.m); "
            + _validity_domain_text(an)
            + f"; a {big.dv:g} m/s step saturates "
            f"{big.saturated_frames} frames and rises in {_fmt(big.rise_cosim, 3)} s, not "
            f"{_fmt(big.rise_linear, 3)} s (co-simulated)."
        )
    names = list(an.gain_sets)
    parts = []
    for name in names:
        m = an.margins[name]
        parts.append(
            f"{name} {_fmt(m['plant_box']['ms_max'], 4)} (full box: "
            f"{m['full_box']['unstable']}/{m['full_box']['points']} points unstable)"
        )
    out.append("Robustness over the plant box (section 9), worst Ms: " + "; ".join(parts) + ".")
    laws = an.laws
    if "comparison" in laws:
        comp = laws["comparison"]
        rep, chg = comp["replay_iae"]["projected_vs_mit"], comp["charge_rmse"]["projected_vs_mit"]
        whole = comp["mean_abs_error"]["projected_vs_mit"]
        wb = laws["worst_box_ms"]
        out.append(
            "The projected law (section 10) against the MIT rule on the same seeds: replay IAE "
            f"{_fmt(rep['b_mean'], 4)} vs {_fmt(rep['a_mean'], 4)} m "
            f"({100 * rep['relative_change']:+.1f} %, lower in {rep['b_lower']}/{rep['pairs']}), "
            f"RMSE in charge {_fmt(chg['b_mean'], 4)} vs {_fmt(chg['a_mean'], 4)} m/s "
            f"({100 * chg['relative_change']:+.1f} %, {chg['b_lower']}/{chg['pairs']}), "
            f"whole-run mean |e| {100 * whole['relative_change']:+.1f} % "
            f"({whole['b_lower']}/{whole['pairs']}); worst Ms over the plant box along the runs "
            f"{_fmt(wb['projected'], 4)} vs {_fmt(wb['mit'], 4)} (MIT) and "
            f"{_fmt(wb['fixed'], 4)} (fixed). Targets: tracks at least as well "
            f"{'met' if laws['tracks_at_least_as_well'] else 'NOT met'}; worst Ms <= "
            f"{MS_TARGET:g} {'met' if laws['box_ms_target_met'] else 'NOT met'}."
        )
    e = an.eq10
    if e:
        out.append(
            f"Eq. 10-11 as printed (section 11): Kp climbs by {_fmt(e['kp_step_median'], 4)} "
            f"every adapting frame to {_fmt(e['kp_final'], 4)} in "
            f"{an.config.eq10_duration:g} s; the frozen loop is unstable from t = "
            f"{_fmt(e['first_unstable_time'], 3)} s."
        )
    return out


def _validity_domain_text(an: RobustAnalysis) -> str:
    d = an.validity_domain
    if not d:
        return "other plants and gains not computed"
    corner = d["box_corner"]
    parts = [
        f"{_fmt(d['box_corner_step_up'], 3)} m/s at the worst corner of the plant box over "
        f"steps from {min(d['speeds']):g}-{max(d['speeds']):g} m/s ({corner['mass']:g} kg, "
        f"{corner['wheel_radius']:g} m, {corner['viscous_loss']:g} N.s/m, c_rr "
        f"{corner['rolling_resistance']:g}, from {corner['v0']:g} m/s)"
    ]
    for name, up in d.get("gains", {}).items():
        if name != "fixed (Table 4)":
            parts.append(
                f"{_fmt(up, 3)} m/s for the gains '{name}' (nominal plant, from {d['v0']:g} m/s)"
            )
    return "; ".join(parts)


def write_sections(doc: ReportDocument, an: RobustAnalysis, speed: SpeedConfig, start: int) -> int:
    """Add the sections of this half to ``doc``, numbered from ``start``; return the next number."""
    n = start
    _saturation_section(doc, an, speed, n)
    n += 1
    _robust_section(doc, an, n)
    n += 1
    _law_section(doc, an, speed, n)
    n += 1
    _eq10_section(doc, an, speed, n)
    return n + 1


def _saturation_section(doc: ReportDocument, an: RobustAnalysis, speed: SpeedConfig, n: int):
    doc.h(2, f"{n}. Saturation and windup")
    rows = []
    for v0, v in an.validity.items():
        rows.append(
            [
                v0,
                _fmt(v["u0"], 4),
                _fmt(v["first_frame"], 5),
                _fmt(v["peak_up"], 5),
                _fmt(v["peak_down"], 4),
                _fmt(v["step_up"], 4),
                _fmt(v["step_down"], 4),
            ]
        )
    doc.p(
        f"Domain of the linear metrics. The torque limits are [{speed.u_min:g}, {speed.u_max:g}] "
        "N.m (total). A reference step dr from the equilibrium (v0, u0) asks for u0 + dr y_u(k), "
        "y_u the step response of CS; its first frame is Kp + Ki h + Kd/(T_f + h) per m/s. The "
        "linear step metrics (rise time, settling, IAE of section 5) are those of the real loop "
        "only for steps below the limits in this table; above them the torque saturates."
    )
    doc.table(
        [
            "v0 (m/s)",
            "u0 (N.m)",
            "first frame Kp + Ki h + Kd/(T_f+h) (N.m per m/s)",
            "peak of y_u, python-control (N.m per m/s)",
            "dip of y_u",
            "largest linear step up (m/s)",
            "largest linear step down (m/s)",
        ],
        rows,
    )
    doc.p(
        "Domain of these limits: Table 4's gains, the nominal plant, a step from the "
        "equilibrium (any state away from it, or an earlier saturation, changes them). "
        "Elsewhere, from the same speed: " + _validity_domain_text(an) + ". Of the first "
        "frame's torque per m/s, Kd/(T_f + h) is the derivative kick."
    )
    doc.p(
        "Large steps co-simulated with the limits on (speed PID alone, FMU plant, from "
        f"{rc_speed(an):g} m/s), normalised by the step, beside the linear prediction; the "
        "nonlinear loop model (control.nlsys) repeats every run."
    )
    doc.table(
        [
            "step (m/s)",
            "saturated frames",
            "rise 10-90 % co-sim (s)",
            "rise linear (s)",
            "max |co-sim - linear| per unit step",
            "max |nlsys - co-sim| per unit step",
        ],
        [
            [
                _fmt(s.dv),
                s.saturated_frames,
                _fmt(s.rise_cosim, 3),
                _fmt(s.rise_linear, 3),
                _fmt(s.max_deviation, 3),
                f"{s.summary()['nlsys_vs_cosim']:.1e}",
            ]
            for s in an.large_steps
        ],
    )
    doc.figure(
        "saturation_steps",
        drawn(_fig_large_steps, an),
        "Normalised step responses with the torque limits on: co-simulation (solid), "
        "nonlinear model (dotted), linear loop (dashed).",
    )
    doc.p(
        "Circle criterion (discrete, sector [k1, 1] of the saturation around the equilibrium, "
        "PID linear with its integrator running: it models anti_windup='none'; for the "
        "conditional anti-windup it checks the unmodified integrator, not the switched one). "
        "What it proves, and what it does not. For a sector [k1, 1] with k1 > 0 the "
        "criterion proves absolute stability for every nonlinearity in that sector. The "
        "saturation lies in [k1, 1] only while the command stays below 1/k1 times the "
        "torque headroom, so for the saturated loop the result is regional, and this table "
        "has no region of attraction (the certificates section computes one, an invariant "
        "ellipsoid): alone it is not a stability statement for large steps. The sector "
        "[0, 1] (k1 -> 0) "
        "contains psi = 0, the deepest saturation, which leaves the integrator open: every "
        "loop here has an integrator, so no loop passes for [0, 1] and no result below is "
        "global. Column 'Re L > -1': the curve avoids every disk D(-1/k1, -1), i.e. the "
        "criterion passes for every k1 > 0, each of them still regional. Re L is evaluated "
        "in factored form, and its infimum includes the exact limit w -> 0 (frequency 0 in "
        "the table). 'plant box' = points of the plant box (30 Hz) where Re L > -1 holds. "
        "Describing function (an approximation, not a proof): predicted limit cycles where "
        "L crosses the negative real axis left of -1 (symmetric saturation at the smaller "
        "headroom)."
    )
    doc.table(
        [
            "gains",
            "(Kp, Ki, Kd)",
            "linear step up (m/s)",
            "min Re L (nominal)",
            "at (rad/s)",
            "Re L > -1 (every k1 > 0)",
            "smallest k1 / overload",
            "plant box: pass",
            "plant box: min Re L",
            "DF limit cycles",
        ],
        [
            [
                c["name"],
                tuple(round(x, 3) for x in c["gains"]),
                _fmt(c["linear_step_up"], 3),
                _fmt(c["min_real"], 4),
                _fmt(c["min_real_frequency"], 3),
                "yes" if c["every_k1_pass"] else "NO",
                "any > 0"
                if c["every_k1_pass"]
                else f"{_fmt(c['k1'], 3)} / {_fmt(c['overload'], 3)}x",
                f"{c['box_pass']}/{c['box_points']}",
                _fmt(c["box_min_real"], 4),
                "none"
                if not c["limit_cycles"]
                else "; ".join(
                    f"{_fmt(x['frequency'])} rad/s, {_fmt(x['amplitude'])} N.m"
                    for x in c["limit_cycles"]
                ),
            ]
            for c in an.circle
        ],
    )
    doc.figure(
        "circle",
        drawn(_fig_circle, an, speed),
        "Nyquist curves against the circle criterion's line Re L = -1.",
    )
    fails = [c for c in an.circle if not c["every_k1_pass"]]
    if fails:
        doc.p(
            "Nominal failures: "
            + "; ".join(
                f"{tuple(round(x, 3) for x in c['gains'])} (largest linear step "
                f"{_fmt(c['linear_step_up'], 3)} m/s"
                + (
                    ", beyond the 0-3.5 m/s speed range: it never reaches the limit)"
                    if c["linear_step_up"] > 3.5
                    else ")"
                )
                for c in fails
            )
            + ". Over the plant box Re L > -1 fails wherever Ki/Kp exceeds about the loss "
            "pole |a| = b_v/m_eff (low losses, heavy robot), Table 4 and the MIT rule's gains "
            "included (column 'plant box: pass')."
        )
    w = an.windup
    if w:
        pl = w["plant"]
        c, nw, li = w["conditional"], w["none"], w["linear"]
        doc.p(
            f"A failing corner in the nonlinear loop: {w['name']} "
            f"{tuple(round(x, 3) for x in w['gains'])} on the plant {pl['mass']:g} kg, "
            f"{pl['wheel_radius']:g} m, {pl['viscous_loss']:g} N.s/m, a {w['dv']:g} m/s step from "
            f"1 m/s (it saturates the drive), {w['duration']:g} s. Conditional anti-windup / "
            f"none / linear loop without limits: overshoot {_fmt(c['overshoot_percent'], 3)} / "
            f"{_fmt(nw['overshoot_percent'], 3)} / {_fmt(li['overshoot_percent'], 3)} %, "
            f"settling (2 %) {_fmt(c['settling_time'], 3)} / {_fmt(nw['settling_time'], 3)} / "
            f"{_fmt(li['settling_time'], 3)} s; peak-to-peak speed over the 5 s before "
            f"{w['duration'] / 2:g} s and before {w['duration']:g} s: "
            f"{_fmt(c['mid_peak_to_peak'], 3)} -> {_fmt(c['tail_peak_to_peak'], 3)} / "
            f"{_fmt(nw['mid_peak_to_peak'], 3)} -> {_fmt(nw['tail_peak_to_peak'], 3)} / "
            f"{_fmt(li['mid_peak_to_peak'], 3)} -> {_fmt(li['tail_peak_to_peak'], 3)} m/s. "
            + (
                "The oscillation decays in this run: no limit cycle, as the describing "
                "function predicts (none for any row); one run, measured, not a proof. "
                "Saturation makes this corner overshoot more and settle more slowly than its "
                "linear loop, with or without anti-windup; the criterion is sufficient only, "
                "and its failure marks where saturation is not proven harmless."
                if w["decaying"]
                else "The oscillation does NOT decay within the run: the describing function "
                "predicts no limit cycle here, so the two checks disagree."
            )
        )


def rc_speed(an: RobustAnalysis) -> float:
    return an.config.large_step_speed


def _robust_section(doc: ReportDocument, an: RobustAnalysis, n: int) -> None:
    rc = an.config
    doc.h(2, f"{n}. Robust margins over the uncertainty box")
    doc.p(
        "The box (grid points in the last column). Mass, wheel radius and losses are what the "
        "controller cannot know; the latency is the delay of the torque after its frame; frame "
        "rate and T_f are the controller's own settings, in the box because the paper gives "
        "neither: a fixed gain set is measured over them ('full box'), the projected law is "
        "checked per timing ('plant box' = the plant ranges and the latency at 30 Hz, "
        "T_f 0.1 s). Rolling resistance only moves the equilibrium torque u0."
    )
    doc.table(["quantity", "range", "grid"], [list(r) for r in rc.box.describe()])
    names = list(an.gain_sets)
    rows = []
    for name in names:
        m = an.margins[name]
        pb, fb = m["plant_box"], m["full_box"]
        g = tuple(round(x, 3) for x in m["gains"])
        where = pb["ms_at"]
        rows.append(
            [
                name,
                g,
                _fmt(pb["ms_max"], 4),
                _fmt(pb["gain_margin_min"], 4),
                _fmt(pb["phase_margin_min"], 4),
                f"{where['mass']:g} kg, {where['wheel_radius']:g} m, "
                f"{where['viscous_loss']:g} N.s/m, {where['latency']:g} fr",
                f"{_fmt(m['refined_ms_at_worst'], 4)}",
                f"{fb['unstable']}/{fb['points']}",
                _fmt(fb["ms_max"], 4),
                _fmt(fb["gain_margin_min"], 4),
                _fmt(fb["phase_margin_min"], 4),
                _fmt(m["frame_rate_limit"], 4),
                _fmt(m["frame_rate_limit_light"], 4),
                _fmt(m["latency_limit"], 4),
                _fmt(m["latency_limit_light"], 4),
            ]
        )
    doc.table(
        [
            "gain set",
            "(Kp, Ki, Kd)",
            "plant box: worst Ms",
            "worst GM",
            "worst PM (deg)",
            "worst Ms at",
            "worst Ms refined (loop_margins)",
            "full box: unstable points",
            "full box: worst Ms",
            "worst GM",
            "worst PM (deg)",
            "stable down to (Hz), nominal plant",
            "... light corner",
            "latency limit (frames at 30 Hz), nominal",
            "... light corner",
        ],
        rows,
    )
    doc.p(
        "Worst Ms over the grid (n_theta = "
        f"{rc.n_theta} frequencies per point, GM/PM interpolated between grid frequencies); the "
        "worst point's Ms is recomputed with loops.loop_margins (refined crossings, "
        "polynomial route) and its spectral radius with the state-space loop built from "
        "scipy's matrix exponential: "
        + "; ".join(
            f"{name}: Ms {_fmt(an.margins[name]['plant_box']['ms_max'], 5)} grid vs "
            f"{_fmt(an.margins[name]['refined_ms_at_worst'], 5)} refined, spectral radius "
            f"{_fmt(an.margins[name]['poly_rho_at_worst'], 8)} (polynomial roots) vs "
            f"{_fmt(an.margins[name]['state_space_rho_at_worst'], 8)} (state space)"
            for name in names
        )
        + ". 'Light corner' = 30 kg, 0.09 m, 2 N.s/m. Stability limits by bisection on the "
        "closed-loop poles (frame rate with T_f kept at 0.1 s and no latency; latency at 30 Hz)."
    )
    doc.figure(
        "robust_box",
        drawn(_fig_robust, an),
        "Worst Ms over the plant box against the frame rate and the latency, and over "
        "both boxes per gain set.",
    )
    doc.p(
        "Noise to torque (nominal plant, 30 Hz): CS = C/(1 + L) from a speed-measurement "
        "error to the total torque."
    )
    doc.table(
        [
            "gain set",
            "|C(-1)| (N.m per m/s)",
            "formula Kp + Ki h/2 + 2Kd/((T_f+h)(1+beta))",
            "max |CS|",
            "||CS||_2 impulse response",
            "||CS||_2 frequency integral",
            "torque RMS for 0.01 m/s white speed noise (N.m)",
        ],
        [
            [
                name,
                _fmt(an.margins[name]["noise"]["c_nyquist"], 5),
                _fmt(an.margins[name]["c_nyquist_formula"], 5),
                _fmt(an.margins[name]["noise"]["cs_peak"], 4),
                _fmt(an.margins[name]["noise"]["cs_h2"], 6),
                _fmt(an.margins[name]["noise"]["cs_h2_frequency"], 6),
                _fmt(an.margins[name]["torque_rms_per_cm_s"], 4),
            ]
            for name in names
        ],
    )


def _law_section(doc: ReportDocument, an: RobustAnalysis, speed: SpeedConfig, n: int) -> None:
    doc.h(2, f"{n}. An adaptive law on a checked gain set: projected normalised gradient")
    pc = ProjectedGradientConfig()
    gs = CERTIFIED_30HZ
    doc.p(
        "Choice. Same loss as the implemented MIT rule (the error one frame after each output), "
        "so the comparison isolates what the law adds: K_t = Proj_Theta(K_{t-1} + gamma e^a "
        "sigma psi / (c + psi.psi)), psi = s sigma phi, with gamma "
        f"{pc.gamma:g}, sigma {pc.scales}, c {pc.normaliser:g} (m/s)^2 and Theta the box Kp "
        f"{gs.kp}, Ki {gs.ki}, Kd {gs.kd} (`gaavoid run --pid projected`, `RunConfig(pid="
        "'projected')`, pid = \"projected\" in sweeps). Why not the alternatives: "
        "sigma-modification pulls the gains toward a nominal value but does not keep them in "
        "a stable set; Lyapunov-based MRAC needs a reference model and a plant of known "
        "relative degree and sign of b, and replaces the paper's PID structure. Projection "
        "keeps the PID and makes the set, not the law, carry the robustness, and the set can "
        "be checked before a run. What follows says, claim by claim, how strong each check is "
        "(proof, certificate at grid points, or measurement); the claims table at the top "
        "gives the same in one place."
    )
    rc = an.config
    cert = an.certificate
    ly = cert.get("lyapunov")
    start = gs.project((speed.kp, speed.ki, speed.kd))
    sw = an.switching
    bound = _fmt(an.laws.get("step_bound_per_mps", math.nan), 3)
    grid_gains = tuple(round(x, 3) for x in cert["ms_grid_gains"])
    where = cert["ms_grid_point"]
    plant = (
        f"{where.get('mass', math.nan):g} kg, {where.get('wheel_radius', math.nan):g} m, "
        f"{where.get('viscous_loss', math.nan):g} N.s/m, {where.get('latency', math.nan):g} frame"
    )
    box = rc.plant_box
    grid_text = (
        f"{box.points}^3 plant grid (mass {box.mass[0]:g}-{box.mass[1]:g} kg, wheel radius "
        f"{box.wheel_radius[0]:g}-{box.wheel_radius[1]:g} m, losses {box.viscous_loss[0]:g}-"
        f"{box.viscous_loss[1]:g} N.s/m) x {box.latency_points} latencies "
        f"{box.latency[0]:g}-{box.latency[1]:g} frame, 30 Hz, T_f 0.1 s"
    )
    items = [
        "Proof 1 (set): the gains are in Theta at every frame, the first included "
        f"(Table 4 is projected to ({start[0]:g}, {start[1]:g}, {start[2]:g})). Domain: every "
        "run of the law, by construction of the projection.",
        "Proof 2 (rate): ||(K_t - K_{t-1})/sigma|| <= gamma |e^a| / (2 sqrt c) = "
        f"{bound} per m/s of error, whatever the regressor (x/(c + x^2) <= 1/(2 sqrt c)).",
        "Measurement 3 (robust Ms <= 2), not a proof: measured on a 5^3 grid of Theta times "
        f"the {grid_text}: worst Ms {_fmt(cert['ms_grid'], 4)} at gains {grid_gains}, plant "
        f"{plant}; {cert['samples']} seeded random (gains, plant) samples refined with "
        f"loops.loop_margins: worst {_fmt(cert['ms_sample'], 4)} (limit {MS_TARGET:g}). Between "
        "grid points and samples nothing is bounded.",
    ]
    if ly is None:
        items.append(
            "Certificate 4 (Lyapunov, the LMI): skipped, cvxpy is not installed "
            "(pip install 'gaavoid-cosim[lmi]' adds it)."
        )
    else:
        lyap = (
            "feasible at every grid point" if ly["feasible"] else f"NOT feasible at {ly['failed']}"
        )
        items.append(
            "Certificate 4 (Lyapunov, a certified numerical bound at grid points only): the "
            "loop matrix is affine in each of b, Kp, Ki, Kd, so a quadratic Lyapunov function "
            "that decreases at the 16 vertices (8 gain corners x the extremes of b) decreases "
            "on their convex hull. Solved with "
            f"cvxpy ({ly['solver']}) separately at each of {ly['groups']} grid points of (loss "
            f"pole a, latency), one P per point: {lyap}; decay V_(k+1) <= rho^2 V_k with rho = "
            f"{_fmt(ly['rho'], 7)} per frame (rho^2 rechecked with numpy eigenvalues: "
            f"{_fmt(ly['max_check'], 8)}). In the run's own time scale: a time constant "
            f"-h/ln(rho) = {_fmt(ly.get('time_constant'), 3)} s, against {_run_lengths(an)}, and "
            f"cond(P) up to {_fmt(ly['condition'], 3)}, so the state may first grow by up to "
            f"sqrt(cond P) = {_fmt(ly.get('transient_bound'), 3)} times (scaled states). What "
            "it covers: the unsaturated linear loop, at those grid points of (a, latency), for "
            "any gain sequence in Theta, jumping every frame if it likes (b anywhere in its "
            "range). What it does not: values of a and of the latency between grid points (a "
            "P found at one latency need not hold at the next), saturation (the LMI has no "
            "saturation sector), and tracking: with a nonzero set "
            "point the integrator's equilibrium moves when Ki changes, so the certificate "
            "bounds the error while the gains move; it does not prove convergence to the set "
            "point. Cross-check (measured): gains jumping between random vertices every frame "
            f"for {sw['frames']} frames, {sw['runs']} runs at the light and heavy corners: the "
            f"state's norm never grew beyond {_fmt(sw['peak_growth_max'], 3)} times its start "
            f"and ended at {_fmt(sw['final_ratio_max'], 3)} of it."
        )
    items.append(
        "Domain of items 3 and 4 (1 and 2 hold in every run): the linear loop (torque "
        "inside its limits; the law takes no step after a saturated or overridden frame), "
        "the plant box at 30 Hz, T_f 0.1 s, the latency "
        "grid (0, 1/4, ..., 1 frame; b is covered exactly, the loss pole and latency on a "
        "grid). Theta is not a tracking optimum: Kp above 32 or Kd above 1 breaks Ms <= 2 "
        "at the light corner with one frame of latency (measured); Kp below 16 with Ki up to 2 "
        "admits no common Lyapunov function at some grid point; Ki below 0.4 makes the slow "
        "pole too slow for the LMI at the margin used."
    )
    doc.items(items)
    if an.designed:
        skipped = (
            "skipped (no cvxpy)"
            if cert.get("lyapunov") is None
            else "not computed (--design-lmi)"
            if not an.config.design_lmi
            else "skipped"
        )
        doc.p(
            "Boxes for other frame rates (design_gain_set: the 30 Hz box with every bound "
            "multiplied by the largest factor whose worst Ms over a 3^3 gain grid and the plant "
            "grid at that rate stays <= 2 (measured); T_f 0.1 s; with --design-lmi the LMI "
            "solved again at that rate, at the same grid points of (a, latency)). So each of "
            "these frame rates has a gain set of its own, checked the same way as the 30 Hz one"
            + (
                ":"
                if an.config.design_lmi
                else " in Ms; the LMI column is not computed by default (about 1.5 s of CPU per "
                "frame rate): `gaavoid report control --design-lmi` fills it in:"
            )
        )
        doc.table(
            ["frame rate (Hz)", "factor", "Kp", "Ki", "Kd", "worst Ms (grid)", "Lyapunov (rho)"],
            [
                [
                    _fmt(d["frame_rate"]),
                    _fmt(d.get("scale"), 3),
                    tuple(round(x, 3) for x in d["kp"]) if d["kp"] else "none",
                    tuple(round(x, 3) for x in d["ki"]) if d["kp"] else "-",
                    tuple(round(x, 3) for x in d["kd"]) if d["kp"] else "-",
                    _fmt(d.get("ms"), 4),
                    ("feasible, " + _fmt(d["lyapunov"]["rho"], 7))
                    if (d.get("lyapunov") or {}).get("feasible")
                    else "not feasible"
                    if d.get("lyapunov")
                    else skipped
                    if d.get("kp")
                    else "-",
                ]
                for d in an.designed
            ],
        )
    laws = an.laws
    if "comparison" not in laws:
        doc.p("No co-simulated seeds: no three-way comparison.")
        return
    comp = laws["comparison"]
    seeds = laws["seeds"]

    def fmt_row(key: str, label: str, unit: str) -> list[str]:
        fm = comp[key]["mit_vs_fixed"]
        pm = comp[key]["projected_vs_mit"]
        pf = comp[key]["projected_vs_fixed"]
        return [
            label,
            f"{_fmt(fm['a_mean'], 4)}{unit}",
            f"{_fmt(fm['b_mean'], 4)}{unit}",
            f"{_fmt(pm['b_mean'], 4)}{unit}",
            f"{100 * pm['relative_change']:+.1f} % ({pm['b_lower']}/{pm['pairs']}, "
            f"p = {_fmt(pm['sign_test_p'], 2)})",
            f"{100 * pf['relative_change']:+.1f} % ({pf['b_lower']}/{pf['pairs']})",
        ]

    doc.p(
        f"Three-way comparison on the same seeds ({seeds[0]}..{seeds[-1]}, n = {len(seeds)}): "
        "the fixed and MIT-rule runs of section 6 and one run per seed with the projected law; "
        "'replay' = the nonlinear loop on the fixed run's set points and brake flags (the same "
        "reference for all three). Columns: means; projected vs MIT (projected lower in k/n "
        "seeds, exact sign test); projected vs fixed."
    )
    doc.table(
        ["metric", "fixed", "MIT rule", "projected", "projected vs MIT", "projected vs fixed"],
        [
            fmt_row("replay_iae", "replay IAE", " m"),
            fmt_row("charge_rmse", "RMSE, PID in charge", " m/s"),
            fmt_row("mean_abs_error", "whole run mean |e|", " m/s"),
            fmt_row("rmse", "whole run RMSE", " m/s"),
            fmt_row("control_error_paper", "Eq. 10 ratio", ""),
        ],
    )
    wb = laws["worst_box_ms"]
    per = laws["per_seed"]
    doc.p(
        f"Worst case over the plant box along the runs (every {an.config.envelope_stride}th "
        f"frame, all seeds): fixed {_fmt(wb['fixed'], 4)}, MIT rule {_fmt(wb['mit'], 4)}, "
        f"projected {_fmt(wb['projected'], 4)} (target <= {MS_TARGET:g}: "
        f"{'met' if laws['box_ms_target_met'] else 'NOT met'}). Nominal-plant envelope of the "
        "projected runs: worst Ms "
        f"{_fmt(max(r['env_ms_max'] for r in per['projected']), 4)}, worst GM "
        f"{_fmt(min(r['env_gain_margin_min'] for r in per['projected']), 4)}, worst PM "
        f"{_fmt(min(r['env_phase_margin_min'] for r in per['projected']), 4)} deg. The nonlinear "
        "loop model reproduces the projected runs to "
        f"{max(e['v'] for e in laws['nlsys_error']):.1e} m/s (speed) and "
        f"{max(e['kp'] for e in laws['nlsys_error']):.1e} (Kp). Target 'tracks at least as well "
        f"as the MIT rule' (replay IAE and in-charge RMSE means not higher): "
        f"{'met' if laws['tracks_at_least_as_well'] else 'NOT met'}."
    )
    doc.table(
        [
            "seed",
            "replay IAE fixed / MIT / projected (m)",
            "RMSE in charge (m/s)",
            "mean |e| (m/s)",
            "worst box Ms",
            "final gains MIT",
            "final gains projected",
        ],
        [
            [
                s,
                " / ".join(_fmt(per[k][i]["replay_iae"], 4) for k in ("fixed", "mit", "projected")),
                " / ".join(
                    _fmt(per[k][i]["charge_rmse"], 4) for k in ("fixed", "mit", "projected")
                ),
                " / ".join(
                    _fmt(per[k][i]["mean_abs_error"], 4) for k in ("fixed", "mit", "projected")
                ),
                " / ".join(_fmt(per[k][i]["box_ms_max"], 4) for k in ("fixed", "mit", "projected")),
                _gains_final(laws, s, "mit"),
                _gains_final(laws, s, "projected"),
            ]
            for i, s in enumerate(seeds)
        ],
    )
    doc.figure(
        "three_laws",
        drawn(_fig_laws, an),
        "Kp and Kd along the runs, the frozen-gain Ms on the nominal plant, and the worst "
        "Ms over the plant box per frame.",
    )


def _run_lengths(an: RobustAnalysis) -> str:
    """'runs of a-b s' from the co-simulated runs of the comparison."""
    ends = [
        float(s["t_all"][-1])
        for s in an.laws.get("series", [])
        if s.get("law") in ("fixed", "mit", "projected") and len(s.get("t_all", ())) > 0
    ]
    if not ends:
        return "the co-simulated runs"
    return f"co-simulated runs of {min(ends):.3g}-{max(ends):.3g} s"


def _gains_final(laws: dict[str, Any], seed: int, law: str) -> str:
    for s in laws.get("series", []):
        if s["seed"] == seed and s["law"] == law:
            return f"({s['kp'][-1]:.3g}, {s['ki'][-1]:.3g}, {s['kd'][-1]:.3g})"
    return "n/a"


def _eq10_section(doc: ReportDocument, an: RobustAnalysis, speed: SpeedConfig, n: int) -> None:
    e = an.eq10
    doc.h(2, f"{n}. Eq. 10-11 as printed: the gains diverge")
    doc.p(
        "Eq. 10 takes L = (v_ref,t-1 - v_t)/e_{t-1} as the loss and Eq. 11 steps K_n <- K_n - "
        "eta_n dL/dK_n. With dv_t/dK = s phi, dL/dKp = -s phi_p / e_{t-1} = -s: a constant. So "
        "Kp grows by eta_p s every frame whatever the error (L has no minimum), and Ki, Kd move "
        "by s I/e and s d/e, which blow up as e -> 0. The nonlinear loop with this law, the "
        f"Table-4 start, rates {tuple(speed.learning_rates)}, torque limits on, no gain bounds, "
        f"driven by the {e['source']}, for {an.config.eq10_duration:g} s: Kp ends at "
        f"{_fmt(e['kp_final'], 4)} (median step {_fmt(e['kp_step_median'], 4)} per frame; "
        f"eta_p b h = {_fmt(e['kp_step_expected'], 4)}; {e['kp_steps_positive']} steps up, "
        f"{e['kp_steps_negative']} down), Ki {_fmt(e['ki_final'], 4)}, Kd "
        f"{_fmt(e['kd_final'], 4)} (lowest {_fmt(e['kd_min'], 4)}); the frozen loop first "
        f"becomes unstable at t = {_fmt(e['first_unstable_time'], 3)} s (spectral radius up to "
        f"{_fmt(e['rho_max'], 4)}). That is why the implemented rule differs from the printed one: "
        "it minimises J = (e^a/e_s)^2/2, which has a minimum (deadbeat, Kp about 1/b_d), and it "
        "bounds the gains."
    )
    doc.figure(
        "eq10_divergence",
        drawn(_fig_eq10, an),
        "Eq. 10-11 as printed in the nonlinear loop: gains, frozen-loop spectral radius, "
        "speed and torque.",
    )
