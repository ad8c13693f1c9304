"""Drive the co-simulation loop yourself, frame by frame, with :class:`gaavoid_cosim.CoSimulation`.

Each ``sim.step(...)`` advances one frame (1/30 s) and takes one of three deciders:

* ``sim.step(velocity=[vx, vy])``: your desired velocity (m/s), carried out by the paper's
  reference filter, speed PID and steering (what this script does, with a small potential-field
  rule: pulled to the goal, pushed away from the obstacles it perceives);
* ``sim.step()``: the configured stack decides, GA planner included (``--hand-over T`` hands the
  robot to it at ``T`` seconds);
* ``sim.step(inputs={...})``: the plant inputs themselves (wheel torques in N.m, steering in rad).

Between steps, ``sim.state`` is the robot (m, m/s, rad), ``sim.world`` the obstacles,
``sim.t`` the time (s) and ``sim.done`` says whether the run has ended; ``sim.result()`` is the
run so far, with its log and metrics::

    python examples/drive_the_loop.py --seed 3
    python examples/drive_the_loop.py --seed 3 --hand-over 2
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import gaavoid_cosim as gc

V_CRUISE = 2.0  # m/s
PUSH = 1.5  # m/s of push from an obstacle whose surface is 1 m away


def my_velocity(state: gc.RobotState, world: gc.World) -> np.ndarray:
    """Pulled to the goal at V_CRUISE, pushed from each perceived obstacle (m/s)."""
    position = state.position
    to_goal = np.asarray(world.scenario.goal.center) - position
    v = V_CRUISE * to_goal / max(float(np.linalg.norm(to_goal)), 1e-9)
    seen = world.perceive(position)
    for centre, radius in zip(seen.positions, seen.radii, strict=True):
        away = position - centre
        gap = max(float(np.linalg.norm(away)) - radius, 0.05)  # centre to surface, m
        v += PUSH * away / np.linalg.norm(away) / gap**2
    speed = float(np.linalg.norm(v))
    return v if speed <= V_CRUISE else v * (V_CRUISE / speed)


def main(argv: list[str] | None = None) -> int:
    """Step one run to its end; print the robot once a second and the run's metrics."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3, help="obstacles and planner (default: 3)")
    parser.add_argument("--duration", type=float, help="time limit, s (default: the timeout)")
    parser.add_argument("--plant", help="FMU file (default: the reference plant)")
    parser.add_argument(
        "--hand-over",
        type=float,
        default=math.inf,
        metavar="T",
        help="let the paper's stack decide from T seconds on (default: never)",
    )
    args = parser.parse_args(argv)
    config = gc.RunConfig(seed=args.seed, duration=args.duration, plant=args.plant)

    with gc.CoSimulation(config) as sim:
        state = sim.reset()
        per_second = round(1.0 / sim.frame_period)
        print("     t [s]    x [m]    y [m]  v [m/s]  seen")
        while not sim.done:
            if sim.frame % per_second == 0:
                seen = len(sim.world.perceive(state.position))
                print(f"{sim.t:10.2f} {state.x:8.2f} {state.y:8.2f} {state.v:8.2f} {seen:5d}")
            if sim.t < args.hand_over:
                state = sim.step(velocity=my_velocity(state, sim.world))
            else:
                state = sim.step()
        result = sim.result()

    m = result.metrics()
    ending = "reached the goal" if sim.reached_goal else sim.error or "time limit"
    print(f"ended at t = {sim.t:.2f} s: {ending}")
    print(
        f"success {m.success}, collisions {m.collisions}, min clearance {m.min_clearance:.3f} m, "
        f"path length {m.path_length:.2f} m, {m.frames} frames"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
