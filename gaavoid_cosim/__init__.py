"""gaavoid-cosim: a co-simulation testbed in which a 4-wheeled robot avoids moving obstacles.

The plant is an FMU stepped through fmpy every frame of 1/30 s; the
controllers -- a genetic-algorithm planner (Velocity Obstacles + Artificial
Potential Field fitness), a weighted moving average of its output, a
self-tuning PID on speed and a steering controller with a brake rule -- run
outside it, in Python.  All quantities are SI: m, m/s, rad, s, N.m.

Quick start
-----------
>>> import gaavoid_cosim as gc
>>> result = gc.run(gc.RunConfig(scenario="paper", seed=1))  # doctest: +SKIP
>>> result.metrics().travel_time  # s  # doctest: +SKIP

Your own planner (anything with ``reset(seed)`` and ``step(t, inputs) -> [vx, vy]``):

>>> class Straight:
...     def reset(self, seed): pass
...     def step(self, t, inputs):
...         d = inputs.goal - inputs.position
...         return 2.0 * d / max(float((d @ d) ** 0.5), 1e-9)
>>> result = gc.run(planner=Straight())  # doctest: +SKIP

The public API
--------------
Runs
    :func:`run`, :class:`RunConfig`, :class:`RunResult`, :func:`simulate`,
    :class:`CoSimulation` (step the loop yourself), :func:`save_runs`.
Plug-ins
    :class:`Planner`, :class:`FrameController`, :class:`FrameCommand`,
    :func:`register_planner`, :func:`planner_names`, :class:`PaperController`,
    :class:`StackConfig`.
Signals
    :class:`RobotState`, :class:`ObstacleSet`, :class:`Bounds`,
    :class:`PlannerInputs`, :class:`PlannerDecision`, :class:`RunLog`,
    :class:`RunMetrics`.
World
    :class:`Scenario`, :func:`load_scenario`, :func:`list_scenarios`, :class:`World`.
Plants
    :class:`Plant` (an FMU through fmpy), :class:`PlantError`.
Sweeps
    :func:`sweep`, :func:`load_sweep`, :func:`list_sweeps`, :class:`SweepSpec`,
    :class:`SweepResults`.

Names are imported on first use, so ``import gaavoid_cosim`` is cheap and
loads neither fmpy nor CasADi.  ``import gaavoid_cosim.gym`` registers the
Gymnasium environment ``gaavoid/PaperObstacles-v0`` (extra ``gym``).
"""

# Nothing is imported here under its own name: ``dir(gaavoid_cosim)`` is the public API
# (``__all__``) and nothing else (tests/test_api.py).
import importlib as _importlib
import importlib.metadata as _metadata
import typing as _typing

try:
    __version__: str = _metadata.version("gaavoid-cosim")
except _metadata.PackageNotFoundError:  # pragma: no cover - a tree that is not installed
    __version__ = "0+unknown"

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    # runs
    "run": "gaavoid_cosim.experiments.runner",
    "RunConfig": "gaavoid_cosim.experiments.config",
    "RunResult": "gaavoid_cosim.experiments.result",
    "save_runs": "gaavoid_cosim.experiments.result",
    "CoSimulation": "gaavoid_cosim.experiments.cosim",
    "simulate": "gaavoid_cosim.experiments.cosim",
    # plug-ins
    "Planner": "gaavoid_cosim.core.protocols",
    "FrameController": "gaavoid_cosim.core.protocols",
    "FrameCommand": "gaavoid_cosim.core.protocols",
    "register_planner": "gaavoid_cosim.controllers.registry",
    "planner_names": "gaavoid_cosim.controllers.registry",
    "PaperController": "gaavoid_cosim.controllers.stack",
    "StackConfig": "gaavoid_cosim.controllers.stack",
    # signals
    "RobotState": "gaavoid_cosim.core.signals",
    "ObstacleSet": "gaavoid_cosim.core.signals",
    "Bounds": "gaavoid_cosim.core.signals",
    "PlannerInputs": "gaavoid_cosim.core.planning",
    "PlannerDecision": "gaavoid_cosim.core.planning",
    "RunLog": "gaavoid_cosim.core.runlog",
    "RunMetrics": "gaavoid_cosim.experiments.metrics",
    # world
    "Scenario": "gaavoid_cosim.world",
    "ScenarioError": "gaavoid_cosim.world",
    "load_scenario": "gaavoid_cosim.world",
    "list_scenarios": "gaavoid_cosim.world",
    "World": "gaavoid_cosim.world",
    # plants
    "Plant": "gaavoid_cosim.fmi.plant",
    "PlantError": "gaavoid_cosim.fmi.plant",
    # sweeps
    "sweep": "gaavoid_cosim.experiments.sweep",
    "load_sweep": "gaavoid_cosim.experiments.sweep",
    "list_sweeps": "gaavoid_cosim.experiments.sweep",
    "SweepSpec": "gaavoid_cosim.experiments.sweep",
    "SweepResults": "gaavoid_cosim.experiments.sweep",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> _typing.Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gaavoid_cosim' has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public API (``__all__``) and the module's own dunder attributes.

    The sub-packages (``gaavoid_cosim.experiments``, ...) stay importable; they
    are not listed, since loading a public name binds some of them here.
    """
    return sorted({n for n in globals() if n.startswith("__")} | set(__all__))


if _typing.TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from gaavoid_cosim.controllers.registry import planner_names, register_planner
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.core.planning import PlannerDecision, PlannerInputs
    from gaavoid_cosim.core.protocols import FrameCommand, FrameController, Planner
    from gaavoid_cosim.core.runlog import RunLog
    from gaavoid_cosim.core.signals import Bounds, ObstacleSet, RobotState
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation, simulate
    from gaavoid_cosim.experiments.metrics import RunMetrics
    from gaavoid_cosim.experiments.result import RunResult, save_runs
    from gaavoid_cosim.experiments.runner import run
    from gaavoid_cosim.experiments.sweep import (
        SweepResults,
        SweepSpec,
        list_sweeps,
        load_sweep,
        sweep,
    )
    from gaavoid_cosim.fmi.plant import Plant, PlantError
    from gaavoid_cosim.world import (
        Scenario,
        ScenarioError,
        World,
        list_scenarios,
        load_scenario,
    )
