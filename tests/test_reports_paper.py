"""Tests of gaavoid_cosim.reports.paper: statistics, verdicts and the report files.

The report tests feed the real sweep engine a synthetic run function whose
effects are known (control error -30 % from period 5 to 50, adaptive -18.5 %,
travel time +9.54 % per 0.1 alpha), then check the report measures them.
"""

from __future__ import annotations

import base64
import math
import re

import numpy as np
import pytest

from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.experiments import sweep
from gaavoid_cosim.experiments.sweep import COLUMNS, ResultsFileError, load_sweep, run_sweep
from gaavoid_cosim.reports import paper as pr
from gaavoid_cosim.reports.paper import (
    PAPER_TABLE2,
    PAPER_TABLE3,
    PAPER_TABLE5,
    Effect,
    alpha_growth,
    build_paper_report,
    cell_stats,
    judge,
    relative_change,
)
from gaavoid_cosim.studies import paper as sp
from gaavoid_cosim.studies import paper_stats


@pytest.fixture(autouse=True)
def fewer_resamples(monkeypatch):
    monkeypatch.setattr(paper_stats, "N_RESAMPLES", 999)


# ----------------------------------------------------------------------------- the paper


def test_transcribed_tables_match_the_abstract():
    """Table 3 as transcribed gives the abstract's -29.9 %; Table 2 weights sum to 1."""
    p5 = np.mean([PAPER_TABLE3[(5, k)][0] for k in PAPER_TABLE2])
    p50 = np.mean([PAPER_TABLE3[(50, k)][0] for k in PAPER_TABLE2])
    assert p50 / p5 - 1 == pytest.approx(pr.PAPER_PERIOD_CHANGE, abs=5e-4)
    assert len(PAPER_TABLE3) == 30
    assert all(sum(w) == pytest.approx(1.0) for w in PAPER_TABLE2.values())
    assert PAPER_TABLE5["adaptive"] / PAPER_TABLE5["fixed"] - 1 == pytest.approx(-0.1846, abs=1e-4)


def test_paper_alpha_growth_is_near_the_abstracts_number():
    # Computed independently (within-group log-linear fit of Table 3): +8.8 %; abstract +9.54 %.
    assert 0.08 < pr.paper_alpha_growth() < 0.10


def test_set_label():
    assert pr.set_label(0.425, 0.425, 0.15) == "Set 5"
    assert pr.set_label(0.4, 0.6, 0.0) == "α 0.4 β 0.6 γ 0"


# ----------------------------------------------------------------------------- statistics


def test_cell_stats_t_interval():
    st = cell_stats([1.0, 2.0, 3.0, None, float("nan")])
    assert (st.n, st.mean, st.std) == (3, 2.0, 1.0)
    half = 4.302652729911275 / math.sqrt(3)  # t(0.975, 2) from tables
    assert st.low == pytest.approx(2.0 - half) and st.high == pytest.approx(2.0 + half)
    assert "±" in st.text() and "[" in st.text()
    one = cell_stats([5.0])
    assert one.n == 1 and math.isnan(one.std) and one.text() == "5.000 (n=1)"
    assert cell_stats([]).text() == "n/a"
    with pytest.raises(ValueError, match="confidence"):
        cell_stats([1.0, 2.0], confidence=1.5)


def test_relative_change_recovers_a_known_ratio():
    rng = np.random.default_rng(1)
    before = rng.uniform(0.5, 1.5, 30)
    after = 0.8 * before * rng.normal(1.0, 0.02, 30)
    eff = relative_change(before, after)
    assert eff.estimate == pytest.approx(-0.2, abs=0.02)
    assert eff.low < -0.2 < eff.high and eff.high - eff.low < 0.05
    assert eff.units == 30
    small = relative_change([1.0, 2.0], [1.0, 1.0])
    assert math.isfinite(small.estimate) and math.isnan(small.low)
    with pytest.raises(ValueError, match="equal shapes"):
        relative_change([1.0], [1.0, 2.0])


def test_alpha_growth_recovers_a_known_rate_with_group_intercepts():
    rng = np.random.default_rng(2)
    alpha, tt, seeds, groups = [], [], [], []
    for seed in range(15):
        noise = rng.normal(1.0, 0.05)
        for g, scale in (("a", 10.0), ("b", 25.0)):
            for a in (0.2, 0.4, 0.6):
                alpha.append(a)
                tt.append(scale * 1.12 ** (10 * a) * noise * rng.normal(1.0, 0.01))
                seeds.append(seed)
                groups.append(g)
    tt[0] = float("nan")  # a run that did not arrive is left out
    eff = alpha_growth(alpha, tt, seeds, groups)
    assert eff.estimate == pytest.approx(0.12, abs=0.01)
    assert eff.low < 0.12 < eff.high and eff.units == 15
    # Without group intercepts the two levels confound nothing here (balanced), but without
    # seeds there is no interval.
    assert math.isnan(alpha_growth(alpha, tt, groups=groups).low)


@pytest.mark.parametrize(
    ("effect", "paper", "outcome"),
    [
        (Effect(-0.3, -0.4, -0.2, 10, ""), -0.3, "reproduced"),
        (Effect(-0.05, -0.07, -0.03, 10, ""), -0.3, "direction reproduced, size differs"),
        (Effect(-0.05, -0.2, 0.1, 10, ""), -0.3, "not reproduced: no clear effect"),
        (Effect(0.1, 0.05, 0.2, 10, ""), -0.3, "contradicted"),
        (
            Effect(0.1, math.nan, math.nan, 1, ""),
            0.1,
            "inconclusive (too few runs for an interval)",
        ),
        (Effect(math.nan, math.nan, math.nan, 0, ""), 0.1, "not measured"),
    ],
)
def test_judge(effect, paper, outcome):
    assert judge(effect, paper) == outcome


# ----------------------------------------------------------------------------- the report


def _synthetic(period_change: float, pid_change: float, growth: float):
    """A run function for the sweep engine with known effects and seeded noise."""
    exponent = math.log1p(period_change) / math.log(10.0)

    def execute(index, config, ident):
        rng = np.random.default_rng([config.seed, index])
        seed_noise = np.random.default_rng(config.seed).normal(1.0, 0.03)
        row = {c: None for c in COLUMNS}
        row.update(sweep._config_row(index, config))
        alpha = config.weights[0]
        ce = 0.15 * (config.period / 5) ** exponent * seed_noise * rng.normal(1.0, 0.01)
        if config.pid == "fixed":
            ce /= 1.0 + pid_change
        travel = 10.0 * (1.0 + growth) ** (10 * alpha) * seed_noise * rng.normal(1.0, 0.01)
        row.update(
            run_id=ident,
            status="ok",
            wall_time=0.0,
            worker="synthetic",
            success=True,
            travel_time=travel,
            collisions=int(rng.integers(0, 3)),
            min_clearance=0.2,
            outcome="goal",
            wall_contacts=int(config.seed == 1),
            left_plane=False,
            control_error_paper=ce,
            mean_abs_error=ce,
            rmse=ce,
            iae=ce,
            frames=100,
        )
        return row

    return execute


@pytest.fixture
def synthetic_results(tmp_path, monkeypatch):
    """Results directories of the three named sweeps, made by the synthetic run function."""

    def make(period_change=-0.3, pid_change=-0.1846, growth=0.0954, t5_seeds=20, a_seeds=20):
        monkeypatch.setattr(sweep, "execute_run", _synthetic(period_change, pid_change, growth))
        plant = tmp_path / "dummy.fmu"
        plant.write_bytes(b"not used by the synthetic runs")
        root = tmp_path / "results"
        for name, seeds in (("table3", None), ("table5", t5_seeds), ("alpha", a_seeds)):
            spec = load_sweep(name)
            spec = spec.with_seeds(seeds) if seeds else spec
            run_sweep(spec, root / name, plant=plant, progress=False, overwrite=True)
        return root

    return make


@pytest.mark.slow
def test_report_measures_known_effects_and_is_self_contained(tmp_path, synthetic_results):
    root = synthetic_results()
    report = build_paper_report(root, tmp_path / "report")
    outcomes = [v.outcome for v in report.verdicts]
    assert outcomes == ["reproduced"] * 3, [v.line() for v in report.verdicts]
    period, pid, alpha = (v.measured for v in report.verdicts)
    assert period.estimate == pytest.approx(-0.3, abs=0.02)
    assert pid.estimate == pytest.approx(-0.1846, abs=0.01)
    assert alpha.estimate == pytest.approx(0.0954, abs=0.01)

    text = report.html.read_text(encoding="utf-8")
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == len(report.figures) == 4
    assert all(base64.b64decode(x).startswith(b"\x89PNG") for x in images)
    assert 'src="http' not in text and "<link" not in text
    for path in report.figures:
        assert path.read_bytes().startswith(b"\x89PNG")

    md = report.markdown.read_text(encoding="utf-8")
    assert md.count("![") == 4 and "(figures/control_error_vs_period.png)" in md
    # Our Table 3 beside the paper's: the paper's cell (15, Set 4) is in its row.
    assert re.search(r"\| 15 \| Set 4 \| .* \| 0\.192 \|", md)
    assert "0.35569" in md and "0.29003" in md
    assert md.count("| reproduced |") == 3
    # Walls: seed 1 of each Table 3 cell touched a wall once (30 cells), no run left the plane.
    assert "Walls: 30 of them touched a wall of the plane (30 wall contact onsets" in md
    assert re.search(r"\| 15 \| Set 4 \| .* \| 1 / 0 \|", md)


@pytest.mark.slow
def test_report_no_effect_and_opposite_effect(tmp_path, synthetic_results):
    root = synthetic_results(period_change=0.0, pid_change=0.2, growth=0.0, t5_seeds=5, a_seeds=5)
    report = build_paper_report(root, tmp_path / "report")
    period, pid, alpha = report.verdicts
    assert pid.outcome == "contradicted"
    # Period change 0 and growth 0 up to noise: no clear effect, or a tiny one.
    assert abs(period.measured.estimate) < 0.03 and abs(alpha.measured.estimate) < 0.03
    assert "reproduced" != period.outcome and "reproduced" != alpha.outcome
    assert "−52.6 %" in period.explanation  # the paper's own spread is explained


def test_report_with_missing_sections_says_how_to_run_them(tmp_path, synthetic_results):
    root = synthetic_results(t5_seeds=3, a_seeds=3)
    for name in ("table3", "alpha"):
        for f in (root / name).iterdir():
            f.unlink()
        (root / name).rmdir()
    report = build_paper_report(root, tmp_path / "report")
    assert len(report.verdicts) == 1
    md = report.markdown.read_text(encoding="utf-8")
    assert "Not run yet: `gaavoid sweep table3`" in md and "`gaavoid sweep alpha`" in md


def test_report_errors(tmp_path, synthetic_results):
    with pytest.raises(ResultsFileError, match="no sweep results in .*gaavoid sweep table3"):
        build_paper_report(tmp_path / "nothing", tmp_path / "report")
    root = synthetic_results(t5_seeds=3, a_seeds=3)
    (root / "table5" / "results.csv").write_text("garbage\n")
    with pytest.raises(ResultsFileError, match="not a sweep results file"):
        build_paper_report(root, tmp_path / "report")


@pytest.mark.slow
def test_report_paper_command(tmp_path, synthetic_results, capsys):
    root = synthetic_results(t5_seeds=3, a_seeds=3)
    assert gaavoid(["report", "paper", "--results", str(root), "--out", str(tmp_path / "r")]) == 0
    captured = capsys.readouterr()
    assert captured.out.count("paper ") >= 3 and "report.html" in captured.out
    assert (tmp_path / "r" / "report.html").is_file()
    assert "paper report: 100%" in captured.err and "3/3" in captured.err  # the progress bar


def test_the_calibrated_column_says_which_preset_its_sweeps_ran(monkeypatch, tmp_path):
    from gaavoid_cosim.experiments.readings import load_reading
    from gaavoid_cosim.experiments.sweep import SweepResults

    now = load_reading("paper-calibrated").spec
    spec = load_sweep("table3-calibrated", seeds=1)

    def loader(recorded):
        def load(root, name):
            return SweepResults(spec, [], None, recorded) if name.endswith("calibrated") else None

        return load

    def provenance() -> str:
        return pr._calibrated_provenance(sp.calibrated_presets(tmp_path))

    monkeypatch.setattr(sp, "load_results", loader({"paper-calibrated": now}))
    assert provenance() == f"The preset then and now: `{now}`."
    monkeypatch.setattr(sp, "load_results", loader({"paper-calibrated": "brake_gain=4"}))
    text = provenance()
    assert "ran with another `paper-calibrated`** (`brake_gain=4`)" in text and now in text
    monkeypatch.setattr(sp, "load_results", loader(None))
    assert "do not record which options" in provenance()
