"""The public API refuses values of the wrong type at its door, in one line naming the argument.

A stranger's script passes an int where a path belongs, a dict where a
configuration belongs, an empty name, a seed beyond 32 bits: each gets the
project's own error naming what it was given, never a TypeError from pathlib
or an AttributeError from deep inside a run.
"""

from __future__ import annotations

import re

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


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        (
            {"plant": 5},
            "RunConfig.plant must be a file path (str or pathlib.Path) or None, got int",
        ),
        ({"plant_map": ["a"]}, "RunConfig.plant_map must be a file path"),
        ({"scenario": {"plane": {}}}, "RunConfig.scenario must be a packaged scenario name"),
        ({"scenario": ""}, "RunConfig.scenario must be a packaged scenario name"),
        (
            {"duration": 1j},
            "RunConfig.duration must be a number in (0, 1,000,000] s, not complex",
        ),
        ({"seed": 1.5}, "RunConfig.seed must be an integer in"),
    ],
)
def test_run_config_refuses_the_wrong_type_naming_the_field(fields: dict, words: str) -> None:
    with pytest.raises(ValueError, match=re.escape(words)):
        gc.RunConfig(**fields)


def test_run_config_takes_numpy_numbers_as_python_ones() -> None:
    np = pytest.importorskip("numpy")
    config = gc.RunConfig(seed=np.int64(3), period=np.int32(5), duration=np.float32(2.5))
    assert (config.seed, config.period, config.duration) == (3, 5, 2.5)
    assert (
        type(config.seed) is int and type(config.period) is int and type(config.duration) is float
    )


@pytest.mark.parametrize("config", [{"seed": 1}, 5, "paper"])
def test_run_refuses_what_is_not_a_run_config(config: object) -> None:
    with pytest.raises(TypeError, match="a run's configuration must be a RunConfig, got "):
        gc.run(config)  # type: ignore[arg-type]


def test_a_reading_that_sets_one_option_twice_is_refused() -> None:
    from gaavoid_cosim.experiments.readings import ReadingError, load_reading

    with pytest.raises(ReadingError, match=re.escape("wheel_radius is given twice (0.05, then")):
        load_reading("wheel_radius=0.05,wheel_radius=0.1")
    # an item after a preset overrides the preset's value: that is how readings layer
    assert "wheel_radius=0.08" in load_reading("paper-calibrated,wheel_radius=0.08").spec
