"""The frame loop: owns time, steps the plant and the world, keeps the log.

Every frame ``k`` (``t_k = k h``, ``h`` the frame period):

1. the plant's outputs at ``t_k`` are the robot's state; the run ends if the
   robot centre is inside the goal box (``goal_time = t_k``) or ``k`` reaches
   the frame limit;
2. someone decides the plant inputs for ``[t_k, t_k + h)``: a
   :class:`~gaavoid_cosim.core.protocols.FrameController` (the paper's stack),
   or a script through :class:`~gaavoid_cosim.experiments.cosim.CoSimulation`;
3. :meth:`FrameLoop.step` logs the row, steps the plant over the frame with
   the inputs held, and moves the obstacles by ``h``.

A fault of the plant (:class:`PlantFault`) ends the run early: the log keeps
every frame up to the fault and :attr:`FrameLoop.error` carries the message,
so nothing computed is lost.  This module knows nothing of FMI, of the
controllers or of scenario files: it works on the protocols of
:mod:`gaavoid_cosim.core.protocols`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from gaavoid_cosim.core.protocols import FrameCommand, FrameController, PlantLike, WorldLike
from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.core.signals import RobotState

__all__ = ["FrameLoop", "PlantFault", "robot_state"]


class PlantFault(Exception):
    """A plant failed to start or to step; the run ends, its log is kept.

    The FMU adapter's :class:`~gaavoid_cosim.fmi.plant.PlantError` is one.
    """


def robot_state(outputs: Mapping[str, float]) -> RobotState:
    """A :class:`RobotState` from the plant's contract outputs."""
    return RobotState(
        x=outputs["x"],
        y=outputs["y"],
        psi=outputs["psi"],
        v=outputs["v"],
        course=outputs["course"],
        delta=outputs["delta"],
    )


class FrameLoop:
    """One run's clock, plant, world and log, stepped one frame at a time.

    Parameters
    ----------
    plant : PlantLike
        Reset at :meth:`reset`, so one plant serves many runs.
    world : WorldLike
        The obstacles, already placed for this run's seed.
    frame_period : float
        ``h``, s, > 0.
    n_frames : int
        Frame limit: the run ends (truncated) at ``t = n_frames h``.
    start : tuple of float
        ``(x0, y0, course0)``: start pose at rest, m, m, rad.
    stop_at_goal : bool
        End the run when the robot centre is inside the goal box.
    """

    def __init__(
        self,
        plant: PlantLike,
        world: WorldLike,
        *,
        frame_period: float,
        n_frames: int,
        start: tuple[float, float, float],
        stop_at_goal: bool = True,
    ) -> None:
        if not frame_period > 0:
            raise ValueError(f"frame period must be > 0 s, got {frame_period!r}")
        if n_frames < 0:
            raise ValueError(f"frame limit must be >= 0, got {n_frames!r}")
        self.plant = plant
        self.world = world
        self.h = float(frame_period)
        self.n_frames = int(n_frames)
        self.start = start
        self.stop_at_goal = stop_at_goal
        self._rows: dict[str, list[float]] = {name: [] for name in COLUMNS}
        self._obstacles: list[np.ndarray] = []
        self._outputs: dict[str, float] | None = None
        self.frame = 0
        self.goal_time: float | None = None
        self.error: str | None = None
        self.done = True
        self._wall = 0.0

    # ---------------------------------------------------------------- state
    @property
    def t(self) -> float:
        """Simulated time at the start of the current frame, s."""
        return self.frame * self.h

    @property
    def outputs(self) -> dict[str, float]:
        """The plant's contract outputs at :attr:`t`."""
        if self._outputs is None:
            raise RuntimeError("the loop has not been reset (or the plant failed at reset)")
        return dict(self._outputs)

    @property
    def state(self) -> RobotState:
        """The robot's state at :attr:`t`."""
        return robot_state(self.outputs)

    @property
    def truncated(self) -> bool:
        """True when the run ended at the frame limit without reaching the goal."""
        return self.done and self.error is None and self.goal_time is None

    @property
    def wall_time(self) -> float:
        """Wall-clock time spent in :meth:`reset` and :meth:`step`, s."""
        return self._wall

    def sensitivity(self) -> float | None:
        """The plant's one-frame speed sensitivity now, (m/s)/(N.m), or ``None``."""
        return self.plant.speed_sensitivity(self.h)

    # ------------------------------------------------------------- stepping
    def reset(self) -> None:
        """Start the plant at the start pose; clear the log."""
        self._rows = {name: [] for name in COLUMNS}
        self._obstacles = []
        self.frame, self.goal_time, self.error, self._outputs = 0, None, None, None
        self.done = False
        wall0 = time.perf_counter()
        try:
            self._outputs = dict(self.plant.reset_pose(*self.start))
        except PlantFault as exc:
            self.error, self.done = str(exc), True
        self._wall = time.perf_counter() - wall0
        if not self.done:
            self._check_end()

    def step(self, command: FrameCommand) -> None:
        """Log frame :attr:`frame`, hold ``command.inputs`` over it, advance by ``h``.

        Raises
        ------
        RuntimeError
            When the run has ended (:attr:`done`).
        """
        if self.done:
            raise RuntimeError("the run has ended: reset it before stepping again")
        wall0 = time.perf_counter()
        row = {"t": self.t, **self.outputs, **command.record}
        for name in COLUMNS:
            self._rows[name].append(float(row.get(name, np.nan)))
        self._obstacles.append(self.world.obstacles().positions.copy())
        try:
            self._outputs = dict(self.plant.step(self.h, command.inputs))
        except PlantFault as exc:
            self.error, self.done = str(exc), True
        else:
            self.world.step(self.h)
            self.frame += 1
            self._check_end()
        self._wall += time.perf_counter() - wall0

    def run(self, controller: FrameController) -> None:
        """Step to the end with ``controller`` deciding every frame (already reset)."""
        while not self.done:
            try:
                sensitivity = self.sensitivity()
            except PlantFault as exc:
                self.error, self.done = str(exc), True
                break
            self.step(controller.step(self.t, self.state, self.world, sensitivity))  # type: ignore[arg-type]

    def _check_end(self) -> None:
        if self.stop_at_goal and self.world.goal_reached(self.state.position):
            self.goal_time, self.done = self.t, True
        elif self.frame >= self.n_frames:
            self.done = True

    # ------------------------------------------------------------------ log
    def log(self) -> RunLog:
        """The per-frame log so far (one row per stepped frame)."""
        radii = self.world.obstacles().radii.copy()
        return RunLog(
            columns={name: np.asarray(v, dtype=float) for name, v in self._rows.items()},
            obstacle_positions=np.asarray(self._obstacles, dtype=float).reshape(
                len(self._obstacles), len(radii), 2
            ),
            obstacle_radii=radii,
        )
