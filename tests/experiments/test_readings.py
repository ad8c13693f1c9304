"""Readings of the paper's open decisions: parsing, application, and today's numbers unchanged."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.speed import SpeedController
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.readings import (
    OPTIONS,
    PRESETS,
    Reading,
    ReadingError,
    load_reading,
)
from gaavoid_cosim.world import load_scenario

# ----------------------------------------------------------------------------- the options


def test_every_option_has_its_default_among_the_plausible_values_and_parses_them() -> None:
    for name, opt in OPTIONS.items():
        assert opt.default in opt.plausible, name
        for value in opt.plausible:
            assert opt.parse(opt.text(value)) == value, (name, value)
        assert opt.decision.endswith("?"), name


def test_defaults_are_dropped_so_equal_readings_compare_equal() -> None:
    a = Reading((("drive_torque_max", 5.0), ("gain_basis", "per-wheel")))
    b = load_reading("gain_basis=per-wheel")
    assert a == b
    assert a.spec == "gain_basis=per-wheel"
    assert Reading().spec == "today" and Reading().is_default
    assert load_reading(None) == load_reading("today") == Reading()


def test_items_apply_left_to_right_and_files_nest(tmp_path: Path) -> None:
    base = tmp_path / "base.toml"
    base.write_text('[options]\ndrive_torque_max = "inf"\nbrake_gain = 2\n')
    mine = tmp_path / "mine.toml"
    mine.write_text('name = "mine"\nbase = "base.toml"\n[options]\nbrake_gain = 4.0\n')
    r = load_reading(f"{mine},vo_horizon=4")
    assert r["drive_torque_max"] == math.inf
    assert r["brake_gain"] == 4.0
    assert r["vo_horizon"] == 4.0
    assert load_reading(f"{mine},brake_gain=1")["brake_gain"] == 1.0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("drive_torq_max=10", "did you mean 'drive_torque_max'"),
        ("drive_torque_max=-1", "must be > 0"),
        ("drive_torque_max=lots", "is not a number"),
        ("brake_torque_max=inf", "must be finite"),
        ("gain_basis=per-axle", "is not one of total, per-wheel"),
        ("paper-calibrate", "unknown preset 'paper-calibrated'"[:22]),
        ("today,,gain_basis=total", "empty item"),
        ("missing.toml", "does not exist"),
    ],
)
def test_bad_readings_are_one_clear_error(text: str, needle: str) -> None:
    with pytest.raises(ReadingError, match=None) as err:
        load_reading(text)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_a_bad_reading_file_names_the_file_and_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[options]\nvo_horizont = 3\n")
    with pytest.raises(ReadingError, match=r"bad\.toml.*vo_horizont.*did you mean 'vo_horizon'"):
        load_reading(str(bad))
    bad.write_text("[option]\n")
    with pytest.raises(ReadingError, match=r"bad\.toml.*unknown key 'option'"):
        load_reading(str(bad))


def test_runconfig_refuses_a_bad_reading_at_construction() -> None:
    with pytest.raises(ValueError, match="unknown option 'nope'"):
        RunConfig(reading="nope=1")
    with pytest.raises(ValueError, match="non-empty text"):
        RunConfig(reading="")


def test_every_preset_is_a_valid_reading() -> None:
    for name in PRESETS:
        assert load_reading(name) == Reading(tuple(PRESETS[name].items()))


# ----------------------------------------------------------------------------- application


def test_today_changes_nothing_in_the_stack_or_the_scenario() -> None:
    for planner in ("paper", "rollout", "straight"):
        for pid in ("fixed", "adaptive", "projected"):
            plain = RunConfig(planner=planner, pid=pid, period=15)
            today = replace(plain, reading="today")
            assert today.stack_config() == plain.stack_config()
    assert RunConfig(reading="today").scenario_object() == load_scenario("paper")
    assert RunConfig(reading="today").plant_map_path() is None


def test_gain_units_rescale_gains_bounds_and_rates() -> None:
    base = RunConfig().stack_config().speed
    wheel = RunConfig(reading="gain_basis=per-wheel").stack_config().speed
    assert (wheel.kp, wheel.ki, wheel.kd) == (80.0, 3.2, 32.0)
    assert wheel.kp_bounds == (8.0, 160.0) and wheel.kd_bounds == (0.0, 64.0)
    assert wheel.learning_rates == tuple(16 * x for x in base.learning_rates)
    h = base.sample_time
    frame = RunConfig(reading="pid_time=frame,learning_rate_scale=0.1").stack_config().speed
    assert frame.kp == base.kp
    assert frame.ki == pytest.approx(base.ki / h) and frame.kd == pytest.approx(base.kd * h)
    assert frame.derivative_time_constant == 0.0
    assert frame.learning_rates == pytest.approx(
        (
            0.1 * base.learning_rates[0],
            0.1 * base.learning_rates[1] / h**2,
            0.1 * base.learning_rates[2] * h**2,
        )
    )


def test_per_frame_pid_is_the_frame_update_game_code_writes() -> None:
    """Per frame: u = Kp e + Ki sum(e) + Kd (e_k - e_k-1), Table-4 numbers, nothing divided by h."""
    cfg = RunConfig(reading="pid_time=frame,drive_torque_max=inf,brake_torque_max=40", pid="fixed")
    speed = replace(cfg.stack_config().speed, brake_torque_max=math.inf)
    ctl = SpeedController(speed)
    rng = np.random.default_rng(3)
    errors = rng.normal(0.0, 0.4, size=40)
    total, previous = 0.0, 0.0
    for e in errors:
        command = ctl.step(0.0, 2.0, 2.0 - e)
        total += e
        expected = 20.0 * e + 0.8 * total + 8.0 * (e - previous)
        previous = e
        assert command.u_total == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_limits_brake_and_planner_options_reach_their_fields() -> None:
    s = RunConfig(
        reading="drive_torque_max=inf,brake_torque_max=40,brake_gain=4,anti_windup=none,"
        "vo_robot_radius=0.4,vo_horizon=1,ga_size=60x16"
    ).stack_config()
    assert s.speed.drive_torque_max == math.inf and s.speed.brake_torque_max == 40.0
    assert s.steering.brake_gain == 4.0 and s.steering.brake_torque_max == 40.0
    assert s.speed.anti_windup == "none"
    assert s.planner.robot_radius == 0.4 and s.planner.vo_horizon == 1.0
    assert (s.planner.population, s.planner.generations) == (60, 16)


def test_brake_rule_options_reach_the_steering_config() -> None:
    s = RunConfig(reading="brake_trigger=reference_turn,creep_speed=inf").stack_config()
    assert s.steering.brake_trigger == "reference_turn" and s.steering.creep_speed == math.inf
    today = RunConfig().stack_config().steering
    assert today.brake_trigger == "course_error" and today.creep_speed is None  # by kinematics
    assert load_reading("creep_speed=0").is_default
    with pytest.raises(ReadingError, match="creep_speed: must be >= 0"):
        load_reading("creep_speed=-1")


def test_ga_size_leaves_other_modes_and_explicit_sizes_alone() -> None:
    rollout = RunConfig(planner="rollout", reading="ga_size=60x16").stack_config()
    assert rollout.planner == RunConfig(planner="rollout").stack_config().planner
    explicit = RunConfig(population=12, reading="ga_size=60x16").stack_config()
    assert (explicit.planner.population, explicit.planner.generations) == (12, 16)


def test_readings_of_s_reach_the_paper_planner_only() -> None:
    s = RunConfig(reading="repulsion_obstacles=all,safety_zero=one,safety_speed=speed")
    planner = s.stack_config().planner
    assert planner.repulsion_range == math.inf and planner.repulsion_measure == "surface"
    assert (planner.safety_zero, planner.safety_speed) == ("one", "speed")
    within = RunConfig(reading="perception_measure=centre,repulsion_obstacles=6").stack_config()
    assert within.planner.repulsion_range == 6.0
    assert within.planner.repulsion_measure == "centre"  # measured like the perception
    assert RunConfig().stack_config().planner.repulsion_range is None
    rollout = RunConfig(planner="rollout", reading="repulsion_obstacles=all,safety_speed=speed")
    assert rollout.stack_config().planner == RunConfig(planner="rollout").stack_config().planner


def test_repulsion_obstacles_takes_numbers_as_text_and_refuses_other_distances(
    tmp_path: Path,
) -> None:
    path = tmp_path / "r.toml"
    path.write_text("[options]\nrepulsion_obstacles = 6\n")
    assert load_reading(str(path))["repulsion_obstacles"] == "6"
    assert load_reading("repulsion_obstacles=perceived").is_default
    with pytest.raises(ReadingError, match="repulsion_obstacles: '7' is not one of"):
        load_reading("repulsion_obstacles=7")
    with pytest.raises(ReadingError, match="safety_zero: 'half' is not one of"):
        load_reading("safety_zero=half")


def test_scenario_options_change_perception_speeds_and_spawn() -> None:
    sc = RunConfig(
        reading="perception_range=2,perception_measure=centre,obstacle_speeds=large-slow,"
        "spawn_clearance=3"
    ).scenario_object()
    assert sc.perception.range == 2.0 and sc.perception.measure == "centre"
    speeds = {g.name: g.speeds for g in sc.obstacles}
    assert speeds == {"large": (1.0,), "small": (2.0,)}
    assert sc.spawn.clearance == 3.0
    fast = RunConfig(reading="obstacle_speeds=large-fast").scenario_object()
    assert {g.name: g.speeds for g in fast.obstacles} == {"large": (2.0,), "small": (1.0,)}


def test_obstacle_speeds_needs_the_paper_groups(tmp_path: Path) -> None:
    text = (Path(__file__).parents[2] / "gaavoid_cosim/world/scenarios/paper.toml").read_text()
    other = tmp_path / "other.toml"
    other.write_text(text.replace('name = "large"', 'name = "big"'))
    with pytest.raises(ReadingError, match="no obstacle groups named 'large' and 'small'"):
        RunConfig(scenario=str(other), reading="obstacle_speeds=large-slow").scenario_object()


def test_plant_options_write_one_mapping_per_content(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("GAAVOID_CACHE", str(tmp_path))
    path = Path(RunConfig(reading="drag=20").plant_map_path())
    assert path.parent == tmp_path / "readings"
    assert "b_v = 20.0" in path.read_text() and "version = 2" in path.read_text()
    assert Path(RunConfig(reading="drag=20").plant_map_path()) == path
    assert Path(RunConfig(reading="drag=8").plant_map_path()) != path
    with pytest.raises(ReadingError, match="already names the mapping"):
        RunConfig(reading="drag=20", plant_map="mine.map.toml").plant_map_path()


# ----------------------------------------------------------------------------- runs


def test_same_seed_same_log_under_the_default_reading(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.runner import run

    plain = run(RunConfig(seed=4, plant=reference_fmu, duration=3.0))
    today = run(RunConfig(seed=4, plant=reference_fmu, duration=3.0, reading="today"))
    assert set(plain.log.columns) == set(today.log.columns)
    for name, column in plain.log.columns.items():
        if name != "planner_time":  # wall time of each decision, not a result
            np.testing.assert_array_equal(column, today.log.columns[name], err_msg=name)


def test_a_reading_changes_the_run(reference_fmu: Path, tmp_path, monkeypatch) -> None:
    from gaavoid_cosim.experiments.runner import run

    monkeypatch.setenv("GAAVOID_CACHE", str(tmp_path))
    plain = run(RunConfig(seed=4, plant=reference_fmu, duration=2.0))
    fast = run(RunConfig(seed=4, plant=reference_fmu, duration=2.0, reading="drive_torque_max=inf"))
    drag = run(RunConfig(seed=4, plant=reference_fmu, duration=2.0, reading="drag=20"))
    assert np.max(fast.log["tau_drive"]) > 5.0 >= np.max(plain.log["tau_drive"]) - 1e-12
    assert not np.array_equal(drag.log["v"], plain.log["v"])
    assert fast.config is not None and fast.config.reading == "drive_torque_max=inf"


def test_the_controller_readings_change_the_run(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.runner import run

    def log(reading: str | None):
        cfg = RunConfig(seed=4, weights=(0.625, 0.225, 0.15), plant=reference_fmu, duration=3.0)
        return run(replace(cfg, reading=reading)).log

    plain = log(None)
    never = log("creep_speed=inf")  # the drive is no longer cut while the brake fires
    fired = plain["steer_brake"] > 0.5
    assert fired.any()
    assert np.all(plain["tau_drive"][fired] == 0.0)
    assert np.any(never["tau_drive"][never["steer_brake"] > 0.5] > 0.0)
    for reading in (
        "repulsion_obstacles=all",
        "safety_speed=speed",
        "brake_trigger=reference_turn",
    ):
        other = log(reading)
        assert not all(
            np.array_equal(other[c], plain[c]) for c in ("v_plan_x", "v_plan_y", "steer_brake")
        ), reading
    one = log("safety_zero=one")  # the GA ranks: a constant S decides alike
    for name in ("v_plan_x", "v_plan_y", "x", "y"):
        np.testing.assert_array_equal(one[name], plain[name], err_msg=name)


def test_a_sweep_grid_can_vary_the_reading() -> None:
    from gaavoid_cosim.experiments.sweep import CONFIG_COLUMNS, SweepSpec

    spec = SweepSpec.from_dict(
        {"grid": {"reading": ["today", "drive_torque_max=inf"], "seed": [0, 1]}}
    )
    configs = spec.configs()
    assert [c.reading for c in configs] == ["today", "today", "drive_torque_max=inf"] * 1 + [
        "drive_torque_max=inf"
    ]
    assert "reading" in CONFIG_COLUMNS
    with pytest.raises(ValueError, match="unknown option"):
        SweepSpec.from_dict({"grid": {"reading": ["drive=3"], "seed": [0]}})


# ----------------------------------------------------------------------------- command line


def test_cli_refuses_a_bad_reading_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from gaavoid_cosim.cli.main import main

    assert main(["run", "--reading", "drive_torque=3", "--duration", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("gaavoid: error:") and "unknown option 'drive_torque'" in err
    assert len(err.splitlines()) == 1
    assert main(["sweep", "table5", "--reading", "gain_basis=per-axle", "--jobs", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert "gain_basis" in err and len(err.splitlines()) == 1


def test_cli_sweep_reading_replaces_the_grids(tmp_path: Path, reference_fmu: Path) -> None:
    from gaavoid_cosim.cli.main import main
    from gaavoid_cosim.experiments.sweep import read_results

    out = tmp_path / "t5"
    code = main(
        [
            "sweep",
            "table5-calibrated",
            "--seeds",
            "1",
            "--duration",
            "1",
            "--jobs",
            "1",
            "--plant",
            str(reference_fmu),
            "--reading",
            "today,brake_gain=2",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    rows = read_results(out).rows
    assert [r["reading"] for r in rows] == ["today,brake_gain=2"] * 2


# ----------------------------------------------------------------------------- part 2-3 options


def test_metric_options_choose_the_form_of_eq10_and_leave_the_run_alone() -> None:
    from gaavoid_cosim.experiments.metrics import ControlErrorForm
    from gaavoid_cosim.experiments.readings import METRIC_OPTIONS

    assert METRIC_OPTIONS == ("control_error", "control_error_reference", "control_error_brake")
    assert Reading().control_error_form() == ControlErrorForm()
    r = load_reading("paper-calibrated,control_error=reference,control_error_brake=exclude")
    assert r.control_error_form() == ControlErrorForm("reference", brake="exclude")
    assert r.run_options() == load_reading("paper-calibrated")
    assert r.metric_options().spec == "control_error=reference,control_error_brake=exclude"
    stack = RunConfig(period=10).stack_config()
    assert (
        load_reading("control_error=vmax,control_error_reference=raw").apply_stack(stack) == stack
    )
    with pytest.raises(ReadingError, match="is not one of ratio-abs, ratio-signed"):
        load_reading("control_error=ratio")


def test_the_wheel_radius_is_continuous_within_its_physical_range() -> None:
    assert load_reading("wheel_radius=0.08")["wheel_radius"] == 0.08
    assert load_reading("wheel_radius=0.03").plant_parameters() == {"r_w": 0.03}
    with pytest.raises(
        ReadingError, match=r"must be <= 0.2 m \(its physical range is 0.03-0.2 m\)"
    ):
        load_reading("wheel_radius=0.25")
    with pytest.raises(ReadingError, match="must be >= 0.03 m"):
        load_reading("wheel_radius=0.01")


def test_the_reference_profile_reaches_the_filter() -> None:
    stack = RunConfig(period=10).stack_config()
    changed = load_reading("reference_profile=exponential").apply_stack(stack)
    assert changed.reference.profile == "exponential" and changed.reference.period == 10
    assert stack.reference.profile == "linear"
    assert replace(changed, reference=stack.reference) == stack
