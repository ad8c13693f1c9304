"""Tests of the safety table: onsets found and classified from a run's log, intervals, the table."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.bench.safety import (
    ONSET_CLASSES,
    ClassifyConfig,
    classify_onsets,
    format_table,
    read_rows,
    safety_runs,
    safety_table,
)


@pytest.mark.parametrize(
    "field,value", [("late_time", 0.0), ("bounce_time", math.inf), ("window", 0), ("window", 1.5)]
)
def test_classify_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        ClassifyConfig(**{field: value})


def _row(planner, seed, success, classes, min_clearance=0.1):
    return {
        "planner": planner,
        "seed": seed,
        "success": success,
        "travel_time": 7.0 + seed if success else 60.0,
        "onsets": len(classes),
        "min_clearance": min_clearance,
        "error": None,
        "contacts": [{"cls": c} for c in classes],
    }


def test_the_table_counts_runs_onsets_and_classes():
    rows = [_row("a", s, True, []) for s in range(8)]
    rows += [_row("a", 8, True, ["spawn", "trapped"], -0.3), _row("a", 9, False, [])]
    rows += [_row("b", s, True, ["late"]) for s in range(4)]
    t = safety_table(rows)
    a, b = t["a"], t["b"]
    assert a["runs"] == 10 and a["seeds"] == (0, 9)
    assert a["clean"] == 0.8 and a["arrived"] == 0.9  # seed 8 touched, seed 9 did not arrive
    assert a["onsets"] == 2 and a["onsets_per_run"] == 0.2
    assert a["classes"]["spawn"] == 1 and a["classes"]["trapped"] == 1
    assert a["min_clearance"] == -0.3
    assert a["travel_time"] == pytest.approx(7.0 + 4.0)  # seeds 0-8 arrived
    lo, hi = a["clean_ci"]
    assert lo < 0.8 < hi and 0.0 <= lo and hi <= 1.0
    lo, hi = a["onsets_ci"]
    assert lo < 0.2 < hi
    assert b["clean"] == 0.0 and b["clean_ci"][0] == 0.0 and b["onsets_per_run"] == 1.0
    text = format_table(t)
    assert "| a | 10 | 0-9 | 0.8000" in text and "spawn 1, trapped 1" in text
    assert a["wall_contacts"] == 0 and a["left_plane"] == 0  # rows without the wall fields


def test_the_table_counts_wall_contacts_and_plane_exits_apart_from_onsets():
    rows = [_row("a", 0, True, []), _row("a", 1, False, ["late"]), _row("a", 2, True, [])]
    rows[1].update(wall_contacts=3, left_plane=True)
    rows[2].update(wall_contacts=1, left_plane=False)
    a = safety_table(rows)["a"]
    assert a["wall_contacts"] == 4 and a["wall_runs"] == 2 and a["left_plane"] == 1
    assert a["onsets"] == 1 and a["clean"] == pytest.approx(2 / 3)
    assert "| 4 (2) | 1 |" in format_table({"a": a})


def test_onsets_of_a_straight_run_are_found_and_never_announced(reference_fmu: Path):
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.metrics import clearances, contact_onsets
    from gaavoid_cosim.experiments.runner import run

    result = run(RunConfig(planner="straight", seed=10002, plant=reference_fmu))
    found = classify_onsets(result.log, result.scenario)
    expected = contact_onsets(clearances(result.log, result.scenario))
    assert len(found) == int(expected.sum()) > 0
    frames = [o["frame"] for o in found]
    assert frames == sorted(frames)
    for o in found:
        assert o["cls"] in ONSET_CLASSES
        # straight-to-goal predicts nothing: an onset is late or unannounced
        assert o["cls"] in ("late", "unannounced") and math.isnan(o["lead_time"])
        assert expected[o["frame"], o["obstacle"]]
        assert o["depth"] <= 0.0 and o["seen_for"] >= 0.0
        assert o["seen_from"] in ("front", "side", "behind")


def test_runs_are_written_as_they_end_and_read_back(reference_fmu: Path, tmp_path: Path):
    out = tmp_path / "rows.jsonl"
    rows = safety_runs(["straight"], [10002, 10003], plant=reference_fmu, out=out)
    back = read_rows(out)
    assert [r["seed"] for r in back] == [10002, 10003] == [r["seed"] for r in rows]
    assert back[0]["onsets"] == rows[0]["onsets"] == len(rows[0]["contacts"])


def test_standing_contact_finds_an_obstacle_that_drives_into_the_start():
    from gaavoid_cosim.bench.safety import standing_contact

    # seed 10121: found while tuning; its rollout run was touched at 0.867 s, standing still
    t = standing_contact(10121, within=2.0)
    assert t == pytest.approx(26 / 30)
    assert standing_contact(10122, within=0.5) == math.inf  # nothing reaches it that soon
    with pytest.raises(ValueError, match="within"):
        standing_contact(1, within=0.0)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--seeds", "0"], "--seeds must be an integer >= 1"),
        (["--planners", "rollout,nope"], "--planners"),
        (["--planners", ","], "name at least one planner"),
        (["--scenario", "no-such-scenario"], "no-such-scenario"),
        (["--first-seed", "-1"], "--first-seed"),
        (["--out", "/no/such/folder/rows.jsonl"], "--out: cannot write"),
    ],
)
def test_bad_command_line_is_one_clear_error(capsys, args, words):
    from gaavoid_cosim.cli import main as cli

    code = None
    try:
        code = cli(["bench", "safety", *args, "--no-progress"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code in (1, 2), err  # the CLI's user errors exit 1, argparse's usage errors 2
    assert words in err and "Traceback" not in err
    with pytest.raises(ValueError, match="at least one seed"):
        safety_runs(["straight"], [])


@pytest.mark.slow
def test_a_contact_predicted_from_the_start_is_spawn_and_unavoidable(reference_fmu: Path):
    # Seed 10121 of the paper scenario: an obstacle reaches the robot's start before any
    # command can take it away (found while tuning on seeds 10000-10499).
    from gaavoid_cosim.bench.safety import spawn_escapes

    rows = safety_runs(["rollout"], [10121], plant=reference_fmu)
    classes = [o["cls"] for o in rows[0]["contacts"]]
    assert classes and classes[0] == "spawn"
    e = spawn_escapes(10121, plant=reference_fmu, grid=21)
    assert e["contact_free"] == 0 and np.isfinite(e["latest_contact"])
    assert e["latest_contact"] <= rows[0]["contacts"][0]["t"] + 1e-9
