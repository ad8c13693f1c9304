"""The preregistered loss (no clipped or constant term) and the preregistration file."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core.paper_numbers import TABLE2, TABLE3, TABLE5_PID_CHANGE
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.fidelity import (
    PREREG_TERMS,
    PreregTargets,
    form_key,
    prereg_loss,
    prereg_measure,
)
from gaavoid_cosim.experiments.preregistration import (
    PreregistrationError,
    block_configs,
    load_preregistration,
)
from gaavoid_cosim.experiments.readings import Reading

ROOT = Path(__file__).resolve().parents[2]
FILE = ROOT / "analysis" / "preregistration" / "fidelity-v1.toml"
FORM = form_key({})
TARGETS = PreregTargets.from_paper()
WEIGHTS = dict.fromkeys(PREREG_TERMS, 1.0)


def paper_rows(seeds=range(8), noise=0.05, alpha_growth=0.0954, arrive=True) -> dict:
    """Annotated rows that reproduce the paper's numbers, with multiplicative noise."""
    rng = np.random.default_rng(3)

    def row(seed, period, weights, pid, ce, tt, co):
        j = math.exp(noise * rng.normal())
        return {
            "status": "ok",
            "seed": seed,
            "period": period,
            "alpha": weights[0],
            "gamma": weights[2],
            "pid": pid,
            "set": next((k for k, w in TABLE2.items() if w == weights), None),
            "success": arrive,
            "travel_time": tt * j,
            "collisions": co,
            "left_plane": False,
            FORM: ce * j,
        }

    t3 = [row(s, p, TABLE2[k], "adaptive", *TABLE3[(p, k)]) for (p, k) in TABLE3 for s in seeds]
    ce10 = TABLE3[(10, 1)][0]
    t5 = [
        row(s, 10, TABLE2[1], pid, ce10 * f, 11.0, 0.4)
        for s in seeds
        for pid, f in (("fixed", 1 / (1 + TABLE5_PID_CHANGE)), ("adaptive", 1.0))
    ]
    al = [
        row(s, 10, (a, 1 - a, 0.0), "adaptive", 0.15, 10.0 * (1 + alpha_growth) ** (10 * a), 1)
        for a in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
        for s in seeds
    ]
    return {"table3": t3, "table5": t5, "alpha": al}


def test_a_reading_that_reproduces_the_paper_scores_about_one_per_term():
    lo = prereg_loss(prereg_measure(paper_rows(), FORM), TARGETS, WEIGHTS)
    assert lo.unmeasured == ()
    assert lo.violation() == 0.0
    assert lo.total < 2.0, lo.z
    assert sum(lo.terms.values()) == pytest.approx(lo.total)
    assert sum(lo.shares.values()) == pytest.approx(1.0)


def test_a_claim_far_off_is_not_clipped():
    rows = paper_rows(alpha_growth=0.6)  # +60 % per 0.1 alpha, far beyond the paper's +9.5 %
    lo = prereg_loss(prereg_measure(rows, FORM), TARGETS, WEIGHTS)
    assert abs(lo.z["alpha_growth"]) > 10.0  # the old loss clipped every |z| at 10
    assert lo.shares["alpha_growth"] > 0.5  # and its share says it dominates


def test_an_unmeasurable_claim_adds_no_constant_and_violates_a_constraint():
    rows = paper_rows()
    for r in rows["alpha"]:  # no alpha run arrives: no growth to fit
        r["success"] = False
    lo = prereg_loss(prereg_measure(rows, FORM), TARGETS, WEIGHTS)
    assert lo.unmeasured == ("alpha_growth",)
    assert math.isnan(lo.terms["alpha_growth"])
    others = {k: 1.0 for k in PREREG_TERMS if k != "alpha_growth"}
    # the same as the loss without that term: nothing stands in for it
    assert lo.total == pytest.approx(prereg_loss(prereg_measure(rows, FORM), TARGETS, others).total)
    assert lo.total < 2.0
    assert lo.violation() == pytest.approx(1.0)
    assert lo.violation(measurable=False) == 0.0


def test_plane_exits_and_arrival_are_violations():
    rows = paper_rows()
    rows["table3"][0]["left_plane"] = True
    for r in rows["table3"]:
        if r["set"] == 6 and r["seed"] in (0, 1, 2):
            r["success"] = False  # set 6: 25 of 40 runs arrive, every cell still has arrivals
    lo = prereg_loss(prereg_measure(rows, FORM), TARGETS, WEIGHTS)
    assert lo.left_plane == 1
    assert lo.unmeasured == ()
    assert lo.arrival_shortfall == pytest.approx(0.95 - 25 / 40)
    assert lo.violation() == pytest.approx(0.95 - 25 / 40 + 1 / lo.runs)


def test_unknown_terms_are_refused():
    est = prereg_measure(paper_rows(), FORM)
    with pytest.raises(ValueError, match="unknown terms"):
        prereg_loss(est, TARGETS, {"cell_control_errors": 1.0})


# ----------------------------------------------------------------------------- the file


def test_the_preregistration_file_reads_and_its_hash_is_the_files():
    p = load_preregistration(FILE)
    assert p.sha256 == hashlib.sha256(FILE.read_bytes()).hexdigest()
    assert p.calibration_seeds >= 8 and p.confirmation_seeds >= 25
    assert not set(p.calibration_block) & set(p.confirmation_block)
    assert set(p.terms) <= set(PREREG_TERMS)
    assert len(p.metric_forms()) == 20
    names = [c for c, _ in p.claims]
    for claim in ("table3_control_error", "period_change", "pid_change", "alpha_growth"):
        assert claim in names
    assert p.arrival_per_set == 0.95 and p.left_plane == 0


def test_each_seed_of_a_block_sets_its_own_obstacle_layout():
    from gaavoid_cosim.world.runtime import World

    p = load_preregistration(FILE)
    configs = block_configs(p, Reading(), p.calibration_first_seed, p.calibration_seeds)
    cell = [c for c in configs["table3"] if c.period == 5 and c.weights == TABLE2[1]]
    assert sorted(c.seed for c in cell) == list(p.calibration_block)
    layouts = {
        tuple(np.round(World(c.scenario_object(), c.seed).obstacles().positions.ravel(), 6))
        for c in cell
    }
    assert len(layouts) == len(cell)
    assert len(configs["table3"]) == 30 * p.calibration_seeds
    assert {c.period for c in configs["table5"]} == {p.table5_period}


def _bad(tmp_path: Path, old: str, new: str) -> Path:
    text = FILE.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("brake_gain = [", "brake_gainz = [", "space.options.brake_gainz: unknown option"),
        ("first_seed = 50000", "first_seed = 30004", "share seeds 30004-30007"),
        ("first_seed = 30000", "first_seed = 7000", "calibration.first_seed: seeds 7000-7007"),
        ("paper = 0.0954", "paper = 0.12", "claims.alpha_growth.paper: 0.12 is not the paper"),
        ("weights = [1.0, 1.0,", "weights = [-1.0, 1.0,", "loss.weights"),
        ("seeds = 8 ", "seeds = 4 ", "calibration.seeds: must be an integer >= 8"),
        ("seeds = 25 ", "seeds = 10 ", "confirmation.seeds: must be an integer >= 25"),
        ('preset = "paper-preregistered"', 'preset = "today"', "calibration.preset"),
        ("[constraints]", "[constrains]", r"\[constrains\]: unknown table"),
        ('interval = "t"', 'interval = "z"', "interval: 'z' is not one of"),
        ("wheel_radius = [0.05,", "wheel_radius = [0.5,", "space.options.wheel_radius"),
        ("control_error = [", "pid_time_x = [", "space.metric.pid_time_x: unknown option"),
    ],
)
def test_a_bad_file_gets_one_clear_error_naming_the_key(tmp_path, old, new, match):
    with pytest.raises(PreregistrationError, match=match) as info:
        load_preregistration(_bad(tmp_path, old, new))
    assert "bad.toml" in str(info.value)


def test_a_missing_or_broken_file_is_named(tmp_path):
    with pytest.raises(PreregistrationError, match="no such file"):
        load_preregistration(tmp_path / "none.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[loss\n", encoding="utf-8")
    with pytest.raises(PreregistrationError, match="broken.toml: not valid TOML"):
        load_preregistration(broken)


def test_the_configs_of_a_block_take_the_readings_run_options_only():
    p = load_preregistration(FILE)
    r = Reading().with_values(wheel_radius=0.08, control_error="reference")
    configs = block_configs(p, r, p.confirmation_first_seed, p.confirmation_seeds)
    first = configs["table3"][0]
    assert isinstance(first, RunConfig)
    assert first.reading == "wheel_radius=0.08"


def test_a_failed_run_counts_as_not_arrived():
    rows = paper_rows()
    for r in rows["table3"]:
        if r["set"] == 2 and r["seed"] in (0, 1, 2):
            r["status"] = "failed"  # a plant fault: 25 of 40 runs of set 2 are left
    est = prereg_measure(rows, FORM)
    assert est.arrival_by_set[2] == pytest.approx(25 / 40)
    assert est.failed == 15
