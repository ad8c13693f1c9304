"""A Gymnasium environment: the agent plans, the paper's stack and the FMU do the rest.

``import gaavoid_cosim.gym`` registers ``gaavoid/PaperObstacles-v0``::

    import gymnasium
    import gaavoid_cosim.gym  # noqa: F401  (registers the id)

    env = gymnasium.make("gaavoid/PaperObstacles-v0", scenario="paper", duration=20.0)
    obs, info = env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The environment is a thin layer over the stepping API
:class:`~gaavoid_cosim.experiments.cosim.CoSimulation`: one :meth:`~PaperObstaclesEnv.step`
is one frame of ``h = 1 / frame_rate`` seconds (1/30 s in the packaged scenarios), and the
action is passed to ``CoSimulation.step(velocity=...)``.  The agent replaces only the planner.
Gymnasium is an optional dependency: ``pip install "gaavoid-cosim[gym]"``.

Action
------
``Box(-v_max, v_max, shape=(2,), float32)``: the desired velocity ``[vx, vy]`` of the robot in
the world frame, m/s, with ``v_max = 3.5`` m/s (the planner's speed limit).  An action outside
the disk ``|v| <= v_max`` is first clipped to the box, then scaled onto the disk (direction
kept).  The velocity then goes through the paper's stack below the planner, as a planner's
output would: the reference filter (Eq. 12, a weighted moving average over ``period`` frames),
the speed PID (self-tuning unless ``pid="fixed"``) and the steering controller with its brake
rule, which turn it into wheel torques and a steering command for the plant.  The space is a
:class:`VelocityBox`: a ``Box`` whose ``sample()`` draws ``Box.sample()``'s numbers for the
same seed, faster.

Observation
-----------
``Box(shape=(14 + 7 K,), float32)``, ``K = n_obstacles`` (default 5).  World frame of the plane
(origin at its lower-left corner, x across, y along), SI units.  :attr:`PaperObstaclesEnv.labels`
names every entry with its unit.

==========  ==============================  =====  ===========================================
index       name                            unit   meaning
==========  ==============================  =====  ===========================================
0, 1        ``x``, ``y``                    m      robot centre
2           ``v``                           m/s    robot speed along its direction of travel
3, 4        ``cos_course``, ``sin_course``  1      direction of travel
5, 6        ``cos_psi``, ``sin_psi``        1      body yaw (orients the square footprint)
7, 8        ``goal_dx``, ``goal_dy``        m      goal-box centre minus robot centre
9, 10       ``v_ref_x``, ``v_ref_y``        m/s    the reference filter's output last frame
11, 12      ``last_vx``, ``last_vy``        m/s    the last action, after clipping
13          ``time_left``                   s      simulated time until truncation
14 + 7 k    ``obs{k}_dx``, ``obs{k}_dy``    m      obstacle centre minus robot centre
+2, +3      ``obs{k}_vx``, ``obs{k}_vy``    m/s    obstacle velocity
+4          ``obs{k}_radius``               m      obstacle disk radius
+5          ``obs{k}_clearance``            m      footprint-to-disk distance (< 0: contact)
+6          ``obs{k}_present``              1      1 for a perceived obstacle, 0 for padding
==========  ==============================  =====  ===========================================

The obstacle slots hold the ``K`` nearest obstacles the robot *perceives* (the scenario's
``[perception]`` range), nearest first by clearance, the exact signed distance between the
robot's rectangular footprint and the disk (:mod:`gaavoid_cosim.world.geometry`).  Unused slots
are all zeros (``present = 0``).  At ``t = 0`` ``v_ref`` and the last action are zero.  Bounds are
exact where they are known (unit vectors, radii, flags, ranges of a finite perception) and
infinite elsewhere (the last observation of an episode that leaves the plane lies outside it;
the plant bounds no speed).

Reward
------
Per frame, the sum of three terms (each also in ``info["reward_terms"]``):

* ``progress = progress_weight * (d_before - d_after)``, with ``d`` the distance from the robot
  centre to the goal box, m (0 inside); ``progress_weight`` default 1 per m;
* ``contact = -contact_penalty * onsets``, with ``onsets`` the obstacles whose contact with the
  footprint *begins* at the new frame (signed distance ``<= 0`` now, ``> 0`` one frame before):
  the paper's collision count, as :mod:`gaavoid_cosim.experiments.metrics` counts it;
  ``contact_penalty`` default 5 per contact;
* ``goal = goal_bonus`` on the frame the robot centre enters the goal box (default 10).

Contacts use every obstacle of the world, perceived or not.  Obstacles pass through the robot
(the world has no collision response), so a contact costs once per onset.

Episode end
-----------
``terminated`` when the robot centre is in the goal box, when it is outside the plane (it went
through a wall: the run ends there as a failure, as every run does, ``info["left_plane"]`` is
true and the frame's reward has no extra term), or when the plant faults (then the reward of
that frame is 0, the observation is the last valid one and ``info["error"]`` says what
failed).  ``truncated`` when the simulated time reaches ``duration`` (default the scenario's
timeout, 60 s for ``"paper"``) without any of these.  The registration's
``max_episode_steps`` is :data:`MAX_EPISODE_STEPS` (1800, the paper's 60 s), so
``gymnasium.make`` adds a ``TimeLimit`` that ends the default episode on the same step; for a
longer episode pass ``max_episode_steps=env.unwrapped.episode_steps`` (or ``-1``) as well.

Seeding
-------
``reset(seed=s)`` runs the episode of seed ``s``: the same obstacles and controller state as
``gaavoid_cosim.run(RunConfig(seed=s, ...))``, so the same seed and the same actions give the
same episode, bit for bit.  A later ``reset()`` without a seed draws the next episode's seed
from the environment's generator (``self.np_random``, seeded by ``s``).  Before any seed is
given, that generator is seeded from ``RunConfig.seed`` (default 0), so an environment that is
never seeded is reproducible too.

Info
----
``t`` (s, simulated time), ``seed`` (the episode's seed), ``reached_goal`` (bool),
``contacts`` (contact onsets so far, counting every frame the agent has seen, ``t = 0``
included), ``in_contact`` (obstacles touching the footprint now), ``wall_contacts`` (onsets of
contact between the footprint and one of the plane's four walls so far, counted the same way;
not in ``contacts`` and not in the reward), ``left_plane`` (bool), ``min_clearance`` (m, the
smallest footprint-to-disk distance now over all obstacles; ``inf`` without obstacles),
``goal_distance`` (m), ``reward_terms`` (dict of the three terms above; in ``step`` only) and
``error`` (the plant fault, or ``None``).  :meth:`PaperObstaclesEnv.result` gives the episode's
:class:`~gaavoid_cosim.experiments.result.RunResult` (log, ``metrics()``, ``save()``); its
``collisions`` count the logged frames, which stop one frame before the last state the agent saw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # pragma: no cover - exercised in a subprocess by the tests
    raise ImportError(
        "gaavoid_cosim.gym needs Gymnasium, which is not installed: "
        'pip install "gaavoid-cosim[gym]"'
    ) from exc

from gaavoid_cosim.core.boundary import BoundaryError, describe, pair_problem
from gaavoid_cosim.core.compiled import njit_cached
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.experiments.config import RUN_RANGES, RunConfig
from gaavoid_cosim.experiments.cosim import CoSimulation, run_frames
from gaavoid_cosim.experiments.result import RunResult
from gaavoid_cosim.world import load_scenario
from gaavoid_cosim.world.geometry import footprint_disk_distance

#: What an action must be, for the messages that refuse one.
_ACTION = (
    "an action must be a velocity [vx, vy] in m/s: a numpy array of two finite real floats "
    "(or a list or tuple of two real numbers), clipped to the action space"
)

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "EnvSettings", "PaperObstaclesEnv", "VelocityBox"]

#: The registered id.
ENV_ID = "gaavoid/PaperObstacles-v0"

#: ``max_episode_steps`` of the registration: the default episode's frames, computed from the
#: default (``"paper"``) scenario's timeout and frame rate (60 s at 30 frames per second: 1800).
#: ``gymnasium.make`` wraps the environment in a ``TimeLimit`` of that many steps; a longer
#: episode needs its own ``gymnasium.make(..., max_episode_steps=n)``
#: (``env.unwrapped.episode_steps``).
MAX_EPISODE_STEPS = run_frames(load_scenario("paper"), None)[1]

#: RunConfig fields that only the built-in planners read; the agent is the planner here.
_PLANNER_FIELDS = ("planner", "weights", "population", "generations")

#: Entries before the obstacle slots: (name, unit).
_HEAD: tuple[tuple[str, str], ...] = (
    ("x", "m"),
    ("y", "m"),
    ("v", "m/s"),
    ("cos_course", "1"),
    ("sin_course", "1"),
    ("cos_psi", "1"),
    ("sin_psi", "1"),
    ("goal_dx", "m"),
    ("goal_dy", "m"),
    ("v_ref_x", "m/s"),
    ("v_ref_y", "m/s"),
    ("last_vx", "m/s"),
    ("last_vy", "m/s"),
    ("time_left", "s"),
)
#: Entries of one obstacle slot: (name, unit).
_SLOT: tuple[tuple[str, str], ...] = (
    ("dx", "m"),
    ("dy", "m"),
    ("vx", "m/s"),
    ("vy", "m/s"),
    ("radius", "m"),
    ("clearance", "m"),
    ("present", "1"),
)


# --------------------------------------------------------------------------- the frame's kernel
#
# One compiled call per step computes what the environment adds to a frame: the signed
# footprint-to-disk distance of every obstacle (contacts, their onsets, the smallest
# clearance), the goal distance, and the observation with its obstacle slots, cast to
# float32 and clipped to the bounds.  It does the numpy forms' arithmetic in their order --
# ``footprint_disk_distance`` and ``Goal.distance`` (``math.hypot`` compiled matches
# ``np.hypot`` bit for bit), ``np.argsort(kind="stable")`` (a stable insertion sort), the
# float32 cast and ``np.clip`` -- so the numbers are the same to the last bit (the tests
# compare both).  Trigonometry and the filter's output are computed outside, as before.


def _rect_sdf(px, py, a, b):  # pragma: no cover - compiled
    """``rectangle_sdf`` of one point ``(px, py)`` to the rectangle of half extents ``(a, b)``."""
    qx = abs(px) - a
    qy = abs(py) - b
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    inside = min(max(qx, qy), 0.0)
    return outside + inside


def _clearance(cx, cy, r, x, y, c, s, a, b):  # pragma: no cover - compiled
    """``footprint_disk_distance`` of one disk: centre ``(cx, cy)``, radius ``r``."""
    dx = cx - x
    dy = cy - y
    return _rect_sdf(c * dx + s * dy, -s * dx + c * dy, a, b) - r


def _clip32(value, lo, hi):  # pragma: no cover - compiled
    """``np.clip`` of one float32 (NaN kept; a tie keeps the bound, as numpy's loop does)."""
    if value != value:
        return value
    m = value if value > lo else lo
    if m != m:
        return m
    return m if m < hi else hi


def _frame_kernel(
    head, world_pos, world_r, contact, seen_pos, seen_vel, seen_r, geometry, bounds, obs
):  # pragma: no cover - compiled
    # head: the observation's first entries (x and y first), then cos psi and sin psi of the
    # footprint (numpy's); geometry: the footprint's half length and half width, the goal
    # box's centre x, y and half sizes; bounds: the observation's low (row 0) and high (row 1)
    h = head.shape[0] - 2  # the observation's entries before the obstacle slots
    x, y, c, s = head[0], head[1], head[h], head[h + 1]
    a, b = geometry[0], geometry[1]
    n = world_pos.shape[0]
    onsets = 0
    touching = 0
    nearest = math.inf
    for i in range(n):
        d = _clearance(world_pos[i, 0], world_pos[i, 1], world_r[i], x, y, c, s, a, b)
        now = d <= 0.0
        if now:
            touching += 1
            if not contact[i]:
                onsets += 1
        contact[i] = now
        if d < nearest or d != d:
            nearest = d
    d_goal = max(_rect_sdf(x - geometry[2], y - geometry[3], geometry[4], geometry[5]), 0.0)
    for j in range(h):
        obs[j] = np.float32(head[j])
    for j in range(h, obs.shape[0]):
        obs[j] = np.float32(0.0)
    k = (obs.shape[0] - h) // 7
    m = seen_pos.shape[0]
    if k > 0 and m > 0:
        dist = np.empty(m)
        order = np.empty(m, dtype=np.int64)
        for i in range(m):
            dist[i] = _clearance(seen_pos[i, 0], seen_pos[i, 1], seen_r[i], x, y, c, s, a, b)
            # stable insertion: after every earlier obstacle of equal clearance
            j = i
            while j > 0 and dist[i] < dist[order[j - 1]]:
                order[j] = order[j - 1]
                j -= 1
            order[j] = i
        for slot in range(min(k, m)):
            i = order[slot]
            base = h + 7 * slot
            obs[base] = np.float32(seen_pos[i, 0] - x)
            obs[base + 1] = np.float32(seen_pos[i, 1] - y)
            obs[base + 2] = np.float32(seen_vel[i, 0])
            obs[base + 3] = np.float32(seen_vel[i, 1])
            obs[base + 4] = np.float32(seen_r[i])
            obs[base + 5] = np.float32(dist[i])
            obs[base + 6] = np.float32(1.0)
    for j in range(obs.shape[0]):
        obs[j] = _clip32(obs[j], bounds[0, j], bounds[1, j])
    return onsets, touching, nearest, d_goal


# The helpers are compiled into the kernel (numba reads these globals when it compiles it).
_rect_sdf = njit_cached(_rect_sdf)
_clearance = njit_cached(_clearance)
_clip32 = njit_cached(_clip32)
#: ``frame_kernel(head, world_pos, world_r, contact, seen_pos, seen_vel, seen_r, geometry,
#: bounds, obs) -> (onsets, in_contact, min_clearance, goal_distance)``: updates ``contact``
#: (bool, one per obstacle) and writes the observation to ``obs`` (float32).
frame_kernel = njit_cached(_frame_kernel)


class VelocityBox(spaces.Box):
    """The action space: a bounded ``Box`` whose :meth:`sample` draws Box's numbers faster.

    ``Box.sample`` sorts the coordinates by the kind of their interval (bounded, bounded on
    one side, unbounded) and makes one generator call per kind; every coordinate of this box
    is bounded, so the other kinds are empty, draw nothing, and the samples are its one
    uniform draw cast to the box's dtype.  That draw is all this ``sample`` makes, with the
    bounds as two numbers when every coordinate has the same ones (numpy's uniform computes
    ``low + (high - low) u`` either way; the scalar form skips its broadcasting).  The same
    seed gives the same samples as ``Box.sample`` (the tests compare both), in a fraction of
    its time.  A mask or a probability goes to ``Box.sample`` (which refuses them).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not self.is_bounded("both"):
            raise ValueError("VelocityBox needs finite bounds on every coordinate")
        low, high = self.low.astype(float), self.high.astype(float)
        same = bool(np.all(low == low.flat[0]) and np.all(high == high.flat[0]))
        self._bounds: tuple[Any, Any] = (
            (float(low.flat[0]), float(high.flat[0])) if same else (self.low, self.high)
        )

    def sample(self, mask: None = None, probability: None = None) -> Any:
        """A uniform sample of the box, m/s; see the class documentation."""
        if mask is not None or probability is not None:
            return super().sample(mask, probability)
        low, high = self._bounds
        return self.np_random.uniform(low, high, size=self.shape).astype(self.dtype)


@dataclass(frozen=True)
class EnvSettings:
    """The environment's own settings (the run's are a :class:`RunConfig`).

    Parameters
    ----------
    n_obstacles : int
        ``K``, obstacle slots in the observation, >= 0.
    progress_weight : float
        Reward per metre of progress towards the goal box, 1/m, finite.
    contact_penalty : float
        Reward subtracted per contact onset, >= 0.
    goal_bonus : float
        Reward on reaching the goal box, finite.
    """

    n_obstacles: int = 5
    progress_weight: float = 1.0
    contact_penalty: float = 5.0
    goal_bonus: float = 10.0

    def __post_init__(self) -> None:
        k = self.n_obstacles
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"n_obstacles must be an integer >= 0, got {k!r}")
        for name in ("progress_weight", "contact_penalty", "goal_bonus"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if self.contact_penalty < 0:
            raise ValueError(f"contact_penalty must be >= 0, got {self.contact_penalty!r}")


class PaperObstaclesEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The robot among moving obstacles; the agent chooses the desired velocity each frame.

    See the module documentation for the action, observation, reward and termination.

    Parameters
    ----------
    scenario : str or pathlib.Path
        Packaged scenario name (``"paper"``, ``"dense"``) or a scenario TOML file.
    plant : str or pathlib.Path, optional
        FMU file; default the reference plant (built when missing).
    seed : int
        Seed of the first episode when ``reset`` is given none, >= 0.
    duration : float, optional
        Episode length limit, s; default the scenario's timeout.
    period, pid, plant_map, rtol, interface
        The :class:`RunConfig` fields of the stack below the planner and of the plant: filter
        period ``M`` (frames), ``"adaptive"`` or ``"fixed"`` PID, mapping file, solver
        tolerance, FMI interface (``"auto"``, ``"me"`` or ``"cs"``).
    n_obstacles, progress_weight, contact_penalty, goal_bonus
        :class:`EnvSettings`.
    render_mode : None
        No render mode is offered; plot an episode with ``env.unwrapped.result().save(dir)``.

    Raises
    ------
    ValueError
        For a bad setting, or a planner field of :class:`RunConfig` (``planner``,
        ``weights``, ``population``, ``generations``): here the agent is the planner.
    """

    metadata: dict[str, Any] = {"render_modes": [], "render_fps": 30}

    def __init__(
        self,
        scenario: str | Path = "paper",
        *,
        plant: str | Path | None = None,
        seed: int = 0,
        duration: float | None = None,
        n_obstacles: int = 5,
        progress_weight: float = 1.0,
        contact_penalty: float = 5.0,
        goal_bonus: float = 10.0,
        render_mode: str | None = None,
        **run_config: Any,
    ) -> None:
        planner_fields = sorted(set(run_config) & set(_PLANNER_FIELDS))
        if planner_fields:
            raise ValueError(
                f"{', '.join(planner_fields)}: not a setting of the Gymnasium environment, "
                "where the agent is the planner (settings of the stack below it: period, pid, "
                "plant_map, rtol)"
            )
        unknown = sorted(set(run_config) - {"period", "pid", "plant_map", "rtol", "interface"})
        if unknown:
            raise TypeError(
                f"unknown setting(s) {', '.join(unknown)} of {ENV_ID}; known: scenario, plant, "
                "seed, duration, period, pid, plant_map, rtol, interface, n_obstacles, "
                "progress_weight, contact_penalty, goal_bonus"
            )
        if render_mode is not None:
            raise ValueError(
                f"render_mode {render_mode!r} is not offered (none is); "
                "save an episode's plots with env.unwrapped.result().save(directory)"
            )
        self.render_mode = render_mode
        self.settings = EnvSettings(n_obstacles, progress_weight, contact_penalty, goal_bonus)
        self.config = RunConfig(
            scenario=scenario, seed=seed, duration=duration, plant=plant, **run_config
        )
        self.sim = CoSimulation(self.config)
        self.scenario = self.sim.scenario
        self._v_max = float(self.sim.controller.config.planner.v_max)  # type: ignore[attr-defined]
        self._limit = float(duration) if duration is not None else self.scenario.run.timeout
        self._steps = run_frames(self.scenario, self._limit)[1]
        self._half = self.scenario.robot.half_extents
        self.action_space = VelocityBox(-self._v_max, self._v_max, shape=(2,), dtype=np.float32)
        self._low, self._high = self._bounds()
        self.observation_space = spaces.Box(self._low, self._high, dtype=np.float32)
        self._episode_seed = seed
        self._seeded = False
        self._contact = np.zeros(self.scenario.n_obstacles, dtype=bool)
        self._contacts = 0
        self._wall_contact: tuple[bool, ...] = (False,) * 4  # per wall: touching last frame
        self._wall_contacts = 0
        self._last_action = np.zeros(2)
        self._last_obs: np.ndarray | None = None
        # Per-step constants and buffers of the frame's kernel.
        n = self.scenario.n_obstacles
        self._radii = np.zeros(n)
        self._positions = np.zeros((n, 2))
        goal = self.scenario.goal
        centre = np.asarray(goal.center, dtype=float)
        self._geometry = np.array([*self._half, *centre, *goal.half_extents])
        self._goal_center = (float(centre[0]), float(centre[1]))
        self._bounds32 = np.stack([self._low, self._high])
        self._goal_distance = math.nan
        # The filter's weights and their sums, by the number of samples in its window.
        reference = self.sim.controller.reference  # type: ignore[attr-defined]
        weights = reference.weights
        self._reference = reference
        self._weights = [(w, w.sum()) for w in (weights[:k] for k in range(len(weights) + 1))]

    # ------------------------------------------------------------------ spaces
    @property
    def duration(self) -> float:
        """The episode length limit, s (``truncated`` when the simulated time reaches it)."""
        return self._limit

    @property
    def episode_steps(self) -> int:
        """Steps of an episode that runs to its ``duration`` (frames of ``h`` s)."""
        return self._steps

    @property
    def last_velocity(self) -> np.ndarray:
        """The last action after clipping: the velocity given to the stack, m/s (a copy)."""
        return np.array(self._last_action, dtype=float)

    @property
    def labels(self) -> tuple[str, ...]:
        """Every observation entry as ``"name [unit]"``, in order."""
        head = [f"{name} [{unit}]" for name, unit in _HEAD]
        slots = [
            f"obs{k}_{name} [{unit}]"
            for k in range(self.settings.n_obstacles)
            for name, unit in _SLOT
        ]
        return (*head, *slots)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        inf, v, limit = np.inf, self._v_max, self._limit
        # x, y, v, course, psi, goal offset: the last state of an episode may lie off the
        # plane (it ends there), no speed is bounded
        head_low = [-inf, -inf, -inf, -1.0, -1.0, -1.0, -1.0, -inf, -inf]
        head_high = [inf, inf, inf, 1.0, 1.0, 1.0, 1.0, inf, inf]
        # v_ref (an average of clipped actions), the last action, time left
        head_low += [-v, -v, -v, -v, 0.0]
        head_high += [v, v, v, v, limit]
        radii = self.scenario.obstacle_radii()
        r_max = float(radii.max()) if radii.size else 0.0
        speeds = [s for group in self.scenario.obstacles for s in group.speeds]
        s_max = float(max(speeds)) if speeds else 0.0
        reach = self.scenario.perception.range + r_max  # centre distance of a perceived obstacle
        d_min = -(float(self._half.min()) + r_max)  # clearance of a disk centred on the robot
        slot_low = [-reach, -reach, -s_max, -s_max, 0.0, d_min, 0.0]
        slot_high = [reach, reach, s_max, s_max, r_max, self.scenario.perception.range, 1.0]
        k = self.settings.n_obstacles
        low = np.array(head_low + slot_low * k, dtype=np.float32)
        high = np.array(head_high + slot_high * k, dtype=np.float32)
        return low, high

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; see the module documentation for the seeding rule.

        Parameters
        ----------
        seed : int, optional
            The episode's seed, in [0, 2**32) (obstacles and controllers).
        options : dict, optional
            Not used; must be empty.

        Returns
        -------
        observation : numpy.ndarray
        info : dict
        """
        if options:
            raise ValueError(f"reset() takes no options, got {sorted(options)}")
        if seed is not None:
            why = RUN_RANGES["seed"].problem(seed)  # the seeds of every entry point
            if why is not None:
                raise ValueError(f"reset(seed=...) {why}")
            super().reset(seed=int(seed))
            episode_seed = int(seed)
        elif not self._seeded:
            super().reset(seed=self.config.seed)
            episode_seed = self.config.seed
        else:
            episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        self._seeded = True
        self._episode_seed = episode_seed
        state = self.sim.reset(episode_seed, duration=self._limit)
        if self.sim.error is not None:
            raise RuntimeError(f"the plant failed at reset: {self.sim.error}")
        self._last_action = np.zeros(2)
        world = self.sim.world
        self._radii = world.radii
        self._positions = np.zeros((len(self._radii), 2))
        self._contact = np.zeros(len(self._radii), dtype=bool)
        self._wall_contact = (False,) * 4
        obs, onsets, touching, nearest = self._frame(state)
        self._contacts = onsets
        self._wall_contacts = self._wall_onsets(state)
        self._last_obs = obs
        info = {
            "t": self.sim.t,
            "seed": self._episode_seed,
            "reached_goal": self.sim.reached_goal,
            "contacts": self._contacts,
            "in_contact": touching,
            "wall_contacts": self._wall_contacts,
            "left_plane": self.sim.left_plane,
            "min_clearance": nearest,
            "goal_distance": self._goal_distance,
            "error": self.sim.error,
        }
        return obs.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the desired velocity ``action`` (m/s) for one frame.

        Returns
        -------
        observation, reward, terminated, truncated, info
            As documented in the module documentation.
        """
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        velocity = self._clip(self._checked(action))
        sim = self.sim
        before = sim.state
        d_before = self._goal_distance  # of ``before``: the last state observed
        state = sim.step(velocity=velocity)
        self._last_action = velocity
        error = sim.error
        if error is not None:
            info = self._info(before, self._clearances(before))
            info["reward_terms"] = {"progress": 0.0, "contact": 0.0, "goal": 0.0}
            return self._last_obs.copy(), 0.0, True, False, info
        obs, onsets, touching, nearest = self._frame(state)
        self._contacts += onsets
        self._wall_contacts += self._wall_onsets(state)
        reached = sim.reached_goal
        left = sim.left_plane
        s = self.settings
        terms = {
            "progress": s.progress_weight * (d_before - self._goal_distance),
            "contact": -s.contact_penalty * onsets,
            "goal": s.goal_bonus if reached else 0.0,
        }
        self._last_obs = obs
        info = {
            "t": sim.t,
            "seed": self._episode_seed,
            "reached_goal": reached,
            "contacts": self._contacts,
            "in_contact": touching,
            "wall_contacts": self._wall_contacts,
            "left_plane": left,
            "min_clearance": nearest,
            "goal_distance": self._goal_distance,
            "error": error,
            "reward_terms": terms,
        }
        reward = float(terms["progress"] + terms["contact"] + terms["goal"])
        return obs.copy(), reward, bool(reached or left), bool(sim.truncated), info

    def close(self) -> None:
        """End the episode (the plant stays loaded in this process for the next environment)."""
        self.sim.close()
        self._last_obs = None

    def result(self) -> RunResult:
        """The current episode as a run result: its log, ``metrics()`` and ``save(dir)``."""
        return self.sim.result()

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _checked(action: Any) -> tuple[float, float]:
        """The action as two finite floats, m/s; anything else is refused with its value."""
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
            vx, vy = float(action[0]), float(action[1])
            if math.isfinite(vx) and math.isfinite(vy):
                return vx, vy  # any finite float is clipped to the box
        else:
            problem = pair_problem(action)
            if problem is not None:
                raise BoundaryError(f"the action {describe(action)}: {problem}; {_ACTION}")
            vx, vy = float(action[0]), float(action[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise BoundaryError(f"the action {describe(action)} is not finite; {_ACTION}")
        return vx, vy

    def _clip(self, a: tuple[float, float]) -> np.ndarray:
        """Clip to the box, then scale onto the disk ``|v| <= v_max`` (direction kept), m/s."""
        v = self._v_max
        vx = min(max(a[0], -v), v)
        vy = min(max(a[1], -v), v)
        speed = math.hypot(vx, vy)
        if speed > v:
            scale = v / speed
            return np.array([vx * scale, vy * scale])
        return np.array([vx, vy])

    def _frame(self, state: RobotState) -> tuple[np.ndarray, int, int, float]:
        """The observation of ``state``, the contact onsets and contacts now, the min clearance.

        Updates the contact flags and :attr:`_goal_distance`, m.
        """
        x, y, psi = state.x, state.y, state.psi
        world = self.sim.world
        world.copy_positions(self._positions)
        seen = world.perceive_xy(x, y)
        course = state.course
        reference = self._reference
        n = reference.count
        if n:
            w, total = self._weights[n]
            v_ref = (w @ reference.history[:n]) / total
            v_ref_x, v_ref_y = v_ref[0], v_ref[1]
        else:
            v_ref_x = v_ref_y = 0.0
        gx, gy = self._goal_center
        last = self._last_action
        p = np.float64(psi)  # the footprint turns by numpy's cos and sin, as before
        head = np.array(
            (
                x,
                y,
                state.v,
                math.cos(course),
                math.sin(course),
                math.cos(psi),
                math.sin(psi),
                gx - x,
                gy - y,
                v_ref_x,
                v_ref_y,
                last[0],
                last[1],
                max(self._limit - self.sim.t, 0.0),
                np.cos(p),
                np.sin(p),
            )
        )
        obs = np.empty(len(self._low), dtype=np.float32)
        onsets, touching, nearest, self._goal_distance = frame_kernel(
            head, self._positions, self._radii, self._contact,
            seen.positions, seen.velocities, seen.radii, self._geometry, self._bounds32, obs,
        )  # fmt: skip
        return obs, onsets, touching, nearest

    def _wall_onsets(self, state: RobotState) -> int:
        """Walls whose contact with the footprint begins at ``state``; updates the wall flags."""
        gaps = self.sim.world.wall_gaps(state.x, state.y, state.psi)
        touching = tuple(g <= 0.0 for g in gaps)
        before = self._wall_contact
        onsets = sum(now and not was for now, was in zip(touching, before, strict=True))
        self._wall_contact = touching
        return onsets

    def _clearances(self, state: RobotState) -> np.ndarray:
        obstacles = self.sim.world.obstacles()
        if not len(obstacles):
            return np.zeros(0)
        return footprint_disk_distance(
            state.x, state.y, state.psi, self._half, obstacles.positions, obstacles.radii
        )

    def _info(self, state: RobotState, distances: np.ndarray) -> dict[str, Any]:
        return {
            "t": self.sim.t,
            "seed": self._episode_seed,
            "reached_goal": self.sim.reached_goal,
            "contacts": self._contacts,
            "in_contact": int(np.count_nonzero(distances <= 0.0)),
            "wall_contacts": self._wall_contacts,
            "left_plane": self.sim.left_plane,
            "min_clearance": float(distances.min()) if distances.size else math.inf,
            "goal_distance": float(self.scenario.goal.distance(state.position)),
            "error": self.sim.error,
        }


if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="gaavoid_cosim.gym:PaperObstaclesEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
