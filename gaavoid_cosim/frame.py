"""The frame-controller interface between the master loop and the controllers.

A frame controller is called once per communication step with the measured
robot state and the world, and returns the plant inputs to hold over the step
plus values to log.  It never sees the FMU.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from gaavoid_cosim.signals import RobotState

if TYPE_CHECKING:
    from gaavoid_cosim.world import World


@dataclass(frozen=True)
class FrameCommand:
    """What a frame controller returns: plant inputs and values to log.

    Attributes
    ----------
    inputs : dict of str to float
        Contract inputs (``tau_fl`` … ``delta_cmd``) held over the next step.
    record : dict of str to float
        Extra log columns (names from :data:`gaavoid_cosim.runlog.COLUMNS`).
    """

    inputs: dict[str, float]
    record: dict[str, float] = field(default_factory=dict)


class FrameController(Protocol):
    """Anything the master can call once per frame."""

    def reset(self, seed: int) -> None:
        """Prepare for a new run."""

    def step(
        self, t: float, state: RobotState, world: World, sensitivity: float | None
    ) -> FrameCommand:
        """Compute the commands for the frame starting at ``t`` (s)."""
