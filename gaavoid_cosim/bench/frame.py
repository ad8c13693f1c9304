"""The frame benchmark: what one frame of the stack costs outside the plant and the decision.

One call of :func:`bench_frame` runs the stack (the paper mode by default) on
a scenario for a block of seeds, in this one process, with the plant loaded
in this process, and splits every frame's wall time into

* **plant**: the plant's ``step`` and ``speed_sensitivity`` calls (timed
  around each call);
* **decision**: the planner's ``step`` (the stack's own ``planner_time``
  column of the log);
* **rest**: everything else -- the frame overhead: perception, the
  planner's inputs, the reference filter, speed and steering controllers,
  the log, the world's motion, the goal and motion checks.

Beside it, measured in the same call, the **plant-only floor**: the same
plant reset to the same start and stepped with the inputs of the first
seed's run, replayed from its log in a bare loop (``speed_sensitivity`` and
``step`` per frame, nothing else).  Every row is printed in ms per frame and
as a ratio to that floor.  Each quantity is the median over ``repeats``
passes over the seeds; the first seed is run once, untimed, before them
(compilation and caches).

Timing the plant's calls adds two clock reads per call (about 0.1 us) to the
frame; they count in the plant's share.  Nothing here asserts a speed.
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

__all__ = ["FrameBench", "FrameSplit", "bench_frame", "plant_floor", "split_runs"]


@dataclass(frozen=True)
class FrameSplit:
    """Wall time of one pass over the seeds, split per frame.

    Attributes
    ----------
    frames : int
        Frames stepped over all the seeds.
    total, plant, decision : float
        Seconds: the runs (from the first step to the result), the plant's
        calls, the planner's decisions.
    """

    frames: int
    total: float
    plant: float
    decision: float

    @property
    def rest(self) -> float:
        """Seconds outside the plant and the decision."""
        return self.total - self.plant - self.decision

    def per_frame_ms(self) -> dict[str, float]:
        """Each share in ms per frame."""
        n = max(self.frames, 1)
        return {
            "total": 1e3 * self.total / n,
            "plant": 1e3 * self.plant / n,
            "decision": 1e3 * self.decision / n,
            "rest": 1e3 * self.rest / n,
        }


@dataclass
class FrameBench:
    """What :func:`bench_frame` measured (ms per frame, medians over the repeats)."""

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


def split_runs(sim: Any, seeds: list[int]) -> tuple[FrameSplit, list[Any]]:
    """Run ``sim`` (a reset-able :class:`~gaavoid_cosim.experiments.cosim.CoSimulation`) per seed.

    The plant's ``step`` and ``speed_sensitivity`` are timed for the length
    of the call (instance attributes over the methods, removed afterwards).

    Returns
    -------
    FrameSplit, list of RunResult
    """
    plant = sim.plant
    clock = _Clock()
    names = ("step", "speed_sensitivity")
    for name in names:
        setattr(plant, name, clock.wrap(getattr(plant, name)))
    results = []
    total = decision = 0.0
    frames = 0
    try:
        for seed in seeds:
            sim.reset(seed)
            t0 = time.perf_counter()
            result = sim.run()
            total += time.perf_counter() - t0
            results.append(result)
            frames += len(result.log)
            times = result.log["planner_time"]
            decision += float(np.sum(times[np.isfinite(times)]))
    finally:
        for name in names:
            vars(plant).pop(name, None)
    return FrameSplit(frames, total, clock.seconds, decision), results


def plant_floor(plant: Any, result: Any, frame_period: float) -> tuple[float, int]:
    """Seconds per frame of the plant alone, replaying the inputs of ``result``'s log.

    The plant is reset to the run's start (``log`` row 0) and stepped in a bare
    loop: ``speed_sensitivity(h)`` then ``step(h, inputs)`` per frame, the
    inputs the stack applied in that run (drive torque on every wheel, brake,
    steering command).

    Returns
    -------
    seconds_per_frame : float
    frames : int
    """
    log = result.log
    start = result.scenario.robot
    x0, y0 = start.start
    drive, brake, steer = log["tau_drive"], log["tau_brake"], log["delta_cmd"]
    inputs = [
        {
            "tau_fl": float(d),
            "tau_fr": float(d),
            "tau_rl": float(d),
            "tau_rr": float(d),
            "tau_brake": float(b),
            "delta_cmd": float(s),
        }
        for d, b, s in zip(drive, brake, steer, strict=True)
    ]
    plant.reset_pose(x0, y0, start.course)
    step, sens, h = plant.step, plant.speed_sensitivity, frame_period
    t0 = time.perf_counter()
    for u in inputs:
        sens(h)
        step(h, u)
    return (time.perf_counter() - t0) / max(len(inputs), 1), len(inputs)


def bench_frame(
    *,
    plant: str | Path | None = None,
    seeds: int = 6,
    first_seed: int = 0,
    scenario: str = "paper",
    planner: str = "paper",
    pid: str = "adaptive",
    repeats: int = 3,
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
    repeats : int
        Passes over the seeds, >= 1; every figure is the median over them.
    progress : bool
        Print a line per pass.
    printer : callable
        Where the lines go.

    Returns
    -------
    FrameBench
    """
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation
    from gaavoid_cosim.experiments.runner import default_plant_path, open_plant

    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be an integer >= 0, got {first_seed!r}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1, got {repeats!r}")
    config = RunConfig(scenario=scenario, planner=planner, pid=pid, seed=first_seed)
    path = Path(plant) if plant is not None else default_plant_path()
    loaded = open_plant(path, config.rtol, config.plant_map_path())
    block = list(range(first_seed, first_seed + seeds))
    passes: list[dict[str, float]] = []
    with CoSimulation(config, plant=loaded) as sim:
        h = sim.frame_period
        split_runs(sim, block[:1])  # warm-up: compilation, caches
        for r in range(repeats):
            split, results = split_runs(sim, block)
            floor, _ = plant_floor(loaded, results[0], h)
            row = split.per_frame_ms() | {"floor": 1e3 * floor, "frames": float(split.frames)}
            passes.append(row)
            if progress:
                printer(
                    f"  pass {r + 1}/{repeats}: {split.frames} frames, "
                    f"rest {row['rest']:.4f} ms/frame, floor {row['floor']:.4f} ms/frame"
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
    printer(f"{'':34s} {'ms/frame':>9s} {'x floor':>8s}")
    rows = [
        ("plant-only floor (replayed inputs)", b.floor),
        ("run, per frame", b.total),
        ("  plant step + sensitivity", b.plant),
        ("  planner decision", b.decision),
        ("  rest: the frame overhead", b.rest),
    ]
    for label, value in rows:
        printer(f"{label:34s} {value:9.4f} {b.ratio(value):8.3f}")
