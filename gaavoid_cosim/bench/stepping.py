"""Benchmarks: every number is printed beside a floor measured in the same run.

Nothing here asserts a speed; the tests only check that the benchmarks run.
Timings are medians over repeats, in microseconds per communication step.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.plant import Plant

H = 1.0 / 30.0


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def input_profile(frames: int) -> np.ndarray:
    """A torque/brake/steering profile, shape (frames, 6), in contract input order.

    Drive for the first half with a slowly varying torque and a steering sweep,
    then brake: every input changes every frame, as under closed-loop control.
    """
    t = np.arange(frames) * H
    half = frames // 2
    tau = np.where(np.arange(frames) < half, 0.6 + 0.3 * np.sin(2.0 * t), 0.0)
    brake = np.where(np.arange(frames) < half, 0.0, 2.0)
    delta = math.pi / 2 + 0.6 * np.sin(0.8 * t)
    return np.column_stack([tau, tau, tau, tau, brake, delta])


def _raw_call_floor(plant: Plant, calls: int) -> float:
    """Seconds per raw ``fmi*GetFloat64``/``fmi2GetReal`` call (ctypes, no fmpy wrapper)."""
    import ctypes

    fmu = plant._fmu
    vr = plant._out_vrs[:1]
    vals = (ctypes.c_double * 1)()
    if plant.info.fmi_version == "3.0":
        get3 = fmu.fmi3GetFloat64
        vrs3 = (ctypes.c_uint32 * 1)(*vr)  # fmi3ValueReference: uint32_t

        def call() -> None:
            get3(fmu.component, vrs3, 1, vals, 1)
    else:
        get2 = fmu.fmi2GetReal
        vrs2 = (ctypes.c_uint * 1)(*vr)  # fmi2ValueReference: unsigned int

        def call() -> None:
            get2(fmu.component, vrs2, 1, vals)

    def loop() -> None:
        for _ in range(calls):
            call()

    return _median_time(loop, 5) / calls


def bench_stepping(
    plant_path: str | Path, frames: int = 600, repeats: int = 5, *, progress: bool = False
) -> dict:
    """Time fmpy stepping of the FMU against the raw FMI call and direct CasADi.

    Parameters
    ----------
    plant_path : path
        The reference plant FMU (the CasADi row uses the reference model).
    frames : int
        Communication steps per timed loop (600 = 20 s at 30 Hz).
    repeats : int
        Timed loops per row; the median is reported.
    progress : bool
        Show a progress bar (one step per row) on stderr.

    Returns
    -------
    dict
        Row name -> microseconds per step (or per call for the floor); and
        the isolation ratios (isolated / in-process, wall and CPU time, plant
        only and closed loop) of :func:`gaavoid_cosim.bench.isolation.bench_isolation`.
    """
    from gaavoid_cosim.experiments.executor import progress_bar
    from plant_models.reference import make_integrator

    profile = input_profile(frames)
    names = list(contract.INPUTS)
    rows: dict[str, float] = {}
    bar = progress_bar(4, "stepping", unit="row", enabled=progress)
    with Plant(plant_path) as plant:
        plant.reset()
        rows["raw FMI get call (floor)"] = _raw_call_floor(plant, 20000) * 1e6
        bar.update(1)

        def fmpy_loop() -> None:
            plant.reset()
            for u in profile:
                plant.step(H, dict(zip(names, u, strict=True)))

        reset_only = _median_time(plant.reset, repeats)
        rows["fmpy stepping (adapter, CVode re-init)"] = (
            (_median_time(fmpy_loop, repeats) - reset_only) / frames * 1e6
        )
        bar.update(1)

        def sens_loop() -> None:
            for _ in range(frames):
                plant.speed_sensitivity(H)

        rows["speed sensitivity (directional derivatives)"] = (
            _median_time(sens_loop, repeats) / frames * 1e6
        )
        bar.update(1)

    for label, rtol in (("direct CasADi CVODES, rtol 1e-6", 1e-6),):
        integrator = make_integrator(H, rtol=rtol, atol=rtol * 1e-2)
        x0 = np.array([5.0, 1.0, 0.0, math.pi / 2])

        def casadi_loop(integrator=integrator, x0=x0) -> None:
            x = x0
            for u in profile:
                x = integrator(x, u)

        rows[label] = _median_time(casadi_loop, repeats) / frames * 1e6
        bar.update(1)
    bar.close()

    floor = rows["raw FMI get call (floor)"]
    fmpy_step = rows["fmpy stepping (adapter, CVode re-init)"]
    print(f"stepping benchmark: {frames} frames at 30 Hz, median of {repeats}")
    print(f"{'':48s} {'us/step':>10s} {'x raw call':>11s} {'x fmpy step':>12s}")
    for label, us in rows.items():
        print(f"{label:48s} {us:10.2f} {us / floor:11.1f} {us / fmpy_step:12.3f}")
    # What running the plant in a child process costs (gaavoid_cosim.bench.isolation).
    from gaavoid_cosim.bench.isolation import bench_isolation

    for loop, row in bench_isolation(plant_path, frames, repeats).items():
        rows[f"isolation wall ratio, {loop}"] = row["wall ratio"]
        rows[f"isolation cpu ratio, {loop}"] = row["cpu ratio"]
    return rows
