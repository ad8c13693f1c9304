"""Tests of the GA planner (paper Eq. 1-9, with the choices of docs/decisions.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaavoid_cosim.controllers import planner as planner_mod
from gaavoid_cosim.controllers.planner import (
    BoundEvaluator,
    CandidateEvaluator,
    Evaluation,
    GAPlanner,
    PaperEvaluator,
    PlannerConfig,
    PlannerInputs,
    crossover,
    fitness_terms,
    mutate_rows,
    obstacle_time_to_collision,
    perceive,
    planner_modes,
    repulsion,
    wall_time_to_collision,
)
from gaavoid_cosim.core.signals import Bounds, ObstacleSet

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)


def obstacles(pos, vel, rad) -> ObstacleSet:
    return ObstacleSet(
        np.asarray(pos, dtype=float).reshape(-1, 2),
        np.asarray(vel, dtype=float).reshape(-1, 2),
        np.asarray(rad, dtype=float).reshape(-1),
    )


def make_inputs(position=(5.0, 5.0), goal=(5.0, 18.0), obs=None, **kw) -> PlannerInputs:
    return PlannerInputs(
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(kw.pop("velocity", (0.0, 0.0)), dtype=float),
        goal=np.asarray(goal, dtype=float),
        obstacles=obs if obs is not None else ObstacleSet.empty(),
        bounds=kw.pop("bounds", PLANE),
        **kw,
    )


def sampled_min_gap(v, position, obs: ObstacleSet, robot_radius, horizon, dt=1e-3):
    """Independent check: min over sampled times of centre distance minus combined radius."""
    t = np.arange(0.0, horizon + dt, dt)[:, None, None]
    rob = position + v * t
    ob = obs.positions + obs.velocities * t
    dist = np.linalg.norm(rob - ob, axis=-1) - (obs.radii + robot_radius)
    return dist.min()


# ----------------------------------------------------------------------------- config
def test_weights_must_sum_to_one():
    with pytest.raises(ValueError, match="weights"):
        PlannerConfig(weights=(0.3, 0.3, 0.3))
    PlannerConfig(weights=(0.3, 0.7 + 5e-10, 0.0))  # within 1e-9


@pytest.mark.parametrize(
    "field,value",
    [
        ("population", 1),
        ("population", 30.0),
        ("generations", -1),
        ("weights", (0.5, 0.6, -0.1)),
        ("v_max", 0.0),
        ("robot_radius", -0.1),
        ("vo_horizon", math.inf),
        ("vo_horizon", 0.0),
        ("wall_horizon", -1.0),
        ("sensing_range", 0.0),
        ("mutation_probability", 1.5),
        ("elite_count", 30),
        ("tournament_size", 0),
        ("fallback_directions", 0),
        ("fallback_speeds", (0.0, 1.0)),
        ("fallback_speeds", ()),
        ("stop_time", -0.1),
        ("mode", "rollout-not-registered"),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        PlannerConfig(**{field: value})


def test_inputs_validation_names_the_field():
    with pytest.raises(ValueError, match="position"):
        make_inputs(position=(np.nan, 1.0))
    with pytest.raises(ValueError, match="goal"):
        make_inputs(goal=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="previous"):
        make_inputs(previous=(np.inf, 0.0))
    with pytest.raises(ValueError, match="half_size"):
        make_inputs(half_size=-0.4)
    with pytest.raises(ValueError, match="obstacles"):
        make_inputs(obs=obstacles([1.0, 1.0], [np.nan, 0.0], [0.2]))


def test_modes_registry(monkeypatch):
    assert "paper" in planner_modes()

    class Dummy(PaperEvaluator):
        pass

    with pytest.raises(ValueError, match="mode"):
        PlannerConfig(mode="dummy")
    monkeypatch.setitem(planner_mod._EVALUATORS, "dummy", Dummy)
    cfg = PlannerConfig(mode="dummy")
    assert isinstance(GAPlanner(cfg).evaluator, Dummy)
    with pytest.raises(ValueError, match="CandidateEvaluator"):
        planner_mod.register_evaluator("bad", object)


# ----------------------------------------------------------------------------- geometry
def test_vo_cone_boundary_stationary_obstacle():
    # robot at the origin, obstacle disk at (5, 0): r 0.43 + 0.57 = 1 m combined
    obs = obstacles([5.0, 0.0], [0.0, 0.0], [0.43])
    half_angle = math.asin(1.0 / 5.0)  # 11.54 deg
    inside = [math.cos(half_angle - 1e-3), math.sin(half_angle - 1e-3)]
    outside = [math.cos(half_angle + 1e-3), math.sin(half_angle + 1e-3)]
    cand = np.array([[1.0, 0.0], inside, outside, [0.0, 1.0], [-1.0, 0.0], [0.0, 0.0]])
    t = obstacle_time_to_collision(cand, np.zeros(2), obs, 0.57)[:, 0]
    assert t[0] == pytest.approx(4.0)  # gap 4 m at 1 m/s
    assert 4.0 < t[1] < 5.0  # grazing path meets the disk a little later
    assert np.isinf(t[2:]).all()  # outside the cone, sideways, away, still


def test_vo_moving_obstacle_and_relative_velocity():
    obs = obstacles([5.0, 0.0], [-1.0, 0.0], [0.43])
    cand = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [-2.0, 0.0]])
    t = obstacle_time_to_collision(cand, np.zeros(2), obs, 0.57)[:, 0]
    assert t[0] == pytest.approx(4.0)  # it comes at 1 m/s
    assert math.isinf(t[1])  # moving with it
    assert t[2] == pytest.approx(2.0)  # closing at 2 m/s
    assert math.isinf(t[3])  # running away faster than it comes


def test_vo_truncated_by_horizon():
    obs = obstacles([5.0, 0.0], [0.0, 0.0], [0.43])
    inputs = make_inputs(
        position=(0.0, 0.0), goal=(0.0, 0.0), obs=obs, bounds=Bounds(-50, 50, -50, 50)
    )
    ev = PaperEvaluator(PlannerConfig(vo_horizon=2.0)).evaluate(
        np.array([[1.0, 0.0], [1.9, 0.0], [2.1, 0.0], [3.0, 0.0]]), inputs
    )
    # contact after 4, 2.1, 1.9 and 1.33 s
    np.testing.assert_array_equal(ev.feasible, [True, True, False, False])
    assert np.isneginf(ev.fitness[~ev.feasible]).all()
    assert np.isfinite(ev.fitness[ev.feasible]).all()


def test_vo_when_already_overlapping():
    # combined radius 1 m, centres 0.5 m apart: overlapping
    still = obstacles([0.5, 0.0], [0.0, 0.0], [0.43])
    cand = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [-0.1, 3.0]])
    t = obstacle_time_to_collision(cand, np.zeros(2), still, 0.57)[:, 0]
    # leaving, closing, tangential (not strictly separating), staying, leaving
    np.testing.assert_array_equal(t, [np.inf, 0.0, 0.0, 0.0, np.inf])
    away = obstacles([0.5, 0.0], [1.0, 0.0], [0.43])
    t_away = obstacle_time_to_collision(np.zeros((1, 2)), np.zeros(2), away, 0.57)
    assert math.isinf(t_away[0, 0])  # the obstacle leaves: standing still separates
    inputs = make_inputs(position=(0.0, 0.0), obs=still, bounds=Bounds(-9, 9, -9, 9))
    ev = PaperEvaluator(PlannerConfig()).evaluate(cand, inputs)
    np.testing.assert_array_equal(ev.feasible, np.isinf(t))


def test_wall_rule():
    hs = 0.4
    on_top = np.array([5.0, 19.6])  # footprint touches y = 20
    cand = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [0.0, 0.0], [0.5, 1e-6]])
    t = wall_time_to_collision(cand, on_top, PLANE, hs)
    assert t[0] == 0.0 and t[4] == 0.0
    assert t[1] == pytest.approx(19.2 / 1.0)
    assert t[2] == pytest.approx(4.6 / 0.5 * 0.5)
    assert math.isinf(t[3])
    # one metre from the wall, wall horizon 0.5 s: approach speed limit 2 m/s
    near = np.array([5.0, 18.6])
    inputs = make_inputs(position=near, goal=(5.0, 19.0))
    ev = PaperEvaluator(PlannerConfig(wall_horizon=0.5)).evaluate(
        np.array([[0.0, 1.9], [0.0, 2.1]]), inputs
    )
    np.testing.assert_array_equal(ev.feasible, [True, False])
    # outside the plane: only moves back in (or along) are feasible
    out = make_inputs(position=(-1.0, 10.0))
    ev = PaperEvaluator(PlannerConfig()).evaluate(
        np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), out
    )
    np.testing.assert_array_equal(ev.feasible, [False, True, True, True])


def test_perceive_uses_centre_distance():
    obs = obstacles([[5.0, 9.0], [5.0, 9.01], [1.0, 5.0]], np.zeros((3, 2)), [0.25, 0.25, 0.2])
    seen = perceive(np.array([5.0, 5.0]), obs, 4.0)
    np.testing.assert_array_equal(seen.positions, [[5.0, 9.0], [1.0, 5.0]])


# ----------------------------------------------------------------------------- fitness
def test_fitness_terms_hand_made():
    obs = obstacles([1.0, 0.0], [0.0, 0.0], [0.2])  # repulsion points to -x
    inputs = make_inputs(position=(0.0, 0.0), goal=(0.0, 10.0), obs=obs, previous=(1.0, 1.0))
    cand = np.array([[-1.0, 0.0], [0.0, 3.5], [1.0, 0.0], [0.0, 1.75], [1.0, 1.0], [0.0, 0.0]])
    s, g, c = fitness_terms(cand, inputs, 3.5)
    np.testing.assert_allclose(s, [1.0, 0.0, -1.0, 0.0, -math.sqrt(0.5), 0.0], atol=1e-12)
    np.testing.assert_allclose(g, [0.0, 1.0, 0.0, 0.5, 1.0 / 3.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        c, [-math.sqrt(0.5), math.sqrt(0.5), math.sqrt(0.5), math.sqrt(0.5), 1.0, 0.0], atol=1e-12
    )


def test_undefined_cosines_count_zero():
    cand = np.array([[1.0, 2.0], [-3.0, 0.5]])
    # no obstacle, goal at the robot, no previous output
    s, g, c = fitness_terms(cand, make_inputs(position=(3, 3), goal=(3, 3)), 3.5)
    assert not s.any() and not g.any() and not c.any()
    # zero previous output; two symmetric obstacles cancel; one at the robot's centre
    sym = obstacles([[2.0, 3.0], [4.0, 3.0], [3.0, 3.0]], np.zeros((3, 2)), [0.2, 0.2, 0.2])
    inp = make_inputs(position=(3, 3), goal=(3, 9), obs=sym, previous=(0.0, 0.0))
    s, _, c = fitness_terms(cand, inp, 3.5)
    assert not s.any() and not c.any()
    np.testing.assert_array_equal(repulsion(np.array([3.0, 3.0]), sym.positions), [0.0, 0.0])


def test_repulsion_eq1():
    p = np.array([0.0, 0.0])
    obs_pos = np.array([[2.0, 0.0], [0.0, -1.0]])
    np.testing.assert_allclose(repulsion(p, obs_pos), [-0.25, 1.0])


def test_evaluator_agrees_with_reference_definitions():
    """The fused fast path equals Eq. 5 built from fitness_terms and the ttc rules."""
    rng = np.random.default_rng(7)
    cfg = PlannerConfig(weights=(0.4, 0.45, 0.15))
    for _ in range(40):
        n = int(rng.integers(0, 16))
        obs = obstacles(
            rng.uniform(-1, 11, (n, 2)), rng.uniform(-2, 2, (n, 2)), rng.uniform(0, 0.5, n)
        )
        inputs = make_inputs(
            position=rng.uniform(-0.5, 10.5, 2),
            goal=rng.uniform(0, 20, 2),
            obs=obs,
            previous=rng.uniform(-3, 3, 2),
        )
        cand = rng.uniform(-2.5, 2.5, (50, 2))
        cand[0] = 0.0
        bound = PaperEvaluator(cfg).bind(inputs)
        ev = bound.evaluate(cand)
        t_obs = obstacle_time_to_collision(cand, inputs.position, obs, cfg.robot_radius)
        t_obs = t_obs.min(axis=1) if n else np.full(len(cand), np.inf)
        t_wall = wall_time_to_collision(cand, inputs.position, PLANE, inputs.half_size)
        feasible = (t_obs > cfg.vo_horizon) & (t_wall > cfg.wall_horizon)
        np.testing.assert_array_equal(ev.feasible, feasible)
        s, g, c = fitness_terms(cand, inputs, cfg.v_max)
        f = 0.4 * s + 0.45 * g + 0.15 * c
        np.testing.assert_allclose(ev.fitness[feasible], f[feasible], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(bound.time_to_collision(cand), np.minimum(t_obs, t_wall))


# ----------------------------------------------------------------------------- GA operators
def test_crossover_uses_one_k_for_both_components():
    rng = np.random.default_rng(1)
    p1, p2 = rng.uniform(-2, 2, (100, 2)), rng.uniform(-2, 2, (100, 2))
    k = rng.random((100, 1))
    child = crossover(p1, p2, k)
    # collinear with the parents, at fraction k of the way
    np.testing.assert_allclose(child - p1, k * (p2 - p1), atol=1e-12)
    cross = (child - p1)[:, 0] * (p2 - p1)[:, 1] - (child - p1)[:, 1] * (p2 - p1)[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)


def test_mutation_redraws_one_component_within_the_disk():
    rng = np.random.default_rng(2)
    v_max = 3.5
    r = v_max * np.sqrt(rng.random(200))
    a = rng.uniform(0, 2 * np.pi, 200)
    before = np.column_stack([r * np.cos(a), r * np.sin(a)])
    after = before.copy()
    mask = rng.random(200) < 0.5
    comp = rng.integers(0, 2, 200)
    factor = rng.uniform(-1, 1, 200)
    mutate_rows(after, mask, comp, factor, v_max)
    rows = np.arange(200)
    np.testing.assert_array_equal(after[~mask], before[~mask])
    np.testing.assert_array_equal(after[rows, 1 - comp], before[rows, 1 - comp])
    lim = np.sqrt(v_max**2 - before[rows, 1 - comp] ** 2)
    np.testing.assert_allclose(after[mask, comp[mask]], (factor * lim)[mask])
    assert (np.hypot(after[:, 0], after[:, 1]) <= v_max * (1 + 1e-12)).all()
    # factor +-1 reaches the rim exactly (the square of Eq. 8 restored)
    edge = np.array([[1.2, 0.0]])
    mutate_rows(edge, np.array([True]), np.array([1]), np.array([1.0]), v_max)
    assert np.hypot(*edge[0]) == pytest.approx(v_max)


class RecordingEvaluator(CandidateEvaluator):
    """Paper evaluator that records every batch it judges."""

    def __init__(self, config):
        super().__init__(config)
        self.batches: list[np.ndarray] = []
        self._paper = PaperEvaluator(config)

    def bind(self, inputs):
        inner = self._paper.bind(inputs)
        outer = self

        class Bound(BoundEvaluator):
            def evaluate(self, candidates):
                outer.batches.append(candidates.copy())
                return inner.evaluate(candidates)

            def time_to_collision(self, candidates):
                return inner.time_to_collision(candidates)

        return Bound()


def test_population_stays_in_disk_and_is_seeded():
    cfg = PlannerConfig(mutation_probability=0.9)
    rec = RecordingEvaluator(cfg)
    pl = GAPlanner(cfg, seed=3, evaluator=rec)
    obs = obstacles([[5.0, 7.0], [6.0, 6.0]], [[0.0, -1.0], [-1.0, 0.0]], [0.25, 0.2])
    inputs = make_inputs(obs=obs, velocity=(0.3, 9.0), previous=(0.5, 1.0))
    pl.step(0.0, inputs)
    assert len(rec.batches) == 1 + cfg.generations
    first = rec.batches[0]
    assert first.shape == (cfg.population, 2)
    np.testing.assert_allclose(first[0], [0.5, 1.0])  # previous output
    np.testing.assert_allclose(np.hypot(*first[1]), 3.5)  # measured 9 m/s, clipped
    np.testing.assert_allclose(first[2], [0.0, 3.5])  # goal direction at v_max
    np.testing.assert_allclose(first[3], [0.0, 1.75])
    np.testing.assert_array_equal(first[4], [0.0, 0.0])
    for batch in rec.batches:
        assert (np.hypot(batch[:, 0], batch[:, 1]) <= 3.5 * (1 + 1e-12)).all()
    assert all(b.shape == (cfg.population - cfg.elite_count, 2) for b in rec.batches[1:])


# ----------------------------------------------------------------------------- behaviour
def test_same_seed_same_decisions_and_reset():
    rng = np.random.default_rng(11)
    scenes = []
    for _ in range(10):
        obs = obstacles(rng.uniform(2, 8, (12, 2)), rng.uniform(-2, 2, (12, 2)), np.full(12, 0.25))
        scenes.append(make_inputs(obs=obs, velocity=rng.uniform(-1, 1, 2)))
    a, b, c = GAPlanner(seed=5), GAPlanner(seed=5), GAPlanner(seed=6)
    out_a = [a.step(0.0, s) for s in scenes]
    out_b = [b.step(0.0, s) for s in scenes]
    out_c = [c.step(0.0, s) for s in scenes]
    np.testing.assert_array_equal(out_a, out_b)
    assert not np.array_equal(out_a, out_c)
    a.reset()
    np.testing.assert_array_equal([a.step(0.0, s) for s in scenes], out_a)
    a.reset(seed=6)
    np.testing.assert_array_equal([a.step(0.0, s) for s in scenes], out_c)


def test_heads_to_goal_in_free_space():
    pl = GAPlanner(seed=0)
    v = pl.step(0.0, make_inputs(position=(5.0, 2.0), goal=(5.0, 18.0)))
    np.testing.assert_allclose(v, [0.0, 3.5], atol=1e-12)
    d = pl.last_decision
    assert d.feasible and not d.fallback_used and d.source == "ga" and d.n_obstacles == 0
    assert d.fitness == pytest.approx(PlannerConfig().weights[1])
    # diagonal goal, with a previous output pointing there too
    goal = np.array([9.0, 9.0])
    v = pl.step(0.0, make_inputs(position=(1.0, 1.0), goal=goal, previous=(1.0, 1.0)))
    np.testing.assert_allclose(v, 3.5 * np.array([1.0, 1.0]) / math.sqrt(2.0), atol=1e-12)


def test_avoids_head_on_obstacle_single_decision():
    cfg = PlannerConfig()
    obs = obstacles([5.0, 8.0], [0.0, -2.0], [0.25])
    inputs = make_inputs(position=(5.0, 5.0), obs=obs)
    straight = PaperEvaluator(cfg).evaluate(np.array([[0.0, 3.5]]), inputs)
    assert not straight.feasible[0]  # going straight is inside the VO
    pl = GAPlanner(cfg, seed=1)
    v = pl.step(0.0, inputs)
    assert pl.last_decision.feasible
    assert sampled_min_gap(v, inputs.position, obs, cfg.robot_radius, cfg.vo_horizon) > 0.0
    assert v[1] > 0.0  # still makes progress toward the goal


def test_avoids_head_on_obstacle_kinematic_run():
    """Robot moving exactly at the planner output never touches an oncoming obstacle."""
    cfg = PlannerConfig()
    pl = GAPlanner(cfg, seed=2)
    h = 1.0 / 30.0
    p = np.array([5.0, 3.0])
    po, vo = np.array([5.05, 12.0]), np.array([0.0, -2.0])
    prev, min_gap = None, np.inf
    for k in range(150):
        obs = obstacles(po, vo, [0.25])
        v = pl.step(k * h, make_inputs(position=p, obs=obs, previous=prev))
        p, po, prev = p + h * v, po + h * vo, v
        min_gap = min(min_gap, np.linalg.norm(p - po) - 0.25 - 0.57)
    assert min_gap > -0.05  # at most discretisation-level intrusion into the inflated disk
    assert p[1] > 12.0  # passed the obstacle and went on toward the goal


def ring(n=16, dist=2.5, speed=1.0, centre=(5.0, 10.0)):
    ang = 2 * np.pi * (np.arange(n) + 0.5) / n
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    return obstacles(np.asarray(centre) + dist * u, -speed * u, np.full(n, 0.25))


def test_fallback_longest_time_to_collision():
    cfg = PlannerConfig()
    inputs = make_inputs(position=(5.0, 10.0), obs=ring())
    pl = GAPlanner(cfg, seed=0)
    v = pl.step(0.0, inputs)
    d = pl.last_decision
    assert d.fallback_used and not d.feasible and d.source == "longest_ttc"
    assert np.isneginf(d.fitness)
    bound = PaperEvaluator(cfg).bind(inputs)
    assert not bound.evaluate(pl.fan).feasible.any()  # closed ring: nothing is feasible
    t_v = bound.time_to_collision(v[None])[0]
    assert t_v >= bound.time_to_collision(pl.fan).max()
    assert t_v >= cfg.stop_time
    assert np.hypot(*v) <= cfg.v_max


def test_fallback_stops_when_every_contact_is_imminent():
    # an obstacle right on the robot: every velocity is "in contact now"
    obs = obstacles([5.0, 10.0], [0.0, 0.0], [0.3])
    pl = GAPlanner(seed=0)
    v = pl.step(0.0, make_inputs(position=(5.0, 10.0), obs=obs))
    assert pl.last_decision.source == "stop"
    np.testing.assert_array_equal(v, [0.0, 0.0])
    # the closed ring with a stop threshold above every time to collision also stops
    pl = GAPlanner(PlannerConfig(stop_time=1.9), seed=0)
    v = pl.step(0.0, make_inputs(position=(5.0, 10.0), obs=ring()))
    assert pl.last_decision.source == "stop"
    np.testing.assert_array_equal(v, [0.0, 0.0])


def test_fallback_fan_rescues_a_failed_search():
    """When the GA finds nothing feasible, a feasible fan velocity wins over braking."""

    class OnlyFanFive(CandidateEvaluator):
        def bind(self, inputs):
            target = GAPlanner(self.config).fan[5]

            class Bound(BoundEvaluator):
                def evaluate(self, c):
                    ok = (c == target).all(axis=1)
                    return Evaluation(np.where(ok, 0.0, -np.inf), ok)

                def time_to_collision(self, c):
                    return np.zeros(len(c))

            return Bound()

    cfg = PlannerConfig()
    pl = GAPlanner(cfg, seed=0, evaluator=OnlyFanFive(cfg))
    v = pl.step(0.0, make_inputs())
    assert pl.last_decision.source == "fan" and pl.last_decision.feasible
    np.testing.assert_array_equal(v, pl.fan[5])


# ----------------------------------------------------------------------------- properties
coord = st.floats(-3.0, 23.0, allow_nan=False)
speed = st.floats(-4.0, 4.0, allow_nan=False)
wall_x = st.sampled_from([0.0, 0.4, 9.6, 10.0, -0.5, 10.5])
wall_y = st.sampled_from([0.0, 0.4, 19.6, 20.0, -0.5, 20.5])


@st.composite
def planner_scene(draw):
    px = draw(st.one_of(st.floats(-1.0, 11.0), wall_x))
    py = draw(st.one_of(st.floats(-1.0, 21.0), wall_y))
    pos = np.array([px, py])
    n = draw(st.integers(0, 30))
    near = draw(st.integers(0, n))  # some obstacles around (or on) the robot
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    op = np.vstack(
        [
            pos + rng.uniform(-1.0, 1.0, (near, 2)) * draw(st.sampled_from([0.0, 0.3, 1.0])),
            rng.uniform(-1.0, [11.0, 21.0], (n - near, 2)),
        ]
    )
    ov = rng.uniform(-2.0, 2.0, (n, 2)) * draw(st.sampled_from([0.0, 1.0]))
    orad = rng.uniform(0.0, 0.6, n)
    vel = draw(st.sampled_from([None, (0.0, 0.0)]))
    vel = np.array(vel) if vel is not None else np.array([draw(speed), draw(speed)])
    prev = draw(st.sampled_from(["none", "zero", "random"]))
    previous = {"none": None, "zero": np.zeros(2), "random": np.array([draw(speed), draw(speed)])}
    goal = draw(st.one_of(st.just((px, py)), st.tuples(coord, coord)))
    return PlannerInputs(
        position=pos,
        velocity=vel,
        goal=np.array(goal),
        obstacles=obstacles(op, ov, orad),
        bounds=PLANE,
        previous=previous[prev],
    )


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=planner_scene(), seed=st.integers(0, 1000))
def test_property_always_finite_bounded_and_consistent(scene, seed):
    cfg = PlannerConfig()
    pl = GAPlanner(cfg, seed=seed)
    v = pl.step(0.0, scene)
    assert v.shape == (2,)
    assert np.isfinite(v).all()
    assert math.hypot(v[0], v[1]) <= cfg.v_max
    d = pl.last_decision
    np.testing.assert_array_equal(d.velocity, v)
    seen = perceive(scene.position, scene.obstacles, cfg.sensing_range)
    assert d.n_obstacles == len(seen)
    if d.source == "stop":
        np.testing.assert_array_equal(v, [0.0, 0.0])
    if d.feasible:
        # independent of the evaluator: the reference time-to-collision rules
        t_wall = wall_time_to_collision(v[None], scene.position, PLANE, scene.half_size)[0]
        assert t_wall > cfg.wall_horizon
        if len(seen):
            t_obs = obstacle_time_to_collision(v[None], scene.position, seen, cfg.robot_radius)
            assert t_obs.min() > cfg.vo_horizon
    else:
        assert d.fallback_used and d.source in ("longest_ttc", "stop")


@pytest.mark.parametrize(
    "kw",
    [
        dict(population=2, elite_count=1, generations=3, tournament_size=3),
        dict(population=3, elite_count=0, generations=0),
        dict(population=7, elite_count=6, tournament_size=1, mutation_probability=1.0),
        dict(fallback_directions=1, fallback_speeds=(1.0,), wall_horizon=0.0),
    ],
)
def test_unusual_search_settings_still_give_bounded_output(kw):
    cfg = PlannerConfig(**kw)
    pl = GAPlanner(cfg, seed=0)
    for scene in (make_inputs(obs=ring(centre=(5.0, 5.0))), make_inputs(previous=(1.0, 0.0))):
        v = pl.step(0.0, scene)
        assert np.isfinite(v).all() and math.hypot(*v) <= cfg.v_max


# ----------------------------------------------------------------------------- readings of S
def _inputs_with_world(rng, n_world: int) -> PlannerInputs:
    world = obstacles(
        rng.uniform(-1, 11, (n_world, 2)),
        rng.uniform(-2, 2, (n_world, 2)),
        rng.uniform(0.1, 0.5, n_world),
    )
    position = rng.uniform(1.0, 9.0, 2)
    seen = perceive(position, world, 3.0)
    return make_inputs(
        position=position,
        goal=rng.uniform(0, 20, 2),
        obs=seen,
        previous=rng.uniform(-3, 3, 2),
        world_obstacles=world,
    )


@pytest.mark.parametrize(
    "changes",
    [
        {"safety_speed": "speed"},
        {"safety_zero": "one"},
        {"repulsion_range": math.inf},
        {"repulsion_range": 2.0},
        {"repulsion_range": 6.0, "repulsion_measure": "centre"},
        {"repulsion_range": 2.0, "safety_speed": "speed", "safety_zero": "one"},
    ],
)
def test_readings_of_s_agree_with_the_reference_definitions(changes) -> None:
    """The compiled fitness equals Eq. 5 from fitness_terms under every reading of S."""
    rng = np.random.default_rng(11)
    cfg = PlannerConfig(weights=(0.5, 0.35, 0.15), **changes)
    for _ in range(30):
        inputs = _inputs_with_world(rng, int(rng.integers(0, 12)))
        cand = rng.uniform(-2.5, 2.5, (40, 2))
        cand[0] = 0.0
        ev = PaperEvaluator(cfg).bind(inputs).evaluate(cand)
        s, g, c = fitness_terms(cand, inputs, cfg.v_max, cfg)
        f = 0.5 * s + 0.35 * g + 0.15 * c
        ok = ev.feasible
        np.testing.assert_allclose(ev.fitness[ok], f[ok], rtol=0, atol=1e-12)


def test_default_readings_of_s_are_todays_fitness() -> None:
    """Naming the defaults changes no bit of the fitness."""
    rng = np.random.default_rng(12)
    plain = PlannerConfig(weights=(0.5, 0.35, 0.15))
    named = PlannerConfig(
        weights=(0.5, 0.35, 0.15), repulsion_range=None, safety_zero="zero", safety_speed="cosine"
    )
    for _ in range(20):
        inputs = _inputs_with_world(rng, int(rng.integers(0, 12)))
        cand = rng.uniform(-2.5, 2.5, (40, 2))
        a = PaperEvaluator(plain).bind(inputs).evaluate(cand)
        b = PaperEvaluator(named).bind(inputs).evaluate(cand)
        np.testing.assert_array_equal(a.fitness, b.fitness)
    assert not PaperEvaluator(plain).needs_world_obstacles


def test_safety_speed_scores_a_fast_escape_above_a_slow_one() -> None:
    obs = obstacles([5.0, 6.0], [0.0, 0.0], [0.2])  # R points to -y
    inputs = make_inputs(position=(5.0, 5.0), goal=(9.0, 5.0), obs=obs)
    away = np.array([[0.0, -0.5], [0.0, -3.0]])  # slow and fast, straight away from it
    cosine = PaperEvaluator(PlannerConfig(weights=(1.0, 0.0, 0.0))).bind(inputs).evaluate(away)
    speed = (
        PaperEvaluator(PlannerConfig(weights=(1.0, 0.0, 0.0), safety_speed="speed"))
        .bind(inputs)
        .evaluate(away)
    )
    assert cosine.fitness[0] == pytest.approx(cosine.fitness[1]) == pytest.approx(1.0)
    np.testing.assert_allclose(speed.fitness, [0.5 / 3.5, 3.0 / 3.5])


def test_repulsion_range_takes_the_world_obstacles_the_perception_left_out() -> None:
    near = obstacles([5.0, 7.0], [0.0, 0.0], [0.3])
    far = obstacles([[5.0, 7.0], [9.0, 5.0]], np.zeros((2, 2)), [0.3, 0.5])
    inputs = make_inputs(position=(5.0, 5.0), obs=near, world_obstacles=far)
    cand = np.array([[-1.0, 0.0], [1.0, 0.0]])
    cases = {
        None: [0.0, 0.0],  # the perceived obstacle alone: R along -y
        math.inf: None,  # both: R leans to -x, so -x scores above +x
        3.4: [0.0, 0.0],  # the far one's surface is 3.5 m away: left out
        3.5: None,
    }
    for rr, expected in cases.items():
        cfg = PlannerConfig(weights=(1.0, 0.0, 0.0), repulsion_range=rr)
        s, _, _ = fitness_terms(cand, inputs, cfg.v_max, cfg)
        if expected is not None:
            np.testing.assert_allclose(s, expected, atol=1e-12)
        else:
            assert s[0] > 0.0 > s[1]
    centre = PlannerConfig(repulsion_range=3.9, repulsion_measure="centre")
    assert len(planner_mod.repulsion_obstacles(inputs, centre)) == 1  # centre 4 m away
    # without world obstacles the range applies to the ones given
    alone = make_inputs(position=(5.0, 5.0), obs=far)
    assert len(planner_mod.repulsion_obstacles(alone, PlannerConfig(repulsion_range=3.4))) == 1
    assert PaperEvaluator(PlannerConfig(repulsion_range=2.0)).needs_world_obstacles


def test_a_constant_s_at_zero_repulsion_makes_the_same_decisions() -> None:
    """The GA ranks: S = 1 where R = 0 shifts every fitness alike and decides as S = 0."""
    zero = GAPlanner(PlannerConfig(weights=(0.5, 0.5, 0.0)), seed=3)
    one = GAPlanner(PlannerConfig(weights=(0.5, 0.5, 0.0), safety_zero="one"), seed=3)
    previous = None
    for k in range(5):
        # nothing perceived: R = 0
        step_in = make_inputs(position=(5.0, 5.0), goal=(8.0, 15.0), previous=previous)
        a, b = zero.step(k / 30, step_in), one.step(k / 30, step_in)
        np.testing.assert_array_equal(a, b)
        assert one.last_decision.fitness == pytest.approx(zero.last_decision.fitness + 0.5)
        previous = a
    assert np.hypot(*previous) > 1.0  # it does move toward the goal


def test_a_literal_nan_s_keeps_the_previous_output() -> None:
    """S = 0/0 where R = 0: every comparison fails and the first row, the previous output, wins."""
    cfg = PlannerConfig(weights=(0.5, 0.5, 0.0), safety_zero="nan")
    planner = GAPlanner(cfg, seed=3)
    still = planner.step(0.0, make_inputs(position=(5.0, 5.0), goal=(8.0, 15.0)))
    np.testing.assert_array_equal(still, [0.0, 0.0])  # first row: the measured velocity, 0
    prev = np.array([1.0, 0.5])
    v = planner.step(1 / 30, make_inputs(position=(5.0, 5.0), goal=(8.0, 15.0), previous=prev))
    np.testing.assert_array_equal(v, prev)
    # with an obstacle in R the fitness is defined again and the GA searches
    obs = obstacles([5.0, 3.0], [0.0, 0.0], [0.2])
    seen = make_inputs(position=(5.0, 5.0), goal=(8.0, 15.0), obs=obs, previous=prev)
    assert not np.array_equal(planner.step(2 / 30, seen), prev)


@pytest.mark.parametrize(
    "field,value",
    [
        ("repulsion_range", 0.0),
        ("repulsion_range", math.nan),
        ("repulsion_range", "all"),
        ("repulsion_measure", "edge"),
        ("safety_zero", "half"),
        ("safety_speed", "fast"),
    ],
)
def test_bad_readings_of_s_are_refused_by_name(field, value) -> None:
    with pytest.raises(ValueError, match=f"PlannerConfig.{field}"):
        PlannerConfig(**{field: value})
