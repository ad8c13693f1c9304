"""Tracking numbers of the control study's runs and replays, and its way of starting work early.

Shared by :mod:`gaavoid_cosim.studies.control` (fixed versus the MIT rule) and
:mod:`gaavoid_cosim.studies.control_robust` (the projected law), which import
from here and not from each other's private helpers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from gaavoid_cosim.analysis.loops import NlsysRun
    from gaavoid_cosim.controllers.speed import SpeedConfig
    from gaavoid_cosim.experiments.metrics import RunMetrics

__all__ = [
    "cosimulate",
    "metrics_dict",
    "replay_metrics",
    "scenario_of",
    "start_tasks",
    "tracking_metrics",
]

#: Scenarios already loaded in this process, by name or path (a Scenario is frozen).
_SCENARIOS: dict[str, Any] = {}


def cosimulate(rc: Any, controller: Any = None) -> Any:
    """:func:`gaavoid_cosim.experiments.runner.run` of ``rc``, its scenario loaded once per process.

    The study runs a hundred and more co-simulations of one scenario; loading and
    validating its TOML file for each run (twice: for the stack's frame rate and
    in the run) cost about a tenth of a run's time. The run is the same: the
    scenario object is the one ``rc.scenario`` names.
    """
    from gaavoid_cosim.experiments.runner import run

    return run(rc.resolve(scenario_of(rc.scenario)), controller=controller)


def scenario_of(name: Any) -> Any:
    """The scenario ``name`` names (a packaged name or a TOML path), loaded once per process."""
    from gaavoid_cosim.experiments.runner import resolve_scenario

    key = str(name)
    scenario = _SCENARIOS.get(key)
    if scenario is None:
        scenario = _SCENARIOS[key] = resolve_scenario(name)
    return scenario


def tracking_metrics(log: Any, speed: SpeedConfig) -> dict[str, float]:
    """Tracking numbers of one co-simulated run beyond its metrics.

    Its metrics are :meth:`~gaavoid_cosim.experiments.result.RunResult.metrics`.

    Parameters
    ----------
    log : RunLog
        The run's log (``t``, ``speed_error``, ``steer_brake``, ``tau_drive``, ``tau_brake``).
    speed : SpeedConfig
        The run's speed controller (for the torque limits).

    Returns
    -------
    dict
        ``ise`` (m^2/s, ``sum e^2 h``); ``charge_fraction`` (frames where the
        PID is in charge: steering brake idle and torque inside the limits);
        ``charge_rmse`` and ``charge_mean_abs`` (m/s) over those frames.
    """
    t = np.asarray(log["t"], dtype=float)
    e = np.asarray(log["speed_error"], dtype=float)
    h = float(np.median(np.diff(t))) if t.size > 1 else speed.sample_time
    u_drive = 4.0 * np.asarray(log["tau_drive"], dtype=float)
    u_brake = 4.0 * np.asarray(log["tau_brake"], dtype=float)
    steer = np.nan_to_num(np.asarray(log["steer_brake"], dtype=float)) > 0.5
    sat = (u_drive >= speed.u_max * (1 - 1e-9)) | (u_brake >= -speed.u_min * (1 - 1e-9))
    charge = ~steer & ~sat
    ec = e[charge]
    return {
        "ise": float(np.sum(e[:-1] ** 2) * h),
        "charge_fraction": float(np.mean(charge)) if e.size else math.nan,
        "charge_rmse": float(np.sqrt(np.mean(ec**2))) if ec.size else math.nan,
        "charge_mean_abs": float(np.mean(np.abs(ec))) if ec.size else math.nan,
    }


def metrics_dict(m: RunMetrics, extra: dict[str, float]) -> dict[str, float]:
    """A run's metrics and ``extra`` in one dict, None as NaN."""
    d = dict(m.to_dict())
    d.update(extra)
    return {k: (math.nan if v is None else v) for k, v in d.items()}


def replay_metrics(run: NlsysRun, h: float) -> dict[str, float]:
    """IAE (m), RMSE and mean ``|e|`` (m/s) of a replay of the nonlinear loop model."""
    e = run.e
    return {
        "iae": float(np.sum(np.abs(e[:-1])) * h),
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean_abs_error": float(np.mean(np.abs(e))),
    }


def start_tasks(ex: Any, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Any:
    """Start ``fn(*task)`` for every task now on ``ex``'s workers; call the result to collect.

    The workers compute while this process goes on; a serial executor runs the
    tasks when collected. Results are in task order and the same either way.
    """
    if ex is None or ex.serial:
        return lambda: [fn(*t) for t in tasks]
    ex.start()
    futures = [ex.current.submit(fn, *t) for t in tasks]
    return lambda: [f.result() for f in futures]
