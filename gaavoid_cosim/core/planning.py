"""What a planner sees each frame and what it reports of its decision.

These two records are the data half of the :class:`~gaavoid_cosim.core.protocols.Planner`
protocol.  They are plain numpy data in the world frame of the plane, SI units
(m, m/s, s), and know nothing of the GA or of the FMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.core.signals import Bounds, ObstacleSet

__all__ = ["DECISION_SOURCES", "PlannerDecision", "PlannerInputs", "source_code"]

#: Decision sources the built-in planners report, in the order of their code in
#: the run log's ``planner_source`` column (0 = ``"ga"`` ...); a source not in
#: this list is logged as -1.
DECISION_SOURCES: tuple[str, ...] = (
    "ga",
    "fan",
    "longest_ttc",
    "stop",
    "brake",
    "orca",
    "straight",
    "dwa",
)


def source_code(source: str | None) -> float:
    """The run-log code of a decision source: its index in :data:`DECISION_SOURCES`, else -1."""
    try:
        return float(DECISION_SOURCES.index(source))
    except ValueError:
        return -1.0


def _vector(name: str, value: object) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"PlannerInputs.{name} must be a finite (2,) vector, got {value!r}")
    return arr


@dataclass(frozen=True)
class PlannerInputs:
    """What the planner sees in one frame (world frame, SI).

    Parameters
    ----------
    position : array_like, shape (2,)
        Robot centre, m.
    velocity : array_like, shape (2,)
        Measured robot velocity, m/s.
    goal : array_like, shape (2,)
        Goal point, m.
    obstacles : ObstacleSet
        Obstacles (positions m, velocities m/s, radii m), world frame; the
        planner applies its own sensing range.
    bounds : Bounds
        Walls of the plane, m.
    previous : array_like, shape (2,), optional
        The planner's previous output ``v_{t-1}``, m/s; None at the first frame.
    half_size : float
        Half the side of the square footprint for the wall rule, m.
    goal_half : array_like, shape (2,), optional
        Half sizes of the goal box along x and y, m; modes that predict the
        path stop judging it once the centre is inside.  None: a goal point.
    loop : object, optional
        State of the controllers downstream of the planner (reference filter,
        speed and steering), for modes that roll candidates through them
        (:class:`gaavoid_cosim.controllers.rollout.LoopState`); ignored by
        the paper mode.
    world_obstacles : ObstacleSet, optional
        Every obstacle of the world, perceived or not, for modes whose
        repulsion is not limited to the perceived ones (the paper mode with
        ``PlannerConfig.repulsion_range`` set); None: not given.
    """

    position: np.ndarray
    velocity: np.ndarray
    goal: np.ndarray
    obstacles: ObstacleSet
    bounds: Bounds
    previous: np.ndarray | None = None
    half_size: float = 0.4
    goal_half: np.ndarray | None = None
    loop: object | None = None
    world_obstacles: ObstacleSet | None = None

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "goal"):
            object.__setattr__(self, name, _vector(name, getattr(self, name)))
        if self.previous is not None:
            object.__setattr__(self, "previous", _vector("previous", self.previous))
        if self.goal_half is not None:
            gh = _vector("goal_half", self.goal_half)
            if (gh < 0.0).any():
                raise ValueError(f"PlannerInputs.goal_half must be >= 0, got {self.goal_half!r}")
            object.__setattr__(self, "goal_half", gh)
        if not (math.isfinite(self.half_size) and self.half_size >= 0.0):
            raise ValueError(
                f"PlannerInputs.half_size must be finite and >= 0, got {self.half_size!r}"
            )
        obs = self.obstacles
        if not isinstance(obs, ObstacleSet):
            raise ValueError(f"PlannerInputs.obstacles must be an ObstacleSet, got {obs!r}")
        if len(obs) and not (
            np.all(np.isfinite(obs.positions))
            and np.all(np.isfinite(obs.velocities))
            and np.all(np.isfinite(obs.radii))
            and np.all(obs.radii >= 0.0)
        ):
            raise ValueError("PlannerInputs.obstacles must be finite with radii >= 0")
        wo = self.world_obstacles
        if wo is not None and not isinstance(wo, ObstacleSet):
            raise ValueError(f"PlannerInputs.world_obstacles must be an ObstacleSet, got {wo!r}")


@dataclass(frozen=True)
class PlannerDecision:
    """Summary of one planner decision.

    Parameters
    ----------
    velocity : numpy.ndarray, shape (2,)
        The chosen velocity, m/s.
    fitness : float
        Its fitness (``-inf`` when infeasible).
    feasible : bool
        True when the chosen velocity is outside every VO and wall constraint.
    fallback_used : bool
        True when the GA's best was infeasible and the fallback chose.
    source : str
        ``"ga"``, ``"fan"``, ``"longest_ttc"`` or ``"stop"`` (see module doc);
        the rollout mode adds ``"brake"`` (emergency brake, see
        :mod:`gaavoid_cosim.controllers.rollout`).
    n_obstacles : int
        Obstacles within the sensing range.
    predicted_contact : float
        Predicted time to the first contact of the choice, s: ``inf`` when
        none is predicted, NaN when the mode does not compute it on its fast
        path (the paper mode).

    Notes
    -----
    The predicted time to contact of the choice is not computed on the fast
    path; ``planner.evaluator.bind(inputs).time_to_collision(v[None])`` gives it
    (with ``inputs.obstacles`` limited by :func:`perceive`).
    """

    velocity: np.ndarray
    fitness: float
    feasible: bool
    fallback_used: bool
    source: str
    n_obstacles: int
    predicted_contact: float = math.nan
