"""The frame loop over protocols: a pure-Python plant and world, no FMU."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from gaavoid_cosim.core.loop import MAX_FRAMES, FrameLoop, PlantFault, RunLimitError, robot_state
from gaavoid_cosim.core.protocols import FrameCommand, PlantLike, WorldLike
from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.core.signals import ObstacleSet

H = 0.1


class PointPlant:
    """Moves at a speed equal to the drive torque along +y; fails on demand."""

    info = "point plant"

    def __init__(self, fail_at_step: int | None = None, fail_at_reset: bool = False) -> None:
        self.fail_at_step, self.fail_at_reset = fail_at_step, fail_at_reset

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        if self.fail_at_reset:
            raise PlantFault("cannot start")
        self.steps = 0
        self.out = {"x": x0, "y": y0, "psi": 0.0, "v": 0.0, "course": course0, "delta": course0}
        return dict(self.out)

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        self.steps += 1
        if self.fail_at_step is not None and self.steps == self.fail_at_step:
            raise PlantFault(f"failed at step {self.steps}")
        v = inputs["tau_fl"]
        self.out = self.out | {"v": v, "y": self.out["y"] + v * h}
        return dict(self.out)

    def speed_sensitivity(self, h: float) -> float | None:
        return None


class LineWorld:
    """One obstacle moving along +x; the goal is y >= 1."""

    def __init__(self) -> None:
        self.x = 0.0

    def goal_reached(self, position: np.ndarray) -> bool:
        return bool(position[1] >= 1.0)

    def obstacles(self) -> ObstacleSet:
        return ObstacleSet(np.array([[self.x, 5.0]]), np.array([[1.0, 0.0]]), np.array([0.2]))

    def step(self, h: float) -> None:
        self.x += h


def inputs(speed: float) -> dict[str, float]:
    """Every contract input: ``speed`` on the wheels (the point plant reads ``tau_fl``)."""
    wheels = {w: speed for w in ("tau_fl", "tau_fr", "tau_rl", "tau_rr")}
    return wheels | {"tau_brake": 0.0, "delta_cmd": 0.0}


def drive(speed: float) -> FrameCommand:
    return FrameCommand(inputs(speed), {"tau_drive": speed})


def make(plant: PointPlant, n_frames: int = 50) -> FrameLoop:
    return FrameLoop(plant, LineWorld(), frame_period=H, n_frames=n_frames, start=(0.0, 0.0, 1.0))


def test_the_fakes_satisfy_the_protocols() -> None:
    assert isinstance(PointPlant(), PlantLike) and isinstance(LineWorld(), WorldLike)


def test_rows_hold_the_state_at_the_start_of_each_frame_and_the_goal_ends_the_run() -> None:
    loop = make(PointPlant())
    loop.reset()
    while not loop.done:
        loop.step(drive(2.0))
    log = loop.log()
    # y: 0, 0.2, 0.4, 0.6, 0.8 logged; the step from 0.8 reaches 1.0 at t = 0.5 s
    np.testing.assert_allclose(log["y"], [0.0, 0.2, 0.4, 0.6, 0.8])
    np.testing.assert_allclose(log["t"], np.arange(5) * H)
    assert loop.goal_time == pytest.approx(0.5) and not loop.truncated
    np.testing.assert_allclose(log.obstacle_positions[:, 0, 0], np.arange(5) * H)
    assert math.isnan(log["kp"][0])  # a column nobody wrote is NaN, not missing
    assert set(log.columns) == set(COLUMNS)


def test_frame_limit_truncates() -> None:
    loop = make(PointPlant(), n_frames=3)
    loop.reset()
    while not loop.done:
        loop.step(drive(0.0))
    assert loop.truncated and loop.goal_time is None and len(loop.log()) == 3


def test_a_fault_mid_run_keeps_every_frame_before_it() -> None:
    loop = make(PointPlant(fail_at_step=3))
    loop.reset()
    while not loop.done:
        loop.step(drive(0.1))
    assert loop.error == "failed at step 3" and loop.done and not loop.truncated
    # frames 0, 1, 2 were logged (the third with its command before the plant refused it)
    assert len(loop.log()) == 3 and loop.frame == 2
    with pytest.raises(RuntimeError, match="has ended"):
        loop.step(drive(0.1))


def test_a_fault_at_reset_is_recorded_not_raised() -> None:
    loop = make(PointPlant(fail_at_reset=True))
    loop.reset()
    assert loop.done and loop.error == "cannot start" and len(loop.log()) == 0
    with pytest.raises(RuntimeError, match="not been reset"):
        _ = loop.state


def test_reset_starts_afresh() -> None:
    loop = make(PointPlant())
    loop.reset()
    loop.step(drive(1.0))
    loop.reset()
    assert len(loop.log()) == 0 and loop.t == 0.0 and loop.state.y == 0.0


def test_robot_state_reads_the_contract_outputs() -> None:
    s = robot_state({"x": 1, "y": 2, "psi": 0.1, "v": 3, "course": 0.5, "delta": 0.4})
    assert (s.x, s.y, s.v, s.course) == (1, 2, 3, 0.5)


@pytest.mark.parametrize(("h", "n"), [(0.0, 1), (-1.0, 1), (0.1, -1)])
def test_bad_clock_is_refused(h: float, n: int) -> None:
    with pytest.raises(ValueError, match="frame"):
        FrameLoop(PointPlant(), LineWorld(), frame_period=h, n_frames=n, start=(0, 0, 0))


# ------------------------------------------------------------------- bounds and the log file


class SlowPlant(PointPlant):
    """Each step takes ``pause`` s of wall-clock time; remembers the deadlines it was told."""

    def __init__(self, pause: float) -> None:
        super().__init__()
        self.pause, self.deadlines = pause, []

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        time.sleep(self.pause)
        return super().step(h, inputs)

    def set_deadline(self, when: float | None) -> None:
        self.deadlines.append(when)


def test_the_log_file_is_written_frame_by_frame_and_equals_the_csv(tmp_path) -> None:
    streamed = tmp_path / "stream.csv"
    loop = FrameLoop(
        PointPlant(fail_at_step=4),
        LineWorld(),
        frame_period=H,
        n_frames=50,
        start=(0.0, 0.0, 1.0),
        log_file=streamed,
    )
    loop.reset()
    loop.step(drive(0.5))
    loop.step(drive(0.5))
    # already on disk, before the run ends: header + 2 rows
    assert len(streamed.read_text().splitlines()) == 3
    while not loop.done:
        loop.step(drive(0.5))
    assert loop.error == "failed at step 4"
    written = loop.log().write_csv(tmp_path / "after.csv")
    assert streamed.read_text() == written.read_text()
    back = RunLog.read_csv(streamed)
    assert len(back) == 4 and back.obstacle_positions.shape == (4, 1, 2)


def test_a_fault_at_reset_leaves_a_log_file_with_its_header_only(tmp_path) -> None:
    streamed = tmp_path / "stream.csv"
    loop = FrameLoop(
        PointPlant(fail_at_reset=True),
        LineWorld(),
        frame_period=H,
        n_frames=5,
        start=(0.0, 0.0, 1.0),
        log_file=streamed,
    )
    loop.reset()
    assert loop.error == "cannot start"
    assert len(RunLog.read_csv(streamed)) == 0
    assert streamed.read_text().startswith("t [s],x [m],")


def test_the_wall_clock_limit_ends_the_run_naming_the_frame() -> None:
    plant = SlowPlant(pause=0.05)
    loop = FrameLoop(
        plant, LineWorld(), frame_period=H, n_frames=1000, start=(0.0, 0.0, 1.0), wall_limit=0.3
    )
    t0 = time.monotonic()
    loop.reset()
    while not loop.done:
        loop.step(drive(0.01))
    assert time.monotonic() - t0 < 1.0
    assert re.fullmatch(
        r"the run exceeded its wall-clock limit of 0.3 s at t = [\d.]+ s "
        r"\(frame (\d+) of 1000\); the \1 frames before it are kept",
        loop.error,
    ), loop.error
    assert 3 <= len(loop.log()) <= 7 and not loop.truncated
    # the plant was told the deadline at reset and released from it at the end
    assert plant.deadlines[0] == pytest.approx(t0 + 0.3, abs=0.1) and plant.deadlines[-1] is None


def test_more_frames_than_a_run_may_have_are_refused_with_the_number() -> None:
    with pytest.raises(RunLimitError, match=r"2,000,000 frames, more than the 1,000,000"):
        FrameLoop(
            PointPlant(), LineWorld(), frame_period=H, n_frames=2 * MAX_FRAMES, start=(0, 0, 0)
        )
    with pytest.raises(RunLimitError, match="wall-clock limit must be a finite time > 0 s"):
        FrameLoop(
            PointPlant(),
            LineWorld(),
            frame_period=H,
            n_frames=1,
            start=(0, 0, 0),
            wall_limit=math.nan,
        )


class CoursePlant(PointPlant):
    """Moves along its course (+y, course pi/2) at speed ``tau_fl``; reports ``v * lie``."""

    def __init__(self, lie: float) -> None:
        super().__init__()
        self.lie = lie

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        out = super().step(h, inputs)
        return out | {"v": out["v"] * self.lie}


@pytest.mark.parametrize(("lie", "fails"), [(1.0, False), (3.6, True), (0.0, True)])
def test_the_motion_check_catches_outputs_that_do_not_describe_one_motion(lie, fails) -> None:
    loop = FrameLoop(
        CoursePlant(lie),
        LineWorld(),
        frame_period=H,
        n_frames=20,
        start=(0.0, -5.0, math.pi / 2),
        check_motion=True,
    )
    loop.reset()
    while not loop.done:
        loop.step(drive(1.0))
    if not fails:
        assert loop.error is None and loop.truncated
        return
    assert "do not describe one motion in 3 frames in a row" in loop.error
    assert "is not in the contract's unit or convention" in loop.error
    # three flagged frames, the run ended at the third: rows 0, 1, 2 are kept
    assert len(loop.log()) == 3


class ReversedPlant(PointPlant):
    """A forward drive moves it backwards (a mapping with reversed torque weights)."""

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        v = -inputs["tau_fl"]
        self.out = self.out | {"v": v, "y": self.out["y"] + v * h, "course": math.pi / 2}
        return dict(self.out)


def test_the_motion_check_catches_a_drive_of_the_wrong_sign() -> None:
    loop = FrameLoop(
        ReversedPlant(),
        LineWorld(),
        frame_period=H,
        n_frames=50,
        start=(0.0, -5.0, math.pi / 2),
        check_motion=True,
    )
    loop.reset()
    while not loop.done:
        loop.step(drive(1.0))
    assert "the plant moves backwards (v = -1 m/s at t = 1 s) after 10 frames of forward drive" in (
        loop.error
    )
    assert len(loop.log()) == 10


# ------------------------------------------------------------------- crashes keep every frame


class CrashingPlant(PointPlant):
    """Raises an exception that is not a PlantFault (a bug, a dead FMU) at step ``at``."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        if self.steps + 1 == self.at:
            raise OSError("the plant died")
        return super().step(h, inputs)


class Driver:
    """A frame controller that drives at 0.1 and raises at frame ``at`` (None: never)."""

    def __init__(self, at: int | None = None) -> None:
        self.at, self.k = at, 0

    def reset(self, seed: int) -> None:
        self.k = 0

    def step(self, t, state, world, sensitivity) -> FrameCommand:
        if self.k == self.at:
            raise KeyboardInterrupt  # the caller's crash: Ctrl-C in the middle of a run
        self.k += 1
        return drive(0.1)


@pytest.mark.parametrize("k", [1, 5, 70, 130])
def test_a_plant_that_raises_at_frame_k_leaves_k_rows_on_disk_and_in_memory(tmp_path, k) -> None:
    streamed = tmp_path / "log.csv"
    loop = FrameLoop(
        CrashingPlant(at=k), LineWorld(), frame_period=H, n_frames=500, start=(0, 0, 1),
        log_file=streamed, stop_at_goal=False,
    )  # fmt: skip
    loop.reset()
    with pytest.raises(OSError, match="the plant died"):
        loop.run(Driver())
    # frame k-1 (0-based) was logged before its step raised: k rows
    assert len(RunLog.read_csv(streamed)) == k
    log = loop.log()
    assert len(log) == k
    np.testing.assert_allclose(log["y"], 0.1 * H * np.arange(k), atol=1e-12)


@pytest.mark.parametrize("k", [3, 64, 65, 200])
def test_a_caller_that_crashes_at_frame_k_leaves_k_rows_on_disk_and_in_memory(tmp_path, k) -> None:
    streamed = tmp_path / "log.csv"
    loop = FrameLoop(
        PointPlant(), LineWorld(), frame_period=H, n_frames=500, start=(0, 0, 1),
        log_file=streamed, stop_at_goal=False,
    )  # fmt: skip
    loop.reset()
    with pytest.raises(KeyboardInterrupt):
        loop.run(Driver(at=k))
    assert len(RunLog.read_csv(streamed)) == k
    assert len(loop.log()) == k
    loop.close()
    assert streamed.read_text() == loop.log().write_csv(tmp_path / "again.csv").read_text()


def test_a_long_run_logs_every_frame_through_the_blocks() -> None:
    from gaavoid_cosim.core.loop import BLOCK

    n = 3 * BLOCK + 5  # blocks written and one left pending, and a table that grows
    loop = FrameLoop(
        PointPlant(), LineWorld(), frame_period=H, n_frames=n, start=(0, 0, 1), stop_at_goal=False
    )
    loop.reset()
    speeds = np.linspace(0.0, 1.0, n)
    for s in speeds:
        loop.step(FrameCommand(inputs(float(s)), {"tau_drive": float(s)}))
    log = loop.log()
    assert len(log) == n and loop.truncated
    np.testing.assert_array_equal(log["tau_drive"], speeds)
    np.testing.assert_allclose(log["y"][1:], np.cumsum(speeds[:-1] * H), rtol=1e-12)
    np.testing.assert_allclose(log.obstacle_positions[:, 0, 0], np.arange(n) * H, rtol=1e-12)


def test_the_record_overrides_an_output_unknown_names_are_dropped_and_gaps_are_nan() -> None:
    loop = make(PointPlant())
    loop.reset()
    loop.step(FrameCommand(inputs(0.5), {"x": 7.0, "not a column": 3.0, "kp": True}))
    log = loop.log()
    assert log["x"][0] == 7.0 and log["kp"][0] == 1.0 and math.isnan(log["ki"][0])
    assert "not a column" not in log.columns


def test_a_record_value_that_is_not_a_number_is_named() -> None:
    with pytest.raises(ValueError, match=r"record 'kp' = 'fast' \(str\) is not a real number"):
        FrameCommand(inputs(0.5), {"kp": "fast"})


def test_a_record_value_that_is_not_a_number_is_named_by_the_log_too() -> None:
    """A command built around the checks (a record edited after construction)."""
    loop = make(PointPlant())
    loop.reset()
    command = FrameCommand(inputs(0.5), {})
    command.record["kp"] = "fast"
    loop.step(command)
    with pytest.raises(ValueError, match=r"column 'kp' of frame 0 got 'fast', not a number"):
        loop.log()


class WalledLineWorld(LineWorld):
    """LineWorld with a plane y in [0, 0.5]: the goal (y >= 1) lies beyond its wall."""

    def left_plane_xy(self, x: float, y: float) -> bool:
        return not (0.0 <= y <= 0.5)


def test_a_centre_outside_the_plane_ends_the_run_as_no_goal_and_no_truncation() -> None:
    loop = FrameLoop(
        PointPlant(), WalledLineWorld(), frame_period=H, n_frames=50, start=(0.0, 0.0, 1.0)
    )
    loop.reset()
    while not loop.done:
        loop.step(drive(2.0))
    # y = 0.2 k: 0.6 at frame 3 is outside; frames 0-2 are logged
    assert loop.exit_time == pytest.approx(0.3)
    assert len(loop.log()) == 3
    assert loop.goal_time is None and loop.error is None and not loop.truncated
    loop.reset()
    assert loop.exit_time is None


def test_a_plant_experiment_runs_on_past_the_walls_unless_asked() -> None:
    free = FrameLoop(
        PointPlant(),
        WalledLineWorld(),
        frame_period=H,
        n_frames=10,
        start=(0.0, 0.0, 1.0),
        stop_at_goal=False,
    )
    free.reset()
    while not free.done:
        free.step(drive(2.0))
    assert free.exit_time is None and free.truncated and len(free.log()) == 10
    walled = FrameLoop(
        PointPlant(),
        WalledLineWorld(),
        frame_period=H,
        n_frames=10,
        start=(0.0, 0.0, 1.0),
        stop_at_goal=False,
        stop_off_plane=True,
    )
    walled.reset()
    while not walled.done:
        walled.step(drive(2.0))
    assert walled.exit_time == pytest.approx(0.3)
