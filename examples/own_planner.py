"""Plug in your own planner: a straight-to-goal planner in ten lines, used two ways.

A planner is anything with ``reset(seed)`` and ``step(t, inputs) -> [vx, vy]`` (m/s); ``inputs``
(:class:`gaavoid_cosim.PlannerInputs`) holds the robot's position and velocity, the goal, the
perceived obstacles and the walls.  The paper's reference filter, speed PID and steering carry
out its output, exactly as they carry out the GA's.  Two ways to use it:

1. pass an instance: ``gc.run(config, planner=StraightToGoal())``;
2. register a name, which then works wherever a planner name does (``RunConfig(planner=...)``,
   sweeps, ``gaavoid run --planner`` in a process that registered it)::

       gc.register_planner("mine", lambda stack: StraightToGoal(stack.planner.v_max / 2))

Run it::

    python examples/own_planner.py --seed 2
"""

from __future__ import annotations

import argparse

import numpy as np

import gaavoid_cosim as gc


class StraightToGoal:
    """Head for the goal at a constant speed (m/s), ignoring every obstacle."""

    def __init__(self, speed: float = 1.75) -> None:
        self.speed = speed

    def reset(self, seed: int) -> None:
        pass  # nothing random, nothing remembered

    def step(self, t: float, inputs: gc.PlannerInputs) -> np.ndarray:
        to_goal = inputs.goal - inputs.position
        return self.speed * to_goal / max(float(np.linalg.norm(to_goal)), 1e-9)


def main(argv: list[str] | None = None) -> int:
    """Run the planner as an instance, then under a registered name; print both outcomes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2, help="obstacles (default: 2)")
    parser.add_argument("--duration", type=float, help="time limit, s (default: the timeout)")
    parser.add_argument("--plant", help="FMU file (default: the reference plant)")
    args = parser.parse_args(argv)
    config = gc.RunConfig(seed=args.seed, duration=args.duration, plant=args.plant)

    # 1. an instance replaces the planner config.planner names (the GA by default)
    by_instance = gc.run(config, planner=StraightToGoal())

    # 2. a registered name; the factory gets the run's StackConfig (v_max 3.5 m/s, ...)
    gc.register_planner("mine", lambda stack: StraightToGoal(stack.planner.v_max / 2))
    by_name = gc.run(
        gc.RunConfig(seed=args.seed, duration=args.duration, plant=args.plant, planner="mine")
    )

    for label, result in (("instance", by_instance), ("registered", by_name)):
        m = result.metrics()
        print(
            f"{label:>10}: success {m.success}, travel time {m.travel_time:.2f} s, "
            f"collisions {m.collisions}, min clearance {m.min_clearance:.3f} m, "
            f"{m.frames} frames"
        )
    same = all(
        np.array_equal(by_instance.log[c], by_name.log[c])
        for c in ("x", "y", "v_plan_x", "v_plan_y")
    )
    print(f"same planner, same seed, same run: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
