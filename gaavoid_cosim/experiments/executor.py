"""Where a batch of runs executes: serially, in a process pool, or on Dask.

Every batch of co-simulated runs in the package -- sweeps, the planner
benchmark, the plant and control reports -- hands its tasks to one
:class:`Executor`:

- ``jobs == 1``: serially, in this process;
- ``jobs > 1``: a local process pool (``spawn`` start method: each worker is a
  fresh interpreter that loads its own FMU);
- ``dask=True``: a new ``distributed.LocalCluster`` of ``jobs`` worker
  processes with one thread each; ``dask_scheduler="tcp://HOST:PORT"`` joins
  a running cluster instead (its workers must see the same FMU path);
- ``executor=...``: any :class:`concurrent.futures.Executor` the caller owns.

The function and its arguments must be picklable for every executor but the
serial one (a module-level function, plain data or frozen dataclasses).  The
same task gives the same result on every executor: nothing random is drawn
outside the task.

Before starting worker processes from a script the executor checks that the
script guards its entry point with ``if __name__ == "__main__":``
(:func:`require_main_guard`): spawned workers import the script again.
"""

from __future__ import annotations

import concurrent.futures as cf
import concurrent.futures.process  # noqa: F401 - defines cf.process (used below) before any pool
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = [
    "DASK_CONNECT_TIMEOUT",
    "GUARD_MESSAGE",
    "Executor",
    "ExecutorError",
    "TaskFailed",
    "progress_bar",
    "require_main_guard",
]

#: How long joining a Dask scheduler may take, s.
DASK_CONNECT_TIMEOUT = 10.0


class ExecutorError(ValueError):
    """An executor that cannot start: an unguarded script, Dask missing or unreachable."""


# ----------------------------------------------------------------------------- the guard

GUARD_MESSAGE = (
    "this batch of runs starts worker processes, and each worker imports your script "
    "{script} again; without a guard every worker would start the batch anew. "
    "Put the call under\n"
    '    if __name__ == "__main__":\n'
    "        ...\n"
    "(register planners at the top level, outside the guard), or run it with jobs=1."
)


def _has_main_guard(source: str) -> bool:
    """Does ``source`` have a top-level ``if __name__ == "__main__":`` block?"""
    import ast

    try:
        tree = ast.parse(source)
    except SyntaxError:
        return True  # not ours to judge
    for node in tree.body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare):
            names = [node.test.left, *node.test.comparators]
            if any(isinstance(n, ast.Name) and n.id == "__name__" for n in names) and any(
                isinstance(n, ast.Constant) and n.value == "__main__" for n in names
            ):
                return True
    return False


def require_main_guard() -> None:
    """Refuse to start worker processes from an unguarded script (see :data:`GUARD_MESSAGE`).

    Worker processes are started with the ``spawn`` method (a process pool,
    Dask's LocalCluster): each imports the main script again.  A script whose
    batch call is not under ``if __name__ == "__main__":`` would make every
    worker start the batch again; Python then kills the workers, and the batch
    would see nothing but "worker process died".

    Raises
    ------
    ExecutorError
        When called inside a worker that is importing the main script, or
        from a main script that has no ``__main__`` guard.
    """
    main = sys.modules.get("__main__")
    script = getattr(main, "__file__", None)
    if (
        multiprocessing.parent_process() is not None
        and getattr(main, "__name__", "") == "__mp_main__"
    ):
        raise ExecutorError(GUARD_MESSAGE.format(script=script or "(the main module)"))
    if not script or not str(script).endswith(".py") or not os.path.isfile(script):
        return  # an interactive session, python -c, a notebook, a console script
    if "site-packages" in str(script) or Path(script).name == "__main__.py":
        return  # a module run with -m or an installed entry point: guarded by construction
    with open(script, encoding="utf-8", errors="replace") as fh:
        if not _has_main_guard(fh.read()):
            raise ExecutorError(GUARD_MESSAGE.format(script=script))


def _watch_parent(parent: int) -> None:  # pragma: no cover - runs in pool workers
    """Pool-worker initializer: exit when the process that started the pool is gone.

    It also installs the signal handlers of :mod:`gaavoid_cosim.core.interrupt`:
    a SIGINT (a Ctrl-C reaches every process of the terminal's group) or the
    SIGTERM an interrupted caller sends ends the task's run at its next frame.
    """
    from gaavoid_cosim.core.interrupt import install_in_worker

    install_in_worker()

    def loop() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=loop, daemon=True).start()


def _stop_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGTERM the pool's worker processes (their handlers end the task's run promptly)."""
    import signal

    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            if proc.is_alive() and proc.pid is not None:
                os.kill(proc.pid, signal.SIGTERM)
        except (OSError, ValueError):
            pass


#: Prefix of the scratch folders of a LocalCluster, in the temp dir; ``p<pid>-`` follows.
DASK_SCRATCH_PREFIX = "gaavoid-dask-"


def _reap_dask_scratch() -> None:
    """Remove the scratch folders of LocalClusters whose process is gone (killed with SIGKILL)."""
    import shutil
    import tempfile

    for folder in Path(tempfile.gettempdir()).glob(DASK_SCRATCH_PREFIX + "p*"):
        digits = folder.name[len(DASK_SCRATCH_PREFIX) + 1 :].split("-", 1)[0]
        if not digits.isdigit():
            continue
        try:
            os.kill(int(digits), 0)
            continue  # its owner runs
        except ProcessLookupError:
            pass
        except OSError:
            continue  # someone else's process: alive
        shutil.rmtree(folder, ignore_errors=True)


# ----------------------------------------------------------------------------- progress


def progress_bar(
    total: int | None, desc: str, *, unit: str = "run", enabled: bool = True, initial: int = 0
) -> Any:
    """A tqdm progress bar with ETA on stderr; with ``enabled=False`` one that prints nothing."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit=unit,
        disable=not enabled,
        file=sys.stderr,
        dynamic_ncols=True,
    )


# ----------------------------------------------------------------------------- executor


@dataclass(frozen=True)
class TaskFailed:
    """The outcome of a task that raised, or whose worker process died.

    Attributes
    ----------
    error : BaseException
        What the task raised (a ``RuntimeError`` naming the dead worker when
        the process pool broke).
    """

    error: BaseException


class Executor:
    """Runs ``fn(*task)`` for a batch of tasks on the executor the options ask for.

    Parameters
    ----------
    jobs : int
        Worker processes (1: serially, in this process); with ``dask``, the
        LocalCluster's worker count.
    dask : bool
        Start a ``distributed.LocalCluster`` (processes, one thread each).
    dask_scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler to join.
    executor : concurrent.futures.Executor, optional
        An executor to use instead; it is not shut down here.

    Notes
    -----
    The pool or cluster starts at the first batch and lives until
    :meth:`close` (or the end of a ``with`` block), so several batches share
    it.  A process pool whose worker died is replaced by a new one.
    """

    def __init__(
        self,
        jobs: int = 1,
        *,
        dask: bool = False,
        dask_scheduler: str | None = None,
        executor: cf.Executor | None = None,
    ) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ExecutorError(f"jobs must be an integer >= 1, got {jobs!r}")
        if dask and dask_scheduler:
            raise ExecutorError("give either dask (a new LocalCluster) or dask_scheduler, not both")
        self.jobs, self.dask, self.scheduler, self.given = jobs, dask, dask_scheduler, executor
        self.cluster: Any = None
        self.client: Any = None
        self.current: cf.Executor | None = None
        #: The LocalCluster's scratch folder (removed at :meth:`close`; one a SIGKILL
        #: left is removed by the next LocalCluster, see :func:`_reap_dask_scratch`).
        self.scratch: str | None = None

    # -- description --------------------------------------------------------------

    @property
    def serial(self) -> bool:
        """True when the tasks run in this process, one after the other."""
        return self.given is None and not self.dask and not self.scheduler and self.jobs == 1

    def describe(self) -> str:
        """The executor in words (``"process pool, 2 workers"``)."""
        if self.given is not None:
            return type(self.given).__name__
        if self.scheduler:
            return f"Dask cluster at {self.scheduler}"
        if self.dask:
            return f"Dask LocalCluster, {self.jobs} worker processes"
        return "serial" if self.jobs == 1 else f"process pool, {self.jobs} workers"

    def window(self) -> int:
        """Tasks kept in flight at once: twice the workers."""
        if self.client is not None:
            return 2 * max(1, sum(self.client.nthreads().values()))
        return 2 * self.jobs

    def start(self) -> None:
        """Start the pool or the cluster now, instead of at the first batch.

        A caller that writes files for the batch calls this first, so that an
        executor that cannot start (Dask missing, a scheduler out of reach, a
        script without the ``__main__`` guard) fails before anything is
        written.  A serial executor has nothing to start.

        Raises
        ------
        ExecutorError
            The executor cannot start (the message says why).
        """
        if not self.serial:
            self._make()

    # -- running ------------------------------------------------------------------

    def imap_unordered(
        self, fn: Callable[..., Any], tasks: Iterable[Sequence[Any]]
    ) -> Iterator[tuple[int, Any]]:
        """``(position, result)`` of every task, in completion order.

        ``tasks`` is consumed lazily -- only :meth:`window` tasks are in flight
        at once -- so a generator of a million tasks starts at once and holds
        no more than that.  A task that raises, or whose worker process dies,
        gives a :class:`TaskFailed` as its result; the others go on (a broken
        process pool is replaced, and every task that was in flight on it fails).
        """
        source = enumerate(tuple(t) for t in tasks)
        if self.serial:
            from gaavoid_cosim.core import interrupt

            for i, task in source:
                try:
                    value = fn(*task)
                except Exception as exc:  # noqa: BLE001 - handed to the caller
                    value = TaskFailed(exc)
                # A signal during the task ended its run at a frame (core.interrupt): its
                # result is cut short, so it is not handed on and no further task starts.
                interrupt.check("during a task in this process; its result is not kept")
                yield i, value
            return
        inflight: dict[cf.Future[Any], int] = {}
        ex = self._make()
        window = self.window()
        exhausted = False
        while not exhausted or inflight:
            while not exhausted and len(inflight) < window:
                item = next(source, None)
                if item is None:
                    exhausted = True
                    break
                i, task = item
                inflight[ex.submit(fn, *task)] = i
            if not inflight:
                break
            done, _ = cf.wait(inflight, return_when=cf.FIRST_COMPLETED)
            broken = False
            for fut in done:
                i = inflight.pop(fut)
                try:
                    value = fut.result()
                except cf.process.BrokenProcessPool as exc:
                    broken = True
                    value = TaskFailed(RuntimeError(f"worker process died: {exc}"))
                except Exception as exc:  # noqa: BLE001 - e.g. a Dask KilledWorker
                    value = TaskFailed(exc)
                yield i, value
            if broken:
                # Every task in flight on the dead pool is lost with it.
                for fut, i in list(inflight.items()):
                    del inflight[fut]
                    yield i, TaskFailed(RuntimeError("worker process died (task in flight)"))
                self._shutdown(wait=False)
                ex = self._make()
                window = self.window()

    def imap(
        self,
        fn: Callable[..., Any],
        tasks: Iterable[Sequence[Any]],
        *,
        progress: str | None = None,
        unit: str = "run",
    ) -> Iterator[Any]:
        """The result of every task, in task order, as each becomes available.

        Parameters
        ----------
        fn : callable
            Called as ``fn(*task)``.
        tasks : iterable of tuple
            The arguments of each call.
        progress : str, optional
            Show a progress bar on stderr with this label.
        unit : str
            Unit of the progress bar.

        Raises
        ------
        Exception
            The first failure of a task, as the task raised it.
        """
        tasks = [tuple(t) for t in tasks]
        buffer: dict[int, Any] = {}
        upcoming = 0
        bar = progress_bar(len(tasks), progress or "", unit=unit, enabled=progress is not None)
        with bar:
            for i, value in self.imap_unordered(fn, tasks):
                bar.update(1)
                if isinstance(value, TaskFailed):
                    raise value.error
                buffer[i] = value
                while upcoming in buffer:
                    yield buffer.pop(upcoming)
                    upcoming += 1

    def map(
        self,
        fn: Callable[..., Any],
        tasks: Iterable[Sequence[Any]],
        *,
        progress: str | None = None,
        unit: str = "run",
    ) -> list[Any]:
        """The results of every task, in task order (see :meth:`imap`)."""
        return list(self.imap(fn, tasks, progress=progress, unit=unit))

    # -- lifecycle ----------------------------------------------------------------

    def _make(self) -> cf.Executor:
        if self.given is not None:
            self.current = self.given
            return self.current
        if self.current is not None:
            return self.current
        if not self.scheduler:
            require_main_guard()
        if self.dask or self.scheduler:
            self.current = self._dask()
        else:
            self.current = cf.ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_watch_parent,
                initargs=(os.getpid(),),
            )
        return self.current

    def _dask(self) -> cf.Executor:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(
                "Dask is not installed: pip install 'gaavoid-cosim[dask]'"
            ) from None
        if self.client is None:
            if self.scheduler:
                try:
                    self.client = Client(self.scheduler, timeout=DASK_CONNECT_TIMEOUT)
                except (OSError, TimeoutError) as exc:
                    raise ExecutorError(
                        f"cannot reach the Dask scheduler at {self.scheduler}: {exc}"
                    ) from None
            else:
                import logging
                import tempfile

                _reap_dask_scratch()
                self.scratch = tempfile.mkdtemp(prefix=f"{DASK_SCRATCH_PREFIX}p{os.getpid()}-")
                self.cluster = LocalCluster(
                    n_workers=self.jobs,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                    local_directory=self.scratch,
                )
                self.client = Client(self.cluster)
        return self.client.get_executor(pure=False)

    def _shutdown(self, wait: bool) -> None:
        ex, self.current = self.current, None
        if ex is None or ex is self.given:
            return
        if isinstance(ex, cf.ProcessPoolExecutor):
            if not wait:  # an interrupted caller: the running tasks end at their next frame
                _stop_workers(ex)
            ex.shutdown(wait=wait, cancel_futures=True)
        else:  # Dask's ClientExecutor has no cancel_futures
            ex.shutdown(wait=wait)

    def close(self, wait: bool = True) -> None:
        """Stop the pool or the cluster this executor started (a given executor is left).

        Parameters
        ----------
        wait : bool
            Join the pool's worker processes (default).  Not joining them is
            for an interrupted caller, which must not wait for a task still
            running; on a normal end every task is done and joining is quick.
            (A pool left unjoined until the interpreter exits makes Python's
            own exit hook of ``concurrent.futures`` print "OSError: [Errno 9]
            Bad file descriptor" when its wake-up pipe is already closed.)
        """
        self._shutdown(wait=wait)
        try:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            self.client = self.cluster = None
            scratch, self.scratch = self.scratch, None
            if scratch is not None:
                import shutil

                shutil.rmtree(scratch, ignore_errors=True)

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(wait=exc_type is None)
