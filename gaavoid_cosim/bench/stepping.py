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

from gaavoid_cosim.bench.profile import H, input_profile
from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.plant import Plant

# H and input_profile live in bench.profile: the isolation benchmark, which this one calls,
# steps them too.


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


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


def rhs_evaluations(plant: Plant) -> int | None:
    """Right-hand sides the instance's ``fmi3DoStep`` has evaluated, or None.

    The project's FMUs export ``pm_rhs_evaluations`` (not an FMI function) so
    that the cost of a CoSimulation step can be counted, free of machine load;
    a foreign FMU does not have it.
    """
    import ctypes

    fmu = plant._fmu
    count = getattr(getattr(fmu, "dll", None), "pm_rhs_evaluations", None)
    if count is None:
        return None
    count.restype, count.argtypes = ctypes.c_ulonglong, [ctypes.c_void_p]
    return int(count(fmu.component))


def _interfaces(plant_path: str | Path, interface: str) -> list[str]:
    """The interfaces (``"ME"``, ``"CS"``) to time: the one asked, or every one offered."""
    from gaavoid_cosim.fmi.plant import read_model_description

    md = read_model_description(plant_path)
    offered = [k for k, el in (("ME", md.modelExchange), ("CS", md.coSimulation)) if el]
    if interface == "auto":
        return offered
    kind = interface.upper()
    if kind not in offered:
        raise ValueError(
            f"{plant_path}: has no {kind} interface (offers: {', '.join(offered) or 'none'})"
        )
    return [kind]


def bench_stepping(
    plant_path: str | Path,
    frames: int = 600,
    repeats: int = 5,
    *,
    interface: str = "auto",
    progress: bool = False,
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
    interface : {"auto", "me", "cs"}
        The interface whose rows are timed; ``"auto"`` times every interface the
        FMU offers, side by side.
    progress : bool
        Show a progress bar (one step per row) on stderr.

    Returns
    -------
    dict
        Row name -> microseconds per step (or per call for the floor); and
        the isolation ratios (isolated / in-process, wall and CPU time, plant
        only and closed loop) of :func:`gaavoid_cosim.bench.isolation.bench_isolation`.

    Notes
    -----
    Per interface, three ways through fmpy are timed on the same input
    profile: fmpy's low-level FMI functions on buffers made once
    (:class:`~gaavoid_cosim.fmi.calls.FrameCalls`: set the inputs, step, get the
    outputs), fmpy's convenience methods (``setFloat64``, ``doStep``,
    ``getFloat64``; CoSimulation only), and the project's :class:`Plant`
    adapter (contract names, checks, the solver for Model Exchange).
    """
    from gaavoid_cosim.experiments.executor import progress_bar
    from gaavoid_cosim.fmi.calls import FrameCalls
    from plant_models.reference import make_integrator

    kinds = _interfaces(plant_path, interface)
    evaluations: float | None = None
    profile = input_profile(frames)
    names = list(contract.INPUTS)
    rows: dict[str, float] = {}
    bar = progress_bar(1 + 3 * len(kinds) + 1, "stepping", unit="row", enabled=progress)
    for kind in kinds:
        with Plant(plant_path, kind=kind) as plant:
            plant.reset()
            if "raw FMI get call (floor)" not in rows:
                rows["raw FMI get call (floor)"] = _raw_call_floor(plant, 20000) * 1e6
                bar.update(1)
            reset_only = _median_time(plant.reset, repeats)

            def adapter_loop(plant: Plant = plant) -> None:
                plant.reset()
                for u in profile:
                    plant.step(H, dict(zip(names, u, strict=True)))

            solver = ", CVode re-init" if kind == "ME" else ""
            rows[f"{kind}: Plant.step (adapter{solver})"] = (
                (_median_time(adapter_loop, repeats) - reset_only) / frames * 1e6
            )
            bar.update(1)
            if kind == "CS":
                in_vrs, out_vrs = plant._in_vrs, plant._out_vrs

                def calls_loop(plant: Plant = plant, vrs=(in_vrs, out_vrs)) -> None:
                    plant.reset()  # a new instance: buffers for it
                    calls, t = FrameCalls(plant._fmu, plant.info.fmi_version, *vrs), 0.0
                    for u in profile:
                        calls.set(u)
                        calls.do_step(t, H)
                        calls.get()
                        t += H

                def convenience_loop(plant: Plant = plant, vrs=(in_vrs, out_vrs)) -> None:
                    plant.reset()
                    fmu, t = plant._fmu, 0.0
                    for u in profile:
                        fmu.setFloat64(vrs[0], list(u))
                        fmu.doStep(t, H)
                        fmu.getFloat64(vrs[1])
                        t += H

                rows["CS: set + doStep + get (fmpy FMI calls, buffers once)"] = (
                    (_median_time(calls_loop, repeats) - reset_only) / frames * 1e6
                )
                plant.reset()
                for u in profile:  # one more pass, counted instead of timed
                    plant.step(H, dict(zip(names, u, strict=True)))
                counted = rhs_evaluations(plant)
                if counted is not None:
                    evaluations = counted / frames
                bar.update(1)
                if plant.info.fmi_version == "3.0":
                    rows["CS: set + doStep + get (fmpy methods)"] = (
                        (_median_time(convenience_loop, repeats) - reset_only) / frames * 1e6
                    )
                bar.update(1)
            else:
                bar.update(2)

            def sens_loop(plant: Plant = plant) -> None:
                for _ in range(frames):
                    plant.speed_sensitivity(H)

            rows[f"{kind}: speed sensitivity ({plant.sensitivity_source})"] = (
                _median_time(sens_loop, repeats) / frames * 1e6
            )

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
    me_step = rows.get("ME: Plant.step (adapter, CVode re-init)")
    print(f"stepping benchmark: {frames} frames at 30 Hz, median of {repeats}")
    print(f"{'':56s} {'us/step':>10s} {'x raw call':>11s} {'x ME step':>10s}")
    for label, us in rows.items():
        vs_me = f"{us / me_step:10.3f}" if me_step else f"{'-':>10s}"
        print(f"{label:56s} {us:10.2f} {us / floor:11.1f} {vs_me}")
    if evaluations is not None:
        rows["CS: right-hand-side evaluations per step (a count)"] = evaluations
        print(
            f"CS: the FMU's embedded integrator evaluated the right-hand side {evaluations:.1f} "
            "times per step on this profile (a count, free of machine load)"
        )
    # What running the plant in a child process costs (gaavoid_cosim.bench.isolation).
    from gaavoid_cosim.bench.isolation import bench_isolation

    for loop, row in bench_isolation(plant_path, frames, repeats, interface=interface).items():
        rows[f"isolation wall ratio, {loop}"] = row["wall ratio"]
        rows[f"isolation cpu ratio, {loop}"] = row["cpu ratio"]
    return rows
