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


def test_the_screen_movers_name_a_change_only_when_it_gains_more_than_1_z(
    tmp_path: Path, faked: list[RunConfig]
) -> None:
    study = fidelity_study(_config(tmp_path, trials=0, claims_trials=0, rollout_seeds=0))
    assert [m.term for m in study.movers] == list(fid.LOSS_TERMS)
    for m in study.movers:
        z = [abs(fid.zscores(e.estimates, study.targets)[m.term]) for e in study.entries[1:]]
        if m.entry is None:
            assert min(z) >= abs(m.z_today) - 1.0
        else:
            assert m.z_moved == pytest.approx(min(z))
            assert m.z_moved < abs(m.z_today) - 1.0


class _Rows:
    """Sweep results reduced to what the held-out summaries read: the finished rows."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        self.rows = rows

    def ok(self) -> list[dict[str, Any]]:
        return self.rows


def _row(period: int, k: int, seed: int, success: bool, ce: float) -> dict[str, Any]:
    a, b, g = fid.TABLE2[k]
    return {
        "period": period,
        "alpha": a,
        "beta": b,
        "gamma": g,
        "seed": seed,
        "success": success,
        "travel_time": 12.0 + seed if success else None,
        "control_error_paper": ce,
        "collisions": seed,
        "wall_contacts": None,
        "left_plane": not success,
    }


def test_held_out_summaries_count_and_average_each_set_and_cell() -> None:
    from gaavoid_cosim.core.paper_numbers import TABLE3

    today = _Rows([_row(5, 1, 0, True, 0.9), _row(5, 1, 1, False, 1.1)])
    best = _Rows([_row(5, 1, 0, True, 0.5), _row(5, 1, 1, True, 0.7), _row(50, 4, 0, True, 0.4)])
    (s1,) = study_mod.set_arrival(today)  # type: ignore[arg-type]
    assert (s1.set, s1.runs, s1.arrived, s1.left_plane) == (1, 2, 1, 1)
    assert s1.share == 0.5 and s1.travel_time == 12.0
    assert s1.control_error == pytest.approx(1.0) and s1.collisions == 0.5
    assert s1.wall_contacts == 0.0
    cells = study_mod.cell_comparison(today, best, study_mod.paper_targets())  # type: ignore[arg-type]
    assert [(c.period, c.set) for c in cells] == [(5, 1), (50, 4)]
    first, second = cells
    assert first.paper == TABLE3[(5, 1)]
    assert first.today[0] == pytest.approx(1.0) and first.calibrated[0] == pytest.approx(0.6)
    assert (first.calibrated_runs, first.calibrated_arrived) == (2, 2)
    assert (first.today_runs, first.today_arrived) == (2, 1)
    targets = study_mod.paper_targets()
    sd = targets.cell_log_sd_error
    expected = (math.log(0.6) - math.log(TABLE3[(5, 1)][0])) / math.hypot(sd, sd / math.sqrt(2))
    assert first.z[0] == pytest.approx(expected)
    # A cell today's reading has no run in: NaN means, no runs.
    assert second.today_runs == 0 and math.isnan(second.today[0])
    assert study_mod.cell_comparison(None, None, targets) == ()
