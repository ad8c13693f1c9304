"""Render helpers shared by the two halves of the control report.

:mod:`gaavoid_cosim.reports.control` (linear loop, fixed vs adaptive) and
:mod:`gaavoid_cosim.reports.control_robust` (saturation, robustness, the
projected law) both import from here, and neither imports the other: the
report's modules form no import cycle.  The numbers come from
:mod:`gaavoid_cosim.studies.control` and :mod:`gaavoid_cosim.studies.control_robust`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

from gaavoid_cosim.reports.render import png

__all__ = ["drawn", "png", "rendering_on"]

#: Figures being rendered elsewhere, by ``module.function`` (see :func:`rendering_on`).
_PENDING: ContextVar[dict[str, Any] | None] = ContextVar("control_report_figures", default=None)


def _key(fn: Callable[..., bytes]) -> str:
    return f"{fn.__module__}:{fn.__qualname__}"


def _render(key: str, args: tuple[Any, ...]) -> bytes:
    """Draw one figure (runs in a worker process)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    module, name = key.split(":")
    return getattr(importlib.import_module(module), name)(*args)


def drawn(fn: Callable[..., bytes], *args: Any) -> bytes:
    """``fn(*args)``, or its PNG from a worker when :func:`rendering_on` started it."""
    pending = _PENDING.get()
    future = pending.get(_key(fn)) if pending is not None else None
    if future is not None:
        try:
            return future.result()
        except Exception:  # noqa: BLE001 - drawn again here, where the error shows in full
            pass
    return fn(*args)


@contextmanager
def rendering_on(
    ex: Any, figures: list[tuple[Callable[..., bytes], tuple[Any, ...]]]
) -> Iterator[None]:
    """Draw ``figures`` on the executor's workers while the document is built.

    Inside the block, :func:`drawn` takes each figure's PNG from its worker; a
    figure that failed there, or any figure with a serial (or no) executor, is
    drawn in this process. The bytes are the same either way.
    """
    if ex is None or ex.serial:
        yield
        return
    ex.start()
    futures = {_key(fn): ex.current.submit(_render, _key(fn), args) for fn, args in figures}
    token = _PENDING.set(futures)
    try:
        yield
    finally:
        _PENDING.reset(token)
