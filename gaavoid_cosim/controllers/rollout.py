r"""Dynamics-aware candidate evaluation: judge each velocity by the path the robot drives.

The paper's planner (mode ``"paper"``) tests a candidate velocity against the
velocity obstacles as if the robot took it at once.  The robot cannot: its
reference is the weighted average of the last ``M`` planner outputs (Eq. 12),
its course turns at most ``w_max h`` (3 deg) per frame, and its speed follows a
PID with torque limits and a brake rule.  The ``"rollout"`` mode judges every
candidate ``c`` by the closed loop's predicted response when the planner keeps
answering ``c``:

    frame j = 0 .. N-1:   v_ref,j = A_j c + B_j              (Eq. 12, exact)
                          speed PID (+ MIT-rule step)          (exact copy)
                          steering, 2 deg brake rule, combine  (exact copy)
                          plant over h, inputs held            (closed form)
                          -> footprint at t_{j+1} vs obstacles and walls at t_{j+1}

Model
-----
* **Controllers.** :func:`snapshot` copies the state of the reference filter,
  the speed controller and the steering controller at the start of the frame;
  the rollout repeats their arithmetic exactly (same order, same clipping,
  same anti-windup, same override bookkeeping), with the plant sensitivity of
  this frame held over the horizon.
* **Plant** (the reference plant, :mod:`plant_models.reference`).  Over one frame
  with held inputs the speed obeys ``m_eff v' = F_d - F_r - b_v v`` with
  ``F_r = 4 tau_brake / r_w + c_rr m g`` (``tanh(v / v_eps)`` taken as 1), solved
  in closed form and stopped at 0; the steering error ``e`` of
  ``delta' = w_max tanh(e / (w_max tau))`` has the exact solution
  ``sinh(e(t) / (w_max tau)) = sinh(e_0 / (w_max tau)) exp(-t / tau)``; the
  position advances by the travelled distance along the mean course of the
  frame.  The body does not yaw (``psi`` is held).  Against the co-simulated
  FMU over 1 s (six commands from 2.9 m/s: straight, 90 and 180 degree turns,
  stop, emergency brake) the largest errors measured are 1.1 mm in position,
  4 mm/s in speed (the stop: the plant's ``tanh`` creep) and 0.1 mrad in
  course; ``tests/controllers/test_rollout.py`` holds them to 5 mm, 0.01 m/s
  and 2 mrad.
* **Plant of another kinematic class** (:attr:`LoopModel.kinematics`).  For
  ``front_steer`` (a car, :mod:`gaavoid_cosim.core.kinematics`) the same
  speed and servo solutions move the speed and the steering angle ``delta``;
  the body then yaws as a kinematic bicycle, ``dpsi = dist cos(beta) tan(delta)
  / L`` with ``beta = atan(l_r tan(delta) / L)`` taken at the frame's mean
  steering angle, the course is ``psi + beta`` and the position advances
  along the frame's mean course; the footprint turns with ``psi`` (obstacles
  and walls).  The emergency brake holds the steering angle.  Against a
  direct CVODES integration of the bicycle plant
  (:mod:`plant_models.bicycle`, ``L = 0.6`` m, ``l_r = 0.3`` m) through the same
  controllers, over 1 s from 2.4 m/s (straight, turns of up to 120 degrees,
  stop, emergency brake) the largest errors are 2.4 mm in position, 8.4 mm/s
  in speed (the emergency stop's ``tanh`` creep) and 1.1 mrad in course; the
  tests hold them to 5 mm, 0.01 m/s and 5 mrad.  ``all_wheel_steer`` runs the
  code above, unchanged.
* **Rear-axle drive, servo lag** (:class:`VehicleModel` ``speed_point``,
  ``servo``).  A car whose drive line moves the rear axle: the speed and
  servo solutions move the rear axle's speed ``u = v cos(beta)``, and the
  centre travels ``1 / cos(beta)`` as far.  A servo that is a first-order lag
  ``d(delta)/dt = clip(e / tau, +-servo_rate)`` (rate-clipped or not) in
  place of the ``tanh`` form: the error falls at ``servo_rate`` while above
  ``servo_rate tau``, then decays as ``exp(-t / tau)``.  Against a direct
  integration of a 120 kg rear-wheel-drive car (0.15 s lag, 30 degrees) with
  its identified model, 1 s from 2 m/s: at most 2.6 mm, 7.2 mm/s and 1.6 mrad
  in the turns (``tests/controllers/test_rollout_rear_axle.py``).
* **Differential plant** (``differential`` with a yaw model in the
  :class:`VehicleModel`): a unicycle.  The heading law of the steering
  controller is repeated exactly (heading error, or the held heading goal,
  and the yaw rate measured from the last frame's heading change give the
  torque difference ``tau_turn``); the yaw rate obeys
  ``dw/dt = B tau_turn - A w - (C + K brake) s(w)``, ``s`` a sign that is
  linear below ``|w| = w_s`` (:func:`~gaavoid_cosim.controllers.kernels.yaw_frame`,
  closed form per region); the heading is its integral, the course the
  heading, the centre advances along the frame's mean heading and the
  footprint turns with it.  The emergency brake cuts the drive and the
  torque difference.  Against a direct integration of the 50 kg skid steer
  with its identified model, 1 s from 2 m/s (straight, turns of up to 180
  degrees, stop, emergency brake): at most 1.6 mm, 21 mm/s (the emergency
  stop's ``tanh`` creep) and 3.5 mrad (``tests/controllers/test_rollout_unicycle.py``).
  Without a yaw model a ``differential`` plant is predicted with the
  ``all_wheel_steer`` code whose servo is the identified heading loop.
* **Obstacles** move in straight lines and bounce off the walls exactly as the
  world moves them (:func:`predict_obstacles`): for a perceived obstacle the
  prediction is exact.  Obstacles outside the sensing range are unknown.
* **Goal.** The run ends when the robot's centre enters the goal box, so the
  rollout of a candidate stops there; nothing after it is judged.

Judgement (:class:`RolloutConfig`)
----------------------------------
* **Horizon** ``horizon`` = 30 frames (1 s) through the closed loop, then a
  **tail** of ``tail`` = 30 frames (1 s) in which the robot is assumed to go on
  straight at its final speed, judged every ``tail_step`` = 3 frames.  One
  second covers the soft stop through the filter (about 0.7 s from 3.5 m/s)
  and the emergency stop (0.4 s); the tail makes a path infeasible when it
  ends where an obstacle will soon arrive: without it the GA happily slows
  down in front of an oncoming obstacle, which is safe for one second and
  hopeless after (measured on the dense scenario, 40 seeds: 6.4 contact
  onsets per run without the tail and the time-to-go term below, 0.78 with).
* **Feasible** when, at every judged frame before the goal, the footprint's
  exact signed distance to every predicted obstacle disk is at least
  ``margin + margin_per_speed * v_j`` (0.05 m + 0.05 s * predicted speed) and
  the footprint stays ``wall_margin`` (0.02 m) inside the walls.  A margin
  never asks for more clearance than the robot has now less
  ``margin_shrink`` (5 mm): inside a margin, a path that does not come closer
  is still feasible, so the search keeps a meaning there.
* **Fitness** of a feasible candidate, Eq. 5 with the terms taken from the
  predicted path: ``alpha S + beta G + gamma C + w_c (min(slack, cap) / cap - 1)``.
  ``G`` is the reduction of the estimated time to go, ``d / v_max +
  |heading error to the goal| / w_max``, per second of horizon used (0 time
  to go once in the goal box; 1 for driving straight at the goal at
  ``v_max``): it values turning toward the goal, which at rest must happen
  before any driving (the 2 degree brake rule cuts the drive; a car creeps,
  :mod:`~gaavoid_cosim.controllers.steering`).  ``S`` is the predicted
  displacement along the unit repulsion (Eq. 1) per second of horizon used,
  over ``v_max`` (``safety="rate"``, the default: a rate like ``G``, 0 for
  standing); ``safety="cosine"`` reads it as the cosine between the two, as
  before, which scores any motion against the repulsion -1 however slow and
  kept slow plants standing while obstacles lay ahead.  ``C`` is the
  paper's Eq. 4 on the command; the clearance term (``clearance_weight``,
  default 0) penalises a path close to its margin.
* **Infeasible** candidates are graded far below every feasible one,
  ``-1e6 + 1e3 * first_violation + clip(min_slack, -1, 1) + 1e-3 f``: the GA
  still climbs toward the latest violation when nothing is feasible.
* **Fallback** (no feasible candidate after the search), in order:

  1. the fittest feasible velocity of the planner's fan (``source="fan"``);
  2. the emergency brake (``source="brake"``): the stack cuts the drive,
     applies ``LoopModel.brake_torque`` (10 N.m) per wheel and holds the
     course (a car: its steering angle); it is chosen when its own stopping
     path, followed by standing still to the end of the tail, is itself
     feasible;
  3. otherwise the option (population, fan or the brake) whose predicted
     first contact is latest, then with the fewest frames in contact, then
     with the largest slack (``source="longest_ttc"`` or ``"brake"``).  Its
     :attr:`~gaavoid_cosim.controllers.planner.PlannerDecision.predicted_contact`
     is finite: the planner sees no way to avoid contact within 2 s.

Compiled code
-------------
The rollout is :func:`~gaavoid_cosim.controllers.kernels.rollout_batch`,
compiled with numba (see :mod:`gaavoid_cosim.controllers.kernels`).  Its
controller arithmetic is the controllers' own (the compiled scalar cores
:func:`~gaavoid_cosim.controllers.kernels.pid_core`,
:func:`~gaavoid_cosim.controllers.kernels.override_core` and
:func:`~gaavoid_cosim.controllers.kernels.steer_core` that the functions
:class:`~gaavoid_cosim.controllers.speed.SpeedController`,
:class:`~gaavoid_cosim.controllers.steering.SteeringController` and
:func:`~gaavoid_cosim.controllers.actuation.combine` call are built on); it
rolls out one candidate at a time with its state in locals, skips far
obstacle pairs and stops a candidate at its first violation when the search
only needs feasibility.  A candidate's held plan and its command sequence are
the same up to the switch: :func:`~gaavoid_cosim.controllers.kernels.rollout_best`
rolls that part out once.  The whole GA of this mode runs in one compiled call
(:func:`~gaavoid_cosim.controllers.kernels.ga_rollout`); a child equal to a
member of the population takes that member's result.
Rolling candidates through the FMU is not an option: one co-simulated frame
costs about 0.4 ms, some 2 s per decision.

Plant parameters
----------------
:class:`VehicleModel` is built from the plant's own parameters:
:meth:`VehicleModel.from_parameters` takes them by the reference plant's
names (an FMU's parameter values, e.g. ``Plant.parameters()``), and the
default, :meth:`VehicleModel.reference`, reads the reference plant's
definition (:class:`plant_models.reference.ReferencePlantParams`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.planner import (
    BoundEvaluator,
    CandidateEvaluator,
    Evaluation,
    GAPlanner,
    PlannerConfig,
    PlannerInputs,
    _xy,
    register_evaluator,
)
from gaavoid_cosim.controllers.reference import ReferenceConfig, reference_weights
from gaavoid_cosim.controllers.speed import SpeedConfig, pack_speed_config
from gaavoid_cosim.controllers.steering import SteeringConfig, pack_steering_config
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.signals import Bounds, ObstacleSet
from gaavoid_cosim.world.runtime import fold_motion

__all__ = [
    "OUTPUTS",
    "PLANT_PARAMETERS",
    "LoopModel",
    "LoopState",
    "RolloutConfig",
    "RolloutEvaluator",
    "RolloutProblem",
    "RolloutResult",
    "SAFETY_TERMS",
    "YAW_PARAMETERS",
    "VehicleModel",
    "SLOW_PLANT_ACCEL",
    "SLOW_PLANT_FRAMES",
    "default_brake_torque",
    "for_plant",
    "predict_obstacles",
    "reference_coefficients",
    "rollout",
    "sequence_coefficients",
    "snapshot",
]

#: Readings of the safety term ``S`` on the predicted path (:attr:`RolloutConfig.safety`).
SAFETY_TERMS = ("rate", "cosine")

#: Parameters of the reference plant the rollout's model is built from (FMU names).
PLANT_PARAMETERS = ("m", "r_w", "J_w", "c_rr", "g", "b_v", "w_max", "tau_steer")

#: Forms of the steering servo (:attr:`VehicleModel.servo`).
SERVOS = ("tanh", "lag")

#: Where the drive line's speed is measured (:attr:`VehicleModel.speed_point`).
SPEED_POINTS = ("centre", "rear_axle")

#: A differential plant's yaw model (:class:`VehicleModel`), read when all are given.
YAW_PARAMETERS = ("yaw_gain", "yaw_decay", "yaw_friction", "yaw_brake")


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class VehicleModel:
    """The planner's model of the reference plant (SI units).

    Build it from the plant: :meth:`from_parameters` (the FMU's parameter
    values) or :meth:`reference` (the reference plant's definition).

    Parameters
    ----------
    m_eff : float
        Effective mass ``m + 4 J_w / r_w^2``, kg.
    r_w : float
        Wheel radius, m.
    b_v : float
        Viscous loss, N.s/m, ``> 0``.
    rolling_force : float
        Rolling resistance ``c_rr m g``, N.
    w_max : float
        Steering rate limit, rad/s.
    tau_steer : float
        Steering servo time constant near the command, s (a ``differential``
        plant: of its heading loop, which the fallback without a yaw model
        predicts with).
    yaw_gain : float, optional
        ``differential``: yaw acceleration per N.m of torque difference per
        wheel, rad/s^2 per N.m, ``> 0`` (``B`` of
        ``dw/dt = B turn - A w - (C + K brake) sgn(w)``).
    yaw_decay : float, optional
        ``A``, 1/s, ``> 0``: viscous yaw loss over yaw inertia.
    yaw_friction : float, optional
        ``C``, rad/s^2, ``>= 0``: Coulomb yaw loss (scrubbing) over yaw inertia.
    yaw_brake : float, optional
        ``K``, rad/s^2 per N.m of brake per wheel, ``>= 0``: how much the
        brakes resist a turn.
    yaw_smooth : float
        ``w_s``, rad/s, ``>= 0``: below ``|w| = w_s`` the Coulomb yaw loss
        grows linearly, ``(C + K brake) clip(w / w_s, -1, 1)`` (a plant's
        smoothed sign of scrubbing); 0 (the default): a sharp sign.
    servo : str
        The steering servo's form: ``"tanh"`` (the reference plant's,
        ``d(delta)/dt = w_max tanh(e / (w_max tau_steer))``) or ``"lag"``
        (a first-order lag clipped at ``servo_rate``,
        ``d(delta)/dt = clip(e / tau_steer, +-servo_rate)``).
    servo_rate : float
        ``"lag"``: its rate clip, rad/s, ``> 0``; ``inf`` (the default): none.
    speed_point : str
        ``front_steer``: the point whose speed the drive line moves by the
        equation above, ``"centre"`` (the body centre) or ``"rear_axle"``
        (the rear axle, which moves along the heading at ``v cos(beta)``:
        the centre is then ``1 / cos(beta)`` faster in a turn).

    The four yaw fields are given together or not at all.  With them the
    rollout predicts a ``differential`` plant as a unicycle; without them
    (the default) as an all-wheel-steer robot whose servo is the heading loop.
    """

    m_eff: float
    r_w: float
    b_v: float
    rolling_force: float
    w_max: float
    tau_steer: float
    yaw_gain: float | None = None
    yaw_decay: float | None = None
    yaw_friction: float | None = None
    yaw_brake: float | None = None
    yaw_smooth: float = 0.0
    servo: str = "tanh"
    servo_rate: float = math.inf
    speed_point: str = "centre"

    def __post_init__(self) -> None:
        ws = self.yaw_smooth
        if isinstance(ws, bool) or not isinstance(ws, int | float) or not 0.0 <= ws < math.inf:
            raise ValueError(f"VehicleModel.yaw_smooth must be finite and >= 0 rad/s, got {ws!r}")
        if self.servo not in SERVOS:
            raise ValueError(f"VehicleModel.servo must be one of {SERVOS}, got {self.servo!r}")
        if not (self.servo_rate > 0.0):  # inf allowed: no clip
            raise ValueError(f"VehicleModel.servo_rate must be > 0 rad/s, got {self.servo_rate!r}")
        if self.speed_point not in SPEED_POINTS:
            raise ValueError(
                f"VehicleModel.speed_point must be one of {SPEED_POINTS}, got {self.speed_point!r}"
            )
        for name in ("m_eff", "r_w", "b_v", "w_max", "tau_steer"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"VehicleModel.{name} must be finite and > 0, got {val!r}")
        if not (math.isfinite(self.rolling_force) and self.rolling_force >= 0.0):
            raise ValueError(
                f"VehicleModel.rolling_force must be finite and >= 0, got {self.rolling_force!r}"
            )
        given = [name for name in YAW_PARAMETERS if getattr(self, name) is not None]
        if given and len(given) != len(YAW_PARAMETERS):
            missing = [name for name in YAW_PARAMETERS if name not in given]
            raise ValueError(
                f"VehicleModel: the yaw model needs all of {list(YAW_PARAMETERS)}; "
                f"{given} given, {missing} missing"
            )
        for name in given:
            val = getattr(self, name)
            strict = name in ("yaw_gain", "yaw_decay")
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"VehicleModel.{name} must be a number, got {val!r}")
            if not (math.isfinite(val) and (val > 0.0 if strict else val >= 0.0)):
                bound = "> 0" if strict else ">= 0"
                raise ValueError(f"VehicleModel.{name} must be finite and {bound}, got {val!r}")

    @property
    def has_yaw(self) -> bool:
        """Whether it carries a differential plant's yaw model (:data:`YAW_PARAMETERS`)."""
        return self.yaw_gain is not None

    @classmethod
    def from_parameters(cls, parameters: Mapping[str, float]) -> VehicleModel:
        """The model of a plant with the reference plant's parameters.

        Parameters
        ----------
        parameters : mapping of str to float
            At least :data:`PLANT_PARAMETERS`: ``m`` (kg), ``r_w`` (m), ``J_w``
            (kg.m^2), ``c_rr``, ``g`` (m/s^2), ``b_v`` (N.s/m), ``w_max``
            (rad/s), ``tau_steer`` (s); e.g. an FMU's parameter values.  When
            all of :data:`YAW_PARAMETERS` are there too, the yaw model (and
            ``yaw_smooth`` when given).

        Raises
        ------
        ValueError
            Naming the missing parameters, or a value out of range.
        """
        missing = [name for name in PLANT_PARAMETERS if name not in parameters]
        if missing:
            raise ValueError(
                f"VehicleModel.from_parameters: the plant lacks the parameters {missing} "
                f"(the rollout's model needs {list(PLANT_PARAMETERS)})"
            )
        p = {name: float(parameters[name]) for name in PLANT_PARAMETERS}
        if not p["r_w"] > 0.0:
            raise ValueError(f"VehicleModel.from_parameters: r_w must be > 0, got {p['r_w']!r}")
        model = cls(
            m_eff=p["m"] + 4.0 * p["J_w"] / p["r_w"] ** 2,
            r_w=p["r_w"],
            b_v=p["b_v"],
            rolling_force=p["c_rr"] * p["m"] * p["g"],
            w_max=p["w_max"],
            tau_steer=p["tau_steer"],
        )
        if not all(name in parameters for name in YAW_PARAMETERS):
            return model
        return replace(
            model,
            yaw_gain=float(parameters["yaw_gain"]),
            yaw_decay=float(parameters["yaw_decay"]),
            yaw_friction=float(parameters["yaw_friction"]),
            yaw_brake=float(parameters["yaw_brake"]),
            yaw_smooth=float(parameters.get("yaw_smooth", 0.0)),
        )

    @classmethod
    def reference(cls) -> VehicleModel:
        """The model of the reference plant, from its definition (``ReferencePlantParams``)."""
        return _reference_vehicle()


@functools.cache
def _reference_vehicle() -> VehicleModel:
    from dataclasses import asdict

    from plant_models.reference import ReferencePlantParams

    return VehicleModel.from_parameters(asdict(ReferencePlantParams()))


def default_brake_torque(speed: SpeedConfig) -> float:
    """The emergency brake per wheel, N.m: the speed controller's brake limit (10 when infinite)."""
    bt = speed.brake_torque_max
    return bt if math.isfinite(bt) else 10.0


@dataclass(frozen=True)
class LoopModel:
    """What lies between the planner and the plant, as the rollout repeats it.

    Parameters
    ----------
    reference : ReferenceConfig
    speed : SpeedConfig
        Its ``sample_time`` is the frame period ``h``.
    steering : SteeringConfig
    vehicle : VehicleModel, optional
        Default :meth:`VehicleModel.reference`.
    brake_torque : float, optional
        Emergency brake per wheel, N.m; default :func:`default_brake_torque`.
    kinematics : Kinematics
        The plant's kinematic class (:mod:`gaavoid_cosim.core.kinematics`),
        which the steering law and the predicted motion follow; default the
        paper's robot (``all_wheel_steer``).
    """

    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    vehicle: VehicleModel = field(default_factory=VehicleModel.reference)
    brake_torque: float | None = None
    kinematics: Kinematics = field(default_factory=Kinematics)

    def __post_init__(self) -> None:
        if not isinstance(self.kinematics, Kinematics):
            raise ValueError(f"LoopModel.kinematics must be a Kinematics, got {self.kinematics!r}")
        bt = default_brake_torque(self.speed) if self.brake_torque is None else self.brake_torque
        if not (math.isfinite(bt) and bt > 0.0):
            raise ValueError(f"LoopModel.brake_torque must be finite and > 0 N.m, got {bt!r}")
        object.__setattr__(self, "brake_torque", float(bt))

    @property
    def frame_period(self) -> float:
        """``h``, s."""
        return self.speed.sample_time


@dataclass(frozen=True)
class RolloutConfig:
    """Settings of the ``"rollout"`` mode (see the module docstring).

    Parameters
    ----------
    horizon : int
        Frames predicted through the closed loop, ``>= 1`` (30 = 1 s at 30 Hz).
    tail : int
        Frames after the horizon over which the robot is assumed to go on
        straight at its final speed, judged every ``tail_step`` frames,
        ``>= 0``: a path that ends where an obstacle will soon arrive (a
        robot waiting in front of it) is not feasible.
    tail_step : int
        Frames between two judgements of the tail, ``>= 1``.
    margin : float
        Clearance kept to every obstacle at rest, m, ``>= 0``.
    margin_per_speed : float
        Extra clearance per unit of predicted speed, m per m/s (= s), ``>= 0``.
    wall_margin : float
        Clearance kept to the walls, m, ``>= 0``.
    margin_shrink : float
        A margin never asks more than the clearance the robot has now less
        this, m, ``>= 0``: inside a margin, a path that does not come closer
        is still feasible.
    slack_cap : float
        Slack (clearance beyond the margin) at which the clearance term is
        satisfied; also the distance beyond which pairs are not examined, m, ``> 0``.
    clearance_weight : float
        Weight ``w_c`` of the clearance term, ``>= 0``.
    goal_margin : float
        A predicted path counts as arrived (and stops being judged) only once
        its centre is this far inside the goal box, m, ``>= 0``: a path the
        model sees just entering the box may, driven, pass just beside it.
    resume_after : int
        Command sequences: when ``> 0``, every candidate is also judged as
        the plan "hold it for ``resume_after`` frames, then head for the
        goal at ``v_max``" and counts by the better of its two plans (the
        planner still outputs the candidate; it plans again next frame).
        0: candidates are held over the whole horizon.  ``< horizon``.
        Default 10 frames (1/3 s), chosen by measurement (``docs/planner.md``).
    safety : {"rate", "cosine"}
        How the predicted path enters the safety term ``S``: ``"rate"``
        (default) its displacement along the unit repulsion per second of
        judged path, over ``v_max`` (a rate like ``G``: 1 for moving straight
        away from the obstacles at ``v_max``, 0 for standing, small for a slow
        motion); ``"cosine"`` the cosine between the displacement and the
        repulsion (any motion against the repulsion scores -1, however slow,
        so a plant that accelerates slowly stood still whenever obstacles lay
        ahead: ``fmu/README.md``, section 7.7).
    """

    horizon: int = 30
    tail: int = 30
    tail_step: int = 3
    margin: float = 0.05
    margin_per_speed: float = 0.05
    wall_margin: float = 0.02
    margin_shrink: float = 0.005
    slack_cap: float = 1.0
    clearance_weight: float = 0.0
    goal_margin: float = 0.0
    resume_after: int = 10
    safety: str = "rate"

    def __post_init__(self) -> None:
        h = self.horizon
        if isinstance(h, bool) or not isinstance(h, int) or h < 1:
            raise ValueError(f"RolloutConfig.horizon must be an integer >= 1, got {h!r}")
        t = self.tail
        if isinstance(t, bool) or not isinstance(t, int) or t < 0:
            raise ValueError(f"RolloutConfig.tail must be an integer >= 0, got {t!r}")
        t = self.tail_step
        if isinstance(t, bool) or not isinstance(t, int) or t < 1:
            raise ValueError(f"RolloutConfig.tail_step must be an integer >= 1, got {t!r}")
        for name in (
            "margin",
            "margin_per_speed",
            "wall_margin",
            "margin_shrink",
            "clearance_weight",
            "goal_margin",
        ):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"RolloutConfig.{name} must be finite and >= 0, got {val!r}")
        if not (math.isfinite(self.slack_cap) and self.slack_cap > 0.0):
            raise ValueError(
                f"RolloutConfig.slack_cap must be finite and > 0, got {self.slack_cap!r}"
            )
        r = self.resume_after
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r < self.horizon:
            raise ValueError(
                f"RolloutConfig.resume_after must be an integer in [0, horizon), got {r!r}"
            )
        if self.safety not in SAFETY_TERMS:
            raise ValueError(
                f"RolloutConfig.safety must be one of {', '.join(SAFETY_TERMS)}, "
                f"got {self.safety!r}"
            )


#: Full-drive acceleration below which the rollout judges a longer path, m/s^2
#: (:func:`for_plant`; the reference plant reaches 5, the 300 kg ``heavy_awd`` 0.65).
SLOW_PLANT_ACCEL = 1.0

#: Horizon and tail, frames each, of a plant slower than :data:`SLOW_PLANT_ACCEL` (1.5 s + 1.5 s).
SLOW_PLANT_FRAMES = 45


def for_plant(settings: RolloutConfig, drive_accel: float) -> RolloutConfig:
    """``settings`` with the judged path of a plant that accelerates slowly.

    The default path (1 s through the loop and a 1 s tail) is short for a
    plant that needs seconds to get out of an obstacle's way: it commits to
    paths that turn hopeless just beyond them.  A plant whose full drive
    accelerates it by less than :data:`SLOW_PLANT_ACCEL` (m/s^2) is judged
    over :data:`SLOW_PLANT_FRAMES` frames of horizon and as many of tail.
    Settings whose horizon or tail differ from :class:`RolloutConfig`'s
    defaults (set by the caller) are kept.  Measured on ``heavy_awd`` only
    (``fmu/README.md``, §7.7): the one slow plant of the corpus.

    Parameters
    ----------
    settings : RolloutConfig
    drive_accel : float
        Acceleration at the full drive torque from rest, losses ignored, m/s^2
        (``inf`` allowed).

    Returns
    -------
    RolloutConfig
        ``settings`` itself when nothing changes.
    """
    default = RolloutConfig()
    if (settings.horizon, settings.tail) != (default.horizon, default.tail):
        return settings
    if not drive_accel < SLOW_PLANT_ACCEL:
        return settings
    return replace(settings, horizon=SLOW_PLANT_FRAMES, tail=SLOW_PLANT_FRAMES)


# --------------------------------------------------------------------------- loop state
@dataclass(frozen=True)
class LoopState:
    """State of the downstream controllers and the robot at the start of a frame.

    Parameters
    ----------
    ref_buffer : numpy.ndarray, shape (M, 2)
        Past planner outputs, newest first, m/s (rows beyond ``ref_count`` unused).
    ref_count : int
        Samples in the reference filter.
    gains : tuple of float
        ``(kp, ki, kd)`` now.
    integral, deriv, e_prev : float
        PID integral (m), filtered derivative (m/s^2), last error (m/s).
    r_prev : float
        Last set point ``|v_ref|``, m/s; NaN before the first frame.
    sat_prev : bool
        The last frame was saturated or overridden (no gain step).
    phi_prev : tuple of float
        ``(e, I, d)`` of the last output.
    last_delta_cmd : float
        Last steering command, rad; NaN before the first.
    sensitivity : float
        ``dv/du`` over one frame, (m/s)/(N.m), held over the horizon.
    speed, course, psi : float
        Measured speed (m/s), course (rad) and body yaw (rad).
    delta : float
        Measured steering angle, rad (the ``front_steer`` model starts from it).
    last_reference : tuple of float
        The steering controller's last reference velocity with a direction,
        m/s (NaNs: none), which the brake trigger ``reference_turn`` compares with.
    yaw_rate : float
        ``differential``: the yaw rate the heading law measures this frame
        (the heading change since its last step over one frame), rad/s; the
        unicycle model also starts the plant's yaw rate from it.
    heading_goal : float
        ``differential``: the heading the last step aimed at, rad (NaN:
        none), which a reference without a direction holds.
    """

    ref_buffer: np.ndarray
    ref_count: int
    gains: tuple[float, float, float]
    integral: float
    deriv: float
    e_prev: float
    r_prev: float
    sat_prev: bool
    phi_prev: tuple[float, float, float]
    last_delta_cmd: float
    sensitivity: float
    speed: float
    course: float
    psi: float
    delta: float = 0.0
    last_reference: tuple[float, float] = (math.nan, math.nan)
    yaw_rate: float = 0.0
    heading_goal: float = math.nan

    @classmethod
    def at_rest(
        cls,
        loop: LoopModel,
        speed: float = 0.0,
        course: float = 0.0,
        psi: float = 0.0,
        delta: float | None = None,
    ) -> LoopState:
        """Freshly reset controllers with the robot at ``speed`` (m/s) along ``course`` (rad).

        ``delta`` (rad): the steering angle; default what the loop's
        kinematics needs for ``course`` at yaw ``psi`` (``course - psi`` for
        all-wheel steering).
        """
        if delta is None:
            kin = loop.kinematics
            delta = 0.0
            if kin.kind == "front_steer":
                slip = (course - psi + math.pi) % (2.0 * math.pi) - math.pi
                delta = kin.limit(kin.steering_for_slip(min(max(slip, -1.5), 1.5)))
        c = loop.speed
        return cls(
            ref_buffer=np.zeros((loop.reference.period, 2)),
            ref_count=0,
            gains=(c.kp, c.ki, c.kd),
            integral=0.0,
            deriv=0.0,
            e_prev=0.0,
            r_prev=math.nan,
            sat_prev=True,
            phi_prev=(0.0, 0.0, 0.0),
            last_delta_cmd=math.nan,
            sensitivity=_nominal_sensitivity(loop),
            speed=float(speed),
            course=float(course),
            psi=float(psi),
            delta=float(delta),
        )

    def pid_vector(self) -> np.ndarray:
        """The PID state as the compiled code reads it (``kernels.PS_*``)."""
        out = np.empty(K.PS_COUNT)
        out[K.PS_KP : K.PS_KP + 3] = self.gains
        out[K.PS_I] = self.integral
        out[K.PS_D] = self.deriv
        out[K.PS_E] = self.e_prev
        out[K.PS_R] = self.r_prev
        out[K.PS_SAT] = float(self.sat_prev)
        out[K.PS_PHI : K.PS_PHI + 3] = self.phi_prev
        out[K.PS_DI] = 0.0
        return out


def _nominal_sensitivity(loop: LoopModel) -> float:
    """Zero-order-hold ``dv/du`` over one frame of the linear speed model, (m/s)/(N.m)."""
    veh, h = loop.vehicle, loop.frame_period
    a = veh.b_v / veh.m_eff
    return -math.expm1(-a * h) / (a * veh.r_w * veh.m_eff)


def snapshot(reference, speed, steering, state, sensitivity: float | None) -> LoopState:
    """Copy the controllers' state at the start of a frame (before their step).

    Parameters
    ----------
    reference : ReferenceFilter
    speed : SpeedController
    steering : SteeringController
    state : RobotState
        Measured state of this frame.
    sensitivity : float or None
        The plant sensitivity handed to the speed controller this frame.

    Notes
    -----
    The rollout must start from the exact state the controllers will step
    from: the reference window, the PID's internal state and the last
    steering command.
    """
    held = steering.last_delta_cmd
    pid = speed.loop_state
    last_ref = getattr(steering, "last_reference", (math.nan, math.nan))
    # differential: the rate the heading law will measure (frames are one sample time apart)
    heading = getattr(steering, "last_heading", None)
    rate = 0.0
    if heading is not None:
        turned = (float(state.psi) - heading[1] + math.pi) % (2.0 * math.pi) - math.pi
        rate = turned / speed.config.sample_time
    goal = getattr(steering, "heading_goal", None)
    return LoopState(
        ref_buffer=reference.history,
        ref_count=reference.count,
        gains=speed.gains,
        integral=pid["integral"],
        deriv=pid["deriv"],
        e_prev=pid["e_prev"],
        r_prev=pid["r_prev"],
        sat_prev=pid["sat_prev"],
        phi_prev=pid["phi_prev"],
        last_delta_cmd=math.nan if held is None else float(held),
        sensitivity=float(sensitivity) if sensitivity is not None else math.nan,
        speed=float(state.v),
        course=float(state.course),
        psi=float(state.psi),
        delta=float(state.delta),
        last_reference=(float(last_ref[0]), float(last_ref[1])),
        yaw_rate=rate,
        heading_goal=math.nan if goal is None else float(goal),
    )


# --------------------------------------------------------------------------- problem
#: Columns of the per-candidate result.
OUTPUTS = (
    "first_violation",  # first frame (1..N) below a margin; N + 1: none
    "first_contact",  # first frame (1..N) in contact (signed distance <= 0); N + 1: none
    "contact_frames",  # frames in contact
    "min_slack",  # smallest clearance beyond the margin, m, capped at slack_cap
    "reached",  # frame (1..N) the goal box was entered; N + 1: not
    "x_end",  # centre at the last judged frame, m
    "y_end",
    "v_end",  # speed there, m/s
    "frames_used",  # judged frames
    "fitness",  # feasible: alpha S + beta G + gamma C + clearance term; else graded (module doc)
)
_O = {name: i for i, name in enumerate(OUTPUTS)}

#: Base of the graded fitness of infeasible candidates (far below any feasible value).
INFEASIBLE = K.INFEASIBLE


@dataclass(frozen=True)
class RolloutResult:
    """Per-candidate rollout outcome, columns :data:`OUTPUTS`.

    Parameters
    ----------
    table : numpy.ndarray, shape (K, len(OUTPUTS))
    trajectory : numpy.ndarray, shape (K, N, 4), optional
        ``x, y, v, course`` at frames 1..N (NaN after a candidate stopped).
    """

    table: np.ndarray
    trajectory: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.table[:, _O[name]]


def predict_obstacles(obstacles: ObstacleSet, bounds: Bounds, h: float, frames: int) -> np.ndarray:
    """Obstacle centres at ``t = h, 2h, .., frames h``, bouncing off the walls as the world does.

    Parameters
    ----------
    obstacles : ObstacleSet
        Positions (m), velocities (m/s) and radii (m) now.
    bounds : Bounds
        The plane, m.
    h : float
        Frame period, s.
    frames : int
        Number of future frames.

    Returns
    -------
    numpy.ndarray, shape (frames, N, 2)
        Predicted centres, m (:func:`gaavoid_cosim.world.runtime.fold_motion`).
    """
    n = len(obstacles)
    if n == 0:
        return np.zeros((frames, 0, 2))
    r = obstacles.radii[:, None]
    lo = np.array([bounds.xmin, bounds.ymin]) + r
    hi = np.array([bounds.xmax, bounds.ymax]) - r
    times = h * np.arange(1, frames + 1)
    return fold_motion(obstacles.positions, obstacles.velocities, lo, hi, times)[0]


def reference_coefficients(
    period: int, count: int, frames: int, profile: str = "linear"
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 12 over the horizon when the planner repeats one candidate ``c``.

    ``v_ref,j = A[j] c + Bm[j] @ buffer`` for frame ``j = 0 .. frames-1``, where
    ``buffer`` holds the filter's past samples, newest first, ``count`` of them;
    ``profile`` is the filter's weight profile (:func:`reference_weights`).

    Returns
    -------
    A : numpy.ndarray, shape (frames,)
    Bm : numpy.ndarray, shape (frames, period)
    """
    w = reference_weights(period, profile)
    a = np.empty(frames)
    bm = np.zeros((frames, period))
    for j in range(frames):
        n_new = j + 1
        cnt = min(count + n_new, period)
        total = w[:cnt].sum()
        a[j] = w[: min(n_new, cnt)].sum() / total
        for i in range(n_new, cnt):
            bm[j, i - n_new] = w[i] / total
    return a, bm


def sequence_coefficients(
    period: int, count: int, frames: int, switch: int, profile: str = "linear"
) -> np.ndarray:
    """Eq. 12 weight of a plan's second segment, which starts at frame ``switch``.

    With the plan's command ``c`` before frame ``switch`` and ``c_2`` from it
    on, ``v_ref,j = (A[j] - S[j]) c + S[j] c_2 + Bm[j] @ buffer``
    (:func:`reference_coefficients` for ``A`` and ``Bm``).

    Returns
    -------
    S : numpy.ndarray, shape (frames,)
        0 before ``switch``.
    """
    w = reference_weights(period, profile)
    out = np.zeros(frames)
    for j in range(switch, frames):
        cnt = min(count + j + 1, period)
        out[j] = w[: min(j - switch + 1, cnt)].sum() / w[:cnt].sum()
    return out


def _static_params(loop: LoopModel, settings: RolloutConfig, planner: PlannerConfig) -> np.ndarray:
    """The entries of the packed problem fixed by the configuration (the rest NaN)."""
    veh = loop.vehicle
    p = np.full(K.RP_COUNT, np.nan)
    p[K.RP_H] = loop.frame_period
    p[K.RP_MEFF] = veh.m_eff
    p[K.RP_RW] = veh.r_w
    p[K.RP_BV] = veh.b_v
    p[K.RP_FROLL] = veh.rolling_force
    p[K.RP_WMAX] = veh.w_max
    p[K.RP_TAU] = veh.tau_steer
    p[K.RP_REAR] = float(veh.speed_point == "rear_axle")
    p[K.RP_LAG] = float(veh.servo == "lag")
    p[K.RP_SRATE] = veh.servo_rate
    if veh.has_yaw and loop.kinematics.kind == "differential":
        p[K.RP_YB], p[K.RP_YA] = veh.yaw_gain, veh.yaw_decay
        p[K.RP_YC], p[K.RP_YK] = veh.yaw_friction, veh.yaw_brake
        p[K.RP_YS] = veh.yaw_smooth
    p[K.RP_M0] = settings.margin
    p[K.RP_KV] = settings.margin_per_speed
    p[K.RP_CAP] = settings.slack_cap
    assert loop.brake_torque is not None  # set by LoopModel.__post_init__
    p[K.RP_BRAKE] = loop.brake_torque
    p[K.RP_TAIL] = float(settings.tail)
    p[K.RP_TSTEP] = float(settings.tail_step)
    p[K.RP_ALPHA], p[K.RP_BETA], p[K.RP_GAMMA] = planner.weights
    p[K.RP_VMAX] = planner.v_max
    p[K.RP_WC] = settings.clearance_weight
    p[K.RP_SAFE] = float(settings.safety == "rate")
    return p


@dataclass(frozen=True)
class RolloutProblem:
    """Everything one decision's rollouts need, packed for the compiled code.

    Build it with :meth:`build`.

    Parameters
    ----------
    params : numpy.ndarray, shape (kernels.RP_COUNT,)
        Robot, plant model, goal, walls, margins and fitness weights.
    pid : numpy.ndarray, shape (kernels.PS_COUNT,)
        The speed PID's state now.
    speed_params, steer_params : numpy.ndarray
        Packed speed and steering configurations.
    ref_a : numpy.ndarray, shape (N,)
    ref_b : numpy.ndarray, shape (N, 2)
        Eq. 12 over the horizon: ``v_ref,j = ref_a[j] c + ref_b[j]``, m/s.
    ref_s : numpy.ndarray, shape (N,) or (0,)
        :func:`sequence_coefficients` when candidates are also judged as
        command sequences (``RolloutConfig.resume_after``); empty: not.
    obstacle_positions : numpy.ndarray, shape (N + tail, n, 2)
        Predicted centres at frames 1.., m.
    obstacle_table : numpy.ndarray, shape (n, 2)
        Per obstacle: radius (m) and the largest margin it may ask (m): the
        footprint's clearance to it now less ``margin_shrink``, at least 0.
    """

    params: np.ndarray
    pid: np.ndarray
    speed_params: np.ndarray
    steer_params: np.ndarray
    ref_a: np.ndarray
    ref_b: np.ndarray
    ref_s: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_table: np.ndarray

    def kernel_arrays(self, sequence: bool = True) -> tuple[np.ndarray, ...]:
        """The arrays in the order the compiled rollouts take them.

        ``(ref_a, ref_b, ref_s, params, speed_params, steer_params, pid,
        obstacle_positions, obstacle_table)``; ``sequence=False`` passes no
        command sequence in place of ``ref_s``.
        """
        return (
            self.ref_a,
            self.ref_b,
            self.ref_s if sequence else _NO_SEQ,
            self.params,
            self.speed_params,
            self.steer_params,
            self.pid,
            self.obstacle_positions,
            self.obstacle_table,
        )

    @property
    def obstacle_radii(self) -> np.ndarray:
        """Radii, m, shape (n,)."""
        return self.obstacle_table[:, 0]

    @property
    def horizon(self) -> int:
        """Frames ``N`` predicted through the closed loop."""
        return len(self.ref_a)

    @property
    def frames(self) -> int:
        """Judged frames, horizon plus tail: a result frame index above this means none."""
        return self.horizon + int(self.params[K.RP_TAIL])

    @classmethod
    def build(
        cls,
        loop: LoopModel,
        settings: RolloutConfig,
        state: LoopState,
        position: np.ndarray,
        goal_center: np.ndarray,
        goal_half: np.ndarray,
        obstacles: ObstacleSet,
        bounds: Bounds,
        half_extents: np.ndarray,
        coefficients: tuple[np.ndarray, np.ndarray] | None = None,
        static: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        previous: np.ndarray | None = None,
        planner: PlannerConfig | None = None,
        sequence: np.ndarray | None = None,
    ) -> RolloutProblem:
        """Pack one decision.

        Parameters
        ----------
        loop, settings : LoopModel, RolloutConfig
        state : LoopState
            Controllers and robot at the start of the frame.
        position : numpy.ndarray, shape (2,)
            Robot centre, m.
        goal_center, goal_half : numpy.ndarray, shape (2,)
            Goal box centre and half sizes, m (zero half sizes: a point).
        obstacles : ObstacleSet
            Perceived obstacles now.
        bounds : Bounds
            Walls, m.
        half_extents : numpy.ndarray, shape (2,)
            Footprint half length (along ``psi``) and half width, m.
        coefficients : tuple, optional
            :func:`reference_coefficients` for ``state.ref_count`` (computed when None).
        static : tuple of numpy.ndarray, optional
            The configuration's packed problem, speed and steering vectors
            (:meth:`RolloutEvaluator.static`; computed when None).
        previous : numpy.ndarray, shape (2,), optional
            The planner's previous output, m/s, for the fitness term ``C``
            (None: undefined).  The repulsion Eq. 1 of ``S`` comes from ``obstacles``.
        planner : PlannerConfig, optional
            Weights and ``v_max`` of the fitness when ``static`` is None.
        sequence : numpy.ndarray, optional
            :func:`sequence_coefficients` for ``state.ref_count`` (computed
            when None and ``settings.resume_after > 0``).
        """
        n_h = settings.horizon
        if coefficients is None:
            coefficients = reference_coefficients(
                loop.reference.period, state.ref_count, n_h, loop.reference.profile
            )
        a, bm = coefficients
        if sequence is None:
            sequence = (
                sequence_coefficients(
                    loop.reference.period,
                    state.ref_count,
                    n_h,
                    settings.resume_after,
                    loop.reference.profile,
                )
                if settings.resume_after > 0
                else np.zeros(0)
            )
        if static is None:
            planner = planner if planner is not None else PlannerConfig()
            static = (
                _static_params(loop, settings, planner),
                pack_speed_config(loop.speed),
                pack_steering_config(loop.steering, loop.kinematics),
            )
        sens = state.sensitivity
        if not math.isfinite(sens):
            sens = _nominal_sensitivity(loop)
        prev = previous if previous is not None else (0.0, 0.0)
        raw = np.array(
            [
                float(position[0]),
                float(position[1]),
                float(state.speed),
                state.course,
                state.psi,
                state.last_delta_cmd,
                sens,
                float(goal_center[0]),
                float(goal_center[1]),
                max(float(goal_half[0]) - settings.goal_margin, 0.0),
                max(float(goal_half[1]) - settings.goal_margin, 0.0),
                bounds.xmin,
                bounds.xmax,
                bounds.ymin,
                bounds.ymax,
                float(half_extents[0]),
                float(half_extents[1]),
                float(prev[0]),
                float(prev[1]),
                float(previous is not None),
                settings.margin_shrink,
                settings.wall_margin,
                float(state.last_reference[0]),
                float(state.last_reference[1]),
                float(state.delta),
                float(state.yaw_rate),
                float(state.heading_goal),
            ]
        )
        obs_pos = np.ascontiguousarray(obstacles.positions, dtype=np.float64)
        p, table = K.rollout_pack(
            static[0], raw, obs_pos, np.ascontiguousarray(obstacles.radii, dtype=np.float64)
        )
        ref_b = bm @ state.ref_buffer
        frames = n_h + settings.tail
        if len(obstacles):
            opos = predict_obstacles(obstacles, bounds, loop.frame_period, frames)
        else:
            opos = np.zeros((frames, 0, 2))
        return cls(p, state.pid_vector(), static[1], static[2], a, ref_b, sequence, opos, table)

    def run(
        self,
        candidates: np.ndarray,
        brake: bool,
        full: bool,
        out: np.ndarray,
        traj: np.ndarray,
        sequence: bool = False,
    ) -> None:
        """:func:`~gaavoid_cosim.controllers.kernels.rollout_batch` on this problem.

        ``sequence``: roll the candidates out as command sequences (``ref_s``).
        """
        K.rollout_batch(candidates, *self.kernel_arrays(sequence), brake, full, out, traj)


_NO_TRAJ = np.empty((0, 0, 4))
_NO_SEQ = np.empty(0)


def rollout(
    problem: RolloutProblem,
    candidates: np.ndarray,
    *,
    brake: bool = False,
    full: bool = True,
    trajectory: bool = False,
    sequence: bool = False,
) -> RolloutResult:
    """Roll candidates out through the closed loop (see the module docstring).

    Parameters
    ----------
    problem : RolloutProblem
    candidates : numpy.ndarray, shape (K, 2)
        Planner outputs held over the horizon, m/s (ignored when ``brake``).
    brake : bool
        Roll out the emergency brake instead of the candidates.
    full : bool
        Judge the whole horizon; when False a candidate stops at its first
        violation, so its ``first_contact``, ``contact_frames`` and
        ``min_slack`` only cover the frames up to it (``first_violation`` is
        exact either way).
    trajectory : bool
        Also return the predicted ``x, y, v, course`` per frame.
    sequence : bool
        Roll each candidate out as its command sequence (the problem's
        ``ref_s``, which must not be empty) instead of holding it.

    Returns
    -------
    RolloutResult
    """
    if sequence and len(problem.ref_s) == 0:
        raise ValueError("rollout: sequence=True needs a problem built with resume_after > 0")
    cand = np.ascontiguousarray(np.asarray(candidates, dtype=np.float64).reshape(-1, 2))
    out = np.empty((len(cand), len(OUTPUTS)))
    traj = np.full((len(cand), problem.horizon, 4), np.nan) if trajectory else _NO_TRAJ
    problem.run(cand, bool(brake), bool(full), out, traj, bool(sequence))
    return RolloutResult(out, traj if trajectory else None)


# --------------------------------------------------------------------------- evaluator
class RolloutEvaluator(CandidateEvaluator):
    """Judges candidates by their predicted closed-loop trajectory (mode ``"rollout"``).

    Parameters
    ----------
    config : PlannerConfig
        ``weights`` and ``v_max`` are used; the VO settings are not.
    loop : LoopModel, optional
        The controllers and plant between the planner and the world; defaults
        to the default configurations and the reference plant.
    settings : RolloutConfig, optional
        Horizon, margins, clearance term.

    Notes
    -----
    ``PlannerInputs.loop`` should carry a :class:`LoopState` (the stack fills
    it, see :func:`snapshot`); without one the controllers are taken as just
    reset, with the robot moving at the measured velocity.
    ``PlannerInputs.goal_half`` (the goal box) ends the rollout; without it
    the goal is a point.
    """

    needs_loop_state = True

    def __init__(
        self,
        config: PlannerConfig,
        loop: LoopModel | None = None,
        settings: RolloutConfig | None = None,
    ) -> None:
        super().__init__(config)
        self.loop = loop if loop is not None else LoopModel()
        self.settings = settings if settings is not None else RolloutConfig()
        self._coefficients: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._sequences: dict[int, np.ndarray] = {}
        #: Packed problem, speed and steering vectors fixed by the configuration.
        self.static = (
            _static_params(self.loop, self.settings, config),
            pack_speed_config(self.loop.speed),
            pack_steering_config(self.loop.steering, self.loop.kinematics),
        )

    def coefficients(self, count: int, horizon: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cached :func:`reference_coefficients` for ``count`` samples over ``horizon`` frames."""
        n_h = self.settings.horizon if horizon is None else horizon
        co = self._coefficients.get((count, n_h))
        if co is None:
            ref = self.loop.reference
            co = reference_coefficients(ref.period, count, n_h, ref.profile)
            self._coefficients[(count, n_h)] = co
        return co

    def sequence(self, count: int) -> np.ndarray:
        """Cached :func:`sequence_coefficients` for ``count`` samples (empty when not used)."""
        n = self.settings.resume_after
        if n == 0:
            return _NO_SEQ
        co = self._sequences.get(count)
        if co is None:
            period, horizon = self.loop.reference.period, self.settings.horizon
            profile = self.loop.reference.profile
            co = self._sequences[count] = sequence_coefficients(period, count, horizon, n, profile)
        return co

    def bind(self, inputs: PlannerInputs) -> BoundEvaluator:
        return _RolloutBound(self, inputs)


class _RolloutBound(BoundEvaluator):
    """One decision of :class:`RolloutEvaluator`."""

    def __init__(self, ev: RolloutEvaluator, inputs: PlannerInputs) -> None:
        loop = ev.loop
        self._ev = ev
        state = inputs.loop
        if not isinstance(state, LoopState):
            vel = inputs.velocity
            speed = math.hypot(vel[0], vel[1])
            course = math.atan2(vel[1], vel[0]) if speed > 0.0 else 0.0
            # a car without a loop state is taken with its wheels straight
            # (a differential plant moves along its heading)
            psi = course if loop.kinematics.kind in ("front_steer", "differential") else 0.0
            state = LoopState.at_rest(loop, speed=speed, course=course, psi=psi)
        half = inputs.goal_half if inputs.goal_half is not None else np.zeros(2)
        self._state, self._inputs = state, inputs
        self._problem = RolloutProblem.build(
            loop,
            ev.settings,
            state,
            inputs.position,
            inputs.goal,
            half,
            inputs.obstacles,
            inputs.bounds,
            np.array([inputs.half_size, inputs.half_size]),
            ev.coefficients(min(state.ref_count, loop.reference.period)),
            ev.static,
            previous=inputs.previous,
            sequence=ev.sequence(min(state.ref_count, loop.reference.period)),
        )
        self._h = loop.frame_period
        self._total = self._problem.frames

    @property
    def problem(self) -> RolloutProblem:
        """The packed decision."""
        return self._problem

    # ------------------------------------------------------------------ scoring
    def _table(self, candidates: np.ndarray, brake: bool = False, full: bool = False) -> np.ndarray:
        """Per candidate, the result of its better plan (held or sequence; brake: the brake)."""
        prob = self._problem
        if brake or len(prob.ref_s) == 0:
            return rollout(prob, candidates, brake=brake, full=full).table
        cand = np.ascontiguousarray(np.asarray(candidates, dtype=np.float64).reshape(-1, 2))
        out = np.empty((len(cand), len(OUTPUTS)))
        K.rollout_best(cand, *prob.kernel_arrays(), full, out, np.empty_like(out))
        return out

    def evaluate(self, candidates: np.ndarray) -> Evaluation:
        t = self._table(candidates)
        return Evaluation(t[:, _FIT].copy(), t[:, _FV] > self._total)

    def search(
        self, u: np.ndarray, planner: GAPlanner
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        inp, prob = self._inputs, self._problem
        previous = inp.previous
        return K.ga_rollout(
            u,
            planner.packed,
            _xy(inp.position),
            _xy(inp.goal),
            _xy(inp.velocity),
            _xy(previous),
            previous is not None,
            *prob.kernel_arrays(),
        )

    def time_to_collision(self, candidates: np.ndarray) -> np.ndarray:
        fc = self._table(candidates, full=True)[:, _FC]
        return np.where(fc > self._total, np.inf, fc * self._h)

    # ------------------------------------------------------------------ fallback
    def fallback(
        self, population: np.ndarray, fan: np.ndarray
    ) -> tuple[np.ndarray, float, bool, str, float]:
        """Fan, checked emergency brake, or the latest predicted contact (module doc)."""
        n = self._total
        zero = np.zeros((1, 2))
        cand = np.concatenate([population, fan, zero])
        t = self._table(cand[:-1], full=True)
        fan_rows = slice(len(population), len(cand) - 1)
        ok_f = t[fan_rows, _FV] > n
        if ok_f.any():
            fit = np.where(ok_f, t[fan_rows, _FIT], -np.inf)
            j = int(np.argmax(fit))
            return fan[j], float(fit[j]), True, "fan", math.inf
        tb = self._table(zero, brake=True, full=True)
        if tb[0, _FV] > n:
            return np.zeros(2), -np.inf, True, "brake", math.inf
        t = np.concatenate([t, tb])
        fc, nc, ms = t[:, _FC], t[:, _NC], t[:, _MS]
        # lexicographic: latest contact, fewest frames in contact, largest slack; ties: first
        j = int(np.lexsort((-ms, nc, -fc))[0])
        t_c = math.inf if fc[j] > n else float(fc[j]) * self._h
        if j == len(cand) - 1:
            return np.zeros(2), -np.inf, False, "brake", t_c
        return cand[j], -np.inf, False, "longest_ttc", t_c


_FV, _FC, _NC, _MS, _FIT = (
    _O[k] for k in ("first_violation", "first_contact", "contact_frames", "min_slack", "fitness")
)

register_evaluator("rollout", RolloutEvaluator)
