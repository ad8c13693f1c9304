"""The world: scenario files, the runtime obstacle world, geometry."""

from gaavoid_cosim.world.runtime import World
from gaavoid_cosim.world.scenario import (
    Goal,
    ObstacleGroup,
    Perception,
    Plane,
    Robot,
    Run,
    Scenario,
    ScenarioError,
    Spawn,
    list_scenarios,
    load_scenario,
)

__all__ = [
    "Goal",
    "ObstacleGroup",
    "Perception",
    "Plane",
    "Robot",
    "Run",
    "Scenario",
    "ScenarioError",
    "Spawn",
    "World",
    "list_scenarios",
    "load_scenario",
]
