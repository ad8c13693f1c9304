"""Tests of the per-run figures: files of the right format, frame counts, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.experiments.figures import (
    _format_metrics,
    animate_run,
    contact_points,
    gif_frame_indices,
    plot_speed_tracking,
    plot_trajectory,
)
from gaavoid_cosim.experiments.metrics import compute_metrics
from gaavoid_cosim.world import Scenario, World, load_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGICS = (b"GIF87a", b"GIF89a")


def synthetic_log(
    scenario: Scenario, n_frames: int, seed: int = 0, adaptive: bool = False
) -> RunLog:
    """A robot weaving up the plane among the scenario's (really moving) obstacles.

    Speed follows a varying reference with a first-order lag; yaw follows the
    course so the drawn footprint visibly rotates; gains drift when ``adaptive``.
    """
    h = 1.0 / scenario.run.frame_rate
    t = np.arange(n_frames) * h
    v_ref = np.clip(2.0 + 0.8 * np.sin(0.3 * t) - 1.2 * np.exp(-(((t - 6.0) / 1.0) ** 2)), 0, 3.5)
    v_ref[0] = 0.0
    lag = 0.25 if adaptive else 0.5
    v = np.zeros(n_frames)
    for k in range(1, n_frames):
        v[k] = v[k - 1] + h / lag * (v_ref[k - 1] - v[k - 1])
    course = math.pi / 2 + 0.5 * np.sin(0.6 * t)
    x = (
        scenario.robot.start[0]
        + np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(course[:-1]))]) * h
    )
    y = (
        scenario.robot.start[1]
        + np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(course[:-1]))]) * h
    )
    world = World(scenario, seed=seed)
    positions = np.empty((n_frames, world.n_obstacles, 2))
    for k in range(n_frames):
        positions[k] = world.obstacles().positions
        world.step(h)
    drift = (1.0 - np.exp(-t / 5.0)) if adaptive else np.zeros(n_frames)
    cols = {name: np.zeros(n_frames) for name in COLUMNS}
    cols.update(
        t=t,
        x=x,
        y=y,
        psi=course,
        v=v,
        course=course,
        delta=course - math.pi / 2,
        v_ref=v_ref,
        v_ref_x=v_ref * np.cos(course),
        v_ref_y=v_ref * np.sin(course),
        v_plan_x=v_ref * np.cos(course),
        v_plan_y=v_ref * np.sin(course),
        speed_error=v_ref - v,
        kp=20.0 + 6.0 * drift,
        ki=0.8 + 0.3 * drift,
        kd=8.0 - 3.0 * drift,
        steer_brake=(np.abs(np.cos(0.6 * t)) > 0.97).astype(float),
    )
    log = RunLog(cols, positions, world.radii)
    arrived = np.flatnonzero(y >= scenario.goal.center[1])
    return _head(log, int(arrived[0]) + 1) if arrived.size else log


def _head(log: RunLog, n: int) -> RunLog:
    """The first ``n`` frames of a log."""
    return RunLog(
        {k: v[:n] for k, v in log.columns.items()}, log.obstacle_positions[:n], log.obstacle_radii
    )


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper")


@pytest.fixture(scope="module")
def empty_scenario(paper: Scenario) -> Scenario:
    data = paper.to_dict()
    data["obstacles"] = []
    return Scenario.from_dict(data, name="empty")


@pytest.fixture(scope="module")
def log(paper: Scenario) -> RunLog:
    return synthetic_log(paper, 60)


def _frames(path) -> int:
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def _check_png(path, min_kb: float = 20.0) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > min_kb * 1024
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size[0] > 300 and im.size[1] > 300


def _check_gif(path, min_kb: float = 5.0) -> None:
    data = path.read_bytes()
    assert data[:6] in GIF_MAGICS
    assert len(data) > min_kb * 1024


# --------------------------------------------------------------------------- files


def test_plot_trajectory_writes_png(tmp_path, log, paper):
    metrics = {"collisions": 2, "min_clearance": -0.05, "travel_time": 1.97, "trace": [1, 2]}
    out = plot_trajectory(log, paper, tmp_path / "traj.png", metrics=metrics, title="A run")
    assert out == tmp_path / "traj.png"
    _check_png(out)


@pytest.mark.slow
def test_plot_speed_tracking_writes_png(tmp_path, paper):
    logs = {
        "fixed PID": synthetic_log(paper, 60),
        "adaptive PID": synthetic_log(paper, 45, seed=1, adaptive=True),  # lengths may differ
    }
    out = plot_speed_tracking(logs, tmp_path / "speed.png")
    _check_png(out)


@pytest.mark.slow
def test_plot_speed_tracking_accepts_per_run_metrics(tmp_path, paper):
    logs = {"adaptive PID": synthetic_log(paper, 30, adaptive=True)}
    out = plot_speed_tracking(
        logs, tmp_path / "speed.png", metrics={"adaptive PID": {"rmse": 0.2, "iae": 1.5}}, dpi=60
    )
    _check_png(out, min_kb=10)


@pytest.mark.parametrize(
    ("n", "stride", "max_frames"),
    [(40, 2, 400), (41, 2, 400), (40, 1, 7), (40, 3, 5), (10, 20, 400)],
)
def test_animate_run_frame_count_follows_stride_and_cap(tmp_path, paper, n, stride, max_frames):
    log = synthetic_log(paper, n)
    out = animate_run(log, paper, tmp_path / "run.gif", stride=stride, max_frames=max_frames)
    _check_gif(out)
    assert _frames(out) == min(math.ceil(n / stride), max_frames)


@pytest.mark.parametrize(("fps", "delay_ms"), [(10, 100), (15, 70), (30, 30)])
def test_animate_run_frame_delay_follows_fps(tmp_path, log, paper, fps, delay_ms):
    out = animate_run(log, paper, tmp_path / "run.gif", fps=fps, stride=20)
    with Image.open(out) as im:
        assert im.info["duration"] == delay_ms


# --------------------------------------------------------------------------- edge cases


def test_zero_obstacles(tmp_path, empty_scenario):
    log = synthetic_log(empty_scenario, 30)
    assert log.obstacle_positions.shape == (30, 0, 2)
    _check_png(plot_trajectory(log, empty_scenario, tmp_path / "t.png", dpi=60), min_kb=10)
    _check_gif(animate_run(log, empty_scenario, tmp_path / "r.gif", stride=3))
    assert _frames(tmp_path / "r.gif") == 10
    assert contact_points(log, empty_scenario) == []


def test_zero_obstacles_with_default_obstacle_arrays(tmp_path, paper):
    full = synthetic_log(paper, 20)
    bare = RunLog(full.columns)  # RunLog's defaults: (0, 0, 2) positions, no radii
    _check_png(plot_trajectory(bare, paper, tmp_path / "t.png", dpi=60), min_kb=10)
    _check_gif(animate_run(bare, paper, tmp_path / "r.gif"), min_kb=2)


def test_single_frame_log(tmp_path, paper):
    one = _head(synthetic_log(paper, 5), 1)
    assert len(one) == 1
    _check_png(plot_trajectory(one, paper, tmp_path / "t.png", dpi=60), min_kb=10)
    _check_png(plot_speed_tracking({"one": one}, tmp_path / "s.png", dpi=60), min_kb=10)
    out = animate_run(one, paper, tmp_path / "r.gif")
    _check_gif(out, min_kb=2)
    assert _frames(out) == 1


def test_empty_log_raises(tmp_path, paper):
    empty = _head(synthetic_log(paper, 5), 0)
    with pytest.raises(ValueError, match="empty"):
        plot_trajectory(empty, paper, tmp_path / "t.png")
    with pytest.raises(ValueError, match="empty"):
        animate_run(empty, paper, tmp_path / "r.gif")
    with pytest.raises(ValueError, match="empty"):
        plot_speed_tracking({"none": empty}, tmp_path / "s.png")
    with pytest.raises(ValueError, match="at least one"):
        plot_speed_tracking({}, tmp_path / "s.png")
    assert not list(tmp_path.iterdir())


def test_missing_column_is_named(tmp_path, log, paper):
    cols = dict(log.columns)
    del cols["kd"]
    with pytest.raises(ValueError, match="kd"):
        plot_speed_tracking({"x": RunLog(cols)}, tmp_path / "s.png")


def test_inconsistent_obstacle_arrays_raise(tmp_path, log, paper):
    bad = RunLog(log.columns, log.obstacle_positions[:-1], log.obstacle_radii)
    with pytest.raises(ValueError, match="obstacle_positions"):
        plot_trajectory(bad, paper, tmp_path / "t.png")


@pytest.mark.parametrize(
    "kwargs", [{"fps": 0}, {"stride": 0}, {"max_frames": 0}, {"sensing_range": -1.0}]
)
def test_animate_run_rejects_bad_arguments(tmp_path, log, paper, kwargs):
    with pytest.raises(ValueError):
        animate_run(log, paper, tmp_path / "r.gif", **kwargs)


# --------------------------------------------------------------------------- helpers


def test_gif_frame_indices():
    idx = gif_frame_indices(100, 3, 400)
    np.testing.assert_array_equal(idx, np.arange(0, 100, 3))
    capped = gif_frame_indices(100, 1, 10)
    assert capped.size == 10 and capped[0] == 0 and capped[-1] == 99
    assert np.all(np.diff(capped) > 0)
    np.testing.assert_array_equal(gif_frame_indices(1, 5, 5), [0])
    with pytest.raises(ValueError, match="n must"):
        gif_frame_indices(0, 1, 1)


def test_contact_onsets_match_exact_geometry(paper):
    """A disk sliding along +x through a robot parked at (5, 5): one onset, one release."""
    h = 0.1
    n = 60
    t = np.arange(n) * h
    half_len = paper.robot.footprint[0] / 2
    r = 0.25
    # Disk centre moves from x = 7 to the left at 1 m/s, grazes the front face, turns back.
    cx = np.where(t < 1.5, 7.0 - t, 5.5 + (t - 1.5))
    cols = {c: np.zeros(n) for c in ("t", "x", "y", "psi")}
    cols.update(t=t, x=np.full(n, 5.0), y=np.full(n, 5.0), psi=np.zeros(n))
    positions = np.stack([cx, np.full(n, 5.0)], axis=-1)[:, None, :]
    onsets = contact_points(RunLog(cols, positions, np.array([r])), paper)
    touching = cx - 5.0 - half_len - r <= 0.0  # the disk's left edge reaches the front face
    first = int(np.argmax(touching))
    assert [(k, j) for k, j, _ in onsets] == [(first, 0)]
    np.testing.assert_allclose(onsets[0][2], [5.0 + half_len, 5.0])
    # A second approach after separation is a second onset.
    again = np.concatenate([positions, positions[::-1]])
    cols2 = {c: np.concatenate([v, v]) for c, v in cols.items()}
    assert len(contact_points(RunLog(cols2, again, np.array([r])), paper)) == 2


def test_contact_marks_match_collision_metric(paper):
    log = synthetic_log(paper, 200)
    m = compute_metrics(log, paper, None)
    assert m.collisions > 0  # the synthetic run does hit obstacles
    assert len(contact_points(log, paper)) == m.collisions


def test_contacts_survive_csv_round_trip_without_radii(tmp_path, paper):
    log = synthetic_log(paper, 200)
    back = RunLog.read_csv(log.write_csv(tmp_path / "log.csv"))  # radii come back as zeros
    assert not np.any(back.obstacle_radii)
    ours = [(k, j) for k, j, _ in contact_points(log, paper)]
    assert [(k, j) for k, j, _ in contact_points(back, paper)] == ours
    _check_png(plot_trajectory(back, paper, tmp_path / "t.png", dpi=60), min_kb=10)


def test_titles_take_run_metrics(tmp_path, paper):
    log = synthetic_log(paper, 90)
    m = compute_metrics(log, paper, None)
    text = _format_metrics(m, ("travel_time", "collisions", "min_clearance"))
    assert text == (
        f"travel time n/a · collisions {m.collisions} · min clearance {m.min_clearance:.4g} m"
    )
    _check_png(plot_trajectory(log, paper, tmp_path / "t.png", metrics=m, dpi=60), min_kb=10)
    out = plot_speed_tracking(
        {"run": log}, tmp_path / "s.png", metrics={"run": m.to_dict()}, dpi=60
    )
    _check_png(out, min_kb=10)


def test_figure_titles_name_the_scenario_planner_and_plant(monkeypatch, tmp_path) -> None:
    """save_runs titles every figure with the run's scenario, seed, planner and plant."""
    from pathlib import Path
    from types import SimpleNamespace

    from gaavoid_cosim.experiments import figures
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.result import RunResult, save_runs

    scenario = load_scenario("dense")
    log = synthetic_log(scenario, 12)
    info = SimpleNamespace(path=Path("/plants/rate_car.fmu"), kind="CS")
    config = RunConfig(scenario="dense", seed=4, planner="rollout", plant=info.path)
    results = {
        f"{pid}_pid": RunResult(log, scenario, 4, None, 0.0, info, config=config)
        for pid in ("fixed", "adaptive")
    }
    head = "dense, seed 4, rollout planner, plant rate_car.fmu"
    assert results["fixed_pid"].title() == head
    own = RunResult(log, scenario, 1, None, 0.0, SimpleNamespace(), config=None)
    assert own.title() == "dense, seed 1, own controller, plant SimpleNamespace"

    titles: dict[str, str | None] = {}

    def keep(name):
        def plot(*args, title=None, **kwargs):
            titles[f"{name} {len(titles)}"] = title
            path = Path(args[1] if name == "speed" else args[2])
            path.write_bytes(b"figure")  # written into place as a real figure is
            return path

        return plot

    monkeypatch.setattr(figures, "plot_trajectory", keep("trajectory"))
    monkeypatch.setattr(figures, "plot_speed_tracking", keep("speed"))
    monkeypatch.setattr(figures, "animate_run", keep("gif"))
    save_runs(results, tmp_path, animate=True)
    assert sorted(titles.values()) == sorted(
        [
            f"{head}, fixed PID",
            head.replace(", plant ", "\nplant ") + ", fixed PID",
            f"{head}, adaptive PID",
            head.replace(", plant ", "\nplant ") + ", adaptive PID",
            f"Speed tracking: reference vs actual\n{head}",
        ]
    )
