r"""Genetic-algorithm velocity planner (paper §2.1, Eq. 1-9).

Every frame the planner searches the disk ``|v| <= v_max`` for the robot's
next velocity with a small genetic algorithm whose fitness (Eq. 5) is

.. math::

    f(v_i) = \begin{cases} -\infty & v_i \text{ infeasible} \\
             \alpha S(v_i) + \beta G(v_i) + \gamma C(v_i) & \text{otherwise} \end{cases}

* ``S`` (Eq. 1-2): cosine between ``v_i`` and the repulsion
  ``R = sum_j (P_A - P_Oj) / |P_A - P_Oj|^3`` over the perceived obstacles
  (an obstacle whose centre coincides with the robot's adds nothing);
* ``G`` (Eq. 3): ``|v_i| cos(dtheta) / v_max``, dtheta the angle to the goal;
* ``C`` (Eq. 4): cosine between ``v_i`` and ``v_{t-1}``, the planner's own
  previous output (what the paper's decision stage produced last frame, not
  the measured velocity);
* a cosine whose vectors are undefined (zero candidate, no obstacle or
  ``|R|`` cancelling to rounding noise, goal at the robot, no or zero previous
  output) counts 0.

Readings of Eq. 1-2 (the paper mode; defaults = the above)
----------------------------------------------------------
The paper leaves three things about ``S`` open; :class:`PlannerConfig` names them:

* ``repulsion_range``: which obstacles enter ``R``.  None (default): the ones
  the planner sees, i.e. the perceived ones that the VO test uses.  A distance
  (m, ``inf`` for all): every obstacle of the world
  (:attr:`PlannerInputs.world_obstacles`) whose distance from the robot's
  centre, to its surface or centre (``repulsion_measure``), is within it,
  independently of the perception.  Eq. 1 sums over "N obstacles".
* ``safety_zero``: ``S`` where ``R = 0`` (Eq. 2 divides by ``|R|``).
  ``"zero"`` (default, what normalising a zero vector gives in game-engine
  code), ``"one"`` (nothing to flee: every direction safe) or ``"nan"`` (the
  literal 0/0).  The GA compares fitness only by rank (tournaments, elites,
  the final choice), so every constant ranks the candidates alike and
  ``"one"`` makes the same decisions as ``"zero"``; ``"nan"`` makes every
  comparison false, so the first-drawn rows win and the previous output is
  kept.
* ``safety_speed``: ``"cosine"`` (default, Eq. 2 as printed: a fast and a slow
  candidate in one direction score alike) or ``"speed"``:
  ``S = R.v_i / (|R| v_max)``, the speed entering ``S`` as it enters ``G``
  (Eq. 3), so that moving away from the obstacles fast scores higher than
  slowly and towards them slowly less badly than fast.

Feasibility (the ``paper`` mode, :class:`PaperEvaluator`)
---------------------------------------------------------
* **Perception.** Obstacles whose *centre* is farther than ``sensing_range``
  (4 m) from the robot's centre are ignored (paper §3: "a distance of 4 m or
  less from the robot").
* **Velocity obstacles.** Robot and obstacle are disks: the obstacle radius is
  inflated by ``robot_radius`` (0.57 m, the circumscribed radius of the
  0.8 x 0.8 m footprint, so the VO is conservative for any yaw).  A candidate
  is inside obstacle ``j``'s VO when, at constant velocities, the relative
  motion ``v_i - v_Oj`` brings the centres within ``r_Oj + robot_radius``
  within ``vo_horizon`` seconds (a truncated VO: the cone of Fig. 1 cut at the
  time horizon).  When the disks already overlap, a candidate is inside the
  VO (time to collision 0) unless it strictly separates them,
  ``(v_i - v_Oj) . (P_Oj - P_A) < 0``: a robot caught inside may only leave.
* **Walls.** The footprint is the axis-aligned square of half-size
  ``PlannerInputs.half_size`` (0.4 m; the reference plant does not yaw).  A
  candidate is infeasible when, moving straight at ``v_i``, the square would
  touch a wall of the plane within ``wall_horizon`` seconds.  A robot already
  on or past a wall may move along it or back into the plane, never further
  out.  Near a wall this limits the approach speed to ``gap / wall_horizon``.

Search
------
* Initial population (``population`` rows): the previous output, the measured
  velocity, the goal direction at ``v_max`` and at ``v_max / 2``, zero, then
  uniform random points of the ``v_max`` disk (every row clipped to the disk).
* Each generation keeps the ``elite_count`` fittest rows unchanged and fills
  the rest with children: two parents by tournament (``tournament_size``,
  ties to the first drawn), crossover Eq. 6-7 with one ``k ~ U(0, 1)`` for
  both components (the child lies on the segment, inside the disk), then, with
  probability ``mutation_probability``, Eq. 8-9 with the square restored: one
  component picked at random is redrawn uniformly in
  ``[-sqrt(v_max^2 - other^2), +sqrt(v_max^2 - other^2)]``.
* All random numbers of one decision come from one call of fixed size to the
  planner's ``numpy.random.Generator`` (tournament indices are
  ``floor(u * population)``): same seed, same decisions, whatever the inputs.

Fallback
--------
If the fittest row after the last generation is infeasible, a fixed fan
(``fallback_directions`` directions x ``fallback_speeds`` fractions of
``v_max``) is evaluated: the fittest feasible fan velocity is taken
(``source="fan"``).  If none is feasible, the candidate of population plus fan
with the longest time to collision (obstacles and walls, at constant velocity)
is taken (``source="longest_ttc"``), unless even that is below ``stop_time``:
then the planner commands zero velocity, i.e. the speed controller brakes
(``source="stop"``).  The output is always finite with ``|v| <= v_max``.

Extension point
---------------
The feasibility and fitness of a candidate batch is one strategy,
:class:`CandidateEvaluator`; :attr:`PlannerConfig.mode` names it in a
registry (:func:`register_evaluator`).  A bound evaluator may replace the
fallback above with its own (:meth:`BoundEvaluator.fallback`).  Built-in
modes: ``"paper"`` (this module) and ``"rollout"``
(:mod:`gaavoid_cosim.controllers.rollout`, loaded on first use), which judges
each candidate by its predicted closed-loop trajectory.
"""

from __future__ import annotations

import copy
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.frame import (
    D_COUNT,
    FR_COUNT,
    OB_COUNT,
    OB_R,
    OB_VX,
    OB_X,
    W_CFG,
    W_FR,
    W_RES,
    W_U,
    paper_decide_kernel,
)
from gaavoid_cosim.core.planning import PlannerDecision, PlannerInputs
from gaavoid_cosim.core.signals import Bounds, ObstacleSet

__all__ = [
    "PlannerConfig",
    "PlannerInputs",
    "PlannerDecision",
    "Evaluation",
    "BoundEvaluator",
    "CandidateEvaluator",
    "PaperEvaluator",
    "GAPlanner",
    "register_evaluator",
    "planner_modes",
    "evaluator_class",
    "crossover",
    "mutate_rows",
    "perceive",
    "repulsion",
    "repulsion_obstacles",
    "fitness_terms",
    "obstacle_time_to_collision",
    "wall_time_to_collision",
]

_EVALUATORS: dict[str, type[CandidateEvaluator]] = {}

#: Where :attr:`PlannerConfig.repulsion_range` is measured to.
REPULSION_MEASURES = ("surface", "centre")
#: :attr:`PlannerConfig.safety_zero` -> the value of ``S`` where ``R = 0``.
SAFETY_ZERO = {"zero": 0.0, "one": 1.0, "nan": math.nan}
#: :attr:`PlannerConfig.safety_speed` -> its code in the packed configuration.
SAFETY_SPEED = {"cosine": 0.0, "speed": 1.0}

#: Built-in modes defined in other modules, imported when first named.
_BUILTIN_MODES = {"rollout": "gaavoid_cosim.controllers.rollout"}


def _load_mode(mode: object) -> None:
    """Import the module of a built-in mode not registered yet."""
    module = _BUILTIN_MODES.get(mode) if isinstance(mode, str) else None
    if module is not None and mode not in _EVALUATORS:
        import importlib

        importlib.import_module(module)


def _is_int(x: object) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


@dataclass(frozen=True)
class PlannerConfig:
    """Configuration of the GA planner.

    Parameters
    ----------
    population : int
        Candidates per generation, ``>= 2``.
    generations : int
        Generations per decision, ``>= 0``.
    weights : tuple of float
        ``(alpha, beta, gamma)`` of Eq. 5, each ``>= 0``, summing to 1 within
        1e-9.  The default is the paper's Set 4.
    v_max : float
        Largest speed, m/s.
    robot_radius : float
        Robot radius added to each obstacle radius in the VO test, m.
    vo_horizon : float
        Time horizon of the truncated VO, s (finite).
    wall_horizon : float
        A candidate that would touch a wall within this time is infeasible, s.
    sensing_range : float
        Obstacles whose centre is farther are ignored, m.
    mutation_probability : float
        Probability that a child is mutated (Eq. 8-9), in [0, 1].
    elite_count : int
        Rows carried unchanged to the next generation, ``0 <= E < population``.
    tournament_size : int
        Rows drawn per parent selection, ``>= 1``.
    fallback_directions : int
        Directions of the fallback fan, ``>= 1`` (evenly spaced from 0 rad).
    fallback_speeds : tuple of float
        Speeds of the fallback fan as fractions of ``v_max``, each in (0, 1].
    stop_time : float
        Fallback commands zero velocity when no candidate has a longer time to
        collision than this, s.
    mode : str
        Name of the candidate evaluator (``"paper"``; see :func:`planner_modes`).
    repulsion_range : float or None
        Paper mode: None, ``R`` over the obstacles the planner sees; a
        distance (m, > 0, ``inf`` allowed), ``R`` over the world's obstacles
        within it (module doc).
    repulsion_measure : str
        ``"surface"`` or ``"centre"``: where ``repulsion_range`` is measured to.
    safety_zero : str
        Paper mode: ``S`` where ``R = 0``, ``"zero"``, ``"one"`` or ``"nan"``.
    safety_speed : str
        Paper mode: ``"cosine"`` (Eq. 2 as printed) or ``"speed"``
        (``R.v / (|R| v_max)``).
    """

    population: int = 30
    generations: int = 8
    weights: tuple[float, float, float] = (0.225, 0.625, 0.15)
    v_max: float = 3.5
    robot_radius: float = 0.57
    vo_horizon: float = 2.0
    wall_horizon: float = 0.5
    sensing_range: float = 4.0
    mutation_probability: float = 0.2
    elite_count: int = 2
    tournament_size: int = 2
    fallback_directions: int = 16
    fallback_speeds: tuple[float, ...] = (1.0 / 3.0, 2.0 / 3.0, 1.0)
    stop_time: float = 0.25
    mode: str = "paper"
    repulsion_range: float | None = None
    repulsion_measure: str = "surface"
    safety_zero: str = "zero"
    safety_speed: str = "cosine"

    def __post_init__(self) -> None:
        def fail(name: str, why: str) -> None:
            raise ValueError(f"PlannerConfig.{name} {why}, got {getattr(self, name)!r}")

        if not _is_int(self.population) or self.population < 2:
            fail("population", "must be an integer >= 2")
        if not _is_int(self.generations) or self.generations < 0:
            fail("generations", "must be an integer >= 0")
        w = tuple(self.weights)
        if len(w) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in w):
            fail("weights", "(alpha, beta, gamma) must be three finite values >= 0")
        if abs(sum(w) - 1.0) > 1e-9:
            fail("weights", f"(alpha, beta, gamma) must sum to 1 (sum {sum(w)!r})")
        if not (math.isfinite(self.v_max) and self.v_max > 0.0):
            fail("v_max", "must be finite and > 0")
        if not (math.isfinite(self.robot_radius) and self.robot_radius >= 0.0):
            fail("robot_radius", "must be finite and >= 0")
        if not (math.isfinite(self.vo_horizon) and self.vo_horizon > 0.0):
            fail("vo_horizon", "must be finite and > 0")
        if not (math.isfinite(self.wall_horizon) and self.wall_horizon >= 0.0):
            fail("wall_horizon", "must be finite and >= 0")
        if math.isnan(self.sensing_range) or self.sensing_range <= 0.0:
            fail("sensing_range", "must be > 0 (inf allowed)")
        if not (0.0 <= self.mutation_probability <= 1.0):
            fail("mutation_probability", "must lie in [0, 1]")
        if not _is_int(self.elite_count) or not 0 <= self.elite_count < self.population:
            fail("elite_count", "must be an integer in [0, population)")
        if not _is_int(self.tournament_size) or self.tournament_size < 1:
            fail("tournament_size", "must be an integer >= 1")
        if not _is_int(self.fallback_directions) or self.fallback_directions < 1:
            fail("fallback_directions", "must be an integer >= 1")
        fs = tuple(self.fallback_speeds)
        if not fs or not all(math.isfinite(x) and 0.0 < x <= 1.0 for x in fs):
            fail("fallback_speeds", "must be a non-empty tuple of fractions in (0, 1]")
        if not (math.isfinite(self.stop_time) and self.stop_time >= 0.0):
            fail("stop_time", "must be finite and >= 0")
        _load_mode(self.mode)
        if self.mode not in _EVALUATORS:
            fail("mode", f"must be one of {planner_modes()}")
        rr = self.repulsion_range
        if rr is not None and (
            isinstance(rr, bool) or not isinstance(rr, numbers.Real) or math.isnan(rr) or rr <= 0.0
        ):
            fail("repulsion_range", "must be None or a distance > 0 (inf allowed)")
        if self.repulsion_measure not in REPULSION_MEASURES:
            fail("repulsion_measure", f"must be one of {REPULSION_MEASURES}")
        if self.safety_zero not in SAFETY_ZERO:
            fail("safety_zero", f"must be one of {tuple(SAFETY_ZERO)}")
        if self.safety_speed not in SAFETY_SPEED:
            fail("safety_speed", f"must be one of {tuple(SAFETY_SPEED)}")


@dataclass(frozen=True)
class Evaluation:
    """Judgement of a batch of ``K`` candidate velocities.

    Parameters
    ----------
    fitness : numpy.ndarray, shape (K,)
        Eq. 5 fitness, ``-inf`` where infeasible.
    feasible : numpy.ndarray of bool, shape (K,)
    """

    fitness: np.ndarray
    feasible: np.ndarray


# --------------------------------------------------------------------------- geometry
def perceive(position: np.ndarray, obstacles: ObstacleSet, sensing_range: float) -> ObstacleSet:
    """Obstacles whose centre lies within ``sensing_range`` (m) of ``position`` (m)."""
    if len(obstacles) == 0 or sensing_range == math.inf:
        return obstacles
    d = obstacles.positions - position
    mask = d[:, 0] ** 2 + d[:, 1] ** 2 <= sensing_range**2
    return obstacles if mask.all() else obstacles.subset(mask)


def repulsion(position: np.ndarray, obstacle_positions: np.ndarray) -> np.ndarray:
    """Eq. 1: ``R = sum_j (P_A - P_Oj) / |P_A - P_Oj|^3``, 1/m^2.

    Obstacles at the robot's own centre contribute nothing.  A result smaller
    than 1e-9 of the summed contribution magnitudes (symmetric obstacles that
    cancel) is returned as exactly zero, so its direction counts as undefined.
    (:func:`gaavoid_cosim.controllers.kernels.repulsion`, which both modes use.)
    """
    pos = np.ascontiguousarray(obstacle_positions, dtype=np.float64).reshape(-1, 2)
    return np.array(K.repulsion(float(position[0]), float(position[1]), pos))


def _cosine_to(candidates: np.ndarray, norms: np.ndarray, ref: np.ndarray | None) -> np.ndarray:
    """Cosine between each row and ``ref``; 0 where either vector is zero."""
    if ref is None:
        return np.zeros(len(candidates))
    rn = math.hypot(ref[0], ref[1])
    if rn == 0.0:
        return np.zeros(len(candidates))
    dot = candidates[:, 0] * ref[0] + candidates[:, 1] * ref[1]
    ok = norms > 0.0
    cos = np.where(ok, dot / (np.where(ok, norms, 1.0) * rn), 0.0)
    return np.clip(cos, -1.0, 1.0)


def repulsion_obstacles(inputs: PlannerInputs, config: PlannerConfig) -> ObstacleSet:
    """The obstacles that enter the repulsion ``R`` under ``config`` (module doc).

    ``config.repulsion_range`` None: ``inputs.obstacles`` (those the planner
    sees).  A distance: those of ``inputs.world_obstacles`` (or, when the
    caller gives none, of ``inputs.obstacles``) whose distance from the robot's
    centre to their surface or centre (``config.repulsion_measure``) is at most
    the range, m.
    """
    rr = config.repulsion_range
    if rr is None:
        return inputs.obstacles
    pool = inputs.world_obstacles if inputs.world_obstacles is not None else inputs.obstacles
    if len(pool) == 0 or rr == math.inf:
        return pool
    d = np.hypot(
        pool.positions[:, 0] - inputs.position[0], pool.positions[:, 1] - inputs.position[1]
    )
    if config.repulsion_measure == "surface":
        d = d - pool.radii
    mask = d <= rr
    return pool if mask.all() else pool.subset(mask)


def fitness_terms(
    candidates: np.ndarray,
    inputs: PlannerInputs,
    v_max: float,
    config: PlannerConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Eq. 2-4 terms ``(S, G, C)`` of each candidate (dimensionless).

    Parameters
    ----------
    candidates : numpy.ndarray, shape (K, 2)
        Velocities, m/s.
    inputs : PlannerInputs
        Its obstacles are used as given (apply :func:`perceive` first).
    v_max : float
        Normalising speed of ``G`` (and of ``S`` with ``safety_speed="speed"``), m/s.
    config : PlannerConfig, optional
        Its readings of ``S`` (``repulsion_range``, ``safety_zero``,
        ``safety_speed``); None: the defaults.
    """
    norms = np.hypot(candidates[:, 0], candidates[:, 1])
    cfg = config if config is not None else PlannerConfig()
    r = repulsion(inputs.position, repulsion_obstacles(inputs, cfg).positions)
    if r[0] == 0.0 and r[1] == 0.0:
        s = np.full(len(candidates), SAFETY_ZERO[cfg.safety_zero])
    elif cfg.safety_speed == "speed":
        rn = math.hypot(r[0], r[1])
        s = (candidates[:, 0] * r[0] + candidates[:, 1] * r[1]) / (rn * v_max)
    else:
        s = _cosine_to(candidates, norms, r)
    to_goal = inputs.goal - inputs.position
    gn = math.hypot(to_goal[0], to_goal[1])
    if gn > 0.0:
        g = (candidates[:, 0] * to_goal[0] + candidates[:, 1] * to_goal[1]) / (gn * v_max)
    else:
        g = np.zeros(len(candidates))
    c = _cosine_to(candidates, norms, inputs.previous)
    return s, g, c


def obstacle_time_to_collision(
    candidates: np.ndarray,
    position: np.ndarray,
    obstacles: ObstacleSet,
    robot_radius: float,
) -> np.ndarray:
    """Time until each candidate velocity first touches each obstacle, s.

    Robot and obstacles move at constant velocity; contact is centre distance
    ``<= r_O + robot_radius``.

    Parameters
    ----------
    candidates : numpy.ndarray, shape (K, 2)
        Robot velocities, m/s.
    position : numpy.ndarray, shape (2,)
        Robot centre, m.
    obstacles : ObstacleSet
        ``N`` obstacles.
    robot_radius : float
        Added to each obstacle radius, m.

    Returns
    -------
    numpy.ndarray, shape (K, N)
        Time to contact, s: ``inf`` when the paths never come within the
        combined radius; 0 when the disks already overlap and the candidate
        does not strictly separate them; ``inf`` when overlapping and separating.
    """
    d = obstacles.positions - position  # (N, 2) robot -> obstacle
    rad = obstacles.radii + robot_radius
    c = d[:, 0] ** 2 + d[:, 1] ** 2 - rad**2  # (N,), <= 0 when overlapping
    wx = candidates[:, 0:1] - obstacles.velocities[:, 0]  # (K, N) relative velocity
    wy = candidates[:, 1:2] - obstacles.velocities[:, 1]
    dw = wx * d[:, 0] + wy * d[:, 1]
    disc = dw * dw - (wx * wx + wy * wy) * c
    overlap = c <= 0.0
    hit = (dw > 0.0) & (disc >= 0.0) & ~overlap
    denom = np.where(hit, dw + np.sqrt(np.maximum(disc, 0.0)), 1.0)
    with np.errstate(over="ignore"):  # c / (subnormal) -> inf, as it should
        ttc = np.where(hit, c / denom, np.inf)  # smaller root, stable form c / (dw + sqrt(disc))
    return np.where(overlap & (dw >= 0.0), 0.0, ttc)


def wall_time_to_collision(
    candidates: np.ndarray, position: np.ndarray, bounds: Bounds, half_size: float
) -> np.ndarray:
    """Time until the square footprint, moving at each candidate, touches a wall, s.

    Parameters
    ----------
    candidates : numpy.ndarray, shape (K, 2)
        Robot velocities, m/s.
    position : numpy.ndarray, shape (2,)
        Robot centre, m.
    bounds : Bounds
        Walls, m.
    half_size : float
        Half side of the axis-aligned footprint, m.

    Returns
    -------
    numpy.ndarray, shape (K,)
        ``inf`` for zero velocity or motion parallel to / away from every wall
        within reach; 0 when the footprint already touches (or crosses) the
        wall it moves toward.
    """
    lo = np.array([bounds.xmin, bounds.ymin]) + half_size
    hi = np.array([bounds.xmax, bounds.ymax]) - half_size
    gap_hi = np.maximum(hi - position, 0.0)
    gap_lo = np.maximum(position - lo, 0.0)
    pos = candidates > 0.0
    moving = pos | (candidates < 0.0)
    speed = np.where(moving, np.abs(candidates), 1.0)
    gap = np.where(pos, gap_hi, gap_lo)
    with np.errstate(over="ignore"):  # gap / (subnormal speed) -> inf, as it should
        t = np.where(moving, gap / speed, np.inf)
    return t.min(axis=1)


# --------------------------------------------------------------------------- evaluators
class BoundEvaluator(ABC):
    """Judge of candidate batches for one decision (made by :meth:`CandidateEvaluator.bind`)."""

    @abstractmethod
    def evaluate(self, candidates: np.ndarray) -> Evaluation:
        """Fitness and feasibility of ``candidates`` (K, 2), m/s."""

    @abstractmethod
    def time_to_collision(self, candidates: np.ndarray) -> np.ndarray:
        """Predicted time to the first contact of each candidate, s (K,); ``inf``: none.

        The planner only calls it in the fallback, when no candidate is feasible.
        """

    def search(
        self, u: np.ndarray, planner: GAPlanner
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The whole GA in one compiled call, or None to let the planner drive it.

        Parameters
        ----------
        u : numpy.ndarray
            Every random number of the decision (:meth:`GAPlanner.step`).
        planner : GAPlanner
            The planner searching (its configuration and packed GA settings).

        Returns
        -------
        tuple or None
            ``(population (P, 2) m/s, fitness (P,), feasible (P,))`` after the
            last generation, the same as the planner's own loop would give
            with :meth:`evaluate`; None: the planner runs that loop.
        """
        return None

    def fallback(
        self, population: np.ndarray, fan: np.ndarray
    ) -> tuple[np.ndarray, float, bool, str, float] | None:
        """Choice when the whole final population is infeasible, or None for the default.

        Parameters
        ----------
        population : numpy.ndarray, shape (P, 2)
            The final population, m/s.
        fan : numpy.ndarray, shape (F, 2)
            The planner's fallback fan, m/s.

        Returns
        -------
        tuple or None
            ``(velocity, fitness, feasible, source, predicted_contact)``; None
            lets the planner apply its own fallback (module doc).
        """
        return None


class CandidateEvaluator(ABC):
    """Strategy that judges batches of candidate velocities.

    Subclasses implement :meth:`bind`, which does the per-decision work once
    and returns a :class:`BoundEvaluator`; the planner binds once per
    decision and evaluates once per generation.

    Parameters
    ----------
    config : PlannerConfig
    """

    #: True when the evaluator reads :attr:`PlannerInputs.loop`.
    needs_loop_state: bool = False

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config

    @abstractmethod
    def bind(self, inputs: PlannerInputs) -> BoundEvaluator:
        """Prepare for one decision.

        Parameters
        ----------
        inputs : PlannerInputs
            With the obstacles already limited to the sensing range.
        """

    def evaluate(self, candidates: np.ndarray, inputs: PlannerInputs) -> Evaluation:
        """Judge one batch: ``bind(inputs).evaluate(candidates)``."""
        return self.bind(inputs).evaluate(np.asarray(candidates, dtype=float).reshape(-1, 2))


class PaperEvaluator(CandidateEvaluator):
    """The paper's judgement: Eq. 1-5 with the truncated VO and the wall rule."""

    def __init__(self, config: PlannerConfig) -> None:
        super().__init__(config)
        c = config
        self.packed = np.array(
            [
                *c.weights,
                c.v_max,
                c.robot_radius,
                c.vo_horizon,
                c.wall_horizon,
                SAFETY_ZERO[c.safety_zero],
                SAFETY_SPEED[c.safety_speed],
            ],
            dtype=float,
        )

    @property
    def needs_world_obstacles(self) -> bool:
        """True when ``R`` is taken over the world's obstacles (``repulsion_range`` set)."""
        return self.config.repulsion_range is not None

    def bind(self, inputs: PlannerInputs) -> BoundEvaluator:
        return _PaperBound(self, inputs)


def _xy(vec: np.ndarray | None) -> np.ndarray:
    """A float64 (2,) array (zeros for None)."""
    if vec is None:
        return np.zeros(2)
    return np.ascontiguousarray(vec, dtype=np.float64)


class _PaperBound(BoundEvaluator):
    """Fused, compiled form of :func:`fitness_terms` and the VO / wall rules.

    Feasibility is tested without division (``c <= H * (dw + sqrt(disc))``
    for obstacles, ``v.n >= gap / H_w`` for walls) by
    :func:`~gaavoid_cosim.controllers.kernels.paper_evaluate`.  The exact time
    to collision comes from :func:`obstacle_time_to_collision` and
    :func:`wall_time_to_collision`; the tests check that both forms agree.
    """

    def __init__(self, ev: PaperEvaluator, inputs: PlannerInputs) -> None:
        obs = inputs.obstacles
        b, half = inputs.bounds, inputs.half_size
        self._ev, self._inputs, self._n = ev, inputs, len(obs)
        self._cfg = ev.config
        opos = np.ascontiguousarray(obs.positions, dtype=np.float64)
        rep = repulsion_obstacles(inputs, self._cfg)
        self._args = (
            ev.packed,
            _xy(inputs.position),
            _xy(inputs.goal),
            _xy(inputs.velocity),
            _xy(inputs.previous),
            inputs.previous is not None,
            opos,
            np.ascontiguousarray(obs.velocities, dtype=np.float64),
            np.ascontiguousarray(obs.radii, dtype=np.float64),
            opos if rep is obs else np.ascontiguousarray(rep.positions, dtype=np.float64),
            np.array([b.xmin + half, b.ymin + half]),
            np.array([b.xmax - half, b.ymax - half]),
        )
        self._bound: tuple[np.ndarray, np.ndarray] | None = None

    def _constants(self) -> tuple[np.ndarray, np.ndarray]:
        if self._bound is None:
            cfg, pos, goal, _, prev, has_prev, opos, ovel, orad, rpos, lo, hi = self._args
            self._bound = K.paper_bind(
                pos, goal, prev, has_prev, opos, ovel, orad, rpos, lo, hi, cfg
            )
        return self._bound

    def evaluate(self, candidates: np.ndarray) -> Evaluation:
        consts, obst = self._constants()
        cand = np.ascontiguousarray(candidates, dtype=np.float64).reshape(-1, 2)
        fit = np.empty(len(cand))
        feas = np.empty(len(cand), dtype=bool)
        K.paper_evaluate(cand, consts, obst, fit, feas)
        return Evaluation(fit, feas)

    def search(
        self, u: np.ndarray, planner: GAPlanner
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return K.ga_paper(u, planner.packed, *self._args)

    def time_to_collision(self, candidates: np.ndarray) -> np.ndarray:
        inp = self._inputs
        t = wall_time_to_collision(candidates, inp.position, inp.bounds, inp.half_size)
        if self._n:
            t_obs = obstacle_time_to_collision(
                candidates, inp.position, inp.obstacles, self._cfg.robot_radius
            )
            t = np.minimum(t, t_obs.min(axis=1))
        return t


def _unit(vec: np.ndarray) -> np.ndarray:
    """``vec / |vec|``, or zeros for the zero vector (undefined direction)."""
    nv = math.hypot(vec[0], vec[1])
    return vec / nv if nv > 0.0 else np.zeros(2)


def register_evaluator(mode: str, cls: type[CandidateEvaluator]) -> None:
    """Make ``cls`` available as ``PlannerConfig(mode=mode)``."""
    if not (isinstance(cls, type) and issubclass(cls, CandidateEvaluator)):
        raise ValueError(f"register_evaluator: {cls!r} is not a CandidateEvaluator subclass")
    _EVALUATORS[str(mode)] = cls


def planner_modes() -> tuple[str, ...]:
    """Names of the registered evaluator modes (the built-in ones included)."""
    for mode in _BUILTIN_MODES:
        _load_mode(mode)
    return tuple(_EVALUATORS)


def evaluator_class(mode: str) -> type[CandidateEvaluator]:
    """The evaluator class registered as ``mode``."""
    _load_mode(mode)
    try:
        return _EVALUATORS[mode]
    except KeyError:
        raise ValueError(f"unknown planner mode {mode!r}; known: {planner_modes()}") from None


register_evaluator("paper", PaperEvaluator)


# --------------------------------------------------------------------------- planner
def crossover(p1: np.ndarray, p2: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Intermediate recombination, Eq. 6-7: ``p1 + k (p2 - p1)``.

    Parameters
    ----------
    p1, p2 : numpy.ndarray, shape (M, 2)
        Parent velocities, m/s.
    k : numpy.ndarray, shape (M, 1)
        One factor per child in [0, 1], applied to both components (as printed).

    Returns
    -------
    numpy.ndarray, shape (M, 2)
        Children, on the segment between their parents (so inside the disk).

    Notes
    -----
    The GA's own crossover is inside
    :func:`~gaavoid_cosim.controllers.kernels.ga_children` (the same formula).
    """
    return p1 + k * (p2 - p1)


def mutate_rows(
    children: np.ndarray,
    mask: np.ndarray,
    component: np.ndarray,
    factor: np.ndarray,
    v_max: float,
    rows: np.ndarray | None = None,
) -> None:
    """Eq. 8-9 with the square restored, in place.

    For each row where ``mask`` holds, component ``component`` (0 = x, 1 = y)
    is redrawn as ``factor * sqrt(v_max^2 - other^2)``, ``factor`` in [-1, 1],
    i.e. uniformly in the range that keeps ``|v| <= v_max``.

    Parameters
    ----------
    children : numpy.ndarray, shape (M, 2)
        Velocities, m/s; modified in place.
    mask : numpy.ndarray of bool, shape (M,)
    component : numpy.ndarray of int, shape (M,)
    factor : numpy.ndarray, shape (M,)
    v_max : float
        m/s.
    rows : numpy.ndarray, optional
        Not used (kept for callers of the earlier signature).

    Notes
    -----
    The GA's own mutation is :func:`~gaavoid_cosim.controllers.kernels.mutate_row`,
    which this applies row by row.
    """
    for i in np.flatnonzero(mask):
        children[i] = K.mutate_row(
            float(children[i, 0]), float(children[i, 1]), int(component[i]), float(factor[i]), v_max
        )


def _clip_speed(vec: np.ndarray, v_max: float) -> np.ndarray:
    """Copy of the 2-vector ``vec`` (m/s), scaled back onto the disk if longer than ``v_max``."""
    return np.array(K.clip_speed(float(vec[0]), float(vec[1]), v_max))


class GAPlanner:
    """The paper's GA planner: one velocity decision per frame.

    Parameters
    ----------
    config : PlannerConfig, optional
        Defaults to ``PlannerConfig()``.
    seed : int
        Seed of the planner's random generator.
    evaluator : CandidateEvaluator, optional
        Overrides the evaluator named by ``config.mode``.
    """

    def __init__(
        self,
        config: PlannerConfig | None = None,
        seed: int = 0,
        evaluator: CandidateEvaluator | None = None,
    ) -> None:
        self.config = config if config is not None else PlannerConfig()
        self.evaluator = (
            evaluator if evaluator is not None else _EVALUATORS[self.config.mode](self.config)
        )
        c = self.config
        ang = 2.0 * np.pi * np.arange(c.fallback_directions) / c.fallback_directions
        dirs = np.column_stack([np.cos(ang), np.sin(ang)])
        fan = np.concatenate([dirs * (s * c.v_max) for s in c.fallback_speeds])
        self._fan = np.array([_clip_speed(row, c.v_max) for row in fan])
        #: GA settings as the compiled search reads them: population, elite count,
        #: generations, tournament size, mutation probability, v_max (m/s).
        self.packed = np.array(
            [
                c.population,
                c.elite_count,
                c.generations,
                c.tournament_size,
                c.mutation_probability,
                c.v_max,
            ],
            dtype=float,
        )
        nc = c.population - c.elite_count
        self._u = np.empty(2 * c.population + c.generations * (2 * nc * c.tournament_size + 4 * nc))
        # Buffers of decide_on_world (made on its first call): the work vector
        # (frame.W_*), the final population for the fallback, the perceived obstacles.
        self._work: np.ndarray | None = None
        self._pop_out = np.empty((c.population, 2))
        self._seen = np.empty((0, OB_COUNT))
        self._lazy: tuple[float, float, float, int] | None = None
        self._last: PlannerDecision | None = None
        self._seed = seed
        self.reset(seed)

    @property
    def fan(self) -> np.ndarray:
        """The fallback fan, shape (D * S, 2), m/s; a copy."""
        return self._fan.copy()

    @property
    def last_decision(self) -> PlannerDecision | None:
        """Summary of the last decision, or None before the first.

        After :meth:`decide_on_world` chose the GA's best row, the summary is
        built when first read.
        """
        last = self._last
        if last is None and self._lazy is not None:
            vx, vy, fitness, n = self._lazy
            last = self._last = PlannerDecision(
                velocity=np.array([vx, vy]),
                fitness=fitness,
                feasible=True,
                fallback_used=False,
                source="ga",
                n_obstacles=n,
                predicted_contact=math.nan,
            )
        return last

    def reset(self, seed: int | None = None) -> None:
        """Restart the random generator, from ``seed`` or, when None, the last seed given."""
        if seed is not None:
            self._seed = seed
        self._rng = np.random.default_rng(self._seed)
        self._last = None
        self._lazy = None

    def step(self, t: float, inputs: PlannerInputs) -> np.ndarray:
        """Choose the velocity of this frame.

        Parameters
        ----------
        t : float
            Time of the frame, s (not used; the master owns time).
        inputs : PlannerInputs

        Returns
        -------
        numpy.ndarray, shape (2,)
            Chosen velocity, m/s, finite with ``|v| <= v_max``.
        """
        c = self.config
        perceived = perceive(inputs.position, inputs.obstacles, c.sensing_range)
        seen = inputs if perceived is inputs.obstacles else _with_obstacles(inputs, perceived)
        judge = self.evaluator.bind(seen)
        # Every random number of this decision, in one draw of fixed size.
        u = self._rng.random(out=self._u)
        found = judge.search(u, self)
        pop, fit, feas = found if found is not None else self._search(judge, seen, u)
        best_i = int(np.argmax(fit))
        if feas[best_i]:
            choice = (pop[best_i], float(fit[best_i]), True, "ga", math.nan)
        else:
            choice = judge.fallback(pop, self._fan) or self._fallback(judge, pop)
        return self._decided(choice, len(perceived))

    def _decided(self, choice: tuple, n_obstacles: int) -> np.ndarray:
        """The velocity of ``choice`` (clipped to ``v_max``, m/s), kept as :attr:`last_decision`.

        ``choice`` is ``(velocity, fitness, feasible, source, predicted_contact)``.
        """
        v = _clip_speed(choice[0], self.config.v_max)
        self._lazy = None
        self._last = PlannerDecision(
            velocity=v.copy(),
            fitness=choice[1],
            feasible=choice[2],
            fallback_used=choice[3] != "ga",
            source=choice[3],
            n_obstacles=n_obstacles,
            predicted_contact=choice[4],
        )
        return v

    def decide_on_world(
        self,
        frame: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        reach: float,
        surface: bool,
        inputs_of: Callable[[ObstacleSet], PlannerInputs],
    ) -> tuple[float, float]:
        """:meth:`step` of the paper mode on the world's obstacles, in one compiled call.

        The same decision as :meth:`step` on the inputs the stack builds (the
        stack's fast path, :class:`~gaavoid_cosim.controllers.stack.PaperController`):
        the world's perception, the GA, the choice of the fittest row
        (:func:`~gaavoid_cosim.controllers.frame.paper_decide_kernel`), with
        the fallback in Python when that row is infeasible.  For a planner with
        the :class:`PaperEvaluator` itself, an infinite ``sensing_range`` and
        no ``repulsion_range`` (the caller checks).

        Parameters
        ----------
        frame : numpy.ndarray, shape (FR_COUNT,)
            Robot centre (m), goal (m), measured velocity (m/s), previous
            output (m/s) and whether there is one, centre limits from the
            walls (m), in the slots ``FR_*`` of :mod:`~gaavoid_cosim.controllers.frame`.
        positions, velocities, radii : numpy.ndarray
            Every obstacle of the world: centres (N, 2) m, velocities (N, 2)
            m/s, radii (N,) m (read, not changed).
        reach : float
            Perception range, m.
        surface : bool
            The range is measured to the obstacle's surface (else its centre).
        inputs_of : callable
            ``inputs_of(perceived) -> PlannerInputs``: the inputs :meth:`step`
            would get, for the fallback (called only then).

        Returns
        -------
        tuple of float
            The chosen velocity ``(vx, vy)``, m/s, ``|v| <= v_max``.
        """
        work = self._work
        if work is None:
            work = self._work = np.empty(W_U + len(self._u))
            work[:W_CFG] = self.packed
            work[W_CFG:W_FR] = cast(PaperEvaluator, self.evaluator).packed
            self._u_view = work[W_U:]
            self._res_view = work[W_RES : W_RES + D_COUNT]
        work[W_FR : W_FR + FR_COUNT] = frame
        seen = self._seen
        if len(seen) != len(radii):
            seen = self._seen = np.empty((len(radii), OB_COUNT))
        self._rng.random(out=self._u_view)  # the draw of step (self._u)
        k = paper_decide_kernel(
            work, positions, velocities, radii, reach, surface, seen, self._pop_out
        )
        if k >= 0:
            vx, vy, fitness = self._res_view.tolist()
            self._last, self._lazy = None, (vx, vy, fitness, k)
            return vx, vy
        k = -1 - k
        perceived = ObstacleSet.trusted(
            seen[:k, OB_X : OB_X + 2].copy(),
            seen[:k, OB_VX : OB_VX + 2].copy(),
            seen[:k, OB_R].copy(),
        )
        judge = self.evaluator.bind(inputs_of(perceived))
        pop = self._pop_out.copy()
        choice = judge.fallback(pop, self._fan) or self._fallback(judge, pop)
        vx, vy = self._decided(choice, k).tolist()
        return vx, vy

    def _search(
        self, judge: BoundEvaluator, inputs: PlannerInputs, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The GA driven from here, judging each generation with ``judge.evaluate``.

        The same steps as the compiled searches (``kernels.ga_paper``), for
        evaluators without one.
        """
        c = self.config
        p, e, g = c.population, c.elite_count, c.generations
        nc = p - e
        width = 2 * nc * c.tournament_size + 4 * nc
        previous = inputs.previous
        pop = K.ga_seed_population(
            u,
            p,
            c.v_max,
            _xy(inputs.position),
            _xy(inputs.goal),
            _xy(inputs.velocity),
            _xy(previous),
            previous is not None,
        )
        ev = judge.evaluate(pop)
        fit, feas = np.asarray(ev.fitness, dtype=float), np.asarray(ev.feasible, dtype=bool)
        for gen in range(g):
            row = u[2 * p + gen * width : 2 * p + (gen + 1) * width]
            child = K.ga_children(
                pop, fit, row, nc, c.tournament_size, c.mutation_probability, c.v_max
            )
            keep = K.ga_keep(fit, e)
            ev = judge.evaluate(child)
            pop = np.concatenate([pop[keep], child])
            fit = np.concatenate([fit[keep], np.asarray(ev.fitness, dtype=float)])
            feas = np.concatenate([feas[keep], np.asarray(ev.feasible, dtype=bool)])
        return pop, fit, feas

    def _fallback(
        self, judge: BoundEvaluator, pop: np.ndarray
    ) -> tuple[np.ndarray, float, bool, str, float]:
        """Choice when the whole final population is infeasible (see module doc)."""
        ev_f = judge.evaluate(self._fan)
        if ev_f.feasible.any():
            j = int(np.argmax(ev_f.fitness))
            return self._fan[j], float(ev_f.fitness[j]), True, "fan", math.nan
        cand = np.concatenate([pop, self._fan])
        ttc = judge.time_to_collision(cand)
        j = int(np.argmax(ttc))  # first of equal times
        if ttc[j] < self.config.stop_time:
            return np.zeros(2), -np.inf, False, "stop", float(ttc[j])
        return cand[j], -np.inf, False, "longest_ttc", float(ttc[j])


def _with_obstacles(inputs: PlannerInputs, obstacles: ObstacleSet) -> PlannerInputs:
    """``inputs`` with other obstacles, without re-validating the rest."""
    out = copy.copy(inputs)
    object.__setattr__(out, "obstacles", obstacles)
    return out
