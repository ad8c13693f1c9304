"""Scenario files and the obstacle world: moving disks, walls, goal box, perception.

A *scenario* is a TOML file that fixes everything about the environment of one
run except the robot's controllers: the plane, the robot's start, the goal box,
the obstacle groups, how obstacles are spawned, the sensing range and the
run's timeout and frame rate.  A :class:`World` is one seeded realisation of a
scenario: it places the obstacles, moves them in straight lines, bounces them
off the walls and answers the robot's perception queries.  Obstacles do not
interact with each other or with the robot: they pass through (the run goes
on and the metrics count the contacts).

Scenario schema
---------------
Every key below is required unless a default is given; any other key, at any
level, is an error.  Lengths in m, angles in rad, speeds in m/s, times in s.
Every number also lies in the range :data:`SCENARIO_RANGES` gives it, with
the reason (``docs/scenarios.md`` lists them): e.g. plane sides up to 10 km,
the course within one turn either way, obstacle speeds up to 100 m/s, a frame
rate of 1 to 1,000 Hz.
The plane's origin is its lower-left corner, x along the width, y along the
length (see :mod:`gaavoid_cosim.core.signals`)::

    name = "paper"              # optional, default: the file's stem
    description = "..."         # optional, default ""

    [plane]
    width = 10.0                # x extent, m, > 0
    length = 20.0               # y extent, m, > 0

    [robot]
    start = [5.0, 1.0]          # initial centre, m; the footprint's circumscribed
                                # disk must lie inside the plane
    course = 1.5707963267948966 # initial direction of travel, rad
    footprint = [0.8, 0.8]      # [length along the body axis psi, width], m, > 0

    [goal]
    center = [5.0, 19.0]        # centre of the goal box, m
    size = [1.0, 1.0]           # [x size, y size] of the axis-aligned goal box, m, > 0;
                                # the box must lie inside the plane and must not
                                # contain the start.  The goal is reached when the
                                # robot's CENTRE is inside the closed box.

    [[obstacles]]               # zero or more groups (``obstacles = []`` for none)
    name = "large"              # optional, default ""
    count = 9                   # integer >= 0; at most 100,000 obstacles in all, and
                                # their disks may cover at most 90 % of the plane
    radius = 0.25               # m, > 0, diameter < width and < length
    speeds = [1.0, 2.0]         # m/s, each > 0; every obstacle draws one, uniformly

    [spawn]
    clearance = 1.5             # m, >= 0: at t = 0 every obstacle's SURFACE is at least
                                # this far from the start point and from the goal box
    seed = 0                    # optional, default 0: the seed used when a World is
                                # built without one
    start_free_time = 0.0       # s, optional, default 0 (no rule): no obstacle touches
                                # the robot standing at its start pose at any frame
                                # up to this time (its path, bounces included)

    [perception]
    range = 4.0                 # m, > 0 (inf allowed: perceive everything)
    measure = "surface"         # optional, "surface" (default) or "centre"

    [run]
    timeout = 60.0              # s, > 0: a run that has not reached the goal fails
    frame_rate = 30.0           # Hz, > 0: communication steps per second; a run at the
                                # timeout has at least 1 and at most 1,000,000 frames

Errors are :class:`ScenarioError` (a :class:`ValueError`) naming the file, the
key and the offending value.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gaavoid_cosim.core.loop import MAX_FRAMES
from gaavoid_cosim.core.packaged import packaged_tomls
from gaavoid_cosim.core.ranges import Range
from gaavoid_cosim.core.signals import Bounds
from gaavoid_cosim.core.tomlfile import TomlFileError, parse_toml, read_toml
from gaavoid_cosim.world.geometry import (
    circumscribed_radius,
    footprint_disk_distance,
    rectangle_sdf,
)

__all__ = [
    "Goal",
    "ObstacleGroup",
    "Perception",
    "Plane",
    "Robot",
    "Run",
    "Scenario",
    "ScenarioError",
    "Spawn",
    "SCENARIO_RANGES",
    "list_scenarios",
    "load_scenario",
]

_MISSING = object()

#: Perception distance measures: from the robot's centre to the obstacle's surface or centre.
PERCEPTION_MEASURES = ("surface", "centre")

#: Most obstacles a scenario may have, all groups together.
MAX_OBSTACLES = 100_000

#: Largest fraction of the plane the obstacles' disks may cover together (the densest
#: packing of equal disks covers 0.9069; a random placement stalls near 0.55).
MAX_COVER = 0.9

#: Largest side of the plane, m.
MAX_SIDE = 10_000.0

#: Fastest obstacle, m/s.
MAX_OBSTACLE_SPEED = 100.0

#: Longest scenario name (it names the output folders) and description, characters.
MAX_NAME, MAX_DESCRIPTION = 100, 10_000

_UNIT_SLIP = "larger is most likely a unit slip"

#: The admissible range of every number of a scenario, and why (``docs/scenarios.md``
#: lists them).  Positions are bounded by the plane (the rules across sections).
SCENARIO_RANGES: dict[str, Range] = {
    "plane.width": Range(
        0.0,
        MAX_SIDE,
        "m",
        f"a test ground of at most 10 km, 48 min at the robot's 3.5 m/s; {_UNIT_SLIP}",
        lo_open=True,
    ),
    "robot.course": Range(
        -2 * math.pi,
        2 * math.pi,
        "rad",
        "one turn either way names every direction; a larger angle is most likely in "
        "degrees, and the sine of a huge angle has lost its digits",
    ),
    "robot.footprint": Range(
        0.01, 100.0, "m", "from a 1 cm toy to a 100 m machine; the plane bounds it too"
    ),
    "goal.size": Range(0.0, MAX_SIDE, "m", "the box lies inside the plane", lo_open=True),
    "obstacles.radius": Range(
        0.001,
        MAX_SIDE / 2,
        "m",
        "a disk under 1 mm is no obstacle to a robot; the diameter stays below the plane's sides",
    ),
    "obstacles.speeds": Range(
        0.0,
        MAX_OBSTACLE_SPEED,
        "m/s",
        "about 29 times the robot's top speed of 3.5 m/s: a faster obstacle crosses more "
        "than 3 m between two frames at 30 Hz, past any planner's reach",
        lo_open=True,
    ),
    "spawn.clearance": Range(0.0, MAX_SIDE, "m", "a gap inside the plane"),
    "spawn.seed": Range(0.0, 2**32, "", "seeds are 32-bit, as numpy's", hi_open=True, integer=True),
    "spawn.start_free_time": Range(
        0.0, 1e6, "s", "and at most run.timeout: a rule beyond the run's end constrains nothing"
    ),
    "perception.range": Range(
        0.0, math.inf, "m", "inf perceives everything; 0 would perceive nothing", lo_open=True
    ),
    "run.timeout": Range(
        0.0,
        1e6,
        "s",
        "11.6 days of simulated time, and at most 1,000,000 frames at run.frame_rate",
        lo_open=True,
    ),
    "run.frame_rate": Range(
        1.0,
        1000.0,
        "Hz",
        "below 1 Hz the robot moves up to 3.5 m between two decisions; above 1 kHz a frame "
        "is shorter than the plant's actuators can follow",
    ),
}
SCENARIO_RANGES["plane.length"] = SCENARIO_RANGES["plane.width"]


class ScenarioError(ValueError):
    """A scenario that cannot be read, is invalid, or cannot be realised.

    Parameters
    ----------
    message : str
        What is wrong.
    key : str, optional
        Dotted TOML key, e.g. ``"obstacles[1].radius"``.
    value : object, optional
        The offending value.
    source : str, optional
        The scenario file (or name) the value came from.
    """

    def __init__(
        self,
        message: str,
        *,
        key: str | None = None,
        value: Any = _MISSING,
        source: str | None = None,
    ) -> None:
        self.message = message
        self.key = key
        self.value = None if value is _MISSING else value
        self._has_value = value is not _MISSING
        self.source = source
        text = ""
        if source:
            text += f"{source}: "
        if key:
            text += f"{key} = {value!r}: " if self._has_value else f"{key}: "
        super().__init__(text + message)

    def located(self, *, key: str | None = None, source: str | None = None) -> ScenarioError:
        """The same error with its key and/or source replaced."""
        return ScenarioError(
            self.message,
            key=key if key is not None else self.key,
            value=self.value if self._has_value else _MISSING,
            source=source if source is not None else self.source,
        )


# --------------------------------------------------------------------------- value checks


def _ranged(value: Any, key: str) -> float:
    """``value`` as a float, checked against :data:`SCENARIO_RANGES` ``[key]``."""
    rng = SCENARIO_RANGES[key]
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ScenarioError(f"must be a number, not {type(value).__name__}", key=key, value=value)
    why = rng.problem(value, got=False)
    if why is not None:
        raise ScenarioError(why, key=key, value=value)
    return float(value)


def _ranged_each(values: tuple[float, ...], key: str, shown: str | None = None) -> None:
    """Every element of ``values`` checked against :data:`SCENARIO_RANGES` ``[key]``."""
    rng = SCENARIO_RANGES[key]
    for v in values:
        why = rng.problem(v, got=False)
        if why is not None:
            raise ScenarioError(f"every element {why}", key=shown or key, value=list(values))


def _integer(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ScenarioError(f"must be an integer, not {type(value).__name__}", key=key, value=value)
    return int(value)


def _reals(value: Any, key: str, length: int | None = None) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise ScenarioError(
            f"must be an array of numbers, not {type(value).__name__}", key=key, value=value
        )
    if length is not None and len(value) != length:
        raise ScenarioError(f"must have {length} elements, has {len(value)}", key=key, value=value)
    if not value:
        raise ScenarioError("must not be empty", key=key, value=value)
    for item in value:
        if isinstance(item, bool) or not isinstance(item, Real):
            raise ScenarioError(
                f"elements must be numbers, found {type(item).__name__}", key=key, value=value
            )
        if not math.isfinite(float(item)):
            raise ScenarioError("elements must be finite", key=key, value=value)
    return tuple(float(item) for item in value)


def _string(value: Any, key: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"must be a string, not {type(value).__name__}", key=key, value=value)
    return value


def _check_name(name: str, source: str | None) -> None:
    """A name that can name an output folder: 1 to 100 printable characters."""
    shown = name if len(name) <= 60 else name[:40] + "..."
    if not name.strip() or not name.isprintable() or len(name) > MAX_NAME:
        raise ScenarioError(
            f"must be 1 to {MAX_NAME} printable characters (it names the run's output "
            f"folder, runs/<name>-seedN), has {len(name):,}"
            + ("" if name.isprintable() else " and unprintable ones")
            + "; set a shorter 'name' in the scenario file (without one, the file's name is used)",
            key="name",
            value=shown,
            source=source,
        )


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class Plane:
    """The rectangular plane, walls on all four sides.

    Parameters
    ----------
    width : float
        Extent along x, m.
    length : float
        Extent along y, m.
    """

    width: float
    length: float

    def __post_init__(self) -> None:
        _set(self, "width", _ranged(self.width, "plane.width"))
        _set(self, "length", _ranged(self.length, "plane.length"))

    @property
    def bounds(self) -> Bounds:
        """The plane as a :class:`~gaavoid_cosim.core.signals.Bounds`, m."""
        return Bounds(0.0, self.width, 0.0, self.length)


@dataclass(frozen=True)
class Robot:
    """Where and how the robot starts.

    Parameters
    ----------
    start : tuple of float
        Initial centre ``(x, y)``, m.
    course : float
        Initial direction of travel, rad.
    footprint : tuple of float
        ``(length, width)`` of the rectangular footprint, m; the length lies
        along the body axis ``psi``.
    """

    start: tuple[float, float]
    course: float
    footprint: tuple[float, float]

    def __post_init__(self) -> None:
        _set(self, "start", _reals(self.start, "robot.start", 2))
        _set(self, "course", _ranged(self.course, "robot.course"))
        fp = _reals(self.footprint, "robot.footprint", 2)
        _ranged_each(fp, "robot.footprint")
        _set(self, "footprint", fp)

    @property
    def half_extents(self) -> np.ndarray:
        """Half length (along ``psi``) and half width of the footprint, m."""
        return np.asarray(self.footprint, dtype=float) / 2.0


@dataclass(frozen=True)
class Goal:
    """The axis-aligned goal box.

    Parameters
    ----------
    center : tuple of float
        Centre ``(x, y)``, m.
    size : tuple of float
        Sizes along x and y, m.
    """

    center: tuple[float, float]
    size: tuple[float, float]

    def __post_init__(self) -> None:
        _set(self, "center", _reals(self.center, "goal.center", 2))
        size = _reals(self.size, "goal.size", 2)
        _ranged_each(size, "goal.size")
        _set(self, "size", size)

    @property
    def half_extents(self) -> np.ndarray:
        """Half sizes of the box along x and y, m."""
        return np.asarray(self.size, dtype=float) / 2.0

    def contains(self, points: ArrayLike) -> np.ndarray | bool:
        """Whether points lie inside the closed goal box.

        Parameters
        ----------
        points : array_like, shape (2,) or (..., 2)
            Positions, m.

        Returns
        -------
        bool or numpy.ndarray of bool, shape (...)
        """
        p = np.asarray(points, dtype=float)
        inside = np.all(np.abs(p - np.asarray(self.center)) <= self.half_extents, axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    def distance(self, points: ArrayLike) -> np.ndarray:
        """Distance from points to the box, m (0 inside)."""
        p = np.asarray(points, dtype=float) - np.asarray(self.center)
        return np.maximum(rectangle_sdf(p, self.half_extents), 0.0)


@dataclass(frozen=True)
class ObstacleGroup:
    """Obstacles sharing a radius and a set of speeds.

    Parameters
    ----------
    count : int
        Number of obstacles, >= 0.
    radius : float
        Disk radius, m.
    speeds : tuple of float
        Speeds, m/s; each obstacle draws one uniformly from this list.
    name : str, optional
        A label, e.g. ``"large"``.
    """

    count: int
    radius: float
    speeds: tuple[float, ...]
    name: str = ""

    def __post_init__(self) -> None:
        count = _integer(self.count, "obstacles.count")
        if count < 0:
            raise ScenarioError("must be >= 0", key="obstacles.count", value=self.count)
        _set(self, "count", count)
        _set(self, "radius", _ranged(self.radius, "obstacles.radius"))
        speeds = _reals(self.speeds, "obstacles.speeds")
        _ranged_each(speeds, "obstacles.speeds")
        _set(self, "speeds", speeds)
        _set(self, "name", _string(self.name, "obstacles.name"))


@dataclass(frozen=True)
class Spawn:
    """How obstacles are placed at t = 0.

    Parameters
    ----------
    clearance : float
        Minimum gap, m, between each obstacle's surface and both the start
        point and the goal box.
    seed : int, optional
        Default seed of a :class:`World` built from this scenario, >= 0.
    start_free_time : float, optional
        s, >= 0 (default 0: no such rule).  No obstacle may touch the robot's
        footprint, standing at its start pose, at any frame from t = 0 to this
        time while it moves on its path (wall bounces included); spawning
        draws such an obstacle's position again.  It keeps out the starts that
        no command escapes (an obstacle that reaches the start within about a
        second), which the packaged scenarios keep for the published numbers.
    """

    clearance: float
    seed: int = 0
    start_free_time: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "clearance", _ranged(self.clearance, "spawn.clearance"))
        seed = _integer(self.seed, "spawn.seed")
        _ranged(seed, "spawn.seed")
        _set(self, "seed", seed)
        _set(self, "start_free_time", _ranged(self.start_free_time, "spawn.start_free_time"))


@dataclass(frozen=True)
class Perception:
    """What the robot perceives.

    Parameters
    ----------
    range : float
        Sensing range, m (``inf`` allowed).
    measure : {"surface", "centre"}, optional
        An obstacle is perceived when the distance from the robot's centre to
        the obstacle's surface (default) or centre is <= ``range``.
    """

    range: float
    measure: str = "surface"

    def __post_init__(self) -> None:
        _set(self, "range", _ranged(self.range, "perception.range"))
        measure = _string(self.measure, "perception.measure")
        if measure not in PERCEPTION_MEASURES:
            raise ScenarioError(
                f"must be one of {PERCEPTION_MEASURES}", key="perception.measure", value=measure
            )
        _set(self, "measure", measure)


@dataclass(frozen=True)
class Run:
    """Timing of a run.

    Parameters
    ----------
    timeout : float
        A run that has not reached the goal by this time fails, s.
    frame_rate : float
        Communication steps per second, Hz.
    """

    timeout: float
    frame_rate: float

    def __post_init__(self) -> None:
        _set(self, "timeout", _ranged(self.timeout, "run.timeout"))
        _set(self, "frame_rate", _ranged(self.frame_rate, "run.frame_rate"))
        frames = self.timeout * self.frame_rate
        if frames > MAX_FRAMES:
            raise ScenarioError(
                f"a run of run.timeout = {self.timeout:g} s at this rate would be "
                f"{frames:,.0f} frames, more than the {MAX_FRAMES:,} a run may have",
                key="run.frame_rate",
                value=self.frame_rate,
            )
        if round(frames) < 1:
            raise ScenarioError(
                f"the frame period {1 / self.frame_rate:g} s is longer than run.timeout = "
                f"{self.timeout:g} s: a run would have no frame",
                key="run.frame_rate",
                value=self.frame_rate,
            )

    @property
    def frame_period(self) -> float:
        """Communication step h = 1 / frame_rate, s."""
        return 1.0 / self.frame_rate


_SECTIONS: dict[str, type] = {
    "plane": Plane,
    "robot": Robot,
    "goal": Goal,
    "spawn": Spawn,
    "perception": Perception,
    "run": Run,
}
_TOP_OPTIONAL = ("name", "description")

#: Grids (points per side) of the load-time check that every obstacle group has room to spawn.
_FEASIBILITY_GRIDS = (41, 401)


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario (see the module docstring for the file schema).

    Cross-section rules checked here: the goal box lies inside the plane; the
    start keeps the footprint's circumscribed disk inside the plane and is not
    inside the goal box; every obstacle's diameter is smaller than the plane's
    width and length; every non-empty group has at least one admissible spawn
    position (checked on a grid of the plane; whether ``count`` obstacles fit
    together is decided by the :class:`World`'s sampler).

    Parameters
    ----------
    plane, robot, goal, spawn, perception, run
        The sections.
    obstacles : tuple of ObstacleGroup
        The obstacle groups, in file order (the order of the World's obstacles).
    name : str, optional
        Scenario name.
    description : str, optional
        Free text.
    source : str, optional
        Where the scenario was read from (not compared).
    """

    plane: Plane
    robot: Robot
    goal: Goal
    obstacles: tuple[ObstacleGroup, ...]
    spawn: Spawn
    perception: Perception
    run: Run
    name: str = "unnamed"
    description: str = ""
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ScenarioError(
                    f"must be a {cls.__name__}", key=name, value=type(getattr(self, name)).__name__
                )
        groups = tuple(self.obstacles) if isinstance(self.obstacles, Sequence) else None
        if groups is None or not all(isinstance(g, ObstacleGroup) for g in groups):
            raise ScenarioError(
                "must be a sequence of ObstacleGroup", key="obstacles", value=self.obstacles
            )
        _set(self, "obstacles", groups)
        _set(self, "name", _string(self.name, "name"))
        _set(self, "description", _string(self.description, "description"))
        if len(self.description) > MAX_DESCRIPTION:
            raise ScenarioError(
                f"is {len(self.description):,} characters, more than the {MAX_DESCRIPTION:,} "
                "a description may have",
                key="description",
                value=self.description[:40] + "...",
            )
        _check_name(self.name, self.source)
        try:
            self._check_layout()
        except ScenarioError as err:
            raise err.located(source=self.source) from None

    def _check_layout(self) -> None:
        w, length = self.plane.width, self.plane.length
        lo = np.asarray(self.goal.center) - self.goal.half_extents
        hi = np.asarray(self.goal.center) + self.goal.half_extents
        if np.any(lo < 0) or hi[0] > w or hi[1] > length:
            raise ScenarioError(
                f"the goal box [{lo[0]:g}, {hi[0]:g}] x [{lo[1]:g}, {hi[1]:g}] m must lie "
                f"inside the plane [0, {w:g}] x [0, {length:g}] m",
                key="goal.center",
                value=list(self.goal.center),
            )
        sx, sy = self.robot.start
        rc = circumscribed_radius(self.robot.half_extents)
        if min(sx, sy, w - sx, length - sy) < rc:
            raise ScenarioError(
                f"the start must lie inside the plane [0, {w:g}] x [0, {length:g}] m, at least "
                f"the footprint's circumscribed radius {rc:.3f} m from every wall",
                key="robot.start",
                value=list(self.robot.start),
            )
        if self.goal.contains(self.robot.start):
            raise ScenarioError(
                "the start lies inside the goal box",
                key="robot.start",
                value=list(self.robot.start),
            )
        if self.spawn.start_free_time > self.run.timeout:
            raise ScenarioError(
                f"must not exceed run.timeout = {self.run.timeout:g} s (a rule beyond the "
                "run's end would constrain nothing a run sees)",
                key="spawn.start_free_time",
                value=self.spawn.start_free_time,
            )
        for i, group in enumerate(self.obstacles):
            if 2 * group.radius >= min(w, length):
                raise ScenarioError(
                    f"the diameter must be smaller than the plane's width and length "
                    f"({w:g} x {length:g} m)",
                    key=f"obstacles[{i}].radius",
                    value=group.radius,
                )
        total = sum(g.count for g in self.obstacles)
        if total > MAX_OBSTACLES:
            raise ScenarioError(
                f"{total:,} obstacles in all, more than the {MAX_OBSTACLES:,} a scenario may have",
                key="obstacles",
                value=[g.count for g in self.obstacles],
            )
        cover = sum(g.count * math.pi * g.radius**2 for g in self.obstacles)
        if cover > MAX_COVER * w * length:
            raise ScenarioError(
                f"the obstacles' disks cover {cover:.4g} m2 together, more than "
                f"{MAX_COVER:.0%} of the plane's {w * length:.4g} m2: they cannot all be placed",
                key="obstacles",
                value=[{"count": g.count, "radius": g.radius} for g in self.obstacles],
            )
        for i, group in enumerate(self.obstacles):
            if group.count and not self._has_spawn_room(group.radius):
                r = group.radius
                raise ScenarioError(
                    f"no position in the plane keeps an obstacle of radius {r:g} m at least "
                    f"spawn.clearance = {self.spawn.clearance:g} m from the start and the goal box",
                    key=f"obstacles[{i}]",
                    value={"count": group.count, "radius": r},
                )

    def _has_spawn_room(self, radius: float) -> bool:
        # Coarse grid first (the usual case passes at once), a finer one only if needed.
        r = radius
        for n in _FEASIBILITY_GRIDS:
            gx = np.linspace(r, self.plane.width - r, n)
            gy = np.linspace(r, self.plane.length - r, n)
            grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
            if np.any(self.spawn_admissible(grid, r)):
                return True
        return False

    # ----------------------------------------------------------------------- derived

    @property
    def n_obstacles(self) -> int:
        """Total number of obstacles."""
        return sum(g.count for g in self.obstacles)

    @property
    def bounds(self) -> Bounds:
        """The plane, m."""
        return self.plane.bounds

    def obstacle_radii(self) -> np.ndarray:
        """Radii of all obstacles in World order (groups in file order), m, shape (N,)."""
        return np.concatenate(
            [np.full(g.count, g.radius) for g in self.obstacles] + [np.zeros(0)]
        ).astype(float)

    def obstacle_groups(self) -> np.ndarray:
        """Index of each obstacle's group, shape (N,)."""
        return np.concatenate(
            [np.full(g.count, i) for i, g in enumerate(self.obstacles)] + [np.zeros(0)]
        ).astype(int)

    def spawn_admissible(self, points: ArrayLike, radius: float) -> np.ndarray:
        """Which candidate centres are admissible spawn positions for one obstacle.

        A centre is admissible when the disk lies inside the plane, its
        surface is at least ``spawn.clearance`` from the start point and from
        the goal box, and it does not touch the robot's footprint at its start
        pose (which a clearance below the footprint's circumscribed radius
        would allow).  Overlap with other obstacles is not checked here.

        Parameters
        ----------
        points : array_like, shape (M, 2)
            Candidate centres, m.
        radius : float
            Obstacle radius, m.

        Returns
        -------
        numpy.ndarray of bool, shape (M,)
        """
        p = np.asarray(points, dtype=float)
        r = float(radius)
        w, length = self.plane.width, self.plane.length
        keep = r + self.spawn.clearance
        inside = (p[:, 0] >= r) & (p[:, 0] <= w - r) & (p[:, 1] >= r) & (p[:, 1] <= length - r)
        off_start = np.hypot(p[:, 0] - self.robot.start[0], p[:, 1] - self.robot.start[1]) >= keep
        off_goal = self.goal.distance(p) >= keep
        ok = inside & off_start & off_goal
        if self.spawn.clearance < circumscribed_radius(self.robot.half_extents) and ok.any():
            # A clearance below the footprint's circumscribed radius would let a disk
            # spawn on the robot itself: whatever the clearance, none overlaps it at t = 0.
            idx = np.flatnonzero(ok)
            sx, sy = self.robot.start
            d = footprint_disk_distance(
                sx, sy, self.robot.course, self.robot.half_extents, p[idx], np.full(idx.size, r)
            )
            ok[idx] = d > 0.0
        return ok

    # ----------------------------------------------------------------------- dict / TOML

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a TOML-shaped dict; ``Scenario.from_dict`` reads it back."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for name in _SECTIONS:
            section = getattr(self, name)
            out[name] = {
                f.name: list(v) if isinstance(v := getattr(section, f.name), tuple) else v
                for f in fields(section)
            }
        out["obstacles"] = [
            {"name": g.name, "count": g.count, "radius": g.radius, "speeds": list(g.speeds)}
            for g in self.obstacles
        ]
        return out

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, name: str | None = None, source: str | None = None
    ) -> Scenario:
        """Build and validate a scenario from a TOML-shaped mapping.

        Parameters
        ----------
        data : mapping
            Sections as in the module docstring.
        name : str, optional
            Name used when ``data`` has none.
        source : str, optional
            Named in error messages and kept as :attr:`source`.

        Raises
        ------
        ScenarioError
            Naming the key, the value and ``source``.
        """
        try:
            return cls._from_dict(data, name, source)
        except ScenarioError as err:
            raise err.located(source=source) from None

    @classmethod
    def _from_dict(cls, data: Mapping[str, Any], name: str | None, source: str | None) -> Scenario:
        if not isinstance(data, Mapping):
            raise ScenarioError(f"a scenario must be a table, not {type(data).__name__}")
        known = set(_SECTIONS) | {"obstacles"} | set(_TOP_OPTIONAL)
        _reject_unknown(data, known, "")
        for key in [*_SECTIONS, "obstacles"]:
            if key not in data:
                raise ScenarioError(
                    f"missing {'array of tables' if key == 'obstacles' else 'table'} [{key}]",
                    key=key,
                )
        sections = {}
        for key, section_cls in _SECTIONS.items():
            sections[key] = _build(section_cls, data[key], key)
        raw_groups = data["obstacles"]
        if isinstance(raw_groups, str | bytes | Mapping) or not isinstance(raw_groups, Sequence):
            raise ScenarioError(
                "must be an array of tables ([[obstacles]])", key="obstacles", value=raw_groups
            )
        groups = tuple(
            _build(ObstacleGroup, g, f"obstacles[{i}]") for i, g in enumerate(raw_groups)
        )
        extra = {k: data[k] for k in _TOP_OPTIONAL if k in data}
        extra.setdefault("name", name if name is not None else "unnamed")
        return cls(obstacles=groups, source=source, **sections, **extra)


def _reject_unknown(table: Mapping[str, Any], known: set[str], prefix: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        key = f"{prefix}{unknown[0]}"
        raise ScenarioError(
            f"unknown key (allowed here: {', '.join(sorted(known))})",
            key=key,
            value=table[unknown[0]],
        )


def _build(section_cls: type, table: Any, prefix: str) -> Any:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"must be a table, not {type(table).__name__}", key=prefix, value=table)
    names = [f.name for f in fields(section_cls)]
    _reject_unknown(table, set(names), prefix + ".")
    required = [
        f.name for f in fields(section_cls) if f.default is MISSING and f.default_factory is MISSING
    ]
    for key in required:
        if key not in table:
            raise ScenarioError("missing required key", key=f"{prefix}.{key}")
    try:
        return section_cls(**table)
    except ScenarioError as err:
        # Section checks name keys "section.field"; give array entries their index.
        if err.key and prefix.startswith("obstacles["):
            raise err.located(key=prefix + err.key[len("obstacles") :]) from None
        raise


# --------------------------------------------------------------------------- loading


def _packaged() -> dict[str, Any]:
    return packaged_tomls("world/scenarios")


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted (e.g. ``["dense", "paper"]``)."""
    return sorted(_packaged())


def load_scenario(path_or_name: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    path_or_name : str or path-like
        A bare name without directory part or ``.toml`` suffix (``"paper"``,
        ``"dense"``) loads the packaged file of that name; anything else is a
        path to a TOML file.

    Returns
    -------
    Scenario
        Its ``name`` defaults to the file's stem, ``source`` is the file.

    Raises
    ------
    ScenarioError
        Unknown packaged name, a path that is not a regular file (a folder, a
        named pipe, a device), a file over 1 MB, invalid TOML, nesting deeper
        than any scenario, or an invalid scenario, naming the file.
    FileNotFoundError
        A path that does not exist.
    """
    if isinstance(path_or_name, bytes) or not isinstance(path_or_name, str | os.PathLike):
        raise ScenarioError(
            f"a scenario is named by a text (a packaged name such as 'paper') or a path to a "
            f"TOML file, got {type(path_or_name).__name__} {path_or_name!r:.80}"
        )
    text = os.fspath(path_or_name)
    if not isinstance(text, str) or not text.strip():
        raise ScenarioError(
            f"the scenario name is empty ({path_or_name!r:.80}); give a packaged name such as "
            "'paper' or a path to a TOML file"
        )
    is_name = (
        isinstance(path_or_name, str)
        and text
        and "/" not in text
        and os.sep not in text
        and not text.endswith(".toml")
    )
    if is_name:
        packaged = _packaged()
        if text not in packaged:
            raise ScenarioError(
                f"no packaged scenario named {text!r} (available: {', '.join(sorted(packaged))}); "
                "give a path ending in .toml to load a file"
            )
        entry = packaged[text]
        source, stem = f"scenario {text!r} ({entry.name})", text
        try:
            data = parse_toml(entry.read_bytes().decode("utf-8"), source)
        except TomlFileError as err:
            raise ScenarioError(err.reason, source=source) from None
    else:
        path = Path(text)
        source, stem = str(path), path.stem
        try:
            data = read_toml(path, "scenario file")
        except TomlFileError as err:
            raise ScenarioError(err.reason, source=source) from None
    return Scenario.from_dict(data, name=stem, source=source)
