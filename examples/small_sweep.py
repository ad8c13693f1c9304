"""A small sweep: a grid of runs on two worker processes, one results table.

:func:`gaavoid_cosim.sweep` takes a grid as a dict shaped like a sweep TOML file (schema in
``docs/sweeps.md``): ``base`` holds the :class:`gaavoid_cosim.RunConfig` fields that stay fixed,
``grid`` the axes, whose Cartesian product is the list of runs.  Here: fixed vs self-tuning PID
on two seeds, 4 runs.  It returns the table that it also writes to ``OUT/results.csv``.

With ``jobs`` above 1 the runs go to a process pool whose workers import this script again, so
the call must sit under ``if __name__ == "__main__":``; without that guard ``gc.sweep`` refuses
to start and says what to write.  Planners registered with ``gc.register_planner`` belong at the
top level of the script, outside the guard, so that every worker registers them too::

    python examples/small_sweep.py --duration 10 --out runs/sweeps/example
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import gaavoid_cosim as gc


def grid(duration: float | None, plant: str | None) -> dict:
    """The sweep: PID fixed and adaptive x seeds 0 and 1 on the paper scenario."""
    base: dict = {"scenario": "paper", "period": 10}
    if duration is not None:
        base["duration"] = duration  # s
    if plant is not None:
        base["plant"] = plant
    return {
        "sweep": {"name": "example", "description": "fixed vs adaptive PID, two seeds"},
        "base": base,
        "grid": {"pid": ["fixed", "adaptive"], "seed": [0, 1]},
    }


def cell(value: object) -> str:
    """A table cell: floats to 3 decimals, undefined values as n/a."""
    if value is None:
        return "n/a"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def main(argv: list[str] | None = None) -> int:
    """Run the grid with two workers; print one row per run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, help="time limit per run, s (default: timeout)")
    parser.add_argument("--plant", help="FMU file (default: the reference plant)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument("--out", help="results folder (default: a temporary one)")
    parser.add_argument("--overwrite", action="store_true", help="replace results in --out")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "example"
        table = gc.sweep(
            grid(args.duration, args.plant), jobs=args.jobs, out=out, overwrite=args.overwrite
        )
        where = table.path if args.out else "a temporary folder, removed at exit"
        print(f"{len(table)} runs -> {where}")
        print(
            f"{'pid':>9} {'seed':>4} {'status':>6} {'success':>7} {'collisions':>10} "
            f"{'min clearance [m]':>17} {'mean |speed error| [m/s]':>24}"
        )
        for row in table.rows:  # a failed run has no metrics: its cells are None
            print(
                f"{row['pid']:>9} {row['seed']:>4} {row['status']:>6} {cell(row['success']):>7} "
                f"{cell(row['collisions']):>10} {cell(row['min_clearance']):>17} "
                f"{cell(row['mean_abs_error']):>24}"
            )
        for row in table.failed():
            print(f"run {row['index']} failed: {row['error']}")
    return 0 if not table.failed() else 1


if __name__ == "__main__":
    raise SystemExit(main())
