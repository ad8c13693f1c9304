"""Steering controller: steer toward the reference direction, brake in sharp turns.

The controller commands the steering angle that points the course (the
direction of travel of the body centre) along the smoothed reference velocity:

* desired course ``chi* = atan2(v_ref,y, v_ref,x)``, unwrapped to within pi of
  the measured course ``chi``: ``chi* = chi + err`` with ``err`` the signed
  angle from the course direction to ``v_ref`` in [-pi, pi]
  (:func:`~gaavoid_cosim.controllers.kernels.course_error`), so the command
  carries no 2 pi jumps;
* when ``|v_ref| < v_ref_min`` the direction is undefined: the previous
  command is held (or, before any command, the measured steering angle), and
  the brake rule does not fire.

The steering law follows the plant's kinematic class
(:class:`~gaavoid_cosim.core.kinematics.Kinematics`):

``all_wheel_steer`` (the paper's robot, §2.2.2)
    The course follows the steering, ``chi = psi + delta``:
    ``delta_cmd = chi* - psi`` (``psi`` the body yaw, 0 for the reference
    plant, whose body does not yaw).
``front_steer`` (a car: kinematic bicycle)
    The course is ``psi + beta(delta)`` with the side slip
    ``beta = atan(l_r tan(delta) / L)``; the rest of a turn is yaw, which
    needs motion.  With ``e = chi* - psi`` (wrapped to [-pi, pi)):
    ``delta_cmd = atan(tan(e) L / l_r)`` (the steering whose side slip is
    ``e``) while ``|e|`` is below the largest side slip
    ``atan(l_r tan(steer_max) / L)``, else ``+-steer_max`` toward ``e``.  As the
    body yaws, ``e`` shrinks and the wheels straighten; inside the slip range
    the course equals ``chi*`` as soon as the wheels are there, and the body
    turns onto it at ``de/dt = -v sin(e) / l_r`` (time constant ``l_r / v``:
    0.1 s at 3 m/s with ``l_r = 0.3`` m).  ``steer_max`` is the
    declared limit, 35 degrees when none is declared
    (:data:`FRONT_STEER_MAX`); with ``l_r = 0`` (centre on the rear axle) the
    course cannot follow the steering and ``delta_cmd = clip(e)``.
``differential`` (a skid steer: no wheel steers)
    The course is the heading, ``chi = psi``, and the body yaws by the
    torque difference of its sides.  The heading error
    ``e = chi* - psi`` (wrapped to [-pi, pi)) becomes a torque difference
    per wheel, a PD law on the heading::

        tau_turn = clip(yaw_gain * e - yaw_damping * dpsi/dt, +-turn_torque_max)

    with ``dpsi/dt`` the yaw rate measured from the heading of the previous
    frame (0 on the first).  The right wheels get ``drive + tau_turn``, the
    left ``drive - tau_turn`` (positive turns counter-clockwise); no steering
    command is sent (``delta_cmd = 0``).  The defaults (``yaw_gain`` 20 N.m/rad,
    ``yaw_damping`` 5 N.m per rad/s, ``turn_torque_max`` 4 N.m per wheel)
    place the heading loop of the 50 kg skid steer of ``fmu/foreign/`` (track
    0.5 m, wheel radius 0.1 m, yaw inertia 4 kg.m^2) near 7 rad/s, damped
    critically; a plant of another size needs its own (the gains are not
    identified).  The brake rule and the drive cut are those of
    ``all_wheel_steer``: the robot turns in place while its heading is off.

Brake rule (paper §3)
---------------------
When it fires, the wheels brake in proportion to the speed,
``k_brake * |v|`` per wheel, capped at ``brake_torque_max``, and the drive is
cut while ``|v| >= creep_speed`` (:func:`~gaavoid_cosim.controllers.actuation.combine`).
What makes it fire is :attr:`SteeringConfig.brake_trigger`:

``"course_error"`` (default)
    the course change still needed this frame, ``|chi* - chi|``, exceeds
    ``brake_threshold`` (2 degrees);
``"reference_turn"``
    the paper's words read literally, "when the steering angle that should
    change per frame is more than 2 deg": the direction of the reference
    velocity turned by more than ``brake_threshold`` since the previous frame
    (no previous direction: it does not fire).

``creep_speed`` (m/s): 0 cuts the drive whenever the rule fires (the
default for ``all_wheel_steer`` and ``differential`` under the paper's
planner: the robot first turns its wheels, then drives); ``inf`` never cuts
it.  Under the rollout planner the default is :data:`ROLLOUT_CREEP`, ``inf``,
for every class (``StackConfig`` sets it when ``creep_speed`` is None): the
rollout predicts the path the robot drives while its course turns, so the cut
is not needed to keep a wrong course short, and it cost slow plants seconds
standing while their wheels or body turned (measured on the paper scenario,
seeds 0-19, judged over 2 s, in ``fmu/README.md`` section 7.7: the 300 kg ``heavy_awd``'s
longest standstill 3.73 s with the cut, 1.10 s without; the skid steer's 2.50 s
and 0.15 contact onsets per run, 0.43 s and none; the reference plant's 1.30 s,
0.53 s, no contact either way).  The paper's planner, which takes a candidate
as if the robot had it at once, keeps the cut.  A car cannot turn in place: at rest with a
large course error a cut drive would stand it still for good, so its default
(``creep_speed = None``, by kinematic class) is :data:`FRONT_STEER_CREEP`,
``inf``: the drive is never cut, and the steering brake alone slows it while
its course is off.  Its turning circle is set by the steering angle, not by
the speed, so slowing to a crawl buys a car no tighter turn, only a slower
one.  Measured on the project's bicycle (paper scenario and the dense one,
seeds 0-19, rollout planner): creep speeds 0.5, 0.7 and 1.0 m/s all arrive
on the paper scenario with no contact; on the dense scenario 0.7 m/s gives
1.55 contact onsets per run, 1.5 m/s 1.45, ``inf`` 0.45 (the reference plant
0.55 on the same seeds); ``docs/planner.md`` has the table.

The default ``k_brake = 1`` N.m per m/s per wheel gives, on the reference
plant (``r m_eff`` about 4 kg.m), a deceleration of about ``|v|`` m/s^2: a
robot at 3 m/s that turns for one second (90 degrees at the steering rate
limit) slows to roughly a third of its speed, shrinking its turning radius
``v / w_max`` accordingly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.signals import RobotState

__all__ = [
    "BRAKE_TRIGGERS",
    "FRONT_STEER_CREEP",
    "FRONT_STEER_MAX",
    "ROLLOUT_CREEP",
    "SteeringConfig",
    "SteeringCommand",
    "SteeringController",
    "pack_steering_config",
    "wrap_angle",
]


#: What can fire the brake rule (:attr:`SteeringConfig.brake_trigger`).
BRAKE_TRIGGERS: tuple[str, ...] = K.TRIGGERS

#: Creep speed of a ``front_steer`` plant when ``SteeringConfig.creep_speed`` is None, m/s:
#: never cut the drive (measured best of 0.5, 0.7, 1.0, 1.5 m/s and inf; module docstring).
FRONT_STEER_CREEP = math.inf

#: Creep speed under the rollout planner when ``SteeringConfig.creep_speed`` is None, m/s:
#: never cut the drive, whatever the class (``StackConfig`` sets it; module docstring).
ROLLOUT_CREEP = math.inf

#: Steering limit of a ``front_steer`` plant that declares none, rad (35 degrees).
FRONT_STEER_MAX = math.radians(35.0)


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi), rad."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class SteeringConfig:
    """Configuration of the steering controller.

    Parameters
    ----------
    brake_threshold : float
        Angle above which the brake rule fires, rad (paper: 2 degrees): the
        course change needed (trigger ``"course_error"``) or the reference's
        turn since the previous frame (``"reference_turn"``).
    brake_gain : float
        ``k_brake``, brake torque per wheel per unit speed, N.m per m/s.
    brake_torque_max : float
        Cap of the steering brake per wheel, N.m.
    v_ref_min : float
        Reference speeds below this have no direction, m/s.
    creep_speed : float, optional
        While the rule fires the drive is cut only at ``|v| >= creep_speed``,
        m/s, ``>= 0``: 0 always cuts it, ``math.inf`` never does.  None (the
        default): by kinematic class, 0 for ``all_wheel_steer`` (today's rule),
        :data:`FRONT_STEER_CREEP` for ``front_steer``; under the rollout
        planner ``StackConfig`` makes it :data:`ROLLOUT_CREEP` for every class.
    brake_trigger : str
        What fires the rule, one of :data:`BRAKE_TRIGGERS`: ``"course_error"``
        (the default, ``|chi* - chi| > brake_threshold``) or
        ``"reference_turn"`` (the reference direction turned by more than
        ``brake_threshold`` since the previous frame).
    yaw_gain : float
        ``differential`` only: torque difference per wheel per rad of heading
        error, N.m/rad.
    yaw_damping : float
        ``differential`` only: torque difference per wheel per rad/s of yaw
        rate, N.m.s/rad.
    turn_torque_max : float
        ``differential`` only: cap of the torque difference per wheel, N.m.
    """

    brake_threshold: float = math.radians(2.0)
    brake_gain: float = 1.0
    brake_torque_max: float = 10.0
    v_ref_min: float = 1e-3
    creep_speed: float | None = None
    brake_trigger: str = "course_error"
    yaw_gain: float = 20.0
    yaw_damping: float = 5.0
    turn_torque_max: float = 4.0

    def __post_init__(self) -> None:
        for name in (
            "brake_threshold",
            "brake_gain",
            "brake_torque_max",
            "v_ref_min",
            "yaw_gain",
            "yaw_damping",
            "turn_torque_max",
        ):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"SteeringConfig.{name} must be a number, got {val!r}")
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"SteeringConfig.{name} must be finite and >= 0, got {val!r}")
        c = self.creep_speed
        if c is not None:
            if isinstance(c, bool) or not isinstance(c, int | float):
                raise ValueError(
                    f"SteeringConfig.creep_speed must be a number of m/s or None, got {c!r}"
                )
            if math.isnan(c) or c < 0.0:
                raise ValueError(f"SteeringConfig.creep_speed must be >= 0 m/s, got {c!r}")
        if self.brake_trigger not in BRAKE_TRIGGERS:
            raise ValueError(
                f"SteeringConfig.brake_trigger must be one of {', '.join(BRAKE_TRIGGERS)}, "
                f"got {self.brake_trigger!r}"
            )

    def creep_for(self, kinematics: Kinematics | None = None) -> float:
        """The creep speed in force for a plant of ``kinematics``, m/s."""
        if self.creep_speed is not None:
            return float(self.creep_speed)
        if kinematics is not None and kinematics.kind == "front_steer":
            return FRONT_STEER_CREEP
        return 0.0


def pack_steering_config(
    config: SteeringConfig, kinematics: Kinematics | None = None
) -> np.ndarray:
    """The configuration as the compiled code reads it (layout ``kernels.ST_*``).

    ``kinematics`` (default the paper's robot) selects the steering law and
    the creep speed when ``config.creep_speed`` is None.
    """
    kin = kinematics if kinematics is not None else Kinematics()
    out = np.zeros(K.ST_COUNT)
    if kin.kind == "differential":
        # The compiled law of all_wheel_steer gives chi* - psi: the heading error the
        # differential law turns into a torque difference (SteeringController.step;
        # the rollout repeats it with these gains).
        kin = Kinematics()
        out[K.ST_DIFF] = 1.0
        out[K.ST_KYAW] = config.yaw_gain
        out[K.ST_DYAW] = config.yaw_damping
        out[K.ST_TMAX] = config.turn_torque_max
    out[K.ST_THR] = config.brake_threshold
    out[K.ST_KB] = config.brake_gain
    out[K.ST_BMAX] = config.brake_torque_max
    out[K.ST_VMIN] = config.v_ref_min
    out[K.ST_CREEP] = config.creep_for(kin)
    out[K.ST_TRIG] = float(BRAKE_TRIGGERS.index(config.brake_trigger))
    out[K.ST_KIND] = float(K.KINDS.index(kin.kind))
    if kin.kind == "front_steer":
        assert kin.wheelbase is not None
        smax = kin.steer_max if kin.steer_max is not None else FRONT_STEER_MAX
        out[K.ST_LEVER] = kin.lever
        out[K.ST_SMAX] = smax
        out[K.ST_BETAMAX] = math.atan(kin.lever * math.tan(smax))
        out[K.ST_L] = kin.wheelbase
    else:
        out[K.ST_LEVER] = 1.0
        out[K.ST_SMAX] = math.inf if kin.steer_max is None else kin.steer_max
        out[K.ST_BETAMAX] = out[K.ST_SMAX]
        out[K.ST_L] = math.nan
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
    cuts_drive : bool, optional
        The drive is cut this frame (the rule fires at ``|v| >= creep_speed``);
        None: the same as ``braking`` (creep speed 0).
    turn_torque : float
        ``differential`` plants: torque difference per wheel, N.m, added to
        the right wheels and taken from the left (positive turns
        counter-clockwise); 0 for the other classes.
    """

    delta_cmd: float
    brake_torque_per_wheel: float
    braking: bool
    course_error: float = 0.0
    cuts_drive: bool | None = None
    turn_torque: float = 0.0

    def __post_init__(self) -> None:
        if self.cuts_drive is None:
            object.__setattr__(self, "cuts_drive", bool(self.braking))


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
        self._packed = pack_steering_config(self.config, self.kinematics)
        self.reset()

    @property
    def packed(self) -> np.ndarray:
        """The configuration and kinematics as the compiled code reads them (a copy)."""
        return self._packed.copy()

    @property
    def last_delta_cmd(self) -> float | None:
        """The steering command of the last step, rad; None before the first.

        ``differential``: the heading error of the last step (no steering is sent).
        """
        return self._last_delta_cmd

    @property
    def heading_goal(self) -> float | None:
        """``differential``: the heading the last step aimed at, rad; None before one."""
        return self._last_course_goal

    @property
    def last_heading(self) -> tuple[float, float] | None:
        """``differential``: ``(t, psi)`` of the last step (s, rad); None before one."""
        return self._last_heading

    @property
    def last_reference(self) -> tuple[float, float]:
        """The last reference velocity that had a direction, m/s; NaNs before one."""
        return self._last_ref

    def reset(self) -> None:
        """Forget the previous command and reference."""
        self._last_delta_cmd: float | None = None
        self._last_ref: tuple[float, float] = (math.nan, math.nan)
        self._last_course_goal: float | None = None  # differential: chi* of the last command
        self._last_heading: tuple[float, float] | None = None  # differential: (t, psi)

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
        differential = self.kinematics.kind == "differential"
        if differential:
            psi = float(state.psi)
            goal = self._last_course_goal
            held = 0.0 if goal is None else wrap_angle(goal - psi)
        else:
            held = self._last_delta_cmd if self._last_delta_cmd is not None else float(state.delta)
        delta_cmd, braking, brake, err, hold, cut = K.steer_step(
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
            self._last_ref[0],
            self._last_ref[1],
        )
        if not hold:
            self._last_ref = (vx, vy)
        if differential:
            return self._differential(t, state, float(delta_cmd), braking, brake, err, cut)
        self._last_delta_cmd = float(delta_cmd)
        return SteeringCommand(
            float(delta_cmd), float(brake), bool(braking), float(err), cuts_drive=bool(cut)
        )

    def _differential(
        self,
        t: float,
        state: RobotState,
        heading_goal: float,
        braking: bool,
        brake: float,
        err: float,
        cut: bool,
    ) -> SteeringCommand:
        """The ``differential`` law: heading error -> torque difference (module docstring).

        ``heading_goal`` is ``chi* - psi`` (rad) as the compiled law computed it.
        """
        cfg = self.config
        psi = float(state.psi)
        e = wrap_angle(heading_goal)
        self._last_course_goal = psi + e
        rate = 0.0
        if self._last_heading is not None:
            t0, psi0 = self._last_heading
            if t > t0:
                rate = wrap_angle(psi - psi0) / (t - t0)
        self._last_heading = (float(t), psi)
        turn = cfg.yaw_gain * e - cfg.yaw_damping * rate
        turn = min(max(turn, -cfg.turn_torque_max), cfg.turn_torque_max)
        # What the rollout holds when the reference has no direction: the heading change
        # still asked, the "steering" of the all-wheel-steer model it predicts this class with.
        self._last_delta_cmd = e
        return SteeringCommand(
            0.0,
            float(brake),
            bool(braking),
            float(err),
            cuts_drive=bool(cut),
            turn_torque=float(turn),
        )
