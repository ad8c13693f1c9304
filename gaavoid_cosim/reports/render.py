"""Render helpers shared by every report: numbers as text, figures as PNG, table cells.

One way to write a number in the reports, whichever report it is in:

- :func:`sig` — significant digits (``0.0123``, ``1.2e-05``, ``inf``), for
  quantities whose size varies (margins, gains, errors);
- :func:`fixed` — a fixed number of decimals (``0.123``), for columns of like
  quantities;
- :func:`pct` — a signed relative change (``+12.3 %``);
- :func:`cell` — a table cell of mixed content (a number, a flag, a name);

every one gives ``"n/a"`` for a missing value (None or NaN).  :func:`png`
turns a matplotlib figure into the PNG bytes that
:meth:`~gaavoid_cosim.reports.document.ReportDocument.figure` embeds.
"""

from __future__ import annotations

import io
import math
from typing import Any

__all__ = ["DPI", "cell", "fixed", "general", "pct", "png", "sig"]

#: Resolution of the reports' figures, dots per inch.
DPI = 110


def png(fig: Any, dpi: int = DPI, *, tight: bool = True) -> bytes:
    """A matplotlib figure as PNG bytes; a pyplot figure is closed afterwards.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (made with ``Figure()`` or with pyplot).
    dpi : int
        Resolution, dots per inch.
    tight : bool
        Crop the figure to its drawn content (``bbox_inches="tight"``).
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **({"bbox_inches": "tight"} if tight else {}))
    import sys

    if "matplotlib.pyplot" in sys.modules:  # only a pyplot figure is held open by pyplot
        sys.modules["matplotlib.pyplot"].close(fig)
    return buf.getvalue()


def pct(x: float) -> str:
    """A relative change as ``"+12.3 %"`` (``0.123``); ``"n/a"`` when not finite."""
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def sig(x: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; below 1e-3 in exponent form.

    ``"n/a"`` for None or NaN, ``"inf"`` / ``"-inf"`` for the infinities.
    """
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def general(x: Any, digits: int = 4) -> str:
    """A number in ``%g`` form with ``digits`` significant digits.

    ``"n/a"`` for None, NaN and -inf; ``"inf"`` for +inf (an unbounded Ms, an
    unstable loop).
    """
    if x is None:
        return "n/a"
    x = float(x)
    if not math.isfinite(x):
        return "inf" if x > 0 else "n/a"
    return f"{x:.{digits}g}"


def fixed(x: float, digits: int = 3, pct: bool = False) -> str:
    """A number with ``digits`` decimals (as :func:`pct` when ``pct``); ``"n/a"`` if not finite."""
    if not math.isfinite(x):
        return "n/a"
    return f"{100 * x:+.1f} %" if pct else f"{x:.{digits}f}"


def cell(value: Any, digits: int = 2) -> str:
    """A table cell: a float with ``digits`` decimals, a bool as yes/no, anything else as text.

    ``"n/a"`` for None or a NaN float.
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)
