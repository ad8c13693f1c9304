"""The rollout's unicycle model of a differential plant (skid steer), and its yaw identification."""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np
import pytest
from support.skid_steer import SkidSteer, skid_vehicle

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers import rollout as R
from gaavoid_cosim.controllers.planner import PlannerConfig, PlannerDecision
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.signals import Bounds, ObstacleSet, RobotState

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)
H = 1.0 / 30.0
HALF = np.array([0.3, 0.3])
SKID = Kinematics("differential", track=0.5, source="declared")
COMMANDS = [(0.0, 2.0), (2.0, 0.0), (0.0, -2.0), (0.0, 0.0), (-1.0, 1.0), (1.5, 1.5)]


def _course_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.angle(np.exp(1j * (a - b)))).max())


# ----------------------------------------------------------------------------- yaw step
def _integrate_yaw(a, b, c, k, w, turn, brake, h, n=20000):
    """``w' = b turn - a w - (c + k brake) sgn(w)`` with a sticking zero, by small steps."""
    dt, psi = h / n, 0.0
    f, d = c + k * brake, b * turn
    for _ in range(n):
        if w == 0.0 and abs(d) <= f:
            continue
        s = math.copysign(1.0, w) if w != 0.0 else math.copysign(1.0, d)
        w_new = w + dt * (d - a * w - s * f)
        if w != 0.0 and w_new * w < 0.0 and abs(d) <= f:
            w_new = 0.0  # stops and sticks
        psi += 0.5 * dt * (w + w_new)
        w = w_new
    return w, psi


@pytest.mark.parametrize(
    ("w", "turn", "brake"),
    [
        (0.0, 1.0, 0.0),  # from rest
        (0.0, 0.1, 0.0),  # below the friction: stays at rest
        (1.0, 0.0, 0.0),  # coasting down
        (0.3, 0.0, 2.0),  # braked to a stop within the frame, then sticks
        (0.4, -2.0, 0.0),  # reversed: through zero and on the other way
        (-1.5, 0.5, 0.5),
    ],
)
def test_yaw_frame_is_the_solution_of_its_equation(w, turn, brake):
    """Sharp sign (``w_s = 0``), with sticking at zero."""
    a, b, c, k = 1.5, 2.5, 0.5, 2.5
    yc = (H, a, b, c, k, 0.0)
    w_end, dpsi = K.yaw_frame(yc, w, turn, brake)
    w_ref, psi_ref = _integrate_yaw(a, b, c, k, w, turn, brake, H)
    assert w_end == pytest.approx(w_ref, abs=1e-4)
    assert dpsi == pytest.approx(psi_ref, abs=1e-6)


def _integrate_smooth(a, b, c, k, ws, w, turn, brake, h, n=20000):
    """``w' = b turn - a w - (c + k brake) clip(w / ws, -1, 1)`` by small steps."""
    dt, psi = h / n, 0.0
    f, d = c + k * brake, b * turn
    for _ in range(n):
        w_new = w + dt * (d - a * w - f * max(-1.0, min(1.0, w / ws)))
        psi += 0.5 * dt * (w + w_new)
        w = w_new
    return w, psi


@pytest.mark.parametrize(
    ("w", "turn", "brake"),
    [(0.0, 1.0, 0.0), (0.0, 0.1, 0.0), (1.0, 0.0, 0.0), (0.3, 0.0, 2.0), (0.4, -2.0, 0.0),
     (-1.5, 0.5, 0.5), (0.05, 0.0, 0.0), (0.07, 0.3, 0.0)],
)  # fmt: skip
def test_smoothed_yaw_frame_is_the_solution_of_its_equation(w, turn, brake):
    """Friction linear below ``w_s`` = 0.07 rad/s: regions crossed within the frame."""
    a, b, c, k, ws = 1.5, 2.5, 0.5, 2.5, 0.07
    w_end, dpsi = K.yaw_frame((H, a, b, c, k, ws), w, turn, brake)
    w_ref, psi_ref = _integrate_smooth(a, b, c, k, ws, w, turn, brake, H)
    assert w_end == pytest.approx(w_ref, abs=1e-5)
    assert dpsi == pytest.approx(psi_ref, abs=1e-6)


# ----------------------------------------------------------------------------- model fields
def test_vehicle_model_takes_the_yaw_model_whole_or_not_at_all():
    base = skid_vehicle()
    assert R.VehicleModel(**base).has_yaw
    speed_only = {k: v for k, v in base.items() if not k.startswith("yaw_")}
    assert not R.VehicleModel(**speed_only).has_yaw
    with pytest.raises(ValueError, match=r"yaw model needs all of .*'yaw_brake'\] missing"):
        R.VehicleModel(**{**speed_only, "yaw_gain": 1.0, "yaw_decay": 1.0, "yaw_friction": 0.0})
    with pytest.raises(ValueError, match=r"VehicleModel.yaw_decay must be finite and > 0"):
        R.VehicleModel(**{**base, "yaw_decay": 0.0})
    with pytest.raises(ValueError, match=r"VehicleModel.yaw_friction must be finite and >= 0"):
        R.VehicleModel(**{**base, "yaw_friction": -0.1})
    with pytest.raises(ValueError, match=r"VehicleModel.yaw_smooth must be finite and >= 0"):
        R.VehicleModel(**{**base, "yaw_smooth": math.nan})
    # from parameters: the yaw names when all are there
    params = {"m": 50.0, "r_w": 0.1, "J_w": 0.0, "c_rr": 0.02, "g": 9.81, "b_v": 4.0}
    params |= {"w_max": 3.0, "tau_steer": 0.2}
    assert not R.VehicleModel.from_parameters(params).has_yaw
    yaw = {name: base[name] for name in R.YAW_PARAMETERS}
    assert R.VehicleModel.from_parameters(params | yaw).yaw_brake == base["yaw_brake"]


def test_only_a_differential_loop_with_a_yaw_model_is_a_unicycle():
    veh = R.VehicleModel(**skid_vehicle())
    uni = R.LoopModel(vehicle=veh, kinematics=SKID)
    static = R._static_params(uni, R.RolloutConfig(), PlannerConfig())
    assert static[K.RP_YB] == veh.yaw_gain and static[K.RP_YK] == veh.yaw_brake
    other = R._static_params(R.LoopModel(vehicle=veh), R.RolloutConfig(), PlannerConfig())
    assert math.isnan(other[K.RP_YB])  # all-wheel steer: the yaw model is not used


# ----------------------------------------------------------------------------- against the plant
@functools.cache
def _identified(**plant) -> R.VehicleModel:
    from gaavoid_cosim.experiments.identify import identify_plant

    return identify_plant(SkidSteer(**plant), declared=SKID).vehicle()


def _drive_skid(command, source="ga", k0=60, frames=30, vehicle=None, **plant):
    """The stack on the skid steer's equations: 2 m/s straight, then hold ``command`` for 1 s.

    ``vehicle``: the rollout's model; default the one identified on this plant.
    Returns the rollout's prediction (x, y, v, course per frame), the plant's own
    outputs over the same frames and the loop state the prediction started from.
    """
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig

    vehicle = vehicle if vehicle is not None else _identified(**plant)
    cfg = StackConfig.paper(planner_mode="rollout")
    cfg = dataclasses.replace(cfg, kinematics=SKID, vehicle=vehicle)
    ctrl = PaperController(cfg)
    ctrl.reset(0)
    skid = SkidSteer(**plant)
    out = skid.reset_pose(5.0, 3.0, math.pi / 2)
    real, problem, loop_state = [], None, None
    for k in range(k0 + frames):
        state = RobotState(*(out[n] for n in ("x", "y", "psi", "v", "course", "delta")))
        if k < k0:  # a slight weave that keeps the heading within the brake rule's 2 degrees
            v_plan, decision = np.array([0.02 * math.sin(k / 7.0), 2.0]), None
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
        out = skid.step(H, cmd.inputs)
        if k >= k0:
            real.append((out["x"], out["y"], out["v"], out["course"]))
    assert problem is not None and loop_state is not None
    pred = R.rollout(problem, np.array([command], float), brake=source == "brake", trajectory=True)
    assert pred.trajectory is not None
    return pred.trajectory[0], np.array(real), loop_state


@pytest.mark.parametrize("command", [(0.0, 2.0), (2.0, 0.0), (1.5, 1.5)])
def test_unicycle_is_the_plant_with_a_hard_sign_of_scrubbing(command):
    """rate_eps 1e-4 (the model's hard sign), 1 s from 2 m/s: measured 0.9 mm, 1.6 mrad.

    Only turns that end before the yaw rate comes back to zero: there the plant's
    near-discontinuous sign chatters under RK4 and is no reference.
    """
    exact = R.VehicleModel(**skid_vehicle())  # the equations' own numbers, a sharp sign
    pred, real, state = _drive_skid(command, vehicle=exact, rate_eps=1e-4)
    assert state.speed > 1.9
    assert np.hypot(*(pred[:, :2] - real[:, :2]).T).max() < 2e-3
    assert np.abs(pred[:, 2] - real[:, 2]).max() < 2e-3
    assert _course_error(pred[:, 3], real[:, 3]) < 3e-3


@pytest.mark.parametrize("command", COMMANDS)
def test_unicycle_predicts_the_skid_steer(command):
    """The shipped plant (scrubbing's sign smoothed, ``tanh(w / 0.05)``), its identified
    model (``w_s`` 0.072 rad/s), 1 s from 2 m/s: measured at most 1.6 mm, 1.9 mm/s, 3.5 mrad."""
    pred, real, state = _drive_skid(command)
    assert state.speed > 1.9
    assert np.hypot(*(pred[:, :2] - real[:, :2]).T).max() < 3e-3
    assert np.abs(pred[:, 2] - real[:, 2]).max() < 3e-3
    assert _course_error(pred[:, 3], real[:, 3]) < 5e-3


def test_a_sharp_sign_misses_the_smoothed_plant():
    """The same plant predicted with ``w_s = 0``: the 90 degree turn 27 mrad off, not 1."""
    sharp = dataclasses.replace(_identified(), yaw_smooth=0.0)
    pred, real, _ = _drive_skid((2.0, 0.0), vehicle=sharp)
    assert _course_error(pred[:, 3], real[:, 3]) > 1e-2
    pred, real, _ = _drive_skid((2.0, 0.0))
    assert _course_error(pred[:, 3], real[:, 3]) < 2e-3


def test_unicycle_emergency_brake():
    """Drive cut, brakes on, no torque difference: it stops along its heading."""
    pred, real, state = _drive_skid((0.0, 0.0), source="brake")
    assert state.speed > 1.9 and pred[-1, 2] == 0.0 and real[-1, 2] < 1e-2
    assert np.hypot(*(pred[:, :2] - real[:, :2]).T).max() < 2e-3
    assert np.abs(pred[:, 2] - real[:, 2]).max() < 3e-2  # the plant's tanh creep at the stop
    assert _course_error(pred[:, 3], real[:, 3]) < 1e-3


def test_the_unicycle_turns_where_the_old_model_slid():
    """Without a yaw model the heading loop is an all-wheel-steer servo: the course turns,
    the footprint does not, and the turn is not the plant's."""
    veh = skid_vehicle()
    paths = []
    for vehicle in (
        R.VehicleModel(**veh),
        R.VehicleModel(**{k: v for k, v in veh.items() if not k.startswith("yaw_")}),
    ):
        loop = R.LoopModel(vehicle=vehicle, kinematics=SKID)
        state = R.LoopState.at_rest(loop, speed=2.0, course=math.pi / 2, psi=math.pi / 2)
        prob = R.RolloutProblem.build(
            loop, R.RolloutConfig(), state, np.array([5.0, 5.0]), np.array([5.0, 19.0]),
            np.zeros(2), ObstacleSet.empty(), PLANE, HALF,
        )  # fmt: skip
        res = R.rollout(prob, np.array([[2.0, 0.0]]), trajectory=True)
        assert res.trajectory is not None
        paths.append(res.trajectory[0])
    assert np.hypot(*(paths[0][:, :2] - paths[1][:, :2]).T).max() > 0.05


# ----------------------------------------------------------------------------- identification
def test_identification_finds_the_yaw_model():
    from gaavoid_cosim.experiments.identify import identify_plant

    identity = identify_plant(SkidSteer(), declared=SKID)
    truth = skid_vehicle()
    assert identity.yaw is not None
    assert 0.05 < identity.yaw[4] < 0.1  # w_s of the plant's tanh(w / 0.05)
    sharp = identify_plant(SkidSteer(rate_eps=1e-4), declared=SKID)
    assert sharp.yaw is not None and sharp.yaw[4] < 5e-3
    for name, value in zip(R.YAW_PARAMETERS, identity.yaw[:4], strict=True):
        assert value == pytest.approx(truth[name], rel=2e-3), name
    vehicle = R.VehicleModel.from_parameters(identity.parameters())
    assert vehicle.has_yaw and vehicle.yaw_decay == pytest.approx(truth["yaw_decay"], rel=2e-3)
    record = identity.as_dict()
    assert record["yaw_gain"] == identity.yaw[0] and record["yaw_probe"] == 1.0


def test_a_heavier_body_raises_the_yaw_probe():
    """Ten times the yaw inertia: 1 N.m per wheel yaws too slowly to fit, the probe doubles."""
    from gaavoid_cosim.experiments.identify import identify_plant

    identity = identify_plant(SkidSteer(yaw_inertia=40.0), declared=SKID)
    assert identity.yaw is not None and identity.yaw_probe > 1.0
    truth = skid_vehicle(yaw_inertia=40.0)
    assert identity.yaw[0] == pytest.approx(truth["yaw_gain"], rel=1e-2)


def test_the_plant_model_record_carries_the_yaw_model():
    from gaavoid_cosim.experiments.identify import plant_model

    class Mapped(SkidSteer):
        mapping = type("M", (), {"kinematics": SKID, "torque_max": None, "wheel_radius": None})()

    model = plant_model(Mapped(), H)
    assert model.problems == () and model.vehicle_source == "identified"
    record = model.record()
    json.dumps(record, allow_nan=False)  # strict JSON: no servo clip is null, not infinity
    assert record["vehicle"]["servo_rate"] is None
    assert record["vehicle"]["yaw_gain"] == pytest.approx(2.5, rel=2e-3)
    assert record["identified"]["yaw_brake"] == pytest.approx(2.5, rel=2e-3)
