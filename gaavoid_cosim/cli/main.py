"""The ``gaavoid`` command: the parser, its sub-commands and the error handling.

Every user-facing fault (a bad value on the command line, a bad FMU, a broken
scenario, ...) is printed as one line ``gaavoid: error: ...`` with exit code 1;
only a malformed command line (an unknown flag, a missing argument) is a usage
error with exit code 2 (argparse).  Every argparse parser of the package lives
in this ``cli`` package: ``main`` (``build-fmu``, ``simulate``, ``run``),
:mod:`~gaavoid_cosim.cli.bench`, :mod:`~gaavoid_cosim.cli.sweep`,
:mod:`~gaavoid_cosim.cli.report` and :mod:`~gaavoid_cosim.cli.check`.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from gaavoid_cosim import __version__

if TYPE_CHECKING:
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.result import RunResult
from gaavoid_cosim.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    HelpFormatter,
    UserError,
    add_command,
    add_interface_option,
    add_limit_options,
    choice,
    folder,
    integer,
    join_negative_values,
    limits_from,
    number,
    ranged,
    slug,
    weights,
)

#: Where the ranges of the flags below are: a run's numbers and the plant's inputs.
_RUN = "gaavoid_cosim.experiments.config:RUN_RANGES"
_INPUTS = "gaavoid_cosim.core.contract:INPUT_RANGES"
_OPEN_LOOP = "gaavoid_cosim.core.contract:OPEN_LOOP_RANGES"

#: Help of ``--reading`` (``run`` and ``sweep``).
READING_HELP = (
    "a reading of the paper's open decisions: a preset (today, paper-calibrated), a reading "
    "file (.toml) or option=value items, comma-separated (docs/fidelity.md; default: today)"
)

__all__ = ["EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "UserError", "build_parser", "main"]


def _user_errors() -> tuple[type[BaseException], ...]:
    from gaavoid_cosim.fmi.plant import PlantError
    from gaavoid_cosim.world import ScenarioError
    from plant_models.export import FmuBuildError

    return (UserError, PlantError, ScenarioError, FmuBuildError, ValueError, OSError)


def scenario_of(arg: str):
    """The scenario ``--scenario`` names; an error names the flag."""
    from gaavoid_cosim.core.tomlfile import regular_file_problem
    from gaavoid_cosim.experiments.runner import resolve_scenario

    text = str(arg)
    if text.endswith(".toml") or "/" in text:
        why = regular_file_problem(text)
        if why is not None:
            raise UserError(f"--scenario: scenario file {text} {why}")
    return resolve_scenario(text)


def check_duration(scenario, duration: float | None) -> int:
    """Refuse a ``--duration`` that makes an absurd number of frames; the run's frame count."""
    from gaavoid_cosim.core.loop import RunLimitError
    from gaavoid_cosim.experiments.cosim import run_frames

    try:
        _, frames = run_frames(scenario, duration)
    except RunLimitError as exc:
        flag = "--duration" if duration is not None else "--scenario (its run.timeout)"
        raise UserError(f"{flag}: {exc}") from None
    return frames


def check_period(period: int, frames: int, scenario, duration: float | None) -> None:
    """Refuse a ``--period`` longer than the run allows (:func:`period_limit`), before it runs."""
    from gaavoid_cosim.experiments.config import PAPER_PERIOD_MAX, period_limit

    most = period_limit(frames)
    if period > most:
        limit = "--duration" if duration is not None else "the scenario's run.timeout"
        raise UserError(
            f"--period {period:,} is longer than the run: the reference filter averages the "
            f"last M planner outputs and keeps them, and this run has {frames:,} frames "
            f"({limit} at {scenario.run.frame_rate:g} Hz); give --period in [1, {most:,}] "
            f"(the run's frames, or {PAPER_PERIOD_MAX}, the paper's longest M, if more)"
        )


def map_path(arg: str | None) -> str | None:
    """The mapping file ``--map`` names (checked to exist), or None."""
    from gaavoid_cosim.core.tomlfile import regular_file_problem

    why = None if arg is None else regular_file_problem(arg)
    if why is not None:
        raise UserError(f"--map: mapping file {arg} {why}")
    return arg


#: How the command lines name the FMI interfaces.
_INTERFACE_LABELS = {"ME": "Model Exchange", "CS": "CoSimulation"}


def checked_interface(plant: Path, interface: str) -> str:
    """The interface (``"ME"`` or ``"CS"``) ``--interface`` steps on ``plant``, checked first.

    An FMU without the interface asked for is refused here, before anything
    runs, with one line naming the FMU and what it offers.
    """
    from gaavoid_cosim.experiments.runner import interface_of
    from gaavoid_cosim.fmi.plant import PlantLoadError

    try:
        return interface_of(plant, interface)
    except PlantLoadError as exc:
        if interface == "auto":
            raise
        raise UserError(f"--interface {interface}: {exc}") from None


def plant_path(arg: str | None) -> Path:
    """The FMU a ``--plant`` option names, or the reference plant (built when missing)."""
    from gaavoid_cosim.experiments.runner import default_plant_path

    if arg is None:
        return default_plant_path()
    path = Path(arg)
    if not path.exists():
        raise UserError(f"--plant: plant FMU {path} does not exist")
    return path


# ------------------------------------------------------------------ build-fmu


def cmd_build_fmu(args: argparse.Namespace) -> int:
    from plant_models.export import build_fmu

    path = build_fmu(args.plant, out_dir=args.out, force=args.force)
    print(path)
    return EXIT_OK


# ------------------------------------------------------------------- simulate


#: What ``gaavoid simulate`` writes into its folder.
SIMULATE_OUTPUTS = ("log.csv",)


def cmd_simulate(args: argparse.Namespace) -> int:
    from gaavoid_cosim.controllers.openloop import OpenLoopConfig, OpenLoopController
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation

    config = OpenLoopConfig(
        torque=args.torque,
        brake=args.brake,
        delta_cmd=args.delta,
        brake_after=math.inf if args.brake_after is None else args.brake_after,
    )
    scenario = scenario_of(args.scenario)
    check_duration(scenario, args.duration)
    limits = limits_from(args)
    plant = plant_path(args.plant)
    mapping = map_path(args.map)
    default = Path("runs") / f"simulate-{slug(scenario.name)}-seed{args.seed}"
    with (
        output_folder(args.out, default, "simulate", SIMULATE_OUTPUTS, args.overwrite) as folder,
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.simplefilter("always")
        out = folder.path
        checked_interface(plant, args.interface)  # after --out: its check comes first
        csv_path = out / "log.csv"
        folder.add([csv_path])
        run = RunConfig(
            seed=args.seed,
            plant=plant,
            plant_map=mapping,
            duration=args.duration,
            interface=args.interface,
        )
        with CoSimulation(
            run, controller=OpenLoopController(config), scenario=scenario, limits=limits
        ) as sim:
            sim.reset(log_file=csv_path, stop_at_goal=False)
            result = sim.run()
        folder.finish(_state_of([result]), result.error)
    _print_warnings(caught, [result.error])
    if result.interrupted:
        return _interrupted([result], out, metrics=False)
    log = result.log
    print(f"plant      {result.plant.path} (FMI {result.plant.fmi_version} {result.plant.kind})")
    print(f"frames     {len(log)}  ({log['t'][-1] if len(log) else 0:.3f} s simulated)")
    if len(log):
        print(
            f"final      x = {log['x'][-1]:.3f} m, y = {log['y'][-1]:.3f} m, "
            f"v = {log['v'][-1]:.3f} m/s"
        )
    print(f"wall time  {result.wall_time:.3f} s")
    print(f"log        {csv_path} (every frame up to the end of the run)")
    if result.error:
        print(f"gaavoid: error: {result.error}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


# ------------------------------------------------------------------------ run


#: How ``gaavoid run`` names each outcome of a run (``RunMetrics.outcome``).
_OUTCOME_TEXT = {
    "goal": "reached the goal",
    "left_plane": "left the plane (failure)",
    "fault": "fault (see error)",
    "timeout": "timeout",
}


def _summary_rows(name: str, metrics: dict) -> list[tuple[str, str]]:
    def fmt(value, unit="", digits=3):
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "n/a"
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, float):
            return f"{value:.{digits}f}{(' ' + unit) if unit else ''}"
        return f"{value}{(' ' + unit) if unit else ''}"

    m = metrics
    return [
        ("run", name),
        ("success", fmt(m.get("success"))),
        ("outcome", _OUTCOME_TEXT.get(str(m.get("outcome")), fmt(m.get("outcome")))),
        ("travel time", fmt(m.get("travel_time"), "s", 2)),
        ("collision onsets", fmt(m.get("collisions"))),
        ("min clearance", fmt(m.get("min_clearance"), "m")),
        ("wall contact onsets", fmt(m.get("wall_contacts"))),
        ("left the plane", fmt(m.get("left_plane"))),
        ("path length", fmt(m.get("path_length"), "m", 2)),
        ("longest standstill", fmt(m.get("longest_standstill"), "s", 2)),
        ("control error (paper Eq. 10)", fmt(m.get("control_error_paper"), "", 4)),
        ("mean |e|", fmt(m.get("mean_abs_error"), "m/s", 4)),
        ("RMSE", fmt(m.get("rmse"), "m/s", 4)),
        ("IAE", fmt(m.get("iae"), "m", 4)),
        ("final gains Kp/Ki/Kd", m.get("_gains", "n/a")),
        ("planner time mean / p99", m.get("_planner", "n/a")),
        ("fallback frames", m.get("_fallback", "n/a")),
    ]


def _print_table(columns: list[list[tuple[str, str]]]) -> None:
    labels = [label for label, _ in columns[0]]
    width = max(len(s) for s in labels)
    widths = [max(len(v) for _, v in col) for col in columns]
    for i, label in enumerate(labels):
        cells = "  ".join(col[i][1].rjust(w) for col, w in zip(columns, widths, strict=True))
        print(f"{label.ljust(width)}  {cells}")


def fallback_frames(flags) -> str:
    """``"12 of 600 decisions (2.0 %)"``: the frames the planner's fallback chose.

    ``flags`` is the log's ``planner_fallback`` column (1: the fallback chose;
    NaN: no decision logged); ``"n/a"`` when no frame has a decision.
    """
    import numpy as np

    values = np.asarray(flags, dtype=float)
    decided = values[np.isfinite(values)]
    if not decided.size:
        return "n/a"
    count = int(np.count_nonzero(decided >= 0.5))
    return f"{count} of {decided.size} decisions ({100.0 * count / decided.size:.1f} %)"


def _decorate(metrics: dict, log=None) -> dict:
    m = dict(metrics)
    if log is not None and len(log):
        m["_fallback"] = fallback_frames(log["planner_fallback"])
    gains = [m.get(f"{g}_final") for g in ("kp", "ki", "kd")]
    if all(isinstance(g, float) for g in gains):
        m["_gains"] = "/".join(f"{g:.3g}" for g in gains)
    mean, p99 = m.get("planner_time_mean_ms"), m.get("planner_time_p99_ms")
    if isinstance(mean, float) and isinstance(p99, float):
        m["_planner"] = f"{mean:.2f} / {p99:.2f} ms"
    return m


def _print_warnings(caught: list, errors: Sequence[str | None]) -> None:
    """Print the warnings of a run, one line each, but none that repeats the run's error.

    A fault of a foreign plant that first breaks the short experiments before
    the run (a warning) and then the run itself (its error) is printed once, as
    the run's error.
    """
    shown: set[str] = set()
    for record in caught:
        text = str(record.message)
        if text in shown or any(e and str(e) in text for e in errors):
            continue
        shown.add(text)
        print(f"gaavoid: warning: {text}", file=sys.stderr)


def _run_with_progress(config, enabled: bool, limits=None, log_file: Path | None = None):
    """One run of ``config`` through the stepping API, with a bar of the frames on stderr.

    The same frames as :func:`gaavoid_cosim.experiments.runner.run`: each step
    lets the configured stack decide; the log is written to ``log_file`` frame
    by frame.
    """
    from gaavoid_cosim.core import interrupt
    from gaavoid_cosim.experiments.cosim import CoSimulation
    from gaavoid_cosim.experiments.executor import progress_bar

    with CoSimulation(config, limits=limits) as sim:
        sim.reset(log_file=log_file)
        limit = config.duration if config.duration is not None else sim.scenario.run.timeout
        total = int(round(limit / sim.frame_period))
        with progress_bar(total, f"{config.pid} PID", unit="frame", enabled=enabled) as bar:
            # A signal while the frames run is acted on between two frames (core.interrupt).
            with interrupt.deferred():
                while not sim.done:
                    sim.step()
                    bar.update()
            # The total was the time limit's frames; a run that ends sooner (at the
            # goal, on a fault) ends its bar full at the frames it ran.
            bar.total = bar.n
            bar.refresh()
        return sim.result()


def output_folder(arg: str | None, default: Path, kind: str, produces, overwrite: bool):
    """The :class:`~gaavoid_cosim.experiments.outfolder.OutputFolder` of ``--out`` (not opened).

    ``--out ''`` is refused (it would write into the current folder by accident).
    """
    from gaavoid_cosim.experiments.outfolder import OutputFolder

    if arg is not None and not str(arg).strip():
        raise UserError("--out: the folder name is empty; give a folder, or leave --out out")
    path = Path(arg) if arg is not None else default
    return OutputFolder(path, kind, produces, earlier="replace" if overwrite else "refuse")


def _state_of(results) -> str:
    """The manifest state of a command's runs: interrupted, failed or complete."""
    results = list(results)
    if any(r.interrupted for r in results):
        return "interrupted"
    return "failed" if any(r.error for r in results) else "complete"


def _first_error(results) -> str | None:
    return next((r.error for r in results if r.error), None)


def _interrupted(results, out: Path, signum: int | None = None, *, metrics: bool = True) -> int:
    """One line for a command a signal stopped; its exit code (128 + the signal number)."""
    import signal

    from gaavoid_cosim.core.interrupt import signal_name

    stopped = next((r for r in results if r.interrupted), None)
    if stopped is not None:
        signum = int(getattr(signal, stopped.interrupted))
        what = stopped.error
    else:
        what = f"interrupted by {signal_name(signum or signal.SIGINT)} before the next run"
    kept = "the log and the metrics of what ran are" if metrics else "the log of what ran is"
    print(f"gaavoid: {what}; {kept} in {out}/ (its manifest says interrupted)", file=sys.stderr)
    return 128 + (signum or signal.SIGINT)


#: What ``gaavoid run`` writes into its folder (a folder holding any of them holds a run).
def _holds_only(out: Path, configs: Sequence[RunConfig]) -> bool:
    """Does ``out`` hold the outputs of exactly these configurations and nothing else?"""
    import json

    from gaavoid_cosim.experiments.result import config_record

    found = sorted(out.glob("metrics_*.json")) if out.is_dir() else []
    if not found:
        return False
    wanted = [json.loads(json.dumps(config_record(c))) for c in configs]
    for path in found:
        try:
            record = json.loads(path.read_text()).get("config")
        except (OSError, ValueError, AttributeError):
            return False
        if record not in wanted:
            return False
    return True


RUN_OUTPUTS = ("log_*.csv", "metrics_*.json", "trajectory_*.png", "run_*.gif", "speed_tracking.png")


def cmd_run(args: argparse.Namespace) -> int:
    from gaavoid_cosim.cli.stages import StageReporter, prepare_run
    from gaavoid_cosim.controllers.registry import UnknownPlannerError, check_name
    from gaavoid_cosim.core import interrupt
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.result import save_runs

    try:
        check_name(args.planner)
    except UnknownPlannerError as exc:
        raise UserError(f"--planner: {exc}") from None
    modes = ["fixed", "adaptive"] if args.pid == "both" else [args.pid]
    scenario = scenario_of(args.scenario)
    check_period(args.period, check_duration(scenario, args.duration), scenario, args.duration)
    limits = limits_from(args)
    mapping = map_path(args.map)  # before the build and the compilation below
    # The first run after installing builds the FMU and compiles the controllers
    # (seconds; said on stderr while it lasts), later runs load both at once; the
    # logged planner times are then the decisions' own.
    stages = StageReporter(enabled=not args.no_progress)
    plant = prepare_run(
        lambda: plant_path(args.plant), args.planner, stages, builds=args.plant is None
    )
    base = RunConfig(
        scenario=args.scenario,
        seed=args.seed,
        period=args.period,
        weights=args.weights,
        pid=modes[0],
        planner=args.planner,
        plant=plant,
        plant_map=mapping,
        duration=args.duration,
        reading=args.reading,
        interface=args.interface,
    )
    default = Path("runs") / f"{slug(scenario.name)}-seed{args.seed}"
    configs = [replace(base, pid=mode) for mode in modes]
    folder = output_folder(args.out, default, "run", RUN_OUTPUTS, args.overwrite)
    # The same command again makes the same run (same seed, same numbers): its
    # outputs are replaced without --overwrite; another run's are not.
    if _holds_only(folder.path, configs):
        folder.earlier = "replace"
    with folder:
        out = folder.path
        stepped = checked_interface(plant, args.interface)  # after --out: its check comes first
        results: dict[str, RunResult] = {}
        for mode in modes:
            if interrupt.pending() is not None:
                break  # the run before was interrupted: no new run
            config = replace(base, pid=mode)
            log_file = out / f"log_{config.pid}_pid.csv"
            folder.add([log_file])
            stages.say(f"running seed {args.seed} with the {mode} PID")
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    result = _run_with_progress(config, not args.no_progress, limits, log_file)
            except interrupt.Interrupted:
                if not results:
                    raise
                break  # stopped before this run's first frame: the earlier run is kept
            _print_warnings(caught, [result.error])
            results[result.tag] = result
        stopped = any(r.interrupted for r in results.values()) or interrupt.pending() is not None
        plots = "writing the plots" + (" and the GIFs" if args.animate else "")
        with stages.stage(plots, when="now", talkative=True):
            # An interrupted command ends promptly: its logs and metrics, no plots.
            saved = save_runs(results, out, animate=args.animate, plots=not stopped)
        stages.close()
        folder.add(p for files in saved.values() for p in files.values())
        state = "interrupted" if stopped else _state_of(results.values())
        folder.finish(state, _first_error(results.values()))
    if stopped:
        return _interrupted(list(results.values()), out, interrupt.pending())
    columns, failed = [], False
    for result in results.values():
        label = result.tag.replace("_pid", " PID")
        columns.append(_summary_rows(label, _decorate(result.describe(), result.log)))
        if result.error:
            print(f"gaavoid: error: {result.error}", file=sys.stderr)
            failed = True
    _print_table(columns)
    print(f"plant {plant} ({_INTERFACE_LABELS[stepped]} interface)")
    print(f"outputs in {out}/")
    return EXIT_FAILED if failed else EXIT_OK


# ----------------------------------------------------------------------- main


#: Sub-commands whose modules may be heavy to import (python-control, Dask, the
#: report builders): the full parser of one is built only when the command line
#: names it, so ``gaavoid --help`` stays fast.
_LAZY_COMMANDS: dict[str, tuple[str, str]] = {
    "check-fmu": (
        "check an FMU against the plant contract (read it, then probe it)",
        "gaavoid_cosim.cli.check:add_check_fmu_command",
    ),
    "sweep": (
        "run a grid of runs into one resumable results table",
        "gaavoid_cosim.cli.sweep:add_sweep_command",
    ),
    "report": (
        "generate an HTML + Markdown report (paper, control, plants, fidelity)",
        "gaavoid_cosim.cli.report:add_report_command",
    ),
    "bench": (
        "benchmarks printed as ratios from one run",
        "gaavoid_cosim.cli.bench:add_bench_command",
    ),
}


def _command_named(argv: Sequence[str] | None) -> str:
    return next((a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")), "")


def _add_lazy_commands(sub: argparse._SubParsersAction, wanted: str | None) -> None:
    """Register the heavy sub-commands; only ``wanted`` (``None``: all) gets its full parser."""
    for name, (summary, where) in _LAZY_COMMANDS.items():
        if wanted is not None and name != wanted:
            add_command(sub, name, help=summary)
            continue
        module, function = where.split(":")
        getattr(importlib.import_module(module), function)(sub)


def build_parser(
    argv: Sequence[str] | None = None, *, full: bool = False
) -> argparse.ArgumentParser:
    """The ``gaavoid`` parser.

    Parameters
    ----------
    argv : sequence of str, optional
        The command line (default ``sys.argv[1:]``): only the sub-command it
        names is built in full.
    full : bool
        Build every sub-command in full (imports every command's modules).
    """
    parser = argparse.ArgumentParser(
        prog="gaavoid",
        description="Co-simulation of a 4-wheeled robot avoiding moving obstacles.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gaavoid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    plant_help = "FMU file (default: the reference plant, built when missing)"
    map_help = "mapping file for --plant, see fmu/README.md (default: <stem>.map.toml if present)"

    p = add_command(sub, "build-fmu", help="export a CasADi plant to a repaired FMU")
    p.add_argument(
        "--plant",
        default="reference",
        type=choice("--plant", ("reference", "bicycle", "tyre")),
        metavar="{reference,bicycle,tyre}",
        help="plant name",
    )
    p.add_argument("--out", default=None, help="output directory (default: fmu/)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=cmd_build_fmu)

    p = add_command(sub, "simulate", help="open-loop run: constant torque and steering")
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument("--map", default=None, help=map_help)
    p.add_argument("--scenario", default="paper", help="scenario name or TOML file")
    p.add_argument(
        "--seed",
        type=ranged(integer("--seed", 0), "--seed", _RUN, "seed"),
        default=0,
        help="seed of the obstacles",
    )
    p.add_argument(
        "--duration",
        type=ranged(
            number("--duration", minimum=0, strict=True, unit="s"), "--duration", _RUN, "duration"
        ),
        default=20.0,
        help="simulated time, s",
    )
    p.add_argument(
        "--torque",
        type=ranged(number("--torque"), "--torque", _INPUTS, "tau_fl"),
        default=0.5,
        help="drive torque per wheel, N.m",
    )
    p.add_argument(
        "--delta",
        type=ranged(number("--delta"), "--delta", _OPEN_LOOP, "delta_cmd"),
        default=math.pi / 2,
        help="steering command, rad (default: pi/2)",
    )
    p.add_argument(
        "--brake",
        type=ranged(number("--brake", minimum=0, unit="N.m"), "--brake", _INPUTS, "tau_brake"),
        default=0.0,
        help="brake torque per wheel, N.m",
    )
    p.add_argument(
        "--brake-after",
        type=ranged(
            number("--brake-after", minimum=0, unit="s"), "--brake-after", _RUN, "brake_after"
        ),
        default=None,
        help="time to start braking, s (default: never)",
    )
    p.add_argument(
        "--out",
        type=folder("--out"),
        default=None,
        help="output folder (default: runs/simulate-SCENARIO-seedN); it must not hold "
        "another run's log unless --overwrite",
    )
    p.add_argument("--overwrite", action="store_true", help="replace the log already in --out")
    add_interface_option(p)
    add_limit_options(p)
    p.set_defaults(func=cmd_simulate)

    p = add_command(sub, "run", help="the paper's controllers on a scenario")
    p.add_argument("--scenario", default="paper", help="scenario name or TOML file")
    p.add_argument(
        "--seed",
        type=ranged(integer("--seed", 0), "--seed", _RUN, "seed"),
        default=0,
        help="seed of the obstacles and the GA",
    )
    p.add_argument(
        "--period",
        type=ranged(integer("--period", 1), "--period", _RUN, "period"),
        default=10,
        help="reference filter period M, frames",
    )
    p.add_argument(
        "--weights",
        type=weights("--weights"),
        default="0.3,0.7,0.0",
        metavar="ALPHA,BETA,GAMMA",
        help="fitness weights of the planner, summing to 1",
    )
    p.add_argument(
        "--pid",
        type=choice("--pid", ("fixed", "adaptive", "projected", "both")),
        default="both",
        metavar="{fixed,adaptive,projected,both}",
        help="speed controller: fixed gains, the MIT rule, the projected law with a "
        "checked gain box, or one fixed and one MIT-rule run",
    )
    p.add_argument(
        "--planner",
        default="paper",
        help="paper (the paper's GA), rollout, orca, straight, or a registered name",
    )
    p.add_argument("--reading", default=None, help=READING_HELP)
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument("--map", default=None, help=map_help)
    p.add_argument(
        "--duration",
        type=ranged(
            number("--duration", minimum=0, strict=True, unit="s"), "--duration", _RUN, "duration"
        ),
        default=None,
        help="time limit, s (default: the scenario's timeout)",
    )
    p.add_argument(
        "--out",
        type=folder("--out"),
        default=None,
        help="output folder (default: runs/SCENARIO-seedN); it must not hold another run's "
        "outputs unless --overwrite",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace the outputs of a run already in --out"
    )
    p.add_argument("--animate", action="store_true", help="also write a GIF of the run")
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar, and no stage lines on a first run (building the FMU, compiling)",
    )
    add_interface_option(p)
    add_limit_options(p)
    p.set_defaults(func=cmd_run)

    _add_lazy_commands(sub, None if full else _command_named(argv))
    return parser


def _warning_line(message, category, filename, lineno, line=None) -> str:
    """A warning as one line ``gaavoid: warning: ...`` (no Python file, line or source)."""
    return f"gaavoid: warning: {message}\n"


def current_directory_on_path() -> None:
    """Put the current directory on ``sys.path``, after everything already there.

    So ``--planner mymodule:make`` finds ``./mymodule.py`` without
    ``PYTHONPATH=.``, as ``python -m`` would; appended last, a file here never
    shadows an installed module of the same name.  Worker processes of a
    sweep inherit the path (the ``spawn`` start method passes ``sys.path`` on).
    """
    import os

    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.append(here)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the sub-command; a report holds the lock of its folder while it writes it.

    A report regenerates its folder in place (no manifest, no refusal of what
    the folder holds), but two reports into one folder are refused.
    """
    if args.command == "report" and getattr(args, "out", None):
        from gaavoid_cosim.experiments.outfolder import OutputFolder

        with OutputFolder(args.out, f"report {args.report}", manifest=False):
            return args.func(args)
    return args.func(args)


def _null_for_closed_streams() -> None:
    """Give a closed ``sys.stdout`` / ``sys.stderr`` (``>&-``, ``2>&-``) the null device."""
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))  # noqa: SIM115 - lives until the exit


def _stdout_reader_gone() -> bool:
    """Whether standard output is a pipe whose reader has closed it."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(event & select.POLLERR for _, event in poller.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gaavoid`` console script; returns the exit code.

    SIGINT, SIGTERM and SIGHUP end a command with one line and the exit code
    ``128 + signal`` (130, 143, 129): a run ends at the next frame, its log and
    metrics kept (:mod:`gaavoid_cosim.core.interrupt`).  A closed standard output
    or error is replaced by the null device, so it cannot end a run part-way.
    """
    from gaavoid_cosim.core.interrupt import Interrupted, handling

    _null_for_closed_streams()
    warnings.formatwarning = _warning_line
    current_directory_on_path()
    try:
        with handling():
            parser = build_parser(argv)
            line = sys.argv[1:] if argv is None else argv
            args = parser.parse_args(join_negative_values(parser, line))
            return _dispatch(args)
    except BrokenPipeError as exc:
        if not _stdout_reader_gone():
            print(f"gaavoid: error: {exc}", file=sys.stderr)
            return EXIT_FAILED
        # The reader of the summary went away (``gaavoid run | head -1``); the outputs
        # are written.  Point stdout at the null device so the exit's flush is quiet.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives until the exit
        print(
            "gaavoid: error: standard output was closed before all of it was read",
            file=sys.stderr,
        )
        return EXIT_FAILED
    except _user_errors() as exc:
        print(f"gaavoid: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except Interrupted as exc:
        print(f"gaavoid: {exc}; stopped", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("gaavoid: interrupted by SIGINT; stopped", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
