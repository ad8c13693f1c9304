"""``gaavoid bench gym``: the Gymnasium environment's steps per second, beside its floors.

Three loops do the same simulated work, one after the other, in this process:

1. **env**: the environment as ``gymnasium.make`` returns it (its wrappers
   included), stepped with random actions from its action space seeded with
   ``seed`` (``action_space.sample()`` counts: it is part of a random policy),
   reset whenever an episode is terminated or truncated;
2. **CoSimulation**: the bare ``CoSimulation.step(velocity=...)`` loop under
   the environment, fed the velocities the environment passed it (after its
   clipping) and reset where the environment was reset, to the same seeds;
3. **plant**: the plant alone, ``speed_sensitivity(h)`` and ``step(h, inputs)``
   per frame on the inputs the stack applied in loop 2 (read from the runs'
   logs), reset to the start pose where the runs started.

Each loop is timed ``repeats`` times (interleaved, so that a change of machine
load hits all three alike) and the median is printed, in steps per second and
microseconds per step, with its ratio to the floors measured in the same run.
Nothing here asserts a speed; the test only checks that the benchmark runs.
"""

from __future__ import annotations

import functools
import math
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.bench.frame import logged_inputs

__all__ = ["TARGET_STEPS_PER_S", "GymBench", "bench_gym"]

#: Issue 20's target for the environment with random actions, in one process, steps/s.
TARGET_STEPS_PER_S = 5000.0


@dataclass(frozen=True)
class GymBench:
    """What ``bench_gym`` measured; times in s per step (medians over the repeats).

    Parameters
    ----------
    steps : int
        Environment steps per timed loop.
    episodes : int
        Episodes the loop ran through (resets included in the time).
    env_s, cosim_s, plant_s : float
        Median wall time per step of the environment loop, of the bare
        ``CoSimulation.step(velocity=...)`` loop, and of the plant alone, s.
    sample_s : float
        Median wall time of one ``action_space.sample()``, s (inside ``env_s``).
    samples : dict of str to list of float
        Every repeat's wall time per step, s, by loop (``env``, ``cosim``, ``plant``,
        ``sample``).
    cpu : dict of str to float
        The same loops' median processor time per step, s (``time.process_time``): less
        sensitive than the wall time to other processes on a shared machine.
    load : tuple of float
        The machine's 1-minute load average before and after the timed loops.
    """

    steps: int
    episodes: int
    env_s: float
    cosim_s: float
    plant_s: float
    sample_s: float
    samples: dict[str, list[float]] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)
    load: tuple[float, float] = (math.nan, math.nan)

    @property
    def steps_per_s(self) -> float:
        """The environment's steps per second (random actions, wrappers included)."""
        return 1.0 / self.env_s


def _check_count(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:  # not offered on this system
        return math.nan


def _env_loop(env: Any, steps: int, seed: int, episodes: list[tuple[int, int]]) -> float:
    """Time ``steps`` random-action steps: the wall time, s; the episodes' (seed, steps) to
    ``episodes``."""
    space = env.action_space
    space.seed(seed)
    sample, step, reset = space.sample, env.step, env.reset
    t0 = time.perf_counter()
    _, info = reset(seed=seed)
    episodes.append((info["seed"], 0))
    n = 0
    for _ in range(steps):
        _, _, terminated, truncated, info = step(sample())
        n += 1
        if terminated or truncated:
            episodes[-1] = (episodes[-1][0], n)
            n = 0
            _, info = reset()
            episodes.append((info["seed"], 0))
    wall = time.perf_counter() - t0
    episodes[-1] = (episodes[-1][0], n)
    return wall


def _recorded_velocities(env: Any, episodes: list[tuple[int, int]], seed: int) -> list:
    """The clipped velocities the environment passed to ``CoSimulation.step`` (untimed)."""
    inner: Any = env.unwrapped
    space = env.action_space
    space.seed(seed)
    out = []
    env.reset(seed=seed)
    for i, (_, n) in enumerate(episodes):
        if i:
            env.reset()
        velocities = []
        for _ in range(n):
            env.step(space.sample())
            velocities.append(np.array(inner.last_velocity, dtype=float))
        out.append(velocities)
    return out


def _cosim_loop(sim: Any, episodes: list[tuple[int, int]], velocities: list, limit: float) -> float:
    step = sim.step
    t0 = time.perf_counter()
    for (seed, _), vs in zip(episodes, velocities, strict=True):
        sim.reset(seed, duration=limit)
        for v in vs:
            step(velocity=v)
    return time.perf_counter() - t0


def _plant_inputs(sim: Any, episodes: list[tuple[int, int]], velocities: list, limit: float):
    """Per episode, the plant inputs the stack applied in the CoSimulation loop (untimed)."""
    out = []
    for (seed, _), vs in zip(episodes, velocities, strict=True):
        sim.reset(seed, duration=limit)
        for v in vs:
            sim.step(velocity=v)
        out.append(logged_inputs(sim.result().log))
    return out


def _plant_loop(plant: Any, start: tuple[float, float, float], inputs: list, h: float) -> float:
    step, sens, reset = plant.step, plant.speed_sensitivity, plant.reset_pose
    t0 = time.perf_counter()
    for episode in inputs:
        reset(*start)
        for u in episode:
            sens(h)
            step(h, u)
    return time.perf_counter() - t0


def _sample_loop(space: Any, steps: int, seed: int) -> float:
    space.seed(seed)
    sample = space.sample
    t0 = time.perf_counter()
    for _ in range(steps):
        sample()
    return time.perf_counter() - t0


def bench_gym(
    *,
    plant: str | Path | None = None,
    scenario: str | Path = "paper",
    steps: int = 3000,
    repeats: int = 3,
    seed: int = 0,
    interface: str = "auto",
    printer: Callable[[str], None] = print,
) -> GymBench:
    """Time the Gymnasium environment with random actions against its floors; print them.

    Parameters
    ----------
    plant : str or pathlib.Path, optional
        FMU file; default the reference plant.  A foreign FMU runs in a child
        process (as every run of it does), and so do all three loops.
    scenario : str or pathlib.Path
        Packaged scenario name or scenario file.
    steps : int
        Environment steps per timed loop, >= 1.
    repeats : int
        Timed loops per row, >= 1 (the median is printed).
    seed : int
        Seed of the first episode and of the action space, >= 0.
    interface : {"auto", "me", "cs"}
        FMI interface of the plant.
    printer : callable
        Where the lines go.

    Returns
    -------
    GymBench
    """
    import gymnasium

    import gaavoid_cosim.gym as gym_env

    _check_count("steps", steps, 1)
    _check_count("repeats", repeats, 1)
    _check_count("seed", seed, 0)
    env = gymnasium.make(gym_env.ENV_ID, scenario=scenario, plant=plant, interface=interface)
    inner: Any = env.unwrapped
    sim = inner.sim
    limit = inner.duration
    h = sim.frame_period
    robot = sim.scenario.robot
    start = (float(robot.start[0]), float(robot.start[1]), float(robot.course))
    printer(
        f"gymnasium env {gym_env.ENV_ID} on {sim.scenario.name!r}, random actions (seed {seed}), "
        f"{steps} steps per loop, median of {repeats}; plant {getattr(sim.plant, 'path', plant)}"
    )
    # Warm up (compiled kernels, caches) and record the work every loop repeats.
    _env_loop(env, min(steps, 300), seed, [])
    episodes: list[tuple[int, int]] = []
    _env_loop(env, steps, seed, episodes)
    velocities = _recorded_velocities(env, episodes, seed)
    inputs = _plant_inputs(sim, episodes, velocities, limit)
    samples: dict[str, list[float]] = {"env": [], "cosim": [], "plant": [], "sample": []}
    cpu: dict[str, list[float]] = {k: [] for k in samples}
    load0 = _load()

    def timed(key: str, loop: Callable[[], float]) -> None:
        c0 = time.process_time()
        samples[key].append(loop() / steps)
        cpu[key].append((time.process_time() - c0) / steps)

    for _ in range(repeats):
        again: list[tuple[int, int]] = []
        timed("env", functools.partial(_env_loop, env, steps, seed, again))
        if again != episodes:
            raise RuntimeError("the environment loop did not repeat its episodes")
        timed("cosim", lambda: _cosim_loop(sim, episodes, velocities, limit))
        timed("plant", lambda: _plant_loop(sim.plant, start, inputs, h))
        timed("sample", lambda: _sample_loop(env.action_space, steps, seed))
    env.close()
    med = {k: statistics.median(v) for k, v in samples.items()}
    report = GymBench(
        steps=steps,
        episodes=len(episodes),
        env_s=med["env"],
        cosim_s=med["cosim"],
        plant_s=med["plant"],
        sample_s=med["sample"],
        samples=samples,
        cpu={k: statistics.median(v) for k, v in cpu.items()},
        load=(load0, _load()),
    )
    _print(report, printer)
    return report


def _print(b: GymBench, printer: Callable[[str], None]) -> None:
    def ratio(a: float, floor: float) -> str:
        return f"{a / floor:.2f}" if floor > 0 and math.isfinite(a / floor) else "n/a"

    printer(
        f"episodes per loop: {b.episodes} (their resets are in every loop's time); "
        f"load average {b.load[0]:.2f} before, {b.load[1]:.2f} after"
    )
    printer(
        f"{'loop':44s} {'steps/s':>9s} {'us/step':>9s} {'x cosim':>8s} {'x plant':>8s} "
        f"{'cpu us/step':>12s} {'cpu x cosim':>12s}"
    )
    rows = (
        ("env: gymnasium.make, action_space.sample()", "env", b.env_s),
        ("CoSimulation.step(velocity=...) (floor)", "cosim", b.cosim_s),
        ("plant only: sensitivity + step (floor)", "plant", b.plant_s),
    )
    cpu_cosim = b.cpu.get("cosim", math.nan)
    for label, key, s in rows:
        c = b.cpu.get(key, math.nan)
        printer(
            f"{label:44s} {1.0 / s:9.0f} {1e6 * s:9.1f} "
            f"{ratio(s, b.cosim_s):>8s} {ratio(s, b.plant_s):>8s} "
            f"{1e6 * c:12.1f} {ratio(c, cpu_cosim):>12s}"
        )
    cpu = {k: 1e6 * b.cpu.get(k, math.nan) for k in ("env", "cosim", "plant", "sample")}
    printer(
        f"processor time per env step: action_space.sample() {cpu['sample']:.1f} us, "
        f"the env's own work {cpu['env'] - cpu['cosim'] - cpu['sample']:.1f} us, "
        f"CoSimulation above the plant {cpu['cosim'] - cpu['plant']:.1f} us, "
        f"the plant {cpu['plant']:.1f} us"
    )
    met = "met" if b.steps_per_s >= TARGET_STEPS_PER_S else "missed"
    printer(
        f"target (issue 20): env >= {TARGET_STEPS_PER_S:.0f} steps/s: {b.steps_per_s:.0f} ({met}); "
        f"the CoSimulation floor alone allows {1.0 / b.cosim_s:.0f} steps/s"
    )
