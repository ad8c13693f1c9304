"""The stepping API: one co-simulation that a script drives frame by frame.

:class:`CoSimulation` is built from a :class:`~gaavoid_cosim.experiments.config.RunConfig`
resolved once (:meth:`~gaavoid_cosim.experiments.config.RunConfig.resolve`) into its
parts -- the scenario and its seeded world, the plant (an FMU through fmpy, unless a
plant object is given) and the frame controller (the paper's stack, unless a
controller or a planner is given) -- and steps them with the
frame loop of :mod:`gaavoid_cosim.core.loop`.  :func:`gaavoid_cosim.run`, the
sweeps and the Gymnasium environment are all built on it.

Each :meth:`CoSimulation.step` advances one frame of ``h = 1 / frame_rate``
seconds, with one of three deciders:

* nothing: the configured controller decides (the whole stack, planner
  included);
* ``velocity=[vx, vy]`` (m/s): a desired velocity goes through the paper's
  reference filter (Eq. 12), self-tuning PID and steering with its brake rule
  -- the script replaces only the planner;
* ``inputs={...}``: the contract inputs themselves, held over the frame --
  drive torque per wheel ``tau_fl``, ``tau_fr``, ``tau_rl``, ``tau_rr`` (N.m),
  brake torque per wheel ``tau_brake`` (N.m, >= 0) and steering command
  ``delta_cmd`` (rad); missing names are 0.

Every run is isolated and bounded by a :class:`~gaavoid_cosim.experiments.limits.RunLimits`
(default: the FMU in a child process unless it is the project's own build, a
watchdog on every step, a wall-clock limit per run); a crash or a hang of the
plant ends the run with :attr:`CoSimulation.error` naming the stage, the
signal and the time, and the log keeps every frame before it.  A run longer
than :data:`~gaavoid_cosim.core.loop.MAX_FRAMES` frames is refused before
anything starts.

Example
-------
>>> import gaavoid_cosim as gc
>>> with gc.CoSimulation(gc.RunConfig(seed=3)) as sim:  # doctest: +SKIP
...     sim.reset()
...     while not sim.done:
...         sim.step(velocity=[0.0, 1.0])
...     print(sim.result().metrics().travel_time)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from types import TracebackType

import numpy as np

from gaavoid_cosim.core import contract, interrupt
from gaavoid_cosim.core.boundary import BoundaryError, checked_inputs, checked_velocity
from gaavoid_cosim.core.interrupt import signal_name
from gaavoid_cosim.core.loop import (
    FrameLoop,
    PlantFault,
    name_controller,
    not_a_command,
)
from gaavoid_cosim.core.protocols import FrameCommand, FrameController, Planner, PlantLike
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.experiments.config import ResolvedRun, RunConfig, run_frames
from gaavoid_cosim.experiments.limits import RunLimits
from gaavoid_cosim.experiments.plants import (
    default_plant_path,
    identification_probe,
    open_run_plant,
)
from gaavoid_cosim.experiments.result import RunResult
from gaavoid_cosim.world import Scenario, World

__all__ = ["CoSimulation", "run_frames", "simulate"]


#: What this process has compiled (or loaded from numba's cache) before a run's clock starts.
_COMPILED: set[str] = set()


def _compile_once(planner: str | None) -> None:
    """Compile the stack below the planner, and ``planner``'s GA mode, once per process.

    Outside the run's clock: the run's wall-clock fault guard starts at
    :meth:`CoSimulation.reset`, and a first compilation on a loaded machine (tens
    of seconds of CPU) must not count against it, nor against the first logged
    planner times.  With numba's cache warm each is tens of milliseconds, once.
    """
    from gaavoid_cosim.controllers.warmup import compiled_mode, warm_up_controllers, warm_up_planner

    if "controllers" not in _COMPILED:
        warm_up_controllers()
        _COMPILED.add("controllers")
    mode = None if planner is None else compiled_mode(planner)
    if mode is not None and mode not in _COMPILED:
        warm_up_planner(mode, below=False)
        _COMPILED.add(mode)


class CoSimulation:
    """One co-simulation run, stepped by the caller.

    Parameters
    ----------
    config : RunConfig or ResolvedRun, optional
        Scenario, seed, stack settings and plant; default ``RunConfig()`` (the
        paper scenario, seed 0, adaptive PID, the reference FMU).  A
        :class:`RunConfig` is resolved here (:meth:`RunConfig.resolve`); a
        :class:`~gaavoid_cosim.experiments.config.ResolvedRun` is used as it is.
    planner : Planner, optional
        A planner instance that replaces the one ``config.planner`` names;
        the reference filter, PID and steering stay the paper's.
    controller : FrameController, optional
        A frame controller that replaces the whole stack (``planner`` is then
        not allowed).  ``step(velocity=...)`` needs the paper's stack.  Without
        one, the paper's stack is told the plant's kinematic class and the
        rollout's model of it
        (:func:`~gaavoid_cosim.experiments.identify.stack_for_plant`: declared
        by the mapping, read from the FMU's parameters or identified by a short
        experiment, once per plant and process); :attr:`plant_model` and the
        result's metrics JSON say which.
    plant : PlantLike or str or pathlib.Path, optional
        A plant object (an open :class:`~gaavoid_cosim.fmi.plant.Plant`) or
        an FMU path; default ``config.plant`` (the reference FMU, built when
        missing).
    scenario : Scenario, optional
        A scenario object; default the one ``config.scenario`` names (not
        with a ``ResolvedRun``: resolve it with the scenario instead).
    limits : RunLimits, optional
        Isolation, watchdog and wall-clock limit; default ``RunLimits()``.

    Raises
    ------
    RunLimitError
        The configured duration at the scenario's frame rate would make more
        than :data:`~gaavoid_cosim.core.loop.MAX_FRAMES` frames.

    Attributes
    ----------
    resolved : ResolvedRun
        The run's parts: scenario, frames, stack settings, plant and mapping.
    config : RunConfig
        The configuration they were resolved from.
    scenario : Scenario
        The scenario stepped (the reading applied).
    """

    def __init__(
        self,
        config: RunConfig | ResolvedRun | None = None,
        *,
        planner: Planner | None = None,
        controller: FrameController | None = None,
        plant: PlantLike | str | Path | None = None,
        scenario: Scenario | None = None,
        limits: RunLimits | None = None,
    ) -> None:
        if config is not None and not isinstance(config, RunConfig | ResolvedRun):
            raise TypeError(
                f"a run's configuration must be a RunConfig, got {type(config).__name__} "
                f"{config!r:.80}"
                + ("; write RunConfig(**that)" if isinstance(config, dict) else "")
            )
        if planner is not None and controller is not None:
            raise ValueError("give a planner or a controller, not both")
        if limits is not None and not isinstance(limits, RunLimits):
            raise TypeError(f"limits must be a RunLimits, got {limits!r}")
        if isinstance(config, ResolvedRun):
            if scenario is not None:
                raise ValueError(
                    "give the scenario to RunConfig.resolve(scenario=...), not beside a ResolvedRun"
                )
            resolved = config
        else:
            # The configuration's reading (experiments.readings) applies to a given scenario
            # too; an absurd run is refused here, before anything starts.
            resolved = (config if config is not None else RunConfig()).resolve(scenario)
        #: The run's parts (:meth:`RunConfig.resolve`); nothing below reads the config again.
        self.resolved: ResolvedRun = resolved
        self.config: RunConfig = resolved.config
        self.scenario: Scenario = resolved.scenario
        self.limits = limits if limits is not None else RunLimits()
        # How the plant identification opens its own instance of the plant (None: it
        # steps the run's plant, as it does a plant object).
        probe: Callable[[], AbstractContextManager[PlantLike]] | None = None
        if plant is None or isinstance(plant, str | Path):
            path = plant if plant is not None else resolved.plant
            fmu = path if path is not None else default_plant_path()
            probe = identification_probe(
                fmu, resolved.rtol, resolved.plant_map, self.limits, kind=resolved.plant_kind
            )
            self.plant: PlantLike = open_run_plant(
                fmu, resolved.rtol, resolved.plant_map, self.limits, kind=resolved.plant_kind
            )
        else:
            self.plant = plant
        #: What the stack was told about the plant (:meth:`PlantModel.record`); None
        #: when the caller gave its own controller.
        self.plant_model: dict | None = None
        if controller is not None:
            if not isinstance(controller, FrameController):
                raise TypeError(
                    f"controller must have reset(seed) and step(t, state, world, sensitivity), "
                    f"got {controller!r}"
                )
            self.controller: FrameController = controller
        else:
            from gaavoid_cosim.controllers.stack import PaperController
            from gaavoid_cosim.experiments.identify import plant_model, stack_for_plant

            h = self.scenario.run.frame_period
            # The experiments step the plant (fmpy's C callbacks): a signal then is
            # recorded and acted on once they end.
            with interrupt.deferred():
                model = plant_model(self.plant, h, probe=probe)
            interrupt.check("while identifying the plant (before the run's first frame)")
            stack = stack_for_plant(resolved.stack, self.plant, h, model=model)
            self.plant_model = model.record()
            self.controller = PaperController(stack, planner=planner)
            _compile_once(None if planner is not None else resolved.config.planner)
        # The result names the configuration only when the stack came from it.
        self._result_config = resolved.config if controller is None else None
        self._loop: FrameLoop | None = None
        self._world: World | None = None
        self._seed = resolved.seed
        self._closed = False

    # ------------------------------------------------------------ lifecycle
    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """End the co-simulation: no more steps; its state and result stay readable.

        The plant stays loaded for the next run in this process.
        """
        self._closed = True
        if self._loop is not None:
            self._loop.close()

    def reset(
        self,
        seed: int | None = None,
        *,
        duration: float | None = None,
        stop_at_goal: bool = True,
        log_file: str | Path | None = None,
        stop_off_plane: bool | None = None,
    ) -> RobotState:
        """Start a new run: place the obstacles, reset the controllers and the plant.

        Parameters
        ----------
        seed : int, optional
            Seed of the obstacles and of every random choice of the
            controllers; default ``config.seed``.
        duration : float, optional
            Simulated time limit, s; default ``config.duration``, else the
            scenario's timeout.
        stop_at_goal : bool
            End the run when the robot centre enters the goal box.
        log_file : str or pathlib.Path, optional
            CSV file the log is written to frame by frame (flushed every frame),
            as :meth:`~gaavoid_cosim.core.runlog.RunLog.write_csv` writes it.
        stop_off_plane : bool, optional
            End the run, as a failure, when the robot centre leaves the plane
            (:attr:`left_plane`); default: as ``stop_at_goal``.

        Returns
        -------
        RobotState
            The robot at ``t = 0`` (at rest at the scenario's start).  If the
            plant fails at reset, :attr:`done` is True and :attr:`error` says why.

        Raises
        ------
        RunLimitError
            The duration would make more than :data:`~gaavoid_cosim.core.loop.MAX_FRAMES`
            frames, or less than one.
        """
        if self._closed:
            raise RuntimeError("this co-simulation is closed: make a new one")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        if duration is None:
            limit, frames = self.resolved.limit, self.resolved.frames
        else:
            limit, frames = run_frames(self.scenario, duration)
        self._seed = self.resolved.seed if seed is None else seed
        h = self.scenario.run.frame_period
        if self._loop is not None:
            self._loop.close()
        self._world = World(self.scenario, self._seed)
        self.controller.reset(self._seed)
        x0, y0 = self.scenario.robot.start
        self._loop = FrameLoop(
            self.plant,
            self._world,
            frame_period=h,
            n_frames=frames,
            start=(x0, y0, self.scenario.robot.course),
            stop_at_goal=stop_at_goal,
            stop_off_plane=stop_off_plane,
            wall_limit=self.limits.wall_limit_for(limit),
            log_file=log_file,
            check_motion=self.limits.check_motion,
        )
        self._loop.reset()
        return self.state if self._loop.error is None else _nan_state()

    def step(
        self,
        inputs: Mapping[str, float] | None = None,
        *,
        velocity: Sequence[float] | np.ndarray | None = None,
    ) -> RobotState:
        """Advance one frame; see the module doc for the three ways to decide.

        Parameters
        ----------
        inputs : mapping of str to float, optional
            Contract inputs to hold over the frame (N.m, rad).
        velocity : array_like, shape (2,), optional
            Desired velocity ``[vx, vy]``, m/s, through the paper's stack below
            the planner.

        Returns
        -------
        RobotState
            The robot at the end of the frame.

        Raises
        ------
        RuntimeError
            When the run has ended (:attr:`done`) or was never reset.
        ValueError
            For unknown input names, non-finite values, or both deciders at once.
        """
        loop = self._require_loop()
        if self._closed:
            raise RuntimeError("this co-simulation is closed: make a new one")
        if inputs is not None and velocity is not None:
            raise ValueError("give inputs or velocity, not both")
        if loop.done:
            raise RuntimeError("the run has ended (sim.done): call reset() to start another")
        try:
            sensitivity = loop.sensitivity()
        except PlantFault as exc:
            loop.error, loop.done = str(exc), True
            return _nan_state()
        world = self._world
        assert world is not None
        if inputs is not None:
            command = FrameCommand(_contract_inputs(inputs))
        elif velocity is not None:
            follow = getattr(self.controller, "follow", None)
            if follow is None:
                raise ValueError(
                    "step(velocity=...) needs the paper's stack as the controller; "
                    f"{type(self.controller).__name__} has no follow()"
                )
            v = checked_velocity(velocity, "", loop.t, what="velocity of step(velocity=...)")
            command = follow(loop.t, loop.state, v, sensitivity)
        else:
            try:
                command = self.controller.step(loop.t, loop.state, world, sensitivity)
            except BoundaryError as exc:
                raise name_controller(exc, self.controller, loop.t) from None
            if type(command) is not FrameCommand:
                raise not_a_command(command, self.controller, loop.t)
        loop.step(command)
        return self.state if loop.error is None else _nan_state()

    def run(self) -> RunResult:
        """Step to the end with the configured controller; the run's result."""
        loop = self._require_loop()
        loop.run(self.controller)
        return self.result()

    # ---------------------------------------------------------------- state
    def _require_loop(self) -> FrameLoop:
        if self._loop is None:
            raise RuntimeError("call reset() before stepping the co-simulation")
        return self._loop

    @property
    def state(self) -> RobotState:
        """The robot now: position (m), yaw (rad), speed (m/s), course (rad), steering (rad)."""
        return self._require_loop().state

    @property
    def world(self) -> World:
        """The obstacle world now (obstacles, walls, goal, perception)."""
        self._require_loop()
        assert self._world is not None
        return self._world

    @property
    def t(self) -> float:
        """Simulated time now, s."""
        return self._require_loop().t

    @property
    def frame(self) -> int:
        """Frames stepped so far."""
        return self._require_loop().frame

    @property
    def frame_period(self) -> float:
        """``h``, s."""
        return self.scenario.run.frame_period

    @property
    def done(self) -> bool:
        """True once the goal is reached, the robot left the plane, the time limit is hit or the
        plant failed."""
        return self._require_loop().done

    @property
    def reached_goal(self) -> bool:
        """True when the robot centre entered the goal box."""
        return self._require_loop().goal_time is not None

    @property
    def left_plane(self) -> bool:
        """True when the run ended because the robot centre left the plane (a failure)."""
        return self._require_loop().exit_time is not None

    @property
    def truncated(self) -> bool:
        """True when the run ended at the time limit (neither at the goal nor off the plane)."""
        return self._require_loop().truncated

    @property
    def error(self) -> str | None:
        """The plant fault that ended the run, if any."""
        return self._require_loop().error

    def result(self) -> RunResult:
        """What the run produced so far (it need not have ended)."""
        loop = self._require_loop()
        info = getattr(self.plant, "info", None)
        return RunResult(
            loop.log(),
            self.scenario,
            self._seed,
            loop.goal_time,
            loop.wall_time,
            info,
            loop.error,
            config=self._result_config,
            plant_model=self.plant_model,
            interrupted=None if loop.interrupted is None else signal_name(loop.interrupted),
            exit_time=loop.exit_time,
        )


def _nan_state() -> RobotState:
    return RobotState(*(math.nan,) * 6)


def _contract_inputs(inputs: Mapping[str, float]) -> dict[str, float]:
    unknown = sorted(set(inputs) - set(contract.INPUTS))
    if unknown:
        raise ValueError(
            f"unknown plant inputs {unknown}; the contract's are {list(contract.INPUTS)}"
        )
    values = {name: inputs.get(name, 0.0) for name in contract.INPUTS}  # unset: 0
    values = checked_inputs(values, "CoSimulation.step(inputs=...)")
    for name, value in values.items():
        why = contract.INPUT_RANGES[name].problem(value)
        if why is not None:
            raise ValueError(f"plant input {name} {why}")
    return values


def simulate(
    plant: PlantLike | str | Path,
    controller: FrameController,
    scenario: Scenario,
    seed: int,
    *,
    duration: float | None = None,
    stop_at_goal: bool = True,
    limits: RunLimits | None = None,
    log_file: str | Path | None = None,
    stop_off_plane: bool | None = None,
) -> RunResult:
    """Run one co-simulation to its end with a plant and a controller.

    Parameters
    ----------
    plant : PlantLike or str or pathlib.Path
        The plant (it is reset here, so one plant serves many runs), or an FMU
        path, opened as ``limits`` say (by default in a child process).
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
    limits : RunLimits, optional
        Isolation (for an FMU path), watchdog and wall-clock limit.
    log_file : str or pathlib.Path, optional
        CSV file the log is written to frame by frame.
    stop_off_plane : bool, optional
        End the run when the robot centre leaves the plane; default: as
        ``stop_at_goal``.

    Returns
    -------
    RunResult
    """
    sim = CoSimulation(
        controller=controller,
        plant=plant,
        scenario=scenario,
        limits=limits,
    )
    sim.reset(
        seed,
        duration=duration,
        stop_at_goal=stop_at_goal,
        log_file=log_file,
        stop_off_plane=stop_off_plane,
    )
    return sim.run()
