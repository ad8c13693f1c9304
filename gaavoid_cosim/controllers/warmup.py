"""Compile, or load from numba's cache, the compiled functions a run will call.

The stack's compiled functions (:mod:`gaavoid_cosim.controllers.kernels`)
compile on their first call, once per machine, and load from numba's on-disk
cache after that.  The first decision of a run would otherwise pay for that
compilation, and the logged planner times would include it.  This module runs
the stack for a few frames of the packaged paper scenario, with no plant (the
robot is held at its start), so that every function the run will call is
compiled, or loaded, before the run starts.

Only what is asked for is compiled: :func:`warm_up_controllers` the stack
below the planner (the Eq. 12 filter, the speed PID, the steering with its
brake rule, the actuation rule) and the world's obstacle motion;
:func:`warm_up_planner` one planner on top of them, or, with ``below=False``,
the planner alone (its decisions are made, the stack below it is not called),
so that another process can compile the controllers meanwhile.  A ``"paper"``
run never compiles the rollout mode.

From a shell (e.g. once when building an image)::

    python -m gaavoid_cosim.controllers.warmup              # both GA modes
    python -m gaavoid_cosim.controllers.warmup paper        # the paper mode only

Typical first-compile costs are stated in ``docs/planner.md`` (section Speed);
with a warm cache each of these calls takes tens of milliseconds.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import numpy as np

__all__ = ["COMPILED_MODES", "compiled_mode", "warm_up", "warm_up_controllers", "warm_up_planner"]

#: The planner names whose decisions are compiled functions: the paper's GA modes.
COMPILED_MODES = ("paper", "rollout")

#: Frames the stack is stepped for; enough for every branch the first frames of a run take.
_FRAMES = 3


def compiled_mode(planner: str) -> str | None:
    """The compiled GA mode a planner name runs, or None when its decisions are not compiled.

    Parameters
    ----------
    planner : str
        A planner name (:func:`~gaavoid_cosim.controllers.registry.planner_names`).

    Returns
    -------
    str or None
        ``"paper"`` or ``"rollout"``; None for a peer (``"orca"``,
        ``"straight"``) or a registered planner, whose decisions compile
        nothing of this package.
    """
    return planner if planner in COMPILED_MODES else None


def _step_stack(planner: str, below: bool = True) -> None:
    """Step the stack with ``planner`` for a few frames of the paper scenario, robot held.

    ``below=False``: only the planner decides; the stack below it is not
    called (so not compiled) and the obstacles do not move.
    """
    from gaavoid_cosim.controllers.rollout import RolloutEvaluator, snapshot
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.core.planning import PlannerInputs
    from gaavoid_cosim.core.signals import RobotState
    from gaavoid_cosim.world import World, load_scenario

    scenario = load_scenario("paper")
    h = scenario.run.frame_period
    x0, y0 = scenario.robot.start
    course = scenario.robot.course
    state = RobotState(x0, y0, 0.0, 0.0, course, course)
    ctrl = PaperController(StackConfig.paper(planner_mode=planner))
    ctrl.reset(0)
    if not below:

        def follow(t: float, state: RobotState, v_plan: np.ndarray, *args, **kwargs) -> None:
            ctrl._previous = v_plan  # what the stack's own follow keeps for the next frame

        ctrl.follow = follow  # type: ignore[method-assign, assignment]
    world = World(scenario, 0)
    for k in range(_FRAMES):
        ctrl.step(k * h, state, world, None)
        if below:
            world.step(h)
    evaluator = getattr(ctrl.planner, "evaluator", None)
    if isinstance(evaluator, RolloutEvaluator):  # the fallback's own rollouts
        inputs = PlannerInputs(
            position=state.position,
            velocity=state.velocity,
            goal=np.asarray(scenario.goal.center, dtype=float),
            obstacles=world.perceive(state.position),
            bounds=world.bounds,
            half_size=0.5 * max(scenario.robot.footprint),
            goal_half=scenario.goal.half_extents,
            loop=snapshot(ctrl.reference, ctrl.speed, ctrl.steering, state, None),
        )
        evaluator.bind(inputs).fallback(np.zeros((2, 2)), np.zeros((1, 2)))


def warm_up_controllers() -> float:
    """Compile, or load, the stack below the planner and the world's motion.

    The straight-to-goal peer drives the stack, so no planner is compiled.

    Returns
    -------
    float
        Wall time taken, s.
    """
    t0 = time.perf_counter()
    _step_stack("straight")
    return time.perf_counter() - t0


def warm_up_planner(planner: str, *, below: bool = True) -> float:
    """Compile, or load, the compiled planner a run with ``planner`` calls.

    Parameters
    ----------
    planner : str
        A planner name; a name whose decisions are not compiled
        (:func:`compiled_mode` is None) returns at once.
    below : bool
        Also step the stack below the planner (compiling it too, when it is not
        compiled yet); False: the planner alone.

    Returns
    -------
    float
        Wall time taken, s (0 when nothing is compiled).
    """
    mode = compiled_mode(planner)
    if mode is None:
        return 0.0
    t0 = time.perf_counter()
    _step_stack(mode, below=below)
    return time.perf_counter() - t0


def warm_up(planners: Iterable[str] = COMPILED_MODES) -> float:
    """Compile, or load from the cache, everything a run with these planners calls.

    Useful once after installing, e.g. when building an image:
    ``python -c "from gaavoid_cosim.controllers.warmup import warm_up; warm_up()"``
    compiles both GA modes.

    Parameters
    ----------
    planners : iterable of str
        Planner names (default: both GA modes, ``"paper"`` and ``"rollout"``).

    Returns
    -------
    float
        Wall time taken, s.
    """
    t0 = time.perf_counter()
    warm_up_controllers()
    for planner in dict.fromkeys(planners):
        warm_up_planner(planner)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """``python -m gaavoid_cosim.controllers.warmup [--planner-only] [MODE ...]``.

    Compiles (or loads) the controllers and the named GA modes (default: both);
    ``--planner-only`` compiles the modes' planners alone and prints the name of
    each function numba starts compiling on stdout, one a line (what
    :func:`gaavoid_cosim.cli.stages.prepare_run` shows while it waits).  Exit
    code 0, or 2 for an unknown mode.
    """
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    alone = "--planner-only" in args
    modes = [a for a in args if a != "--planner-only"] or list(COMPILED_MODES)
    unknown = [m for m in modes if m not in COMPILED_MODES]
    if unknown:
        print(
            f"warmup: unknown mode {unknown[0]!r}; the compiled modes are "
            f"{', '.join(COMPILED_MODES)}",
            file=sys.stderr,
        )
        return 2
    if not alone:
        warm_up(modes)
        return 0
    from numba.core import event

    class Names(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            data = ev.data if isinstance(ev.data, dict) else {}
            func = getattr(data.get("dispatcher"), "py_func", None)
            if str(getattr(func, "__module__", "")).startswith("gaavoid_cosim"):
                print(getattr(func, "__name__", ""), flush=True)

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", Names()):
        for mode in modes:
            warm_up_planner(mode, below=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
