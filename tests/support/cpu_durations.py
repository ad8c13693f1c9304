"""``--cpu-durations=N``: the N tests (and the N files) that cost the most CPU time.

pytest's ``--durations`` reports wall time, which the load of a shared machine
stretches two- to fourfold; CPU time (user + system of the test process and of
the child processes it waited for, :func:`os.times`) moves far less.  Each
phase (setup, call, teardown) of each test is measured where it runs, so under
pytest-xdist in its worker, and reaches the summary through the report's
``user_properties``.  A module or session fixture is charged to the setup of
the first test that asks for it, as ``--durations`` does.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Generator
from typing import Any

import pytest

__all__ = ["pytest_addoption", "pytest_configure"]

_KEY = "cpu_seconds"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.getgroup("terminal reporting").addoption(
        "--cpu-durations",
        type=int,
        default=None,
        metavar="N",
        help="show the N tests and the N test files that took the most CPU time (0: all)",
    )


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, None]:
    outcome = yield
    start = getattr(item, "_cpu_start", None)
    if start is not None:
        outcome.get_result().user_properties.append((_KEY, _cpu() - start))


def _start(item: pytest.Item) -> None:
    item._cpu_start = _cpu()  # type: ignore[attr-defined]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, None, None]:
    _start(item)
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, None, None]:
    _start(item)
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Generator[None, None, None]:
    _start(item)
    yield


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("cpu_durations") is not None:
        config.pluginmanager.register(_Summary(config), "cpu_durations_summary")


class _Summary:
    """The phases measured in this run (one per config: a nested pytester run has its own)."""

    def __init__(self, config: pytest.Config) -> None:
        self.n: int = config.getoption("cpu_durations")
        self.seen: list[tuple[float, str, str]] = []

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        for key, value in report.user_properties:
            if key == _KEY:
                self.seen.append((float(value), report.when, report.nodeid))

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if not self.seen:
            return
        tr = terminalreporter
        total = sum(s for s, _, _ in self.seen)
        ranked = sorted(self.seen, reverse=True)
        files: dict[str, float] = defaultdict(float)
        for s, _, nodeid in self.seen:
            files[nodeid.split("::")[0]] += s
        top = sorted(((s, f) for f, s in files.items()), reverse=True)
        if self.n:
            ranked, top = ranked[: self.n], top[: self.n]
        tr.write_sep(
            "=", f"CPU time: {total:.1f} s in test phases (user + system, waited children)"
        )
        for s, when, nodeid in ranked:
            tr.write_line(f"{s:8.2f}s {when:<9}{nodeid}")
        tr.write_sep("-", "CPU time by file")
        for s, f in top:
            tr.write_line(f"{s:8.2f}s {f}")
