"""Fixed versus adaptive PID gains on the 30 Hz speed loop: the control report.

Linearises the plant, validates the discrete loop model against a co-simulated
step, analyses the Table-4 gains (margins, Ms, Mt, disk margin, bandwidth, step
metrics), co-simulates the paper's stack with fixed and with self-tuning gains,
analyses the adaptive gains along each run (frozen-gain envelope, nonlinear
``control.nlsys`` replay), sweeps the adaptation rates and the period M, then
takes the loop beyond the nominal linear case (saturation: validity of the linear
metrics, circle criterion, describing function, large co-simulated steps; robust
margins over an uncertainty box; the projected normalised-gradient law on a
certified gain box against fixed gains and the MIT rule; Eq. 10-11 as printed),
and writes ``report.html`` (self-contained), ``report.md``, ``figures/`` and
``numbers.json`` with :mod:`gaavoid_cosim.reports.control`.

    python analysis/fixed_vs_adaptive.py                      # ~2 min, 10 seeds
    python analysis/fixed_vs_adaptive.py --seeds 2 --duration 4 --sweep-seeds 1

The same is ``gaavoid report control`` on the command line.
"""

from __future__ import annotations

import argparse
import sys
import webbrowser
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from gaavoid_cosim.reports.control import (
    ControlAnalysis,
    ControlReportConfig,
    analyse_control,
    command_line,
    write_control_report,
)
from gaavoid_cosim.studies.control_robust import RobustReportConfig

_DEFAULT = ControlReportConfig()


def main(
    out_dir: str | Path = "analysis/reports/control",
    seeds: int | Sequence[int] = 10,
    duration: float | None = None,
    *,
    sweep_seeds: int | Sequence[int] = 3,
    rate_scales: Sequence[float] = _DEFAULT.rate_scales,
    periods: Sequence[int] = _DEFAULT.sweep_periods,
    period: int = _DEFAULT.period,
    plant: str | Path | None = None,
    n_freq: int = _DEFAULT.n_freq,
    robust: RobustReportConfig | None = None,
    progress: bool = False,
    show_plot: bool = False,
) -> ControlAnalysis:
    """Analyse fixed versus adaptive gains and write the report.

    Parameters
    ----------
    out_dir : path
        Report directory.
    seeds : int or sequence of int
        Seeds of the fixed-vs-adaptive runs (an int ``n`` means ``0 .. n-1``).
    duration : float, optional
        Simulated time limit per run, s; default the scenario's timeout.
    sweep_seeds : int or sequence of int
        Seeds per sweep cell (an int ``n`` means ``0 .. n-1``).
    rate_scales : sequence of float
        Adaptation-rate factors of the sweep (0 = fixed gains).
    periods : sequence of int
        Periods M of the sweep, frames.
    period : int
        M of the main comparison, frames.
    plant : path, optional
        FMU; default the reference plant.
    n_freq : int
        Frequency-grid size.
    robust : RobustReportConfig, optional
        Settings of the saturation, robust-margin and three-law sections;
        default :class:`RobustReportConfig`'s.
    progress : bool
        Print the stages to stderr.
    show_plot : bool
        Open the HTML report in a browser when done.

    Returns
    -------
    ControlAnalysis
        The numbers (``.verdict``, ``.margins``, ...); the files are in ``out_dir``.
    """
    config = ControlReportConfig(
        seeds=tuple(range(seeds)) if isinstance(seeds, int) else tuple(seeds),
        duration=duration,
        period=period,
        plant=None if plant is None else str(plant),
        rate_scales=tuple(rate_scales),
        sweep_periods=tuple(periods),
        sweep_seeds=tuple(range(sweep_seeds))
        if isinstance(sweep_seeds, int)
        else tuple(sweep_seeds),
        n_freq=n_freq,
        robust=robust if robust is not None else RobustReportConfig(),
    )
    analysis = analyse_control(config, progress=progress)
    analysis = replace(analysis, command=command_line(config, out_dir))
    paths = write_control_report(analysis, out_dir)
    if show_plot:
        webbrowser.open(paths["html"].resolve().as_uri())
    return analysis


def _cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="analysis/reports/control")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--sweep-seeds", type=int, default=3)
    parser.add_argument("--plant", default=None)
    parser.add_argument("--show", action="store_true", help="open the report in a browser")
    args = parser.parse_args(argv)
    analysis = main(
        args.out,
        args.seeds,
        args.duration,
        sweep_seeds=args.sweep_seeds,
        plant=args.plant,
        progress=True,
        show_plot=args.show,
    )
    print(analysis.verdict.get("summary", "no verdict"))
    print(f"report in {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(_cli())
