"""Admissible ranges of configuration values, each with the reason for its bounds.

A :class:`Range` is an interval of real numbers (either end open or closed, the
upper one possibly infinite), the unit of its values and one sentence saying
why the bounds are where they are.  The configuration classes (a scenario's
keys, a mapping file's numbers, :class:`~gaavoid_cosim.experiments.config.RunConfig`
and the command line's flags) each keep their ranges in one table, so that the
checks, the error messages and the documented tables say the same thing::

    >>> SPEED = Range(0.0, 100.0, "m/s", "faster than any ground obstacle", lo_open=True)
    >>> SPEED.problem(1e308)
    'must be a number in (0, 100] m/s (faster than any ground obstacle), got 1e+308'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

__all__ = ["Range"]


@dataclass(frozen=True)
class Range:
    """An interval of admissible values and why.

    Parameters
    ----------
    lo, hi : float
        The bounds, in ``unit``; ``hi`` may be ``inf`` (admissible unless ``hi_open``).
    unit : str
        Unit of the values (``""`` for a pure number).
    why : str
        Why the bounds are there, in a few words (printed in the error).
    lo_open, hi_open : bool
        Whether the bound itself is excluded.
    integer : bool
        Whether only integers are admissible.
    """

    lo: float
    hi: float
    unit: str
    why: str
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def __post_init__(self) -> None:
        if math.isnan(self.lo) or math.isnan(self.hi) or not self.lo <= self.hi:
            raise ValueError(f"Range needs lo <= hi, got [{self.lo!r}, {self.hi!r}]")

    def text(self) -> str:
        """The interval as written in the messages and the docs, e.g. ``(0, 100] m/s``."""

        def shown(v: float) -> str:
            if math.isinf(v):
                return "inf"
            if v == int(v) and abs(v) < 1e13:
                return f"{int(v):,}"
            return f"{v:.6g}"

        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        unit = f" {self.unit}" if self.unit else ""
        return f"{left}{shown(self.lo)}, {shown(self.hi)}{right}{unit}"

    def contains(self, value: float) -> bool:
        """Whether ``value`` (a number) lies in the interval."""
        if math.isnan(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def problem(self, value: Any, *, got: bool = True) -> str | None:
        """Why ``value`` is not admissible (a phrase starting ``must be``), or None.

        Booleans and non-numbers are refused as the wrong type.  ``got=False``
        leaves the value out of the phrase (for messages that show it already).
        """
        wanted = f"must be {'an integer' if self.integer else 'a number'} in {self.text()}"
        if isinstance(value, bool) or not isinstance(value, Real):
            return f"{wanted}, not {type(value).__name__}"
        if self.integer and not isinstance(value, Integral):
            return f"{wanted} ({self.why})" + (f", got {value!r}" if got else "")
        if not self.contains(float(value)):
            return f"{wanted} ({self.why})" + (f", got {value!r}" if got else "")
        return None
