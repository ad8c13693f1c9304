"""A hang-up, a closed stream or a bad environment ends no command part-way, and loses nothing.

SIGHUP (a closed terminal) is a stop request like SIGTERM, unless ``nohup``
ignores it; a closed standard error or output is replaced by the null device;
a ``MPLBACKEND`` naming no backend is named, after the logs and metrics are
written; a dangling ``--out`` link and a ``build-fmu --out`` that is a file get
one line each.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gaavoid_cosim.cli import main
from gaavoid_cosim.core import interrupt
from gaavoid_cosim.experiments.outfolder import OutputFolder, OutputFolderError, read_manifest

_CLI = [sys.executable, "-m", "gaavoid_cosim.cli"]


def _hangup_not_ignored() -> None:
    """SIGHUP at its default, as in a terminal: a suite started under ``nohup`` inherits it
    ignored, and the command then rightly keeps ignoring it."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


@pytest.fixture
def default_hangup():
    earlier = signal.signal(signal.SIGHUP, signal.SIG_DFL)
    yield
    signal.signal(signal.SIGHUP, earlier)


def test_a_hangup_is_a_stop_request_with_exit_code_129(default_hangup) -> None:
    with interrupt.handling():
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGHUP)  # recorded only, as SIGTERM
            assert interrupt.pending() == signal.SIGHUP
        with pytest.raises(interrupt.Interrupted) as caught:
            interrupt.check()
        assert caught.value.exit_code == 129
        assert str(caught.value) == "interrupted by SIGHUP"


def test_a_hangup_that_nohup_ignores_stays_ignored() -> None:
    earlier = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with interrupt.handling():
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) != signal.SIG_DFL  # the others are handled
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, earlier)


def test_a_dangling_out_link_is_named_as_a_link(tmp_path: Path) -> None:
    loop = tmp_path / "loop"
    loop.symlink_to("loop")
    with pytest.raises(OutputFolderError, match="is a symbolic link to 'loop', which does not"):
        OutputFolder(loop, "run").open()
    gone = tmp_path / "gone"
    gone.symlink_to(tmp_path / "missing")
    with pytest.raises(OutputFolderError, match="symbolic link"):
        OutputFolder(gone, "run").open()
    assert not (tmp_path / "missing").exists()  # nothing created through the link


def test_build_fmu_into_a_file_says_it_is_not_a_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "f"
    target.write_text("mine")
    assert main(["build-fmu", "--out", str(target)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gaavoid: error: output folder {target} exists and is not a folder"]
    assert target.read_text() == "mine"


@pytest.mark.slow
def test_sighup_during_run_keeps_log_and_metrics_marked_interrupted(
    reference_fmu: Path, tmp_path: Path
) -> None:
    out = tmp_path / "r"
    args = ["run", "--plant", str(reference_fmu), "--no-progress", "--duration", "60"]
    proc = subprocess.Popen(
        [*_CLI, *args, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_hangup_not_ignored,
    )
    try:
        log = out / "log_fixed_pid.csv"
        end = time.monotonic() + 120
        while not (log.exists() and len(log.read_bytes().splitlines()) > 5):
            assert proc.poll() is None and time.monotonic() < end, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 129, err
    assert len(err.strip().splitlines()) == 1 and "interrupted by SIGHUP at t = " in err, err
    assert json.loads((out / "metrics_fixed_pid.json").read_text())["interrupted"] == "SIGHUP"
    assert read_manifest(out)["state"] == "interrupted"


@pytest.mark.slow
def test_a_closed_stderr_and_stdout_end_no_run(reference_fmu: Path, tmp_path: Path) -> None:
    out = tmp_path / "c"
    line = " ".join([*_CLI, "run", "--plant", str(reference_fmu), "--duration", "1"])
    proc = subprocess.run(
        ["bash", "-c", f"exec {line} --out {out} >&- 2>&-"], capture_output=True, timeout=300
    )
    assert proc.returncode == 0
    assert read_manifest(out)["state"] == "complete"
    for tag in ("fixed_pid", "adaptive_pid"):
        assert (out / f"metrics_{tag}.json").is_file() and (out / f"trajectory_{tag}.png").is_file()


@pytest.mark.slow
def test_a_bad_mplbackend_is_named_after_the_logs_and_metrics_are_written(
    reference_fmu: Path, tmp_path: Path
) -> None:
    out = tmp_path / "m"
    args = ["run", "--plant", str(reference_fmu), "--duration", "1", "--no-progress"]
    env = {**os.environ, "MPLBACKEND": "no-such-backend"}
    proc = subprocess.run(
        [*_CLI, *args, "--out", str(out)], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 1
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "MPLBACKEND='no-such-backend' names no matplotlib backend" in err[0]
    for tag in ("fixed_pid", "adaptive_pid"):
        assert (out / f"log_{tag}.csv").is_file() and (out / f"metrics_{tag}.json").is_file()
    manifest = read_manifest(out)
    assert manifest["state"] == "failed" and "MPLBACKEND" in manifest["error"]


@pytest.mark.slow
def test_a_sweep_whose_disk_fills_names_the_file_and_keeps_whole_rows(
    reference_fmu: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The disk fills while the third row is written (its fsync fails, as on a full disk)."""
    import errno

    import gaavoid_cosim as gc
    from gaavoid_cosim.experiments.outfolder import OutputWriteError

    grid = tmp_path / "g.toml"
    grid.write_text("[base]\nduration = 0.2\n[grid]\nseed = { start = 0, count = 4 }\n")
    out = tmp_path / "s"
    real_fsync = os.fsync
    rows = []

    def fsync(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("results.csv"):
            rows.append(fd)
            if len(rows) == 4:  # the header, two rows, then the third row
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    plant = str(reference_fmu)
    with pytest.raises(OutputWriteError) as caught:
        gc.sweep(grid, jobs=1, out=out, plant=plant, progress=False)
    assert str(caught.value) == (
        f"cannot write {out / 'results.csv'}: No space left on device (the disk or the quota "
        "is full)"
    )
    text = (out / "results.csv").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 1 + 2  # the torn row is cut off
    monkeypatch.setattr(os, "fsync", real_fsync)
    again = gc.sweep(grid, jobs=1, out=out, plant=plant, progress=False, resume=True)
    assert len(again.rows) == 4 and not again.failed()
