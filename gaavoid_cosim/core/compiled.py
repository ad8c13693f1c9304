"""numba's ``njit`` with the on-disk cache, or without it where nothing is writable.

Every compiled kernel of the package is made by :func:`njit_cached`: the same
options (``error_model="numpy"``, ``nogil=True``), cached on disk next to its
module (or in ``$NUMBA_CACHE_DIR`` / ``~/.cache/numba``).  When no cache
location is writable the kernels still compile, in every new process, and
:data:`CACHE_WARNING` says so once (as a :class:`RuntimeWarning`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["CACHE_WARNING", "njit_cached"]

#: Set when no cache location is writable: the kernels are compiled in every process.
CACHE_WARNING: str | None = None


def njit_cached(fn: Callable[..., Any], *, inline: bool = False) -> Any:
    """``fn`` compiled by ``numba.njit``, cached on disk when a cache location is writable.

    Parameters
    ----------
    fn : callable
        The Python function to compile.
    inline : bool
        Inline it into its compiled callers (numba ``inline="always"``): for
        scalar cores whose callers keep their state in locals.

    Returns
    -------
    numba dispatcher
    """
    global CACHE_WARNING
    import numba

    opts: dict[str, Any] = {"error_model": "numpy", "nogil": True}
    if inline:
        opts["inline"] = "always"
    try:
        return numba.njit(cache=True, **opts)(fn)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        if CACHE_WARNING is None:
            CACHE_WARNING = (
                f"gaavoid_cosim: numba cannot cache the compiled kernels ({exc}); they are "
                "compiled in every process. Set NUMBA_CACHE_DIR to a writable directory."
            )
            warnings.warn(CACHE_WARNING, RuntimeWarning, stacklevel=3)
        return numba.njit(cache=False, **opts)(fn)
