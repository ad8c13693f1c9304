"""The frame benchmark: what one frame of the stack costs outside the plant and the decision.

One call of :func:`bench_frame` runs the stack (the paper mode by default) on
a scenario for a block of seeds, in this one process, with the plant loaded
in this process, and splits each frame's wall time into

* **plant**: the plant's ``step`` and ``speed_sensitivity`` calls in the run
  (timed around each call);
* **decision**: the planner's decisions in the run (the stack's own
  ``planner_time`` column of the log);
* **rest** = run - plant - decision: the frame overhead -- perception, the
  planner's inputs, the reference filter, speed and steering controllers,
  the log, the world's motion, the goal and motion checks.

Beside them, measured in the same call, two floors:

* the **plant-only floor**: the same plant reset to each run's start and
  stepped with that run's inputs, replayed from its log in a bare loop
  (``speed_sensitivity`` then ``step`` per frame) -- the same plant work;
* the **bare decision**: the planner reset with each run's seed and called
  on the inputs it got in that run (recorded in a first, untimed pass) in a
  bare loop -- the same decisions.

Every figure is printed in ms per frame and as a ratio to the plant-only
floor, and is the median over ``repeats`` passes (a pass: every run, then
every replay, of the seeds).  The first, untimed pass also compiles and warms
whatever needs it.  Timing the plant's calls adds two clock reads per call;
they count partly in the plant's share, partly in the rest.  The runs of a
busy machine are noisy: compare ratios of one call.  Nothing here asserts a
speed.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FrameBench", "bench_frame", "replay_decisions", "replay_plant"]


@dataclass
class FrameBench:
    """What :func:`bench_frame` measured: ms per frame, medians over the passes.

    ``total``, ``plant``, ``decision`` and ``rest`` split the runs; ``floor``
    (the plant-only floor) and ``bare_decision`` are the replays.
    """

    scenario: str
    planner: str
    pid: str
    seeds: list[int]
    frames: int
    total: float
    plant: float
    decision: float
    rest: float
    floor: float
    bare_decision: float
    repeats: int
    passes: list[dict[str, float]] = field(default_factory=list)

    def ratio(self, value: float) -> float:
        """``value`` (ms/frame) over the plant-only floor."""
        return value / self.floor if self.floor > 0 else math.nan


class _Clock:
    """Adds the wall time of every call of a wrapped method to :attr:`seconds`."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def wrap(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        perf = time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = perf()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += perf() - t0

        return timed


def _timed_runs(sim: Any, seeds: list[int]) -> tuple[float, float, list[Any]]:
    """Run ``sim`` once per seed: wall seconds of the runs, of the plant's calls in them, results.

    The plant's ``step`` and ``speed_sensitivity`` are timed for the length of
    the call (instance attributes over the methods, removed afterwards).
    """
    plant = sim.plant
    clock = _Clock()
    names = ("step", "speed_sensitivity")
    for name in names:
        setattr(plant, name, clock.wrap(getattr(plant, name)))
    results = []
    total = 0.0
    try:
        for seed in seeds:
            sim.reset(seed)
            t0 = time.perf_counter()
            results.append(sim.run())
            total += time.perf_counter() - t0
    finally:
        for name in names:
            vars(plant).pop(name, None)
    return total, clock.seconds, results


def _decision_seconds(result: Any) -> float:
    """Wall seconds of the run's decisions (its log's ``planner_time``)."""
    times = result.log["planner_time"]
    return float(times[np.isfinite(times)].sum())


def logged_inputs(log: Any) -> list[dict[str, float]]:
    """The plant inputs a run's stack applied, one dict per logged frame.

    The drive torque goes to every wheel (N·m), with the brake torque (N·m)
    and the steering command (rad), as the stack sends them.
    """
    return [
        {
            "tau_fl": d,
            "tau_fr": d,
            "tau_rl": d,
            "tau_rr": d,
            "tau_brake": b,
            "delta_cmd": c,
        }
        for d, b, c in zip(
            log["tau_drive"].tolist(),
            log["tau_brake"].tolist(),
            log["delta_cmd"].tolist(),
            strict=True,
        )
    ]


def replay_plant(plant: Any, result: Any, frame_period: float) -> float:
    """Wall seconds of the plant alone on the inputs of ``result``'s log.

    The plant is reset to the run's start and stepped in a bare loop:
    ``speed_sensitivity(h)`` then ``step(h, inputs)`` per logged frame, with the
    inputs the stack applied (drive torque on every wheel, brake, steering).
    """
    robot = result.scenario.robot
    x0, y0 = robot.start
    inputs = logged_inputs(result.log)
    plant.reset_pose(x0, y0, robot.course)
    step, sens, h = plant.step, plant.speed_sensitivity, frame_period
    t0 = time.perf_counter()
    for u in inputs:
        sens(h)
        step(h, u)
    return time.perf_counter() - t0


def replay_decisions(planner: Any, seed: int, calls: list[tuple[float, Any]]) -> float:
    """Wall seconds of ``planner`` deciding on recorded inputs, reset with ``seed`` first."""
    planner.reset(seed)
    step = planner.step
    t0 = time.perf_counter()
    for t, inputs in calls:
        step(t, inputs)
    return time.perf_counter() - t0


def bench_frame(
    *,
    plant: str | Path | None = None,
    seeds: int = 6,
    first_seed: int = 0,
    scenario: str = "paper",
    planner: str = "paper",
    pid: str = "adaptive",
    duration: float | None = None,
    interface: str = "auto",
    repeats: int = 5,
    progress: bool = True,
    printer: Callable[[str], None] = print,
) -> FrameBench:
    """Measure and print the frame's cost outside the plant and the decision.

    Parameters
    ----------
    plant : str or pathlib.Path, optional
        FMU; default the reference plant (built when missing).
    seeds : int
        Seeds ``first_seed .. first_seed + seeds - 1``, >= 1.
    first_seed : int
        First seed, >= 0.
    scenario, planner, pid : str
        What runs: a scenario name or file, a planner name, ``"fixed"`` or
        ``"adaptive"``.
    duration : float, optional
        Time limit per run, s; default the scenario's timeout.
    interface : {"auto", "ME", "CS"}
        FMI interface of the plant (:func:`~gaavoid_cosim.experiments.plants.open_plant`).
    repeats : int
        Timed passes over the seeds, >= 1; every figure is the median over them.
    progress : bool
        Print a line per pass.
    printer : callable
        Where the lines go.

    Returns
    -------
    FrameBench

    Raises
    ------
    ValueError
        A bad count, or a run whose frames differ between passes (the
        benchmark would not compare like with like).
    """
    from gaavoid_cosim.bench.planner import RecordingPlanner
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation
    from gaavoid_cosim.experiments.runner import default_plant_path, open_plant

    for name, value, least in (("seeds", seeds, 1), ("first_seed", first_seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1, got {repeats!r}")
    config = RunConfig(
        scenario=scenario, planner=planner, pid=pid, seed=first_seed, duration=duration
    )
    path = Path(plant) if plant is not None else default_plant_path()
    loaded = open_plant(path, config.rtol, config.plant_map_path(), kind=interface)
    block = list(range(first_seed, first_seed + seeds))
    passes: list[dict[str, float]] = []
    with CoSimulation(config, plant=loaded) as sim:
        h = sim.frame_period
        controller: Any = sim.controller
        bare = controller.planner
        recorder = RecordingPlanner(bare)
        controller.planner = recorder  # the untimed pass records every decision's inputs
        calls: dict[int, list[tuple[float, Any]]] = {}
        lengths: dict[int, int] = {}
        try:
            for seed in block:
                recorder.times, recorder.inputs = [], []
                sim.reset(seed)
                lengths[seed] = len(sim.run().log)
                calls[seed] = list(zip(recorder.times, recorder.inputs, strict=True))
        finally:
            controller.planner = bare
        for r in range(repeats):
            total, plant_in_run, results = _timed_runs(sim, block)
            for seed, result in zip(block, results, strict=True):
                if len(result.log) != lengths[seed]:
                    raise ValueError(
                        f"seed {seed}: {len(result.log)} frames in a timed pass, "
                        f"{lengths[seed]} in the recorded one"
                    )
            decision = sum(_decision_seconds(res) for res in results)
            floor = sum(replay_plant(loaded, res, h) for res in results)
            bare_s = sum(replay_decisions(bare, seed, calls[seed]) for seed in block)
            n = sum(lengths.values())
            row = {
                "frames": float(n),
                "total": 1e3 * total / n,
                "plant": 1e3 * plant_in_run / n,
                "decision": 1e3 * decision / n,
                "rest": 1e3 * (total - plant_in_run - decision) / n,
                "floor": 1e3 * floor / n,
                "bare_decision": 1e3 * bare_s / n,
            }
            passes.append(row)
            if progress:
                printer(
                    f"  pass {r + 1}/{repeats}: {n} frames, rest {row['rest']:.4f} ms/frame, "
                    f"plant-only floor {row['floor']:.4f} ms/frame"
                )

    def med(key: str) -> float:
        return statistics.median(p[key] for p in passes)

    report = FrameBench(
        scenario=str(scenario),
        planner=planner,
        pid=pid,
        seeds=block,
        frames=int(passes[0]["frames"]),
        total=med("total"),
        plant=med("plant"),
        decision=med("decision"),
        rest=med("rest"),
        floor=med("floor"),
        bare_decision=med("bare_decision"),
        repeats=repeats,
        passes=passes,
    )
    _print(report, printer)
    return report


def _print(b: FrameBench, printer: Callable[[str], None]) -> None:
    seeds = f"{b.seeds[0]}-{b.seeds[-1]}" if len(b.seeds) > 1 else f"{b.seeds[0]}"
    printer(
        f"\nframe cost: {b.planner} planner, {b.pid} PID, scenario {b.scenario}, seeds {seeds} "
        f"({b.frames} frames per pass; medians of {b.repeats} passes, this process)"
    )
    printer(f"{'':36s} {'ms/frame':>9s} {'x floor':>8s}")
    rows = [
        ("plant-only floor (replayed inputs)", b.floor),
        ("bare decision (recorded inputs)", b.bare_decision),
        ("run, per frame", b.total),
        ("  plant step + sensitivity", b.plant),
        ("  planner decision", b.decision),
        ("  rest: the frame overhead", b.rest),
    ]
    for label, value in rows:
        printer(f"{label:36s} {value:9.4f} {b.ratio(value):8.3f}")
