"""Tests of the speed PID, its discrete form and the MIT-rule adaptation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from gaavoid_cosim.controllers.speed import (
    N_WHEELS,
    SpeedConfig,
    SpeedController,
    pid_discrete_coefficients,
)

H = 1.0 / 30.0
# Reference plant, linear part: dv/dt = u / (r m_eff) - (c / m_eff) v
R_M = 0.1 * 40.0  # wheel radius x effective mass, kg.m
LOSS = 4.0 / 40.0  # viscous loss / effective mass, 1/s
A = math.exp(-LOSS * H)  # zero-order hold over one frame
B = (1.0 - A) / LOSS / R_M  # m/s per N.m: v_{k+1} = A v_k + B u_k


def closed_loop_poles(cfg: SpeedConfig, extra_delay: int = 0) -> np.ndarray:
    """Poles of PID + ZOH plant; u_k (from v_k) acts over [t_k, t_k+1) -> v_{k+1}."""
    num, den = pid_discrete_coefficients(cfg)
    plant_num = np.zeros(2 + extra_delay)
    plant_num[1 + extra_delay] = B
    plant_den = np.array([1.0, -A])
    a = np.convolve(den, plant_den)
    b = np.convolve(num, plant_num)
    size = max(len(a), len(b))
    char = np.pad(a, (0, size - len(a))) + np.pad(b, (0, size - len(b)))  # in z^-1
    return np.roots(char)  # same coefficients, descending powers of z


def simulate(cfg: SpeedConfig, ref, n=300, rolling=0.56):
    """Speed loop on the reference plant (with rolling resistance torque, N.m)."""
    ctl = SpeedController(cfg)
    v, errs, gains = 0.0, [], []
    for k in range(n):
        cmd = ctl.step(k * H, np.array([ref(k * H), 0.0]), v, sensitivity=B)
        errs.append(ctl.adaptation_error)
        gains.append(ctl.gains)
        u = N_WHEELS * cmd.drive_torque_per_wheel - (
            N_WHEELS * cmd.brake_torque_per_wheel + rolling if v > 0 else 0.0
        )
        v = max(A * v + B * u, 0.0)
    return np.array(errs[1:]), np.array(gains)


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "field,value",
    [
        ("kp", -1.0),
        ("ki", math.nan),
        ("kd", math.inf),
        ("sample_time", 0.0),
        ("derivative_time_constant", -0.1),
        ("drive_torque_max", 0.0),
        ("brake_torque_max", math.nan),
        ("anti_windup", "clamp"),
        ("learning_rates", (1.0, 1.0)),
        ("learning_rates", (1.0, -1.0, 1.0)),
        ("kp_bounds", (10.0, 5.0)),
        ("kd_bounds", (0.0, math.inf)),
        ("error_scale", 0.0),
        ("error_min", -1.0),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        SpeedConfig(**{field: value})


def test_adaptive_initial_gains_must_lie_in_bounds():
    SpeedConfig(kp=60.0)  # fixed gains: bounds do not apply
    with pytest.raises(ValueError, match="kp"):
        SpeedConfig(kp=60.0, adaptive=True)


# ----------------------------------------------------------------------------- stability
def test_table4_loop_stable_only_with_filtered_derivative():
    poles = closed_loop_poles(SpeedConfig())
    assert np.abs(poles).max() < 1.0
    # also with one more frame of delay (e.g. a measurement one frame old)
    assert np.abs(closed_loop_poles(SpeedConfig(), extra_delay=1)).max() < 1.0
    # the explicit derivative (T_f = 0): Kd = 8 > r m_eff = 4 makes the 30 Hz loop unstable
    assert np.abs(closed_loop_poles(SpeedConfig(derivative_time_constant=0.0))).max() > 1.5


def test_default_gain_box_is_stable():
    cfg = SpeedConfig()
    worst = 0.0
    for kp in np.linspace(*cfg.kp_bounds, 9):
        for ki in np.linspace(cfg.ki_bounds[1] / 8, cfg.ki_bounds[1], 8):
            for kd in np.linspace(*cfg.kd_bounds, 9):
                c = SpeedConfig(kp=kp, ki=ki, kd=kd)
                worst = max(worst, np.abs(closed_loop_poles(c)).max())
    assert worst < 1.0


def test_pole_check_matches_time_simulation():
    """The pole computation describes the loop step() actually closes (limits off)."""
    for tf, stable in ((0.1, True), (0.0, False)):
        cfg = SpeedConfig(
            derivative_time_constant=tf, drive_torque_max=math.inf, brake_torque_max=math.inf
        )
        ctl, v, vs = SpeedController(cfg), 0.0, []
        for k in range(300):
            u = ctl.step(k * H, 1.0, v).u_total
            v = A * v + B * u  # linear plant, braking as negative torque
            vs.append(v)
        tail = np.abs(np.array(vs[-30:]) - 1.0).max()
        assert (tail < 0.5) == stable
        assert (np.abs(closed_loop_poles(cfg)).max() < 1.0) == stable


# ----------------------------------------------------------------------------- linear form
def test_discrete_coefficients_reproduce_step():
    rng = np.random.default_rng(3)
    e = rng.normal(0.0, 1.0, 200)
    for tf in (0.1, 0.0, 0.25):
        for anti_windup in ("conditional", "none"):
            cfg = SpeedConfig(
                kp=17.0,
                ki=1.3,
                kd=6.0,
                derivative_time_constant=tf,
                anti_windup=anti_windup,
                drive_torque_max=math.inf,
                brake_torque_max=math.inf,
            )
            ctl = SpeedController(cfg)
            u = [ctl.step(k * H, 5.0, 5.0 - ek).u_total for k, ek in enumerate(e)]
            num, den = pid_discrete_coefficients(cfg)
            assert den[0] == 1.0
            np.testing.assert_allclose(u, lfilter(num, den, e), rtol=1e-10, atol=1e-10)


def test_coefficients_dc_and_high_frequency_gain():
    cfg = SpeedConfig()
    num, den = pid_discrete_coefficients(cfg)
    # integrator: pole at z = 1; derivative filter pole T_f / (T_f + h)
    np.testing.assert_allclose(sorted(np.roots(den)), [0.1 / (0.1 + H), 1.0])
    # at z = -1 (Nyquist): Kp + Ki h / 2 + 2 Kd / (2 T_f + h)
    alt = np.array([1.0, -1.0, 1.0])
    nyq = (num @ alt) / (den @ alt)
    assert nyq == pytest.approx(20.0 + 0.8 * H / 2 + 2 * 8.0 / (0.2 + H))


# ----------------------------------------------------------------------------- limits
def test_negative_output_brakes_never_drives_backwards():
    ctl = SpeedController(SpeedConfig())
    cmd = ctl.step(0.0, [0.0, 1.0], 2.0)  # 1 m/s too fast
    assert cmd.u_total < 0.0
    assert cmd.drive_torque_per_wheel == 0.0
    assert cmd.brake_torque_per_wheel == pytest.approx(-cmd.u_total / N_WHEELS)
    ctl = SpeedController(SpeedConfig())
    cmd = ctl.step(0.0, 0.0, 3.0)  # far too fast: brake capped
    assert cmd.brake_torque_per_wheel == 10.0 and cmd.saturated
    assert cmd.u_total == -40.0 and cmd.drive_torque_per_wheel == 0.0
    ctl = SpeedController(SpeedConfig())
    cmd = ctl.step(0.0, 3.0, 0.0)  # far too slow: drive capped
    assert cmd.drive_torque_per_wheel == 5.0 and cmd.brake_torque_per_wheel == 0.0
    assert cmd.u_total == 20.0 and cmd.saturated


def test_conditional_integration_stops_windup():
    runs = {}
    for mode in ("conditional", "none"):
        ctl = SpeedController(SpeedConfig(kd=0.0, anti_windup=mode))  # no derivative kick
        for k in range(90):  # 3 s saturated: v stuck at 0 while asking 3 m/s
            ctl.step(k * H, 3.0, 0.0)
        runs[mode] = ctl
    assert runs["none"].integral == pytest.approx(90 * H * 3.0)
    # conditional: integrates only while the output is inside the limits
    assert runs["conditional"].integral == 0.0
    # after overshoot, the unwound controller brakes at once, the wound one still drives
    assert runs["conditional"].step(3.0, 3.0, 3.3).u_total < 0.0
    assert runs["none"].step(3.0, 3.0, 3.3).u_total > 0.0


def test_report_applied_undoes_integration_against_the_override():
    ctl = SpeedController(SpeedConfig(adaptive=True))
    ctl.step(0.0, 0.5, 0.45, sensitivity=B)
    i_before = ctl.integral
    ctl.step(H, 0.5, 0.46, sensitivity=B)
    assert ctl.integral > i_before  # integrated: not saturated
    assert ctl.report_applied(ctl.last_command.u_total) is False
    assert ctl.report_applied(0.0) is True  # the steering brake suppressed the drive
    assert ctl.integral == pytest.approx(i_before)
    gains = ctl.gains
    ctl.step(2 * H, 0.5, 0.40, sensitivity=B)
    assert ctl.gains == gains  # no adaptation from an overridden frame
    with pytest.raises(RuntimeError):
        SpeedController().report_applied(0.0)


# ----------------------------------------------------------------------------- adaptation
def test_mit_rule_single_update_matches_formula():
    cfg = SpeedConfig(adaptive=True, learning_rates=(100.0, 10.0, 10.0), error_scale=0.5)
    ctl = SpeedController(cfg)
    ctl.step(0.0, 0.3, 0.2, sensitivity=B)  # e0 = 0.1, unsaturated (u = 8 N.m < 20)
    assert not ctl.last_command.saturated
    e0 = 0.1
    phi = np.array([e0, H * e0, e0 / (0.1 + H)])  # (e, integral, filtered derivative)
    ctl.step(H, 0.9, 0.25, sensitivity=B)  # adaptation error |v_ref,0| - v_1 = 0.05
    grad = (0.05 / 0.5**2) * (-B) * phi
    expected = np.array([20.0, 0.8, 8.0]) - np.array(cfg.learning_rates) * grad
    np.testing.assert_allclose(ctl.gains, expected, rtol=1e-12)
    assert ctl.kp > 20.0  # too slow -> more gain
    assert ctl.adaptation_error == pytest.approx(0.05)
    assert ctl.paper_ratio == pytest.approx(0.05 / 0.1)


def test_adaptation_reduces_error_on_sluggish_loop():
    ref = lambda t: 1.0 + math.sin(0.8 * t) + (1.0 if t > 4.0 else 0.0)  # noqa: E731
    fixed, g_fixed = simulate(SpeedConfig(kp=5.0), ref)
    adapt, g_adapt = simulate(SpeedConfig(kp=5.0, adaptive=True), ref)
    assert np.mean(np.abs(adapt)) < 0.8 * np.mean(np.abs(fixed))
    assert g_adapt[-1][0] > 5.0 + 5.0  # Kp grew, in the direction that shrinks the error
    assert (g_fixed == g_fixed[0]).all()


def test_gain_bounds_respected():
    cfg = SpeedConfig(adaptive=True, learning_rates=(1e6, 1e6, 1e6))
    ref = lambda t: 1.5 + math.sin(2.0 * t)  # noqa: E731
    _, gains = simulate(cfg, ref, n=200)
    lo = np.array([cfg.kp_bounds[0], cfg.ki_bounds[0], cfg.kd_bounds[0]])
    hi = np.array([cfg.kp_bounds[1], cfg.ki_bounds[1], cfg.kd_bounds[1]])
    assert ((gains >= lo) & (gains <= hi)).all()
    assert np.isclose(gains, lo).any() or np.isclose(gains, hi).any()  # the bounds were hit


def test_no_adaptation_after_saturated_frame():
    ctl = SpeedController(SpeedConfig(adaptive=True))
    ctl.step(0.0, 3.0, 0.0, sensitivity=B)  # saturated
    ctl.step(H, 3.0, 0.1, sensitivity=B)
    assert ctl.gains == (20.0, 0.8, 8.0)


def test_adaptive_needs_sensitivity():
    ctl = SpeedController(SpeedConfig(adaptive=True))
    with pytest.raises(ValueError, match="sensitivity"):
        ctl.step(0.0, 1.0, 0.0)
    SpeedController(SpeedConfig()).step(0.0, 1.0, 0.0)  # fixed gains: not needed


def test_paper_ratio_guarded():
    ctl = SpeedController(SpeedConfig())
    ctl.step(0.0, 1.0, 1.0 - 1e-5)  # e0 tiny
    assert math.isnan(ctl.paper_ratio)  # first frame
    ctl.step(H, 1.0, 1.0)
    assert math.isnan(ctl.paper_ratio)  # |e_prev| < error_min
    ctl.step(2 * H, 2.0, 1.0)  # e = 1
    ctl.step(3 * H, 2.0, 1.5)
    assert ctl.paper_ratio == pytest.approx((2.0 - 1.5) / 1.0)
    assert ctl.last_error == pytest.approx(0.5)


def test_reference_magnitude_and_determinism():
    a, b, c = SpeedController(), SpeedController(), SpeedController()
    rng = np.random.default_rng(4)
    for k in range(50):
        vr = rng.uniform(-2, 2, 2)
        v = rng.uniform(0, 3)
        ca = a.step(k * H, vr, v)
        assert b.step(k * H, vr, v) == ca
        cc = c.step(k * H, float(np.linalg.norm(vr)), v)  # a scalar set point is |v_ref|
        assert cc.u_total == pytest.approx(ca.u_total, abs=1e-9)
    a.reset()
    assert a.integral == 0.0 and a.last_command is None and a.gains == (20.0, 0.8, 8.0)


def test_loop_state_is_what_the_next_step_starts_from() -> None:
    ctrl = SpeedController(SpeedConfig())
    start = ctrl.loop_state
    assert start["integral"] == 0.0 and math.isnan(start["r_prev"]) and start["sat_prev"]
    ctrl.step(0.0, 1.0, 0.2, 0.008)
    after = ctrl.loop_state
    assert after["integral"] == pytest.approx(ctrl.integral)
    assert after["e_prev"] == pytest.approx(0.8) and after["r_prev"] == pytest.approx(1.0)
    after["integral"] = 99.0  # a copy: the controller is not changed
    assert ctrl.loop_state["integral"] == pytest.approx(ctrl.integral)
