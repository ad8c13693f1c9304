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

needs_c = pytest.mark.skipif(not R.compiled_available(), reason="no C compiler here")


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
        (R.RolloutConfig, "backend", "gpu"),
        (R.VehicleModel, "m_eff", 0.0),
        (R.VehicleModel, "b_v", 0.0),
        (R.VehicleModel, "rolling_force", -1.0),
        (R.VehicleModel, "w_max", math.inf),
        (R.LoopModel, "brake_torque", 0.0),
    ],
)
def test_configs_reject_bad_values(cls, field, value):
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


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


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_obstacle_prediction_is_the_world_motion(backend):
    if backend == "c" and not R.compiled_available():
        pytest.skip("no C compiler here")
    world = World(load_scenario("paper"), seed=4)
    obs = world.obstacles()
    frames = 90  # 3 s: several obstacles bounce off a wall
    if backend == "numpy":
        pred = R.predict_obstacles_numpy(obs, world.bounds, H, frames)
    else:
        pred = R.predict_obstacles(obs, world.bounds, H, frames)
    for j in range(frames):
        world.step(H)
        np.testing.assert_allclose(pred[j], world.obstacles().positions, atol=1e-9)


@needs_c
@pytest.mark.parametrize("brake", [False, True])
def test_compiled_kernel_agrees_with_numpy(brake):
    rng = np.random.default_rng(7)
    for trial in range(6):
        n = int(rng.integers(0, 14))
        obs = obstacles(
            rng.uniform([0, 0], [10, 20], (n, 2)),
            rng.uniform(-2, 2, (n, 2)),
            rng.uniform(0.1, 0.3, n),
        )
        loop = R.LoopModel()
        state = R.LoopState.at_rest(loop, speed=rng.uniform(0, 3.5), course=rng.uniform(-4, 4))
        prob = problem(state, rng.uniform([1, 1], [9, 19]), obs)
        cand = rng.uniform(-2.5, 2.5, (20, 2))
        cand[0] = 0.0
        a = R.rollout(prob, cand, brake=brake, trajectory=True, backend="numpy")
        b = R.rollout(prob, cand, brake=brake, trajectory=True, backend="c")
        np.testing.assert_allclose(b.table, a.table, atol=1e-9, err_msg=f"trial {trial}")
        np.testing.assert_allclose(b.trajectory, a.trajectory, atol=1e-9, equal_nan=True)
        part = R.rollout(prob, cand, brake=brake, full=False, backend="c")
        np.testing.assert_array_equal(part["first_violation"], a["first_violation"])


def test_rollout_stops_at_the_goal_box():
    prob = problem(position=(5.0, 17.5))
    res = R.rollout_numpy(prob, np.array([[0.0, 3.0], [3.0, 0.0]]))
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
    assert R.rollout_numpy(loose, straight)["first_violation"][0] > loose.frames
    assert R.rollout_numpy(tight, straight)["first_violation"][0] <= tight.frames


def test_margin_never_asks_more_than_the_clearance_now():
    # robot at rest 0.03 m from a parked obstacle (closer than any margin): a path
    # that does not come closer stays feasible; one that drives into it is not
    obs = obstacles([5.0 + 0.4 + 0.25 + 0.03, 5.0], [0.0, 0.0], [0.25])
    state = R.LoopState.at_rest(R.LoopModel(), speed=0.0, course=0.35)
    prob = problem(state, obs=obs)
    res = R.rollout_numpy(prob, np.array([[-2.0, 0.0], [2.0, 0.0]]))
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
    brake = R.rollout_numpy(prob, np.zeros((1, 2)), brake=True)
    soft = R.rollout_numpy(prob, np.zeros((1, 2)))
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
@given(scene=scene(), seed=st.integers(0, 1000))
def test_property_bounded_and_consistent(scene, seed):
    cfg = PlannerConfig(mode="rollout", population=12, generations=3)
    pl = GAPlanner(cfg, seed=seed)
    v = pl.step(0.0, scene)
    assert v.shape == (2,) and np.isfinite(v).all()
    assert math.hypot(v[0], v[1]) <= cfg.v_max
    d = pl.last_decision
    np.testing.assert_array_equal(d.velocity, v)
    # independent of the compiled kernel: the numpy reference judges the choice,
    # on the obstacles the planner perceived (centre within sensing_range)
    seen = dataclasses.replace(
        scene, obstacles=perceive(scene.position, scene.obstacles, cfg.sensing_range)
    )
    prob = pl.evaluator.bind(seen).problem
    if d.source in ("ga", "fan"):
        assert d.feasible and not math.isfinite(d.predicted_contact)
        res = R.rollout_numpy(prob, v[None])
        assert res["first_violation"][0] > prob.frames
    elif d.source == "brake" and d.feasible:
        res = R.rollout_numpy(prob, np.zeros((1, 2)), brake=True)
        assert res["first_violation"][0] > prob.frames
        np.testing.assert_array_equal(v, [0.0, 0.0])
    else:
        assert not d.feasible and d.fallback_used and d.source in ("brake", "longest_ttc")
