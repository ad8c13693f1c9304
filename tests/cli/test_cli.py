"""End-to-end runs of the ``gaavoid`` command line with small settings."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from support.fakes import fake_figures

from gaavoid_cosim.cli import main
from gaavoid_cosim.cli.main import build_parser
from gaavoid_cosim.experiments.readings import load_reading


def _gaavoid(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_build_fmu_then_open_loop_twenty_seconds(tmp_path: Path) -> None:
    built = _gaavoid("build-fmu", "--out", str(tmp_path / "fmu"))
    assert built.returncode == 0, built.stderr
    fmu = Path(built.stdout.strip())
    assert fmu.name == "reference.fmu" and fmu.stat().st_size > 0
    mtime = fmu.stat().st_mtime_ns
    again = _gaavoid("build-fmu", "--out", str(tmp_path / "fmu"))
    assert again.returncode == 0 and fmu.stat().st_mtime_ns == mtime  # up to date: skipped

    out = tmp_path / "sim"
    sim = _gaavoid("simulate", "--plant", str(fmu), "--duration", "20", "--out", str(out))
    assert sim.returncode == 0, sim.stderr
    assert "600" in sim.stdout
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) == 601  # header + 600 frames


@pytest.mark.slow
def test_run_writes_every_output(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    out = tmp_path / "run"
    code = main(
        ["run", "--plant", str(reference_fmu), "--duration", "3", "--seed", "2"]
        + ["--period", "5", "--weights", "0.225,0.625,0.15", "--out", str(out), "--animate"]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "fixed PID" in printed and "adaptive PID" in printed
    for name in (
        "log_fixed_pid.csv",
        "log_adaptive_pid.csv",
        "metrics_fixed_pid.json",
        "metrics_adaptive_pid.json",
        "trajectory_fixed_pid.png",
        "trajectory_adaptive_pid.png",
        "speed_tracking.png",
        "run_fixed_pid.gif",
        "run_adaptive_pid.gif",
    ):
        assert (out / name).stat().st_size > 500, name
    metrics = json.loads((out / "metrics_adaptive_pid.json").read_text())
    assert metrics["config"]["period"] == 5
    assert metrics["config"]["weights"] == [0.225, 0.625, 0.15]
    assert metrics["success"] is False  # 3 s is too short to cross 18 m
    assert metrics["frames"] == 90


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--weights", "0.5,0.5,0.5", "--duration", "1"], "weights"),
        (["run", "--period", "0", "--duration", "1"], "period"),
        (["run", "--plant", "/nonexistent/plant.fmu"], "does not exist"),
        (["run", "--scenario", "no-such-scenario", "--duration", "1"], "no-such-scenario"),
        (["simulate", "--torque", "nan", "--duration", "1"], "torque"),
    ],
)
def test_bad_input_is_one_clear_line(
    args: list[str], message: str, reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    if "--plant" not in args:
        args = [*args, "--plant", str(reference_fmu)]
    code = main([*args, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and err[0].startswith("gaavoid: error:"), err
    assert message in err[0]


def test_corrupt_fmu_exit_code_from_console(tmp_path: Path) -> None:
    bad = tmp_path / "corrupt.fmu"
    bad.write_bytes(b"PK\x03\x04 truncated")
    out = str(tmp_path / "o")  # not tmp_path: it holds the FMU, and a folder of other files
    proc = _gaavoid("simulate", "--plant", str(bad), "--duration", "1", "--out", out)
    assert proc.returncode == 1
    assert proc.stderr.strip().startswith("gaavoid: error:")
    assert "Traceback" not in proc.stderr


def test_broken_scenario_file(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    from importlib.resources import files

    paper = files("gaavoid_cosim").joinpath("world/scenarios/paper.toml").read_text()
    assert "width = 10.0" in paper
    scenario = tmp_path / "broken.toml"
    scenario.write_text(paper.replace("width = 10.0", "width = -1.0"))
    code = main(["run", "--scenario", str(scenario), "--plant", str(reference_fmu)])
    err = capsys.readouterr().err
    assert code == 1 and "plane.width" in err


def test_bench_stepping_prints_ratios(reference_fmu: Path, capsys) -> None:
    assert main(["bench", "stepping", "--plant", str(reference_fmu), "--frames", "30"]) == 0
    out = capsys.readouterr().out
    assert "x raw call" in out and "direct CasADi" in out
    # both interfaces of the FMU, side by side, with the ratio to the ME step
    # (30 frames less a reset may come out negative on a busy machine: a sign is allowed)
    assert re.search(r"ME: Plant.step \(adapter, CVode re-init\) +-?[\d.]+ +-?[\d.]+ +1.000", out)
    assert re.search(r"CS: set \+ doStep \+ get \(fmpy FMI calls, buffers once\) +-?[\d.]+ ", out)
    assert "CS: speed sensitivity (directional derivatives)" in out
    # the isolation rows: the same loops in this process and in a child, and their ratios
    assert "isolation: the plant in a child process vs in this process" in out
    assert re.search(r"plant only +[\d.]+ us +[\d.]+ us +[\d.]+ ", out), out
    assert re.search(r"closed loop +[\d.]+ us +[\d.]+ us +[\d.]+ ", out), out


# ----------------------------------------------------------------------------- the CLI bar


def _parsers(parser: argparse.ArgumentParser):
    """The parser and every sub-command parser below it."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from _parsers(sub)


def test_version(capsys) -> None:
    import gaavoid_cosim

    with pytest.raises(SystemExit) as info:  # argparse's version action ends the command
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"gaavoid {gaavoid_cosim.__version__}"


def test_every_help_shows_defaults_and_no_markup() -> None:
    parsers = list(_parsers(build_parser(full=True)))
    names = {p.prog for p in parsers}
    for prog in ("gaavoid sweep", "gaavoid report control", "gaavoid bench planner"):
        assert prog in names
    markup = re.compile(r"``|:(func|class|meth|mod|data|attr|ref):")
    for parser in parsers:
        text = parser.format_help()
        assert not markup.search(text), (parser.prog, markup.search(text).group())
        for action in parser._actions:
            takes_value = action.option_strings and action.nargs != 0
            if (
                not takes_value
                or action.help is argparse.SUPPRESS
                or isinstance(action, argparse._VersionAction)
            ):
                continue
            help_text = parser._get_formatter()._expand_help(action)
            assert "default" in help_text, (parser.prog, action.option_strings, help_text)
    run_help = " ".join(next(p for p in parsers if p.prog == "gaavoid run").format_help().split())
    assert "(default: 0.3,0.7,0.0)" in run_help and "(default: both)" in run_help


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--weights", "0.3,0.7"], "--weights must be three numbers"),
        (["run", "--weights", "0.5,0.5,0.5"], "--weights must be three numbers"),
        (["run", "--seed", "-1"], "--seed must be an integer >= 0, got '-1'"),
        (["run", "--seed", "one"], "--seed must be an integer >= 0, got 'one'"),
        (["run", "--period", "0"], "--period must be an integer >= 1"),
        (["run", "--pid", "sometimes"], "--pid must be one of fixed, adaptive, projected, both"),
        (["run", "--duration", "0"], "--duration must be a finite number > 0 s"),
        (["run", "--planner", "nope"], "--planner: unknown planner 'nope'; known: paper"),
        (["simulate", "--torque", "nan"], "--torque must be a finite number"),
        (["simulate", "--brake", "-1"], "--brake must be a finite number >= 0 N.m"),
        (["build-fmu", "--plant", "nope"], "--plant must be one of reference, bicycle, tyre"),
        (["sweep", "table3", "--jobs", "0"], "--jobs must be an integer >= 1"),
        (["sweep", "table3", "--retry-failed"], "--retry-failed needs --resume"),
        (["report", "control", "--rate-scales", "a,b"], "--rate-scales must be numbers"),
        (["report", "control", "--periods", "5,0"], "--periods must be integers"),
        (["report", "plants", "--plants", "nope"], "--plants must be one of reference"),
        (["bench", "planner", "--seeds", "0"], "--seeds must be an integer >= 1"),
        (["bench", "planner", "--reading", "bogus"], "--reading: reading 'bogus': unknown preset"),
        (
            ["bench", "planner", "--reading", "today", "--reading", "brake_gain=1"],
            "--reading: readings 'today' and 'brake_gain=1' are the same reading",
        ),
        (["bench", "sweep", "--jobs", "x"], "--jobs must be an integer >= 1"),
        (["check-fmu", "x.fmu", "--interface", "XX"], "--interface must be one of auto, me, cs"),
        (["check-fmu", "x.fmu", "--kind", "XX"], "--kind must be one of auto, ME, CS"),
        (["check-fmu", "x.fmu", "--timeout", "0"], "--timeout must be a finite number > 0 s"),
        (
            ["check-fmu", "x.fmu", "--timeout", "1e9"],
            "--timeout must be a number in [1, 86,400] s (a guard against a hung plant only",
        ),
        (["check-fmu", "x.fmu", "--timeout", "0.001"], "--timeout must be a number in [1, 86,400]"),
        (
            ["report", "control", "--rate-scales", "0,1e6"],
            "--rate-scales: each value must be a number in [0, 1,000] (a factor on the default "
            "adaptation rates",
        ),
    ],
)
def test_a_bad_value_exits_1_naming_the_flag(args: list[str], message: str, capsys) -> None:
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gaavoid: error: "), err
    assert message in err[0], err[0]


@pytest.mark.parametrize(
    "args",
    [[], ["run", "--no-such-flag"], ["run", "--seed"], ["check-fmu"], ["report"], ["bench"]],
)
def test_a_malformed_command_line_is_a_usage_error(args: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert "usage: gaavoid" in capsys.readouterr().err


@pytest.mark.slow
def test_run_shows_progress(reference_fmu: Path, tmp_path: Path, capsys) -> None:
    args = ["run", "--plant", str(reference_fmu), "--duration", "1", "--pid", "fixed"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "fixed PID: 100%" in err and "30/30" in err and "frame" in err
    assert main([*args, "--out", str(tmp_path), "--no-progress", "--overwrite"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_bench_planner_shows_progress(reference_fmu: Path, capsys) -> None:
    code = main(
        ["bench", "planner", "--plant", str(reference_fmu), "--seeds", "2", "--jobs", "1"]
        + ["--scenarios", "paper", "--planners", "paper,straight", "--duration", "0.5"]
    )
    assert code == 0
    captured = capsys.readouterr()
    assert "recording paper: 100%" in captured.err
    assert "closed loop: 100%" in captured.err and "4/4" in captured.err
    assert "2. closed loop, scenario 'paper'" in captured.out


def test_bench_planner_compares_readings_on_the_same_seeds(reference_fmu: Path, capsys) -> None:
    code = main(
        ["bench", "planner", "--plant", str(reference_fmu), "--seeds", "1", "--jobs", "1"]
        + ["--scenarios", "paper", "--planners", "straight", "--duration", "0.5"]
        + ["--reading", "today", "--reading", "paper-calibrated", "--no-progress"]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "readings today, paper-calibrated (the same seeds under each)" in out.splitlines()[0]
    preset = load_reading("paper-calibrated").spec
    assert f"  reading paper-calibrated = {preset}" in out
    for label in ("today", "paper-calibrated"):
        assert f"reading {label}\n" in out  # a decision-time table per reading
        assert f"straight   {label} " in out  # a closed-loop row per reading


def test_bench_stepping_times_one_interface(reference_fmu: Path, capsys) -> None:
    args = ["bench", "stepping", "--plant", str(reference_fmu), "--frames", "10", "--repeats", "1"]
    assert main([*args, "--interface", "cs"]) == 0
    out = capsys.readouterr().out
    assert "CS: Plant.step" in out and "ME: Plant.step" not in out


def test_bench_stepping_shows_progress(reference_fmu: Path, capsys) -> None:
    args = ["bench", "stepping", "--plant", str(reference_fmu), "--frames", "10", "--repeats", "1"]
    assert main(args) == 0
    assert "stepping: 100%" in capsys.readouterr().err


# ----------------------------------------------------------------------------- sweep


def test_sweep_lists_runs_and_reports_errors(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    assert main(["sweep", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "table3" in listed and "150 runs" in listed
    assert main(["sweep", "nosuch"]) == 1
    assert re.search(
        r"unknown sweep 'nosuch' \(known: alpha, .*table3, .*table5", capsys.readouterr().err
    )

    grid = tmp_path / "g.toml"
    grid.write_text("[base]\nduration = 1.0\n[grid]\nseed = [0, 1]\n")
    args = ["sweep", str(grid), "--jobs", "1", "--plant", str(reference_fmu)]
    args += ["--out", str(tmp_path / "o")]
    assert main([*args, "--no-progress"]) == 0
    assert "2/2 runs recorded, 0 failed" in capsys.readouterr().out
    assert main(args) == 1
    assert "pass --resume (resume=True) to continue them, or --overwrite" in capsys.readouterr().err
    assert main([*args, "--resume", "--seeds", "3"]) == 1
    assert "different sweep" in capsys.readouterr().err


def test_sweep_options_reach_the_handler() -> None:
    from gaavoid_cosim.cli.sweep import cmd_sweep

    parser = build_parser(["sweep"])
    args = parser.parse_args(["sweep", "table5", "--dask", "--jobs", "3", "--seeds", "20"])
    assert args.func is cmd_sweep
    assert (args.sweep, args.dask, args.jobs, args.seeds) == ("table5", True, 3, 20)
    with pytest.raises(SystemExit):  # two executors at once: a usage error
        parser.parse_args(["sweep", "table5", "--dask", "--dask-scheduler", "tcp://x:1"])


def test_report_control_options_reach_the_handler() -> None:
    from gaavoid_cosim.cli.report import cmd_report_control

    args = build_parser(["report"]).parse_args(
        ["report", "control", "--seeds", "2", "--rate-scales", "0,1,2", "--periods", "5,10"]
    )
    assert args.func is cmd_report_control
    assert args.seeds == 2 and args.rate_scales == (0.0, 1.0, 2.0) and args.periods == (5, 10)


def test_check_fmu_options_reach_the_handler() -> None:
    from gaavoid_cosim.cli.check import cmd_check_fmu

    args = build_parser(["check-fmu"]).parse_args(
        ["check-fmu", "x.fmu", "--map", "m.toml", "--interface", "me"]
    )
    assert args.func is cmd_check_fmu
    assert (args.path, args.map, args.interface) == ("x.fmu", "m.toml", "me")
    assert args.in_process is False


def test_help_imports_no_heavy_module() -> None:
    code = (
        "import sys; from gaavoid_cosim.cli.main import build_parser; build_parser([]); "
        "heavy = [m for m in ('control', 'distributed', 'fmpy', 'casadi', 'matplotlib') "
        "if m in sys.modules]; print(heavy)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_every_argparse_parser_lives_in_cli() -> None:
    package = Path(__file__).resolve().parents[2] / "gaavoid_cosim"
    outside = [
        str(path.relative_to(package))
        for path in package.rglob("*.py")
        if "cli" not in path.relative_to(package).parts
        and re.search(r"^\s*(import argparse|from argparse import)", path.read_text(), re.M)
    ]
    assert outside == []


# ------------------------------------------------------------------ output folders and limits


def _run(*args: str) -> list[str]:
    return ["run", "--duration", "0.5", "--no-progress", *args]


def test_the_default_out_names_the_scenario_and_the_seed(
    reference_fmu: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    fake_figures(monkeypatch)  # the folder is the subject, not the pictures
    monkeypatch.chdir(tmp_path)
    assert main(_run("--plant", str(reference_fmu), "--pid", "fixed", "--seed", "3")) == 0
    assert (tmp_path / "runs" / "paper-seed3" / "log_fixed_pid.csv").is_file()
    assert "outputs in runs/paper-seed3/" in capsys.readouterr().out
    assert main(["simulate", "--plant", str(reference_fmu), "--duration", "0.2"]) == 0
    assert (tmp_path / "runs" / "simulate-paper-seed0" / "log.csv").is_file()


def test_a_folder_holding_another_run_is_refused_unless_overwrite(
    reference_fmu: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    drawn = fake_figures(monkeypatch)  # the folder is the subject, not the pictures
    out = tmp_path / "o"
    args = _run("--plant", str(reference_fmu), "--out", str(out))
    assert main([*args, "--pid", "both"]) == 0
    capsys.readouterr()
    before = (out / "log_adaptive_pid.csv").read_text()
    assert main([*args, "--pid", "fixed"]) == 1
    err = capsys.readouterr().err
    assert re.search(r"--out: .*o already holds the outputs of a run \(log_adaptive_pid.csv, ", err)
    assert "pass --overwrite to replace them" in err
    assert (out / "log_adaptive_pid.csv").read_text() == before  # nothing was touched
    assert main([*args, "--pid", "fixed", "--overwrite"]) == 0
    # the earlier run's files are gone: the folder holds one run, not a mix
    assert not (out / "log_adaptive_pid.csv").exists() and (out / "log_fixed_pid.csv").exists()
    assert not (out / "metrics_adaptive_pid.json").exists()
    assert not (out / "trajectory_adaptive_pid.png").exists()
    assert len(drawn) == 3 + 2  # two trajectories and the speed plot, then one and one


def test_the_same_command_again_replaces_its_own_outputs(
    reference_fmu: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    fake_figures(monkeypatch)  # the folder is the subject, not the pictures
    out = tmp_path / "o"
    args = _run("--plant", str(reference_fmu), "--out", str(out), "--pid", "fixed")
    assert main([*args, "--seed", "4"]) == 0
    first = (out / "log_fixed_pid.csv").read_text()
    assert main([*args, "--seed", "4"]) == 0  # the same run: same seed, same numbers
    again = (out / "log_fixed_pid.csv").read_text()
    assert again.splitlines()[0] == first.splitlines()[0]
    assert len(again.splitlines()) == len(first.splitlines()) == 16  # header + 15 frames
    capsys.readouterr()
    assert main([*args, "--seed", "5"]) == 1  # another run: refused
    assert "already holds the outputs of a run" in capsys.readouterr().err


def test_an_unwritable_out_is_refused_before_anything_runs(tmp_path: Path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    hangs = tmp_path / "never-opened.fmu"  # the check comes first: no plant is needed
    hangs.write_text("x")
    assert main(_run("--plant", str(hangs), "--out", str(blocker))) == 1
    assert f"--out: {blocker} exists and is not a folder" in capsys.readouterr().err
    assert main(_run("--plant", str(hangs), "--out", str(blocker / "sub"))) == 1
    assert f"--out: cannot write to {blocker / 'sub'}: Not a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["run", "--duration", "1e9"],
            r"--duration must be a number in \(0, 1,000,000\] s \(11.6 days of simulated time",
        ),
        (
            ["run", "--duration", "40000"],
            r"--duration: duration 40000 s at 30 Hz would be "
            r"1,200,000 frames, more than the 1,000,000",
        ),
        (["simulate", "--duration", "1e-6"], r"--duration: .* is shorter than one frame"),
        (["run", "--scenario", "nowhere/x.toml"], r"--scenario: scenario file nowhere/x.toml does"),
        (["run", "--map", "nowhere.toml"], r"--map: mapping file nowhere.toml does not exist"),
        (["run", "--step-timeout", "0"], r"--step-timeout must be a finite number > 0 s"),
        (["sweep", "table3", "--wall-limit", "nan"], r"--wall-limit must be a finite number > 0"),
        (["run", "--isolate", "maybe"], r"--isolate must be one of auto, always, never"),
        (
            ["sweep", "table3", "--seeds", "1000000000000"],
            r"--seeds must be an integer in \[0, 10,000,000\] seeds \(a sweep may have at most",
        ),
        (
            ["sweep", "table3", "--seeds", "10000000"],
            r"300,000,000 runs, more than the 10,000,000 a sweep may have",
        ),
    ],
)
def test_absurd_values_are_refused_up_front_naming_the_flag(args, message, tmp_path, capsys):
    assert main([*args, "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # refused before the folder was made


def test_limit_options_reach_every_run_command() -> None:
    from gaavoid_cosim.cli.common import limits_from

    for command in (["run"], ["simulate"], ["sweep", "table3"]):
        parser = build_parser(command)
        args = parser.parse_args(
            [*command, "--isolate", "always", "--step-timeout", "2.5", "--wall-limit", "30"]
        )
        limits = limits_from(args)
        assert (limits.isolate, limits.step_timeout, limits.wall_limit) == ("always", 2.5, 30.0)


# ------------------------------------------------------------------ --interface and --first-seed

PLANT_COMMANDS = [
    ["run"],
    ["simulate"],
    ["sweep", "table3"],
    ["bench", "stepping"],
    ["bench", "planner"],
    ["bench", "sweep"],
    ["bench", "frame"],
    ["check-fmu", "x.fmu"],
]


@pytest.mark.parametrize("command", PLANT_COMMANDS, ids=" ".join)
def test_every_command_with_a_plant_takes_an_interface(command: list[str]) -> None:
    parser = build_parser(command)
    default = parser.parse_args(command)
    # a sweep (and its benchmark) keeps its grid's interface unless one is given
    assert default.interface == (None if "sweep" in command else "auto")
    for value in ("me", "cs", "auto"):
        assert parser.parse_args([*command, "--interface", value]).interface == value


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--interface", "ME"], "--interface must be one of auto, me, cs; got 'ME'"),
        (["bench", "planner", "--interface", "fmi"], "--interface must be one of auto, me, cs"),
        (["sweep", "table3", "--first-seed", "-1"], "--first-seed must be an integer >= 0"),
        (
            ["sweep", "table3", "--first-seed", str(2**32 - 1), "--seeds", "2"],
            "--first-seed 4294967295 with --seeds 2: the last seed would be 4294967296",
        ),
        (
            ["bench", "planner", "--first-seed", str(2**32 - 5), "--seeds", "10"],
            "seeds must stay below 2**32",
        ),
        (["report", "control", "--first-seed", "x"], "--first-seed must be an integer >= 0"),
        (
            ["report", "control", "--first-seed", str(2**32 - 1), "--seeds", "1"],
            "with --sweep-seeds 3: the last seed would be",
        ),
        (["report", "plants", "--first-seed", "-3"], "--first-seed must be an integer >= 0"),
    ],
)
def test_a_bad_interface_or_first_seed_is_one_line(args: list[str], message: str, capsys) -> None:
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gaavoid: error: "), err
    assert message in err[0], err[0]


def test_an_interface_the_fmu_lacks_is_one_line_naming_what_it_offers(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    from support.fmu_variants import without_interface

    me_only = without_interface(reference_fmu, "CS", tmp_path / "me_only.fmu")
    for command in (
        ["run", "--duration", "0.3", "--out", str(tmp_path / "r")],
        ["simulate", "--duration", "0.3", "--out", str(tmp_path / "s")],
        ["sweep", "table3", "--seeds", "1", "--jobs", "1", "--out", str(tmp_path / "w")],
        ["bench", "planner", "--seeds", "1", "--planners", "straight"],
        ["bench", "stepping"],
    ):
        assert main([*command, "--plant", str(me_only), "--interface", "cs"]) == 1, command
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, (command, err)
        assert "me_only.fmu: has no CoSimulation interface" in err[0], err[0]
        assert "it offers: ModelExchange (me)" in err[0], err[0]
    assert not (tmp_path / "w" / "results.csv").exists()


def test_run_records_the_interface_asked_for_and_the_one_that_ran(
    reference_fmu: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    fake_figures(monkeypatch)  # the metrics are the subject, not the pictures
    out = tmp_path / "run"
    args = ["run", "--plant", str(reference_fmu), "--duration", "0.3", "--pid", "fixed"]
    assert main([*args, "--interface", "me", "--out", str(out), "--no-progress"]) == 0
    assert "(Model Exchange interface)" in capsys.readouterr().out
    metrics = json.loads((out / "metrics_fixed_pid.json").read_text())
    assert metrics["config"]["interface"] == "me"
    assert metrics["plant"]["interface"] == "ME"
    assert metrics["plant"]["path"] == str(reference_fmu)


def test_sweep_runs_a_fresh_block_of_seeds_on_the_interface(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    grid = tmp_path / "g.toml"
    grid.write_text("[base]\nduration = 0.5\n[grid]\nseed = [0, 1]\n")
    args = ["sweep", str(grid), "--jobs", "1", "--plant", str(reference_fmu), "--no-progress"]
    args += ["--out", str(tmp_path / "o")]
    assert main([*args, "--first-seed", "300", "--interface", "me"]) == 0
    assert "seeds 300-301, interface me" in capsys.readouterr().out
    meta = json.loads((tmp_path / "o" / "sweep.json").read_text())
    assert meta["seeds"]["first_seed"] == 300 and meta["interfaces"] == {"me": "ME"}
    assert main([*args, "--first-seed", "302", "--interface", "me", "--resume"]) == 1
    assert "first seed 300 there, 302 here" in capsys.readouterr().err
    assert main([*args, "--first-seed", "300", "--interface", "auto", "--resume"]) == 1
    assert "interface: 'me' there, 'auto' here" in capsys.readouterr().err


def test_bench_planner_writes_its_seeds_and_interface_to_json(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "bench.json"
    code = main(
        ["bench", "planner", "--plant", str(reference_fmu), "--seeds", "1", "--jobs", "1"]
        + ["--first-seed", "9000", "--interface", "me", "--scenarios", "paper"]
        + ["--planners", "straight", "--duration", "0.3", "--no-progress", "--json", str(out)]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "1 seeds (9000-9000)" in printed and f"measurements in {out}" in printed
    data = json.loads(out.read_text())
    assert data["settings"]["first_seed"] == 9000 and data["settings"]["seed_list"] == [9000]
    assert data["settings"]["interface"] == "me" and data["settings"]["interface_ran"] == "ME"
    assert [r["seed"] for r in data["runs"]] == [9000]
    assert data["closed_loop"]["paper"]["today"]["straight"]["success_ci"][0] == 0.0


def test_reports_take_a_first_seed(monkeypatch) -> None:
    from gaavoid_cosim.cli import report as cli_report
    from gaavoid_cosim.reports import control, plants

    seen = {}

    class Stop(Exception):
        pass

    def capture(config, **kwargs):
        seen["config"] = config
        raise Stop

    monkeypatch.setattr(control, "analyse_control", capture)
    monkeypatch.setattr(plants, "run_plants_report", capture)
    parser = build_parser(["report"])
    args = parser.parse_args(["report", "control", "--first-seed", "700", "--seeds", "2"])
    with pytest.raises(Stop):
        cli_report.cmd_report_control(args)
    assert seen["config"].seeds == (700, 701) and seen["config"].sweep_seeds == (700, 701, 702)
    assert "--first-seed 700" in control.command_line(seen["config"], "out")
    args = parser.parse_args(["report", "plants", "--first-seed", "50", "--seeds", "3"])
    with pytest.raises(Stop):
        cli_report.cmd_report_plants(args)
    assert seen["config"].seeds == (50, 51, 52)
    args = parser.parse_args(["report", "plants"])
    with pytest.raises(Stop):
        cli_report.cmd_report_plants(args)
    assert seen["config"].seeds == (0, 1, 2, 3, 4)


def test_report_fidelity_takes_a_first_seed(monkeypatch) -> None:
    from gaavoid_cosim.cli import fidelity as cli_fidelity
    from gaavoid_cosim.reports import fidelity

    seen = {}

    class Stop(Exception):
        pass

    def capture(config):
        seen["config"] = config
        raise Stop

    monkeypatch.setattr(fidelity, "build_fidelity_report", capture)
    parser = build_parser(["report"])
    args = parser.parse_args(["report", "fidelity", "--first-seed", "5000", "--screen-seeds", "3"])
    with pytest.raises(Stop):
        cli_fidelity.cmd_report_fidelity(args)
    assert seen["config"].screen_seeds == (5000, 5001, 5002)
    assert seen["config"].confirm_seeds == (5003, 5004)
    default = fidelity.FidelityConfig()
    with pytest.raises(Stop):
        cli_fidelity.cmd_report_fidelity(parser.parse_args(["report", "fidelity"]))
    assert seen["config"].screen_seeds == default.screen_seeds
    assert seen["config"].confirm_seeds == default.confirm_seeds


def test_the_run_summary_says_how_the_run_ended_and_counts_walls_apart() -> None:
    from gaavoid_cosim.cli.main import _summary_rows

    rows = dict(
        _summary_rows(
            "adaptive PID",
            {"success": False, "outcome": "left_plane", "collisions": 2, "wall_contacts": 1}
            | {"left_plane": True},
        )
    )
    assert rows["outcome"] == "left the plane (failure)"
    assert rows["collision onsets"] == "2" and rows["wall contact onsets"] == "1"
    assert rows["left the plane"] == "yes"
    assert dict(_summary_rows("x", {"outcome": "timeout"}))["outcome"] == "timeout"


# ------------------------------------------------------------------ one vocabulary


def test_every_command_speaks_one_vocabulary() -> None:
    from gaavoid_cosim.cli.doc import commands

    for command in commands(build_parser(full=True)):
        names = {o for a in command.options() for o in a.option_strings}
        assert not names & {"--workers", "--quiet", "--kind", "--sweep-seeds"} or (
            command.prog == "gaavoid report control" and names & {"--sweep-seeds"}
        ), command.prog  # report control's --sweep-seeds is a second, separate count
        for action in command.options():
            # a list is one comma-separated argument, never several
            assert action.nargs in (None, 0), (command.prog, action.option_strings)
            if action.option_strings == ["--seeds"]:
                assert action.type is not None and action.type("3") == 3  # a count
                if command.prog != "gaavoid bench sweep":  # times a sweep on seeds 0..N-1
                    assert "--first-seed" in names, command.prog
        if any("progress" in (a.help or "") for a in command.options()):
            assert "--no-progress" in names, command.prog


@pytest.mark.parametrize(
    ("old", "new", "dest", "value"),
    [
        (["report", "plants", "--workers", "3"], "--jobs", "jobs", 3),
        (["report", "plants", "--quiet"], "--no-progress", "no_progress", True),
        (["bench", "sweep", "--sweep-seeds", "4"], "--seeds", "sweep_seeds", 4),
        (["check-fmu", "x.fmu", "--kind", "ME"], "--interface", "interface", "me"),
    ],
)
def test_an_old_spelling_works_for_one_release_and_says_so(old, new, dest, value, capsys) -> None:
    args = build_parser(old).parse_args(old)
    assert getattr(args, dest) == value
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is deprecated" in err[0] and f"use {new}" in err[0], err
    flag = old[-1] if value is True else old[-2]
    assert flag in err[0]
    from gaavoid_cosim.cli.doc import commands

    prog = "gaavoid " + " ".join(a for a in old[:2] if not a.startswith("-") and a != "x.fmu")
    (parser,) = [c.parser for c in commands(build_parser(old)) if c.prog == prog]
    assert flag not in parser.format_help() and new in parser.format_help()  # hidden from --help


def test_report_plants_reads_counts_and_comma_lists(monkeypatch) -> None:
    from gaavoid_cosim.cli import report as cli_report
    from gaavoid_cosim.reports import plants

    seen = {}

    class Stop(Exception):
        pass

    def capture(config, **kwargs):
        seen["config"], seen["progress"] = config, kwargs.get("progress")
        raise Stop

    monkeypatch.setattr(plants, "run_plants_report", capture)
    argv = ["report", "plants", "--seeds", "2", "--first-seed", "7", "--plants", "tyre,bicycle"]
    argv += ["--planners", "rollout,straight", "--jobs", "2", "--no-progress"]
    with pytest.raises(Stop):
        cli_report.cmd_report_plants(build_parser(argv).parse_args(argv))
    config = seen["config"]
    assert config.seeds == (7, 8) and config.plants == ("tyre", "bicycle")
    assert config.planners == ("rollout", "straight") and config.workers == 2
    assert seen["progress"] is False
    assert plants._command(config).startswith(
        "gaavoid report plants --seeds 2 --first-seed 7 --scenario paper --pid adaptive "
        "--planners rollout,straight --plants tyre,bicycle"
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["report", "plants", "--plants", "tyre,nope"], "--plants must be one of reference"),
        (["report", "plants", "--planners", ","], "--planners must be names separated by commas"),
        (["report", "plants", "--seeds", "0"], "--seeds must be an integer >= 1"),
        (["report", "plants", "--planners", "paper,nope"], "--planners: unknown planner 'nope'"),
    ],
)
def test_report_plants_bad_lists_are_one_line(args: list[str], message: str, capsys) -> None:
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_list_given_as_several_arguments_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["report", "plants", "--seeds", "1", "2", "3"])
    assert exc.value.code == 2
    assert "unrecognized arguments: 2 3" in capsys.readouterr().err


# ------------------------------------------------------------------ run's summary and progress


def test_fallback_frames_are_a_count_with_their_share() -> None:
    from gaavoid_cosim.cli.main import _decorate, _summary_rows, fallback_frames

    nan = float("nan")
    assert fallback_frames([0, 1, 1, 0, nan, 0, 0, 0, 0, 0, 0]) == "2 of 10 decisions (20.0 %)"
    assert fallback_frames([nan, nan]) == "n/a" and fallback_frames([]) == "n/a"
    log = {"planner_fallback": [0.0, 1.0, 0.0, 0.0]}

    class Log(dict):
        def __len__(self) -> int:
            return 4

    rows = dict(_summary_rows("x", _decorate({"fallback_fraction": 0.25}, Log(log))))
    assert rows["fallback frames"] == "1 of 4 decisions (25.0 %)"


def test_the_progress_bar_ends_full_when_the_run_ends_early(monkeypatch, capsys) -> None:
    # A run that reaches the goal after 3 of its 30 frames: the bar ends at 3/3, 100 %.
    from types import SimpleNamespace

    from gaavoid_cosim.cli.main import _run_with_progress
    from gaavoid_cosim.experiments import cosim

    class Sim:
        frame_period = 1 / 30
        scenario = SimpleNamespace(run=SimpleNamespace(timeout=1.0))

        def __init__(self, config, limits=None):
            self.frames = 0

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def reset(self, log_file=None):
            pass

        @property
        def done(self):
            return self.frames == 3

        def step(self):
            self.frames += 1

        def result(self):
            return "result"

    monkeypatch.setattr(cosim, "CoSimulation", Sim)
    config = SimpleNamespace(duration=None, pid="fixed")
    assert _run_with_progress(config, True) == "result"
    last = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "fixed PID: 100%" in last and "3/3" in last, last


@pytest.mark.slow
def test_a_planner_module_in_the_current_directory_is_found(
    reference_fmu: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    import os

    (tmp_path / "my_planners_here.py").write_text(
        "import numpy as np\n"
        "class ToGoal:\n"
        "    def reset(self, seed): pass\n"
        "    def step(self, t, inputs):\n"
        "        d = inputs.goal - inputs.position\n"
        "        return 2.0 * d / max(float(np.linalg.norm(d)), 1e-9)\n"
        "def make(stack): return ToGoal()\n"
    )
    monkeypatch.chdir(tmp_path)
    here = os.getcwd()
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", here)])
    args = ["run", "--planner", "my_planners_here:make", "--plant", str(reference_fmu)]
    args += ["--duration", "0.5", "--pid", "fixed", "--no-progress", "--out", "out"]
    assert main(args) == 0, capsys.readouterr().err
    assert sys.path[-1] == here  # searched after the installed packages
    metrics = json.loads((tmp_path / "out" / "metrics_fixed_pid.json").read_text())
    assert metrics["config"]["planner"] == "my_planners_here:make"


def test_the_bounds_of_timeout_and_rate_scales_are_admitted() -> None:
    parser = build_parser(["report"])
    args = parser.parse_args(["report", "control", "--rate-scales", "0,1000"])
    assert args.rate_scales == (0.0, 1000.0)
    for value in ("1", "86400"):
        args = build_parser(["check-fmu"]).parse_args(["check-fmu", "x.fmu", "--timeout", value])
        assert args.timeout == float(value)
