"""Tests of gaavoid_cosim.experiments.executor: serial and pool, failures, the __main__ guard.

The pool tasks are builtins (``pow``, ``eval``) so that the spawned workers need
to import nothing of this test module.
"""

from __future__ import annotations

import operator
import os
import sys
import types
from pathlib import Path

import pytest

from gaavoid_cosim.experiments.executor import (
    Executor,
    ExecutorError,
    TaskFailed,
    require_main_guard,
)

TASKS = [(base, 3) for base in range(7)]


def test_serial_and_pool_give_the_same_results_in_task_order() -> None:
    serial = Executor(1)
    assert serial.serial and serial.describe() == "serial"
    expected = [b**3 for b in range(7)]
    assert serial.map(pow, TASKS) == expected
    with Executor(2) as pool:
        assert not pool.serial and pool.describe() == "process pool, 2 workers"
        assert pool.map(pow, TASKS) == expected
        done = dict(pool.imap_unordered(pow, TASKS))  # the same pool serves a second batch
    assert done == dict(enumerate(expected))


def test_a_failing_task_is_reported_and_the_others_go_on() -> None:
    tasks = [(6, 3), (1, 0), (8, 2)]
    outcomes = dict(Executor(1).imap_unordered(operator.truediv, tasks))
    assert outcomes[0] == 2.0 and outcomes[2] == 4.0
    assert isinstance(outcomes[1], TaskFailed)
    assert isinstance(outcomes[1].error, ZeroDivisionError)
    with pytest.raises(ZeroDivisionError):
        Executor(1).map(operator.truediv, tasks)


def test_imap_yields_in_task_order_as_results_arrive() -> None:
    calls: list[int] = []

    def square(x: int) -> int:
        calls.append(x)
        return x * x

    results = Executor(1).imap(square, [(1,), (2,), (3,)])
    assert next(results) == 1 and calls == [1]  # serially, nothing runs ahead
    assert list(results) == [4, 9] and calls == [1, 2, 3]


def test_a_dead_worker_fails_its_task_and_the_pool_is_replaced() -> None:
    tasks = [("1 + 1",), ("__import__('os')._exit(3)",), ("2 + 3",), ("4 * 4",)]
    with Executor(2) as pool:
        outcomes = dict(pool.imap_unordered(eval, tasks))
        assert set(outcomes) == {0, 1, 2, 3}
        dead = outcomes[1]
        assert isinstance(dead, TaskFailed) and "worker process died" in str(dead.error)
        # Tasks in flight with the dead one may fail with it; none is lost or run twice.
        for i, value in ((0, 2), (2, 5), (3, 16)):
            assert outcomes[i] == value or isinstance(outcomes[i], TaskFailed)
        assert pool.map(pow, TASKS[:3]) == [0, 1, 8]  # a new pool after the crash


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"jobs": 0}, "jobs must be an integer >= 1"),
        ({"jobs": True}, "jobs must be an integer >= 1"),
        ({"jobs": 2, "dask": True, "dask_scheduler": "tcp://x:1"}, "not both"),
    ],
)
def test_bad_options(kwargs, message) -> None:
    with pytest.raises(ExecutorError, match=message):
        Executor(**kwargs)


@pytest.fixture
def main_script(tmp_path: Path, monkeypatch):
    """Make ``__main__`` a script file with the given source."""

    def make(source: str) -> Path:
        script = tmp_path / "script.py"
        script.write_text(source)
        module = types.ModuleType("__main__")
        module.__file__ = str(script)
        monkeypatch.setitem(sys.modules, "__main__", module)
        return script

    return make


def test_an_unguarded_script_is_refused_before_any_worker_starts(main_script) -> None:
    script = main_script("import gaavoid_cosim as gc\ngc.sweep('table3', jobs=2)\n")
    with pytest.raises(ExecutorError, match='if __name__ == "__main__":') as exc:
        require_main_guard()
    assert str(script) in str(exc.value)
    pool = Executor(2)
    with pytest.raises(ExecutorError, match="each worker imports your script"):
        pool.map(pow, TASKS)
    assert pool.current is None  # no pool was started
    assert Executor(1).map(pow, TASKS[:2]) == [0, 1]  # serial needs no guard


def test_a_guarded_script_and_an_interactive_session_pass(main_script, monkeypatch) -> None:
    main_script("import gaavoid_cosim as gc\nif __name__ == '__main__':\n    gc.sweep('x')\n")
    require_main_guard()
    monkeypatch.setitem(sys.modules, "__main__", types.ModuleType("__main__"))  # no __file__
    require_main_guard()


def test_a_scratch_folder_whose_process_is_gone_is_removed(tmp_path, monkeypatch) -> None:
    import subprocess
    import sys
    import tempfile

    from gaavoid_cosim.experiments import executor

    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    dead = tmp_path / f"{executor.DASK_SCRATCH_PREFIX}p{gone.stdout.strip()}-x"
    mine = tmp_path / f"{executor.DASK_SCRATCH_PREFIX}p{os.getpid()}-y"
    for folder in (dead, mine):
        (folder / "worker-1").mkdir(parents=True)
    executor._reap_dask_scratch()
    assert not dead.exists() and mine.is_dir()  # a SIGKILLed sweep's is reaped, a live one's kept


def test_a_signal_during_a_serial_task_stops_the_batch_without_its_result() -> None:
    import signal as _signal

    from gaavoid_cosim.core import interrupt

    started = []

    def task(i: int) -> int:
        started.append(i)
        if i == 1:  # a run that a signal ended at a frame: the handler only recorded it
            interrupt._STATE.signum = _signal.SIGTERM
        return i

    got = []
    try:
        with pytest.raises(interrupt.Interrupted) as caught:
            for value in Executor(1).imap(task, [(i,) for i in range(4)]):
                got.append(value)
    finally:
        interrupt.reset()
    assert caught.value.exit_code == 143
    assert got == [0] and started == [0, 1]  # the cut-short result is not handed on
