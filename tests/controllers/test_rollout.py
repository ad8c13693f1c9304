"""Tests of the dynamics-aware rollout mode (gaavoid_cosim.controllers.rollout)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaavoid_cosim.controllers import rollout as R
from gaavoid_cosim.controllers.planner import (
    GAPlanner,
    PlannerConfig,
    PlannerDecision,
    PlannerInputs,
    perceive,
    planner_modes,
)
from gaavoid_cosim.controllers.reference import ReferenceConfig, ReferenceFilter
from gaavoid_cosim.core.signals import Bounds, ObstacleSet
from gaavoid_cosim.world import World, load_scenario

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)
H = 1.0 / 30.0
HALF = np.array([0.4, 0.4])


def obstacles(pos, vel, rad) -> ObstacleSet:
    return ObstacleSet(
        np.asarray(pos, dtype=float).reshape(-1, 2),
        np.asarray(vel, dtype=float).reshape(-1, 2),
        np.asarray(rad, dtype=float).reshape(-1),
    )


def inputs(position=(5.0, 5.0), goal=(5.0, 19.0), obs=None, velocity=(0.0, 0.0), **kw):
    return PlannerInputs(
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity, dtype=float),
        goal=np.asarray(goal, dtype=float),
        obstacles=obs if obs is not None else ObstacleSet.empty(),
        bounds=kw.pop("bounds", PLANE),
        goal_half=kw.pop("goal_half", np.array([0.5, 0.5])),
        **kw,
    )


def problem(state=None, position=(5.0, 5.0), obs=None, settings=None, goal=(5.0, 19.0)):
    loop = R.LoopModel()
    settings = settings or R.RolloutConfig()
    state = state or R.LoopState.at_rest(loop, speed=1.0, course=math.pi / 2)
    return R.RolloutProblem.build(
        loop,
        settings,
        state,
        np.asarray(position, dtype=float),
        np.asarray(goal, dtype=float),
        np.array([0.5, 0.5]),
        obs if obs is not None else ObstacleSet.empty(),
        PLANE,
        HALF,
    )


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "cls,field,value",
    [
        (R.RolloutConfig, "horizon", 0),
        (R.RolloutConfig, "horizon", 2.5),
        (R.RolloutConfig, "tail", -1),
        (R.RolloutConfig, "tail_step", 0),
        (R.RolloutConfig, "margin", -0.1),
        (R.RolloutConfig, "margin_per_speed", math.nan),
        (R.RolloutConfig, "wall_margin", -1.0),
        (R.RolloutConfig, "margin_shrink", -1.0),
        (R.RolloutConfig, "slack_cap", 0.0),
        (R.RolloutConfig, "clearance_weight", -0.5),
        (R.RolloutConfig, "goal_margin", -0.1),
        (R.RolloutConfig, "resume_after", 30),
        (R.RolloutConfig, "resume_after", -1),
        (R.VehicleModel, "m_eff", 0.0),
        (R.VehicleModel, "b_v", 0.0),
        (R.VehicleModel, "rolling_force", -1.0),
        (R.VehicleModel, "w_max", math.inf),
        (R.LoopModel, "brake_torque", 0.0),
    ],
)
def test_configs_reject_bad_values(cls, field, value):
    with pytest.raises(ValueError, match=field):
        if cls is R.VehicleModel:
            dataclasses.replace(R.VehicleModel.reference(), **{field: value})
        else:
            cls(**{field: value})


def test_vehicle_model_comes_from_the_plant(reference_fmu):
    """The rollout's plant model is the FMU's own parameters, not a copy of them."""
    from gaavoid_cosim.fmi.plant import read_model_description

    md = read_model_description(reference_fmu)
    fmu = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert R.VehicleModel.from_parameters(fmu) == R.VehicleModel.reference()
    veh = R.VehicleModel.reference()
    assert veh.m_eff == fmu["m"] + 4 * fmu["J_w"] / fmu["r_w"] ** 2
    assert veh.rolling_force == fmu["c_rr"] * fmu["m"] * fmu["g"]
    # another plant's values reach the model
    heavier = R.VehicleModel.from_parameters({**fmu, "m": 60.0})
    assert heavier.m_eff == 60.0 + 4 * fmu["J_w"] / fmu["r_w"] ** 2
    with pytest.raises(ValueError, match="tau_steer"):
        R.VehicleModel.from_parameters({k: v for k, v in fmu.items() if k != "tau_steer"})


def test_mode_is_registered_and_selectable():
    assert "rollout" in planner_modes()
    planner = GAPlanner(PlannerConfig(mode="rollout"))
    assert isinstance(planner.evaluator, R.RolloutEvaluator)
    assert planner.evaluator.needs_loop_state


# ----------------------------------------------------------------------------- pieces
@pytest.mark.parametrize("count", [0, 3, 10])
def test_reference_coefficients_repeat_the_filter(count):
    rng = np.random.default_rng(count)
    period, frames = 10, 25
    filt = ReferenceFilter(ReferenceConfig(period=period))
    for v in rng.uniform(-3, 3, (count, 2)):
        filt.step(0.0, v)
    buffer = filt.history
    a, bm = R.reference_coefficients(period, count, frames)
    c = np.array([1.3, -0.4])
    for j in range(frames):
        np.testing.assert_allclose(filt.step(0.0, c), a[j] * c + bm[j] @ buffer, atol=1e-12)


@pytest.mark.parametrize("count,switch", [(0, 5), (4, 10), (10, 1)])
def test_sequence_coefficients_repeat_the_filter(count, switch):
    rng = np.random.default_rng(count + switch)
    period, frames = 10, 25
    filt = ReferenceFilter(ReferenceConfig(period=period))
    for v in rng.uniform(-3, 3, (count, 2)):
        filt.step(0.0, v)
    buffer = filt.history
    a, bm = R.reference_coefficients(period, count, frames)
    seq = R.sequence_coefficients(period, count, frames, switch)
    c, c2 = np.array([1.3, -0.4]), np.array([-2.0, 0.7])
    for j in range(frames):
        out = filt.step(0.0, c if j < switch else c2)
        want = (a[j] - seq[j]) * c + seq[j] * c2 + bm[j] @ buffer
        np.testing.assert_allclose(out, want, atol=1e-12)
    assert (seq[:switch] == 0).all() and seq[-1] == pytest.approx(a[-1])


def test_obstacle_prediction_is_the_world_motion():
    world = World(load_scenario("paper"), seed=4)
    obs = world.obstacles()
    frames = 90  # 3 s: several obstacles bounce off a wall
    pred = R.predict_obstacles(obs, world.bounds, H, frames)
    for j in range(frames):
        world.step(H)
        np.testing.assert_allclose(pred[j], world.obstacles().positions, atol=1e-9)


def _random_problem(rng, n_max=14):
    n = int(rng.integers(0, n_max))
    obs = obstacles(
        rng.uniform([0, 0], [10, 20], (n, 2)),
        rng.uniform(-2, 2, (n, 2)),
        rng.uniform(0.1, 0.3, n),
    )
    loop = R.LoopModel()
    state = dataclasses.replace(
        R.LoopState.at_rest(loop, speed=rng.uniform(0, 3.5), course=rng.uniform(-4, 4)),
        ref_buffer=rng.uniform(-3, 3, (10, 2)),
        ref_count=int(rng.integers(0, 11)),
        integral=rng.uniform(-1, 1),
        deriv=rng.uniform(-2, 2),
        e_prev=rng.uniform(-1, 1),
        r_prev=rng.uniform(0, 3.5),
        sat_prev=bool(rng.integers(0, 2)),
        phi_prev=tuple(rng.uniform(-1, 1, 3)),
        last_delta_cmd=rng.uniform(-4, 4),
    )
    return loop, state, problem(state, rng.uniform([1, 1], [9, 19]), obs)


@pytest.mark.parametrize("adaptive,resume", [(False, 0), (True, 0), (False, 12)])
def test_rollout_repeats_the_controllers(adaptive, resume):
    """The rollout's closed loop is the controller classes stepped on the same plant model.

    The controllers below are the ones the stack runs; the plant is the
    rollout's own closed-form frame.  Speed, course and position agree to
    1e-12 over the horizon, for random controller states and candidates,
    held or (``resume``) as a command sequence that turns to the goal.
    """
    from gaavoid_cosim.controllers import kernels as K
    from gaavoid_cosim.controllers.actuation import combine
    from gaavoid_cosim.controllers.speed import SpeedConfig, SpeedController
    from gaavoid_cosim.controllers.steering import SteeringController
    from gaavoid_cosim.core.signals import RobotState

    rng = np.random.default_rng(11 + adaptive)
    speed_cfg = dataclasses.replace(SpeedConfig(), adaptive=adaptive)
    for trial in range(8):
        _, state, _ = _random_problem(rng)
        loop = R.LoopModel(speed=speed_cfg)
        state = dataclasses.replace(state, gains=(20.0, 0.8, 8.0), sensitivity=8e-3)
        goal = np.array([5.0, 19.0])
        prob = R.RolloutProblem.build(
            loop, R.RolloutConfig(resume_after=resume), state, np.array([5.0, 10.0]), goal,
            np.zeros(2), ObstacleSet.empty(), Bounds(-1e3, 1e3, -1e3, 1e3), HALF,
        )  # fmt: skip
        c = rng.uniform(-3.0, 3.0, 2)
        pred = R.rollout(prob, c[None], trajectory=True, sequence=resume > 0).trajectory[0]
        # the controllers, set to the snapshot's state
        filt = ReferenceFilter(loop.reference)
        for v in state.ref_buffer[: state.ref_count][::-1]:
            filt.step(0.0, v)
        spd = SpeedController(speed_cfg)
        spd._ps[:] = state.pid_vector()
        steer = SteeringController(loop.steering)
        steer._last_delta_cmd = state.last_delta_cmd
        pc = K.plant_constants(prob.params)
        x, y, v, chi = 5.0, 10.0, state.speed, state.course
        command = c
        for j in range(prob.horizon):
            if resume and j == resume:  # the plan turns to the goal, at v_max
                command = 3.5 * (goal - (x, y)) / math.hypot(*(goal - (x, y)))
            rs = RobotState(x, y, 0.0, v, chi, chi)
            v_ref = filt.step(0.0, command)
            act = combine(spd.step(0.0, v_ref, v, state.sensitivity), steer.step(0.0, v_ref, rs))
            spd.report_applied(act.u_applied)
            v, dist, turn = K.plant_frame(pc, v, act.tau_fl, act.tau_brake, act.delta_cmd - chi)
            x += dist * math.cos(chi + 0.5 * turn)
            y += dist * math.sin(chi + 0.5 * turn)
            chi += turn
            np.testing.assert_allclose(
                pred[j], [x, y, v, chi], rtol=0, atol=1e-12, err_msg=f"trial {trial} frame {j}"
            )


def test_early_stop_keeps_the_first_violation():
    rng = np.random.default_rng(7)
    for _ in range(6):
        _, _, prob = _random_problem(rng)
        cand = rng.uniform(-2.5, 2.5, (20, 2))
        cand[0] = 0.0
        for brake in (False, True):
            whole = R.rollout(prob, cand, brake=brake, full=True)
            part = R.rollout(prob, cand, brake=brake, full=False)
            np.testing.assert_array_equal(part["first_violation"], whole["first_violation"])
            feasible = whole["first_violation"] > prob.frames
            np.testing.assert_array_equal(part.table[feasible], whole.table[feasible])


def test_goal_margin_keeps_judging_a_path_that_grazes_the_box():
    # a path along x = 5.45: inside the 1 m goal box (|x - 5| <= 0.5), 5 cm from its edge
    straight = np.array([[0.0, 3.0]])
    loose = problem(position=(5.45, 17.5))
    assert R.rollout(loose, straight)["reached"][0] <= loose.frames
    settings = R.RolloutConfig(goal_margin=0.1)
    tight = problem(position=(5.45, 17.5), settings=settings)
    assert R.rollout(tight, straight)["reached"][0] > tight.frames  # not arrived: judged on
    assert R.rollout(problem(position=(5.0, 17.5), settings=settings), straight)["reached"][0] <= (
        tight.frames
    )


def test_rollout_stops_at_the_goal_box():
    prob = problem(position=(5.0, 17.5))
    res = R.rollout(prob, np.array([[0.0, 3.0], [3.0, 0.0]]))
    reached = res["reached"]
    assert reached[0] <= prob.frames and reached[1] > prob.frames
    assert res["frames_used"][0] == reached[0]
    assert abs(res["y_end"][0] - 19.0) <= 0.5


def test_speed_dependent_margin_makes_close_passes_infeasible():
    # an obstacle parked 0.1 m beside the straight path of a fast robot
    obs = obstacles([5.0 + 0.4 + 0.25 + 0.1, 8.0], [0.0, 0.0], [0.25])
    state = R.LoopState.at_rest(R.LoopModel(), speed=3.0, course=math.pi / 2)
    straight = np.array([[0.0, 3.0]])
    loose = problem(state, obs=obs, settings=R.RolloutConfig(margin=0.05, margin_per_speed=0.0))
    tight = problem(state, obs=obs, settings=R.RolloutConfig(margin=0.05, margin_per_speed=0.05))
    assert R.rollout(loose, straight)["first_violation"][0] > loose.frames
    assert R.rollout(tight, straight)["first_violation"][0] <= tight.frames


def test_margin_never_asks_more_than_the_clearance_now():
    # robot at rest 0.03 m from a parked obstacle (closer than any margin): a path
    # that does not come closer stays feasible; one that drives into it is not
    obs = obstacles([5.0 + 0.4 + 0.25 + 0.03, 5.0], [0.0, 0.0], [0.25])
    state = R.LoopState.at_rest(R.LoopModel(), speed=0.0, course=0.35)
    prob = problem(state, obs=obs)
    res = R.rollout(prob, np.array([[-2.0, 0.0], [2.0, 0.0]]))
    assert res["first_violation"][0] > prob.frames  # away: feasible
    assert res["first_contact"][1] <= prob.frames  # into it: contact


# ----------------------------------------------------------------------------- the plant
class _Script:
    """A planner that follows a script; its decisions carry the given source."""

    def __init__(self, warmup, command, source, k0):
        self.warmup, self.command, self.source, self.k0 = warmup, command, source, k0
        self.k, self.saved, self.last_decision = 0, None, None

    def reset(self, seed=None):
        self.k = 0

    def step(self, t, inp):
        before = self.k < self.k0
        v = np.asarray(self.warmup(self.k) if before else self.command, dtype=float)
        src = "ga" if before else self.source
        if self.k == self.k0:
            self.saved = inp
        self.k += 1
        self.last_decision = PlannerDecision(v, 0.0, True, src != "ga", src, 0)
        return v


def _drive(reference_fmu: Path, command, source="ga", k0=40, frames=30):
    """Warm up for k0 frames, then hold ``command``; return the prediction and the plant's log."""
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.experiments.cosim import simulate
    from gaavoid_cosim.experiments.runner import open_plant

    cfg = StackConfig.paper(planner_mode="rollout")
    ctrl = PaperController(cfg)
    script = _Script(lambda k: (0.3 * math.sin(k / 7.0), 3.0), command, source, k0)
    ctrl.planner = script
    scenario = load_scenario("paper")
    result = simulate(
        open_plant(reference_fmu),
        ctrl,
        scenario,
        0,
        duration=(k0 + frames + 1) * H,
        stop_at_goal=False,
    )
    inp = script.saved
    prob = R.RolloutProblem.build(
        cfg.loop, cfg.rollout, inp.loop, inp.position, inp.goal, np.zeros(2),
        ObstacleSet.empty(), inp.bounds, HALF,
    )  # fmt: skip
    pred = R.rollout(prob, np.array([command], float), brake=source == "brake", trajectory=True)
    log = result.log
    sl = slice(k0 + 1, k0 + 1 + frames)
    real = np.column_stack([log["x"][sl], log["y"][sl], log["v"][sl], log["course"][sl]])
    return pred.trajectory[0], real, inp


@pytest.mark.parametrize(
    "command", [(0.0, 3.0), (3.0, 0.0), (0.0, -2.0), (0.0, 0.0), (-1.0, 1.0), (2.5, 2.5)]
)
def test_rollout_agrees_with_the_cosimulated_plant(reference_fmu, command):
    """Tolerance over 1 s: 5 mm in position, 0.01 m/s in speed, 2 mrad in course."""
    pred, real, _ = _drive(reference_fmu, command)
    assert np.hypot(*(pred[:, :2] - real[:, :2]).T).max() < 5e-3
    assert np.abs(pred[:, 2] - real[:, 2]).max() < 1e-2
    assert np.abs(pred[:, 3] - real[:, 3]).max() < 2e-3


def test_emergency_brake_stops_within_the_predicted_distance(reference_fmu):
    pred, real, inp = _drive(reference_fmu, (0.0, 0.0), source="brake")
    assert inp.loop.speed > 2.5  # braking from speed
    assert real[-1, 2] < 1e-2 and pred[-1, 2] == 0.0  # stopped within the horizon
    predicted = math.hypot(*(pred[-1, :2] - inp.position))
    actual = math.hypot(*(real[-1, :2] - inp.position))
    assert actual <= predicted + 5e-3
    assert abs(actual - predicted) < 5e-3
    np.testing.assert_allclose(real[:, 3], inp.loop.course, atol=1e-6)  # course held


# ----------------------------------------------------------------------------- decisions
def test_free_space_heads_to_goal_fast():
    pl = GAPlanner(PlannerConfig(mode="rollout"), seed=0)
    v = pl.step(0.0, inputs(position=(5.0, 3.0), velocity=(0.0, 2.0)))
    d = pl.last_decision
    assert d.source == "ga" and d.feasible
    assert v[1] > 3.0 and abs(v[0]) < 0.5


class _OneObstacle:
    """A world with one obstacle on a straight line, for the stack (no spawning, no bounce)."""

    def __init__(self, scenario, position, velocity, radius=0.25):
        self.scenario, self.bounds = scenario, scenario.bounds
        self.p, self.v, self.r = np.asarray(position, float), np.asarray(velocity, float), radius

    def perceive(self, position):
        return obstacles(self.p, self.v, [self.r])

    def step(self, h):
        self.p = self.p + h * self.v


@pytest.mark.parametrize("offset", [0.0, 0.3])
def test_avoids_an_oncoming_obstacle_through_the_plant(reference_fmu, offset):
    """The stack in rollout mode, on the FMU, passes a head-on 2 m/s obstacle without contact."""
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.core.signals import RobotState
    from gaavoid_cosim.experiments.runner import open_plant
    from gaavoid_cosim.world.geometry import footprint_disk_distance

    scenario = load_scenario("paper")
    plant = open_plant(reference_fmu)
    ctrl = PaperController(StackConfig.paper(planner_mode="rollout"))
    ctrl.reset(0)
    world = _OneObstacle(scenario, (5.0 + offset, 12.0), (0.0, -2.0))
    out = plant.reset({"x0": 5.0, "y0": 2.0, "delta0": math.pi / 2})
    gaps = []
    for k in range(150):
        state = RobotState(out["x"], out["y"], out["psi"], out["v"], out["course"], out["delta"])
        cmd = ctrl.step(k * H, state, world, plant.speed_sensitivity(H))
        out = plant.step(H, cmd.inputs)
        world.step(H)
        gaps.append(
            footprint_disk_distance(out["x"], out["y"], out["psi"], HALF, world.p[None], [0.25])[0]
        )
    assert min(gaps) > 0.0
    assert out["y"] > 12.0  # passed the obstacle, went on toward the goal


def test_brake_fallback_when_nothing_else_is_clear():
    """A row of parked obstacles 0.6 m ahead of a robot at 3 m/s with a settled reference.

    Steering cannot pass (the gaps are narrower than the robot, the turning
    radius is 1.9 m) and a soft stop through the reference filter is too long;
    the emergency brake stops in time, and its stopping path is checked.
    """
    row = np.column_stack([np.linspace(0.3, 9.7, 17), np.full(17, 8.0)])
    obs = obstacles(row, np.zeros((17, 2)), np.full(17, 0.25))
    loop = R.LoopModel()
    state = dataclasses.replace(
        R.LoopState.at_rest(loop, speed=3.0, course=math.pi / 2),
        ref_buffer=np.tile([0.0, 3.0], (10, 1)),
        ref_count=10,
        r_prev=3.0,
        sat_prev=False,
    )
    y = 8.0 - 0.25 - 0.4 - 0.6
    scene = inputs(position=(5.0, y), velocity=(0.0, 3.0), obs=obs, loop=state, previous=(0, 3))
    pl = GAPlanner(PlannerConfig(mode="rollout"), seed=0)
    v = pl.step(0.0, scene)
    d = pl.last_decision
    assert d.source == "brake" and d.feasible and d.fallback_used
    np.testing.assert_array_equal(v, [0.0, 0.0])
    prob = pl.evaluator.bind(scene).problem
    brake = R.rollout(prob, np.zeros((1, 2)), brake=True)
    soft = R.rollout(prob, np.zeros((1, 2)))
    assert brake["first_violation"][0] > prob.frames  # the stopping path is clear
    assert soft["first_contact"][0] <= prob.frames  # the filtered stop is not


def test_unavoidable_contact_is_reported():
    # an obstacle overlapping the robot and staying on it: contact now, whatever it does
    obs = obstacles([5.0, 5.0], [0.0, 0.0], [0.3])
    pl = GAPlanner(PlannerConfig(mode="rollout"), seed=0)
    v = pl.step(0.0, inputs(obs=obs))
    d = pl.last_decision
    assert not d.feasible and d.fallback_used and d.source in ("brake", "longest_ttc")
    assert math.isfinite(d.predicted_contact) and d.predicted_contact <= 2 * H
    assert np.isfinite(v).all()


def test_same_seed_same_decisions():
    rng = np.random.default_rng(3)
    scenes = [
        inputs(
            obs=obstacles(
                rng.uniform(2, 8, (10, 2)), rng.uniform(-2, 2, (10, 2)), np.full(10, 0.25)
            ),
            velocity=rng.uniform(-1, 1, 2),
        )
        for _ in range(6)
    ]
    a, b = (
        GAPlanner(PlannerConfig(mode="rollout"), seed=5),
        GAPlanner(PlannerConfig(mode="rollout"), seed=5),
    )
    np.testing.assert_array_equal([a.step(0, s) for s in scenes], [b.step(0, s) for s in scenes])


# ----------------------------------------------------------------------------- properties
speed = st.floats(-4.0, 4.0, allow_nan=False)


@st.composite
def scene(draw):
    px, py = draw(st.floats(0.2, 9.8)), draw(st.floats(0.2, 19.8))
    pos = np.array([px, py])
    n = draw(st.integers(0, 20))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    near = draw(st.integers(0, n))
    op = np.vstack(
        [pos + rng.uniform(-1.5, 1.5, (near, 2)), rng.uniform([0, 0], [10, 20], (n - near, 2))]
    )
    ov = rng.uniform(-2.0, 2.0, (n, 2))
    orad = rng.uniform(0.0, 0.4, n)
    loop = R.LoopModel()
    state = R.LoopState.at_rest(
        loop, speed=draw(st.floats(0.0, 3.5)), course=draw(st.floats(-math.pi, math.pi))
    )
    prev = draw(st.sampled_from([None, (0.0, 0.0), (draw(speed), draw(speed))]))
    return inputs(
        position=pos,
        velocity=state.speed * np.array([math.cos(state.course), math.sin(state.course)]),
        goal=(draw(st.floats(0, 10)), draw(st.floats(0, 20))),
        obs=obstacles(op, ov, orad),
        previous=None if prev is None else np.array(prev),
        loop=state,
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=scene(), seed=st.integers(0, 1000), resume=st.sampled_from([0, 0, 10]))
def test_property_bounded_and_consistent(scene, seed, resume):
    cfg = PlannerConfig(mode="rollout", population=12, generations=3)
    evaluator = R.RolloutEvaluator(cfg, settings=R.RolloutConfig(resume_after=resume))
    pl = GAPlanner(cfg, seed=seed, evaluator=evaluator)
    v = pl.step(0.0, scene)
    assert v.shape == (2,) and np.isfinite(v).all()
    assert math.hypot(v[0], v[1]) <= cfg.v_max
    d = pl.last_decision
    np.testing.assert_array_equal(d.velocity, v)
    # a separate rollout of the choice over the whole horizon (not the search's
    # early-stopped one), on the obstacles the planner perceived
    seen = dataclasses.replace(
        scene, obstacles=perceive(scene.position, scene.obstacles, cfg.sensing_range)
    )
    prob = pl.evaluator.bind(seen).problem
    if d.source in ("ga", "fan"):
        assert d.feasible and not math.isfinite(d.predicted_contact)
        held = R.rollout(prob, v[None])["first_violation"][0]
        plan = R.rollout(prob, v[None], sequence=True)["first_violation"][0] if resume else 0
        assert max(held, plan) > prob.frames  # one of its plans is feasible
    elif d.source == "brake" and d.feasible:
        res = R.rollout(prob, np.zeros((1, 2)), brake=True)
        assert res["first_violation"][0] > prob.frames
        np.testing.assert_array_equal(v, [0.0, 0.0])
    else:
        assert not d.feasible and d.fallback_used and d.source in ("brake", "longest_ttc")


# ----------------------------------------------------------------------------- front steer
def _car():
    from gaavoid_cosim.core.kinematics import Kinematics

    return Kinematics("front_steer", wheelbase=0.6, rear_axle=0.3, steer_max=math.radians(35))


def _drive_bicycle(command, source="ga", k0=40, frames=30):
    """The stack on a car (CasADi bicycle, integrated directly): warm up, then hold ``command``.

    Returns the rollout's prediction (x, y, v, course per frame), the bicycle's
    own states over the same frames and the loop state the prediction started from.
    """
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.core.signals import RobotState
    from plant_models.bicycle import BicyclePlantParams, make_integrator

    cfg = dataclasses.replace(StackConfig.paper(planner_mode="rollout"), kinematics=_car())
    ctrl = PaperController(cfg)
    bike = make_integrator(H, BicyclePlantParams())
    x = np.array([5.0, 3.0, math.pi / 2, 0.0, 0.0])  # x, y, psi, v, delta

    def measured(x):
        beta = math.atan(0.5 * math.tan(x[4]))
        return RobotState(x[0], x[1], x[2], x[3], x[2] + beta, x[4])

    names = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
    real, problem, loop_state = [], None, None
    for k in range(k0 + frames):
        state = measured(x)
        if k < k0:
            v_plan, decision = np.array([0.6 * math.sin(k / 7.0), 2.5]), None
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
        x = np.asarray(bike(x, [cmd.inputs[n] for n in names]), dtype=float).reshape(-1)
        if k >= k0:
            s = measured(x)
            real.append((s.x, s.y, s.v, s.course))
    pred = R.rollout(problem, np.array([command], float), brake=source == "brake", trajectory=True)
    return pred.trajectory[0], np.array(real), loop_state


@pytest.mark.parametrize(
    "command", [(0.0, 3.0), (3.0, 0.0), (0.0, -2.0), (0.0, 0.0), (-1.0, 1.0), (2.5, 2.5)]
)
def test_car_rollout_agrees_with_the_bicycle_equations(command):
    """A front_steer loop predicts the kinematic bicycle: 1 s from 2.5 m/s, straight to 180 deg."""
    pred, real, state = _drive_bicycle(command)
    assert state.speed > 2.0
    err = np.hypot(*(pred[:, :2] - real[:, :2]).T)
    assert err.max() < 5e-3, f"worst position error {err.max():.4g} m"
    assert np.abs(pred[:, 2] - real[:, 2]).max() < 1e-2
    assert np.abs(np.angle(np.exp(1j * (pred[:, 3] - real[:, 3])))).max() < 5e-3


def test_car_emergency_brake_holds_the_steering():
    pred, real, state = _drive_bicycle((0.0, 0.0), source="brake")
    assert state.speed > 2.0 and real[-1, 2] < 1e-2 and pred[-1, 2] == 0.0
    assert np.hypot(*(pred[:, :2] - real[:, :2]).T).max() < 5e-3


def test_reference_robot_model_is_not_the_car_model():
    """The same turn predicted with each class: the car's path differs (it must yaw)."""
    from gaavoid_cosim.controllers.steering import SteeringConfig

    cut = SteeringConfig(creep_speed=0.0)  # the same brake rule for both
    ref_loop, car_loop = R.LoopModel(steering=cut), R.LoopModel(steering=cut, kinematics=_car())
    paths = []
    for loop in (ref_loop, car_loop):
        state = R.LoopState.at_rest(loop, speed=2.0, course=math.pi / 2, psi=math.pi / 2)
        prob = R.RolloutProblem.build(
            loop, R.RolloutConfig(), state, np.array([5.0, 5.0]), np.array([5.0, 19.0]),
            np.zeros(2), ObstacleSet.empty(), PLANE, HALF,
        )  # fmt: skip
        paths.append(R.rollout(prob, np.array([[3.0, 0.0]]), trajectory=True).trajectory[0])
    # the same longitudinal model and brake rule while both are turning, but the car's
    # course lags: it must yaw
    np.testing.assert_array_equal(paths[1][:20, 2], paths[0][:20, 2])
    assert paths[1][-1, 3] - paths[0][-1, 3] > 0.1


def _closing_scene(creep_speed):
    """A car at rest, three obstacles closing in (paper scenario, seed 17, t = 0.70 s, rounded)."""
    from gaavoid_cosim.controllers.steering import SteeringConfig

    loop = R.LoopModel(steering=SteeringConfig(creep_speed=creep_speed), kinematics=_car())
    state = dataclasses.replace(
        R.LoopState.at_rest(loop, speed=0.0, course=math.pi / 2, psi=math.pi / 2), ref_count=10
    )
    obs = obstacles(
        [[3.664, 2.087], [6.016, 2.944], [4.776, 3.156]],
        [[0.531, 0.848], [-0.765, -0.644], [1.73, 1.004]],
        [0.25, 0.25, 0.2],
    )
    scene = inputs(position=(5.0, 1.0), obs=obs, loop=state, previous=(0.0, 0.0))
    return R.RolloutEvaluator(PlannerConfig(mode="rollout"), loop), scene


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_car_at_rest_drives_away_from_closing_obstacles(seed):
    """Standing still is no escape for a car; with its drive never cut it is predicted to leave.

    With the drive cut above 0.7 m/s while the course is off (the car's former
    default), no held command of a 192-velocity fan is predicted clear and the
    planner keeps the car at rest (it stood 2.67 s on this seed of the
    rate-steered car); with the default (never cut) the GA finds a moving plan
    whose predicted path is clear.
    """
    ang = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    fan = np.concatenate([np.column_stack([np.cos(ang), np.sin(ang)]) * s for s in (1, 2, 3, 3.5)])
    found = {}
    for creep in (0.7, None):
        ev, scene = _closing_scene(creep)
        clear = ev.bind(scene).evaluate(np.vstack([fan, np.zeros((1, 2))])).feasible
        assert not clear[-1]  # standing still is not clear either
        pl = GAPlanner(PlannerConfig(mode="rollout"), seed=seed, evaluator=ev)
        v = pl.step(0.0, scene)
        found[creep] = (int(clear[:-1].sum()), v, pl.last_decision)
    n_cut, v_cut, d_cut = found[0.7]
    assert n_cut == 0 and not d_cut.feasible and np.linalg.norm(v_cut) == 0.0
    n_on, v_on, d_on = found[None]
    assert n_on > 20 and d_on.source == "ga" and d_on.feasible
    assert np.linalg.norm(v_on) > 1.0
    ev, scene = _closing_scene(None)
    res = R.rollout(ev.bind(scene).problem, v_on[None], trajectory=True)
    assert res["first_violation"][0] > ev.bind(scene).problem.frames  # its path is clear
    assert res.trajectory[0][-1, 2] > 1.0  # and it drives off


# ----------------------------------------------------------------------------- safety term
_HEAVY = R.VehicleModel(
    m_eff=30.8, r_w=1.0, b_v=1.2, rolling_force=4.4, w_max=math.radians(60), tau_steer=0.2
)


def _slow_start(safety: str) -> R.RolloutResult:
    """A 300 kg robot at rest heading for the goal, one obstacle standing far ahead on its line."""
    loop = R.LoopModel(vehicle=_HEAVY)
    state = R.LoopState.at_rest(loop, speed=0.0, course=math.pi / 2)
    prob = R.RolloutProblem.build(
        loop,
        R.RolloutConfig(safety=safety),
        state,
        np.array([5.0, 1.0]),
        np.array([5.0, 19.0]),
        np.array([0.5, 0.5]),
        obstacles([5.0, 9.0], [0.0, 0.0], [0.3]),
        PLANE,
        HALF,
    )
    return R.rollout(prob, np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 3.0]]))


def test_safety_rate_lets_a_slow_plant_start_toward_obstacles_ahead():
    """As a cosine, any motion against the repulsion scores -1: standing beat every motion."""
    old, new = _slow_start("cosine"), _slow_start("rate")
    assert (old["first_violation"] > 60).all() and (new["first_violation"] > 60).all()
    assert old["fitness"][0] == 0.0 and (old["fitness"][1:] < 0.0).all()
    assert new["fitness"][0] == 0.0 and (new["fitness"][1:] > 0.0).all()
    # the same path: only the safety term differs, by alpha x (rate - cosine)
    alpha, v_max = PlannerConfig().weights[0], PlannerConfig().v_max
    dy, seconds = new["y_end"][2] - 1.0, new["frames_used"][2] * H
    rate = -dy / (seconds * v_max)
    assert new["fitness"][2] - old["fitness"][2] == pytest.approx(alpha * (rate + 1.0), rel=1e-9)


def test_safety_reading_is_checked():
    with pytest.raises(ValueError, match="RolloutConfig.safety must be one of rate, cosine"):
        R.RolloutConfig(safety="speed")


def test_a_slow_plant_is_judged_over_a_longer_path():
    """for_plant and StackConfig: below 1 m/s^2 of full drive, 45 + 45 frames; else unchanged."""
    from gaavoid_cosim.controllers.stack import StackConfig

    base = R.RolloutConfig()
    assert R.for_plant(base, 5.0) is base and R.for_plant(base, math.inf) is base
    assert R.for_plant(base, R.SLOW_PLANT_ACCEL) is base
    slow = R.for_plant(base, 0.65)
    assert (slow.horizon, slow.tail) == (R.SLOW_PLANT_FRAMES,) * 2 == (45, 45)
    own = R.RolloutConfig(horizon=20)
    assert R.for_plant(own, 0.65) is own  # what the caller set is kept
    paper = StackConfig.paper(planner_mode="rollout")
    assert paper.rollout.horizon == 30
    assert dataclasses.replace(paper, vehicle=R.VehicleModel.reference()).rollout.horizon == 30
    heavy = dataclasses.replace(paper, vehicle=_HEAVY)  # 20 N / 30.8 kg: 0.65 m/s^2
    assert (heavy.rollout.horizon, heavy.rollout.tail) == (45, 45)
    # four times the torque cap: 2.6 m/s^2, not slow
    strong = dataclasses.replace(
        paper, vehicle=_HEAVY, speed=dataclasses.replace(paper.speed, drive_torque_max=20.0)
    )
    assert strong.rollout.horizon == 30
