"""The control study's data layer: paired intervals, the robust fixed PID, the arms' verdicts."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from scipy import stats

from gaavoid_cosim.analysis import robust
from gaavoid_cosim.controllers.adaptation import GainSet
from gaavoid_cosim.reports.control_baseline import (
    baseline_claims,
    baseline_verdict_lines,
    write_baseline_section,
)
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.studies.control_baseline import (
    ARM_METRICS,
    arm_row,
    compare_arms,
    paired_interval,
    tune_robust_pid,
    verdict_of,
)

#: A small plant box (2 points per range, no latency) keeps the tuning fast.
SMALL_BOX = robust.UncertaintyBox(points=2, latency_points=2).with_timing(30.0, 0.1)
THETA = GainSet(
    kp=(16.0, 32.0), ki=(0.4, 2.0), kd=(0.0, 1.0), sample_time=1 / 30, derivative_time_constant=0.1
)


def test_paired_interval_is_the_student_t_interval_of_the_differences() -> None:
    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    b = a + np.array([-0.5, -0.2, -0.4, -0.1, -0.3])
    iv = paired_interval(a, b)
    d = b - a
    lo, hi = stats.t.interval(0.95, d.size - 1, loc=d.mean(), scale=stats.sem(d))
    assert iv.pairs == 5
    assert iv.mean_difference == pytest.approx(d.mean())
    assert (iv.low, iv.high) == pytest.approx((lo, hi))
    assert iv.a_mean == pytest.approx(3.0) and iv.b_mean == pytest.approx(b.mean())
    assert verdict_of(iv) == "lower"
    assert verdict_of(paired_interval(b, a)) == "higher"


def test_paired_interval_drops_non_finite_pairs_and_needs_two() -> None:
    iv = paired_interval([1.0, math.nan, 2.0], [0.5, 1.0, math.inf])
    assert iv.pairs == 1 and math.isnan(iv.low) and verdict_of(iv) == "not resolved"
    assert paired_interval([], []).pairs == 0
    # an interval straddling zero is not resolved
    assert verdict_of(paired_interval([1.0, 2.0, 3.0], [1.1, 1.9, 3.05])) == "not resolved"
    with pytest.raises(ValueError, match="3 values against 2"):
        paired_interval([1.0, 2.0, 3.0], [1.0, 2.0])


def test_arm_row_counts_contacts_and_travel_time_only_at_the_goal() -> None:
    row = arm_row(
        {
            "success": True,
            "travel_time": 9.5,
            "collisions": 2,
            "wall_contacts": 1,
            "charge_rmse": 0.2,
        }
    )
    assert row == {"charge_rmse": 0.2, "travel_time": 9.5, "contacts": 3.0}
    miss = arm_row({"success": False, "travel_time": 9.5, "collisions": 0, "charge_rmse": 0.3})
    assert math.isnan(miss["travel_time"]) and miss["contacts"] == 0.0


def test_robust_pid_minimises_the_worst_ms_and_then_raises_ki_within_the_slack() -> None:
    t = tune_robust_pid(THETA, SMALL_BOX, grid=3)
    pts = robust.plant_points(SMALL_BOX)

    def ms(g: tuple[float, float, float]) -> float:
        return robust.robust_margins(g, pts, n_theta=1200).ms_max

    assert THETA.contains(t.gains) and THETA.contains(t.ms_minimum_gains)
    assert t.ms == pytest.approx(ms(t.gains))
    assert t.ms <= t.ms_minimum * (1 + t.tolerance) + 1e-12
    # no corner of Theta has a smaller worst Ms than the minimum found
    assert min(ms(tuple(v)) for v in THETA.vertices()) >= t.ms_minimum - 1e-9
    # Ki was raised at the optimum's (Kp, Kd): never below the minimiser's
    assert t.gains[0] == t.ms_minimum_gains[0] and t.gains[2] == t.ms_minimum_gains[2]
    assert t.gains[1] >= t.ms_minimum_gains[1]
    with pytest.raises(FrozenInstanceError):
        t.ms = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="grid must be an integer >= 2"):
        tune_robust_pid(THETA, SMALL_BOX, grid=1)
    with pytest.raises(ValueError, match="tolerance must be >= 0"):
        tune_robust_pid(THETA, SMALL_BOX, tolerance=-0.1)


def _fake_comparison():
    # two laws and two fixed arms on three seeds: numbers chosen so that each verdict differs
    tuning = tune_robust_pid(THETA, SMALL_BOX, grid=2)

    def rows(rmse, travel, contacts):
        return [
            {"charge_rmse": r, "travel_time": t, "contacts": c}
            for r, t, c in zip(rmse, travel, contacts, strict=True)
        ]

    arms = {
        "Table 4": {
            "gains": [20, 0.8, 8],
            "kind": "fixed",
            "per_seed": rows([0.30, 0.32, 0.31], [10.0, 11.0, 12.0], [0, 1, 0]),
        },
        "robust fixed PID": {
            "gains": list(tuning.gains),
            "kind": "fixed",
            "per_seed": rows([0.40, 0.42, 0.41], [10.0, 11.0, math.nan], [0, 0, 0]),
        },
        "MIT rule": {
            "gains": None,
            "kind": "adaptive",
            "per_seed": rows([0.20, 0.21, 0.23], [10.1, 10.9, 12.2], [0, 1, 0]),
        },
    }
    return compare_arms(
        (4, 5, 6),
        tuning,
        arms,
        ["MIT rule"],
        ["Table 4", "robust fixed PID"],
        {"Table 4": 11.1, "robust fixed PID": tuning.ms},
    )


def test_compare_arms_pairs_each_law_with_each_fixed_arm() -> None:
    b = _fake_comparison()
    assert set(b.intervals) == {"MIT rule vs Table 4", "MIT rule vs robust fixed PID"}
    rmse = b.intervals["MIT rule vs robust fixed PID"]["charge_rmse"]
    assert rmse.mean_difference == pytest.approx(np.mean([-0.20, -0.21, -0.18]))
    assert b.verdict["MIT rule vs robust fixed PID"]["charge_rmse"] == "lower"
    # the third seed's baseline run missed the goal: two pairs of travel times
    assert b.intervals["MIT rule vs robust fixed PID"]["travel_time"].pairs == 2
    assert b.verdict["MIT rule vs Table 4"]["contacts"] == "not resolved"
    numbers = b.numbers()
    assert numbers["seeds"] == [4, 5, 6]
    assert set(numbers["intervals"]["MIT rule vs Table 4"]) == {m for m, _u, _w in ARM_METRICS}


def test_the_baseline_renders_its_section_verdict_and_claims() -> None:
    b = _fake_comparison()
    doc = ReportDocument()
    assert write_baseline_section(doc, b, 12) == 13
    md = doc.markdown("figures")
    assert "12. Comparisons without confounds" in md
    assert "robust fixed PID" in md and "not resolved" in md
    lines = baseline_verdict_lines(b)
    assert (
        len(lines) == 1
        and "MIT rule buys a resolved improvement in RMSE with the PID in charge" in lines[0]
    )
    claims = baseline_claims(b, 12)
    assert [r[2] for r in claims] == ["measurement", "measurement"]
    assert all(r[3] == "12" for r in claims)
    assert write_baseline_section(ReportDocument(), None, 12) == 12
    assert baseline_verdict_lines(None) == [] and baseline_claims(None, 12) == []


def test_the_verdict_says_when_fixed_gains_at_the_laws_finals_track_better() -> None:
    tuning = tune_robust_pid(THETA, SMALL_BOX, grid=2)
    rows = lambda rmse: [  # noqa: E731
        {"charge_rmse": r, "travel_time": 10.0 + i, "contacts": 0.0} for i, r in enumerate(rmse)
    ]
    arms = {
        "MIT finals": {
            "gains": [39.6, 1.87, 1.76],
            "kind": "fixed",
            "per_seed": rows([0.20, 0.22, 0.21]),
        },
        "MIT rule": {"gains": None, "kind": "adaptive", "per_seed": rows([0.50, 0.52, 0.55])},
    }
    b = compare_arms((0, 1, 2), tuning, arms, ["MIT rule"], ["MIT finals"], {"MIT finals": 2.68})
    (line,) = baseline_verdict_lines(b)
    assert "MIT rule's own median finals (39.6, 1.87, 1.76)" in line and "higher" in line
    assert "not their moving" in line


def test_the_report_takes_the_certificates_the_analysis_computed() -> None:
    from types import SimpleNamespace

    from gaavoid_cosim.reports import control_certificates as cc

    done = object()
    an = SimpleNamespace(robust=SimpleNamespace(certificates=done), speed=None)
    assert cc.study_for(an) is done  # not computed again while the document is built
