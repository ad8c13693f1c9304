"""The control report's second half: saturation, robustness over the plant box, three laws.

:func:`analyse_robustness` is called by
:func:`gaavoid_cosim.reports.control.analyse_control` after the fixed-vs-MIT
comparison, and :func:`write_sections` adds its sections to the document.

What is computed
----------------
1. Saturation and windup (:mod:`gaavoid_cosim.analysis.saturation`): the step
   size where the linear metrics stop holding; the circle criterion and the
   describing function over the corners of the MIT rule's gain box, named gain
   sets and the corners of the projected law's gain set; co-simulated large steps beside the linear
   prediction; the nonlinear loop on a corner that fails the criterion.
2. Robust margins (:mod:`gaavoid_cosim.analysis.robust`): worst Ms, gain and
   phase margin of each gain set over the plant box (30 Hz) and the full box
   (frame rate 15-60 Hz and ``T_f`` included); the frame rate and latency where
   each loses stability; noise to torque.
3. The projected normalised-gradient law
   (:mod:`gaavoid_cosim.controllers.adaptation`): its gain set checked on a
   grid and refined samples (measured) and by an LMI at grid points, boxes
   designed for the other frame rates, and the
   three-way comparison with fixed gains and the MIT rule on the same seeds
   (tracking, margins over time, worst case over the plant box per frame).
4. Eq. 10-11 as printed, run in the nonlinear loop: the gains diverge.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis import robust, saturation
from gaavoid_cosim.controllers.adaptation import (
    CERTIFIED_30HZ,
    GainSet,
    ProjectedGradientConfig,
    step_bound,
)
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.reports.control_common import (
    metrics_dict,
    png,
    replay_metrics,
    tracking_metrics,
)
from gaavoid_cosim.reports.document import ReportDocument

__all__ = [
    "RobustAnalysis",
    "RobustReportConfig",
    "analyse_robustness",
    "verdict_lines",
    "write_sections",
]

#: The MIT rule's clip box (the SpeedConfig defaults), for the corner tables.
MIT_BOX = ((2.0, 40.0), (0.0, 4.0), (0.0, 16.0))

#: Target of the projected law: worst Ms over the plant box.
MS_TARGET = 2.0


@dataclass(frozen=True)
class RobustReportConfig:
    """Settings of the saturation / robustness / three-law part of the control report.

    Parameters
    ----------
    large_steps : tuple of float
        Co-simulated reference steps, m/s, from ``large_step_speed``.
    large_step_speed : float
        Set point before the large steps, m/s.
    large_step_run : float
        Length of each large-step run, s (the step is at 3 s).
    box : UncertaintyBox
        The full uncertainty box; its plant ranges at 30 Hz and ``T_f`` 0.1 s
        are the plant box.
    n_theta : int
        Frequency grid of the box evaluations.
    design_rates : tuple of float
        Frame rates (Hz) for which a gain set is designed besides 30 Hz.
    lyapunov_steps : int
        Bisection steps of the Lyapunov decay factor (0: certify ``rho = 0.9999``).
    certify_samples : int
        Random (gains, plant) samples of the refined cross-check.
    envelope_stride : int
        Frames between two worst-case-over-the-box evaluations along the runs.
    eq10_duration : float
        Length of the Eq. 10-11 demonstration, s.
    windup_duration : float
        Length of the nonlinear runs of a corner that fails the circle criterion, s.
    """

    large_steps: tuple[float, ...] = (0.05, 0.25, 0.5, 1.0, 2.0)
    large_step_speed: float = 1.0
    large_step_run: float = 7.0
    box: robust.UncertaintyBox = field(default_factory=lambda: robust.FULL_BOX)
    n_theta: int = 1200
    design_rates: tuple[float, ...] = (15.0, 20.0, 45.0, 60.0)
    lyapunov_steps: int = 8
    certify_samples: int = 200
    envelope_stride: int = 5
    eq10_duration: float = 10.0
    windup_duration: float = 40.0

    def __post_init__(self) -> None:
        steps = tuple(float(x) for x in self.large_steps)
        if any(not math.isfinite(x) or x == 0 for x in steps):
            raise ValueError(
                f"RobustReportConfig.large_steps must be finite and non-zero, got {steps!r}"
            )
        object.__setattr__(self, "large_steps", steps)
        for name in ("large_step_speed", "large_step_run", "eq10_duration", "windup_duration"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"RobustReportConfig.{name} must be > 0, got {v!r}")
        if self.windup_duration < 20.0:
            raise ValueError(
                f"RobustReportConfig.windup_duration must be >= 20 s, got {self.windup_duration!r}"
            )
        if self.large_step_run <= 3.5:
            raise ValueError(
                f"RobustReportConfig.large_step_run must exceed 3.5 s, got {self.large_step_run!r}"
            )
        for name, minimum in (
            ("n_theta", 200),
            ("lyapunov_steps", 0),
            ("certify_samples", 0),
            ("envelope_stride", 1),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ValueError(
                    f"RobustReportConfig.{name} must be an integer >= {minimum}, got {v!r}"
                )
        rates = tuple(float(x) for x in self.design_rates)
        if any(not (math.isfinite(r) and r > 0) for r in rates):
            raise ValueError(f"RobustReportConfig.design_rates must be > 0 Hz, got {rates!r}")
        object.__setattr__(self, "design_rates", rates)
        if not isinstance(self.box, robust.UncertaintyBox):
            raise ValueError(f"RobustReportConfig.box must be an UncertaintyBox, got {self.box!r}")

    @property
    def plant_box(self) -> robust.UncertaintyBox:
        """The plant ranges at the stack's timing (30 Hz, ``T_f`` 0.1 s)."""
        return self.box.with_timing(30.0, 0.1)


@dataclass
class RobustAnalysis:
    """Numbers and figure data of the second half of the report."""

    config: RobustReportConfig
    validity: dict[str, Any]
    validity_domain: dict[str, Any]
    large_steps: list[saturation.LargeStep]
    circle: list[dict[str, Any]]
    windup: dict[str, Any]
    gain_sets: dict[str, tuple[float, float, float]]
    margins: dict[str, dict[str, Any]]
    rate_curves: dict[str, dict[str, list[float]]]
    certificate: dict[str, Any]
    designed: list[dict[str, Any]]
    switching: dict[str, Any]
    laws: dict[str, Any]
    eq10: dict[str, Any]
    timings: dict[str, float]
    load: dict[str, Any] = field(default_factory=dict)

    def numbers(self) -> dict[str, Any]:
        """JSON-ready numbers (arrays dropped)."""
        return {
            "config": asdict(self.config),
            "validity": self.validity,
            "validity_domain": self.validity_domain,
            "large_steps": [s.summary() for s in self.large_steps],
            "circle": self.circle,
            "windup": self.windup,
            "gain_sets": {k: list(v) for k, v in self.gain_sets.items()},
            "robust_margins": self.margins,
            "certificate": self.certificate,
            "designed": self.designed,
            "switching": self.switching,
            "laws": {k: v for k, v in self.laws.items() if k != "series"},
            "eq10": {k: v for k, v in self.eq10.items() if k != "series"},
            "load": self.load,
            "timings": self.timings,
        }


# ================================================================================ helpers


def _triple(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in values)
    return (a, b, c)


def _paired(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """``b`` against ``a`` per seed: means, relative change, seeds lower, sign test."""
    from scipy.stats import binomtest

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    lower, higher = int(np.sum(b < a)), int(np.sum(b > a))
    n = lower + higher
    return {
        "a_mean": float(np.mean(a)) if a.size else math.nan,
        "b_mean": float(np.mean(b)) if b.size else math.nan,
        "relative_change": float(np.mean(b) / np.mean(a) - 1.0) if a.size else math.nan,
        "b_lower": lower,
        "pairs": int(a.size),
        "sign_test_p": float(binomtest(lower, n, 0.5).pvalue) if n else math.nan,
    }


def _circle_row(name: str, gains: Sequence[float], speed: SpeedConfig, box_pts) -> dict[str, Any]:
    lin = linear.linearise_casadi(2.0)
    loop = linear.speed_loop(linear.with_gains(speed, *gains), lin)
    cc = saturation.circle_criterion(loop)
    level = min(speed.u_max - lin.u0, lin.u0 - speed.u_min)
    lcs = saturation.limit_cycles(loop, level)
    # over the plant box: the same criterion on every point's loop (closed form)
    theta = np.r_[np.logspace(-5, math.log10(math.pi), 3999, endpoint=False), math.pi]
    lv = robust.loop_response(gains, box_pts, theta)
    rho = robust.spectral_radius(gains, box_pts)
    box_pass = int(np.sum((rho < 1.0) & (np.min(lv.real, axis=1) > -1.0)))
    worst = int(np.argmin(np.min(lv.real, axis=1)))
    return {
        "name": name,
        "gains": [float(g) for g in gains],
        "stable": cc.stable,
        "min_real": cc.min_real,
        "min_real_frequency": cc.min_real_frequency,
        "every_k1_pass": cc.every_k1_pass,
        "k1": cc.k1,
        "overload": cc.overload,
        "box_points": len(box_pts),
        "box_pass": box_pass,
        "box_min_real": float(np.min(lv.real)),
        "box_min_real_at": box_pts[worst].as_dict(),
        "limit_cycles": [asdict(x) for x in lcs],
        "linear_step_up": saturation.linear_validity(linear.with_gains(speed, *gains), lin).step_up,
        "df_level": float(level),
    }


def _design_row(rate: float, rc: RobustReportConfig, lmi: bool) -> dict[str, Any]:
    """The gain set designed for one frame rate, its worst grid Ms and (with cvxpy) its LMI."""
    found = robust.design_gain_set(rate, 0.1, rc.box, ms_limit=MS_TARGET)
    row: dict[str, Any] = {"frame_rate": rate}
    if found is None:
        row["kp"] = None
        return row
    gs, row["scale"] = found
    b = rc.box.with_timing(rate, 0.1)
    ms, at, _ = robust.gain_set_worst_ms(gs, b, 5)
    lf = (
        robust.common_lyapunov(
            gs,
            b,
            rho=None if rc.lyapunov_steps else 0.9999,
            steps=min(rc.lyapunov_steps, 3),
        ).summary()
        if lmi
        else None
    )
    row.update(
        kp=list(gs.kp), ki=list(gs.ki), kd=list(gs.kd), ms=ms, ms_gains=list(at), lyapunov=lf
    )
    return row


def _projected_run(cfg_run: Any) -> tuple[Any, Any]:
    """One co-simulation with the projected law: ``(result, stack config)``."""
    from gaavoid_cosim.experiments.runner import run

    res = run(cfg_run)
    if res.error:
        raise RuntimeError(f"co-simulation seed {cfg_run.seed} (projected): {res.error}")
    return res, cfg_run.stack_config(res.scenario.run.frame_rate)


def _validity_domain(
    speed: SpeedConfig, rc: RobustReportConfig, speeds: Sequence[float]
) -> dict[str, Any]:
    """Smallest 'largest linear step up' over the plant box's corners and ``speeds``.

    Corners of mass, wheel radius, viscous loss and rolling resistance (the
    last two move the equilibrium torque, hence the headroom); steps from the
    equilibrium at each speed (m/s); no latency.
    """
    from plant_models.reference import ReferencePlantParams

    b = rc.box
    worst: tuple[float, dict[str, float]] | None = None
    for v0, m, rw, bv, crr in itertools.product(
        sorted(set(speeds)), b.mass, b.wheel_radius, b.viscous_loss, b.rolling_resistance
    ):
        params = ReferencePlantParams(m=m, r_w=rw, b_v=bv, c_rr=crr)
        up = saturation.linear_validity(speed, linear.linearise_casadi(v0, params)).step_up
        if worst is None or up < worst[0]:
            worst = (
                up,
                {
                    "v0": v0,
                    "mass": m,
                    "wheel_radius": rw,
                    "viscous_loss": bv,
                    "rolling_resistance": crr,
                },
            )
    assert worst is not None
    return {
        "v0": rc.large_step_speed,
        "speeds": sorted(set(speeds)),
        "box_corner_step_up": worst[0],
        "box_corner": worst[1],
        "gains": {},
    }


def _overshoot(t: np.ndarray, v: np.ndarray, target: float, start: float) -> float:
    return float(100.0 * (np.max(v) - target) / (target - start))


def _windup(
    speed: SpeedConfig,
    row: dict[str, Any],
    duration: float,
    plant: dict[str, float] | None = None,
    dv: float = 2.0,
) -> dict[str, Any]:
    """Gains that fail the circle criterion, stepped in the nonlinear loop.

    ``plant`` (mass, wheel radius, losses) selects a plant of the box (no
    latency: the failures are at low frequency); None is the reference plant.
    The step from 1 m/s saturates the drive; the runs compare the conditional
    anti-windup with none and with the linear loop (no limits).
    """
    from plant_models.reference import ReferencePlantParams

    params = (
        ReferencePlantParams(m=plant["mass"], r_w=plant["wheel_radius"], b_v=plant["viscous_loss"])
        if plant
        else None
    )
    gains = row["gains"]
    out: dict[str, Any] = {
        "name": row["name"],
        "gains": [float(g) for g in gains],
        "dv": dv,
        "duration": duration,
        "plant": dict(plant) if plant else {"mass": 38.0, "wheel_radius": 0.1, "viscous_loss": 4.0},
        "k1": row["k1"] if plant is None else math.nan,
    }
    v0, t_step = 1.0, 3.0
    base = linear.with_gains(speed, *gains)
    h = speed.sample_time
    n = int(round(duration / h)) + 1
    k = int(round(t_step / h))
    r = np.full(n, v0)
    r[k:] += dv
    five = int(round(5.0 / h))
    for name, cfg in (
        ("conditional", replace(base, anti_windup="conditional")),
        ("none", replace(base, anti_windup="none")),
        ("linear", linear.limits_off(base)),
    ):
        vs = linear.simulate_speed_loop(linear.speed_loop_nlsys(cfg, params=params), r).v
        t = np.arange(n) * h
        y = (vs[k:] - v0) / dv
        above = np.flatnonzero(np.abs(y - 1.0) > 0.02)
        mid = vs[n // 2 - five : n // 2]
        tail = vs[-five:]
        out[name] = {
            "overshoot_percent": _overshoot(t[k:], vs[k:], v0 + dv, v0),
            "settling_time": float((above[-1] + 1) * h) if above.size else 0.0,
            "final_error": float(v0 + dv - vs[-1]),
            "mid_peak_to_peak": float(np.max(mid) - np.min(mid)),
            "tail_peak_to_peak": float(np.max(tail) - np.min(tail)),
        }
    out["decaying"] = bool(
        all(
            out[m]["tail_peak_to_peak"] < 0.8 * out[m]["mid_peak_to_peak"]
            or out[m]["tail_peak_to_peak"] < 1e-3
            for m in ("conditional", "none")
        )
    )
    return out


def _margin_row(
    gains: Sequence[float], cfg: RobustReportConfig, speed: SpeedConfig
) -> dict[str, Any]:
    from gaavoid_cosim.controllers.speed import SpeedConfig as _SC

    g = tuple(float(x) for x in gains)
    plant = robust.robust_margins(g, cfg.plant_box, n_theta=cfg.n_theta)
    full = robust.robust_margins(g, cfg.box, n_theta=cfg.n_theta)
    nominal = robust.nominal_point()
    # the worst plant-box point again, with loops.loop_margins (the refined route)
    p = robust.PlantPoint(**plant.ms_at)
    ad, g1, g2, n = p.coefficients()
    scfg = _SC(
        kp=g[0],
        ki=g[1],
        kd=g[2],
        sample_time=p.h,
        derivative_time_constant=p.derivative_time_constant,
    )
    c_num, c_den = linear._pid_polynomials(scfg, continuous=False)
    loop = linear.SpeedLoop(np.array([g1, g2]), np.r_[1.0, -ad, 0.0], c_num, c_den, p.h, n)
    refined = linear.loop_margins(loop, 4000)
    # the worst point's poles from the state-space (expm) route
    ss_rho = (
        float(np.max(np.abs(np.linalg.eigvals(robust.closed_loop_matrix(g, p)))))
        if p.latency <= 1.0
        else math.nan
    )
    light = robust.PlantPoint(
        cfg.box.mass[0], cfg.box.wheel_radius[0], cfg.box.viscous_loss[0], 0.0, 30.0, 0.1
    )
    noise = robust.noise_sensitivity(g, nominal)
    h, tf = nominal.h, nominal.derivative_time_constant
    beta = tf / (tf + h)
    c_formula = g[0] + g[1] * h / 2 + 2 * g[2] / ((tf + h) * (1 + beta))
    return {
        "gains": list(g),
        "plant_box": plant.summary(),
        "full_box": full.summary(),
        "refined_ms_at_worst": refined.ms if refined.stable else math.inf,
        "refined_rho_at_worst": refined.spectral_radius,
        "state_space_rho_at_worst": ss_rho,
        "poly_rho_at_worst": float(robust.spectral_radius(g, [p])[0]),
        "frame_rate_limit": robust.frame_rate_limit(g, nominal),
        "frame_rate_limit_light": robust.frame_rate_limit(g, light),
        "latency_limit": robust.latency_limit(g, nominal),
        "latency_limit_light": robust.latency_limit(g, light),
        "noise": noise,
        "c_nyquist_formula": float(c_formula),
        "torque_rms_per_cm_s": noise["cs_h2"] * 0.01,
    }


def _rate_curves(gains: Sequence[float], cfg: RobustReportConfig) -> dict[str, list[float]]:
    rates = [15.0, 17.5, 20.0, 25.0, 30.0, 37.5, 45.0, 52.5, 60.0]
    lats = list(np.linspace(0.0, 1.0, 9))
    pbox = cfg.plant_box
    ms_rate = []
    for r in rates:
        b = replace(pbox, frame_rate=(r, r), latency=(0.0, 0.0))
        ms_rate.append(robust.robust_margins(gains, b, n_theta=300).ms_max)
    ms_lat = []
    for lam in lats:
        b = replace(pbox, latency=(float(lam), float(lam)))
        ms_lat.append(robust.robust_margins(gains, b, n_theta=300).ms_max)
    return {"rates": rates, "ms_by_rate": ms_rate, "latencies": lats, "ms_by_latency": ms_lat}


def _box_worst_series(
    t: np.ndarray,
    kp: np.ndarray,
    ki: np.ndarray,
    kd: np.ndarray,
    pts,
    stride: int,
    cache: dict[tuple[float, float, float], float],
) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(0, t.size, stride)
    out = np.empty(idx.size)
    for j, i in enumerate(idx):
        key = (round(float(kp[i]), 9), round(float(ki[i]), 9), round(float(kd[i]), 9))
        val = cache.get(key)
        if val is None:
            val = cache[key] = robust.robust_margins(key, pts, n_theta=300).ms_max
        out[j] = val
    return t[idx], out


def _switching_check(gain_set: GainSet, box: robust.UncertaintyBox, seed: int = 0) -> dict:
    """Gains jumping between random vertices every frame: does the state decay?"""
    rng = np.random.default_rng(seed)
    verts = gain_set.vertices()
    growth = []
    worst_final = 0.0
    for p in (
        robust.PlantPoint(
            box.mass[0],
            box.wheel_radius[0],
            box.viscous_loss[0],
            box.latency[1],
            box.frame_rate[0],
            box.derivative_time_constant[0],
        ),
        robust.PlantPoint(
            box.mass[1],
            box.wheel_radius[1],
            box.viscous_loss[1],
            box.latency[0],
            box.frame_rate[0],
            box.derivative_time_constant[0],
        ),
    ):
        mats = [robust.closed_loop_matrix(k, p) for k in verts]
        for _ in range(20):
            x = rng.standard_normal(5) * robust._STATE_SCALES
            x0 = float(np.linalg.norm(x / robust._STATE_SCALES))
            peak = x0
            for _k in range(30 * 60):
                x = mats[int(rng.integers(len(mats)))] @ x
                peak = max(peak, float(np.linalg.norm(x / robust._STATE_SCALES)))
            growth.append(peak / x0)
            worst_final = max(worst_final, float(np.linalg.norm(x / robust._STATE_SCALES)) / x0)
    return {
        "runs": len(growth),
        "frames": 30 * 60,
        "peak_growth_max": float(max(growth)),
        "final_ratio_max": float(worst_final),
    }


# ================================================================================ analysis


def analyse_robustness(
    config: Any,
    speed: SpeedConfig,
    plant: Any,
    pairs: Sequence[Any],
    say: Callable[[str], None] = lambda s: None,
    ex: Any = None,
) -> RobustAnalysis:
    """Saturation, robust margins, the projected law and Eq. 10-11 (see the module docstring).

    Parameters
    ----------
    config : ControlReportConfig
        The report's settings (``config.robust`` is a :class:`RobustReportConfig`).
    speed : SpeedConfig
        The stack's speed controller with fixed (Table 4) gains.
    plant : Plant
        The loaded FMU.
    pairs : sequence of RunPair
        The fixed and MIT-rule co-simulations, one per seed.
    say : callable
        Progress printer.
    ex : Executor, optional
        Runs the projected law's co-simulations (default: in this process).
    """
    import time

    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.executor import Executor
    from gaavoid_cosim.experiments.metrics import compute_metrics

    rc: RobustReportConfig = config.robust
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    # ---- 1. saturation
    say("saturation: validity of the linear metrics, circle criterion, large steps")
    validity = {
        f"{v0:g}": asdict(saturation.linear_validity(speed, linear.linearise_casadi(v0)))
        for v0 in sorted({config.nominal_speed, rc.large_step_speed})
    }
    validity_domain = _validity_domain(
        speed, rc, (*config.speed_band, rc.large_step_speed, config.nominal_speed)
    )
    large = saturation.cosim_large_steps(
        plant,
        speed,
        rc.large_steps,
        v0=rc.large_step_speed,
        duration=rc.large_step_run,
        scenario=config.scenario,
    )
    box_pts = robust.plant_points(rc.plant_box)
    gain_sets: dict[str, tuple[float, float, float]] = {
        "fixed (Table 4)": (speed.kp, speed.ki, speed.kd)
    }
    if pairs:
        finals = np.array([[p.adaptive.log[k][-1] for k in ("kp", "ki", "kd")] for p in pairs])
        gain_sets["MIT rule, median final"] = _triple(np.median(finals, axis=0))
    circle = [_circle_row(n, g, speed, box_pts) for n, g in gain_sets.items()]
    for i, kp in enumerate(MIT_BOX[0]):
        for j, ki in enumerate(MIT_BOX[1]):
            for k, kd in enumerate(MIT_BOX[2]):
                name = f"MIT box corner {'lh'[i]}{'lh'[j]}{'lh'[k]}"
                circle.append(_circle_row(name, (kp, ki, kd), speed, box_pts))
    for v in CERTIFIED_30HZ.vertices():
        circle.append(_circle_row("Theta corner", tuple(v), speed, box_pts))
    load = _load_disturbance(speed, linear.linearise_casadi(config.nominal_speed))
    # a corner that fails on the nominal plant and does reach the torque limit in the
    # speed range; else one that fails on a plant of the box
    nominal_fail = [c for c in circle if not c["every_k1_pass"] and c["linear_step_up"] < 3.5]
    box_fail = [c for c in circle if c["box_pass"] < c["box_points"] and c["every_k1_pass"]]
    windup: dict[str, Any] = {}
    if nominal_fail:
        windup = _windup(speed, nominal_fail[0], rc.windup_duration)
    elif box_fail:
        where = box_fail[0]["box_min_real_at"]
        windup = _windup(speed, box_fail[0], rc.windup_duration, where)
    timings["saturation"] = time.perf_counter() - t0

    # ---- 3a. the projected law's runs (needed for its gain sets in the table)
    t1 = time.perf_counter()
    laws: dict[str, Any] = {"seeds": [p.seed for p in pairs]}
    say("co-simulating the seeds with the projected law")
    tasks = [
        (
            RunConfig(
                scenario=config.scenario,
                seed=p.seed,
                period=config.period,
                weights=config.weights,
                pid="projected",
                plant=config.plant,
                duration=config.duration,
            ),
        )
        for p in pairs
    ]
    proj_runs = list((ex or Executor()).imap(_projected_run, tasks))
    if proj_runs:
        finals = np.array([[r.log[k][-1] for k in ("kp", "ki", "kd")] for r, _ in proj_runs])
        gain_sets["projected, median final"] = _triple(np.median(finals, axis=0))
    lin_v = linear.linearise_casadi(rc.large_step_speed)
    validity_domain["gains"] = {
        name: saturation.linear_validity(linear.with_gains(speed, *g), lin_v).step_up
        for name, g in gain_sets.items()
    }
    cert_grid = robust.gain_set_worst_ms(CERTIFIED_30HZ, rc.plant_box, 5)
    cert_at = cert_grid[1]
    gain_sets["Theta, worst grid gains"] = cert_at
    timings["projected_runs"] = time.perf_counter() - t1

    # ---- 2. robust margins
    say("robust margins over the uncertainty box")
    t2 = time.perf_counter()
    margins = {name: _margin_row(g, rc, speed) for name, g in gain_sets.items()}
    curves = {name: _rate_curves(g, rc) for name, g in gain_sets.items()}
    timings["robust"] = time.perf_counter() - t2

    # ---- 3b. certificate of the law's box, boxes for other rates
    say("certifying the projected law's gain box (grid, samples, LMI)")
    t3 = time.perf_counter()
    cert = robust.certify_gain_set(
        CERTIFIED_30HZ,
        rc.plant_box,
        MS_TARGET,
        n=5,
        samples=rc.certify_samples,
        lyapunov=False,
        grid_worst=cert_grid,
    )
    lmi = robust.lmi_available()
    if lmi:
        lyap = robust.common_lyapunov(
            CERTIFIED_30HZ,
            rc.plant_box,
            rho=None if rc.lyapunov_steps else 0.9999,
            steps=rc.lyapunov_steps,
        )
        cert["lyapunov"] = lyap.summary()
        cert["certified"] = bool(cert["certified"] and lyap.feasible)
    else:
        say("cvxpy is not installed: skipping the LMI certificates (extra 'lmi')")
        cert["lyapunov"] = None
    switching = _switching_check(CERTIFIED_30HZ, rc.plant_box)
    say(f"gain sets for {len(rc.design_rates)} other frame rates")
    designed = list((ex or Executor()).imap(_design_row, [(r, rc, lmi) for r in rc.design_rates]))
    timings["certify"] = time.perf_counter() - t3

    # ---- 3c. three-way comparison
    say("three-way comparison: tracking, margins over time, worst case over the box")
    t4 = time.perf_counter()
    if pairs:
        h = speed.sample_time
        per: dict[str, list[dict[str, Any]]] = {"fixed": [], "mit": [], "projected": []}
        series = []
        cache: dict[tuple[float, float, float], float] = {}
        nl_err = []
        for p, (res, stack) in zip(pairs, proj_runs, strict=True):
            m = compute_metrics(res.log, res.scenario, res.goal_time)
            pm = metrics_dict(m, tracking_metrics(res.log, stack.speed))
            rep = linear.replay_log(p.fixed.log, stack.speed, stack.steering)
            pm.update({f"replay_{k}": v for k, v in replay_metrics(rep, h).items()})
            own = linear.replay_log(res.log, stack.speed, stack.steering)
            nl_err.append(
                {
                    "v": float(np.max(np.abs(own.v - res.log["v"]))),
                    "kp": float(np.max(np.abs(own.kp - res.log["kp"]))),
                }
            )
            env = linear.frozen_gain_envelope(
                res.log["t"],
                res.log["kp"],
                res.log["ki"],
                res.log["kd"],
                res.log["v"],
                stack.speed,
                speed_band=config.speed_band,
                n_freq=max(200, config.n_freq // 4),
            )
            pm.update({"env_" + k: v for k, v in env.worst().items()})
            for law, log, mdict, replay in (
                ("fixed", p.fixed.log, p.metrics["fixed"], p.replay["fixed"]),
                ("mit", p.adaptive.log, p.metrics["adaptive"], p.replay["adaptive"]),
                ("projected", res.log, pm, None),
            ):
                tb, wb = _box_worst_series(
                    log["t"], log["kp"], log["ki"], log["kd"], box_pts, rc.envelope_stride, cache
                )
                row = dict(mdict) if law != "projected" else pm
                if replay is not None:
                    row = {**row, **{f"replay_{k}": v for k, v in replay.items()}}
                row["box_ms_max"] = float(np.max(wb))
                row["box_ms_final"] = float(wb[-1])
                per[law].append(row)
                series.append(
                    {
                        "seed": p.seed,
                        "law": law,
                        "t": tb,
                        "box_ms": wb,
                        "kp": np.asarray(log["kp"]),
                        "ki": np.asarray(log["ki"]),
                        "kd": np.asarray(log["kd"]),
                        "t_all": np.asarray(log["t"]),
                    }
                )
            p_env = p.envelope
            series.append({"seed": p.seed, "law": "mit_env", "t": p_env.t, "ms": p_env.ms})
            series.append({"seed": p.seed, "law": "projected_env", "t": env.t, "ms": env.ms})

        def col(law: str, key: str) -> np.ndarray:
            return np.array([r[key] for r in per[law]], dtype=float)

        comp = {}
        for key in (
            "replay_iae",
            "charge_rmse",
            "mean_abs_error",
            "rmse",
            "iae",
            "control_error_paper",
        ):
            comp[key] = {
                "mit_vs_fixed": _paired(col("fixed", key), col("mit", key)),
                "projected_vs_mit": _paired(col("mit", key), col("projected", key)),
                "projected_vs_fixed": _paired(col("fixed", key), col("projected", key)),
            }
        worst_box = {law: float(np.max(col(law, "box_ms_max"))) for law in per}
        iae, chg = comp["replay_iae"]["projected_vs_mit"], comp["charge_rmse"]["projected_vs_mit"]
        tracks = bool(iae["b_mean"] <= iae["a_mean"] and chg["b_mean"] <= chg["a_mean"])
        laws.update(
            per_seed={
                law: [{k: v for k, v in r.items()} for r in rows] for law, rows in per.items()
            },
            comparison=comp,
            worst_box_ms=worst_box,
            nlsys_error=nl_err,
            tracks_at_least_as_well=tracks,
            box_ms_target_met=bool(worst_box["projected"] <= MS_TARGET),
            projection=asdict(ProjectedGradientConfig()),
            step_bound_per_mps=step_bound(1.0, ProjectedGradientConfig()),
            series=series,
        )
        laws["projection"]["gain_set"] = {
            "kp": CERTIFIED_30HZ.kp,
            "ki": CERTIFIED_30HZ.ki,
            "kd": CERTIFIED_30HZ.kd,
        }
    timings["three_way"] = time.perf_counter() - t4

    # ---- 4. Eq. 10-11 as printed
    say("Eq. 10-11 as printed, in the nonlinear loop")
    t5 = time.perf_counter()
    eq10 = _eq10(speed, pairs, rc)
    timings["eq10"] = time.perf_counter() - t5
    timings["total"] = time.perf_counter() - t0
    return RobustAnalysis(
        config=rc,
        validity=validity,
        validity_domain=validity_domain,
        large_steps=large,
        circle=circle,
        windup=windup,
        gain_sets=gain_sets,
        margins=margins,
        rate_curves=curves,
        certificate=cert,
        designed=designed,
        switching=switching,
        laws=laws,
        eq10=eq10,
        timings=timings,
        load=load,
    )


def _load_disturbance(
    speed: SpeedConfig, lin: linear.SpeedLinearisation, times: Sequence[float] = (1.0, 10.0, 30.0)
) -> dict[str, Any]:
    """Speed error left by a 1 N.m load-torque step, two ways (python-control PS, recursion)."""
    import control as ct

    loop = linear.speed_loop(speed, lin)
    h = speed.sample_time
    n = int(round(max(times) / h)) + 1
    t = np.arange(n) * h
    y = np.asarray(ct.step_response(loop.PS, timepts=t).outputs, dtype=float).reshape(-1)
    p = robust.PlantPoint(
        robust._NOMINAL.m,
        robust._NOMINAL.r_w,
        robust._NOMINAL.b_v,
        0.0,
        1.0 / h,
        speed.derivative_time_constant,
    )
    a_cl = robust.closed_loop_matrix((speed.kp, speed.ki, speed.kd), p)
    ad, g1, g2 = robust._plant_expm(p)
    x = np.zeros(5)
    rec = np.empty(n)
    for k in range(n):
        rec[k] = x[0]
        x = a_cl @ x + np.array([g1, 0.0, 0.0, 0.0, 0.0])
    idx = [int(round(tt / h)) for tt in times]
    return {
        "points": [
            {"t": float(tt), "error": float(y[i])} for tt, i in zip(times, idx, strict=True)
        ],
        "peak": float(np.max(y)),
        "cross_check": float(np.max(np.abs(rec - y))),
    }


def _eq10(speed: SpeedConfig, pairs: Sequence[Any], rc: RobustReportConfig) -> dict[str, Any]:
    """Eq. 10-11 as printed, unbounded gains, on a set-point sequence."""
    h = speed.sample_time
    n = int(round(rc.eq10_duration / h)) + 1
    if pairs:
        r = np.asarray(pairs[0].fixed.log["v_ref"], dtype=float)
        flag = np.nan_to_num(np.asarray(pairs[0].fixed.log["steer_brake"], dtype=float))
        source = f"set points and brake flags of the fixed run, seed {pairs[0].seed}"
        if r.size < n:
            r = np.r_[r, np.full(n - r.size, r[-1])]
            flag = np.r_[flag, np.zeros(n - flag.size)]
        r, flag = r[:n], flag[:n]
    else:
        r = np.full(n, 2.0)
        r[n // 2 :] = 2.5
        flag = np.zeros(n)
        source = "2 m/s, then 2.5 m/s"
    wide = replace(
        speed, adaptive=True, kp_bounds=(0.0, 1e12), ki_bounds=(0.0, 1e12), kd_bounds=(0.0, 1e12)
    )
    sys = linear.speed_loop_nlsys(wide, law="paper")
    res = linear.simulate_speed_loop(sys, r, flag)
    nominal = robust.nominal_point()
    rho = np.array(
        [
            robust.spectral_radius((a, b, c), [nominal])[0]
            for a, b, c in zip(res.kp, res.ki, res.kd, strict=True)
        ]
    )
    dkp = np.diff(res.kp)
    moving = np.abs(dkp) > 0
    sens = linear.linearise_casadi(2.0).zoh(h)[1]  # b_d: the sensitivity above the tanh bend
    unstable = np.flatnonzero(rho >= 1.0)
    return {
        "source": source,
        "frames": int(n),
        "kp_final": float(res.kp[-1]),
        "ki_final": float(res.ki[-1]),
        "kd_final": float(res.kd[-1]),
        "kd_min": float(np.min(res.kd)),
        "kp_step_median": float(np.median(dkp[moving])) if np.any(moving) else math.nan,
        "kp_step_expected": float(speed.learning_rates[0] * sens),
        "kp_steps_positive": int(np.sum(dkp > 0)),
        "kp_steps_negative": int(np.sum(dkp < 0)),
        "first_unstable_time": float(res.t[unstable[0]]) if unstable.size else math.nan,
        "rho_max": float(np.max(rho)),
        "series": {
            "t": res.t,
            "v": res.v,
            "r": r,
            "u": res.u,
            "kp": res.kp,
            "ki": res.ki,
            "kd": res.kd,
            "rho": rho,
        },
    }


# ================================================================================ figures


from gaavoid_cosim.reports.render import sig as _fmt  # noqa: E402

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
        _fig_large_steps(an),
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
        _fig_circle(an, speed),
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
        _fig_robust(an),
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
        doc.p(
            "Boxes for other frame rates (design_gain_set: the 30 Hz box with every bound "
            "multiplied by the largest factor whose worst Ms over a 3^3 gain grid and the plant "
            "grid at that rate stays <= 2 (measured); T_f 0.1 s; the LMI solved again at that "
            "rate, at the same grid points of (a, latency)). So each of these frame rates has "
            "a gain set of its own, checked the same way as the 30 Hz one:"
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
                    else "skipped (no cvxpy)"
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
        _fig_laws(an),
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
        _fig_eq10(an),
        "Eq. 10-11 as printed in the nonlinear loop: gains, frozen-loop spectral radius, "
        "speed and torque.",
    )
