"""The robot's controllers, pure numpy: GA planner, reference filter, speed PID,
steering, and the rule that merges their commands into plant inputs.

Per frame (h = 1/30 s) the master calls, in this order::

    v_plan = planner.step(t, PlannerInputs(...))
    v_ref = reference.step(t, v_plan)
    speed_cmd = speed.step(t, v_ref, state.v, sensitivity)
    steer_cmd = steering.step(t, v_ref, state)
    act = combine(speed_cmd, steer_cmd)
    speed.report_applied(act.u_applied)
"""

from gaavoid_cosim.controllers.actuation import Actuation, combine
from gaavoid_cosim.controllers.planner import (
    BoundEvaluator,
    CandidateEvaluator,
    Evaluation,
    GAPlanner,
    PaperEvaluator,
    PlannerConfig,
    PlannerDecision,
    PlannerInputs,
    planner_modes,
    register_evaluator,
)
from gaavoid_cosim.controllers.reference import ReferenceConfig, ReferenceFilter
from gaavoid_cosim.controllers.speed import (
    SpeedCommand,
    SpeedConfig,
    SpeedController,
    pid_discrete_coefficients,
)
from gaavoid_cosim.controllers.steering import SteeringCommand, SteeringConfig, SteeringController

__all__ = [
    "Actuation",
    "BoundEvaluator",
    "CandidateEvaluator",
    "Evaluation",
    "GAPlanner",
    "PaperEvaluator",
    "PlannerConfig",
    "PlannerDecision",
    "PlannerInputs",
    "ReferenceConfig",
    "ReferenceFilter",
    "SpeedCommand",
    "SpeedConfig",
    "SpeedController",
    "SteeringCommand",
    "SteeringConfig",
    "SteeringController",
    "combine",
    "pid_discrete_coefficients",
    "planner_modes",
    "register_evaluator",
]
