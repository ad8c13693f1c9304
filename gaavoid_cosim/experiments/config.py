"""What one co-simulated run of the paper's stack is, as data.

:class:`RunConfig` is what a user or a sweep writes; :meth:`RunConfig.resolve`
turns it, in one pass, into a :class:`ResolvedRun`: the reading parsed once,
the scenario with the reading applied, the run's time limit and frame count,
the stack's settings and the plant to open with its mapping.  The
co-simulation is built from the resolved run alone.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gaavoid_cosim.core.loop import MAX_FRAMES, RunLimitError
from gaavoid_cosim.core.ranges import Range

if TYPE_CHECKING:
    from gaavoid_cosim.controllers.stack import StackConfig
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


def run_frames(scenario: Scenario, duration: float | None) -> tuple[float, int]:
    """The time limit (s) and the frame count of a run of ``duration`` s on ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Gives the frame rate, and the timeout when ``duration`` is None.
    duration : float, optional
        Simulated time, s.

    Raises
    ------
    RunLimitError
        The run would have more than :data:`~gaavoid_cosim.core.loop.MAX_FRAMES`
        frames, or less than one; the message gives the number.
    ValueError
        ``duration`` is not a finite time > 0 s.
    """
    limit = scenario.run.timeout if duration is None else duration
    if isinstance(limit, bool) or not isinstance(limit, int | float):
        raise ValueError(f"duration must be a number of seconds, got {limit!r}")
    limit = float(limit)
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"duration must be a finite time > 0 s, got {limit!r}")
    rate = scenario.run.frame_rate
    frames = int(round(limit * rate))
    if frames > MAX_FRAMES:
        raise RunLimitError(
            f"duration {limit:g} s at {rate:g} Hz would be {frames:,} frames, more than the "
            f"{MAX_FRAMES:,} a run may have (at most {MAX_FRAMES / rate:g} s at {rate:g} Hz)"
        )
    if frames < 1:
        raise RunLimitError(
            f"duration {limit:g} s at {rate:g} Hz is shorter than one frame "
            f"({1 / rate:g} s): the run would have no frame"
        )
    return limit, frames


@dataclass(frozen=True)
class ResolvedRun:
    """One run's configuration resolved once: the parts a co-simulation is built from.

    Made by :meth:`RunConfig.resolve`; nothing of a run reads its
    :class:`RunConfig` again.

    Parameters
    ----------
    config : RunConfig
        The configuration resolved (the result's record of the run).
    reading : Reading
        The reading of the paper's open decisions, parsed once.
    scenario : Scenario
        The scenario with the reading applied.
    limit : float
        The run's simulated time limit, s (``config.duration``, else the
        scenario's timeout).
    frames : int
        Frames of a run of ``limit`` s at the scenario's frame rate.
    stack : StackConfig
        The paper stack's settings at the scenario's frame rate, the reading
        and the GA size overrides applied (before the plant's kinematics and
        rollout model are known: the co-simulation adds those).
    plant : str or pathlib.Path, optional
        The FMU file; ``None`` is the reference plant (built when the run
        opens it, if missing).
    plant_map : str or pathlib.Path, optional
        The mapping file the plant is opened with (the reading's generated
        one when it sets plant options); ``None``: the FMU's sidecar, if any.
    plant_kind : {"auto", "ME", "CS"}
        The FMI interface the plant is opened with.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    """

    config: RunConfig
    reading: Reading
    scenario: Scenario
    limit: float
    frames: int
    stack: StackConfig
    plant: str | Path | None
    plant_map: str | Path | None
    plant_kind: str
    rtol: float

    @property
    def seed(self) -> int:
        """Seed of the obstacles and of the planner."""
        return self.config.seed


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

    def resolve(self, scenario: Scenario | None = None) -> ResolvedRun:
        """This run's parts, built in one pass: what a co-simulation is made of.

        The reading is parsed once and applied to the scenario, the stack's
        settings and the plant's mapping; the run's frame count is checked
        before anything is opened.

        Parameters
        ----------
        scenario : Scenario, optional
            A scenario object run instead of the one :attr:`scenario` names
            (the reading applies to it too).

        Returns
        -------
        ResolvedRun

        Raises
        ------
        RunLimitError
            The duration at the scenario's frame rate would make more than
            :data:`~gaavoid_cosim.core.loop.MAX_FRAMES` frames, or less than one.
        ValueError
            :attr:`period` is longer than the run's frames allow
            (:func:`period_limit`).
        ReadingError
            The reading does not fit the scenario, or sets plant options on a
            run that names its own mapping.
        """
        from gaavoid_cosim.experiments.readings import load_reading

        # A reading changes the scenario's perception and obstacles, never its run
        # table (frame rate, timeout): the frames and the stack's rate come first.
        base = resolve_scenario(scenario if scenario is not None else self.scenario)
        limit, frames = run_frames(base, self.duration)
        if self.period > period_limit(frames):
            raise ValueError(
                f"RunConfig.period = {self.period:,} frames is longer than the run's "
                f"{frames:,} frames: the reference filter averages the last M planner outputs "
                f"and keeps them, so M must be in [1, {period_limit(frames):,}] (the run's "
                "frames, or 50, the paper's longest M, if more)"
            )
        kind = plant_kind(self.interface)
        reading = load_reading(self.reading)
        resolved = reading.apply_scenario(base)
        plant_map = reading.plant_map(self.plant_map)
        stack = self._stack(base.run.frame_rate, reading)
        if resolved.run != base.run:
            raise RuntimeError(
                f"reading {reading.spec} changed the run table of scenario {base.name!r}; "
                "the run's frames and the stack's rate were taken before it"
            )
        return ResolvedRun(
            config=self,
            reading=reading,
            scenario=resolved,
            limit=limit,
            frames=frames,
            stack=stack,
            plant=self.plant,
            plant_map=plant_map
            if plant_map is None or isinstance(plant_map, str | Path)
            else Path(plant_map),
            plant_kind=kind,
            rtol=self.rtol,
        )

    def stack_config(self, frame_rate: float = 30.0):
        """The :class:`~gaavoid_cosim.controllers.stack.StackConfig` this run uses."""
        return self._stack(frame_rate, self.resolved_reading())

    def _stack(self, frame_rate: float, reading: Reading) -> StackConfig:
        """The paper's stack at ``frame_rate`` (Hz), ``reading`` and this run's choices applied."""
        from gaavoid_cosim.controllers.stack import StackConfig

        stack = StackConfig.paper(
            period=self.period,
            weights=self.weights,
            adaptive=self.pid != "fixed",
            planner_mode=self.planner,
            frame_rate=frame_rate,
        )
        stack = reading.apply_stack(stack)
        # This run's own GA size and speed law override the reading's.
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
