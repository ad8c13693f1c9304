"""The plant in a child process: same numbers; a crash or a hang ends a call, not the caller."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from support import hostile
from support.processes import alive

from gaavoid_cosim.bench.stepping import input_profile
from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.isolated import (
    IsolatedPlant,
    PlantCrashError,
    PlantTimeoutError,
    RunTimeLimitError,
)
from gaavoid_cosim.fmi.plant import EXTRACT_PREFIX, Plant, PlantError, PlantLoadError

H = 1.0 / 30.0
START = (5.0, 1.0, math.pi / 2)
DRIVE = {"tau_fl": 0.5, "tau_fr": 0.5, "tau_rl": 0.5, "tau_rr": 0.5, "delta_cmd": math.pi / 2}


@pytest.fixture(scope="module")
def chaos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return hostile.build_chaos(tmp_path_factory.mktemp("chaos"))


def _chaos(chaos: dict[str, Path], tmp_path: Path, fault: str, **kw) -> IsolatedPlant:
    timeout = kw.pop("timeout", 2.0)
    mapping = hostile.chaos_mapping(tmp_path / f"{fault}.map.toml", fault, **kw)
    return IsolatedPlant(chaos["chaos"], mapping=mapping, step_timeout=timeout)


def _drive(plant, frames: int) -> list[dict[str, float]]:
    rows = [plant.reset_pose(*START)]
    for _ in range(frames):
        plant.speed_sensitivity(H)
        rows.append(plant.step(H, DRIVE))
    return rows


def test_isolated_stepping_gives_the_same_numbers(reference_fmu: Path) -> None:
    profile = [dict(zip(contract.INPUTS, u, strict=True)) for u in input_profile(90)]
    runs = []
    for cls in (Plant, IsolatedPlant):
        with cls(reference_fmu) as plant:
            rows = [plant.reset_pose(*START)]
            for u in profile:
                rows.append(plant.speed_sensitivity(H))
                rows.append(plant.step(H, u))
            rows.append(plant.speed_sensitivity(2 * H))  # not the prefetched step length
            runs.append(rows)
            assert plant.time == pytest.approx(90 * H)
    assert runs[0] == runs[1]  # bit for bit: the child runs the same code on the same doubles


def test_the_rest_of_the_plant_interface_reaches_the_child(reference_fmu: Path) -> None:
    with Plant(reference_fmu) as local, IsolatedPlant(reference_fmu) as remote:
        for plant in (local, remote):
            plant.reset({"v0": 2.0})
            plant.set_inputs({"tau_fl": 1.0})
        der_v = remote.derivative_name("v")
        assert remote.read([der_v]) == local.read([der_v])
        seed = ([der_v], ["tau_fl"], [1.0])
        assert remote.directional_derivative(*seed) == local.directional_derivative(*seed)
        assert remote.outputs() == local.outputs()
        assert remote.has_variable("v0") and not remote.has_variable("nope")
        with pytest.raises(PlantError, match="no variable named 'nope'"):
            remote.read(["nope"])
        with pytest.raises(PlantError, match="'tau_x' is not a contract input"):
            remote.step(H, {"tau_x": 1.0})
        with pytest.raises(PlantError, match="input tau_fl is nan"):
            remote.step(H, {"tau_fl": math.nan})


def test_state_save_and_restore_work_through_the_child(chaos, tmp_path) -> None:
    plant = IsolatedPlant(chaos["chaos3"])  # pythonfmu3 plants cannot save state: refused
    with plant:
        plant.reset_pose(*START)
        with pytest.raises(PlantError, match="cannot save its state"):
            plant.get_state()


def test_loading_errors_are_raised_in_the_caller(tmp_path: Path) -> None:
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PlantLoadError, match=r"is not an FMU \(not a zip archive\)"):
        IsolatedPlant(bad)
    with pytest.raises(ValueError, match="step_timeout must be a finite time > 0 s"):
        IsolatedPlant(bad, step_timeout=0)


@pytest.mark.parametrize(
    ("fault", "how"),
    [
        ("segfault", r"crashed \(SIGSEGV\)"),
        pytest.param("sigbus", r"crashed \(SIGBUS\)", marks=pytest.mark.slow),
        pytest.param("abort", r"crashed \(SIGABRT\)", marks=pytest.mark.slow),
        pytest.param("exit", r"exited with code 3", marks=pytest.mark.slow),
        pytest.param("sigkill", r"crashed \(SIGKILL\)", marks=pytest.mark.slow),
    ],
)
def test_a_crash_of_the_plant_names_the_signal_stage_and_time(chaos, tmp_path, fault, how) -> None:
    with _chaos(chaos, tmp_path, fault, at=0.5) as plant:
        with pytest.raises(PlantCrashError) as info:
            _drive(plant, 30)
        assert re.search(
            how + r" in stage 'doStep' at t = 0.5 s \(step from t = 0.5 s to 0.533333 s\)",
            str(info.value),
        ), info.value
        assert plant.time == pytest.approx(0.5)  # the steps before the crash counted
        assert plant.pid is None  # the dead child is gone
        # the next reset starts a new child, which runs until the same fault
        rows = plant.reset_pose(*START)
        assert rows["x"] == 5.0 and plant.pid is not None


@pytest.mark.parametrize(
    ("stage", "name"),
    [(0, "initialise"), pytest.param(2, "read outputs", marks=pytest.mark.slow)],
    ids=["at reset", "in outputs"],
)
def test_a_crash_in_other_stages_is_named(chaos, tmp_path, stage, name) -> None:
    with _chaos(chaos, tmp_path, "segfault", stage=stage, at=0.2) as plant:
        with pytest.raises(PlantCrashError, match=rf"crashed \(SIGSEGV\) in stage '{name}'"):
            _drive(plant, 30)


def test_a_crash_at_instantiation_is_named(chaos) -> None:
    with IsolatedPlant(chaos["inst_segfault"]) as plant:
        with pytest.raises(PlantCrashError, match=r"crashed \(SIGSEGV\) in stage 'instantiate'"):
            plant.reset_pose(*START)


@pytest.mark.parametrize("fault", ["hang", pytest.param("busy", marks=pytest.mark.slow)])
def test_a_step_that_hangs_is_stopped_by_the_watchdog(chaos, tmp_path, fault) -> None:
    with _chaos(chaos, tmp_path, fault, at=0.5, timeout=1.0) as plant:
        plant.reset_pose(*START)
        t0 = time.monotonic()
        with pytest.raises(PlantTimeoutError) as info:
            for _ in range(30):
                plant.step(H, DRIVE)
        waited = time.monotonic() - t0
        assert not isinstance(info.value, RunTimeLimitError)
        assert re.search(
            r"did not answer within 1 s in stage 'doStep' at t = 0.5 s \(step from t = 0.5 s",
            str(info.value),
        )
        assert waited < 4.0  # 15 quick steps and one second of waiting


def test_the_run_deadline_cuts_a_hanging_step_short(chaos, tmp_path) -> None:
    with _chaos(chaos, tmp_path, "hang", at=0.2, timeout=30.0) as plant:
        plant.reset_pose(*START)
        plant.set_deadline(time.monotonic() + 1.0)
        t0 = time.monotonic()
        with pytest.raises(RunTimeLimitError, match=r"wall-clock limit ran out .* stage 'doStep'"):
            for _ in range(30):
                plant.step(H, DRIVE)
        assert time.monotonic() - t0 < 5.0  # not the 30 s of the step limit


@pytest.mark.slow
def test_a_hang_at_instantiation_is_stopped(chaos) -> None:
    with IsolatedPlant(chaos["inst_hang"], start_timeout=2.0) as plant:
        with pytest.raises(PlantTimeoutError, match=r"within 2 s in stage 'instantiate'"):
            plant.reset_pose(*START)


def _slow_interpreter(monkeypatch: pytest.MonkeyPatch, where: Path, seconds: float) -> None:
    """Children whose Python takes ``seconds`` to start (a loaded machine's start-up)."""
    where.mkdir()
    (where / "sitecustomize.py").write_text(f"import time\ntime.sleep({seconds})\n")
    old = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(where) + (os.pathsep + old if old else ""))


def test_a_slow_interpreter_start_is_not_charged_to_the_plant(reference_fmu, tmp_path, monkeypatch):
    _slow_interpreter(monkeypatch, tmp_path / "site", 1.5)
    with IsolatedPlant(reference_fmu, start_timeout=1.0) as plant:
        out = plant.reset_pose(*START)  # 1.5 s of start-up, then well within 1 s of loading
    assert out["x"] == pytest.approx(START[0])


def test_an_interpreter_that_never_starts_is_stopped_by_its_own_guard(
    reference_fmu, tmp_path, monkeypatch
):
    import gaavoid_cosim.fmi.isolated as isolated

    _slow_interpreter(monkeypatch, tmp_path / "site", 30.0)
    monkeypatch.setattr(isolated, "INTERPRETER_TIMEOUT", 0.5)
    with IsolatedPlant(reference_fmu) as plant:
        with pytest.raises(PlantTimeoutError, match=r"Python did not start within 0.5 s"):
            plant.reset_pose(*START)
        assert plant.pid is None  # the child was stopped


def test_close_ends_the_child(reference_fmu: Path) -> None:
    plant = IsolatedPlant(reference_fmu)
    plant.reset_pose(*START)
    pid = plant.pid
    assert pid is not None and alive(pid)
    plant.close()
    assert not alive(pid)
    with pytest.raises(PlantError, match="closed"):
        plant.reset_pose(*START)


_SCRIPT = """
import math, os, signal, sys
from gaavoid_cosim.fmi.isolated import IsolatedPlant, PlantCrashError
plant = IsolatedPlant(sys.argv[1], mapping=sys.argv[2] if len(sys.argv) > 2 else None)
plant.reset_pose(5.0, 1.0, math.pi / 2)
print(plant.pid, flush=True)
try:
    for _ in range(60):
        plant.step(1 / 30, {{"tau_fl": 0.5}})
except PlantCrashError as exc:
    print("caught", exc, flush=True)
{end}
"""


def _in_child(tmp_path: Path, end: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, TMPDIR=str(tmp_path))
    code = textwrap.dedent(_SCRIPT.format(end=end))
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )


def _leftovers(tmp_path: Path) -> list[Path]:
    return sorted(tmp_path.glob(EXTRACT_PREFIX + "*"))


def test_no_unpacked_fmu_is_left_on_any_exit_path(chaos, tmp_path) -> None:
    """Count the extraction folders in a temp dir of its own: 0 after every ending."""
    temp = tmp_path / "temp"
    temp.mkdir()
    crash = hostile.chaos_mapping(tmp_path / "c.map.toml", "segfault", at=0.5)
    # the plant crashes (the caller catches it and exits normally)
    proc = _in_child(temp, "", chaos["chaos"], crash)
    assert "caught" in proc.stdout and "SIGSEGV" in proc.stdout, proc.stderr
    assert _leftovers(temp) == []
    # the caller ends without closing anything
    proc = _in_child(temp, "os._exit(0) if False else None", chaos["chaos"])
    assert proc.returncode == 0, proc.stderr
    assert _leftovers(temp) == []
    # the caller itself is killed: its folder stays until the next extraction reaps it
    proc = _in_child(temp, "os.kill(os.getpid(), signal.SIGKILL)", chaos["chaos"])
    assert proc.returncode == -signal.SIGKILL
    child = int(proc.stdout.split()[0])
    assert len(_leftovers(temp)) == 1
    _wait_gone(child)  # the plant's child does not outlive the caller
    proc = _in_child(temp, "", chaos["chaos"])
    assert proc.returncode == 0, proc.stderr
    assert _leftovers(temp) == []


def _wait_gone(pid: int, timeout: float = 5.0) -> None:
    t0 = time.monotonic()
    while alive(pid):
        assert time.monotonic() - t0 < timeout, f"process {pid} outlived its parent"
        time.sleep(0.05)
