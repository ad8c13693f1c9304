"""Steering controller: steer toward the reference direction, brake in sharp turns.

The robot steers all four wheels to one angle, so its direction of travel
(course) follows the steering (paper §2.2.2).  The controller commands the
steering angle that points the course along the smoothed reference velocity:

* desired course ``chi* = atan2(v_ref,y, v_ref,x)``, unwrapped to within pi of
  the measured course ``chi``: ``chi* = chi + err`` with ``err`` the signed
  angle from the course direction to ``v_ref`` in [-pi, pi]
  (:func:`~gaavoid_cosim.controllers.kernels.course_error`), so the command
  carries no 2 pi jumps;
* ``delta_cmd = chi* - psi`` with ``psi`` the body yaw (0 for the reference
  plant, whose body does not yaw);
* when ``|v_ref| < v_ref_min`` the direction is undefined: the previous
  command is held (or, before any command, the measured steering angle), and
  the brake rule does not fire.

Brake rule (paper §3): when the course change still needed this frame,
``|chi* - chi|``, exceeds ``brake_threshold`` (2 degrees), the wheels brake in
proportion to the speed, ``k_brake * |v|`` per wheel, capped at
``brake_torque_max``.  The default ``k_brake = 1`` N.m per m/s per wheel gives,
on the reference plant (``r m_eff`` about 4 kg.m), a deceleration of about
``|v|`` m/s^2: a robot at 3 m/s that turns for one second (90 degrees at the
steering rate limit) slows to roughly a third of its speed, shrinking its
turning radius ``v / w_max`` accordingly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.signals import RobotState

__all__ = [
    "SteeringConfig",
    "SteeringCommand",
    "SteeringController",
    "pack_steering_config",
    "wrap_angle",
]


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi), rad."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class SteeringConfig:
    """Configuration of the steering controller.

    Parameters
    ----------
    brake_threshold : float
        Course change needed in one frame above which the brake rule fires,
        rad (paper: 2 degrees).
    brake_gain : float
        ``k_brake``, brake torque per wheel per unit speed, N.m per m/s.
    brake_torque_max : float
        Cap of the steering brake per wheel, N.m.
    v_ref_min : float
        Reference speeds below this have no direction, m/s.
    """

    brake_threshold: float = math.radians(2.0)
    brake_gain: float = 1.0
    brake_torque_max: float = 10.0
    v_ref_min: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("brake_threshold", "brake_gain", "brake_torque_max", "v_ref_min"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"SteeringConfig.{name} must be finite and >= 0, got {val!r}")


def pack_steering_config(config: SteeringConfig) -> np.ndarray:
    """The configuration as the compiled code reads it (layout ``kernels.ST_*``)."""
    out = np.empty(K.ST_COUNT)
    out[K.ST_THR] = config.brake_threshold
    out[K.ST_KB] = config.brake_gain
    out[K.ST_BMAX] = config.brake_torque_max
    out[K.ST_VMIN] = config.v_ref_min
    return out


@dataclass(frozen=True)
class SteeringCommand:
    """Output of the steering controller for one frame.

    Parameters
    ----------
    delta_cmd : float
        Commanded steering angle, rad (relative to the body).
    brake_torque_per_wheel : float
        Brake torque asked by the turn rule, N.m per wheel, ``>= 0``.
    braking : bool
        True when the brake rule fired this frame.
    course_error : float
        Course change still needed, ``chi* - chi``, rad (0 when holding).
    """

    delta_cmd: float
    brake_torque_per_wheel: float
    braking: bool
    course_error: float = 0.0


class SteeringController:
    """Points the course along the smoothed reference velocity.

    The arithmetic is :func:`~gaavoid_cosim.controllers.kernels.steer_step`,
    which the rollout planner predicts with.

    Parameters
    ----------
    config : SteeringConfig
        Brake rule settings.
    kinematics : Kinematics, optional
        How steering turns the plant; default the paper's robot
        (``all_wheel_steer``).
    """

    def __init__(
        self, config: SteeringConfig | None = None, kinematics: Kinematics | None = None
    ) -> None:
        self.config = config if config is not None else SteeringConfig()
        if kinematics is not None and not isinstance(kinematics, Kinematics):
            raise ValueError(
                f"SteeringController: kinematics must be a Kinematics, got {kinematics!r}"
            )
        self.kinematics = kinematics if kinematics is not None else Kinematics()
        self._packed = pack_steering_config(self.config)
        self.reset()

    @property
    def last_delta_cmd(self) -> float | None:
        """The steering command of the last step, rad; None before the first."""
        return self._last_delta_cmd

    def reset(self) -> None:
        """Forget the previous command."""
        self._last_delta_cmd: float | None = None

    def step(self, t: float, v_ref: np.ndarray, state: RobotState) -> SteeringCommand:
        """Compute the steering command of one frame.

        Parameters
        ----------
        t : float
            Time of the frame, s (not used; the master owns time).
        v_ref : array_like, shape (2,)
            Smoothed reference velocity, m/s, world frame.
        state : RobotState
            Measured state; ``course``, ``psi``, ``v`` and ``delta`` are used.

        Returns
        -------
        SteeringCommand
        """
        vr = np.asarray(v_ref, dtype=float)
        if vr.shape != (2,):
            raise ValueError(
                f"SteeringController.step: v_ref must be a finite (2,) vector, got {vr}"
            )
        vx, vy = float(vr[0]), float(vr[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(
                f"SteeringController.step: v_ref must be a finite (2,) vector, got {vr}"
            )
        course = float(state.course)
        held = self._last_delta_cmd if self._last_delta_cmd is not None else float(state.delta)
        delta_cmd, braking, brake, err, _ = K.steer_step(
            self._packed,
            vx,
            vy,
            math.sqrt(vx * vx + vy * vy),
            course,
            math.cos(course),
            math.sin(course),
            float(state.psi),
            float(state.v),
            held,
        )
        self._last_delta_cmd = float(delta_cmd)
        return SteeringCommand(float(delta_cmd), float(brake), bool(braking), float(err))
