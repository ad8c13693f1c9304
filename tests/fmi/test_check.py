"""``gaavoid check-fmu``: the report, the table, the probe, the command line.

The broken plants are in ``tests/fmi/test_bad_fmus.py``; here the good ones pass and the
pieces of the check are exercised one by one.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import fmpy
import pytest

from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.check import check_fmu, format_report, probe_plant
from gaavoid_cosim.reports.plants import FOREIGN_DIR


def main(argv: list[str]) -> int:
    """``gaavoid check-fmu ARGV``; its exit code."""
    return gaavoid(["check-fmu", *argv])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["reference", "bicycle", "tyre", "cs2_robot", "cs3_rover"])
def test_every_catalogue_plant_passes(plants, name: str, capsys) -> None:
    code = main([str(plants[name].path)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert text.rstrip().endswith("OK: the FMU satisfies plant contract v1")
    assert "problem:" not in text
    rows = [
        ln.split() for ln in text.splitlines() if ln.startswith(("input ", "output ", "start "))
    ]
    assert {r[1] for r in rows if r[0] == "output"} == set(contract.OUTPUTS)
    assert "v after straight part" in text and "speed sensitivity" in text


def test_header_and_table_of_a_mapped_plant(plants) -> None:
    report = check_fmu(plants["cs3_rover"].path, isolate=False)
    assert report.ok, report.problems
    h = report.header
    assert h["FMI version"] == "3.0" and h["interfaces"] == "CS" and h["uses"] == "CS"
    assert h["binary"].startswith(f"binaries/{fmpy.platform_tuple}/Cs3Rover.")
    assert h["binary"].endswith(" (present)")
    assert h["capabilities"] == "FMU state get/set"
    assert h["mapping"].endswith("cs3_rover.map.toml (version 1)")
    status = {(r.role, r.name): r.status for r in report.rows}
    assert status[("input", "tau_fl+tau_fr+tau_rl+tau_rr")] == "fan-in"
    assert status[("output", "v")] == "mapped" and status[("start", "course0")] == "mapped"
    assert status[("parameter", "motor_lag")] == "set"
    conv = {r.name: r.conversion for r in report.rows}
    assert conv["v"] == "x 0.277778" and conv["psi"] == "x -0.0174533 + 1.5708"
    # the probe measured a plausible robot
    p = report.probe
    assert p["v_after_straight"] > 0.1 and p["course_mismatch_deg"] < 1.0
    assert p["course_change_deg"] == pytest.approx(math.degrees(0.3), abs=1.0)
    assert p["sensitivity_source"] == "finite difference (FMU state)"


def test_isolated_and_in_process_probes_agree(plants) -> None:
    a = check_fmu(plants["bicycle"].path, isolate=True)
    b = check_fmu(plants["bicycle"].path, isolate=False)
    assert a.ok and b.ok
    for key in ("v_after_straight", "course_change_deg", "sensitivity"):
        assert a.probe[key] == pytest.approx(b.probe[key], rel=1e-12)
    assert a.rows == b.rows


def test_without_its_mapping_the_rover_fails_on_every_name(plants, tmp_path, capsys) -> None:
    bare = tmp_path / "rover.fmu"
    shutil.copy(plants["cs3_rover"].path, bare)
    code = main([str(bare)])
    text = capsys.readouterr().out
    assert code == 1
    problems = [ln for ln in text.splitlines() if ln.startswith("problem: ")]
    assert len(problems) == len(contract.INPUTS) + len(contract.OUTPUTS)
    # every problem line says what to change, and which FMU variables are candidates
    (fl,) = [p for p in problems if p.startswith("problem: tau_fl: missing (contract input")]
    assert 'map it in a mapping file: tau_fl = "<FMU variable>" under [inputs]' in fl
    assert "drive_torque, brake_torque, steer_cmd" in fl and "--draft-map" in fl
    (course,) = [p for p in problems if p.startswith("problem: course: missing")]
    assert "east, north, heading, speed, track, steer" in course
    assert text.rstrip().endswith(f"FAIL: {len(problems)} problems")
    assert "probe (" not in text  # reading failed: nothing was run
    # the same FMU with --map passes
    assert main([str(bare), "--map", str(FOREIGN_DIR / "cs3_rover.map.toml")]) == 0


def test_warnings_do_not_fail_the_check(plants, tmp_path) -> None:
    text = (FOREIGN_DIR / "cs3_rover.map.toml").read_text()
    text = text.replace('tau_brake = "brake_torque"', "tau_brake = { ignore = true }")
    mapping = tmp_path / "nobrake.toml"
    mapping.write_text(text)
    report = check_fmu(plants["cs3_rover"].path, mapping, isolate=False)
    assert report.ok
    assert any(w.startswith("tau_brake: ignored by the mapping") for w in report.warnings)
    assert any("FMU input brake_torque is fed by no contract input" in w for w in report.warnings)
    out = format_report(report)
    assert "warning: tau_brake: ignored" in out and out.endswith("plant contract v1")


def test_probe_reports_start_pose_and_signs(plants) -> None:
    result = probe_plant(plants["reference"].path, frames=15)
    assert result["problems"] == []
    assert result["facts"]["distance"] > 0.0
    assert result["facts"]["sensitivity_source"] == "directional derivatives"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frames": 0}, "frames must be"),
        ({"kind": "both"}, "kind must be"),
        ({"timeout": 0}, "timeout"),
    ],
)
def test_bad_arguments(tmp_path: Path, kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        check_fmu(tmp_path / "x.fmu", **kwargs)


def test_missing_file_is_one_problem(tmp_path: Path, capsys) -> None:
    assert main([str(tmp_path / "absent.fmu")]) == 1
    out = capsys.readouterr().out
    assert f"problem: {tmp_path / 'absent.fmu'}: no such FMU file" in out


# ------------------------------------------------------------------ mapping version 2


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = (FOREIGN_DIR / "rate_car.map.toml").read_text()
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new))
    return path


def test_rate_car_passes_and_its_turn_is_measured(rate_car) -> None:
    report = check_fmu(rate_car, isolate=False)
    assert report.ok, report.problems
    h = report.header
    assert h["mapping"].endswith("rate_car.map.toml (version 2)")
    assert h["kinematics"].startswith("front_steer, L 0.6 m, l_r 0.3 m")
    assert h["adapter"].startswith("steering servo in the co-simulation")
    status = {(r.role, r.name): r.status for r in report.rows}
    assert status[("output", "course")] == "derived"
    assert status[("start", "x0")] == status[("start", "course0")] == "transform"
    p = report.probe
    assert p["kinematics_guess"] == "front_steer"
    assert p["lever"] == pytest.approx(0.5, abs=0.02)
    assert p["wheelbase"] == pytest.approx(0.6, rel=1e-3)
    assert p["speed_ratio"] == pytest.approx(1.0, abs=0.01)
    assert p["steering_return"] > 0.95
    assert not report.warnings


def test_a_rate_input_mapped_as_an_angle_is_caught(rate_car, tmp_path) -> None:
    mapping = _variant(
        tmp_path,
        'delta_cmd = { variable = "steer_rate", command = "rate" }',
        'delta_cmd = "steer_rate"',
    )
    report = check_fmu(rate_car, mapping, isolate=False)
    (problem,) = report.problems
    assert "the steering angle stayed at 0.15 rad (it came back 0 % of the way)" in problem
    assert (
        'delta_cmd seems to drive a steering rate, not an angle: write command = "rate"' in problem
    )


def test_a_speed_in_km_h_mapped_as_m_s_is_caught(rate_car, tmp_path) -> None:
    mapping = _variant(tmp_path, 'v = { variable = "speed_kph", unit = "km/h" }', 'v = "speed_kph"')
    (problem,) = check_fmu(rate_car, mapping, isolate=False).problems
    assert "(ratio 0.278, close to 0.278: v in km/h?)" in problem
    assert "give the right unit / scale in the mapping" in problem


def test_a_declared_class_the_probe_contradicts_is_a_warning(rate_car, tmp_path) -> None:
    mapping = _variant(
        tmp_path,
        'kinematics = "front_steer"\nwheelbase = 0.6                 # m, the FMU\'s parameter '
        "wheelbase\nrear_axle = 0.3",
        'kinematics = "all_wheel_steer"\n# rear_axle = 0.3',
    )
    report = check_fmu(rate_car, mapping, isolate=False)
    assert report.ok
    assert any(
        "declares kinematics = 'all_wheel_steer', the probe measured 'front_steer'" in w
        for w in report.warnings
    )


def test_a_wrong_rear_axle_is_a_problem(rate_car, tmp_path) -> None:
    """x, y are the centre 0.3 m ahead of the rear axle; a declared 0.6 m is caught."""
    mapping = _variant(tmp_path, "rear_axle = 0.3", "rear_axle = 0.6")
    report = check_fmu(rate_car, mapping, isolate=False)
    (line,) = [p for p in report.problems if "rear_axle = 0.6 m ahead of the rear axle" in p]
    assert "(rear_axle / wheelbase 1 declared, 0.5 measured)" in line
    assert "write rear_axle = 0.3 in [plant]" in line
    assert report.probe["ahead_of_rear_axle"] == pytest.approx(0.3, abs=1e-3)


def test_draft_map_for_the_rate_car(rate_car, tmp_path, capsys) -> None:
    """No sidecar: the draft is guessed from the names and descriptions, then probed."""
    from gaavoid_cosim.fmi.mapping import load_mapping

    bare = tmp_path / "car.fmu"
    shutil.copy(rate_car, bare)
    draft = tmp_path / "out" / "car.map.toml"
    report = check_fmu(bare, draft_map=draft, isolate=False)
    # the one guess the probe cannot confirm is the brake's scale: a problem saying what to check
    (brake,) = report.problems
    assert brake.startswith("draft: tau_brake -> brake, scale = 0.25") and "check whether" in brake
    assert report.header["draft written"] == str(draft)
    text = draft.read_text()
    assert "#   steer_rate         input" in text  # every FMU variable listed
    m = load_mapping(draft)
    assert m.version == 2 and m.rate_steering and m.start_strategy == "transform"
    k = m.kinematics
    assert k is not None and (k.kind, k.wheelbase, k.rear_axle) == ("front_steer", 0.6, 0.3)
    assert (k.steer_max, k.steer_rate_max) == (0.6, 1.2)
    assert m.derived["course"].text == "yaw + atan(lr / wheelbase * tan(steer))"
    assert m.outputs["v"].conversion.scale == pytest.approx(1 / 3.6)
    assert m.inputs["tau_brake"].conversion.scale == 0.25
    assert m.fan_in[0].variable == "throttle"
    # the command line does the same, and the draft it writes passes as --map
    again = tmp_path / "cli.toml"
    assert main([str(bare), "--draft-map", str(again), "--in-process"]) == 1
    out = capsys.readouterr().out
    assert f"draft written  {again}" in out and "problem: draft: tau_brake -> brake" in out
    assert main([str(bare), "--map", str(again), "--in-process"]) == 0


def test_draft_map_for_the_reference_plant(plants, tmp_path) -> None:
    from gaavoid_cosim.fmi.mapping import load_mapping

    bare = tmp_path / "robot.fmu"
    shutil.copy(plants["reference"].path, bare)
    report = check_fmu(bare, draft_map=tmp_path / "robot.toml", isolate=False)
    assert report.ok, report.problems
    m = load_mapping(tmp_path / "robot.toml")
    assert all(t.variable == name for name, t in m.outputs.items())
    assert m.start["course0"].variable == "delta0"
    assert m.kinematics is not None and m.kinematics.kind == "all_wheel_steer"


def test_draft_map_of_a_bicycle_measures_the_layout(plants, tmp_path) -> None:
    """The bicycle declares L and l_r: the draft takes them, the probe agrees."""
    from gaavoid_cosim.fmi.mapping import load_mapping

    bare = tmp_path / "bike.fmu"
    shutil.copy(plants["bicycle"].path, bare)
    report = check_fmu(bare, draft_map=tmp_path / "bike.toml", isolate=False)
    assert report.ok, report.problems
    k = load_mapping(tmp_path / "bike.toml").kinematics
    assert k is not None and k.kind == "front_steer"
    assert report.probe["lever"] == pytest.approx(k.lever, abs=0.03)


def test_draft_and_map_are_exclusive(tmp_path) -> None:
    with pytest.raises(ValueError, match="give a mapping or draft_map, not both"):
        check_fmu(tmp_path / "x.fmu", tmp_path / "m.toml", draft_map=tmp_path / "d.toml")


def _slow_python(tmp_path: Path, delay: str, starts: bool = True) -> Path:
    """An interpreter that waits ``delay`` s before it starts (a busy machine), or never does."""
    import sys

    script = tmp_path / "slow-python"
    then = f'exec "{sys.executable}" "$@"' if starts else ""
    wait = f"sleep {delay}" if starts else f"exec sleep {delay}"
    script.write_text(f"#!/bin/sh\n{wait}\n{then}\n")
    script.chmod(0o755)
    return script


def test_the_probe_time_limit_starts_when_the_fmu_loads(plants, tmp_path, monkeypatch) -> None:
    # 3 s of interpreter start against a 2 s limit: the FMU's own probe takes well under 2 s
    monkeypatch.setattr("sys.executable", str(_slow_python(tmp_path, "3")))
    report = check_fmu(plants["bicycle"].path, isolate=True, timeout=2.0)
    assert report.ok, report.problems


def test_a_probe_process_that_never_starts_is_not_called_a_hanging_fmu(
    plants, tmp_path, monkeypatch
) -> None:
    from gaavoid_cosim.fmi import check

    monkeypatch.setattr("sys.executable", str(_slow_python(tmp_path, "30", starts=False)))
    monkeypatch.setattr(check, "PROBE_START_GUARD", 1.0)
    (problem,) = check_fmu(plants["bicycle"].path, isolate=True, timeout=60.0).problems
    assert "did not reach the FMU within 1 s of starting" in problem
    assert "not the FMU" in problem
