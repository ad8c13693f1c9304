"""The frame benchmark runs, splits every frame and names bad settings (no speed is asserted)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.bench.frame import bench_frame, replay_decisions, replay_plant
from gaavoid_cosim.bench.planner import RecordingPlanner


def test_a_tiny_benchmark_splits_the_frames_and_prints_ratios(reference_fmu: Path) -> None:
    lines: list[str] = []
    b = bench_frame(
        plant=reference_fmu, seeds=2, first_seed=3, duration=0.5, repeats=2, printer=lines.append
    )
    assert b.seeds == [3, 4] and b.frames == 2 * 15 and len(b.passes) == 2
    for p in b.passes:  # the split adds up, pass by pass
        assert p["total"] == pytest.approx(p["plant"] + p["decision"] + p["rest"])
        assert p["plant"] > 0 and p["decision"] > 0 and p["floor"] > 0 and p["bare_decision"] > 0
    assert b.ratio(b.floor) == 1.0 and math.isfinite(b.ratio(b.rest))
    text = "\n".join(lines)
    assert "seeds 3-4" in text and "x floor" in text
    for label in ("plant-only floor", "bare decision", "planner decision", "rest: the frame"):
        assert label in text


def test_the_replays_do_the_runs_work_again(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation
    from gaavoid_cosim.experiments.runner import open_plant

    plant = open_plant(reference_fmu)
    with CoSimulation(RunConfig(seed=1, duration=0.3), plant=plant) as sim:
        sim.reset()
        result = sim.run()
        final = dict(plant.outputs())
        assert replay_plant(plant, result, sim.frame_period) > 0
        assert plant.outputs() == final  # the same inputs drive the plant to the same state
        # the recorded inputs make the planner decide what it decided in the run
        planner = sim.controller.planner
        recorder = RecordingPlanner(planner)
        sim.controller.planner = recorder
        sim.reset()
        logged = sim.run().log
        sim.controller.planner = planner
        calls = list(zip(recorder.times, recorder.inputs, strict=True))
        assert replay_decisions(planner, 1, calls) > 0
        planner.reset(1)
        again = np.array([planner.step(t, inputs) for t, inputs in calls])
        np.testing.assert_array_equal(again[:, 0], logged["v_plan_x"])
        np.testing.assert_array_equal(again[:, 1], logged["v_plan_y"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seeds": 0}, "seeds must be an integer >= 1"),
        ({"first_seed": -1}, "first_seed must be an integer >= 0"),
        ({"repeats": 0}, "repeats must be an integer >= 1"),
    ],
)
def test_bad_settings_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        bench_frame(plant="/nonexistent.fmu", **kwargs)


def test_the_command_refuses_an_unknown_planner(capsys) -> None:
    from gaavoid_cosim.cli import main

    assert main(["bench", "frame", "--planner", "nope"]) != 0
    assert "--planner: unknown planner 'nope'" in capsys.readouterr().err
