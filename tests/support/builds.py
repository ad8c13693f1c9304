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
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from gaavoid_cosim.reports.plants import PlantEntry

__all__ = ["built_once", "catalogue", "shared_dir"]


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
