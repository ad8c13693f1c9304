"""An output folder that one run owns: a lock for its life, a manifest, files renamed into place.

``gaavoid run``, ``simulate`` and ``sweep`` write into a folder through an
:class:`OutputFolder`:

* **Lock.** The folder's lock file ``.gaavoid.lock`` is held with
  ``flock`` for the whole command, and holds the holder's process id, command
  line and start time.  A second command into the same folder is refused at
  once, naming the holder; the lock ends with the holding process (also on
  SIGKILL: the kernel drops it), and the file is removed by a clean end.
* **Manifest.** ``manifest.json`` names the command line, the kind of run
  (``run``, ``simulate``, ``sweep``), its state and its files.  It says
  ``"incomplete"`` from the start of the run until the run ends; it then says
  ``"complete"``, ``"failed"`` (the run ended on a fault, its outputs are
  those of the frames before it) or ``"interrupted"`` (a signal stopped it).
  A manifest that still says ``"incomplete"`` with no lock held is a run that
  died (SIGKILL, power loss) or whose disk filled up.
* **One run per folder.** A folder that holds anything -- another run's
  files, or files gaavoid did not write -- is refused unless the caller says
  to replace the earlier run (``--overwrite``).  Replacing removes the files
  the earlier manifest names and the files this kind of run writes; files
  gaavoid did not write are never removed (the new manifest does not name
  them).
* **Renamed into place.** Whole files (metrics, plots, GIFs, the rewritten
  log) are written under a temporary name ``.partial-PID-NAME`` and renamed
  onto their name with ``os.replace`` (:func:`written`): a reader sees the
  old file or the new one, never half of one.  The per-frame log is the
  exception: it is streamed to its own name so that a crash keeps every
  frame, and the lock and the manifest's state say whether it is whole.
* **Full disk.** A write that fails (``ENOSPC``, ``EDQUOT``, a read-only
  folder) raises :class:`OutputWriteError` naming the file; the temporary
  file is removed, the earlier file stays, and the manifest says
  ``"incomplete"``.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shlex
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "FolderBusyError",
    "FolderTakenError",
    "OutputFolder",
    "OutputWriteError",
    "read_manifest",
    "written",
]

#: The lock file of a folder in use (removed when the holder ends cleanly).
LOCK_NAME = ".gaavoid.lock"
#: The manifest of the run a folder holds.
MANIFEST_NAME = "manifest.json"
#: ``format`` of a manifest.
FORMAT = "gaavoid-output-folder"
#: Temporary names of files being written start with this.
PARTIAL_PREFIX = ".partial-"

#: What a manifest's ``state`` may say.
State = Literal["incomplete", "complete", "failed", "interrupted"]

#: What to do with a folder that already holds files.
Earlier = Literal["refuse", "replace", "keep"]


class OutputFolderError(OSError):
    """The output folder cannot be used (its message says why and what to do)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class FolderBusyError(OutputFolderError):
    """Another process holds the folder's lock."""


class FolderTakenError(OutputFolderError):
    """The folder holds another run's files (or files gaavoid did not write)."""


class OutputWriteError(OutputFolderError):
    """A file of the run could not be written (a full disk, a read-only folder)."""

    def __init__(self, path: Path, exc: OSError) -> None:
        reason = exc.strerror or str(exc)
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            reason = f"{reason} (the disk or the quota is full)"
        super().__init__(f"cannot write {path}: {reason}")
        self.path = path
        self.errno = exc.errno


def _partial_name(path: Path) -> Path:
    return path.with_name(f"{PARTIAL_PREFIX}{os.getpid()}-{path.name}")


@contextmanager
def written(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` when the block ends without error.

    The temporary name keeps the suffix (a plot writer picks its format from
    it).  On any error the temporary file is removed and ``path`` is left as
    it was; an ``OSError`` becomes :class:`OutputWriteError` naming ``path``.

    Yields
    ------
    pathlib.Path
        Where the block writes.
    """
    final = Path(path)
    tmp = _partial_name(final)
    try:
        yield tmp
        os.replace(tmp, final)
    except OutputWriteError:
        _remove(tmp)
        raise
    except OSError as exc:
        _remove(tmp)
        raise OutputWriteError(final, exc) from None
    except BaseException:
        _remove(tmp)
        raise


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        pass  # a temporary file that cannot be removed is named by its prefix


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of ``folder``, or ``None`` (none, or not one gaavoid wrote)."""
    try:
        data = json.loads((Path(folder) / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == FORMAT else None


def _holder(fd: int) -> str:
    """The lock holder as its lock file describes it."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 65536).decode("utf-8", "replace"))
        return f"pid {data['pid']}, started {data['started']}: {data['command']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not written its name yet"


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


class OutputFolder:
    """One run's hold on its output folder (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The folder; created if missing.
    kind : str
        The kind of run (``"run"``, ``"simulate"``, ``"sweep"``), written in the manifest.
    produces : sequence of str
        Glob patterns of the files this kind of run writes (removed on ``replace``).
    earlier : {"refuse", "replace", "keep"}
        A folder that already holds files: refuse it (naming them), remove the
        earlier run's files, or keep them (a sweep resumed into its own folder:
        the earlier manifest must be of the same kind).
    flag : str
        The option that named the folder, for the messages.
    command : sequence of str, optional
        The command line to record (default ``sys.argv``).
    manifest : bool
        False: the lock only -- no check of what the folder holds and no
        manifest (a report, which regenerates its folder in place).

    Raises
    ------
    FolderBusyError, FolderTakenError, OutputFolderError
        From :meth:`open` (and ``with``): the folder is in use, holds another
        run, or cannot be created or written.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        kind: str,
        produces: Sequence[str] = (),
        *,
        earlier: Earlier = "refuse",
        flag: str = "--out",
        command: Sequence[str] | None = None,
        manifest: bool = True,
    ) -> None:
        if earlier not in ("refuse", "replace", "keep"):
            raise ValueError(f"earlier must be 'refuse', 'replace' or 'keep', got {earlier!r}")
        self.path = Path(path)
        self.kind = kind
        self.produces = tuple(produces)
        self.earlier: Earlier = earlier
        self.flag = flag
        argv = list(sys.argv if command is None else command)
        if argv and command is None:
            argv[0] = Path(argv[0]).name  # "gaavoid", not the path of the script
        self.command = shlex.join(argv) if argv else "(python)"
        self.started = _now()
        self.files: list[str] = []
        self.state: State = "incomplete"
        self.error: str | None = None
        #: Files of the folder gaavoid did not write, left in place by ``replace``.
        self.kept: list[str] = []
        self.manifest = bool(manifest)
        self._fd: int | None = None

    # ------------------------------------------------------------------ lock
    def open(self) -> OutputFolder:
        """Take the lock, check what the folder holds, write the manifest ``incomplete``."""
        out, flag = self.path, self.flag
        if str(out) == "":
            raise OutputFolderError(f"{flag}: the folder name is empty")
        if out.is_symlink() and not out.exists():
            raise OutputFolderError(
                f"{flag}: {out} is a symbolic link to {os.readlink(out)!r}, which does not "
                f"resolve to a folder (missing, or a loop of links); remove the link or "
                f"give another --out"
            )
        if out.exists() and not out.is_dir():
            raise OutputFolderError(f"{flag}: {out} exists and is not a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputFolderError(
                f"{flag}: cannot write to {out}: {exc.strerror or exc}"
            ) from None
        self._lock()
        if not self.manifest:
            return self
        try:
            self._clear()
            self._write_manifest()
        except BaseException:
            self._unlock(remove=True)
            raise
        return self

    def _lock(self) -> None:
        lock = self.path / LOCK_NAME
        for _ in range(20):  # the holder may remove the file between our open and our flock
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputFolderError(
                    f"{self.flag}: cannot write to {self.path}: {exc.strerror or exc}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise FolderBusyError(
                    f"{self.flag}: {self.path} is in use by another gaavoid command ({holder}); "
                    f"wait for it to end, or give another {self.flag}"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # we locked a file its holder had just removed: try again
                os.close(fd)
                continue
            self._fd = fd
            record = {"pid": os.getpid(), "started": self.started, "command": self.command}
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
            except OSError as exc:
                self._unlock(remove=True)
                raise OutputWriteError(lock, exc) from None
            return
        raise OutputFolderError(f"{self.flag}: cannot lock {lock}: it keeps being replaced")

    def _unlock(self, *, remove: bool) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        if remove:
            _remove(self.path / LOCK_NAME)  # while still held: nobody locks a removed file
        os.close(fd)

    # ---------------------------------------------------------------- content
    def _ours(self, manifest: dict[str, Any] | None) -> set[Path]:
        """The files of the folder an earlier gaavoid run wrote (its manifest, known patterns)."""
        out = self.path
        own = {p for pattern in self.produces for p in out.glob(pattern)}
        own |= set(out.glob(PARTIAL_PREFIX + "*"))
        if manifest is not None:
            own.add(out / MANIFEST_NAME)
            files = manifest.get("files")
            for name in files if isinstance(files, list) else ():
                if isinstance(name, str) and "/" not in name and name not in ("", ".", ".."):
                    own.add(out / name)
        return {p for p in own if p.exists() or p.is_symlink()}

    def _clear(self) -> None:
        out, flag = self.path, self.flag
        entries = sorted(p for p in out.iterdir() if p.name != LOCK_NAME)
        if not entries:
            return
        manifest = read_manifest(out)
        ours = self._ours(manifest)
        others = [p for p in entries if p not in ours]
        if self.earlier == "keep":
            kind = manifest.get("kind") if manifest is not None else self.kind
            if kind == self.kind and not others:
                self.add(p for p in ours if p.name != MANIFEST_NAME)
                return
            self.earlier = "refuse"
        if self.earlier == "refuse":
            shown = ", ".join(p.name for p in entries[:3]) + (", ..." if len(entries) > 3 else "")
            if manifest is not None:
                by = f"; written by `{manifest.get('command', '?')}`"
                what = f"the outputs of a run ({shown}{by}, {manifest.get('state', '?')})"
            elif ours:
                what = f"the outputs of a run ({shown})"
            else:
                what = f"files gaavoid did not write ({shown})"
            raise FolderTakenError(
                f"{flag}: {out} already holds {what}; pass --overwrite to replace them, or "
                f"give another {flag} (an empty or new folder)"
            )
        for old in sorted(ours):
            try:
                old.unlink()
            except IsADirectoryError:
                raise FolderTakenError(
                    f"{flag}: {old} is a folder where a file of the earlier run was; remove it "
                    f"or give another {flag}"
                ) from None
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise OutputFolderError(
                    f"{flag}: cannot remove {old}: {exc.strerror or exc}"
                ) from None
        if self.earlier == "replace" and others:
            # Files gaavoid did not write stay; this run's manifest does not name them.
            self.kept = [p.name for p in others]

    # --------------------------------------------------------------- manifest
    def add(self, paths: Iterable[str | os.PathLike[str]]) -> None:
        """Name files of the folder in the manifest (written at :meth:`finish`)."""
        for p in paths:
            name = Path(p).name
            if name not in self.files:
                self.files.append(name)

    def _record(self) -> dict[str, Any]:
        files = [n for n in self.files if (self.path / n).exists()]
        return {
            "format": FORMAT,
            "version": 1,
            "kind": self.kind,
            "command": self.command,
            "pid": os.getpid(),
            "started": self.started,
            "finished": None if self.state == "incomplete" else _now(),
            "state": self.state,
            "error": self.error,
            "files": files,
        }

    def _write_manifest(self) -> None:
        if not self.manifest:
            return
        with written(self.path / MANIFEST_NAME) as tmp:
            tmp.write_text(json.dumps(self._record(), indent=2) + "\n", encoding="utf-8")

    def finish(self, state: State, error: str | None = None) -> None:
        """Write the manifest with the run's end ``state`` (and the error that ended it)."""
        self.state, self.error = state, error
        self._write_manifest()

    def close(self) -> None:
        """Release the lock (the manifest stays as last written)."""
        self._unlock(remove=True)

    def __enter__(self) -> OutputFolder:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc is not None and self.state == "incomplete":
                from gaavoid_cosim.core.interrupt import Interrupted

                # A signal: interrupted.  A write that failed (a full disk): incomplete, since
                # the manifest may not be writable either.  Any other error ended the run.
                state: State = (
                    "interrupted"
                    if isinstance(exc, Interrupted)
                    else "incomplete"
                    if isinstance(exc, OSError)
                    else "failed"
                )
                try:
                    self.finish(state, str(exc) or type(exc).__name__)
                except OSError:
                    pass  # a full disk: the manifest on disk already says "incomplete"
        finally:
            self.close()
