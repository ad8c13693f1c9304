"""``gaavoid report fidelity``: the space selection, and the whole report on a tiny budget."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from gaavoid_cosim.experiments.fidelity import Estimates, ScreenEntry
from gaavoid_cosim.experiments.readings import Reading
from gaavoid_cosim.reports.fidelity import (
    FidelityConfig,
    build_fidelity_report,
    paper_targets,
    select_space,
)


def _entry(option: str, value: str, total: float) -> ScreenEntry:
    est = Estimates(
        {},
        *(math.nan,) * 6,
        arrival=1.0,
        runs=1,
        failed=0,
        control_error=math.nan,
        travel_time=math.nan,
        collisions=math.nan,
    )
    reading = Reading() if not option else Reading(((option, value),))
    return ScreenEntry(option, value, reading, est, total, {})


def test_the_space_holds_the_options_that_move_the_loss() -> None:
    entries = [
        _entry("", "", 100.0),
        _entry("brake_gain", "2", 99.5),
        _entry("brake_gain", "4", 100.4),
        _entry("perception_range", "2", 50.0),
        _entry("drive_torque_max", "inf", 103.0),
    ]
    assert select_space(entries, 1.0) == ["drive_torque_max", "perception_range"]
    assert select_space(entries, 10.0) == ["perception_range"]


def test_targets_grant_table5_the_gap_to_the_abstract() -> None:
    t = paper_targets()
    assert t.pid_change == pytest.approx(-0.1846, abs=1e-4)
    assert t.pid_change_se == pytest.approx(0.1846 - 0.136, abs=1e-4)


def test_held_out_seeds_start_after_the_used_ones_and_may_not_overlap_them() -> None:
    config = FidelityConfig()
    assert config.held_out_seed_range("table3") == range(40, 45)
    assert config.held_out_seed_range("alpha-calibrated") == range(40, 60)
    assert FidelityConfig(held_out_seeds=3).held_out_seed_range("table5") == range(40, 43)
    with pytest.raises(ValueError, match=r"seeds \[1000\] are both calibration and held-out"):
        FidelityConfig(held_out_first_seed=995, held_out_seeds=6)
    with pytest.raises(ValueError, match="held_out_first_seed must be >= 0"):
        FidelityConfig(held_out_first_seed=-1)


def test_the_window_section_gives_each_pid_reading_its_window_and_a_figure() -> None:
    from gaavoid_cosim.reports.document import ReportDocument
    from gaavoid_cosim.reports.fidelity import WINDOW_READINGS, _window_section

    doc = ReportDocument()
    _window_section(doc)
    assert set(doc.figures) == {"stability_window"}
    assert doc.figures["stability_window"].startswith(b"\x89PNG")
    tables = [b for b in doc.blocks if b[0] == "table"]
    assert len(tables) == 1
    rows = tables[0][2]
    assert [r[0] for r in rows] == [label for label, _ in WINDOW_READINGS]
    today, per_wheel = rows[0], rows[1]
    assert today[4] == "0.451" and today[6] == "stable"
    assert per_wheel[6] == "**unstable**" and per_wheel[5] == "0.152"


@pytest.mark.slow
def test_the_report_runs_end_to_end_on_a_tiny_budget(
    reference_fmu: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    import gaavoid_cosim.experiments.readings as readings

    monkeypatch.setitem(readings.PRESETS, "paper-calibrated", {"drive_torque_max": 20.0})
    config = FidelityConfig(
        out=tmp_path / "out",
        results=tmp_path / "res",
        sweeps=tmp_path / "sweeps",
        jobs=1,
        screen_seeds=(1000,),
        # on seed 1001 drive_torque_max=inf leaves the plane once (period 50, set 4): no
        # reading would arrive there; on 1002 every reading of this space arrives in 20 s
        confirm_seeds=(1002,),
        horizon=20.0,  # long enough for sets 1 and 4 to arrive on these seeds (12 s no longer was)
        periods=(5, 50),
        sets=(1, 4),
        options=("drive_torque_max",),
        space_threshold=-1.0,  # search every screened option
        trials=2,
        confirm=1,
        held_out_seeds=1,
        held_out_duration=2.0,
        rollout_seeds=1,
        plant=reference_fmu,
    )
    report = build_fidelity_report(config)
    html = report.html.read_text()
    md = report.markdown.read_text()
    for text in (
        "The options",
        "The speed loop's stability window",
        "Screen",
        "Calibration",
        "Held-out comparison",
        "rollout",
        "Proof where",
    ):
        assert text in md, text
    assert "data:image/png;base64," in html and "figures/" not in html
    assert {p.name for p in report.figures} == {
        "stability_window.png",
        "screen.png",
        "calibration.png",
        "cells.png",
        "alpha.png",
        "ratio_bound.png",
    }
    assert report.preset == Reading((("drive_torque_max", 20.0),))
    # Sets 1 and 4 arrive within 20 s, so a second candidate (closest to the three claims) is
    # picked; unless it is the preset, it is run held out beside it.
    assert report.claims is not None
    assert "A second candidate: closest to the three claims alone" in md
    if report.claims == report.preset:
        assert set(report.verdicts) == {"today", "paper-calibrated"}
    else:
        assert set(report.verdicts) == {"today", "paper-calibrated", "claims-closest"}
        assert len(report.verdicts["claims-closest"]) == 3
        assert "claims-closest (held out)" in md
    assert len(report.verdicts["paper-calibrated"]) == 3
    # The paper report under either reading is written beside it, and the sweeps resume.
    assert (tmp_path / "out" / "calibrated" / "report.html").is_file()
    assert (tmp_path / "sweeps" / "table3-calibrated" / "results.csv").is_file()
    # Held out means seeds from 40 on, which neither the screen nor the calibration used.
    from gaavoid_cosim.experiments.sweep import read_results

    held = read_results(tmp_path / "sweeps" / "alpha-calibrated")
    assert {r["seed"] for r in held.rows} == {40}
    again = build_fidelity_report(config)
    assert again.verdicts["today"][0].measured == report.verdicts["today"][0].measured
    # The paper report of the same results root gains the calibrated column.
    from gaavoid_cosim.reports.paper import build_paper_report

    paper = build_paper_report(tmp_path / "sweeps", tmp_path / "paper")
    text = paper.markdown.read_text()
    assert "paper-calibrated reading [95 % CI], verdict" in text
    assert "The preset then and now: `drive_torque_max=20`." in text
    # Once the preset is re-calibrated, the study's own held-out sweep of it starts again
    # (a resume would mix two readings); the paper report then names the new preset.
    from gaavoid_cosim.reports.fidelity import _held_out

    monkeypatch.setitem(readings.PRESETS, "paper-calibrated", {"drive_torque_max": 10.0})
    capsys.readouterr()
    redone = _held_out("table5-calibrated", config, reference_fmu)
    assert "held another grid or reading than now; started again" in capsys.readouterr().err
    assert redone.readings == {"paper-calibrated": "drive_torque_max=10"}
    assert {r["seed"] for r in redone.rows} == {40}


def test_the_table5_condition_is_an_option_of_the_study() -> None:
    from gaavoid_cosim.experiments.sweep import load_sweep
    from gaavoid_cosim.reports.fidelity import _held_out_dir, _table5_condition

    spec = load_sweep("table5")
    default = FidelityConfig()
    assert _table5_condition("table5", spec, default) is spec  # the named sweep as it is
    at1 = FidelityConfig(table5_period=1, table5_set=4)
    moved = dict(_table5_condition("table5", spec, at1).base)
    assert moved["period"] == 1 and moved["weights"] == (0.225, 0.625, 0.15)
    assert _table5_condition("alpha", load_sweep("alpha"), at1) == load_sweep("alpha")
    assert _held_out_dir("table5", at1, None).name == "table5-period1-set4"
    assert _held_out_dir("table5", default, None).name == "table5"
    with pytest.raises(ValueError, match="table5_set must be a Table 2 set"):
        FidelityConfig(table5_set=7)
    with pytest.raises(ValueError, match="table5_period must be an integer >= 1"):
        FidelityConfig(table5_period=0)
