"""One episode of a random policy in the Gymnasium environment ``gaavoid/PaperObstacles-v0``.

The agent sits in the planner's seat: each step (one frame, 1/30 s) it picks the desired velocity
``[vx, vy]`` in m/s, and the paper's reference filter, PID and steering carry it out on the FMU
plant.  Observation, reward and episode ends are documented in ``docs/gym.md``.  A random
policy changes its mind every frame, so the filtered command nearly cancels out and the robot
hardly moves; that is the baseline a learner has to beat.  Needs ``pip install
"gaavoid-cosim[gym]"``::

    python examples/gym_random_policy.py --seed 4 --duration 20
"""

from __future__ import annotations

import argparse

import gymnasium

import gaavoid_cosim.gym  # noqa: F401  (registers gaavoid/PaperObstacles-v0)


def main(argv: list[str] | None = None) -> int:
    """Run one random-policy episode; print its return and how it ended."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=4, help="episode and policy (default: 4)")
    parser.add_argument("--duration", type=float, help="episode limit, s (default: the timeout)")
    parser.add_argument("--plant", help="FMU file (default: the reference plant)")
    args = parser.parse_args(argv)

    env = gymnasium.make(
        "gaavoid/PaperObstacles-v0", scenario="paper", duration=args.duration, plant=args.plant
    )
    env.action_space.seed(args.seed)  # the policy's random numbers, seeded too
    obs, info = env.reset(seed=args.seed)
    print(f"observation: {obs.shape[0]} entries; action: {env.action_space}")
    episode_return, steps = 0.0, 0
    terms = {"progress": 0.0, "contact": 0.0, "goal": 0.0}
    terminated = truncated = False
    while not (terminated or truncated):
        action = env.action_space.sample()  # desired velocity, m/s
        obs, reward, terminated, truncated, info = env.step(action)
        episode_return += float(reward)
        steps += 1
        for name, value in info["reward_terms"].items():
            terms[name] += value
    ending = "goal" if info["reached_goal"] else info["error"] or "truncated at the time limit"
    print(f"steps: {steps}, t = {info['t']:.2f} s, ended: {ending}")
    print(
        f"return: {episode_return:.4f} (progress {terms['progress']:.4f}, "
        f"contact {terms['contact']:.1f}, goal {terms['goal']:.1f})"
    )
    print(f"contacts: {info['contacts']}, distance to the goal: {info['goal_distance']:.2f} m")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
