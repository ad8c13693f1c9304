"""Optional dependencies: imported where a feature needs them, with one clear error if absent.

The extras of the distribution (``pip install 'gaavoid-cosim[pandas]'``, ...)
install them; without one, the feature that needs it raises an
:class:`ImportError` that names the feature, the package and the extra.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["import_optional"]


def import_optional(module: str, *, extra: str, feature: str) -> ModuleType:
    """Import ``module`` for ``feature``, or say which extra installs it.

    Parameters
    ----------
    module : str
        The module to import (``"pandas"``).
    extra : str
        The extra of ``gaavoid-cosim`` that installs it (``"pandas"``).
    feature : str
        What needs it, for the message (``"RunLog.to_pandas()"``).

    Raises
    ------
    ImportError
        ``module`` is not installed; the message names the feature and the
        command that installs it.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"{feature} needs {module}, which is not installed: "
            f"pip install 'gaavoid-cosim[{extra}]' (or pip install {module})"
        ) from exc
