"""Tests of the steering controller and its brake rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.steering import (
    FRONT_STEER_CREEP,
    FRONT_STEER_MAX,
    SteeringConfig,
    SteeringController,
    pack_steering_config,
    wrap_angle,
)
from gaavoid_cosim.core.kinematics import Kinematics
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


# ----------------------------------------------------------------------------- options
STEER_35 = math.radians(35.0)


def car(steer_max=STEER_35, rear_axle=0.3):
    return Kinematics("front_steer", wheelbase=0.6, rear_axle=rear_axle, steer_max=steer_max)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("creep_speed", -0.1, "creep_speed must be >= 0"),
        ("creep_speed", math.nan, "creep_speed must be >= 0"),
        ("creep_speed", "slow", "creep_speed must be a number"),
        ("brake_trigger", "steering_rate", "brake_trigger must be one of course_error"),
        ("brake_gain", True, "brake_gain must be a number"),
    ],
)
def test_options_reject_bad_values(field, value, match):
    with pytest.raises(ValueError, match=match):
        SteeringConfig(**{field: value})


def test_creep_speed_by_kinematic_class():
    assert SteeringConfig().creep_for(Kinematics()) == 0.0
    assert SteeringConfig().creep_for(car()) == FRONT_STEER_CREEP == math.inf
    assert not SteeringController(kinematics=car()).step(0.0, heading(2.0), state(v=3.0)).cuts_drive
    assert SteeringConfig(creep_speed=0.2).creep_for(car()) == 0.2
    assert SteeringConfig(creep_speed=math.inf).creep_for(Kinematics()) == math.inf
    with pytest.raises(ValueError, match="kinematics must be a Kinematics"):
        SteeringController(kinematics="front_steer")  # type: ignore[arg-type]


@pytest.mark.parametrize("creep", [0.0, 0.5, math.inf])
def test_drive_cut_only_at_or_above_the_creep_speed(creep):
    ctl = SteeringController(SteeringConfig(creep_speed=creep))
    for v in (0.0, 0.3, 0.5, 2.0):
        cmd = ctl.step(0.0, heading(1.0), state(course=0.0, v=v))
        assert cmd.braking  # the rule fires at every speed
        assert cmd.cuts_drive == (v >= creep)
        assert cmd.brake_torque_per_wheel == pytest.approx(min(v, 10.0))


def test_default_options_are_todays_rule():
    """Default config: the same packed numbers for the old fields, cut whenever it fires."""
    packed = pack_steering_config(SteeringConfig())
    assert packed[K.ST_CREEP] == 0.0 and packed[K.ST_TRIG] == 0.0 and packed[K.ST_KIND] == 0.0
    ctl = SteeringController()
    cmd = ctl.step(0.0, heading(0.5), state(course=0.0, v=0.0))
    assert cmd.braking and cmd.cuts_drive and cmd.delta_cmd == 0.5


def test_reference_turn_trigger_reads_the_change_between_frames():
    ctl = SteeringController(SteeringConfig(brake_trigger="reference_turn"))
    first = ctl.step(0.0, heading(1.0), state(course=0.0))
    assert not first.braking  # no previous direction yet, although the course is far off
    steady = ctl.step(0.0, heading(1.0), state(course=0.0))
    assert not steady.braking and steady.course_error == pytest.approx(1.0)
    turned = ctl.step(0.0, heading(1.0 + math.radians(2.5)), state(course=0.9))
    assert turned.braking and turned.cuts_drive
    small = ctl.step(0.0, heading(1.0 + math.radians(4.0)), state(course=0.9))
    assert not small.braking  # 1.5 deg since the last frame
    ctl.step(0.0, np.zeros(2), state(course=0.9))  # no direction: the last one is kept
    assert ctl.last_reference == pytest.approx(tuple(heading(1.0 + math.radians(4.0))))
    assert ctl.step(0.0, heading(1.0 + math.radians(7.0)), state(course=0.9)).braking
    ctl.reset()
    assert math.isnan(ctl.last_reference[0])


def test_front_steer_law_points_the_course_through_the_side_slip():
    kin = car()
    ctl = SteeringController(kinematics=kin)
    beta_max = math.atan(0.5 * math.tan(math.radians(35.0)))
    for e in (0.05, -0.2, 0.99 * beta_max):
        cmd = ctl.step(0.0, heading(0.4 + e), state(course=0.4, psi=0.4, delta=0.0))
        assert kin.side_slip(cmd.delta_cmd) == pytest.approx(e, abs=1e-12)
        assert abs(cmd.delta_cmd) <= math.radians(35.0)
    for e in (1.01 * beta_max, 1.5, -3.0, 3.0):  # beyond the slip: full lock toward e
        cmd = ctl.step(0.0, heading(0.4 + e), state(course=0.4, psi=0.4, delta=0.0))
        assert cmd.delta_cmd == pytest.approx(math.copysign(math.radians(35.0), wrap_angle(e)))
    # the course error is counted from the course, the slip from the yaw
    cmd = ctl.step(0.0, heading(0.5), state(course=0.5, psi=0.4, delta=kin.steering_for_slip(0.1)))
    assert cmd.delta_cmd == pytest.approx(kin.steering_for_slip(0.1)) and not cmd.braking


def test_front_steer_limits():
    undeclared = SteeringController(kinematics=car(steer_max=None))
    cmd = undeclared.step(0.0, heading(2.0), state(course=0.0, psi=0.0, delta=0.0))
    assert cmd.delta_cmd == pytest.approx(FRONT_STEER_MAX)
    tight = SteeringController(kinematics=car(steer_max=math.radians(20)))
    assert tight.step(0.0, heading(-2.0), state(course=0.0)).delta_cmd == pytest.approx(
        -math.radians(20)
    )
    rear = SteeringController(kinematics=car(rear_axle=0.0))  # course = psi: steer by yaw error
    assert rear.step(0.0, heading(0.3), state(course=0.0, psi=0.0)).delta_cmd == pytest.approx(0.3)
    assert rear.step(0.0, heading(1.3), state(course=0.0, psi=0.0)).delta_cmd == pytest.approx(
        math.radians(35)
    )


def test_front_steer_course_converges_on_a_bicycle():
    """Closed loop on the bicycle's equations: a 90 deg turn from rest, driving through it."""
    kin = car()
    ctl = SteeringController(kinematics=kin)
    h, v, psi, delta, chi = 1.0 / 30.0, 0.0, 0.0, 0.0, 0.0
    target = math.pi / 2
    for k in range(150):
        cmd = ctl.step(k * h, heading(target), state(course=chi, psi=psi, v=v, delta=delta))
        delta += max(min(cmd.delta_cmd - delta, math.pi / 2 * h), -math.pi / 2 * h)
        v = 0.0 if cmd.cuts_drive else min(v + 0.1, 1.0)  # never cut: drives at 1 m/s
        psi += v * math.cos(kin.side_slip(delta)) * math.tan(delta) / 0.6 * h
        chi = psi + kin.side_slip(delta)
    assert abs(chi - target) < math.radians(2) and abs(psi - target) < math.radians(5)


def test_the_rollout_planner_never_cuts_the_drive_by_default():
    """StackConfig: creep_speed None becomes ROLLOUT_CREEP (inf) under the rollout planner only."""
    import dataclasses

    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.controllers.steering import ROLLOUT_CREEP

    paper = StackConfig.paper()
    assert paper.steering.creep_speed is None and paper.steering.creep_for(Kinematics()) == 0.0
    rollout = StackConfig.paper(planner_mode="rollout")
    assert rollout.steering.creep_speed == ROLLOUT_CREEP == math.inf
    assert rollout.loop.steering.creep_speed == math.inf  # the rollout predicts the same rule
    cut = dataclasses.replace(rollout, steering=SteeringConfig(creep_speed=0.0))
    assert cut.steering.creep_speed == 0.0  # what the caller set is kept
    ctl = SteeringController(rollout.steering)
    cmd = ctl.step(0.0, heading(1.0), state(course=0.0, v=0.0))
    assert cmd.braking and not cmd.cuts_drive
