"""Run one configuration: resolve the scenario, open the plant, run the stack."""

from __future__ import annotations

from pathlib import Path

from gaavoid_cosim.core.protocols import FrameController, Planner, PlantLike
from gaavoid_cosim.experiments.config import ResolvedRun, RunConfig, resolve_scenario
from gaavoid_cosim.experiments.cosim import CoSimulation
from gaavoid_cosim.experiments.limits import RunLimits

# Opening the plant lives in experiments.plants and resolving a scenario in
# experiments.config (both lie below the co-simulation, which uses them); their
# names stay importable from here.
from gaavoid_cosim.experiments.plants import (
    close_plants,
    default_plant_path,
    interface_of,
    open_plant,
    open_run_plant,
)
from gaavoid_cosim.experiments.result import RunResult

__all__ = [
    "close_plants",
    "default_plant_path",
    "interface_of",
    "open_plant",
    "open_run_plant",
    "resolve_scenario",
    "run",
]


def run(
    config: RunConfig | ResolvedRun | None = None,
    *,
    planner: Planner | None = None,
    controller: FrameController | None = None,
    plant: PlantLike | str | Path | None = None,
    limits: RunLimits | None = None,
    log_file: str | Path | None = None,
) -> RunResult:
    """Run one co-simulation to its end: the paper's stack on one scenario and seed.

    Parameters
    ----------
    config : RunConfig or ResolvedRun, optional
        Scenario, seed, stack settings and plant; default ``RunConfig()``.  It
        is resolved once (:meth:`RunConfig.resolve`) before the plant is opened.
    planner : Planner, optional
        A planner instance replacing the one ``config.planner`` names (the
        reference filter, PID and steering stay the paper's).
    controller : FrameController, optional
        A frame controller replacing the whole stack.
    plant : PlantLike or str or pathlib.Path, optional
        A plant object or an FMU path replacing ``config.plant``.
    limits : RunLimits, optional
        Isolation of the FMU in a child process, the per-step watchdog and the
        run's wall-clock limit; default ``RunLimits()`` (see
        :mod:`gaavoid_cosim.experiments.limits`).
    log_file : str or pathlib.Path, optional
        CSV file the log is written to frame by frame as the run goes.

    Returns
    -------
    RunResult
        The log, the goal time and any plant fault; ``result.metrics()`` gives
        the numbers, ``result.save(directory)`` writes what ``gaavoid run``
        writes.  A crash or a hang of the plant, or the wall-clock limit, ends
        the run with ``result.error`` set and the log kept up to it.
    """
    if config is None:
        config = RunConfig()
    if isinstance(config, RunConfig):
        config = config.resolve()
    with CoSimulation(
        config, planner=planner, controller=controller, plant=plant, limits=limits
    ) as sim:
        sim.reset(log_file=log_file)
        return sim.run()
