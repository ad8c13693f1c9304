"""The ``gaavoid`` command line.

Every user-facing fault (a bad FMU, a broken scenario, weights that do not sum
to 1, …) is printed as one line ``gaavoid: error: …`` with exit code 1; a
usage error exits with 2 (argparse).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UserError(Exception):
    """A fault the user can fix; printed without a traceback."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from gaavoid_cosim.fmi.plant import PlantError
    from gaavoid_cosim.world import ScenarioError
    from plant_models.export import FmuBuildError

    return (UserError, PlantError, ScenarioError, FmuBuildError, ValueError, OSError)


def _weights(text: str) -> tuple[float, float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"weights must be three numbers A,B,C, got {text!r}"
        ) from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"weights must be three numbers A,B,C, got {text!r}")
    return values  # the sum is checked by the planner config, with its own message


def _plant_path(arg: str | None) -> Path:
    from gaavoid_cosim.experiments.runner import default_plant_path

    if arg is None:
        return default_plant_path()
    path = Path(arg)
    if not path.exists():
        raise UserError(f"plant FMU {path} does not exist")
    return path


# ------------------------------------------------------------------ build-fmu


def cmd_build_fmu(args: argparse.Namespace) -> int:
    from plant_models.export import build_fmu

    path = build_fmu(args.plant, out_dir=args.out, force=args.force)
    print(path)
    return EXIT_OK


# ------------------------------------------------------------------- simulate


def cmd_simulate(args: argparse.Namespace) -> int:
    from gaavoid_cosim.controllers.openloop import OpenLoopConfig, OpenLoopController
    from gaavoid_cosim.experiments.cosim import simulate
    from gaavoid_cosim.experiments.runner import resolve_scenario
    from gaavoid_cosim.fmi.plant import Plant

    config = OpenLoopConfig(
        torque=args.torque,
        brake=args.brake,
        delta_cmd=args.delta,
        brake_after=math.inf if args.brake_after is None else args.brake_after,
    )
    scenario = resolve_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with Plant(_plant_path(args.plant), mapping=args.map) as plant:
        result = simulate(
            plant,
            OpenLoopController(config),
            scenario,
            seed=args.seed,
            duration=args.duration,
            stop_at_goal=False,
        )
    csv_path = result.log.write_csv(out / "log.csv")
    log = result.log
    print(f"plant      {result.plant.path} (FMI {result.plant.fmi_version} {result.plant.kind})")
    print(f"frames     {len(log)}  ({log['t'][-1] if len(log) else 0:.3f} s simulated)")
    if len(log):
        print(
            f"final      x = {log['x'][-1]:.3f} m, y = {log['y'][-1]:.3f} m, "
            f"v = {log['v'][-1]:.3f} m/s"
        )
    print(f"wall time  {result.wall_time:.3f} s")
    print(f"log        {csv_path}")
    if result.error:
        print(f"gaavoid: error: {result.error}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


# ------------------------------------------------------------------------ run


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
        ("travel time", fmt(m.get("travel_time"), "s", 2)),
        ("collision onsets", fmt(m.get("collisions"))),
        ("min clearance", fmt(m.get("min_clearance"), "m")),
        ("path length", fmt(m.get("path_length"), "m", 2)),
        ("control error (paper Eq. 10)", fmt(m.get("control_error_paper"), "", 4)),
        ("mean |e|", fmt(m.get("mean_abs_error"), "m/s", 4)),
        ("RMSE", fmt(m.get("rmse"), "m/s", 4)),
        ("IAE", fmt(m.get("iae"), "m", 4)),
        ("final gains Kp/Ki/Kd", m.get("_gains", "n/a")),
        ("planner time mean / p99", m.get("_planner", "n/a")),
        ("fallback frames", fmt(m.get("fallback_fraction"), "", 4)),
    ]


def _print_table(columns: list[list[tuple[str, str]]]) -> None:
    labels = [label for label, _ in columns[0]]
    width = max(len(s) for s in labels)
    widths = [max(len(v) for _, v in col) for col in columns]
    for i, label in enumerate(labels):
        cells = "  ".join(col[i][1].rjust(w) for col, w in zip(columns, widths, strict=True))
        print(f"{label.ljust(width)}  {cells}")


def _decorate(metrics: dict) -> dict:
    m = dict(metrics)
    gains = [m.get(f"{g}_final") for g in ("kp", "ki", "kd")]
    if all(isinstance(g, float) for g in gains):
        m["_gains"] = "/".join(f"{g:.3g}" for g in gains)
    mean, p99 = m.get("planner_time_mean_ms"), m.get("planner_time_p99_ms")
    if isinstance(mean, float) and isinstance(p99, float):
        m["_planner"] = f"{mean:.2f} / {p99:.2f} ms"
    return m


def cmd_run(args: argparse.Namespace) -> int:
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.result import save_runs
    from gaavoid_cosim.experiments.runner import run

    modes = ["fixed", "adaptive"] if args.pid == "both" else [args.pid]
    plant = _plant_path(args.plant)
    base = RunConfig(
        scenario=args.scenario,
        seed=args.seed,
        period=args.period,
        weights=args.weights,
        pid=modes[0],
        planner=args.planner,
        plant=plant,
        plant_map=args.map,
        duration=args.duration,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for mode in modes:
        result = run(replace(base, pid=mode))
        results[result.tag] = result
    save_runs(results, out, animate=args.animate)
    columns, failed = [], False
    for result in results.values():
        label = result.tag.replace("_pid", " PID")
        columns.append(_summary_rows(label, _decorate(result.describe())))
        if result.error:
            print(f"gaavoid: error: {result.error}", file=sys.stderr)
            failed = True
    _print_table(columns)
    print(f"outputs in {out}/")
    return EXIT_FAILED if failed else EXIT_OK


# ---------------------------------------------------------------------- bench


def cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "stepping":
        from gaavoid_cosim.bench.stepping import bench_stepping

        bench_stepping(_plant_path(args.plant), frames=args.frames, repeats=args.repeats)
    elif args.what == "sweep":
        from gaavoid_cosim.experiments.sweep import bench_sweep

        bench_sweep(
            args.sweep, seeds=args.sweep_seeds, jobs=args.jobs, plant=_plant_path(args.plant)
        )
    else:
        from gaavoid_cosim.bench.stepping import bench_planner

        bench_planner(
            seeds=args.seeds,
            plant=_plant_path(args.plant),
            scenarios=args.scenarios.split(","),
            planners=args.planners.split(","),
            workers=args.jobs,
            duration=args.duration,
        )
    return EXIT_OK


# ----------------------------------------------------------------------- main


#: Sub-commands whose modules are heavy to import (python-control, Dask, the
#: report builders): imported only when the command line asks for them.
_LAZY_COMMANDS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "check-fmu": (
        "check an FMU against the plant contract (read it, then probe it)",
        [("gaavoid_cosim.fmi.check", "add_check_fmu_command")],
    ),
    "sweep": (
        "run a grid of runs into one resumable results table",
        [("gaavoid_cosim.experiments.sweep", "add_sweep_command")],
    ),
    "report": (
        "generate an HTML + Markdown report (paper, control, plants)",
        [
            ("gaavoid_cosim.reports.paper", "add_report_paper_command"),
            ("gaavoid_cosim.reports.control", "add_report_control_command"),
            ("gaavoid_cosim.reports.plants", "add_report_plants_command"),
        ],
    ),
}


def _add_lazy_commands(sub, argv: Sequence[str] | None) -> None:
    """Register the heavy sub-commands; only the one named on the line is imported."""
    import importlib

    first = next((a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")), "")
    for name, (summary, adders) in _LAZY_COMMANDS.items():
        if name != first:
            sub.add_parser(name, help=summary)
            continue
        functions = [getattr(importlib.import_module(m), f) for m, f in adders]
        if name == "report":
            report = sub.add_parser(name, help=summary)
            group = report.add_subparsers(dest="report", required=True)
            for add in functions:
                add(group)
        else:
            functions[0](sub)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaavoid",
        description="Co-simulation of a 4-wheeled robot avoiding moving obstacles.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build-fmu", help="export a CasADi plant to a repaired FMU")
    p.add_argument("--plant", default="reference", help="plant name (default: reference)")
    p.add_argument("--out", default=None, help="output directory (default: fmu/)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=cmd_build_fmu)

    p = sub.add_parser("simulate", help="open-loop run: constant torque and steering")
    p.add_argument("--plant", default=None, help="FMU file (default: the reference plant)")
    p.add_argument("--map", default=None, help="mapping file for --plant (fmu/README.md)")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=20.0, help="simulated time, s")
    p.add_argument("--torque", type=float, default=0.5, help="drive torque per wheel, N.m")
    p.add_argument("--delta", type=float, default=math.pi / 2, help="steering command, rad")
    p.add_argument("--brake", type=float, default=0.0, help="brake torque per wheel, N.m")
    p.add_argument("--brake-after", type=float, default=None, help="time to start braking, s")
    p.add_argument("--out", default="runs/simulate")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("run", help="the paper's controllers on a scenario")
    p.add_argument("--scenario", default="paper", help="scenario name or TOML file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--period", type=int, default=10, help="reference filter period M, frames")
    p.add_argument(
        "--weights", type=_weights, default=(0.3, 0.7, 0.0), help="alpha,beta,gamma (sum 1)"
    )
    p.add_argument("--pid", choices=["fixed", "adaptive", "both"], default="both")
    p.add_argument(
        "--planner", default="paper", help="paper (the paper's GA), rollout, orca or straight"
    )
    p.add_argument("--plant", default=None, help="FMU file (default: the reference plant)")
    p.add_argument("--map", default=None, help="mapping file for --plant (fmu/README.md)")
    p.add_argument("--duration", type=float, default=None, help="time limit, s")
    p.add_argument("--out", default="runs/paper")
    p.add_argument("--animate", action="store_true", help="also write a GIF of the run")
    p.set_defaults(func=cmd_run)

    _add_lazy_commands(sub, argv)

    p = sub.add_parser("bench", help="benchmarks printed as ratios from one run")
    p.add_argument("what", choices=["stepping", "planner", "sweep"])
    p.add_argument("--plant", default=None)
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--seeds", type=int, default=50, help="planner: seeds per policy")
    p.add_argument("--sweep", default="table3", help="sweep: the sweep to time")
    p.add_argument("--sweep-seeds", type=int, default=None, help="sweep: seeds override")
    p.add_argument("--jobs", type=int, default=2, help="planner, sweep: worker processes")
    p.add_argument("--scenarios", default="paper,dense", help="planner: scenarios, comma-separated")
    p.add_argument(
        "--planners", default="paper,rollout,orca,straight", help="planner: planners to compare"
    )
    p.add_argument("--duration", type=float, default=None, help="planner: time limit per run, s")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gaavoid`` console script; returns the exit code."""
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except _user_errors() as exc:
        print(f"gaavoid: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("gaavoid: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
