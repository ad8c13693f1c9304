"""Tests of gaavoid_cosim.studies.paper and paper_stats: numbers out, no file written.

The sweep results are built in memory (rows of the real grids with synthetic
metrics whose effects are known), so no run is simulated and nothing is read
from or written to disk.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gaavoid_cosim.core import paper_numbers as pn
from gaavoid_cosim.experiments import sweep
from gaavoid_cosim.experiments.sweep import COLUMNS, SweepResults, load_sweep
from gaavoid_cosim.studies import paper as sp
from gaavoid_cosim.studies import paper_stats


@pytest.fixture(autouse=True)
def fewer_resamples(monkeypatch):
    monkeypatch.setattr(paper_stats, "N_RESAMPLES", 499)


def _results(name: str, seeds: int, *, period_change=-0.3, pid_change=-0.2, growth=0.1):
    """SweepResults of the named sweep with known effects, in memory."""
    spec = load_sweep(name, seeds=seeds)
    exponent = math.log1p(period_change) / math.log(10.0)
    rows = []
    for index, config in enumerate(spec.configs()):
        rng = np.random.default_rng([config.seed, index])
        seed_noise = np.random.default_rng(config.seed).normal(1.0, 0.03)
        ce = 0.15 * (config.period / 5) ** exponent * seed_noise * rng.normal(1.0, 0.01)
        if config.pid == "fixed":
            ce /= 1.0 + pid_change
        arrived = config.seed != 0 or config.weights[0] < 0.6  # seed 0 misses at high alpha
        travel = 10.0 * (1.0 + growth) ** (10 * config.weights[0]) * seed_noise
        row = dict.fromkeys(COLUMNS)
        row.update(sweep._config_row(index, config))
        row.update(
            status="ok",
            success=arrived,
            travel_time=travel * rng.normal(1.0, 0.01) if arrived else None,
            collisions=int(rng.integers(0, 3)),
            min_clearance=0.2,
            wall_contacts=int(config.seed == 1),
            left_plane=False,
            control_error_paper=ce,
            mean_abs_error=2 * ce,
            rmse=3 * ce,
            iae=ce,
        )
        rows.append(row)
    return SweepResults(spec, rows)


def test_table3_study_measures_the_known_period_change(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = sp.table3_study(_results("table3", 4))
    assert study.periods == (5, 10, 15, 30, 50) and len(study.sets) == 6
    assert len(study.cells) == 30 and all(c.runs == 4 for c in study.cells)
    assert study.change.estimate == pytest.approx(-0.3, abs=0.01)
    assert study.change.low < -0.3 < study.change.high and study.change.units == 24
    assert study.verdict.outcome == "reproduced" and study.verdict.explanation == ""
    # The paper's cell sits beside ours; its own per-set change is the paper's arithmetic.
    cell = study.cell(15, pn.TABLE2[4])
    assert cell.label == "Set 4" and cell.paper == pn.TABLE3[(15, 4)]
    set6 = next(s for s in study.per_set if s.label == "Set 6")
    assert set6.paper_change == pytest.approx(0.08479 / 0.179045 - 1)
    assert [label for label, _ in study.other_measures] == ["mean |e|", "RMSE", "IAE"]
    assert study.change_vs_first[0].estimate == 0.0
    assert study.change_vs_first[-1].estimate == pytest.approx(study.change.estimate)
    assert study.provenance.touched_walls == 30 and study.provenance.wall_onsets == 30
    with pytest.raises(dataclasses.FrozenInstanceError):
        study.change = study.change  # type: ignore[misc]
    assert list(tmp_path.iterdir()) == []


def test_table5_and_alpha_studies_measure_known_effects(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    t5 = sp.table5_study(_results("table5", 8, pid_change=-0.2))
    assert t5.units == 8 and len(t5.fixed_error) == len(t5.adaptive_error) == 8
    assert [m.name for m in t5.metrics] == list(sp.TABLE5_METRICS)
    ce = t5.metric("control_error_paper")
    assert ce.change.estimate == pytest.approx(-0.2, abs=0.005)
    assert t5.verdict.paper_value == pn.TABLE5_PID_CHANGE
    assert t5.metric("rmse").change.estimate == pytest.approx(-0.2, abs=0.005)

    alpha = sp.alpha_study(_results("alpha", 6, growth=0.1))
    assert alpha.alphas == tuple(sorted(alpha.alphas)) and len(alpha.alphas) > 2
    assert alpha.growth.estimate == pytest.approx(0.1, abs=0.01)
    high = alpha.cells[-1]
    assert high.alpha >= 0.6 and high.arrived == high.runs - high.runs // 6
    # Counting the misses as arriving at the time limit changes the fit.
    assert alpha.censored.estimate != pytest.approx(alpha.growth.estimate)
    assert math.isfinite(alpha.fit_intercept) and alpha.time_limit > 0
    assert alpha.paper_fit == pytest.approx(paper_stats.paper_alpha_growth())
    assert dict(alpha.settings)["pid"] == ("adaptive",)
    assert list(tmp_path.iterdir()) == []


def test_table3_study_without_finished_runs_is_not_measured():
    res = _results("table3", 1)
    for r in res.rows:
        r["status"] = "error"
        r["error"] = "plant fault"
    study = sp.table3_study(res)
    assert study.periods == () and study.cells == ()
    assert study.verdict.outcome == "not measured"
    assert study.provenance.failed == 30 and study.provenance.first_failure == "plant fault"


def test_paper_study_reads_what_exists_and_names_what_to_run(tmp_path):
    with pytest.raises(sweep.ResultsFileError, match="gaavoid sweep table3"):
        sp.paper_study(tmp_path)
    study = sp.paper_study(tmp_path, table5=_results("table5", 4))
    assert study.table3 is None and study.alpha is None and study.table5 is not None
    assert [v.claim for v in study.verdicts] == [sp.CLAIM_PID]
    assert study.calibrated == {} and study.presets is None


def test_paper_numbers_are_the_papers():
    """Table 3 gives the abstract's -29.9 %; Table 2 sums to 1; every number has a source."""
    p5 = np.mean([pn.TABLE3[(5, k)][0] for k in pn.TABLE2])
    p50 = np.mean([pn.TABLE3[(50, k)][0] for k in pn.TABLE2])
    assert p50 / p5 - 1 == pytest.approx(pn.ABSTRACT_PERIOD_CHANGE, abs=5e-4)
    assert {p for p, _ in pn.TABLE3} == set(pn.TABLE3_PERIODS)
    assert all(sum(w) == pytest.approx(1.0) for w in pn.TABLE2.values())
    assert pn.TABLE5_PID_CHANGE == pytest.approx(-0.1846, abs=1e-4)
    numbers = [n for n in pn.__all__ if n.isupper() and n != "SOURCES"]
    assert sorted(numbers) == sorted(pn.SOURCES)
    assert pn.source("TABLE3").text() == "Table 3 (3. Experiments)"
    with pytest.raises(KeyError, match="not a paper number"):
        pn.source("TABLE9")


def test_the_defaults_that_come_from_the_paper_agree_with_its_numbers():
    """Table 1 and Table 4 values typed where they must be (plant_models may not import the
    package; config defaults are literals) stay equal to the paper's numbers."""
    from gaavoid_cosim.controllers.planner import PlannerConfig
    from gaavoid_cosim.controllers.speed import SpeedConfig
    from gaavoid_cosim.world.scenario import load_scenario
    from plant_models.reference import ReferencePlantParams

    speed = SpeedConfig()
    assert (speed.kp, speed.ki, speed.kd) == tuple(pn.TABLE4[k] for k in ("kp", "ki", "kd"))
    assert PlannerConfig().v_max == pn.TABLE1["v_max"]
    params = ReferencePlantParams()
    assert (params.m, params.w_max) == (pn.TABLE1["mass"], pn.TABLE1["w_max"])
    assert tuple(load_scenario("paper").robot.footprint) == pn.TABLE1["size"]
