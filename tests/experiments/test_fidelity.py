"""The fidelity study: estimates, loss, screen variants, cache and a tiny calibration."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core.paper_numbers import TABLE3 as PAPER_TABLE3
from gaavoid_cosim.core.paper_numbers import TABLE5_PID_CHANGE as PAPER_PID_CHANGE_TABLE5
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.fidelity import (
    ARRIVAL_TARGET,
    TABLE2,
    Design,
    PaperTargets,
    RunCache,
    Trial,
    arrival_shortfall,
    best_first,
    calibrate,
    claims_loss,
    claims_ranking,
    loss,
    measure,
    run_design,
    screen_variants,
    table_alpha_growth,
    zscores,
)
from gaavoid_cosim.experiments.readings import METRIC_OPTIONS, OPTIONS, Reading
from gaavoid_cosim.studies.paper_stats import paper_alpha_growth

TARGETS = PaperTargets.from_table3(
    PAPER_TABLE3, pid_change=PAPER_PID_CHANGE_TABLE5, pid_change_se=0.05
)


def _paper_rows(seeds=(0, 1, 2, 3, 4), noise: float = 0.0) -> list[dict]:
    """Synthetic runs that reproduce the paper: Table 3 cells, Table 5's change, all arrive."""
    rng = np.random.default_rng(1)
    rows = []
    for (period, k), (ce, tt, co) in PAPER_TABLE3.items():
        for seed in seeds:
            jitter = math.exp(noise * rng.normal())
            for pid, scale in (("adaptive", 1.0), ("fixed", 1.0 / (1.0 + PAPER_PID_CHANGE_TABLE5))):
                rows.append(
                    {
                        "seed": seed,
                        "period": period,
                        "set": k,
                        "pid": pid,
                        "status": "ok",
                        "success": True,
                        "control_error_paper": ce * scale * jitter,
                        "travel_time": tt * jitter,
                        "collisions": co,
                    }
                )
    return rows


def test_targets_come_from_the_paper_table() -> None:
    assert TARGETS.period_change == pytest.approx(-0.2993, abs=1e-4)
    # The estimator on the paper's table is the paper report's.
    assert TARGETS.alpha_growth == pytest.approx(paper_alpha_growth(), rel=1e-9)
    assert table_alpha_growth(PAPER_TABLE3, [5, 10, 15, 30, 50]) == TARGETS.alpha_growth
    assert 0.1 < TARGETS.cell_log_sd_error < 0.3
    assert 0 < TARGETS.alpha_growth_se < 0.05
    assert TARGETS.cell_sd_collisions > 0


def test_runs_that_reproduce_the_paper_score_near_zero() -> None:
    est = measure(_paper_rows())
    assert est.period_change == pytest.approx(TARGETS.period_change, abs=1e-9)
    assert est.pid_change == pytest.approx(PAPER_PID_CHANGE_TABLE5, abs=1e-9)
    assert est.alpha_growth == pytest.approx(TARGETS.alpha_growth, abs=1e-9)
    assert est.arrival == 1.0
    total, terms = loss(est, TARGETS)
    assert total < 1e-6, terms


def test_the_loss_grows_with_the_distance_and_penalises_missing_arrivals() -> None:
    near = _paper_rows(noise=0.05)
    far = [dict(r, control_error_paper=r["control_error_paper"] * 5) for r in near]
    l_near, _ = loss(measure(near), TARGETS)
    l_far, terms = loss(measure(far), TARGETS)
    assert l_far > l_near
    assert zscores(measure(far), TARGETS)["cell_control_error"] > 5
    stuck = [dict(r, success=False, travel_time=None) if r["set"] in (3, 6) else r for r in near]
    est = measure(stuck)
    assert est.arrival == pytest.approx(4 / 6)
    assert est.arrival_by_set == {1: 1.0, 2: 1.0, 3: 0.0, 4: 1.0, 5: 1.0, 6: 0.0}
    l_stuck, t_stuck = loss(est, TARGETS)
    # The target is per set: the worst set (none arrived) counts, not the mean over sets.
    assert t_stuck["arrival"] == pytest.approx((0.95 / 0.05) ** 2)
    assert l_stuck > l_near + t_stuck["arrival"] - 1e-9


def test_one_set_short_of_the_target_is_a_shortfall_even_when_the_mean_meets_it() -> None:
    rows = _paper_rows()
    # Set 6 loses 10 of its 50 runs: 80 % for that set, 96.7 % over all 300 runs.
    misses = [i for i, r in enumerate(rows) if r["set"] == 6][:10]
    for i in misses:
        rows[i] = dict(rows[i], success=False, travel_time=None)
    est = measure(rows)
    assert est.arrival > ARRIVAL_TARGET
    assert est.arrival_by_set[6] == pytest.approx(0.8)
    assert arrival_shortfall(est) == pytest.approx(0.15)
    assert zscores(est, TARGETS)["arrival"] == pytest.approx(-0.15 / 0.05)
    assert arrival_shortfall(measure(_paper_rows())) == 0.0


def test_best_first_ranks_readings_that_meet_arrival_before_lower_losses() -> None:
    ok = measure(_paper_rows())
    short = measure(
        [dict(r, success=False, travel_time=None) if r["set"] == 3 else r for r in _paper_rows()]
    )
    trials = [
        Trial(0, Reading((("brake_gain", 2.0),)), short, 1.0, {}),
        Trial(1, Reading((("brake_gain", 4.0),)), ok, 5.0, {}),
        Trial(2, Reading(), ok, 3.0, {}),
    ]
    assert [t.number for t in best_first(trials)] == [2, 1, 0]
    assert [t.meets_arrival for t in trials] == [False, True, True]


def test_claims_ranking_takes_readings_that_arrive_closest_to_the_three_claims() -> None:
    exact = measure(_paper_rows())
    # Control error 5x the paper's in every cell: far on Table 3, the same three claims.
    level_off = measure(
        [dict(r, control_error_paper=5 * r["control_error_paper"]) for r in _paper_rows()]
    )
    # Adaptive gains no better than fixed: the Table 5 claim lost.
    no_pid = measure([dict(r, control_error_paper=1.0) for r in _paper_rows()])
    stuck = measure(
        [dict(r, success=False, travel_time=None) if r["set"] == 6 else r for r in _paper_rows()]
    )
    a, b, c, d = (Reading((("brake_gain", g),)) for g in (0.5, 2.0, 4.0, 1.0))
    assert claims_loss(level_off, TARGETS) == pytest.approx(claims_loss(exact, TARGETS), abs=1e-9)
    assert loss(level_off, TARGETS)[0] > loss(exact, TARGETS)[0] + 10
    assert claims_loss(no_pid, TARGETS) > 1
    ranked = claims_ranking([(c, no_pid), (d, stuck), (a, exact), (b, level_off)], TARGETS)
    assert ranked[-1] == c and set(ranked[:2]) == {a, b}
    assert d not in ranked  # set 6 never arrives


def test_screen_variants_change_one_option_at_a_time() -> None:
    variants = screen_variants()
    assert variants[0] == ("", "", Reading())
    # the metric options score the same runs (every row holds each form): not screened
    expected = sum(len(o.plausible) - 1 for o in OPTIONS.values() if o.target != "metric")
    assert len(variants) == 1 + expected
    assert not {option for option, _, _ in variants} & set(METRIC_OPTIONS)
    for option, value, reading in variants[1:]:
        assert [k for k, _ in reading.values] == [option]
        assert OPTIONS[option].text(reading[option]) == value


def test_the_design_makes_its_runs_and_refuses_bad_sets() -> None:
    d = Design(periods=(5,), sets=(1, 4), pids=("adaptive",), seeds=(7, 8), duration=2.0)
    configs = d.configs(Reading((("brake_gain", 2.0),)), plant=None)
    assert len(configs) == len(d) == 4
    assert {c.weights for c in configs} == {TABLE2[1], TABLE2[4]}
    assert all(c.reading == "brake_gain=2" and c.duration == 2.0 for c in configs)
    assert all(c.reading is None for c in d.configs(Reading(), plant=None))
    with pytest.raises(ValueError, match="not Table 2 sets"):
        Design(sets=(7,))


def test_the_cache_survives_a_torn_line(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    cache = RunCache(path)
    c1, c2 = RunConfig(seed=1), RunConfig(seed=2)
    cache.put(c1, {"status": "ok", "x": 1.5})
    with path.open("a") as fh:
        fh.write('{"key": "torn')
    again = RunCache(path)
    assert again.get(c1) == {"status": "ok", "x": 1.5}
    assert again.get(c2) is None


def test_run_design_and_a_tiny_calibration(reference_fmu: Path, tmp_path: Path) -> None:
    d = Design(
        periods=(5, 50), sets=(1, 3), pids=("fixed", "adaptive"), seeds=(1000,), duration=1.0
    )
    cache = RunCache(tmp_path / "runs.jsonl")
    with Executor(1) as ex:
        rows = run_design(Reading(), d, executor=ex, cache=cache, plant=reference_fmu)
        assert len(rows) == len(d) and all(r["status"] == "ok" for r in rows)
        assert all(r["success"] is False for r in rows)  # 1 s is too short to arrive
        assert all(math.isfinite(r["ce_pooled"]) for r in rows)
        trials = calibrate(
            TARGETS,
            d,
            {"drive_torque_max": (5.0, math.inf)},
            trials=3,
            executor=ex,
            cache=cache,
            seed=0,
            plant=reference_fmu,
        )
    assert len(trials) == 3
    assert {t.reading["drive_torque_max"] for t in trials} <= {5.0, math.inf}
    assert all(math.isfinite(t.loss) for t in trials)
    # Replayed from the cache: the same readings, the same losses, no new runs.
    n = len(cache.rows)
    with Executor(1) as ex:
        again = calibrate(
            TARGETS,
            d,
            {"drive_torque_max": (5.0, math.inf)},
            trials=3,
            executor=ex,
            cache=cache,
            seed=0,
            plant=reference_fmu,
        )
    assert [t.loss for t in again] == [t.loss for t in trials]
    assert len(cache.rows) == n


def test_calibrate_refuses_a_bad_space() -> None:
    with Executor(1) as ex:
        with pytest.raises(ValueError, match="unknown option 'nope'"):
            calibrate(
                TARGETS, Design(), {"nope": (1,)}, trials=1, executor=ex, cache=RunCache(None)
            )
        with pytest.raises(ValueError, match="trials must be >= 1"):
            calibrate(TARGETS, Design(), {}, trials=0, executor=ex, cache=RunCache(None))


def test_calibrate_runs_only_admissible_readings(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("optuna")
    import gaavoid_cosim.experiments.fidelity as fidelity
    from gaavoid_cosim.experiments.stability_window import inside_window

    ran: list[Reading] = []

    def fake_design(reading, design, **kwargs):
        ran.append(reading)
        return []

    monkeypatch.setattr(fidelity, "run_design", fake_design)
    space = {"gain_basis": ("total", "per-wheel")}  # per-wheel gains on 0.1 m wheels: unstable
    with Executor(1) as ex:
        trials = calibrate(
            TARGETS,
            Design(),
            space,
            trials=6,
            executor=ex,
            cache=RunCache(None),
            admissible=inside_window,
        )
    assert 0 < len(ran) < 6  # the sampler drew per-wheel gains too: those were not run
    assert all(r["gain_basis"] == "total" for r in ran)
    assert [t.reading for t in trials] == ran
