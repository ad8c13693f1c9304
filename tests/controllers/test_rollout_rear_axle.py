"""The rollout's model of a car whose drive moves the rear axle and whose servo is a lag."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from support.rear_axle_car import RearAxleCar, car_kinematics

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers import rollout as R
from gaavoid_cosim.controllers.planner import PlannerDecision
from gaavoid_cosim.core.signals import Bounds, ObstacleSet, RobotState
from gaavoid_cosim.experiments.identify import identify_plant

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)
H = 1.0 / 30.0
HALF = np.array([0.3, 0.3])
COMMANDS = [(0.0, 2.5), (2.5, 0.0), (0.0, -2.0), (-1.0, 1.0), (2.0, 2.0)]


def _servo(e0, tau, rate, lag=True, w_max=1.0):
    """One frame of the model's servo from the error ``e0`` (rad): the error after it."""
    pc = (H, 1.0, H, 0.0, 0.0, 1.0, w_max * tau, math.exp(-H / tau), w_max * H)
    pc += (float(lag), rate, tau)
    return e0 - K.plant_frame(pc, 0.0, 0.0, 0.0, e0)[2]


@pytest.mark.parametrize("e0", [0.5, -0.5, 0.05, 0.2, 1e-3])
@pytest.mark.parametrize("rate", [math.inf, 1.0])
def test_lag_servo_is_the_solution_of_its_equation(e0, rate):
    """``de/dt = -clip(e / tau, +-rate)``, integrated in small steps."""
    tau, n = 0.2, 20000
    e, dt = e0, H / n
    for _ in range(n):
        e -= dt * max(-rate, min(rate, e / tau))
    assert _servo(e0, tau, rate) == pytest.approx(e, abs=1e-6)


def test_vehicle_model_checks_the_servo_and_speed_point():
    base = R.VehicleModel.reference()
    with pytest.raises(ValueError, match=r"servo must be one of \('tanh', 'lag'\)"):
        dataclasses.replace(base, servo="rate")
    with pytest.raises(ValueError, match=r"servo_rate must be > 0 rad/s"):
        dataclasses.replace(base, servo="lag", servo_rate=0.0)
    with pytest.raises(ValueError, match=r"speed_point must be one of \('centre', 'rear_axle'\)"):
        dataclasses.replace(base, speed_point="front_axle")


def test_identification_finds_the_lag_and_the_rear_axle():
    identity = identify_plant(RearAxleCar(), declared=car_kinematics())
    assert identity.servo == "lag" and math.isinf(identity.servo_rate)
    assert identity.tau_steer == pytest.approx(0.15, rel=1e-3)
    assert identity.speed_point == "rear_axle"
    vehicle = identity.vehicle()
    assert (vehicle.servo, vehicle.speed_point) == ("lag", "rear_axle")
    record = identity.as_dict()
    assert record["servo"] == "lag" and record["servo_rate"] is None  # JSON: no infinity


def test_a_rate_clipped_lag_is_told_from_a_free_one():
    """The heavy robot's kind of servo: 0.2 s lag clipped at 60 deg/s."""

    class Clipped(RearAxleCar):
        def _rhs(self, s):
            out = list(super()._rhs(s))
            rate = math.radians(60.0)
            out[4] = max(-rate, min(rate, out[4]))
            return tuple(out)

    identity = identify_plant(Clipped(servo_lag=0.2), declared=car_kinematics())
    assert identity.servo == "lag"
    assert identity.servo_rate == pytest.approx(math.radians(60.0), rel=1e-3)


def _drive_car(command, vehicle, source="ga", k0=60, frames=30):
    """The stack on the rear-axle car: 2.5 m/s straight, then hold ``command`` for 1 s."""
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig

    cfg = StackConfig.paper(planner_mode="rollout")
    cfg = dataclasses.replace(cfg, kinematics=car_kinematics(), vehicle=vehicle)
    ctrl = PaperController(cfg)
    ctrl.reset(0)
    car = RearAxleCar()
    out = car.reset_pose(5.0, 3.0, math.pi / 2)
    real, problem, loop_state = [], None, None
    for k in range(k0 + frames):
        state = RobotState(*(out[n] for n in ("x", "y", "psi", "v", "course", "delta")))
        if k < k0:
            v_plan, decision = np.array([0.3 * math.sin(k / 7.0), 2.5]), None
        else:
            v_plan = np.asarray(command, dtype=float)
            decision = PlannerDecision(v_plan, 0.0, True, True, source, 0)
        if k == k0:
            loop_state = R.snapshot(ctrl.reference, ctrl.speed, ctrl.steering, state, None)
            problem = R.RolloutProblem.build(
                cfg.loop, cfg.rollout, loop_state, state.position, np.array([5.0, 19.0]),
                np.zeros(2), ObstacleSet.empty(), PLANE, HALF,
            )  # fmt: skip
        cmd = ctrl.follow(k * H, state, v_plan, None, decision=decision)
        out = car.step(H, cmd.inputs)
        if k >= k0:
            real.append((out["x"], out["y"], out["v"], out["course"]))
    assert problem is not None and loop_state is not None
    pred = R.rollout(problem, np.array([command], float), brake=source == "brake", trajectory=True)
    assert pred.trajectory is not None
    return pred.trajectory[0], np.array(real), loop_state


@pytest.fixture(scope="module")
def identified():
    return identify_plant(RearAxleCar(), declared=car_kinematics()).vehicle()


def _worst(pred, real):
    return (
        float(np.hypot(*(pred[:, :2] - real[:, :2]).T).max()),
        float(np.abs(pred[:, 2] - real[:, 2]).max()),
        float(np.abs(np.angle(np.exp(1j * (pred[:, 3] - real[:, 3])))).max()),
    )


@pytest.mark.parametrize("command", COMMANDS)
def test_rear_axle_car_is_predicted(identified, command):
    """1 s from 2 m/s with the identified model: straight and turns of up to 180 degrees.

    Measured at most 2.6 mm, 7.2 mm/s (straight on, from the weave), 1.6 mrad.
    """
    pred, real, state = _drive_car(command, identified)
    assert state.speed > 1.8
    pos, speed, course = _worst(pred, real)
    assert pos < 5e-3 and speed < 1e-2 and course < 3e-3


@pytest.mark.parametrize("source", ["ga", "brake"])
def test_rear_axle_car_stops_as_predicted(identified, source):
    """The soft stop and the emergency brake: measured 12 and 0.6 mm, 32 and 13 mm/s.

    What is left is the plant's smoothed sign of its losses near rest
    (``tanh(v / 0.05)``), which lets it creep on where the model stops.
    """
    pred, real, _ = _drive_car((0.0, 0.0), identified, source=source)
    pos, speed, course = _worst(pred, real)
    assert pos < 1.5e-2 and speed < 4e-2 and course < 3e-3


def test_the_speed_point_and_the_lag_are_what_made_it(identified):
    """The same turn predicted with the centre's speed and the tanh servo is worse."""
    old = dataclasses.replace(identified, servo="tanh", speed_point="centre")
    pred, real, _ = _drive_car((2.5, 0.0), identified)
    pred_old, _, _ = _drive_car((2.5, 0.0), old)
    new, before = _worst(pred, real), _worst(pred_old, real)
    assert before[0] > 3 * new[0] and before[1] > 3 * new[1]
