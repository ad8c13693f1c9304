"""Tests of the planner benchmark (gaavoid_cosim.bench.planner), with tiny settings.

They check that the benchmark runs and reports consistent numbers, never a speed.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.bench.planner import (
    _aggregate,
    bench_planner,
    bench_readings,
    record_states,
    time_decisions,
)
from gaavoid_cosim.experiments.readings import Reading, ReadingError, load_reading


@pytest.mark.slow
def test_tiny_benchmark_reports_every_table(reference_fmu: Path, capsys):
    planners = ("paper", "rollout", "straight")
    if importlib.util.find_spec("pyrvo") is not None:
        planners = ("paper", "rollout", "orca", "straight")
    report = bench_planner(
        seeds=[3],
        plant=reference_fmu,
        scenarios=("paper",),
        planners=planners,
        duration=1.0,
        state_seeds=1,
        max_states=8,
    )
    out = capsys.readouterr().out
    assert "1. decision time on 8 identical recorded states" in out
    assert "2. closed loop, scenario 'paper'" in out
    assert "3. run cost per frame" in out
    assert "reading today" in out.splitlines()[0]
    assert set(report.decision) == {"today"} and set(report.decision["today"]) == set(planners)
    assert all(
        d["states"] == 8 and d["p99_ms"] >= d["p50_ms"] > 0.0
        for d in report.decision["today"].values()
    )
    table = report.closed_loop["paper"]["today"]
    assert set(table) == set(planners)
    for row in table.values():
        assert row["runs"] == 1 and row["errors"] == 0
        assert 0.0 <= row["success"] <= 1.0 and row["collisions_per_run"] >= 0.0
        assert row["ms_per_frame"] > 0.0
    # a 1 s run cannot reach the goal 18 m away
    assert table["straight"]["success"] == 0.0 and math.isnan(table["straight"]["travel_time"])
    assert report.floor_ms_per_frame > 0.0
    assert report.to_dict()["closed_loop"]["paper"]["today"]["straight"]["travel_time"] is None
    assert [(r["planner"], r["reading"], r["seed"]) for r in report.runs] == [
        (p, "today", 3) for p in planners
    ]


def test_decisions_are_timed_on_the_same_states(reference_fmu: Path):
    states = record_states("paper", [0], reference_fmu, duration=0.3)
    assert len(states) == 9 and all(s.loop is not None for s in states)
    timed = time_decisions(states, ("paper", "straight"))
    assert {d["states"] for d in timed.values()} == {9}


def test_aggregate_counts():
    rows = [
        dict(success=True, travel_time=10.0, collisions=0, at_rest=0, predicted=0,
             fallback_fraction=0.0, decision_ms=[1.0, 2.0], frames=300, wall_time=0.6,
             error=None),
        dict(success=False, travel_time=math.nan, collisions=3, at_rest=1, predicted=2,
             fallback_fraction=0.5, decision_ms=[3.0], frames=100, wall_time=0.2,
             error=None),
    ]  # fmt: skip
    a = _aggregate(rows)
    assert a["success"] == 0.5 and a["clean"] == 0.5
    assert a["collisions_per_run"] == 1.5 and a["at_rest_per_run"] == 0.5
    assert a["predicted_per_run"] == 1.0 and a["travel_time"] == 10.0
    assert a["decision_mean_ms"] == pytest.approx(2.0)
    assert a["ms_per_frame"] == pytest.approx(2.0)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"seeds": []}, "seeds"),
        ({"planners": ("nosuch",)}, "unknown planner .nosuch.; known: paper"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bench_planner(**{"seeds": 1, **kwargs}, show=False)


# ----------------------------------------------------------------------------- readings
def test_readings_are_labelled_by_their_text_and_checked_once():
    assert bench_readings(None) == {"today": Reading()}
    both = bench_readings(["today", "paper-calibrated"])
    assert list(both) == ["today", "paper-calibrated"]
    assert both["paper-calibrated"] == load_reading("paper-calibrated")
    assert not both["paper-calibrated"].is_default
    assert list(bench_readings("brake_gain=4")) == ["brake_gain=4"]
    with pytest.raises(ReadingError, match="'today' and 'brake_gain=1' are the same reading"):
        bench_readings(["today", "brake_gain=1"])  # 1 is today's brake gain
    with pytest.raises(ReadingError, match="at least one reading"):
        bench_readings([])


def test_every_run_is_made_under_the_reading(reference_fmu: Path, capsys):
    """The rows of two readings on one seed are the runs RunConfig(reading=...) makes."""
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    readings = ["today", "perception_range=2"]
    report = bench_planner(
        seeds=[0],
        plant=reference_fmu,
        scenarios=("paper",),
        planners=("rollout",),
        duration=3.0,
        reading=readings,
        state_seeds=0,
    )
    out = capsys.readouterr().out
    assert "readings today, perception_range=2 (the same seeds under each)" in out
    assert "rollout    perception_range=2 " in out  # the closed-loop table's reading column
    assert report.settings["readings"] == {r: r for r in readings}
    rows = {r["reading"]: r for r in report.runs}
    assert set(rows) == set(readings) and all(r["error"] is None for r in rows.values())
    for text in readings:
        alone = run(
            RunConfig(seed=0, planner="rollout", plant=reference_fmu, duration=3.0, reading=text)
        )
        assert rows[text]["min_clearance"] == alone.metrics().min_clearance
    # a 2 m perception changes the run: the reading reached it
    assert rows["today"]["min_clearance"] != rows["perception_range=2"]["min_clearance"]


def test_recorded_states_follow_the_reading(reference_fmu: Path):
    def farthest(states) -> float:
        gaps = [
            float(np.max(np.linalg.norm(s.obstacles.positions - s.position, axis=1)
                         - s.obstacles.radii))
            for s in states
            if len(s.obstacles.radii)
        ]  # fmt: skip
        return max(gaps)

    today = record_states("paper", [0], reference_fmu, duration=3.0)
    near = record_states("paper", [0], reference_fmu, duration=3.0, reading="perception_range=2")
    assert len(near) == len(today) == 90
    assert farthest(today) > 2.0 >= farthest(near)


def test_a_bad_reading_is_refused_before_anything_runs(tmp_path: Path, monkeypatch):
    import gaavoid_cosim.bench.planner as bench

    def no_run(*args, **kwargs):
        raise AssertionError("a run started")

    monkeypatch.setattr(bench, "record_states", no_run)
    monkeypatch.setattr(bench, "_floor_ms_per_frame", no_run)
    with pytest.raises(ReadingError, match="unknown preset 'bogus'"):
        bench_planner(seeds=1, reading="bogus", show=False)
    with pytest.raises(ReadingError, match="option brake_gain: must be > 0"):
        bench_planner(seeds=1, reading=["today", "brake_gain=-1"], show=False)
    # a reading that builds but cannot apply to a scenario is named with it
    source = Path(bench.__file__).parents[1] / "world" / "scenarios" / "paper.toml"
    text = source.read_text(encoding="utf-8").replace('name = "large"', 'name = "big"')
    scenario = tmp_path / "no-large.toml"
    scenario.write_text(text, encoding="utf-8")
    with pytest.raises(ReadingError, match=r"reading 'obstacle_speeds=large-slow' on scenario"):
        bench_planner(
            seeds=1,
            scenarios=(str(scenario),),
            planners=("straight",),
            reading="obstacle_speeds=large-slow",
            show=False,
        )


# ------------------------------------------------------------------ intervals, seeds, interface
def test_aggregate_gives_every_rate_its_interval():
    from gaavoid_cosim.experiments.intervals import poisson_rate, wilson

    row = dict(success=True, travel_time=10.0, collisions=0, at_rest=0, predicted=0,
               fallback_fraction=0.0, decision_ms=[1.0], frames=300, wall_time=0.6,
               error=None)  # fmt: skip
    hit = {**row, "collisions": 2, "at_rest": 1, "predicted": 2}
    a = _aggregate([row] * 7 + [hit] * 3)  # 10 runs, 3 with contact, 6 onsets
    assert a["success"] == 1.0 and a["success_ci"] == pytest.approx([0.72247, 1.0], abs=5e-6)
    assert a["clean"] == 0.7 and a["clean_ci"] == list(wilson(7, 10))
    assert a["collisions_per_run"] == 0.6
    assert a["collisions_per_run_ci"] == list(poisson_rate(6, 10))
    assert a["at_rest_per_run_ci"] == list(poisson_rate(3, 10))
    assert a["predicted_per_run_ci"] == list(poisson_rate(6, 10))
    assert (a["successes"], a["clean_runs"], a["onsets"]) == (10, 7, 6)
    none = _aggregate([])
    assert math.isnan(none["success"]) and all(math.isnan(x) for x in none["clean_ci"])


def test_a_block_of_fresh_seeds_and_the_interface_are_recorded(reference_fmu: Path, capsys):
    report = bench_planner(
        seeds=range(4000, 4002),
        plant=reference_fmu,
        scenarios=("paper",),
        planners=("straight",),
        duration=0.3,
        interface="me",
        state_seeds=0,
    )
    out = capsys.readouterr().out
    s = report.settings
    assert (s["seeds"], s["first_seed"], s["seed_list"]) == (2, 4000, [4000, 4001])
    assert (s["interface"], s["interface_ran"]) == ("me", "ME")
    assert [r["seed"] for r in report.runs] == [4000, 4001]
    assert "2 seeds (4000-4001)" in out.splitlines()[0] and "interface me (ME ran)" in out
    # 0.3 s cannot reach the goal: 0 of 2, Wilson [0, 0.658]
    assert "straight     0.000 [0.000, 0.658]" in out
    assert report.floor_me_ms_per_frame == report.floor_ms_per_frame > 0.0
    assert report.to_dict()["closed_loop"]["paper"]["today"]["straight"]["success_ci"] == [
        0.0,
        pytest.approx(0.65762, abs=5e-6),
    ]


def test_an_interface_the_fmu_lacks_or_a_bad_one_is_refused_before_any_run(
    reference_fmu: Path, tmp_path: Path, monkeypatch
):
    from support.fmu_variants import without_interface

    from gaavoid_cosim.bench import planner as bench
    from gaavoid_cosim.fmi.plant import PlantLoadError

    def must_not_run(*args):
        raise AssertionError("a run started")

    monkeypatch.setattr(bench, "_one_run", must_not_run)
    monkeypatch.setattr(bench, "record_states", must_not_run)
    me_only = without_interface(reference_fmu, "CS", tmp_path / "me_only.fmu")
    with pytest.raises(PlantLoadError, match="has no CoSimulation interface"):
        bench_planner(seeds=1, plant=me_only, planners=("straight",), interface="cs", show=False)
    with pytest.raises(ValueError, match="interface must be one of auto, me, cs"):
        bench_planner(seeds=1, plant=me_only, planners=("straight",), interface="x", show=False)
    with pytest.raises(ValueError, match="seeds must be >= 0"):
        bench_planner(seeds=[-1], plant=me_only, planners=("straight",), show=False)


def test_on_cosimulation_the_run_cost_is_read_against_the_me_floor_too(reference_fmu: Path, capsys):
    from support.fmu_variants import offers

    if offers(reference_fmu) != {"ME", "CS"}:
        pytest.skip("this build of the reference plant has one interface")
    report = bench_planner(
        seeds=[0],
        plant=reference_fmu,
        scenarios=("paper",),
        planners=("straight",),
        duration=0.3,
        interface="cs",
        state_seeds=0,
    )
    out = capsys.readouterr().out
    assert report.settings["interface_ran"] == "CS"
    assert report.floor_ms_per_frame > 0.0 and report.floor_me_ms_per_frame > 0.0
    assert "ms/frame on CS" in out and "ms/frame on ME" in out and "x ME floor" in out
    assert "run per frame on CS vs the ME floor" in out
