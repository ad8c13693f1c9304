"""A process a foreign plant starts and daemonizes ends with the plant's process.

The daemon double-forks and calls ``setsid``, so it leaves the plant
process's group and session; the plant process is a child subreaper, so the
daemon is re-parented to it and ended with it, whether the plant process quits
(it ends its descendants) or is killed (the caller reads them from ``/proc``).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest
from support.processes import alive

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux subreaper")

#: Run in the plant process at its start: once the process is a subreaper, daemonize a
#: ``sleep`` (double fork, setsid) and write its pid.
_DAEMON = """
import ctypes, os, sys, threading, time
if 'gaavoid_cosim.fmi.isolated' in ' '.join(sys.orig_argv):
    def daemonize():
        flag = ctypes.c_int(0)
        for _ in range(600):
            ctypes.CDLL(None).prctl(37, ctypes.byref(flag))  # PR_GET_CHILD_SUBREAPER
            if flag.value:
                break
            time.sleep(0.05)
        if os.fork() == 0:
            os.setsid()
            if os.fork() == 0:
                open({pidfile!r}, 'w').write(str(os.getpid()))
                os.execvp('sleep', ['sleep', '120'])
            os._exit(0)
    threading.Thread(target=daemonize, daemon=True).start()
"""


@pytest.mark.slow
@pytest.mark.parametrize("end", ["quits", "is killed"])
def test_a_daemon_the_plant_started_in_its_own_session_ends_with_it(
    end: str, reference_fmu: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gaavoid_cosim.fmi.isolated import IsolatedPlant

    pidfile = tmp_path / "daemon.pid"
    (tmp_path / "sitecustomize.py").write_text(_DAEMON.format(pidfile=str(pidfile)))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    plant = IsolatedPlant(reference_fmu)
    try:
        plant.reset_pose(5.0, 1.0, 1.5707963267948966)
        child = plant.pid
        assert child is not None
        deadline = time.monotonic() + 30
        while not pidfile.exists() or not pidfile.read_text():
            assert time.monotonic() < deadline, "the plant process never started its daemon"
            time.sleep(0.05)
        daemon = int(pidfile.read_text())
        deadline = time.monotonic() + 10
        while os.getsid(daemon) == child:  # the write may come before the exec's setsid
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert os.getsid(daemon) != child and os.getpgid(daemon) != child  # escaped the group
        if end == "is killed":
            os.kill(child, signal.SIGSTOP)  # it cannot answer the quit: the caller kills it
    finally:
        plant.close()
    deadline = time.monotonic() + 10
    while alive(daemon) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = alive(daemon)
    if left:
        os.kill(daemon, signal.SIGKILL)
    assert not left, f"the daemon {daemon} outlived the plant process ({end})"
