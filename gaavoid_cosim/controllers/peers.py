"""Peer planners that replace the GA in the stack: ORCA (through ``pyrvo``), DWA, straight-to-goal.

All have the planner interface of :class:`~gaavoid_cosim.controllers.planner.GAPlanner`
(``reset(seed)``, ``step(t, inputs) -> v``, ``last_decision``), so the stack
drives them through the same reference filter, speed PID and steering
controller: only the decision differs.

ORCA
----
``pyrvo`` (the optional extra ``peers``) wraps the RVO2 library.  Every
decision builds one RVO2 step: the robot is an agent of radius
``robot_radius`` (0.57 m, the footprint's circumscribed radius, as the paper
mode's VO), at its measured position and velocity, preferring ``v_max``
toward the goal; each perceived obstacle is an agent that does not plan
(``maxNeighbors = 0``).  The walls are one bounding polygon pushed out by
``robot_radius - half_size`` so that the disk keeps the square footprint's
clearance to them.  The new velocity of the robot agent is the decision.

RVO2 shares the avoidance between two agents (each takes half).  The
obstacles do not react, so by default (``responsibility="full"``) the robot
takes all of it: the obstacle agent is given the velocity ``2 v_O - v_A``, the
robot's time horizon and the simulator's time step are halved.  The relative
velocity, the truncated VO and the collision case then all scale by exactly
2, so RVO2's ``v_A + u / 2`` becomes ``v_A + u`` with the same half-plane: ORCA's
linear program with the robot's full responsibility.  ``"reciprocal"`` keeps
RVO2's sharing.

DWA
---
The dynamic window approach (Fox, Burgard and Thrun, 1997, as ROS's local
planners use it), for this robot: it steers all four wheels, so its state is
a speed ``s`` and a course ``theta`` (the direction of travel), and a command
is a speed ``s'`` and a course rate ``omega``.  Every decision

1. samples the **dynamic window**: ``n_speeds`` speeds in ``[s - decel h,
   s + accel h]`` (what the drive and the brakes reach in one control period
   ``h``) within ``[0, v_max]``, times ``n_turns`` course rates in
   ``[-w_max, w_max]`` (the steering servo's rate limit, pi/2 rad/s: 3 degrees
   per frame);
2. rolls each command forward over ``horizon`` with the robot's kinematics:
   constant speed along an arc, ``theta(t) = theta + omega t``, integrated
   exactly, every ``dt``; the perceived obstacles move straight and bounce off
   the walls as the world moves them;
3. **rejects** a command whose path brings the robot's square footprint (it
   keeps its yaw: the body does not turn; the disk of ``robot_radius`` when
   the yaw is not given) within ``margin`` of an obstacle disk, or its
   centre within ``half_size + wall_margin`` of a wall, at any sampled time,
   or that cannot stop before an obstacle: braking to rest along its arc after the command lead
   (``s'^2 / (2 stop_decel)`` of braking distance), the robot must not touch
   an obstacle or a wall before it stands.  Once a path's centre is in the
   goal box nothing after is judged (the run ends there);
4. **scores** the others ``w_heading heading + w_clearance clearance +
   w_speed speed`` (heading: ``1 - |angle to the goal from the path's end| / pi``;
   clearance: the path's smallest clearance, capped at ``clearance_cap``;
   speed: ``s' / v_max``, each in ``[0, 1]``), and takes the best (ties: the
   first sampled).  When none is admissible it takes the command whose first contact is
   latest, then the slowest (``source="longest_ttc"``; ROS's DWA would stop,
   which in a world of moving obstacles waits to be hit).

The stack between the planner and the plant averages the planner's outputs
over ``M`` frames (Eq. 12, weights falling linearly), which delays them by
``(M - 1) / 3`` frames on average.  The DWA therefore sends the velocity its
chosen command reaches that much later (``lead`` frames, from the stack's
``M``): speed ``s + (s' - s)(1 + lead)`` and course ``theta + omega h (1 +
lead)``, so that the reference the speed PID and the steering follow is the
chosen command.  Its measured state (speed, course) comes from the
controllers' snapshot the stack gives planners that ask for it
(``inputs.loop``); without one, from the measured velocity (the course of the
last output at rest).  Nothing is random: the same inputs give the same
decision.  The model is the all-wheel-steered robot's: for a plant that
steers like a car (``front_steer``) the course is not the body's direction
and the arcs are not its paths.

Straight-to-goal
----------------
``v_max`` toward the goal centre, ignoring every obstacle: the floor of the
comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.controllers.planner import PlannerConfig, PlannerDecision, PlannerInputs

__all__ = [
    "RESPONSIBILITIES",
    "DwaConfig",
    "DwaPlanner",
    "OrcaConfig",
    "OrcaPlanner",
    "StraightPlanner",
    "make_peer",
    "require_pyrvo",
]

#: Accepted values of :attr:`OrcaConfig.responsibility`.
RESPONSIBILITIES = ("full", "reciprocal")


def require_pyrvo():
    """Import ``pyrvo`` or raise one clear ImportError saying how to install it."""
    try:
        import pyrvo
    except ImportError as exc:
        raise ImportError(
            "the 'orca' planner needs the optional package pyrvo: "
            "pip install 'gaavoid-cosim[peers]'"
        ) from exc
    return pyrvo


@dataclass(frozen=True)
class OrcaConfig:
    """Settings of the ORCA peer.

    Parameters
    ----------
    v_max : float
        Largest speed, m/s.
    robot_radius : float
        Radius of the robot agent, m.
    time_horizon : float
        ORCA time horizon against obstacles, s.
    time_horizon_walls : float
        ORCA time horizon against the walls, s.
    neighbor_dist : float
        Obstacles farther than this (centre to centre) are ignored, m.
    max_neighbors : int
        Most obstacles considered, ``>= 1``.
    responsibility : {"full", "reciprocal"}
        Who avoids: the robot alone (default) or half each (RVO2 as is).
    frame_period : float
        ``h``, s (the collision case of ORCA resolves within one step).
    """

    v_max: float = 3.5
    robot_radius: float = 0.57
    time_horizon: float = 2.0
    time_horizon_walls: float = 0.5
    neighbor_dist: float = 20.0
    max_neighbors: int = 64
    responsibility: str = "full"
    frame_period: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        for name in (
            "v_max",
            "robot_radius",
            "time_horizon",
            "time_horizon_walls",
            "neighbor_dist",
            "frame_period",
        ):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"OrcaConfig.{name} must be finite and > 0, got {val!r}")
        m = self.max_neighbors
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"OrcaConfig.max_neighbors must be an integer >= 1, got {m!r}")
        if self.responsibility not in RESPONSIBILITIES:
            raise ValueError(
                f"OrcaConfig.responsibility must be one of {RESPONSIBILITIES}, "
                f"got {self.responsibility!r}"
            )


def _goal_direction(inputs: PlannerInputs) -> np.ndarray:
    to_goal = inputs.goal - inputs.position
    n = math.hypot(to_goal[0], to_goal[1])
    return to_goal / n if n > 0.0 else np.zeros(2)


def _clip(vec: np.ndarray, v_max: float) -> np.ndarray:
    n = math.hypot(vec[0], vec[1])
    if n > v_max:
        vec = vec * (v_max / n) * (1.0 - 1e-12)
    return vec


class OrcaPlanner:
    """ORCA through ``pyrvo``, one RVO2 step per decision (module docstring).

    Parameters
    ----------
    config : OrcaConfig, optional

    Raises
    ------
    ImportError
        When ``pyrvo`` is not installed.
    """

    def __init__(self, config: OrcaConfig | None = None) -> None:
        self.config = config if config is not None else OrcaConfig()
        self._pyrvo = require_pyrvo()
        self._last: PlannerDecision | None = None

    @property
    def last_decision(self) -> PlannerDecision | None:
        """Summary of the last :meth:`step`."""
        return self._last

    def reset(self, seed: int | None = None) -> None:
        """Forget the last decision (ORCA draws no random numbers; ``seed`` is unused)."""
        self._last = None

    def _simulator(self, inputs: PlannerInputs):
        """A fresh RVO2 simulator holding the walls.

        Built anew for every decision: a simulator reused with its agents
        cleared carries state from earlier decisions into the next ones, and
        the same seed then gives another run (measured: seed 3 of the paper
        scenario arrived in 7.7 s, 15.9 s or not at all in one process).
        """
        c = self.config
        full = c.responsibility == "full"
        sim = self._pyrvo.RVOSimulator()
        sim.set_time_step(c.frame_period * (0.5 if full else 1.0))
        b = inputs.bounds
        out = max(c.robot_radius - inputs.half_size, 0.0)
        x0, x1, y0, y1 = b.xmin - out, b.xmax + out, b.ymin - out, b.ymax + out
        # clockwise: a bounding polygon the agents stay inside
        sim.add_obstacle([(x0, y0), (x0, y1), (x1, y1), (x1, y0)])
        sim.process_obstacles()
        return sim

    def step(self, t: float, inputs: PlannerInputs) -> np.ndarray:
        """Velocity of this frame, m/s, ``|v| <= v_max``."""
        c = self.config
        sim = self._simulator(inputs)
        full = c.responsibility == "full"
        v_a = inputs.velocity
        horizon = c.time_horizon * (0.5 if full else 1.0)
        robot = sim.add_agent(
            (float(inputs.position[0]), float(inputs.position[1])),
            c.neighbor_dist,
            c.max_neighbors,
            horizon,
            c.time_horizon_walls,
            c.robot_radius,
            c.v_max,
            (float(v_a[0]), float(v_a[1])),
        )
        pref = _goal_direction(inputs) * c.v_max
        sim.set_agent_pref_velocity(robot, (float(pref[0]), float(pref[1])))
        obs = inputs.obstacles
        vel = 2.0 * obs.velocities - v_a if full else obs.velocities
        for p, v, r in zip(obs.positions.tolist(), vel.tolist(), obs.radii.tolist(), strict=True):
            speed = math.hypot(v[0], v[1])
            sim.add_agent(p, c.neighbor_dist, 0, horizon, c.time_horizon_walls, r, speed + 1.0, v)
        sim.do_step()
        new = sim.get_agent_velocity(robot)
        v = _clip(np.array([new.x, new.y], dtype=float), c.v_max)
        if not np.all(np.isfinite(v)):
            v = np.zeros(2)
        self._last = PlannerDecision(
            velocity=v.copy(),
            fitness=math.nan,
            feasible=True,
            fallback_used=False,
            source="orca",
            n_obstacles=len(obs),
        )
        return v


@dataclass(frozen=True)
class DwaConfig:
    """Settings of the DWA peer (module docstring).

    Parameters
    ----------
    v_max : float
        Largest speed, m/s.
    accel : float
        Largest acceleration the window allows in one period, m/s^2.
    decel : float
        Largest deceleration the window allows in one period, m/s^2.
    stop_decel : float
        Deceleration of the stopping test, m/s^2.
    w_max : float
        Largest course rate, rad/s (the steering servo's rate limit).
    n_speeds : int
        Speeds sampled across the window, ``>= 1``.
    n_turns : int
        Course rates sampled across ``[-w_max, w_max]``, odd, ``>= 1`` (0 among them).
    horizon : float
        How far each command is rolled forward, s.
    dt : float
        Time step of the rollout, s, ``<= horizon``.
    robot_radius : float
        Radius of the robot disk, m (the footprint's circumscribed radius),
        used when the body's yaw is not given.
    margin : float
        Smallest clearance between the robot disk and an obstacle disk, m.
    wall_margin : float
        Smallest gap between the footprint and a wall, m.
    clearance_cap : float
        Clearance beyond which the clearance score is full, m.
    w_heading, w_clearance, w_speed : float
        Weights of the score terms, ``>= 0``, not all 0.
    lead : float
        How many frames the command is led by to make up for the reference
        filter's delay, ``>= 0`` (``(M - 1) / 3`` for Eq. 12's ``M``).
    frame_period : float
        ``h``, the control period, s.
    """

    v_max: float = 3.5
    accel: float = 5.0
    decel: float = 5.0
    stop_decel: float = 4.0
    w_max: float = math.pi / 2
    n_speeds: int = 5
    n_turns: int = 21
    horizon: float = 2.0
    dt: float = 0.1
    robot_radius: float = 0.57
    margin: float = 0.05
    wall_margin: float = 0.02
    clearance_cap: float = 1.0
    w_heading: float = 0.6
    w_clearance: float = 0.2
    w_speed: float = 0.2
    lead: float = 3.0
    frame_period: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        for name in (
            "v_max",
            "accel",
            "decel",
            "stop_decel",
            "w_max",
            "horizon",
            "dt",
            "robot_radius",
            "clearance_cap",
            "frame_period",
        ):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"DwaConfig.{name} must be a number, got {val!r}")
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"DwaConfig.{name} must be finite and > 0, got {val!r}")
        for name in ("margin", "wall_margin", "w_heading", "w_clearance", "w_speed", "lead"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise ValueError(f"DwaConfig.{name} must be a number, got {val!r}")
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"DwaConfig.{name} must be finite and >= 0, got {val!r}")
        if self.w_heading + self.w_clearance + self.w_speed <= 0.0:
            raise ValueError("DwaConfig: w_heading, w_clearance and w_speed must not all be 0")
        for name in ("n_speeds", "n_turns"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ValueError(f"DwaConfig.{name} must be an integer >= 1, got {val!r}")
        if self.n_turns % 2 == 0:
            raise ValueError(
                f"DwaConfig.n_turns must be odd (so that 0 rad/s is sampled), got {self.n_turns}"
            )
        if self.dt > self.horizon:
            raise ValueError(f"DwaConfig.dt must be <= horizon ({self.horizon} s), got {self.dt!r}")


class _NeedsLoopState:
    """Asks the stack for the controllers' snapshot (``inputs.loop``): the measured course."""

    needs_loop_state = True
    needs_world_obstacles = False


def _arc(theta: np.ndarray, omega: np.ndarray, dist: np.ndarray, speed: np.ndarray):
    """Displacement along arcs: course ``theta`` turning at ``omega`` (rad/s) at ``speed``.

    ``dist`` (m) is the distance travelled; returns ``(dx, dy, course)`` of the same shape.
    """
    # the course turns with time; time = dist / speed (0 where the robot does not move)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(speed > 0.0, dist / np.where(speed > 0.0, speed, 1.0), 0.0)
    turn = omega * t
    small = np.abs(omega) < 1e-9
    safe_w = np.where(small, 1.0, omega)
    k = np.where(small, 0.0, speed / safe_w)
    dx = np.where(small, dist * np.cos(theta), k * (np.sin(theta + turn) - np.sin(theta)))
    dy = np.where(small, dist * np.sin(theta), -k * (np.cos(theta + turn) - np.cos(theta)))
    return dx, dy, theta + turn


class DwaPlanner:
    """The dynamic window approach for the all-wheel-steered robot (module docstring).

    Parameters
    ----------
    config : DwaConfig, optional
    """

    def __init__(self, config: DwaConfig | None = None) -> None:
        self.config = config if config is not None else DwaConfig()
        c = self.config
        self._times = np.arange(1, int(math.floor(c.horizon / c.dt + 1e-9)) + 1) * c.dt
        self._turns = np.linspace(-c.w_max, c.w_max, c.n_turns) if c.n_turns > 1 else np.zeros(1)
        self._last: PlannerDecision | None = None
        self._course: float | None = None
        self._psi: float | None = None

    #: The stack gives planners whose ``evaluator`` asks for it the controllers' snapshot.
    evaluator = _NeedsLoopState()

    @property
    def last_decision(self) -> PlannerDecision | None:
        """Summary of the last :meth:`step`."""
        return self._last

    def reset(self, seed: int | None = None) -> None:
        """Forget the last decision and course (DWA draws no random numbers; ``seed`` is unused)."""
        self._last = None
        self._course = None

    def _state(self, inputs: PlannerInputs) -> tuple[float, float]:
        """Measured speed (m/s) and course (rad)."""
        loop = inputs.loop
        self._psi = None
        if loop is not None and hasattr(loop, "course") and hasattr(loop, "speed"):
            psi = float(getattr(loop, "psi", math.nan))
            self._psi = psi if math.isfinite(psi) else None
            return max(float(loop.speed), 0.0), float(loop.course)
        v = inputs.velocity
        speed = math.hypot(v[0], v[1])
        if speed > 1e-6:
            return speed, math.atan2(v[1], v[0])
        if self._course is not None:
            return 0.0, self._course
        g = _goal_direction(inputs)
        return 0.0, math.atan2(g[1], g[0]) if np.any(g) else 0.0

    def _predict(self, inputs: PlannerInputs) -> np.ndarray:
        """Perceived obstacle centres at the rollout's times, ``(T, N, 2)``, m."""
        obs = inputs.obstacles
        if len(obs) == 0:
            return np.zeros((len(self._times), 0, 2))
        from gaavoid_cosim.world.runtime import fold_motion

        b = inputs.bounds
        r = obs.radii[:, None]
        lo = np.array([b.xmin, b.ymin]) + r
        hi = np.array([b.xmax, b.ymax]) - r
        return fold_motion(obs.positions, obs.velocities, lo, hi, self._times)[0]

    @staticmethod
    def _arrived(px: np.ndarray, py: np.ndarray, inputs: PlannerInputs) -> np.ndarray:
        """``(K, T)``: the path's centre has entered the goal box by then (the run ends there)."""
        if inputs.goal_half is None:
            return np.zeros(px.shape, dtype=bool)
        inside = (np.abs(px - inputs.goal[0]) <= inputs.goal_half[0]) & (
            np.abs(py - inputs.goal[1]) <= inputs.goal_half[1]
        )
        return np.maximum.accumulate(inside, axis=1)

    def _gaps(
        self, px: np.ndarray, py: np.ndarray, predicted: np.ndarray, inputs: PlannerInputs
    ) -> np.ndarray:
        """Clearance of paths ``(K, T)`` to obstacles and walls at every time, m, ``(K, T)``.

        Obstacles: footprint (or robot disk) to obstacle disk less ``margin``; walls: centre to
        the wall less ``half_size + wall_margin``.  Negative: rejected.
        """
        c = self.config
        b = inputs.bounds
        wm = inputs.half_size + c.wall_margin
        gaps = np.minimum.reduce(
            [px - (b.xmin + wm), (b.xmax - wm) - px, py - (b.ymin + wm), (b.ymax - wm) - py]
        )
        if predicted.shape[1] == 0:
            return gaps
        dx = px[:, :, None] - predicted[None, :, :, 0]
        dy = py[:, :, None] - predicted[None, :, :, 1]
        psi = self._psi
        if psi is None:  # no body yaw known: the robot disk
            dist = np.hypot(dx, dy) - c.robot_radius
        else:  # the square footprint, which keeps its yaw (the body does not turn)
            cp, sp = math.cos(psi), math.sin(psi)
            half = inputs.half_size
            qx = np.abs(cp * dx + sp * dy) - half
            qy = np.abs(-sp * dx + cp * dy) - half
            dist = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(
                np.maximum(qx, qy), 0.0
            )
        obstacle = (dist - inputs.obstacles.radii[None, None, :] - c.margin).min(axis=2)
        return np.minimum(gaps, obstacle)

    def step(self, t: float, inputs: PlannerInputs) -> np.ndarray:
        """Velocity of this frame, m/s, ``|v| <= v_max``."""
        c = self.config
        h = c.frame_period
        speed, course = self._state(inputs)
        lo_s = max(0.0, speed - c.decel * h)
        hi_s = min(c.v_max, speed + c.accel * h)
        lo_s = min(lo_s, hi_s)
        speeds = np.linspace(lo_s, hi_s, c.n_speeds) if c.n_speeds > 1 else np.array([hi_s])
        s = np.repeat(speeds, len(self._turns))[:, None]  # (K, 1)
        w = np.tile(self._turns, len(speeds))[:, None]
        tt = self._times[None, :]
        th = np.full_like(s, course)
        dx, dy, cend = _arc(th, w, s * tt, s)
        px = inputs.position[0] + dx
        py = inputs.position[1] + dy
        predicted = self._predict(inputs)
        gaps = self._gaps(px, py, predicted, inputs)
        arrived = self._arrived(px, py, inputs)
        gaps = np.where(arrived, np.inf, gaps)
        clear = gaps.min(axis=1)
        # the stopping test: hold the command for the lead, then brake to rest
        # along the arc; judged until the robot stands (an obstacle that drives
        # into a standing robot is not a failure to stop before it)
        t_lead = c.lead * h
        t_stop = t_lead + s / c.stop_decel
        tb = np.minimum(tt, t_stop)
        dist_b = np.where(tb <= t_lead, s * tb, s * tb - 0.5 * c.stop_decel * (tb - t_lead) ** 2)
        bx, by, _ = _arc(th, w, dist_b, s)
        stop_gaps = self._gaps(inputs.position[0] + bx, inputs.position[1] + by, predicted, inputs)
        stop_gaps = np.where(
            self._arrived(inputs.position[0] + bx, inputs.position[1] + by, inputs),
            np.inf,
            stop_gaps,
        )
        stop_clear = np.where(tt <= t_stop + c.dt, stop_gaps, np.inf).min(axis=1)
        ok = (clear >= 0.0) & (stop_clear >= 0.0)
        n_obs = len(inputs.obstacles)
        gain = 1.0 + c.lead
        if not ok.any():
            # no admissible command: the one whose first contact is latest, then the slowest
            hit = gaps < 0.0
            first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(self._times))
            order = np.lexsort((s[:, 0], -first))
            best = int(order[0])
            v = self._command(speed, course, float(s[best, 0]), float(w[best, 0]), gain)
            k = int(first[best])
            contact = float(self._times[k]) if k < len(self._times) else math.nan
            self._remember(v, "longest_ttc", False, n_obs, predicted_contact=contact)
            return v
        ex, ey = px[:, -1], py[:, -1]
        to_goal = np.arctan2(inputs.goal[1] - ey, inputs.goal[0] - ex)
        err = np.abs(np.remainder(to_goal - cend[:, -1] + math.pi, 2.0 * math.pi) - math.pi)
        at_goal = arrived[:, -1] | (np.hypot(inputs.goal[0] - ex, inputs.goal[1] - ey) < 1e-9)
        heading = np.where(at_goal, 1.0, 1.0 - err / math.pi)
        clearance = np.minimum(clear + c.margin, c.clearance_cap) / c.clearance_cap
        score = c.w_heading * heading + c.w_clearance * clearance + c.w_speed * s[:, 0] / c.v_max
        score = np.where(ok, score, -np.inf)
        best = int(np.argmax(score))
        v = self._command(speed, course, float(s[best, 0]), float(w[best, 0]), gain)
        self._remember(v, "dwa", True, n_obs, float(score[best]))
        return v

    def _command(self, speed: float, course: float, s: float, w: float, gain: float) -> np.ndarray:
        """The velocity sent to the stack for command ``(s, w)``, led by ``gain`` periods, m/s."""
        c = self.config
        s_cmd = min(max(speed + (s - speed) * gain, 0.0), c.v_max)
        th = course + w * c.frame_period * gain
        self._course = th
        return _clip(s_cmd * np.array([math.cos(th), math.sin(th)]), c.v_max)

    def _remember(
        self,
        v: np.ndarray,
        source: str,
        feasible: bool,
        n_obstacles: int,
        fitness: float = math.nan,
        predicted_contact: float = math.nan,
    ) -> None:
        self._last = PlannerDecision(
            velocity=v.copy(),
            fitness=fitness,
            feasible=feasible,
            fallback_used=not feasible,
            source=source,
            n_obstacles=n_obstacles,
            predicted_contact=predicted_contact,
        )


class StraightPlanner:
    """``v_max`` toward the goal, whatever is in the way.

    Parameters
    ----------
    v_max : float
        Speed, m/s.
    """

    def __init__(self, v_max: float = 3.5) -> None:
        if not (math.isfinite(v_max) and v_max > 0.0):
            raise ValueError(f"StraightPlanner.v_max must be finite and > 0, got {v_max!r}")
        self.v_max = float(v_max)
        self._last: PlannerDecision | None = None

    @property
    def last_decision(self) -> PlannerDecision | None:
        """Summary of the last :meth:`step`."""
        return self._last

    def reset(self, seed: int | None = None) -> None:
        """Forget the last decision; ``seed`` is unused."""
        self._last = None

    def step(self, t: float, inputs: PlannerInputs) -> np.ndarray:
        """``v_max`` toward the goal centre, m/s (zero at the goal)."""
        v = _clip(_goal_direction(inputs) * self.v_max, self.v_max)
        self._last = PlannerDecision(
            velocity=v.copy(),
            fitness=math.nan,
            feasible=True,
            fallback_used=False,
            source="straight",
            n_obstacles=len(inputs.obstacles),
        )
        return v


def make_peer(
    name: str,
    planner: PlannerConfig | None = None,
    frame_period: float = 1.0 / 30.0,
    reference_period: int = 10,
):
    """The peer planner ``name`` (``"orca"``, ``"dwa"`` or ``"straight"``).

    Parameters
    ----------
    name : str
    planner : PlannerConfig, optional
        Its ``v_max`` and ``robot_radius`` are carried over.
    frame_period : float
        ``h``, s.
    reference_period : int
        ``M`` of the stack's reference filter (Eq. 12), frames: the DWA leads
        its command by the filter's mean delay ``(M - 1) / 3`` frames.
    """
    planner = planner if planner is not None else PlannerConfig()
    if name == "orca":
        return OrcaPlanner(
            OrcaConfig(
                v_max=planner.v_max,
                robot_radius=planner.robot_radius,
                frame_period=frame_period,
            )
        )
    if name == "dwa":
        return DwaPlanner(
            DwaConfig(
                v_max=planner.v_max,
                robot_radius=planner.robot_radius,
                lead=(reference_period - 1) / 3.0,
                frame_period=frame_period,
            )
        )
    if name == "straight":
        return StraightPlanner(planner.v_max)
    raise ValueError(f"unknown peer planner {name!r}; known: ('orca', 'dwa', 'straight')")
