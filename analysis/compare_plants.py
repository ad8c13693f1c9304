"""The same seeds on every plant: success, travel time, collisions, control error.

Builds the plants of the catalogue (reference, bicycle, tyre, cs2_robot,
cs3_rover, rate_car; :mod:`gaavoid_cosim.reports.plants`), runs the paper's
controllers on each with the paper's and the rollout planner side by side and
writes ``report.md``, ``report.html`` (figures embedded), ``runs.csv`` and
``figures/*.png``.

    python analysis/compare_plants.py                          # seeds 0-4, full runs
    python analysis/compare_plants.py --seeds 1 --duration 3   # a quick look (seed 0)

The same is ``gaavoid report plants`` on the command line.
"""

from __future__ import annotations

import argparse
import sys
import webbrowser
from collections.abc import Sequence
from pathlib import Path

from gaavoid_cosim.reports.plants import (
    DEFAULT_OUT,
    PLANT_NAMES,
    PlantsReport,
    PlantsReportConfig,
    run_plants_report,
)


def main(
    out_dir: str | Path = DEFAULT_OUT,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    *,
    plants: Sequence[str] = PLANT_NAMES,
    planners: Sequence[str] = ("paper", "rollout"),
    duration: float | None = None,
    workers: int = 1,
    work_dir: str | Path | None = None,
    progress: bool = False,
    show_plot: bool = False,
) -> PlantsReport:
    """Run the comparison and write the report.

    Parameters
    ----------
    out_dir : path
        Report directory.
    seeds : sequence of int
        Seeds run on every plant.
    plants : sequence of str
        Plant names.
    planners : sequence of str
        Planners run on every plant.
    duration : float, optional
        Simulated time limit per run, s; default the scenario's timeout.
    workers : int
        Worker processes.
    work_dir : path, optional
        Where the FMUs are built; default ``out_dir / "fmus"``.
    progress : bool
        Print a line per run.
    show_plot : bool
        Open the HTML report in a web browser.

    Returns
    -------
    PlantsReport
    """
    config = PlantsReportConfig(
        seeds=tuple(seeds),
        plants=tuple(plants),
        planners=tuple(planners),
        duration=duration,
        workers=workers,
        out_dir=Path(out_dir),
        work_dir=Path(work_dir) if work_dir is not None else None,
    )
    report = run_plants_report(config, progress=progress)
    if show_plot:
        webbrowser.open(report.html.resolve().as_uri())
    return report


def _cli(argv: Sequence[str] | None = None) -> int:
    # The flags of ``gaavoid report plants``: --seeds N --first-seed F, comma-separated lists.
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="report directory")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per plant: F .. F+N-1")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed F")
    parser.add_argument(
        "--plants", default=",".join(PLANT_NAMES), help="plants to compare, comma-separated"
    )
    parser.add_argument("--duration", type=float, default=None, help="time limit per run, s")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--show", action="store_true", help="open the report in a browser")
    args = parser.parse_args(argv)
    plants = [p for p in args.plants.split(",") if p]
    unknown = [p for p in plants if p not in PLANT_NAMES]
    if unknown or args.seeds < 1 or args.first_seed < 0:
        parser.error(f"--plants among {', '.join(PLANT_NAMES)}; --seeds >= 1; --first-seed >= 0")
    report = main(
        args.out,
        range(args.first_seed, args.first_seed + args.seeds),
        plants=plants,
        duration=args.duration,
        workers=args.jobs,
        progress=True,
        show_plot=args.show,
    )
    print(f"report {report.html}")
    return 0


if __name__ == "__main__":
    sys.exit(_cli())
