"""Command-line tools the tests call."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest


def fmutool() -> str:
    """The path of fmu-manipulation-toolbox's fmutool (test extra); fails the test without it."""
    found = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(found).exists():
        pytest.fail("fmutool (fmu-manipulation-toolbox) is not installed")
    return found
