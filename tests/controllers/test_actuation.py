"""Tests of the rule that merges speed and steering commands into plant inputs."""

from __future__ import annotations

import pytest

from gaavoid_cosim.controllers.actuation import combine
from gaavoid_cosim.controllers.speed import SpeedCommand, SpeedConfig, SpeedController
from gaavoid_cosim.controllers.steering import SteeringCommand

DRIVE = SpeedCommand(
    drive_torque_per_wheel=3.0, brake_torque_per_wheel=0.0, u_total=12.0, saturated=False
)
BRAKE = SpeedCommand(
    drive_torque_per_wheel=0.0, brake_torque_per_wheel=2.0, u_total=-8.0, saturated=False
)
STRAIGHT = SteeringCommand(delta_cmd=0.4, brake_torque_per_wheel=0.0, braking=False)
TURN = SteeringCommand(delta_cmd=0.9, brake_torque_per_wheel=1.5, braking=True)


def test_drive_goes_to_all_wheels_when_not_turning():
    act = combine(DRIVE, STRAIGHT)
    assert (act.tau_fl, act.tau_fr, act.tau_rl, act.tau_rr) == (3.0, 3.0, 3.0, 3.0)
    assert act.tau_brake == 0.0 and act.delta_cmd == 0.4
    assert not act.drive_suppressed and act.u_applied == pytest.approx(DRIVE.u_total)
    assert set(act.as_dict()) == {"tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd"}


def test_steering_brake_suppresses_drive():
    act = combine(DRIVE, TURN)
    assert (act.tau_fl, act.tau_fr, act.tau_rl, act.tau_rr) == (0.0, 0.0, 0.0, 0.0)
    assert act.tau_brake == 1.5 and act.delta_cmd == 0.9
    assert act.drive_suppressed and act.u_applied == pytest.approx(-6.0)


def test_brake_is_the_larger_of_the_two():
    assert combine(BRAKE, TURN).tau_brake == 2.0
    assert not combine(BRAKE, TURN).drive_suppressed  # nothing to suppress
    assert combine(BRAKE, TURN).u_applied == pytest.approx(BRAKE.u_total)
    strong_turn = SteeringCommand(delta_cmd=0.0, brake_torque_per_wheel=5.0, braking=True)
    assert combine(BRAKE, strong_turn).tau_brake == 5.0
    assert combine(BRAKE, STRAIGHT).tau_brake == 2.0


def test_turn_at_rest_waits_for_the_wheels():
    rest_turn = SteeringCommand(delta_cmd=1.2, brake_torque_per_wheel=0.0, braking=True)
    act = combine(DRIVE, rest_turn)
    assert act.tau_fl == 0.0 and act.tau_brake == 0.0 and act.drive_suppressed


def test_speed_controller_does_not_wind_up_during_turn_suppression():
    """Loop: drive suppressed for 60 frames; reporting keeps the integrator still."""
    h = 1.0 / 30.0
    reported, silent = SpeedController(SpeedConfig()), SpeedController(SpeedConfig())
    for k in range(60):
        for ctl, report in ((reported, True), (silent, False)):
            cmd = ctl.step(k * h, 1.0, 0.9)  # 0.1 m/s short, unsaturated
            act = combine(cmd, TURN)
            if report:
                ctl.report_applied(act.u_applied)
    assert reported.integral == pytest.approx(0.0, abs=1e-12)
    assert silent.integral == pytest.approx(60 * h * 0.1)


def test_creeping_turn_keeps_the_drive_and_the_steering_brake():
    """The rule fires below the creep speed: brake as asked, but the drive is not cut."""
    creep = SteeringCommand(
        delta_cmd=0.6, brake_torque_per_wheel=0.3, braking=True, cuts_drive=False
    )
    act = combine(DRIVE, creep)
    assert (act.tau_fl, act.tau_fr, act.tau_rl, act.tau_rr) == (3.0, 3.0, 3.0, 3.0)
    assert act.tau_brake == 0.3 and not act.drive_suppressed
    assert act.u_applied == pytest.approx(4 * (3.0 - 0.3))
    assert TURN.cuts_drive is True and STRAIGHT.cuts_drive is False  # default: cut iff braking
