"""Identify a plant's speed dynamics, limits, steering servo and kinematic class by experiment.

The rollout planner predicts with a model of the plant.  For the reference
plant the model's numbers are the FMU's parameters; a foreign plant names its
parameters its own way (or hides them), so its model is *identified*: short
open-loop experiments through the plant interface contract (at most 599
frames: 20 s of simulated time at 30 Hz; run once per plant and process,
and only the parts a plant needs; a 38 kg plant takes about 230 calls, the
300 kg heavy_awd 366, the 50 kg skid steer 209) and least-squares fits.  The
experiments scale with the plant: a torque too small to move a heavy robot
measurably is doubled.

1. **Speed**: one frame of ``h`` with the total drive torque ``T`` and the
   total brake torque ``B`` held is, while the robot rolls forwards,
   ``v' = alpha v + beta T + beta_b B + gamma``.  The continuous model
   ``dv/dt = b (T - B) - a v - c`` (the reference plant's form) follows:
   ``a = -ln(alpha) / h``, ``b = beta a / (1 - alpha)``, ``c = -gamma a / (1 - alpha)``;
   ``1 / b`` is the inertia (wheel radius times effective mass, kg.m), ``a``
   and ``c`` the losses (viscous and rolling, from the coast-down and brake
   phases).  The drive steps through ``4 P``, ``P``, 0 N.m and a brake of
   ``2 P`` N.m in all, with the probe torque ``P`` = :data:`PROBE_TORQUE`
   (1 N.m per wheel) at first; while its first phase gives fewer than
   :data:`MIN_ROWS` frames above :data:`FIT_MIN_SPEED`, ``P`` doubles and the
   experiment starts again from rest, up to the mapping's ``[plant]
   torque_max`` or :data:`PROBE_MAX`.  The first :data:`SETTLE` frames after
   each step are left out (a motor's lag settles).
2. **Torque limit** (unless declared): from rest ``max(2 P, 5)`` N.m per wheel
   is held for :data:`LIMIT_TEST_FRAMES` frames; when the fitted model needs
   less than :data:`SATURATION_SHARE` of that torque to explain the speed, the
   plant saturates at the median torque it shows (:func:`_saturation`).
3. **Kinematic class** (unless declared): a turn at about 0.5 m/s (its
   torques scaled by ``P``); a body that does not yaw steers all wheels, one
   that yaws with side slip is car-like (wheelbase ``L = cos(beta) tan(delta)
   ds / dpsi``, ``l_r / L = tan(beta) / tan(delta)``).
4. **Steering servo**: a 0.4 rad step of ``delta_cmd``, 20 frames, longer (up
   to 80) while the angle has not come within 0.05 rad of the command; the
   largest rate seen is the rate limit ``w_max``, the decay of the error near
   the command the servo's first-order time constant ``tau_steer`` (its lag).
   The servo's form is the one that predicts the step's frames best
   (:attr:`~gaavoid_cosim.controllers.rollout.VehicleModel.servo`): the
   reference plant's ``w_max tanh(e / (w_max tau))``, a first-order lag
   ``e / tau``, or that lag clipped at ``w_max``.
   A ``differential`` plant (declared; it has no steering) takes the same 0.4
   rad step of its heading, :data:`SERVO_FRAMES` frames, under the steering
   controller's differential law (default
   :class:`~gaavoid_cosim.controllers.steering.SteeringConfig`): the heading
   loop's rate and lag, which the fitness's time to go and a model without
   yaw dynamics use; then its **yaw dynamics**, in place: the phases
   :data:`YAW_PHASES` of a torque difference and a brake, fitted as the
   speed is, ``dw/dt = B turn - A w - (C + K brake)`` while the yaw rate is
   positive (from the heading's change per frame), and the yaw rate ``w_s``
   below which the scrubbing grows linearly (:func:`_yaw_smooth`), which the
   rollout's unicycle model predicts with.
5. **Steering limit** (unless declared): where the wheels stop under an 80
   degree command at rest, waited for up to :data:`LIMIT_FRAMES_MAX` frames
   while a slow servo still moves.
6. **Speed point** (``front_steer``): whether the drive line moves the body
   centre or the rear axle (which is slower in a turn by ``cos(beta)``), from
   :data:`SPEED_POINT_FRAMES` frames of drive with the wheels turned
   (:func:`_speed_point`).

Everything is in contract units; :meth:`PlantIdentity.parameters` gives the
reference plant's parameter names (``m``, ``r_w``, ``J_w``, ``c_rr``, ``g``,
``b_v``, ``w_max``, ``tau_steer``) with values that reproduce the identified
dynamics (``r_w = 1`` m, ``J_w = 0``).

The experiments are the same on any machine: what they do is fixed in frames,
and their budgets (:data:`CALL_BUDGET` plant calls, :data:`TIME_BUDGET` s of
simulated time) count calls and simulated time, never wall-clock time.  The
one wall-clock limit of its own, :data:`WALL_GUARD`, is a fault guard: when it
fires the run fails with :class:`IdentificationTimeout`, it never goes on with a
default model.  An isolated plant's step watchdog firing during the experiments
is a plant fault like a crash: the experiments stop, the warning gives the
watchdog's words, and the run that follows meets the hang itself and fails with
its log (a plant that hangs at t = 1 s hangs in the run at t = 1 s too).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from contextlib import AbstractContextManager as ContextManager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.controllers import kernels
from gaavoid_cosim.controllers.rollout import PLANT_PARAMETERS, YAW_PARAMETERS, VehicleModel
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.controllers.stack import StackConfig
from gaavoid_cosim.controllers.steering import SteeringController
from gaavoid_cosim.core import contract
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.loop import PlantFault
from gaavoid_cosim.core.protocols import PlantLike
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.fmi.plant import PlantError

__all__ = [
    "CALL_BUDGET",
    "TIME_BUDGET",
    "WALL_GUARD",
    "IdentificationError",
    "IdentificationTimeout",
    "IdentificationWarning",
    "PlantIdentity",
    "PlantModel",
    "identify_kinematics",
    "identify_plant",
    "plant_model",
    "stack_for_plant",
]

#: Phases of the speed experiment: drive and brake per wheel as multiples of the
#: probe torque (:data:`PROBE_TORQUE` at first, doubled while the robot is too
#: slow to measure), and their frames.
SPEED_PHASES: tuple[tuple[float, float, int], ...] = (
    (1.0, 0.0, 45),  # per wheel drive, per wheel brake (x probe torque), frames
    (0.25, 0.0, 15),
    (0.0, 0.0, 15),
    (0.0, 0.5, 10),
)

#: First probe torque of the speed experiment, N.m per wheel (4 N.m in all).
PROBE_TORQUE = 1.0

#: Largest probe torque when the mapping declares no ``[plant] torque_max``, N.m per wheel.
PROBE_MAX = 16.0

#: Frames of the first phase above :data:`FIT_MIN_SPEED` the speed fit needs; fewer:
#: the probe torque doubles and the experiment starts again.
MIN_ROWS = 10

#: Torque per wheel of the saturation test, at least (the controllers' default cap), N.m.
LIMIT_TEST_TORQUE = 5.0

#: Frames of the saturation test (from rest, one drive torque held).
LIMIT_TEST_FRAMES = 30

#: A plant saturates when a drive torque moves it less than this share of what the fit predicts.
SATURATION_SHARE = 0.9

#: Frames of the servo step at first; doubled (up to :data:`SERVO_FRAMES_MAX`) until it settles.
SERVO_FRAMES, SERVO_FRAMES_MAX = 20, 80

#: Frames the limit experiment may extend to while the wheels still move.
LIMIT_FRAMES_MAX = 135

#: Speeds below this are left out of the speed fit (the smoothed sign of friction), m/s.
FIT_MIN_SPEED = 0.2

#: Frames after each change of torque left out of the speed fit (a drive line's lag settles).
SETTLE = 5

#: Steering step of the servo experiment, rad.
SERVO_STEP = 0.4

#: Steering command of a car's limit experiment (rad, 80 degrees) and its frames.
LIMIT_STEP, LIMIT_FRAMES = 1.4, 45

#: Phases of a ``differential`` plant's yaw experiment (in place): torque difference and
#: brake per wheel as multiples of the yaw probe torque, and their frames.  The yaw rate
#: stays positive throughout (the fit takes the sign of the scrubbing as 1); the last
#: phase brakes against a turn torque, which identifies how much the brakes resist a turn.
YAW_PHASES: tuple[tuple[float, float, int], ...] = (
    (1.0, 0.0, 30),
    (0.25, 0.0, 10),
    (0.0, 0.0, 8),
    (1.0, 0.0, 12),
    (0.5, 0.5, 10),
)

#: Yaw rates below this are left out of the yaw fit (the smoothed sign of scrubbing), rad/s.
YAW_FIT_MIN = 0.2

#: Frames after each change of torque left out of the yaw fit.
YAW_SETTLE = 2

#: Times the yaw probe torque may double (from the speed experiment's probe torque).
YAW_DOUBLINGS = 2

#: Steering command (rad from straight) and frames of a car's speed-point experiment.
SPEED_POINT_STEER, SPEED_POINT_FRAMES = 0.3, 45

#: Start pose ``(x0, y0, course0)`` of the experiments, m and rad (heading +y).
START: tuple[float, float, float] = (5.0, 5.0, math.pi / 2)


class IdentificationError(RuntimeError):
    """The experiment could not identify the plant (the message says what was seen)."""


@dataclass(frozen=True)
class PlantIdentity:
    """What :func:`identify_plant` found (SI units, contract conventions).

    Attributes
    ----------
    a : float
        Speed decay rate, 1/s (``b_v / m_eff`` for the reference plant).
    b : float
        Acceleration per total torque, (m/s^2)/(N.m) (``1 / (r_w m_eff)``).
    c : float
        Constant deceleration while rolling, m/s^2 (rolling resistance).
    brake_ratio : float
        Effect of a total brake torque relative to a total drive torque (-1 for
        the reference plant: a brake torque decelerates as much as the same
        drive torque accelerates).
    w_max : float
        Steering rate limit, rad/s.
    tau_steer : float
        Steering servo time constant near the command, s.
    kinematics : Kinematics
        Declared (passed in) or identified; its ``steer_max`` is the declared
        or identified steering limit (None: none below 80 degrees).
    fit_rms : float
        RMS residual of the speed fit, m/s per frame.
    probe_torque : float
        Drive torque per wheel of the speed experiment's first phase, N.m (the
        probe torque it ended with, after doubling).
    torque_max : float, optional
        Drive torque per wheel where the plant saturates, N.m; None: it did
        not saturate up to ``torque_tested``.
    torque_tested : float
        Drive torque per wheel of the saturation test, N.m (0: not run).
    wheel_radius : float, optional
        The declared wheel radius (``[plant] wheel_radius``), m; with it the
        effective mass and the losses are given in kg and N.
    yaw : tuple of float, optional
        ``differential``: the yaw model ``(yaw_gain, yaw_decay, yaw_friction,
        yaw_brake, yaw_smooth)`` of ``dw/dt = B turn - A w - (C + K brake)
        sgn(w)`` (rad/s^2 per N.m, 1/s, rad/s^2, rad/s^2 per N.m; torques per
        wheel), the sign linear below ``|w| = w_s`` (rad/s);
        :data:`~gaavoid_cosim.controllers.rollout.YAW_PARAMETERS` and
        ``yaw_smooth``; None: not identified.
    yaw_probe : float
        Torque difference per wheel of the yaw experiment's first phase, N.m (0: not run).
    yaw_fit_rms : float
        RMS residual of the yaw fit, rad/s per frame.
    servo : str
        The form of the steering servo that fits the step best
        (:attr:`~gaavoid_cosim.controllers.rollout.VehicleModel.servo`):
        ``"tanh"`` or ``"lag"``.
    servo_rate : float
        ``"lag"``: its rate clip, rad/s (``inf``: none seen).
    speed_point : str
        ``front_steer``: the point whose speed the drive line moves, ``"centre"``
        or ``"rear_axle"``
        (:attr:`~gaavoid_cosim.controllers.rollout.VehicleModel.speed_point`).
    """

    a: float
    b: float
    c: float
    brake_ratio: float
    w_max: float
    tau_steer: float
    kinematics: Kinematics = field(default_factory=Kinematics)
    fit_rms: float = 0.0
    probe_torque: float = PROBE_TORQUE
    torque_max: float | None = None
    torque_tested: float = 0.0
    wheel_radius: float | None = None
    yaw: tuple[float, float, float, float, float] | None = None
    yaw_probe: float = 0.0
    yaw_fit_rms: float = 0.0
    servo: str = "tanh"
    servo_rate: float = math.inf
    speed_point: str = "centre"

    def vehicle(self) -> VehicleModel:
        """The rollout's model of these dynamics (:meth:`parameters` and the servo's form)."""
        return replace(
            VehicleModel.from_parameters(self.parameters()),
            servo=self.servo,
            servo_rate=self.servo_rate,
            speed_point=self.speed_point,
        )

    def parameters(self) -> dict[str, float]:
        """The reference plant's parameter names with values giving these dynamics.

        ``r_w = 1`` m and ``J_w = 0`` make ``m`` the effective mass ``1 / b``;
        ``b_v = a / b``; ``c_rr = c / g``; a ``differential`` plant's yaw
        model under :data:`~gaavoid_cosim.controllers.rollout.YAW_PARAMETERS`.
        """
        g = 9.81
        yaw = (
            {}
            if self.yaw is None
            else dict(zip((*YAW_PARAMETERS, "yaw_smooth"), self.yaw, strict=True))
        )
        return {
            "m": 1.0 / self.b,
            "r_w": 1.0,
            "J_w": 0.0,
            "c_rr": max(self.c, 0.0) / g,
            "g": g,
            "b_v": max(self.a, 1e-9) / self.b,
            "w_max": self.w_max,
            "tau_steer": self.tau_steer,
            **yaw,
        }

    def physical(self) -> dict[str, float | None]:
        """Inertia and losses in physical units.

        ``r_m_eff = 1 / b`` (kg.m: wheel radius times effective mass) needs no
        radius; with :attr:`wheel_radius` also ``m_eff = 1 / (b r)`` (kg), the
        viscous loss ``b_v = a m_eff`` (N.s/m) and the rolling resistance
        ``c m_eff`` (N); without it those are None.
        """
        r = self.wheel_radius
        m_eff = None if r is None else 1.0 / (self.b * r)
        return {
            "r_m_eff": 1.0 / self.b,
            "m_eff": m_eff,
            "b_v": None if m_eff is None else self.a * m_eff,
            "rolling_force": None if m_eff is None else max(self.c, 0.0) * m_eff,
        }

    def as_dict(self) -> dict[str, Any]:
        """Plain values (JSON-ready)."""
        return {
            "a": self.a,
            "b": self.b,
            "c": self.c,
            "brake_ratio": self.brake_ratio,
            "w_max": self.w_max,
            "tau_steer": self.tau_steer,
            "kinematics": self.kinematics.as_dict(),
            "fit_rms": self.fit_rms,
            "probe_torque": self.probe_torque,
            "torque_max": self.torque_max,
            "torque_tested": self.torque_tested,
            "steer_max": self.kinematics.steer_max,
            "wheel_radius": self.wheel_radius,
            **self.physical(),
            **(
                {}
                if self.yaw is None
                else dict(zip((*YAW_PARAMETERS, "yaw_smooth"), self.yaw, strict=True))
            ),
            "yaw_probe": self.yaw_probe,
            "yaw_fit_rms": self.yaw_fit_rms,
            "servo": self.servo,
            "servo_rate": None if math.isinf(self.servo_rate) else self.servo_rate,
            "speed_point": self.speed_point,
        }


def _inputs(per_wheel: float, brake: float, delta_cmd: float) -> dict[str, float]:
    out = {n: per_wheel for n in contract.WHEEL_TORQUES}
    out["tau_brake"] = brake
    out["delta_cmd"] = delta_cmd
    return out


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def identify_plant(
    plant: PlantLike,
    *,
    h: float = 1.0 / 30.0,
    declared: Kinematics | None = None,
    start: tuple[float, float, float] = START,
    torque_max: float | None = None,
    wheel_radius: float | None = None,
) -> PlantIdentity:
    """Run the experiment on ``plant`` and fit its model (see the module docstring).

    Parameters
    ----------
    plant : PlantLike
        Reset here (several times); reset it again before a run.
    h : float
        Frame period, s.
    declared : Kinematics, optional
        The kinematic class the mapping declares; the turn experiment is then
        skipped and this one is kept (its steering limits too; the limit
        experiment runs only when it declares no ``steer_max``).
    start : tuple of float
        Start pose ``(x0, y0, course0)`` of the experiment, m and rad.
    torque_max : float, optional
        The declared drive torque limit per wheel (``[plant] torque_max``), N.m:
        the probe torque never passes it, and the saturation test is not run.
        None: the probe may rise to :data:`PROBE_MAX`.
    wheel_radius : float, optional
        The declared wheel radius, m (only for the physical units of
        :meth:`PlantIdentity.physical`).

    Returns
    -------
    PlantIdentity

    Raises
    ------
    IdentificationError
        The robot did not move (at the largest probe torque), or the fit is
        not a decaying speed.
    """
    ceiling = PROBE_MAX if torque_max is None else float(torque_max)
    a, b, c, brake_ratio, fit_rms, probe = _speed(plant, h, start, ceiling)
    limit, tested = None, 0.0
    if torque_max is None:
        limit, tested = _saturation(plant, h, start, (a, b, c), probe, ceiling)
    kinematics = (
        declared
        if declared is not None
        else identify_kinematics(plant, h=h, start=start, drive=probe / PROBE_TORQUE)
    )
    yaw, yaw_probe, yaw_rms = None, 0.0, 0.0
    servo, servo_rate = "tanh", math.inf
    if kinematics.kind == "differential":
        w_max, tau = _heading_servo(plant, h, start, kinematics)
        yaw, yaw_rms, yaw_probe = _yaw(plant, h, start, probe, ceiling)
    else:
        w_max, tau, servo, servo_rate = _servo(plant, h, start)
    speed_point = "centre"
    if kinematics.kind == "front_steer" and kinematics.lever > 0.0:
        speed_point = _speed_point(plant, h, start, (a, b, c), probe, kinematics)
    # identify_kinematics has probed an identified car's limit; every other steered class
    # without a declared limit is probed here
    if (
        kinematics.steers
        and kinematics.steer_max is None
        and (declared is not None or kinematics.kind != "front_steer")
    ):
        found = _steer_limit(plant, h, start)
        if found is not None:
            kinematics = replace(kinematics, steer_max=found)
    return PlantIdentity(
        a,
        b,
        c,
        brake_ratio,
        w_max,
        tau,
        kinematics,
        fit_rms,
        probe_torque=probe,
        torque_max=limit,
        torque_tested=tested,
        wheel_radius=wheel_radius,
        yaw=yaw,
        yaw_probe=yaw_probe,
        yaw_fit_rms=yaw_rms,
        servo=servo,
        servo_rate=servo_rate,
        speed_point=speed_point,
    )


def _fit_rows(speeds: np.ndarray, since: list[int], first: int = 0) -> list[int]:
    """Frames ``k`` (from ``first``) that enter the speed fit: rolling on both sides, settled."""
    return [
        k
        for k in range(first, len(since))
        if speeds[k] > FIT_MIN_SPEED and speeds[k + 1] > FIT_MIN_SPEED and since[k] >= SETTLE
    ]


def _speed(
    plant: PlantLike, h: float, start: tuple[float, float, float], ceiling: float
) -> tuple[float, float, float, float, float, float]:
    """The speed experiment: ``(a, b, c, brake_ratio, fit_rms, probe torque per wheel)``.

    The first phase runs at :data:`PROBE_TORQUE` per wheel; while it gives
    fewer than :data:`MIN_ROWS` frames to fit, the torque doubles (up to
    ``ceiling``) and the experiment starts again from rest.
    """
    probe = min(PROBE_TORQUE, ceiling)
    while True:
        out = plant.reset_pose(*start)
        straight = float(out["delta"])
        v, drive, brake, since = [float(out["v"])], [], [], []
        for phase, (drive_share, brake_share, frames) in enumerate(SPEED_PHASES):
            for k in range(frames):
                out = plant.step(h, _inputs(drive_share * probe, brake_share * probe, straight))
                v.append(float(out["v"]))
                drive.append(4.0 * drive_share * probe)
                brake.append(4.0 * brake_share * probe)
                since.append(k)
            if phase == 0:
                first = np.asarray(v)
                if not np.all(np.isfinite(first)):
                    raise IdentificationError(
                        "the speed output became non-finite during the experiment"
                    )
                backwards = float(first.min()) < -FIT_MIN_SPEED  # a sign, not a size, is wrong
                if len(_fit_rows(first, since)) < MIN_ROWS and probe < ceiling and not backwards:
                    break  # too slow to measure: a larger torque, from rest
        else:
            break
        probe = min(2.0 * probe, ceiling)
    speeds = np.asarray(v)
    if not np.all(np.isfinite(speeds)):
        raise IdentificationError("the speed output became non-finite during the experiment")
    rows = _fit_rows(speeds, since)
    if len(rows) < MIN_ROWS:
        why = "PROBE_MAX" if ceiling == PROBE_MAX else "the mapping's [plant] torque_max"
        raise IdentificationError(
            f"the robot reached only {speeds.max():.3g} m/s with {4 * probe:g} N.m "
            f"of total drive torque ({probe:g} N.m per wheel, the largest probe torque: {why}): "
            "too slow to identify its speed dynamics"
        )
    A = np.column_stack(
        [speeds[rows], np.asarray(drive)[rows], np.asarray(brake)[rows], np.ones(len(rows))]
    )
    target = speeds[[k + 1 for k in rows]]
    coef, *_ = np.linalg.lstsq(A, target, rcond=None)
    alpha, beta, beta_b, gamma = (float(c) for c in coef)
    fit_rms = float(np.sqrt(np.mean((A @ coef - target) ** 2)))
    if not (0.0 < alpha <= 1.0 + 1e-9 and beta > 0.0):
        raise IdentificationError(
            f"the speed does not follow a drive torque as a decaying first-order system "
            f"(fit v' = {alpha:.4g} v + {beta:.4g} T + {gamma:.4g})"
        )
    alpha = min(alpha, 1.0 - 1e-12)
    a = -math.log(alpha) / h
    gain = a / (1.0 - alpha)
    return a, beta * gain, -gamma * gain, beta_b / beta, fit_rms, probe


def _saturation(
    plant: PlantLike,
    h: float,
    start: tuple[float, float, float],
    fitted: tuple[float, float, float],
    probe: float,
    ceiling: float,
) -> tuple[float | None, float]:
    """The drive torque limit per wheel, N.m (None: none seen), and the torque tested.

    From rest a drive torque ``T_test = max(2 probe, LIMIT_TEST_TORQUE)`` per
    wheel (at most ``ceiling``) is held for :data:`LIMIT_TEST_FRAMES` frames.
    Each rolling, settled frame gives the total torque the fitted model needs
    to explain it, ``(v' - alpha v - gamma) / beta``; when their median is
    below :data:`SATURATION_SHARE` of ``4 T_test`` the plant saturates there.
    """
    tested = min(max(2.0 * probe, LIMIT_TEST_TORQUE), ceiling)
    if tested <= probe:
        return None, 0.0
    a, b, c = fitted
    alpha = math.exp(-a * h)
    gain = (1.0 - alpha) / a if a > 0 else h
    out = plant.reset_pose(*start)
    straight = float(out["delta"])
    v = [float(out["v"])]
    for _ in range(LIMIT_TEST_FRAMES):
        v.append(float(plant.step(h, _inputs(tested, 0.0, straight))["v"]))
    speeds = np.asarray(v)
    if not np.all(np.isfinite(speeds)):
        raise IdentificationError("the speed output became non-finite in the saturation test")
    rows = [
        k
        for k in range(2 * SETTLE, LIMIT_TEST_FRAMES)
        if speeds[k] > FIT_MIN_SPEED and speeds[k + 1] > FIT_MIN_SPEED
    ]
    if len(rows) < 3:
        return None, tested
    # v' = alpha v + gain (b T - c): the total torque T each frame shows
    torque = [((speeds[k + 1] - alpha * speeds[k]) / gain + c) / b for k in rows]
    seen = float(np.median(torque))
    if seen < SATURATION_SHARE * 4.0 * tested:
        return max(seen, 0.0) / 4.0, tested
    return None, tested


def _servo_error(e0: float, h: float, w_max: float, tau: float, form: str, rate: float) -> float:
    """The servo error after one frame from ``e0`` (rad), as the rollout's model steps it."""
    lag = float(form == "lag")
    pc = (h, 1.0, h, 0.0, 0.0, 1.0, w_max * tau, math.exp(-h / tau), w_max * h, lag, rate, tau)
    return e0 - float(kernels.plant_frame(pc, 0.0, 0.0, 0.0, e0)[2])


def _servo_form(errors: np.ndarray, h: float, w_max: float, tau: float) -> tuple[str, float, float]:
    """The servo form that predicts the step's frames best: ``(form, rate, rms)``.

    Candidates, in order (a tie keeps the first): the reference plant's
    ``tanh`` with ``w_max``; a first-order lag without a rate clip; one
    clipped at ``w_max``.  Each predicts every frame of the step from the
    error before it (rad); the smallest RMS residual wins.
    """
    best: tuple[str, float, float] | None = None
    for form, rate in (("tanh", math.inf), ("lag", math.inf), ("lag", w_max)):
        pred = [_servo_error(float(e), h, w_max, tau, form, rate) for e in errors[:-1]]
        rms = float(np.sqrt(np.mean((np.asarray(pred) - errors[1:]) ** 2)))
        if best is None or rms < best[2] * (1.0 - 1e-9):
            best = (form, rate, rms)
    assert best is not None
    return best


def _servo(
    plant: PlantLike, h: float, start: tuple[float, float, float]
) -> tuple[float, float, str, float]:
    """The steering step: ``(w_max, tau_steer, servo form, servo rate)``.

    :data:`SERVO_FRAMES` frames of a :data:`SERVO_STEP` command; while the
    angle has not come within 0.05 rad of it (a slow servo), the step goes on
    for as many frames again, up to :data:`SERVO_FRAMES_MAX`.  The servo's
    form is the one of :func:`_servo_form` that predicts the step best.
    """
    out = plant.reset_pose(*start)
    d0 = float(out["delta"])
    deltas = [d0]
    frames = SERVO_FRAMES
    while True:
        while len(deltas) <= frames:
            out = plant.step(h, _inputs(0.0, 0.0, d0 + SERVO_STEP))
            deltas.append(float(out["delta"]))
        errors = np.abs(d0 + SERVO_STEP - np.asarray(deltas))
        if not np.all(np.isfinite(errors)):
            raise IdentificationError("the steering angle became non-finite in the servo step")
        ratios = [
            errors[k + 1] / errors[k]
            for k in range(len(errors) - 1)
            if 1e-9 < errors[k] < 0.05 and errors[k + 1] > 1e-12
        ]
        if len(ratios) >= 2 or errors[-1] <= 1e-9 or frames >= SERVO_FRAMES_MAX:
            break
        frames = min(2 * frames, SERVO_FRAMES_MAX)
    steps = np.diff(deltas)
    w_max = float(np.max(np.abs(steps))) / h
    if not (w_max > 0 and math.isfinite(w_max)):
        raise IdentificationError("the steering angle did not move when delta_cmd did")
    tau = -h / math.log(min(ratios)) if ratios and 0 < min(ratios) < 1 else h / 4
    tau = max(tau, 1e-3)
    signed = d0 + SERVO_STEP - np.asarray(deltas)
    form, rate, _ = _servo_form(signed, h, w_max, tau)
    return w_max, tau, form, rate


def _heading_servo(
    plant: PlantLike, h: float, start: tuple[float, float, float], kinematics: Kinematics
) -> tuple[float, float]:
    """A differential plant's heading step under the steering law: ``(w_max, tau_steer)``."""
    out = plant.reset_pose(*start)
    law = SteeringController(kinematics=kinematics)
    psi0 = float(out["psi"])
    goal = psi0 + SERVO_STEP
    ref = np.array([math.cos(goal), math.sin(goal)])
    headings = [psi0]
    for k in range(SERVO_FRAMES):
        state = RobotState(*(float(out[n]) for n in ("x", "y", "psi", "v", "course", "delta")))
        turn = law.step(k * h, ref, state).turn_torque
        inputs = _inputs(0.0, 0.0, 0.0)
        for wheel in ("tau_fl", "tau_rl"):
            inputs[wheel] = -turn
        for wheel in ("tau_fr", "tau_rr"):
            inputs[wheel] = turn
        out = plant.step(h, inputs)
        headings.append(psi0 + _wrap(float(out["psi"]) - psi0))
    steps = np.diff(headings)
    w_max = float(np.max(np.abs(steps))) / h
    if not (w_max > 0 and math.isfinite(w_max)):
        raise IdentificationError("the heading did not move under a torque difference")
    errors = np.abs(goal - np.asarray(headings))
    ratios = [
        errors[k + 1] / errors[k]
        for k in range(len(errors) - 1)
        if 1e-9 < errors[k] < 0.05 and errors[k + 1] > 1e-12
    ]
    tau = -h / math.log(min(ratios)) if ratios and 0 < min(ratios) < 1 else h / 4
    return w_max, max(tau, 1e-3)


def _speed_point(
    plant: PlantLike,
    h: float,
    start: tuple[float, float, float],
    fitted: tuple[float, float, float],
    probe: float,
    kinematics: Kinematics,
) -> str:
    """A car's speed point: does the drive move the body centre or the rear axle?

    From rest, :data:`SPEED_POINT_FRAMES` frames of the probe torque with the
    wheels steered toward :data:`SPEED_POINT_STEER` (within the limit).  Over
    the frames after :data:`SETTLE` with the robot rolling and the wheels
    turned, the fitted speed model predicts each next speed twice: as the
    centre's (``v' = alpha v + g (b T - c)``) and as the rear axle's,
    ``u = v cos(beta)`` (``u' = alpha u + g (b T - c)``,
    ``v' = u' / cos(beta)``; ``beta = atan(l_r / L tan(delta))`` at each
    frame's measured steering: the rear axle's speed does not depend on it,
    so neither needs the steering settled).  The rear axle wins when its RMS
    residual is below half the centre's; else, or with too few frames,
    ``"centre"``.
    """
    a, b, c = fitted
    alpha = math.exp(-a * h)
    gain = (1.0 - alpha) / a if a > 0 else h
    out = plant.reset_pose(*start)
    d0 = float(out["delta"])
    cmd = d0 + kinematics.limit(SPEED_POINT_STEER)
    v, d = [float(out["v"])], [float(out["delta"])]
    for _ in range(SPEED_POINT_FRAMES):
        out = plant.step(h, _inputs(probe, 0.0, cmd))
        v.append(float(out["v"]))
        d.append(float(out["delta"]) - d0)
    speeds, deltas = np.asarray(v), np.asarray(d)
    if not (np.all(np.isfinite(speeds)) and np.all(np.isfinite(deltas))):
        raise IdentificationError("the outputs became non-finite in the speed-point experiment")
    rows = [
        k
        for k in range(SETTLE, SPEED_POINT_FRAMES)
        if speeds[k] > FIT_MIN_SPEED and abs(deltas[k]) > 0.05
    ]
    if len(rows) < MIN_ROWS:
        return "centre"
    force = gain * (4.0 * probe * b - c)
    cos_beta = np.cos(np.arctan(kinematics.lever * np.tan(deltas)))
    k_, k1 = np.asarray(rows), np.asarray(rows) + 1
    centre = alpha * speeds[k_] + force
    rear = (alpha * speeds[k_] * cos_beta[k_] + force) / cos_beta[k1]
    res_c = float(np.sqrt(np.mean((centre - speeds[k1]) ** 2)))
    res_r = float(np.sqrt(np.mean((rear - speeds[k1]) ** 2)))
    return "rear_axle" if res_r < 0.5 * res_c else "centre"


def _turn_inputs(turn: float, brake: float) -> dict[str, float]:
    """A torque difference ``turn`` per wheel (right ``+turn``, left ``-turn``) and a brake."""
    out = _inputs(0.0, brake, 0.0)
    for wheel in ("tau_fl", "tau_rl"):
        out[wheel] = -turn
    for wheel in ("tau_fr", "tau_rr"):
        out[wheel] = turn
    return out


def _yaw(
    plant: PlantLike, h: float, start: tuple[float, float, float], probe: float, ceiling: float
) -> tuple[tuple[float, float, float, float, float], float, float]:
    """A ``differential`` plant's yaw experiment: ``((B, A, C, K, w_s), fit_rms, probe)``.

    In place, the phases :data:`YAW_PHASES` of a torque difference and a
    brake (multiples of the probe torque, at first the speed experiment's);
    the mean yaw rate of each frame (its heading change over ``h``) obeys,
    while positive and with the inputs of two frames alike,
    ``w_{k+1} = alpha w_k + beta turn + beta_b brake + gamma``, exactly for
    ``dw/dt = B turn - A w - (C + K brake)``: ``A = -ln(alpha) / h`` and
    ``(B, -K, -C) = (beta, beta_b, gamma) A / (1 - alpha)``.  While the first
    phase gives fewer than :data:`MIN_ROWS` frames above :data:`YAW_FIT_MIN`
    the probe doubles (at most :data:`YAW_DOUBLINGS` times, up to ``ceiling``).
    """
    torque = min(probe, ceiling)
    for attempt in range(YAW_DOUBLINGS + 1):
        out = plant.reset_pose(*start)
        headings, turns, brakes, since, phases = [float(out["psi"])], [], [], [], []
        for phase, (turn_share, brake_share, frames) in enumerate(YAW_PHASES):
            for k in range(frames):
                out = plant.step(h, _turn_inputs(turn_share * torque, brake_share * torque))
                headings.append(headings[-1] + _wrap(float(out["psi"]) - headings[-1]))
                turns.append(turn_share * torque)
                brakes.append(brake_share * torque)
                since.append(k)
                phases.append(phase)
            if phase == 0:
                rates = np.diff(headings) / h
                if not np.all(np.isfinite(rates)):
                    raise IdentificationError("the heading became non-finite in the yaw experiment")
                enough = int(np.sum(rates[YAW_SETTLE:] > YAW_FIT_MIN)) >= MIN_ROWS
                if not enough and attempt < YAW_DOUBLINGS and torque < ceiling:
                    break  # too slow to measure: a larger torque difference, from rest
        else:
            break
        torque = min(2.0 * torque, ceiling)
    rates = np.diff(headings) / h
    if not np.all(np.isfinite(rates)):
        raise IdentificationError("the heading became non-finite in the yaw experiment")
    rows = [
        k
        for k in range(len(rates) - 1)
        if phases[k] == phases[k + 1]
        and since[k] >= YAW_SETTLE
        and rates[k] > YAW_FIT_MIN
        and rates[k + 1] > YAW_FIT_MIN
    ]
    if len(rows) < MIN_ROWS:
        raise IdentificationError(
            f"the body yawed at only {rates.max():.3g} rad/s under a torque difference of "
            f"{torque:g} N.m per wheel: too slow to identify its yaw dynamics"
        )
    A = np.column_stack(
        [rates[rows], np.asarray(turns)[rows], np.asarray(brakes)[rows], np.ones(len(rows))]
    )
    target = rates[[k + 1 for k in rows]]
    coef, *_ = np.linalg.lstsq(A, target, rcond=None)
    alpha, beta, beta_b, gamma = (float(c) for c in coef)
    fit_rms = float(np.sqrt(np.mean((A @ coef - target) ** 2)))
    if not (0.0 < alpha < 1.0 and beta > 0.0):
        raise IdentificationError(
            f"the yaw rate does not follow a torque difference as a decaying first-order "
            f"system (fit w' = {alpha:.4g} w + {beta:.4g} turn + {gamma:.4g})"
        )
    decay = -math.log(alpha) / h
    gain = decay / (1.0 - alpha)
    model = (beta * gain, decay, max(-gamma * gain, 0.0), max(-beta_b * gain, 0.0))
    smooth = _yaw_smooth(rates, np.asarray(turns), np.asarray(brakes), h, model)
    return (*model, smooth), fit_rms, torque


#: Candidates of the yaw rate below which the scrubbing grows linearly, rad/s (0: a sign).
YAW_SMOOTH_GRID: tuple[float, ...] = (0.0, *(float(w) for w in np.geomspace(1e-3, 0.5, 46)))


def _yaw_smooth(
    rates: np.ndarray,
    turns: np.ndarray,
    brakes: np.ndarray,
    h: float,
    model: tuple[float, float, float, float],
) -> float:
    """The ``w_s`` of :data:`YAW_SMOOTH_GRID` whose model replays the experiment best, rad/s.

    The fitted model (frames above :data:`YAW_FIT_MIN` only) is run open loop
    from rest through every frame of the experiment with each candidate; the
    mean yaw rate of each frame is compared with the plant's.  A plant with a
    smoothed sign of scrubbing starts to turn earlier than a sharp sign lets it.
    """
    b, a, c, k = model
    best, best_rms = 0.0, math.inf
    for ws in YAW_SMOOTH_GRID:
        yc = (h, a, b, c, k, ws)
        w, err = 0.0, 0.0
        for j in range(len(rates)):
            w, dpsi = kernels.yaw_frame(yc, w, float(turns[j]), float(brakes[j]))
            err += (dpsi / h - rates[j]) ** 2
        if err < best_rms * (1.0 - 1e-9):
            best, best_rms = ws, err
    return best


def identify_kinematics(
    plant: PlantLike,
    *,
    h: float = 1.0 / 30.0,
    start: tuple[float, float, float] = START,
    drive: float = 1.0,
) -> Kinematics:
    """The kinematic class of ``plant`` from a turn (see the module docstring, step 3).

    Drives to about 0.5 m/s, steers 0.25 rad and reads the yaw rate and the
    side slip.  A body that does not yaw (less than a fifth of the course
    change) steers all its wheels; one that yaws is ``front_steer`` with the
    wheelbase and the rear-axle distance the turn shows.

    Parameters
    ----------
    plant : PlantLike
        Reset here; reset it again before a run.
    h : float
        Frame period, s.
    start : tuple of float
        Start pose ``(x0, y0, course0)``, m and rad.
    drive : float
        Multiple of the turn's torques (0.6 then 0.3 N.m per wheel); the
        speed experiment's probe torque over :data:`PROBE_TORQUE`, so that a
        heavy plant turns at a measurable speed too.

    Raises
    ------
    IdentificationError
        The robot did not move in the turn.
    """
    out = plant.reset_pose(*start)
    d0 = float(out["delta"])
    for _ in range(20):
        out = plant.step(h, _inputs(0.6 * drive, 0.0, d0))
    rows = [out]
    for _ in range(24):
        rows.append(plant.step(h, _inputs(0.3 * drive, 0.0, d0 + 0.25)))
    last = rows[-9:]  # the steering has settled: yaw per distance is cos(beta) tan(delta) / L
    yaw = _wrap(last[-1]["psi"] - last[0]["psi"])
    path = sum(
        math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(last, last[1:], strict=False)
    )
    yaw_total = abs(_wrap(rows[-1]["psi"] - rows[0]["psi"]))
    course_total = abs(_wrap(rows[-1]["course"] - rows[0]["course"]))
    delta = float(last[-1]["delta"]) - d0
    beta = _wrap(last[-1]["course"] - last[-1]["psi"])
    seen = (yaw, path, yaw_total, course_total, delta, beta)
    if not all(math.isfinite(value) for value in seen):
        raise IdentificationError("the outputs became non-finite in the turn experiment")
    if path < 1e-3:
        raise IdentificationError(
            f"the robot moved {path:.3g} m in the turn experiment: too little to tell how it turns"
        )
    if course_total < 1e-3 or yaw_total < 0.2 * course_total or abs(yaw) < 1e-9:
        return Kinematics("all_wheel_steer", source="identified")
    lever = min(max(math.tan(beta) / math.tan(delta), 0.0), 1.0)
    wheelbase = math.cos(beta) * math.tan(delta) * path / yaw
    if not (math.isfinite(wheelbase) and wheelbase > 0):
        return Kinematics("all_wheel_steer", source="identified")
    return Kinematics(
        "front_steer",
        wheelbase=wheelbase,
        rear_axle=lever * wheelbase,
        steer_max=_steer_limit(plant, h, start),
        source="identified",
    )


def _steer_limit(plant: PlantLike, h: float, start: tuple[float, float, float]) -> float | None:
    """A steering limit: where the wheels stop under a :data:`LIMIT_STEP` command; rad.

    The command is held for :data:`LIMIT_FRAMES` frames, and for as many
    again (up to :data:`LIMIT_FRAMES_MAX`) while the wheels still move below
    it (a slow servo).  None when they reach the command (no limit below it)
    or do not settle.
    """
    out = plant.reset_pose(*start)
    d0 = float(out["delta"])
    seen: list[float] = []
    frames = LIMIT_FRAMES
    while True:
        while len(seen) < frames:
            out = plant.step(h, _inputs(0.0, 0.0, d0 + LIMIT_STEP))
            seen.append(float(out["delta"]) - d0)
        reached, before = seen[-1], seen[-4]
        settled = math.isfinite(reached) and abs(reached - before) < 1e-6
        moving = math.isfinite(reached) and reached < LIMIT_STEP - 1e-3
        if settled or not moving or frames >= LIMIT_FRAMES_MAX:
            break
        frames = min(frames + LIMIT_FRAMES, LIMIT_FRAMES_MAX)  # a slow servo: wait for it
    if not settled or reached >= LIMIT_STEP - 1e-3 or not 0.0 < reached < math.pi / 2:
        return None
    return reached


# ------------------------------------------------------------------ what a run uses


class IdentificationWarning(UserWarning):
    """A plant could not be identified: the controllers keep the reference plant's model."""


#: Where the rollout's model of a plant came from (:attr:`PlantModel.vehicle_source`).
VEHICLE_SOURCES: tuple[str, ...] = ("fmu parameters", "identified", "default")


@dataclass(frozen=True)
class PlantModel:
    """What the controllers are told about one plant (:func:`plant_model`).

    Attributes
    ----------
    kinematics : Kinematics
        Declared by the mapping's ``[plant]`` table, else identified (a turn),
        else the default (``all_wheel_steer``) when the turn failed.
    vehicle : VehicleModel
        The rollout planner's model of the speed and steering dynamics.
    vehicle_source : str
        ``"fmu parameters"`` (the FMU declares the reference plant's parameter
        names, :data:`~gaavoid_cosim.controllers.rollout.PLANT_PARAMETERS`),
        ``"identified"`` (:func:`identify_plant`) or ``"default"`` (the
        reference plant's, when neither worked).
    identity : PlantIdentity, optional
        The fit, when the speed and servo experiments ran.
    problems : tuple of str
        Why a part could not be measured (empty when all went well).
    plant_calls : int
        Plant calls (resets and steps) the experiments made.
    simulated_time : float
        Simulated time the experiments stepped, s.
    torque_max : float, optional
        The plant's drive torque limit per wheel, N.m, which the speed
        controller's cap follows (:func:`stack_for_plant`); None: none known,
        the controllers keep their own cap (5 N.m per wheel by default).
    torque_source : str
        Where ``torque_max`` came from: ``"declared"`` (the mapping's
        ``[plant] torque_max``), ``"identified"`` (the saturation test) or
        ``"default"`` (none known).
    """

    kinematics: Kinematics
    vehicle: VehicleModel
    vehicle_source: str
    identity: PlantIdentity | None = None
    problems: tuple[str, ...] = ()
    plant_calls: int = 0
    simulated_time: float = 0.0
    torque_max: float | None = None
    torque_source: str = "default"

    def __post_init__(self) -> None:
        if self.vehicle_source not in VEHICLE_SOURCES:
            raise ValueError(
                f"PlantModel.vehicle_source must be one of {VEHICLE_SOURCES}, "
                f"got {self.vehicle_source!r}"
            )
        if self.torque_source not in ("default", "declared", "identified"):
            raise ValueError(
                "PlantModel.torque_source must be 'default', 'declared' or 'identified', "
                f"got {self.torque_source!r}"
            )
        if (self.torque_max is None) != (self.torque_source == "default"):
            raise ValueError(
                f"PlantModel.torque_max ({self.torque_max!r}) and torque_source "
                f"({self.torque_source!r}) disagree: a limit needs a source, 'default' none"
            )
        if self.torque_max is not None and not (
            math.isfinite(self.torque_max) and self.torque_max > 0
        ):
            raise ValueError(
                f"PlantModel.torque_max must be finite and > 0 N.m, got {self.torque_max!r}"
            )

    def record(self) -> dict[str, Any]:
        """JSON-ready: the kinematic class (one line and its fields), the model and its source."""
        return {
            "kinematics": self.kinematics.describe(),
            "kinematics_detail": self.kinematics.as_dict(),
            "vehicle_source": self.vehicle_source,
            "vehicle": _finite(asdict(self.vehicle)),
            "identified": None if self.identity is None else self.identity.as_dict(),
            "problems": list(self.problems),
            "plant_calls": self.plant_calls,
            "simulated_time": self.simulated_time,
            "torque_max": self.torque_max,
            "torque_source": self.torque_source,
        }


def _finite(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with infinite numbers as None (JSON has no infinity; ``servo_rate``: no clip)."""
    return {k: None if isinstance(v, float) and math.isinf(v) else v for k, v in values.items()}


_MODELS: dict[tuple, PlantModel] = {}


def _mtime(path: object) -> int:
    try:
        return Path(str(path)).stat().st_mtime_ns
    except OSError:
        return 0


def _cache_key(plant: PlantLike, h: float, start: tuple[float, float, float]) -> tuple | None:
    """Path and modification time of the FMU and of its mapping; None: not an FMU plant."""
    path = getattr(getattr(plant, "info", None), "path", None)
    if path is None:
        return None
    mapping = getattr(plant, "mapping", None)
    source = getattr(mapping, "source", None)
    where = (str(source), _mtime(source)) if source is not None else ("", repr(mapping))
    return (str(Path(path).resolve()), _mtime(path), *where, float(h), tuple(start))


def _fmu_parameters(plant: PlantLike, start: tuple[float, float, float]) -> dict[str, float]:
    """The reference plant's parameters as the FMU has them (its mapping applied); {} if absent."""
    has = getattr(plant, "has_variable", None)
    read = getattr(plant, "read", None)
    if has is None or read is None or not all(has(name) for name in PLANT_PARAMETERS):
        return {}
    plant.reset_pose(*start)  # parameters are read from an instance: the mapping's values set
    return dict(zip(PLANT_PARAMETERS, read(list(PLANT_PARAMETERS)), strict=True))


def _why(exc: BaseException) -> str:
    """The exception's own message on one line (a plant fault's text is already the user's)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, IdentificationError | PlantFault):
        return text
    return f"{type(exc).__name__}: {text}"


#: Plant calls (resets and steps) the experiments on one plant may make; the
#: experiments make at most 609 (10 resets, 599 frames: five probe torques, the
#: saturation test, the turn, a car's speed-point experiment, the longest servo
#: step and limit experiment; a differential plant's yaw experiment is shorter
#: than the car's experiments it replaces).
CALL_BUDGET = 650

#: Simulated time the experiments on one plant may step, s.  They step at most
#: 599 frames: 20 s at 30 Hz, 100 s at 6 Hz (a lower frame rate passes it).
TIME_BUDGET = 100.0

#: Wall-clock time the experiments on one plant may take before they are taken
#: for a fault, s.  A fault guard only: it never changes a model.  The plants
#: that ship take 0.03-0.23 s on a quiet machine.
WALL_GUARD = 120.0

#: The clock of the wall-clock guard (a function, so that a test can make it jump).
_clock: Callable[[], float] = time.monotonic


class IdentificationTimeout(PlantError):
    """The wall-clock fault guard of the experiments (:data:`WALL_GUARD`) fired: the run fails.

    A plant that slow is hung or faulty (or the machine is far overloaded);
    the run does not go on with another model.
    """


class _Budget(IdentificationError):
    """The experiments would exceed :data:`CALL_BUDGET` or :data:`TIME_BUDGET` (deterministic)."""


class _Counted:
    """``plant`` whose ``reset_pose`` and ``step`` are counted against the budgets.

    The budgets count plant calls and simulated time, so they stop the
    experiments at the same place on any machine; the wall-clock guard only
    turns a plant that takes far too long into a fault
    (:class:`IdentificationTimeout`).
    """

    def __init__(
        self, plant: PlantLike, calls: int, simulated: float, guard: float, name: str
    ) -> None:
        self._plant, self._name = plant, name
        self._max_calls, self._max_time, self._guard = calls, simulated, guard
        self.calls, self.simulated = 0, 0.0
        self._t0 = _clock()

    def _count(self, h: float) -> None:
        waited = _clock() - self._t0
        if waited > self._guard:
            raise IdentificationTimeout(
                f"{self._name}: identification stopped by its wall-clock fault guard "
                f"(identify.WALL_GUARD = {self._guard:g} s): {waited:.3g} s after "
                f"{self.calls} plant calls and {self.simulated:.3g} s of simulated time "
                f"(a plant that slow is taken for hung or faulty; the run fails rather "
                f"than go on with another model)"
            )
        if self.calls + 1 > self._max_calls:
            raise _Budget(
                f"the experiments need more than {self._max_calls} plant calls "
                f"(identify.CALL_BUDGET)"
            )
        if self.simulated + h > self._max_time + 1e-9:
            raise _Budget(
                f"the experiments need more than {self._max_time:g} s of simulated time "
                f"(identify.TIME_BUDGET)"
            )
        self.calls += 1
        self.simulated += h

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        self._count(0.0)
        return self._plant.reset_pose(x0, y0, course0)

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        self._count(h)
        return self._plant.step(h, inputs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)


def _measure(
    plant: PlantLike,
    h: float,
    start: tuple[float, float, float],
    budgets: tuple[int, float, float],
    name: str,
) -> PlantModel:
    """The parts in order; after a plant fault (or past a budget) the rest keep defaults.

    The wall-clock guard's :class:`IdentificationTimeout` is not caught here.
    """
    problems: list[str] = []
    counted: Any = _Counted(plant, *budgets, name)
    declared = getattr(getattr(plant, "mapping", None), "kinematics", None)
    if declared is not None:
        declared = declared.with_source("declared")
    vehicle: VehicleModel | None = None
    vehicle_source = "default"
    stopped = False

    def attempt(what: str, fn: Any) -> Any:
        nonlocal stopped
        if stopped:
            problems.append(f"{what} skipped")
            return None
        try:
            return fn()
        except IdentificationTimeout:
            raise  # the experiments' own guard fired: the run fails, no default model
        except IdentificationError as exc:  # the plant answered, but not as the fit needs
            problems.append(f"{what} failed ({_why(exc)})")
            stopped = isinstance(exc, _Budget)
            return None
        except Exception as exc:  # noqa: BLE001 - a plant fault: its own words, no more calls
            said = _why(exc)  # the fault's own words, without the plant's name a second time
            said = said[len(name) + 2 :] if said.startswith(f"{name}: ") else said
            problems.append(f"{what} stopped at a plant fault: {said}")
            stopped = True
            return None

    def from_fmu() -> VehicleModel | None:
        params = _fmu_parameters(counted, start)
        try:
            return VehicleModel.from_parameters(params) if params else None
        except ValueError as exc:  # values out of range: not a fault of the plant
            raise IdentificationError(str(exc)) from None

    mapping = getattr(plant, "mapping", None)
    torque_declared = getattr(mapping, "torque_max", None)
    radius = getattr(mapping, "wheel_radius", None)
    vehicle = attempt("reading its parameters", from_fmu)
    if vehicle is not None:
        vehicle_source = "fmu parameters"
    kinematics = declared
    identity = None
    if vehicle is None:
        # speed first: its probe torque scales the turn experiment's torques
        identity = attempt(
            "the speed and steering experiments",
            lambda: identify_plant(
                counted,
                h=h,
                declared=declared,
                start=start,
                torque_max=torque_declared,
                wheel_radius=radius,
            ),
        )
        if identity is not None:
            kinematics = identity.kinematics
            found = identity
            vehicle = attempt("the identified model", found.vehicle)
            vehicle_source = "identified" if vehicle is not None else "default"
    if kinematics is None:
        kinematics = attempt(
            "the turn experiment", lambda: identify_kinematics(counted, h=h, start=start)
        )
    kinematics = kinematics if kinematics is not None else Kinematics()
    if vehicle is None:
        vehicle = VehicleModel.reference()
    torque_max, torque_source = None, "default"
    if torque_declared is not None:
        torque_max, torque_source = float(torque_declared), "declared"
    elif identity is not None and identity.torque_max is not None:
        torque_max, torque_source = identity.torque_max, "identified"
    return PlantModel(
        kinematics,
        vehicle,
        vehicle_source,
        identity,
        tuple(problems),
        plant_calls=counted.calls,
        simulated_time=counted.simulated,
        torque_max=torque_max,
        torque_source=torque_source,
    )


def plant_model(
    plant: PlantLike,
    h: float,
    *,
    start: tuple[float, float, float] = START,
    calls: int = CALL_BUDGET,
    simulated: float = TIME_BUDGET,
    wall_guard: float = WALL_GUARD,
    probe: Callable[[], ContextManager[PlantLike]] | None = None,
) -> PlantModel:
    """What the controllers are told about ``plant``: its kinematic class and model.

    * kinematic class: the mapping's ``[plant]`` table when it declares one,
      else :func:`identify_kinematics`;
    * the rollout's model: :meth:`VehicleModel.from_parameters` when the FMU
      declares the reference plant's parameter names (their values as the
      mapping sets them), else :func:`identify_plant`.

    Measured once per plant (FMU file and mapping, with their modification
    times) and frame period in a process; a plant object that is not an FMU
    (no ``info.path``) is measured every time.  The experiments step the plant:
    reset it before a run (the frame loop does).  The result depends on the
    plant and its mapping only, never on the machine's load: the budgets
    count plant calls and simulated time.

    Parameters
    ----------
    plant : PlantLike
        An opened plant (:class:`~gaavoid_cosim.fmi.plant.Plant`, an isolated
        one or any object with ``reset_pose`` and ``step``).
    h : float
        Frame period, s.
    start : tuple of float
        Start pose of the experiments ``(x0, y0, course0)``, m and rad.
    calls : int
        Plant calls (resets and steps) the experiments may make
        (:data:`CALL_BUDGET`).
    simulated : float
        Simulated time the experiments may step, s (:data:`TIME_BUDGET`).
    wall_guard : float
        Wall-clock time after which the experiments are taken for a fault, s
        (:data:`WALL_GUARD`): :class:`IdentificationTimeout` is raised, the
        model is not replaced by a default.
    probe : callable, optional
        Opens another instance of the same plant for the experiments (a
        context manager; e.g. the FMU in a child process, so that a crash in
        them cannot end this process); called only when ``plant`` is not
        measured yet.  Default: the experiments step ``plant`` itself.

    Returns
    -------
    PlantModel
        A part that cannot be measured (the plant faults, does not move, the
        experiments would pass a budget, ...) keeps the reference plant's
        default; one :class:`IdentificationWarning` names the plant and why,
        a plant fault in its own words.  After a plant fault (an exception
        other than :class:`IdentificationError`: a crash, a hang, an error
        status) or past a budget no further experiment is run: the run that
        follows meets the fault itself.

    Raises
    ------
    IdentificationTimeout
        The experiments took more than ``wall_guard`` s of wall-clock time.
    """
    key = _cache_key(plant, h, start)
    if key is not None and key in _MODELS:
        return _MODELS[key]
    name = str(getattr(getattr(plant, "info", None), "path", None) or type(plant).__name__)
    budgets = (int(calls), float(simulated), float(wall_guard))
    if probe is None:
        model = _measure(plant, h, start, budgets, name)
    else:
        try:
            opened = probe()
            other = opened.__enter__()
        except Exception as exc:  # noqa: BLE001 - the probe did not open: defaults, a warning
            model = PlantModel(
                Kinematics(),
                VehicleModel.reference(),
                "default",
                problems=(f"opening it for the experiments failed ({_why(exc)})",),
            )
        else:
            try:
                model = _measure(other, h, start, budgets, name)
            finally:
                try:
                    opened.__exit__(None, None, None)
                except Exception:  # noqa: BLE001, S110 - closing after a fault adds nothing
                    pass
    if model.problems:
        warnings.warn(
            f"{name}: {'; '.join(model.problems)}; what could not be measured keeps the "
            f"reference plant's default (kinematics: {model.kinematics.describe()}; the "
            f"rollout's model: {model.vehicle_source})",
            IdentificationWarning,
            stacklevel=2,
        )
    if key is not None:
        _MODELS[key] = model
    return model


def stack_for_plant(
    config: StackConfig, plant: PlantLike, h: float, *, model: PlantModel | None = None
) -> StackConfig:
    """``config`` with the plant's kinematic class and rollout model (:func:`plant_model`).

    The speed controller's drive torque cap (``speed.drive_torque_max``, per
    wheel) follows the plant's limit when one is known
    (:attr:`PlantModel.torque_max`: declared by the mapping, else identified);
    the steering limit comes with the kinematic class (``steer_max``).

    What the caller set itself is kept: a ``config.kinematics`` whose source
    is not ``"default"``, a ``config.vehicle`` that is not None and a
    ``speed.drive_torque_max`` other than :class:`SpeedConfig`'s default.

    Parameters
    ----------
    config : StackConfig
        The stack's settings.
    plant : PlantLike
        The plant the stack will drive.
    h : float
        Frame period, s.
    model : PlantModel, optional
        Already measured (:func:`plant_model`); default measured here.

    Returns
    -------
    StackConfig
    """
    own_cap = config.speed.drive_torque_max != SpeedConfig.drive_torque_max
    if config.kinematics.source != "default" and config.vehicle is not None and own_cap:
        return config
    model = model if model is not None else plant_model(plant, h)
    kinematics = config.kinematics if config.kinematics.source != "default" else model.kinematics
    vehicle = config.vehicle if config.vehicle is not None else model.vehicle
    speed = config.speed
    if not own_cap and model.torque_max is not None:
        speed = replace(speed, drive_torque_max=model.torque_max)
    return replace(config, kinematics=kinematics, vehicle=vehicle, speed=speed)
