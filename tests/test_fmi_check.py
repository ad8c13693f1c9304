"""``gaavoid check-fmu``: the report, the table, the probe, the command line.

The broken plants are in ``tests/test_fmi_bad_fmus.py``; here the good ones pass and the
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
from gaavoid_cosim.reports.plants import FOREIGN_DIR, PlantEntry, prepare_plants


def main(argv: list[str]) -> int:
    """``gaavoid check-fmu ARGV``; its exit code."""
    return gaavoid(["check-fmu", *argv])


@pytest.fixture(scope="session")
def plants(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PlantEntry]:
    """Every plant of the catalogue, built once per session (shared work directory)."""
    return {e.name: e for e in prepare_plants(tmp_path_factory.getbasetemp() / "plants")}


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
    assert h["mapping"].endswith("cs3_rover.map.toml")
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
    assert "problem: tau_fl: missing (contract input, unit N.m)" in problems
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
