"""A trivial frame controller: constant per-wheel torque and steering command.

It exercises the plant and the master loop without any planning; used by
``gaavoid simulate`` and by the stepping benchmark's plant-only floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gaavoid_cosim.core.protocols import FrameCommand
from gaavoid_cosim.core.signals import RobotState


@dataclass(frozen=True)
class OpenLoopConfig:
    """Constant commands.

    Parameters
    ----------
    torque : float
        Drive torque per wheel, N.m.
    brake : float
        Brake torque per wheel, N.m (>= 0).
    delta_cmd : float
        Steering command, rad.
    brake_after : float
        Time after which the drive torque is removed and ``brake`` applied, s;
        ``inf`` never brakes.
    """

    torque: float = 0.5
    brake: float = 0.0
    delta_cmd: float = math.pi / 2
    brake_after: float = math.inf

    def __post_init__(self) -> None:
        for name in ("torque", "brake", "delta_cmd"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"OpenLoopConfig.{name} must be finite, got {value}")
        if self.brake < 0:
            raise ValueError(f"OpenLoopConfig.brake must be >= 0 N.m, got {self.brake}")
        if not self.brake_after >= 0:
            raise ValueError(f"OpenLoopConfig.brake_after must be >= 0 s, got {self.brake_after}")


class OpenLoopController:
    """Applies :class:`OpenLoopConfig` every frame."""

    def __init__(self, config: OpenLoopConfig | None = None) -> None:
        self.config = config or OpenLoopConfig()

    def reset(self, seed: int) -> None:
        """Nothing to reset; the seed is unused."""

    def step(self, t: float, state: RobotState, world, sensitivity: float | None) -> FrameCommand:
        """Commands for the frame starting at ``t`` (s)."""
        c = self.config
        braking = t >= c.brake_after
        tau = 0.0 if braking else c.torque
        tau_brake = c.brake if braking else 0.0
        inputs = {
            "tau_fl": tau,
            "tau_fr": tau,
            "tau_rl": tau,
            "tau_rr": tau,
            "tau_brake": tau_brake,
            "delta_cmd": c.delta_cmd,
        }
        record = {"tau_drive": tau, "tau_brake": tau_brake, "delta_cmd": c.delta_cmd}
        return FrameCommand(inputs, record)
