"""Stored run logs: one compressed file per run, enough to score the run again without it.

A sweep keeps the per-frame log of every run it records (``docs/sweeps.md``)
as ``log-INDEX.npz`` in its folder (``INDEX`` the run's grid position), so
that its metrics can be computed again -- in another form of the control error,
say -- without co-simulating anything (:mod:`gaavoid_cosim.experiments.rescore`).

Format
------
A NumPy ``.npz`` archive written with ``numpy.savez_compressed`` (zip,
deflate), no pickled objects:

* ``col_NAME``: one float64 array of shape (T,) per logged column
  (:data:`gaavoid_cosim.core.runlog.COLUMNS`, units there);
* ``obstacle_positions`` (T, N, 2), m; ``obstacle_radii`` (N,), m;
* ``goal_time``, ``exit_time``: 0-d float64, s (NaN: not reached / never left);
* ``error``: 0-d text, the fault that ended the run (empty: none);
* ``format``: 0-d text, :data:`FORMAT`.

Values are stored at full precision, so metrics computed from a stored log
equal those computed from the run's log in memory, bit for bit.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaavoid_cosim.core.runlog import RunLog

__all__ = ["FORMAT", "LOG_PATTERN", "StoredRun", "log_name", "read_stored_run", "stored_run_bytes"]

#: Tag of the archive layout (module docstring).
FORMAT = "gaavoid-run-log-1"
#: File names of the stored logs in a sweep folder (a glob pattern).
LOG_PATTERN = "log-*.npz"


def log_name(index: int) -> str:
    """File name of the stored log of the run at grid position ``index``."""
    return f"log-{int(index)}.npz"


@dataclass(frozen=True)
class StoredRun:
    """What a stored log holds: the log and how the run ended.

    Attributes
    ----------
    log : RunLog
        The per-frame log.
    goal_time : float or None
        When the goal was reached, s; None if it was not.
    exit_time : float or None
        When the robot centre left the plane, s; None if it did not.
    error : str or None
        The fault that ended the run early, if any.
    """

    log: RunLog
    goal_time: float | None
    exit_time: float | None
    error: str | None


def _time(value: float | None) -> np.ndarray:
    return np.array(math.nan if value is None else float(value))


def stored_run_bytes(
    log: RunLog, goal_time: float | None, exit_time: float | None, error: str | None
) -> bytes:
    """The stored form of one run (module docstring), as the bytes of an ``.npz`` file."""
    arrays: dict[str, np.ndarray] = {
        f"col_{name}": np.asarray(values, dtype=np.float64) for name, values in log.columns.items()
    }
    arrays["obstacle_positions"] = np.asarray(log.obstacle_positions, dtype=np.float64)
    arrays["obstacle_radii"] = np.asarray(log.obstacle_radii, dtype=np.float64)
    arrays["goal_time"] = _time(goal_time)
    arrays["exit_time"] = _time(exit_time)
    arrays["error"] = np.array(error or "")
    arrays["format"] = np.array(FORMAT)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def read_stored_run(path: str | os.PathLike[str]) -> StoredRun:
    """Read a stored log.

    Raises
    ------
    ValueError
        The file is missing, not an archive of this format, or damaged (the
        message names the file).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data.files or str(data["format"]) != FORMAT:
                raise TypeError(f"not a stored run log ({FORMAT})")
            columns = {k[4:]: np.array(data[k]) for k in data.files if k.startswith("col_")}
            goal, exit_ = float(data["goal_time"]), float(data["exit_time"])
            positions, radii = data["obstacle_positions"], data["obstacle_radii"]
            log = RunLog(columns, np.array(positions), np.array(radii))
            error = str(data["error"]) or None
    except FileNotFoundError:
        raise ValueError(f"{path} does not exist") from None
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile, EOFError) as exc:
        # np.load reads a file that is no archive as a pickle, which it refuses (ValueError)
        why = "not an .npz archive" if "pickled" in str(exc) else str(exc)
        raise ValueError(f"{path} is damaged: {why}; run the sweep again to rescore it") from None
    return StoredRun(
        log,
        None if math.isnan(goal) else goal,
        None if math.isnan(exit_) else exit_,
        error,
    )
