"""Run one scenario with the paper's stack and print its metrics.

The paper's experiment in three lines: a run configuration (scenario, seed, controller
settings), :func:`gaavoid_cosim.run`, and :meth:`RunResult.metrics`::

    python examples/run_scenario.py                     # the paper scenario, seed 1, up to 60 s
    python examples/run_scenario.py --scenario dense --seed 4 --save runs/example

With ``--save DIR`` the run's files (per-frame log CSV, metrics JSON, trajectory and
speed-tracking plots) are written as ``gaavoid run`` writes them.
"""

from __future__ import annotations

import argparse

import gaavoid_cosim as gc

#: Units of the metrics (RunMetrics documents each one); the others are counts or ratios.
UNITS = {
    "travel_time": "s",
    "min_clearance": "m",
    "path_length": "m",
    "mean_abs_error": "m/s",
    "rmse": "m/s",
    "iae": "m",
    "kp": "N.m.s/m",
    "ki": "N.m/m",
    "kd": "N.m.s2/m",
    "planner_time": "ms",
}


def unit_of(name: str) -> str:
    """The unit of metric ``name`` ("" for counts, flags and ratios)."""
    for prefix, unit in UNITS.items():
        if name == prefix or name.startswith(prefix + "_"):
            return unit
    return ""


def main(argv: list[str] | None = None) -> int:
    """Run the scenario named on the command line; print every metric, one per line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper", help="name or TOML file (default: paper)")
    parser.add_argument("--seed", type=int, default=1, help="obstacles and planner (default: 1)")
    parser.add_argument("--duration", type=float, help="time limit, s (default: the timeout)")
    parser.add_argument("--plant", help="FMU file (default: the reference plant)")
    parser.add_argument("--save", metavar="DIR", help="also write the run's files into DIR")
    args = parser.parse_args(argv)

    config = gc.RunConfig(
        scenario=args.scenario, seed=args.seed, duration=args.duration, plant=args.plant
    )
    result = gc.run(config)
    metrics = result.metrics()

    print(f"scenario {result.scenario.name}, seed {result.seed}: {len(result.log)} frames")
    for name, value in metrics.to_dict().items():  # undefined values (NaN) are None here
        shown = "n/a" if value is None else f"{value:.4g}" if isinstance(value, float) else value
        print(f"{name:>22}: {shown} {unit_of(name)}".rstrip())
    if args.save:
        for kind, path in result.save(args.save).items():
            print(f"wrote {kind}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
