"""The planner benchmark: GA (paper and rollout modes) against ORCA and straight-to-goal.

One call of :func:`bench_planner` prints three tables measured in the same run:

1. **Decision time on identical recorded states.**  States (the planner's
   inputs, with the controllers' state) are recorded from closed-loop runs of
   the rollout mode on each scenario; every planner then decides on every
   recorded state, the planners taking turns state by state, in this one
   process.  Mean, median and 99th percentile per planner, and the ratio to
   ORCA's.
2. **Closed loop on identical seeds.**  For every scenario, planner and seed:
   one co-simulated run (reference FMU, the same reference filter, speed PID
   and steering for every planner).  Success (goal reached within the
   timeout), contact onsets per run, runs without contact, travel time of the
   successful runs (and its ratio to the paper mode's), decision time
   mean / p99 over all decisions (ratio to ORCA), and the onsets that happened
   with the robot at rest (speed below ``REST_SPEED``: an obstacle drove into
   a stopped robot) or after the planner had predicted a contact it found no
   way to avoid (the rollout mode's ``predicted_contact``).  Every share of
   runs is printed with its Wilson 95 % interval and every count per run with
   its exact Poisson (Garwood) 95 % interval
   (:mod:`gaavoid_cosim.experiments.intervals`).
3. **Run cost.**  Wall time per frame of each planner's runs against the
   plant-only floor: an open-loop run (:mod:`gaavoid_cosim.controllers.openloop`) through
   :func:`gaavoid_cosim.experiments.cosim.simulate` on the same plant, measured in this
   process.

Every closed-loop run is one :func:`gaavoid_cosim.experiments.runner.run` of a
:class:`~gaavoid_cosim.experiments.config.RunConfig`, spread over worker
processes by :class:`~gaavoid_cosim.experiments.executor.Executor`.  Decision
sources and predicted contacts come from the run log (``planner_source``,
``predicted_contact``); the recorded states of table 1 from a
:class:`RecordingPlanner` handed to the run.

Every run is made under a reading of the paper's open decisions
(:mod:`gaavoid_cosim.experiments.readings`; default ``"today"``): the
closed-loop runs and the recorded runs of table 1 are
``RunConfig(reading=...)`` runs, and the planners timed in table 1 are built
under it too.  Several readings may be compared in one call: every table is
then made once per reading, on the same seeds (a paired comparison), and the
tables carry a ``reading`` column.  The plant-only floor of table 3 is the
plant with its own parameters, whatever the reading.

The runs may be spread over ``workers`` processes (at most the machine's
cores); decision and frame times measured in a worker then include the
contention of the others, which the table says.  Nothing here asserts a speed.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.controllers.registry import check_name
from gaavoid_cosim.controllers.stack import PLANNERS
from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.intervals import format_interval, poisson_rate, wilson
from gaavoid_cosim.experiments.readings import Reading, ReadingError, load_reading

__all__ = [
    "REST_SPEED",
    "PlannerBench",
    "bench_planner",
    "bench_readings",
    "record_states",
    "time_decisions",
]

#: Below this speed (m/s) the robot counts as at rest when a contact begins.
REST_SPEED = 0.05

#: Contact onsets whose planner had predicted, within this many frames before, a
#: contact it could not avoid, count as "predicted unavoidable".
PREDICTED_WINDOW = 15

#: Speed targets the tables are read against: a GA mode's decision on the recorded
#: states at most this many times ORCA's mean, and its run cost per frame at most this
#: many times the plant-only floor.
DECISION_TARGET_X_ORCA = {"paper": 2.0, "rollout": 3.0}
FRAME_TARGET_X_FLOOR = {"paper": 2.0, "rollout": 2.5}
#: On CoSimulation, the paper mode's run cost per frame against the Model Exchange floor
#: measured in the same run (issue 20: the whole frame cheaper than ME stepping alone).
FRAME_TARGET_X_ME_FLOOR = {"paper": 0.5}


def _target_line(what: str, limits: dict[str, float], values: dict[str, float], ref: float) -> str:
    """``targets (...): paper 1.58x <= 2.0x met; ...`` for the planners measured."""
    parts = []
    for name, limit in limits.items():
        if name in values and math.isfinite(values[name]) and math.isfinite(ref) and ref > 0:
            x = values[name] / ref
            parts.append(f"{name} {x:.2f}x <= {limit:.1f}x {'met' if x <= limit else 'missed'}")
    return f"targets ({what}): " + ("; ".join(parts) if parts else "n/a")


@dataclass
class PlannerBench:
    """Everything :func:`bench_planner` measured (plain data, JSON-ready via :meth:`to_dict`).

    Attributes
    ----------
    decision : dict
        Reading label -> planner -> ``{"mean_ms", "p50_ms", "p99_ms", "states"}``
        on the states recorded under that reading.
    closed_loop : dict
        Scenario -> reading label -> planner -> aggregate metrics (see
        :func:`_aggregate`).
    runs : list of dict
        One row per closed-loop run, in task order: ``scenario``, ``reading``
        (label), ``planner``, ``seed``, ``success``, ``travel_time`` (s),
        ``collisions`` (contact onsets), ``at_rest``, ``predicted``,
        ``min_clearance`` (m), ``fallback_fraction``, ``frames``, ``wall_time``
        (s), ``error``; the same seed under two readings is a pair.
    floor_ms_per_frame : float
        Open-loop (plant-only) wall time per frame on the interface the runs
        step, ms.
    floor_me_ms_per_frame : float
        The same floor on Model Exchange (the reference interface), ms: the
        same number when the runs step Model Exchange; NaN when the FMU has no
        Model Exchange interface.
    settings : dict
        Seeds (``seeds``: how many, ``first_seed``, ``seed_list``), scenarios,
        planners, workers, duration, ``interface`` (asked for) and
        ``interface_ran`` (``"ME"`` or ``"CS"``), and ``readings``: reading
        label (the text it was named by) -> its canonical text
        (:attr:`~gaavoid_cosim.experiments.readings.Reading.spec`).
    """

    decision: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    closed_loop: dict[str, dict[str, dict[str, dict[str, float]]]] = field(default_factory=dict)
    runs: list[dict[str, Any]] = field(default_factory=list)
    floor_ms_per_frame: float = math.nan
    floor_me_ms_per_frame: float = math.nan
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict with NaN as None."""

        def clean(x: Any) -> Any:
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, list | tuple):
                return [clean(v) for v in x]
            if isinstance(x, float) and not math.isfinite(x):
                return None
            return x

        return clean(
            {
                "decision": self.decision,
                "closed_loop": self.closed_loop,
                "runs": self.runs,
                "floor_ms_per_frame": self.floor_ms_per_frame,
                "floor_me_ms_per_frame": self.floor_me_ms_per_frame,
                "settings": self.settings,
            }
        )


# ----------------------------------------------------------------------------- readings
ReadingLike = str | os.PathLike[str] | Reading | None


def bench_readings(reading: ReadingLike | Sequence[ReadingLike] = None) -> dict[str, Reading]:
    """The readings a benchmark is made under, by label, each checked once.

    Parameters
    ----------
    reading : str, path, Reading, None, or a sequence of them
        One reading (None: today's) or several to compare; each is read by
        :func:`~gaavoid_cosim.experiments.readings.load_reading`.

    Returns
    -------
    dict
        Label (the text the reading was named by; its canonical text for a
        :class:`~gaavoid_cosim.experiments.readings.Reading` without a name) ->
        reading, in the order given.

    Raises
    ------
    ReadingError
        A reading that cannot be built, none given, or two that are the same reading.
    """
    items: list[ReadingLike]
    if reading is None or isinstance(reading, str | os.PathLike | Reading):
        items = [reading]
    else:
        items = list(reading)
    if not items:
        raise ReadingError("bench_planner: reading must name at least one reading")
    out: dict[str, Reading] = {}
    for item in items:
        r = load_reading(item)
        label = r.name.strip() or r.spec
        for other_label, other in out.items():
            if other == r:
                raise ReadingError(
                    f"readings {other_label!r} and {label!r} are the same "
                    f"reading ({r.spec}); name each reading once"
                )
        out[label] = r
    return out


def _run_reading(reading: Reading | None) -> str | None:
    """What ``RunConfig.reading`` is given: None for today's, else the canonical text."""
    return None if reading is None or reading.is_default else reading.spec


# ----------------------------------------------------------------------------- runs
def _config(
    scenario: str,
    planner: str,
    seed: int,
    plant: str | None,
    duration: float | None,
    reading: Reading | None = None,
    interface: str = "auto",
):
    from gaavoid_cosim.experiments.config import RunConfig

    return RunConfig(
        scenario=scenario,
        seed=seed,
        planner=planner,
        plant=plant,
        duration=duration,
        reading=_run_reading(reading),
        interface=interface,
    )


def _planner(config, frame_rate: float):
    """A fresh planner of ``config``, as the stack of a run of ``config`` builds it."""
    from gaavoid_cosim.controllers.stack import make_planner

    return make_planner(config.stack_config(frame_rate))


class RecordingPlanner:
    """A planner that keeps the inputs of every decision of the planner it wraps.

    It satisfies :class:`~gaavoid_cosim.core.protocols.Planner` and passes the
    wrapped planner's ``last_decision`` and ``evaluator`` through, so the
    stack treats it as the wrapped planner (the rollout mode still gets the
    controllers' state and can still brake).

    Parameters
    ----------
    planner : Planner
        The planner that decides.
    """

    def __init__(self, planner: Any) -> None:
        self.planner = planner
        self.inputs: list[Any] = []
        #: Time of each recorded decision, s (the ``t`` of its ``step``).
        self.times: list[float] = []

    @property
    def evaluator(self) -> Any:
        """The wrapped planner's candidate evaluator, if it has one."""
        return getattr(self.planner, "evaluator", None)

    @property
    def last_decision(self) -> Any:
        """The wrapped planner's last decision, if it reports one."""
        return getattr(self.planner, "last_decision", None)

    def reset(self, seed: int) -> None:
        """Reset the wrapped planner; the recorded inputs stay."""
        self.planner.reset(seed)

    def step(self, t: float, inputs: Any) -> np.ndarray:
        """Record ``t`` and ``inputs``, then let the wrapped planner decide."""
        self.times.append(t)
        self.inputs.append(inputs)
        return self.planner.step(t, inputs)


def _one_run(scenario_name: str, label: str, config: Any) -> dict[str, Any]:
    """One closed-loop run of ``config``; its metrics and per-decision times (worker side)."""
    from gaavoid_cosim.experiments.metrics import clearances, contact_onsets
    from gaavoid_cosim.experiments.runner import run

    result = run(config)
    m = result.metrics()
    log = result.log
    onsets = contact_onsets(clearances(log, result.scenario))
    frames = np.flatnonzero(onsets.any(axis=1))
    per_frame = onsets.sum(axis=1)
    v = log["v"]
    at_rest = int(sum(per_frame[k] for k in frames if abs(v[k]) < REST_SPEED))
    # The stack logs each decision's predicted time to contact (inf: none predicted,
    # NaN: not computed); a finite one is a contact the planner found no way to avoid.
    pred = log["predicted_contact"]
    predicted = 0
    for k in frames:
        window = pred[max(0, k - PREDICTED_WINDOW) : k + 1]
        if np.isfinite(window).any():
            predicted += int(per_frame[k])
    times = log["planner_time"]
    return {
        "scenario": scenario_name,
        "reading": label,
        "planner": config.planner,
        "seed": config.seed,
        "success": bool(m.success),
        "travel_time": m.travel_time,
        "collisions": int(m.collisions),
        "at_rest": at_rest,
        "predicted": predicted,
        "min_clearance": m.min_clearance,
        "fallback_fraction": m.fallback_fraction,
        "decision_ms": (times[np.isfinite(times)] * 1e3).tolist(),
        "frames": len(log),
        "wall_time": result.wall_time,
        "error": result.error,
    }


#: The shares of runs :func:`_aggregate` gives with a Wilson interval (``<name>_ci``).
SHARES = ("success", "clean")
#: The counts per run :func:`_aggregate` gives with an exact Poisson interval (``<name>_ci``).
COUNTS_PER_RUN = ("collisions_per_run", "at_rest_per_run", "predicted_per_run")


def _aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The closed-loop table's numbers for one planner, with 95 % intervals of the rates.

    ``success`` and ``clean`` (arrived without any contact onset) are shares
    of runs with their Wilson interval (``success_ci``, ``clean_ci``); the
    counts per run (``collisions_per_run``, ``at_rest_per_run``,
    ``predicted_per_run``) have the exact Poisson interval of their total
    over the runs (``..._ci``).  NaN (and NaN intervals) without runs.
    """
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    times = np.concatenate([np.asarray(r["decision_ms"]) for r in rows]) if rows else np.zeros(0)
    frames = sum(r["frames"] for r in rows)
    wall = sum(r["wall_time"] for r in rows)
    counts = {
        "success": sum(bool(r["success"]) for r in rows),
        "clean": sum(bool(r["success"]) and r["collisions"] == 0 for r in rows),
        "collisions_per_run": sum(int(r["collisions"]) for r in rows),
        "at_rest_per_run": sum(int(r["at_rest"]) for r in rows),
        "predicted_per_run": sum(int(r["predicted"]) for r in rows),
    }
    intervals: dict[str, Any] = {}
    for name in SHARES:
        intervals[f"{name}_ci"] = list(wilson(counts[name], n))
    for name in COUNTS_PER_RUN:
        intervals[f"{name}_ci"] = list(poisson_rate(counts[name], n))
    return {
        "runs": n,
        "success": counts["success"] / n if n else math.nan,
        "clean": counts["clean"] / n if n else math.nan,
        "collisions_per_run": counts["collisions_per_run"] / n if n else math.nan,
        "at_rest_per_run": counts["at_rest_per_run"] / n if n else math.nan,
        "predicted_per_run": counts["predicted_per_run"] / n if n else math.nan,
        **intervals,
        "successes": counts["success"],
        "clean_runs": counts["clean"],
        "onsets": counts["collisions_per_run"],
        "travel_time": float(np.mean([r["travel_time"] for r in ok])) if ok else math.nan,
        "decision_mean_ms": float(times.mean()) if times.size else math.nan,
        "decision_p99_ms": float(np.percentile(times, 99)) if times.size else math.nan,
        "fallback_fraction": float(np.nanmean([r["fallback_fraction"] for r in rows]))
        if rows
        else math.nan,
        "ms_per_frame": 1e3 * wall / frames if frames else math.nan,
        "errors": sum(r["error"] is not None for r in rows),
    }


# ----------------------------------------------------------------------------- decisions
def record_states(
    scenario: str,
    seeds: Sequence[int],
    plant: str | Path | None = None,
    *,
    planner: str = "rollout",
    duration: float | None = None,
    reading: ReadingLike = None,
    progress: bool = False,
    interface: str = "auto",
) -> list[Any]:
    """Planner inputs of every frame of closed-loop runs (with the controllers' state).

    Parameters
    ----------
    scenario : str
        Packaged scenario name or TOML path.
    seeds : sequence of int
    plant : path, optional
        FMU; default the reference plant.
    planner : str
        The planner that drives the recorded runs; its inputs carry the
        controllers' snapshot (the rollout mode needs it).
    duration : float, optional
        Simulated time limit per run, s.
    reading : str, path or Reading, optional
        The reading the runs are made under (default today's).
    progress : bool
        Show a progress bar on stderr.
    interface : {"auto", "me", "cs"}
        The FMI interface of the plant the runs step.

    Returns
    -------
    list of PlannerInputs
        Recorded by a :class:`RecordingPlanner` around the planner of each run.
    """
    from gaavoid_cosim.experiments.executor import progress_bar
    from gaavoid_cosim.experiments.runner import run

    plant_s = None if plant is None else str(plant)
    r = load_reading(reading)
    states: list[Any] = []
    with progress_bar(len(seeds), f"recording {scenario}", enabled=progress) as bar:
        for seed in seeds:
            config = _config(scenario, planner, seed, plant_s, duration, r, interface)
            frame_rate = config.scenario_object().run.frame_rate
            recorder = RecordingPlanner(_planner(config, frame_rate))
            run(config, planner=recorder)
            states.extend(recorder.inputs)
            bar.update(1)
    return states


def time_decisions(
    states: Sequence[Any],
    planners: Sequence[str],
    scenario: str = "paper",
    seed: int = 0,
    reading: ReadingLike = None,
) -> dict[str, dict[str, float]]:
    """Time each planner's decision on the same states, taking turns state by state.

    Parameters
    ----------
    states : sequence of PlannerInputs
        From :func:`record_states`.
    planners : sequence of str
        Names of :data:`gaavoid_cosim.controllers.stack.PLANNERS`.
    scenario : str
        Scenario the planners are configured for (frame rate).
    seed : int
        Seed of the GA planners.
    reading : str, path or Reading, optional
        The reading the planners are configured under (default today's).

    Returns
    -------
    dict
        Planner -> ``{"mean_ms", "p50_ms", "p99_ms", "states"}``.
    """
    r = load_reading(reading)
    objs = {}
    for name in planners:
        config = _config(scenario, name, seed, None, None, r)
        objs[name] = _planner(config, config.scenario_object().run.frame_rate)
        objs[name].reset(seed)
    samples: dict[str, list[float]] = {name: [] for name in planners}
    clock = time.perf_counter
    for inputs in states:
        for name, planner in objs.items():
            t0 = clock()
            planner.step(0.0, inputs)
            samples[name].append(clock() - t0)
    out = {}
    for name, s in samples.items():
        a = np.asarray(s) * 1e3
        out[name] = {
            "mean_ms": float(a.mean()) if a.size else math.nan,
            "p50_ms": float(np.median(a)) if a.size else math.nan,
            "p99_ms": float(np.percentile(a, 99)) if a.size else math.nan,
            "states": int(a.size),
        }
    return out


def _floor_ms_per_frame(
    plant: str | Path | None, scenario: str, frames: int = 600, kind: str = "auto"
) -> float:
    """Open-loop wall time per frame through :func:`~gaavoid_cosim.experiments.cosim.simulate`, ms.

    The median of 3 runs of the plant alone (the same frame loop as every run),
    stepped through the interface ``kind`` (``"auto"``, ``"ME"`` or ``"CS"``).
    """
    from gaavoid_cosim.controllers.openloop import OpenLoopConfig, OpenLoopController
    from gaavoid_cosim.experiments.cosim import simulate
    from gaavoid_cosim.experiments.runner import default_plant_path, open_plant, resolve_scenario

    sc = resolve_scenario(scenario)
    pl = open_plant(plant or default_plant_path(), kind=kind)
    h = sc.run.frame_period
    ctrl = OpenLoopController(OpenLoopConfig(torque=0.3, delta_cmd=sc.robot.course))
    walls = []
    for _ in range(3):
        r = simulate(pl, ctrl, sc, 0, duration=frames * h, stop_at_goal=False)
        walls.append(r.wall_time / max(len(r.log), 1))
    return 1e3 * float(np.median(walls))


# ----------------------------------------------------------------------------- report
def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _ratio(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0.0:
        return "n/a"
    return f"{a / b:.2f}"


def _rate(a: dict[str, Any], key: str) -> str:
    """``0.980 [0.950, 0.992]``: a rate of the closed-loop table and its 95 % interval."""
    value, ci = a[key], a.get(f"{key}_ci") or (math.nan, math.nan)
    return format_interval(value, (ci[0], ci[1]), 3)


def _seed_text(s: dict[str, Any]) -> str:
    """``200 seeds (1000-1199)``, or the count alone for seeds that are not a block."""
    seeds = s.get("seed_list") or []
    n, first = s["seeds"], s.get("first_seed", 0)
    if seeds and seeds != list(range(first, first + n)):
        return f"{n} seeds (a list from {first})"
    return f"{n} seeds ({first}-{first + n - 1})"


def _print(report: PlannerBench) -> None:
    s = report.settings
    readings: dict[str, str] = s["readings"]
    multi = len(readings) > 1
    width = max(len("reading"), *(len(label) for label in readings))

    def col(label: str) -> str:
        """The reading column of a row (only when several readings are compared)."""
        return f"{label:{width}s} " if multi else ""

    which = (
        f"readings {', '.join(readings)} (the same seeds under each)"
        if multi
        else f"reading {next(iter(readings))}"
    )
    print(
        f"planner benchmark: {_seed_text(s)}, scenarios {', '.join(s['scenarios'])}, "
        f"planners {', '.join(s['planners'])}, {s['workers']} worker process(es), {which}, "
        f"interface {s.get('interface', 'auto')} ({s.get('interface_ran', 'ME')} ran)"
    )
    for label, spec in readings.items():
        if spec != label:
            print(f"  reading {label} = {spec}")
    for label, dec in report.decision.items():
        ref = dec.get("orca", {}).get("mean_ms", math.nan)
        ref99 = dec.get("orca", {}).get("p99_ms", math.nan)
        n_states = next(iter(dec.values()))["states"]
        print(
            f"\n1. decision time on {n_states} identical recorded states (this process), "
            f"reading {label}"
        )
        print(
            f"{'planner':10s} {'mean ms':>9s} {'p50 ms':>8s} {'p99 ms':>8s} "
            f"{'x ORCA mean':>12s} {'x ORCA p99':>11s}"
        )
        for name, d in dec.items():
            print(
                f"{name:10s} {_fmt(d['mean_ms'], 3):>9s} {_fmt(d['p50_ms'], 3):>8s} "
                f"{_fmt(d['p99_ms'], 3):>8s} {_ratio(d['mean_ms'], ref):>12s} "
                f"{_ratio(d['p99_ms'], ref99):>11s}"
            )
        means = {name: d["mean_ms"] for name, d in dec.items()}
        print(_target_line("decision mean vs ORCA", DECISION_TARGET_X_ORCA, means, ref))
    floor = report.floor_ms_per_frame
    floor_me = report.floor_me_ms_per_frame
    ran = s.get("interface_ran", "ME")
    seeds = _seed_text(s)
    for scen, by_reading in report.closed_loop.items():
        if multi:
            title = (
                f"\n2. closed loop, scenario {scen!r}, {seeds} "
                "(the same seeds for every planner and reading; ratios within a reading)"
            )
        else:
            title = (
                f"\n2. closed loop, scenario {scen!r}, reading {next(iter(readings))}, "
                f"{seeds} (the same seeds for every planner)"
            )
        print(title)
        print("   rates with their 95 % interval [low, high]")
        cell = 22
        head = (
            f"{'planner':10s} {col('reading')}{'success':>{cell}s} {'no-contact':>{cell}s} "
            f"{'onsets/run':>{cell}s} {'at rest':>{cell}s} {'predicted':>{cell}s}"
        )
        print(head)
        for name in s["planners"]:
            for label, table in by_reading.items():
                a = table[name]
                cells = [
                    _rate(a, key)
                    for key in (
                        "success",
                        "clean",
                        "collisions_per_run",
                        "at_rest_per_run",
                        "predicted_per_run",
                    )
                ]
                print(f"{name:10s} {col(label)}" + " ".join(f"{c:>{cell}s}" for c in cells))
        print(
            f"{'planner':10s} {col('reading')}{'travel s':>9s} {'x paper':>8s} "
            f"{'dec mean/p99 ms':>16s} {'x ORCA':>11s} {'fallback':>9s}"
        )
        for name in s["planners"]:
            for label, table in by_reading.items():
                a = table[name]
                tt_ref = table.get("paper", {}).get("travel_time", math.nan)
                d_ref = table.get("orca", {}).get("decision_mean_ms", math.nan)
                d99_ref = table.get("orca", {}).get("decision_p99_ms", math.nan)
                dec_ms = _fmt(a["decision_mean_ms"]) + " / " + _fmt(a["decision_p99_ms"])
                dec_x = (
                    _ratio(a["decision_mean_ms"], d_ref)
                    + "/"
                    + _ratio(a["decision_p99_ms"], d99_ref)
                )
                print(
                    f"{name:10s} {col(label)}{_fmt(a['travel_time']):>9s} "
                    f"{_ratio(a['travel_time'], tt_ref):>8s} "
                    f"{dec_ms:>16s} {dec_x:>11s} "
                    f"{_fmt(a['fallback_fraction'], 4):>9s}"
                )
    both = ran != "ME" and math.isfinite(floor_me)
    print(
        f"\n3. run cost per frame against the plant-only floor ({_fmt(floor, 3)} ms/frame on "
        f"{ran}"
        + (f", {_fmt(floor_me, 3)} ms/frame on ME" if both else "")
        + ", open-loop simulate, the plant's own parameters)"
        + ("" if multi else f", reading {next(iter(readings))}")
    )
    print(
        f"{'scenario':10s} {'planner':10s} {col('reading')}{'ms/frame':>9s} {'x floor':>8s}"
        + (f" {'x ME floor':>11s}" if both else "")
    )
    for scen, by_reading in report.closed_loop.items():
        for name in s["planners"]:
            for label, table in by_reading.items():
                a = table[name]
                print(
                    f"{scen:10s} {name:10s} {col(label)}{_fmt(a['ms_per_frame'], 3):>9s} "
                    f"{_ratio(a['ms_per_frame'], floor):>8s}"
                    + (f" {_ratio(a['ms_per_frame'], floor_me):>11s}" if both else "")
                )
        for label, table in by_reading.items():
            frame = {name: a["ms_per_frame"] for name, a in table.items()}
            what = f"{scen}, reading {label}" if multi else scen
            print(
                _target_line(f"{what}, run per frame vs floor", FRAME_TARGET_X_FLOOR, frame, floor)
            )
            if both:
                print(
                    _target_line(
                        f"{what}, run per frame on {ran} vs the ME floor",
                        FRAME_TARGET_X_ME_FLOOR,
                        frame,
                        floor_me,
                    )
                )
    if s["workers"] > 1:
        print(
            f"\n(closed-loop decision and frame times come from {s['workers']} concurrent "
            "worker processes and include their contention; table 1 and the floor do not)"
        )
    print(
        f"'at rest': onsets with the robot slower than {REST_SPEED} m/s (an obstacle drove "
        f"into it); 'predicted': onsets within {PREDICTED_WINDOW} frames after the planner "
        "predicted a contact it could not avoid"
    )
    print(
        "intervals: Wilson 95 % for the shares of runs (success, no-contact); exact Poisson "
        "(Garwood) 95 % for the onsets per run (onsets clustered in a few runs make the "
        "true spread wider)"
    )


def _run_configs(
    scenarios: Sequence[str],
    planners: Sequence[str],
    seeds: Sequence[int],
    plant: str | None,
    duration: float | None,
    readings: dict[str, Reading],
) -> list[tuple[str, str, Any]]:
    """``(scenario, reading label, RunConfig)`` of every closed-loop run, each reading checked.

    Building the configurations applies every reading to every planner's stack,
    scenario and plant mapping, so a reading that cannot apply fails here,
    before any run starts, with one error naming it.
    """
    tasks: list[tuple[str, str, Any]] = []
    for scen in scenarios:
        for label, reading in readings.items():
            for planner in planners:
                try:
                    first = _config(scen, planner, seeds[0], plant, duration, reading)
                    first.scenario_object()
                    first.plant_map_path()
                except ReadingError as exc:
                    raise ReadingError(
                        f"bench_planner: reading {label!r} on scenario {scen!r}: {exc}"
                    ) from None
                tasks.extend((scen, label, replace(first, seed=seed)) for seed in seeds)
    return tasks


def bench_planner(
    seeds: int | Sequence[int] = 50,
    plant: str | Path | None = None,
    *,
    scenarios: Sequence[str] = ("paper", "dense"),
    planners: Sequence[str] = PLANNERS,
    workers: int = 1,
    duration: float | None = None,
    reading: ReadingLike | Sequence[ReadingLike] = None,
    interface: str = "auto",
    state_seeds: int = 3,
    max_states: int = 600,
    show: bool = True,
    progress: bool = False,
) -> PlannerBench:
    """Run the planner benchmark (module docstring) and print its tables.

    Parameters
    ----------
    seeds : int or sequence of int
        Seeds of the closed-loop runs: ``range(seeds)`` or the given ones
        (``range(first, first + n)`` for a block never used while developing).
    plant : path, optional
        FMU; default the reference plant (built when missing).
    scenarios : sequence of str
        Packaged scenario names or TOML paths.
    planners : sequence of str
        Planner names (:func:`gaavoid_cosim.controllers.registry.planner_names`;
        a name registered at the top level of an importable module or script
        works in the worker processes too).
    workers : int
        Processes for the closed-loop runs, ``>= 1``.
    duration : float, optional
        Simulated time limit per run, s (default: the scenario's timeout).
    reading : str, path, Reading, None, or a sequence of them
        The reading of the paper's open decisions every run is made under
        (:mod:`gaavoid_cosim.experiments.readings`; None: today's), or several
        readings to compare on the same seeds.  Each is checked, against every
        scenario and planner, before anything runs.
    interface : {"auto", "me", "cs"}
        The FMI interface of the plant every run steps (``"auto"``:
        CoSimulation when the FMU has it).  The plant-only floor is measured
        on it, and on Model Exchange too when that differs.
    state_seeds : int
        Runs (per scenario and reading) whose states are recorded for table 1;
        0 skips it.
    max_states : int
        Most recorded states timed per reading (evenly thinned).
    show : bool
        Print the tables.
    progress : bool
        Show progress bars on stderr (recording, then the closed-loop runs).

    Returns
    -------
    PlannerBench

    Raises
    ------
    ValueError
        No seeds, ``workers < 1``, an unknown planner, or a reading that cannot
        be built or applied
        (:class:`~gaavoid_cosim.experiments.readings.ReadingError`).
    """
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list:
        raise ValueError("bench_planner: seeds must name at least one seed")
    if any(s < 0 for s in seed_list):
        raise ValueError(f"bench_planner: seeds must be >= 0, got {min(seed_list)}")
    from gaavoid_cosim.experiments.config import plant_kind

    kind = plant_kind(interface)  # a bad interface is refused before anything runs
    if workers < 1:
        raise ValueError(f"bench_planner: workers must be >= 1, got {workers!r}")
    for name in planners:
        check_name(name)  # an import path is imported here; an unknown name lists the known
    readings = bench_readings(reading)
    if "orca" in planners:
        from gaavoid_cosim.controllers.peers import require_pyrvo

        require_pyrvo()
    # Every reading is applied to every run's settings now, before the plant is built.
    checked = _run_configs(scenarios, planners, seed_list, None, duration, readings)
    from gaavoid_cosim.experiments.runner import default_plant_path, interface_of

    # The plant is built here if missing, once, never in the workers.
    plant_s = str(plant) if plant is not None else str(default_plant_path())
    ran = interface_of(plant_s, interface)  # an interface the FMU lacks is refused here
    tasks = [
        (scen, label, replace(c, plant=plant_s, interface=interface)) for scen, label, c in checked
    ]
    report = PlannerBench(
        settings={
            "seeds": len(seed_list),
            "first_seed": seed_list[0],
            "seed_list": seed_list,
            "interface": interface,
            "interface_ran": ran,
            "plant": plant_s,
            "scenarios": list(scenarios),
            "planners": list(planners),
            "workers": workers,
            "duration": duration,
            "readings": {label: r.spec for label, r in readings.items()},
        }
    )
    # 1. decision time on identical recorded states (before the pool, alone)
    if state_seeds > 0:
        for label, r in readings.items():
            states: list[Any] = []
            for scen in scenarios:
                states.extend(
                    record_states(
                        scen,
                        seed_list[:state_seeds],
                        plant_s,
                        duration=duration,
                        reading=r,
                        progress=progress,
                        interface=interface,
                    )
                )
            if len(states) > max_states:
                keep = np.linspace(0, len(states) - 1, max_states).round().astype(int)
                states = [states[i] for i in keep]
            report.decision[label] = time_decisions(states, planners, scenarios[0], reading=r)
    report.floor_ms_per_frame = _floor_ms_per_frame(plant_s, scenarios[0], kind=kind)
    if ran == "ME":
        report.floor_me_ms_per_frame = report.floor_ms_per_frame
    else:
        from gaavoid_cosim.fmi.plant import PlantLoadError

        try:
            interface_of(plant_s, "me")
        except PlantLoadError:
            pass  # no Model Exchange interface: no reference floor
        else:
            report.floor_me_ms_per_frame = _floor_ms_per_frame(plant_s, scenarios[0], kind="ME")
    # 2. closed loop
    with Executor(min(workers, os.cpu_count() or 1)) as executor:
        rows = executor.map(_one_run, tasks, progress="closed loop" if progress else None)
    for scen in scenarios:
        report.closed_loop[scen] = {
            label: {
                p: _aggregate(
                    [
                        r
                        for r in rows
                        if r["scenario"] == scen and r["reading"] == label and r["planner"] == p
                    ]
                )
                for p in planners
            }
            for label in readings
        }
    report.runs = [{k: v for k, v in r.items() if k != "decision_ms"} for r in rows]
    if show:
        _print(report)
    return report
