"""Shared fixtures: the FMUs many tests use are built once per test run.

Once per run, not once per process: with pytest-xdist every worker is a process of its
own; :mod:`support.builds` shares one folder between them (see there).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from support.builds import built_once, catalogue, compile_kernels_once

if TYPE_CHECKING:
    from gaavoid_cosim.reports.plants import PlantEntry

pytest_plugins = ["support.cpu_durations", "pytester"]  # --cpu-durations=N; pytester

#: Runs of at least this many tests compile numba's kernels once at their start.
WARM_UP_FROM = 300


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> list[str]:
    """numba's kernels compiled once per run before the first test (see support.builds).

    Only for a run of many tests (the suite, or a large part of it): a run of a few
    files compiles what its tests call, when they call it.
    """
    if len(request.session.items) < WARM_UP_FROM:
        return []
    return compile_kernels_once(tmp_path_factory)


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A reference-plant FMU freshly built (from this tree's sources) for this test run.

    The catalogue's reference: one build serves both fixtures.
    """
    return catalogue(tmp_path_factory, ("reference",))["reference"].path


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


# ------------------------------------------------------------------ the order of the files
#
# Under ``--dist loadfile`` pytest-xdist hands the files to the workers in collection
# order, one at a time as a worker gets free.  A long file handed out last keeps one
# worker busy while the other waits, so the files that take longest (measured with
# ``--cpu-durations``, most of them waiting on child processes too) go first; the rest
# keep their order.  Every worker sorts the same way, as xdist requires.

LONG_FILES = (  # by CPU time in the full suite (a fresh clone, cold cache), longest first
    "tests/test_fault_injection.py",
    "tests/reports/test_control.py",
    "tests/test_first_run.py",
    "tests/test_docs.py",
    "tests/experiments/test_sweep.py",
    "tests/test_typing.py",
    "tests/fmi/test_bad_fmus.py",
    "tests/cli/test_cli.py",
    "tests/test_hostile_config.py",
    "tests/test_signals.py",
    "tests/reports/test_fidelity.py",
    "tests/test_examples.py",
    "tests/plant_models/test_alternatives.py",
    "tests/fmi/test_isolated.py",
    "tests/plant_models/test_cosimulation.py",
    "tests/experiments/test_figures.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    root = config.rootpath
    rank = {name: i for i, name in enumerate(LONG_FILES)}

    def key(item: pytest.Item) -> int:
        return rank.get(item.path.relative_to(root).as_posix(), len(LONG_FILES))

    items.sort(key=key)  # stable: within a file, and among the other files, the order stays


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
