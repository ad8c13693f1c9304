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
rule, which turn it into wheel torques and a steering command for the plant.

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
infinite elsewhere (the robot may leave the plane; the plant bounds no speed).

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
``terminated`` when the robot centre is in the goal box, or when the plant faults (then the
reward of that frame is 0, the observation is the last valid one and ``info["error"]`` says
what failed).  ``truncated`` when the simulated time reaches ``duration`` (default the
scenario's timeout, 60 s for ``"paper"``) without either.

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
included), ``in_contact`` (obstacles touching the footprint now), ``min_clearance`` (m, the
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

from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.cosim import CoSimulation
from gaavoid_cosim.experiments.result import RunResult
from gaavoid_cosim.world.geometry import footprint_disk_distance

__all__ = ["ENV_ID", "EnvSettings", "PaperObstaclesEnv"]

#: The registered id.
ENV_ID = "gaavoid/PaperObstacles-v0"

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
    period, pid, plant_map, rtol
        The :class:`RunConfig` fields of the stack below the planner: filter period ``M``
        (frames), ``"adaptive"`` or ``"fixed"`` PID, mapping file, solver tolerance.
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
        unknown = sorted(set(run_config) - {"period", "pid", "plant_map", "rtol"})
        if unknown:
            raise TypeError(
                f"unknown setting(s) {', '.join(unknown)} of {ENV_ID}; known: scenario, plant, "
                "seed, duration, period, pid, plant_map, rtol, n_obstacles, progress_weight, "
                "contact_penalty, goal_bonus"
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
        self._half = self.scenario.robot.half_extents
        self.action_space = spaces.Box(-self._v_max, self._v_max, shape=(2,), dtype=np.float32)
        self._low, self._high = self._bounds()
        self.observation_space = spaces.Box(self._low, self._high, dtype=np.float32)
        self._episode_seed = seed
        self._seeded = False
        self._contact = np.zeros(self.scenario.n_obstacles, dtype=bool)
        self._contacts = 0
        self._last_action = np.zeros(2)
        self._last_obs: np.ndarray | None = None

    # ------------------------------------------------------------------ spaces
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
        # x, y, v, course, psi, goal offset: the robot may leave the plane, no speed is bounded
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
            The episode's seed, >= 0 (obstacles and controllers).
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
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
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
        distances = self._clearances(state)
        self._contact = distances <= 0.0
        self._contacts = int(np.count_nonzero(self._contact))
        obs = self._observe(state)
        self._last_obs = obs
        return obs.copy(), self._info(state, distances)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the desired velocity ``action`` (m/s) for one frame.

        Returns
        -------
        observation, reward, terminated, truncated, info
            As documented in the module documentation.
        """
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be a finite [vx, vy] in m/s, got {action!r}")
        velocity = self._clip(a)
        before = self.sim.state
        d_before = float(self.scenario.goal.distance(before.position))
        state = self.sim.step(velocity=velocity)
        self._last_action = velocity
        if self.sim.error is not None:
            info = self._info(before, self._clearances(before))
            info["reward_terms"] = {"progress": 0.0, "contact": 0.0, "goal": 0.0}
            return self._last_obs.copy(), 0.0, True, False, info
        distances = self._clearances(state)
        contact = distances <= 0.0
        onsets = int(np.count_nonzero(contact & ~self._contact))
        self._contact = contact
        self._contacts += onsets
        reached = self.sim.reached_goal
        s = self.settings
        terms = {
            "progress": s.progress_weight
            * (d_before - float(self.scenario.goal.distance(state.position))),
            "contact": -s.contact_penalty * onsets,
            "goal": s.goal_bonus if reached else 0.0,
        }
        obs = self._observe(state)
        self._last_obs = obs
        info = self._info(state, distances)
        info["reward_terms"] = terms
        reward = float(terms["progress"] + terms["contact"] + terms["goal"])
        return obs.copy(), reward, bool(reached), bool(self.sim.truncated), info

    def close(self) -> None:
        """End the episode (the plant stays loaded in this process for the next environment)."""
        self.sim.close()
        self._last_obs = None

    def result(self) -> RunResult:
        """The current episode as a run result: its log, ``metrics()`` and ``save(dir)``."""
        return self.sim.result()

    # ------------------------------------------------------------------ helpers
    def _clip(self, a: np.ndarray) -> np.ndarray:
        a = np.clip(a, -self._v_max, self._v_max)
        speed = math.hypot(a[0], a[1])
        return a * (self._v_max / speed) if speed > self._v_max else a

    def _clearances(self, state: RobotState) -> np.ndarray:
        obstacles = self.sim.world.obstacles()
        if not len(obstacles):
            return np.zeros(0)
        return footprint_disk_distance(
            state.x, state.y, state.psi, self._half, obstacles.positions, obstacles.radii
        )

    def _v_ref(self) -> np.ndarray:
        reference = self.sim.controller.reference  # type: ignore[attr-defined]
        n = reference.count
        if n == 0:
            return np.zeros(2)
        w = reference.weights[:n]
        return np.asarray((w @ reference.history[:n]) / w.sum())

    def _observe(self, state: RobotState) -> np.ndarray:
        goal = np.asarray(self.scenario.goal.center, dtype=float) - state.position
        head = [
            state.x,
            state.y,
            state.v,
            math.cos(state.course),
            math.sin(state.course),
            math.cos(state.psi),
            math.sin(state.psi),
            goal[0],
            goal[1],
            *self._v_ref(),
            *self._last_action,
            max(self._limit - self.sim.t, 0.0),
        ]
        k = self.settings.n_obstacles
        slots = np.zeros((k, len(_SLOT)))
        perceived = self.sim.world.perceive(state.position)
        if k and len(perceived):
            clearance = footprint_disk_distance(
                state.x, state.y, state.psi, self._half, perceived.positions, perceived.radii
            )
            nearest = np.argsort(clearance, kind="stable")[:k]
            n = len(nearest)
            slots[:n, 0:2] = perceived.positions[nearest] - state.position
            slots[:n, 2:4] = perceived.velocities[nearest]
            slots[:n, 4] = perceived.radii[nearest]
            slots[:n, 5] = clearance[nearest]
            slots[:n, 6] = 1.0
        obs = np.concatenate([np.asarray(head, dtype=float), slots.reshape(-1)])
        # float32 rounding may step a value just past an exact bound; nothing else can.
        return np.clip(obs.astype(np.float32), self._low, self._high)

    def _info(self, state: RobotState, distances: np.ndarray) -> dict[str, Any]:
        return {
            "t": self.sim.t,
            "seed": self._episode_seed,
            "reached_goal": self.sim.reached_goal,
            "contacts": self._contacts,
            "in_contact": int(np.count_nonzero(distances <= 0.0)),
            "min_clearance": float(distances.min()) if distances.size else math.inf,
            "goal_distance": float(self.scenario.goal.distance(state.position)),
            "error": self.sim.error,
        }


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="gaavoid_cosim.gym:PaperObstaclesEnv")
