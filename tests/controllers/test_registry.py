"""Planner names: built-ins, registered factories, import paths and entry points."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.registry import (
    UnknownPlannerError,
    check_name,
    is_ga_mode,
    make_registered,
    planner_names,
    register_planner,
    unregister_planner,
)
from gaavoid_cosim.controllers.stack import StackConfig

PLANNER_MODULE = textwrap.dedent(
    '''
    import numpy as np

    class Up:
        """Straight up the plane at 1.5 m/s."""

        def __init__(self, v_max):
            self.v_max = v_max

        def reset(self, seed):
            pass

        def step(self, t, inputs):
            return np.array([0.0, min(1.5, self.v_max)])

    def make(stack):
        return Up(stack.planner.v_max)

    not_callable = 3
    '''
)


@pytest.fixture
def plugin_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "myplanners.py").write_text(PLANNER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_built_in_names_come_first() -> None:
    assert planner_names()[:5] == ("paper", "rollout", "orca", "straight", "dwa")
    assert is_ga_mode("rollout") and not is_ga_mode("orca") and not is_ga_mode("dwa")


def test_a_registered_factory_gets_the_stack_config() -> None:
    seen = []

    class Probe:
        def reset(self, seed):
            pass

        def step(self, t, inputs):
            return inputs.previous

    def factory(stack):
        seen.append(stack)
        return Probe()

    register_planner("probe", factory)
    try:
        stack = StackConfig.paper(planner_mode="probe")
        make_registered("probe", stack)
        assert seen == [stack] and stack.replacement == "probe"
        with pytest.raises(ValueError, match="already registered"):
            register_planner("probe", factory)
        register_planner("probe", factory, replace=True)
    finally:
        unregister_planner("probe")
    with pytest.raises(UnknownPlannerError, match="unknown planner 'probe'"):
        check_name("probe")
    with pytest.raises(ValueError, match="built in"):
        unregister_planner("orca")


def test_an_import_path_is_a_planner_name(plugin_dir: Path) -> None:
    name = "myplanners:make"
    assert check_name(name) == name and name in planner_names()
    planner = make_registered(name, StackConfig.paper(planner_mode=name))
    assert np.array_equal(planner.step(0.0, None), [0.0, 1.5])


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("nosuchmodule_xyz:make", "cannot import module 'nosuchmodule_xyz'"),
        ("myplanners:missing", "has no attribute 'missing'"),
        ("myplanners:not_callable", "not callable"),
    ],
)
def test_a_bad_import_path_is_named(plugin_dir: Path, name: str, message: str) -> None:
    with pytest.raises(UnknownPlannerError, match=message):
        check_name(name)


@pytest.mark.slow
def test_an_import_path_works_on_the_command_line(plugin_dir: Path, reference_fmu: Path) -> None:
    out = plugin_dir / "out"
    args = ["run", "--planner", "myplanners:make", "--pid", "fixed", "--duration", "1"]
    proc = subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *args, "--plant", str(reference_fmu)]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        cwd=plugin_dir,
        env={**__import__("os").environ, "PYTHONPATH": str(plugin_dir)},
    )
    assert proc.returncode == 0, proc.stderr
    from gaavoid_cosim.core.runlog import RunLog

    log = RunLog.read_csv(out / "log_fixed_pid.csv")
    np.testing.assert_allclose(log["v_plan_y"], 1.5)


def test_an_entry_point_makes_a_name_known_in_a_fresh_process(plugin_dir: Path) -> None:
    dist = plugin_dir / "myplanners-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myplanners\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[gaavoid_cosim.planners]\nup = myplanners:make\n")
    code = (
        "from gaavoid_cosim.controllers.registry import planner_names, make_registered\n"
        "from gaavoid_cosim.controllers.stack import StackConfig\n"
        "assert 'up' in planner_names(), planner_names()\n"
        "p = make_registered('up', StackConfig.paper(planner_mode='up'))\n"
        "print(type(p).__name__)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "PYTHONPATH": str(plugin_dir)},
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "Up", proc.stderr
