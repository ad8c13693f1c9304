"""FMUs built once per test run, shared by every pytest-xdist worker of the run.

With pytest-xdist every worker is a process of its own, and a session fixture would
build the same FMU in each.  :func:`shared_dir` gives a folder common to every worker
of the run and holds a lock on it while one of them uses it: the first builds, the
next ones find the build done.  Tests treat these files as read-only (a test that
edits an FMU copies it into its own ``tmp_path`` first).
"""

from __future__ import annotations

import fcntl
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from gaavoid_cosim.reports.plants import PlantEntry

__all__ = ["built_once", "catalogue", "compile_kernels_once", "shared_dir"]


@contextmanager
def shared_dir(factory: pytest.TempPathFactory, name: str) -> Iterator[Path]:
    """``<run temp>/shared/<name>``, common to every xdist worker, locked while in use.

    The lock is an ``flock`` on ``<name>.lock`` beside the folder: one worker at a time
    runs the body (the first builds, the next ones reuse what it left).
    """
    base = factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the workers' base temps are siblings in the run's folder
    root = base / "shared"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            where = root / name
            where.mkdir(exist_ok=True)
            yield where
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@contextmanager
def _try_lock(path: Path) -> Iterator[bool]:
    """An ``flock`` on ``path`` if it is free now: yields True (held) or False (busy)."""
    with open(path, "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


#: The parts of numba's compilation, each a separate compile (disjoint kernels mostly), the
#: longest first: from a cold cache the rollout planner takes about 40 s of CPU, the paper
#: planner 20 s and the controllers 6 s, so worker 0 compiles the rollout planner while
#: worker 1 compiles the other two.
KERNEL_PARTS = ("rollout", "controllers", "paper")


def _compile_part(part: str) -> None:
    from gaavoid_cosim.controllers.warmup import warm_up_controllers, warm_up_planner

    if part == "controllers":
        warm_up_controllers()
    else:
        warm_up_planner(part, below=False)


def compile_kernels_once(factory: pytest.TempPathFactory) -> list[str]:
    """Compile the package's numba kernels once per run, before any test compiles them.

    numba caches what it compiles on disk (next to the sources), so with a cold
    cache (a fresh clone) every xdist worker, and every child process a test
    starts meanwhile, would compile the same kernels: about a minute of CPU each.
    Here each part of :data:`KERNEL_PARTS` is compiled by one worker only, under
    an ``flock`` of its own: a worker takes the parts no other worker holds (in an
    order that starts at its own number, so two workers compile two parts at
    once), then waits for the parts another worker is compiling.  After that the
    kernels load from the cache in every process.  With a warm cache each part
    only loads (a second of CPU per worker).

    Returns
    -------
    list of str
        The parts this process compiled (from a cold cache) or loaded (from a
        warm one); the others another worker of the run took.
    """
    base = factory.getbasetemp()
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker:
        base = base.parent
    root = base / "shared" / "numba"
    root.mkdir(parents=True, exist_ok=True)
    n = int(worker[2:]) if worker[2:].isdigit() else 0
    order = [KERNEL_PARTS[(n + i) % len(KERNEL_PARTS)] for i in range(len(KERNEL_PARTS))]
    mine: list[str] = []
    waiting: list[str] = []
    for part in order:
        with _try_lock(root / f"{part}.lock") as held:
            if held:
                _compile_unless_done(root, part, mine)
            else:
                waiting.append(part)
    for part in waiting:  # another worker compiles it: wait for its lock, then it is done
        with open(root / f"{part}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                _compile_unless_done(root, part, mine)  # only if that worker did not finish
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
    return mine


def _compile_unless_done(root: Path, part: str, mine: list[str]) -> None:
    """Compile ``part`` unless a worker of this run did (or tried and failed); lock held."""
    if (root / f"{part}.done").exists() or (root / f"{part}.failed").exists():
        return
    try:
        _compile_part(part)
    except Exception as exc:  # the tests that call these kernels fail with the real error
        (root / f"{part}.failed").write_text(repr(exc))
        warnings.warn(
            f"compiling numba's {part} kernels before the tests failed ({exc!r}); "
            "each test compiles what it calls",
            RuntimeWarning,
            stacklevel=2,
        )
        return
    (root / f"{part}.done").touch()
    mine.append(part)


def built_once(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], Path]) -> Path:
    """``build(folder)`` run by the first worker of the run only; its result for every one.

    The path it returned is kept (relative to the folder) in ``<folder>/.built``.
    """
    with shared_dir(factory, name) as where:
        done = where / ".built"
        if done.is_file():
            return where / done.read_text()
        path = build(where)
        done.write_text(str(path.relative_to(where)))
        return path


def catalogue(
    factory: pytest.TempPathFactory, names: tuple[str, ...] | None = None
) -> dict[str, PlantEntry]:
    """Plants of the comparison's catalogue (all by default), built at most once per run.

    One shared work folder: ``prepare_plants`` keeps an FMU already there that is newer
    than its sources, so a second call (another worker, another subset) builds only
    what is missing.
    """
    from gaavoid_cosim.reports.plants import PLANT_NAMES, prepare_plants

    with shared_dir(factory, "plants") as where:
        entries = prepare_plants(where, names if names is not None else PLANT_NAMES)
    return {e.name: e for e in entries}
