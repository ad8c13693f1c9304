"""``RunLog.to_pandas()`` and ``SweepResults.to_pandas()``: the same numbers as the CSV files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core.runlog import COLUMNS, RunLog
from gaavoid_cosim.experiments.sweep import COLUMNS as RESULT_COLUMNS
from gaavoid_cosim.experiments.sweep import SweepResults, SweepSpec


def _log(frames: int = 4, obstacles: int = 2) -> RunLog:
    rng = np.random.default_rng(0)
    columns = {c: rng.normal(size=frames) for c in COLUMNS}
    columns["t"] = np.arange(frames) / 30.0
    return RunLog(columns, rng.normal(size=(frames, obstacles, 2)), np.full(obstacles, 0.3))


def test_a_log_as_a_data_frame_is_its_csv(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    log = _log()
    frame = log.to_pandas()
    assert frame.index.name == "frame" and len(frame) == 4
    from_csv = pd.read_csv(log.write_csv(tmp_path / "log.csv"))
    from_csv.columns = [c.split(" [")[0] for c in from_csv.columns]
    assert list(frame.columns) == list(from_csv.columns)
    assert np.allclose(frame.to_numpy(), from_csv.to_numpy(), rtol=0, atol=1e-12)
    assert np.array_equal(frame["obs1_y"].to_numpy(), log.obstacle_positions[:, 1, 1])
    assert len(RunLog().to_pandas()) == 0  # a run that never started


def test_sweep_results_as_a_data_frame() -> None:
    pytest.importorskip("pandas")
    spec = SweepSpec("mini", grid=(("seed", (0, 1)),))
    rows = [{c: None for c in RESULT_COLUMNS} for _ in range(2)]
    for i, row in enumerate(rows):
        row.update(index=i, seed=i, status="ok", travel_time=20.0 + i)
    frame = SweepResults(spec, rows).to_pandas()
    assert list(frame.columns) == list(RESULT_COLUMNS) and len(frame) == 2
    assert frame["travel_time"].tolist() == [20.0, 21.0] and frame["seed"].tolist() == [0, 1]


def test_without_pandas_the_error_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    wanted = r"RunLog.to_pandas\(\) needs pandas.*gaavoid-cosim\[pandas\]"
    with pytest.raises(ImportError, match=wanted):
        _log().to_pandas()
    spec = SweepSpec("mini", grid=(("seed", (0,)),))
    with pytest.raises(ImportError, match=r"SweepResults.to_pandas\(\) needs pandas"):
        SweepResults(spec, []).to_pandas()
