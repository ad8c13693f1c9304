"""Physics of the reference plant, probed by direct CasADi integration (no FMU)."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

import plant_models
from plant_models.definition import PlantDefinition
from plant_models.reference import (
    INPUTS,
    OUTPUTS,
    STATES,
    ReferencePlantParams,
    build_reference_plant,
    make_integrator,
    terminal_speed,
)

DEG = math.pi / 180
CONTRACT_INPUTS = {
    "tau_fl": "N.m",
    "tau_fr": "N.m",
    "tau_rl": "N.m",
    "tau_rr": "N.m",
    "tau_brake": "N.m",
    "delta_cmd": "rad",
}
CONTRACT_OUTPUTS = {
    "x": "m",
    "y": "m",
    "psi": "rad",
    "v": "m/s",
    "course": "rad",
    "delta": "rad",
}


def _u(torque_per_wheel: float = 0.0, brake: float = 0.0, delta_cmd: float = 0.0) -> list[float]:
    return [torque_per_wheel] * 4 + [brake, delta_cmd]


def test_contract_names_and_units() -> None:
    assert {s.name: s.unit for s in INPUTS} == CONTRACT_INPUTS
    assert {s.name: s.unit for s in OUTPUTS} == CONTRACT_OUTPUTS
    assert [s.name for s in STATES] == ["x", "y", "v", "delta"]


def test_registry_builds_reference() -> None:
    plant = plant_models.get_plant("reference")
    assert isinstance(plant, PlantDefinition)
    assert plant.name == "reference"
    assert plant_models.PLANTS["reference"] is build_reference_plant
    with pytest.raises(ValueError, match="unknown plant 'nope'"):
        plant_models.get_plant("nope")


def test_params_defaults_and_effective_mass() -> None:
    p = ReferencePlantParams()
    assert p.m == 38.0
    assert p.m_eff == pytest.approx(40.0, rel=1e-12)
    assert p.w_max == pytest.approx(math.pi / 2)
    assert (p.x0, p.y0, p.v0, p.delta0) == (5.0, 1.0, 0.0, pytest.approx(math.pi / 2))
    specs = build_reference_plant().parameters
    assert [s.name for s in specs] == [f.name for f in dataclasses.fields(p)]
    assert {s.name for s in specs if s.fixed} == {"x0", "y0", "v0", "delta0"}
    assert all(s.description for s in specs)


@pytest.mark.parametrize(
    ("field", "value"),
    [("m", 0.0), ("r_w", -0.1), ("J_w", -1.0), ("tau_steer", 0.0), ("v_eps", math.nan)],
)
def test_params_reject_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"ReferencePlantParams.{field}"):
        ReferencePlantParams(**{field: value})


def test_ode_and_outputs_at_a_point() -> None:
    plant = build_reference_plant()
    p = plant.parameter_vector()
    x = [1.0, 2.0, 3.0, 0.4]
    u = [0.5, 0.6, 0.7, 0.8, 0.2, -0.1]
    xdot = np.asarray(plant.ode(x, u, p)).ravel()
    prm = ReferencePlantParams()
    s = math.tanh(3.0 / prm.v_eps)
    dv = (
        2.6 / prm.r_w - 4 * 0.2 / prm.r_w * s - prm.c_rr * prm.m * prm.g * s - prm.b_v * 3.0
    ) / prm.m_eff
    ddelta = prm.w_max * math.tanh((-0.1 - 0.4) / (prm.w_max * prm.tau_steer))
    np.testing.assert_allclose(xdot, [3 * math.cos(0.4), 3 * math.sin(0.4), dv, ddelta], rtol=1e-14)
    y = np.asarray(plant.out(x, u, p)).ravel()
    np.testing.assert_allclose(y, [1.0, 2.0, 0.0, 3.0, 0.4, 0.4], rtol=0, atol=0)


def test_course_follows_steering_with_body_yaw() -> None:
    plant = build_reference_plant()
    p = plant.parameter_vector({"psi0": 0.3})
    y = np.asarray(plant.out([0, 0, 1.0, 0.2], _u(), p)).ravel()
    assert y[2] == pytest.approx(0.3)  # psi
    assert y[4] == pytest.approx(0.5)  # course = psi + delta


def test_negative_brake_is_ignored() -> None:
    plant = build_reference_plant()
    p = plant.parameter_vector()
    x = [0, 0, 2.0, 0]
    with_neg = np.asarray(plant.ode(x, _u(brake=-5.0), p)).ravel()
    without = np.asarray(plant.ode(x, _u(), p)).ravel()
    np.testing.assert_array_equal(with_neg, without)


def _reach_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """First time the error falls below tol, linearly interpolated."""
    i = int(np.argmax(err < tol))
    assert err[i] < tol and i > 0
    return float(t[i - 1] + (err[i - 1] - tol) / (err[i - 1] - err[i]) * (t[i] - t[i - 1]))


def test_steering_0_to_90_deg_takes_one_second() -> None:
    prm = ReferencePlantParams(delta0=0.0)
    h = 1e-3
    step = make_integrator(h, prm)
    x = np.array(build_reference_plant(prm).start_state())
    t, delta = [0.0], [x[3]]
    for k in range(1, 1201):
        x = step(x, _u(delta_cmd=math.pi / 2))
        t.append(k * h)
        delta.append(x[3])
    t_arr, err = np.array(t), math.pi / 2 - np.array(delta)
    # 'Reached' = within 0.5 deg of the command (1/6 of the 3 deg a frame allows).
    t_reach = _reach_time(t_arr, err, 0.5 * DEG)
    assert abs(t_reach - 1.0) <= 1 / 30
    # Rate limit: never faster than w_max.
    assert np.max(np.diff(delta)) / h <= prm.w_max * (1 + 1e-9)
    # The tanh law has a closed-form reach time: (a/w) ln(sinh(e0/a) / sinh(e/a)), a = w tau.
    a = prm.w_max * prm.tau_steer
    for tol in (1.0 * DEG, 0.1 * DEG):
        predicted = a / prm.w_max * math.log(math.sinh((math.pi / 2) / a) / math.sinh(tol / a))
        assert _reach_time(t_arr, err, tol) == pytest.approx(predicted, abs=2e-4)


@pytest.mark.slow
def test_braking_from_3_mps_stops_without_reversing() -> None:
    prm = ReferencePlantParams(v0=3.0)
    brake = 5.0  # N.m per wheel
    h = 1e-3
    step = make_integrator(h, prm)
    x = np.array(build_reference_plant(prm).start_state())
    v = [x[2]]
    for _ in range(3000):
        x = step(x, _u(brake=brake))
        v.append(x[2])
    v_arr = np.array(v)
    assert v_arr.min() >= 0.0
    # While v >> v_eps the deceleration is (F0 + b_v v)/m_eff: closed-form stop time.
    f0 = 4 * brake / prm.r_w + prm.c_rr * prm.m * prm.g
    t_stop = prm.m_eff / prm.b_v * math.log((f0 + prm.b_v * 3.0) / f0)
    assert v_arr[round((t_stop - 0.05) / h)] > 0.1
    assert v_arr[round((t_stop + 0.1) / h)] < 1e-3
    assert v_arr[-1] < 1e-9


def test_brake_at_rest_keeps_robot_at_rest() -> None:
    step = make_integrator(1.0)
    x = step([0.0, 0.0, 0.0, 0.0], _u(brake=10.0))
    np.testing.assert_array_equal(x, [0.0, 0.0, 0.0, 0.0])


def test_constant_torque_reaches_terminal_speed() -> None:
    prm = ReferencePlantParams(v0=0.0)
    v_pred = terminal_speed(2.0, prm)
    assert v_pred == pytest.approx((20.0 - 0.015 * 38 * 9.81) / 4.0)
    assert 3.5 < v_pred < 3.7
    # The speed time constant is m_eff / b_v = 10 s: integrate 30 time constants.
    step = make_integrator(300.0, prm)
    x = step(
        build_reference_plant(prm).start_state(), _u(torque_per_wheel=0.5, delta_cmd=prm.delta0)
    )
    assert x[2] == pytest.approx(v_pred, rel=1e-8)
    # Halfway check of the first-order transient at t = m_eff / b_v.
    step = make_integrator(prm.m_eff / prm.b_v, prm)
    x = step(
        build_reference_plant(prm).start_state(), _u(torque_per_wheel=0.5, delta_cmd=prm.delta0)
    )
    assert x[2] == pytest.approx(v_pred * (1 - math.exp(-1)), rel=2e-3)


def test_turn_on_arc_of_radius_v_over_wmax() -> None:
    """At constant speed, a 90 deg turn at the rate limit sweeps an arc r = v / w_max."""
    v0 = 1.0
    # Torque that holds 1 m/s against rolling resistance and viscous loss.
    prm = ReferencePlantParams(v0=v0, delta0=0.0, x0=0.0, y0=0.0)
    hold = (prm.c_rr * prm.m * prm.g * math.tanh(v0 / prm.v_eps) + prm.b_v * v0) * prm.r_w / 4
    t_end = 1.1  # the turn takes 1 s at w_max; then 0.1 s straight along +y
    step = make_integrator(t_end, prm)
    x = step(build_reference_plant(prm).start_state(), _u(hold, delta_cmd=math.pi / 2))
    r = v0 / prm.w_max
    assert x[2] == pytest.approx(v0, rel=1e-9)
    assert x[3] == pytest.approx(math.pi / 2, abs=0.01 * DEG)
    # A pure arc ends at (r, r); the servo tail (tau_steer) shifts it by < 1 mm.
    assert x[0] == pytest.approx(r, abs=1e-3)
    assert x[1] == pytest.approx(r + v0 * (t_end - 1.0), abs=1e-3)


def test_integrator_validates_arguments() -> None:
    with pytest.raises(ValueError, match="h must be finite and > 0"):
        make_integrator(0.0)
    step = make_integrator(0.1)
    with pytest.raises(ValueError, match="state has 3 entries"):
        step([0, 0, 0], _u())
    with pytest.raises(ValueError, match="unknown parameters"):
        make_integrator(0.1, {"mass": 3.0})


def test_integrator_parameter_overrides() -> None:
    heavy = make_integrator(1.0, {"m": 76.0})
    light = make_integrator(1.0, ReferencePlantParams())
    x0 = [0, 0, 0, 0]
    assert heavy(x0, _u(0.5))[2] < light(x0, _u(0.5))[2]
    assert heavy.parameters[0] == 76.0


def test_outputs_helper_matches_out_function() -> None:
    step = make_integrator(0.1)
    y = step.outputs([1, 2, 3, 0.5], _u())
    np.testing.assert_array_equal(y, [1, 2, 0.0, 3, 0.5, 0.5])
    assert isinstance(step.function, ca.Function)
