"""The preregistered search on a fake plant: budget in readings, pruning, ranking, replay."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from gaavoid_cosim.core.paper_numbers import TABLE2, TABLE3
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.fidelity import ALL_FORMS, form_key
from gaavoid_cosim.experiments.preregistration import load_preregistration
from gaavoid_cosim.studies.fidelity_prereg import calibrate_preregistered, rank_trials

ROOT = Path(__file__).resolve().parents[2]
FILE = ROOT / "analysis" / "preregistration" / "fidelity-v1.toml"


def fake_run(config: RunConfig) -> dict:
    """A run without the FMU: the paper's cell values; big wheels never arrive at high alpha."""
    from gaavoid_cosim.experiments.readings import load_reading

    reading = load_reading(config.reading)
    k = next((s for s, w in TABLE2.items() if w == tuple(config.weights)), 1)
    ce, tt, co = TABLE3.get((config.period, k), (0.15, 12.0, 1.0))
    tt *= 1.1 ** (10 * config.weights[0] - 3)
    arrive = not (float(reading["wheel_radius"]) > 0.15 and config.weights[0] > 0.6)
    row = {
        "status": "ok",
        "success": arrive,
        "travel_time": tt * (1 + 0.01 * (config.seed % 7)) if arrive else None,
        "collisions": int(co + (config.seed % 3 == 0)),
        "wall_contacts": 0,
        "left_plane": reading["perception_range"] == 6.0 and config.seed % 5 == 0,
    }
    for form in ALL_FORMS:
        scale = 1.0 if form["control_error"] in ("reference", "vmax") else 6.0
        row[form_key(form)] = ce * scale * (1 + 0.02 * (config.seed % 5))
    return row


@pytest.mark.slow
def test_the_search_counts_readings_measured_prunes_and_ranks_feasible_first(tmp_path):
    prereg = dataclasses.replace(
        load_preregistration(FILE),
        name="fake",
        trials=5,
        calibration_first_seed=90000,
        calibration_seeds=3,
        metric=(("control_error", ("ratio-abs", "reference")),),
    )
    trials = calibrate_preregistered(prereg, jobs=1, results=tmp_path, worker=fake_run)
    assert len(trials) == 5  # pruned readings (outside the window) are not counted
    ranked = rank_trials(trials)
    assert all(a.feasible or not b.feasible for a, b in zip(ranked, ranked[1:], strict=False))
    for t in trials:
        assert t.feasible == (t.violation == 0.0)
        assert t.reading["control_error"] in (
            "reference",
            "vmax",
            "ratio-abs",
            "ratio-signed",
            "ratio-pooled",
        )
        if math.isfinite(t.loss.total):
            assert sum(t.loss.terms[k] for k in t.loss.z if k not in t.loss.unmeasured) == (
                pytest.approx(t.loss.total)
            )
    # The level forms fit the fake's cells: the search picks one of them.
    assert ranked[0].reading["control_error"] == "reference"
    # Replayed from the cache, without running: the same trials.
    again = calibrate_preregistered(prereg, jobs=1, results=tmp_path, worker=fake_run, run=False)
    assert [t.reading for t in again] == [t.reading for t in trials]
    assert [t.loss.total for t in again] == [t.loss.total for t in trials]
