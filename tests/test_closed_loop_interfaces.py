"""The paper scenario closed loop under both FMI interfaces of the reference FMU.

Model Exchange runs at a tight CVODES tolerance (rtol 1e-10): at the run's
default rtol of 1e-6 its own integration error (millimetres over 30 s) is what
differs, not the CoSimulation step.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

SEEDS = range(50)
FRAME = 1.0 / 30.0


def _one(args: tuple[str, int, str]) -> tuple[bool, float, int, str]:
    import gaavoid_cosim as gc
    from gaavoid_cosim.experiments.limits import RunLimits

    plant, seed, interface = args
    rtol = 1e-10 if interface == "me" else 1e-6
    config = gc.RunConfig(seed=seed, plant=plant, interface=interface, rtol=rtol)
    # in process: the FMU is the project's own build (a temporary copy of it)
    result = gc.run(config, limits=RunLimits(isolate="never"))
    m = result.metrics()
    return m.success, m.travel_time, m.collisions, result.plant.kind


@pytest.mark.slow
def test_both_interfaces_arrive_in_the_same_runs_at_the_same_time(reference_fmu: Path) -> None:
    jobs = [(str(reference_fmu), seed, i) for seed in SEEDS for i in ("me", "cs")]
    with ProcessPoolExecutor(2) as pool:
        done = dict(zip(jobs, pool.map(_one, jobs), strict=True))
    runs = {
        seed: (done[(str(reference_fmu), seed, "me")], done[(str(reference_fmu), seed, "cs")])
        for seed in SEEDS
    }
    assert all(me[3] == "ME" and cs[3] == "CS" for me, cs in runs.values())
    assert [seed for seed, (me, cs) in runs.items() if me[0] != cs[0]] == []
    arrived = [(me, cs) for me, cs in runs.values() if me[0]]
    within = sum(abs(me[1] - cs[1]) <= FRAME + 1e-9 for me, cs in arrived)
    assert len(arrived) >= 45  # the paper scenario: nearly every run arrives
    assert within >= 0.95 * len(arrived), [
        (seed, me[1], cs[1]) for seed, (me, cs) in runs.items() if abs(me[1] - cs[1]) > FRAME
    ]
