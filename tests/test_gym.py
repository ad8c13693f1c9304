"""The Gymnasium environment: API conformance, seeding, reward terms, episode ends."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gaavoid_cosim.world
from gaavoid_cosim.gym import ENV_ID, MAX_EPISODE_STEPS, PaperObstaclesEnv
from gaavoid_cosim.world import World, load_scenario
from gaavoid_cosim.world.geometry import footprint_disk_distance

PAPER_TOML = Path(gaavoid_cosim.world.__file__).parent / "scenarios" / "paper.toml"

# A short lane without obstacles: start (2, 1), goal box 1 x 1 m at (2, 4).
OPEN_LANE = """
name = "open-lane"
obstacles = []
[plane]
width = 4.0
length = 6.0
[robot]
start = [2.0, 1.0]
course = 1.5707963267948966
footprint = [0.8, 0.8]
[goal]
center = [2.0, 4.0]
size = [1.0, 1.0]
[spawn]
clearance = 0.0
[perception]
range = 4.0
[run]
timeout = 10.0
frame_rate = 30.0
"""

# A 4 x 4 m box with four large disks bouncing around the robot's start: contacts are certain.
CROWDED = """
name = "crowded"
[plane]
width = 4.0
length = 4.0
[robot]
start = [2.0, 2.0]
course = 1.5707963267948966
footprint = [0.8, 0.8]
[goal]
center = [0.5, 3.5]
size = [0.6, 0.6]
[[obstacles]]
count = 4
radius = 0.4
speeds = [1.0]
[spawn]
clearance = 0.0
[perception]
range = 4.0
[run]
timeout = 10.0
frame_rate = 30.0
"""

#: check_env's advice that this environment declines on purpose: the action is a velocity in
#: m/s (not normalised to [-1, 1]) and positions and speeds have no finite bounds.
EXPECTED_WARNINGS = ("normalized space", "is -infinity", "is infinity")


@pytest.fixture
def everything_seen(tmp_path: Path) -> Path:
    """The paper scenario with an unlimited perception range (every obstacle in a slot)."""
    text = PAPER_TOML.read_text()
    assert "range = 4.0" in text
    path = tmp_path / "paper_all.toml"
    path.write_text(text.replace("range = 4.0", "range = inf", 1))
    return path


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _episode(env, seed: int, n: int, action_seed: int = 0):
    """``n`` steps of seeded random actions; observations, rewards, flags and infos."""
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(n):
        out.append(env.step(rng.uniform(-3.5, 3.5, size=2).astype(np.float32)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def test_make_and_check_env(reference_fmu: Path) -> None:
    env = gymnasium.make(ENV_ID, plant=reference_fmu, duration=1.0)
    assert env.unwrapped.spec.id == ENV_ID
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [
        str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)
    ]
    assert unexpected == []
    env.close()


def test_spaces_and_labels(reference_fmu: Path) -> None:
    env = PaperObstaclesEnv(plant=reference_fmu, duration=1.0, n_obstacles=3)
    assert env.observation_space.shape == (14 + 7 * 3,)
    assert len(env.labels) == env.observation_space.shape[0]
    assert env.labels[:3] == ("x [m]", "y [m]", "v [m/s]")
    assert env.labels[-1] == "obs2_present [1]"
    np.testing.assert_array_equal(env.action_space.low, [-3.5, -3.5])
    np.testing.assert_array_equal(env.action_space.high, [3.5, 3.5])
    obs, info = env.reset(seed=2)
    assert obs in env.observation_space
    scenario = load_scenario("paper")
    np.testing.assert_allclose(obs[:2], scenario.robot.start)
    np.testing.assert_allclose(obs[7:9], np.subtract(scenario.goal.center, scenario.robot.start))
    assert obs[13] == pytest.approx(1.0)  # time left, s
    assert info["t"] == 0.0 and info["seed"] == 2 and info["error"] is None


def test_same_seed_same_episode(reference_fmu: Path, everything_seen: Path) -> None:
    a = PaperObstaclesEnv(everything_seen, plant=reference_fmu, duration=1.5)
    b = PaperObstaclesEnv(everything_seen, plant=reference_fmu, duration=1.5)
    first, second = _episode(a, seed=5, n=30), _episode(b, seed=5, n=30)
    again = _episode(a, seed=5, n=30)  # the same environment, reset again
    assert len(first) == len(second) == len(again) == 31
    for x, y, z in zip(first, second, again, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[0], z[0])
        assert x[1] == y[1] == z[1]
        assert x[2:4] == y[2:4] == z[2:4]
        assert x[4] == y[4] == z[4]
    # the episode of seed 5 has the obstacles of World(scenario, 5), as gc.run(seed=5) would
    a.reset(seed=5)
    np.testing.assert_array_equal(
        a.sim.world.obstacles().positions, World(a.scenario, 5).obstacles().positions
    )


def test_different_seed_different_episode(reference_fmu: Path, everything_seen: Path) -> None:
    env = PaperObstaclesEnv(everything_seen, plant=reference_fmu, duration=1.0)
    five, six = _episode(env, seed=5, n=10), _episode(env, seed=6, n=10)
    assert not np.array_equal(five[0][0], six[0][0])  # obstacle slots differ at t = 0
    assert not np.array_equal(five[-1][0], six[-1][0])


def test_unseeded_resets_are_reproducible(reference_fmu: Path) -> None:
    a = PaperObstaclesEnv(plant=reference_fmu, duration=1.0, seed=7)
    b = PaperObstaclesEnv(plant=reference_fmu, duration=1.0, seed=7)
    # never seeded: the first episode is RunConfig.seed's, the next ones come from it
    seeds_a = [a.reset()[1]["seed"] for _ in range(3)]
    seeds_b = [b.reset()[1]["seed"] for _ in range(3)]
    assert seeds_a == seeds_b and seeds_a[0] == 7 and len(set(seeds_a)) == 3
    # reset(seed=s) restarts the sequence
    a.reset(seed=11)
    b.reset(seed=11)
    obs_a, info_a = a.reset()
    obs_b, info_b = b.reset()
    assert info_a["seed"] == info_b["seed"] != 11
    np.testing.assert_array_equal(obs_a, obs_b)


# Without obstacles the slots' radius and speed bounds are exactly [0, 0]; the checker flags that.
@pytest.mark.filterwarnings("ignore:.*maximum and minimum values are equal")
def test_straight_to_goal_terminates_at_the_goal(reference_fmu: Path, tmp_path: Path) -> None:
    lane = _write(tmp_path, "lane", OPEN_LANE)
    env = gymnasium.make(ENV_ID, scenario=lane, plant=reference_fmu, n_obstacles=2)
    obs, info = env.reset(seed=0)
    d0 = info["goal_distance"]
    assert d0 == pytest.approx(2.5)  # from y = 1 to the box edge y = 3.5
    progress, goal_terms, steps = 0.0, [], 0
    terminated = truncated = False
    while not (terminated or truncated):
        to_goal = obs[7:9].astype(float)
        obs, reward, terminated, truncated, info = env.step(2.0 * to_goal / np.linalg.norm(to_goal))
        terms = info["reward_terms"]
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
        progress += terms["progress"]
        goal_terms.append(terms["goal"])
        assert terms["contact"] == 0.0
        steps += 1
    assert terminated and not truncated and info["reached_goal"]
    assert info["goal_distance"] == 0.0
    assert progress == pytest.approx(d0, abs=1e-9)  # every metre of progress paid once
    assert goal_terms[-1] == 10.0 and not any(goal_terms[:-1])
    assert not np.any(obs[14:])  # no obstacle: the slots are padding
    result = env.unwrapped.result()
    assert result.metrics().success
    assert result.goal_time == pytest.approx(info["t"])
    assert steps == len(result.log)
    assert 1.0 < info["t"] < 5.0  # 2.5 m at up to 2 m/s, from rest
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))


def test_truncated_at_the_duration(reference_fmu: Path) -> None:
    env = PaperObstaclesEnv(plant=reference_fmu, duration=0.5)
    env.reset(seed=0)
    flags = []
    for _ in range(15):
        obs, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        flags.append((terminated, truncated))
    assert flags[:-1] == [(False, False)] * 14
    assert flags[-1] == (False, True)
    assert info["t"] == pytest.approx(0.5) and obs[13] == pytest.approx(0.0)


def test_contact_onsets_are_penalised_and_match_the_metrics(
    reference_fmu: Path, tmp_path: Path
) -> None:
    box = _write(tmp_path, "crowded", CROWDED)
    env = PaperObstaclesEnv(box, plant=reference_fmu, duration=3.0, contact_penalty=2.0)
    obs, info = env.reset(seed=1)
    total_contact, contacts_before_last = 0.0, info["contacts"]
    done = False
    while not done:
        contacts_before_last = info["contacts"]
        obs, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        total_contact += info["reward_terms"]["contact"]
        done = terminated or truncated
        if info["in_contact"]:
            assert info["min_clearance"] <= 0.0
    start_contacts = env.reset(seed=1)[1]["contacts"]  # onsets at t = 0 earn no penalty
    assert info["contacts"] - start_contacts >= 2
    assert total_contact == pytest.approx(-2.0 * (info["contacts"] - start_contacts))
    # the run log ends one frame before the last state the agent saw
    env.reset(seed=1)
    for _ in range(int(round(3.0 * 30))):
        env.step(np.zeros(2, dtype=np.float32))
    assert env.result().metrics().collisions == contacts_before_last


def test_obstacle_slots_nearest_first_then_padding(
    reference_fmu: Path, everything_seen: Path
) -> None:
    k = 20
    env = PaperObstaclesEnv(everything_seen, plant=reference_fmu, duration=1.0, n_obstacles=k)
    obs, info = env.reset(seed=3)
    slots = obs[14:].reshape(k, 7)
    n = env.scenario.n_obstacles
    np.testing.assert_array_equal(slots[:, 6], [1.0] * n + [0.0] * (k - n))
    assert np.all(np.diff(slots[:n, 5]) >= 0)  # clearance ascending
    assert slots[0, 5] == pytest.approx(info["min_clearance"], abs=1e-6)
    assert not np.any(slots[n:])
    np.testing.assert_allclose(
        np.sort(np.hypot(slots[:n, 2], slots[:n, 3])),
        np.sort(np.hypot(*env.sim.world.obstacles().velocities.T)),
        rtol=1e-6,
    )


def test_actions_are_clipped_to_the_speed_disk(reference_fmu: Path) -> None:
    env = PaperObstaclesEnv(plant=reference_fmu, duration=1.0)
    env.reset(seed=0)
    obs, *_ = env.step(np.array([10.0, 10.0], dtype=np.float32))
    np.testing.assert_allclose(obs[11:13], [3.5 / math.sqrt(2)] * 2, rtol=1e-6)
    obs, *_ = env.step(np.array([-1.0, 2.0], dtype=np.float32))
    np.testing.assert_allclose(obs[11:13], [-1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"planner": "orca"}, ValueError, "agent is the planner"),
        ({"weights": (0.5, 0.5, 0.0)}, ValueError, "agent is the planner"),
        ({"colour": "red"}, TypeError, "unknown setting"),
        ({"n_obstacles": -1}, ValueError, "n_obstacles"),
        ({"contact_penalty": -1.0}, ValueError, "contact_penalty"),
        ({"goal_bonus": math.inf}, ValueError, "goal_bonus"),
        ({"pid": "pd"}, ValueError, "pid must be one of"),
        ({"render_mode": "human"}, ValueError, "render_mode"),
    ],
)
def test_bad_settings_are_named(kwargs: dict, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        PaperObstaclesEnv(**kwargs)


def test_bad_reset_seed_is_named(reference_fmu: Path) -> None:
    env = PaperObstaclesEnv(plant=reference_fmu, duration=1.0)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"duration": 3.0})


def test_missing_gymnasium_names_the_extra() -> None:
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "try:\n"
        "    import gaavoid_cosim.gym\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert 'pip install "gaavoid-cosim[gym]"' in out.stdout


def test_registration_limits_the_default_episode_where_the_env_does(reference_fmu: Path) -> None:
    spec = gymnasium.spec(ENV_ID)
    paper = load_scenario("paper")
    assert spec.max_episode_steps == MAX_EPISODE_STEPS
    assert MAX_EPISODE_STEPS == round(paper.run.timeout * paper.run.frame_rate)
    env = gymnasium.make(ENV_ID, plant=reference_fmu)
    assert env.spec is not None and env.spec.max_episode_steps == MAX_EPISODE_STEPS
    assert env.unwrapped.episode_steps == MAX_EPISODE_STEPS
    env.reset(seed=0)
    steps, truncated, terminated, info = 0, False, False, {}
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        steps += 1
    # the environment's own limit and gymnasium's TimeLimit end the episode on the same step
    assert (steps, terminated, truncated) == (MAX_EPISODE_STEPS, False, True)
    assert info["t"] == pytest.approx(paper.run.timeout) and env.unwrapped.sim.truncated
    # a longer episode is limited by what make is told
    longer = gymnasium.make(ENV_ID, plant=reference_fmu, duration=70.0, max_episode_steps=2100)
    assert longer.spec.max_episode_steps == longer.unwrapped.episode_steps == 2100


def test_interface_is_a_setting(reference_fmu: Path) -> None:
    me = PaperObstaclesEnv(plant=reference_fmu, duration=0.5, interface="me")
    cs = PaperObstaclesEnv(plant=reference_fmu, duration=0.5, interface="cs")
    assert me.config.interface == "me" and cs.config.interface == "cs"
    a, b = _episode(me, seed=4, n=15), _episode(cs, seed=4, n=15)
    assert len(a) == len(b) == 16 and a[-1][3] and b[-1][3]  # both truncated at 0.5 s
    # two integrators of one model: the same episode to well within a millimetre
    np.testing.assert_allclose(a[-1][0][:2], b[-1][0][:2], atol=1e-3)
    with pytest.raises(ValueError, match="interface must be one of"):
        PaperObstaclesEnv(plant=reference_fmu, interface="fmi2")


def _numpy_frame(env: PaperObstaclesEnv, state, world_pos, world_r, seen, contact_before):
    """The observation, onsets, contacts, min clearance and goal distance in numpy forms.

    The environment's per-step quantities as it computed them before its frame kernel:
    footprint_disk_distance, Goal.distance, a stable argsort, a float32 cast and np.clip.
    """
    half = env.scenario.robot.half_extents
    d_all = footprint_disk_distance(state.x, state.y, state.psi, half, world_pos, world_r)
    contact = d_all <= 0.0
    onsets = int(np.count_nonzero(contact & ~contact_before))
    nearest = float(d_all.min()) if d_all.size else math.inf
    goal = env.scenario.goal
    d_goal = float(goal.distance(np.array([state.x, state.y])))
    head = np.asarray(
        [
            state.x,
            state.y,
            state.v,
            math.cos(state.course),
            math.sin(state.course),
            math.cos(state.psi),
            math.sin(state.psi),
            *(np.asarray(goal.center, dtype=float) - np.array([state.x, state.y])),
            0.25,
            -0.5,
            1.0,
            2.0,
            3.0,
        ],
        dtype=float,
    )
    k = env.settings.n_obstacles
    slots = np.zeros((k, 7))
    if k and len(seen[2]):
        pos, vel, r = seen
        clearance = footprint_disk_distance(state.x, state.y, state.psi, half, pos, r)
        order = np.argsort(clearance, kind="stable")[:k]
        n = len(order)
        slots[:n, 0:2] = pos[order] - np.array([state.x, state.y])
        slots[:n, 2:4] = vel[order]
        slots[:n, 4] = r[order]
        slots[:n, 5] = clearance[order]
        slots[:n, 6] = 1.0
    obs = np.concatenate([head, slots.reshape(-1)]).astype(np.float32)
    obs = np.clip(obs, env._low, env._high)
    return obs, onsets, int(np.count_nonzero(contact)), nearest, d_goal, contact


@pytest.mark.parametrize("k", [0, 3, 20])
def test_frame_kernel_matches_the_numpy_forms_bit_for_bit(reference_fmu: Path, k: int) -> None:
    from gaavoid_cosim.core.signals import RobotState
    from gaavoid_cosim.gym import frame_kernel

    env = PaperObstaclesEnv(plant=reference_fmu, duration=1.0, n_obstacles=k)
    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(0, 12))
        world_pos = rng.uniform(-1.0, 6.0, size=(n, 2))
        if n > 3:  # equal clearances: the nearest-first order must be the stable one
            world_pos[1] = world_pos[0]
        world_r = rng.choice([0.0, 0.2, 0.3, 0.5], size=n)
        vel = rng.uniform(-1.0, 1.0, size=(n, 2))
        keep = rng.random(n) < 0.7
        seen = (world_pos[keep], vel[keep], world_r[keep])
        x, y = rng.uniform(0.0, 5.0, size=2)
        if n and trial % 7 == 0:  # a disk centred on the robot: deepest contact
            x, y = world_pos[-1]
        psi = float(rng.uniform(-10.0, 10.0))
        state = RobotState(float(x), float(y), psi, float(rng.uniform(-1, 4)), 1.0, 0.0)
        contact = rng.random(n) < 0.3
        want = _numpy_frame(env, state, world_pos, world_r, seen, contact.copy())
        head = np.array(
            [
                state.x,
                state.y,
                state.v,
                math.cos(state.course),
                math.sin(state.course),
                math.cos(psi),
                math.sin(psi),
                env._goal_center[0] - state.x,
                env._goal_center[1] - state.y,
                0.25,
                -0.5,
                1.0,
                2.0,
                3.0,
                np.cos(np.float64(psi)),  # the footprint's yaw, as numpy turns it
                np.sin(np.float64(psi)),
            ]
        )
        obs = np.empty(len(env._low), dtype=np.float32)
        got = frame_kernel(
            head, world_pos, world_r, contact, *seen, env._geometry, env._bounds32, obs
        )
        assert obs.tobytes() == want[0].tobytes()
        assert got[0] == want[1] and got[1] == want[2]
        assert math.copysign(1.0, got[2]) == math.copysign(1.0, want[3])
        assert got[2] == want[3] and got[3] == want[4]
        np.testing.assert_array_equal(contact, want[5])


@pytest.mark.parametrize(
    ("low", "high", "shape"),
    [
        (-3.5, 3.5, (2,)),
        (np.array([-1.0, -2.0], np.float32), np.array([3.0, 0.5], np.float32), None),
        (-1.0, 1.0, (3, 2)),
    ],
)
def test_velocity_box_samples_what_box_samples(low, high, shape) -> None:
    from gymnasium import spaces

    from gaavoid_cosim.gym import VelocityBox

    for seed in range(5):
        box = spaces.Box(low, high, shape=shape, dtype=np.float32)
        fast = VelocityBox(low, high, shape=shape, dtype=np.float32)
        assert fast == box
        box.seed(seed)
        fast.seed(seed)
        a = np.array([box.sample() for _ in range(500)])
        b = np.array([fast.sample() for _ in range(500)])
        assert a.dtype == b.dtype == np.float32 and a.tobytes() == b.tobytes()
        # the generators end in the same state: later draws agree too
        assert box.np_random.bit_generator.state == fast.np_random.bit_generator.state
    with pytest.raises(gymnasium.error.Error, match="mask"):
        fast.sample(mask=np.ones(2))
    with pytest.raises(ValueError, match="finite bounds"):
        VelocityBox(-np.inf, 1.0, shape=(2,), dtype=np.float32)


def test_the_env_samples_actions_as_a_box_would(reference_fmu: Path) -> None:
    from gymnasium import spaces

    env = PaperObstaclesEnv(plant=reference_fmu, duration=1.0)
    box = spaces.Box(-3.5, 3.5, shape=(2,), dtype=np.float32)
    env.action_space.seed(9)
    box.seed(9)
    for _ in range(50):
        assert env.action_space.sample().tobytes() == box.sample().tobytes()


# The open lane's plane is only 4 m wide: driving west reaches its wall at x = 0 within seconds.
@pytest.mark.filterwarnings("ignore:.*maximum and minimum values are equal")
def test_leaving_the_plane_terminates_the_episode_as_the_run_ends(
    reference_fmu: Path, tmp_path: Path
) -> None:
    lane = _write(tmp_path, "lane", OPEN_LANE)
    env = PaperObstaclesEnv(lane, plant=reference_fmu, n_obstacles=2)
    obs, info = env.reset(seed=0)
    assert info["wall_contacts"] == 0 and info["left_plane"] is False
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(np.array([-2.0, 0.0], dtype=np.float32))
    assert terminated and not truncated
    assert info["left_plane"] and not info["reached_goal"] and info["error"] is None
    assert obs[0] < 0.0  # the centre the agent last sees is past the wall x = 0
    assert info["wall_contacts"] >= 1
    m = env.unwrapped.result().metrics()
    assert m.left_plane and m.outcome == "left_plane" and not m.success
    assert 1 <= m.wall_contacts <= info["wall_contacts"]  # the log stops one frame earlier
    assert env.unwrapped.result().exit_time == pytest.approx(info["t"])
