"""``gaavoid report paper|control|plants|fidelity``: HTML + Markdown reports.

The report modules are imported only when ``report`` is on the command line:
the control report loads python-control.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

from gaavoid_cosim.cli.common import (
    EXIT_OK,
    RUN_TABLE,
    UserError,
    add_command,
    add_deprecated_alias,
    add_first_seed_option,
    choice,
    first_seed_range,
    float_list,
    int_list,
    integer,
    name_list,
    number,
    ranged,
)

__all__ = [
    "add_report_command",
    "add_report_control_command",
    "add_report_paper_command",
    "add_report_plants_command",
    "cmd_report_control",
    "cmd_report_paper",
    "cmd_report_plants",
]


def add_report_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``gaavoid report`` and its four reports."""
    report = add_command(
        subparsers,
        "report",
        help="generate an HTML + Markdown report (paper, control, plants, fidelity)",
    )
    group = report.add_subparsers(
        dest="report", required=True, metavar="{paper,control,plants,fidelity}"
    )
    add_report_paper_command(group)
    add_report_control_command(group)
    add_report_plants_command(group)
    from gaavoid_cosim.cli.fidelity import add_report_fidelity_command

    add_report_fidelity_command(group)
    return report


# ------------------------------------------------------------------ paper


def add_report_paper_command(
    report_subparsers: argparse._SubParsersAction,
) -> argparse.ArgumentParser:
    """Register ``gaavoid report paper`` on the ``report`` sub-command group."""
    from gaavoid_cosim.reports.paper import DEFAULT_OUT, DEFAULT_RESULTS

    p = add_command(
        report_subparsers,
        "paper",
        help="Tables 3 and 5 and the paper's claims from the sweep results, as HTML + Markdown",
    )
    p.add_argument(
        "--results",
        default=str(DEFAULT_RESULTS),
        help="directory holding the results of the sweeps table3/, table5/, alpha/",
    )
    p.add_argument("--out", default=str(DEFAULT_OUT), help="report directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_report_paper)
    return p


def cmd_report_paper(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid report paper``: writes the report, prints its paths and verdicts."""
    from gaavoid_cosim.reports.paper import build_paper_report

    report = build_paper_report(args.results, args.out, progress=not args.no_progress)
    for v in report.verdicts:
        print(v.line())
    print(f"report {report.html}")
    print(f"       {report.markdown}")
    return EXIT_OK


# ------------------------------------------------------------------ control


def add_report_control_command(
    report_subparsers: argparse._SubParsersAction,
) -> argparse.ArgumentParser:
    """Register ``gaavoid report control`` on the ``report`` sub-command group."""
    from gaavoid_cosim.reports.control import DEFAULT_OUT, ControlReportConfig

    d = ControlReportConfig()
    p = add_command(
        report_subparsers,
        "control",
        help="fixed vs adaptive PID gains on the 30 Hz speed loop (python-control): HTML, Markdown",
    )
    p.add_argument("--out", default=str(DEFAULT_OUT), help="report directory")
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=len(d.seeds),
        help="seeds of the fixed-vs-adaptive comparison: 0 .. N-1, or from --first-seed",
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
        "--period",
        type=ranged(integer("--period", 1), "--period", RUN_TABLE, "period"),
        default=d.period,
        help="reference period M, frames",
    )
    p.add_argument(
        "--sweep-seeds",
        type=integer("--sweep-seeds", 1, "seeds"),
        default=len(d.sweep_seeds),
        help="seeds per sweep cell (from --first-seed too)",
    )
    add_first_seed_option(p)
    p.add_argument(
        "--rate-scales",
        type=float_list("--rate-scales", minimum=0, within="rate_scale"),
        default=d.rate_scales,
        help="adaptation-rate factors of the sweep (0: fixed gains)",
    )
    p.add_argument(
        "--periods",
        type=int_list("--periods", minimum=1),
        default=d.sweep_periods,
        help="periods M of the sweep, frames",
    )
    p.add_argument("--plant", default=None, help="FMU file (default: the reference plant)")
    p.add_argument("--scenario", default=d.scenario, help="scenario name or TOML file")
    p.add_argument(
        "--jobs",
        type=integer("--jobs", 1),
        default=os.cpu_count() or 1,
        help="worker processes of the co-simulations; 1 runs in this process; the numbers "
        "do not depend on it (default: the number of cores, os.cpu_count())",
    )
    p.add_argument(
        "--design-lmi",
        action="store_true",
        help="also solve the Lyapunov LMI of the gain sets designed for the other frame rates "
        "(about 6 s of CPU more; default: their Ms only)",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bars (the stage lines stay)"
    )
    p.set_defaults(func=cmd_report_control)
    return p


def cmd_report_control(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid report control``: analyse, write, print the verdict and paths."""
    from gaavoid_cosim.reports.control import (
        ControlReportConfig,
        analyse_control,
        command_line,
        write_control_report,
    )
    from gaavoid_cosim.studies.control_robust import RobustReportConfig

    seeds = first_seed_range(args.first_seed, args.seeds)
    sweep_seeds = first_seed_range(args.first_seed, args.sweep_seeds, "--sweep-seeds")
    config = ControlReportConfig(
        seeds=tuple(seeds),
        duration=args.duration,
        scenario=args.scenario,
        period=args.period,
        plant=args.plant,
        rate_scales=tuple(args.rate_scales),
        sweep_periods=tuple(args.periods),
        sweep_seeds=tuple(sweep_seeds),
        jobs=args.jobs,
        robust=RobustReportConfig(design_lmi=args.design_lmi),
    )
    from gaavoid_cosim.experiments.executor import Executor

    # one stage line each on stderr, also with --no-progress (which hides the bars only);
    # the workers of the analysis draw the figures too
    started = time.perf_counter()
    with Executor(config.jobs) as ex:
        an = analyse_control(
            config, progress=not args.no_progress, stages=True, started=started, ex=ex
        )
        an = replace(an, command=command_line(config, args.out))
        paths = write_control_report(an, args.out, stages=True, started=started, ex=ex)
    if an.verdict:
        print(an.verdict["summary"])
    print(f"report {paths['html']}")
    print(f"       {paths['markdown']}")
    return EXIT_OK


# ------------------------------------------------------------------ plants


def add_report_plants_command(
    report_subparsers: argparse._SubParsersAction,
) -> argparse.ArgumentParser:
    """Register ``gaavoid report plants`` on the ``report`` sub-command group."""
    from gaavoid_cosim.reports.plants import DEFAULT_OUT, PLANT_NAMES

    p = add_command(
        report_subparsers,
        "plants",
        help="the same seeds on every plant: success, travel time, collisions, control error",
    )
    p.add_argument(
        "--seeds",
        type=integer("--seeds", 1, "seeds"),
        default=5,
        help="seeds per plant and planner: 0 .. N-1, or from --first-seed",
    )
    add_first_seed_option(p)
    p.add_argument(
        "--plants",
        type=name_list("--plants", PLANT_NAMES),
        default=PLANT_NAMES,
        metavar="PLANT,PLANT",
        help=f"plants to compare, comma-separated, among {', '.join(PLANT_NAMES)}",
    )
    p.add_argument(
        "--plant",
        action=_InOrder,
        dest="own_plants",
        metavar="FILE.fmu",
        help="a plant of your own, run beside the packaged ones (repeatable; its sidecar "
        "<stem>.map.toml is used unless --map follows it; default: none)",
    )
    p.add_argument(
        "--map",
        action=_InOrder,
        dest="own_plants",
        metavar="FILE.toml",
        help="the mapping file of the --plant before it (default: its sidecar, if any)",
    )
    p.add_argument("--scenario", default="paper", help="scenario name or TOML file")
    p.add_argument(
        "--planners",
        type=name_list("--planners"),
        default=("paper", "rollout"),
        metavar="PLANNER,PLANNER",
        help="planners run on every plant, side by side, comma-separated",
    )
    p.add_argument(
        "--pid",
        type=choice("--pid", ("fixed", "adaptive")),
        default="adaptive",
        metavar="{fixed,adaptive}",
        help="speed controller",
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
        "--jobs", type=integer("--jobs", 1, "jobs"), default=1, help="worker processes (1: serial)"
    )
    add_deprecated_alias(
        p, "--workers", "--jobs", dest="jobs", type=integer("--workers", 1, "jobs")
    )
    p.add_argument("--out", default=str(DEFAULT_OUT), help="report directory")
    p.add_argument(
        "--no-prediction",
        action="store_true",
        help="skip the rollout planner's one-second prediction error per plant",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_deprecated_alias(p, "--quiet", "--no-progress", dest="no_progress")
    p.set_defaults(func=cmd_report_plants)
    return p


class _InOrder(argparse.Action):
    """Keeps ``--plant`` and ``--map`` in the order given, so a map goes with its plant."""

    def __call__(self, parser, namespace, values, option_string=None):
        seen = list(getattr(namespace, self.dest, None) or [])
        seen.append((option_string, values))
        setattr(namespace, self.dest, seen)


def _own_plants(given: list[tuple[str, str]] | None) -> tuple:
    """``--plant`` / ``--map`` pairs as :class:`~gaavoid_cosim.reports.plants.UserPlant`."""
    from gaavoid_cosim.reports.plants import UserPlant

    pairs: list[list[str | None]] = []
    for flag, value in given or []:
        if flag == "--plant":
            pairs.append([value, None])
        elif not pairs:
            raise UserError(f"--map {value}: give it after the --plant it maps")
        elif pairs[-1][1] is not None:
            raise UserError(
                f"--map {value}: the plant {pairs[-1][0]} has a mapping already ({pairs[-1][1]})"
            )
        else:
            pairs[-1][1] = value
    plants = []
    for fmu, mapping in pairs:
        try:
            plants.append(UserPlant(Path(str(fmu)), None if mapping is None else Path(mapping)))
        except ValueError as exc:
            raise UserError(f"--plant {fmu}: {exc}") from None
    return tuple(plants)


def cmd_report_plants(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid report plants``; prints the summary table."""
    from gaavoid_cosim.controllers.registry import UnknownPlannerError, check_name
    from gaavoid_cosim.reports.plants import (
        PlantsReportConfig,
        prediction_table,
        run_plants_report,
        summary_table,
        target_rows,
        target_table,
    )

    for name in args.planners:
        try:
            check_name(name)
        except UnknownPlannerError as exc:
            raise UserError(f"--planners: {exc}") from None
    config = PlantsReportConfig(
        seeds=tuple(first_seed_range(args.first_seed, args.seeds)),
        plants=tuple(args.plants),
        user_plants=_own_plants(args.own_plants),
        planners=tuple(args.planners),
        prediction=not args.no_prediction,
        scenario=args.scenario,
        pid=args.pid,
        duration=args.duration,
        workers=args.jobs,
        out_dir=Path(args.out),
    )
    report = run_plants_report(config, progress=not args.no_progress)
    tables = [summary_table(report.summary)]
    goal = target_rows(report.summary, "rollout")
    if goal:
        tables.append(target_table(goal))
    if report.prediction:
        tables.append(prediction_table(report.prediction))
    for table in tables:
        widths = [max(len(r[i]) for r in table) for i in range(len(table[0]))]
        for r in table:
            print(
                "  ".join(
                    c.rjust(w) if i else c.ljust(w)
                    for i, (c, w) in enumerate(zip(r, widths, strict=True))
                )
            )
        print()
    print(f"report {report.html}")
    print(f"       {report.markdown}")
    return EXIT_OK
