"""Tests of gaavoid_cosim.studies.fidelity: the study returns its results and writes only its cache.

The runs are faked (a deterministic row per run configuration, in this process), so
the screen, both searches, the confirmation and the rollout check run as they do
for real, in well under a second per run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from gaavoid_cosim.experiments import fidelity as fid
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.readings import OPTIONS, Reading, load_reading
from gaavoid_cosim.studies import fidelity as study_mod
from gaavoid_cosim.studies.fidelity import (
    Confirmed,
    FidelityConfig,
    FidelityStudy,
    RolloutCheck,
    fidelity_study,
)


def _fake_run(config: RunConfig) -> dict[str, Any]:
    """A finished run whose numbers depend on the drive torque limit, the period and the PID."""
    reading = load_reading(config.reading)
    torque = float(reading["drive_torque_max"])
    limit = min(torque, 40.0)
    ce = 0.2 + 0.4 / limit + 0.001 * config.period + (0.02 if config.pid == "fixed" else 0.0)
    return {
        "seed": config.seed,
        "period": config.period,
        "set": fid._set_of(config.weights),
        "pid": config.pid,
        "reading": config.reading or "today",
        "status": "ok",
        "error": "",
        "success": True,
        "travel_time": 10.0 + 20.0 / limit + 5.0 * config.weights[0],
        "control_error_paper": ce,
        "mean_abs_error": ce,
        "collisions": 1 if torque == math.inf else 0,
        "left_plane": False,
        "min_clearance": 0.3,
        "ce_pooled": ce,
        "steer_brake_fraction": 0.1,
    }


@pytest.fixture
def faked(monkeypatch: pytest.MonkeyPatch) -> list[RunConfig]:
    seen: list[RunConfig] = []

    def fake(config: RunConfig) -> dict[str, Any]:
        seen.append(config)
        return _fake_run(config)

    monkeypatch.setattr(fid, "measure_run", fake)
    monkeypatch.setattr(study_mod, "measure_run", fake)
    return seen


def _config(tmp_path: Path, **changes: Any) -> FidelityConfig:
    settings: dict[str, Any] = dict(
        out=tmp_path / "out",
        results=tmp_path / "res",
        sweeps=tmp_path / "sweeps",
        jobs=1,
        screen_seeds=(1000,),
        confirm_seeds=(1002,),
        horizon=5.0,
        periods=(5, 50),
        sets=(1, 4),
        options=("drive_torque_max",),
        space_threshold=-1.0,
        trials=3,
        confirm=2,
        held_out=False,
        rollout_seeds=2,
        plant=tmp_path / "unused.fmu",
    )
    settings.update(changes)
    return FidelityConfig(**settings)


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_the_study_returns_its_results_and_writes_only_its_run_cache(
    tmp_path: Path, faked: list[RunConfig]
) -> None:
    config = _config(tmp_path)
    study = fidelity_study(config)
    assert isinstance(study, FidelityStudy)
    # Nothing of the report: no output folder; only the run cache (no held-out sweep ran).
    assert _files(tmp_path) == {"res/runs.jsonl"}
    # The screen: today's reading, then each plausible value but today's of the one option.
    values = [v for v in OPTIONS["drive_torque_max"].plausible if v != 5.0]
    assert study.base.option == "" and study.base.reading == Reading()
    assert [e.value for e in study.entries[1:]] == [
        OPTIONS["drive_torque_max"].text(v) for v in values
    ]
    assert study.space == {"drive_torque_max": OPTIONS["drive_torque_max"].plausible}
    assert len(study.trials) == 3 and len(study.claims_trials) == 3
    assert [t.loss for t in study.ranked] == sorted(t.loss for t in study.ranked)
    assert all(isinstance(c, Confirmed) for c in study.confirmed)
    assert len(study.confirmed) == 2
    # The pick is the first confirmed (every reading arrives here), the lowest loss of them.
    assert study.best == study.confirmed[0].reading
    assert study.confirmed[0].score <= study.confirmed[1].score
    assert study.claims == study.claims_confirmed[0].reading
    # No held-out sweep ran (held_out=False) and none was left by an earlier study.
    names = {"table3", "table5", "alpha"}
    assert names | {f"{n}-calibrated" for n in names} <= set(study.held)
    assert all(v is None for v in study.held.values())
    # The rollout check counts the faked runs: all reach the goal, the minimum clearance is 0.3.
    assert [c.label for c in study.rollout] == ["today", "paper-calibrated"]
    today = study.rollout[0]
    assert today == RolloutCheck("today", 2, 2, 2, 0.0, 0, today.travel_time, 0.3)
    # today's 5 N.m limit, the rollout runs' default weights
    assert today.travel_time == pytest.approx(10.0 + 20.0 / 5.0 + 5.0 * RunConfig().weights[0])


def test_a_second_study_on_the_same_cache_runs_nothing_and_finds_the_same(
    tmp_path: Path, faked: list[RunConfig]
) -> None:
    first = fidelity_study(_config(tmp_path))
    ran = len(faked)
    assert ran > 0
    again = fidelity_study(_config(tmp_path))
    assert len(faked) == ran  # every run came from the cache
    assert again.best == first.best and again.claims == first.claims
    assert [c.score for c in again.confirmed] == [c.score for c in first.confirmed]


def test_no_budget_no_search_and_no_rollout(tmp_path: Path, faked: list[RunConfig]) -> None:
    study = fidelity_study(_config(tmp_path, trials=0, claims_trials=0, rollout_seeds=0))
    assert study.trials == () and study.claims_trials == () and study.rollout == ()
    assert study.confirmed == ()
    assert study.best == study.base.reading
