"""``gaavoid bench stepping|planner|sweep|gym|frame|safety``: benchmarks and the safety table."""

from __future__ import annotations

import argparse

from gaavoid_cosim.cli.common import (
    EXIT_OK,
    RUN_TABLE,
    UserError,
    add_command,
    add_deprecated_alias,
    add_first_seed_option,
    add_interface_option,
    first_seed_range,
    integer,
    number,
    ranged,
)

__all__ = ["add_bench_command", "cmd_bench"]

#: The planners the planner benchmark compares by default.
DEFAULT_PLANNERS = "paper,rollout,orca,straight"


def _names(text: str) -> list[str]:
    return [p for p in text.replace(" ", "").split(",") if p]


def add_bench_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``gaavoid bench`` and its benchmarks."""
    bench = add_command(subparsers, "bench", help="benchmarks printed as ratios from one run")
    group = bench.add_subparsers(
        dest="what", required=True, metavar="{stepping,planner,sweep,gym,frame,safety}"
    )
    plant_help = "FMU file (default: the reference plant)"

    p = add_command(
        group, "stepping", help="fmpy stepping against the raw FMI call and direct CasADi"
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument(
        "--frames", type=integer("--frames", 1, "frames"), default=600, help="frames per timed loop"
    )
    p.add_argument(
        "--repeats",
        type=integer("--repeats", 1, "trials"),
        default=5,
        help="timed loops per row (median)",
    )
    add_interface_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_bench)

    p = add_command(
        group,
        "planner",
        help="GA planner modes against ORCA and straight-to-goal: decision time, closed loop",
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=50,
        help="seeds per planner: 0 .. N-1, or from --first-seed",
    )
    add_first_seed_option(p)
    add_interface_option(p)
    p.add_argument(
        "--jobs", type=integer("--jobs", 1, "jobs"), default=2, help="worker processes of the runs"
    )
    p.add_argument("--scenarios", default="paper,dense", help="scenarios, comma-separated")
    p.add_argument(
        "--planners", default=DEFAULT_PLANNERS, help="planners to compare, comma-separated"
    )
    p.add_argument(
        "--duration",
        type=ranged(
            number("--duration", minimum=0, strict=True, unit="s"),
            "--duration",
            RUN_TABLE,
            "duration",
        ),
        default=None,
        help="time limit per run, s (default: the scenario's timeout)",
    )
    p.add_argument(
        "--reading",
        action="append",
        default=None,
        metavar="READING",
        help="run every table under this reading of the paper's open decisions: a preset "
        "(today, paper-calibrated), a reading file (.toml) or option=value items, "
        "comma-separated; repeat the flag to compare readings on the same seeds "
        "(default: today)",
    )
    p.add_argument(
        "--json",
        default=None,
        metavar="FILE",
        help="also write everything measured (settings, tables, one row per run) to FILE as "
        "JSON (default: none)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_bench)

    p = add_command(
        group,
        "sweep",
        help="one sweep serially, in a process pool and on a Dask LocalCluster",
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument("--sweep", default="table3", help="the named sweep or grid file to time")
    p.add_argument(
        "--seeds",
        dest="sweep_seeds",
        type=integer("--seeds", 1, "seeds"),
        default=None,
        help="use seeds 0 .. N-1 (default: the sweep's seeds)",
    )
    add_deprecated_alias(
        p, "--sweep-seeds", "--seeds", dest="sweep_seeds", type=integer("--sweep-seeds", 1, "seeds")
    )
    add_interface_option(p, default=None)
    p.add_argument(
        "--jobs",
        type=integer("--jobs", 1, "jobs"),
        default=2,
        help="workers of the process pool and of the cluster",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_bench)

    p = add_command(
        group,
        "gym",
        help="the Gymnasium env's steps/s with random actions against CoSimulation and the plant",
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument("--scenario", default="paper", help="packaged scenario name or scenario file")
    p.add_argument(
        "--steps",
        type=integer("--steps", 1, "trials"),
        default=3000,
        help="env steps per timed loop",
    )
    p.add_argument(
        "--repeats",
        type=integer("--repeats", 1, "trials"),
        default=3,
        help="timed loops per row (median)",
    )
    p.add_argument(
        "--seed",
        type=integer("--seed", 0, "first_seed"),
        default=0,
        help="seed of the first episode and of the action space",
    )
    add_interface_option(p)
    p.set_defaults(func=cmd_bench, no_progress=True)
    p = add_command(
        group,
        "frame",
        help="the stack's cost per frame outside the plant and the decision",
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=6,
        help="seeds: 0 .. N-1, or from --first-seed",
    )
    add_first_seed_option(p)
    p.add_argument("--scenario", default="paper", help="packaged scenario name or scenario file")
    p.add_argument("--planner", default="paper", help="planner of the stack (default: paper)")
    p.add_argument(
        "--pid",
        choices=("fixed", "adaptive"),
        default="adaptive",
        help="PID gains (default: adaptive)",
    )
    p.add_argument(
        "--repeats", type=integer("--repeats", 1, "trials"), default=5, help="timed passes (median)"
    )
    add_interface_option(p)
    p.add_argument("--no-progress", action="store_true", help="no line per pass")
    p.set_defaults(func=cmd_bench)

    p = add_command(
        group,
        "safety",
        help="contacts of each planner on a block of seeds, every onset classified, with "
        "95 %% intervals",
    )
    p.add_argument("--plant", default=None, help=plant_help)
    p.add_argument(
        "--planners", default="rollout", help="planners, comma-separated (default: rollout)"
    )
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=20,
        help="seeds per planner: 0 .. N-1, or from --first-seed",
    )
    add_first_seed_option(p)
    p.add_argument("--scenario", default="paper", help="packaged scenario name or scenario file")
    add_interface_option(p)
    p.add_argument(
        "--jobs", type=integer("--jobs", 1, "jobs"), default=2, help="worker processes of the runs"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="JSON-lines file each run's row is appended to as it ends (default: none)",
    )
    p.add_argument(
        "--spawn-check",
        action="store_true",
        help="check every seed with a 'spawn' onset against a dense grid of held commands",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_bench)
    return bench


def cmd_bench(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid bench``: runs the benchmark named by ``args.what``."""
    from gaavoid_cosim.cli.main import checked_interface, plant_path

    progress = not args.no_progress
    if args.what == "stepping":
        from gaavoid_cosim.bench.stepping import bench_stepping

        plant = plant_path(args.plant)
        checked_interface(plant, args.interface)
        bench_stepping(
            plant,
            frames=args.frames,
            repeats=args.repeats,
            interface=args.interface,
            progress=progress,
        )
    elif args.what == "sweep":
        from gaavoid_cosim.experiments.sweep import bench_sweep

        plant = plant_path(args.plant)
        if args.interface is not None:
            checked_interface(plant, args.interface)
        bench_sweep(
            args.sweep,
            seeds=args.sweep_seeds,
            jobs=args.jobs,
            plant=plant,
            progress=progress,
            interface=args.interface,
        )
    elif args.what == "planner":
        _bench_planner(args, plant_path, checked_interface, progress)
    elif args.what == "gym":
        _bench_gym(args, plant_path, checked_interface)
    elif args.what == "frame":
        _bench_frame(args, plant_path, checked_interface, progress)
    elif args.what == "safety":
        _bench_safety(args, plant_path, checked_interface, progress)
    return EXIT_OK


def _bench_safety(args: argparse.Namespace, plant_path, checked_interface, progress: bool) -> None:
    """``gaavoid bench safety``: planners, scenario, plant and output checked before any run."""
    from pathlib import Path

    from gaavoid_cosim.bench.safety import print_safety, safety_runs
    from gaavoid_cosim.cli.main import scenario_of
    from gaavoid_cosim.controllers.registry import check_name

    seeds = first_seed_range(args.first_seed, args.seeds)
    planners = _names(args.planners)
    if not planners:
        raise UserError("--planners: name at least one planner")
    for name in planners:
        try:
            check_name(name)
        except ValueError as exc:
            raise UserError(f"--planners: {exc}") from None
    scenario_of(args.scenario)  # a missing file or an unknown name is refused here
    plant = None if args.plant is None else plant_path(args.plant)
    if plant is not None:
        checked_interface(plant, args.interface)
    out = None if args.out is None else Path(args.out)
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        raise UserError(f"--out: cannot write {out} (a folder, or its folder does not exist)")
    rows = safety_runs(
        planners,
        seeds,
        scenario=args.scenario,
        plant=plant,
        interface=args.interface,
        jobs=args.jobs,
        out=out,
        progress=progress,
    )
    print_safety(rows, scenario=args.scenario, plant=plant, spawn_check=args.spawn_check)


def _bench_planner(args: argparse.Namespace, plant_path, checked_interface, progress: bool) -> None:
    """``gaavoid bench planner``: the seeds, the interface and the readings checked first."""
    import json
    from pathlib import Path

    from gaavoid_cosim.bench.planner import bench_planner
    from gaavoid_cosim.experiments.readings import ReadingError

    seeds = first_seed_range(args.first_seed, args.seeds)
    plant = None if args.plant is None else plant_path(args.plant)
    if plant is not None:
        checked_interface(plant, args.interface)
    out = None if args.json is None else Path(args.json)
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        raise UserError(f"--json: cannot write {out} (a folder, or its folder does not exist)")
    # bench_planner checks every reading (built, and applied to every run's
    # settings) before it builds the default plant or runs anything.
    try:
        report = bench_planner(
            seeds=seeds,
            plant=plant,
            scenarios=_names(args.scenarios),
            planners=_names(args.planners),
            workers=args.jobs,
            duration=args.duration,
            reading=args.reading,
            interface=args.interface,
            progress=progress,
        )
    except ReadingError as exc:
        raise UserError(f"--reading: {exc}") from None
    if out is not None:
        out.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
        print(f"measurements in {out}")


def _bench_gym(args: argparse.Namespace, plant_path, checked_interface) -> None:
    """``gaavoid bench gym``: the plant, the interface and the scenario checked first."""
    from gaavoid_cosim.cli.main import scenario_of

    scenario_of(args.scenario)  # a missing file or an unknown name is refused here
    plant = plant_path(args.plant)
    checked_interface(plant, args.interface)
    try:
        from gaavoid_cosim.bench.gym import bench_gym

        bench_gym(
            plant=plant,
            scenario=args.scenario,
            steps=args.steps,
            repeats=args.repeats,
            seed=args.seed,
            interface=args.interface,
        )
    except ImportError as exc:
        raise UserError(f"bench gym: {exc}") from None


def _bench_frame(args: argparse.Namespace, plant_path, checked_interface, progress: bool) -> None:
    """``gaavoid bench frame``: the seeds, the interface and the planner checked first."""
    from gaavoid_cosim.bench.frame import bench_frame
    from gaavoid_cosim.controllers.registry import check_name

    seeds = first_seed_range(args.first_seed, args.seeds)
    try:
        check_name(args.planner)
    except ValueError as exc:
        raise UserError(f"--planner: {exc}") from None
    plant = plant_path(args.plant)
    kind = checked_interface(plant, args.interface)
    bench_frame(
        plant=plant,
        seeds=len(seeds),
        first_seed=seeds.start,
        scenario=args.scenario,
        planner=args.planner,
        pid=args.pid,
        interface=kind,
        repeats=args.repeats,
        progress=progress,
    )
