"""The first ``gaavoid run`` after installing: it compiles only what it uses and says so.

The stage lines (:mod:`gaavoid_cosim.cli.stages`) are checked by content and
order, never by their timing: the silences between them are measured by a
script and reported in ``docs/planner.md`` (section Speed), not asserted here.
"""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numba
import pytest

from gaavoid_cosim.cli.stages import PREFIX, StageReporter, prepare_run, timeline

ROOT = Path(__file__).resolve().parents[1]


def _lines(stream: io.StringIO) -> list[str]:
    return [line for line in stream.getvalue().splitlines() if line]


# ------------------------------------------------------------------ the reporter


def test_a_fast_stage_says_nothing() -> None:
    out = io.StringIO()
    with StageReporter(out, announce_after=5.0) as stages:
        with stages.stage("building the reference plant FMU"):
            pass
        with stages.stage("writing the plots", when="now", talkative=True):
            pass
    assert out.getvalue() == ""
    assert not stages.spoke


def test_a_slow_stage_speaks_beats_and_ends_with_its_time() -> None:
    out = io.StringIO()
    with StageReporter(out, announce_after=0.05, beat=0.1) as stages:
        with stages.stage("building the reference plant FMU", note="about 2 s"):
            time.sleep(0.6)
        with stages.stage("writing the plots", when="now", talkative=True):
            pass
    lines = _lines(out)
    assert lines[0] == f"{PREFIX}building the reference plant FMU (about 2 s)..."
    assert any(line.startswith(f"{PREFIX}  still building the reference") for line in lines)
    done = [i for i, line in enumerate(lines) if "reference plant FMU: done in" in line]
    assert len(done) == 1
    # The talkative stage speaks now that an earlier one did, after it.
    assert lines[done[0] + 1] == f"{PREFIX}writing the plots..."
    assert stages.spoke


def test_a_disabled_reporter_writes_nothing() -> None:
    out = io.StringIO()
    with StageReporter(out, enabled=False, announce_after=0.01) as stages:
        with stages.stage("compiling", when="now"):
            time.sleep(0.05)
        stages.say("running seed 0")
    assert out.getvalue() == ""


def test_say_speaks_only_after_a_stage_spoke() -> None:
    out = io.StringIO()
    with StageReporter(out) as stages:
        stages.say("running seed 0 with the fixed PID")
        assert out.getvalue() == ""
        with stages.stage("compiling the controllers", when="now"):
            pass
        stages.say("running seed 0 with the fixed PID")
    assert _lines(out)[-1] == f"{PREFIX}running seed 0 with the fixed PID"


def test_a_compile_stage_speaks_when_numba_compiles_and_not_when_it_has() -> None:
    def twice(x):
        return 2.0 * x

    fn = numba.njit(cache=False)(twice)
    out = io.StringIO()
    with StageReporter(out) as stages:
        with stages.stage("compiling a test function", when="compile"):
            assert fn(1.5) == 3.0
        first = _lines(out)
        with stages.stage("compiling it again", when="compile"):
            assert fn(2.5) == 5.0
    assert first[0] == f"{PREFIX}compiling a test function..."
    assert "compiling it again" not in out.getvalue()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"beat": 0.0}, "beat"), ({"announce_after": float("inf")}, "announce_after")],
)
def test_bad_reporter_settings_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        StageReporter(io.StringIO(), **kwargs)


def test_a_bad_stage_is_refused() -> None:
    with StageReporter(io.StringIO()) as stages:
        with pytest.raises(ValueError, match="when must be"):
            with stages.stage("x", when="later"):  # type: ignore[arg-type]
                pass
        with pytest.raises(ValueError, match="after must be"):
            with stages.stage("x", after=-1.0):
                pass


def test_the_fmu_build_is_a_stage_of_its_own(tmp_path: Path) -> None:
    """A real build of the reference FMU, in the thread ``prepare_run`` gives it."""
    from plant_models.export import build_fmu

    out = io.StringIO()
    with StageReporter(out) as stages:
        path = prepare_run(
            lambda: build_fmu("reference", out_dir=tmp_path, force=True),
            "straight",
            stages,
            builds=True,
        )
    assert path == tmp_path / "reference.fmu" and path.is_file()
    lines = _lines(out)
    assert f"{PREFIX}building the reference plant FMU (when missing or stale" in lines[0]
    assert any("building the reference plant FMU: done in" in line for line in lines)


def test_the_warm_up_command_refuses_an_unknown_mode(capsys: pytest.CaptureFixture[str]) -> None:
    from gaavoid_cosim.controllers.warmup import main

    assert main(["--planner-only", "orca"]) == 2
    assert "unknown mode 'orca'" in capsys.readouterr().err


def test_a_build_error_reaches_the_caller() -> None:
    from plant_models.export import FmuBuildError

    def broken() -> Path:
        raise FmuBuildError("no C compiler")

    with StageReporter(io.StringIO()) as stages:
        with pytest.raises(FmuBuildError, match="no C compiler"):
            prepare_run(broken, "straight", stages, builds=True)


def test_the_timeline_notes_each_stderr_line_and_the_silences() -> None:
    """The measuring tool (``python -m gaavoid_cosim.cli.stages``) on a scripted command."""
    code = (
        "import sys, time\n"
        "print('first', file=sys.stderr, flush=True)\n"
        "time.sleep(0.3)\n"
        "sys.stderr.write('bar: 50%|\\rbar: 100%|\\n')\n"
        "print('on stdout')\n"
        "sys.exit(3)\n"
    )
    result = timeline([sys.executable, "-c", code])
    assert [line for _, line in result.lines] == ["first", "bar: 50%|", "bar: 100%|", "on stdout"]
    assert result.returncode == 3
    gaps = result.silences()
    assert [line for _, line in gaps] == [
        "first",
        "bar: 50%|",
        "bar: 100%|",
        "on stdout",
        "<exit>",
    ]
    # The sleep is a silence at least that long (a lower bound: no speed is asserted).
    assert gaps[1][0] >= 0.3 and result.longest_silence()[1] in ("first", "bar: 50%|")
    assert result.total >= sum(gap for gap, _ in gaps) - 1e-9


# ------------------------------------------------------------- the first run


def _run(args: list[str], cache: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=600,
    )


def _cold(cache: Path) -> list[str]:
    """``cache_is_cold`` of the paper and the rollout planner, in a process using ``cache``."""
    code = (
        "from gaavoid_cosim.cli.stages import _WITNESSES, cache_is_cold\n"
        "print(cache_is_cold(_WITNESSES['paper']), cache_is_cold(_WITNESSES['rollout']))"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return proc.stdout.split()


def _stage_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith(PREFIX)]


@pytest.mark.slow
def test_the_first_paper_run_talks_and_compiles_only_the_paper_mode(
    tmp_path: Path, reference_fmu: Path
) -> None:
    cache = tmp_path / "numba-cache"
    assert _cold(cache) == ["True", "True"]
    args = ["run", "--pid", "fixed", "--plant", str(reference_fmu), "--out"]
    first = _run([*args, str(tmp_path / "first")], cache)
    assert first.returncode == 0, first.stderr[-2000:]
    said = _stage_lines(first.stderr)
    announced = [line for line in said if line.endswith("...")]
    # The planner compiles in a second process while this one compiles the controllers;
    # the run then loads it from the cache without compiling "the rest".
    assert announced == [
        f"{PREFIX}compiling the paper planner in a second process "
        "(once after installing, about 12 s)...",
        f"{PREFIX}compiling the controllers "
        "(speed PID, steering, filter, world; once after installing, about 6 s)...",
        f"{PREFIX}writing the plots...",
    ]
    order = [
        "compiling the paper planner in a second process (",
        "compiling the controllers (",
        "compiling the controllers: done in",
        "compiling the paper planner in a second process: done in",
        "running seed 0 with the fixed PID",
        "writing the plots...",
        "writing the plots: done in",
    ]
    where = [next(i for i, line in enumerate(said) if key in line) for key in order]
    assert where == sorted(where), said
    # The paper run compiled the paper mode's functions, not the rollout mode's.
    cached = {p.name.split("-")[0] for p in cache.rglob("*.nbi")}
    assert {"kernels.ga_paper", "kernels.paper_evaluate", "kernels.speed_step"} <= cached
    assert not {name for name in cached if "rollout" in name}, sorted(cached)
    assert _cold(cache) == ["False", "True"]
    # The run reached the goal before the time limit; its bar ends full.
    bars = re.findall(r"fixed PID: +(\d+)%\|[^|]*\| (\d+)/(\d+)", first.stderr)
    # (1800 frames: the paper scenario's 60 s time limit at 30 frames/s)
    assert bars and bars[-1][0] == "100", bars[-1:]
    assert int(bars[-1][1]) == int(bars[-1][2]) < 1800, bars[-1:]


@pytest.mark.slow
def test_the_warm_up_compiles_everything_a_paper_run_calls(
    tmp_path: Path, reference_fmu: Path
) -> None:
    """After ``warm_up(["paper"])`` a run compiles nothing more and says nothing."""
    cache = tmp_path / "numba-cache"
    code = "from gaavoid_cosim.controllers.warmup import warm_up\nwarm_up(['paper'])"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=600)
    compiled = sorted(p.name for p in cache.rglob("*") if p.is_file())
    assert any(name.startswith("kernels.ga_paper") for name in compiled)
    assert not [name for name in compiled if "rollout" in name]
    args = ["run", "--pid", "both", "--plant", str(reference_fmu), "--out", str(tmp_path / "r")]
    run = _run(args, cache)
    assert run.returncode == 0, run.stderr[-2000:]
    assert _stage_lines(run.stderr) == [], run.stderr[-2000:]
    assert "fixed PID: 100%" in run.stderr and "adaptive PID: 100%" in run.stderr
    # Every compiled function of the run was in numba's cache already: none was added.
    assert sorted(p.name for p in cache.rglob("*") if p.is_file()) == compiled
