"""The public API refuses values of the wrong type at its door, in one line naming the argument.

A stranger's script passes an int where a path belongs, a dict where a
configuration belongs, an empty name, a seed beyond 32 bits: each gets the
project's own error naming what it was given, never a TypeError from pathlib
or an AttributeError from deep inside a run.
"""

from __future__ import annotations

import pytest

import gaavoid_cosim as gc


@pytest.mark.parametrize(
    ("given", "words"),
    [
        (3, "got int 3"),
        (b"paper", "got bytes b'paper'"),
        ({"plane": {}}, "got dict"),
        (None, "got NoneType"),
        ("", "the scenario name is empty"),
        ("   ", "the scenario name is empty"),
    ],
)
def test_load_scenario_names_what_it_was_given(given: object, words: str) -> None:
    with pytest.raises(gc.ScenarioError, match=words):
        gc.load_scenario(given)  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", [-1, 1.5, 2**32, 2**70, True])
def test_the_gym_refuses_seeds_the_other_entry_points_refuse(seed: object) -> None:
    gymnasium = pytest.importorskip("gymnasium")
    from gaavoid_cosim.gym import ENV_ID

    env = gymnasium.make(ENV_ID).unwrapped
    try:
        with pytest.raises(ValueError, match=r"reset\(seed=...\) must be an integer in \[0, "):
            env.reset(seed=seed)
    finally:
        env.close()
