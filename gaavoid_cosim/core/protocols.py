"""The interfaces between the frame loop and what it drives.

The frame loop (:mod:`gaavoid_cosim.core.loop`) owns time.  Once per
communication step of ``h`` seconds it asks a :class:`FrameController` for the
plant inputs to hold over the step, then steps a :class:`PlantLike` and a
:class:`WorldLike` by ``h``.  A :class:`Planner` is the part of the paper's
stack that a user most often replaces: it turns what the robot perceives into
a desired velocity.

These are :class:`typing.Protocol` classes: anything with the methods below
works, no base class is needed.  All quantities are SI in the world frame of
the plane (m, m/s, rad, s); the plant inputs are the contract's
(:mod:`gaavoid_cosim.core.contract`): wheel torques in N.m and the steering
command in rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from gaavoid_cosim.core.boundary import checked_inputs, checked_record
from gaavoid_cosim.core.planning import PlannerDecision, PlannerInputs
from gaavoid_cosim.core.signals import ObstacleSet, RobotState

#: The world a frame controller reads: at least a :class:`WorldLike` (the frame
#: loop steps it); the paper's stack reads the project's
#: :class:`gaavoid_cosim.world.World`.  ``core`` lies below ``world`` and names it
#: only through this variable.
W_contra = TypeVar("W_contra", bound="WorldLike", contravariant=True)

__all__ = ["FrameCommand", "FrameController", "PlantLike", "Planner", "WorldLike", "last_decision"]


@dataclass(frozen=True)
class FrameCommand:
    """What a frame controller returns: plant inputs and values to log.

    Both are checked at construction (:mod:`gaavoid_cosim.core.boundary`):
    every input must be there, each a finite real number (not a bool, a
    complex number or a string), ``tau_brake >= 0``.

    Attributes
    ----------
    inputs : dict of str to float
        Contract inputs held over the next step: ``tau_fl``, ``tau_fr``,
        ``tau_rl``, ``tau_rr`` (drive torque per wheel, N.m), ``tau_brake``
        (brake torque per wheel, N.m, >= 0) and ``delta_cmd`` (steering
        command, rad).
    record : dict of str to float
        Extra log columns (names from :data:`gaavoid_cosim.core.runlog.COLUMNS`);
        names the log does not know are dropped.  Real numbers (a bool is
        logged as 0/1, NaN as "not set").
    """

    inputs: dict[str, float]
    record: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Every contract input, finite real numbers, ``tau_brake >= 0``; a numeric record.

        Raises
        ------
        BoundaryError
            Naming the input or record entry at fault
            (:mod:`gaavoid_cosim.core.boundary`).
        """
        object.__setattr__(self, "inputs", checked_inputs(self.inputs))
        object.__setattr__(self, "record", checked_record(self.record))

    @classmethod
    def _trusted(cls, inputs: dict[str, float], record: dict[str, float]) -> FrameCommand:
        """A command built without the checks, for the package's own controllers.

        Their inputs are floats by construction (from checked planner outputs);
        the plant still bounds every input before its step.  The checks cost
        about 17 us a frame, half the stack's budget outside plant and planner.
        """
        command = object.__new__(cls)  # the two dicts are its only fields
        object.__setattr__(command, "__dict__", {"inputs": inputs, "record": record})
        return command


@runtime_checkable
class FrameController(Protocol[W_contra]):
    """Anything the frame loop can call once per frame.

    The paper's stack (:class:`gaavoid_cosim.controllers.stack.PaperController`)
    is one; an open-loop profile
    (:class:`gaavoid_cosim.controllers.openloop.OpenLoopController`) is another.
    The parameter is the world the controller reads: ``FrameController[World]``
    for the paper's stack; a bare ``FrameController`` takes any world.
    """

    def reset(self, seed: int) -> None:
        """Prepare for a new run; every random choice flows from ``seed``."""

    def step(
        self, t: float, state: RobotState, world: W_contra, sensitivity: float | None
    ) -> FrameCommand:
        """Commands for the frame starting at ``t`` (s).

        Parameters
        ----------
        t : float
            Simulated time at the start of the frame, s.
        state : RobotState
            The plant's outputs at ``t``.
        world : WorldLike
            The obstacle world at ``t``; the paper's stack reads the project's
            :class:`gaavoid_cosim.world.World` (perception:
            :meth:`gaavoid_cosim.world.World.perceive`).
        sensitivity : float or None
            ``dv(t + h) / du(t)``, the plant's one-frame speed sensitivity to the
            total drive torque, (m/s)/(N.m); ``None`` when the plant gives none.
        """
        ...


@runtime_checkable
class Planner(Protocol):
    """A velocity planner: what the robot perceives -> the velocity it should have.

    The paper's GA (:class:`gaavoid_cosim.controllers.planner.GAPlanner`) and
    the peers (:mod:`gaavoid_cosim.controllers.peers`) are planners.  The stack
    passes the output through the reference filter (Eq. 12), the speed PID and
    the steering controller, so a planner never sees the FMU.

    A planner may also expose ``last_decision`` (a
    :class:`~gaavoid_cosim.core.planning.PlannerDecision` or ``None``): the
    stack logs its ``source``, ``fallback_used`` and ``predicted_contact`` each
    frame (columns ``planner_source``, ``planner_fallback``,
    ``predicted_contact``).  It is optional.
    """

    def reset(self, seed: int) -> None:
        """Prepare for a new run; every random choice flows from ``seed``."""

    def step(self, t: float, inputs: PlannerInputs) -> np.ndarray:
        """The desired velocity for the frame starting at ``t`` (s).

        Parameters
        ----------
        t : float
            Simulated time, s.
        inputs : PlannerInputs
            Robot position (m) and velocity (m/s), goal (m), perceived
            obstacles, walls, the planner's previous output.

        Returns
        -------
        numpy.ndarray, shape (2,)
            Velocity ``[vx, vy]`` in the world frame, m/s: two finite real
            floats (a list or tuple of two real numbers is accepted; bool,
            complex, str or any other shape is refused, and so is a speed
            above 100 m/s; :mod:`gaavoid_cosim.core.boundary`).  The stack
            clips nothing: a planner should respect ``v_max`` (3.5 m/s).
        """
        ...


def last_decision(planner: object) -> PlannerDecision | None:
    """The planner's ``last_decision`` if it reports one, else ``None``."""
    decision = getattr(planner, "last_decision", None)
    return decision if isinstance(decision, PlannerDecision) else None


@runtime_checkable
class PlantLike(Protocol):
    """What the frame loop needs of a plant (the FMU adapter is one).

    Outputs are dictionaries with the contract's output names: ``x``, ``y``
    (m), ``psi`` (rad), ``v`` (m/s), ``course`` (rad), ``delta`` (rad).
    """

    info: Any

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        """Start a new run at rest at ``(x0, y0)`` m heading ``course0`` rad; the outputs at 0."""
        ...

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        """Hold ``inputs`` over ``[t, t + h)`` (``h`` in s); the outputs at ``t + h``."""
        ...

    def speed_sensitivity(self, h: float) -> float | None:
        """``dv(t + h)/du(t)`` for the total drive torque, (m/s)/(N.m), or ``None``."""
        ...


@runtime_checkable
class WorldLike(Protocol):
    """What the frame loop needs of the world (:class:`gaavoid_cosim.world.World` is one).

    Optional: ``left_plane_xy(x, y) -> bool``, whether the robot centre (m) is
    outside the world's plane; the loop ends a run there.  A world without it
    has no walls.
    """

    def goal_reached(self, position: np.ndarray) -> bool:
        """Is the robot centre ``position`` (m) inside the goal box?"""
        ...

    def obstacles(self) -> ObstacleSet:
        """Every obstacle now (positions m, velocities m/s, radii m)."""
        ...

    def step(self, h: float) -> None:
        """Move the obstacles by ``h`` seconds."""
        ...
