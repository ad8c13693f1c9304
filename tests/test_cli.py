"""End-to-end runs of the ``gaavoid`` command line with small settings."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gaavoid_cosim.cli import main


def _gaavoid(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_build_fmu_then_open_loop_twenty_seconds(tmp_path: Path) -> None:
    built = _gaavoid("build-fmu", "--out", str(tmp_path / "fmu"))
    assert built.returncode == 0, built.stderr
    fmu = Path(built.stdout.strip())
    assert fmu.name == "reference.fmu" and fmu.stat().st_size > 0
    mtime = fmu.stat().st_mtime_ns
    again = _gaavoid("build-fmu", "--out", str(tmp_path / "fmu"))
    assert again.returncode == 0 and fmu.stat().st_mtime_ns == mtime  # up to date: skipped

    out = tmp_path / "sim"
    sim = _gaavoid("simulate", "--plant", str(fmu), "--duration", "20", "--out", str(out))
    assert sim.returncode == 0, sim.stderr
    assert "600" in sim.stdout
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) == 601  # header + 600 frames


def test_run_writes_every_output(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    out = tmp_path / "run"
    code = main(
        ["run", "--plant", str(reference_fmu), "--duration", "3", "--seed", "2"]
        + ["--period", "5", "--weights", "0.225,0.625,0.15", "--out", str(out), "--animate"]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "fixed PID" in printed and "adaptive PID" in printed
    for name in (
        "log_fixed_pid.csv",
        "log_adaptive_pid.csv",
        "metrics_fixed_pid.json",
        "metrics_adaptive_pid.json",
        "trajectory_fixed_pid.png",
        "trajectory_adaptive_pid.png",
        "speed_tracking.png",
        "run_fixed_pid.gif",
        "run_adaptive_pid.gif",
    ):
        assert (out / name).stat().st_size > 500, name
    metrics = json.loads((out / "metrics_adaptive_pid.json").read_text())
    assert metrics["config"]["period"] == 5
    assert metrics["config"]["weights"] == [0.225, 0.625, 0.15]
    assert metrics["success"] is False  # 3 s is too short to cross 18 m
    assert metrics["frames"] == 90


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--weights", "0.5,0.5,0.5", "--duration", "1"], "weights"),
        (["run", "--period", "0", "--duration", "1"], "period"),
        (["run", "--plant", "/nonexistent/plant.fmu"], "does not exist"),
        (["run", "--scenario", "no-such-scenario", "--duration", "1"], "no-such-scenario"),
        (["simulate", "--torque", "nan", "--duration", "1"], "torque"),
    ],
)
def test_bad_input_is_one_clear_line(
    args: list[str], message: str, reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    if "--plant" not in args:
        args = [*args, "--plant", str(reference_fmu)]
    code = main([*args, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and err[0].startswith("gaavoid: error:"), err
    assert message in err[0]


def test_corrupt_fmu_exit_code_from_console(tmp_path: Path) -> None:
    bad = tmp_path / "corrupt.fmu"
    bad.write_bytes(b"PK\x03\x04 truncated")
    proc = _gaavoid("simulate", "--plant", str(bad), "--duration", "1", "--out", str(tmp_path))
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("gaavoid: error:")
    assert "Traceback" not in proc.stderr


def test_broken_scenario_file(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    from importlib.resources import files

    paper = files("gaavoid_cosim").joinpath("world/scenarios/paper.toml").read_text()
    assert "width = 10.0" in paper
    scenario = tmp_path / "broken.toml"
    scenario.write_text(paper.replace("width = 10.0", "width = -1.0"))
    code = main(["run", "--scenario", str(scenario), "--plant", str(reference_fmu)])
    err = capsys.readouterr().err
    assert code == 1 and "plane.width" in err


def test_bench_stepping_prints_ratios(reference_fmu: Path, capsys) -> None:
    assert main(["bench", "stepping", "--plant", str(reference_fmu), "--frames", "30"]) == 0
    out = capsys.readouterr().out
    assert "x raw call" in out and "fmpy stepping" in out and "direct CasADi" in out
