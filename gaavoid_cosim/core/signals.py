"""Signals exchanged between the world, the controllers and the master loop.

These containers are plain numpy data: the planner and the controllers see a
:class:`RobotState` and an :class:`ObstacleSet`, never an FMU.  All quantities
are SI (m, m/s, rad) in the world frame of the plane, whose origin is the
lower-left corner, x along the short side (0 … width) and y along the long
side (0 … length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotState:
    """Measured state of the robot, as the plant reports it.

    Parameters
    ----------
    x, y : float
        Position of the body centre, m.
    psi : float
        Body yaw, rad; orients the 0.8 x 0.8 m footprint.
    v : float
        Speed along the direction of travel, m/s.
    course : float
        Direction of the velocity in the world frame, rad.
    delta : float
        Actual steering angle, rad (relative to the body).
    """

    x: float
    y: float
    psi: float
    v: float
    course: float
    delta: float

    @property
    def position(self) -> np.ndarray:
        """Position ``[x, y]``, m."""
        return np.array([self.x, self.y])

    @property
    def velocity(self) -> np.ndarray:
        """Velocity vector ``v * [cos(course), sin(course)]``, m/s."""
        v, course = self.v, self.course
        return np.array([v * np.cos(course), v * np.sin(course)])  # the same products


@dataclass(frozen=True)
class ObstacleSet:
    """Obstacles as perceived at one instant.

    Parameters
    ----------
    positions : numpy.ndarray, shape (N, 2)
        Centres, m.
    velocities : numpy.ndarray, shape (N, 2)
        Velocities, m/s.
    radii : numpy.ndarray, shape (N,)
        Disk radii, m.
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.radii)
        if self.positions.shape != (n, 2) or self.velocities.shape != (n, 2):
            raise ValueError(
                f"ObstacleSet: positions {self.positions.shape} and velocities "
                f"{self.velocities.shape} must both be ({n}, 2) for {n} radii"
            )

    def __len__(self) -> int:
        return len(self.radii)

    @classmethod
    def trusted(
        cls, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray
    ) -> ObstacleSet:
        """An obstacle set from arrays already known to have the right shapes (not checked).

        For the world's per-frame perception, whose arrays are shaped by
        construction; anything else should call the class, which checks.
        """
        obs = object.__new__(cls)
        object.__setattr__(
            obs, "__dict__", {"positions": positions, "velocities": velocities, "radii": radii}
        )
        return obs

    @classmethod
    def empty(cls) -> ObstacleSet:
        """An obstacle set with no obstacles."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def subset(self, mask: np.ndarray) -> ObstacleSet:
        """The obstacles selected by a boolean or index mask."""
        return ObstacleSet(self.positions[mask], self.velocities[mask], self.radii[mask])


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned rectangle of the plane, m."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    def __post_init__(self) -> None:
        if not (self.xmax > self.xmin and self.ymax > self.ymin):
            raise ValueError(f"Bounds: empty rectangle {self}")
