"""How every co-simulated run is isolated and bounded: :class:`RunLimits`.

Every run -- ``gaavoid run``, ``gaavoid simulate``, a sweep, :func:`gaavoid_cosim.run`,
:class:`~gaavoid_cosim.experiments.cosim.CoSimulation` -- gets the defaults below
unless it is given its own :class:`RunLimits`:

* **isolation**: the FMU runs in a child process
  (:class:`~gaavoid_cosim.fmi.isolated.IsolatedPlant`), so a crash or a hang of
  the FMU ends the run with an error naming the stage, the signal and the
  step, and never takes the caller down.  ``isolate="auto"`` isolates every
  FMU but the project's own builds in the package's ``fmu/`` folder
  (:data:`ISOLATE_OWN_PLANTS`; see ``docs/faults.md`` for the measurement
  behind that choice);
* **a per-step watchdog** (``step_timeout``) and a limit for loading and
  initialising (``start_timeout``): a plant that does not answer in time is
  stopped;
* **a per-run wall-clock limit** (``wall_limit``; default
  :data:`WALL_BASE` + :data:`WALL_PER_SIMULATED_SECOND` x the simulated
  duration): a run that takes longer ends as a failure naming the frame;
* **a motion check** (``check_motion``): outputs that stop describing one
  motion -- ``x, y`` must move with ``v`` along ``course`` -- end the run as a
  plant fault (:class:`~gaavoid_cosim.core.plausibility.MotionCheck`); this is
  how a plant that lies about its units is caught.

A plant object handed to a run (``plant=Plant(...)``) is used as it is: its
owner chose how to run it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from gaavoid_cosim.core.ranges import Range
from gaavoid_cosim.fmi.isolated import DEFAULT_START_TIMEOUT, DEFAULT_STEP_TIMEOUT

__all__ = [
    "ISOLATE_MODES",
    "ISOLATE_OWN_PLANTS",
    "LIMIT_RANGES",
    "WALL_BASE",
    "WALL_PER_SIMULATED_SECOND",
    "RunLimits",
    "is_own_plant",
]

#: Values of :attr:`RunLimits.isolate`.
ISOLATE_MODES = ("auto", "always", "never")

#: Whether ``isolate="auto"`` isolates the project's own FMUs too (see docs/faults.md).
ISOLATE_OWN_PLANTS = False

#: Wall-clock seconds every run may take, plus :data:`WALL_PER_SIMULATED_SECOND` per simulated s.
WALL_BASE = 60.0

#: Wall-clock seconds a run may take per simulated second (a run takes ~0.04 s per s).
WALL_PER_SIMULATED_SECOND = 10.0


#: The admissible range of each time limit, and why (``docs/faults.md`` lists them).
#: They are wall-clock guards against faults; none changes a result.
LIMIT_RANGES: dict[str, Range] = {
    "step_timeout": Range(
        0.1,
        86_400.0,
        "s",
        "a healthy step takes about 1 ms, up to 100 times that on a loaded machine: a "
        "shorter limit would call a healthy plant hung",
    ),
    "start_timeout": Range(
        1.0,
        86_400.0,
        "s",
        "starting a child process and loading an FMU takes about 1 s on a loaded machine",
    ),
    "wall_limit": Range(
        1.0,
        1e8,
        "s",
        "starting a run takes about a second; the default for the longest run is 1e7 s",
    ),
}


def _positive_time(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"RunLimits.{name} must be a number of seconds, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"RunLimits.{name} must be a finite time > 0 s, got {value!r}")
    why = LIMIT_RANGES[name].problem(value)
    if why is not None:
        raise ValueError(f"RunLimits.{name} {why}")
    return float(value)


@dataclass(frozen=True)
class RunLimits:
    """Isolation and time limits of a co-simulated run.

    Parameters
    ----------
    isolate : {"auto", "always", "never"}
        Run the FMU in a child process: ``"auto"`` for every FMU but the
        project's own builds (:func:`is_own_plant`, unless
        :data:`ISOLATE_OWN_PLANTS`), ``"always"``, or ``"never"`` (a crash of
        the FMU then ends the calling process; its streamed log survives).
    step_timeout : float
        Seconds one step of an isolated plant may take, s.
    start_timeout : float
        Seconds for starting, loading and initialising an isolated plant, s.
    wall_limit : float, optional
        Wall-clock seconds the whole run may take, s; ``None``: :data:`WALL_BASE`
        + :data:`WALL_PER_SIMULATED_SECOND` x the simulated duration.
    check_motion : bool
        End the run when the plant's outputs stop describing one motion.
    """

    isolate: str = "auto"
    step_timeout: float = DEFAULT_STEP_TIMEOUT
    start_timeout: float = DEFAULT_START_TIMEOUT
    wall_limit: float | None = None
    check_motion: bool = True

    def __post_init__(self) -> None:
        if self.isolate not in ISOLATE_MODES:
            raise ValueError(
                f"RunLimits.isolate must be one of {', '.join(ISOLATE_MODES)}, got {self.isolate!r}"
            )
        object.__setattr__(self, "step_timeout", _positive_time("step_timeout", self.step_timeout))
        object.__setattr__(
            self, "start_timeout", _positive_time("start_timeout", self.start_timeout)
        )
        if self.wall_limit is not None:
            object.__setattr__(self, "wall_limit", _positive_time("wall_limit", self.wall_limit))
        if not isinstance(self.check_motion, bool):
            raise ValueError(
                f"RunLimits.check_motion must be True or False, got {self.check_motion!r}"
            )

    def wall_limit_for(self, duration: float) -> float:
        """The wall-clock limit of a run of ``duration`` simulated seconds, s."""
        if self.wall_limit is not None:
            return self.wall_limit
        return WALL_BASE + WALL_PER_SIMULATED_SECOND * float(duration)

    def isolates(self, fmu: str | Path) -> bool:
        """Whether a run of this FMU steps it in a child process."""
        if self.isolate == "always":
            return True
        if self.isolate == "never":
            return False
        return ISOLATE_OWN_PLANTS or not is_own_plant(fmu)


def is_own_plant(fmu: str | Path) -> bool:
    """True for an FMU in the project's build folder ``fmu/`` (where ``gaavoid build-fmu`` writes).

    Those are exported from the CasADi models in ``plant_models`` (no foreign
    code).  Every other FMU counts as foreign -- also one copied into that
    folder by hand, which is why the folder is not meant for other files.
    """
    import importlib.util

    spec = importlib.util.find_spec("plant_models")
    if spec is None or spec.origin is None:
        return False
    own_dir = Path(spec.origin).resolve().parents[1] / "fmu"
    return Path(fmu).resolve().parent == own_dir
