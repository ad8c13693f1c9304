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
  course; ``tests/test_controllers_rollout.py`` holds them to 5 mm, 0.01 m/s
  and 2 mrad.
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
  before any driving (the 2 degree brake rule cuts the drive).  ``S`` is the
  cosine between the repulsion Eq. 1 and the predicted displacement, ``C`` the
  paper's Eq. 4 on the command; the clearance term (``clearance_weight``,
  default 0) penalises a path close to its margin.
* **Infeasible** candidates are graded far below every feasible one,
  ``-1e6 + 1e3 * first_violation + clip(min_slack, -1, 1) + 1e-3 f``: the GA
  still climbs toward the latest violation when nothing is feasible.
* **Fallback** (no feasible candidate after the search), in order:

  1. the fittest feasible velocity of the planner's fan (``source="fan"``);
  2. the emergency brake (``source="brake"``): the stack cuts the drive,
     applies ``LoopModel.brake_torque`` (10 N.m) per wheel and holds the
     course; it is chosen when its own stopping path, followed by standing
     still to the end of the tail, is itself feasible;
  3. otherwise the option (population, fan or the brake) whose predicted
     first contact is latest, then with the fewest frames in contact, then
     with the largest slack (``source="longest_ttc"`` or ``"brake"``).  Its
     :attr:`~gaavoid_cosim.controllers.planner.PlannerDecision.predicted_contact`
     is finite: the planner sees no way to avoid contact within 2 s.

Backends
--------
``rollout_numpy`` is the readable reference (one vectorised step over the
candidates per frame).  ``"c"`` is the same arithmetic in C (the source is
:data:`KERNEL_SOURCE`), compiled once per machine with the system C compiler
(cached in ``$GAAVOID_CACHE`` or ``~/.cache/gaavoid_cosim``) and loaded with
:mod:`ctypes`; it steps the candidates in lockstep, skips far obstacle pairs
and stops a candidate at its first violation when the search only needs
feasibility.  ``"auto"`` (default) uses C when it compiles, else numpy (with a
warning).  The tests check that both agree to 1e-9.  Measured here, 28
candidates, 30 + 10 judged frames, 7 obstacles: C 126 us per batch (137 us
judging every frame; 169 us without skipping far pairs, which is what
branch-free code such as CasADi SX generation would have to do), numpy
10.4 ms.  Rolling candidates through the FMU is ruled out for cost: the
export repairs its state save/restore (``fmu/CONTRACT.md``), but one
co-simulated frame costs about 0.4 ms, some 2 s per decision.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaavoid_cosim.controllers.planner import (
    BoundEvaluator,
    CandidateEvaluator,
    Evaluation,
    PlannerConfig,
    PlannerInputs,
    _unit,
    register_evaluator,
    repulsion,
)
from gaavoid_cosim.controllers.reference import ReferenceConfig, reference_weights
from gaavoid_cosim.controllers.speed import N_WHEELS, SpeedConfig
from gaavoid_cosim.controllers.steering import SteeringConfig
from gaavoid_cosim.core.signals import Bounds, ObstacleSet

__all__ = [
    "BACKENDS",
    "KERNEL_SOURCE",
    "LoopModel",
    "LoopState",
    "RolloutConfig",
    "RolloutEvaluator",
    "RolloutProblem",
    "RolloutResult",
    "VehicleModel",
    "compiled_available",
    "predict_obstacles",
    "reference_coefficients",
    "rollout",
    "rollout_numpy",
    "snapshot",
]

#: Accepted values of :attr:`RolloutConfig.backend`.
BACKENDS = ("auto", "c", "numpy")


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class VehicleModel:
    """The planner's model of the reference plant (SI units).

    Parameters
    ----------
    m_eff : float
        Effective mass ``m + 4 J_w / r_w^2``, kg (reference plant: 40).
    r_w : float
        Wheel radius, m.
    b_v : float
        Viscous loss, N.s/m, ``> 0``.
    rolling_force : float
        Rolling resistance ``c_rr m g``, N (0.015 * 38 kg * 9.81 m/s^2).
    w_max : float
        Steering rate limit, rad/s.
    tau_steer : float
        Steering servo time constant near the command, s.
    """

    m_eff: float = 40.0
    r_w: float = 0.1
    b_v: float = 4.0
    rolling_force: float = 0.015 * 38.0 * 9.81
    w_max: float = math.pi / 2
    tau_steer: float = 0.02

    def __post_init__(self) -> None:
        for name in ("m_eff", "r_w", "b_v", "w_max", "tau_steer"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"VehicleModel.{name} must be finite and > 0, got {val!r}")
        if not (math.isfinite(self.rolling_force) and self.rolling_force >= 0.0):
            raise ValueError(
                f"VehicleModel.rolling_force must be finite and >= 0, got {self.rolling_force!r}"
            )


@dataclass(frozen=True)
class LoopModel:
    """What lies between the planner and the plant, as the rollout repeats it.

    Parameters
    ----------
    reference : ReferenceConfig
    speed : SpeedConfig
        Its ``sample_time`` is the frame period ``h``.
    steering : SteeringConfig
    vehicle : VehicleModel
    brake_torque : float, optional
        Emergency brake per wheel, N.m; default ``speed.brake_torque_max``.
    """

    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    brake_torque: float | None = None

    def __post_init__(self) -> None:
        if self.brake_torque is None:
            bt = self.speed.brake_torque_max
            object.__setattr__(self, "brake_torque", bt if math.isfinite(bt) else 10.0)
        if not (math.isfinite(self.brake_torque) and self.brake_torque > 0.0):
            raise ValueError(
                f"LoopModel.brake_torque must be finite and > 0 N.m, got {self.brake_torque!r}"
            )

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
    backend : {"auto", "c", "numpy"}
        Rollout implementation.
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
    backend: str = "auto"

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
        ):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"RolloutConfig.{name} must be finite and >= 0, got {val!r}")
        if not (math.isfinite(self.slack_cap) and self.slack_cap > 0.0):
            raise ValueError(
                f"RolloutConfig.slack_cap must be finite and > 0, got {self.slack_cap!r}"
            )
        if self.backend not in BACKENDS:
            raise ValueError(
                f"RolloutConfig.backend must be one of {BACKENDS}, got {self.backend!r}"
            )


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

    @classmethod
    def at_rest(
        cls,
        loop: LoopModel,
        speed: float = 0.0,
        course: float = 0.0,
        psi: float = 0.0,
    ) -> LoopState:
        """Freshly reset controllers with the robot at ``speed`` (m/s) along ``course`` (rad)."""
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
        )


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
    )


# --------------------------------------------------------------------------- problem
#: Names of the packed parameter vector, in the order of the kernel's enum.
PARAMS = (
    "h x0 y0 v0 chi0 psi "
    "kp ki kd I0 D0 e0 r0 sat0 phi0 phi1 phi2 dc0 "
    "tf umax umin aw adapt eta0 eta1 eta2 lo0 lo1 lo2 hi0 hi1 hi2 es sens "
    "thr kb bmax vmin "
    "meff rw bv froll wmax tau "
    "gx gy ghx ghy "
    "xlo xhi ylo yhi "
    "fa fb circ "
    "m0 kv wm cap brake tail tstep "
    "alpha beta gamma repx repy prevx prevy vmax wc dgoal"
).split()
_PI = {name: i for i, name in enumerate(PARAMS)}
#: Entries of PARAMS set per decision by :meth:`RolloutProblem.build`, in its order.
_DYNAMIC = np.array(
    [
        _PI[name]
        for name in (
            "x0 y0 v0 chi0 psi kp ki kd I0 D0 e0 r0 sat0 phi0 phi1 phi2 dc0 sens "
            "gx gy ghx ghy xlo xhi ylo yhi fa fb circ repx repy prevx prevy dgoal"
        ).split()
    ]
)

#: Base of the graded fitness of infeasible candidates (far below any feasible value).
INFEASIBLE = -1e6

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
        Predicted centres, m.
    """
    n = len(obstacles)
    if n == 0:
        return np.zeros((frames, 0, 2))
    kernel = _kernel()
    if kernel is not None:
        out = np.empty((frames, n, 2))
        pos = np.ascontiguousarray(obstacles.positions, dtype=float)
        vel = np.ascontiguousarray(obstacles.velocities, dtype=float)
        rad = np.ascontiguousarray(obstacles.radii, dtype=float)
        kernel.predict(
            n,
            pos.ctypes.data,
            vel.ctypes.data,
            rad.ctypes.data,
            bounds.xmin,
            bounds.xmax,
            bounds.ymin,
            bounds.ymax,
            h,
            frames,
            out.ctypes.data,
        )
        return out
    return predict_obstacles_numpy(obstacles, bounds, h, frames)


def predict_obstacles_numpy(
    obstacles: ObstacleSet, bounds: Bounds, h: float, frames: int
) -> np.ndarray:
    """numpy form of :func:`predict_obstacles` (the reference the tests compare with)."""
    n = len(obstacles)
    if n == 0:
        return np.zeros((frames, 0, 2))
    r = obstacles.radii[:, None]
    lo = np.array([bounds.xmin, bounds.ymin]) + r
    hi = np.array([bounds.xmax, bounds.ymax]) - r
    span = np.maximum(hi - lo, 1e-12)
    t = (h * np.arange(1, frames + 1))[:, None, None]
    unfolded = obstacles.positions - lo + obstacles.velocities * t
    k = np.floor(unfolded / span)
    rest = unfolded - k * span
    folded = np.where(np.mod(k, 2.0) == 1.0, span - rest, rest)
    return np.clip(lo + folded, lo, hi)


def reference_coefficients(period: int, count: int, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 12 over the horizon when the planner repeats one candidate ``c``.

    ``v_ref,j = A[j] c + Bm[j] @ buffer`` for frame ``j = 0 .. frames-1``, where
    ``buffer`` holds the filter's past samples, newest first, ``count`` of them.

    Returns
    -------
    A : numpy.ndarray, shape (frames,)
    Bm : numpy.ndarray, shape (frames, period)
    """
    w = reference_weights(period)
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


@dataclass(frozen=True)
class RolloutProblem:
    """Everything one decision's rollouts need, packed for both backends.

    Build it with :meth:`build`.

    Parameters
    ----------
    params : numpy.ndarray, shape (len(PARAMS),)
    ref_a : numpy.ndarray, shape (N,)
    ref_b : numpy.ndarray, shape (N, 2)
    obstacle_positions : numpy.ndarray, shape (N, n, 2)
        Predicted centres at frames 1..N, m.
    obstacle_table : numpy.ndarray, shape (n, 2)
        Per obstacle: radius (m) and the largest margin it may ask (m): the
        footprint's clearance to it now less ``margin_shrink``, at least 0.
    """

    params: np.ndarray
    ref_a: np.ndarray
    ref_b: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_table: np.ndarray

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
        return self.horizon + int(self.params[_PI["tail"]])

    @staticmethod
    def static_params(
        loop: LoopModel, settings: RolloutConfig, planner: PlannerConfig | None = None
    ) -> np.ndarray:
        """The entries of :data:`PARAMS` fixed by the configuration (the rest are NaN)."""
        planner = planner if planner is not None else PlannerConfig()
        sp, st, veh = loop.speed, loop.steering, loop.vehicle
        values = {
            "h": loop.frame_period,
            "tf": sp.derivative_time_constant,
            "umax": sp.u_max,
            "umin": sp.u_min,
            "aw": float(sp.anti_windup == "conditional"),
            "adapt": float(sp.adaptive),
            "eta0": sp.learning_rates[0],
            "eta1": sp.learning_rates[1],
            "eta2": sp.learning_rates[2],
            "lo0": sp.kp_bounds[0],
            "lo1": sp.ki_bounds[0],
            "lo2": sp.kd_bounds[0],
            "hi0": sp.kp_bounds[1],
            "hi1": sp.ki_bounds[1],
            "hi2": sp.kd_bounds[1],
            "es": sp.error_scale,
            "thr": st.brake_threshold,
            "kb": st.brake_gain,
            "bmax": st.brake_torque_max,
            "vmin": st.v_ref_min,
            "meff": veh.m_eff,
            "rw": veh.r_w,
            "bv": veh.b_v,
            "froll": veh.rolling_force,
            "wmax": veh.w_max,
            "tau": veh.tau_steer,
            "m0": settings.margin,
            "kv": settings.margin_per_speed,
            "wm": settings.wall_margin,
            "cap": settings.slack_cap,
            "brake": float(loop.brake_torque),
            "tail": float(settings.tail),
            "tstep": float(settings.tail_step),
            "alpha": planner.weights[0],
            "beta": planner.weights[1],
            "gamma": planner.weights[2],
            "vmax": planner.v_max,
            "wc": settings.clearance_weight,
        }
        out = np.full(len(PARAMS), np.nan)
        for name, val in values.items():
            out[_PI[name]] = val
        return out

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
        static: np.ndarray | None = None,
        repulsion_dir: np.ndarray | None = None,
        previous_dir: np.ndarray | None = None,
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
        static : numpy.ndarray, optional
            :meth:`static_params` of ``loop`` and ``settings`` (computed when None).
        repulsion_dir, previous_dir : numpy.ndarray, shape (2,), optional
            Unit vectors of the repulsion Eq. 1 and of the previous output
            for the fitness (zero: undefined; None: zero).
        """
        n_h = settings.horizon
        if coefficients is None:
            coefficients = reference_coefficients(loop.reference.period, state.ref_count, n_h)
        a, bm = coefficients
        params = (static if static is not None else cls.static_params(loop, settings)).copy()
        fa, fb = float(half_extents[0]), float(half_extents[1])
        cp, sn = abs(math.cos(state.psi)), abs(math.sin(state.psi))
        ex, ey = fa * cp + fb * sn, fa * sn + fb * cp
        sens = state.sensitivity
        if not math.isfinite(sens):
            sens = _nominal_sensitivity(loop)
        gains, phi = state.gains, state.phi_prev
        params[_DYNAMIC] = (
            float(position[0]),
            float(position[1]),
            max(float(state.speed), 0.0),
            state.course,
            state.psi,
            gains[0],
            gains[1],
            gains[2],
            state.integral,
            state.deriv,
            state.e_prev,
            state.r_prev,
            float(state.sat_prev),
            phi[0],
            phi[1],
            phi[2],
            state.last_delta_cmd,
            sens,
            float(goal_center[0]),
            float(goal_center[1]),
            float(goal_half[0]),
            float(goal_half[1]),
            bounds.xmin + ex,
            bounds.xmax - ex,
            bounds.ymin + ey,
            bounds.ymax - ey,
            fa,
            fb,
            math.hypot(fa, fb),
            *(repulsion_dir if repulsion_dir is not None else (0.0, 0.0)),
            *(previous_dir if previous_dir is not None else (0.0, 0.0)),
            math.hypot(goal_center[0] - position[0], goal_center[1] - position[1]),
        )
        ref_b = bm @ state.ref_buffer
        # a margin never asks for more clearance than the robot has now (less a shrink)
        shrink = settings.margin_shrink
        wall_now = min(
            position[0] - (bounds.xmin + ex),
            bounds.xmax - ex - position[0],
            position[1] - (bounds.ymin + ey),
            bounds.ymax - ey - position[1],
        )
        params[_PI["wm"]] = min(settings.wall_margin, max(wall_now - shrink, 0.0))
        n = len(obstacles)
        if n:
            opos = predict_obstacles(obstacles, bounds, loop.frame_period, n_h + settings.tail)
            table = np.empty((n, 2))
            table[:, 0] = obstacles.radii
            d = obstacles.positions - position
            c, sn = math.cos(state.psi), math.sin(state.psi)
            qx = np.abs(c * d[:, 0] + sn * d[:, 1]) - fa
            qy = np.abs(-sn * d[:, 0] + c * d[:, 1]) - fb
            now = (
                np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
                + np.minimum(np.maximum(qx, qy), 0.0)
                - obstacles.radii
            )
            table[:, 1] = np.maximum(now - shrink, 0.0)
        else:
            opos, table = np.zeros((n_h + settings.tail, 0, 2)), np.zeros((0, 2))
        return cls(params, a, ref_b, opos, table)


# --------------------------------------------------------------------------- numpy reference
def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rollout_numpy(
    problem: RolloutProblem,
    candidates: np.ndarray,
    *,
    brake: bool = False,
    full: bool = True,
    trajectory: bool = False,
) -> RolloutResult:
    """Reference implementation of the rollout (see the module docstring).

    Parameters
    ----------
    problem : RolloutProblem
    candidates : numpy.ndarray, shape (K, 2)
        Planner outputs held over the horizon, m/s (ignored when ``brake``).
    brake : bool
        Roll out the emergency brake instead of the candidates.
    full : bool
        Judge the whole horizon; when False a candidate may stop at its first
        violation (the numpy backend always judges the whole horizon, the
        judged values that matter for feasibility are the same).
    trajectory : bool
        Also return the predicted ``x, y, v, course`` per frame.

    Returns
    -------
    RolloutResult
    """
    p = problem.params
    g = {name: p[i] for name, i in _PI.items()}
    cand = np.asarray(candidates, dtype=float).reshape(-1, 2)
    k_n, n_h = len(cand), problem.horizon
    h = g["h"]
    meff, rw, bv, froll = g["meff"], g["rw"], g["bv"], g["froll"]
    q = math.exp(-bv / meff * h)
    wt = g["wmax"] * g["tau"]
    servo_q = math.exp(-h / g["tau"])
    wh = g["wmax"] * h
    psi = g["psi"]
    cpsi, spsi = math.cos(psi), math.sin(psi)

    x = np.full(k_n, g["x0"])
    y = np.full(k_n, g["y0"])
    v = np.full(k_n, g["v0"])
    chi = np.full(k_n, g["chi0"])
    gains = np.tile([g["kp"], g["ki"], g["kd"]], (k_n, 1))
    integ = np.full(k_n, g["I0"])
    deriv = np.full(k_n, g["D0"])
    e_prev = np.full(k_n, g["e0"])
    r_prev = np.full(k_n, g["r0"])
    sat_prev = np.full(k_n, g["sat0"] != 0.0)
    phi = np.tile([g["phi0"], g["phi1"], g["phi2"]], (k_n, 1))
    ldc = np.full(k_n, g["dc0"])
    eta = np.array([g["eta0"], g["eta1"], g["eta2"]])
    lo = np.array([g["lo0"], g["lo1"], g["lo2"]])
    hi = np.array([g["hi0"], g["hi1"], g["hi2"]])
    tf, umax, umin = g["tf"], g["umax"], g["umin"]

    n_tail, t_step = int(g["tail"]), max(int(g["tstep"]), 1)
    total = n_h + n_tail
    big = float(total + 1)
    first_v = np.full(k_n, big)
    first_c = np.full(k_n, big)
    n_contact = np.zeros(k_n)
    min_slack = np.full(k_n, g["cap"])
    reached = np.full(k_n, big)
    active = np.ones(k_n, dtype=bool)
    x_end, y_end, v_end, chi_end = x.copy(), y.copy(), v.copy(), chi.copy()
    used = np.zeros(k_n)
    traj = np.full((k_n, n_h, 4), np.nan) if trajectory else None
    opos = problem.obstacle_positions
    orad, ocap = problem.obstacle_table[:, 0], problem.obstacle_table[:, 1]

    def judge_at(x, y, v, j):
        """Slack (m) and contact of footprints at (x, y) moving at v, frame j + 1."""
        wall = np.minimum(
            np.minimum(x - g["xlo"], g["xhi"] - x), np.minimum(y - g["ylo"], g["yhi"] - y)
        )
        slack = wall - g["wm"]
        contact = wall < 0.0
        if len(orad):
            m = g["m0"] + g["kv"] * v
            dx = opos[j, :, 0][None, :] - x[:, None]
            dy = opos[j, :, 1][None, :] - y[:, None]
            lx = cpsi * dx + spsi * dy
            ly = -spsi * dx + cpsi * dy
            qx = np.abs(lx) - g["fa"]
            qy = np.abs(ly) - g["fb"]
            sdf = (
                np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
                + np.minimum(np.maximum(qx, qy), 0.0)
                - orad[None, :]
            )
            contact = contact | (sdf <= 0.0).any(axis=1)
            slack = np.minimum(slack, (sdf - np.minimum(m[:, None], ocap[None, :])).min(axis=1))
        return slack, contact

    for j in range(n_h):
        if brake:
            drive = np.zeros(k_n)
            brk = np.full(k_n, g["brake"])
            e_servo = g["chi0"] - chi
        else:
            vr = problem.ref_a[j] * cand + problem.ref_b[j]
            r = np.sqrt(vr[:, 0] ** 2 + vr[:, 1] ** 2)
            has_r = ~np.isnan(r_prev)
            if g["adapt"] != 0.0:
                upd = has_r & ~sat_prev
                ea = r_prev - v
                grad = (ea / g["es"] ** 2 * -g["sens"])[:, None] * phi
                gains = np.where(upd[:, None], np.clip(gains - eta * grad, lo, hi), gains)
            kp, ki, kd = gains[:, 0], gains[:, 1], gains[:, 2]
            e = r - v
            deriv = (tf * deriv + (e - e_prev)) / (tf + h)
            i_new = integ + h * e
            u_raw = kp * e + ki * i_new + kd * deriv
            if g["aw"] != 0.0:
                wind = ((u_raw > umax) & (e > 0.0)) | ((u_raw < umin) & (e < 0.0))
                i_new = np.where(wind, integ, i_new)
                u_raw = kp * e + ki * i_new + kd * deriv
            u = np.clip(u_raw, umin, umax)
            sat = u != u_raw
            last_di = i_new - integ
            integ = i_new
            phi = np.column_stack([e, i_new, deriv])
            e_prev, r_prev, sat_prev = e, r, sat
            drive_req = np.maximum(u, 0.0) / N_WHEELS
            brake_spd = np.maximum(-u, 0.0) / N_WHEELS
            # steering
            hold = r < g["vmin"]
            err = _wrap(np.arctan2(vr[:, 1], vr[:, 0]) - chi)
            held = np.where(np.isnan(ldc), chi - psi, ldc)
            dcmd = np.where(hold, held, chi + err - psi)
            braking = ~hold & (np.abs(err) > g["thr"])
            brake_st = np.where(braking, np.minimum(g["kb"] * np.abs(v), g["bmax"]), 0.0)
            ldc = dcmd
            e_servo = np.where(hold, held + psi - chi, err)
            # combine + report_applied
            brk = np.maximum(np.maximum(brake_spd, brake_st), 0.0)
            drive = np.where(braking, 0.0, np.maximum(drive_req, 0.0))
            u_app = N_WHEELS * (drive - brk)
            gap = u - u_app
            differs = np.abs(gap) > 1e-9 * np.maximum(1.0, np.abs(u))
            sat_prev = sat_prev | differs
            undo = differs & (last_di != 0.0) & (np.sign(last_di) == np.sign(gap))
            integ = np.where(undo, integ - last_di, integ)
            phi[:, 1] = np.where(undo, integ, phi[:, 1])
        # plant: speed
        f_d = N_WHEELS * drive / rw
        f_r = N_WHEELS * brk / rw + froll
        v_inf = (f_d - f_r) / bv
        v_lin = v_inf + (v - v_inf) * q
        stop = v_lin < 0.0
        dist_go = v_inf * h + (v - v_inf) * (1.0 - q) * meff / bv
        t0 = h * v / np.where(stop, v - v_lin, 1.0)
        dist = np.where(stop, 0.5 * v * t0, dist_go)
        v_new = np.where(stop, 0.0, v_lin)
        # plant: steering servo, exact
        z0 = e_servo / wt
        lin = np.abs(z0) > 20.0
        z0s = np.where(lin, 0.0, z0)
        e1 = np.where(
            lin, e_servo - np.copysign(wh, e_servo), wt * np.arcsinh(np.sinh(z0s) * servo_q)
        )
        chi_new = chi + (e_servo - e1)
        chi_mid = 0.5 * (chi + chi_new)
        x = x + dist * np.cos(chi_mid)
        y = y + dist * np.sin(chi_mid)
        v, chi = v_new, chi_new
        if traj is not None:
            traj[active, j] = np.column_stack([x, y, v, chi])[active]
        # judgement at t_{j+1}
        in_goal = (np.abs(x - g["gx"]) <= g["ghx"]) & (np.abs(y - g["gy"]) <= g["ghy"])
        reached = np.where(active & in_goal, j + 1.0, reached)
        judge = active & ~in_goal
        slack, contact = judge_at(x, y, v, j)
        first_v = np.where(judge & (slack < 0.0) & (first_v > total), j + 1.0, first_v)
        first_c = np.where(judge & contact & (first_c > total), j + 1.0, first_c)
        n_contact += judge & contact
        min_slack = np.where(judge, np.minimum(min_slack, slack), min_slack)
        x_end = np.where(active, x, x_end)
        y_end = np.where(active, y, y_end)
        v_end = np.where(active, v, v_end)
        chi_end = np.where(active, chi, chi_end)
        used = np.where(active, j + 1.0, used)
        active &= ~in_goal
        if not active.any():
            break
    # tail: straight on at the final speed and course, judged every t_step frames
    ux_end, uy_end = np.cos(chi_end), np.sin(chi_end)
    for step in range(t_step, n_tail + 1, t_step):
        if not active.any():
            break
        j = n_h + step - 1
        x = x_end + v_end * ux_end * (step * h)
        y = y_end + v_end * uy_end * (step * h)
        in_goal = (np.abs(x - g["gx"]) <= g["ghx"]) & (np.abs(y - g["gy"]) <= g["ghy"])
        reached = np.where(active & in_goal, j + 1.0, reached)
        judge = active & ~in_goal
        slack, contact = judge_at(x, y, v_end, j)
        first_v = np.where(judge & (slack < 0.0) & (first_v > total), j + 1.0, first_v)
        first_c = np.where(judge & contact & (first_c > total), j + 1.0, first_c)
        n_contact += t_step * (judge & contact)
        min_slack = np.where(judge, np.minimum(min_slack, slack), min_slack)
        active &= ~in_goal
    min_slack = np.minimum(min_slack, g["cap"])

    # fitness (as the kernel computes it)
    def togo(px, py, course, dist):
        gdx, gdy = g["gx"] - px, g["gy"] - py
        cc, sc = np.cos(course), np.sin(course)
        ang = np.where(
            dist > 0.0, np.abs(np.arctan2(cc * gdy - sc * gdx, cc * gdx + sc * gdy)), 0.0
        )
        return dist / g["vmax"] + ang / g["wmax"]

    togo0 = togo(g["x0"], g["y0"], g["chi0"], g["dgoal"])
    togo_end = togo(x_end, y_end, chi_end, np.hypot(g["gx"] - x_end, g["gy"] - y_end))
    togo_end = np.where(reached <= n_h, 0.0, togo_end)  # the tail does not count as progress
    g_term = (togo0 - togo_end) / (np.maximum(used, 1.0) * h)
    dx, dy = x_end - g["x0"], y_end - g["y0"]
    dn = np.sqrt(dx * dx + dy * dy)
    s_term = np.where(dn > 1e-9, (dx * g["repx"] + dy * g["repy"]) / np.maximum(dn, 1e-300), 0.0)
    cn = np.sqrt(cand[:, 0] ** 2 + cand[:, 1] ** 2)
    cdot = cand[:, 0] * g["prevx"] + cand[:, 1] * g["prevy"]
    c_term = np.where(cn > 0.0, np.clip(cdot / np.maximum(cn, 1e-300), -1.0, 1.0), 0.0)
    fit = (
        g["alpha"] * s_term
        + g["beta"] * g_term
        + g["gamma"] * c_term
        + g["wc"] * (min_slack / g["cap"] - 1.0)
    )
    graded = INFEASIBLE + 1e3 * first_v + np.clip(min_slack, -1.0, 1.0) + 1e-3 * fit
    fit = np.where(first_v > total, fit, graded)
    table = np.column_stack(
        [first_v, first_c, n_contact, min_slack, reached, x_end, y_end, v_end, used, fit]
    )
    return RolloutResult(table, traj)


# --------------------------------------------------------------------------- compiled kernel
KERNEL_SOURCE = r"""
/* Closed-loop rollout of candidate planner outputs (gaavoid_cosim.controllers.rollout).
   Same arithmetic as rollout_numpy; parameter order = PARAMS. */
#include <math.h>
#include <stddef.h>

enum {
  P_H, P_X0, P_Y0, P_V0, P_CHI0, P_PSI,
  P_KP, P_KI, P_KD, P_I0, P_D0, P_E0, P_R0, P_SAT0, P_PHI0, P_PHI1, P_PHI2, P_DC0,
  P_TF, P_UMAX, P_UMIN, P_AW, P_ADAPT, P_ETA0, P_ETA1, P_ETA2,
  P_LO0, P_LO1, P_LO2, P_HI0, P_HI1, P_HI2, P_ES, P_SENS,
  P_THR, P_KB, P_BMAX, P_VMIN,
  P_MEFF, P_RW, P_BV, P_FROLL, P_WMAX, P_TAU,
  P_GX, P_GY, P_GHX, P_GHY,
  P_XLO, P_XHI, P_YLO, P_YHI,
  P_FA, P_FB, P_CIRC,
  P_M0, P_KV, P_WM, P_CAP, P_BRAKE, P_TAIL, P_TSTEP,
  P_ALPHA, P_BETA, P_GAMMA, P_REPX, P_REPY, P_PREVX, P_PREVY, P_VMAX, P_WC, P_DGOAL,
  P_COUNT
};
enum { O_FV, O_FC, O_NC, O_MS, O_RF, O_XE, O_YE, O_VE, O_FU, O_FIT, O_COUNT };

int gaavoid_rollout_counts(int which) { return which == 0 ? P_COUNT : O_COUNT; }

#define MAXD(a, b) ((a) > (b) ? (a) : (b))
#define INFEASIBLE (-1e6)
#define MIND(a, b) ((a) < (b) ? (a) : (b))

static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* cos and sin of a small angle a (|a| <= 0.08 rad: error < 1e-15), else libm */
static void small_sincos(double a, double *c, double *s) {
  if (fabs(a) > 0.08) { *c = cos(a); *s = sin(a); return; }
  const double a2 = a * a;
  *s = a * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0))));
  *c = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0)));
}

/* atan2(y, x); a series when |y| <= 0.1 x (|error| < 1e-17), else libm */
static double fast_atan2(double y, double x) {
  if (x > 0.0 && fabs(y) <= 0.1 * x) {
    const double t = y / x, t2 = t * t;
    return t * (1.0 + t2 * (-1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (-1.0 / 7.0 + t2 * (1.0 / 9.0
           + t2 * (-1.0 / 11.0 + t2 * (1.0 / 13.0 + t2 * (-1.0 / 15.0))))))));
  }
  return atan2(y, x);
}

/* asinh(q sinh(z)) for 0 < q < 1: series when |z| <= 0.1 (|error| < 1e-17), else libm */
static double servo_z(double z, double q) {
  if (fabs(z) <= 0.1) {
    const double z2 = z * z;
    const double sh = z * (1.0 + z2 * (1.0 / 6.0 + z2 * (1.0 / 120.0 + z2 * (1.0 / 5040.0
                      + z2 * (1.0 / 362880.0)))));
    const double y = q * sh, y2 = y * y;
    return y * (1.0 + y2 * (-1.0 / 6.0 + y2 * (3.0 / 40.0 + y2 * (-5.0 / 112.0
           + y2 * (35.0 / 1152.0)))));
  }
  return asinh(sinh(z) * q);
}

/* State of one candidate along its rollout. */
typedef struct {
  double x, y, v, chi, ux, uy;          /* plant: centre, speed, course and its unit vector */
  double kp, ki, kd, I, D, ep, rp;      /* speed PID */
  double phi0, phi1, phi2, ldc;         /* adaptation regressor, last steering command */
  double fv, fc, nc, ms, rf, xe, ye, ve, fu;
  int satp, alive;
} cand_state;

/* What a judgement needs besides the position. */
typedef struct {
  double cpsi, spsi, xlo, xhi, ylo, yhi, fa, fb, circ, m0, kv, wm, cap;
  int total;
} geometry;

/* Walls and obstacles at one predicted frame (1-based index `frame`): updates the
   first violation, first contact, frames in contact and smallest slack of c. */
static void judge(const geometry *g, double x, double y, double v, const double *op,
                  const double *orad, int n_obs, int frame, cand_state *c) {
  const double wall = MIND(MIND(x - g->xlo, g->xhi - x), MIND(y - g->ylo, g->yhi - y));
  double slack = wall - g->wm;
  int contact = wall < 0.0;
  const double m = g->m0 + g->kv * v;
  const double reach = g->circ + m + g->cap;
  for (int i = 0; i < n_obs; ++i) {
    const double rad = orad[2 * i], mi = MIND(m, orad[2 * i + 1]);
    const double dx = op[2 * i] - x, dy = op[2 * i + 1] - y, lim = rad + reach;
    if (dx * dx + dy * dy > lim * lim) continue;
    const double lx = g->cpsi * dx + g->spsi * dy, ly = -g->spsi * dx + g->cpsi * dy;
    const double qx = fabs(lx) - g->fa, qy = fabs(ly) - g->fb;
    const double ox = MAXD(qx, 0.0), oy = MAXD(qy, 0.0);
    const double sdf = sqrt(ox * ox + oy * oy) + MIND(MAXD(qx, qy), 0.0) - rad;
    if (sdf <= 0.0) contact = 1;
    if (sdf - mi < slack) slack = sdf - mi;
  }
  if (slack < 0.0 && c->fv > g->total) c->fv = frame;
  if (contact) { if (c->fc > g->total) c->fc = frame; c->nc += 1.0; }
  if (slack < c->ms) c->ms = slack;
}

int gaavoid_rollout(int K, const double *restrict cand, int N, const double *restrict ref_a,
                    const double *restrict ref_b, const double *restrict P, int n_obs,
                    const double *restrict opos, const double *restrict orad, int brake_mode,
                    int full, double *restrict out, double *restrict traj) {
  if (K <= 0) return 0;
  const double h = P[P_H], psi = P[P_PSI];
  const double cpsi = cos(psi), spsi = sin(psi);
  const double meff = P[P_MEFF], rw = P[P_RW], bv = P[P_BV], froll = P[P_FROLL];
  const double q = exp(-bv / meff * h), dq = (1.0 - q) * meff / bv;
  const double f_per_tau = 4.0 / rw, inv_bv = 1.0 / bv;
  const double wt = P[P_WMAX] * P[P_TAU], inv_wt = 1.0 / wt;
  const double servo_q = exp(-h / P[P_TAU]), wh = P[P_WMAX] * h;
  const double tf = P[P_TF], umax = P[P_UMAX], umin = P[P_UMIN];
  const double inv_tfh = 1.0 / (tf + h);
  const int aw = P[P_AW] != 0.0, adapt = P[P_ADAPT] != 0.0;
  const double g_es = -P[P_SENS] / (P[P_ES] * P[P_ES]);
  const double eta0 = P[P_ETA0], eta1 = P[P_ETA1], eta2 = P[P_ETA2];
  const double lo0 = P[P_LO0], lo1 = P[P_LO1], lo2 = P[P_LO2];
  const double hi0 = P[P_HI0], hi1 = P[P_HI1], hi2 = P[P_HI2];
  const double thr = P[P_THR], kb = P[P_KB], bmax = P[P_BMAX], vmin = P[P_VMIN];
  const double gx = P[P_GX], gy = P[P_GY], ghx = P[P_GHX], ghy = P[P_GHY];
  const double xlo = P[P_XLO], xhi = P[P_XHI], ylo = P[P_YLO], yhi = P[P_YHI];
  const double fa = P[P_FA], fb = P[P_FB], circ = P[P_CIRC];
  const double m0 = P[P_M0], kv = P[P_KV], wm = P[P_WM], cap = P[P_CAP], brake_e = P[P_BRAKE];
  const double x0 = P[P_X0], y0 = P[P_Y0], chi0 = P[P_CHI0];
  const int n_tail = (int)P[P_TAIL], t_step = P[P_TSTEP] >= 1.0 ? (int)P[P_TSTEP] : 1;
  const int total = N + n_tail;
  const double big = (double)(total + 1);
  const geometry G = {cpsi, spsi, xlo, xhi, ylo, yhi, fa, fb, circ, m0, kv, wm, cap, total};
  /* time to go: distance at v_max plus the turn toward the goal at w_max */
  const double vmax = P[P_VMAX], wmax = P[P_WMAX];
  const double g0x = gx - x0, g0y = gy - y0;
  const double a0 = P[P_DGOAL] > 0.0 ? fabs(atan2(cos(chi0) * g0y - sin(chi0) * g0x,
                                                    cos(chi0) * g0x + sin(chi0) * g0y)) : 0.0;
  const double togo0 = P[P_DGOAL] / vmax + a0 / wmax;
  cand_state st[K];
  for (int k = 0; k < K; ++k) {
    cand_state *c = &st[k];
    c->x = x0; c->y = y0; c->v = P[P_V0]; c->chi = chi0; c->ux = cos(chi0); c->uy = sin(chi0);
    c->kp = P[P_KP]; c->ki = P[P_KI]; c->kd = P[P_KD];
    c->I = P[P_I0]; c->D = P[P_D0]; c->ep = P[P_E0]; c->rp = P[P_R0];
    c->phi0 = P[P_PHI0]; c->phi1 = P[P_PHI1]; c->phi2 = P[P_PHI2]; c->ldc = P[P_DC0];
    c->fv = big; c->fc = big; c->nc = 0.0; c->ms = cap; c->rf = big;
    c->xe = x0; c->ye = y0; c->ve = c->v; c->fu = 0.0;
    c->satp = P[P_SAT0] != 0.0; c->alive = 1;
  }
  int n_alive = K;
  /* frames outer, candidates inner: independent candidates overlap in the CPU */
  for (int j = 0; j < N && n_alive > 0; ++j) {
    const double ra = ref_a[j], rbx = ref_b[2 * j], rby = ref_b[2 * j + 1];
    for (int k = 0; k < K; ++k) {
      cand_state *c = &st[k];
      if (!c->alive) continue;
      double v = c->v, chi = c->chi, ux = c->ux, uy = c->uy;
      double drive, brk, es;
      if (brake_mode) {
        drive = 0.0;
        brk = brake_e;
        es = chi0 - chi;
      } else {
        const double vrx = ra * cand[2 * k] + rbx, vry = ra * cand[2 * k + 1] + rby;
        const double r = sqrt(vrx * vrx + vry * vry);
        double kp = c->kp, ki = c->ki, kd = c->kd;
        if (!isnan(c->rp) && adapt && !c->satp) {
          const double g = (c->rp - v) * g_es;
          kp = clampd(kp - eta0 * g * c->phi0, lo0, hi0);
          ki = clampd(ki - eta1 * g * c->phi1, lo1, hi1);
          kd = clampd(kd - eta2 * g * c->phi2, lo2, hi2);
          c->kp = kp; c->ki = ki; c->kd = kd;
        }
        const double e = r - v, I = c->I;
        const double D = (tf * c->D + (e - c->ep)) * inv_tfh;
        double inew = I + h * e;
        double uraw = kp * e + ki * inew + kd * D;
        if (aw && ((uraw > umax && e > 0.0) || (uraw < umin && e < 0.0))) {
          inew = I;
          uraw = kp * e + ki * inew + kd * D;
        }
        const double u = clampd(uraw, umin, umax);
        const double ldi = inew - I;
        c->I = inew; c->D = D;
        c->phi0 = e; c->phi1 = inew; c->phi2 = D;
        c->ep = e; c->rp = r; c->satp = u != uraw;
        const double drive_req = MAXD(u, 0.0) * 0.25, brake_spd = MAXD(-u, 0.0) * 0.25;
        int braking = 0;
        double brake_st = 0.0;
        if (r < vmin) {
          const double held = isnan(c->ldc) ? chi - psi : c->ldc;
          c->ldc = held;
          es = held + psi - chi;
        } else {
          /* course error wrap(atan2(v_ref) - chi), from the course's unit vector */
          const double err = fast_atan2(ux * vry - uy * vrx, ux * vrx + uy * vry);
          c->ldc = chi + err - psi;
          braking = fabs(err) > thr;
          if (braking) brake_st = MIND(kb * fabs(v), bmax);
          es = err;
        }
        brk = MAXD(MAXD(brake_spd, brake_st), 0.0);
        drive = braking ? 0.0 : MAXD(drive_req, 0.0);
        const double gap = u - 4.0 * (drive - brk);
        if (fabs(gap) > 1e-9 * MAXD(1.0, fabs(u))) {
          c->satp = 1;
          if (ldi != 0.0 && (ldi > 0.0) == (gap > 0.0)) { c->I -= ldi; c->phi1 = c->I; }
        }
      }
      /* plant: speed */
      const double fd = f_per_tau * drive, fr = f_per_tau * brk + froll;
      const double vinf = (fd - fr) * inv_bv, vlin = vinf + (v - vinf) * q;
      double dist;
      if (vlin < 0.0) {
        dist = 0.5 * v * (h * v / (v - vlin));
        v = 0.0;
      } else {
        dist = vinf * h + (v - vinf) * dq;
        v = vlin;
      }
      /* plant: steering servo, exact; position along the mean course of the frame */
      const double z0 = es * inv_wt;
      const double e1 = fabs(z0) > 20.0 ? es - copysign(wh, es) : wt * servo_z(z0, servo_q);
      const double turn = es - e1;
      double ch, sh;
      small_sincos(0.5 * turn, &ch, &sh);
      const double mx = ux * ch - uy * sh, my = ux * sh + uy * ch;
      const double x = c->x + dist * mx, y = c->y + dist * my;
      c->x = x; c->y = y; c->v = v; c->chi = chi + turn;
      c->ux = mx * ch - my * sh; c->uy = mx * sh + my * ch;
      if (traj) {
        double *tr = traj + ((size_t)k * N + j) * 4;
        tr[0] = x; tr[1] = y; tr[2] = v; tr[3] = c->chi;
      }
      c->xe = x; c->ye = y; c->ve = v; c->fu = j + 1;
      if (fabs(x - gx) <= ghx && fabs(y - gy) <= ghy) {
        c->rf = j + 1;
        c->alive = 0;
        --n_alive;
        continue;
      }
      /* judgement at t_{j+1} */
      judge(&G, x, y, v, opos + (size_t)j * n_obs * 2, orad, n_obs, j + 1, c);
      if (!full && c->fv <= total) { c->alive = 0; --n_alive; }
    }
  }
  /* tail: straight on at the final speed and course, judged every t_step frames */
  for (int step = t_step; step <= n_tail && n_alive > 0; step += t_step) {
    const int j = N + step - 1;
    const double *op = opos + (size_t)j * n_obs * 2;
    for (int k = 0; k < K; ++k) {
      cand_state *c = &st[k];
      if (!c->alive) continue;
      const double x = c->xe + c->ve * c->ux * (step * h), y = c->ye + c->ve * c->uy * (step * h);
      if (fabs(x - gx) <= ghx && fabs(y - gy) <= ghy) {
        c->rf = j + 1;
        c->alive = 0;
        --n_alive;
        continue;
      }
      const double nc0 = c->nc;
      judge(&G, x, y, c->ve, op, orad, n_obs, j + 1, c);
      c->nc = nc0 + (c->nc - nc0) * t_step;
      if (!full && c->fv <= total) { c->alive = 0; --n_alive; }
    }
  }
  for (int k = 0; k < K; ++k) {
    const cand_state *c = &st[k];
    double *o = out + (size_t)k * O_COUNT;
    const double ms = MIND(c->ms, cap);
    o[O_FV] = c->fv; o[O_FC] = c->fc; o[O_NC] = c->nc; o[O_MS] = ms; o[O_RF] = c->rf;
    o[O_XE] = c->xe; o[O_YE] = c->ye; o[O_VE] = c->ve; o[O_FU] = c->fu;
    /* fitness: trajectory S and G, the paper's C on the command, clearance term */
    const double cx = cand[2 * k], cy = cand[2 * k + 1];
    const double gdx = gx - c->xe, gdy = gy - c->ye;
    const double gdist = sqrt(gdx * gdx + gdy * gdy);
    const double cr = c->ux * gdy - c->uy * gdx, dt = c->ux * gdx + c->uy * gdy;
    const double a_end = gdist > 0.0 ? fabs(atan2(cr, dt)) : 0.0;
    const double togo = c->rf <= N ? 0.0 : gdist / vmax + a_end / wmax; /* tail: no progress */
    const double gterm = (togo0 - togo) / (MAXD(c->fu, 1.0) * h);
    const double dx = c->xe - x0, dy = c->ye - y0, dn = sqrt(dx * dx + dy * dy);
    const double sterm = dn > 1e-9 ? (dx * P[P_REPX] + dy * P[P_REPY]) / dn : 0.0;
    const double cn = sqrt(cx * cx + cy * cy);
    const double cdot = cx * P[P_PREVX] + cy * P[P_PREVY];
    const double cterm = cn > 0.0 ? clampd(cdot / cn, -1.0, 1.0) : 0.0;
    const double f = P[P_ALPHA] * sterm + P[P_BETA] * gterm + P[P_GAMMA] * cterm
                     + P[P_WC] * (ms / cap - 1.0);
    /* infeasible: graded far below every feasible value, by the first violation, then slack */
    o[O_FIT] = c->fv > total ? f : INFEASIBLE + 1e3 * c->fv + clampd(ms, -1.0, 1.0) + 1e-3 * f;
  }
  return 0;
}

/* Obstacle centres at t = h .. N h, straight lines folded back into the plane (walls bounce). */
int gaavoid_predict(int n, const double *pos, const double *vel, const double *rad,
                    double xmin, double xmax, double ymin, double ymax, double h, int N,
                    double *out) {
  for (int i = 0; i < n; ++i) {
    const double lo[2] = {xmin + rad[i], ymin + rad[i]};
    const double hi[2] = {xmax - rad[i], ymax - rad[i]};
    for (int a = 0; a < 2; ++a) {
      const double span = MAXD(hi[a] - lo[a], 1e-12);
      for (int j = 0; j < N; ++j) {
        const double u = pos[2 * i + a] - lo[a] + vel[2 * i + a] * (h * (j + 1));
        const double k = floor(u / span), rest = u - k * span;
        const double f = fmod(k, 2.0) != 0.0 ? span - rest : rest;
        out[((size_t)j * n + i) * 2 + a] = MIND(MAXD(lo[a] + f, lo[a]), hi[a]);
      }
    }
  }
  return 0;
}
"""

_LIB_LOCK = threading.Lock()
_LIB: list[object] = []  # [ctypes function] once loaded, [None] once failed


def _cache_dir() -> Path:
    """``$GAAVOID_CACHE``, else ``$XDG_CACHE_HOME/gaavoid_cosim`` or ``~/.cache/gaavoid_cosim``."""
    own = os.environ.get("GAAVOID_CACHE")
    if own:
        return Path(own)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "gaavoid_cosim"


def _compile() -> Path:
    cc = os.environ.get("CC", "cc")
    flags = ["-O2", "-shared", "-fPIC", "-fno-math-errno"]
    digest = hashlib.sha256((KERNEL_SOURCE + cc + " ".join(flags)).encode()).hexdigest()[:16]
    target = _cache_dir() / f"rollout-{digest}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / "rollout.c"
        src.write_text(KERNEL_SOURCE)
        lib = Path(tmp) / "rollout.so"
        subprocess.run(
            [cc, *flags, "-o", str(lib), str(src), "-lm"],
            check=True,
            capture_output=True,
            text=True,
        )
        os.replace(lib, target)  # atomic: concurrent processes see a whole file
    return target


class _Kernel:
    """The two C functions, with their ctypes signatures."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        counts = lib.gaavoid_rollout_counts
        counts.restype = ctypes.c_int
        counts.argtypes = [ctypes.c_int]
        if counts(0) != len(PARAMS) or counts(1) != len(OUTPUTS):
            raise RuntimeError("the C kernel and PARAMS/OUTPUTS disagree")
        ptr, cint, dbl = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self.rollout = lib.gaavoid_rollout
        self.rollout.restype = cint
        self.rollout.argtypes = [
            cint,
            ptr,
            cint,
            ptr,
            ptr,
            ptr,
            cint,
            ptr,
            ptr,
            cint,
            cint,
            ptr,
            ptr,
        ]
        self.predict = lib.gaavoid_predict
        self.predict.restype = cint
        self.predict.argtypes = [cint, ptr, ptr, ptr, dbl, dbl, dbl, dbl, dbl, cint, ptr]


def _kernel() -> _Kernel | None:
    """The compiled kernel, or None when it cannot be built here (warns once)."""
    if _LIB:
        return _LIB[0]
    with _LIB_LOCK:
        if _LIB:
            return _LIB[0]
        kernel = None
        try:
            kernel = _Kernel(ctypes.CDLL(str(_compile())))
        except (OSError, subprocess.CalledProcessError, RuntimeError) as exc:
            detail = getattr(exc, "stderr", "") or str(exc)
            warnings.warn(
                f"rollout: the C kernel is not available ({detail.strip()[:200]}); "
                "using the numpy implementation",
                RuntimeWarning,
                stacklevel=3,
            )
        _LIB.append(kernel)
        return kernel


def compiled_available() -> bool:
    """True when the C kernel compiles and loads on this machine."""
    return _kernel() is not None


def _rollout_c(
    kernel: _Kernel, problem: RolloutProblem, cand: np.ndarray, brake: bool, full: bool, traj: bool
) -> RolloutResult:
    k_n, n_h = len(cand), problem.horizon
    out = np.empty((k_n, len(OUTPUTS)))
    tr = np.full((k_n, n_h, 4), np.nan) if traj else None
    kernel.rollout(
        k_n,
        cand.ctypes.data,
        n_h,
        problem.ref_a.ctypes.data,
        problem.ref_b.ctypes.data,
        problem.params.ctypes.data,
        len(problem.obstacle_table),
        problem.obstacle_positions.ctypes.data,
        problem.obstacle_table.ctypes.data,
        int(brake),
        int(full),
        out.ctypes.data,
        None if tr is None else tr.ctypes.data,
    )
    return RolloutResult(out, tr)


def rollout(
    problem: RolloutProblem,
    candidates: np.ndarray,
    *,
    brake: bool = False,
    full: bool = True,
    trajectory: bool = False,
    backend: str = "auto",
) -> RolloutResult:
    """Roll candidates out with the chosen backend (``"auto"``: C when available).

    Parameters are those of :func:`rollout_numpy`.  With ``full=False`` the C
    backend stops a candidate at its first violation, so its
    ``first_contact``, ``contact_frames`` and ``min_slack`` only cover the frames
    up to it; ``first_violation`` is exact either way.
    """
    if backend not in BACKENDS:
        raise ValueError(f"rollout: backend must be one of {BACKENDS}, got {backend!r}")
    cand = np.ascontiguousarray(np.asarray(candidates, dtype=float).reshape(-1, 2))
    if backend != "numpy":
        kernel = _kernel()
        if kernel is not None:
            return _rollout_c(kernel, problem, cand, brake, full, trajectory)
        if backend == "c":
            raise RuntimeError("rollout: the C kernel is not available on this machine")
    return rollout_numpy(problem, cand, brake=brake, full=full, trajectory=trajectory)


# --------------------------------------------------------------------------- evaluator
class RolloutEvaluator(CandidateEvaluator):
    """Judges candidates by their predicted closed-loop trajectory (mode ``"rollout"``).

    Parameters
    ----------
    config : PlannerConfig
        ``weights`` and ``v_max`` are used; the VO settings are not.
    loop : LoopModel, optional
        The controllers and plant between the planner and the world; defaults
        to the default configurations.
    settings : RolloutConfig, optional
        Horizon, margins, clearance term, backend.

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
        self.static_params = RolloutProblem.static_params(self.loop, self.settings, config)
        self.kernel = _kernel() if self.settings.backend != "numpy" else None
        if self.settings.backend == "c" and self.kernel is None:
            raise RuntimeError("RolloutConfig.backend='c' but the C kernel is not available")
        self._out = np.empty((0, len(OUTPUTS)))
        self._out_ptr = 0

    def coefficients(self, count: int, horizon: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cached :func:`reference_coefficients` for ``count`` samples over ``horizon`` frames."""
        n_h = self.settings.horizon if horizon is None else horizon
        co = self._coefficients.get((count, n_h))
        if co is None:
            co = reference_coefficients(self.loop.reference.period, count, n_h)
            self._coefficients[(count, n_h)] = co
        return co

    def output_buffer(self, rows: int) -> tuple[np.ndarray, int]:
        """A reused result buffer of at least ``rows`` rows and its address."""
        if len(self._out) < rows:
            self._out = np.empty((max(rows, 64), len(OUTPUTS)))
            self._out_ptr = self._out.ctypes.data
        return self._out, self._out_ptr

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
            state = LoopState.at_rest(loop, speed=speed, course=course)
        half = inputs.goal_half if inputs.goal_half is not None else np.zeros(2)
        prev = _unit(inputs.previous) if inputs.previous is not None else None
        self._state, self._inputs, self._goal_half, self._prev = state, inputs, half, prev
        self._kernel = ev.kernel
        self._problem = prob = self._build(ev.settings)
        self._args = self._pointers(prob)
        self._h = loop.frame_period
        self._n = ev.settings.horizon
        self._total = prob.frames

    def _build(self, settings: RolloutConfig) -> RolloutProblem:
        ev, inputs, state = self._ev, self._inputs, self._state
        return RolloutProblem.build(
            ev.loop,
            settings,
            state,
            inputs.position,
            inputs.goal,
            self._goal_half,
            inputs.obstacles,
            inputs.bounds,
            np.array([inputs.half_size, inputs.half_size]),
            ev.coefficients(min(state.ref_count, ev.loop.reference.period), settings.horizon),
            ev.static_params,
            repulsion_dir=_unit(repulsion(inputs.position, inputs.obstacles.positions)),
            previous_dir=self._prev,
        )

    def _pointers(self, prob: RolloutProblem) -> tuple | None:
        if self._kernel is None:
            return None
        return (
            prob.horizon,
            prob.ref_a.ctypes.data,
            prob.ref_b.ctypes.data,
            prob.params.ctypes.data,
            len(prob.obstacle_table),
            prob.obstacle_positions.ctypes.data,
            prob.obstacle_table.ctypes.data,
        )

    @property
    def problem(self) -> RolloutProblem:
        """The packed decision."""
        return self._problem

    # ------------------------------------------------------------------ scoring
    def _table(
        self,
        candidates: np.ndarray,
        brake: bool = False,
        full: bool = False,
        problem: RolloutProblem | None = None,
        args: tuple | None = None,
    ) -> np.ndarray:
        """Rollout table of ``candidates`` (K, 2); a view of a reused buffer when compiled."""
        kernel = self._kernel
        if kernel is None:
            prob = problem if problem is not None else self._problem
            return rollout_numpy(prob, candidates, brake=brake, full=full).table
        cand = candidates
        if not (cand.flags.c_contiguous and cand.dtype == np.float64):
            cand = np.ascontiguousarray(cand, dtype=np.float64)
        k_n = len(cand)
        out, out_ptr = self._ev.output_buffer(k_n)
        n_h, pa, pb, pp, n_obs, po, pr = args if args is not None else self._args
        kernel.rollout(
            k_n, cand.ctypes.data, n_h, pa, pb, pp, n_obs, po, pr, brake, full, out_ptr, None
        )
        return out[:k_n]

    def evaluate(self, candidates: np.ndarray) -> Evaluation:
        t = self._table(candidates)
        return Evaluation(t[:, _FIT].copy(), t[:, _FV] > self._total)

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
        t = self._table(cand[:-1], full=True).copy()
        fan_rows = slice(len(population), len(cand) - 1)
        ok_f = t[fan_rows, _FV] > n
        if ok_f.any():
            fit = np.where(ok_f, t[fan_rows, _FIT], -np.inf)
            j = int(np.argmax(fit))
            return fan[j], float(fit[j]), True, "fan", math.inf
        tb = self._table(zero, brake=True, full=True).copy()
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
