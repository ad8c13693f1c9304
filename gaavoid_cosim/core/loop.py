"""The frame loop: owns time, steps the plant and the world, keeps the log.

Every frame ``k`` (``t_k = k h``, ``h`` the frame period):

1. the plant's outputs at ``t_k`` are the robot's state; the run ends if the
   robot centre is inside the goal box (``goal_time = t_k``), if it is
   outside the plane (``exit_time = t_k``: it went through a wall, a
   failure), or if ``k`` reaches the frame limit;
2. someone decides the plant inputs for ``[t_k, t_k + h)``: a
   :class:`~gaavoid_cosim.core.protocols.FrameController` (the paper's stack),
   or a script through :class:`~gaavoid_cosim.experiments.cosim.CoSimulation`;
3. :meth:`FrameLoop.step` logs the row, steps the plant over the frame with
   the inputs held, and moves the obstacles by ``h``.

A fault of the plant (:class:`PlantFault`) ends the run early: the log keeps
every frame up to the fault and :attr:`FrameLoop.error` carries the message,
so nothing computed is lost.  With ``log_file`` every row is also written to a
CSV file as it is logged (one unbuffered write per row, so the row is in the
operating system's hands before the next frame starts), so even the death of
this process leaves the log on disk up to the last frame; the file is the one
:meth:`~gaavoid_cosim.core.runlog.RunLog.write_csv` writes.

The per-frame work outside the plant and the controller is kept small: the
log is a preallocated table written row by row through column indices worked
out once per run, the robot's state is built once per frame, and the world's
motion and goal test are compiled or read from constants
(:mod:`gaavoid_cosim.world.kernels`).

Bounds: a run has at most :data:`MAX_FRAMES` frames (more is refused at
construction, with the number asked for), and an optional wall-clock limit
(``wall_limit``): when it runs out the run ends as a failure that names the
frame.  A plant with a ``set_deadline(when)`` method (the isolated FMU
adapter) is told the deadline, so a step that hangs is stopped at it too.

Signals: :meth:`FrameLoop.run` and the plant's reset run inside
:func:`~gaavoid_cosim.core.interrupt.deferred`, so a SIGINT or SIGTERM that
arrives while the plant runs (inside fmpy's C callbacks) is only recorded
(when the handlers of :func:`~gaavoid_cosim.core.interrupt.handling` are
installed); every frame's end asks :func:`~gaavoid_cosim.core.interrupt.pending`
and ends the run there, as for a fault, with :attr:`FrameLoop.interrupted` set
and the log kept.  A caller that steps frame by frame (:meth:`FrameLoop.step`,
``CoSimulation.step``) under those handlers wraps its loop in ``deferred()``
itself, as ``gaavoid run`` does: one block per run, not one per frame.

This module knows nothing of FMI, of the controllers or of scenario files: it
works on the protocols of :mod:`gaavoid_cosim.core.protocols`.
"""

from __future__ import annotations

import csv
import io
import math
import operator
import os
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gaavoid_cosim.core import interrupt
from gaavoid_cosim.core.boundary import BoundaryError, describe, who
from gaavoid_cosim.core.plausibility import MotionCheck
from gaavoid_cosim.core.protocols import FrameCommand, FrameController, PlantLike, WorldLike
from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.core.signals import RobotState

__all__ = [
    "MAX_FRAMES",
    "FrameLoop",
    "PlantFault",
    "RunLimitError",
    "name_controller",
    "not_a_command",
    "robot_state",
]

#: Most frames one run may have (10^6 frames = 9.3 h at 30 Hz; the log takes ~0.4 GB).
MAX_FRAMES = 1_000_000

_NAMES = tuple(COLUMNS)

#: Column of each log name in a row.
_INDEX = {name: i for i, name in enumerate(_NAMES)}


def _row_layout(outputs: tuple[str, ...], record: tuple[str, ...]) -> operator.itemgetter:
    """The log row in :data:`COLUMNS` order from ``(t, *outputs values, *record values, NaN)``.

    For outputs and a record with these names in this order: a later name
    wins, a column nobody named reads the NaN at the end, names the log does
    not know are dropped.
    """
    where: dict[str, int] = {}
    for i, name in enumerate(("t", *outputs, *record)):
        where[name] = i
    nan = 1 + len(outputs) + len(record)
    return operator.itemgetter(*(where.get(name, nan) for name in _NAMES))


#: Rows kept as tuples before they are written to the table together (the last
#: block is written whenever the log is read or the run ends).
BLOCK = 64


def _write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to the file descriptor ``fd``."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def not_a_command(command: object, controller: object | None, t: float) -> BoundaryError:
    """The error for a frame controller that returned something else than a FrameCommand."""
    if controller is not None:
        head = f"frame controller {who(controller)} returned {describe(command)}"
    else:
        head = f"the frame loop was given {describe(command)}"
    return BoundaryError(
        f"{head} at t = {t:.6g} s, not a FrameCommand: a frame "
        "controller's step must return FrameCommand(inputs, record) (gaavoid_cosim.core."
        "protocols), with every contract input in inputs"
    )


def name_controller(exc: BoundaryError, controller: object, t: float) -> BoundaryError:
    """``exc`` with the controller that built the bad :class:`FrameCommand` named."""
    text = str(exc)
    if text.startswith("FrameCommand:"):
        return BoundaryError(f"frame controller {who(controller)} at t = {t:.6g} s: {text}")
    return exc


class PlantFault(Exception):
    """A plant failed to start or to step; the run ends, its log is kept.

    The FMU adapter's :class:`~gaavoid_cosim.fmi.plant.PlantError` is one.
    """


class RunLimitError(ValueError):
    """A run that would exceed :data:`MAX_FRAMES`, or a limit that is not a positive time."""


def robot_state(outputs: Mapping[str, float]) -> RobotState:
    """A :class:`RobotState` from the plant's contract outputs."""
    # RobotState has no checks of its own: filling its fields at once is the same object.
    state = object.__new__(RobotState)
    object.__setattr__(
        state,
        "__dict__",
        {
            "x": outputs["x"],
            "y": outputs["y"],
            "psi": outputs["psi"],
            "v": outputs["v"],
            "course": outputs["course"],
            "delta": outputs["delta"],
        },
    )
    return state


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
        Frame limit: the run ends (truncated) at ``t = n_frames h``; at most
        :data:`MAX_FRAMES`.
    start : tuple of float
        ``(x0, y0, course0)``: start pose at rest, m, m, rad.
    stop_at_goal : bool
        End the run when the robot centre is inside the goal box.
    stop_off_plane : bool, optional
        End the run when the robot centre is outside the plane (the world's
        ``left_plane_xy(x, y)``; a world without that method has no walls
        and never ends a run so); default: as ``stop_at_goal``, so that an
        episode ends at the goal or off the plane, and a plant experiment
        (``stop_at_goal=False``) runs to its frame limit.
    wall_limit : float, optional
        Wall-clock seconds the run may take from :meth:`reset` (> 0); when
        they run out the run ends with an error naming the frame.  ``None``:
        no limit.
    log_file : str or pathlib.Path, optional
        CSV file each row is written to as it is logged (created or
        truncated at :meth:`reset`, flushed every frame).
    check_motion : bool
        End the run when the plant's outputs stop describing one motion
        (:class:`~gaavoid_cosim.core.plausibility.MotionCheck`: ``x, y`` must
        move with ``v`` along ``course``), as for a plant fault.

    Raises
    ------
    RunLimitError
        ``n_frames`` above :data:`MAX_FRAMES`, or a ``wall_limit`` that is
        not a finite time > 0.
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
        stop_off_plane: bool | None = None,
        wall_limit: float | None = None,
        log_file: str | Path | None = None,
        check_motion: bool = False,
    ) -> None:
        if not frame_period > 0:
            raise ValueError(f"frame period must be > 0 s, got {frame_period!r}")
        if n_frames < 0:
            raise ValueError(f"frame limit must be >= 0, got {n_frames!r}")
        if n_frames > MAX_FRAMES:
            raise RunLimitError(
                f"the run would have {n_frames:,} frames, more than the {MAX_FRAMES:,} a run "
                "may have (shorten the duration or lower the frame rate)"
            )
        if wall_limit is not None and not (math.isfinite(wall_limit) and wall_limit > 0):
            raise RunLimitError(f"wall-clock limit must be a finite time > 0 s, got {wall_limit!r}")
        self.plant = plant
        self.world = world
        self.h = float(frame_period)
        self.n_frames = int(n_frames)
        self.start = start
        self.stop_at_goal = stop_at_goal
        self.stop_off_plane = stop_at_goal if stop_off_plane is None else bool(stop_off_plane)
        self.wall_limit = None if wall_limit is None else float(wall_limit)
        self.log_file = None if log_file is None else Path(log_file)
        self._motion = MotionCheck(self.h) if check_motion else None
        self._sink: int | None = None  # file descriptor of the log file
        self._table = np.zeros((0, len(_NAMES)))
        self._positions = np.zeros((0, 0, 2))
        self._rows = 0
        self._outputs: dict[str, float] | None = None
        self._state: RobotState | None = None
        self._pending: list[tuple] = []  # rows not yet in the table
        # Names of the last row's outputs and record, and the row layout they give.
        self._layout: tuple[tuple[str, ...], tuple[str, ...], operator.itemgetter] | None = None
        # The world copies its obstacle centres into the log's row, when it can.
        self._copy_positions = getattr(type(world), "copy_positions", None)
        self._goal_xy = getattr(type(world), "goal_reached_xy", None)  # the same test on floats
        self._off_plane_xy = getattr(type(world), "left_plane_xy", None)
        self.frame = 0
        self.goal_time: float | None = None
        #: First frame time with the robot centre outside the plane, s (the run ended there).
        self.exit_time: float | None = None
        self.error: str | None = None
        #: The signal that ended the run (see the module docstring), or ``None``.
        self.interrupted: int | None = None
        self.done = True
        self._wall = 0.0
        self._deadline: float | None = None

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
        if self._state is None:
            self._state = robot_state(self.outputs)
        return self._state

    @property
    def truncated(self) -> bool:
        """True when the run ended at the frame limit (neither at the goal nor off the plane)."""
        return (
            self.done and self.error is None and self.goal_time is None and self.exit_time is None
        )

    @property
    def wall_time(self) -> float:
        """Wall-clock time spent in :meth:`reset`, :meth:`step` and :meth:`run`'s decisions, s."""
        return self._wall

    def sensitivity(self) -> float | None:
        """The plant's one-frame speed sensitivity now, (m/s)/(N.m), or ``None``."""
        return self.plant.speed_sensitivity(self.h)

    # ------------------------------------------------------------- stepping
    def reset(self) -> None:
        """Start the plant at the start pose; clear the log."""
        self._close_sink()
        n_obs = len(self.world.obstacles().radii)
        self._table = np.full((min(self.n_frames, 1024), len(_NAMES)), math.nan)
        self._positions = np.zeros((len(self._table), n_obs, 2))
        self._rows = 0
        self._pending = []
        self.frame, self.goal_time, self.error, self._outputs = 0, None, None, None
        self.interrupted = None
        self.exit_time = None
        self._state = None
        self.done = False
        if self._motion is not None:
            self._motion.reset()
        wall0 = time.perf_counter()
        self._deadline = None if self.wall_limit is None else time.monotonic() + self.wall_limit
        self._tell_deadline(self._deadline)
        if self.log_file is not None:
            self._open_sink(n_obs)
        try:
            with interrupt.deferred():
                self._outputs = dict(self.plant.reset_pose(*self.start))
        except PlantFault as exc:
            self._end(str(exc))
        self._wall = time.perf_counter() - wall0
        if not self.done:
            self._check_end()

    def step(self, command: FrameCommand) -> None:
        """Log frame :attr:`frame`, hold ``command.inputs`` over it, advance by ``h``.

        Raises
        ------
        RuntimeError
            When the run has ended (:attr:`done`).
        BoundaryError
            When ``command`` is not a :class:`FrameCommand`.
        """
        if self.done:
            raise RuntimeError("the run has ended: reset it before stepping again")
        if not isinstance(command, FrameCommand):
            raise not_a_command(command, None, self.frame * self.h)
        wall0 = time.perf_counter()
        before = self._outputs
        if before is None:
            raise RuntimeError("the loop has not been reset (or the plant failed at reset)")
        t = self.frame * self.h
        self._log_row(t, before, command.record)
        if self.done:  # the log file could not take the row (a full disk)
            self._end(self.error)
            self._wall += time.perf_counter() - wall0
            return
        try:
            after = dict(self.plant.step(self.h, command.inputs))
        except PlantFault as exc:
            self._end(str(exc))
            self._wall += time.perf_counter() - wall0
            return
        fault = (
            self._motion.check(before, after, t, command.inputs)
            if self._motion is not None
            else None
        )
        if fault is not None:
            where = getattr(self.plant, "path", None)
            self._end(
                f"{where}: {fault}" if where is not None else fault
            )  # the outputs stay those of the last plausible frame
        else:
            self._outputs, self._state = after, None
            self.world.step(self.h)
            self.frame += 1
            self._check_end()
        self._wall += time.perf_counter() - wall0

    def run(self, controller: FrameController) -> None:
        """Step to the end with ``controller`` deciding every frame (already reset).

        The controller's decisions (and the plant's sensitivity) count in :attr:`wall_time`.
        Whatever ends the run -- also an exception raised by the controller or
        the plant -- the rows logged so far are in the log (and in the log file).
        """
        perf = time.perf_counter
        plant, world, h, decide = self.plant, self.world, self.h, controller.step
        step = self.step
        with interrupt.deferred():
            while not self.done:
                wall0 = perf()
                try:
                    sensitivity = plant.speed_sensitivity(h)
                except PlantFault as exc:
                    self._end(str(exc))
                    break
                state = self._state
                if state is None:  # the outputs are the loop's own: no copy to read them
                    state = self._state = robot_state(self._outputs)  # type: ignore[arg-type]
                try:
                    command = decide(self.frame * h, state, world, sensitivity)
                except BoundaryError as exc:
                    raise name_controller(exc, controller, self.frame * h) from None
                self._wall += perf() - wall0
                if type(command) is not FrameCommand:
                    raise not_a_command(command, controller, self.frame * h)
                step(command)

    def _goal_reached(self) -> bool:
        if self._goal_xy is not None and self._outputs is not None:
            out = self._outputs
            return bool(self._goal_xy(self.world, float(out["x"]), float(out["y"])))
        return bool(self.world.goal_reached(self.state.position))

    def _left_plane(self) -> bool:
        if self._off_plane_xy is None or self._outputs is None:
            return False
        out = self._outputs
        return bool(self._off_plane_xy(self.world, float(out["x"]), float(out["y"])))

    def _check_end(self) -> None:
        signum = interrupt.pending()
        if signum is not None:
            self.interrupted = signum
            self._end(
                f"interrupted by {interrupt.signal_name(signum)} at t = {self.t:g} s "
                f"(frame {self.frame} of {self.n_frames}); the {self._rows} frames before it "
                "are kept"
            )
        elif self.stop_at_goal and self._goal_reached():
            self.goal_time = self.t
            self._end(None)
        elif self.stop_off_plane and self._left_plane():
            self.exit_time = self.t
            self._end(None)
        elif self.frame >= self.n_frames:
            self._end(None)
        elif self._deadline is not None and time.monotonic() > self._deadline:
            self._end(
                f"the run exceeded its wall-clock limit of {self.wall_limit:g} s at "
                f"t = {self.t:g} s (frame {self.frame} of {self.n_frames}); "
                f"the {self._rows} frames before it are kept"
            )

    def _end(self, error: str | None) -> None:
        self._write_block()
        self.error, self.done = error, True
        self._tell_deadline(None)
        self._close_sink()

    def _tell_deadline(self, when: float | None) -> None:
        setter = getattr(self.plant, "set_deadline", None)
        if callable(setter):
            setter(when)

    # ------------------------------------------------------------------ log
    def _log_row(self, t: float, outputs: Mapping[str, float], record: Mapping[str, float]) -> None:
        """Row :attr:`_rows`: ``t``, then the outputs, then the record (a later name wins).

        Columns nobody wrote stay NaN; names the log does not know are dropped.
        The row joins the block of pending rows, written to the table
        :data:`BLOCK` rows at a time (and whenever the log is read).
        """
        k = self._rows
        if k == len(self._positions):
            grow = max(1024, k)
            pad = np.zeros((grow, *self._positions.shape[1:]))
            self._positions = np.concatenate([self._positions, pad])
        out_names, record_names = tuple(outputs), tuple(record)
        layout = self._layout
        if layout is None or layout[0] != out_names or layout[1] != record_names:
            layout = self._layout = (
                out_names,
                record_names,
                _row_layout(out_names, record_names),
            )
        values = layout[2]((t, *outputs.values(), *record.values(), math.nan))
        if self._copy_positions is not None:
            self._copy_positions(self.world, self._positions[k])
        else:
            self._positions[k] = self.world.obstacles().positions
        self._rows = k + 1
        pending = self._pending
        pending.append(values)
        if self._sink is not None:
            # The row, as csv.writer writes floats (repr, CRLF), in one unbuffered
            # write: it is on disk for the operating system before the next frame.
            try:
                row = [*map(float, values), *self._positions[k].reshape(-1).tolist()]
            except (TypeError, ValueError):
                self._write_block()  # says which value
                raise
            try:
                _write_all(self._sink, (",".join(map(repr, row)) + "\r\n").encode())
            except OSError as exc:
                self._sink_failed(exc)
        if len(pending) >= BLOCK:
            self._write_block()

    def _write_block(self) -> None:
        """Write the pending rows to the table (grown as needed)."""
        rows, self._pending = self._pending, []
        if not rows:
            return
        k0 = self._rows - len(rows)
        if self._rows > len(self._table):
            more = np.full((max(1024, self._rows - len(self._table)), len(_NAMES)), math.nan)
            self._table = np.concatenate([self._table, more])
        try:
            self._table[k0 : self._rows] = rows
        except (TypeError, ValueError):
            for i, row in enumerate(rows):
                for name, value in zip(_NAMES, row, strict=True):
                    try:
                        float(value)
                    except (TypeError, ValueError):
                        raise ValueError(
                            f"the log's column {name!r} of frame {k0 + i} got {value!r}, "
                            "not a number (a frame controller's record holds numbers only)"
                        ) from None
            raise

    def _open_sink(self, n_obs: int) -> None:
        assert self.log_file is not None
        header = [f"{c} [{COLUMNS[c]}]" for c in _NAMES]
        header += [f"obs{j}_{a} [m]" for j in range(n_obs) for a in "xy"]
        text = io.StringIO()
        csv.writer(text).writerow(header)
        self._sink = os.open(self.log_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        _write_all(self._sink, text.getvalue().encode())

    def _sink_failed(self, exc: OSError) -> None:
        """The log file cannot take the row (a full disk): the run ends, the log in memory stays."""
        self._close_sink()
        full = " (the disk or the quota is full)" if exc.errno in (28, 122) else ""
        self.error = (
            f"cannot write the log file {self.log_file}: {exc.strerror or exc}{full}, at "
            f"t = {self.t:g} s (frame {self.frame}); the run stopped there, and the log in "
            f"memory keeps its {self._rows} frames"
        )
        self.done = True

    def _close_sink(self) -> None:
        sink, self._sink = self._sink, None
        if sink is not None:
            os.close(sink)

    def close(self) -> None:
        """Close the log file (the run's end does it too)."""
        self._close_sink()

    def log(self) -> RunLog:
        """The per-frame log so far (one row per stepped frame)."""
        self._write_block()
        radii = self.world.obstacles().radii.copy()
        k = self._rows
        return RunLog(
            columns={name: self._table[:k, i].copy() for i, name in enumerate(_NAMES)},
            obstacle_positions=self._positions[:k].reshape(k, len(radii), 2).copy(),
            obstacle_radii=radii,
        )
