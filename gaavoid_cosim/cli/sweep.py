"""``gaavoid sweep NAME|FILE.toml``: a grid of runs into one resumable results table."""

from __future__ import annotations

import argparse
import os
import sys
import time

from gaavoid_cosim.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    RUN_TABLE,
    UserError,
    add_command,
    add_first_seed_option,
    add_interface_option,
    add_limit_options,
    first_seed_range,
    integer,
    limits_from,
    number,
    ranged,
)
from gaavoid_cosim.cli.main import READING_HELP

__all__ = ["add_sweep_command", "cmd_sweep"]


def add_sweep_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``gaavoid sweep`` on an argparse sub-parser group."""
    from gaavoid_cosim.experiments.sweep import list_sweeps

    names = ", ".join(list_sweeps())
    p = add_command(
        subparsers,
        "sweep",
        help="run a grid of runs into one resumable results table",
        description=(
            f"Run a named sweep ({names}) or a grid file; one row per finished run is "
            "appended to OUT/results.csv (grid files: docs/sweeps.md)."
        ),
    )
    p.add_argument("sweep", nargs="?", help=f"a named sweep ({names}) or a grid file FILE.toml")
    p.add_argument("--list", action="store_true", help="list the named sweeps and exit")
    p.add_argument(
        "--jobs",
        type=integer("--jobs", 1, "jobs"),
        default=os.cpu_count() or 1,
        help="worker processes; 1 runs in this process (default: the number of cores, "
        "os.cpu_count())",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--dask", action="store_true", help="run on a new Dask LocalCluster of --jobs workers"
    )
    where.add_argument(
        "--dask-scheduler",
        metavar="tcp://HOST:PORT",
        help="join a running Dask cluster (default: none, a local process pool)",
    )
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=None,
        help="use seeds 0 .. N-1 (default: the grid's seeds)",
    )
    add_first_seed_option(p, default="the grid's own seeds")
    p.add_argument(
        "--duration",
        type=ranged(
            number("--duration", minimum=0, strict=True, unit="s"),
            "--duration",
            RUN_TABLE,
            "duration",
        ),
        default=None,
        help="simulated time limit per run, s (default: the scenario's timeout)",
    )
    p.add_argument("--plant", default=None, help="FMU file (default: the reference plant)")
    add_interface_option(p, default=None)
    p.add_argument("--reading", default=None, help=READING_HELP + "; replaces the grid's")
    p.add_argument(
        "--map",
        default=None,
        help="mapping file (TOML) for that plant, recorded in sweep.json "
        "(default: <stem>.map.toml beside the FMU, if any)",
    )
    p.add_argument("--out", default=None, help="results directory (default: runs/sweeps/NAME)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue, skipping finished runs")
    again.add_argument("--overwrite", action="store_true", help="discard earlier results")
    p.add_argument("--retry-failed", action="store_true", help="with --resume: rerun failures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-logs",
        action="store_true",
        help="do not keep each run's log (OUT/log-INDEX.npz, compressed; kept by default so "
        "that --rescore can score the runs again)",
    )
    p.add_argument(
        "--rescore",
        metavar="DIR",
        default=None,
        help="run nothing: compute the metric columns of the sweep in DIR again from its kept "
        "logs, under the metric options of --reading (control_error, control_error_reference, "
        "control_error_brake; default: each run's own reading), into --out (default: "
        "DIR-rescored)",
    )
    add_limit_options(p)
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid sweep``; prints a summary, returns 0 (1 if any run failed)."""
    from gaavoid_cosim.core.interrupt import Interrupted
    from gaavoid_cosim.experiments.sweep import DEFAULT_OUT_ROOT, list_sweeps, load_sweep

    if args.rescore is not None:
        return _rescore(args)
    if args.list or not args.sweep:
        names = list_sweeps()
        width = max(len(n) for n in names)
        for name in names:
            spec = load_sweep(name)
            print(f"{name:{width}s} {len(spec):4d} runs  {spec.description}")
        return EXIT_OK
    if args.retry_failed and not args.resume:
        raise UserError("--retry-failed needs --resume")
    spec = load_sweep(args.sweep, seeds=args.seeds, duration=args.duration)
    if args.first_seed is not None:
        count = len(spec.axes.get("seed", (0,)))  # --seeds, or the grid's own count
        block = first_seed_range(args.first_seed, count)
        spec = spec.with_first_seed(block.start, len(block))
    if args.interface is not None:
        spec = spec.replaced(interface=args.interface)
    if args.reading is not None:
        spec = spec.replaced(reading=args.reading)
        spec.validate()  # RunConfig checks the reading
    limits = limits_from(args)
    t0 = time.perf_counter()
    try:
        summary = _execute(args, spec, limits)
    except Interrupted as exc:
        where = args.out if args.out is not None else DEFAULT_OUT_ROOT / spec.name
        print(
            f"gaavoid: {exc}; the rows of the runs that ended are in {where}/results.csv "
            "(its manifest says interrupted): continue with --resume",
            file=sys.stderr,
        )
        return exc.exit_code
    wall = time.perf_counter() - t0
    print(
        f"sweep {spec.name}: {summary.recorded}/{len(spec)} runs recorded, {summary.failed} "
        f"failed ({summary.ran} run now), {wall:.1f} s wall"
    )
    if summary.outcomes:
        finished = sum(summary.outcomes.values())
        ends = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(summary.outcomes.items()))
        print(
            f"of the {finished} runs finished now: {ends}; "
            f"{summary.wall_contact_runs} with a wall contact"
        )
    ran = spec.seed_block()
    last = ran["first_seed"] + ran["count"] - 1
    shown = f"seeds {ran['first_seed']}-{last}" if ran["contiguous"] else "seeds (a list)"
    print(f"{shown}, interface {', '.join(spec.interfaces())}")
    print(f"results {summary.path}")
    return EXIT_FAILED if summary.failed else EXIT_OK


def _rescore(args: argparse.Namespace) -> int:
    """``gaavoid sweep --rescore DIR``: the metric columns again from the kept logs."""
    from gaavoid_cosim.experiments.rescore import rescore

    if args.sweep or args.list:
        raise UserError(
            f"--rescore {args.rescore} scores a stored sweep and runs nothing: give it "
            f"without a sweep name or --list (got {args.sweep or '--list'!r})"
        )
    results = rescore(args.rescore, args.reading, args.out, overwrite=args.overwrite)
    scored = "each run's own reading" if args.reading is None else f"--reading {args.reading}"
    assert results.path is not None
    print(
        f"sweep {results.spec.name}: {len(results)} runs of {args.rescore} scored again from "
        f"their logs under {scored}"
    )
    print(f"results {results.path}")
    return EXIT_OK


def _execute(args: argparse.Namespace, spec, limits):
    """:func:`~gaavoid_cosim.experiments.sweep.execute_sweep` with the command line's options."""
    from gaavoid_cosim.experiments.sweep import execute_sweep

    return execute_sweep(
        spec,
        args.out,
        jobs=args.jobs,
        dask=args.dask,
        dask_scheduler=args.dask_scheduler,
        resume=args.resume,
        overwrite=args.overwrite,
        retry_failed=args.retry_failed,
        plant=args.plant,
        plant_map=args.map,
        limits=limits,
        progress=not args.no_progress,
        keep_logs=not args.no_logs,
    )
