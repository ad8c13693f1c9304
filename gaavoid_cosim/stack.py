"""The paper's control stack as one frame controller.

Per frame, in this fixed order (DESIGN §2):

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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gaavoid_cosim.controllers.actuation import combine
from gaavoid_cosim.controllers.planner import GAPlanner, PlannerConfig, PlannerInputs
from gaavoid_cosim.controllers.reference import ReferenceConfig, ReferenceFilter
from gaavoid_cosim.controllers.speed import SpeedConfig, SpeedController
from gaavoid_cosim.controllers.steering import SteeringConfig, SteeringController
from gaavoid_cosim.frame import FrameCommand
from gaavoid_cosim.signals import RobotState
from gaavoid_cosim.world import World

#: ``h / (r_w m_eff)`` of the reference plant at 30 Hz: (1/30 s) / (0.1 m * 40 kg).
REFERENCE_SENSITIVITY = (1.0 / 30.0) / (0.1 * 40.0)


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
    """

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    nominal_sensitivity: float = REFERENCE_SENSITIVITY

    def __post_init__(self) -> None:
        if not (math.isfinite(self.nominal_sensitivity) and self.nominal_sensitivity > 0):
            raise ValueError(
                f"StackConfig.nominal_sensitivity must be > 0, got {self.nominal_sensitivity!r}"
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
        """The paper's stack with the knobs its experiments vary."""
        h = 1.0 / frame_rate
        # Perception is the world's job (scenario [perception]); the planner
        # must not filter the perceived obstacles a second time.
        planner = replace(
            PlannerConfig(), weights=tuple(weights), mode=planner_mode, sensing_range=math.inf
        )
        if planner_overrides:
            planner = replace(planner, **planner_overrides)
        return cls(
            planner=planner,
            reference=ReferenceConfig(period=period),
            speed=replace(SpeedConfig(), adaptive=adaptive, sample_time=h),
            nominal_sensitivity=REFERENCE_SENSITIVITY * 30.0 * h,
        )


class PaperController:
    """Planner, reference filter, speed and steering controllers, per frame."""

    def __init__(self, config: StackConfig | None = None) -> None:
        self.config = config or StackConfig()
        self.planner = GAPlanner(self.config.planner)
        self.reference = ReferenceFilter(self.config.reference)
        self.speed = SpeedController(self.config.speed)
        self.steering = SteeringController(self.config.steering)
        self._previous: np.ndarray | None = None

    def reset(self, seed: int) -> None:
        """Reset every controller; the planner's random generator takes ``seed``."""
        self.planner.reset(seed)
        self.reference.reset()
        self.speed.reset()
        self.steering.reset()
        self._previous = None

    def step(
        self, t: float, state: RobotState, world: World, sensitivity: float | None
    ) -> FrameCommand:
        """Commands for the frame starting at ``t`` (s)."""
        inputs = PlannerInputs(
            position=state.position,
            velocity=state.velocity,
            goal=np.asarray(world.scenario.goal.center, dtype=float),
            obstacles=world.perceive(state.position),
            bounds=world.bounds,
            previous=self._previous,
            half_size=0.5 * max(world.scenario.robot.footprint),
        )
        t0 = time.perf_counter()
        v_plan = self.planner.step(t, inputs)
        planner_time = time.perf_counter() - t0
        self._previous = v_plan
        v_ref = self.reference.step(t, v_plan)
        s = sensitivity if sensitivity is not None else self.config.nominal_sensitivity
        speed_cmd = self.speed.step(t, v_ref, state.v, s)
        steer_cmd = self.steering.step(t, v_ref, state)
        act = combine(speed_cmd, steer_cmd)
        self.speed.report_applied(act.u_applied)
        kp, ki, kd = self.speed.gains
        decision = self.planner.last_decision
        record = {
            "v_plan_x": v_plan[0],
            "v_plan_y": v_plan[1],
            "v_ref_x": v_ref[0],
            "v_ref_y": v_ref[1],
            "v_ref": math.hypot(v_ref[0], v_ref[1]),
            "speed_error": math.hypot(v_ref[0], v_ref[1]) - state.v,
            "tau_drive": act.tau_fl,
            "tau_brake": act.tau_brake,
            "delta_cmd": act.delta_cmd,
            "kp": kp,
            "ki": ki,
            "kd": kd,
            "planner_time": planner_time,
            "planner_fallback": float(decision is not None and decision.fallback_used),
            "steer_brake": float(steer_cmd.braking),
        }
        return FrameCommand(act.as_dict(), record)
