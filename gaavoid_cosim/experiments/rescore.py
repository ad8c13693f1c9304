"""Rescoring a stored sweep: its metric columns computed again from the kept logs.

Every metric of a sweep's ``results.csv`` is a function of the run's per-frame
log, the scenario and how the run ended
(:func:`~gaavoid_cosim.experiments.metrics.compute_metrics`), and a sweep
keeps each run's log (``log-INDEX.npz``,
:mod:`~gaavoid_cosim.experiments.runstore`).  :func:`rescore` reads them back
and writes a new sweep folder whose rows are the old ones with the metric
columns computed again -- under the metric options of another reading (the
form of Eq. 10: ``control_error``, ``control_error_reference``,
``control_error_brake``), or under the runs' own reading, which reproduces
``results.csv`` exactly (tested).  Nothing is co-simulated.

The new folder is a sweep folder like any other (``read_results`` and the
reports read it); its ``sweep.json`` is the old one plus a ``rescored``
record naming the source folder and the metric options.  The configuration
columns (``reading`` among them) still name the runs as they were run: the
metric options change the scoring, not the run.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Literal

from gaavoid_cosim.experiments.metrics import compute_metrics
from gaavoid_cosim.experiments.outfolder import OutputFolder, written
from gaavoid_cosim.experiments.readings import METRIC_OPTIONS, Reading, ReadingError, load_reading
from gaavoid_cosim.experiments.runstore import log_name, read_stored_run
from gaavoid_cosim.experiments.sweep import (
    COLUMNS,
    METRIC_COLUMNS,
    RESULTS_NAME,
    SIDECAR_NAME,
    SweepError,
    SweepResults,
    _row_line,
    read_results,
)

__all__ = ["RESCORED_SUFFIX", "rescore", "rescore_rows", "scoring_reading"]

#: Default output folder of :func:`rescore`: the source folder's name plus this.
RESCORED_SUFFIX = "-rescored"


def scoring_reading(reading: str | os.PathLike[str] | Reading | None) -> Reading | None:
    """The metric options a rescoring applies (None: each run's own).

    Raises
    ------
    SweepError
        The reading sets an option that changes the run itself (it cannot be
        had without rerunning), or is not a valid reading.
    """
    if reading is None:
        return None
    try:
        parsed = load_reading(reading)
    except ReadingError as exc:
        raise SweepError(f"--reading: {exc}") from None
    run_side = parsed.run_options()
    if not run_side.is_default:
        given = reading.spec if isinstance(reading, Reading) else os.fspath(reading)
        raise SweepError(
            f"--reading {given}: "
            f"rescoring applies only the metric options ({', '.join(METRIC_OPTIONS)}); it also "
            f"sets {run_side.spec}, which changes the run itself: run the sweep again with it"
        )
    return parsed


def rescore_rows(
    results: SweepResults, folder: str | os.PathLike[str], scoring: Reading | None = None
) -> list[dict[str, Any]]:
    """The rows of ``results`` with their metric columns computed again from the logs.

    Parameters
    ----------
    results : SweepResults
        The sweep as read (:func:`~gaavoid_cosim.experiments.sweep.read_results`).
    folder : path
        The folder holding its ``log-INDEX.npz`` files.
    scoring : Reading, optional
        Metric options replacing every run's own (those it leaves out take
        today's value); None scores each run under its own reading.

    Raises
    ------
    SweepError
        A run with frames whose log is missing or damaged (named), e.g. a
        sweep run before logs were kept or with ``--no-logs``.
    """
    folder = Path(folder)
    out = []
    for row in results.rows:
        path = folder / log_name(row["index"])
        if row.get("frames") is None and row["status"] != "ok":
            out.append(dict(row))  # never scored (no frame, or it failed before): kept as it is
            continue
        if not path.is_file():
            if row["status"] == "ok" or row.get("frames"):
                raise SweepError(
                    f"{path} is missing: run {row['index']} ({row['run_id']}) has no stored log "
                    "(a sweep run before logs were kept, or with --no-logs); run the sweep "
                    "again to rescore it"
                )
            out.append(dict(row))  # a run that ended before its first frame: nothing to score
            continue
        try:
            stored = read_stored_run(path)
        except ValueError as exc:
            raise SweepError(str(exc)) from None
        if len(stored.log) != row["frames"]:
            raise SweepError(
                f"{path} holds {len(stored.log)} frames but run {row['index']}'s row has "
                f"{row['frames']}: the log is not that row's run; run the sweep again to rescore it"
            )
        config = results.spec.config_at(row["index"])
        own = config.resolved_reading()
        reading = (
            own
            if scoring is None
            else Reading(own.run_options().values + scoring.metric_options().values)
        )
        try:
            metrics = compute_metrics(
                stored.log,
                config.scenario_object(),
                stored.goal_time,
                exit_time=stored.exit_time,
                error=stored.error,
                control_error_form=reading.control_error_form(),
            ).to_dict()
        except ValueError as exc:
            if row["status"] != "ok":  # it could not be scored when it ran either
                out.append(dict(row))
                continue
            raise SweepError(f"{path}: cannot score run {row['index']}: {exc}") from None
        new = dict(row)
        new.update({c: metrics[c] for c in METRIC_COLUMNS})
        out.append(new)
    return out


def rescore(
    source: str | os.PathLike[str],
    reading: str | os.PathLike[str] | Reading | None = None,
    out: str | os.PathLike[str] | None = None,
    *,
    overwrite: bool = False,
) -> SweepResults:
    """Score a stored sweep again from its logs, into a new sweep folder.

    Parameters
    ----------
    source : path
        A sweep folder (``results.csv``, ``sweep.json``, ``log-INDEX.npz``).
    reading : str, path or Reading, optional
        A reading of metric options only (e.g. ``"control_error=reference"``);
        None: each run's own reading (reproduces ``results.csv``).
    out : path, optional
        The new folder; default ``SOURCE-rescored``.  It must be new or empty
        unless ``overwrite``.
    overwrite : bool
        Replace an earlier rescoring in ``out``.

    Returns
    -------
    SweepResults
        The rescored rows, in grid order (also ``out/results.csv``).

    Raises
    ------
    SweepError
        Not a sweep folder, a reading that changes the runs, a missing log.
    """
    src = Path(source)
    scoring = scoring_reading(reading)
    results = read_results(src)
    rows = rescore_rows(results, src, scoring)
    dest = Path(out) if out is not None else src.with_name(src.name + RESCORED_SUFFIX)
    if dest.resolve() == src.resolve():
        raise SweepError(f"--out {dest}: the rescoring cannot replace the sweep it reads")
    meta = json.loads((src / SIDECAR_NAME).read_text())
    meta["rescored"] = {
        "from": str(src),
        "metric_options": "own" if scoring is None else scoring.metric_options().spec,
    }
    earlier: Literal["replace", "refuse"] = "replace" if overwrite else "refuse"
    with OutputFolder(dest, "rescore", (RESULTS_NAME, SIDECAR_NAME), earlier=earlier) as folder:
        with written(dest / SIDECAR_NAME) as tmp:
            tmp.write_text(json.dumps(meta, indent=2) + "\n")
        with written(dest / RESULTS_NAME) as tmp:
            with open(tmp, "w", newline="") as fh:
                fh.write(",".join(COLUMNS) + "\n")
                for row in rows:
                    fh.write(_row_line(row))
        folder.add([SIDECAR_NAME, RESULTS_NAME])
        folder.finish("complete")
    return read_results(dest)
