"""analysis/paper_tables.py runs end to end on one seed and short runs."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from gaavoid_cosim.studies import paper_stats

SCRIPT = Path(__file__).resolve().parents[1] / "analysis" / "paper_tables.py"


@pytest.fixture(scope="module")
def paper_tables():
    spec = importlib.util.spec_from_file_location("paper_tables", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_paper_tables_one_seed(tmp_path, reference_fmu, paper_tables, monkeypatch):
    monkeypatch.setattr(paper_stats, "N_RESAMPLES", 999)
    report = paper_tables.main(
        tmp_path / "paper", seeds=1, jobs=1, duration=3.0, plant=reference_fmu, show_plot=False
    )
    # 30 + 2 + 7 runs, one seed each.
    results = tmp_path / "paper" / "sweeps"
    lines = {n: (results / n / "results.csv").read_text().splitlines() for n in paper_tables.SWEEPS}
    assert {n: len(v) - 1 for n, v in lines.items()} == {"table3": 30, "table5": 2, "alpha": 7}
    period, pid, alpha = report.verdicts
    assert period.measured.units == 6  # one (seed, weight set) pair per set
    assert pid.outcome == "inconclusive (too few runs for an interval)"  # one pair
    assert alpha.outcome == "not measured"  # nobody reaches the goal in 3 s
    html = report.html.read_text(encoding="utf-8")
    assert len(re.findall(r'src="data:image/png;base64,', html)) >= 3
    assert report.markdown.is_file()

    # A second call resumes: nothing is run again.
    again = paper_tables.main(
        tmp_path / "paper", seeds=1, jobs=1, duration=3.0, plant=reference_fmu
    )
    assert {n: (results / n / "results.csv").read_text().splitlines() for n in lines} == lines
    assert [v.outcome for v in again.verdicts] == [v.outcome for v in report.verdicts]


def test_paper_tables_cli_reports_bad_input(tmp_path, paper_tables, capsys):
    code = paper_tables._cli(["--out", str(tmp_path), "--seeds", "0"])
    assert code == 1
    assert "paper_tables: error:" in capsys.readouterr().err
