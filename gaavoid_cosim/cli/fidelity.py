"""``gaavoid report fidelity``: the fidelity study of the paper's open decisions, as a report."""

from __future__ import annotations

import argparse
from pathlib import Path

from gaavoid_cosim.cli.common import (
    EXIT_OK,
    RUN_TABLE,
    UserError,
    add_command,
    first_seed_range,
    integer,
    number,
    ranged,
)

__all__ = ["add_report_fidelity_command", "cmd_report_fidelity"]


def add_report_fidelity_command(
    report_subparsers: argparse._SubParsersAction,
) -> argparse.ArgumentParser:
    """Register ``gaavoid report fidelity`` on the ``report`` sub-command group."""
    from gaavoid_cosim.reports.fidelity import FidelityConfig

    d = FidelityConfig()
    p = add_command(
        report_subparsers,
        "fidelity",
        help="which reading of the paper reproduces its numbers: screen, calibration, "
        "held-out comparison (runs what is missing), HTML + Markdown",
    )
    p.add_argument("--out", default=str(d.out), help="report directory")
    p.add_argument("--results", default=str(d.results), help="the study's run cache directory")
    p.add_argument("--sweeps", default=str(d.sweeps), help="results root of the held-out sweeps")
    p.add_argument(
        "--jobs", type=integer("--jobs", 1, "jobs"), default=d.jobs, help="worker processes"
    )
    p.add_argument(
        "--screen-seeds",
        type=integer("--screen-seeds", 1, "seeds"),
        default=len(d.screen_seeds),
        help="seeds of the screen and calibration design, from --first-seed",
    )
    p.add_argument(
        "--first-seed",
        type=integer("--first-seed", 0, "first_seed"),
        default=d.screen_seeds[0],
        metavar="N",
        help="first seed of the screen and calibration design; the confirmation seeds follow "
        "it (the held-out sweeps have their own, --held-out-first-seed)",
    )
    p.add_argument(
        "--horizon",
        type=ranged(
            number("--horizon", minimum=0, strict=True, unit="s"),
            "--horizon",
            RUN_TABLE,
            "duration",
        ),
        default=d.horizon,
        help="time limit of the screen and calibration runs, s",
    )
    p.add_argument(
        "--options",
        default=None,
        metavar="OPT,OPT",
        help="options to screen (default: all)",
    )
    p.add_argument(
        "--space",
        default=None,
        metavar="OPT,OPT",
        help="options the calibration searches (default: those the screen finds to matter)",
    )
    p.add_argument(
        "--trials",
        type=integer("--trials", 0, "trials"),
        default=d.trials,
        help="calibration budget",
    )
    p.add_argument(
        "--claims-trials",
        type=integer("--claims-trials", 0, "trials"),
        default=None,
        help="budget of the second search, on the paper's three claims alone (default: --trials)",
    )
    p.add_argument(
        "--confirm",
        type=integer("--confirm", 0, "trials"),
        default=d.confirm,
        help="best trials re-measured on fresh calibration seeds",
    )
    p.add_argument(
        "--held-out-seeds",
        type=integer("--held-out-seeds", 1, "seeds"),
        default=None,
        help="seeds per cell of the held-out sweeps (default: the sweeps' own, 5 for Table 3, "
        "20 for Table 5 and alpha)",
    )
    p.add_argument(
        "--held-out-first-seed",
        type=integer("--held-out-first-seed", 0, "first_seed"),
        default=d.held_out_first_seed,
        help=f"first seed of the held-out sweeps (default {d.held_out_first_seed}: seeds no step "
        "of the study used)",
    )
    p.add_argument(
        "--no-held-out", action="store_true", help="do not run the held-out sweeps (use any found)"
    )
    p.add_argument(
        "--rollout-seeds",
        type=integer("--rollout-seeds", 0, "seeds"),
        default=d.rollout_seeds,
        help="seeds of the rollout planner's check under the calibrated reading",
    )
    p.add_argument(
        "--in-window",
        action="store_true",
        help="calibrate only readings whose speed loop is stable at their own wheel radius "
        "(the stability window, docs/fidelity.md); default: every reading of the space",
    )
    p.add_argument(
        "--table5-period",
        type=integer("--table5-period", 1, "frames"),
        default=d.table5_period,
        help="reference filter period of the held-out Table 5 sweeps, frames (the paper does not "
        f"say; default {d.table5_period})",
    )
    p.add_argument(
        "--table5-set",
        type=integer("--table5-set", 1),
        default=d.table5_set,
        choices=range(1, 7),
        metavar="{1..6}",
        help=f"Table 2 weight set of the held-out Table 5 sweeps (default {d.table5_set})",
    )
    p.add_argument("--plant", default=None, help="FMU file (default: the reference plant)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--preregistration",
        default=None,
        metavar="FILE",
        help="a preregistration file (analysis/preregistration/*.toml): its calibration, "
        "confirmation and report instead of the study's search (docs/fidelity.md; "
        "default: none, the study's own search)",
    )
    p.add_argument(
        "--stage",
        default="report",
        choices=("calibrate", "confirm", "report"),
        help="with --preregistration: calibrate on its calibration block, confirm on its "
        "confirmation block (runs what is missing, then reports), or report what the run "
        "caches hold (default)",
    )
    p.set_defaults(func=cmd_report_fidelity)
    return p


def _names(text: str | None, flag: str) -> tuple[str, ...] | None:
    from gaavoid_cosim.experiments.readings import OPTIONS

    if text is None:
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in OPTIONS]
    if bad or not names:
        raise UserError(f"{flag}: unknown option(s) {bad or text!r} (known: {', '.join(OPTIONS)})")
    return names


def cmd_report_fidelity(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid report fidelity``: runs what is missing, writes the report."""
    from gaavoid_cosim.reports.fidelity import FidelityConfig, build_fidelity_report

    plant = None
    if args.plant is not None:
        plant = Path(args.plant)
        if not plant.is_file():
            raise UserError(f"--plant: plant FMU {plant} does not exist")
    if args.preregistration is not None:
        return _preregistered(args, plant)
    d = FidelityConfig()
    screen = first_seed_range(args.first_seed, args.screen_seeds, "--screen-seeds")
    confirm = first_seed_range(
        screen.stop, len(d.confirm_seeds), "--screen-seeds (and the confirmation seeds after it)"
    )
    config = FidelityConfig(
        out=Path(args.out),
        results=Path(args.results),
        sweeps=Path(args.sweeps),
        jobs=args.jobs,
        screen_seeds=tuple(screen),
        confirm_seeds=tuple(confirm),
        horizon=args.horizon,
        options=_names(args.options, "--options"),
        space=_names(args.space, "--space"),
        trials=args.trials,
        claims_trials=args.claims_trials,
        confirm=args.confirm,
        held_out=not args.no_held_out,
        held_out_seeds=args.held_out_seeds,
        held_out_first_seed=args.held_out_first_seed,
        rollout_seeds=args.rollout_seeds,
        in_window=args.in_window,
        table5_period=args.table5_period,
        table5_set=args.table5_set,
        plant=plant,
        progress=not args.no_progress,
    )
    report = build_fidelity_report(config)
    print(f"best reading        {report.best.spec}")
    print(f"paper-calibrated    {report.preset.spec}")
    for label, verdicts in report.verdicts.items():
        for v in verdicts:
            print(f"{label:18s}  {v.line()}")
    print(f"report {report.html}")
    print(f"       {report.markdown}")
    return EXIT_OK


def _preregistered(args: argparse.Namespace, plant: Path | None) -> int:
    """``--preregistration FILE --stage ...``: the preregistered calibration or confirmation."""
    from gaavoid_cosim.experiments.preregistration import (
        PreregistrationError,
        load_preregistration,
    )
    from gaavoid_cosim.reports.fidelity_prereg import build_prereg_report, trial_table
    from gaavoid_cosim.studies.fidelity_prereg import (
        DEFAULT_PREREG_RESULTS,
        calibrate_preregistered,
        confirm_preregistered,
        rank_trials,
    )

    try:
        prereg = load_preregistration(args.preregistration)
    except PreregistrationError as exc:
        raise UserError(f"--preregistration: {exc}") from None
    print(f"preregistration {prereg.path}  sha256 {prereg.sha256}")
    results = DEFAULT_PREREG_RESULTS if args.results == "runs/fidelity" else Path(args.results)
    progress = not args.no_progress
    trials = []
    cache = results / prereg.name / "calibration.jsonl"
    if args.stage == "calibrate" or cache.is_file():
        # A finished calibration replays from its run cache without running anything.
        trials = calibrate_preregistered(
            prereg,
            jobs=args.jobs,
            results=results,
            plant=plant,
            progress=progress,
            run=args.stage == "calibrate",
        )
    if args.stage == "calibrate":
        if not trials:
            raise UserError(f"--preregistration {prereg.path}: no reading was measured")
        for row in trial_table(trials):
            print("  ".join(row))
        best = rank_trials(trials)[0]
        print(f"best reading        {best.reading.spec}")
        print(
            "terms               "
            + ", ".join(
                f"{k} z={best.loss.z[k]:+.2f} ({100 * best.loss.shares[k]:.0f} %)"
                for k in prereg.terms
            )
        )
        print(f"freeze it as        readings.PRESETS[{prereg.preset!r}]")
        return EXIT_OK
    try:
        confirmation = confirm_preregistered(
            prereg,
            jobs=args.jobs,
            results=results,
            plant=plant,
            progress=progress,
            run=args.stage == "confirm",
        )
    except PreregistrationError as exc:
        if args.stage == "confirm":
            raise UserError(str(exc)) from None
        print(f"confirmation not shown: {exc}")
        confirmation = None
    out = Path(args.out) / prereg.name
    report = build_prereg_report(prereg, out, confirmation=confirmation, trials=trials)
    for line in report.summary:
        print(line)
    print(f"report {report.html}")
    print(f"       {report.markdown}")
    return EXIT_OK
