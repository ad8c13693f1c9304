"""Tests of gaavoid_cosim.world: scenario files, spawning, motion, perception, goal."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core.signals import Bounds
from gaavoid_cosim.world import (
    Scenario,
    ScenarioError,
    World,
    list_scenarios,
    load_scenario,
)

# --------------------------------------------------------------------------- helpers


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _to_toml(data: dict) -> str:
    """A small TOML writer for scenario-shaped dicts (tomllib only reads)."""
    lines = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict | list)}
    scalars.update({k: v for k, v in data.items() if isinstance(v, list) and not v})
    for key, value in scalars.items():
        lines.append(f"{key} = {_toml_value(value)}")
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for entry in value:
                lines.append(f"[[{key}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
        elif isinstance(value, list) and value:
            lines.insert(0, f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper")


@pytest.fixture
def paper_dict(paper) -> dict:
    return copy.deepcopy(paper.to_dict())


def _small(**overrides) -> Scenario:
    """A 4 x 4 m plane with one obstacle group, for motion tests."""
    data = {
        "plane": {"width": 4.0, "length": 4.0},
        "robot": {"start": [1.0, 1.0], "course": 0.0, "footprint": [0.8, 0.8]},
        "goal": {"center": [3.0, 3.0], "size": [0.5, 0.5]},
        "obstacles": [{"count": 5, "radius": 0.25, "speeds": [1.0, 2.0]}],
        "spawn": {"clearance": 0.0, "seed": 0},
        "perception": {"range": 4.0},
        "run": {"timeout": 60.0, "frame_rate": 30.0},
    }
    for section, values in overrides.items():
        if isinstance(values, dict):
            data[section].update(values)
        else:
            data[section] = values
    return Scenario.from_dict(data, name="small")


def _reference_bounce(p, v, lo, hi, duration):
    """Event-driven straight-line motion with specular wall hits (an independent reference)."""
    p, v = np.array(p, float), np.array(v, float)
    left = duration
    while left > 0:
        hit = np.full(2, np.inf)
        for a in range(2):
            if v[a] > 0:
                hit[a] = (hi[a] - p[a]) / v[a]
            elif v[a] < 0:
                hit[a] = (lo[a] - p[a]) / v[a]
        dt = min(left, hit.min())
        p = p + v * dt
        left -= dt
        for a in range(2):
            if hit[a] == dt and left > 0:
                v[a] = -v[a]
    return p, v


# --------------------------------------------------------------------------- packaged files


def test_packaged_scenarios_are_listed_and_load():
    names = list_scenarios()
    assert {"paper", "dense"} <= set(names)
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name
        assert name in scenario.source


def test_paper_scenario_matches_the_paper(paper):
    assert (paper.plane.width, paper.plane.length) == (10.0, 20.0)
    assert paper.robot.footprint == (0.8, 0.8)
    assert paper.robot.start == (5.0, 1.0) and paper.goal.center == (5.0, 19.0)
    assert paper.robot.course == pytest.approx(np.pi / 2)
    groups = [(g.count, g.radius, set(g.speeds)) for g in paper.obstacles]
    assert groups == [(9, 0.25, {1.0, 2.0}), (6, 0.2, {1.0, 2.0})]
    assert paper.perception.range == 4.0
    assert (paper.run.timeout, paper.run.frame_rate) == (60.0, 30.0)
    assert paper.run.frame_period == pytest.approx(1 / 30)


def test_dense_is_the_paper_with_three_times_the_obstacles(paper):
    dense = load_scenario("dense")
    assert [g.count for g in dense.obstacles] == [3 * g.count for g in paper.obstacles]
    assert [g.radius for g in dense.obstacles] == [g.radius for g in paper.obstacles]
    for section in ("plane", "robot", "goal", "spawn", "perception", "run"):
        assert getattr(dense, section) == getattr(paper, section)


def test_dict_round_trip_and_file_round_trip(paper, paper_dict, tmp_path):
    assert Scenario.from_dict(paper_dict) == paper
    path = tmp_path / "copy_of_paper.toml"
    paper_dict.pop("name")
    path.write_text(_to_toml(paper_dict))
    loaded = load_scenario(path)
    assert loaded.name == "copy_of_paper"  # the stem when the file has no name
    assert loaded.source == str(path)
    assert loaded.plane == paper.plane and loaded.obstacles == paper.obstacles
    assert load_scenario(str(path)) == loaded


def test_optional_keys_take_their_defaults(paper_dict):
    del paper_dict["spawn"]["seed"]
    del paper_dict["perception"]["measure"]
    del paper_dict["description"]
    for group in paper_dict["obstacles"]:
        del group["name"]
    scenario = Scenario.from_dict(paper_dict)
    assert scenario.spawn.seed == 0 and scenario.perception.measure == "surface"
    assert scenario.description == "" and scenario.obstacles[0].name == ""


def test_no_obstacles_and_empty_groups_are_allowed(paper_dict):
    paper_dict["obstacles"] = []
    assert Scenario.from_dict(paper_dict).n_obstacles == 0
    paper_dict["obstacles"] = [{"count": 0, "radius": 0.3, "speeds": [1.0]}]
    world = World(Scenario.from_dict(paper_dict))
    assert len(world.obstacles()) == 0 and len(world.perceive([5.0, 5.0])) == 0
    world.step(0.1)
    assert world.time == pytest.approx(0.1)


def test_integers_are_accepted_for_floats(paper_dict):
    paper_dict["plane"]["width"] = 10
    paper_dict["obstacles"][0]["speeds"] = [1, 2]
    scenario = Scenario.from_dict(paper_dict)
    assert isinstance(scenario.plane.width, float) and scenario.obstacles[0].speeds == (1.0, 2.0)


# --------------------------------------------------------------------------- validation


def _set(path, value):
    def mutate(d):
        target = d
        for part in path[:-1]:
            target = target[part]
        target[path[-1]] = value

    return mutate


def _delete(path):
    def mutate(d):
        target = d
        for part in path[:-1]:
            target = target[part]
        del target[path[-1]]

    return mutate


BAD = [
    # (mutation, key named in the error, words in the message)
    (_set(("colour",), "red"), "colour", "unknown key"),
    (_set(("plane", "depth"), 3.0), "plane.depth", "unknown key"),
    (_set(("obstacles", 1, "colour"), "red"), "obstacles[1].colour", "unknown key"),
    (_set(("run", "frame_rate"), -30.0), "run.frame_rate", "in [1, 1,000] Hz"),
    (_set(("run", "timeout"), 0.0), "run.timeout", "in (0, 1,000,000] s"),
    (_set(("plane", "width"), 0.0), "plane.width", "in (0, 10,000] m"),
    (_set(("plane", "length"), -20.0), "plane.length", "in (0, 10,000] m"),
    (_set(("plane", "width"), "10"), "plane.width", "must be a number"),
    (_set(("plane", "width"), True), "plane.width", "must be a number"),
    (_set(("plane", "width"), float("nan")), "plane.width", "in (0, 10,000] m"),
    (_set(("obstacles", 0, "radius"), 0.0), "obstacles[0].radius", "in [0.001, 5,000] m"),
    (_set(("obstacles", 1, "radius"), -0.2), "obstacles[1].radius", "in [0.001, 5,000] m"),
    (_set(("obstacles", 0, "radius"), 5.0), "obstacles[0].radius", "diameter"),
    (_set(("obstacles", 1, "count"), -1), "obstacles[1].count", ">= 0"),
    (_set(("obstacles", 1, "count"), 2.5), "obstacles[1].count", "integer"),
    (_set(("obstacles", 0, "speeds"), [1.0, 0.0]), "obstacles[0].speeds", "in (0, 100] m/s"),
    (_set(("obstacles", 0, "speeds"), [1.0, -2.0]), "obstacles[0].speeds", "in (0, 100] m/s"),
    (_set(("obstacles", 0, "speeds"), []), "obstacles[0].speeds", "empty"),
    (_set(("obstacles", 0, "speeds"), 2.0), "obstacles[0].speeds", "array"),
    (_set(("obstacles", 0, "speeds"), ["fast"]), "obstacles[0].speeds", "numbers"),
    (_delete(("obstacles", 0, "radius")), "obstacles[0].radius", "missing"),
    (_set(("obstacles",), 3), "obstacles", "array of tables"),
    (_set(("goal", "center"), [5.0, 25.0]), "goal.center", "inside the plane"),
    (_set(("goal", "center"), [9.8, 10.0]), "goal.center", "inside the plane"),
    (_set(("goal", "size"), [1.0, 0.0]), "goal.size", "in (0, 10,000] m"),
    (_set(("robot", "start"), [5.0, -1.0]), "robot.start", "inside the plane"),
    (_set(("robot", "start"), [12.0, 5.0]), "robot.start", "inside the plane"),
    (_set(("robot", "start"), [5.0, 0.3]), "robot.start", "circumscribed"),
    (_set(("robot", "start"), [5.0, 19.0]), "robot.start", "inside the goal box"),
    (_set(("robot", "start"), [5.0]), "robot.start", "2 elements"),
    (_set(("robot", "footprint"), [0.8, -0.8]), "robot.footprint", "in [0.01, 100] m"),
    (_set(("robot", "course"), "north"), "robot.course", "must be a number"),
    (_set(("perception", "range"), 0.0), "perception.range", "in (0, inf] m"),
    (_set(("perception", "measure"), "edge"), "perception.measure", "one of"),
    (_set(("spawn", "clearance"), -1.0), "spawn.clearance", "in [0, 10,000] m"),
    (_set(("spawn", "seed"), -1), "spawn.seed", "in [0, 4,294,967,296)"),
    (_set(("spawn", "seed"), 1.5), "spawn.seed", "integer"),
    (_set(("spawn", "clearance"), 30.0), "obstacles[0]", "no position"),
    (_set(("spawn", "start_free_time"), -0.1), "spawn.start_free_time", "in [0, 1,000,000] s"),
    (_set(("spawn", "start_free_time"), float("nan")), "spawn.start_free_time", "in [0, 1"),
    (_set(("spawn", "start_free_time"), float("inf")), "spawn.start_free_time", "in [0, 1"),
    (_set(("spawn", "start_free_time"), True), "spawn.start_free_time", "must be a number"),
    (_set(("spawn", "start_free_time"), 61.0), "spawn.start_free_time", "run.timeout"),
    (_delete(("run",)), "run", "missing"),
    (_delete(("plane", "length")), "plane.length", "missing"),
    (_set(("plane",), 10.0), "plane", "must be a table"),
    (_set(("name",), 3), "name", "must be a string"),
]


@pytest.mark.parametrize("mutate, key, words", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_invalid_scenario_files_name_the_file_and_key(paper_dict, tmp_path, mutate, key, words):
    mutate(paper_dict)
    path = tmp_path / "bad.toml"
    path.write_text(_to_toml(paper_dict))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.key == key
    assert err.source == str(path)
    text = str(err)
    assert str(path) in text and key in text and words in text


def test_from_dict_errors_name_the_source(paper_dict):
    paper_dict["obstacles"][1]["radius"] = -0.5
    with pytest.raises(ScenarioError, match=r"here\.toml: obstacles\[1\]\.radius = -0\.5"):
        Scenario.from_dict(paper_dict, source="here.toml")


def test_value_is_shown_in_the_message(paper_dict):
    paper_dict["obstacles"][0]["speeds"] = [1.0, 0.0]
    with pytest.raises(ScenarioError, match=r"speeds = \[1\.0, 0\.0\]"):
        Scenario.from_dict(paper_dict)


def test_invalid_toml_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[plane\nwidth = 10\n")
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(path)


def test_unknown_packaged_name_lists_the_available_ones():
    with pytest.raises(ScenarioError, match="available: .*paper"):
        load_scenario("no-such-scenario")


def test_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_scenario(tmp_path / "absent.toml")


def test_sections_validate_on_direct_construction(paper):
    from dataclasses import replace

    with pytest.raises(ScenarioError, match="plane.width"):
        replace(paper.plane, width=-1.0)
    with pytest.raises(ScenarioError, match="goal.center"):
        replace(paper, goal=replace(paper.goal, center=(5.0, 30.0)))


def test_groups_that_cannot_be_packed_fail_in_the_world():
    # Twelve disks of r 0.5 m (9.4 m^2, 59 % of the plane) leave too little room for a
    # random placement in a 4 x 4 m plane: the World's sampler gives up, naming the group.
    scenario = _small(obstacles=[{"count": 12, "radius": 0.5, "speeds": [1.0]}])
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.count = 12: could not place"):
        World(scenario, seed=0)


def test_obstacles_that_cannot_fit_are_refused_at_load_time():
    # Twenty disks of r 0.5 m cover 15.7 m^2 of a 16 m^2 plane: refused before any sampling.
    with pytest.raises(ScenarioError, match=r"cover 15\.71 m2 together, more than 90% of"):
        _small(obstacles=[{"count": 20, "radius": 0.5, "speeds": [1.0]}])
    # an absurd count is refused at once too, with the number (no array of that size is made)
    with pytest.raises(ScenarioError, match=r"1,000,000,000,000 obstacles in all, more than"):
        _small(obstacles=[{"count": 10**12, "radius": 0.001, "speeds": [1.0]}])


@pytest.mark.parametrize(
    ("run", "message"),
    [
        ({"frame_rate": 1000.0, "timeout": 10_000.0}, r"10000 s at this rate would be 10,000,000"),
        (
            {"frame_rate": 1.0, "timeout": 0.4},
            r"frame period 1 s is longer than run.timeout = 0.4 s",
        ),
        ({"timeout": 1e6}, r"would be 30,000,000 frames"),
    ],
)
def test_absurd_frame_counts_are_refused_with_the_number(run, message):
    with pytest.raises(ScenarioError, match=r"run\.frame_rate = .*" + message):
        _small(run=run)


@pytest.mark.parametrize(
    "obstacles",
    [
        [],
        [
            {"count": 0, "radius": 0.25, "speeds": [1.0]},
            {"count": 0, "radius": 0.2, "speeds": [2.0]},
        ],
    ],
    ids=["no groups", "every count 0"],
)
def test_a_scenario_without_obstacles_works_everywhere(obstacles):
    """Documented as valid: loads, builds a world, moves, perceives and logs nothing."""
    scenario = _small(obstacles=obstacles)
    world = World(scenario, seed=3)
    world.step(0.5)
    obs = world.obstacles()
    assert obs.positions.shape == (0, 2) and obs.velocities.shape == (0, 2)
    assert obs.radii.shape == (0,)
    seen = world.perceive(np.array([1.0, 1.0]))
    assert len(seen.radii) == 0


# --------------------------------------------------------------------------- spawning


@pytest.mark.parametrize("name", ["paper", "dense"])
def test_spawn_respects_walls_clearance_and_separation(name):
    scenario = load_scenario(name)
    start = np.asarray(scenario.robot.start)
    for seed in range(15):
        world = World(scenario, seed)
        obs = world.obstacles()
        p, r = obs.positions, obs.radii
        assert len(obs) == scenario.n_obstacles
        assert np.all(p - r[:, None] >= 0)
        assert np.all(p + r[:, None] <= [scenario.plane.width, scenario.plane.length])
        clear = scenario.spawn.clearance
        assert np.all(np.linalg.norm(p - start, axis=1) - r >= clear)
        box_gap = np.maximum(np.abs(p - scenario.goal.center) - scenario.goal.half_extents, 0)
        assert np.all(np.linalg.norm(box_gap, axis=1) - r >= clear)
        gaps = np.linalg.norm(p[:, None] - p[None], axis=2) - (r[:, None] + r[None])
        np.fill_diagonal(gaps, np.inf)
        assert np.all(gaps >= 0)
        speeds = np.linalg.norm(obs.velocities, axis=1)
        for g, group in enumerate(scenario.obstacles):
            sel = scenario.obstacle_groups() == g
            np.testing.assert_allclose(r[sel], group.radius)
            assert np.all(np.isclose(speeds[sel][:, None], group.speeds).any(axis=1))


def test_spawn_draws_speeds_and_headings_from_their_distributions():
    scenario = load_scenario("dense")
    velocities = np.concatenate([World(scenario, s).obstacles().velocities for s in range(40)])
    headings = np.arctan2(velocities[:, 1], velocities[:, 0])
    speeds = np.linalg.norm(velocities, axis=1)
    # 1800 draws: both speeds appear about equally, headings have no preferred direction.
    assert 0.45 < np.mean(np.isclose(speeds, 2.0)) < 0.55
    assert abs(np.mean(np.exp(1j * headings))) < 0.06
    counts, _ = np.histogram(headings, bins=8, range=(-np.pi, np.pi))
    assert counts.min() > 0.8 * len(headings) / 8


def test_same_seed_same_world_and_reset(paper):
    a, b = World(paper, 11), World(paper, 11)
    np.testing.assert_array_equal(a.obstacles().positions, b.obstacles().positions)
    np.testing.assert_array_equal(a.obstacles().velocities, b.obstacles().velocities)
    c = World(paper, 12)
    assert not np.allclose(a.obstacles().positions, c.obstacles().positions)
    start = a.obstacles()
    for _ in range(10):
        a.step(1 / 30)
    assert a.time == pytest.approx(10 / 30)
    a.reset()
    assert a.time == 0.0 and a.seed == 11
    np.testing.assert_array_equal(a.obstacles().positions, start.positions)
    a.reset(seed=12)
    assert a.seed == 12
    np.testing.assert_array_equal(a.obstacles().positions, c.obstacles().positions)


def test_default_seed_comes_from_the_scenario(paper_dict):
    paper_dict["spawn"]["seed"] = 5
    scenario = Scenario.from_dict(paper_dict)
    np.testing.assert_array_equal(
        World(scenario).obstacles().positions, World(scenario, 5).obstacles().positions
    )
    assert World(scenario).seed == 5


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_raises(paper, seed):
    with pytest.raises(ValueError, match="seed"):
        World(paper, seed)


# --------------------------------------------------------------------------- motion


def test_straight_line_motion_away_from_walls(paper):
    world = World(paper, 2)
    before = world.obstacles()
    h = 1e-3
    world.step(h)
    after = world.obstacles()
    np.testing.assert_allclose(after.positions, before.positions + h * before.velocities)
    np.testing.assert_array_equal(after.velocities, before.velocities)


@pytest.mark.parametrize("duration", [0.37, 1.0, 2.9, 7.5])
def test_one_long_step_matches_an_event_driven_reference(duration):
    scenario = _small()
    world = World(scenario, 3)
    obs = world.obstacles()
    world.step(duration)
    got = world.obstacles()
    for j in range(len(obs)):
        r = obs.radii[j]
        p, v = _reference_bounce(
            obs.positions[j], obs.velocities[j], [r, r], [4 - r, 4 - r], duration
        )
        np.testing.assert_allclose(got.positions[j], p, atol=1e-9)
        np.testing.assert_allclose(got.velocities[j], v, atol=1e-12)
    assert world.time == pytest.approx(duration)


def test_step_length_does_not_change_the_trajectory():
    coarse, fine = World(_small(), 4), World(_small(), 4)
    for _ in range(10):
        coarse.step(0.3)
    for _ in range(300):
        fine.step(0.01)
    np.testing.assert_allclose(coarse.obstacles().positions, fine.obstacles().positions, atol=1e-9)
    np.testing.assert_allclose(coarse.obstacles().velocities, fine.obstacles().velocities)


def test_obstacles_stay_inside_and_keep_their_speed():
    world = World(load_scenario("dense"), 9)
    speed0 = np.linalg.norm(world.obstacles().velocities, axis=1)
    r = world.radii
    for _ in range(900):
        world.step(1 / 30)
        p = world.obstacles().positions
        assert np.all(p[:, 0] >= r) and np.all(p[:, 0] <= 10 - r)
        assert np.all(p[:, 1] >= r) and np.all(p[:, 1] <= 20 - r)
    np.testing.assert_allclose(np.linalg.norm(world.obstacles().velocities, axis=1), speed0)
    assert world.time == pytest.approx(30.0)


def test_a_wall_crossing_step_reflects_the_normal_component():
    scenario = _small(obstacles=[{"count": 1, "radius": 0.25, "speeds": [2.0]}])
    lo, hi = 0.25, 4 - 0.25
    for seed in range(50):  # find a spawn that meets an x wall well before a y wall
        world = World(scenario, seed)
        p, v = world.obstacles().positions[0], world.obstacles().velocities[0]
        t_x = ((hi if v[0] > 0 else lo) - p[0]) / v[0]
        t_y = ((hi if v[1] > 0 else lo) - p[1]) / v[1]
        if t_x + 0.05 < t_y:
            break
    else:
        raise AssertionError("no seed in 0..49 meets an x wall first")
    wall = hi if v[0] > 0 else lo
    world.step(t_x + 0.02)
    q, u = world.obstacles().positions[0], world.obstacles().velocities[0]
    assert u[0] == pytest.approx(-v[0]) and u[1] == pytest.approx(v[1])
    assert q[0] == pytest.approx(wall - v[0] * 0.02)
    assert q[1] == pytest.approx(p[1] + v[1] * (t_x + 0.02))


@pytest.mark.parametrize("h", [0.0, -0.1, float("nan"), float("inf")])
def test_bad_step_raises(paper, h):
    with pytest.raises(ValueError, match="h must be"):
        World(paper).step(h)


# --------------------------------------------------------------------------- queries


def test_obstacle_sets_are_copies(paper):
    world = World(paper)
    obs = world.obstacles()
    obs.positions[:] = -100.0
    assert np.all(world.obstacles().positions > 0)


def _one_obstacle_world(measure: str) -> World:
    return World(
        _small(
            plane={"width": 20.0, "length": 20.0},
            obstacles=[{"count": 1, "radius": 0.5, "speeds": [1.0]}],
            perception={"range": 4.0, "measure": measure},
        ),
        seed=1,
    )


@pytest.mark.parametrize(
    "measure, offset, seen",
    [
        ("surface", 4.49, True),  # surface 3.99 m away
        ("surface", 4.51, False),
        ("centre", 3.99, True),
        ("centre", 4.01, False),
        ("centre", 4.49, False),  # surface inside 4 m but centre beyond
    ],
)
def test_perception_range_and_measure(measure, offset, seen):
    world = _one_obstacle_world(measure)
    centre = world.obstacles().positions[0]
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    perceived = world.perceive(centre - offset * direction)
    assert len(perceived) == (1 if seen else 0)
    if seen:
        np.testing.assert_array_equal(perceived.positions, world.obstacles().positions)
        np.testing.assert_array_equal(perceived.velocities, world.obstacles().velocities)


def test_perceive_selects_a_subset_of_the_paper_world(paper):
    world = World(paper, 0)
    here = np.asarray(paper.robot.start) + [0.0, 8.0]
    seen = world.perceive(here)
    everything = world.obstacles()
    surface = np.linalg.norm(everything.positions - here, axis=1) - everything.radii
    assert len(seen) == np.count_nonzero(surface <= 4.0)
    assert 0 < len(seen) < len(everything)
    with pytest.raises(ValueError, match="position"):
        world.perceive([1.0, 2.0, 3.0])


def test_goal_box_is_closed_and_uses_the_centre(paper):
    world = World(paper)
    assert world.goal_reached([5.0, 19.0])
    assert world.goal_reached([5.5, 18.5])  # the corner
    assert not world.goal_reached([5.5 + 1e-9, 19.0])
    assert not world.goal_reached([5.0, 18.4])  # footprint overlaps, centre outside
    assert not world.goal_reached(paper.robot.start)


def test_bounds_are_the_plane(paper):
    assert World(paper).bounds == Bounds(0.0, 10.0, 0.0, 20.0)


def test_obstacle_radii_follow_group_order(paper):
    radii = paper.obstacle_radii()
    np.testing.assert_array_equal(radii, [0.25] * 9 + [0.2] * 6)
    np.testing.assert_array_equal(World(paper).radii, radii)


def test_packaged_path_is_a_real_file():
    # pyproject ships gaavoid_cosim/world/scenarios/*.toml; the files sit beside the package.
    import gaavoid_cosim

    here = Path(gaavoid_cosim.__file__).parent / "world" / "scenarios"
    assert {p.stem for p in here.glob("*.toml")} == set(list_scenarios())


# --------------------------------------------------------------------------- start_free_time


def test_start_free_time_zero_draws_the_same_worlds(paper, paper_dict):
    paper_dict["spawn"]["start_free_time"] = 0.0
    same = Scenario.from_dict(paper_dict)
    for seed in range(40):
        a, b = World(paper, seed).obstacles(), World(same, seed).obstacles()
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.velocities, b.velocities)


@pytest.mark.parametrize(
    "seeds",
    [range(0, 40), pytest.param(range(40, 120), marks=pytest.mark.slow)],
    ids=["seeds 0-39", "seeds 40-119"],
)
def test_start_free_time_keeps_obstacles_off_the_standing_robot(paper, seeds):
    # standing_contact steps the world frame by frame with the footprint held at the start:
    # a check of the rule independent of the path check that spawning uses.  120 seeds in
    # all; the quick suite checks the first 40 (each block changes some layouts).
    from gaavoid_cosim.bench.safety import standing_contact

    free = load_scenario("paper-free-start")
    assert free.spawn.start_free_time == 1.5
    changed = 0
    for seed in seeds:
        ruled, plain = World(free, seed), World(paper, seed)
        assert np.array_equal(ruled.obstacles().velocities, plain.obstacles().velocities)
        moved = not np.array_equal(ruled.obstacles().positions, plain.obstacles().positions)
        hit = standing_contact(seed, scenario="paper", within=1.5) < math.inf
        # A layout changes exactly when the rule rejected one of its obstacles.
        assert moved == hit, seed
        changed += moved
        assert standing_contact(seed, scenario="paper-free-start", within=1.5) == math.inf, seed
    assert changed > 0  # the rule did something on this block


def test_touches_standing_robot_follows_bounces(paper):
    world = World(paper, 0)
    sc = world.scenario
    x, y = sc.robot.start
    # A small obstacle 2 m to the right of the start, driving at the robot at 1 m/s:
    # it arrives after about 2 - 0.4 - 0.2 = 1.4 s.
    k = len(world.radii) - 1
    centre = np.array([[x + 2.0, y]])
    toward = np.array([-1.0, 0.0])
    assert not world.touches_standing_robot(centre, toward, k, 1.3)[0]
    assert world.touches_standing_robot(centre, toward, k, 1.5)[0]
    # Driving away it bounces off the wall x = 10 m (2.8 m out) and comes back to touch the
    # footprint's side x = 5.4 m (4.2 m back): 7.0 s of path.
    away = -toward
    assert not world.touches_standing_robot(centre, away, k, 6.8)[0]
    assert world.touches_standing_robot(centre, away, k, 7.2)[0]


def test_the_world_s_walls_are_the_plane_s_edges() -> None:
    world = World(load_scenario("paper"), 0)  # 10 x 20 m
    assert not world.left_plane_xy(0.0, 20.0) and not world.left_plane_xy(5.0, 10.0)
    assert world.left_plane_xy(-1e-9, 5.0) and world.left_plane_xy(5.0, 20.000001)
    np.testing.assert_allclose(world.wall_gaps(0.4, 10.0, 0.0), [0.0, 9.2, 9.6, 9.6], atol=1e-12)
