"""Shared fixtures: the reference plant FMU is built once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A freshly built reference-plant FMU in a session temp directory."""
    from plant_models.export import build_fmu

    return build_fmu("reference", out_dir=tmp_path_factory.mktemp("fmu"), force=True)


# ------------------------------------------------------------------ the end of the session
#
# Several tests load plants built with pythonfmu3 into this process.  The library of
# such an FMU reads freed memory in its own destructor at process exit (valgrind:
# ``finalizePythonInterpreter`` of the FMU's .so, after its slave object was deleted by an
# exit handler), which now and then corrupts the heap and aborts the process with
# "corrupted double-linked list" after every test has passed (measured: 1 run in 3-6 of
# tests/test_experiments_identify.py).  A user's run steps such plants in a child process
# (``--isolate auto``), where this cannot reach the caller.  The test process therefore
# ends as pytest decided, after the Python exit handlers (which close the plants and
# remove their unpacked files), without running the C libraries' destructors.

_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    import atexit
    import os
    import sys

    if not _EXIT_STATUS:
        return
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1])
