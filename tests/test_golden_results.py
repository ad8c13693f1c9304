"""Golden results: the numbers of a small ``gaavoid run`` report against stored values.

Numbers, not bytes: every number of each run's ``metrics_<pid>_pid.json`` (both PIDs,
seed 0, 3 s of the paper scenario on the reference FMU) is compared with
``support/golden/run_paper_seed0.json`` within a relative tolerance of 1e-6 (the same
seed gives the same numbers; the tolerance only admits the last bits of a compiler's or
a library's rounding).  The planner's wall-clock times are not results and are left
out.  A change that moves a number on purpose regenerates the file:
``GAAVOID_WRITE_GOLDEN=1 pytest -n 0 tests/test_golden_results.py`` writes it and fails,
so that the new values are looked at (``git diff``) before they are committed.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from gaavoid_cosim.cli import main as gaavoid

GOLDEN = Path(__file__).parent / "support" / "golden" / "run_paper_seed0.json"
ARGS = ["--duration", "3", "--seed", "0", "--pid", "both", "--no-progress"]
REL, ABS = 1e-6, 1e-9
WALL_CLOCK = ("planner_time_",)  # measured, not computed: they vary from run to run


def _numbers(metrics: dict[str, Any]) -> dict[str, Any]:
    """The scalar results of a metrics file (numbers, flags, the outcome's name)."""
    return {
        k: v
        for k, v in metrics.items()
        if not isinstance(v, dict | list) and not k.startswith(WALL_CLOCK)
    }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a is b  # a flag or a missing value: the same one, not a number equal to it
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=REL, abs_tol=ABS)
    return a == b


def test_the_run_report_numbers_match_the_golden_file(reference_fmu: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert gaavoid(["run", "--plant", str(reference_fmu), *ARGS, "--out", str(out)]) == 0
    measured = {
        pid: _numbers(json.loads((out / f"metrics_{pid}_pid.json").read_text()))
        for pid in ("fixed", "adaptive")
    }
    if os.environ.get("GAAVOID_WRITE_GOLDEN") == "1":
        GOLDEN.write_text(
            json.dumps({"command": ["gaavoid", "run", *ARGS], "runs": measured}, indent=1) + "\n"
        )
        pytest.fail(f"wrote {GOLDEN}; review it (git diff) and run again without the variable")
    golden = json.loads(GOLDEN.read_text())
    assert golden["command"] == ["gaavoid", "run", *ARGS]
    problems = []
    for pid, expected in golden["runs"].items():
        got = measured[pid]
        for key, value in expected.items():
            if key not in got:
                problems.append(f"{pid}: {key} is gone (golden {value!r})")
            elif not _same(got[key], value):
                problems.append(f"{pid}: {key} = {got[key]!r}, golden {value!r}")
    assert len(golden["runs"]["adaptive"]) >= 20  # the file holds the report, not a few keys
    assert not problems, "\n".join(problems)


def test_the_comparison_tells_a_changed_number() -> None:
    # the checker itself: a number off by more than the tolerance is a difference
    assert _same(1.0, 1.0 + 0.5e-6) and not _same(1.0, 1.0 + 2e-6)
    assert not _same(0, None) and not _same(True, 1.0) and _same(None, None)
    assert _same("goal", "goal") and not _same("goal", "timeout")
