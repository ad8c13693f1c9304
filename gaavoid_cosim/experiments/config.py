"""What one co-simulated run of the paper's stack is, as data."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gaavoid_cosim.core.loop import MAX_FRAMES
from gaavoid_cosim.core.ranges import Range

if TYPE_CHECKING:
    from gaavoid_cosim.experiments.readings import Reading
    from gaavoid_cosim.world import Scenario

#: Speed-controller modes a run accepts: Table-4 gains, the MIT rule, the projected
#: normalised gradient (:mod:`gaavoid_cosim.controllers.adaptation`).
PID_MODES = ("fixed", "adaptive", "projected")

#: FMI interfaces a run may step: ``"auto"`` (CoSimulation when the FMU has it, else
#: Model Exchange), ``"me"`` (Model Exchange, the project's reference) or ``"cs"``
#: (CoSimulation).
INTERFACES = ("auto", "me", "cs")


#: The admissible range of every number of a :class:`RunConfig`, and why (the command
#: line's flags use the same; ``README.md`` lists them).
RUN_RANGES: dict[str, Range] = {
    "seed": Range(0, 2**32, "", "seeds are 32-bit, as numpy's", hi_open=True, integer=True),
    "period": Range(
        1,
        MAX_FRAMES,
        "frames",
        "the reference filter keeps the last M planner outputs and a run has at most "
        "1,000,000 frames; each run also checks M against its own frame count",
        integer=True,
    ),
    "weights": Range(0.0, 1.0, "", "each a share of the fitness; the three sum to 1"),
    "duration": Range(
        0.0,
        1e6,
        "s",
        "11.6 days of simulated time, and at most 1,000,000 frames at the scenario's rate",
        lo_open=True,
    ),
    "brake_after": Range(
        0.0, 1e6, "s", "a time within the longest run (open-loop runs of gaavoid simulate)"
    ),
    "rtol": Range(
        1e-12,
        1e-2,
        "",
        "tighter than 1e-12 is below what float64 arithmetic can hold the solver to; looser "
        "than 1e-2 the plant's error exceeds what the metrics resolve",
    ),
    "population": Range(
        2,
        10_000,
        "candidates",
        "every frame evaluates population x generations candidates; 10,000 already takes "
        "seconds a frame",
        integer=True,
    ),
    "generations": Range(
        0,
        10_000,
        "",
        "every frame evaluates population x generations candidates; 10,000 already takes "
        "seconds a frame",
        integer=True,
    ),
}


#: The paper's longest reference period M, frames: every run may use it, however short.
PAPER_PERIOD_MAX = 50


def period_limit(frames: int) -> int:
    """The longest reference period a run of ``frames`` frames accepts, frames.

    The filter keeps its last M planner outputs, so its memory is bounded by
    the run's own frame count; any M the paper uses (up to
    :data:`PAPER_PERIOD_MAX`) is accepted on a shorter run too.
    """
    return max(int(frames), PAPER_PERIOD_MAX)


def _check(name: str, value: Any) -> None:
    why = RUN_RANGES[name].problem(value)
    if why is not None:
        raise ValueError(f"RunConfig.{name} {why}")


def _check_path(name: str, value: Any, *, optional: bool) -> None:
    """A name or path field must be a non-empty text or a path (or None where optional)."""
    if value is None and optional:
        return
    if isinstance(value, os.PathLike) and not isinstance(os.fspath(value), bytes):
        return
    if isinstance(value, str) and value.strip():
        return
    if name == "scenario":
        from gaavoid_cosim.world import Scenario

        if isinstance(value, Scenario):  # resolve_scenario takes one as it is
            return
    what = "a file path" if name != "scenario" else "a packaged scenario name or a file path"
    none = " or None" if optional else ""
    raise ValueError(
        f"RunConfig.{name} must be {what} (str or pathlib.Path){none}, "
        f"got {type(value).__name__} {value!r:.80}"
    )


def plant_kind(interface: str) -> str:
    """The ``kind`` :class:`~gaavoid_cosim.fmi.plant.Plant` takes for an interface name.

    Parameters
    ----------
    interface : {"auto", "me", "cs"}
        As :attr:`RunConfig.interface`.

    Returns
    -------
    str
        ``"auto"``, ``"ME"`` or ``"CS"``.

    Raises
    ------
    ValueError
        ``interface`` is not one of :data:`INTERFACES`.
    """
    if interface not in INTERFACES:
        raise ValueError(f"interface must be one of {', '.join(INTERFACES)}, got {interface!r}")
    return "auto" if interface == "auto" else interface.upper()


def resolve_scenario(scenario: str | Path | Scenario) -> Scenario:
    """A :class:`~gaavoid_cosim.world.Scenario` from a packaged name, a TOML path or a Scenario."""
    from gaavoid_cosim.world import Scenario, load_scenario

    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


@dataclass(frozen=True)
class RunConfig:
    """One co-simulation run of the paper's stack, as data (what a sweep varies).

    Every number is checked against :data:`RUN_RANGES` at construction.

    Parameters
    ----------
    scenario : str or pathlib.Path
        Packaged scenario name (``"paper"``, ``"dense"``) or a TOML file.
    seed : int
        Seed of the obstacles and of the planner.
    period : int
        ``M`` of the reference filter (Eq. 12), frames; at most the run's own
        frame count (checked when the run starts).
    weights : tuple of float
        ``(alpha, beta, gamma)`` of the fitness (Eq. 5); they must sum to 1.
    pid : {"fixed", "adaptive", "projected"}
        Fixed Table-4 gains, the self-tuning MIT rule, or the projected
        normalised gradient onto a checked gain box (its gains never leave the
        box; what is proven and what is measured of the box:
        :mod:`gaavoid_cosim.controllers.adaptation`).
    planner : str
        Planner name: a GA mode (``"paper"``, ``"rollout"``), a peer
        (``"orca"``, ``"straight"``) or a name added with
        :func:`gaavoid_cosim.register_planner`.
    plant : str or pathlib.Path, optional
        FMU file; ``None`` builds (when missing) and uses the reference plant.
    plant_map : str or pathlib.Path, optional
        Mapping file (TOML) for a plant whose names, units or conventions
        differ from the contract; ``None`` uses ``<plant stem>.map.toml``
        beside the FMU if there is one (see ``fmu/README.md``).
    duration : float, optional
        Simulated time limit, s; default the scenario's timeout.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    interface : {"auto", "me", "cs"}
        The FMI interface of the plant to step: ``"auto"`` steps CoSimulation
        when the FMU has it, else Model Exchange; ``"me"`` and ``"cs"`` ask
        for one (an FMU without it is refused when the plant is opened,
        naming what it offers).  A plant object handed to the run is used as
        it is.
    population, generations : int, optional
        GA size overrides; ``None`` keeps the planner's defaults (or the
        reading's ``ga_size``).
    reading : str, optional
        A reading of the paper's open decisions
        (:mod:`gaavoid_cosim.experiments.readings`): a preset (``"today"``,
        ``"paper-calibrated"``), a reading file (``.toml``), ``option=value``
        items, or several of these separated by commas; ``None`` is today's
        reading (``docs/decisions.md``).
    """

    scenario: str | Path = "paper"
    seed: int = 0
    period: int = 10
    weights: tuple[float, float, float] = (0.3, 0.7, 0.0)
    pid: str = "adaptive"
    planner: str = "paper"
    plant: str | Path | None = None
    plant_map: str | Path | None = None
    duration: float | None = None
    rtol: float = 1e-6
    interface: str = "auto"
    population: int | None = None
    generations: int | None = None
    reading: str | None = None

    def __post_init__(self) -> None:
        if self.pid not in PID_MODES:
            raise ValueError(f"RunConfig.pid must be one of {PID_MODES}, got {self.pid!r}")
        for name in ("seed", "period", "rtol"):
            _check(name, getattr(self, name))
        # numpy's integers and floats are numbers too; held as Python's own.
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "period", int(self.period))
        if self.duration is not None:
            _check("duration", self.duration)
            object.__setattr__(self, "duration", float(self.duration))
        for name in ("scenario", "plant", "plant_map"):
            _check_path(name, getattr(self, name), optional=name != "scenario")
        for name in ("population", "generations"):
            if getattr(self, name) is not None:
                _check(name, getattr(self, name))
        if isinstance(self.weights, str) or not hasattr(self.weights, "__len__"):
            raise ValueError(
                f"RunConfig.weights must be three numbers (alpha, beta, gamma), got "
                f"{self.weights!r}"
            )
        if len(self.weights) != 3:
            raise ValueError(
                f"RunConfig.weights must be three numbers (alpha, beta, gamma), got "
                f"{len(self.weights)}: {self.weights!r}"
            )
        for w in self.weights:
            _check("weights", w)
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        if not isinstance(self.interface, str) or self.interface not in INTERFACES:
            raise ValueError(
                f"RunConfig.interface must be one of {', '.join(INTERFACES)}, "
                f"got {self.interface!r}"
            )
        if self.reading is not None and (not isinstance(self.reading, str) or not self.reading):
            raise ValueError(f"RunConfig.reading must be a non-empty text, got {self.reading!r}")
        # Validate the controller settings (and the reading) now, not frames into a run.
        self.stack_config()

    def stack_config(self, frame_rate: float = 30.0):
        """The :class:`~gaavoid_cosim.controllers.stack.StackConfig` this run uses."""
        from dataclasses import replace

        from gaavoid_cosim.controllers.stack import StackConfig

        stack = StackConfig.paper(
            period=self.period,
            weights=self.weights,
            adaptive=self.pid != "fixed",
            planner_mode=self.planner,
            frame_rate=frame_rate,
        )
        stack = self.resolved_reading().apply_stack(stack)
        if self.population is not None:
            stack = replace(stack, planner=replace(stack.planner, population=self.population))
        if self.generations is not None:
            stack = replace(stack, planner=replace(stack.planner, generations=self.generations))
        if self.pid == "projected":
            stack = replace(stack, speed=replace(stack.speed, adaptation="projected"))
        return stack

    @property
    def plant_kind(self) -> str:
        """The ``kind`` the plant is opened with: ``"auto"``, ``"ME"`` or ``"CS"``."""
        return plant_kind(self.interface)

    def resolved_reading(self) -> Reading:
        """The :class:`~gaavoid_cosim.experiments.readings.Reading` this run uses."""
        from gaavoid_cosim.experiments.readings import load_reading

        return load_reading(self.reading)

    def scenario_object(self) -> Scenario:
        """The :class:`~gaavoid_cosim.world.Scenario` this run uses (the reading applied)."""
        return self.resolved_reading().apply_scenario(resolve_scenario(self.scenario))

    def plant_map_path(self) -> str | Path | None:
        """The mapping file this run opens its plant with (a reading may generate one)."""
        path = self.resolved_reading().plant_map(self.plant_map)
        return path if path is None or isinstance(path, str | Path) else Path(path)
