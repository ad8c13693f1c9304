"""Fakes for bookkeeping tests, where the plant FMU is not the subject.

A sweep's results file, its resume, its manifest and its summary depend on the rows its
runs return, not on how they were computed.  :func:`fake_row` is such a row, made from
the configuration alone (no co-simulation), :func:`stub_fmu` a plant file that is never
opened, and :class:`InlineExecutor` a :class:`concurrent.futures.Executor` that runs each
task in this process when it is submitted, so a sweep takes the path of a pool (a
window of tasks in flight, futures, ``wait``) without starting a process.

What these fakes replace stays covered on the real FMU elsewhere: the rows of a real run
in ``tests/experiments/test_sweep.py`` (``finished``, the failed-run and serial/pool/Dask
tests), the process pool in ``tests/experiments/test_executor.py``.
"""

from __future__ import annotations

import concurrent.futures as cf
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gaavoid_cosim.experiments import sweep

__all__ = ["PNG_SIGNATURE", "InlineExecutor", "fake_figures", "fake_row", "stub_fmu"]


def fake_row(index: int, config: Any, ident: str, **values: Any) -> dict[str, Any]:
    """The results row of a run that finished ``"ok"``, from its configuration alone.

    Parameters
    ----------
    index, config, ident
        As :func:`gaavoid_cosim.experiments.sweep.execute_run` receives them.
    **values
        Columns to set besides the configuration's (``outcome="goal"``, ...).
    """
    row: dict[str, Any] = dict.fromkeys(sweep.COLUMNS)
    row.update(sweep._config_row(index, config), run_id=ident, status="ok", wall_time=0.0)
    row.update(values)
    return row


def stub_fmu(where: Path) -> Path:
    """``where/stub.fmu``: a plant file for a sweep whose runs are faked (never opened)."""
    path = where / "stub.fmu"
    where.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"stub")
    return path


class InlineExecutor(cf.Executor):
    """Runs each submitted call at once, in this process; records what it was given.

    Attributes
    ----------
    submitted : list of tuple
        The positional arguments of every call, in submission order.
    """

    def __init__(self) -> None:
        self.submitted: list[tuple[Any, ...]] = []
        self.shut_down = False

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future[Any]:
        if self.shut_down:
            raise RuntimeError("submit after shutdown")
        self.submitted.append(args)
        future: cf.Future[Any] = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed to the caller, as a pool does
            future.set_exception(exc)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.shut_down = True


#: The eight bytes every PNG file starts with (all a fake figure holds).
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def fake_figures(monkeypatch: Any) -> list[Path]:
    """Replace the drawing of a run's figures by files holding only a PNG signature.

    For tests of a command's folder handling (which files, refusals, replacement),
    where the pictures are not the subject: matplotlib's drawing is most of the cost of
    a short ``gaavoid run``.  The files keep their names and their temporary-then-rename
    writing (:func:`gaavoid_cosim.experiments.result.save_runs` is unchanged).  The real
    figures are drawn in ``tests/experiments/test_figures.py`` and by ``gaavoid run`` in
    ``tests/cli/test_cli.py::test_run_writes_every_output``.

    Returns
    -------
    list of pathlib.Path
        Every file a fake drew, in order (filled as the test runs).
    """
    from gaavoid_cosim.experiments import figures

    drawn: list[Path] = []

    def draw(path: str | Path) -> Path:
        Path(path).write_bytes(PNG_SIGNATURE)
        drawn.append(Path(path))
        return Path(path)

    def trajectory(log: Any, scenario: Any, path: str | Path, **kwargs: Any) -> Path:
        return draw(path)

    def speed(logs: Any, path: str | Path, **kwargs: Any) -> Path:
        return draw(path)

    monkeypatch.setattr(figures, "plot_trajectory", trajectory)
    monkeypatch.setattr(figures, "plot_speed_tracking", speed)
    monkeypatch.setattr(figures, "animate_run", trajectory)
    return drawn
