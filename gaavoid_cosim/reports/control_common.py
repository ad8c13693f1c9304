"""Render helpers shared by the two halves of the control report.

:mod:`gaavoid_cosim.reports.control` (linear loop, fixed vs adaptive) and
:mod:`gaavoid_cosim.reports.control_robust` (saturation, robustness, the
projected law) both import from here, and neither imports the other: the
report's modules form no import cycle.  The numbers come from
:mod:`gaavoid_cosim.studies.control` and :mod:`gaavoid_cosim.studies.control_robust`.
"""

from __future__ import annotations

import io
from typing import Any

__all__ = ["png"]


def png(fig: Any) -> bytes:
    """A matplotlib figure as PNG bytes (110 dpi), the figure closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()
