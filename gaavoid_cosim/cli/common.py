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
import math
from collections.abc import Callable, Sequence
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "EXIT_USAGE",
    "HelpFormatter",
    "UserError",
    "add_command",
    "choice",
    "float_list",
    "int_list",
    "integer",
    "number",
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


def integer(flag: str, minimum: int | None = None) -> Callable[[str], int]:
    """A type that reads an integer ``>= minimum``; errors name ``flag``."""

    def parse(text: str) -> int:
        bound = "" if minimum is None else f" >= {minimum}"
        try:
            value = int(text)
        except ValueError:
            raise UserError(f"{flag} must be an integer{bound}, got {text!r}") from None
        if minimum is not None and value < minimum:
            raise UserError(f"{flag} must be an integer{bound}, got {text!r}")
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


def choice(flag: str, choices: Sequence[str]) -> Callable[[str], str]:
    """A type that accepts one of ``choices``; the error lists them."""

    def parse(text: str) -> str:
        if text not in choices:
            raise UserError(f"{flag} must be one of {', '.join(choices)}; got {text!r}")
        return text

    return parse


def _items(text: str) -> list[str]:
    return [p for p in text.replace(" ", "").split(",") if p]


def float_list(flag: str, *, minimum: float | None = None) -> Callable[[str], tuple[float, ...]]:
    """A type that reads ``A,B,C``: finite numbers ``>= minimum``, at least one."""
    one = number(flag, minimum=minimum)

    def parse(text: str) -> tuple[float, ...]:
        parts = _items(text)
        if not parts:
            raise UserError(f"{flag} must be numbers separated by commas, got {text!r}")
        try:
            return tuple(one(p) for p in parts)
        except UserError:
            bound = "" if minimum is None else f", each >= {minimum:g}"
            raise UserError(
                f"{flag} must be numbers separated by commas{bound}, got {text!r}"
            ) from None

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
