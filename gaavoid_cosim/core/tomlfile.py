"""Reading one TOML configuration file (a scenario, a mapping, a reading) defensively.

Every configuration file the project reads goes through :func:`read_toml`, so
that each way a path can be wrong gets a message saying what it is: missing, a
folder, a named pipe (FIFO) or a device such as ``/dev/zero`` (which would
block or never end), larger than any configuration file, not UTF-8, not TOML,
or nested deeper than any configuration (which would exhaust the parser's
recursion).  The caller wraps the :class:`TomlFileError` into its own error
class (``ScenarioError``, ``MappingError``, ...).
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_DEPTH",
    "MAX_TOML_BYTES",
    "TomlFileError",
    "file_kind",
    "parse_toml",
    "read_toml",
    "regular_file_problem",
]

#: Largest configuration file read, bytes (the project's are under 5 kB).
MAX_TOML_BYTES = 1_000_000

#: Deepest nesting of tables and arrays read (the project's files nest at most 3 deep).
MAX_DEPTH = 32


class TomlFileError(ValueError):
    """A configuration file that cannot be read as TOML; the message names the file.

    Parameters
    ----------
    where : str
        The file (or what the text came from).
    reason : str
        What is wrong, without the file.
    """

    def __init__(self, where: str, reason: str) -> None:
        self.where, self.reason = where, reason
        super().__init__(f"{where}: {reason}")


def file_kind(mode: int) -> str:
    """What a ``st_mode`` is, in words: ``"a folder"``, ``"a named pipe (FIFO)"``, ..."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def regular_file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is not an existing regular file (following links), or None."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "does not exist"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not stat.S_ISREG(mode):
        return f"is {file_kind(mode)}, not a regular file"
    return None


def _depth_problem(data: Any) -> int | None:
    """The depth of ``data`` if it is more than :data:`MAX_DEPTH`, else None."""
    todo: list[tuple[Any, int]] = [(data, 1)]
    while todo:
        item, depth = todo.pop()
        if depth > MAX_DEPTH:
            return depth
        if isinstance(item, dict):
            todo.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            todo.extend((v, depth + 1) for v in item)
    return None


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """Parse TOML text; errors (not TOML, too deep) name ``where``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TomlFileError(where, f"not valid TOML: {exc}") from None
    except RecursionError:
        raise TomlFileError(
            where,
            "not read: its tables or arrays nest too deeply for the TOML parser "
            f"(a configuration nests at most {MAX_DEPTH} levels)",
        ) from None
    depth = _depth_problem(data)
    if depth is not None:
        raise TomlFileError(
            where,
            f"not read: its tables or arrays nest more than {MAX_DEPTH} levels deep "
            "(a configuration nests at most a few)",
        )
    return data


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """Read a TOML configuration file.

    Parameters
    ----------
    path : str or path-like
        The file.
    what : str
        What the file is, for the messages (``"scenario file"``, ``"mapping file"``).

    Returns
    -------
    dict
        The parsed top-level table.

    Raises
    ------
    FileNotFoundError
        The path does not exist (the message names it and ``what``).
    TomlFileError
        It is not a regular file, is larger than :data:`MAX_TOML_BYTES`, cannot
        be read, is not UTF-8 or not TOML, or nests deeper than :data:`MAX_DEPTH`.
    """
    p = Path(path)
    why = regular_file_problem(p)
    if why == "does not exist":
        raise FileNotFoundError(f"{what} {p} does not exist")
    if why is not None:
        raise TomlFileError(str(p), f"{why}; give the path of a {what} (TOML)")
    try:
        with open(p, "rb") as fh:
            raw = fh.read(MAX_TOML_BYTES + 1)
    except OSError as exc:
        raise TomlFileError(str(p), f"cannot read the {what}: {exc.strerror or exc}") from None
    if len(raw) > MAX_TOML_BYTES:
        raise TomlFileError(
            str(p),
            f"larger than the {MAX_TOML_BYTES / 1e6:g} MB a {what} may have (the "
            "project's are a few kB); not read",
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TomlFileError(
            str(p), f"not valid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    return parse_toml(text, str(p))
