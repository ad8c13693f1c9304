"""What isolating the plant in a child process costs per frame, as a ratio measured in one run.

Two loops, each timed in both modes, the modes interleaved repeat by repeat
so that a change of the machine's load hits both alike:

* **plant only**: per frame what the frame loop asks of the plant -- the
  speed sensitivity, then one step with new inputs (the stepping benchmark's
  input profile);
* **closed loop**: the paper's stack on the ``paper`` scenario, seed 0, through
  :func:`~gaavoid_cosim.experiments.cosim.simulate` (what a run costs).

Wall time is what a run waits; CPU time (this process plus the child, from
``/proc``) is what the machine spends.  On a machine shared with other
busy processes the wall-time overhead grows: every frame hands the CPU to the
child and back, and each hand-over may wait for a core.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gaavoid_cosim.bench.profile import H, input_profile
from gaavoid_cosim.core import contract

__all__ = ["bench_isolation"]


def _child_cpu(pid: int | None) -> float:
    """CPU seconds (user + system) the process ``pid`` has used; 0 when unknown."""
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _timed(fn: Callable[[], int], pid: Callable[[], int | None]) -> tuple[float, float]:
    """Wall and CPU seconds per frame of ``fn()`` (which returns its frame count)."""
    c0, p0, w0 = _child_cpu(pid()), time.process_time(), time.perf_counter()
    frames = fn()
    wall = time.perf_counter() - w0
    cpu = time.process_time() - p0 + _child_cpu(pid()) - c0
    return wall / frames, cpu / frames


def bench_isolation(
    plant_path: str | Path,
    frames: int = 600,
    repeats: int = 5,
    closed_loop: bool = True,
    *,
    interface: str = "auto",
) -> dict[str, dict[str, float]]:
    """Time in-process against isolated stepping; print microseconds per frame and the ratios.

    Parameters
    ----------
    plant_path : str or pathlib.Path
        The FMU.
    frames : int
        Frames per timed plant-only loop (the closed loop runs half as many).
    repeats : int
        Timed loops per mode; the median is reported.
    closed_loop : bool
        Also time the paper's stack.
    interface : {"auto", "me", "cs"}
        The FMI interface both plants step (``"auto"``: CoSimulation when the
        FMU has it).

    Returns
    -------
    dict
        ``{"plant only": {...}, "closed loop": {...}}``, each with
        ``in-process wall``, ``isolated wall``, ``in-process cpu``,
        ``isolated cpu`` (microseconds per frame) and the two ratios.
    """
    from gaavoid_cosim.controllers.stack import PaperController
    from gaavoid_cosim.experiments.config import RunConfig, plant_kind
    from gaavoid_cosim.experiments.cosim import simulate
    from gaavoid_cosim.experiments.limits import RunLimits
    from gaavoid_cosim.experiments.runner import resolve_scenario
    from gaavoid_cosim.fmi.isolated import IsolatedPlant
    from gaavoid_cosim.fmi.plant import Plant

    profile = [dict(zip(contract.INPUTS, u, strict=True)) for u in input_profile(frames)]
    scenario = resolve_scenario("paper")
    x0, y0 = scenario.robot.start
    stack = RunConfig().stack_config(scenario.run.frame_rate)
    plants: dict[str, Any] = {
        "in-process": Plant(plant_path, kind=plant_kind(interface)),
        "isolated": IsolatedPlant(plant_path, kind=plant_kind(interface)),
    }

    def plant_only(plant) -> Callable[[], int]:
        def loop() -> int:
            plant.reset_pose(x0, y0, scenario.robot.course)
            for u in profile:
                plant.speed_sensitivity(H)
                plant.step(H, u)
            return len(profile)

        return loop

    def closed(plant) -> Callable[[], int]:
        def loop() -> int:
            result = simulate(
                plant,
                PaperController(stack),
                scenario,
                0,
                duration=max(frames // 2, 1) * H,
                stop_at_goal=False,
                limits=RunLimits(isolate="never"),
            )
            if result.error:
                raise RuntimeError(result.error)
            return len(result.log)

        return loop

    loops = {"plant only": plant_only}
    if closed_loop:
        loops["closed loop"] = closed
    out: dict[str, dict[str, float]] = {}
    try:
        for plant in plants.values():  # warm up: child started, caches filled
            plant_only(plant)()
        for name, make in loops.items():
            samples: dict[str, list[tuple[float, float]]] = {m: [] for m in plants}
            for _ in range(repeats):
                for mode, plant in plants.items():
                    pid = (
                        (lambda p=plant: getattr(p, "pid", None))
                        if mode == "isolated"
                        else (lambda: None)
                    )
                    samples[mode].append(_timed(make(plant), pid))
            row: dict[str, float] = {}
            for mode in plants:
                row[f"{mode} wall"] = 1e6 * statistics.median(s[0] for s in samples[mode])
                row[f"{mode} cpu"] = 1e6 * statistics.median(s[1] for s in samples[mode])
            row["wall ratio"] = row["isolated wall"] / row["in-process wall"]
            row["cpu ratio"] = (
                row["isolated cpu"] / row["in-process cpu"] if row["in-process cpu"] else math.nan
            )
            out[name] = row
    finally:
        for plant in plants.values():
            plant.close()
    print()
    kind = plants["in-process"].info.kind
    print(
        f"isolation: the plant in a child process vs in this process, median of {repeats}, "
        f"{kind} interface"
    )
    print(
        f"{'loop (per frame)':28s} {'in-process':>12s} {'isolated':>12s} {'ratio':>7s}"
        f" {'cpu in-proc':>12s} {'cpu isol.':>12s} {'ratio':>7s}"
    )
    for name, row in out.items():
        print(
            f"{name:28s} {row['in-process wall']:9.1f} us {row['isolated wall']:9.1f} us "
            f"{row['wall ratio']:7.3f} {row['in-process cpu']:9.1f} us "
            f"{row['isolated cpu']:9.1f} us {row['cpu ratio']:7.3f}"
        )
    return out
