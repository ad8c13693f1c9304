"""The preregistered confirmation: claims judged on synthetic runs, the report's hash, the CLI."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from gaavoid_cosim.cli.main import main
from gaavoid_cosim.experiments.fidelity import form_key
from gaavoid_cosim.experiments.preregistration import load_preregistration
from gaavoid_cosim.experiments.readings import Reading
from gaavoid_cosim.reports.fidelity_prereg import build_prereg_report, claim_table
from gaavoid_cosim.studies.fidelity_prereg import Confirmation, judge

ROOT = Path(__file__).resolve().parents[2]
FILE = ROOT / "analysis" / "preregistration" / "fidelity-v1.toml"


def _rows() -> dict:
    """25 seeds of synthetic runs that reproduce the paper (the loss tests' generator)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "prereg_rows", ROOT / "tests" / "experiments" / "test_fidelity_prereg.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.paper_rows(seeds=range(25), noise=0.2)


@pytest.fixture(autouse=True)
def _few_resamples(monkeypatch):
    """The bootstraps with 300 resamples instead of 9999 (the intervals' method is the same)."""
    monkeypatch.setattr("gaavoid_cosim.studies.paper_stats.N_RESAMPLES", 300)


def test_runs_that_reproduce_the_paper_hold_its_numbers_inside_the_intervals():
    p = load_preregistration(FILE)
    paper = _rows()
    off = _rows()
    for r in off["table3"]:
        r[form_key({})] *= 5.0  # today's ratio reading: far above the paper's level
    table = judge(
        {"paper-like": paper, "off": off},
        dict.fromkeys(("paper-like", "off"), form_key({})),
        p.claims,
    )
    by = {(r.claim, r.label): r for r in table}
    ce = [r for r in table if r.claim == "table3_control_error"]
    assert len(ce) == 30
    assert sum(1 for r in ce if r.inside["paper-like"]) >= 25  # 95 % intervals, 30 cells
    assert not any(r.inside["off"] for r in ce)
    assert by[("alpha_growth", "per +0.1 α")].inside["paper-like"]
    assert by[("pid_change", "fixed → adaptive")].inside["paper-like"]
    assert by[("left_plane", "distinct runs (all sweeps)")].inside["paper-like"] is True
    assert all(r.inside["paper-like"] for r in table if r.claim == "arrival_per_set")
    assert by[("wall_contacts", "per Table 3 run")].inside["paper-like"] is None
    assert math.isnan(by[("wall_contacts", "per Table 3 run")].paper)


@pytest.mark.slow
def test_the_report_prints_the_preregistrations_file_name_and_hash(tmp_path):
    p = load_preregistration(FILE)
    paper = _rows()
    table = judge({"today": paper}, {"today": form_key({})}, p.claims)
    conf = Confirmation(p, {"today": Reading()}, table, {"today": 975})
    report = build_prereg_report(p, tmp_path, confirmation=conf)
    md = report.markdown.read_text(encoding="utf-8")
    assert p.sha256 in md and "fidelity-v1.toml" in md
    assert p.sha256 in report.html.read_text(encoding="utf-8")
    assert "Proof where reproduction fails" in md
    assert len(claim_table(table, ["today"])) == len(table)
    assert report.summary and "plane exits" in report.summary[0]


def test_the_cli_refuses_a_bad_preregistration_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(FILE.read_text(encoding="utf-8").replace("seeds = 25 ", "seeds = 3 "))
    code = main(["report", "fidelity", "--preregistration", str(bad), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code != 0
    assert "confirmation.seeds: must be an integer >= 25" in err
    assert "Traceback" not in err
