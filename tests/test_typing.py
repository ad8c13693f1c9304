"""The package type-checks: ``python -m mypy`` with the ``[tool.mypy]`` configuration is clean."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mypy_is_clean_over_the_package() -> None:
    # Files and options come from pyproject.toml ([tool.mypy]); mypy's incremental cache
    # (.mypy_cache) makes a repeated local run fast, and CI starts from none.
    proc = subprocess.run(
        [sys.executable, "-m", "mypy"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, f"mypy found errors:\n{proc.stdout}{proc.stderr}"
    assert "Success: no issues found" in proc.stdout, proc.stdout
