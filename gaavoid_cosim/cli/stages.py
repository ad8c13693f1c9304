"""Stage lines on stderr for the slow parts of a command: a first run talks, later runs are quiet.

The first ``gaavoid run`` after installing builds the reference plant's FMU
and compiles the controllers with numba; later runs load both in
milliseconds.  A :class:`StageReporter` says what the command is doing while
such a stage is slow, and says nothing when it is fast:

* a stage opened with ``when="now"`` speaks at once (:func:`prepare_run` opens
  its compile stages so when numba's cache index lacks them, see
  :func:`cache_is_cold`);
* one opened with ``when="compile"`` announces itself the moment numba
  starts compiling inside it (a load from numba's cache compiles nothing and
  prints nothing);
* one opened with ``when="slow"`` announces itself once it has lasted
  :attr:`StageReporter.announce_after` seconds (the FMU build: the check that
  an FMU is up to date takes milliseconds);
* one opened with ``talkative=True`` (writing the plots, which takes seconds
  on every run) speaks only once an earlier stage of the same command has
  spoken, i.e. on a first run.

While an announced stage lasts, a background thread adds a line whenever
nothing was written for :attr:`StageReporter.beat` seconds, naming the
function numba is compiling when there is one; a stage that spoke ends with
the time it took.  Every line starts with ``gaavoid:``.

:func:`prepare_run` is ``gaavoid run``'s first stage: the FMU build in a
thread, the controllers compiled in this process and the planner in a second
one.  :func:`timeline` (``python -m gaavoid_cosim.cli.stages --fresh-cache --
COMMAND``) measures a command's silences: when each line it writes arrives.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

__all__ = [
    "NOTES",
    "PREFIX",
    "Stage",
    "StageReporter",
    "Timeline",
    "cache_is_cold",
    "prepare_run",
    "timeline",
]

#: The start of every stage line.
PREFIX = "gaavoid: "

#: How a stage decides to speak (see the module docstring).
When = Literal["now", "slow", "compile"]


@dataclass
class Stage:
    """One open stage of a :class:`StageReporter` (mutable: it is the reporter's bookkeeping).

    Attributes
    ----------
    text : str
        What the command is doing, e.g. ``"compiling the paper planner"``.
    note : str
        Said in parentheses on the announcing line (expected cost), or empty.
    when : {"now", "slow", "compile"}
        What makes the stage speak.
    talkative : bool
        Speak only when an earlier stage spoke.
    start : float
        ``time.perf_counter()`` when the stage opened, s.
    after : float
        A ``when="slow"`` stage speaks once it has lasted this long, s.
    announced : bool
        The announcing line was written.
    detail : str
        The function numba compiles now (its name), or empty.
    """

    text: str
    note: str
    when: When
    talkative: bool
    start: float
    after: float
    announced: bool = False
    detail: str = field(default="")

    def elapsed(self) -> float:
        """Seconds since the stage opened."""
        return time.perf_counter() - self.start


class StageReporter:
    """Writes stage lines for the slow stages of one command (see the module docstring).

    Parameters
    ----------
    stream : text stream, optional
        Where the lines go (default ``sys.stderr``, looked up when writing).
    enabled : bool
        False: write nothing (``--no-progress``).
    announce_after : float
        A ``when="slow"`` stage speaks after this long, s (> 0).
    beat : float
        While an announced stage lasts, the longest time without a line, s (> 0).

    Raises
    ------
    ValueError
        ``announce_after`` or ``beat`` is not a positive finite number.
    """

    def __init__(
        self,
        stream: TextIO | None = None,
        *,
        enabled: bool = True,
        announce_after: float = 0.3,
        beat: float = 1.2,
    ) -> None:
        for name, value in (("announce_after", announce_after), ("beat", beat)):
            if not (0.0 < value < float("inf")):
                raise ValueError(f"StageReporter.{name} must be > 0 s and finite, got {value!r}")
        self._stream = stream
        self.enabled = bool(enabled)
        self.announce_after = float(announce_after)
        self.beat = float(beat)
        #: An earlier stage of this command spoke (so ``talkative`` stages speak too).
        self.spoke = False
        self._open: list[Stage] = []
        self._lock = threading.RLock()
        self._last_line = time.perf_counter()
        self._wake = threading.Event()
        self._ticker: threading.Thread | None = None

    # ------------------------------------------------------------------ lines
    def write(self, text: str) -> None:
        """Write one line ``gaavoid: <text>`` now (when enabled)."""
        if not self.enabled:
            return
        with self._lock:
            stream = self._stream if self._stream is not None else sys.stderr
            stream.write(f"{PREFIX}{text}\n")
            stream.flush()
            self._last_line = time.perf_counter()

    def say(self, text: str) -> None:
        """Write ``text`` as a line only when an earlier stage spoke (a first run)."""
        if self.spoke:
            self.write(text)

    def _announce(self, stage: Stage) -> None:
        with self._lock:
            if stage.announced:
                return
            stage.announced = True
            self.spoke = True
            note = f" ({stage.note})" if stage.note else ""
            self.write(f"{stage.text}{note}...")

    # ----------------------------------------------------------------- stages
    @contextmanager
    def stage(
        self,
        text: str,
        *,
        note: str = "",
        when: When = "slow",
        talkative: bool = False,
        after: float | None = None,
        names: bool = False,
    ) -> Iterator[Stage]:
        """A stage of the command, open for the ``with`` block.

        Parameters
        ----------
        text : str
            What the command does in it, e.g. ``"building the reference plant FMU"``.
        note : str
            Said in parentheses when the stage speaks, e.g. the expected cost.
        when : {"now", "slow", "compile"}
            ``"now"``: speak at once; ``"slow"``: after :attr:`announce_after`
            seconds; ``"compile"``: when numba starts compiling in it.
        talkative : bool
            Speak only if an earlier stage of this command spoke.
        after : float, optional
            ``when="slow"``: speak after this long, s (default
            :attr:`announce_after`).
        names : bool
            Name the function numba compiles in the stage's lines (always so
            for ``when="compile"``); for stages that compile in this process.

        Yields
        ------
        Stage
            The open stage.
        """
        if when not in ("now", "slow", "compile"):
            raise ValueError(f"when must be 'now', 'slow' or 'compile', got {when!r}")
        wait = self.announce_after if after is None else float(after)
        if not (0.0 < wait < float("inf")):
            raise ValueError(f"after must be > 0 s and finite, got {after!r}")
        stage = Stage(text, note, when, bool(talkative), time.perf_counter(), wait)
        with self._lock:
            self._open.append(stage)
            if when == "now" and (self.spoke or not talkative):
                self._announce(stage)
        self._start_ticker()
        listener = _compile_listener(self, stage) if when == "compile" or names else None
        try:
            if listener is None:
                yield stage
            else:
                from numba.core import event

                with event.install_listener("numba:compile", listener):
                    yield stage
        finally:
            with self._lock:
                self._open.remove(stage)
                if stage.announced:
                    self.write(f"  {stage.text}: done in {stage.elapsed():.1f} s")

    def _may_speak(self, stage: Stage) -> bool:
        return not stage.talkative or self.spoke

    # ----------------------------------------------------------------- ticker
    def _start_ticker(self) -> None:
        with self._lock:
            if self._ticker is not None or not self.enabled:
                return
            self._ticker = threading.Thread(target=self._tick, name="gaavoid-stages", daemon=True)
            self._ticker.start()

    def _tick(self) -> None:
        while not self._wake.wait(0.05):
            with self._lock:
                now = time.perf_counter()
                for stage in self._open:
                    if (
                        not stage.announced
                        and stage.when == "slow"
                        and self._may_speak(stage)
                        and stage.elapsed() >= stage.after
                    ):
                        self._announce(stage)
                spoken = [s for s in self._open if s.announced]
                if spoken and now - self._last_line >= self.beat:
                    stage = spoken[-1]
                    what = f" (now {stage.detail})" if stage.detail else ""
                    self.write(f"  still {stage.text}{what}: {stage.elapsed():.0f} s")

    def close(self) -> None:
        """Stop the background thread (idempotent)."""
        self._wake.set()
        ticker, self._ticker = self._ticker, None
        if ticker is not None:
            ticker.join(timeout=1.0)

    def __enter__(self) -> StageReporter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _compile_listener(reporter: StageReporter, stage: Stage) -> Any:
    """A numba listener of compile events: the first makes ``stage`` speak, each names a function.

    numba fires these events only when it compiles, never when it loads a
    function from its cache.
    """
    from numba.core import event

    class CompileListener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            data = ev.data if isinstance(ev.data, dict) else {}
            func = getattr(data.get("dispatcher"), "py_func", None)
            with reporter._lock:
                # numba's own overloads (named impl, <lambda>, ...) compile inside
                # the package's functions: the package's function is the one named.
                if str(getattr(func, "__module__", "")).startswith("gaavoid_cosim"):
                    stage.detail = str(getattr(func, "__name__", ""))
                if reporter._may_speak(stage):
                    reporter._announce(stage)

        def on_end(self, ev: event.Event) -> None:
            pass

    return CompileListener()


# ------------------------------------------------------------------ gaavoid run

#: What the first run's stages cost: the CPU time each took here, which is about their wall
#: time on a quiet machine (docs/planner.md, section Speed).
NOTES = {
    "fmu": "when missing or stale, about 2 s",
    "controllers": "speed PID, steering, filter, world; once after installing, about 6 s",
    "paper": "once after installing, about 12 s",
    "rollout": "once after installing, about 30 s",
}


def prepare_run(
    plant: Callable[[], Path], planner: str, stages: StageReporter, *, builds: bool
) -> Path:
    """The run's plant FMU and its compiled stack, each stage said while it is slow.

    numba compiles, or loads from its cache, the controllers and the one
    compiled planner ``planner`` runs (:mod:`gaavoid_cosim.controllers.warmup`);
    a peer compiles only the controllers.  When ``builds`` (the reference plant,
    built when missing or stale) the FMU is built in a thread meanwhile: its C
    compiler is another process, so the build runs beside the compilation (here
    it always ended before the controllers had compiled).

    Parameters
    ----------
    plant : callable
        Returns the FMU's path, building it first when needed.
    planner : str
        The run's planner name.
    stages : StageReporter
        Where the stage lines go.
    builds : bool
        ``plant`` may build an FMU (run it in a thread, as a stage of its own).

    Returns
    -------
    pathlib.Path
        What ``plant`` returned.
    """
    import importlib
    from concurrent.futures import ThreadPoolExecutor

    if not builds:
        path = plant()
        _compile(planner, stages)
        return path

    def build() -> Path:
        # Imported outside the stage (CasADi: a fraction of a second), so that the
        # stage lasts milliseconds when the FMU is up to date and then says nothing.
        importlib.import_module("plant_models.export")
        with stages.stage(
            "building the reference plant FMU", note=NOTES["fmu"], when="slow", after=0.1
        ):
            return plant()

    with ThreadPoolExecutor(1, thread_name_prefix="gaavoid-fmu") as pool:
        future = pool.submit(build)
        _compile(planner, stages)
        return future.result()


#: Compiled functions whose absence from numba's cache means a stage will compile.
_WITNESSES = {
    "controllers": ("reference_push", "speed_step", "steer_step", "actuate"),
    "paper": ("paper_bind", "paper_evaluate", "ga_paper"),
    "rollout": ("rollout_pack", "rollout_batch", "rollout_best", "ga_rollout"),
}


def cache_is_cold(names: tuple[str, ...]) -> bool | None:
    """Does numba's on-disk cache lack any of these compiled functions of the kernels?

    A cheap look at numba's cache index (milliseconds, nothing compiled), so that
    a first run can say it compiles before it starts to.

    Parameters
    ----------
    names : tuple of str
        Names of compiled functions of :mod:`gaavoid_cosim.controllers.kernels`.

    Returns
    -------
    bool or None
        True: at least one has no cached version for this source (missing or
        stale); False: all have one; None: this numba cannot tell (no cache,
        or its internals differ from numba 0.60-0.68's).
    """
    from gaavoid_cosim.controllers import kernels

    try:
        for name in names:
            index = getattr(kernels, name)._cache._cache_file._load_index()
            if not index:
                return True
    except Exception:  # numba internals: any change means "cannot tell"
        return None
    return False


class _PlannerProcess:
    """A second process compiling a GA mode's planner alone into numba's cache.

    numba compiles one function at a time in a process (it holds a lock), so
    on a machine with two cores the planner compiles in a child while this
    process compiles the controllers.  The child is an optimisation only: when
    it cannot start or fails, this process compiles what is missing.
    """

    def __init__(self, mode: str) -> None:
        import subprocess

        self.mode = mode
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "gaavoid_cosim.controllers.warmup", "--planner-only", mode],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.stage: Stage | None = None
        self._reader = threading.Thread(target=self._read, name="gaavoid-warmup", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if self.stage is not None and line.strip():
                self.stage.detail = line.strip()

    def wait(self, timeout: float = 600.0) -> bool:
        """Wait for the child; True when it compiled everything it was asked to."""
        import subprocess

        try:
            return self.proc.wait(timeout=timeout) == 0
        except subprocess.TimeoutExpired:
            self.kill()
            return False

    def kill(self) -> None:
        """End the child if it still runs."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _planner_process(mode: str | None) -> _PlannerProcess | None:
    """A child compiling ``mode``'s planner, when that saves time; else None."""
    from gaavoid_cosim.controllers import kernels  # noqa: F401 - its kernels set CACHE_WARNING
    from gaavoid_cosim.core import compiled

    if mode is None or (os.cpu_count() or 1) < 2 or compiled.CACHE_WARNING is not None:
        return None
    if cache_is_cold(_WITNESSES[mode]) is not True:
        return None
    try:
        return _PlannerProcess(mode)
    except OSError:
        return None


def _compile(planner: str, stages: StageReporter) -> None:
    from gaavoid_cosim.controllers.warmup import (
        compiled_mode,
        warm_up_controllers,
        warm_up_planner,
    )

    # A cold cache is said at once; otherwise a stage speaks if numba compiles after all.
    def when(part: str) -> When:
        return "now" if cache_is_cold(_WITNESSES[part]) else "compile"

    mode = compiled_mode(planner)
    helper = _planner_process(mode)
    with ExitStack() as open_stages:
        if helper is not None:
            helper.stage = open_stages.enter_context(
                stages.stage(
                    f"compiling the {mode} planner in a second process",
                    note=NOTES[str(mode)],
                    when="now",
                )
            )
            open_stages.callback(helper.kill)
        with stages.stage(
            "compiling the controllers",
            note=NOTES["controllers"],
            when=when("controllers"),
            names=True,
        ):
            warm_up_controllers()
        if mode is None:
            return
        done = helper is not None and helper.wait()
        open_stages.close()
        trigger: When
        if done:  # loaded from the cache the child filled; speaks only if it missed something
            text, note, trigger = f"compiling the rest of the {mode} planner", "", "compile"
        else:
            text, note, trigger = f"compiling the {mode} planner", NOTES[mode], when(mode)
        with stages.stage(text, note=note, when=trigger, names=True):
            warm_up_planner(mode)


# ------------------------------------------------------------------ measuring the silences


@dataclass(frozen=True)
class Timeline:
    """What a command wrote, and when (see :func:`timeline`).

    Attributes
    ----------
    lines : tuple of (float, str)
        Each non-empty line of its stdout and stderr (split at newlines and
        carriage returns, so each redraw of a progress bar counts) with the
        time it arrived, s since the start.
    total : float
        Wall time until the command exited, s.
    cpu : float
        User + system CPU time of the command and its children, s.
    returncode : int
        The command's exit code.
    """

    lines: tuple[tuple[float, str], ...]
    total: float
    cpu: float
    returncode: int

    def silences(self) -> list[tuple[float, str]]:
        """Each gap without a line, s, and the line that ended it (``"<exit>"`` for the last)."""
        gaps, last = [], 0.0
        for t, line in self.lines:
            gaps.append((t - last, line))
            last = t
        gaps.append((self.total - last, "<exit>"))
        return gaps

    def longest_silence(self) -> tuple[float, str]:
        """The longest gap, s, and the line that ended it."""
        return max(self.silences(), key=lambda gap: gap[0])


def timeline(cmd: list[str], env: dict[str, str] | None = None) -> Timeline:
    """Run ``cmd`` and note when each line it writes arrives (stdout and stderr, as one stream).

    Parameters
    ----------
    cmd : list of str
        The command line.
    env : dict, optional
        Its environment (default: this process's).

    Returns
    -------
    Timeline
    """
    import resource
    import subprocess

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env
    )
    assert proc.stdout is not None
    fd, pending, lines = proc.stdout.fileno(), b"", []
    while chunk := os.read(fd, 4096):
        now = time.perf_counter() - t0
        pending += chunk
        parts = pending.replace(b"\r", b"\n").split(b"\n")
        pending = parts.pop()
        lines += [(now, p.decode(errors="replace")) for p in parts if p.strip()]
    if pending.strip():
        lines.append((time.perf_counter() - t0, pending.decode(errors="replace")))
    code = proc.wait()
    total = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Timeline(tuple(lines), total, cpu, code)


def main(argv: list[str] | None = None) -> int:
    """``python -m gaavoid_cosim.cli.stages [--fresh-cache] -- COMMAND ...``.

    Runs the command, prints each line it writes with the time it came
    (progress-bar redraws only when their bar starts or ends), then the wall
    time, the CPU time and the longest silence.  ``--fresh-cache`` runs it with
    ``NUMBA_CACHE_DIR`` set to a new empty directory, as on a first run after
    installing.  Returns the command's exit code.
    """
    import tempfile

    args = list(sys.argv[1:] if argv is None else argv)
    fresh = "--fresh-cache" in args[: args.index("--")] if "--" in args else False
    cmd = args[args.index("--") + 1 :] if "--" in args else args
    if not cmd:
        print("usage: python -m gaavoid_cosim.cli.stages [--fresh-cache] -- COMMAND ...")
        return 2
    with tempfile.TemporaryDirectory(prefix="gaavoid-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache) if fresh else None
        result = timeline(cmd, env)
    import re

    def bar(line: str) -> str | None:  # a tqdm bar's description, None for other lines
        match = re.match(r"^(.*?):\s*\d+%\|", line)
        return match.group(1) if match else None

    keys = [bar(line) for _, line in result.lines] + [None]
    for i, (t, line) in enumerate(result.lines):
        key = keys[i]
        if key is None or key != keys[i - 1] or key != keys[i + 1] or "100%" in line:
            print(f"{t:7.2f}  {line}")
    gap, before = result.longest_silence()
    print(
        f"wall {result.total:.2f} s, CPU {result.cpu:.2f} s, exit code {result.returncode}; "
        f"longest silence {gap:.2f} s, before: {before}"
    )
    return result.returncode


if __name__ == "__main__":
    raise SystemExit(main())
