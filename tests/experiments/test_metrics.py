"""Tests of gaavoid_cosim.experiments.metrics on hand-made logs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.experiments.metrics import (
    ControlErrorForm,
    RunMetrics,
    clearances,
    compute_metrics,
    contact_onsets,
    control_error,
    first_goal_time,
    paper_control_error,
)
from gaavoid_cosim.world import Scenario, World, load_scenario


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper")


@pytest.fixture(scope="module")
def empty_paper(paper) -> Scenario:
    data = paper.to_dict()
    data["obstacles"] = []
    return Scenario.from_dict(data)


def make_log(n: int, obstacle_positions=None, obstacle_radii=None, **columns) -> RunLog:
    """A log of n frames at 30 Hz; unspecified columns are zero (gains at the paper's start)."""
    base = {name: np.zeros(n) for name in COLUMNS}
    base["t"] = np.arange(n) / 30.0
    base["x"] = np.full(n, 5.0)
    base["y"] = np.full(n, 5.0)
    base["kp"], base["ki"], base["kd"] = np.full(n, 20.0), np.full(n, 0.8), np.full(n, 8.0)
    base["planner_time"] = np.full(n, 1e-3)
    for name, value in columns.items():
        base[name] = np.asarray(value, dtype=float) * np.ones(n)
    pos = np.zeros((n, 0, 2)) if obstacle_positions is None else np.asarray(obstacle_positions)
    radii = np.zeros(0) if obstacle_radii is None else np.asarray(obstacle_radii, dtype=float)
    return RunLog(base, pos, radii)


def _passing_disk_log(paper_like_n_obstacles: int = 2) -> RunLog:
    """Robot parked at (5, 5), yaw 0 (half size 0.4 m); disk 0 (r 0.2) comes, goes, comes back;
    disk 1 (r 0.25) is in contact from the first frame and stays."""
    x0 = np.array([7.0, 5.7, 5.5, 5.6, 6.0, 5.55, 7.0, 6.0])
    # distances: 1.4, 0.1, -0.1, ~0.0, 0.4, -0.05, 1.4, 0.4  -> onsets at frames 2 and 5
    pos = np.zeros((len(x0), 2, 2))
    pos[:, 0, 0], pos[:, 0, 1] = x0, 5.0
    pos[:, 1, 0], pos[:, 1, 1] = 5.0, 5.5  # 0.5 above the centre: -0.15 from the top edge
    return make_log(len(x0), pos, [0.2, 0.25])


# --------------------------------------------------------------------------- collisions


def test_contact_onsets_enter_leave_enter_counts_twice():
    d = np.array([[1.0, -0.1], [0.1, -0.1], [-0.1, 0.2], [0.0, -0.2], [0.4, -0.3], [-0.05, 0.5]])
    onsets = contact_onsets(d)
    np.testing.assert_array_equal(np.flatnonzero(onsets[:, 0]), [2, 5])
    np.testing.assert_array_equal(np.flatnonzero(onsets[:, 1]), [0, 3])
    assert contact_onsets(np.zeros((0, 3))).shape == (0, 3)
    # Touching (distance exactly 0) is contact.
    np.testing.assert_array_equal(contact_onsets(np.array([[0.5], [0.0], [0.2]]))[:, 0], [0, 1, 0])


def test_collisions_and_min_clearance_from_a_crafted_log(paper):
    log = _passing_disk_log()
    dist = clearances(log, paper)
    np.testing.assert_allclose(dist[:, 0], [1.4, 0.1, -0.1, 0.0, 0.4, -0.05, 1.4, 0.4], atol=1e-12)
    np.testing.assert_allclose(dist[:, 1], -0.15)
    m = compute_metrics(log, paper_with(paper, 2), goal_time=None)
    assert m.collisions == 3  # disk 0 twice, disk 1 once (from the first frame)
    assert m.min_clearance == pytest.approx(-0.15)


def paper_with(paper: Scenario, n: int) -> Scenario:
    data = paper.to_dict()
    data["obstacles"] = [{"count": n, "radius": 0.2, "speeds": [1.0]}]
    return Scenario.from_dict(data)


def test_yaw_from_the_log_orients_the_footprint(paper):
    # A disk 0.75 m from the centre along x: clear at yaw 0 (0.15 m), touching at 45 deg
    # (the corner reaches 0.566 m, so the gap is 0.75 - 0.566 - 0.2 < 0).
    pos = np.zeros((2, 1, 2))
    pos[:, 0] = [5.75, 5.0]
    log = make_log(2, pos, [0.2], psi=[0.0, np.pi / 4])
    np.testing.assert_allclose(
        clearances(log, paper)[:, 0], [0.15, 0.75 - np.hypot(0.4, 0.4) - 0.2], atol=1e-12
    )
    assert compute_metrics(log, paper_with(paper, 1), None).collisions == 1


def test_radii_come_from_the_scenario_when_the_log_has_none(paper, tmp_path):
    log = _passing_disk_log()
    path = log.write_csv(tmp_path / "run.csv")
    back = RunLog.read_csv(path)  # radii unknown -> zeros
    assert np.all(back.obstacle_radii == 0)
    scenario = Scenario.from_dict(
        {
            **paper.to_dict(),
            "obstacles": [
                {"count": 1, "radius": 0.2, "speeds": [1.0]},
                {"count": 1, "radius": 0.25, "speeds": [1.0]},
            ],
        }
    )
    assert compute_metrics(back, scenario, None) == compute_metrics(log, scenario, None)
    with pytest.raises(ValueError, match="obstacle_radii"):
        compute_metrics(back, paper, None)  # 15 obstacles in the scenario, 2 in the log


def test_no_obstacles_gives_no_collisions_and_nan_clearance(empty_paper):
    m = compute_metrics(make_log(5), empty_paper, None)
    assert m.collisions == 0 and math.isnan(m.min_clearance)
    assert m.to_dict()["min_clearance"] is None


# --------------------------------------------------------------------------- path, goal


def test_path_length_of_a_known_polyline(empty_paper):
    log = make_log(4, x=[1.0, 4.0, 4.0, 4.0], y=[1.0, 5.0, 11.0, 11.0])
    assert compute_metrics(log, empty_paper, None).path_length == pytest.approx(11.0)


def test_longest_standstill_before_the_goal(empty_paper):
    """|v| < 0.05 m/s counts (either sign); stretches are consecutive frames; the goal ends it."""
    v = [0.0, 0.0, 0.3, 0.04, -0.049, 0.01, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    log = make_log(len(v), v=v)
    assert compute_metrics(log, empty_paper, None).longest_standstill == pytest.approx(5 / 30)
    arrived = compute_metrics(log, empty_paper, goal_time=9 / 30)  # frames 9.. are at the goal
    assert arrived.longest_standstill == pytest.approx(3 / 30)  # frames 3-5 beat frames 7-8
    assert arrived.to_dict()["longest_standstill"] == pytest.approx(0.1)
    moving = compute_metrics(make_log(5, v=0.06), empty_paper, None)
    assert moving.longest_standstill == 0.0


def test_success_and_travel_time(empty_paper):
    log = make_log(3)
    ok = compute_metrics(log, empty_paper, goal_time=12.5)
    assert ok.success and ok.travel_time == 12.5
    late = compute_metrics(log, empty_paper, goal_time=60.5)  # timeout is 60 s
    assert not late.success and math.isnan(late.travel_time)
    never = compute_metrics(log, empty_paper, goal_time=None)
    assert not never.success and never.to_dict()["travel_time"] is None
    with pytest.raises(ValueError, match="goal_time"):
        compute_metrics(log, empty_paper, goal_time=-1.0)


def test_first_goal_time_finds_the_first_frame_inside_the_box(empty_paper):
    y = [17.0, 18.4, 18.5, 19.0, 20.0]
    log = make_log(5, y=y)
    assert first_goal_time(log, empty_paper) == pytest.approx(2 / 30)
    assert first_goal_time(make_log(3), empty_paper) is None


# --------------------------------------------------------------------------- control error


def _paper_ratio_by_loop(v_ref, v, e_min):
    total, count = 0.0, 0
    for t in range(1, len(v)):
        e_prev = abs(v_ref[t - 1]) - v[t - 1]
        if abs(e_prev) >= e_min:
            total += abs((abs(v_ref[t - 1]) - v[t]) / e_prev)
            count += 1
    return (total / count if count else math.nan), count


def test_control_error_halving_sequence_is_one_half(empty_paper):
    # v closes half the remaining gap each frame: the paper's ratio is exactly 0.5.
    v = 1.0 - 0.5 ** np.arange(5)  # 0, 0.5, 0.75, 0.875, 0.9375
    log = make_log(5, v=v, v_ref=1.0, speed_error=1.0 - v)
    m = compute_metrics(log, empty_paper, None)
    assert m.control_error_paper == pytest.approx(0.5)
    assert m.control_error_frames == 4


def test_control_error_two_ways_on_a_crafted_sequence(empty_paper):
    rng = np.random.default_rng(5)
    n = 200
    v_ref = np.concatenate([np.full(60, 1.5), np.linspace(1.5, -0.5, 80), np.full(60, 2.0)])
    v = np.clip(v_ref + rng.normal(0, 0.1, n), 0, None)
    e = np.abs(v_ref) - v
    log = make_log(n, v=v, v_ref=v_ref, speed_error=e)
    expected, count = _paper_ratio_by_loop(v_ref, v, 0.05)
    m = compute_metrics(log, empty_paper, None)
    assert 0 < count < n - 1  # the guard removed some frames and kept others
    assert m.control_error_paper == pytest.approx(expected, rel=1e-12)
    assert m.control_error_frames == count


def test_guard_skips_small_errors_and_gives_nan_when_none_qualify(empty_paper):
    v_ref = np.array([1.0, 1.0, 1.0, 1.0])
    v = np.array([0.99, 0.8, 0.9, 0.95])  # e = 0.01 (skipped), 0.2, 0.1, 0.05
    ratio, frames = paper_control_error(v_ref, v, v_ref - v, e_min=0.05)
    expected = np.mean([abs((1 - 0.9) / 0.2), abs((1 - 0.95) / 0.1)])
    assert frames == 2 and ratio == pytest.approx(expected)
    # Raising the guard above every error leaves nothing to average.
    ratio, frames = paper_control_error(v_ref, v, v_ref - v, e_min=0.5)
    assert frames == 0 and math.isnan(ratio)
    log = make_log(4, v=1.0, v_ref=1.0, speed_error=0.0)
    m = compute_metrics(log, empty_paper, None)
    assert math.isnan(m.control_error_paper) and m.to_dict()["control_error_paper"] is None
    with pytest.raises(ValueError, match="e_min"):
        paper_control_error(v_ref, v, v_ref - v, e_min=0.0)


def test_error_statistics_and_iae(empty_paper):
    t = np.array([0.0, 0.1, 0.3, 0.6])
    e = np.array([3.0, -4.0, 1.0, 100.0])  # the last value is held over no time
    m = compute_metrics(make_log(4, t=t, speed_error=e), empty_paper, None)
    assert m.mean_abs_error == pytest.approx(27.0)
    assert m.rmse == pytest.approx(math.sqrt((9 + 16 + 1 + 10000) / 4))
    assert m.iae == pytest.approx(3 * 0.1 + 4 * 0.2 + 1 * 0.3)


# --------------------------------------------------------------------------- gains, planner


def test_gain_summary(empty_paper):
    kp = [20.0, 22.0, 18.5, 19.0]
    m = compute_metrics(make_log(4, kp=kp, ki=[0.8, 0.7, 0.9, 0.85]), empty_paper, None)
    assert (m.kp_initial, m.kp_final, m.kp_min, m.kp_max) == (20.0, 19.0, 18.5, 22.0)
    assert (m.ki_min, m.ki_max, m.ki_final) == (0.7, 0.9, 0.85)
    assert m.kd_min == m.kd_max == m.kd_final == 8.0


def test_planner_time_statistics_in_ms_and_fallback_fraction(empty_paper):
    n = 101
    times = np.concatenate([[np.nan], np.arange(1, 101) * 1e-3])  # 1..100 ms; frame 0 no decision
    fallback = np.zeros(n)
    fallback[[3, 10, 50, 60, 70]] = 1.0
    m = compute_metrics(
        make_log(n, planner_time=times, planner_fallback=fallback), empty_paper, None
    )
    assert m.planner_time_mean_ms == pytest.approx(50.5)
    assert m.planner_time_p99_ms == pytest.approx(99.01)  # linear interpolation on 1..100
    assert m.planner_time_max_ms == pytest.approx(100.0)
    assert m.fallback_fraction == pytest.approx(5 / n)
    assert m.frames == n


# --------------------------------------------------------------------------- output, errors


def test_to_dict_is_json_ready(paper):
    m = compute_metrics(_passing_disk_log(), paper_with(paper, 2), goal_time=None)
    d = m.to_dict()
    assert list(d) == [f for f in RunMetrics.__dataclass_fields__]
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["collisions"] == 3 and back["success"] is False and back["travel_time"] is None
    assert isinstance(back["frames"], int)


@pytest.mark.parametrize("drop", ["speed_error", "psi", "planner_fallback"])
def test_missing_column_is_named(empty_paper, drop):
    log = make_log(3)
    del log.columns[drop]
    with pytest.raises(ValueError, match=drop):
        compute_metrics(log, empty_paper, None)


def test_bad_logs_raise(empty_paper, paper):
    with pytest.raises(ValueError, match="empty"):
        compute_metrics(RunLog(), empty_paper, None)
    with pytest.raises(ValueError, match="increase"):
        compute_metrics(make_log(3, t=[0.0, 0.1, 0.1]), empty_paper, None)
    with pytest.raises(ValueError, match="no obstacle positions"):
        compute_metrics(make_log(3), paper, None)
    with pytest.raises(ValueError, match="obstacle_positions"):
        compute_metrics(make_log(3, np.zeros((2, 15, 2)), np.full(15, 0.2)), paper, None)


# --------------------------------------------------------------------------- with the world


def test_metrics_of_a_straight_drive_through_the_paper_world(paper):
    """Kinematic robot driving up the middle at 2 m/s through a seeded world."""
    world = World(paper, 5)  # a seed whose straight drive meets several obstacles
    h = paper.run.frame_period
    rows, positions = [], []
    y, goal_time = paper.robot.start[1], None
    for k in range(int(paper.run.timeout / h)):
        t = k * h
        rows.append((t, 5.0, y))
        positions.append(world.obstacles().positions)
        if world.goal_reached([5.0, y]):
            goal_time = t
            break
        y += 2.0 * h
        world.step(h)
    t, x, ys = (np.array(c) for c in zip(*rows, strict=True))
    log = make_log(len(t), np.array(positions), world.radii, t=t, x=x, y=ys, v=2.0, v_ref=2.0)
    m = compute_metrics(log, paper, goal_time)
    assert m.success and m.travel_time == pytest.approx(first_goal_time(log, paper))
    assert m.travel_time == pytest.approx((18.5 - 1.0) / 2.0, abs=h)
    assert m.path_length == pytest.approx(2.0 * m.travel_time)
    # Brute force over frames with a fine sampling of the square's boundary.
    s = np.linspace(-0.4, 0.4, 161)
    edge = np.concatenate(
        [
            np.c_[s, -0.4 + 0 * s],
            np.c_[s, 0.4 + 0 * s],
            np.c_[-0.4 + 0 * s, s],
            np.c_[0.4 + 0 * s, s],
        ]
    )
    contact = np.zeros((len(t), world.n_obstacles), bool)
    for k in range(len(t)):
        pts = edge + [x[k], ys[k]]
        d = np.min(np.linalg.norm(log.obstacle_positions[k][:, None] - pts[None], axis=2), axis=1)
        inside = np.all(np.abs(log.obstacle_positions[k] - [x[k], ys[k]]) <= 0.4, axis=1)
        contact[k] = inside | (d <= world.radii + 1e-9)
    onsets = contact & ~np.vstack([np.zeros((1, contact.shape[1]), bool), contact[:-1]])
    assert m.collisions == int(onsets.sum()) > 1
    assert m.min_clearance < 0
    assert m.min_clearance == pytest.approx(np.min(clearances(log, paper)))


# --------------------------------------------------------------------------- walls


def test_wall_contacts_are_onsets_per_wall_counted_apart_from_collisions(empty_paper):
    # Yaw 0 (half extents 0.4 m): the footprint touches x = 0 when the centre is at x <= 0.4.
    x = [1.0, 0.5, 0.4, 0.3, 0.6, 0.35, 0.35, 1.0]
    log = make_log(len(x), x=x)
    m = compute_metrics(log, empty_paper, None)
    assert m.wall_contacts == 2  # frames 2 and 5
    assert m.collisions == 0
    assert m.min_wall_clearance == pytest.approx(0.3 - 0.4)
    assert not m.left_plane and m.outcome == "timeout"


def test_a_corner_in_the_plane_s_corner_touches_two_walls_and_yaw_turns_the_footprint(
    empty_paper,
):
    # 45 deg yaw: the half extent along each axis is 0.4 * sqrt(2) = 0.566 m.
    log = make_log(2, x=[1.0, 0.5], y=[1.0, 0.5], psi=math.pi / 4)
    m = compute_metrics(log, empty_paper, None)
    assert m.wall_contacts == 2  # x = 0 and y = 0 at frame 1
    assert m.min_wall_clearance == pytest.approx(0.5 - 0.4 * math.sqrt(2))
    straight = compute_metrics(make_log(2, x=[1.0, 0.5], y=[1.0, 0.5]), empty_paper, None)
    assert straight.wall_contacts == 0 and straight.min_wall_clearance == pytest.approx(0.1)


def test_leaving_the_plane_fails_the_run_from_the_exit_time_or_the_log(empty_paper):
    log = make_log(3, x=[1.0, 0.5, 0.3])
    exited = compute_metrics(log, empty_paper, None, exit_time=0.1)
    assert exited.left_plane and not exited.success and exited.outcome == "left_plane"
    assert exited.to_dict()["outcome"] == "left_plane"
    # a logged centre outside the plane (a run that was not stopped there) counts too
    outside = compute_metrics(make_log(3, y=[19.0, 20.0, 20.01]), empty_paper, goal_time=None)
    assert outside.left_plane and outside.outcome == "left_plane"
    on_edge = compute_metrics(make_log(2, y=[19.0, 20.0]), empty_paper, goal_time=None)
    assert not on_edge.left_plane
    # a goal time after an exit is not a success
    assert not compute_metrics(log, empty_paper, 1.0, exit_time=0.1).success
    with pytest.raises(ValueError, match="exit_time"):
        compute_metrics(log, empty_paper, None, exit_time=math.nan)


def test_outcome_names_how_the_run_ended(empty_paper):
    log = make_log(3)
    assert compute_metrics(log, empty_paper, 1.0).outcome == "goal"
    assert compute_metrics(log, empty_paper, None).outcome == "timeout"
    assert compute_metrics(log, empty_paper, None, error="plant fault").outcome == "fault"


# ----------------------------------------------------------------------------- Eq. 10 forms


def _form_log() -> RunLog:
    """Five frames: filtered reference 1 m/s, the planner's raw output 2 m/s, brake at frame 2."""
    v = np.array([0.5, 0.7, 0.8, 0.95, 0.98])
    v_ref = np.ones(5)
    return make_log(
        5,
        v=v,
        v_ref=v_ref,
        speed_error=v_ref - v,
        v_plan_x=np.full(5, 1.2),
        v_plan_y=np.full(5, 1.6),  # |v_plan| = 2 m/s
        steer_brake=[0, 0, 1, 0, 0],
    )


def test_the_default_form_is_todays_ratio_bit_for_bit():
    log = _form_log()
    today = paper_control_error(log["v_ref"], log["v"], log["speed_error"])
    assert control_error(log) == today
    assert control_error(log, ControlErrorForm()) == today
    assert ControlErrorForm().is_default and not ControlErrorForm("vmax").is_default


def test_each_form_of_eq10_by_hand():
    log = _form_log()
    e = np.array([0.5, 0.3, 0.2, 0.05, 0.02])  # 1 - v
    left = 1.0 - log["v"][1:]  # error of frame t-1 left at frame t: 0.3, 0.2, 0.05, 0.02
    used = np.abs(e[:-1]) >= 0.05  # the frame with e = 0.02 is never a previous error here
    ratios = left[used] / e[:-1][used]
    got = {f: control_error(log, ControlErrorForm(f)) for f in ("ratio-abs", "ratio-signed")}
    assert got["ratio-abs"] == (pytest.approx(np.mean(np.abs(ratios))), 4)
    assert got["ratio-signed"] == (pytest.approx(np.mean(ratios)), 4)
    pooled = control_error(log, ControlErrorForm("ratio-pooled"))
    assert pooled == (pytest.approx(np.sum(np.abs(left)) / np.sum(e[:-1])), 4)
    assert control_error(log, ControlErrorForm("reference")) == (pytest.approx(np.mean(e)), 5)
    assert control_error(log, ControlErrorForm("vmax")) == (pytest.approx(np.mean(e) / 3.5), 5)
    assert control_error(log, ControlErrorForm("vmax", v_max=2.0))[0] == pytest.approx(
        np.mean(e) / 2.0
    )


def test_raw_reference_and_brake_exclusion():
    log = _form_log()
    v = log["v"]
    raw = 2.0 - v  # the planner asked for 2 m/s throughout
    ratio, n = control_error(log, ControlErrorForm("ratio-abs", reference="raw"))
    assert n == 4 and ratio == pytest.approx(np.mean((2.0 - v[1:]) / raw[:-1]))
    level, _ = control_error(log, ControlErrorForm("reference", reference="raw"))
    assert level == pytest.approx(np.mean(raw / 2.0))
    # The brake fired at frame 2: the pair (2, 3) goes, and frame 3's level with it.
    e = 1.0 - v
    ratio, n = control_error(log, ControlErrorForm("ratio-abs", brake="exclude"))
    kept = [0, 1, 3]
    assert n == 3
    assert ratio == pytest.approx(np.mean([(1.0 - v[t + 1]) / e[t] for t in kept]))
    level, n = control_error(log, ControlErrorForm("reference", brake="exclude"))
    assert n == 4 and level == pytest.approx(np.mean(e[[0, 1, 2, 4]]))


def test_reference_form_guards_a_standing_reference_and_bad_forms_are_refused():
    log = make_log(3, v=[0.0, 0.1, 0.0], v_ref=[0.0, 0.01, 1.0], speed_error=[0.0, -0.09, 1.0])
    assert control_error(log, ControlErrorForm("reference")) == (1.0, 1)
    with pytest.raises(ValueError, match="form must be one of ratio-abs"):
        ControlErrorForm("ratio")
    with pytest.raises(ValueError, match="e_min must be a finite speed"):
        ControlErrorForm(e_min=0.0)
    with pytest.raises(ValueError, match="no column 'steer_brake'"):
        bare = make_log(3)
        del bare.columns["steer_brake"]
        control_error(bare, ControlErrorForm(brake="exclude"))


def test_compute_metrics_takes_the_form(empty_paper):
    log = _form_log()
    today = compute_metrics(log, empty_paper, None)
    vmax = compute_metrics(log, empty_paper, None, control_error_form=ControlErrorForm("vmax"))
    assert today.control_error_paper == control_error(log)[0]
    assert vmax.control_error_paper == control_error(log, ControlErrorForm("vmax"))[0]
    assert vmax.control_error_frames == 5
    assert {k: v for k, v in today.to_dict().items() if not k.startswith("control_error")} == {
        k: v for k, v in vmax.to_dict().items() if not k.startswith("control_error")
    }
