"""The paper's Tables 3 and 5 and its three claims, re-measured: sweeps + report.

Runs the named sweeps ``table3``, ``table5`` and ``alpha`` (resuming whatever is already
in the results directory) and writes ``report.html`` (figures embedded), ``report.md`` and
``figures/*.png`` with :func:`gaavoid_cosim.reports.paper.build_paper_report`.

    python analysis/paper_tables.py --jobs 2              # the full grids, ~470 runs
    python analysis/paper_tables.py --seeds 1 --duration 3  # a quick look

The same is ``gaavoid sweep table3 && gaavoid sweep table5 && gaavoid sweep alpha &&
gaavoid report paper`` on the command line.
"""

from __future__ import annotations

import argparse
import sys
import webbrowser
from collections.abc import Sequence
from pathlib import Path

from gaavoid_cosim.experiments.sweep import load_sweep, run_sweep
from gaavoid_cosim.reports.paper import PaperReport, build_paper_report

SWEEPS = ("table3", "table5", "alpha")


def main(
    out_dir: str | Path = "analysis/reports/paper",
    seeds: int | None = None,
    jobs: int = 2,
    *,
    results_dir: str | Path | None = None,
    duration: float | None = None,
    dask: bool = False,
    plant: str | Path | None = None,
    overwrite: bool = False,
    progress: bool = False,
    show_plot: bool = False,
) -> PaperReport:
    """Run the three paper sweeps and write the report.

    Parameters
    ----------
    out_dir : path
        Report directory.
    seeds : int, optional
        Seeds per cell (``0 .. seeds-1``); default the named sweeps' own (5, 20, 20).
    jobs : int
        Worker processes (1: serial); with ``dask`` the LocalCluster's workers.
    results_dir : path, optional
        Where the sweep results go, one directory per sweep; default ``out_dir/sweeps``.
        Results already there are resumed (they must be of the same grids).
    duration : float, optional
        Simulated time limit per run, s; default the scenario's timeout (60 s).
    dask : bool
        Run on a Dask LocalCluster instead of a process pool.
    plant : path, optional
        FMU; default the reference plant.
    overwrite : bool
        Discard earlier results instead of resuming them.
    progress : bool
        Progress bars on stderr.
    show_plot : bool
        Open the HTML report in a web browser.

    Returns
    -------
    PaperReport
        Paths of the files written and the verdicts.
    """
    out = Path(out_dir)
    root = Path(results_dir) if results_dir is not None else out / "sweeps"
    results = {}
    for name in SWEEPS:
        spec = load_sweep(name, seeds=seeds, duration=duration)
        target = root / name
        results[name] = run_sweep(
            spec,
            target,
            jobs=jobs,
            dask=dask,
            resume=target.exists() and not overwrite,
            overwrite=overwrite,
            plant=plant,
            progress=progress,
        )
    report = build_paper_report(root, out, **results)
    if show_plot:
        webbrowser.open(report.html.resolve().as_uri())
    return report


def _cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="analysis/reports/paper", help="report directory")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per cell")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument("--results", default=None, help="sweep results directory")
    parser.add_argument("--duration", type=float, default=None, help="time limit per run, s")
    parser.add_argument("--dask", action="store_true", help="use a Dask LocalCluster")
    parser.add_argument("--plant", default=None, help="FMU (default: the reference plant)")
    parser.add_argument("--overwrite", action="store_true", help="discard earlier results")
    parser.add_argument("--show", action="store_true", help="open the report in a browser")
    args = parser.parse_args(argv)
    try:
        report = main(
            args.out,
            args.seeds,
            args.jobs,
            results_dir=args.results,
            duration=args.duration,
            dask=args.dask,
            plant=args.plant,
            overwrite=args.overwrite,
            progress=True,
            show_plot=args.show,
        )
    except (ValueError, OSError) as exc:
        print(f"paper_tables: error: {exc}", file=sys.stderr)
        return 1
    for verdict in report.verdicts:
        print(verdict.line())
    print(f"report {report.html}")
    return 0


if __name__ == "__main__":
    sys.exit(_cli())
