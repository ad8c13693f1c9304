"""The plant a run steps: the reference build, its FMI interface, opened once per process.

Plants are kept per process, keyed by the FMU, the mapping and their
modification times, so repeated runs skip the unpacking; an isolated plant's
child process serves every run of this process.  :func:`close_plants` (also
run at exit) closes them all.
"""

from __future__ import annotations

import atexit
from collections.abc import Callable
from functools import partial
from pathlib import Path

from gaavoid_cosim.experiments.limits import RunLimits, is_own_plant
from gaavoid_cosim.fmi.isolated import IsolatedPlant
from gaavoid_cosim.fmi.plant import Plant

__all__ = [
    "close_plants",
    "default_plant_path",
    "identification_probe",
    "interface_of",
    "open_plant",
    "open_run_plant",
]


def default_plant_path() -> Path:
    """The reference plant's FMU, built first when missing or stale."""
    from plant_models.export import build_fmu

    return build_fmu("reference")


#: Names of the FMI interfaces in messages.
_INTERFACE_NAMES = {"ME": "ModelExchange", "CS": "CoSimulation"}


def interface_of(path: str | Path, interface: str = "auto") -> str:
    """The FMI interface a plant opened with ``interface`` steps, read from the FMU alone.

    Reads the model description only (no unpacking, no instance), so that a
    command can refuse an interface the FMU lacks before anything runs, and
    record which interface its runs step.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    interface : {"auto", "me", "cs"}
        As :attr:`RunConfig.interface`.

    Returns
    -------
    str
        ``"ME"`` or ``"CS"``: what :class:`~gaavoid_cosim.fmi.plant.Plant`
        picks (``"auto"``: CoSimulation when the FMU has it).

    Raises
    ------
    PlantLoadError
        The FMU cannot be read, or lacks the interface asked for (the message
        names the FMU and the interfaces it offers).
    ValueError
        ``interface`` is not one of ``"auto"``, ``"me"``, ``"cs"``.
    """
    from gaavoid_cosim.experiments.config import plant_kind
    from gaavoid_cosim.fmi.plant import PlantLoadError, read_model_description

    kind = plant_kind(interface)
    md = read_model_description(path)
    offers = {k: v for k, v in (("ME", md.modelExchange), ("CS", md.coSimulation)) if v}
    if kind == "auto":
        return "CS" if "CS" in offers else "ME"
    if kind not in offers:
        shown = ", ".join(f"{_INTERFACE_NAMES[k]} ({k.lower()})" for k in offers) or "none"
        raise PlantLoadError(
            f"{path}: has no {_INTERFACE_NAMES[kind]} interface (interface {interface!r} asked "
            f"for); it offers: {shown}"
        )
    return kind


_PLANTS: dict[tuple, Plant] = {}
_ISOLATED: dict[tuple, IsolatedPlant] = {}


def _plant_key(
    path: str | Path, rtol: float, mapping: str | Path | None, kind: str = "auto"
) -> tuple:
    from gaavoid_cosim.fmi.mapping import sidecar_path

    fmu = Path(path).resolve()
    map_file = Path(mapping).resolve() if mapping is not None else sidecar_path(fmu)
    return (
        str(fmu),
        float(rtol),
        kind,
        str(map_file) if (mapping is not None or map_file.is_file()) else "",
        fmu.stat().st_mtime if fmu.exists() else 0.0,
        map_file.stat().st_mtime if map_file.is_file() else 0.0,
    )


def open_plant(
    path: str | Path,
    rtol: float = 1e-6,
    mapping: str | Path | None = None,
    *,
    kind: str = "auto",
) -> Plant:
    """A loaded plant in this process, kept per process so repeated runs skip the unpacking.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    mapping : str or pathlib.Path, optional
        Mapping file; ``None`` uses the sidecar ``<stem>.map.toml`` if present.
    kind : {"auto", "ME", "CS"}
        The FMI interface to step (:class:`~gaavoid_cosim.fmi.plant.Plant`;
        :attr:`RunConfig.plant_kind` gives it for a configuration).

    Raises
    ------
    PlantLoadError
        As :class:`~gaavoid_cosim.fmi.plant.Plant`, e.g. an FMU without the
        interface ``kind`` asks for (the message names what it offers).

    Notes
    -----
    The cache key holds the files' modification times, so a rebuilt FMU or an
    edited mapping is loaded afresh.  Runs open their plant with
    :func:`open_run_plant`, which isolates it in a child process by default.
    """
    key = _plant_key(path, rtol, mapping, kind)
    plant = _PLANTS.get(key)
    if plant is None:
        plant = Plant(path, kind=kind, rtol=rtol, mapping=mapping)
        _PLANTS[key] = plant
    return plant


def open_run_plant(
    path: str | Path,
    rtol: float = 1e-6,
    mapping: str | Path | None = None,
    limits: RunLimits | None = None,
    *,
    kind: str = "auto",
) -> Plant | IsolatedPlant:
    """The plant a run steps: in a child process or in this one, as ``limits`` say.

    Kept per process like :func:`open_plant` (one cache for both): an isolated
    plant's child process serves every run of this process (and is replaced
    after a fault).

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
    kind : {"auto", "ME", "CS"}
        The FMI interface to step, in this process or in the child.
    """
    limits = limits if limits is not None else RunLimits()
    key = _plant_key(path, rtol, mapping, kind)
    if limits.isolates(path):
        key = (*key, limits.step_timeout, limits.start_timeout)
        isolated = _ISOLATED.get(key)
        if isolated is None:
            isolated = _ISOLATED[key] = _isolated(path, rtol, mapping, limits, kind)
        return isolated
    plant = _PLANTS.get(key)
    if plant is None:
        plant = _PLANTS[key] = Plant(path, kind=kind, rtol=rtol, mapping=mapping)
    return plant


def _isolated(
    path: str | Path, rtol: float, mapping: str | Path | None, limits: RunLimits, kind: str
) -> IsolatedPlant:
    """A new instance of the plant in a child process, not kept."""
    return IsolatedPlant(
        path,
        kind=kind,
        rtol=rtol,
        mapping=mapping,
        step_timeout=limits.step_timeout,
        start_timeout=limits.start_timeout,
    )


def identification_probe(
    path: str | Path,
    rtol: float = 1e-6,
    mapping: str | Path | None = None,
    limits: RunLimits | None = None,
    *,
    kind: str = "auto",
) -> Callable[[], IsolatedPlant] | None:
    """How the plant identification of a run opens its own instance of the plant.

    The experiments (:func:`~gaavoid_cosim.experiments.identify.plant_model`)
    step the plant before the run; stepped in this process, a crash of a
    foreign FMU in them would end the process before the run's log starts, so
    they step a new instance in a child process (made only when the plant is
    not measured yet).

    Parameters
    ----------
    path, rtol, mapping, limits, kind
        As :func:`open_run_plant` opens the run's plant.

    Returns
    -------
    callable or None
        Opens the instance (a context manager); None when the experiments may
        step the run's plant: it is isolated already, or it is the project's
        own build.
    """
    limits = limits if limits is not None else RunLimits()
    if limits.isolates(path) or is_own_plant(path):
        return None
    return partial(_isolated, path, rtol, mapping, limits, kind)


def close_plants() -> None:
    """Close every plant this process keeps (their child processes end, their files go)."""
    plants: list[Plant | IsolatedPlant] = [*_ISOLATED.values(), *_PLANTS.values()]
    _ISOLATED.clear()
    _PLANTS.clear()
    for plant in plants:
        plant.close()


atexit.register(close_plants)
