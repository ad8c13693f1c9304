"""The co-simulation master: owns time, steps world, controllers and plant.

Every frame ``k`` (``t_k = k h``, ``h = 1 / frame_rate``):

1. read the plant outputs at ``t_k`` and the obstacles at ``t_k``;
2. stop if the robot centre is inside the goal box (``goal_time = t_k``);
3. call the frame controller (planner, reference filter, speed, steering:
   in that fixed order, see :mod:`gaavoid_cosim.stack`);
4. log the row;
5. step the plant over ``[t_k, t_k + h)`` with the commands held, and move
   the obstacles by ``h``.

A fault of the plant mid-run ends the run early: the result keeps the log up
to the fault and carries the error message, so nothing computed is lost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaavoid_cosim.frame import FrameController
from gaavoid_cosim.plant import Plant, PlantError, PlantInfo
from gaavoid_cosim.runlog import COLUMNS, RunLog
from gaavoid_cosim.signals import RobotState
from gaavoid_cosim.world import Scenario, World, load_scenario


@dataclass(frozen=True)
class RunResult:
    """Everything one run produced.

    Attributes
    ----------
    log : RunLog
        Per-frame signals.
    scenario : Scenario
        The scenario that was run.
    seed : int
        The seed of the world and the planner.
    goal_time : float or None
        Time the goal box was reached, s; ``None`` if it was not.
    wall_time : float
        Wall-clock duration of the run, s.
    plant : PlantInfo
        What was stepped.
    error : str or None
        The plant fault that ended the run early, if any.
    """

    log: RunLog
    scenario: Scenario
    seed: int
    goal_time: float | None
    wall_time: float
    plant: PlantInfo
    error: str | None = None


def _state(outputs: dict[str, float]) -> RobotState:
    return RobotState(
        x=outputs["x"],
        y=outputs["y"],
        psi=outputs["psi"],
        v=outputs["v"],
        course=outputs["course"],
        delta=outputs["delta"],
    )


def simulate(
    plant: Plant,
    controller: FrameController,
    scenario: Scenario,
    seed: int,
    *,
    duration: float | None = None,
    stop_at_goal: bool = True,
) -> RunResult:
    """Run one co-simulation with an already loaded plant.

    Parameters
    ----------
    plant : Plant
        The plant adapter; it is reset here, so one plant serves many runs.
    controller : FrameController
        Called once per frame.
    scenario : Scenario
        World description (plane, start, goal, obstacles, timeout).
    seed : int
        Seed of the obstacles and of the controller's random choices.
    duration : float, optional
        Simulated time limit, s; default the scenario's timeout.
    stop_at_goal : bool
        End the run when the goal box is reached.

    Returns
    -------
    RunResult
    """
    h = scenario.run.frame_period
    limit = scenario.run.timeout if duration is None else float(duration)
    n_frames = int(round(limit / h))
    world = World(scenario, seed)
    controller.reset(seed)
    # The start pose goes through the contract's start values (x0, y0,
    # course0); the plant adapter routes them and checks the plant starts there.
    x0, y0 = scenario.robot.start

    rows: dict[str, list[float]] = {name: [] for name in COLUMNS}
    obstacle_rows: list[np.ndarray] = []
    goal_time: float | None = None
    error: str | None = None
    wall0 = time.perf_counter()
    try:
        outputs = plant.reset_pose(x0, y0, scenario.robot.course)
        for k in range(n_frames + 1):
            t = k * h
            state = _state(outputs)
            if stop_at_goal and world.goal_reached(state.position):
                goal_time = t
                break
            if k == n_frames:
                break
            sensitivity = plant.speed_sensitivity(h)
            command = controller.step(t, state, world, sensitivity)
            row = {"t": t, **outputs, **command.record}
            for name in COLUMNS:
                rows[name].append(float(row.get(name, np.nan)))
            obstacle_rows.append(world.obstacles().positions.copy())
            outputs = plant.step(h, command.inputs)
            world.step(h)
    except PlantError as exc:
        error = str(exc)
    wall = time.perf_counter() - wall0

    n_obs = len(world.obstacles())
    log = RunLog(
        columns={name: np.asarray(values, dtype=float) for name, values in rows.items()},
        obstacle_positions=np.asarray(obstacle_rows, dtype=float).reshape(-1, n_obs, 2),
        obstacle_radii=world.obstacles().radii.copy(),
    )
    return RunResult(log, scenario, seed, goal_time, wall, plant.info, error)


def resolve_scenario(scenario: str | Path | Scenario) -> Scenario:
    """A :class:`Scenario` from a packaged name, a TOML path or a Scenario."""
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


#: Speed-controller modes a run accepts.
PID_MODES = ("fixed", "adaptive")


@dataclass(frozen=True)
class RunConfig:
    """One co-simulation run of the paper's stack, as data (what a sweep varies).

    Parameters
    ----------
    scenario : str or pathlib.Path
        Packaged scenario name (``"paper"``, ``"dense"``) or a TOML file.
    seed : int
        Seed of the obstacles and of the planner.
    period : int
        ``M`` of the reference filter (Eq. 12), frames.
    weights : tuple of float
        ``(alpha, beta, gamma)`` of the fitness (Eq. 5); they must sum to 1.
    pid : {"fixed", "adaptive"}
        Fixed Table-4 gains, or the self-tuning MIT rule.
    planner : str
        Planner mode (``"paper"``, or another registered evaluator).
    plant : str or pathlib.Path, optional
        FMU file; ``None`` builds (when missing) and uses the reference plant.
    plant_map : str or pathlib.Path, optional
        Mapping file (TOML) for a plant whose names, units or conventions
        differ from the contract; ``None`` uses ``<plant stem>.map.toml``
        beside the FMU if there is one (see ``fmu/README.md``).
    duration : float, optional
        Simulated time limit, s; default the scenario's timeout.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    population, generations : int, optional
        GA size overrides; ``None`` keeps the planner's defaults.
    """

    scenario: str | Path = "paper"
    seed: int = 0
    period: int = 10
    weights: tuple[float, float, float] = (0.3, 0.7, 0.0)
    pid: str = "adaptive"
    planner: str = "paper"
    plant: str | Path | None = None
    plant_map: str | Path | None = None
    duration: float | None = None
    rtol: float = 1e-6
    population: int | None = None
    generations: int | None = None

    def __post_init__(self) -> None:
        if self.pid not in PID_MODES:
            raise ValueError(f"RunConfig.pid must be one of {PID_MODES}, got {self.pid!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"RunConfig.seed must be an integer >= 0, got {self.seed!r}")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"RunConfig.duration must be > 0 s, got {self.duration!r}")
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        # Validate the controller settings now, not frames into a run.
        self.stack_config()

    def stack_config(self, frame_rate: float = 30.0):
        """The :class:`~gaavoid_cosim.stack.StackConfig` this run uses."""
        from gaavoid_cosim.stack import StackConfig

        overrides = {
            k: v
            for k, v in (("population", self.population), ("generations", self.generations))
            if v is not None
        }
        return StackConfig.paper(
            period=self.period,
            weights=self.weights,
            adaptive=self.pid == "adaptive",
            planner_mode=self.planner,
            frame_rate=frame_rate,
            **overrides,
        )


def default_plant_path() -> Path:
    """The reference plant's FMU, built first when missing or stale."""
    from plant_models.export import build_fmu

    return build_fmu("reference")


_PLANTS: dict[tuple[str, float, str, float, float], Plant] = {}


def open_plant(path: str | Path, rtol: float = 1e-6, mapping: str | Path | None = None) -> Plant:
    """A loaded plant, kept per process so repeated runs skip the unpacking.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    rtol : float
        Relative tolerance of the Model Exchange solver.
    mapping : str or pathlib.Path, optional
        Mapping file; ``None`` uses the sidecar ``<stem>.map.toml`` if present.

    Notes
    -----
    The cache key holds the files' modification times, so a rebuilt FMU or an
    edited mapping is loaded afresh.
    """
    from gaavoid_cosim.mapping import sidecar_path

    fmu = Path(path).resolve()
    map_file = Path(mapping).resolve() if mapping is not None else sidecar_path(fmu)
    key = (
        str(fmu),
        float(rtol),
        str(map_file) if (mapping is not None or map_file.is_file()) else "",
        fmu.stat().st_mtime if fmu.exists() else 0.0,
        map_file.stat().st_mtime if map_file.is_file() else 0.0,
    )
    plant = _PLANTS.get(key)
    if plant is None:
        plant = Plant(path, rtol=rtol, mapping=mapping)
        _PLANTS[key] = plant
    return plant


def run(config: RunConfig) -> RunResult:
    """Run the paper's stack on one scenario and seed.

    Parameters
    ----------
    config : RunConfig

    Returns
    -------
    RunResult
        The log, the goal time and any plant fault; see
        :func:`gaavoid_cosim.metrics.compute_metrics` for the numbers.
    """
    from gaavoid_cosim.stack import PaperController

    scenario = resolve_scenario(config.scenario)
    plant = open_plant(config.plant or default_plant_path(), config.rtol, config.plant_map)
    controller = PaperController(config.stack_config(scenario.run.frame_rate))
    return simulate(plant, controller, scenario, config.seed, duration=config.duration)
