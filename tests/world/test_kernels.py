"""The world's compiled per-frame kernels compute what the numpy forms they replace compute."""

from __future__ import annotations

import numpy as np
import pytest

from gaavoid_cosim.world import World, load_scenario
from gaavoid_cosim.world.kernels import perceive_select, step_in_place
from gaavoid_cosim.world.runtime import fold_motion


def test_stepping_in_place_is_fold_motion_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    n = 40
    lo = rng.uniform(0.1, 0.5, size=(n, 2))
    hi = lo + rng.uniform(0.5, 10.0, size=(n, 2))
    pos = rng.uniform(lo, hi)
    vel = rng.normal(scale=3.0, size=(n, 2))
    for h in (1 / 30, 0.7, 5.0, 123.4):  # from a fraction of a wall to many walls per step
        want_pos, want_vel = fold_motion(pos, vel, lo, hi, np.array([h]))
        got_pos, got_vel = pos.copy(), vel.copy()
        step_in_place(got_pos, got_vel, lo, hi, h)
        assert got_pos.tobytes() == want_pos[0].tobytes()
        assert got_vel.tobytes() == want_vel[0].tobytes()
        assert np.any(got_vel != vel)  # some disk bounced


@pytest.mark.parametrize("surface", [True, False])
def test_perception_keeps_the_obstacles_the_numpy_distance_keeps(surface: bool) -> None:
    rng = np.random.default_rng(5)
    n = 60
    pos = rng.uniform(0, 20, size=(n, 2))
    vel = rng.normal(size=(n, 2))
    radii = rng.uniform(0.1, 0.6, size=n)
    out = (np.empty((n, 2)), np.empty((n, 2)), np.empty(n))
    for px, py in rng.uniform(0, 20, size=(20, 2)):
        dist = np.hypot(pos[:, 0] - px, pos[:, 1] - py) - (radii if surface else 0.0)
        keep = dist <= 4.0
        k = perceive_select(pos, vel, radii, float(px), float(py), 4.0, surface, *out)
        assert k == np.count_nonzero(keep)
        np.testing.assert_array_equal(out[0][:k], pos[keep])
        np.testing.assert_array_equal(out[1][:k], vel[keep])
        np.testing.assert_array_equal(out[2][:k], radii[keep])


def test_the_world_perceives_and_tests_the_goal_as_its_scenario_says() -> None:
    scenario = load_scenario("paper")
    world = World(scenario, seed=2)
    everything = world.obstacles()
    rng = np.random.default_rng(0)
    goal = scenario.goal
    for _ in range(50):
        p = rng.uniform([0, 0], [scenario.plane.width, scenario.plane.length])
        seen = world.perceive(p)
        dist = np.hypot(*(everything.positions - p).T) - everything.radii
        keep = dist <= scenario.perception.range
        np.testing.assert_array_equal(seen.positions, everything.positions[keep])
        np.testing.assert_array_equal(seen.radii, everything.radii[keep])
        seen.positions[:] = -1.0  # what perception hands out is the caller's own
        assert world.goal_reached(p) == goal.contains(p)
    centre, half = np.asarray(goal.center), goal.half_extents
    for corner in (centre + half, centre - half, centre + [half[0], -half[1]]):
        assert world.goal_reached(corner) and goal.contains(corner)  # the box is closed
    assert not world.goal_reached(centre + half + 1e-9)
    np.testing.assert_array_equal(world.obstacles().positions, everything.positions)
    with pytest.raises(ValueError, match=r"position must have shape \(2,\)"):
        world.perceive([1.0, 2.0, 3.0])


def test_the_log_copy_of_the_centres_is_the_world_s_state() -> None:
    world = World(load_scenario("paper"), seed=1)
    out = np.zeros((world.n_obstacles, 2))
    world.copy_positions(out)
    np.testing.assert_array_equal(out, world.obstacles().positions)
    world.step(1 / 30)
    assert np.any(out != world.obstacles().positions)  # a copy, not a view
