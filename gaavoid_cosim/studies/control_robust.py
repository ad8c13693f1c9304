"""The control study's second half: saturation, robustness over the plant box, three laws.

:func:`analyse_robustness` is called by
:func:`gaavoid_cosim.studies.control.analyse_control` after the fixed-vs-MIT
comparison; :mod:`gaavoid_cosim.reports.control_robust` renders its
:class:`RobustAnalysis`.

What is computed
----------------
1. Saturation and windup (:mod:`gaavoid_cosim.analysis.saturation`): the step
   size where the linear metrics stop holding; the circle criterion and the
   describing function over the corners of the MIT rule's gain box, named gain
   sets and the corners of the projected law's gain set; co-simulated large
   steps beside the linear prediction; the nonlinear loop on a corner that
   fails the criterion.
2. Robust margins (:mod:`gaavoid_cosim.analysis.robust`): worst Ms, gain and
   phase margin of each gain set over the plant box (30 Hz) and the full box
   (frame rate 15-60 Hz and ``T_f`` included); the frame rate and latency where
   each loses stability; noise to torque.
3. The projected normalised-gradient law
   (:mod:`gaavoid_cosim.controllers.adaptation`): its gain set checked on a
   grid and refined samples (measured) and by an LMI at grid points, boxes
   designed for the other frame rates, and the three-way comparison with fixed
   gains and the MIT rule on the same seeds (tracking, margins over time, worst
   case over the plant box per frame).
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
from gaavoid_cosim.studies.control_tracking import (
    cosimulate,
    metrics_dict,
    replay_metrics,
    start_tasks,
    tracking_metrics,
)

__all__ = [
    "MIT_BOX",
    "MS_TARGET",
    "RobustAnalysis",
    "RobustReportConfig",
    "analyse_robustness",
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
    design_lmi : bool
        Solve the common Lyapunov LMI for each of those gain sets too (with
        cvxpy). Off by default: it is about 1.5 s of CPU per frame rate
        (15 compiled LMIs each), a tenth of the report's time; the table then
        says the column was skipped and how to get it (``--design-lmi``).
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
    design_lmi: bool = False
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
        if not isinstance(self.design_lmi, bool):
            raise ValueError(
                f"RobustReportConfig.design_lmi must be True or False, got {self.design_lmi!r}"
            )
        if not isinstance(self.box, robust.UncertaintyBox):
            raise ValueError(f"RobustReportConfig.box must be an UncertaintyBox, got {self.box!r}")

    @property
    def plant_box(self) -> robust.UncertaintyBox:
        """The plant ranges at the stack's timing (30 Hz, ``T_f`` 0.1 s)."""
        return self.box.with_timing(30.0, 0.1)


@dataclass(frozen=True)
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
    #: The certificate study of :attr:`gain_sets` with its default settings
    #: (:func:`gaavoid_cosim.studies.control_certificates.certificate_study`), or None.
    certificates: Any = None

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
    res = cosimulate(cfg_run)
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


def _gain_key(kp: float, ki: float, kd: float) -> tuple[float, float, float]:
    return (round(float(kp), 9), round(float(ki), 9), round(float(kd), 9))


def _box_worst_series(
    t: np.ndarray,
    kp: np.ndarray,
    ki: np.ndarray,
    kd: np.ndarray,
    stride: int,
    cache: dict[tuple[float, float, float], float],
) -> tuple[np.ndarray, np.ndarray]:
    """Worst Ms over the box every ``stride`` frames, from ``cache`` (see :func:`_box_cache`)."""
    idx = np.arange(0, t.size, stride)
    out = np.array([cache[_gain_key(kp[i], ki[i], kd[i])] for i in idx], dtype=float)
    return t[idx], out


def _box_cache(
    logs: Sequence[Any], pts: Sequence[robust.PlantPoint], stride: int
) -> dict[tuple[float, float, float], float]:
    """Worst Ms over ``pts`` of every gain triple the logs hold every ``stride`` frames.

    Each distinct triple (rounded to 1e-9) is evaluated once, all in one batch
    (:func:`robust.worst_ms_over_gains`, 300 frequencies, each peak refined).
    """
    keys: dict[tuple[float, float, float], None] = {}
    for log in logs:
        kp, ki, kd = (np.asarray(log[k]) for k in ("kp", "ki", "kd"))
        for i in range(0, kp.size, stride):
            keys.setdefault(_gain_key(kp[i], ki[i], kd[i]))
    gains = np.array(list(keys), dtype=float).reshape(-1, 3)
    if not gains.size:
        return {}
    ms, _ = robust.worst_ms_over_gains(gains, pts, n_theta=300)
    return {k: float(v) for k, v in zip(keys, ms, strict=True)}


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


def _three_way_seed(
    p: Any,
    res: Any,
    stack: Any,
    speed_band: tuple[float, float],
    n_freq: int,
    box_pts: Sequence[robust.PlantPoint],
    stride: int,
) -> tuple[dict[str, Any], dict[str, float], Any, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The heavy part of one seed of the three-way comparison (runs in a worker).

    Returns the projected run's metrics, its nlsys replay error, its frozen-gain
    envelope and, per law, the worst Ms over the box along the run.
    """
    from gaavoid_cosim.experiments.metrics import compute_metrics

    h = stack.speed.sample_time
    m = compute_metrics(res.log, res.scenario, res.goal_time)
    pm = metrics_dict(m, tracking_metrics(res.log, stack.speed))
    rep = linear.replay_log(p.fixed.log, stack.speed, stack.steering)
    pm.update({f"replay_{k}": v for k, v in replay_metrics(rep, h).items()})
    own = linear.replay_log(res.log, stack.speed, stack.steering)
    nl_err = {
        "v": float(np.max(np.abs(own.v - res.log["v"]))),
        "kp": float(np.max(np.abs(own.kp - res.log["kp"]))),
    }
    env = linear.frozen_gain_envelope(
        res.log["t"],
        res.log["kp"],
        res.log["ki"],
        res.log["kd"],
        res.log["v"],
        stack.speed,
        speed_band=speed_band,
        n_freq=n_freq,
    )
    pm.update({"env_" + k: v for k, v in env.worst().items()})
    laws = (("fixed", p.fixed.log), ("mit", p.adaptive.log), ("projected", res.log))
    cache = _box_cache([log for _, log in laws], box_pts, stride)
    box = {}
    for law, log in laws:
        box[law] = _box_worst_series(log["t"], log["kp"], log["ki"], log["kd"], stride, cache)
    return pm, nl_err, env, box


def _certificate_study(
    gain_sets: tuple[tuple[str, tuple[float, float, float]], ...],
    box: robust.UncertaintyBox,
    speed: SpeedConfig,
) -> Any:
    """The certificate study of the gain sets with its default settings (runs in a worker)."""
    from gaavoid_cosim.studies.control_certificates import certificate_study

    return certificate_study(gain_sets, box, (float(speed.u_min), float(speed.u_max)))


def _lyapunov_of(gain_set: GainSet, box: robust.UncertaintyBox, steps: int) -> Any:
    """The common Lyapunov LMI of the certified box (runs in a worker)."""
    return robust.common_lyapunov(
        gain_set, box, rho=None if steps else 0.9999, steps=steps
    ).summary()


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

    rc: RobustReportConfig = config.robust
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    # The workers run the projected law's seeds, then compute the LMI and the other frame
    # rates' gain sets (none depends on this process) while it goes on with saturation
    # and the box.
    proj_tasks = [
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
    projected = start_tasks(ex, _projected_run, proj_tasks)
    lmi = robust.lmi_available()
    lyapunov = (
        start_tasks(ex, _lyapunov_of, [(CERTIFIED_30HZ, rc.plant_box, rc.lyapunov_steps)])
        if lmi
        else None
    )
    designs = start_tasks(
        ex, _design_row, [(r, rc, lmi and rc.design_lmi) for r in rc.design_rates]
    )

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
    proj_runs = projected()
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
    # the certificates of every gain set (Ms bounds, invariant ellipsoids) on a worker while
    # this process computes the margins; the report renders them
    certificates = start_tasks(
        ex,
        _certificate_study,
        [(tuple((n, _triple(g)) for n, g in gain_sets.items()), rc.plant_box, speed)],
    )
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
    switching = _switching_check(CERTIFIED_30HZ, rc.plant_box)
    if lyapunov is not None:
        say("waiting for the LMI certificate")
        (summary,) = lyapunov()
        cert["lyapunov"] = summary
        cert["certified"] = bool(cert["certified"] and summary["feasible"])
    else:
        say("cvxpy is not installed: skipping the LMI certificates (extra 'lmi')")
        cert["lyapunov"] = None
    say(f"gain sets for {len(rc.design_rates)} other frame rates")
    designed = designs()
    timings["certify"] = time.perf_counter() - t3

    # ---- 3c. three-way comparison
    say("three-way comparison: tracking, margins over time, worst case over the box")
    t4 = time.perf_counter()
    if pairs:
        per: dict[str, list[dict[str, Any]]] = {"fixed": [], "mit": [], "projected": []}
        series = []
        nl_err = []
        tasks3 = [
            (
                p,
                res,
                stack,
                config.speed_band,
                max(200, config.n_freq // 4),
                box_pts,
                rc.envelope_stride,
            )
            for p, (res, stack) in zip(pairs, proj_runs, strict=True)
        ]
        seeds3 = (ex or Executor()).imap(_three_way_seed, tasks3)
        for p, (res, _stack), (pm, err, env, box) in zip(pairs, proj_runs, seeds3, strict=True):
            nl_err.append(err)
            for law, log, mdict, replay in (
                ("fixed", p.fixed.log, p.metrics["fixed"], p.replay["fixed"]),
                ("mit", p.adaptive.log, p.metrics["adaptive"], p.replay["adaptive"]),
                ("projected", res.log, pm, None),
            ):
                tb, wb = box[law]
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
    say("waiting for the certificates (Ms bounds, invariant ellipsoids)")
    t6 = time.perf_counter()
    (certified,) = certificates()
    timings["certificates"] = time.perf_counter() - t6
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
        certificates=certified,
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
