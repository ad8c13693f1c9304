"""Run one configuration: resolve the scenario, open the plant, run the stack."""

from __future__ import annotations

import atexit
from pathlib import Path

from gaavoid_cosim.core.protocols import FrameController, Planner, PlantLike
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.limits import RunLimits
from gaavoid_cosim.experiments.result import RunResult
from gaavoid_cosim.fmi.isolated import IsolatedPlant
from gaavoid_cosim.fmi.plant import Plant
from gaavoid_cosim.world import Scenario, load_scenario


def resolve_scenario(scenario: str | Path | Scenario) -> Scenario:
    """A :class:`Scenario` from a packaged name, a TOML path or a Scenario."""
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def default_plant_path() -> Path:
    """The reference plant's FMU, built first when missing or stale."""
    from plant_models.export import build_fmu

    return build_fmu("reference")


_PLANTS: dict[tuple[str, float, str, float, float], Plant] = {}
_ISOLATED: dict[tuple, IsolatedPlant] = {}


def _plant_key(path: str | Path, rtol: float, mapping: str | Path | None) -> tuple:
    from gaavoid_cosim.fmi.mapping import sidecar_path

    fmu = Path(path).resolve()
    map_file = Path(mapping).resolve() if mapping is not None else sidecar_path(fmu)
    return (
        str(fmu),
        float(rtol),
        str(map_file) if (mapping is not None or map_file.is_file()) else "",
        fmu.stat().st_mtime if fmu.exists() else 0.0,
        map_file.stat().st_mtime if map_file.is_file() else 0.0,
    )


def open_plant(path: str | Path, rtol: float = 1e-6, mapping: str | Path | None = None) -> Plant:
    """A loaded plant in this process, kept per process so repeated runs skip the unpacking.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    mapping : str or pathlib.Path, optional
        Mapping file; ``None`` uses the sidecar ``<stem>.map.toml`` if present.

    Notes
    -----
    The cache key holds the files' modification times, so a rebuilt FMU or an
    edited mapping is loaded afresh.  Runs open their plant with
    :func:`open_run_plant`, which isolates it in a child process by default.
    """
    key = _plant_key(path, rtol, mapping)
    plant = _PLANTS.get(key)
    if plant is None:
        plant = Plant(path, rtol=rtol, mapping=mapping)
        _PLANTS[key] = plant
    return plant


def open_run_plant(
    path: str | Path,
    rtol: float = 1e-6,
    mapping: str | Path | None = None,
    limits: RunLimits | None = None,
) -> Plant | IsolatedPlant:
    """The plant a run steps: in a child process or in this one, as ``limits`` say.

    Kept per process like :func:`open_plant`: an isolated plant's child process
    serves every run of this process (and is replaced after a fault).

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    mapping : str or pathlib.Path, optional
        Mapping file; ``None`` uses the sidecar ``<stem>.map.toml`` if present.
    limits : RunLimits, optional
        Isolation and watchdog; default ``RunLimits()``.
    """
    limits = limits if limits is not None else RunLimits()
    if not limits.isolates(path):
        return open_plant(path, rtol, mapping)
    key = (*_plant_key(path, rtol, mapping), limits.step_timeout, limits.start_timeout)
    plant = _ISOLATED.get(key)
    if plant is None:
        plant = IsolatedPlant(
            path,
            rtol=rtol,
            mapping=mapping,
            step_timeout=limits.step_timeout,
            start_timeout=limits.start_timeout,
        )
        _ISOLATED[key] = plant
    return plant


def close_plants() -> None:
    """Close every plant this process keeps (their child processes end, their files go)."""
    plants: list[Plant | IsolatedPlant] = [*_ISOLATED.values(), *_PLANTS.values()]
    _ISOLATED.clear()
    _PLANTS.clear()
    for plant in plants:
        plant.close()


atexit.register(close_plants)


def run(
    config: RunConfig | None = None,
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
    config : RunConfig, optional
        Scenario, seed, stack settings and plant; default ``RunConfig()``.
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
    from gaavoid_cosim.experiments.cosim import CoSimulation

    with CoSimulation(
        config, planner=planner, controller=controller, plant=plant, limits=limits
    ) as sim:
        sim.reset(log_file=log_file)
        return sim.run()
