"""What one co-simulated run produced, and how it is measured and saved."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.world import Scenario

if TYPE_CHECKING:
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.metrics import RunMetrics

__all__ = ["RunResult", "config_record", "save_runs"]


@dataclass(frozen=True)
class RunResult:
    """Everything one run produced.

    Attributes
    ----------
    log : RunLog
        Per-frame signals (columns and units: :data:`gaavoid_cosim.core.runlog.COLUMNS`).
    scenario : Scenario
        The scenario that was run.
    seed : int
        The seed of the world and the planner.
    goal_time : float or None
        Time the goal box was reached, s; ``None`` if it was not.
    wall_time : float
        Wall-clock duration of the run, s.
    plant : object
        What was stepped (:class:`gaavoid_cosim.fmi.plant.PlantInfo` for an FMU).
    error : str or None
        The plant fault that ended the run early, if any.
    config : RunConfig or None
        The configuration run, when the run came from one.
    plant_model : dict or None
        What the paper's stack was told about the plant (kinematic class,
        rollout model and where each came from,
        :meth:`gaavoid_cosim.experiments.identify.PlantModel.record`); None
        when the run used another controller.
    interrupted : str or None
        The signal that stopped the run between two frames (``"SIGINT"``,
        ``"SIGTERM"``); :attr:`error` then says at which frame.
    exit_time : float or None
        Time of the first frame whose robot centre was outside the plane, s:
        the run ended there, a failure; ``None`` if it stayed inside.
    """

    log: RunLog
    scenario: Scenario
    seed: int
    goal_time: float | None
    wall_time: float
    plant: Any
    error: str | None = None
    config: RunConfig | None = None
    plant_model: dict[str, Any] | None = None
    interrupted: str | None = None
    exit_time: float | None = None

    @property
    def reached_goal(self) -> bool:
        """True when the goal box was reached within the scenario's timeout."""
        return self.goal_time is not None and self.goal_time <= self.scenario.run.timeout

    def metrics(self) -> RunMetrics:
        """The run's metrics (success, travel time, contacts, control errors, ...).

        Raises
        ------
        ValueError
            When the log holds no frame (the plant failed at reset: see
            :attr:`error`).
        """
        from gaavoid_cosim.experiments.metrics import compute_metrics

        if len(self.log) == 0 and self.error:
            raise ValueError(f"the run has no frame to measure: {self.error}")
        # The reading's control_error options choose the form of Eq. 10 (docs/fidelity.md).
        reading = self.config.resolved_reading() if self.config is not None else None
        return compute_metrics(
            self.log,
            self.scenario,
            self.goal_time,
            exit_time=self.exit_time,
            error=self.error,
            control_error_form=None if reading is None else reading.control_error_form(),
        )

    def describe(self) -> dict[str, Any]:
        """The metrics as a JSON-ready dict, with the configuration and the error."""
        metrics: dict[str, Any] = self.metrics().to_dict() if len(self.log) else {}
        metrics["config"] = None if self.config is None else config_record(self.config)
        metrics["plant"] = plant_record(self.plant)
        metrics["plant_model"] = self.plant_model
        metrics["error"] = self.error
        metrics["interrupted"] = self.interrupted
        return metrics

    def title(self) -> str:
        """What the run's figures are titled: scenario, seed, planner and plant.

        E.g. ``"paper, seed 3, rollout planner, plant rate_car.fmu"``; the
        planner is ``"own controller"`` for a run without a configuration,
        the plant the FMU's file name (a plant object: its class name).
        """
        planner = f"{self.config.planner} planner" if self.config is not None else "own controller"
        path = getattr(self.plant, "path", None)
        if path:
            plant = Path(str(path)).name
        elif self.config is not None and self.config.plant is not None:
            plant = Path(self.config.plant).name
        else:
            plant = type(self.plant).__name__ if self.plant is not None else "unknown"
        return f"{self.scenario.name}, seed {self.seed}, {planner}, plant {plant}"

    @property
    def tag(self) -> str:
        """File-name tag of the run's outputs: ``"<pid>_pid"`` (``"run"`` without a config)."""
        return f"{self.config.pid}_pid" if self.config is not None else "run"

    def save(self, directory: str | Path, *, animate: bool = False) -> dict[str, Path]:
        """Write what ``gaavoid run`` writes for this run into ``directory``.

        Parameters
        ----------
        directory : str or pathlib.Path
            Created if missing.
        animate : bool
            Also write the GIF (slow: a few seconds per run).

        Returns
        -------
        dict of str to pathlib.Path
            The files written, by kind: ``"log"``, ``"metrics"``,
            ``"trajectory"``, ``"plot"`` (speed tracking) and, with
            ``animate``, ``"gif"`` (see :func:`save_runs`).
        """
        written = save_runs({self.tag: self}, directory, animate=animate)
        files = dict(written[self.tag])
        files.update(written.get("speed_tracking", {}))
        return files


def config_record(config: RunConfig) -> dict[str, Any]:
    """The settings of a run as they are written to its metrics JSON (``"config"``)."""
    return {
        "scenario": str(config.scenario),
        "seed": config.seed,
        "period": config.period,
        "weights": list(config.weights),
        "pid": config.pid,
        "planner": config.planner,
        "plant": None if config.plant is None else str(config.plant),
        "plant_map": None if config.plant_map is None else str(config.plant_map),
        "duration": config.duration,
        "reading": getattr(config, "reading", None),
        "interface": getattr(config, "interface", "auto"),
    }


def plant_record(info: Any) -> dict[str, Any] | None:
    """What was stepped, as written to the metrics JSON (``"plant"``); None without an FMU.

    ``interface`` is the FMI interface that ran (``"ME"`` or ``"CS"``), whatever
    the configuration asked for (``"auto"`` picks CoSimulation when the FMU has it).
    """
    kind = getattr(info, "kind", None)
    if kind is None:
        return None
    return {
        "path": str(getattr(info, "path", "")),
        "fmi_version": getattr(info, "fmi_version", None),
        "interface": kind,
        "model_name": getattr(info, "model_name", None),
    }


def _figure_functions(out: Path) -> tuple[Any, Any, Any]:
    """The drawing functions, imported now (matplotlib: a second); a bad ``MPLBACKEND`` named.

    matplotlib validates the ``MPLBACKEND`` environment variable when it is first
    imported, although the figures here are drawn with its Agg canvas whatever the
    variable says.
    """
    try:
        from gaavoid_cosim.experiments.figures import (
            animate_run,
            plot_speed_tracking,
            plot_trajectory,
        )
    except ValueError as exc:
        backend = os.environ.get("MPLBACKEND")
        if backend is None or "backend" not in str(exc):
            raise
        raise ValueError(
            f"the environment variable MPLBACKEND={backend!r} names no matplotlib backend "
            f"({exc}); unset it or set it to 'agg' to draw the plots (the logs and the "
            f"metrics are written in {out}/)"
        ) from None
    return animate_run, plot_speed_tracking, plot_trajectory


def save_runs(
    results: Mapping[str, RunResult],
    directory: str | Path,
    *,
    animate: bool = False,
    plots: bool = True,
) -> dict[str, dict[str, Path]]:
    """Write the outputs of one or more runs of the same scenario into one folder.

    Per run, with ``TAG`` the key of ``results`` (``gaavoid run`` uses
    ``fixed_pid`` and ``adaptive_pid``): ``log_TAG.csv`` (per-frame log, a
    header with units), ``metrics_TAG.json`` (:meth:`RunResult.describe`),
    ``trajectory_TAG.png`` and, with ``animate``, ``run_TAG.gif``.  For all
    runs together: ``speed_tracking.png`` (reference vs actual speed and the
    gains, one panel per run).  ``plots=False`` writes the logs and the
    metrics only (an interrupted command, which must end promptly).

    Each file is written under a temporary name and renamed into place
    (:func:`~gaavoid_cosim.experiments.outfolder.written`): a failed write
    (a full disk) raises
    :class:`~gaavoid_cosim.experiments.outfolder.OutputWriteError` naming the
    file and leaves the earlier file, if any, as it was.

    Returns
    -------
    dict
        ``{TAG: {"log": path, "metrics": path, "trajectory": path[, "gif": path]},
        "speed_tracking": {"plot": path}}``.
    """
    from gaavoid_cosim.experiments.outfolder import OutputWriteError, written

    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(out, exc) from None
    saved: dict[str, dict[str, Path]] = {}
    descriptions: dict[str, dict[str, Any]] = {}
    # Every log and metrics file first: an error while drawing loses neither.
    for tag, result in results.items():
        files: dict[str, Path] = {"log": out / f"log_{tag}.csv"}
        with written(files["log"]) as tmp:
            result.log.write_csv(tmp)
        descriptions[tag] = result.describe()
        files["metrics"] = out / f"metrics_{tag}.json"
        with written(files["metrics"]) as tmp:
            tmp.write_text(json.dumps(descriptions[tag], indent=2, default=str) + "\n")
        saved[tag] = files
    if not plots:
        return saved
    animate_run, plot_speed_tracking, plot_trajectory = _figure_functions(out)
    logs: dict[str, RunLog] = {}
    for tag, result in results.items():
        files = saved[tag]
        if len(result.log):
            label = tag.replace("_pid", " PID").replace("_", " ")
            files["trajectory"] = out / f"trajectory_{tag}.png"
            with written(files["trajectory"]) as tmp:
                plot_trajectory(
                    result.log,
                    result.scenario,
                    tmp,
                    metrics=descriptions[tag],
                    title=f"{result.title()}, {label}",
                )
            if animate:
                files["gif"] = out / f"run_{tag}.gif"
                with written(files["gif"]) as tmp:
                    animate_run(
                        result.log,
                        result.scenario,
                        tmp,
                        # two lines: the GIF is 320 pixels wide
                        title=result.title().replace(", plant ", "\nplant ") + f", {label}",
                        dpi=80,
                    )
            logs[label] = result.log
    if logs:
        titles = {r.title() for r in results.values() if len(r.log)}
        head = "Speed tracking: reference vs actual"
        title = f"{head}\n{titles.pop()}" if len(titles) == 1 else head
        plot = out / "speed_tracking.png"
        with written(plot) as tmp:
            plot_speed_tracking(logs, tmp, title=title)
        saved["speed_tracking"] = {"plot": plot}
    return saved
