"""The paper's control stack as one frame controller.

Per frame, in this fixed order (``docs/decisions.md``, co-simulation timing):

1. perception: the world's obstacles within the sensing range;
2. :class:`~gaavoid_cosim.controllers.planner.GAPlanner` -> ``v_plan``;
3. :class:`~gaavoid_cosim.controllers.reference.ReferenceFilter` (Eq. 12) -> ``v_ref``;
4. :class:`~gaavoid_cosim.controllers.speed.SpeedController` on ``|v_ref|``;
5. :class:`~gaavoid_cosim.controllers.steering.SteeringController` on the
   direction of ``v_ref``, with the brake rule;
6. :func:`~gaavoid_cosim.controllers.actuation.combine` -> plant inputs.

The speed controller's one-frame sensitivity comes from the plant adapter
(FMU directional derivatives) when it has one, else from
:attr:`StackConfig.nominal_sensitivity`, the reference plant's
``h / (r_w m_eff)``.

Planners (:mod:`gaavoid_cosim.controllers.registry`)
----------------------------------------------------
* ``"paper"``: the GA with the paper's VO test (the default);
* ``"rollout"``: the GA judging candidates by their predicted closed-loop
  path (:mod:`gaavoid_cosim.controllers.rollout`); the stack hands it a
  snapshot of the reference filter, speed and steering controllers every
  frame, and carries out its emergency brake (``source == "brake"``): drive
  cut, :attr:`~gaavoid_cosim.controllers.rollout.LoopModel.brake_torque` on
  every wheel, course held (a ``front_steer`` plant: steering angle held);
* ``"orca"`` and ``"straight"``: peers that replace only the planner
  (:mod:`gaavoid_cosim.controllers.peers`); the reference filter, speed and steering
  controllers are the same;
* any name added with :func:`~gaavoid_cosim.controllers.registry.register_planner`,
  or a planner instance handed to :class:`PaperController`, replaces the GA
  the same way.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gaavoid_cosim.controllers.actuation import Actuation, combine
from gaavoid_cosim.controllers.frame import (
    FR_COUNT,
    FR_GX,
    FR_GY,
    FR_HAS_PREV,
    FR_HIX,
    FR_HIY,
    FR_LOX,
    FR_LOY,
    FR_PX,
    FR_PY,
    FR_VX,
    FR_VY,
    FR_X,
    FR_Y,
    O_BRAKE,
    O_BRAKING,
    O_DELTA,
    O_DRIVE,
    O_KD,
    O_KI,
    O_KP,
    O_RX,
    O_RY,
    OUT_COUNT,
    can_fuse,
    follow_fused,
)
from gaavoid_cosim.controllers.planner import (
    GAPlanner,
    PaperEvaluator,
    PlannerConfig,
    PlannerInputs,
    evaluator_class,
)
from gaavoid_cosim.controllers.reference import ReferenceConfig, ReferenceFilter
from gaavoid_cosim.controllers.registry import check_name, is_ga_mode, make_registered
from gaavoid_cosim.controllers.rollout import (
    LoopModel,
    RolloutConfig,
    RolloutEvaluator,
    VehicleModel,
    default_brake_torque,
    for_plant,
    snapshot,
)
from gaavoid_cosim.controllers.speed import N_WHEELS, SpeedConfig, SpeedController
from gaavoid_cosim.controllers.steering import ROLLOUT_CREEP, SteeringConfig, SteeringController
from gaavoid_cosim.core.boundary import (
    MAX_PLAN_SPEED,
    checked_velocity,
    who,
)
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.planning import PlannerDecision, source_code
from gaavoid_cosim.core.protocols import FrameCommand, Planner, last_decision
from gaavoid_cosim.core.signals import Bounds, ObstacleSet, RobotState
from gaavoid_cosim.world import World

#: ``h / (r_w m_eff)`` of the reference plant at 30 Hz: (1/30 s) / (0.1 m * 40 kg).
REFERENCE_SENSITIVITY = (1.0 / 30.0) / (0.1 * 40.0)

#: The built-in planners, in the benchmark's table order.
PLANNERS = ("paper", "rollout", "orca", "straight")

#: GA size of the rollout mode in the stack: each evaluation rolls the candidates
#: through the closed loop, so it searches with fewer of them than the paper mode
#: (20 + 5 x 18 = 110 candidates per decision instead of 30 + 8 x 28 = 254).
ROLLOUT_GA = {"population": 20, "generations": 5}


@dataclass(frozen=True)
class StackConfig:
    """Settings of every controller in the stack.

    Parameters
    ----------
    planner : PlannerConfig
        GA planner (weights, population, VO horizon, mode).
    reference : ReferenceConfig
        Period ``M`` of the weighted moving average.
    speed : SpeedConfig
        PID gains, limits and adaptation.
    steering : SteeringConfig
        Brake rule.
    nominal_sensitivity : float
        ``dv/du`` over one frame used when the plant gives none, (m/s)/(N.m).
    rollout : RolloutConfig
        Horizon and margins of the ``"rollout"`` mode.
    vehicle : VehicleModel, optional
        The rollout mode's model of the plant; None: the reference plant's
        definition (:meth:`~gaavoid_cosim.controllers.rollout.VehicleModel.reference`).
    replacement : str, optional
        Name of a planner that replaces the GA (a peer such as ``"orca"`` or
        a registered name; ``planner`` is then used only for ``v_max`` and the
        robot radius); None: the GA in ``planner.mode``.
    kinematics : Kinematics
        How steering turns the plant (:mod:`gaavoid_cosim.core.kinematics`):
        the steering controller's law and the rollout's model follow its
        class; default the paper's robot (``all_wheel_steer``).
    """

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    nominal_sensitivity: float = REFERENCE_SENSITIVITY
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    vehicle: VehicleModel | None = None
    replacement: str | None = None
    kinematics: Kinematics = field(default_factory=Kinematics)

    def __post_init__(self) -> None:
        if not isinstance(self.kinematics, Kinematics):
            raise ValueError(
                f"StackConfig.kinematics must be a Kinematics, got {self.kinematics!r}"
            )
        if self.vehicle is not None:  # a slow plant is judged over a longer path
            accel = N_WHEELS * self.speed.drive_torque_max / (self.vehicle.r_w * self.vehicle.m_eff)
            object.__setattr__(self, "rollout", for_plant(self.rollout, accel))
        if self.planner.mode == "rollout" and self.steering.creep_speed is None:
            # The rollout predicts every turn the steering makes: never cut the drive.
            steering = replace(self.steering, creep_speed=ROLLOUT_CREEP)
            object.__setattr__(self, "steering", steering)
        if not (math.isfinite(self.nominal_sensitivity) and self.nominal_sensitivity > 0):
            raise ValueError(
                f"StackConfig.nominal_sensitivity must be > 0, got {self.nominal_sensitivity!r}"
            )
        if self.replacement is not None:
            check_name(self.replacement)
            if is_ga_mode(self.replacement):
                raise ValueError(
                    f"StackConfig.replacement must name a planner that replaces the GA, "
                    f"not the GA mode {self.replacement!r} (set planner.mode instead)"
                )

    @property
    def planner_name(self) -> str:
        """The planner this stack runs: the replacement's name or the GA's mode."""
        return self.replacement if self.replacement is not None else self.planner.mode

    @property
    def loop(self) -> LoopModel:
        """The downstream controllers and plant model, as the rollout mode repeats them."""
        return LoopModel(
            reference=self.reference,
            speed=self.speed,
            steering=self.steering,
            vehicle=self.vehicle if self.vehicle is not None else VehicleModel.reference(),
            kinematics=self.kinematics,
        )

    @classmethod
    def paper(
        cls,
        *,
        period: int = 10,
        weights: tuple[float, float, float] = (0.3, 0.7, 0.0),
        adaptive: bool = True,
        planner_mode: str = "paper",
        frame_rate: float = 30.0,
        **planner_overrides: object,
    ) -> StackConfig:
        """The paper's stack with the knobs its experiments vary.

        ``planner_mode`` is any name of
        :func:`~gaavoid_cosim.controllers.registry.planner_names`: a GA mode
        (``"paper"``, ``"rollout"``), a peer (``"orca"``, ``"straight"``) or a
        registered planner.
        """
        h = 1.0 / frame_rate
        check_name(planner_mode)
        peer = None if is_ga_mode(planner_mode) else planner_mode
        # Perception is the world's job (scenario [perception]); the planner
        # must not filter the perceived obstacles a second time.
        w_alpha, w_beta, w_gamma = (float(w) for w in weights)
        planner = replace(
            PlannerConfig(),
            weights=(w_alpha, w_beta, w_gamma),
            mode="paper" if peer else planner_mode,
            sensing_range=math.inf,
        )
        if planner_mode == "rollout":
            planner = replace(planner, **ROLLOUT_GA)  # type: ignore[arg-type]  # int fields
        if planner_overrides:
            # Validated by PlannerConfig itself, which names any bad field.
            planner = replace(planner, **planner_overrides)  # type: ignore[arg-type]
        return cls(
            planner=planner,
            reference=ReferenceConfig(period=period),
            speed=replace(SpeedConfig(), adaptive=adaptive, sample_time=h),
            nominal_sensitivity=REFERENCE_SENSITIVITY * 30.0 * h,
            replacement=peer,
        )


def make_planner(config: StackConfig) -> Planner:
    """The planner of ``config``: a :class:`GAPlanner` or the planner replacing it."""
    if config.replacement is not None:
        return make_registered(config.replacement, config)
    cls = evaluator_class(config.planner.mode)
    if issubclass(cls, RolloutEvaluator):
        evaluator = cls(config.planner, loop=config.loop, settings=config.rollout)
        return GAPlanner(config.planner, evaluator=evaluator)
    return GAPlanner(config.planner)


def _measured_ok(x: object, y: object, v: float, course: float) -> bool:
    """Whether a measured pose may skip the general checks: finite, x and y Python floats."""
    return (
        type(x) is float
        and type(y) is float
        and math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(v)
        and math.isfinite(course)
    )


class PaperController:
    """Planner, reference filter, speed and steering controllers, per frame.

    Parameters
    ----------
    config : StackConfig, optional
        Settings of every controller; default the paper's.
    planner : Planner, optional
        A planner instance to use instead of the one ``config`` names; the
        rest of the stack is unchanged.
    """

    def __init__(self, config: StackConfig | None = None, planner: Planner | None = None) -> None:
        self.config = config or StackConfig()
        if planner is not None and not isinstance(planner, Planner):
            raise TypeError(
                f"planner must have reset(seed) and step(t, inputs) methods, got {planner!r}"
            )
        self.planner: Planner = planner if planner is not None else make_planner(self.config)
        # A registered factory's result is checked by the registry (PlannerFactoryError).
        self._named_planner = planner is None  # made from the config's name
        self.reference = ReferenceFilter(self.config.reference)
        self.speed = SpeedController(self.config.speed)
        self.steering = SteeringController(self.config.steering, kinematics=self.config.kinematics)
        self._previous: np.ndarray | tuple[float, float] | None = None
        # The world whose constants (goal, plane, footprint) are read, and those.
        self._world: World | None = None
        self._goal = self._goal_half = np.zeros(2)
        self._half_size = 0.0
        self._bounds: Bounds | None = None
        evaluator = getattr(self.planner, "evaluator", None)
        self._needs_loop = bool(getattr(evaluator, "needs_loop_state", False))
        self._needs_world = bool(getattr(evaluator, "needs_world_obstacles", False))
        self._brake_torque = default_brake_torque(self.config.speed)
        # follow() in one compiled call when the controllers allow it (controllers.frame).
        # A differential plant's turn torque is computed in Python (SteeringController).
        self._fuse = can_fuse(self.speed) and self.config.kinematics.kind != "differential"
        self._out = np.zeros(OUT_COUNT)
        # The paper mode's decision and the stack below it without the planner's
        # Python objects (step): the GA itself with the paper's evaluator, perceiving
        # every obstacle the world senses, under the fused controllers.
        planner_obj = self.planner
        pc = self.config.planner
        fast = (
            self._fuse
            and type(planner_obj) is GAPlanner
            and type(planner_obj.evaluator) is PaperEvaluator
            and planner_obj.config.sensing_range == math.inf
            and planner_obj.config.repulsion_range is None
            and not self._needs_loop
            and not self._needs_world
            and pc is planner_obj.config
        )
        # The planner the fast path is for (one put in its place later takes the general path).
        self._fast = planner_obj if fast else None
        self._frame = np.zeros(FR_COUNT)  # the decision's frame vector (slots FR_*)

    def reset(self, seed: int) -> None:
        """Reset every controller; the planner's random generator takes ``seed``."""
        self.planner.reset(seed)
        self.reference.reset()
        self.speed.reset()
        self.steering.reset()
        self._previous = None
        self._world = None

    def step(
        self, t: float, state: RobotState, world: World, sensitivity: float | None
    ) -> FrameCommand:
        """Commands for the frame starting at ``t`` (s)."""
        s = sensitivity if sensitivity is not None else self.config.nominal_sensitivity
        if self._fast is self.planner and self._world is world:
            command = self._step_fast(t, state, world, s, sensitivity)
            if command is not None:
                return command
        loop = (
            snapshot(self.reference, self.speed, self.steering, state, s)
            if self._needs_loop
            else None
        )
        world_obstacles = world.obstacles() if self._needs_world else None
        inputs = self._planner_inputs(world, state, loop, world_obstacles)
        t0 = time.perf_counter()
        returned = self.planner.step(t, inputs)
        planner_time = time.perf_counter() - t0
        v_plan = checked_velocity(returned, self._planner_label(), t)
        decision = last_decision(self.planner)
        if self._fuse and (decision is None or decision.source != "brake"):
            fused = self._follow_fused(state, v_plan, s, planner_time, decision)
            if fused is not None:
                return fused
        return self.follow(
            t, state, v_plan, sensitivity, planner_time=planner_time, decision=decision
        )

    def _step_fast(
        self,
        t: float,
        state: RobotState,
        world: World,
        s: float,
        sensitivity: float | None,
    ) -> FrameCommand | None:
        """:meth:`step` of the paper mode on the world it read last frame, in two compiled calls.

        The planner decides on the world's arrays
        (:meth:`~gaavoid_cosim.controllers.planner.GAPlanner.decide_on_world`)
        with the inputs :meth:`_planner_inputs` would give it, written to one
        frame vector, and the stack below follows in one call; no
        :class:`PlannerInputs` or decision object is made unless the fallback
        needs it or someone reads ``last_decision``.  The same numbers as the
        general path.  None when a measured value is not a finite float: the
        general path then checks and says which.
        """
        x, y, v, course = state.x, state.y, state.v, state.course
        if not _measured_ok(x, y, v, course):
            return None
        fr = self._frame
        fr[FR_X] = x
        fr[FR_Y] = y
        fr[FR_VX] = v * np.cos(course)  # RobotState.velocity's products
        fr[FR_VY] = v * np.sin(course)
        previous = self._previous
        if previous is None:
            fr[FR_PX] = fr[FR_PY] = fr[FR_HAS_PREV] = 0.0
        else:
            fr[FR_PX], fr[FR_PY] = previous[0], previous[1]
            fr[FR_HAS_PREV] = 1.0
        planner: GAPlanner = self.planner  # type: ignore[assignment]  # checked in __init__
        t0 = time.perf_counter()
        vx, vy = planner.decide_on_world(
            fr,
            world._positions,
            world._velocities,
            world._radii,
            world._reach,
            world._surface,
            lambda perceived: self._fallback_inputs(world, state, perceived),
        )
        planner_time = time.perf_counter() - t0
        if not (
            -MAX_PLAN_SPEED <= vx <= MAX_PLAN_SPEED and -MAX_PLAN_SPEED <= vy <= MAX_PLAN_SPEED
        ):
            checked_velocity(np.array([vx, vy]), self._planner_label(), t)  # says which
        decision = planner._last  # None: the GA's best row, built only when read
        if decision is None:
            fallback, source, contact = 0.0, 0.0, math.nan  # source_code("ga")
        else:
            fallback = float(decision.fallback_used)
            source, contact = source_code(decision.source), decision.predicted_contact
        command = self._follow_xy(state, vx, vy, s, planner_time, fallback, source, contact)
        if command is None:
            return self.follow(
                t,
                state,
                np.array([vx, vy]),
                sensitivity,
                planner_time=planner_time,
                decision=planner.last_decision,
            )
        return command

    def _planner_label(self) -> str:
        """The planner for a message: its class, and the name it was made from."""
        return who(self.planner, self.config.replacement if self._named_planner else None)

    def _fallback_inputs(
        self, world: World, state: RobotState, perceived: ObstacleSet
    ) -> PlannerInputs:
        """The inputs :meth:`_planner_inputs` gives the planner, with the perceived obstacles."""
        return self._trusted_inputs(state.x, state.y, state.velocity, perceived, None, None)

    def _trusted_inputs(
        self,
        x: float,
        y: float,
        velocity: np.ndarray,
        obstacles: ObstacleSet,
        loop: object,
        world_obstacles: ObstacleSet | None,
    ) -> PlannerInputs:
        """:class:`PlannerInputs` built without its checks, from values the world guarantees.

        For the project's :class:`~gaavoid_cosim.world.World` only, after
        :meth:`_planner_inputs` checked its constants once and the measured
        state of this frame.
        """
        previous = self._previous
        inputs = object.__new__(PlannerInputs)
        object.__setattr__(
            inputs,
            "__dict__",
            {
                "position": np.array([x, y]),
                "velocity": velocity,
                "goal": self._goal.copy(),
                "obstacles": obstacles,
                "bounds": self._bounds,
                "previous": None if previous is None else np.array(previous, dtype=float),
                "half_size": self._half_size,
                "goal_half": self._goal_half.copy(),
                "loop": loop,
                "world_obstacles": world_obstacles,
            },
        )
        return inputs

    def _planner_inputs(
        self,
        world: World,
        state: RobotState,
        loop: object,
        world_obstacles: ObstacleSet | None,
    ) -> PlannerInputs:
        """The planner's inputs of this frame; the world's constants are read once per world.

        For the project's :class:`~gaavoid_cosim.world.World`, whose goal,
        plane and footprint were validated when its scenario was read, and
        whose obstacles are finite by construction, the inputs are checked
        once per world (the first frame goes through
        :class:`~gaavoid_cosim.core.planning.PlannerInputs`' own checks) and
        later frames check only what changes: the measured position, speed and
        course must be finite floats.  Any other world is checked every frame.
        """
        previous = self._previous
        if self._world is world:
            x, y, v, course = state.x, state.y, state.v, state.course
            if _measured_ok(x, y, v, course):
                return self._trusted_inputs(
                    x, y, state.velocity, world.perceive_xy(x, y), loop, world_obstacles
                )
        else:
            scenario = world.scenario
            self._goal = np.asarray(scenario.goal.center, dtype=float)
            self._goal_half = scenario.goal.half_extents
            self._half_size = 0.5 * max(scenario.robot.footprint)
            self._bounds = world.bounds
            self._world = world if type(world) is World else None
            b, half, fr = self._bounds, self._half_size, self._frame
            fr[FR_GX], fr[FR_GY] = self._goal[0], self._goal[1]
            # The wall limits as _PaperBound computes them.
            fr[FR_LOX], fr[FR_LOY] = b.xmin + half, b.ymin + half
            fr[FR_HIX], fr[FR_HIY] = b.xmax - half, b.ymax - half
        position = state.position
        return PlannerInputs(
            position=position,
            velocity=state.velocity,
            goal=self._goal,
            obstacles=world.perceive(position),
            bounds=self._bounds,  # type: ignore[arg-type]
            previous=None if previous is None else np.asarray(previous, dtype=float),
            half_size=self._half_size,
            goal_half=self._goal_half,
            loop=loop,
            world_obstacles=world_obstacles,
        )

    def follow(
        self,
        t: float,
        state: RobotState,
        v_plan: np.ndarray,
        sensitivity: float | None,
        *,
        planner_time: float = math.nan,
        decision: PlannerDecision | None = None,
    ) -> FrameCommand:
        """The stack below the planner: ``v_plan`` (m/s) through Eq. 12, the PID and steering.

        :meth:`step` calls it with the planner's output; a script that plans
        itself calls it directly (``CoSimulation.step(velocity=...)``).

        Parameters
        ----------
        t : float
            Simulated time, s.
        state : RobotState
            The plant's outputs at ``t``.
        v_plan : numpy.ndarray, shape (2,)
            The desired velocity, m/s.
        sensitivity : float or None
            The plant's one-frame speed sensitivity, (m/s)/(N.m); ``None``
            uses :attr:`StackConfig.nominal_sensitivity`.
        planner_time : float
            Wall time of the decision, s, for the log (NaN: not planned here).
        decision : PlannerDecision, optional
            What the planner reported of ``v_plan``; its source ``"brake"``
            makes the stack brake (rollout mode).
        """
        s = sensitivity if sensitivity is not None else self.config.nominal_sensitivity
        v_plan = checked_velocity(v_plan, "", t, what="desired velocity (v_plan)")
        if self._fuse and (decision is None or decision.source != "brake"):
            fused = self._follow_fused(state, v_plan, s, planner_time, decision)
            if fused is not None:
                return fused
        self._previous = v_plan
        v_ref = self.reference.step(t, v_plan)
        speed_cmd = self.speed.step(t, v_ref, state.v, s)
        steer_cmd = self.steering.step(t, v_ref, state)
        act = combine(speed_cmd, steer_cmd)
        if decision is not None and decision.source == "brake":
            act = self._emergency_brake(state, act)
        self.speed.report_applied(act.u_applied)
        kp, ki, kd = self.speed.gains
        record = {
            "v_plan_x": v_plan[0],
            "v_plan_y": v_plan[1],
            "v_ref_x": v_ref[0],
            "v_ref_y": v_ref[1],
            "v_ref": math.hypot(v_ref[0], v_ref[1]),
            "speed_error": math.hypot(v_ref[0], v_ref[1]) - state.v,
            "tau_drive": 0.5 * (act.tau_fl + act.tau_fr),
            "tau_brake": act.tau_brake,
            "delta_cmd": act.delta_cmd,
            "kp": kp,
            "ki": ki,
            "kd": kd,
            "planner_time": planner_time,
            "planner_fallback": float(decision is not None and decision.fallback_used),
            "planner_source": source_code(decision.source if decision is not None else None),
            "predicted_contact": decision.predicted_contact if decision is not None else math.nan,
            "steer_brake": float(steer_cmd.braking),
        }
        return FrameCommand._trusted(act.as_dict(), record)

    def _follow_fused(
        self,
        state: RobotState,
        v_plan: np.ndarray,
        s: float,
        planner_time: float,
        decision: PlannerDecision | None,
    ) -> FrameCommand | None:
        """:meth:`follow` in one compiled call (:mod:`gaavoid_cosim.controllers.frame`).

        None when an input is not finite: the object path then says which.
        """
        if v_plan.shape != (2,):
            return None
        if decision is None:
            fallback, source, contact = 0.0, source_code(None), math.nan
        else:
            fallback = float(decision.fallback_used)
            source, contact = source_code(decision.source), decision.predicted_contact
        return self._follow_xy(
            state, float(v_plan[0]), float(v_plan[1]), s, planner_time, fallback, source, contact
        )

    def _follow_xy(
        self,
        state: RobotState,
        vx: float,
        vy: float,
        s: float,
        planner_time: float,
        fallback: float,
        source: float,
        contact: float,
    ) -> FrameCommand | None:
        """:meth:`_follow_fused` on ``v_plan = (vx, vy)`` (m/s) and the decision's log codes.

        None when an input is not finite.  Keeps ``(vx, vy)`` as the previous output.
        """
        v, course = float(state.v), float(state.course)
        if not (
            math.isfinite(vx)
            and math.isfinite(vy)
            and math.isfinite(v)
            and (math.isfinite(s) or not self.config.speed.adaptive)
        ):
            return None
        self._previous = (vx, vy)
        res = follow_fused(
            self.reference,
            self.speed,
            self.steering,
            vx,
            vy,
            v,
            course,
            float(state.psi),
            float(state.delta),
            float(s),
            self._out,
        )
        rx, ry = res[O_RX], res[O_RY]
        drive, brake, delta_cmd = res[O_DRIVE], res[O_BRAKE], res[O_DELTA]
        v_ref = math.hypot(rx, ry)
        record = {
            "v_plan_x": vx,
            "v_plan_y": vy,
            "v_ref_x": rx,
            "v_ref_y": ry,
            "v_ref": v_ref,
            "speed_error": v_ref - state.v,
            "tau_drive": drive,
            "tau_brake": brake,
            "delta_cmd": delta_cmd,
            "kp": res[O_KP],
            "ki": res[O_KI],
            "kd": res[O_KD],
            "planner_time": planner_time,
            "planner_fallback": fallback,
            "planner_source": source,
            "predicted_contact": contact,
            "steer_brake": res[O_BRAKING],
        }
        inputs = {
            "tau_fl": drive,
            "tau_fr": drive,
            "tau_rl": drive,
            "tau_rr": drive,
            "tau_brake": brake,
            "delta_cmd": delta_cmd,
        }
        return FrameCommand._trusted(inputs, record)

    def _emergency_brake(self, state: RobotState, act: Actuation) -> Actuation:
        """Drive cut, full brake on every wheel (rollout mode, ``"brake"``).

        The course is held (``delta_cmd = course - psi``); a ``front_steer``
        plant holds its steering angle instead (``delta_cmd = delta``), which
        is what the rollout predicts for it.
        """
        b = self._brake_torque
        if self.config.kinematics.kind == "front_steer":
            hold = float(state.delta)
        else:
            hold = float(state.course - state.psi)
        return Actuation(
            tau_fl=0.0,
            tau_fr=0.0,
            tau_rl=0.0,
            tau_rr=0.0,
            tau_brake=b,
            delta_cmd=hold,
            drive_suppressed=act.tau_fl > 0.0,
            u_applied=-4.0 * b,
        )
