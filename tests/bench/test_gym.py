"""``gaavoid bench gym``: it runs, prints its three loops with their ratios, and checks its input.

Speed is the benchmark's to show; nothing here asserts one.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import gaavoid_cosim.world
from gaavoid_cosim.bench.gym import TARGET_STEPS_PER_S, bench_gym
from gaavoid_cosim.cli.main import main


def test_bench_gym_measures_three_loops_on_the_same_work(reference_fmu: Path) -> None:
    lines: list[str] = []
    report = bench_gym(plant=reference_fmu, steps=40, repeats=2, seed=3, printer=lines.append)
    assert report.steps == 40 and report.episodes == 1  # 40 frames of a 60 s episode
    for key in ("env", "cosim", "plant", "sample"):
        assert len(report.samples[key]) == 2 and all(s > 0 for s in report.samples[key])
    assert report.steps_per_s == pytest.approx(1.0 / report.env_s)
    text = "\n".join(lines)
    assert "env: gymnasium.make" in text
    assert "CoSimulation.step(velocity=...)" in text
    assert "plant only" in text
    assert f">= {TARGET_STEPS_PER_S:.0f} steps/s" in text


def test_bench_gym_resets_between_episodes(reference_fmu: Path, tmp_path: Path) -> None:
    lines: list[str] = []
    # 0.5 s episodes: 15 steps each, so 40 steps run through three episodes in every loop
    scenario = tmp_path / "short.toml"
    text = (Path(gaavoid_cosim.world.__file__).parent / "scenarios" / "paper.toml").read_text()
    assert "timeout = 60.0" in text
    scenario.write_text(text.replace("timeout = 60.0", "timeout = 0.5", 1))
    report = bench_gym(plant=reference_fmu, scenario=scenario, steps=40, repeats=1,
                       printer=lines.append)  # fmt: skip
    assert report.episodes == 3
    assert "episodes per loop: 3" in "\n".join(lines)


def test_cli_bench_gym_prints_the_rows(reference_fmu: Path, capsys) -> None:
    assert main(["bench", "gym", "--plant", str(reference_fmu), "--steps", "20",
                 "--repeats", "1"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    for row in ("env: gymnasium.make", "CoSimulation.step", "plant only", "target (issue 20)"):
        assert row in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--steps", "0"], "--steps must be an integer >= 1"),
        (["--repeats", "x"], "--repeats must be an integer >= 1"),
        (["--seed", "-1"], "--seed must be an integer >= 0"),
        (["--plant", "no_such.fmu"], "--plant: plant FMU no_such.fmu does not exist"),
        (["--scenario", "no_such.toml"], "--scenario: scenario file no_such.toml does not exist"),
        (["--scenario", "nowhere"], "nowhere"),
    ],
)
def test_cli_bench_gym_bad_input_is_named(argv: list[str], message: str, capsys) -> None:
    assert main(["bench", "gym", *argv]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gaavoid: error: "), err
    assert message in err[0], err[0]


def test_bench_gym_bad_counts_are_named() -> None:
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        bench_gym(steps=0)
    with pytest.raises(ValueError, match="repeats must be an integer >= 1"):
        bench_gym(repeats=0)
