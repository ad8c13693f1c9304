"""Tests of gaavoid_cosim.studies.plants: the comparison's numbers, on a fake run function.

The FMU is not the subject here: ``_run_one`` is replaced by a function whose
rows are known, so the summary, the targets and the traces the report draws
can be checked exactly, in this process, with nothing written.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from gaavoid_cosim.studies import plants as sp
from gaavoid_cosim.studies.plant_catalogue import PlantEntry


def _fake_run(job):
    """Reference arrives every time; bicycle misses seed 1 and collides twice as often."""
    bicycle = job["plant"] == "bicycle"
    arrived = not (bicycle and job["seed"] == 1)
    row = {"plant": job["plant"], "planner": job["planner"], "seed": job["seed"]}
    row |= dict.fromkeys(sp.RUN_KEYS)
    row |= {
        "success": arrived,
        "travel_time": 10.0 + job["seed"] if arrived else None,
        "collisions": (2 if bicycle else 1) * (job["seed"] + 1),
        "min_clearance": 0.1 * (job["seed"] + 1),
        "control_error_paper": 0.5,
        "mean_abs_error": 0.1,
        "standstill": 3.0 if bicycle else 0.5,
        "kinematics": "four-wheel",
        "model_source": "declared",
        "frames": 10,
        "wall_time": 0.0,
        "error": "",
    }
    return {"row": row, "trace": {"t": [0.0], "x": [float(job["seed"])]}}


def _entries():
    return [PlantEntry(n, Path(f"{n}.fmu"), None, n) for n in ("reference", "bicycle")]


def test_the_study_summarises_every_plant_and_planner(tmp_path, monkeypatch):
    monkeypatch.setattr(sp, "_run_one", _fake_run)
    monkeypatch.chdir(tmp_path)
    config = sp.PlantsReportConfig(
        seeds=(0, 1, 2),
        plants=("reference", "bicycle"),
        planners=("paper", "rollout"),
        prediction=False,
        out_dir=tmp_path / "never",
    )
    study = sp.run_plants_study(config, _entries())
    assert len(study.rows) == 12 and [e.name for e in study.plants] == ["reference", "bicycle"]
    assert [(s["plant"], s["planner"]) for s in study.summary] == [
        ("reference", "paper"),
        ("reference", "rollout"),
        ("bicycle", "paper"),
        ("bicycle", "rollout"),
    ]
    ref, bike = study.summary[1], study.summary[3]
    assert (ref["success"], ref["runs"], ref["travel_time"]) == (3, 3, 11.0)
    assert (bike["success"], bike["travel_time"]) == (2, 11.0)  # seeds 0 and 2 arrived
    assert (ref["collisions"], bike["collisions"]) == (2.0, 4.0)
    assert ref["min_clearance"] == pytest.approx(0.1) and bike["standstill"] == 3.0
    # The figures' traces: the first seed with the last planner, per plant.
    assert study.traces == {
        "reference": {"t": [0.0], "x": [0.0]},
        "bicycle": {"t": [0.0], "x": [0.0]},
    }
    assert study.prediction == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        study.rows = ()  # type: ignore[misc]
    assert list(tmp_path.iterdir()) == []

    goal = {r["plant"]: r for r in sp.target_rows(list(study.summary), "rollout")}
    assert goal["reference"]["met"] is True
    # Bicycle: 2/3 arrive (< 95 %), twice the reference's contacts (allowed), a 3 s standstill.
    assert goal["bicycle"]["arrival"] == pytest.approx(2 / 3) and goal["bicycle"]["met"] is False
    assert goal["bicycle"]["reference_collisions"] == 2.0
    assert sp.target_rows(list(study.summary), "orca") == []


def test_a_plant_that_does_not_open_is_a_row_that_says_why(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no such   FMU\nfile")

    monkeypatch.setattr("gaavoid_cosim.experiments.runner.run", broken)
    out = sp._run_one(
        {
            "plant": "p",
            "path": "x.fmu",
            "mapping": None,
            "planner": "paper",
            "seed": 0,
            "scenario": "paper",
            "pid": "adaptive",
            "duration": 1.0,
        }
    )
    row = out["row"]
    assert row["error"] == "no such FMU file" and row["success"] is False
    assert math.isnan(row["collisions"]) and out["trace"] == {}
    summary = sp.summarise([row], ["p"])
    assert summary[0]["faults"] == 1 and math.isnan(summary[0]["travel_time"])
