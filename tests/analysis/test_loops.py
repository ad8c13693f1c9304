"""Linear analysis of the speed loop: linearisation, loop models, margins, envelope, nlsys."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.controllers.actuation import combine
from gaavoid_cosim.controllers.speed import SpeedConfig, SpeedController
from gaavoid_cosim.controllers.steering import SteeringCommand, SteeringConfig
from gaavoid_cosim.fmi.plant import Plant
from plant_models.reference import ReferencePlantParams, build_reference_plant, make_integrator

H = 1.0 / 30.0
SPEEDS = (0.5, 1.0, 2.0, 3.5)


@pytest.fixture(scope="module")
def plant(reference_fmu: Path):
    with Plant(reference_fmu) as p:
        yield p


def _analytic(v0: float) -> tuple[float, float, float]:
    """(u0, a, b) of the reference plant's speed equation, by hand."""
    p = ReferencePlantParams()
    m_eff = p.m + 4 * p.J_w / p.r_w**2
    th = math.tanh(v0 / p.v_eps)
    u0 = p.r_w * (p.c_rr * p.m * p.g * th + p.b_v * v0)
    a = -(p.b_v + p.c_rr * p.m * p.g * (1 - th**2) / p.v_eps) / m_eff
    return u0, a, 1.0 / (p.r_w * m_eff)


def _loop(cfg: SpeedConfig | None = None, v0: float = 2.0, **kw) -> linear.SpeedLoop:
    return linear.speed_loop(cfg or SpeedConfig(), linear.linearise_casadi(v0), **kw)


# ------------------------------------------------------------------------- linearisation
@pytest.mark.parametrize("v0", SPEEDS)
def test_casadi_and_fmu_linearisations_agree(plant: Plant, v0: float) -> None:
    c = linear.linearise_casadi(v0)
    f = linear.linearise_fmu(plant, v0)
    u0, a, b = _analytic(v0)
    for lin in (c, f):
        assert lin.u0 == pytest.approx(u0, rel=1e-9)
        assert lin.a == pytest.approx(a, rel=1e-9)
        assert lin.b == pytest.approx(b, rel=1e-12)
    assert (c.source, f.source) == ("casadi", "fmu")


def test_fmu_linearisation_is_an_equilibrium(plant: Plant) -> None:
    """Holding u0 keeps the FMU's speed at v0 over a second."""
    lin = linear.linearise_fmu(plant, 1.5)
    assert plant.outputs()["v"] == 1.5
    held = {name: lin.u0 / 4 for name in ("tau_fl", "tau_fr", "tau_rl", "tau_rr")}
    for _ in range(30):
        out = plant.step(H, {**held, "tau_brake": 0.0})
    assert out["v"] == pytest.approx(1.5, abs=1e-6)
    plant.reset()
    for _ in range(30):
        out = plant.step(H, {**held, "tau_brake": 0.0})
    assert out["v"] > 0.1  # from rest the same torque accelerates: the check can fail


def test_zoh_plant_equals_python_control_sampling() -> None:
    lin = linear.linearise_casadi(2.0)
    sampled = ct.sample_system(lin.continuous_plant(), H, method="zoh")
    ours = lin.discrete_plant(H)
    z = np.exp(1j * np.array([0.1, 3.0, 50.0]) * H)
    np.testing.assert_allclose(ours(z), sampled(z), rtol=1e-12)
    ad, bd = lin.zoh(H)
    assert ad == pytest.approx(math.exp(lin.a * H), rel=1e-15)


def test_linearisation_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="v0"):
        linear.linearise_casadi(0.0)
    with pytest.raises(ValueError, match="SpeedLinearisation.b"):
        linear.SpeedLinearisation(v0=1.0, u0=1.0, a=-0.1, b=0.0, source="x")


# ---------------------------------------------------------------------------- loop models
@pytest.mark.parametrize("gains", [(20.0, 0.8, 8.0), (35.0, 2.0, 0.0), (10.0, 0.0, 4.0)])
def test_pid_transfer_function_reproduces_the_controller(gains) -> None:
    cfg = linear.limits_off(replace(SpeedConfig(), kp=gains[0], ki=gains[1], kd=gains[2]))
    e = np.random.default_rng(3).normal(0.0, 0.5, 200)
    ctl = SpeedController(cfg)
    # set point 0 and speed -e: the controller's error |v_ref| - v is e
    u_impl = [ctl.step(k * H, np.zeros(2), -e[k]).u_total for k in range(e.size)]
    resp = ct.forced_response(linear.pid_transfer_function(cfg), np.arange(e.size) * H, e)
    np.testing.assert_allclose(np.asarray(resp.outputs).ravel(), u_impl, rtol=1e-9, atol=1e-9)


def test_pid_without_integral_has_no_integrator_pole() -> None:
    cfg = replace(SpeedConfig(), ki=0.0)
    for continuous in (False, True):
        c = linear.pid_transfer_function(cfg, continuous=continuous)
        assert len(c.poles()) == 1
        assert abs(c.poles()[0] - (0.0 if continuous else 1.0)) > 1e-3
    loop = _loop(cfg)
    assert loop.stable
    assert loop.T.dcgain() < 1.0  # no integral action: a steady-state error remains


def test_continuous_pid_needs_a_filter() -> None:
    with pytest.raises(ValueError, match="derivative_time_constant"):
        linear.pid_transfer_function(
            replace(SpeedConfig(), derivative_time_constant=0.0), continuous=True
        )


def test_loop_transfer_functions_are_consistent() -> None:
    for kw in ({}, {"extra_delay": 1}, {"continuous": True}):
        loop = _loop(**kw)
        w = np.array([0.05, 2.0, 40.0])
        z = loop.point(w)
        l_ct = loop.L(z)
        np.testing.assert_allclose(loop.loop_response(w), l_ct, rtol=1e-10)
        np.testing.assert_allclose(loop.S(z) + loop.T(z), 1.0, atol=1e-10)
        np.testing.assert_allclose(loop.PS(z), loop.P(z) * loop.S(z), rtol=1e-8)
        np.testing.assert_allclose(loop.CS(z), loop.C(z) * loop.S(z), rtol=1e-8)
        np.testing.assert_allclose(
            np.sort_complex(loop.poles()), np.sort_complex(loop.T.poles()), atol=1e-8
        )


def test_speed_loop_rejects_a_delay_on_a_continuous_loop() -> None:
    lin = linear.linearise_casadi(1.0)
    with pytest.raises(ValueError, match="extra_delay"):
        linear.speed_loop(SpeedConfig(), lin, continuous=True, extra_delay=1)
    with pytest.raises(ValueError, match="extra_delay"):
        linear.speed_loop(SpeedConfig(), lin, extra_delay=-1)


def test_cosimulated_step_matches_the_discrete_loop_without_extra_delay(plant: Plant) -> None:
    """The co-simulation's timing is the ZOH plant's own frame of delay, and no more."""
    cfg = linear.limits_off(SpeedConfig())
    step = linear.cosim_speed_step(plant, cfg, v0=1.0, dv=0.05, t_step=3.0, duration=7.0)
    assert step.v_base.min() > 0.5  # the runs stay where the plant is affine
    lin = linear.linearise_casadi(1.0)
    errors = {}
    for delay in (0, 1):
        _, y = linear.step_response(linear.speed_loop(cfg, lin, extra_delay=delay), step.t[-1])
        errors[delay] = float(np.max(np.abs(y - step.response)))
    assert errors[0] < 1e-3
    assert errors[1] > 0.3
    assert step.response[0] == 0.0 and step.response[1] > 0.5  # u_k shows in v_{k+1}


# -------------------------------------------------------------------------------- margins
def test_fixed_gain_margins_cross_checked() -> None:
    loop = _loop()
    m = linear.loop_margins(loop)
    pc = linear.python_control_margins(loop)
    k_min, k_max = linear.gain_stability_limits(loop)
    assert m.stable and m.spectral_radius < 1
    # three independent routes to the gain margin
    assert m.gain_margin == pytest.approx(linear.nyquist_point_gain_margin(loop), rel=1e-9)
    assert m.gain_margin == pytest.approx(k_max, rel=1e-8)
    assert k_min == 0.0
    # python-control agrees on what it gets right
    assert m.phase_margin == pytest.approx(pc.phase_margin, abs=1e-6)
    assert m.gain_crossover == pytest.approx(pc.gain_crossover, rel=1e-6)
    assert m.ms == pytest.approx(1.0 / pc.stability_margin, rel=1e-6)
    assert m.disk_margin == pytest.approx(pc.disk_margin, rel=1e-4)
    assert 20 * math.log10(m.disk_gain_margin) == pytest.approx(pc.disk_gain_margin_db, rel=1e-4)
    # the disk margin follows from Ms-like peaks: alpha = 1 / max |S - 1/2|
    w = loop.frequency_grid(20000)
    s = 1 / (1 + loop.loop_response(w))
    assert m.disk_margin == pytest.approx(1 / np.max(np.abs(s - 0.5)), rel=1e-6)
    assert m.ms == pytest.approx(np.max(np.abs(s)), rel=1e-6)


@pytest.mark.parametrize("factor,stable", [(0.999, True), (1.001, False)])
def test_gain_margin_is_the_stability_limit(factor: float, stable: bool) -> None:
    loop = _loop()
    gm = linear.loop_margins(loop).gain_margin
    char = np.polyadd(loop.l_den, factor * gm * loop.l_num)
    assert bool(np.all(np.abs(np.roots(char)) < 1)) is stable


def test_extra_delay_margins_match_python_control() -> None:
    """With a delay the phase crossover is off the real axis and python-control is right."""
    loop = _loop(extra_delay=1)
    m = linear.loop_margins(loop)
    pc = linear.python_control_margins(loop)
    assert m.gain_margin == pytest.approx(pc.gain_margin, rel=1e-6)
    assert m.phase_crossover == pytest.approx(pc.phase_crossover, rel=1e-6)
    assert m.gain_margin == pytest.approx(linear.gain_stability_limits(loop)[1], rel=1e-8)
    assert math.isnan(linear.nyquist_point_gain_margin(loop))
    assert m.ms > linear.loop_margins(_loop()).ms  # one more frame costs robustness


def test_continuous_loop_flatters_and_bandwidth_matches_python_control() -> None:
    loop = _loop(continuous=True)
    m = linear.loop_margins(loop)
    assert math.isinf(m.gain_margin)
    assert m.ms == pytest.approx(1.0, abs=1e-3)
    assert m.bandwidth == pytest.approx(ct.bandwidth(loop.T), rel=1e-6)
    assert linear.gain_stability_limits(loop) == (0.0, math.inf)
    with pytest.raises(ValueError, match="discrete"):
        linear.nyquist_point_gain_margin(loop)


def test_discrete_bandwidth_is_the_minus_3db_point() -> None:
    loop = _loop()
    m = linear.loop_margins(loop)
    t = loop.T(loop.point(m.bandwidth))
    assert abs(t) == pytest.approx(10 ** (-3 / 20), rel=1e-8)
    w = np.linspace(1e-3, m.bandwidth * 0.999, 2000)
    assert np.all(np.abs(loop.T(loop.point(w))) > 10 ** (-3 / 20))


def test_gain_scan_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="0 < low < 1 < high"):
        linear.gain_stability_limits(_loop(), k_range=(2.0, 10.0))
    unstable = _loop(replace(SpeedConfig(), derivative_time_constant=0.0))
    with pytest.raises(ValueError, match="unstable"):
        linear.gain_stability_limits(unstable)


# ----------------------------------------------------------------------------------- step
def test_step_metrics_checks_poles_first() -> None:
    unstable = _loop(replace(SpeedConfig(), derivative_time_constant=0.0))
    assert not unstable.stable
    with pytest.raises(ValueError, match="unstable"):
        linear.step_metrics(unstable)


def test_step_metrics_integrals_are_the_frame_sums() -> None:
    loop = _loop()
    sm = linear.step_metrics(loop, duration=30.0, step=0.5)
    t, y = linear.step_response(loop, 30.0)
    e = 0.5 * (1 - y)
    assert sm.iae == pytest.approx(np.sum(np.abs(e)) * H, rel=1e-12)
    assert sm.ise == pytest.approx(np.sum(e**2) * H, rel=1e-12)
    assert sm.itae == pytest.approx(np.sum(t * np.abs(e)) * H, rel=1e-12)
    assert sm.steady_state == pytest.approx(0.5, rel=1e-6)
    info = ct.step_info(loop.T, timepts=t)
    assert sm.rise_time == info["RiseTime"]
    # the settling time is the last entry into the 2 % band
    outside = np.flatnonzero(np.abs(y - 1) > 0.02)
    assert sm.settling_time == pytest.approx(t[outside[-1] + 1], abs=1e-12)


# ------------------------------------------------------------------------------- envelope
def test_envelope_matches_the_refined_margins() -> None:
    gains = np.array([[20.0, 0.8, 8.0], [38.8, 1.9, 2.8], [40.0, 4.0, 16.0], [10.0, 0.0, 4.0]])
    v = np.array([2.0, 0.2, 3.5, 1.0])  # 0.2 m/s is clipped into the band
    cfg = SpeedConfig()
    env = linear.frozen_gain_envelope(np.arange(4.0), *gains.T, v, cfg, n_freq=3000)
    np.testing.assert_allclose(env.v_op, [2.0, 0.5, 3.5, 1.0])
    for i, (kp, ki, kd) in enumerate(gains):
        loop = linear.speed_loop(
            linear.with_gains(cfg, kp, ki, kd), linear.linearise_casadi(env.v_op[i])
        )
        m = linear.loop_margins(loop)
        assert env.spectral_radius[i] == pytest.approx(m.spectral_radius, rel=1e-9)
        assert env.ms[i] == pytest.approx(m.ms, rel=1e-3)
        assert env.gain_margin[i] == pytest.approx(m.gain_margin, rel=1e-3)
        assert env.phase_margin[i] == pytest.approx(m.phase_margin, abs=0.05)
        assert env.disk_margin[i] == pytest.approx(m.disk_margin, rel=1e-3)


def test_envelope_worst_and_adapted_frames() -> None:
    cfg = SpeedConfig()
    env = linear.frozen_gain_envelope(
        [0, 1, 2], [20, 20, 30], [0.8, 0.8, 1.0], [8, 8, 4], [1.0, 1.0, 1.0], cfg, n_freq=500
    )
    np.testing.assert_array_equal(env.adapted(), [False, False, True])
    assert env.worst()["ms_max"] == pytest.approx(env.ms[0])
    assert env.worst(env.adapted())["ms_max"] == pytest.approx(env.ms[2])
    assert math.isnan(env.worst(np.zeros(3, dtype=bool))["ms_max"])
    with pytest.raises(ValueError, match="one length"):
        linear.frozen_gain_envelope([0, 1], [20], [0.8], [8], [1.0], cfg)


# ---------------------------------------------------------------------------------- nlsys
def _reference_loop(cfg: SpeedConfig, steering: SteeringConfig, r, flags, v0=0.0):
    """SpeedController + combine + CasADi plant, stepped by hand like the master."""
    params = ReferencePlantParams()
    plant_def = build_reference_plant(params)
    x = ca.MX.sym("x", 4)
    u = ca.MX.sym("u", 6)
    vdot = plant_def.ode(x, u, plant_def.parameter_vector())[2]
    jac = ca.Function("j", [x, u], [ca.jacobian(vdot, x)[2], ca.jacobian(vdot, u)[0]])
    step = make_integrator(H, params)
    ctl = SpeedController(cfg)
    delta = params.delta0
    v, held = v0, [0.0] * 6
    held[5] = delta
    out = []
    for k, (rk, fk) in enumerate(zip(r, flags, strict=True)):
        a, b = (float(z) for z in jac([0, 0, v, delta], held))
        # d(dv/dt)/d(tau_fl) is also the slope per N.m of total torque (each wheel takes 1/4)
        s = b * math.expm1(a * H) / a
        cmd = ctl.step(k * H, np.array([rk, 0.0]), v, s)
        brake = min(steering.brake_gain * abs(v), steering.brake_torque_max) if fk else 0.0
        cut = bool(fk) and abs(v) >= steering.creep_for()
        act = combine(cmd, SteeringCommand(delta, brake, bool(fk), 0.0, cuts_drive=cut))
        ctl.report_applied(act.u_applied)
        out.append((v, act.u_applied, *ctl.gains))
        held = [act.tau_fl, act.tau_fr, act.tau_rl, act.tau_rr, act.tau_brake, delta]
        v = float(step([0.0, 0.0, v, delta], held)[2])
    return np.array(out)


def test_nlsys_is_the_speed_controller_exactly() -> None:
    cfg = replace(SpeedConfig(), adaptive=True)
    steering = SteeringConfig()
    rng = np.random.default_rng(7)
    n = 240
    r = np.clip(np.cumsum(rng.normal(0, 0.15, n)) + 1.5, 0.0, 3.5)
    r[:20] = 2.5  # a start from rest that saturates the torque
    flags = (rng.random(n) < 0.1).astype(float)
    ref = _reference_loop(cfg, steering, r, flags)
    run = linear.simulate_speed_loop(linear.speed_loop_nlsys(cfg, steering), r, flags)
    np.testing.assert_allclose(run.v, ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(run.u, ref[:, 1], atol=1e-8)
    np.testing.assert_allclose(np.column_stack([run.kp, run.ki, run.kd]), ref[:, 2:], atol=1e-8)
    assert np.ptp(run.kp) > 1.0  # the law did adapt


@pytest.mark.parametrize("creep", [1.0, math.inf])
def test_nlsys_cuts_the_drive_only_above_the_creep_speed(creep: float) -> None:
    cfg = replace(SpeedConfig(), adaptive=True)
    steering = SteeringConfig(creep_speed=creep)
    n = 150
    r = np.full(n, 2.5)
    flags = np.zeros(n)
    flags[10:120] = 1.0  # the brake rule fires from rest up to speed
    ref = _reference_loop(cfg, steering, r, flags)
    run = linear.simulate_speed_loop(linear.speed_loop_nlsys(cfg, steering), r, flags)
    np.testing.assert_allclose(run.v, ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(run.u, ref[:, 1], atol=1e-8)
    always = linear.simulate_speed_loop(linear.speed_loop_nlsys(cfg, SteeringConfig()), r, flags)
    # with the drive cut from 0 m/s the robot only slows; with a creep speed it drives on
    assert always.v[119] < 0.5 < run.v[119]


def test_nlsys_replays_a_cosimulation(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    config = RunConfig(seed=1, pid="adaptive", plant=reference_fmu, duration=3.0)
    result = run(config)
    stack = config.stack_config()
    rep = linear.replay_log(result.log, stack.speed, stack.steering)
    assert np.max(np.abs(rep.v - result.log["v"])) < 1e-3
    for g in ("kp", "ki", "kd"):
        assert np.max(np.abs(getattr(rep, g) - result.log[g])) < 1e-2
    assert np.ptp(result.log["kp"]) > 1.0


def test_nlsys_at_equilibrium_stays_there() -> None:
    cfg = SpeedConfig()
    lin = linear.linearise_casadi(2.0)
    sys = linear.speed_loop_nlsys(cfg)
    run = linear.simulate_speed_loop(
        sys, np.full(60, 2.0), v_init=2.0, integral_init=lin.u0 / cfg.ki
    )
    np.testing.assert_allclose(run.v, 2.0, atol=1e-9)
    np.testing.assert_allclose(run.u, lin.u0, rtol=1e-9)
    with pytest.raises(ValueError, match="one length"):
        linear.simulate_speed_loop(sys, np.ones(5), np.ones(4))


def test_nlsys_is_the_projected_speed_controller_exactly() -> None:
    """The projected law in the nlsys equals SpeedController(adaptation="projected")."""
    from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ

    cfg = replace(SpeedConfig(), adaptive=True, adaptation="projected")
    steering = SteeringConfig()
    rng = np.random.default_rng(11)
    n = 240
    r = np.clip(np.cumsum(rng.normal(0, 0.15, n)) + 1.5, 0.0, 3.5)
    r[:20] = 2.5
    flags = (rng.random(n) < 0.1).astype(float)
    ref = _reference_loop(cfg, steering, r, flags)
    run = linear.simulate_speed_loop(linear.speed_loop_nlsys(cfg, steering), r, flags)
    np.testing.assert_allclose(run.v, ref[:, 0], atol=1e-9)
    gains = np.column_stack([run.kp, run.ki, run.kd])
    np.testing.assert_allclose(gains, ref[:, 2:], atol=1e-8)
    # Table 4 starts projected onto the certified box, and the gains never leave it
    assert tuple(gains[0]) == (20.0, 0.8, 1.0)
    assert all(CERTIFIED_30HZ.contains(g, tol=1e-12) for g in gains)
    assert np.ptp(run.kp) > 1.0


def test_nlsys_law_argument_overrides_the_config() -> None:
    cfg = replace(SpeedConfig(), adaptive=True)
    assert linear.adaptation_of(cfg)[0] == "mit"
    assert linear.adaptation_of(cfg, "paper")[0] == "paper"
    with pytest.raises(ValueError, match="adaptation law"):
        linear.adaptation_of(cfg, "sigma")


def test_nlsys_paper_law_steps_kp_by_a_constant() -> None:
    """Eq. 10-11 as printed: dL/dKp = -s, so Kp rises by eta_p s_t every adapting frame."""
    wide = replace(
        SpeedConfig(),
        adaptive=True,
        kp_bounds=(0.0, 1e9),
        ki_bounds=(0.0, 1e9),
        kd_bounds=(0.0, 1e9),
    )
    run = linear.simulate_speed_loop(
        linear.speed_loop_nlsys(wide, law="paper"), np.full(90, 2.0), v_init=0.0
    )
    dkp = np.diff(run.kp)
    moving = dkp != 0
    bd = linear.linearise_casadi(2.0).zoh(H)[1]
    # above the tanh bend the one-frame sensitivity is b_d; every step is eta_p b_d, upward
    late = moving & (run.v[1:] > 0.5)
    assert np.sum(late) > 20
    np.testing.assert_allclose(dkp[late], 100.0 * bd, rtol=1e-6)
    assert np.all(dkp[moving] > 0)
    assert run.kp[-1] > 60.0  # and nothing stops it


def test_envelope_batched_poles_and_crossings_equal_a_frame_by_frame_scan() -> None:
    rng = np.random.default_rng(3)
    n = 40
    kp, ki, kd = rng.uniform(2, 40, n), rng.uniform(0, 4, n), rng.uniform(0, 16, n)
    ki[::5] = 0.0  # no integral action: the integrator's factor cancels
    v = rng.uniform(0.3, 3.6, n)
    cfg = SpeedConfig()
    env = linear.frozen_gain_envelope(np.arange(n, dtype=float), kp, ki, kd, v, cfg, n_freq=700)
    h = cfg.sample_time
    w = np.r_[np.logspace(-3, math.log10(math.pi / h), 699, endpoint=False), math.pi / h]
    for i in range(n):
        loop = linear.speed_loop(
            linear.with_gains(cfg, kp[i], ki[i], kd[i]), linear.linearise_casadi(env.v_op[i])
        )
        assert env.spectral_radius[i] == pytest.approx(loop.spectral_radius, rel=1e-12)
        li = loop.loop_response(w)
        # phase crossovers left of -1 (and the Nyquist point), gain crossovers: one by one
        gm, pm = math.inf, math.inf
        for j in np.flatnonzero(np.sign(li.imag[:-1]) * np.sign(li.imag[1:]) < 0):
            lc = li[j] + li.imag[j] / (li.imag[j] - li.imag[j + 1]) * (li[j + 1] - li[j])
            if -1 < lc.real < 0:
                gm = min(gm, 1 / abs(lc.real))
        if li[-1].real < 0 and 0 < abs(li[-1]) < 1:
            gm = min(gm, 1 / abs(li[-1]))
        mag = np.abs(li)
        for j in np.flatnonzero(np.sign(mag[:-1] - 1) * np.sign(mag[1:] - 1) < 0):
            f = (mag[j] - 1) / (mag[j] - mag[j + 1])
            phase = np.angle(li[j]) + f * np.angle(li[j + 1] / li[j])
            pm = min(pm, 180 - abs(math.degrees(float(np.angle(np.exp(1j * phase))))))
        assert env.gain_margin[i] == pytest.approx(gm, rel=1e-9)
        assert env.phase_margin[i] == pytest.approx(pm, abs=1e-7)
        assert env.ms[i] == pytest.approx(np.max(np.abs(1 / (1 + li))), rel=1e-9)
