"""Shared fixtures: the FMUs many tests use are built once per test run.

Once per run, not once per process: with pytest-xdist every worker is a process of its
own; :mod:`support.builds` shares one folder between them (see there).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from support.builds import built_once, catalogue

if TYPE_CHECKING:
    from gaavoid_cosim.reports.plants import PlantEntry


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A reference-plant FMU freshly built (from this tree's sources) for this test run."""
    from plant_models.export import build_fmu

    return built_once(
        tmp_path_factory,
        "reference-fmu",
        lambda where: build_fmu("reference", out_dir=where, force=True),
    )


@pytest.fixture(scope="session")
def plants(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PlantEntry]:
    """Every plant of the catalogue, built once per run (shared work folder)."""
    return catalogue(tmp_path_factory)


@pytest.fixture(scope="session")
def rate_car(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rate-steered pythonfmu3 car (no units, no start pose), its shipped mapping beside it."""
    import shutil

    from gaavoid_cosim.reports.plants import FOREIGN_DIR, build_python_fmus

    def build(where: Path) -> Path:
        job = {
            "script": FOREIGN_DIR / "rate_car.py",
            "dest": where / "rate_car.fmu",
            "tool": "pythonfmu3",
            "state": True,
        }
        (path,) = build_python_fmus([job])
        shutil.copyfile(FOREIGN_DIR / "rate_car.map.toml", where / "rate_car.map.toml")
        return path

    return built_once(tmp_path_factory, "rate-car", build)


# ------------------------------------------------------------------ the end of the session
#
# Several tests load plants built with pythonfmu3 into this process.  The library of
# such an FMU reads freed memory in its own destructor at process exit (valgrind:
# ``finalizePythonInterpreter`` of the FMU's .so, after its slave object was deleted by an
# exit handler), which now and then corrupts the heap and aborts the process with
# "corrupted double-linked list" after every test has passed (measured: 1 run in 3-6 of
# tests/experiments/test_identify.py).  A user's run steps such plants in a child process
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
