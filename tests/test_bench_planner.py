"""Tests of the planner benchmark (gaavoid_cosim.bench.planner), with tiny settings.

They check that the benchmark runs and reports consistent numbers, never a speed.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from gaavoid_cosim.bench.planner import _aggregate, bench_planner, record_states, time_decisions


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
    assert set(report.decision) == set(planners)
    assert all(
        d["states"] == 8 and d["p99_ms"] >= d["p50_ms"] > 0.0 for d in report.decision.values()
    )
    table = report.closed_loop["paper"]
    assert set(table) == set(planners)
    for row in table.values():
        assert row["runs"] == 1 and row["errors"] == 0
        assert 0.0 <= row["success"] <= 1.0 and row["collisions_per_run"] >= 0.0
        assert row["ms_per_frame"] > 0.0
    # a 1 s run cannot reach the goal 18 m away
    assert table["straight"]["success"] == 0.0 and math.isnan(table["straight"]["travel_time"])
    assert report.floor_ms_per_frame > 0.0
    assert report.to_dict()["closed_loop"]["paper"]["straight"]["travel_time"] is None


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
        ({"planners": ("dwa",)}, "unknown planner .dwa.; known: paper"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        bench_planner(**{"seeds": 1, **kwargs}, show=False)
