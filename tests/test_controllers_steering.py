"""Tests of the steering controller and its brake rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaavoid_cosim.controllers.steering import (
    SteeringConfig,
    SteeringController,
    wrap_angle,
)
from gaavoid_cosim.core.signals import RobotState


def state(course=0.0, v=2.0, psi=0.0, delta=None) -> RobotState:
    return RobotState(
        x=5.0, y=5.0, psi=psi, v=v, course=course, delta=course - psi if delta is None else delta
    )


def heading(angle: float, speed: float = 2.0) -> np.ndarray:
    return speed * np.array([math.cos(angle), math.sin(angle)])


@pytest.mark.parametrize(
    "field,value",
    [
        ("brake_threshold", -0.1),
        ("brake_gain", math.nan),
        ("brake_torque_max", math.inf),
        ("v_ref_min", -1.0),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        SteeringConfig(**{field: value})


def test_points_course_along_reference():
    ctl = SteeringController()
    cmd = ctl.step(0.0, heading(0.3), state(course=0.3))
    assert cmd.delta_cmd == pytest.approx(0.3)
    assert not cmd.braking and cmd.brake_torque_per_wheel == 0.0
    # yawing body: the command is relative to the body
    cmd = ctl.step(0.0, heading(0.3), state(course=0.25, psi=0.1))
    assert cmd.delta_cmd == pytest.approx(0.3 - 0.1)


def test_unwrapped_near_current_course_no_2pi_jumps():
    ctl = SteeringController()
    # course already wound up to 2 pi + 3.1; reference just across the +-pi cut
    course = 2 * math.pi + 3.1
    cmd = ctl.step(0.0, heading(-3.1), state(course=course))
    assert cmd.delta_cmd == pytest.approx(2 * math.pi + (2 * math.pi - 3.1))
    assert abs(cmd.delta_cmd - course) < math.pi
    # a reference rotating steadily through many turns gives a continuous command
    cmds, c = [], 0.0
    for k in range(400):
        ang = 0.05 * k
        cmd = ctl.step(k / 30, heading(ang), state(course=c))
        cmds.append(cmd.delta_cmd)
        c = cmd.delta_cmd  # course follows the steering (reference plant)
    assert np.abs(np.diff(cmds)).max() < 0.06
    assert cmds[-1] == pytest.approx(0.05 * 399)


def test_brake_rule_threshold_and_proportional_to_speed():
    cfg = SteeringConfig(brake_gain=1.5, brake_torque_max=4.0)
    ctl = SteeringController(cfg)
    small = ctl.step(0.0, heading(math.radians(1.9)), state(course=0.0, v=2.0))
    assert not small.braking and small.brake_torque_per_wheel == 0.0
    big = ctl.step(0.0, heading(math.radians(-2.1)), state(course=0.0, v=2.0))
    assert big.braking and big.brake_torque_per_wheel == pytest.approx(1.5 * 2.0)
    assert big.course_error == pytest.approx(math.radians(-2.1))
    capped = ctl.step(0.0, heading(1.0), state(course=0.0, v=3.5))
    assert capped.braking and capped.brake_torque_per_wheel == 4.0  # 1.5 * 3.5 > cap
    at_rest = ctl.step(0.0, heading(1.0), state(course=0.0, v=0.0))
    assert at_rest.braking and at_rest.brake_torque_per_wheel == 0.0
    loose = SteeringController(SteeringConfig(brake_threshold=math.radians(10)))
    assert not loose.step(0.0, heading(math.radians(5)), state(course=0.0)).braking


def test_zero_reference_holds_steering():
    ctl = SteeringController()
    first = ctl.step(0.0, np.zeros(2), state(course=0.2, delta=0.15))
    assert first.delta_cmd == 0.15 and not first.braking  # nothing commanded yet: hold actual
    ctl.step(0.0, heading(0.7), state(course=0.5))
    held = ctl.step(0.0, np.array([1e-4, -1e-4]), state(course=0.6, delta=0.6))
    assert held.delta_cmd == pytest.approx(0.7) and held.brake_torque_per_wheel == 0.0
    ctl.reset()
    assert ctl.step(0.0, np.zeros(2), state(delta=-0.3)).delta_cmd == -0.3


def test_rejects_bad_reference():
    with pytest.raises(ValueError, match="v_ref"):
        SteeringController().step(0.0, np.array([np.nan, 1.0]), state())


def test_wrap_angle():
    np.testing.assert_allclose(
        [wrap_angle(a) for a in (0.0, math.pi, -math.pi, 3 * math.pi / 2, -7.0)],
        [0.0, -math.pi, -math.pi, -math.pi / 2, -7.0 + 2 * math.pi],
    )


def test_last_delta_cmd_follows_the_commands() -> None:
    ctrl = SteeringController()
    assert ctrl.last_delta_cmd is None
    cmd = ctrl.step(0.0, np.array([0.0, 1.0]), state(course=math.pi / 2))
    assert ctrl.last_delta_cmd == cmd.delta_cmd
    ctrl.reset()
    assert ctrl.last_delta_cmd is None
