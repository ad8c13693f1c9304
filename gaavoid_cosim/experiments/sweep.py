"""Sweeps: a grid of run configurations -> one resumable results table.

A sweep is a :class:`SweepSpec`: fixed :class:`~gaavoid_cosim.experiments.config.RunConfig`
fields (``base``) and axes (``grid``) whose Cartesian product, in the order the
axes are written (the last axis varies fastest), gives the runs.  Named sweeps
are packaged TOML files in ``gaavoid_cosim/experiments/sweeps/`` (:func:`list_sweeps`); a
user's grid file has the same schema (``docs/sweeps.md``).

Executors
---------
The runs go through :class:`gaavoid_cosim.experiments.executor.Executor`:

- ``jobs == 1``: serial, in this process;
- ``jobs > 1``: a local process pool (``spawn`` start method, one FMU per worker);
- ``dask=True``: a fresh ``distributed.LocalCluster`` with ``jobs`` worker
  processes of one thread each; ``dask_scheduler="tcp://HOST:PORT"`` joins an
  existing cluster (its workers must see the same plant FMU path).

Every executor runs the same function on the same :class:`RunConfig`, so the
same seeds give the same numbers serially, in the pool and on Dask.

Results
-------
``OUT/results.csv`` holds one row per finished run, appended (flush + fsync)
as each run finishes, in completion order; ``OUT/sweep.json`` describes the
sweep, so that ``resume=True`` can check the file belongs to it, and skip the
runs already recorded.  A kill loses only the runs in flight; a torn last line
(a kill during the write) is dropped on reading.  Every row ends with a
checksum of its other fields: a row edited by hand, or corrupted, is refused
on reading, naming its line.  A run that raises, or whose plant faults, is
recorded with ``status = "failed"`` and its error, and the sweep goes on;
``retry_failed=True`` runs those again (the newest row of a run wins).
:attr:`SweepResults.rows` is in grid order, whatever the executor.

Logs
----
With ``keep_logs`` (the default) the per-frame log of every recorded run that
has frames is kept beside its row, compressed, as ``OUT/log-INDEX.npz``
(:mod:`gaavoid_cosim.experiments.runstore`; written before the row, so a row
with frames always has its log): every metric of ``results.csv`` can be
computed again from them without rerunning (:func:`~gaavoid_cosim.experiments.rescore.rescore`).
The worker sends the compressed bytes with the row, and this process writes the
file, so the workers need not share a file system with it.

Scale
-----
The grid is never expanded as a whole: runs are generated one at a time as
workers take them (a seed axis ``{start, count}`` or ``seeds=N`` is a
``range``), finished runs are remembered in one byte per run, and the results
file is read line by line, so a million-run grid starts at once and its memory
does not grow with the grid (:func:`execute_sweep`; :func:`run_sweep` also
returns every row).  A grid of more than :data:`MAX_RUNS` runs is refused with
its size.  Every run is isolated and bounded by the sweep's
:class:`~gaavoid_cosim.experiments.limits.RunLimits` (watchdog, wall-clock
limit per run): a stuck plant is a failed row naming the step.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import difflib
import hashlib
import io
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeGuard

import numpy as np

from gaavoid_cosim.core import interrupt
from gaavoid_cosim.core.packaged import packaged_tomls
from gaavoid_cosim.core.tomlfile import TomlFileError, parse_toml, read_toml
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.executor import (
    Executor,
    ExecutorError,
    TaskFailed,
    progress_bar,
    require_main_guard,
)
from gaavoid_cosim.experiments.limits import RunLimits
from gaavoid_cosim.experiments.metrics import RunMetrics
from gaavoid_cosim.experiments.outfolder import OutputFolder, OutputWriteError, written
from gaavoid_cosim.experiments.runstore import LOG_PATTERN, log_name, stored_run_bytes

__all__ = [
    "sweep",
    "require_main_guard",
    "CONFIG_COLUMNS",
    "COLUMNS",
    "METRIC_COLUMNS",
    "PLANT_COLUMNS",
    "TIMING_COLUMNS",
    "GridFileError",
    "ResultsFileError",
    "SweepError",
    "SweepResults",
    "SweepSpec",
    "MAX_RUNS",
    "SweepSummary",
    "bench_sweep",
    "execute_sweep",
    "holds_results_of",
    "list_sweeps",
    "load_sweep",
    "plant_columns",
    "read_results",
    "run_sweep",
]

FORMAT = "gaavoid-sweep-results"
FORMAT_VERSION = 2
#: Seeds stay below this bound (every seed fits 32 bits).
SEED_BOUND = 2**32
#: Most runs a sweep may have (at a second per run, 10^7 runs take four months).
MAX_RUNS = 10_000_000
RESULTS_NAME = "results.csv"
SIDECAR_NAME = "sweep.json"
DEFAULT_OUT_ROOT = Path("runs") / "sweeps"

# ----------------------------------------------------------------------------- errors


class SweepError(ValueError):
    """A sweep that cannot be defined, started or resumed; the message says why."""


class GridFileError(SweepError):
    """A grid file (or a named sweep) that is not valid."""


class ResultsFileError(SweepError):
    """A results file or sidecar that is unreadable, corrupt or belongs to another sweep."""


# ----------------------------------------------------------------------------- columns

#: RunConfig fields a grid may set.
_FIELDS = tuple(f.name for f in dataclasses.fields(RunConfig))
#: Value types of the RunConfig fields (a field not listed here is text).
_FIELD_TYPES: dict[str, type] = {
    "seed": int,
    "period": int,
    "duration": float,
    "rtol": float,
    "population": int,
    "generations": int,
}

#: Columns that describe the run: ``index`` (grid position), ``run_id``, then every
#: RunConfig field in order (``weights`` as ``alpha, beta, gamma``).
CONFIG_COLUMNS: tuple[str, ...] = ("index", "run_id") + tuple(
    c for f in _FIELDS for c in (("alpha", "beta", "gamma") if f == "weights" else (f,))
)
#: Which plant ran: the FMU's file name and SHA-256, the mapping file's name and SHA-256
#: (both ``"none"`` without a mapping), as the run opened them.
PLANT_COLUMNS: tuple[str, ...] = (
    "plant_file",
    "plant_sha256",
    "plant_map_file",
    "plant_map_sha256",
)
#: Outcome of the run: ``status`` is ``"ok"`` or ``"failed"``; ``wall_time`` in s.
STATUS_COLUMNS: tuple[str, ...] = ("status", "error", "wall_time", "worker")
#: The per-run metrics, :class:`~gaavoid_cosim.experiments.metrics.RunMetrics` fields in order.
METRIC_COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RunMetrics))
#: The last column: 16 hex digits of the SHA-256 of the row's other fields as written.
CHECKSUM_COLUMN = "checksum"
COLUMNS: tuple[str, ...] = (
    CONFIG_COLUMNS + PLANT_COLUMNS + STATUS_COLUMNS + METRIC_COLUMNS + (CHECKSUM_COLUMN,)
)
#: Columns that measure the machine, not the run: they differ between executors.
TIMING_COLUMNS: tuple[str, ...] = (
    "wall_time",
    "worker",
    "planner_time_mean_ms",
    "planner_time_p99_ms",
    "planner_time_max_ms",
)

_TYPES: dict[str, type] = {c: _FIELD_TYPES.get(c, str) for c in CONFIG_COLUMNS}
_TYPES.update(index=int, alpha=float, beta=float, gamma=float)
_TYPES.update(status=str, error=str, wall_time=float, worker=str, checksum=str)
_TYPES.update(dict.fromkeys(PLANT_COLUMNS, str))
for _f in dataclasses.fields(RunMetrics):
    _TYPES[_f.name] = {"bool": bool, "int": int, "str": str}.get(str(_f.type), float)

# ----------------------------------------------------------------------------- the spec


def _is_int(v: Any) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _check_value(key: str, value: Any, where: str) -> Any:
    """One RunConfig field value from TOML, normalised (weights -> tuple); raises GridFileError."""

    def bad(why: str) -> GridFileError:
        return GridFileError(f"{where}: {key} = {value!r}: {why}")

    if key in ("seed", "period", "population", "generations"):
        if not _is_int(value):
            raise bad("must be an integer")
        return int(value)
    if key == "weights":
        if not (
            isinstance(value, list | tuple) and len(value) == 3 and all(_is_real(w) for w in value)
        ):
            raise bad("must be three numbers [alpha, beta, gamma]")
        return tuple(float(w) for w in value)
    if key in ("duration", "rtol"):
        if not _is_real(value):
            raise bad("must be a number")
        return float(value)
    if not isinstance(value, str) or not value:  # scenario, pid, planner, plant, ...
        raise bad("must be a non-empty string")
    return value


def _unknown_key(key: str, known: Iterable[str], where: str) -> GridFileError:
    known = sorted(known)
    near = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return GridFileError(f"{where}: unknown key {key!r} (known: {', '.join(known)}){hint}")


def _check_size(runs: int, where: str) -> None:
    """Refuse a grid of more than :data:`MAX_RUNS` runs, with its size."""
    if runs > MAX_RUNS:
        raise GridFileError(
            f"{where}: the grid would have {runs:,} runs, more than the {MAX_RUNS:,} a sweep "
            f"may have (at one second per run: {runs / 3.15576e7:,.3g} years)"
        )


def _seed_axis(value: Any, where: str) -> Sequence[int]:
    """``[0, 1, 2]`` or ``{start = 0, count = 20}`` -> seeds."""
    if isinstance(value, Mapping):
        for key in value:
            if key not in ("start", "count"):
                raise _unknown_key(key, ("count", "start"), f"{where}.seed")
        start, count = value.get("start", 0), value.get("count")
        if not (_is_int(start) and start >= 0 and _is_int(count) and count >= 1):
            raise GridFileError(
                f"{where}: seed = {dict(value)!r}: needs integers start >= 0 and count >= 1"
            )
        _check_size(count, f"{where}: seed = {dict(value)!r}")
        return range(start, start + count)
    if not isinstance(value, list) or not value:
        raise GridFileError(
            f"{where}: seed = {value!r}: must be a non-empty list of seeds or "
            "{start = S, count = N}"
        )
    return tuple(_check_value("seed", v, where) for v in value)


@dataclass(frozen=True)
class SweepSpec:
    """A grid of runs: fixed RunConfig fields and axes to vary.

    Parameters
    ----------
    name : str
        Name of the sweep (the default results directory ``runs/sweeps/NAME``).
    base : tuple of (str, object)
        RunConfig fields held fixed, as ``(field, value)`` pairs.
    grid : tuple of (str, tuple)
        Axes ``(field, values)``, outermost first; the runs are their product.
    description : str
        Free text.
    source : str, optional
        File the spec was read from (for messages; not part of its identity).
    """

    name: str
    base: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, Sequence[Any]], ...] = ()
    description: str = ""
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        where = self.source or f"sweep {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise GridFileError(f"{where}: SweepSpec.name must be a non-empty string")
        keys = [k for k, _ in self.base] + [k for k, _ in self.grid]
        for key in keys:
            if key not in _FIELDS:
                raise _unknown_key(key, _FIELDS, where)
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise GridFileError(f"{where}: {dup[0]!r} is set twice (in base and/or grid)")
        for key, values in self.grid:
            if not values:
                raise GridFileError(f"{where}: grid axis {key!r} has no values")
        grid = tuple((k, v if isinstance(v, range) else tuple(v)) for k, v in self.grid)
        for key, values in grid:
            _check_distinct(key, values, where)
        object.__setattr__(self, "grid", grid)
        _check_size(len(self), where)

    # -- construction -------------------------------------------------------------

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str | None = None, root: Path | None = None
    ) -> SweepSpec:
        """A spec from parsed TOML (``[sweep]``, ``[base]``, ``[grid]``).

        Relative file paths in ``scenario`` and ``plant`` (anything ending in
        ``.toml``/``.fmu`` or with a directory part) are taken relative to ``root``.
        """
        where = source or "grid"
        for key in data:
            if key not in ("sweep", "base", "grid"):
                raise _unknown_key(key, ("base", "grid", "sweep"), where)
        meta = data.get("sweep", {})
        if not isinstance(meta, Mapping):
            raise GridFileError(f"{where}: [sweep] must be a table")
        for key in meta:
            if key not in ("name", "description"):
                raise _unknown_key(key, ("description", "name"), f"{where} [sweep]")
        name = meta.get("name", Path(source).stem if source else "sweep")
        description = meta.get("description", "")
        if not isinstance(name, str) or not name or not isinstance(description, str):
            raise GridFileError(f"{where}: [sweep] name and description must be strings")

        def section(key: str) -> Mapping[str, Any]:
            table = data.get(key, {})
            if not isinstance(table, Mapping):
                raise GridFileError(f"{where}: [{key}] must be a table")
            for k in table:
                if k not in _FIELDS:
                    raise _unknown_key(k, _FIELDS, f"{where} [{key}]")
            return table

        base_t, grid_t = section("base"), section("grid")
        if not grid_t:
            raise GridFileError(f"{where}: [grid] needs at least one axis (e.g. seed = [0, 1])")
        base = tuple(
            (k, _relocate(k, _check_value(k, v, f"{where} [base]"), root))
            for k, v in base_t.items()
        )
        grid = []
        for k, v in grid_t.items():
            if k == "seed":
                values = _seed_axis(v, f"{where} [grid]")
            else:
                if not isinstance(v, list) or not v:
                    raise GridFileError(
                        f"{where} [grid]: {k} = {v!r}: an axis must be a non-empty list"
                    )
                values = tuple(_relocate(k, _check_value(k, x, f"{where} [grid]"), root) for x in v)
            grid.append((k, values))
        spec = cls(name, base, tuple(grid), description, source)
        try:
            spec.validate()
        except ValueError as exc:
            raise GridFileError(f"{where}: {exc}") from None
        return spec

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; two specs with equal dicts define the same runs."""
        return {
            "name": self.name,
            "description": self.description,
            "base": {k: _jsonable(v) for k, v in self.base},
            "grid": [[k, _axis_json(values)] for k, values in self.grid],
        }

    def reading_options(self) -> dict[str, str]:
        """Each reading the sweep names (a preset, a file) -> the options it stands for now.

        A preset or a reading file can change between two runs of the same grid
        (a re-calibrated ``paper-calibrated``, an edited file); ``sweep.json``
        records this, so a resume cannot mix two readings.
        """
        from gaavoid_cosim.experiments.readings import load_reading

        named = [v for k, v in self.base if k == "reading"]
        named += [v for k, values in self.grid if k == "reading" for v in values]
        return {str(n): load_reading(n).spec for n in named if n is not None}

    @classmethod
    def from_sidecar(cls, data: Mapping[str, Any], source: str) -> SweepSpec:
        """Inverse of :meth:`to_dict` (as stored in ``sweep.json``)."""
        try:
            base = tuple((k, _from_json(k, v)) for k, v in data["base"].items())
            grid = tuple((k, _axis_from_json(k, vs)) for k, vs in data["grid"])
            return cls(data["name"], base, grid, data.get("description", ""), source)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ResultsFileError(f"{source}: sweep description is not valid: {exc}") from None

    # -- variants -----------------------------------------------------------------

    def replaced(self, **values: Any) -> SweepSpec:
        """The spec with fields fixed to ``values`` (an axis of the same name is removed)."""
        grid = tuple((k, v) for k, v in self.grid if k not in values)
        base = tuple((k, v) for k, v in self.base if k not in values)
        base += tuple((k, _jsonable(v) if k != "weights" else tuple(v)) for k, v in values.items())
        if not grid:
            raise GridFileError(f"sweep {self.name!r}: nothing left to vary")
        return dataclasses.replace(self, base=base, grid=grid)

    def with_seeds(self, seeds: int | Sequence[int]) -> SweepSpec:
        """The spec with the seed axis set to ``range(seeds)`` (or the given seeds)."""
        if isinstance(seeds, bool):
            raise GridFileError(
                f"sweep {self.name!r}: seeds must be a count or a list, got {seeds!r}"
            )
        if isinstance(seeds, int):
            seeds = range(seeds)
        if isinstance(seeds, range) and seeds.step == 1:
            _check_size(
                len(seeds) * (len(self) // max(len(self.axes.get("seed", (0,))), 1)),
                f"sweep {self.name!r} with {len(seeds):,} seeds",
            )
            if seeds.start < 0:
                raise GridFileError(
                    f"sweep {self.name!r}: seeds must be >= 0, got first seed {seeds.start}"
                )
            values: Sequence[int] = seeds
        else:
            values = tuple(int(s) for s in seeds)
        if not values or (not isinstance(values, range) and any(s < 0 for s in values)):
            raise GridFileError(
                f"sweep {self.name!r}: needs at least one seed, each >= 0, got {seeds!r}"
            )
        grid = [(k, v) for k, v in self.grid if k != "seed"]
        base = tuple((k, v) for k, v in self.base if k != "seed")
        # Keep the seed axis where it was (innermost when it is added).
        keys = [k for k, _ in self.grid]
        pos = keys.index("seed") if "seed" in keys else len(grid)
        grid.insert(pos, ("seed", values))
        return dataclasses.replace(self, base=base, grid=tuple(grid))

    def with_first_seed(self, first: int, count: int | None = None) -> SweepSpec:
        """The spec with the seed axis ``first .. first + count - 1``.

        Parameters
        ----------
        first : int
            The first seed, ``>= 0`` (a block of seeds never used while
            developing, for instance).
        count : int, optional
            How many seeds; default as many as the grid's seed axis has (1 if
            the grid has none).

        Raises
        ------
        GridFileError
            ``first < 0``, ``count < 1``, or the last seed at or above
            :data:`SEED_BOUND`.
        """
        if not _is_int(first) or first < 0:
            raise GridFileError(
                f"sweep {self.name!r}: the first seed must be an integer >= 0, got {first!r}"
            )
        n = len(self.axes.get("seed", (0,))) if count is None else count
        if not _is_int(n) or n < 1:
            raise GridFileError(f"sweep {self.name!r}: needs at least one seed, got {count!r}")
        if first + n > SEED_BOUND:
            raise GridFileError(
                f"sweep {self.name!r}: seeds {first} .. {first + n - 1} go past the bound "
                f"2**32 = {SEED_BOUND} (every seed must fit 32 bits)"
            )
        return self.with_seeds(range(first, first + n))

    def seed_block(self) -> dict[str, Any]:
        """The seeds the sweep runs, as recorded in ``sweep.json``: first, count, contiguous."""
        axis = self.axes.get("seed")
        if axis is None:
            seed = dict(self.base).get("seed", 0)
            return {"first_seed": seed, "count": 1, "contiguous": True}
        contiguous = isinstance(axis, range) or list(axis) == list(
            range(axis[0], axis[0] + len(axis))
        )
        return {"first_seed": int(min(axis)), "count": len(axis), "contiguous": contiguous}

    def interfaces(self) -> list[str]:
        """The ``interface`` values the runs ask for (``RunConfig.interface``), in order."""
        if "interface" in self.axes:
            return [str(v) for v in self.axes["interface"]]
        return [str(dict(self.base).get("interface", "auto"))]

    # -- the runs -----------------------------------------------------------------

    @property
    def axes(self) -> dict[str, Sequence[Any]]:
        """The grid axes, outermost first."""
        return dict(self.grid)

    def __len__(self) -> int:
        return math.prod(len(v) for _, v in self.grid)

    def values_at(self, index: int) -> dict[str, Any]:
        """The RunConfig fields of run ``index`` (grid order, the last axis fastest)."""
        if not 0 <= index < len(self):
            raise IndexError(f"sweep {self.name!r} has no run {index}")
        values = dict(self.base)
        picked = []
        for key, axis in reversed(self.grid):
            index, k = divmod(index, len(axis))
            picked.append((key, axis[k]))
        values.update(reversed(picked))
        return values

    def run_id_at(self, index: int) -> str:
        """The :func:`run_id` of run ``index``."""
        return run_id(self.values_at(index))

    def config_at(self, index: int) -> RunConfig:
        """The RunConfig of run ``index``; GridFileError names the run if it is invalid."""
        values = self.values_at(index)
        try:
            return RunConfig(**values)
        except ValueError as exc:
            keys = [k for k, _ in self.grid]
            shown = ", ".join(f"{k}={values[k]!r}" for k in keys)
            raise GridFileError(f"sweep {self.name!r}, run ({shown}): {_reason(exc)}") from None

    def validate(self) -> None:
        """Check every axis value (against the first value of the other axes), cheaply.

        The whole grid is not built: a combination that is invalid although
        each of its values is valid on its own is found when it is run (it is
        recorded as a failed run naming it).
        """
        from gaavoid_cosim.experiments.cosim import run_frames

        base = dict(self.base)
        first = {k: v[0] for k, v in self.grid}
        checked: set[tuple[str, float | None]] = set()
        settings = [
            (key, value)
            for key, axis in self.grid
            for value in (axis if not isinstance(axis, range) else (axis[0], axis[-1]))
        ]
        for key, value in settings or [("", None)]:
            shown = f"{key} = {value!r}" if key else "base"
            try:
                config = RunConfig(**({**base, **first, key: value} if key else base))
                # the number of frames, refused up front when absurd (once per scenario)
                frames_key = (str(config.scenario), config.duration)
                if frames_key not in checked:
                    run_frames(config.scenario_object(), config.duration)
                    checked.add(frames_key)
            except ValueError as exc:
                raise GridFileError(f"sweep {self.name!r}, {shown}: {_reason(exc)}") from None
            except OSError as exc:  # a scenario file that cannot be read
                what = exc.strerror or str(exc)
                raise GridFileError(
                    f"sweep {self.name!r}, {shown}: scenario {exc.filename or ''}: {what}"
                ) from None

    def iter_runs(self) -> Iterator[tuple[int, str]]:
        """``(index, run_id)`` of every run, in grid order, generated one at a time.

        An odometer over the axes (``itertools.product`` would copy every axis,
        a million-seed range included, into a tuple first).
        """
        base = dict(self.base)
        keys = [k for k, _ in self.grid]
        axes = [v for _, v in self.grid]
        digits = [0] * len(axes)
        for index in range(len(self)):
            values = {**base, **{k: a[d] for k, a, d in zip(keys, axes, digits, strict=True)}}
            yield index, run_id(values)
            for pos in range(len(axes) - 1, -1, -1):  # the last axis fastest
                digits[pos] += 1
                if digits[pos] < len(axes[pos]):
                    break
                digits[pos] = 0

    def runs(self) -> list[tuple[str, RunConfig]]:
        """Every run of the grid as ``(run_id, config)``, in grid order (last axis fastest).

        Builds the whole grid: for small grids (reports, tests); sweeps use
        :meth:`iter_runs` and :meth:`config_at`.
        """
        return [(ident, self.config_at(i)) for i, ident in self.iter_runs()]

    def configs(self) -> list[RunConfig]:
        """Every run of the grid, in grid order (the last axis fastest)."""
        return [config for _, config in self.runs()]


def _reason(exc: BaseException) -> str:
    """An error of the configuration classes without their name (``RunConfig.seed must ...``).

    The grid's key and value are named by the caller; ``RunConfig.seed`` is not
    what the user wrote.
    """
    text = str(exc)
    head, sep, rest = text.partition(" ")
    if (
        sep
        and "." in head
        and head.split(".")[0][:1].isupper()
        and head.split(".")[0].isidentifier()
    ):
        return rest
    return text


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _from_json(key: str, value: Any) -> Any:
    if key == "weights":
        return tuple(float(w) for w in value)
    return value


def _check_distinct(key: str, values: Sequence[Any], where: str) -> None:
    """Refuse an axis that lists one value twice: it would run and count a run twice."""
    if isinstance(values, range):
        return
    seen: dict[str, int] = {}
    for value in values:
        text = json.dumps(value, sort_keys=True, default=str)
        seen[text] = seen.get(text, 0) + 1
    repeated = [(text, n) for text, n in seen.items() if n > 1]
    if repeated:
        text, n = repeated[0]
        raise GridFileError(
            f"{where}: grid axis {key!r} lists the value {text} {n} times; each value of an axis "
            "must be distinct (a repeated value runs the same configuration again and counts it "
            "twice in every rate and interval)"
        )


def _axis_json(values: Sequence[Any]) -> Any:
    """An axis as JSON: a range as ``{"start", "count"}``, else the list of values."""
    if isinstance(values, range) and values.step == 1:
        return {"start": values.start, "count": len(values)}
    return [_jsonable(v) for v in values]


def _axis_from_json(key: str, values: Any) -> Sequence[Any]:
    if isinstance(values, Mapping):
        start, count = int(values["start"]), int(values["count"])
        return range(start, start + count)
    return tuple(_from_json(key, v) for v in values)


#: Fields that may name a file: relative paths in a grid file are relative to the file.
_PATH_FIELDS = ("scenario", "plant", "plant_map")


def _relocate(key: str, value: Any, root: Path | None) -> Any:
    """A relative file path in a grid file is relative to the grid file."""
    if root is None or key not in _PATH_FIELDS:
        return value
    looks_like_path = "/" in value or value.endswith((".toml", ".fmu", ".json"))
    if looks_like_path and not Path(value).is_absolute():
        return str((root / value).resolve())
    return value


def run_id(values: Mapping[str, Any]) -> str:
    """A stable identifier (16 hex digits) of a run, from the fields its sweep sets.

    Only the fields the spec sets (``base`` and one value per axis) enter, so a
    field added to :class:`RunConfig` later, with a default, changes no identifier.
    """
    data = {k: _jsonable(v) for k, v in values.items()}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- named sweeps


def _packaged() -> dict[str, Any]:
    return packaged_tomls("experiments/sweeps")


def list_sweeps() -> list[str]:
    """Names of the packaged sweeps, sorted (``["alpha", "table3", "table5"]``)."""
    return sorted(_packaged())


def load_sweep(
    name_or_path: str | os.PathLike[str],
    *,
    seeds: int | Sequence[int] | None = None,
    duration: float | None = None,
    first_seed: int | None = None,
    interface: str | None = None,
) -> SweepSpec:
    """A named sweep (``"table3"``) or a grid file (a path ending in ``.toml``).

    Parameters
    ----------
    name_or_path : str or path
        A packaged sweep's name (:func:`list_sweeps`) or a grid file.
    seeds : int or sequence of int, optional
        Replace the grid's seeds: ``n`` means seeds ``0 .. n-1`` (from
        ``first_seed`` when it is given).
    first_seed : int, optional
        Start the seeds here: ``first_seed .. first_seed + n - 1``, ``n`` from
        ``seeds`` or the grid's seed count.
    interface : {"auto", "me", "cs"}, optional
        The FMI interface of every run (replaces the grid's).
    duration : float, optional
        Simulated time limit of every run, s (replaces the grid's).

    Raises
    ------
    GridFileError
        Unknown name (the message lists the known ones), invalid TOML, unknown
        keys, bad values.
    FileNotFoundError
        A grid file that does not exist.
    """
    text = os.fspath(name_or_path)
    is_path = text.endswith(".toml") or "/" in text or os.sep in text
    if not is_path:
        packaged = _packaged()
        if text not in packaged:
            raise GridFileError(
                f"unknown sweep {text!r} (known: {', '.join(sorted(packaged))}); "
                "give a path ending in .toml for your own grid"
            )
        source, raw, root = f"sweep {text!r}", packaged[text].read_bytes(), None
    else:
        path = Path(text)
        source, root = str(path), path.resolve().parent
    try:
        data = read_toml(path, "grid file") if is_path else parse_toml(raw.decode(), source)
    except TomlFileError as exc:
        raise GridFileError(str(exc)) from None
    if not is_path:
        data.setdefault("sweep", {}).setdefault("name", text)
    spec = SweepSpec.from_dict(data, source=source, root=root)
    if first_seed is not None:
        if seeds is not None and not isinstance(seeds, int):
            raise GridFileError(
                f"{source}: first_seed goes with a count of seeds, got seeds={seeds!r}"
            )
        spec = spec.with_first_seed(first_seed, seeds)
    elif seeds is not None:
        spec = spec.with_seeds(seeds)
    if duration is not None:
        spec = spec.replaced(duration=float(duration))
        spec.validate()  # RunConfig checks the duration
    if interface is not None:
        from gaavoid_cosim.experiments.config import INTERFACES

        if interface not in INTERFACES:
            raise GridFileError(
                f"{source}: interface = {interface!r}: must be one of {', '.join(INTERFACES)}"
            )
        spec = spec.replaced(interface=interface)
    return spec


# ----------------------------------------------------------------------------- one run


def _config_row(index: int, config: RunConfig) -> dict[str, Any]:
    """The :data:`CONFIG_COLUMNS` of a run (``run_id`` is left to the caller)."""
    row: dict[str, Any] = {"index": index, "run_id": None}
    for name in _FIELDS:
        value = getattr(config, name)
        if name == "weights":
            row["alpha"], row["beta"], row["gamma"] = value
        elif value is None or isinstance(value, bool | int | float):
            row[name] = value
        else:
            row[name] = str(value)
    return row


#: SHA-256 of files already hashed in this process: (path, mtime, size) -> hex digest.
_HASHED: dict[tuple[str, int, int], str] = {}


def _file_sha256(path: Path) -> str:
    """The file's SHA-256 (hex), hashed once per process and version of the file."""
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _HASHED:
        _HASHED[key] = _sha256(path)
    return _HASHED[key]


def plant_columns(config: RunConfig) -> dict[str, str | None]:
    """The :data:`PLANT_COLUMNS` of a run: which FMU and mapping file it opens.

    The mapping is the configured one (``plant_map``, or the one a reading
    generates), else the sidecar ``<stem>.map.toml`` beside the FMU when there
    is one (the plant adapter picks it up), else ``"none"``.  A file that
    cannot be read leaves its columns empty (the run's error says why).
    """
    from gaavoid_cosim.fmi.mapping import sidecar_path

    row: dict[str, str | None] = dict.fromkeys(PLANT_COLUMNS)
    if config.plant is None:
        return row
    fmu = Path(config.plant)
    try:
        row["plant_file"], row["plant_sha256"] = fmu.name, _file_sha256(fmu)
    except OSError:
        row["plant_file"] = fmu.name
    try:
        configured = config.plant_map_path()
    except (ValueError, OSError):
        return row
    mapping = Path(configured) if configured is not None else sidecar_path(fmu)
    if configured is None and not mapping.is_file():
        row["plant_map_file"] = row["plant_map_sha256"] = "none"
        return row
    row["plant_map_file"] = mapping.name
    try:
        row["plant_map_sha256"] = _file_sha256(mapping)
    except OSError:
        pass
    return row


def _one_line(text: str) -> str:
    return " | ".join(part.strip() for part in str(text).splitlines() if part.strip())


#: Key of a row that carries its run's stored log (bytes) from a worker; never written.
LOG_KEY = "_log"


def execute_run(
    index: int,
    config: RunConfig,
    ident: str,
    limits: RunLimits | None = None,
    keep_log: bool = True,
) -> dict[str, Any]:
    """Run one configuration and return its results row; never raises for a failed run.

    Parameters
    ----------
    index : int
        Position of the run in the grid.
    config : RunConfig
        What to run; ``config.plant`` should be a path already (no build in workers).
    ident : str
        The run's :func:`run_id` (from the values its spec sets).
    limits : RunLimits, optional
        Isolation, watchdog and wall-clock limit of the run; default ``RunLimits()``.
    keep_log : bool
        Also return the run's log (default), compressed
        (:func:`~gaavoid_cosim.experiments.runstore.stored_run_bytes`), under
        :data:`LOG_KEY` when it has frames.
    """
    from gaavoid_cosim.experiments.runner import run

    row: dict[str, Any] = {c: None for c in COLUMNS}
    row.update(_config_row(index, config))
    row["run_id"] = ident
    row["status"] = "ok"
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        row.update(plant_columns(config))
        result = run(config, limits=limits)
        # A run a signal stopped is not a result: it is not recorded (a resume runs it).
        interrupt.check(f"during run {index} (seed {config.seed}); it is not recorded")
        if result.error:
            row["status"], row["error"] = "failed", _one_line(f"plant fault: {result.error}")
        try:
            row.update(result.metrics().to_dict())
        except ValueError as exc:
            row["status"] = "failed"
            row["error"] = row["error"] or _one_line(f"metrics: {exc}")
        if keep_log and len(result.log):
            row[LOG_KEY] = stored_run_bytes(
                result.log, result.goal_time, result.exit_time, result.error
            )
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        row["status"], row["error"] = "failed", _one_line(f"{type(exc).__name__}: {exc}")
    row["wall_time"] = time.perf_counter() - t0
    return row


# ----------------------------------------------------------------------------- the file


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, float | np.floating):
        value = float(value)
        return repr(value) if math.isfinite(value) else ""
    return _one_line(str(value)) if isinstance(value, str) else str(value)


def _parse(column: str, text: str) -> Any:
    if text == "":
        return None
    kind = _TYPES[column]
    if kind is bool:
        if text not in ("true", "false"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text == "true"
    return kind(text)


def _checksum(fields_: Sequence[str]) -> str:
    """16 hex digits of the SHA-256 of a row's fields (all but the checksum), as written."""
    return hashlib.sha256("\x1f".join(fields_).encode("utf-8")).hexdigest()[:16]


def _row_line(row: Mapping[str, Any]) -> str:
    fields_ = [_format(row.get(c)) for c in COLUMNS[:-1]]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([*fields_, _checksum(fields_)])
    return buf.getvalue()


@dataclass(frozen=True)
class SweepResults:
    """The results table of a sweep.

    Attributes
    ----------
    spec : SweepSpec
        The sweep the rows belong to.
    rows : list of dict
        One row per recorded run (the newest row of each run), in grid order;
        keys are :data:`COLUMNS`.
    path : pathlib.Path or None
        The ``results.csv`` read or written.
    readings : dict or None
        Each reading the sweep names (a preset, a file) -> the options it
        stood for when the sweep started (``sweep.json``); None when the file
        predates that record.
    """

    spec: SweepSpec
    rows: list[dict[str, Any]]
    path: Path | None = None
    readings: dict[str, str] | None = None

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def complete(self) -> bool:
        """Every run of the grid has a row."""
        return len(self.rows) == len(self.spec)

    def ok(self) -> list[dict[str, Any]]:
        """Rows of runs that finished without error."""
        return [r for r in self.rows if r["status"] == "ok"]

    def failed(self) -> list[dict[str, Any]]:
        """Rows of runs that raised or whose plant faulted."""
        return [r for r in self.rows if r["status"] != "ok"]

    def column(self, name: str, rows: Sequence[Mapping[str, Any]] | None = None) -> np.ndarray:
        """One numeric column as floats (``None`` -> NaN)."""
        rows = self.rows if rows is None else rows
        return np.array([np.nan if r[name] is None else float(r[name]) for r in rows], dtype=float)

    def to_pandas(self) -> Any:
        """The results table as a ``pandas.DataFrame``: one row per run, :data:`COLUMNS`.

        The rows of :attr:`rows` in grid order, the columns in the order of
        ``results.csv`` (units as in its header); an undefined value is NaN or
        None.  Needs pandas (extra ``pandas``).

        Raises
        ------
        ImportError
            pandas is not installed (the message names the extra).
        """
        from gaavoid_cosim.core.optional import import_optional

        pd = import_optional("pandas", extra="pandas", feature="SweepResults.to_pandas()")
        return pd.DataFrame.from_records(self.rows, columns=list(COLUMNS))

    def comparable(self) -> list[dict[str, Any]]:
        """The rows without :data:`TIMING_COLUMNS` and the checksum (equal across executors)."""
        skip = (*TIMING_COLUMNS, CHECKSUM_COLUMN)  # the checksum covers the timings
        return [{k: v for k, v in r.items() if k not in skip} for r in self.rows]


def _sidecar(
    spec: SweepSpec,
    plant_sha: str | None,
    plant_map: dict[str, Any] | None = None,
    interfaces: dict[str, str | None] | None = None,
) -> dict[str, Any]:
    from importlib import metadata

    try:
        version = metadata.version("gaavoid-cosim")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
        version = None
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "package_version": version,
        "columns": list(COLUMNS),
        "runs": len(spec),
        "plant_sha256": plant_sha,
        "plant_map": plant_map,
        "readings": spec.reading_options(),
        "interfaces": interfaces,
        "seeds": spec.seed_block(),
        "sweep": spec.to_dict(),
    }


def _read_sidecar(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsFileError(
            f"{path} is missing: cannot tell which sweep {path.parent / RESULTS_NAME} belongs to"
        ) from None
    except (OSError, ValueError) as exc:
        raise ResultsFileError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ResultsFileError(f"{path} is not a sweep description (format {FORMAT!r})")
    if data.get("version") != FORMAT_VERSION:
        raise ResultsFileError(
            f"{path}: format version {data.get('version')!r}, this version reads {FORMAT_VERSION}"
        )
    if data.get("columns") != list(COLUMNS):
        raise ResultsFileError(
            f"{path}: written with other columns (another version of gaavoid); "
            "start a new sweep in another directory"
        )
    return data


def _iter_rows(path: Path, spec: SweepSpec) -> Iterator[tuple[int, dict[str, Any]]]:
    """``(line number, row)`` of every complete row of ``path``, read line by line.

    Every row is checked: its field count, each value's type, its checksum and
    that its run id is the grid's at its index.  A torn last line (no newline:
    a kill while writing it) is not yielded; :func:`_torn_tail` finds it.
    """
    header = ",".join(COLUMNS)
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed in the finally below
    except OSError as exc:
        raise ResultsFileError(f"cannot read {path}: {exc}") from None
    try:
        first = fh.readline()
        if not first.endswith(b"\n"):
            if first:
                raise ResultsFileError(f"{path} is corrupt: its header line is incomplete")
            raise ResultsFileError(f"{path} is corrupt: it is empty (no header)")
        if first.rstrip(b"\r\n") != header.encode():
            raise ResultsFileError(
                f"{path} is corrupt or not a sweep results file: its header is not the "
                f"{len(COLUMNS)} columns {COLUMNS[0]},{COLUMNS[1]},..."
            )
        n = len(spec)
        for lineno, raw in enumerate(fh, start=2):
            if not raw.endswith(b"\n"):
                return  # torn last line
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise ResultsFileError(
                    f"{path} is corrupt at line {lineno}: not UTF-8 text ({exc})"
                ) from None
            try:
                (fields_,) = list(csv.reader([text]))
            except (csv.Error, ValueError) as exc:
                raise ResultsFileError(f"{path} is corrupt at line {lineno}: {exc}") from None
            if len(fields_) != len(COLUMNS):
                raise ResultsFileError(
                    f"{path} is corrupt at line {lineno}: {len(fields_)} fields, "
                    f"expected {len(COLUMNS)}"
                )
            row = {}
            for column, value in zip(COLUMNS, fields_, strict=True):
                try:
                    row[column] = _parse(column, value)
                except ValueError as exc:
                    raise ResultsFileError(
                        f"{path} is corrupt at line {lineno}, column {column!r}: {exc}"
                    ) from None
            if fields_[-1] != _checksum(fields_[:-1]):
                raise ResultsFileError(
                    f"{path} line {lineno} (run {fields_[0]}) does not match its checksum: "
                    "a value in it was changed after it was written (edited by hand, or "
                    "corrupted); restore the file, or delete that line and resume to run "
                    "the run again"
                )
            ident, index = row["run_id"], row["index"]
            if not (isinstance(index, int) and 0 <= index < n and spec.run_id_at(index) == ident):
                raise ResultsFileError(
                    f"{path} line {lineno}: run {index} ({ident}) is not a run of sweep "
                    f"{spec.name!r} as described in {SIDECAR_NAME}"
                )
            if row["status"] not in ("ok", "failed"):
                raise ResultsFileError(
                    f"{path} is corrupt at line {lineno}: status {row['status']!r}"
                )
            yield lineno, row
    finally:
        fh.close()


def _torn_tail(path: Path) -> int | None:
    """Byte offset of a torn last line (no newline), or None."""
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        if size == 0:
            return None
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return None
        back = min(size, 1 << 16)
        while True:
            fh.seek(size - back)
            chunk = fh.read(back)
            at = chunk.rfind(b"\n")
            if at >= 0 or back == size:
                return size - back + at + 1
            back = min(size, back * 2)


def _read_rows(path: Path, spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """Every row of ``path`` by run id (the newest row of a run wins)."""
    return {row["run_id"]: row for _, row in _iter_rows(path, spec)}


def read_results(out_dir: str | os.PathLike[str]) -> SweepResults:
    """Read a sweep's results directory (``results.csv`` + ``sweep.json``).

    A torn last line (a kill while writing it) is ignored; anything else that
    does not parse is a :class:`ResultsFileError` naming the file and line.
    """
    out = Path(out_dir)
    csv_path = out / RESULTS_NAME
    if not csv_path.is_file():
        raise ResultsFileError(f"no sweep results in {out} ({RESULTS_NAME} is missing)")
    meta = _read_sidecar(out / SIDECAR_NAME)
    spec = SweepSpec.from_sidecar(meta["sweep"], str(out / SIDECAR_NAME))
    rows = _read_rows(csv_path, spec)
    ordered = sorted(rows.values(), key=lambda r: r["index"])
    return SweepResults(spec, ordered, csv_path, meta.get("readings"))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: Status of a run in the bytes :func:`_prepare` returns.
_NOT_RUN, _OK, _FAILED = 0, 1, 2


def _prepare(
    out: Path,
    spec: SweepSpec,
    plant_sha: str | None,
    resume: bool,
    overwrite: bool,
    plant_map: dict[str, Any] | None = None,
    interfaces: dict[str, str | None] | None = None,
) -> tuple[bytearray, Callable[[], None]]:
    """Check the results folder; one status byte per run of the grid, and what to write.

    Nothing is written here: the second value writes (or repairs) ``sweep.json``
    and the results file's header, and is called once the executor has started,
    so that a sweep whose executor cannot start leaves no file behind.
    """
    csv_path, side_path = out / RESULTS_NAME, out / SIDECAR_NAME
    status = bytearray(len(spec))
    exists = csv_path.exists() or side_path.exists()
    if exists and not (resume or overwrite):
        raise SweepError(
            f"{out} already holds sweep results: pass --resume (resume=True) to continue "
            "them, or --overwrite (overwrite=True) to start again"
        )
    again = "use another output directory, or --overwrite (overwrite=True)"
    if exists and resume:
        meta = _read_sidecar(side_path)
        if _identity(meta["sweep"]) != _identity(spec.to_dict()):
            old = SweepSpec.from_sidecar(meta["sweep"], str(side_path))
            diff = _spec_difference(old, spec)
            raise ResultsFileError(f"{out} holds results of a different sweep ({diff}); {again}")
        if plant_sha and meta.get("plant_sha256") and meta["plant_sha256"] != plant_sha:
            raise ResultsFileError(
                f"{out} was computed with another plant FMU (sha256 {meta['plant_sha256'][:12]}…, "
                f"now {plant_sha[:12]}…); mixing them would mix two models: {again}"
            )
        now_readings = spec.reading_options()
        old_readings = meta.get("readings")
        if old_readings is None and any(o != "today" for o in now_readings.values()):
            raise ResultsFileError(
                f"{out} does not record what its readings ({', '.join(now_readings)}) stood for "
                f"(written by an earlier version): {again}"
            )
        for name, options in now_readings.items():
            if old_readings is not None and old_readings.get(name, options) != options:
                raise ResultsFileError(
                    f"{out} was computed with reading {name!r} = {old_readings[name]!r}; it is "
                    f"now {options!r} (mixing them would mix two readings): {again}"
                )
        old_map = meta.get("plant_map") or None
        if (old_map or {}).get("sha256") != (plant_map or {}).get("sha256"):
            was = f"mapping {old_map['path']}" if old_map else "no mapping"
            now = f"mapping {plant_map['path']}" if plant_map else "no mapping"
            raise ResultsFileError(
                f"{out} was computed with {was}, this sweep uses {now} (a different plant "
                f"mapping is a different plant): {again}"
            )
        if not csv_path.exists():
            return status, lambda: _write_header(csv_path)
        for _, row in _iter_rows(csv_path, spec):
            status[row["index"]] = _OK if row["status"] == "ok" else _FAILED
        torn_at = _torn_tail(csv_path)

        def repair() -> None:
            if torn_at is not None:
                with open(csv_path, "r+b") as fh:
                    fh.truncate(torn_at)
                    os.fsync(fh.fileno())

        return status, repair
    sidecar = _sidecar(spec, plant_sha, plant_map, interfaces)

    def create() -> None:
        out.mkdir(parents=True, exist_ok=True)
        with written(side_path) as tmp:
            tmp.write_text(json.dumps(sidecar, indent=2) + "\n")
        _write_header(csv_path)

    return status, create


def _plant_map(
    plant_map: str | os.PathLike[str] | None,
) -> tuple[Path | None, dict[str, Any] | None]:
    """The mapping file's path and its record for ``sweep.json`` (validated first)."""
    if plant_map is None:
        return None, None
    from gaavoid_cosim.fmi.mapping import MappingError, load_mapping

    path = Path(plant_map).resolve()
    try:
        load_mapping(path)
    except MappingError as exc:
        raise SweepError(str(exc)) from None
    text = path.read_text(encoding="utf-8")
    return path, {"path": str(path), "sha256": _sha256(path), "text": text}


def _interfaces(spec: SweepSpec, plant: Path | None) -> dict[str, str | None]:
    """Each interface the runs ask for -> the one they step on ``plant`` (None: not known).

    An interface the plant lacks is refused here, before any run, naming the
    FMU and what it offers.  When the grid names its plants, or the FMU cannot
    be read (``"auto"``), each run opens (and refuses) its own.
    """
    from gaavoid_cosim.experiments.runner import interface_of
    from gaavoid_cosim.fmi.plant import PlantError

    out: dict[str, str | None] = {}
    for asked in spec.interfaces():
        if plant is None:
            out[asked] = None
            continue
        try:
            out[asked] = interface_of(plant, asked)
        except PlantError as exc:
            if asked == "auto":  # an unreadable FMU: each run reports it (a failed row)
                out[asked] = None
                continue
            raise SweepError(f"sweep {spec.name!r}, interface = {asked!r}: {exc}") from None
    return out


def holds_results_of(out_dir: str | os.PathLike[str], spec: SweepSpec) -> bool:
    """Whether ``out_dir``'s results are runs of ``spec`` as it stands now.

    The same grid (name, base, axes) and every reading it names still
    standing for the same options: what a resume of ``spec`` into
    ``out_dir`` requires (it refuses otherwise, saying why).  Results written by
    another version of the package, with other columns (a field added to
    :class:`RunConfig`, such as ``interface``), are not: False.
    """
    try:
        meta = json.loads((Path(out_dir) / SIDECAR_NAME).read_text())
    except (OSError, ValueError):
        meta = None
    if isinstance(meta, dict) and meta.get("format") == FORMAT:
        if meta.get("version") != FORMAT_VERSION or meta.get("columns") != list(COLUMNS):
            return False
    old = read_results(out_dir)
    return (
        _identity(old.spec.to_dict()) == _identity(spec.to_dict())
        and old.readings == spec.reading_options()
    )


def _identity(spec_dict: Mapping[str, Any]) -> dict[str, Any]:
    """What makes two sweeps the same (the description is free text)."""
    return {k: spec_dict.get(k) for k in ("name", "base", "grid")}


def _append_row(fh: Any, path: Path, line: bytes) -> None:
    """Append one whole row to the open results file, or leave the file as it was.

    A write that fails part-way (a full disk) is cut back to the end of the last
    whole row, so ``--resume`` finds the rows before it, and the error names the
    file (:class:`~gaavoid_cosim.experiments.outfolder.OutputWriteError`).
    """
    start = fh.seek(0, os.SEEK_END)
    try:
        done = 0
        while done < len(line):
            done += fh.write(line[done:])
        os.fsync(fh.fileno())
    except OSError as exc:
        try:
            os.ftruncate(fh.fileno(), start)
        except OSError:
            pass  # the reader skips a torn last line too
        raise OutputWriteError(path, exc) from None


def _write_header(path: Path) -> None:
    with written(path) as tmp, open(tmp, "w", newline="") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _spec_difference(old: SweepSpec, new: SweepSpec) -> str:
    a, b = old.to_dict(), new.to_dict()
    for key in ("name", "base", "grid"):
        if a[key] != b[key]:
            if key == "grid":
                ka, kb = dict(a["grid"]), dict(b["grid"])
                for axis in sorted(set(ka) | set(kb)):
                    if ka.get(axis) != kb.get(axis):
                        what = f"grid axis {axis!r}: {ka.get(axis)} there, {kb.get(axis)} here"
                        if axis == "seed" and ka.get(axis) and kb.get(axis):
                            first = old.seed_block()["first_seed"], new.seed_block()["first_seed"]
                            what += f" (first seed {first[0]} there, {first[1]} here)"
                        return what
                return "grid axes in another order"
            if key == "base":
                keys = sorted(set(a["base"]) | set(b["base"]))
                changed = [k for k in keys if a["base"].get(k) != b["base"].get(k)]
                return "; ".join(
                    f"{k}: {a['base'].get(k)!r} there, {b['base'].get(k)!r} here" for k in changed
                )
            return f"{key}: {a[key]!r} there, {b[key]!r} here"
    return "description"


# ----------------------------------------------------------------------------- running


def _failed_row(index: int, config: Any, ident: str, exc: BaseException) -> dict[str, Any]:
    row: dict[str, Any] = {c: None for c in COLUMNS}
    if isinstance(config, RunConfig):
        row.update(_config_row(index, config))
    else:
        row["index"] = index
    row.update(run_id=ident, status="failed", error=_one_line(f"{type(exc).__name__}: {exc}"))
    return row


def _drive(
    tasks: Iterable[tuple[Any, ...]],
    executor: Executor,
    on_row: Callable[[dict[str, Any]], None],
) -> None:
    """Run ``tasks`` on the executor, calling ``on_row`` as each finishes (in completion order).

    ``tasks`` is consumed lazily: only the tasks in flight are held.
    """
    inflight: dict[int, tuple[Any, ...]] = {}

    def pulled() -> Iterator[tuple[Any, ...]]:
        for i, task in enumerate(tasks):
            inflight[i] = task
            yield task

    for i, value in executor.imap_unordered(execute_run, pulled()):
        task = inflight.pop(i)
        failed = isinstance(value, TaskFailed)
        on_row(_failed_row(task[0], task[1], task[2], value.error) if failed else value)


@dataclass(frozen=True)
class SweepSummary:
    """What :func:`execute_sweep` did, without the rows (they are in :attr:`path`).

    Attributes
    ----------
    spec : SweepSpec
        The grid.
    path : pathlib.Path
        The ``results.csv``.
    recorded : int
        Runs with a row (earlier ones included, on resume).
    failed : int
        Of those, runs whose newest row failed.
    ran : int
        Runs run by this call.
    outcomes : dict of str to int
        Of the runs this call ran and finished (``status = "ok"``): how many
        ended each way (:data:`~gaavoid_cosim.experiments.metrics.OUTCOMES`).
    wall_contact_runs : int
        Of those, runs with at least one wall contact.
    """

    spec: SweepSpec
    path: Path
    recorded: int
    failed: int
    ran: int
    outcomes: dict[str, int] = field(default_factory=dict)
    wall_contact_runs: int = 0

    @property
    def complete(self) -> bool:
        """Every run of the grid has a row."""
        return self.recorded == len(self.spec)


def execute_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str] | None = None,
    *,
    jobs: int = 1,
    dask: bool = False,
    dask_scheduler: str | None = None,
    executor: cf.Executor | None = None,
    resume: bool = False,
    overwrite: bool = False,
    retry_failed: bool = False,
    plant: str | os.PathLike[str] | None = None,
    plant_map: str | os.PathLike[str] | None = None,
    limits: RunLimits | None = None,
    progress: bool = True,
    keep_logs: bool = True,
) -> SweepSummary:
    """Run the grid into ``out_dir/results.csv``, holding one byte per run in memory.

    The parameters are those of :func:`run_sweep`; the rows are not collected
    (read them with :func:`read_results`).
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise SweepError(f"jobs must be an integer >= 1, got {jobs!r}")
    if resume and overwrite:
        raise SweepError("resume and overwrite exclude each other")
    if dask and dask_scheduler:
        raise SweepError("give either dask (a new LocalCluster) or dask_scheduler, not both")
    if limits is not None and not isinstance(limits, RunLimits):
        raise SweepError(f"limits must be a RunLimits, got {limits!r}")
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_ROOT / spec.name
    axes = dict(spec.grid)
    names_plant = "plant" in axes or dict(spec.base).get("plant") is not None
    takes_default = "plant" not in axes and dict(spec.base).get("plant") is None
    if plant is None and takes_default:
        from gaavoid_cosim.experiments.runner import default_plant_path

        plant = default_plant_path()
    plant_path = None if plant is None else Path(plant).resolve()
    if plant_path is not None and not plant_path.is_file():
        raise SweepError(f"plant FMU {plant_path} does not exist")
    plant_sha = _sha256(plant_path) if plant_path is not None and not names_plant else None
    map_path, map_record = _plant_map(plant_map)
    if map_record is None and plant_path is not None and not names_plant:
        from gaavoid_cosim.fmi.mapping import sidecar_path

        side = sidecar_path(plant_path)  # picked up by the plant adapter: record it too
        map_record = _plant_map(side)[1] if side.is_file() else None

    interfaces = _interfaces(spec, plant_path if not names_plant else None)
    # The pool or the cluster starts before anything is written, the folder's lock and
    # manifest included: a sweep whose executor cannot start (a Dask cluster that does
    # not come up, a scheduler out of reach) leaves the folder as it was, and the same
    # command can simply be given again.
    runner = Executor(jobs, dask=dask, dask_scheduler=dask_scheduler, executor=executor)
    try:
        runner.start()
    except ExecutorError as exc:
        runner.close(wait=False)
        raise SweepError(str(exc)) from None
    except BaseException:
        runner.close(wait=False)
        raise
    # The folder is this sweep's for its whole life: a second sweep into it is refused
    # (experiments.outfolder); its own results are kept for --resume and replaced by
    # --overwrite, anything else in it is refused.
    earlier: Literal["replace", "keep"] = "replace" if overwrite else "keep"
    try:
        produces = (RESULTS_NAME, SIDECAR_NAME, LOG_PATTERN)
        with OutputFolder(out, "sweep", produces, earlier=earlier) as folder:
            folder.add([SIDECAR_NAME, RESULTS_NAME])
            summary = _run_grid(
                spec,
                out,
                (plant_sha, map_record, interfaces, plant_path, map_path),
                resume=resume,
                overwrite=overwrite,
                retry_failed=retry_failed,
                limits=limits,
                runner=runner,
                progress=progress,
                keep_logs=keep_logs,
            )
            folder.finish("failed" if summary.failed else "complete")
    except BaseException:
        runner.close(wait=False)  # a refused folder, a bad results file (closing twice is a no-op)
        raise
    return summary


def _run_grid(
    spec: SweepSpec,
    out: Path,
    plant: tuple[Any, ...],
    *,
    resume: bool,
    overwrite: bool,
    retry_failed: bool,
    limits: RunLimits | None,
    runner: Executor,
    progress: bool,
    keep_logs: bool = True,
) -> SweepSummary:
    """The body of :func:`execute_sweep`, once the folder's lock is held."""
    plant_sha, map_record, interfaces, plant_path, map_path = plant
    status, write_files = _prepare(out, spec, plant_sha, resume, overwrite, map_record, interfaces)
    write_files()  # the executor has started
    counts = {"ran": 0, "failed": status.count(_FAILED), "walls": 0}
    outcomes: dict[str, int] = {}
    invalid: list[dict[str, Any]] = []

    def tasks() -> Iterator[tuple[Any, ...]]:
        for i, ident in spec.iter_runs():
            if status[i] == _OK or (status[i] == _FAILED and not retry_failed):
                continue
            try:
                config = spec.config_at(i)
            except GridFileError as exc:  # a combination of valid values that is not valid
                invalid.append(_failed_row(i, None, ident, exc))
                continue
            if config.plant is None:
                extra: dict[str, Any] = (
                    {"plant_map": map_path} if config.plant_map is None and map_path else {}
                )
                config = dataclasses.replace(config, plant=plant_path, **extra)
            if not keep_logs:
                yield (i, config, ident, limits, False)
            else:
                yield (i, config, ident) if limits is None else (i, config, ident, limits)

    skipped = status.count(_OK) + (0 if retry_failed else status.count(_FAILED))
    todo = len(spec) - skipped
    bar = progress_bar(len(spec), spec.name, initial=len(spec) - todo, enabled=progress)
    results_path = out / RESULTS_NAME
    # Unbuffered: a row is on disk whole, or (a full disk) not at all.
    with open(results_path, "ab", buffering=0) as fh:

        def record(row: dict[str, Any]) -> None:
            interrupt.check("between two runs of the sweep")  # the row waits for a resume
            stored = row.pop(LOG_KEY, None)
            if stored is not None:  # the log first: a recorded row has its log
                with written(out / log_name(row["index"])) as tmp:
                    tmp.write_bytes(stored)
            _append_row(fh, results_path, _row_line(row).encode("utf-8"))
            i = row["index"]
            was = status[i]
            status[i] = _OK if row["status"] == "ok" else _FAILED
            counts["failed"] += (status[i] == _FAILED) - (was == _FAILED)
            counts["ran"] += 1
            if row["status"] == "ok":
                outcome = str(row.get("outcome"))
                outcomes[outcome] = outcomes.get(outcome, 0) + 1
                counts["walls"] += bool(row.get("wall_contacts"))
            if row["status"] != "ok":
                bar.set_postfix(failed=counts["failed"])
                if progress:
                    bar.write(
                        f"run {row['index']} (seed {row['seed']}) failed: {row['error']}",
                        file=sys.stderr,
                    )
            bar.update(1)

        def rows() -> Iterator[tuple[Any, ...]]:
            for task in tasks():
                while invalid:
                    record(invalid.pop())
                yield task
            while invalid:
                record(invalid.pop())

        finished = False
        try:
            _drive(rows(), runner, record)
            finished = True
        except ExecutorError as exc:
            raise SweepError(str(exc)) from None
        finally:
            # Join the workers after a normal end; an interrupted sweep does not wait.
            runner.close(wait=finished)
            bar.close()
    recorded = len(status) - status.count(_NOT_RUN)
    return SweepSummary(
        spec,
        out / RESULTS_NAME,
        recorded,
        counts["failed"],
        counts["ran"],
        outcomes,
        counts["walls"],
    )


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str] | None = None,
    *,
    jobs: int = 1,
    dask: bool = False,
    dask_scheduler: str | None = None,
    executor: cf.Executor | None = None,
    resume: bool = False,
    overwrite: bool = False,
    retry_failed: bool = False,
    plant: str | os.PathLike[str] | None = None,
    plant_map: str | os.PathLike[str] | None = None,
    limits: RunLimits | None = None,
    progress: bool = True,
    keep_logs: bool = True,
) -> SweepResults:
    """Run every configuration of ``spec`` and record one row per finished run.

    Parameters
    ----------
    spec : SweepSpec
        The grid.
    out_dir : path, optional
        Results directory; default ``runs/sweeps/<spec.name>``.
    jobs : int
        Worker processes (1: serial in this process); with ``dask``, the
        LocalCluster's worker count.
    dask : bool
        Start a ``distributed.LocalCluster`` (processes, one thread each).
    dask_scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing Dask scheduler to join.
    executor : concurrent.futures.Executor, optional
        Any executor to use instead (it is not shut down here).
    resume : bool
        Continue the results in ``out_dir``: skip recorded runs.  They must be
        of the same sweep (checked against ``sweep.json``) and plant, and every
        row must match its checksum.
    overwrite : bool
        Discard results already in ``out_dir``.
    retry_failed : bool
        With ``resume``, run again the runs recorded as failed.
    plant : path, optional
        FMU used where the spec names none; default the reference plant,
        built once here if missing (never in the workers).
    plant_map : path, optional
        Mapping file (``fmu/README.md``) for the runs that take ``plant``
        (those whose grid names neither a plant nor a mapping); validated
        here, recorded in ``sweep.json`` (path, sha256 and text), and a
        resume with another mapping is refused.
    limits : RunLimits, optional
        Isolation, per-step watchdog and per-run wall-clock limit of every
        run; default ``RunLimits()``.  A run stopped by them is a failed row.
    progress : bool
        Show a progress bar with ETA on stderr.
    keep_logs : bool
        Keep each recorded run's log, compressed, as ``out_dir/log-INDEX.npz``
        (module docstring, *Logs*), for rescoring without rerunning.

    Returns
    -------
    SweepResults
        All rows, in grid order (read back from the results file; for very
        large grids use :func:`execute_sweep`, which keeps no rows).

    Raises
    ------
    SweepError
        Results of another sweep in ``out_dir``, a corrupt results file,
        an unreachable Dask scheduler, bad options.
    """
    summary = execute_sweep(
        spec,
        out_dir,
        jobs=jobs,
        dask=dask,
        dask_scheduler=dask_scheduler,
        executor=executor,
        resume=resume,
        overwrite=overwrite,
        retry_failed=retry_failed,
        plant=plant,
        plant_map=plant_map,
        limits=limits,
        progress=progress,
        keep_logs=keep_logs,
    )
    return read_results(summary.path.parent)


def sweep(
    grid_or_name: str | os.PathLike[str] | SweepSpec | Mapping[str, Any],
    *,
    jobs: int = 1,
    dask: bool = False,
    dask_scheduler: str | None = None,
    out: str | os.PathLike[str] | None = None,
    seeds: int | Sequence[int] | None = None,
    first_seed: int | None = None,
    interface: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    plant: str | os.PathLike[str] | None = None,
    plant_map: str | os.PathLike[str] | None = None,
    limits: RunLimits | None = None,
    progress: bool = True,
    keep_logs: bool = True,
) -> SweepResults:
    """Run a grid of runs into one resumable results table.

    Parameters
    ----------
    grid_or_name : str, path, SweepSpec or mapping
        A named sweep (``"table3"``, ``"table5"``, ``"alpha"``; see
        :func:`list_sweeps`), a sweep TOML file, a :class:`SweepSpec`, or the
        TOML's content as a dict (``{"sweep": {...}, "base": {...}, "grid": {...}}``,
        schema in ``docs/sweeps.md``).
    jobs : int
        Worker processes (1: serial, in this process).  With more than one,
        call this under ``if __name__ == "__main__":`` (it refuses otherwise).
    dask : bool
        Run on a new Dask ``LocalCluster`` of ``jobs`` worker processes.
    dask_scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler to use instead.
    out : path, optional
        Results folder; default ``runs/sweeps/<name>``.
    seeds : int or sequence of int, optional
        Replace the grid's seeds: ``n`` means seeds ``0 .. n-1`` (from
        ``first_seed`` when it is given).
    first_seed : int, optional
        Start the seeds here: ``first_seed .. first_seed + n - 1``, ``n`` from
        ``seeds`` or the grid's seed count (recorded in ``sweep.json``; a
        resume with another first seed is refused).
    interface : {"auto", "me", "cs"}, optional
        The FMI interface of every run, replacing the grid's (recorded in
        ``sweep.json`` with the interface it steps on the plant).
    resume, overwrite : bool
        Continue the results already in ``out`` / discard them.
    plant : path, optional
        FMU for the runs that name none; default the reference plant.
    plant_map : path, optional
        Mapping file for those runs (recorded in ``sweep.json``).
    limits : RunLimits, optional
        Isolation, watchdog and wall-clock limit of every run.
    progress : bool
        Show a progress bar on stderr.
    keep_logs : bool
        Keep each run's log, compressed, in ``out`` (``log-INDEX.npz``) for rescoring.

    Returns
    -------
    SweepResults
        Every row (configuration, status, metrics), in grid order; also in
        ``out/results.csv``.
    """
    if isinstance(grid_or_name, SweepSpec):
        spec = grid_or_name
    elif isinstance(grid_or_name, Mapping):
        spec = SweepSpec.from_dict(grid_or_name, source="sweep()")
    else:
        spec = load_sweep(grid_or_name)
    if first_seed is not None:
        if seeds is not None and not isinstance(seeds, int):
            raise GridFileError(f"first_seed goes with a count of seeds, got seeds={seeds!r}")
        spec = spec.with_first_seed(first_seed, seeds)
    elif seeds is not None:
        spec = spec.with_seeds(seeds)
    if interface is not None:
        spec = spec.replaced(interface=interface)
        spec.validate()
    return run_sweep(
        spec,
        out,
        jobs=jobs,
        dask=dask,
        dask_scheduler=dask_scheduler,
        resume=resume,
        overwrite=overwrite,
        plant=plant,
        plant_map=plant_map,
        limits=limits,
        progress=progress,
        keep_logs=keep_logs,
    )


# ----------------------------------------------------------------------------- benchmark


def bench_sweep(
    sweep: str = "table3",
    *,
    seeds: int | None = None,
    duration: float | None = None,
    jobs: int = 2,
    plant: str | os.PathLike[str] | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
    interface: str | None = None,
) -> dict[str, float]:
    """Time one sweep serially, in a ``jobs``-process pool and on a ``jobs``-worker LocalCluster.

    Each executor runs the whole sweep once, into its own directory; the wall
    times include starting the pool or the cluster.  Prints the times, the
    ratios to the serial run, and whether the three tables are equal.

    Parameters
    ----------
    sweep : str
        Named sweep or grid file (default ``"table3"``, 150 runs).
    seeds, duration : optional
        Overrides, as for ``gaavoid sweep``.
    jobs : int
        Workers of the pool and of the cluster.
    plant : path, optional
        FMU; default the reference plant (built once, before timing).
    out_dir : path, optional
        Where the three results directories go; default a temporary directory.
    progress : bool
        Show progress bars on stderr.
    interface : {"auto", "me", "cs"}, optional
        The FMI interface of every run (default: the sweep's own, ``"auto"``).

    Returns
    -------
    dict
        ``{"serial": s, "pool": s, "dask": s, "runs": n, "identical": 0/1}``.
    """
    import tempfile

    from gaavoid_cosim.experiments.runner import default_plant_path

    spec = load_sweep(sweep, seeds=seeds, duration=duration, interface=interface)
    plant = Path(plant) if plant is not None else default_plant_path()
    cases: list[tuple[str, dict[str, Any]]] = [
        ("serial", {"jobs": 1}),
        ("pool", {"jobs": jobs}),
        ("dask", {"jobs": jobs, "dask": True}),
    ]
    labels = {
        "serial": "--jobs 1 (serial)",
        "pool": f"--jobs {jobs} (process pool)",
        "dask": f"--dask, LocalCluster {jobs} workers",
    }
    times: dict[str, float] = {}
    tables = {}
    with tempfile.TemporaryDirectory(prefix="gaavoid-bench-") as tmp:
        root = Path(out_dir) if out_dir is not None else Path(tmp)
        for name, options in cases:
            t0 = time.perf_counter()
            res = run_sweep(
                spec, root / name, overwrite=True, plant=plant, progress=progress, **options
            )
            times[name] = time.perf_counter() - t0
            tables[name] = res.comparable()
    identical = tables["serial"] == tables["pool"] == tables["dask"]
    n = len(spec)
    stepped = ", ".join(
        f"{asked} -> {ran}" for asked, ran in _interfaces(spec, plant.resolve()).items()
    )
    print(
        f"sweep {spec.name}: {n} runs, {os.cpu_count()} cores on this machine, interface {stepped}"
    )
    print(f"{'executor':36s} {'wall s':>8s} {'runs/s':>8s} {'vs serial':>10s}")
    for name, _ in cases:
        print(
            f"{labels[name]:36s} {times[name]:8.2f} {n / times[name]:8.2f} "
            f"{times['serial'] / times[name]:9.2f}x"
        )
    print(f"same numbers on all three executors: {'yes' if identical else 'NO'}")
    verdict = "met" if times["pool"] <= 30.0 else "missed"
    print(f"target: {n} runs in <= 30 s on {jobs} workers: {times['pool']:.1f} s, {verdict}")
    return {**times, "runs": float(n), "identical": float(identical)}
