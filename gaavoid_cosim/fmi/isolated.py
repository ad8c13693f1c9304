"""A plant FMU in a child process: a crash or a hang of the FMU ends the run, not the caller.

:class:`IsolatedPlant` has the interface of :class:`~gaavoid_cosim.fmi.plant.Plant`
(it is a :class:`~gaavoid_cosim.core.protocols.PlantLike`), but the FMU's
binary is loaded and stepped in a child process of its own.  The caller keeps
everything it computed when the FMU

* **crashes** (a segmentation fault, a bus error, an abort, ``exit()`` from
  inside the binary): the call raises :class:`PlantCrashError` naming the
  signal or the exit code, the stage the child was in (``instantiate``,
  ``initialise``, ``doStep``, ``integration``, ``read outputs``, ``speed
  sensitivity``, ...) and the simulated time;
* **hangs**: every call has a time limit (the *watchdog*:
  :data:`DEFAULT_STEP_TIMEOUT` per step, :data:`DEFAULT_START_TIMEOUT` for
  starting, loading, instantiating and initialising); past it the child is
  killed and the call raises :class:`PlantTimeoutError` naming the stage and
  the step.  A deadline for the whole run (:meth:`IsolatedPlant.set_deadline`,
  set by the frame loop from the run's wall-clock limit) shortens the limit of
  the call in progress.

Everything that does not need the binary -- reading ``modelDescription.xml``,
the mapping, the contract binding, unpacking the archive -- happens in the
caller, as for :class:`~gaavoid_cosim.fmi.plant.Plant`, so the same errors are
raised at construction.  The archive is unpacked once per calling process
(:func:`~gaavoid_cosim.fmi.plant.acquire_extraction`); the child uses that
folder and never owns one, so a crashed child leaves nothing behind.

The child runs in a session (and a process group) of its own: a Ctrl-C at
the terminal reaches the caller only, which ends the run between two frames
(:mod:`gaavoid_cosim.core.interrupt`), and stopping the child ends its whole
group with SIGKILL, so a process the FMU forked does not outlive the run.  On
Linux the child is also a child subreaper: a process the FMU starts and orphans,
even one that leaves the group in a session of its own (``setsid``, a daemon's
double fork), is re-parented to the child instead of init, and is ended with it
-- by the child itself when it quits, by the caller (read from ``/proc``) when
it kills the child.  The groups of children still alive are ended when the
caller exits.

The child is started at the first reset (about half a second: a fresh Python
interpreter) and serves every later run; after a fault it is replaced at the
next reset.  One round trip per frame: a step's reply carries the outputs and
the speed sensitivity at the new state (computed ahead, since the frame loop
asks for it next), each packed as raw doubles.

Protocol (private to this module): messages are ``4-byte length + body`` on
two pipes; the first byte of a body is the operation.  The child also writes
the stage it is in and the simulated time into a small shared memory map, so
that a crash, which leaves no reply, is still reported with its stage.
"""

from __future__ import annotations

import atexit
import math
import mmap
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.mapping import PlantMapping
from gaavoid_cosim.fmi.plant import (
    Plant,
    PlantError,
    PlantLoadError,
    PlantStepError,
)

__all__ = [
    "DEFAULT_START_TIMEOUT",
    "DEFAULT_STEP_TIMEOUT",
    "IsolatedPlant",
    "PlantCrashError",
    "PlantTimeoutError",
    "RunTimeLimitError",
]

#: Seconds one step (or any call but the start) may take before the child is killed.
DEFAULT_STEP_TIMEOUT = 10.0

#: Seconds for loading the FMU in the child, instantiating and initialising it.
DEFAULT_START_TIMEOUT = 60.0

#: Seconds the child's Python may take to start and import its modules, before the
#: FMU is touched: a wall-clock fault guard, apart from ``start_timeout`` so that a
#: loaded machine's slow start-up is never blamed on the plant.
INTERPRETER_TIMEOUT = 120.0

#: Seconds a child is given to quit on its own at close before it is killed.
_QUIT_GRACE = 2.0

_INPUT_NAMES = tuple(contract.INPUTS)
_OUTPUT_NAMES = tuple(contract.OUTPUTS)
_N_IN, _N_OUT = len(_INPUT_NAMES), len(_OUTPUT_NAMES)

# request bodies
_OP_INIT, _OP_RESET_POSE, _OP_STEP, _OP_SENS, _OP_CALL, _OP_QUIT = (
    b"I",
    b"P",
    b"S",
    b"D",
    b"C",
    b"Q",
)
_STEP_REQUEST = struct.Struct(f"<?d{_N_IN}d")  # prefetch the sensitivity?, h, inputs
_SENS_REQUEST = struct.Struct("<d")
_POSE_REQUEST = struct.Struct("<4d?d")  # x0, y0, course0, start_time, prefetch?, h
# reply bodies
_OK, _ERR = b"O", b"E"
_OUTPUTS_REPLY = struct.Struct(f"<{_N_OUT}dBd")  # outputs, sensitivity flag, sensitivity
_SENS_NONE, _SENS_VALUE, _SENS_ERROR, _SENS_NOT_ASKED = 0, 1, 2, 3
_LENGTH = struct.Struct("<I")
# the shared stage record: sequence number, stage code, simulated time
_RECORD = struct.Struct("<QId")

#: Stage names, by the code the child writes.
_STAGES = (
    "start",
    "load",
    "instantiate",
    "initialise",
    "set inputs",
    "doStep",
    "integration",
    "read outputs",
    "speed sensitivity",
    "call",
    "close",
    "waiting",
)
_STAGE_CODE = {name: i for i, name in enumerate(_STAGES)}

#: Errors the child may report, by class name; anything else is a PlantError.
_ERRORS: dict[str, type[PlantError]] = {
    cls.__name__: cls for cls in (PlantError, PlantLoadError, PlantStepError)
}

#: Plant methods the generic call may reach.
_CALLABLE = frozenset(
    {
        "reset",
        "set_inputs",
        "outputs",
        "read",
        "directional_derivative",
        "get_state",
        "set_state",
        "free_state",
    }
)


class PlantCrashError(PlantStepError):
    """The plant's process died: a signal (SIGSEGV, SIGBUS, SIGABRT, ...) or an exit."""


class PlantTimeoutError(PlantStepError):
    """A call to the plant did not return within its time limit; its process was killed."""


class RunTimeLimitError(PlantTimeoutError):
    """The run's wall-clock limit ran out while the plant was busy; its process was killed."""


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(code).name
    except ValueError:
        return f"signal {code}"


# --------------------------------------------------------------------------- framing


def _write_message(fd: int, body: bytes) -> None:
    data = _LENGTH.pack(len(body)) + body
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_message(fd: int) -> bytes | None:
    """One message's body from ``fd``, or None at end of file.

    A message is written with one ``write`` call, so one ``read`` usually
    brings all of it (small messages are atomic on a pipe).
    """
    data = os.read(fd, 65536)
    if len(data) < _LENGTH.size:
        while data and len(data) < _LENGTH.size:
            more = os.read(fd, 65536)
            if not more:
                return None
            data += more
        if not data:
            return None
    need = _LENGTH.size + _LENGTH.unpack_from(data, 0)[0]
    if len(data) < need:
        chunks = [data]
        have = len(data)
        while have < need:
            chunk = os.read(fd, min(need - have, 1 << 20))
            if not chunk:
                return None
            chunks.append(chunk)
            have += len(chunk)
        data = b"".join(chunks)
    return data[_LENGTH.size : need]


# --------------------------------------------------------------------------- the caller's side


#: Process groups of the children started here and not yet ended.
_GROUPS: set[int] = set()


def _end_group(pgid: int) -> None:
    """SIGKILL every process of the group ``pgid`` (none left: nothing to do)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _descendants(pid: int) -> list[int]:
    """Every living descendant of ``pid``, read from ``/proc`` (empty where there is none).

    The plant process is a child subreaper (Linux): a process the FMU started and
    orphaned -- even one that left the group with ``setsid`` -- is re-parented to
    it, not to init, so this finds it.
    """
    found: list[int] = []
    todo = [pid]
    while todo:
        current = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{current}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                with open(f"/proc/{current}/task/{task}/children") as fh:
                    children = [int(c) for c in fh.read().split()]
            except (OSError, ValueError):
                continue
            for child in children:
                if child not in found:
                    found.append(child)
                    todo.append(child)
    return found


def _end_all(pids: Sequence[int]) -> None:
    """Stop, then SIGKILL, each of ``pids`` (stopped first, so none forks meanwhile)."""
    for sig in (signal.SIGSTOP, signal.SIGKILL):
        for pid in pids:
            try:
                os.kill(pid, sig)
            except (ProcessLookupError, PermissionError):
                pass


@atexit.register
def _end_groups() -> None:  # a caller that exits with children alive ends their groups
    for pgid in list(_GROUPS):
        _end_group(pgid)
    _GROUPS.clear()


class _Child:
    """One child process with its pipes, shared stage record and captured output."""

    def __init__(self, env: dict[str, str]) -> None:
        req_r, self.req_w = os.pipe()
        self.rep_r, rep_w = os.pipe()
        self.record_file = tempfile.TemporaryFile()  # unlinked already: nothing to leak
        self.record_file.truncate(mmap.PAGESIZE)
        self.output = tempfile.TemporaryFile()
        cmd = [
            sys.executable,
            "-m",
            "gaavoid_cosim.fmi.isolated",
            str(req_r),
            str(rep_w),
            str(self.record_file.fileno()),
            str(os.getpid()),
        ]
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=self.output,
                stderr=self.output,
                pass_fds=(req_r, rep_w, self.record_file.fileno()),
                env=env,
                start_new_session=True,  # its own group: see the module docstring
            )
            _GROUPS.add(self.proc.pid)
        finally:
            os.close(req_r)
            os.close(rep_w)
        self.record = mmap.mmap(self.record_file.fileno(), mmap.PAGESIZE)
        self.poller = select.poll()
        self.poller.register(self.rep_r, select.POLLIN | select.POLLHUP | select.POLLERR)

    def sequence(self) -> int:
        """How many stages the child has entered (0 while its Python starts)."""
        return int(_RECORD.unpack_from(self.record, 0)[0])

    def stage(self) -> tuple[str, float]:
        """The stage the child last entered and the simulated time then."""
        _, code, t = _RECORD.unpack_from(self.record, 0)
        return (_STAGES[code] if code < len(_STAGES) else "start"), t

    def wait_readable(self, timeout: float) -> bool:
        ms = max(0, int(math.ceil(timeout * 1000.0)))
        return bool(self.poller.poll(ms))

    def last_output(self) -> str:
        """The child's last non-empty line of output (the FMU's, Python's), or ''."""
        try:
            self.output.flush()
            size = self.output.seek(0, os.SEEK_END)
            self.output.seek(max(0, size - 4096))
            tail = self.output.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return ""
        lines = [ln.strip() for ln in tail.splitlines() if ln.strip()]
        return " ".join(lines[-1].split())[:200] if lines else ""

    def kill(self) -> int | None:
        """Kill the child, its group and its descendants, reap the child; its return code."""
        if self.proc.poll() is None:
            # What the FMU started, in the group or out of it (setsid), before the child
            # dies: its orphans would then go to init.
            _end_all(_descendants(self.proc.pid))
            _end_group(self.proc.pid)  # the child leads its group: what the FMU forked too
            try:
                self.proc.kill()
            except OSError:
                pass
        try:
            code = self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - uninterruptible sleep
            return None
        _end_group(self.proc.pid)  # what the child forked as it died
        _GROUPS.discard(self.proc.pid)
        return code

    def close(self) -> None:
        for fd in (self.req_w, self.rep_r):
            try:
                os.close(fd)
            except OSError:
                pass
        self.req_w = self.rep_r = -1
        try:
            self.record.close()
        except (BufferError, ValueError):
            pass
        self.record_file.close()
        self.output.close()


class IsolatedPlant:
    """A plant FMU stepped in a child process, with a watchdog on every call.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    kind, rtol, instance_name, mapping, sensitivity
        As for :class:`~gaavoid_cosim.fmi.plant.Plant`.
    step_timeout : float
        Seconds one step (or any other call) may take, s (> 0).
    start_timeout : float
        Seconds for loading, instantiating and initialising the FMU, s (> 0),
        counted from when the child's Python has started (its own start-up is
        guarded apart, by :data:`INTERPRETER_TIMEOUT`).

    Raises
    ------
    PlantLoadError, MappingError, ContractError
        As :class:`~gaavoid_cosim.fmi.plant.Plant` does, in the caller.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        kind: str = "auto",
        rtol: float = 1e-6,
        instance_name: str = "plant",
        mapping: PlantMapping | str | Path | None = None,
        sensitivity: str = "auto",
        step_timeout: float = DEFAULT_STEP_TIMEOUT,
        start_timeout: float = DEFAULT_START_TIMEOUT,
    ) -> None:
        for name, value in (("step_timeout", step_timeout), ("start_timeout", start_timeout)):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(
                    f"IsolatedPlant: {name} must be a number of seconds, got {value!r}"
                )
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"IsolatedPlant: {name} must be a finite time > 0 s, got {value!r}"
                )
        self._child: _Child | None = None
        self._spec: Plant | None = None
        # Reading, binding and unpacking in the caller: the same errors as Plant.
        spec = Plant(
            path,
            kind=kind,
            rtol=rtol,
            instance_name=instance_name,
            mapping=mapping,
            sensitivity=sensitivity,
        )
        self._spec = spec
        self.path = spec.path
        self.info = spec.info
        self.binding = spec.binding
        self.mapping = spec.mapping
        self.rtol = spec.rtol
        self.step_timeout = float(step_timeout)
        self.start_timeout = float(start_timeout)
        self._init = pickle.dumps(
            {
                "path": str(spec.path),
                "kind": spec.info.kind,
                "rtol": spec.rtol,
                "instance_name": instance_name,
                "mapping": spec.mapping,
                "sensitivity": sensitivity,
                "unzip_dir": spec._unzip_dir,
            }
        )
        self._has_sensitivity = spec.sensitivity_source != "unavailable"
        self._held = [0.0] * _N_IN
        self._time = 0.0
        self._last_h: float | None = None
        self._sens: tuple[float, int, float, str] | None = None  # (h, flag, value, error)
        self._deadline: float | None = None
        self._tainted = False  # a fault happened: replace the child at the next reset
        self._ready = False  # the child holds an initialised instance
        self._closed = False

    # ------------------------------------------------------------------ facts

    @property
    def time(self) -> float:
        """Current simulation time, s."""
        return self._time

    @property
    def sensitivity_source(self) -> str:
        """Where :meth:`speed_sensitivity` takes its number from."""
        assert self._spec is not None
        return self._spec.sensitivity_source

    @property
    def pid(self) -> int | None:
        """Process id of the child (``None`` when none runs)."""
        return self._child.proc.pid if self._child is not None else None

    def has_variable(self, name: str) -> bool:
        """Whether the FMU declares a variable of this name."""
        assert self._spec is not None
        return self._spec.has_variable(name)

    def derivative_name(self, state: str) -> str:
        """Name of the FMU variable that is the time derivative of ``state``."""
        assert self._spec is not None
        return self._spec.derivative_name(state)

    def start_values(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        """FMU start values for a start pose (see :meth:`Plant.start_values`)."""
        assert self._spec is not None
        return self._spec.start_values(x0, y0, course0)

    def set_deadline(self, when: float | None) -> None:
        """End every call at ``when`` (:func:`time.monotonic` seconds) at the latest; None: no end.

        The frame loop sets it from the run's wall-clock limit: a call still
        running then is stopped with :class:`RunTimeLimitError`.
        """
        self._deadline = None if when is None else float(when)

    # -------------------------------------------------------------- lifecycle

    def _environment(self) -> dict[str, str]:
        env = dict(os.environ)
        # The folder holding the gaavoid_cosim package (this file is gaavoid_cosim/fmi/isolated.py).
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env.setdefault("PYTHONUNBUFFERED", "1")
        return env

    def _start(self) -> None:
        self._stop()
        try:
            self._child = _Child(self._environment())
        except OSError as exc:
            raise PlantLoadError(f"{self.path}: cannot start the plant process: {exc}") from exc
        self._tainted = False
        self._await_interpreter()
        self._request(_OP_INIT + self._init, self.start_timeout, "starting the plant process")

    def _await_interpreter(self) -> None:
        """Wait until the child's Python has imported its modules and waits for requests.

        ``start_timeout`` is the FMU's own budget (loading, instantiating): the
        interpreter's start-up, which on a loaded machine can take longer, is
        waited for apart, under the fault guard :data:`INTERPRETER_TIMEOUT`.
        """
        child = self._child
        assert child is not None
        t0 = time.monotonic()
        while child.sequence() == 0:
            if child.proc.poll() is not None:
                raise self._died("starting the plant process")
            if time.monotonic() - t0 > INTERPRETER_TIMEOUT:
                child.kill()
                self._discard()
                raise PlantTimeoutError(
                    f"{self.path}: the plant process's Python did not start within "
                    f"{INTERPRETER_TIMEOUT:g} s (a wall-clock fault guard: the machine may be "
                    "overloaded, or the interpreter cannot import gaavoid_cosim)"
                )
            time.sleep(0.005)

    def _stop(self) -> None:
        child, self._child = self._child, None
        self._ready = False
        self._sens = None
        if child is None:
            return
        if child.proc.poll() is None:
            try:
                _write_message(child.req_w, _OP_QUIT)
                child.proc.wait(timeout=_QUIT_GRACE)
            except (OSError, subprocess.TimeoutExpired):
                pass
        child.kill()
        child.close()

    def close(self) -> None:
        """Stop the child and release the unpacked FMU."""
        if self._closed:
            return
        self._closed = True
        self._stop()
        if self._spec is not None:
            self._spec.close()

    def __enter__(self) -> IsolatedPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ----------------------------------------------------------------- calls

    def _limit(self, timeout: float) -> tuple[float, bool]:
        """The time this call may take, s, and whether the run's deadline sets it."""
        if self._deadline is None:
            return timeout, False
        left = self._deadline - time.monotonic()
        return (left, True) if left < timeout else (timeout, False)

    def _request(self, body: bytes, timeout: float, what: str) -> bytes:
        """Send ``body``, wait for the reply; a crash or a hang raises PlantError."""
        if self._closed:
            raise PlantError(f"{self.path}: the plant is closed")
        child = self._child
        if child is None:
            raise PlantError(f"{self.path}: call reset() before stepping the plant")
        limit, by_deadline = self._limit(timeout)
        if limit <= 0:
            raise RunTimeLimitError(
                f"{self.path}: the run's wall-clock limit ran out before {what}"
            )
        t_call = time.monotonic()
        try:
            _write_message(child.req_w, body)
        except OSError:
            raise self._died(what) from None
        if not child.wait_readable(limit):
            raise self._hung(what, limit, time.monotonic() - t_call, by_deadline)
        try:
            reply = _read_message(child.rep_r)
        except OSError:
            reply = None
        if reply is None:
            raise self._died(what)
        if reply[:1] == _ERR:
            cls_name, message = pickle.loads(reply[1:])
            self._tainted = True
            raise _ERRORS.get(cls_name, PlantError)(message)
        return reply[1:]

    def _died(self, what: str) -> PlantCrashError:
        child = self._child
        assert child is not None
        stage, t = child.stage()
        code = child.kill()
        tail = child.last_output()
        self._discard()
        if code is None:
            how = "stopped answering and could not be reaped"
        elif code < 0:
            how = f"crashed ({_signal_name(-code)})"
        else:
            how = f"exited with code {code}"
        where = "while starting" if stage == "start" else f"in stage {stage!r}"
        detail = f"; last output: {tail}" if tail else ""
        return PlantCrashError(
            f"{self.path}: the plant process {how} {where} at t = {t:g} s ({what}){detail}"
        )

    def _hung(self, what: str, limit: float, waited: float, by_deadline: bool) -> PlantTimeoutError:
        child = self._child
        assert child is not None
        stage, t = child.stage()
        child.kill()
        self._discard()
        where = "while starting" if stage == "start" else f"in stage {stage!r}"
        if by_deadline:
            return RunTimeLimitError(
                f"{self.path}: the run's wall-clock limit ran out after the plant had been busy "
                f"{waited:.3g} s {where} at t = {t:g} s ({what}); the plant process was stopped"
            )
        return PlantTimeoutError(
            f"{self.path}: the plant did not answer within {limit:g} s {where} at t = {t:g} s "
            f"({what}); it hangs, and its process was stopped (limit: step_timeout / "
            "start_timeout)"
        )

    def _discard(self) -> None:
        child, self._child = self._child, None
        self._ready = False
        self._sens = None
        self._tainted = True
        if child is not None:
            child.close()

    def _require_ready(self) -> None:
        if self._closed:
            raise PlantError(f"{self.path}: the plant is closed")
        if not self._ready:
            raise PlantError(f"{self.path}: call reset() before stepping the plant")

    def _take_outputs(self, payload: bytes, h: float | None) -> dict[str, float]:
        *values, flag, sens = _OUTPUTS_REPLY.unpack_from(payload, 0)
        error = payload[_OUTPUTS_REPLY.size :].decode("utf-8", "replace") if flag == 2 else ""
        self._sens = None if flag == _SENS_NOT_ASKED or h is None else (h, flag, sens, error)
        return dict(zip(_OUTPUT_NAMES, values, strict=True))

    def reset_pose(
        self, x0: float, y0: float, course0: float, start_time: float = 0.0
    ) -> dict[str, float]:
        """Reset to a start pose at rest and check it got there (see :meth:`Plant.reset_pose`)."""
        self._begin_reset()
        h = self._last_h
        prefetch = h is not None and self._has_sensitivity
        body = _OP_RESET_POSE + _POSE_REQUEST.pack(
            float(x0), float(y0), float(course0), float(start_time), prefetch, h or 0.0
        )
        self._time = float(start_time)
        out = self._take_outputs(self._request(body, self.start_timeout, "reset"), h)
        self._held = [0.0] * _N_IN
        self._ready = True
        return out

    def reset(
        self, start_values: Mapping[str, float] | None = None, start_time: float = 0.0
    ) -> dict[str, float]:
        """A fresh instance with start values, initialised (see :meth:`Plant.reset`)."""
        self._begin_reset()
        self._time = float(start_time)
        out = self._call_remote(
            "reset", (dict(start_values or {}), float(start_time)), self.start_timeout
        )
        self._held = [0.0] * _N_IN
        self._ready = True
        return out

    def _begin_reset(self) -> None:
        if self._closed:
            raise PlantError(f"{self.path}: the plant is closed")
        self._ready = False
        self._sens = None
        if self._child is None or self._tainted or self._child.proc.poll() is not None:
            self._start()

    def _check_inputs(self, inputs: Mapping[str, float]) -> None:
        for name, value in inputs.items():
            if name not in contract.INPUTS:
                raise PlantStepError(
                    f"{self.path}: {name!r} is not a contract input "
                    f"(inputs: {', '.join(_INPUT_NAMES)})"
                )
            value = float(value)
            if not math.isfinite(value):
                raise PlantStepError(
                    f"{self.path}: input {name} is {value} at t = {self._time:g} s"
                )
            self._held[_INPUT_NAMES.index(name)] = value

    def set_inputs(self, inputs: Mapping[str, float]) -> None:
        """Set contract inputs; those not given keep their held value."""
        self._require_ready()
        self._check_inputs(inputs)
        self._call_remote("set_inputs", (dict(zip(_INPUT_NAMES, self._held, strict=True)),))

    def step(self, h: float, inputs: Mapping[str, float] | None = None) -> dict[str, float]:
        """Advance one communication step with the inputs held (see :meth:`Plant.step`)."""
        self._require_ready()
        if not (h > 0 and math.isfinite(h)):
            raise PlantStepError(f"{self.path}: communication step must be > 0 s, got {h}")
        if inputs:
            self._check_inputs(inputs)
        h = float(h)
        body = _OP_STEP + _STEP_REQUEST.pack(self._has_sensitivity, h, *self._held)
        t0 = self._time
        payload = self._request(body, self.step_timeout, f"step from t = {t0:g} s to {t0 + h:g} s")
        self._time = t0 + h
        self._last_h = h
        return self._take_outputs(payload, h)

    def outputs(self) -> dict[str, float]:
        """The contract outputs now (contract units)."""
        self._require_ready()
        return self._call_remote("outputs", ())

    def speed_sensitivity(self, h: float) -> float | None:
        """One-step speed sensitivity, (m/s)/(N.m), or None (as :meth:`Plant.speed_sensitivity`)."""
        if not self._has_sensitivity:
            return None
        self._require_ready()
        cached, self._sens = self._sens, None
        if cached is None or cached[0] != h:
            payload = self._request(
                _OP_SENS + _SENS_REQUEST.pack(float(h)),
                self.step_timeout,
                f"speed sensitivity at t = {self._time:g} s",
            )
            flag, value = struct.unpack_from("<Bd", payload, 0)
            error = payload[9:].decode("utf-8", "replace")
        else:
            _, flag, value, error = cached
        if flag == _SENS_ERROR:
            self._tainted = True
            raise PlantStepError(error)
        return None if flag == _SENS_NONE else float(value)

    def read(self, names: Sequence[str]) -> list[float]:
        """Current values of FMU variables by their own names (no mapping applied)."""
        self._require_ready()
        return self._call_remote("read", (list(names),))

    def directional_derivative(
        self, unknowns: Sequence[str], knowns: Sequence[str], seed: Sequence[float]
    ) -> list[float]:
        """FMU directional derivative by variable names (as in :class:`Plant`)."""
        self._require_ready()
        return self._call_remote(
            "directional_derivative", (list(unknowns), list(knowns), list(seed))
        )

    def get_state(self) -> Any:
        """Save the FMU state in the child; an opaque handle."""
        self._require_ready()
        return ("isolated-state", self._call_remote("get_state", ()), self._time, list(self._held))

    def set_state(self, state: Any) -> None:
        """Restore a state saved by :meth:`get_state`."""
        self._require_ready()
        _, handle, t, held = state
        self._call_remote("set_state", (handle,))
        self._time, self._held, self._sens = t, list(held), None

    def free_state(self, state: Any) -> None:
        """Release a state saved by :meth:`get_state`."""
        if self._child is not None and self._ready:
            self._call_remote("free_state", (state[1],))

    def _call_remote(self, method: str, args: tuple, timeout: float | None = None) -> Any:
        payload = self._request(
            _OP_CALL + pickle.dumps((method, args)),
            self.step_timeout if timeout is None else timeout,
            f"{method} at t = {self._time:g} s",
        )
        self._sens = None
        return pickle.loads(payload)


# --------------------------------------------------------------------------- the child's side


def _watch_parent(parent: int) -> None:
    """Exit when the process that started this one is gone (even while an FMU call hangs)."""

    def loop() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=loop, daemon=True, name="watch-parent").start()
    if sys.platform.startswith("linux"):
        try:  # and let the kernel kill this process when the parent dies
            import ctypes

            libc = ctypes.CDLL(None)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            # PR_SET_CHILD_SUBREAPER: a process the FMU starts and orphans (a daemon,
            # even one in a session of its own) becomes this process's child, so the
            # caller finds and ends it with this one.
            libc.prctl(36, 1)
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent:
            os._exit(70)


def _child_main(argv: Sequence[str]) -> int:  # pragma: no cover - runs in the child
    req_fd, rep_fd, record_fd, parent = (int(a) for a in argv[:4])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the caller's to handle
    _watch_parent(parent)
    record = mmap.mmap(record_fd, mmap.PAGESIZE)
    seq = [0]
    plant: Plant | None = None
    states: dict[int, Any] = {}

    def stage(name: str) -> None:
        seq[0] += 1
        _RECORD.pack_into(record, 0, seq[0], _STAGE_CODE[name], plant.time if plant else 0.0)

    def error(exc: BaseException) -> bytes:
        if isinstance(exc, PlantError):
            name = type(exc).__name__ if type(exc).__name__ in _ERRORS else "PlantError"
            return _ERR + pickle.dumps((name, str(exc)))
        where = plant.path if plant is not None else "the plant"
        return _ERR + pickle.dumps(
            ("PlantError", f"{where}: unexpected {type(exc).__name__} in the plant process: {exc}")
        )

    def outputs_reply(out: Mapping[str, float], prefetch: bool, h: float) -> bytes:
        flag, value, tail = _SENS_NOT_ASKED, 0.0, b""
        if prefetch and plant is not None:
            try:
                sens = plant.speed_sensitivity(h)
            except Exception as exc:  # noqa: BLE001 - reported when the caller asks for it
                flag, tail = _SENS_ERROR, _message(exc).encode()
            else:
                flag, value = (_SENS_NONE, 0.0) if sens is None else (_SENS_VALUE, sens)
        values = [out[n] for n in _OUTPUT_NAMES]
        return _OK + _OUTPUTS_REPLY.pack(*values, flag, value) + tail

    def _message(exc: BaseException) -> str:
        if isinstance(exc, PlantError):
            return str(exc)
        return f"{plant.path if plant else 'the plant'}: unexpected {type(exc).__name__}: {exc}"

    stage("start")
    while True:
        stage("waiting")
        body = _read_message(req_fd)
        if body is None:
            break
        op, rest = body[:1], body[1:]
        try:
            if op == _OP_STEP:
                prefetch, h, *values = _STEP_REQUEST.unpack(rest)
                assert plant is not None
                out = plant.step(h, dict(zip(_INPUT_NAMES, values, strict=True)))
                reply = outputs_reply(out, prefetch, h)
            elif op == _OP_SENS:
                assert plant is not None
                (h,) = _SENS_REQUEST.unpack(rest)
                try:
                    sens = plant.speed_sensitivity(h)
                except Exception as exc:  # noqa: BLE001
                    reply = _OK + struct.pack("<Bd", _SENS_ERROR, 0.0) + _message(exc).encode()
                else:
                    flag = _SENS_NONE if sens is None else _SENS_VALUE
                    reply = _OK + struct.pack("<Bd", flag, sens or 0.0)
            elif op == _OP_RESET_POSE:
                assert plant is not None
                x0, y0, c0, t0, prefetch, h = _POSE_REQUEST.unpack(rest)
                out = plant.reset_pose(x0, y0, c0, t0)
                reply = outputs_reply(out, prefetch, h)
            elif op == _OP_CALL:
                assert plant is not None
                method, args = pickle.loads(rest)
                if method not in _CALLABLE:
                    raise PlantError(f"{plant.path}: {method!r} cannot be called")
                if method == "get_state":
                    saved = plant.get_state()
                    states[id(saved)] = saved
                    result: Any = id(saved)
                elif method in ("set_state", "free_state"):
                    getattr(plant, method)(states[args[0]])
                    if method == "free_state":
                        states.pop(args[0], None)
                    result = None
                else:
                    stage("call")
                    result = getattr(plant, method)(*args)
                reply = _OK + pickle.dumps(result)
            elif op == _OP_INIT:
                job = pickle.loads(rest)
                stage("load")
                plant = Plant(
                    job["path"],
                    kind=job["kind"],
                    rtol=job["rtol"],
                    instance_name=job["instance_name"],
                    mapping=job["mapping"],
                    sensitivity=job["sensitivity"],
                    unzip_dir=job["unzip_dir"],
                )
                plant.stage_hook = stage
                reply = _OK
            elif op == _OP_QUIT:
                break
            else:
                raise PlantError(f"unknown request {op!r}")
        except Exception as exc:  # noqa: BLE001 - every fault goes back to the caller
            reply = error(exc)
        _write_message(rep_fd, reply)
    stage("close")
    if plant is not None:
        plant.close()
    _end_all(_descendants(os.getpid()))  # what the FMU started and left running
    return 0


if __name__ == "__main__":  # pragma: no cover - the child process
    sys.exit(_child_main(sys.argv[1:]))
