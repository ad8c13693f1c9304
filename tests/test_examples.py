"""Every script in examples/ runs to completion and prints what it measured."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest

import gaavoid_cosim as gc

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TESTED = {
    "run_scenario.py",
    "own_planner.py",
    "drive_the_loop.py",
    "small_sweep.py",
    "gym_random_policy.py",
}
DURATION = 2.0  # simulated s: 60 frames at 30 Hz
FRAMES = 60


def _run(name: str, *args: str | Path) -> str:
    """Run ``examples/name`` with a short duration; its stdout (it must exit 0)."""
    cmd = [sys.executable, str(EXAMPLES / name), "--duration", str(DURATION), *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=EXAMPLES.parent)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def test_every_example_is_tested() -> None:
    assert {p.name for p in EXAMPLES.glob("*.py")} == TESTED
    readme = (EXAMPLES / "README.md").read_text()
    for name in TESTED:
        assert f"`{name}`" in readme


def test_every_example_documents_itself() -> None:
    import ast

    for name in TESTED:
        tree = ast.parse((EXAMPLES / name).read_text())
        assert ast.get_docstring(tree), name
        guards = [n for n in tree.body if isinstance(n, ast.If) and "__main__" in ast.unparse(n)]
        assert guards, f"{name} has no __main__ guard"


@pytest.mark.slow
def test_run_scenario_prints_the_run_metrics(reference_fmu: Path, tmp_path: Path) -> None:
    out = _run("run_scenario.py", "--seed", "1", "--plant", reference_fmu, "--save", tmp_path)
    printed = dict(re.findall(r"^\s*(\w+): (\S+)", out, flags=re.MULTILINE))
    expected = gc.run(gc.RunConfig(seed=1, duration=DURATION, plant=reference_fmu)).metrics()
    assert set(expected.to_dict()) <= set(printed)
    assert printed["frames"] == str(FRAMES) == str(expected.frames)
    assert printed["collisions"] == str(expected.collisions)
    assert printed["success"] == str(expected.success)
    assert float(printed["min_clearance"]) == pytest.approx(expected.min_clearance, rel=1e-3)
    assert float(printed["path_length"]) == pytest.approx(expected.path_length, rel=1e-3)
    for kind in ("log", "metrics", "trajectory"):
        assert re.search(rf"^wrote {kind}: ", out, flags=re.MULTILINE), kind
    assert (tmp_path / "log_adaptive_pid.csv").is_file()
    assert (tmp_path / "metrics_adaptive_pid.json").is_file()


@pytest.mark.slow
def test_own_planner_runs_as_instance_and_by_name(reference_fmu: Path) -> None:
    out = _run("own_planner.py", "--seed", "2", "--plant", reference_fmu)
    lines = {m[0]: m[1] for m in re.findall(r"^\s*(instance|registered): (.*)$", out, re.M)}
    assert set(lines) == {"instance", "registered"}
    assert lines["instance"] == lines["registered"]
    assert f"{FRAMES} frames" in lines["instance"]
    assert "same planner, same seed, same run: True" in out


@pytest.mark.slow
def test_drive_the_loop_steps_to_the_limit(reference_fmu: Path) -> None:
    out = _run("drive_the_loop.py", "--seed", "3", "--plant", reference_fmu, "--hand-over", "1")
    rows = re.findall(r"^\s+(\d+\.\d\d)\s+(-?\d+\.\d\d)\s+(-?\d+\.\d\d)", out, flags=re.MULTILINE)
    assert [t for t, _, _ in rows] == ["0.00", "1.00"]
    assert rows[0][1:] == ("5.00", "1.00")  # the paper scenario's start, m
    assert float(rows[1][2]) > 1.0  # it drove up the plane
    assert "ended at t = 2.00 s: time limit" in out
    assert f"{FRAMES} frames" in out


@pytest.mark.slow
def test_small_sweep_prints_the_table(reference_fmu: Path, tmp_path: Path) -> None:
    out = _run("small_sweep.py", "--plant", reference_fmu, "--out", tmp_path / "sweep")
    rows = re.findall(r"^\s*(fixed|adaptive)\s+(\d+)\s+(\w+)\s+(True|False)", out, flags=re.M)
    assert [(pid, seed) for pid, seed, _, _ in rows] == [
        ("fixed", "0"),
        ("fixed", "1"),
        ("adaptive", "0"),
        ("adaptive", "1"),
    ]
    assert all(status == "ok" for _, _, status, _ in rows)
    with open(tmp_path / "sweep" / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert sorted((r["pid"], r["seed"]) for r in table) == sorted(
        (pid, seed) for pid, seed, _, _ in rows
    )
    assert {r["frames"] for r in table} == {str(FRAMES)}


@pytest.mark.slow
def test_gym_random_policy_runs_an_episode(reference_fmu: Path) -> None:
    out = _run("gym_random_policy.py", "--seed", "4", "--plant", reference_fmu)
    assert "observation: 49 entries" in out
    assert f"steps: {FRAMES}, t = 2.00 s, ended: truncated at the time limit" in out
    m = re.search(
        r"return: (\S+) \(progress (\S+), contact (\S+), goal (\S+)\)", out, flags=re.MULTILINE
    )
    assert m is not None
    total, *terms = (float(x) for x in m.groups())
    assert total == pytest.approx(sum(terms), abs=1e-3)
