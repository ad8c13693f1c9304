"""The suite's own machinery: numba's kernels compiled once per run, CPU durations."""

from __future__ import annotations

import fcntl
import threading
import time
from pathlib import Path

import pytest
from support import builds


class _Factory:
    """A stand-in for pytest's ``tmp_path_factory``: a base temp of one worker."""

    def __init__(self, base: Path) -> None:
        self.base = base

    def getbasetemp(self) -> Path:
        return self.base


@pytest.fixture
def compiled(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The parts compiled, in order; compiling is faked (the subject is who compiles what)."""
    calls: list[str] = []
    monkeypatch.setattr(builds, "_compile_part", calls.append)
    return calls


def test_each_part_is_compiled_once_per_run(tmp_path, monkeypatch, compiled) -> None:
    run = tmp_path / "run"
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    (run / "gw1").mkdir(parents=True)
    assert builds.compile_kernels_once(_Factory(run / "gw1")) == ["controllers", "paper", "rollout"]
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw0")  # a second worker of the same run
    (run / "gw0").mkdir()
    assert builds.compile_kernels_once(_Factory(run / "gw0")) == []
    assert compiled == ["controllers", "paper", "rollout"]  # worker 1 starts at part 1


def test_a_part_another_worker_holds_is_waited_for_not_compiled(
    tmp_path, monkeypatch, compiled
) -> None:
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    root = tmp_path / "shared" / "numba"
    root.mkdir(parents=True)
    result: list[list[str]] = []
    with open(root / "rollout.lock", "w") as lock:  # "another worker" compiles the rollout part
        fcntl.flock(lock, fcntl.LOCK_EX)
        waiter = threading.Thread(
            target=lambda: result.append(builds.compile_kernels_once(_Factory(tmp_path)))
        )
        waiter.start()
        deadline = time.monotonic() + 30  # a guard against a hang only
        while len(compiled) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert compiled == ["controllers", "paper"] and waiter.is_alive()  # waits for rollout
        (root / "rollout.done").touch()
        fcntl.flock(lock, fcntl.LOCK_UN)
    waiter.join(30)
    assert result == [["controllers", "paper"]] and compiled == ["controllers", "paper"]


def test_a_failed_part_warns_once_and_is_not_retried(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    tried: list[str] = []

    def fail(part: str) -> None:
        tried.append(part)
        if part == "paper":
            raise RuntimeError("no LLVM today")

    monkeypatch.setattr(builds, "_compile_part", fail)
    with pytest.warns(RuntimeWarning, match=r"numba's paper kernels .*no LLVM today"):
        assert builds.compile_kernels_once(_Factory(tmp_path)) == ["rollout", "controllers"]
    assert builds.compile_kernels_once(_Factory(tmp_path)) == []
    assert tried == ["rollout", "controllers", "paper"]


def test_cpu_durations_lists_the_costly_tests(pytester: pytest.Pytester) -> None:
    pytester.makeconftest('pytest_plugins = ["support.cpu_durations"]')
    pytester.makepyfile(
        test_burn="""
        import time

        def test_burns():
            t = time.process_time()
            while time.process_time() - t < 0.3:
                pass

        def test_idles():
            time.sleep(0.3)
        """
    )
    result = pytester.runpytest_inprocess("-p", "no:xdist", "--cpu-durations=1")
    result.assert_outcomes(passed=2)
    lines = result.stdout.lines
    at = next(i for i, ln in enumerate(lines) if "CPU time:" in ln)
    top = lines[at + 1]
    assert top.endswith("call     test_burn.py::test_burns"), top
    assert float(top.split("s")[0]) >= 0.25  # 0.3 s of CPU, read in clock ticks of 10 ms
    assert lines[at + 3].endswith("s test_burn.py")  # by file
