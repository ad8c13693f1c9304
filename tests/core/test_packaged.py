"""Packaged TOML files are found by stem and readable."""

from __future__ import annotations

import tomllib

from gaavoid_cosim.core.packaged import packaged_tomls


def test_scenarios_and_sweeps_are_packaged() -> None:
    scenarios = packaged_tomls("world/scenarios")
    assert {"paper", "dense"} <= set(scenarios)
    assert tomllib.loads(scenarios["paper"].read_text())["plane"]["width"] == 10.0
    assert {"table3", "table5", "alpha"} <= set(packaged_tomls("experiments/sweeps"))
