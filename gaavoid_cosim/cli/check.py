"""``gaavoid check-fmu PATH``: is this FMU a plant the controllers can run on?"""

from __future__ import annotations

import argparse

from gaavoid_cosim.cli.common import (
    CLI_TABLE,
    EXIT_FAILED,
    EXIT_OK,
    add_command,
    add_deprecated_alias,
    add_interface_option,
    choice,
    integer,
    number,
    ranged,
)

__all__ = ["add_check_fmu_command", "cmd_check_fmu"]

DESCRIPTION = (
    "Check an FMU against the plant contract. First it is read without running "
    "anything (archive, model description, binary, mapping file, contract "
    "binding); then, if reading found no problem, it is probed in a child "
    "process: reset to the paper scenario's start, stepped straight ahead, "
    "turned and steered back. With --draft-map FILE a draft mapping is written "
    "first and the FMU is checked with it. Exit code 0 when there is no problem, "
    "else 1; one line per problem, each saying what to change."
)


#: ``--interface`` value -> the interface ``check_fmu`` takes.
_KINDS = {"auto": "auto", "me": "ME", "cs": "CS"}


def _old_kind(text: str) -> str:
    """The deprecated ``--kind {auto,ME,CS}`` as an ``--interface`` value."""
    return choice("--kind", ("auto", "ME", "CS"))(text).lower()


def add_check_fmu_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``check-fmu`` on an argparse sub-parser group."""
    from gaavoid_cosim.fmi.check import PROBE_FRAMES, PROBE_TIMEOUT

    p = add_command(
        subparsers,
        "check-fmu",
        help="check an FMU against the plant contract (read it, then probe it)",
        description=DESCRIPTION,
    )
    p.add_argument("path", help="the .fmu file")
    maps = p.add_mutually_exclusive_group()
    maps.add_argument(
        "--map", default=None, help="mapping file (TOML) (default: <stem>.map.toml beside the FMU)"
    )
    maps.add_argument(
        "--draft-map",
        default=None,
        metavar="FILE",
        help="write a commented draft mapping (guessed from the FMU's names, units and "
        "descriptions, refined by the probe) to FILE, then check the FMU with it "
        "(default: no draft)",
    )
    add_interface_option(p)
    add_deprecated_alias(p, "--kind", "--interface", dest="interface", type=_old_kind)
    p.add_argument(
        "--frames",
        type=integer("--frames", 1, "frames"),
        default=PROBE_FRAMES,
        help="frames of the straight-ahead probe",
    )
    p.add_argument(
        "--timeout",
        type=ranged(
            number("--timeout", minimum=0, strict=True, unit="s"),
            "--timeout",
            CLI_TABLE,
            "probe_timeout",
        ),
        default=PROBE_TIMEOUT,
        help="seconds the probe may take, counted from the FMU's loading (its process's "
        "start and imports are not counted)",
    )
    p.add_argument(
        "--in-process", action="store_true", help="probe in this process (no crash isolation)"
    )
    p.set_defaults(func=cmd_check_fmu)
    return p


def cmd_check_fmu(args: argparse.Namespace) -> int:
    """Handler of ``gaavoid check-fmu``; returns the exit code (0 pass, 1 fail)."""
    from gaavoid_cosim.fmi.check import check_fmu, format_report

    report = check_fmu(
        args.path,
        args.map,
        kind=_KINDS[args.interface],
        frames=args.frames,
        isolate=not args.in_process,
        timeout=args.timeout,
        draft_map=args.draft_map,
    )
    print(format_report(report))
    return EXIT_OK if report.ok else EXIT_FAILED
