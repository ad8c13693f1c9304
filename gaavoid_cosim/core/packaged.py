"""TOML files shipped inside the package (scenarios, named sweeps)."""

from __future__ import annotations

from importlib import resources
from importlib.resources.abc import Traversable


def packaged_tomls(folder: str) -> dict[str, Traversable]:
    """The ``*.toml`` files of a package folder by stem, e.g. ``{"paper": …}``.

    Parameters
    ----------
    folder : str
        Folder inside ``gaavoid_cosim`` (``"scenarios"``, ``"sweeps"``).
    """
    root = resources.files("gaavoid_cosim").joinpath(folder)
    return {
        entry.name[: -len(".toml")]: entry
        for entry in root.iterdir()
        if entry.name.endswith(".toml") and entry.is_file()
    }
