"""What every ``gaavoid`` sub-command shares: exit codes, user errors, help format, value types.

A value the user typed that is wrong (``--seed -1``, ``--weights 0.3,0.7``) is a
:class:`UserError`: the command prints one line ``gaavoid: error: --seed must be
an integer >= 0, got '-1'`` and exits with 1.  Only a malformed command line (an
unknown flag, a missing argument) is argparse's usage error, exit code 2.

The value types below raise :class:`UserError`, not ``ValueError``, so that
argparse lets the error through instead of turning it into a usage error.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any

from gaavoid_cosim.core.ranges import Range

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "EXIT_USAGE",
    "HelpFormatter",
    "UserError",
    "CLI_RANGES",
    "CLI_TABLE",
    "RUN_TABLE",
    "add_command",
    "add_deprecated_alias",
    "add_first_seed_option",
    "add_interface_option",
    "add_limit_options",
    "first_seed_range",
    "limits_from",
    "slug",
    "choice",
    "float_list",
    "folder",
    "int_list",
    "integer",
    "join_negative_values",
    "name_list",
    "number",
    "ranged",
    "weights",
]


class UserError(Exception):
    """A fault the user can fix (a bad value, a missing file); printed without a traceback."""


def _shown(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(_shown(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help already says its default.

    Flags (``store_true``) and options without a default are left alone; their
    help text states what happens without them.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "default" in text.lower() or action.default in (None, argparse.SUPPRESS):
            return text
        if isinstance(action.default, bool) or action.nargs == 0:
            return text
        if not action.option_strings and action.nargs not in ("?", "*"):
            return text
        shown = _shown(action.default).replace("%", "%%")
        return f"{text} (default: {shown})" if text else f"(default: {shown})"


def add_command(
    subparsers: argparse._SubParsersAction,
    name: str,
    *,
    help: str,
    description: str | None = None,
) -> argparse.ArgumentParser:
    """A sub-command parser that shows defaults in its ``--help``."""
    return subparsers.add_parser(
        name,
        help=help,
        description=description or help[:1].upper() + help[1:] + ".",
        formatter_class=HelpFormatter,
    )


# ------------------------------------------------------------------ value types


#: Ranges of the command line's counts, and why (the flags name them with ``within``).
CLI_RANGES: dict[str, Range] = {
    "jobs": Range(
        1,
        1024,
        "processes",
        "each worker process holds a plant; 1,024 is beyond any machine",
        integer=True,
    ),
    "seeds": Range(
        0, 10_000_000, "seeds", "a sweep may have at most 10,000,000 runs", integer=True
    ),
    "first_seed": Range(0, 2**32, "", "seeds are 32-bit, as numpy's", hi_open=True, integer=True),
    "frames": Range(1, 1_000_000, "frames", "the most frames a run may have", integer=True),
    "trials": Range(
        0, 1_000_000, "", "each trial is a run; a million is days of work", integer=True
    ),
    "probe_timeout": Range(
        1,
        86_400,
        "s",
        "a guard against a hung plant only: starting the probe's process and loading an FMU "
        "takes about 1 s on a loaded machine, and a day is beyond any healthy probe",
    ),
    "rate_scale": Range(
        0,
        1_000,
        "",
        "a factor on the default adaptation rates (100, 10, 10); a thousand times them is far "
        "beyond the factors the report studies (up to 4) and keeps the gains' updates far from "
        "float64 overflow",
    ),
}

#: Where a run's ranges are (``RunConfig``), for :func:`ranged`.
RUN_TABLE = "gaavoid_cosim.experiments.config:RUN_RANGES"
#: Where the command line's own ranges are (:data:`CLI_RANGES`), for :func:`ranged`.
CLI_TABLE = "gaavoid_cosim.cli.common:CLI_RANGES"


def integer(
    flag: str, minimum: int | None = None, within: str | None = None
) -> Callable[[str], int]:
    """A type that reads an integer ``>= minimum`` (and in ``CLI_RANGES[within]``)."""

    def parse(text: str) -> int:
        bound = "" if minimum is None else f" >= {minimum}"
        try:
            value = int(text)
        except ValueError:
            raise UserError(f"{flag} must be an integer{bound}, got {text!r}") from None
        if minimum is not None and value < minimum:
            raise UserError(f"{flag} must be an integer{bound}, got {text!r}")
        why = None if within is None else CLI_RANGES[within].problem(value, got=False)
        if why is not None:
            raise UserError(f"{flag} {why}, got {text!r}")
        return value

    return parse


def number(
    flag: str, *, minimum: float | None = None, strict: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """A type that reads a finite number (``> minimum`` if ``strict``, else ``>=``)."""

    def parse(text: str) -> float:
        rel = ">" if strict else ">="
        bound = "" if minimum is None else f" {rel} {minimum:g}{(' ' + unit) if unit else ''}"
        what = f"{flag} must be a finite number{bound}, got {text!r}"
        try:
            value = float(text)
        except ValueError:
            raise UserError(what) from None
        if not math.isfinite(value):
            raise UserError(what)
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise UserError(what)
        return value

    return parse


def ranged(parse: Callable[[str], Any], flag: str, table: str, key: str) -> Callable[[str], Any]:
    """``parse``, then the value checked against a configuration class's range table.

    Parameters
    ----------
    parse : callable
        The flag's value type (:func:`integer`, :func:`number`), which refuses
        what is not a number.
    flag : str
        The flag, for the message.
    table : str
        ``"module:NAME"`` of a dict of :class:`~gaavoid_cosim.core.ranges.Range`
        (imported when a value is parsed, so that ``--help`` stays fast).
    key : str
        The entry of that table.
    """

    def check(text: str) -> Any:
        value = parse(text)
        module, name = table.split(":")
        rng = getattr(importlib.import_module(module), name)[key]
        why = rng.problem(value, got=False)
        if why is not None:
            raise UserError(f"{flag} {why}, got {text!r}")
        return value

    return check


def folder(flag: str) -> Callable[[str], str]:
    """A type that reads a folder path: not empty, no NUL, no part over 255 bytes."""

    def parse(text: str) -> str:
        if not text.strip():
            raise UserError(f"{flag}: the folder name is empty; give a folder, or leave {flag} out")
        if "\0" in text:
            raise UserError(f"{flag}: the folder name {text!r} holds a NUL character")
        longest = max(text.split(os.sep), key=len)
        if len(longest.encode("utf-8", "surrogateescape")) > 255:
            shown = text if len(text) <= 80 else f"{text[:40]}...{text[-20:]}"
            raise UserError(
                f"{flag}: cannot make {shown}: its part {longest[:20]!r}... is {len(longest)} "
                "characters, longer than the file system allows (255 bytes a name); give a "
                f"shorter {flag}"
            )
        return text

    return parse


def join_negative_values(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """``["--weights", "-1,1,1"]`` as ``["--weights=-1,1,1"]`` for options taking one value.

    argparse reads a value that starts with ``-`` and is not a plain number
    (``-1,1,1``, ``-1e-3,2``) as another option and reports "expected one
    argument"; joined to its option, the value reaches the option's own
    check, which names what is wrong with it.
    """
    takes_value: set[str] = set()
    todo = [parser]
    while todo:  # the parser and the sub-command the line names (only that one)
        p = todo.pop()
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                named = next((a for a in argv if a in action.choices), None)
                if named is not None:
                    todo.append(action.choices[named])
            elif action.option_strings and action.nargs is None:
                takes_value.update(action.option_strings)
    out: list[str] = []
    items = list(argv)
    i = 0
    while i < len(items):
        token = items[i]
        if (
            token in takes_value
            and i + 1 < len(items)
            and re.match(r"-[\d.]", items[i + 1]) is not None
        ):
            out.append(f"{token}={items[i + 1]}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


def choice(flag: str, choices: Sequence[str]) -> Callable[[str], str]:
    """A type that accepts one of ``choices``; the error lists them."""

    def parse(text: str) -> str:
        if text not in choices:
            raise UserError(f"{flag} must be one of {', '.join(choices)}; got {text!r}")
        return text

    return parse


def _items(text: str) -> list[str]:
    return [p for p in text.replace(" ", "").split(",") if p]


def float_list(
    flag: str, *, minimum: float | None = None, within: str | None = None
) -> Callable[[str], tuple[float, ...]]:
    """A type that reads ``A,B,C``: finite numbers ``>= minimum`` (and ``within``)."""
    one = number(flag, minimum=minimum)

    def parse(text: str) -> tuple[float, ...]:
        parts = _items(text)
        if not parts:
            raise UserError(f"{flag} must be numbers separated by commas, got {text!r}")
        try:
            values = tuple(one(p) for p in parts)
        except UserError:
            bound = "" if minimum is None else f", each >= {minimum:g}"
            raise UserError(
                f"{flag} must be numbers separated by commas{bound}, got {text!r}"
            ) from None
        for part, value in zip(parts, values, strict=True):
            why = None if within is None else CLI_RANGES[within].problem(value, got=False)
            if why is not None:
                raise UserError(f"{flag}: each value {why}, got {part!r} in {text!r}")
        return values

    return parse


def int_list(flag: str, *, minimum: int | None = None) -> Callable[[str], tuple[int, ...]]:
    """A type that reads ``A,B,C``: integers ``>= minimum``, at least one."""
    one = integer(flag, minimum)

    def parse(text: str) -> tuple[int, ...]:
        parts = _items(text)
        if not parts:
            raise UserError(f"{flag} must be integers separated by commas, got {text!r}")
        try:
            return tuple(one(p) for p in parts)
        except UserError:
            bound = "" if minimum is None else f", each >= {minimum}"
            raise UserError(
                f"{flag} must be integers separated by commas{bound}, got {text!r}"
            ) from None

    return parse


def name_list(flag: str, choices: Sequence[str] | None = None) -> Callable[[str], tuple[str, ...]]:
    """A type that reads ``a,b,c``: names, at least one, each among ``choices`` if given.

    Every list option of the command line is written this way (comma-separated,
    one argument), never as several arguments.
    """

    def parse(text: str) -> tuple[str, ...]:
        names = tuple(_items(text))
        if not names:
            raise UserError(f"{flag} must be names separated by commas, got {text!r}")
        if choices is not None:
            bad = [n for n in names if n not in choices]
            if bad:
                raise UserError(
                    f"{flag} must be one of {', '.join(choices)} (comma-separated); "
                    f"got {', '.join(repr(b) for b in bad)}"
                )
        return names

    return parse


def weights(flag: str) -> Callable[[str], tuple[float, float, float]]:
    """A type that reads ``alpha,beta,gamma``: three numbers >= 0 that sum to 1."""

    def parse(text: str) -> tuple[float, float, float]:
        what = f"{flag} must be three numbers alpha,beta,gamma, each >= 0, summing to 1"
        try:
            values = tuple(float(p) for p in _items(text))
        except ValueError:
            raise UserError(f"{what}; got {text!r}") from None
        if len(values) != 3 or not all(math.isfinite(v) and v >= 0 for v in values):
            raise UserError(f"{what}; got {text!r}")
        if abs(sum(values) - 1.0) > 1e-9:
            raise UserError(f"{what}; got {text!r} (sum {sum(values):g})")
        return values[0], values[1], values[2]

    return parse


# ------------------------------------------------------------------ interface, seeds

#: The FMI interfaces ``--interface`` takes (``RunConfig.interface``).
INTERFACE_CHOICES = ("auto", "me", "cs")

#: Seeds are below this bound (``--first-seed N`` with ``--seeds S`` needs ``N + S <= 2**32``):
#: every seed then fits 32 bits, as numpy's and the tools' seeds do.
SEED_BOUND = 2**32


def add_interface_option(parser: argparse.ArgumentParser, *, default: str | None = "auto") -> None:
    """``--interface {auto,me,cs}``: the FMI interface of the plant to step.

    ``default=None`` leaves the choice to what the command runs (a sweep's grid).
    """
    kept = "" if default is not None else " (default: the grid's, auto unless it sets one)"
    parser.add_argument(
        "--interface",
        type=choice("--interface", INTERFACE_CHOICES),
        default=default,
        metavar="{auto,me,cs}",
        help="FMI interface of the plant: me (Model Exchange, the reference), cs "
        "(CoSimulation), auto (CoSimulation when the FMU has it, else Model Exchange)" + kept,
    )


def add_first_seed_option(
    parser: argparse.ArgumentParser, *, what: str = "--seeds", default: str = "0"
) -> None:
    """``--first-seed N``: the seed block starts at N (seeds N .. N + count - 1).

    ``default`` is what the help says the seeds start at without the option.
    """
    parser.add_argument(
        "--first-seed",
        type=integer("--first-seed", 0, "first_seed"),
        default=None,
        metavar="N",
        help=f"start the seeds at N: seeds N .. N+{what.lstrip('-').upper()}-1, e.g. a block "
        f"never used while developing (default: {default})",
    )


def first_seed_range(first: int | None, count: int, flag: str = "--seeds") -> range:
    """Seeds ``first .. first + count - 1`` (``first`` None: from 0), checked against the bound.

    Raises
    ------
    UserError
        ``first + count`` is above :data:`SEED_BOUND`.
    """
    start = 0 if first is None else first
    if start + count > SEED_BOUND:
        raise UserError(
            f"--first-seed {start} with {flag} {count}: the last seed would be "
            f"{start + count - 1}; seeds must stay below 2**32 = {SEED_BOUND}"
        )
    return range(start, start + count)


# ------------------------------------------------------------------ old spellings


class _DeprecatedAlias(argparse.Action):
    """An old option name that still works for one release, saying what replaces it."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, replacement: str, **kw: Any):
        self.replacement = replacement
        super().__init__(option_strings, dest, **kw)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        print(
            f"gaavoid: warning: {option_string} is deprecated and will be removed in the next "
            f"release; use {self.replacement}",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, True if self.nargs == 0 else values)


def add_deprecated_alias(
    parser: argparse.ArgumentParser,
    old: str,
    replacement: str,
    *,
    dest: str,
    type: Callable[[str], Any] | None = None,
) -> None:
    """Keep ``old`` working as ``replacement`` (same ``dest``) for one release.

    It is hidden from ``--help`` and from the generated option reference, and
    prints one deprecation line on stderr when used.  ``type=None`` makes it a
    flag (no value).
    """
    extra: dict[str, Any] = {"nargs": 0} if type is None else {"type": type}
    parser.add_argument(
        old,
        action=_DeprecatedAlias,
        dest=dest,
        replacement=replacement,
        default=argparse.SUPPRESS,
        help=argparse.SUPPRESS,
        **extra,
    )


# ------------------------------------------------------------------ isolation, limits, names


#: Where the time limits' ranges are (``RunLimits``).
_LIMITS = "gaavoid_cosim.experiments.limits:LIMIT_RANGES"


def add_limit_options(parser: argparse.ArgumentParser) -> None:
    """``--isolate``, ``--step-timeout`` and ``--wall-limit`` (see :func:`limits_from`)."""
    group = parser.add_argument_group("isolation and limits")
    group.add_argument(
        "--isolate",
        type=choice("--isolate", ("auto", "always", "never")),
        default="auto",
        metavar="{auto,always,never}",
        help="run the FMU in a child process, so that a crash or a hang of it ends the run "
        "with an error instead of this process; auto: every FMU but the project's own "
        "builds in fmu/",
    )
    group.add_argument(
        "--step-timeout",
        type=ranged(
            number("--step-timeout", minimum=0, strict=True, unit="s"),
            "--step-timeout",
            _LIMITS,
            "step_timeout",
        ),
        default=None,
        metavar="S",
        help="seconds one step of an isolated plant may take before it is stopped (default: 10)",
    )
    group.add_argument(
        "--wall-limit",
        type=ranged(
            number("--wall-limit", minimum=0, strict=True, unit="s"),
            "--wall-limit",
            _LIMITS,
            "wall_limit",
        ),
        default=None,
        metavar="S",
        help="wall-clock seconds one run may take (default: 60 + 10 per simulated second)",
    )


def limits_from(args: argparse.Namespace) -> Any:
    """The :class:`~gaavoid_cosim.experiments.limits.RunLimits` the limit options ask for."""
    from gaavoid_cosim.experiments.limits import RunLimits

    options: dict[str, Any] = {"isolate": args.isolate}
    if args.step_timeout is not None:
        options["step_timeout"] = args.step_timeout
    if args.wall_limit is not None:
        options["wall_limit"] = args.wall_limit
    return RunLimits(**options)


#: Longest folder-name part :func:`slug` makes, characters (file names stop at 255).
SLUG_MAX = 80


def slug(text: str) -> str:
    """``text`` as a safe file-name part (letters, digits, ``.``, ``_``, ``-``).

    A part longer than :data:`SLUG_MAX` characters is cut to its first 71 and
    a short hash of the whole text, so that two long names stay apart.
    """
    out = "".join(c if c.isalnum() or c in "._-" else "-" for c in text).strip("-.")
    if len(out) > SLUG_MAX:
        digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
        out = f"{out[: SLUG_MAX - 9].rstrip('-.')}-{digest}"
    return out or "run"
