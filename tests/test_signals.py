"""SIGINT and SIGTERM end a command promptly, keep what ran, and leave nothing behind.

The commands run as real processes of the CLI; the signal is sent once the
first rows of the log are on disk.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from support.processes import alive

from gaavoid_cosim.core import interrupt
from gaavoid_cosim.experiments.outfolder import LOCK_NAME, read_manifest

_STARTED: list[subprocess.Popen[str]] = []


@pytest.fixture(autouse=True)
def _no_command_outlives_its_test():
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:  # a failed test: end what it started
            proc.kill()
            proc.communicate()


def _start(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    _STARTED.append(proc)
    return proc


def _wait_rows(path: Path, rows: int, proc: subprocess.Popen[str], timeout: float = 120) -> None:
    """Wait until ``path`` holds ``rows`` lines (the command is running its frames)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        try:
            if len(path.read_bytes().splitlines()) >= rows:
                return
        except OSError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {rows} lines")


def _extractions(pid: int) -> list[str]:
    return [p for p in os.listdir(tempfile.gettempdir()) if p.startswith(f"gaavoid-fmu-p{pid}-")]


def test_the_handler_defers_inside_the_frame_loop_and_raises_outside() -> None:
    earlier = signal.getsignal(signal.SIGTERM)
    with interrupt.handling():
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGTERM)  # recorded only
            assert interrupt.pending() == signal.SIGTERM
        with pytest.raises(interrupt.Interrupted) as caught:
            interrupt.check("between two runs")
        assert caught.value.exit_code == 143
        assert str(caught.value) == "interrupted by SIGTERM between two runs"
        interrupt.reset()
        with pytest.raises(interrupt.Interrupted):
            os.kill(os.getpid(), signal.SIGINT)  # outside a deferred block: at once
            time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) == earlier  # restored


@pytest.mark.slow
def test_ctrl_c_during_simulate_keeps_the_log_and_a_second_simulate_is_refused(
    reference_fmu: Path, tmp_path: Path
) -> None:
    out = tmp_path / "c"
    plant = ("--plant", str(reference_fmu))
    first = _start("simulate", *plant, "--duration", "600", "--out", str(out))
    _wait_rows(out / "log.csv", 5, first)
    # two commands into one folder: the second is refused at once, naming the first
    second = _start("simulate", *plant, "--duration", "1", "--out", str(out))
    _, err2 = second.communicate(timeout=120)
    assert second.returncode == 1
    assert f"is in use by another gaavoid command (pid {first.pid}, started " in err2
    t0 = time.monotonic()
    first.send_signal(signal.SIGINT)
    _, err = first.communicate(timeout=60)
    assert first.returncode == 130, err
    assert time.monotonic() - t0 < 10  # prompt (a guard against a hang, not a measure)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("gaavoid: interrupted by SIGINT at t = ")
    frames = int(lines[0].split("; the ")[1].split(" frames")[0])
    assert len((out / "log.csv").read_text().splitlines()) == 1 + frames  # every frame kept
    manifest = read_manifest(out)
    assert manifest["state"] == "interrupted" and manifest["files"] == ["log.csv"]
    assert not (out / LOCK_NAME).exists()
    assert _extractions(first.pid) == []


@pytest.mark.slow
def test_sigterm_during_run_keeps_log_and_metrics_marked_interrupted(
    reference_fmu: Path, tmp_path: Path
) -> None:
    out = tmp_path / "r"
    args = ["run", "--plant", str(reference_fmu), "--no-progress", "--duration", "60"]
    proc = _start(*args, "--isolate", "always", "--out", str(out))
    _wait_rows(out / "log_fixed_pid.csv", 5, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "interrupted by SIGTERM at t = " in err and "its manifest says interrupted" in err
    metrics = json.loads((out / "metrics_fixed_pid.json").read_text())
    assert metrics["interrupted"] == "SIGTERM" and metrics["error"].startswith("interrupted")
    rows = len((out / "log_fixed_pid.csv").read_text().splitlines()) - 1
    assert metrics["frames"] == rows > 0
    assert not (out / "log_adaptive_pid.csv").exists()  # the second run never started
    assert read_manifest(out)["state"] == "interrupted"
    assert _extractions(proc.pid) == []


def test_an_isolated_plant_ends_with_its_whole_process_group(
    reference_fmu: Path, tmp_path: Path, monkeypatch
) -> None:
    from gaavoid_cosim.fmi.isolated import IsolatedPlant

    # A plant process that forks a helper, as a foreign FMU may: the helper is a
    # `sleep` started from the plant process's interpreter at its start.
    (tmp_path / "sitecustomize.py").write_text(
        "import os, subprocess, sys\n"
        "if 'gaavoid_cosim.fmi.isolated' in ' '.join(sys.orig_argv):\n"
        "    p = subprocess.Popen(['sleep', '120'])\n"
        f"    open({str(tmp_path / 'helper.pid')!r}, 'w').write(str(p.pid))\n"
    )
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    plant = IsolatedPlant(reference_fmu)
    plant.reset_pose(5.0, 1.0, 1.5707963267948966)
    child = plant.pid
    assert child is not None
    assert os.getsid(child) == child and os.getpgid(child) == child  # a session of its own
    helper = int((tmp_path / "helper.pid").read_text())
    assert alive(helper) and os.getpgid(helper) == child
    plant.close()
    deadline = time.monotonic() + 5
    while alive(helper) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(helper)


@pytest.mark.slow
def test_a_plant_that_sends_sigterm_to_its_caller_ends_the_run_with_one_line(
    reference_fmu: Path, tmp_path: Path
) -> None:
    # The plant process signals its parent as it starts, i.e. while the run
    # identifies the plant, before the first frame.
    (tmp_path / "sitecustomize.py").write_text(
        "import os, signal, sys\n"
        "if 'gaavoid_cosim.fmi.isolated' in ' '.join(sys.orig_argv):\n"
        "    os.kill(os.getppid(), signal.SIGTERM)\n"
    )
    out = tmp_path / "r"
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    args = ["run", "--plant", str(reference_fmu), "--isolate", "always", "--no-progress"]
    proc = _start(*args, "--duration", "1", "--out", str(out), env=env)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0] == (
        "gaavoid: interrupted by SIGTERM while identifying the plant (before the run's first "
        "frame); stopped"
    )
    assert read_manifest(out)["state"] == "interrupted"
    assert _extractions(proc.pid) == []


@pytest.mark.slow
def test_sigterm_during_a_sweep_stops_between_runs_and_resume_finishes(
    reference_fmu: Path, tmp_path: Path
) -> None:
    out = tmp_path / "w"
    args = ["sweep", "table5", "--seeds", "2", "--duration", "2", "--jobs", "1", "--no-progress"]
    args += ["--plant", str(reference_fmu), "--out", str(out)]
    proc = _start(*args)
    _wait_rows(out / "results.csv", 2, proc)  # the header and a first row
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and "continue with --resume" in err, err
    assert read_manifest(out)["state"] == "interrupted"
    recorded = len((out / "results.csv").read_text().splitlines()) - 1
    assert 1 <= recorded < 4
    again = subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args, "--resume"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    assert "4/4 runs recorded, 0 failed" in again.stdout
    assert read_manifest(out)["state"] == "complete"


@pytest.mark.slow
def test_sigterm_during_a_report_ends_it_with_one_line_and_no_partial_file(
    tmp_path: Path,
) -> None:
    out = tmp_path / "plants"
    proc = _start(
        "report", "plants", "--plants", "reference", "--planners", "straight", "--seeds", "40",
        "--no-prediction", "--no-progress", "--out", str(out),
    )  # fmt: skip
    # The report copies its plant into its folder before the first run; the 40 runs
    # that follow take many seconds, so the signal lands while they run.
    end = time.monotonic() + 120
    while not (out / "fmus" / "reference.fmu").is_file():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the report never started its runs"
        time.sleep(0.05)
    time.sleep(1.0)
    assert proc.poll() is None, proc.communicate()
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert time.monotonic() - t0 < 10  # prompt (a guard against a hang, not a measure)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("gaavoid: interrupted by SIGTERM") and lines[0].endswith("stopped")
    assert stdout == ""  # no summary of runs that did not all run
    names = {p.name for p in out.rglob("*")}
    assert not [n for n in names if n.startswith(".partial-")], names
    assert not names & {"report.html", "report.md", "runs.csv"}, names
    assert LOCK_NAME not in names
    assert _extractions(proc.pid) == []
