"""SIGINT, SIGTERM and SIGHUP as a request to stop, honoured between frames and between runs.

A signal that Python turns into an exception at once lands wherever the
interpreter happens to be: inside fmpy's ctypes callbacks (the FMU's logger,
CVode's right-hand side) the exception is printed as a traceback and dropped
by ctypes, and the run goes on or ends in a solver error.  :func:`handling`
installs handlers that only *record* the signal while code runs in a
:func:`deferred` block (the frame loop, where the plant steps); the frame
loop asks :func:`pending` between frames and ends the run there, the log
kept.  Outside a deferred block (building plots, writing a report, waiting
for a sweep's workers) the handler raises :class:`Interrupted` at once; a
second signal raises it even inside a deferred block, so a plant that never
returns cannot hold the command.

:class:`Interrupted` is a :class:`KeyboardInterrupt`: ``except Exception``
blocks let it through, ``finally`` blocks and context managers run, so
unpacked FMUs, child processes and worker pools are cleaned up on the way out.
The exit code of a command that ends this way is ``128 + signal number``
(130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

__all__ = [
    "HANDLED",
    "Interrupted",
    "check",
    "deferred",
    "handling",
    "install_in_worker",
    "pending",
    "reset",
    "signal_name",
]

#: The signals :func:`handling` turns into a stop request: Ctrl-C, ``kill``, and the
#: hang-up a closed terminal or SSH session sends (129).  A hang-up that is ignored when
#: the handlers are installed (``nohup gaavoid ...``) stays ignored.
HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _to_install() -> list[int]:
    """The signals of :data:`HANDLED` to handle now: all but a hang-up ``nohup`` ignores."""
    return [
        s for s in HANDLED if not (s == signal.SIGHUP and signal.getsignal(s) == signal.SIG_IGN)
    ]


def signal_name(signum: int) -> str:
    """``"SIGINT"`` for 2, ``"SIGTERM"`` for 15 (``"signal N"`` for one without a name)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Interrupted(KeyboardInterrupt):
    """The work was stopped by a signal.

    Attributes
    ----------
    signum : int
        The signal number (``signal.SIGINT``, ``signal.SIGTERM``).
    """

    def __init__(self, signum: int, where: str = "") -> None:
        self.signum = int(signum)
        self.where = where
        text = f"interrupted by {signal_name(signum)}"
        super().__init__(f"{text} {where}" if where else text)

    @property
    def exit_code(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM (the shells' convention)."""
        return 128 + self.signum

    def __reduce__(self) -> tuple[Any, ...]:  # pickled back from a worker process
        return (type(self), (self.signum, self.where))


class _State:
    def __init__(self) -> None:
        self.signum: int | None = None
        self.depth = 0  # nesting of deferred blocks
        self.escalate = True  # a second signal raises even in a deferred block


_STATE = _State()


def pending() -> int | None:
    """The signal received and not yet acted on, or ``None``."""
    return _STATE.signum


def check(where: str = "") -> None:
    """Raise :class:`Interrupted` if a signal is pending (between two runs, two stages)."""
    signum = _STATE.signum
    if signum is not None:
        raise Interrupted(signum, where)


def reset() -> None:
    """Forget a pending signal (a new command in the same process)."""
    _STATE.signum = None


def _handler(signum: int, frame: FrameType | None) -> None:
    first = _STATE.signum is None
    if first:
        _STATE.signum = signum
    if _STATE.depth > 0 and (first or not _STATE.escalate):
        return  # the frame loop ends the run at the next frame
    raise Interrupted(signum)


class _Deferred:
    """The context manager :func:`deferred` returns (one object, reentrant, cheap per frame)."""

    __slots__ = ()

    def __enter__(self) -> None:
        _STATE.depth += 1

    def __exit__(self, *exc: object) -> None:
        _STATE.depth -= 1


_DEFERRED = _Deferred()


def deferred() -> _Deferred:
    """A block inside which a first signal is only recorded (see the module docstring)."""
    return _DEFERRED


@contextmanager
def handling() -> Iterator[None]:
    """Install the handlers of :data:`HANDLED` for the block, restore the earlier ones after.

    Outside the main thread (where Python allows no handler) nothing is
    installed and the signals keep their earlier meaning.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    reset()
    earlier = {s: signal.signal(s, _handler) for s in _to_install()}
    try:
        yield
    finally:
        for s, old in earlier.items():
            signal.signal(s, old)
        reset()  # a signal of this block must not end a later run of this process


def install_in_worker() -> None:
    """Install the handlers for the life of a worker process (a sweep's pool worker).

    The whole life of the worker is a deferred block, and a second signal does
    not escalate (a Ctrl-C reaches the worker, then its pool's SIGTERM): the
    task's run ends at its next frame and the task raises :class:`Interrupted`
    to the pool; an idle worker exits at the pool's shutdown.
    """
    if threading.current_thread() is threading.main_thread():
        reset()
        _STATE.depth += 1
        _STATE.escalate = False
        for s in _to_install():
            signal.signal(s, _handler)
