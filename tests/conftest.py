"""Shared fixtures: the reference plant FMU is built once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A freshly built reference-plant FMU in a session temp directory."""
    from plant_models.export import build_fmu

    return build_fmu("reference", out_dir=tmp_path_factory.mktemp("fmu"), force=True)
