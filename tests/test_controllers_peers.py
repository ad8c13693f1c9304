"""Tests of the peer planners: ORCA through pyrvo, straight-to-goal."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.peers import OrcaConfig, OrcaPlanner, StraightPlanner, make_peer
from gaavoid_cosim.controllers.planner import PlannerConfig, PlannerInputs
from gaavoid_cosim.core.signals import Bounds, ObstacleSet

PLANE = Bounds(0.0, 10.0, 0.0, 20.0)

needs_pyrvo = pytest.mark.skipif(
    __import__("importlib").util.find_spec("pyrvo") is None, reason="pyrvo not installed"
)


def scene(position, velocity, goal, obs=None) -> PlannerInputs:
    return PlannerInputs(
        position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity, dtype=float),
        goal=np.asarray(goal, dtype=float),
        obstacles=obs if obs is not None else ObstacleSet.empty(),
        bounds=PLANE,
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
    with pytest.raises(ValueError, match="unknown peer"):
        make_peer("dwa")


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
