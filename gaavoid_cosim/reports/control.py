"""The control report: fixed versus adaptive PID gains on the 30 Hz speed loop.

The numbers come from :func:`gaavoid_cosim.studies.control.analyse_control`
(re-exported here); :func:`write_control_report` renders its
:class:`~gaavoid_cosim.studies.control.ControlAnalysis` into ``report.html``
(self-contained: figures embedded as base64 PNG), ``report.md`` (figures in
``figures/``) and ``numbers.json`` (every number in the tables).
``gaavoid report control`` and ``analysis/fixed_vs_adaptive.py`` call both.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.reports import control_certificates
from gaavoid_cosim.reports.control_baseline import (
    baseline_claims,
    baseline_verdict_lines,
    write_baseline_section,
)
from gaavoid_cosim.reports.control_claims import claims_rows
from gaavoid_cosim.reports.control_common import drawn, png, rendering_on
from gaavoid_cosim.reports.control_robust import figure_tasks, verdict_lines, write_sections
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import pct as _pct
from gaavoid_cosim.reports.render import sig as _f
from gaavoid_cosim.studies.control import (
    PHASE_TOLERANCE,
    ROBUSTNESS_TOLERANCE,
    ControlAnalysis,
    ControlReportConfig,
    RunPair,
    SweepCell,
    _adapted_or_all,
    analyse_control,
    gain_box_envelope,
    median_final_gains,
    stage_printer,
    tracking_metrics,
)

__all__ = [
    "DEFAULT_OUT",
    "PHASE_TOLERANCE",
    "ROBUSTNESS_TOLERANCE",
    "ControlAnalysis",
    "ControlReportConfig",
    "RunPair",
    "SweepCell",
    "analyse_control",
    "gain_box_envelope",
    "median_final_gains",
    "command_line",
    "tracking_metrics",
    "write_control_report",
]

#: Default report directory (git-ignored).
DEFAULT_OUT = Path("analysis/reports/control")


# ================================================================================= document


def _db(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{20 * math.log10(x):.2f} dB"


# ================================================================================== figures


_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")


def _fig_step(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    st = an.step
    free = linear.limits_off(an.speed)
    lin = linear.linearise_casadi(an.config.step_speed)
    ax = axes[0]
    ax.plot(st.t, st.response, "k.", ms=4, label=f"co-simulation (FMU), step {st.dv:g} m/s")
    for name, kw, style in (
        ("discrete 30 Hz model", {}, "-"),
        ("discrete + 1 extra frame (wrong)", {"extra_delay": 1}, "--"),
        ("continuous model", {"continuous": True}, ":"),
    ):
        t, y = linear.step_response(linear.speed_loop(free, lin, **kw), float(st.t[-1]))
        ax.plot(t, y, style, lw=1.6, label=name)
    ax.set_xlim(0, min(3.0, st.t[-1]))
    ax.set_xlabel("time since the step (s)")
    ax.set_ylabel("speed change / step (-)")
    ax.set_title("Model validation: reference step, fixed gains")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    horizon = 3.0
    for i, (name, fz) in enumerate(an.frozen.items()):
        loop = fz["loop"]
        if not loop.stable:
            continue
        t, y = linear.step_response(loop, horizon)
        ax.step(
            t,
            y,
            where="post",
            color=_COLORS[i % len(_COLORS)],
            lw=1.6,
            label=f"{name}: Kp {fz['kp']:.3g}, Ki {fz['ki']:.3g}, Kd {fz['kd']:.3g}",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed / step (-)")
    ax.set_title("Step overlay: fixed vs frozen adaptive gains (discrete loop)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return png(fig)


_PLOT_LOOPS = (
    ("adaptive, median final gains", _COLORS[2], "-"),
    ("adaptive, largest Ms after adapting", _COLORS[3], "-"),
    ("gain box, largest Ms", _COLORS[1], "-."),
)


def _loops_for_plots(an: ControlAnalysis) -> list[tuple[str, linear.SpeedLoop, str, str]]:
    out = [
        ("fixed, discrete 30 Hz", an.loops["discrete"], _COLORS[0], "-"),
        ("fixed, continuous", an.loops["continuous"], "#777777", ":"),
    ]
    for name, color, style in _PLOT_LOOPS:
        if name in an.frozen:
            out.append((name, an.frozen[name]["loop"], color, style))
    return out


def _fig_bode(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, (am, ap) = plt.subplots(2, 1, figsize=(9.5, 7), sharex=True)
    nyq = an.loops["discrete"].nyquist_frequency
    for name, loop, color, style in _loops_for_plots(an):
        w = np.logspace(-2, math.log10(nyq if loop.discrete else 1e3), 1500)
        if loop.discrete:
            w[-1] = nyq
        lv = loop.loop_response(w)
        m = linear.loop_margins(loop, an.config.n_freq)
        label = f"{name}: GM {_db(m.gain_margin)}, PM {m.phase_margin:.1f} deg"
        am.semilogx(w, 20 * np.log10(np.abs(lv)), style, color=color, label=label)
        ap.semilogx(w, np.degrees(np.unwrap(np.angle(lv))), style, color=color)
        if math.isfinite(m.gain_crossover):
            ap.plot(m.gain_crossover, -180 + m.phase_margin, "o", color=color)
            ap.vlines(m.gain_crossover, -180, -180 + m.phase_margin, color=color, lw=2)
        if math.isfinite(m.gain_margin):
            am.vlines(m.phase_crossover, -20 * math.log10(m.gain_margin), 0, color=color, lw=3)
            am.plot(m.phase_crossover, -20 * math.log10(m.gain_margin), "s", color=color)
    for ax in (am, ap):
        ax.axvline(nyq, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3, which="both")
    am.axhline(0, color="k", lw=0.8)
    ap.axhline(-180, color="k", lw=0.8)
    am.set_ylabel("|L| (dB)")
    ap.set_ylabel("arg L (deg)")
    ap.set_xlabel("frequency (rad/s); dashed: Nyquist frequency pi/h")
    am.set_ylim(-30, 60)
    am.legend(fontsize=7.5)
    am.set_title(
        "Loop gain L = C P: gain margin (bar and square at the phase crossover), "
        "phase margin (bar and dot)",
        fontsize=10,
    )
    return png(fig)


def _fig_nyquist(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 7))
    th = np.linspace(0, 2 * np.pi, 400)
    for name, loop, color, style in _loops_for_plots(an):
        w = loop.frequency_grid(4000, 1e-2)
        lv = loop.loop_response(w)
        m = linear.loop_margins(loop, an.config.n_freq)
        ax.plot(lv.real, lv.imag, style, color=color, label=f"{name} (Ms {m.ms:.3f})")
        ax.plot(lv.real, -lv.imag, style, color=color, alpha=0.3)
        r = 1.0 / m.ms
        ax.plot(-1 + r * np.cos(th), r * np.sin(th), "--", color=color, lw=1, alpha=0.9)
    ax.plot([-1], [0], "k+", ms=12, mew=2)
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-2.5, 2.0)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(fontsize=7.5, loc="lower right")
    ax.set_title("Nyquist (0 < w <= pi/h; pale: mirror) with circles |1 + L| = 1/Ms", fontsize=10)
    return png(fig)


def _fig_gang(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    nyq = an.loops["discrete"].nyquist_frequency
    for name, loop, color, style in _loops_for_plots(an):
        w = np.logspace(-2, math.log10(nyq if loop.discrete else 1e3), 1200)
        if loop.discrete:
            w[-1] = nyq
        lv = loop.loop_response(w)
        p = loop.plant_response(w)
        c = loop.controller_response(w)
        s = 1 / (1 + lv)
        for ax, val, title in (
            (axes[0, 0], s, "S = 1/(1+L): reference -> error"),
            (axes[0, 1], lv * s, "T = L/(1+L): reference -> speed"),
            (axes[1, 0], p * s, "PS: load torque -> speed ((m/s)/(N.m))"),
            (axes[1, 1], c * s, "CS: reference / noise -> torque (N.m/(m/s))"),
        ):
            ax.loglog(w, np.abs(val), style, color=color, label=name)
            ax.set_title(title, fontsize=10)
    for ax in axes.flat:
        ax.axvline(nyq, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[1]:
        ax.set_xlabel("frequency (rad/s)")
    axes[0, 0].legend(fontsize=7.5)
    fig.suptitle("Gang of four (magnitudes; dashed: Nyquist frequency)")
    return png(fig)


def _fig_gains(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    sp = an.speed
    for i, p in enumerate(an.pairs):
        log = p.adaptive.log
        for ax, k in zip(axes, ("kp", "ki", "kd"), strict=True):
            ax.plot(log["t"], log[k], color=_COLORS[i % len(_COLORS)], lw=1, label=f"seed {p.seed}")
    for ax, k, unit, fixed in zip(
        axes,
        ("Kp", "Ki", "Kd"),
        ("N.m.s/m", "N.m/m", "N.m.s2/m"),
        (sp.kp, sp.ki, sp.kd),
        strict=True,
    ):
        ax.axhline(fixed, color="k", ls="--", lw=1, label="fixed (Table 4)")
        ax.set_ylabel(f"{k} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("Adapted gains along the co-simulated runs")
    return png(fig)


def _fig_envelope(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    fm = an.margins["discrete"]
    for i, p in enumerate(an.pairs):
        env = p.envelope
        c = _COLORS[i % len(_COLORS)]
        axes[0].plot(env.t, env.ms, color=c, lw=1, label=f"seed {p.seed}")
        axes[1].plot(env.t, 20 * np.log10(env.gain_margin), color=c, lw=1)
        axes[2].plot(env.t, env.spectral_radius, color=c, lw=1)
    axes[0].axhline(fm.ms, color="k", ls="--", lw=1, label=f"fixed gains {fm.ms:.3f}")
    axes[1].axhline(fm.gain_margin_db, color="k", ls="--", lw=1)
    axes[2].axhline(fm.spectral_radius, color="k", ls="--", lw=1)
    axes[2].axhline(1.0, color="r", lw=0.8)
    axes[0].set_ylabel("Ms (-)")
    axes[1].set_ylabel("gain margin (dB)")
    axes[2].set_ylabel("spectral radius (-)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=6)
    axes[0].set_title("Frozen-gain envelope along the adaptive runs")
    return png(fig)


def _fig_nlsys(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    p = an.pairs[0]
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for mode, color in (("fixed", _COLORS[0]), ("adaptive", _COLORS[1])):
        log = getattr(p, mode).log
        rep = p.nlsys[mode]
        axes[0].plot(
            log["t"], log["v"], color=color, lw=2.5, alpha=0.4, label=f"{mode}: co-simulation"
        )
        axes[0].plot(rep.t, rep.v, "--", color=color, lw=1, label=f"{mode}: nlsys")
        if mode == "adaptive":
            axes[1].plot(
                log["t"], log["kp"], color=color, lw=2.5, alpha=0.4, label="Kp co-simulation"
            )
            axes[1].plot(rep.t, rep.kp, "--", color=color, lw=1, label="Kp nlsys")
    axes[0].plot(p.fixed.log["t"], p.fixed.log["v_ref"], "k:", lw=1, label="set point (fixed run)")
    axes[0].set_ylabel("speed (m/s)")
    axes[1].set_ylabel("Kp (N.m.s/m)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title(f"Nonlinear loop model (control.nlsys) vs co-simulation, seed {p.seed}")
    return png(fig)


def _fig_tracking(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    for ax, key, label in (
        (axes[0], "mean_abs_error", "mean |e| (m/s)"),
        (axes[1], "rmse", "RMSE (m/s)"),
        (axes[2], "charge_rmse", "RMSE, PID in charge (m/s)"),
    ):
        f = np.array([p.metrics["fixed"][key] for p in an.pairs], dtype=float)
        a = np.array([p.metrics["adaptive"][key] for p in an.pairs], dtype=float)
        ax.plot(f, a, "o", color=_COLORS[1])
        for p, x, y in zip(an.pairs, f, a, strict=True):
            ax.annotate(str(p.seed), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        both = np.r_[f, a]
        both = both[np.isfinite(both)]
        if both.size:
            lo, hi = float(both.min()) * 0.9, float(both.max()) * 1.1
            ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel(f"fixed: {label}")
        ax.set_ylabel(f"adaptive: {label}")
        ax.grid(alpha=0.3)
    fig.suptitle("Co-simulated tracking error per seed (below the diagonal: adaptive lower)")
    return png(fig)


def _fig_sweep(an: ControlAnalysis) -> bytes:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    fm = an.margins["discrete"]
    for i, period in enumerate(an.config.sweep_periods):
        cells = sorted((c for c in an.sweep if c.period == period), key=lambda c: c.scale)
        x = [c.scale for c in cells]
        col = _COLORS[i % len(_COLORS)]
        axes[0].plot(x, [c.mean_abs_error for c in cells], "o-", color=col, label=f"M = {period}")
        axes[0].plot(x, [c.charge_rmse for c in cells], "s--", color=col, ms=4)
        axes[1].plot(x, [c.ms_adapted_max for c in cells], "o-", color=col, label=f"M = {period}")
        axes[1].plot(x, [c.ms_final for c in cells], "s--", color=col, ms=4)
        axes[2].plot(
            x, [c.phase_margin_adapted_min for c in cells], "o-", color=col, label=f"M = {period}"
        )
    axes[1].axhline(fm.ms, color="k", ls=":", lw=1, label="fixed gains")
    axes[2].axhline(fm.phase_margin, color="k", ls=":", lw=1, label="fixed gains")
    axes[0].set_ylabel("mean |e| (solid), RMSE in charge (dashed), m/s")
    axes[1].set_ylabel("Ms: worst after adapting (solid), final (dashed)")
    axes[2].set_ylabel("PM after adapting, worst frame (deg)")
    for ax in axes:
        ax.set_xlabel("adaptation-rate scale (0 = fixed gains)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7.5)
    fig.suptitle("Sweep over the adaptation rates and the period M (means / worst over seeds)")
    return png(fig)


# ==================================================================================== writing


def _definitions(doc: ReportDocument, an: ControlAnalysis) -> None:
    c = an.config
    doc.h(2, "1. Metric definitions")
    doc.p(
        "Notation: frame period h = 1/30 s; speed v (m/s); set point r = |v_ref| (m/s); speed "
        "error e = r - v (m/s, the PID input); u = total drive torque of the four wheels (N.m, "
        "negative = brake); z = e^{j w h}. Loop L = C P, S = 1/(1+L), T = L/(1+L)."
    )
    doc.table(
        ["metric", "formula", "units", "scenario"],
        [
            [
                "a, b",
                "a = df/dv, b = df/du at f(v0, u0) = 0",
                "1/s, (m/s^2)/(N.m)",
                "plant linearised at v0 (CasADi Jacobian; FMU directional derivatives)",
            ],
            [
                "a_d, b_d",
                "a_d = e^{a h}, b_d = b (e^{a h} - 1)/a (ZOH)",
                "-, (m/s)/(N.m)",
                "one frame, torque held",
            ],
            [
                "closed-loop poles, spectral radius rho",
                "roots of den_L + num_L; rho = max |z_i|",
                "-",
                "frozen LTI loop; stable iff rho < 1",
            ],
            [
                "gain margin GM",
                "1/|L| at arg L = -180 deg (incl. z = -1); also 20 log10 GM",
                "factor, dB",
                "frozen loop; cross-checked with 1/|L(-1)| and a gain scan",
            ],
            [
                "phase margin PM, crossover w_gc",
                "180 deg - |arg L| at |L| = 1",
                "deg, rad/s",
                "frozen loop",
            ],
            ["Ms, Mt", "max_w |S|, max_w |T| over 0 < w <= pi/h", "-", "frozen loop"],
            [
                "disk margin alpha (skew 0)",
                "alpha = 1/max_w |S - 1/2|; gain range "
                "((2-alpha)/(2+alpha), (2+alpha)/(2-alpha)), phase 2 atan(alpha/2)",
                "-, factor, deg",
                "frozen loop",
            ],
            ["bandwidth w_B", "lowest w with |T| = |T(1)| 10^(-3/20)", "rad/s", "frozen loop"],
            [
                "rise / settling time, overshoot",
                "10-90 %; last entry into the 2 % band; peak above final",
                "s, s, %",
                f"unit reference step, linear loop, {c.step_horizon:g} s",
            ],
            [
                "IAE, ISE, ITAE (step)",
                "sum |e_k| h, sum e_k^2 h, sum t_k |e_k| h",
                "m, m^2/s, m.s",
                "per 1 m/s reference step, linear loop",
            ],
            [
                "IAE, ISE (run)",
                "sum |e_k| h, sum e_k^2 h over the logged frames",
                "m, m^2/s",
                f"co-simulation, scenario {c.scenario!r}, M = {c.period}",
            ],
            [
                "mean |e|, RMSE",
                "mean_k |e_k|, sqrt(mean_k e_k^2) over all frames",
                "m/s",
                "co-simulation (what the run really tracked)",
            ],
            [
                "RMSE, PID in charge",
                "RMSE over frames with the steering brake idle and the torque inside its limits",
                "m/s",
                "co-simulation",
            ],
            [
                "control error (paper Eq. 10)",
                "mean |(r_{k-1} - v_k)/e_{k-1}|, |e_{k-1}| >= 0.05 m/s",
                "-",
                "co-simulation (gaavoid_cosim.experiments.metrics)",
            ],
            [
                "frozen-gain envelope",
                "the above per frame with that frame's gains and the plant "
                f"at clip(v_k, {c.speed_band[0]:g}, {c.speed_band[1]:g}) m/s",
                "per frame",
                "along each adaptive co-simulation",
            ],
            [
                "replay IAE",
                "IAE of the nlsys loop driven by the fixed run's set points and brake flags",
                "m",
                "same reference for both controllers",
            ],
            [
                "largest linear step",
                "(u_max - u0) / max_k y_u(k), y_u the step response of CS (first frame "
                "Kp + Ki h + Kd/(T_f + h))",
                "m/s",
                "linear loop; beyond it the torque saturates",
            ],
            [
                "circle criterion (sector [k1, 1], k1 > 0)",
                "nominal loop stable and L(e^{jwh}) outside the disk on [-1/k1, -1]; Re L > -1 "
                "for all w: passes for every k1 > 0 (never for k1 = 0: integrator)",
                "-",
                "saturation as a sector nonlinearity, PID linear; a frequency condition "
                "only: no stability statement for the saturated loop without a region of "
                "attraction (the invariant ellipsoids of the certificates section)",
            ],
            [
                "describing-function limit cycle",
                "L(e^{jwh}) = -1/N(A), N the saturation's describing function",
                "rad/s, N.m",
                "symmetric saturation at the smaller torque headroom",
            ],
            [
                "worst case over a box",
                "max Ms, min GM, min PM, max rho over every grid point of the box",
                "-, factor, deg, -",
                "plant box: mass, wheel radius, losses, latency at 30 Hz; full box: also "
                "frame rate and T_f",
            ],
            [
                "noise to torque",
                "|C(-1)|; ||CS||_2 = sqrt(sum of the squared impulse response)",
                "N.m per m/s",
                "nominal plant, white speed-measurement noise",
            ],
            [
                "Lyapunov decay rho",
                "V = x' P x with A_i' P A_i <= rho^2 P at every vertex (cvxpy LMI); time "
                "constant -h/ln rho; transient growth <= sqrt(cond P)",
                "per frame; s; factor",
                "gain set Theta x the plant's input gain b, one P per grid point of (loss "
                "pole, latency)",
            ],
        ],
    )


def _verdict_section(doc: ReportDocument, an: ControlAnalysis) -> None:
    v = an.verdict
    doc.h(2, "2. Verdict")
    if not v:
        doc.p("No co-simulated runs: no verdict.")
        return
    env, fx, box = v["envelope"], v["fixed"], v["gain_box"]
    seeds = v["seeds"]

    def cmp(d: dict[str, Any], unit: str, digits: int = 4) -> str:
        return (
            f"fixed {_f(d['fixed_mean'], digits)}{unit} vs adaptive "
            f"{_f(d['adaptive_mean'], digits)}{unit} ({_pct(d['relative_change'])}; adaptive "
            f"lower in {d['adaptive_lower']}/{d['pairs']} seeds, sign test p = "
            f"{_f(d['sign_test_p'], 2)})"
        )

    stable_text = (
        "every frozen loop stable" if v["all_frozen_stable"] else "SOME FROZEN LOOP UNSTABLE"
    )
    ms_at = tuple(round(x, 3) for x in box["ms_at"])
    sp = an.speed
    kd_down = sum(1 for p in an.pairs if p.envelope.kd[-1] < sp.kd)
    kp_top = sum(1 for p in an.pairs if p.envelope.kp[-1] >= 0.95 * sp.kp_bounds[1])
    doc.p(f"**{v['summary']}**")
    doc.p(
        f"Scenario `{an.config.scenario}`, M = {an.config.period}, seeds {seeds[0]}..{seeds[-1]} "
        f"(n = {len(seeds)}), each run once with fixed and once with adaptive gains; the 30 Hz "
        "loop exactly as co-simulated (FMU plant, one frame per step)."
    )
    doc.items(
        [
            "Controller alone, same set points and brake flags for both (nlsys replay of the "
            "fixed runs; the nlsys model reproduces the co-simulation, see section 6): IAE "
            + cmp(v["replay_iae"], " m")
            + "; RMSE "
            + cmp(v["replay_rmse"], " m/s")
            + ".",
            "Co-simulated, frames with the PID in charge (no steering brake, torque inside its "
            "limits): RMSE " + cmp(v["charge_rmse"], " m/s") + ".",
            "Co-simulated, whole runs (start from rest, steering brake and the planner's "
            "reaction to the robot included): mean |e| "
            + cmp(v["mean_abs_error"], " m/s")
            + "; RMSE "
            + cmp(v["rmse"], " m/s")
            + "; IAE "
            + cmp(v["iae"], " m", 3)
            + ".",
            "Paper's control error (Eq. 10 ratio): "
            + cmp(v["control_error_paper"], "")
            + "; the paper reports 0.35569 vs 0.29003 (-18.5 %). At 30 Hz the error changes "
            "little from one frame to the next, so the ratio sits near 1 for both.",
            f"Robustness, fixed gains (discrete 30 Hz loop): Ms {_f(fx['ms'], 4)}, GM "
            f"{_f(fx['gain_margin'], 4)} ({_db(fx['gain_margin'])}), PM {_f(fx['phase_margin'], 4)}"
            f" deg, disk margin {_f(fx['disk_margin'], 4)}, spectral radius "
            f"{_f(fx['spectral_radius'], 6)}.",
            f"Robustness, adaptive frozen-gain envelope over {env['frames']} frames: worst Ms "
            f"{_f(env['ms_max'], 4)} (median {_f(env['ms_median'], 4)}; "
            f"{100 * env['frames_ms_above_fixed']:.1f} % of frames above the fixed Ms), worst GM "
            f"{_f(env['gain_margin_min'], 4)} ({_db(env['gain_margin_min'])}), worst PM "
            f"{_f(env['phase_margin_min'], 4)} deg, worst disk margin "
            f"{_f(env['disk_margin_min'], 4)}, largest spectral radius "
            f"{_f(env['spectral_radius_max'], 6)} ({stable_text}). Over the frames whose gains "
            f"had moved: worst Ms {_f(env['adapted_ms_max'], 4)}, worst GM "
            f"{_f(env['adapted_gain_margin_min'], 4)}; median Ms at the final gains "
            f"{_f(env['final_ms_median'], 4)}. The worst values of the envelope are those of the "
            "first frames, which still carry the Table-4 gains.",
            f"What the bounds would allow: over a {box['points']}^3 grid of the gain box, Ms "
            f"reaches {_f(box['ms'], 4)} at (Kp, Ki, Kd) = {ms_at}, GM falls to "
            f"{_f(box['gain_margin'], 4)}, PM to {_f(box['phase_margin'], 4)} deg "
            f"({'all stable' if box['all_stable'] else 'some unstable'}). Kd ended below its "
            f"initial value in {kd_down}/{len(an.pairs)} runs and Kp at or near its upper bound "
            f"(within 5 %) in {kp_top}/{len(an.pairs)}; lowering Kd is what keeps the 30 Hz loop "
            "away from the worst corner, and nothing in the MIT rule guarantees that direction.",
            *_retuned_lines(an),
            f"Rule: a robustness cost is declared when, over the envelope, Ms rises or the disk "
            f"or gain margin falls by more than {100 * ROBUSTNESS_TOLERANCE:g} % against the fixed "
            f"loop, the phase margin falls by more than {PHASE_TOLERANCE:g} deg, or a frozen loop "
            "is unstable. Better tracking is declared when, with the same set points, the IAE "
            "and the in-charge RMSE are lower on average and in most seeds. These robustness "
            "numbers are for the nominal plant; the plant box follows.",
            *(verdict_lines(an.robust) if an.robust is not None else []),
            *baseline_verdict_lines(an.baseline),
        ]
    )


#: Sections of the robustness half (saturation, box, projected law, Eq. 10-11, then the
#: certificates), numbered from 8.
_ROBUST_SECTIONS = 5


def _baseline_number(an: ControlAnalysis) -> int:
    return 8 + (_ROBUST_SECTIONS if an.robust is not None else 0)


def _load_text(an: ControlAnalysis) -> str:
    """The slow pole's time constant and the error a 1 N.m load leaves, for the text."""
    rho = an.margins["discrete"].spectral_radius
    tau = -an.speed.sample_time / math.log(rho) if 0 < rho < 1 else math.nan
    load = an.robust.load if an.robust is not None else {}
    if not load:
        return f"time constant {tau:.3g} s"
    err = ", ".join(f"{x['error']:.3g} m/s after {x['t']:g} s" for x in load["points"])
    return (
        f"time constant {tau:.3g} s; a 1 N.m load torque leaves a speed error of {err} "
        f"(python-control step of PS; the state-space recursion agrees to "
        f"{load['cross_check']:.1e} m/s"
    )


def _retuned_lines(an: ControlAnalysis) -> list[str]:
    rt = an.verdict.get("retuned")
    if not rt:
        return []
    kp, ki, kd = rt["gains"]
    fz = an.frozen.get("adaptive, median final gains", {}).get("margins", {})

    def side(d: dict[str, Any], unit: str) -> str:
        return (
            f"retuned {_f(d['fixed_mean'], 4)}{unit} vs adaptive {_f(d['adaptive_mean'], 4)}{unit}"
            f" ({_pct(d['adaptive_mean'] / d['fixed_mean'] - 1.0)} for the adaptive law; lower in "
            f"{d['adaptive_lower']}/{d['pairs']} seeds)"
        )

    return [
        f"Fixed PID retuned to the median final adapted gains (Kp {kp:.3g}, Ki {ki:.3g}, Kd "
        f"{kd:.3g}; frozen Ms {_f(fz.get('ms', math.nan), 4)}, GM "
        f"{_f(fz.get('gain_margin', math.nan), 4)}): replay IAE "
        + side(rt["replay_iae"], " m")
        + "; co-simulated RMSE in charge "
        + side(rt["charge_rmse"], " m/s")
        + "; whole-run mean |e| "
        + side(rt["mean_abs_error"], " m/s")
        + ". This separates what the adaptation finds (better fixed gains) from what "
        "adapting during the run adds.",
    ]


def _build_doc(an: ControlAnalysis) -> ReportDocument:
    c = an.config
    sp = an.speed
    doc = ReportDocument()
    doc.h(1, "Speed loop: fixed versus adaptive PID gains (python-control analysis)")
    doc.p(
        f"Produced by `{an.command or 'gaavoid report control'}`; python-control "
        f"{_version('control')}, numpy {np.__version__}. Speed PID: Kp {sp.kp:g}, Ki {sp.ki:g}, "
        f"Kd {sp.kd:g} (Table 4), T_f {sp.derivative_time_constant:g} s, h = "
        f"{sp.sample_time:.6g} s, torque limits [{sp.u_min:g}, {sp.u_max:g}] N.m, adaptation "
        f"rates {tuple(sp.learning_rates)}, gain bounds Kp {sp.kp_bounds}, Ki {sp.ki_bounds}, "
        f"Kd {sp.kd_bounds}. Total time {an.timings.get('total', math.nan):.1f} s."
    )
    doc.h(2, "Claims and their methods")
    doc.p(
        "Every claim of this report, the domain it holds on (gains, plant, frame rate and "
        "latency, input sizes) and how it was obtained: proof (an argument over the whole "
        "domain), certified numerical bound (a numerical answer rechecked independently, "
        "valid on the domain its row states and nowhere else: grid points, or a continuous "
        "box or its cells where the row says so), computed (exact on the linear model), "
        "measurement "
        "(observed on a grid, samples or seeds; nothing is bounded between them), "
        "approximation. No sentence below states more than its row."
    )
    doc.table(
        ["claim", "domain", "method", "section"],
        claims_rows(an) + baseline_claims(an.baseline, _baseline_number(an)),
    )
    if an.robust is not None and an.robust.certificate.get("lyapunov") is None:
        doc.p(
            "cvxpy is not installed: the LMI certificate of section 10 and the LMI column of "
            "its other-frame-rate table are skipped (pip install 'gaavoid-cosim[lmi]')."
        )
    _definitions(doc, an)
    _verdict_section(doc, an)

    # linearisation
    doc.h(2, "3. Linearisation of the speed dynamics")
    doc.p(
        "The speed equation m_eff dv/dt = u/r_w - c_rr m g tanh(v/v_eps) - b_v v is affine in u; "
        "its slope in v only departs from -b_v/m_eff where tanh(v/v_eps) bends, far below 0.5 m/s. "
        "So the linear plant is the same over the whole operating band; the CasADi Jacobian and "
        "the FMU's directional derivatives agree to rounding."
    )
    doc.table(
        [
            "v0 (m/s)",
            "u0 (N.m)",
            "a CasADi (1/s)",
            "a FMU (1/s)",
            "b CasADi",
            "b FMU",
            "a_d",
            "b_d ((m/s)/(N.m))",
            "max rel. diff",
        ],
        [
            [
                _f(r["v0"]),
                _f(r["u0_casadi"], 6),
                _f(r["a_casadi"], 8),
                _f(r["a_fmu"], 8),
                _f(r["b_casadi"], 6),
                _f(r["b_fmu"], 6),
                _f(r["ad"], 8),
                _f(r["bd"], 6),
                f"{r['max_rel_diff']:.1e}",
            ]
            for r in an.linearisation
        ],
    )

    # loop models
    doc.h(2, "4. Loop models and their validation")
    doc.p(
        "Timing: row k of the log holds v_k at t_k; the PID computes u_k from v_k in the same "
        "frame and the plant holds u_k over [t_k, t_k + h). Thus u_k first shows in v_{k+1}: the "
        "one frame of delay of the co-simulation IS the ZOH plant's own z^-1, "
        "P(z) = b_d/(z - a_d), and L(z) = C(z) P(z) with no further delay. The PID is "
        "pid_discrete_coefficients (backward-rectangle integral, backward-Euler derivative filter "
        f"T_f = {sp.derivative_time_constant:g} s), limits off. The continuous model uses "
        "C(s) = Kp + Ki/s + Kd s/(T_f s + 1) and no delay."
    )
    st = an.step
    doc.p(
        f"Validation: two co-simulations (master loop, FMU) of the speed PID alone, set point "
        f"{st.v0:g} m/s, one with a step of {st.dv:g} m/s at t = {st.t_step:g} s; their "
        "difference over the step is the loop's step response (the plant is affine above "
        f"~0.3 m/s). Largest |co-simulation - model| of the normalised response over "
        f"{st.t[-1]:.1f} s (tolerance {c.step_tolerance:g}):"
    )
    doc.table(
        ["model", "max |error|", "within tolerance"],
        [
            [k, f"{v:.2e}", "yes" if v <= c.step_tolerance else "no"]
            for k, v in an.step_errors.items()
        ],
    )
    doc.figure(
        "step",
        drawn(_fig_step, an),
        "Left: the co-simulated step against the three loop models. Right: step "
        "responses of the discrete loop with the fixed gains and with frozen adaptive "
        "gains (see section 6).",
    )

    # fixed gains
    doc.h(2, "5. Fixed gains (Table 4)")
    poles = an.margins["discrete"].poles
    doc.p(
        "Poles first: discrete closed-loop poles "
        + ", ".join(f"{abs(p):.6f}" if abs(p.imag) < 1e-12 else f"{p:.4f}" for p in poles)
        + f" (spectral radius {an.margins['discrete'].spectral_radius:.6f} < 1: stable). The "
        "slowest pole sits next to the PI zero (Kp/Ki = "
        f"{sp.kp / sp.ki if sp.ki else math.inf:.3g} s): the integral action is nearly inert, "
        + _load_text(an)
        + ")."
    )
    names = list(an.loops)
    rows = []

    def row(label, fun):
        rows.append([label] + [fun(k) for k in names])

    mg = an.margins
    row("stable", lambda k: "yes" if mg[k].stable else "NO")
    row("spectral radius (discrete) / max Re pole (1/s)", lambda k: _f(mg[k].spectral_radius, 6))
    row("gain margin (factor)", lambda k: _f(mg[k].gain_margin, 4))
    row("gain margin (dB)", lambda k: _db(mg[k].gain_margin))
    row("phase crossover (rad/s)", lambda k: _f(mg[k].phase_crossover, 4))
    row("phase margin (deg)", lambda k: _f(mg[k].phase_margin, 4))
    row("gain crossover (rad/s)", lambda k: _f(mg[k].gain_crossover, 4))
    row("Ms", lambda k: _f(mg[k].ms, 4))
    row("Ms at (rad/s)", lambda k: _f(mg[k].ms_frequency, 4))
    row("Mt", lambda k: _f(mg[k].mt, 4))
    row("disk margin alpha", lambda k: _f(mg[k].disk_margin, 4))
    row("disk gain margin (factor)", lambda k: _f(mg[k].disk_gain_margin, 4))
    row("disk phase margin (deg)", lambda k: _f(mg[k].disk_phase_margin, 4))
    row("bandwidth -3 dB of T (rad/s)", lambda k: _f(mg[k].bandwidth, 4))
    row("sensitivity bandwidth (rad/s)", lambda k: _f(mg[k].sensitivity_bandwidth, 4))
    sm = an.step_metrics
    row("rise time 10-90 % (s)", lambda k: _f(sm[k].rise_time, 4) if k in sm else "n/a")
    row("settling time 2 % (s)", lambda k: _f(sm[k].settling_time, 4) if k in sm else "n/a")
    row("overshoot (%)", lambda k: _f(sm[k].overshoot, 4) if k in sm else "n/a")
    row("IAE per 1 m/s step (m)", lambda k: _f(sm[k].iae, 4) if k in sm else "n/a")
    row("ISE per 1 m/s step (m^2/s)", lambda k: _f(sm[k].ise, 4) if k in sm else "n/a")
    row("ITAE per 1 m/s step (m.s)", lambda k: _f(sm[k].itae, 4) if k in sm else "n/a")
    doc.table(
        ["fixed gains, v0 = " + f"{c.nominal_speed:g} m/s"] + [an.loops[k].label for k in names],
        rows,
    )
    doc.p(
        "The continuous model flatters the loop: no phase crossover (infinite gain margin) and "
        "Ms = 1, where the loop as it runs at 30 Hz has a finite gain margin at the Nyquist "
        "frequency and Ms > 1. The extra-frame model (not how the co-simulation runs, see "
        "section 4) shows what one more frame of latency would cost."
    )
    doc.h(3, "Cross-check of the margins")
    pcd = an.python_control
    cross = []
    for k in names:
        if not an.loops[k].discrete:
            continue
        kmin, kmax = an.gain_limits.get(k, (math.nan, math.nan))
        cross.append(
            [
                an.loops[k].label,
                _f(mg[k].gain_margin, 6),
                _f(an.nyquist_gm.get(k, math.nan), 6),
                _f(kmax, 6),
                f"{_f(pcd[k].gain_margin, 4)} at {_f(pcd[k].phase_crossover, 4)} rad/s",
                f"{_f(mg[k].phase_margin, 5)} / {_f(pcd[k].phase_margin, 5)}",
                f"{_f(mg[k].ms, 5)} / {_f(1 / pcd[k].stability_margin, 5)}",
                f"{_f(mg[k].disk_margin, 5)} / {_f(pcd[k].disk_margin, 5)}",
                _f(pcd[k].bandwidth) if math.isfinite(pcd[k].bandwidth) else "raised",
            ]
        )
    doc.table(
        [
            "loop",
            "GM (this module)",
            "1/|L(-1)|",
            "gain scan: k_max",
            "python-control GM",
            "PM here / p-c (deg)",
            "Ms here / p-c",
            "disk alpha here / p-c",
            "p-c bandwidth",
        ],
        cross,
    )
    doc.p(
        "python-control 0.10.2's discrete stability_margins puts a phase crossover at w = 0 "
        "(where the integrator makes |L| infinite) and reports a gain margin near 0; its bandwidth "
        "evaluates the discrete T at z = j w and fails. Its phase margin, stability margin (1/Ms) "
        "and disk margin agree with the independent numbers. Every gain margin in this report is "
        "this module's, confirmed by 1/|L(-1)| and by the root scan of den_L + k num_L."
    )
    doc.h(3, "Over the operating band")
    doc.table(
        [
            "v0 (m/s)",
            "spectral radius",
            "GM",
            "PM (deg)",
            "Ms",
            "Mt",
            "disk alpha",
            "bandwidth (rad/s)",
        ],
        [
            [
                _f(r["v0"]),
                _f(r["spectral_radius"], 7),
                _f(r["gain_margin"], 5),
                _f(r["phase_margin"], 5),
                _f(r["ms"], 5),
                _f(r["mt"], 5),
                _f(r["disk_margin"], 5),
                _f(r["bandwidth"], 5),
            ]
            for r in an.margins_by_speed
        ],
    )
    doc.figure(
        "bode",
        drawn(_fig_bode, an),
        "Bode plot of L: fixed gains (discrete and continuous) and "
        "frozen adaptive gains, with the gain margin (vertical bar at the phase crossover) "
        "and the phase margin (bar at the gain crossover).",
    )
    doc.figure(
        "nyquist", drawn(_fig_nyquist, an), "Nyquist plot of L with the circles |1 + L| = 1/Ms."
    )
    doc.figure("gang_of_four", drawn(_fig_gang, an), "Gang of four: S, T, PS, CS.")

    # adaptive
    doc.h(2, "6. Adaptive gains")
    if an.pairs:
        doc.p(
            f"Each seed is run twice through the full stack (GA planner, reference filter "
            f"M = {c.period}, speed PID, steering with the brake rule, FMU plant): fixed gains and "
            "the MIT rule. The gains used in each frame are logged; the frozen-gain envelope "
            "analyses the discrete loop with each frame's gains."
        )
        doc.figure("gains", drawn(_fig_gains, an), "Adapted gains vs time (dashed: Table 4).")
        doc.figure(
            "envelope",
            drawn(_fig_envelope, an),
            "Ms, gain margin and spectral radius of the "
            "frozen-gain loop along each adaptive run (dashed: fixed gains).",
        )
        per_seed = []
        for p in an.pairs:
            env = p.envelope
            w_all, w_ad = env.worst(), env.worst(_adapted_or_all(env))
            per_seed.append(
                [
                    p.seed,
                    len(env),
                    f"{env.kp.min():.3g}-{env.kp.max():.3g}",
                    f"{env.ki.min():.3g}-{env.ki.max():.3g}",
                    f"{env.kd.min():.3g}-{env.kd.max():.3g}",
                    _f(w_all["ms_max"], 4),
                    _f(w_ad["ms_max"], 4),
                    _f(float(env.ms[-1]), 4),
                    _f(w_all["gain_margin_min"], 4),
                    _f(w_all["phase_margin_min"], 4),
                    _f(w_all["spectral_radius_max"], 6),
                    f"{p.nlsys_error['fixed']['v']:.1e} / {p.nlsys_error['adaptive']['v']:.1e}",
                    f"{p.nlsys_error['adaptive']['kp']:.1e}",
                ]
            )
        doc.table(
            [
                "seed",
                "frames",
                "Kp range",
                "Ki range",
                "Kd range",
                "worst Ms",
                "worst Ms after adapting",
                "final Ms",
                "worst GM",
                "worst PM (deg)",
                "max rho",
                "nlsys |dv| fixed / adaptive (m/s)",
                "nlsys |dKp|",
            ],
            per_seed,
        )
        box = an.gain_box
        box_text = (
            "every loop of the grid stable" if box["all_stable"] else "UNSTABLE loops in the box"
        )
        doc.p(
            f"The gain box the adaptation may roam (Kp {sp.kp_bounds}, Ki {sp.ki_bounds}, Kd "
            f"{sp.kd_bounds}; {box['points']} points per gain, {box['loops']} frozen loops): "
            f"worst Ms {_f(box['ms'], 4)} at {tuple(round(x, 3) for x in box['ms_at'])}, worst "
            f"GM {_f(box['gain_margin'], 4)} at {tuple(round(x, 3) for x in box['gain_margin_at'])}"
            f", worst PM {_f(box['phase_margin'], 4)} deg at "
            f"{tuple(round(x, 3) for x in box['phase_margin_at'])}, worst disk margin "
            f"{_f(box['disk_margin'], 4)}, largest spectral radius "
            f"{_f(box['spectral_radius'], 6)} ({box_text})."
        )
        doc.p("Frozen loops named in the plots (discrete, plant at the nominal speed):")
        doc.table(
            [
                "loop",
                "Kp",
                "Ki",
                "Kd",
                "from",
                "Ms",
                "GM",
                "PM (deg)",
                "disk alpha",
                "rho",
                "rise (s)",
                "settle (s)",
                "IAE/1 m/s (m)",
            ],
            [
                [
                    name,
                    _f(fz["kp"], 4),
                    _f(fz["ki"], 4),
                    _f(fz["kd"], 4),
                    fz["where"],
                    _f(fz["margins"]["ms"], 4),
                    _f(fz["margins"]["gain_margin"], 4),
                    _f(fz["margins"]["phase_margin"], 4),
                    _f(fz["margins"]["disk_margin"], 4),
                    _f(fz["margins"]["spectral_radius"], 6),
                    _f(fz["step"]["rise_time"], 3) if fz["step"] else "unstable",
                    _f(fz["step"]["settling_time"], 3) if fz["step"] else "unstable",
                    _f(fz["step"]["iae"], 4) if fz["step"] else "unstable",
                ]
                for name, fz in an.frozen.items()
            ],
        )
        doc.figure(
            "nlsys",
            drawn(_fig_nlsys, an),
            "The nonlinear loop model with the adaptation law "
            "as states (control.nlsys), driven by the logged set points and steering-brake "
            "flags, against the co-simulation.",
        )
        doc.h(3, "Tracking error, co-simulated")
        keys = (
            ("mean_abs_error", "mean |e| (m/s)"),
            ("rmse", "RMSE (m/s)"),
            ("iae", "IAE (m)"),
            ("ise", "ISE (m^2/s)"),
            ("charge_rmse", "RMSE in charge (m/s)"),
            ("control_error_paper", "Eq. 10 error"),
            ("travel_time", "travel time (s)"),
            ("collisions", "collisions"),
        )
        rows = []
        for p in an.pairs:
            for mode in ("fixed", "adaptive", "retuned"):
                if mode == "retuned" and not p.retuned:
                    continue
                m = p.retuned["metrics"] if mode == "retuned" else p.metrics[mode]
                rows.append([f"{p.seed} {mode}"] + [_f(float(m[k]), 4) for k, _ in keys])
        doc.table(["seed, gains"] + [label for _, label in keys], rows)
        doc.figure(
            "tracking", drawn(_fig_tracking, an), "Tracking error per seed, adaptive against fixed."
        )
        doc.p(
            "'retuned': the stack with fixed gains at the median final adapted gains "
            "(a third co-simulation per seed)."
        )
        doc.h(3, "Same reference for both controllers (nlsys replay)")
        doc.table(
            [
                "seed",
                "IAE fixed (m)",
                "IAE adaptive (m)",
                "IAE retuned (m)",
                "RMSE fixed (m/s)",
                "RMSE adaptive (m/s)",
                "RMSE retuned (m/s)",
            ],
            [
                [
                    p.seed,
                    _f(p.replay["fixed"]["iae"], 4),
                    _f(p.replay["adaptive"]["iae"], 4),
                    _f(p.replay.get("retuned", {}).get("iae", math.nan), 4),
                    _f(p.replay["fixed"]["rmse"], 4),
                    _f(p.replay["adaptive"]["rmse"], 4),
                    _f(p.replay.get("retuned", {}).get("rmse", math.nan), 4),
                ]
                for p in an.pairs
            ],
        )
    else:
        doc.p("No seeds were run.")

    # sweep
    doc.h(2, "7. Sweep: adaptation rates and period M")
    if an.sweep:
        doc.p(
            f"Rates scaled from the default {tuple(sp.learning_rates)} (scale 0 = fixed gains); "
            f"seeds {list(c.sweep_seeds)} per cell; tracking numbers are means over the cell's "
            "runs; 'after adapting' is the worst frame, over the cell's runs, among the frames "
            "whose gains had left Table 4 (all frames for fixed gains); 'final Ms' is the mean "
            "over runs of the last frame's Ms."
        )
        doc.table(
            [
                "M",
                "rate scale",
                "runs",
                "mean |e| (m/s)",
                "RMSE (m/s)",
                "RMSE in charge (m/s)",
                "Eq. 10 error",
                "worst Ms after adapting",
                "final Ms",
                "worst PM after adapting (deg)",
                "worst GM (all frames)",
                "max rho",
            ],
            [
                [
                    cell.period,
                    _f(cell.scale),
                    cell.runs,
                    _f(cell.mean_abs_error, 4),
                    _f(cell.rmse, 4),
                    _f(cell.charge_rmse, 4),
                    _f(cell.control_error_paper, 4),
                    _f(cell.ms_adapted_max, 4),
                    _f(cell.ms_final, 4),
                    _f(cell.phase_margin_adapted_min, 4),
                    _f(cell.gain_margin_min, 4),
                    _f(cell.spectral_radius_max, 6),
                ]
                for cell in an.sweep
            ],
        )
        doc.figure("sweep", drawn(_fig_sweep, an), "Sweep over the adaptation-rate scale and M.")

    after = write_sections(doc, an.robust, sp, 8) if an.robust is not None else 8
    after = control_certificates.write_sections(doc, an, after)
    assert after == _baseline_number(an)
    caveat = write_baseline_section(doc, an.baseline, after)
    doc.h(2, f"{caveat}. Caveats")
    doc.items(
        [
            "A frozen-gain envelope is a necessary check, not a proof: a loop whose gains move "
            "can misbehave although every frozen loop is stable. The nlsys model, which carries "
            "the adaptation law as states and reproduces the co-simulation, is the time-varying "
            "check; the co-simulation is the final word.",
            "Frames in which the torque saturates or the steering brake overrides the drive are "
            "part of every run; there the loop is not the linear one (the envelope still shows "
            "the frozen gains' linear loop).",
            "Tracking errors of the runs include the start from rest (torque at its limit) and "
            "the steering brake; 'RMSE in charge' leaves those frames out.",
            "Fixed and adaptive runs of one seed see different references after their first "
            "difference (the planner reacts to the robot); the nlsys replay gives both the same.",
            "Not covered by this report: a Lyapunov function for the projected law's gain "
            "box Theta over the continuum with the saturation (the Theta certificate holds "
            "at grid points, unsaturated; the certificates section covers fixed gains). The "
            "fixed-gain arms compare laws on one scenario and one seed block; another "
            "scenario may rank them otherwise.",
        ]
    )
    return doc


def _version(pkg: str) -> str:
    try:
        from importlib.metadata import version

        return version(pkg)
    except Exception:  # noqa: BLE001
        return "unknown"


def _figure_tasks(an: ControlAnalysis) -> list[tuple[Any, tuple[Any, ...]]]:
    """Every figure of the report with its arguments, in the order the document draws them."""
    tasks: list[tuple[Any, tuple[Any, ...]]] = [
        (_fig_step, (an,)),
        (_fig_bode, (an,)),
        (_fig_nyquist, (an,)),
        (_fig_gang, (an,)),
    ]
    if an.pairs:
        tasks += [(f, (an,)) for f in (_fig_gains, _fig_envelope, _fig_nlsys, _fig_tracking)]
    if an.sweep:
        tasks.append((_fig_sweep, (an,)))
    if an.robust is not None:
        tasks += figure_tasks(an.robust, an.speed)
    return tasks


def write_control_report(
    an: ControlAnalysis,
    out_dir: str | Path = DEFAULT_OUT,
    *,
    stages: bool = False,
    started: float | None = None,
    ex: Any = None,
) -> dict[str, Path]:
    """Write ``report.html``, ``report.md``, ``figures/*.png`` and ``numbers.json``.

    Parameters
    ----------
    an : ControlAnalysis
        From :func:`analyse_control`.
    out_dir : path
        Report directory (created).
    stages : bool
        Print a line per stage on stderr (building the document and its figures,
        writing the files), with the wall time since ``started``.
    started : float, optional
        :func:`time.perf_counter` value the stage lines count from (default: now).
    ex : Executor, optional
        Its workers draw the figures while this process builds the text
        (default: all in this process); the files are the same either way.

    Returns
    -------
    dict
        Paths by kind: ``html``, ``markdown``, ``numbers``, ``figures``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from gaavoid_cosim.experiments.outfolder import written

    say = stage_printer(stages, started)
    out = Path(out_dir)
    say("building the document and its figures")
    with rendering_on(ex, _figure_tasks(an)):
        doc = _build_doc(an)
    say("writing report.html, report.md, figures/ and numbers.json")
    doc.write(out, "Speed loop: fixed versus adaptive PID gains")
    with written(out / "numbers.json") as tmp:
        tmp.write_text(json.dumps(an.numbers(), indent=2) + "\n", encoding="utf-8")
    say("report written")
    return {
        "html": out / "report.html",
        "markdown": out / "report.md",
        "numbers": out / "numbers.json",
        "figures": out / "figures",
    }


# ============================================================================= command line


def command_line(config: ControlReportConfig, out: str | Path) -> str:
    """The ``gaavoid report control`` command that reproduces ``config`` (when it can)."""
    parts = ["gaavoid report control", f"--out {out}", f"--seeds {len(config.seeds)}"]
    first = config.seeds[0]
    block = tuple(range(first, first + len(config.seeds)))
    sweep_block = tuple(range(first, first + len(config.sweep_seeds)))
    if config.seeds != block or config.sweep_seeds != sweep_block:
        parts[-1] = f"(seeds {list(config.seeds)}, sweep seeds {list(config.sweep_seeds)})"
    elif first:
        parts.append(f"--first-seed {first}")
    if config.duration is not None:
        parts.append(f"--duration {config.duration:g}")
    parts.append(f"--period {config.period}")
    parts.append(f"--sweep-seeds {len(config.sweep_seeds)}")
    parts.append("--rate-scales " + ",".join(f"{x:g}" for x in config.rate_scales))
    parts.append("--periods " + ",".join(str(x) for x in config.sweep_periods))
    if config.plant:
        parts.append(f"--plant {config.plant}")
    if config.scenario != "paper":
        parts.append(f"--scenario {config.scenario}")
    if config.robust.design_lmi:
        parts.append("--design-lmi")
    return " ".join(parts)
