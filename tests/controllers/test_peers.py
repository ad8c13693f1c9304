"""Tests of the peer planners: ORCA through pyrvo, DWA, straight-to-goal."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.peers import (
    DwaConfig,
    DwaPlanner,
    OrcaConfig,
    OrcaPlanner,
    StraightPlanner,
    make_peer,
)
from gaavoid_cosim.controllers.planner import PlannerConfig, PlannerInputs
from gaavoid_cosim.core.signals import Bounds, ObstacleSet

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)

needs_pyrvo = pytest.mark.skipif(
    __import__("importlib").util.find_spec("pyrvo") is None, reason="pyrvo not installed"
)


def scene(position, velocity, goal, obs=None, goal_half=None) -> PlannerInputs:
    return PlannerInputs(
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity, dtype=float),
        goal=np.asarray(goal, dtype=float),
        obstacles=obs if obs is not None else ObstacleSet.empty(),
        bounds=PLANE,
        goal_half=goal_half,
    )


def one_obstacle(p, v, r=0.25) -> ObstacleSet:
    return ObstacleSet(np.array([p], float), np.array([v], float), np.array([r]))


def closest_approach(v, position, obs: ObstacleSet) -> float:
    """Smallest future centre distance at constant velocities, m (independent of ORCA)."""
    d = obs.positions[0] - position
    w = v - obs.velocities[0]
    t = max(0.0, float(d @ w) / float(w @ w)) if w @ w > 0 else 0.0
    return float(np.linalg.norm(d - w * t))


def test_missing_pyrvo_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(ImportError, match=r"pip install 'gaavoid-cosim\[peers\]'"):
        OrcaPlanner()


@pytest.mark.parametrize(
    "field,value",
    [
        ("v_max", 0.0),
        ("robot_radius", -1.0),
        ("time_horizon", math.inf),
        ("max_neighbors", 0),
        ("responsibility", "half"),
        ("frame_period", 0.0),
    ],
)
def test_orca_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        OrcaConfig(**{field: value})


def test_straight_goes_to_goal_at_vmax():
    pl = StraightPlanner(3.5)
    v = pl.step(0.0, scene((1.0, 1.0), (0.0, 0.0), (4.0, 5.0)))
    np.testing.assert_allclose(v, 3.5 * np.array([0.6, 0.8]), rtol=1e-9)
    assert pl.last_decision.source == "straight"
    np.testing.assert_array_equal(pl.step(0.0, scene((4.0, 5.0), (0, 0), (4.0, 5.0))), [0, 0])
    with pytest.raises(ValueError, match="v_max"):
        StraightPlanner(-1.0)


def test_make_peer_names():
    assert isinstance(make_peer("straight", PlannerConfig(v_max=2.0)), StraightPlanner)
    dwa = make_peer("dwa", PlannerConfig(v_max=2.0), reference_period=10)
    assert isinstance(dwa, DwaPlanner)
    assert dwa.config.v_max == 2.0 and dwa.config.lead == 3.0
    with pytest.raises(ValueError, match="unknown peer"):
        make_peer("nope")


@needs_pyrvo
def test_orca_free_space_heads_to_goal():
    v = OrcaPlanner().step(0.0, scene((5.0, 5.0), (0.0, 1.0), (5.0, 19.0)))
    np.testing.assert_allclose(v, [0.0, 3.5], atol=1e-5)


@needs_pyrvo
def test_orca_full_responsibility_clears_a_head_on_obstacle():
    obs = one_obstacle((5.0, 9.0), (0.0, -2.0))
    inputs = scene((5.0, 5.0), (0.0, 3.5), (5.0, 19.0), obs)
    combined = 0.57 + 0.25
    full = OrcaPlanner(OrcaConfig(responsibility="full")).step(0.0, inputs)
    half = OrcaPlanner(OrcaConfig(responsibility="reciprocal")).step(0.0, inputs)
    assert np.hypot(*full) <= 3.5 + 1e-9 and np.hypot(*half) <= 3.5 + 1e-9
    # the robot alone leaves the velocity obstacle (to float32 precision) ...
    assert closest_approach(full, inputs.position, obs) >= combined * (1.0 - 1e-4)
    # ... while with RVO2's sharing it leaves only half and still meets the obstacle
    assert closest_approach(half, inputs.position, obs) < combined
    assert abs(full[0]) > abs(half[0]) > 0.0


@needs_pyrvo
def test_orca_keeps_the_footprint_inside_the_walls():
    # 0.1 m between the footprint and the right wall, goal beyond it
    v = OrcaPlanner().step(0.0, scene((9.5, 10.0), (3.0, 0.0), (9.9, 10.0)))
    assert v[0] <= 0.1 / OrcaConfig().time_horizon_walls + 1e-4


@needs_pyrvo
def test_orca_runs_in_the_stack(reference_fmu: Path):
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    result = run(RunConfig(planner="orca", seed=1, plant=reference_fmu, duration=1.0))
    assert result.error is None
    assert np.all(np.isfinite(result.log["v_plan_x"]))
    assert result.log["y"][-1] > result.log["y"][0]  # drives toward the goal


@needs_pyrvo
def test_an_orca_decision_depends_on_its_inputs_only():
    # Decisions taken before must not change the next one (a reused RVO2 simulator did).
    crowd = ObstacleSet(
        np.array([[5.0, 8.0], [6.0, 7.0], [4.0, 9.0]]),
        np.array([[0.0, -2.0], [-1.0, 0.0], [1.0, -1.0]]),
        np.array([0.25, 0.5, 0.25]),
    )
    later = scene((5.0, 6.0), (0.5, 3.0), (5.0, 19.0), one_obstacle((5.2, 8.5), (0.0, -1.0)))
    used = OrcaPlanner()
    for k in range(20):
        used.step(k / 30, scene((5.0, 5.0 + 0.05 * k), (0.0, 3.0), (5.0, 19.0), crowd))
    np.testing.assert_array_equal(used.step(1.0, later), OrcaPlanner().step(1.0, later))


@needs_pyrvo
def test_orca_runs_are_reproducible(reference_fmu: Path):
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    config = RunConfig(planner="orca", seed=3, plant=reference_fmu, duration=6.0)
    first, again = run(config), run(config)
    np.testing.assert_array_equal(first.log["v_plan_x"], again.log["v_plan_x"])
    np.testing.assert_array_equal(first.log["x"], again.log["x"])


# ----------------------------------------------------------------------------- DWA
@pytest.mark.parametrize(
    "field,value",
    [
        ("v_max", 0.0),
        ("accel", -1.0),
        ("w_max", math.nan),
        ("horizon", math.inf),
        ("dt", 5.0),  # longer than the horizon
        ("n_speeds", 0),
        ("n_turns", 4),  # even: 0 rad/s not sampled
        ("n_turns", 2.0),
        ("margin", -0.1),
        ("lead", -1.0),
        ("w_heading", True),
    ],
)
def test_dwa_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        DwaConfig(**{field: value})


def test_dwa_config_rejects_all_zero_weights():
    with pytest.raises(ValueError, match="w_heading, w_clearance and w_speed"):
        DwaConfig(w_heading=0.0, w_clearance=0.0, w_speed=0.0)


def drive(planner, obs: ObstacleSet, position, speed, course, goal, seconds, h=1.0 / 30.0):
    """A kinematic robot that follows the planner's command within the DWA's own limits.

    Speed toward the commanded speed by at most ``accel h`` per frame, course
    toward the commanded direction by at most ``w_max h``; obstacles move
    straight (the plane is large enough that they do not bounce here).
    Returns the path ``(T, 2)``, the obstacle paths ``(T, N, 2)`` and the speeds.
    """
    c = DwaConfig()  # the limits of the kinematic robot (the DWA's defaults)
    p = np.asarray(position, float)
    path, obs_path, speeds = [p.copy()], [obs.positions.copy()], [speed]
    planner.reset(0)
    for k in range(int(round(seconds / h))):
        now = ObstacleSet(obs.positions + obs.velocities * k * h, obs.velocities, obs.radii)
        v = speed * np.array([math.cos(course), math.sin(course)])
        goal_half = np.array([0.5, 0.5])
        cmd = planner.step(k * h, scene(p, v, goal, now, goal_half))
        target = math.hypot(*cmd)
        speed += float(np.clip(target - speed, -c.decel * h, c.accel * h))
        if target > 1e-9:
            turn = math.remainder(math.atan2(cmd[1], cmd[0]) - course, 2 * math.pi)
            course += float(np.clip(turn, -c.w_max * h, c.w_max * h))
        p = p + speed * h * np.array([math.cos(course), math.sin(course)])
        path.append(p.copy())
        obs_path.append(obs.positions + obs.velocities * (k + 1) * h)
        speeds.append(speed)
        if abs(p[0] - goal[0]) <= 0.5 and abs(p[1] - goal[1]) <= 0.5:
            break
    return np.array(path), np.array(obs_path), np.array(speeds)


def test_dwa_avoids_a_head_on_obstacle():
    # the robot drives at 3 m/s toward an obstacle coming straight at it at 2 m/s
    obs = one_obstacle((5.0, 11.0), (0.0, -2.0))
    planner = DwaPlanner(DwaConfig(lead=0.0))
    path, obs_path, _ = drive(planner, obs, (5.0, 3.0), 3.0, math.pi / 2, (5.0, 19.0), 4.0)
    gap = np.hypot(*(path - obs_path[:, 0]).T) - 0.25 - planner.config.robot_radius
    assert gap.min() > 0.0
    # the same robot driving straight at the goal hits it
    straight = StraightPlanner(3.5)
    s_path, s_obs, _ = drive(straight, obs, (5.0, 3.0), 3.0, math.pi / 2, (5.0, 19.0), 4.0)
    s_gap = np.hypot(*(s_path - s_obs[:, 0]).T) - 0.25 - planner.config.robot_radius
    assert s_gap.min() < 0.0
    assert planner.last_decision is not None and planner.last_decision.source == "dwa"


def test_dwa_reaches_the_goal_in_an_empty_world():
    planner = DwaPlanner(DwaConfig(lead=0.0))
    path, _, speeds = drive(planner, ObstacleSet.empty(), (5.0, 1.0), 0.0, 0.0, (5.0, 19.0), 20.0)
    end = path[-1]
    assert abs(end[0] - 5.0) <= 0.5 and abs(end[1] - 19.0) <= 0.5
    assert speeds.max() > 3.0  # it speeds up to near v_max (3.5 m/s) on the way
    # it turned from facing +x to the goal within the course-rate limit
    assert np.all(speeds <= planner.config.v_max + 1e-12)


def test_dwa_keeps_within_its_window_and_leads_the_filter():
    c = DwaConfig()  # lead 3 frames
    planner = DwaPlanner(c)
    v = planner.step(0.0, scene((5.0, 5.0), (0.0, 2.0), (5.0, 19.0), goal_half=np.ones(2) * 0.5))
    # the chosen speed is at most 2 + accel h; the command leads it by (1 + lead) periods
    assert math.hypot(*v) <= 2.0 + c.accel * c.frame_period * (1 + c.lead) + 1e-12
    assert math.hypot(*v) > 2.0  # free space: it speeds up
    np.testing.assert_allclose(math.atan2(v[1], v[0]), math.pi / 2, atol=1e-12)


def test_dwa_with_no_admissible_command_reports_a_fallback():
    # walled in: the footprint touches the top wall and an obstacle sits on it
    obs = one_obstacle((5.0, 18.9), (0.0, -1.0), r=0.5)
    planner = DwaPlanner()
    planner.step(0.0, scene((5.0, 17.8), (0.0, 3.5), (5.0, 10.0), obs))
    d = planner.last_decision
    assert d is not None and d.source == "longest_ttc" and d.fallback_used and not d.feasible


def test_dwa_decisions_repeat_bit_for_bit():
    crowd = ObstacleSet(
        np.array([[5.0, 8.0], [6.0, 7.0], [4.0, 9.0]]),
        np.array([[0.0, -2.0], [-1.0, 0.0], [1.0, -1.0]]),
        np.array([0.25, 0.5, 0.25]),
    )
    inputs = scene((5.0, 5.0), (0.3, 2.5), (5.0, 19.0), crowd)
    used = DwaPlanner()
    for k in range(10):
        used.step(k / 30, scene((5.0, 4.0 + 0.1 * k), (0.0, 2.0), (5.0, 19.0), crowd))
    np.testing.assert_array_equal(used.step(1.0, inputs), DwaPlanner().step(1.0, inputs))


def test_dwa_runs_in_the_stack_and_repeats(reference_fmu: Path):
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    config = RunConfig(planner="dwa", seed=3, plant=reference_fmu, duration=3.0)
    first, again = run(config), run(config)
    assert first.error is None
    assert first.log["y"][-1] > first.log["y"][0] + 0.5  # drives toward the goal
    np.testing.assert_array_equal(first.log["v_plan_x"], again.log["v_plan_x"])
    np.testing.assert_array_equal(first.log["x"], again.log["x"])
