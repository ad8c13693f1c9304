"""Peer planners that replace the GA in the stack: ORCA (through ``pyrvo``) and straight-to-goal.

Both have the planner interface of :class:`~gaavoid_cosim.controllers.planner.GAPlanner`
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


def make_peer(name: str, planner: PlannerConfig | None = None, frame_period: float = 1.0 / 30.0):
    """The peer planner ``name`` (``"orca"`` or ``"straight"``).

    Parameters
    ----------
    name : str
    planner : PlannerConfig, optional
        Its ``v_max`` and ``robot_radius`` are carried over.
    frame_period : float
        ``h``, s.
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
    if name == "straight":
        return StraightPlanner(planner.v_max)
    raise ValueError(f"unknown peer planner {name!r}; known: ('orca', 'straight')")
