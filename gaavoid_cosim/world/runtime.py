"""The runtime world: one seeded realisation of a scenario, moving obstacles in a walled plane."""

from __future__ import annotations

import math
from numbers import Integral
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from gaavoid_cosim.core.signals import Bounds, ObstacleSet
from gaavoid_cosim.world.geometry import footprint_disk_distance, footprint_wall_gaps_xy
from gaavoid_cosim.world.kernels import fold_times, perceive_select, step_in_place
from gaavoid_cosim.world.scenario import Scenario, ScenarioError

__all__ = ["World", "fold_motion"]


# --------------------------------------------------------------------------- motion


def fold_motion(
    positions: np.ndarray,
    velocities: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    times: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Disks moving straight at constant speed, bouncing off walls, at the given times.

    The straight-line displacement is folded back into the room each centre
    has, ``[lo, hi]`` per axis (the plane shrunk by the radius): a disk
    bounces when its surface touches a wall, the velocity component normal to
    it flips.  Exact for any time, however many walls the displacement crosses.
    The world moves its obstacles with it (``times = [h]``) and the rollout
    planner predicts them with it (``times = h, 2h, ...``).

    Parameters
    ----------
    positions, velocities : numpy.ndarray, shape (N, 2)
        Centres (m) and velocities (m/s) now.
    lo, hi : numpy.ndarray, shape (N, 2)
        Lowest and highest centre coordinate of each disk, m.
    times : numpy.ndarray, shape (T,)
        Times from now, s.

    Returns
    -------
    positions, velocities : numpy.ndarray, shape (T, N, 2)
        Centres (m) and velocities (m/s) at each time.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    vel = np.ascontiguousarray(velocities, dtype=np.float64)
    lo_ = np.ascontiguousarray(lo, dtype=np.float64)
    hi_ = np.ascontiguousarray(hi, dtype=np.float64)
    t = np.ascontiguousarray(times, dtype=np.float64).reshape(-1)
    out_pos = np.empty((len(t), len(pos), 2))
    out_vel = np.empty((len(t), len(pos), 2))
    fold_times(pos, vel, lo_, hi_, t, out_pos, out_vel)
    return out_pos, out_vel


# --------------------------------------------------------------------------- world


class World:
    """One seeded realisation of a scenario: moving obstacles in a walled plane.

    Spawning (from ``numpy.random.default_rng(seed)``, in this order): headings
    uniform in [0, 2 pi) for all obstacles; one speed per obstacle drawn
    uniformly from its group's list; then positions by rejection sampling,
    obstacle by obstacle in group order, uniform over the centres that keep
    the disk inside the plane, subject to :meth:`Scenario.spawn_admissible` and
    to not overlapping any obstacle placed before (centre distance >= sum of
    radii) and, when ``spawn.start_free_time`` is set, to not touching the
    footprint standing at the start pose at any frame up to that time on its
    path (:meth:`touches_standing_robot`).  Each obstacle gets at most
    :attr:`max_tries` candidates.

    Motion: straight lines at constant speed; a disk bounces off a wall when
    its surface touches it (specular reflection: the velocity component normal
    to the wall flips).  :meth:`step` folds the straight-line displacement back
    into the plane exactly (:func:`fold_motion`), so any step length,
    including one that crosses a wall or several, gives the exact position.
    Obstacles pass through each other and through the robot.

    Walls: the plane's four edges.  Obstacles bounce off them; the robot does
    not (there is no collision response): a footprint that touches a wall is
    a wall contact (:meth:`wall_gaps`, counted by the metrics), and a centre
    outside the plane (:meth:`left_plane_xy`) ends the run as a failure.

    Parameters
    ----------
    scenario : Scenario
        What to realise.
    seed : int, optional
        Spawn seed, >= 0; default ``scenario.spawn.seed``.

    Raises
    ------
    ScenarioError
        When an obstacle cannot be placed within :attr:`max_tries` candidates.
    """

    #: Candidate positions drawn per obstacle before spawning gives up.
    max_tries: ClassVar[int] = 20_000
    _batch: ClassVar[int] = 64
    _chunk: ClassVar[int] = 128

    def __init__(self, scenario: Scenario, seed: int | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario must be a Scenario, not {type(scenario).__name__}")
        self._scenario = scenario
        self._radii = scenario.obstacle_radii()
        self._groups = scenario.obstacle_groups()
        size = np.array([scenario.plane.width, scenario.plane.length])
        self._lo = np.repeat(self._radii[:, None], 2, axis=1)
        self._hi = size[None, :] - self._radii[:, None]
        self._seed = scenario.spawn.seed
        # Constants of every frame's queries, read once: the perception rule, the
        # goal box (as Goal.contains computes it) and the plane.
        self._reach = float(scenario.perception.range)
        self._surface = scenario.perception.measure == "surface"
        self._goal_center = tuple(float(c) for c in scenario.goal.center)
        self._goal_half = tuple(float(s) for s in scenario.goal.half_extents)
        self._bounds = scenario.bounds
        self._plane = (0.0, float(scenario.plane.width), 0.0, float(scenario.plane.length))
        self._half = tuple(float(v) for v in scenario.robot.half_extents)
        self.reset(seed)

    # ----------------------------------------------------------------------- state

    @property
    def scenario(self) -> Scenario:
        """The scenario realised."""
        return self._scenario

    @property
    def seed(self) -> int:
        """The seed of the current spawn."""
        return self._seed

    @property
    def time(self) -> float:
        """Time since the last reset, s."""
        return self._time

    @property
    def bounds(self) -> Bounds:
        """The plane, m."""
        return self._bounds

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles."""
        return len(self._radii)

    @property
    def radii(self) -> np.ndarray:
        """Obstacle radii, m, shape (N,) (a copy)."""
        return self._radii.copy()

    def reset(self, seed: int | None = None) -> None:
        """Respawn the obstacles and set the time to 0.

        Parameters
        ----------
        seed : int, optional
            New spawn seed, >= 0; default: the current :attr:`seed` (so a bare
            ``reset()`` reproduces the current episode's start).
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
            self._seed = int(seed)
        rng = np.random.default_rng(self._seed)
        n = self.n_obstacles
        headings = rng.uniform(0.0, 2.0 * np.pi, size=n)
        speeds = np.empty(n)
        for i, group in enumerate(self._scenario.obstacles):
            sel = self._groups == i
            speeds[sel] = rng.choice(np.asarray(group.speeds), size=group.count)
        self._velocities = speeds[:, None] * np.column_stack([np.cos(headings), np.sin(headings)])
        self._positions = self._spawn_positions(rng, self._velocities)
        self._time = 0.0

    def touches_standing_robot(
        self, centres: np.ndarray, velocity: np.ndarray, k: int, until: float
    ) -> np.ndarray:
        """Which starting centres of obstacle ``k`` touch the robot standing at its start.

        Each centre moves with ``velocity`` on its path (:func:`fold_motion`,
        wall bounces included) and is checked at every frame from t = 0 to
        ``until``: its disk against the footprint at the scenario's start pose
        (:func:`~gaavoid_cosim.world.geometry.footprint_disk_distance`, contact
        at a distance <= 0, as a run's contact onsets count it).

        Parameters
        ----------
        centres : numpy.ndarray, shape (M, 2)
            Starting centres, m.
        velocity : numpy.ndarray, shape (2,)
            The obstacle's velocity, m/s.
        k : int
            Index of the obstacle (its radius and room).
        until : float
            Last time checked, s, >= 0.

        Returns
        -------
        numpy.ndarray of bool, shape (M,)
        """
        sc = self._scenario
        h = sc.run.frame_period
        frames = int(math.floor(until / h + 1e-9)) + 1
        x, y = sc.robot.start
        touched = np.zeros(len(centres), dtype=bool)
        # Chunks of frames keep the memory small whatever the time; a centre
        # that touched is not followed further.
        for first in range(0, frames, self._chunk):
            todo = np.flatnonzero(~touched)
            if not todo.size:
                break
            times = h * np.arange(first, min(first + self._chunk, frames))
            m = len(todo)
            path, _ = fold_motion(
                centres[todo],
                np.broadcast_to(velocity, (m, 2)),
                np.broadcast_to(self._lo[k], (m, 2)),
                np.broadcast_to(self._hi[k], (m, 2)),
                times,
            )
            d = footprint_disk_distance(
                x,
                y,
                sc.robot.course,
                sc.robot.half_extents,
                path.reshape(-1, 2),
                np.full(len(times) * m, self._radii[k]),
            )
            touched[todo] = (d.reshape(len(times), m) <= 0.0).any(axis=0)
        return touched

    def _spawn_positions(self, rng: np.random.Generator, velocities: np.ndarray) -> np.ndarray:
        n = self.n_obstacles
        free_time = self._scenario.spawn.start_free_time
        positions = np.empty((n, 2))
        for k in range(n):
            r = self._radii[k]
            tries = 0
            while True:
                batch = min(self._batch, self.max_tries - tries)
                if batch <= 0:
                    g = int(self._groups[k])
                    index = k - int(np.count_nonzero(self._groups < g))
                    group = self._scenario.obstacles[g]
                    raise ScenarioError(
                        f"could not place obstacle {index} of this group (radius {r:g} m) in "
                        f"{self.max_tries} tries with seed {self._seed}: too many obstacles for "
                        "the free area (they must not overlap and must respect spawn.clearance"
                        " and spawn.start_free_time)",
                        key=f"obstacles[{g}].count",
                        value=group.count,
                        source=self._scenario.source,
                    )
                cand = rng.uniform(self._lo[k], self._hi[k], size=(batch, 2))
                ok = self._scenario.spawn_admissible(cand, r)
                if k:
                    gap = np.linalg.norm(cand[:, None, :] - positions[None, :k, :], axis=2)
                    ok &= np.all(gap >= r + self._radii[None, :k], axis=1)
                if free_time > 0.0 and ok.any():
                    idx = np.flatnonzero(ok)
                    ok[idx] = ~self.touches_standing_robot(cand[idx], velocities[k], k, free_time)
                tries += batch
                hits = np.flatnonzero(ok)
                if hits.size:
                    positions[k] = cand[hits[0]]
                    break
        return positions

    # ----------------------------------------------------------------------- dynamics

    def step(self, h: float) -> None:
        """Advance the obstacles by ``h`` seconds, bouncing off the walls exactly.

        Parameters
        ----------
        h : float
            Step length, s, > 0.
        """
        h = float(h)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be a finite step > 0 s, got {h!r}")
        # fold_motion's arithmetic, in place (the arrays are the world's own:
        # obstacles() and perceive() hand out copies).
        step_in_place(self._positions, self._velocities, self._lo, self._hi, h)
        self._time += h

    # ----------------------------------------------------------------------- queries

    def obstacles(self) -> ObstacleSet:
        """All obstacles now (copies of the world's state)."""
        return ObstacleSet(self._positions.copy(), self._velocities.copy(), self._radii.copy())

    def copy_positions(self, out: np.ndarray) -> None:
        """Copy the obstacle centres now (m) into ``out``, shape (N, 2) (the frame loop's log)."""
        out[...] = self._positions

    def perceive(self, position: ArrayLike) -> ObstacleSet:
        """The obstacles the robot senses from ``position``.

        An obstacle is sensed when the distance from ``position`` (the robot's
        centre) to the obstacle's surface (``perception.measure = "surface"``,
        the default) or centre (``"centre"``) is <= ``perception.range``.

        Parameters
        ----------
        position : array_like, shape (2,)
            Robot centre, m.
        """
        p = np.asarray(position, dtype=float)
        if p.shape != (2,):
            raise ValueError(f"position must have shape (2,), got {p.shape}")
        return self.perceive_xy(float(p[0]), float(p[1]))

    def perceive_xy(self, x: float, y: float) -> ObstacleSet:
        """:meth:`perceive` from the point ``(x, y)``, m."""
        n = len(self._radii)
        pos, vel, radii = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
        k = perceive_select(
            self._positions, self._velocities, self._radii, x, y, self._reach, self._surface,
            pos, vel, radii,
        )  # fmt: skip
        # Fresh arrays of shapes (k, 2), (k, 2), (k,) by construction: no need to check them.
        return ObstacleSet.trusted(pos[:k], vel[:k], radii[:k])

    def goal_reached(self, position: ArrayLike) -> bool:
        """Whether the robot's centre ``position`` (m) is inside the closed goal box."""
        p = np.asarray(position, dtype=float)
        if p.shape != (2,):
            raise ValueError(f"position must have shape (2,), got {p.shape}")
        return self.goal_reached_xy(float(p[0]), float(p[1]))

    def goal_reached_xy(self, x: float, y: float) -> bool:
        """:meth:`goal_reached` of the point ``(x, y)``, m."""
        (cx, cy), (hx, hy) = self._goal_center, self._goal_half
        # Goal.contains on floats: |p - centre| <= half size, per axis (closed box).
        return abs(x - cx) <= hx and abs(y - cy) <= hy

    def left_plane_xy(self, x: float, y: float) -> bool:
        """Whether the robot's centre ``(x, y)`` (m) is outside the closed plane.

        The plane's edges are walls: a centre outside them has gone through a
        wall, and the frame loop ends the run there as a failure
        (:attr:`~gaavoid_cosim.core.loop.FrameLoop.exit_time`).  A centre on an
        edge is still inside.
        """
        xmin, xmax, ymin, ymax = self._plane
        return x < xmin or x > xmax or y < ymin or y > ymax

    def wall_gaps(self, x: float, y: float, psi: float) -> tuple[float, float, float, float]:
        """Gaps between the footprint at ``(x, y, psi)`` (m, m, rad) and the four walls, m.

        Walls in the order of :data:`~gaavoid_cosim.world.geometry.WALLS`;
        ``<= 0`` is a wall contact
        (:func:`~gaavoid_cosim.world.geometry.footprint_wall_gaps_xy`).
        """
        a, b = self._half
        return footprint_wall_gaps_xy(float(x), float(y), float(psi), a, b, self._plane)
