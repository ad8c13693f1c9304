"""The claims table at the top of the control report: each claim, its domain, its method.

Every claim of the control report falls in one of four methods, and no
sentence of the report states more than its row here:

* **proof**: holds over the stated domain by an argument (algebra, convexity,
  construction);
* **certified numerical bound**: a numerical answer rechecked independently
  (an LMI's Lyapunov matrix rechecked with numpy eigenvalues; the Ms bound's
  disk enclosures of every cell of a branch and bound), valid on the domain
  its row states and nowhere else: at the grid points of a per-point LMI, over
  the continuous box or cells where the row says so;
* **computed**: an exact computation on the linear model (poles, a step
  response, margins with refined crossings), no uncertainty beyond the model's;
* **measurement**: a value observed on a grid, on random samples or on
  co-simulated seeds; nothing is bounded between them.

An approximation (the describing function) is named as such.
"""

from __future__ import annotations

import math
from typing import Any

from gaavoid_cosim.reports.control_certificates import claim_rows as certificate_claim_rows
from gaavoid_cosim.reports.render import general as _g

__all__ = ["CLAIM_METHODS", "claims_rows"]

#: The methods a claim may have, strongest first.
CLAIM_METHODS = ("proof", "certified numerical bound", "computed", "measurement", "approximation")


def claims_rows(an: Any) -> list[list[str]]:
    """``[claim, domain, method, section]`` rows of the report's claims table.

    Parameters
    ----------
    an : gaavoid_cosim.reports.control.ControlAnalysis
        The analysed report (its robustness half may be absent). Typed ``Any``
        here: this module is imported by :mod:`gaavoid_cosim.reports.control`
        and imports nothing of it back.

    Returns
    -------
    list of list of str
        One row per claim; the method is one of :data:`CLAIM_METHODS`.
    """
    c, sp = an.config, an.speed
    table4 = f"Table 4 gains ({sp.kp:g}, {sp.ki:g}, {sp.kd:g})"
    nominal = f"nominal plant linearised at {c.nominal_speed:g} m/s, 30 Hz, no extra latency"
    m = an.margins["discrete"]
    seeds = [p.seed for p in an.pairs]
    seed_text = (
        f"scenario '{c.scenario}', M = {c.period}, seeds {seeds[0]}..{seeds[-1]} (n = {len(seeds)})"
        if seeds
        else "no seeds"
    )
    rows: list[list[str]] = [
        [
            "The discrete loop model reproduces a co-simulated small step "
            f"(max error {_g(an.step_errors.get('discrete'), 3)} per unit step)",
            f"{table4}, limits off, {c.step_size:g} m/s step from {c.step_speed:g} m/s",
            "measurement",
            "4",
        ],
        [
            f"Fixed-gain margins: GM {_g(m.gain_margin)}, PM {_g(m.phase_margin)} deg, "
            f"Ms {_g(m.ms)}",
            f"{table4}, {nominal}, linear loop",
            "computed",
            "5",
        ],
    ]
    v = an.verdict
    if v:
        env = v["envelope"]
        rows += [
            [
                f"Frozen-gain Ms along the adaptive runs never above the fixed {_g(m.ms)} "
                f"(worst {_g(env['ms_max'])}); every frozen loop stable",
                f"frames of the co-simulated MIT-rule runs, {seed_text}; nominal plant at each "
                "frame's speed; gains frozen (no statement for moving gains)",
                "measurement",
                "2, 6",
            ],
            [
                "Tracking: adaptive vs fixed (replay IAE, in-charge RMSE), with sign tests",
                seed_text,
                "measurement",
                "2, 6",
            ],
            [
                f"Gain box of the MIT rule: worst Ms {_g(v['gain_box']['ms'])}",
                f"{v['gain_box']['points']}^3 grid of the gain bounds, {nominal}",
                "measurement",
                "2",
            ],
        ]
    rows.append(
        [
            "Sweep of adaptation rates and periods M",
            f"rate scales {c.rate_scales}, M {c.sweep_periods}, seeds {c.sweep_seeds}",
            "measurement",
            "7",
        ]
    )
    r = an.robust
    if r is None:
        return rows
    val = r.validity.get(f"{r.config.large_step_speed:g}")
    dom = r.validity_domain
    if val is not None:
        rows.append(
            [
                f"Linear step metrics valid for steps up to {_g(val['step_up'], 3)} m/s "
                f"(worst plant-box corner {_g(dom.get('box_corner_step_up'), 3)} m/s)",
                f"{table4}; nominal plant, a step from the equilibrium at "
                f"{r.config.large_step_speed:g} m/s (the corner value: corners of mass, wheel "
                "radius, losses, rolling resistance, steps from "
                f"{min(dom.get('speeds', [math.nan])):g}-{max(dom.get('speeds', [math.nan])):g}"
                " m/s); no latency",
                "computed",
                "8",
            ]
        )
    rows += [
        [
            "Circle criterion: the frequency condition for a sector [k1, 1] holds (Re L > -1: "
            "every k1 > 0) or the smallest k1 for which it holds; a condition, not a "
            "stability result for the saturated loop (that is the invariant-ellipsoid row)",
            "each gain set of section 8, nominal plant, PID linear (anti_windup 'none'); "
            "k1 = 0 (global) never holds: the loop has an integrator",
            "proof (of the frequency condition only)",
            "8",
        ],
        [
            "No describing-function limit cycle (and one failing corner's oscillation decays)",
            "each gain set of section 8, nominal plant; one nonlinear run of the failing corner",
            "approximation; measurement",
            "8",
        ],
    ]
    names = list(r.gain_sets)
    worst = "; ".join(f"{n} {_g(r.margins[n]['plant_box']['ms_max'])}" for n in names)
    box = r.config.plant_box
    grid = (
        f"{box.points}^3 grid of mass {box.mass}, wheel radius {box.wheel_radius}, losses "
        f"{box.viscous_loss} x {box.latency_points} latencies {box.latency} frame, "
        f"{r.config.n_theta} frequencies, peak refined"
    )
    rows += [
        [
            f"Worst Ms over the plant box: {worst}",
            f"{grid}; 30 Hz, T_f 0.1 s (full box: also frame rates and T_f)",
            "measurement",
            "9",
        ],
        [
            "Projected law, gains always in Theta",
            "every run of the projected law",
            "proof",
            "10",
        ],
        [
            "Projected law, gain rate bound per m/s of error",
            "every frame of the projected law",
            "proof",
            "10",
        ],
    ]
    cert = r.certificate
    rows.append(
        [
            f"Ms <= 2 over Theta x plant box (grid {_g(cert['ms_grid'])}, samples "
            f"{_g(cert['ms_sample'])})",
            f"5^3 grid of Theta x the plant grid above, and {cert['samples']} seeded random "
            "(gains, plant) points; nothing between them",
            "measurement",
            "10",
        ]
    )
    ly = cert.get("lyapunov")
    if ly is None:
        rows.append(
            [
                "Common quadratic Lyapunov function over Theta (LMI)",
                "skipped: cvxpy not installed (extra 'lmi')",
                "not computed",
                "10",
            ]
        )
    else:
        rows.append(
            [
                f"V decays by rho = {_g(ly['rho'], 7)} per frame (time constant "
                f"{_g(ly.get('time_constant'), 3)} s, transient growth <= "
                f"{_g(ly.get('transient_bound'), 3)}x) for any gain sequence in Theta",
                f"only at the {ly['groups']} grid points of (loss pole, latency), one P each; "
                "b over its whole range; unsaturated linear loop; set point 0: bounds the "
                "error while gains move, no convergence claim with a nonzero set point; "
                "saturation not covered",
                "certified numerical bound",
                "10",
            ]
        )
    if r.designed:
        rows.append(
            [
                "Gain sets for other frame rates",
                "frame rates " + ", ".join(f"{d['frame_rate']:g}" for d in r.designed) + " Hz; "
                "3^3 gain grid x plant grid (Ms)"
                + (
                    ", LMI at grid points as above"
                    if r.config.design_lmi
                    else "; their LMI not computed (--design-lmi)"
                ),
                "measurement (Ms); certified numerical bound (LMI, grid points)"
                if r.config.design_lmi
                else "measurement (Ms)",
                "10",
            ]
        )
    if "comparison" in r.laws:
        rows.append(
            [
                "Three-way comparison: fixed, MIT rule, projected law",
                f"{seed_text}; not a controlled comparison on its own: the projection moves "
                "the start gains (the fixed-gain arms of the comparison without confounds "
                "separate start, finals and moving gains)",
                "measurement",
                "10",
            ]
        )
    rows += certificate_claim_rows(an)
    if r.eq10:
        rows.append(
            [
                "Eq. 10-11 as printed: dL/dKp = -s is constant, so Kp climbs every frame; "
                "the frozen loop becomes unstable",
                f"the derivation: any run; the numbers: one {r.config.eq10_duration:g} s run of "
                "the nonlinear loop model",
                "proof (the derivation); measurement (the run)",
                "11",
            ]
        )
    return rows
