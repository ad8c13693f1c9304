"""Actuation: one rule that merges the speed and steering commands.

The speed controller asks for a drive or brake torque, the steering controller
for a steering angle and, in sharp turns, a brake torque.  :func:`combine`
turns both into the plant's inputs (plant interface contract v1):

* brake per wheel ``tau_brake = max(speed brake, steering brake)``;
* while the steering brake rule fires at or above the creep speed
  (``steer_cmd.cuts_drive``;
  :attr:`~gaavoid_cosim.controllers.steering.SteeringConfig.creep_speed`),
  the drive torque is suppressed (0 on every wheel): with the default creep
  speed 0 of the paper's robot it does not push while its course is still
  more than the threshold away from the reference, even at rest, where it
  first steers the wheels and then drives; a car (``front_steer``), which
  cannot turn in place, keeps its drive below its creep speed;
* otherwise the speed controller's drive torque goes to all four wheels;
* ``delta_cmd`` is the steering controller's;
* a ``differential`` plant (skid steer) turns by the steering controller's
  torque difference ``turn_torque`` per wheel: the right wheels get
  ``drive + turn_torque``, the left ``drive - turn_torque`` (either may be
  negative), also while the drive is cut; the difference sums to zero, so
  ``u_applied`` is unchanged.

The applied total torque in the speed controller's convention,
``u_applied = 4 (drive - brake)``, is returned so the caller can hand it to
:meth:`~gaavoid_cosim.controllers.speed.SpeedController.report_applied`; the
speed controller then keeps its integrator from winding up against the
suppressed drive (and skips the gain adaptation of that frame)::

    act = combine(speed_cmd, steer_cmd)
    speed_controller.report_applied(act.u_applied)
"""

from __future__ import annotations

from dataclasses import dataclass

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.speed import SpeedCommand
from gaavoid_cosim.controllers.steering import SteeringCommand

__all__ = ["Actuation", "combine"]


@dataclass(frozen=True)
class Actuation:
    """Plant inputs of one frame.

    Parameters
    ----------
    tau_fl, tau_fr, tau_rl, tau_rr : float
        Drive torque per wheel, N.m, ``>= 0`` (a ``differential`` plant: the
        common drive minus / plus the turn torque, either sign).
    tau_brake : float
        Brake torque per wheel, N.m, ``>= 0``.
    delta_cmd : float
        Commanded steering angle, rad.
    drive_suppressed : bool
        True when the steering brake rule removed a requested drive torque.
    u_applied : float
        ``4 (drive - brake)``, N.m, the applied total in the speed
        controller's convention.
    """

    tau_fl: float
    tau_fr: float
    tau_rl: float
    tau_rr: float
    tau_brake: float
    delta_cmd: float
    drive_suppressed: bool
    u_applied: float

    def as_dict(self) -> dict[str, float]:
        """The six plant inputs by their contract names (N.m, rad)."""
        return {
            "tau_fl": self.tau_fl,
            "tau_fr": self.tau_fr,
            "tau_rl": self.tau_rl,
            "tau_rr": self.tau_rr,
            "tau_brake": self.tau_brake,
            "delta_cmd": self.delta_cmd,
        }


def combine(speed_cmd: SpeedCommand, steer_cmd: SteeringCommand) -> Actuation:
    """Merge the speed and steering commands into the plant inputs.

    Parameters
    ----------
    speed_cmd : SpeedCommand
        Output of the speed controller.
    steer_cmd : SteeringCommand
        Output of the steering controller.

    Returns
    -------
    Actuation
        See the module docstring for the rule
        (:func:`~gaavoid_cosim.controllers.kernels.actuate`, which the rollout
        planner predicts with).
    """
    cut = bool(steer_cmd.cuts_drive)
    drive, brake, u_applied = K.actuate(
        float(speed_cmd.u_total), cut, float(steer_cmd.brake_torque_per_wheel)
    )
    turn = float(steer_cmd.turn_torque)
    return Actuation(
        tau_fl=drive - turn,
        tau_fr=drive + turn,
        tau_rl=drive - turn,
        tau_rr=drive + turn,
        tau_brake=brake,
        delta_cmd=float(steer_cmd.delta_cmd),
        drive_suppressed=cut and speed_cmd.u_total > 0.0,
        u_applied=u_applied,
    )
