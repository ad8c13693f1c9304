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


@pytest.mark.parametrize(
    ("grid", "shown"),
    [
        ({"seed": [1, 1, 1]}, "lists the value 1 3 times"),
        ({"period": [5, 10, 5]}, "lists the value 5 2 times"),
        ({"weights": [[0.3, 0.7, 0.0], [0.3, 0.7, 0.0]]}, "lists the value [0.3, 0.7, 0.0] 2"),
    ],
)
def test_a_grid_axis_that_repeats_a_value_is_refused(grid: dict, shown: str) -> None:
    from gaavoid_cosim.experiments.sweep import GridFileError, SweepSpec

    with pytest.raises(GridFileError, match="must be distinct") as caught:
        SweepSpec.from_dict({"grid": grid}, source="g.toml")
    assert shown in str(caught.value)


def test_sweep_refuses_a_seed_list_with_repeats_before_writing(tmp_path) -> None:
    from gaavoid_cosim.experiments.sweep import GridFileError

    out = tmp_path / "s"
    with pytest.raises(GridFileError, match="'seed' lists the value 1 2 times"):
        gc.sweep("table3", seeds=[1, 1], out=out, progress=False)
    assert not out.exists()
