"""The public Python API (``import gaavoid_cosim as gc``) as a contract.

Every exported name exists, is documented, and does what its docstring says
when used the way the README shows it.
"""

from __future__ import annotations

import inspect
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import gaavoid_cosim as gc

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_the_distribution_version() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert gc.__version__ == pyproject["project"]["version"]


@pytest.mark.parametrize("name", [n for n in gc.__all__ if n != "__version__"])
def test_every_public_name_resolves_and_is_documented(name: str) -> None:
    obj = getattr(gc, name)
    doc = inspect.getdoc(obj) or ""
    assert len(doc) > 20, f"gc.{name} has no docstring"
    assert name in dir(gc)


def test_the_namespace_is_the_public_api() -> None:
    # In a fresh interpreter: after the import, and after loading names (which imports
    # sub-packages), no helper (importlib, version, Any, TYPE_CHECKING, ...) is public.
    code = (
        "import json, types, gaavoid_cosim as gc\n"
        "def public(names): return sorted(n for n in names if not n.startswith('_'))\n"
        "first = public(dir(gc)), public(vars(gc))\n"
        "gc.run, gc.Plant, gc.sweep\n"
        "later = public(dir(gc))\n"
        "extra = [n for n in public(vars(gc)) if n not in gc.__all__]\n"
        "modules = [n for n in extra if isinstance(getattr(gc, n), types.ModuleType)\n"
        "           and getattr(gc, n).__name__ == 'gaavoid_cosim.' + n]\n"
        "print(json.dumps([first, later, extra, modules, gc.__all__]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (dir_first, vars_first), dir_later, extra, modules, all_names = json.loads(proc.stdout)
    api = sorted(n for n in all_names if not n.startswith("_"))
    assert dir_first == api and dir_later == api
    assert vars_first == []  # nothing public is bound before a name is asked for
    assert extra == modules  # only the sub-packages the loaded names imported
    assert "__version__" in all_names


def test_unknown_attribute_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = gc.nope  # type: ignore[attr-defined]


def test_public_callables_are_typed() -> None:
    for name in ("run", "sweep", "register_planner", "simulate", "save_runs"):
        sig = inspect.signature(getattr(gc, name))
        assert sig.return_annotation is not inspect.Signature.empty, name
        for param in sig.parameters.values():
            assert param.annotation is not inspect.Parameter.empty, (name, param.name)


class Straight:
    """Straight to the goal at 2 m/s: the README's ten-line planner."""

    def reset(self, seed: int) -> None:
        pass

    def step(self, t: float, inputs: gc.PlannerInputs) -> np.ndarray:
        d = inputs.goal - inputs.position
        return 2.0 * d / max(float(np.hypot(*d)), 1e-9)


def test_a_planner_instance_runs_and_is_measured(reference_fmu: Path) -> None:
    assert isinstance(Straight(), gc.Planner)
    result = gc.run(gc.RunConfig(seed=0, plant=reference_fmu, duration=2.0), planner=Straight())
    metrics = result.metrics()
    assert isinstance(metrics, gc.RunMetrics) and metrics.frames == 60
    # straight up the plane: x stays at the start's, y grows
    assert np.all(np.abs(result.log["x"] - 5.0) < 1e-6) and result.log["y"][-1] > 2.0
    assert np.all(result.log["planner_source"] == -1)  # it reports no decision


@pytest.fixture
def registered():
    from gaavoid_cosim.controllers.registry import unregister_planner

    gc.register_planner("straight-test", lambda stack: Straight())
    yield "straight-test"
    unregister_planner("straight-test")


def test_a_registered_name_works_in_a_config_and_in_a_sweep(
    registered: str, reference_fmu: Path, tmp_path: Path
) -> None:
    assert registered in gc.planner_names()
    by_name = gc.run(gc.RunConfig(planner=registered, plant=reference_fmu, duration=1.0))
    by_instance = gc.run(gc.RunConfig(plant=reference_fmu, duration=1.0), planner=Straight())
    np.testing.assert_array_equal(by_name.log["y"], by_instance.log["y"])
    grid = {
        "sweep": {"name": "api"},
        "base": {"planner": registered, "duration": 1.0, "plant": str(reference_fmu)},
        "grid": {"seed": [0, 1]},
    }
    table = gc.sweep(grid, jobs=1, out=tmp_path / "sweep", progress=False)
    assert len(table) == 2 and len(table.ok()) == 2 and not table.failed()


@pytest.mark.slow
def test_a_registered_name_works_on_the_command_line(
    registered: str, reference_fmu: Path, tmp_path: Path
) -> None:
    from gaavoid_cosim.cli import main

    args = ["run", "--planner", registered, "--plant", str(reference_fmu), "--pid", "fixed"]
    assert main([*args, "--duration", "1", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics_fixed_pid.json").read_text())
    assert metrics["config"]["planner"] == registered


def test_registration_refuses_what_it_cannot_honour() -> None:
    with pytest.raises(ValueError, match="built in"):
        gc.register_planner("paper", lambda stack: Straight())
    with pytest.raises(ValueError, match="callable"):
        gc.register_planner("x", 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="letters, digits"):
        gc.register_planner("two words", lambda stack: Straight())


def test_unknown_planner_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown planner 'mine'; known: paper, rollout, orca"):
        gc.RunConfig(planner="mine")


def test_a_planner_returning_garbage_is_named(reference_fmu: Path) -> None:
    class Broken(Straight):
        def step(self, t, inputs):
            return np.array([np.nan, 1.0])

    with pytest.raises(
        ValueError, match=rf"planner Broken \({re.escape(__name__)}\) returned array\(\[nan"
    ):
        gc.run(gc.RunConfig(plant=reference_fmu, duration=0.5), planner=Broken())


@pytest.mark.slow
def test_save_writes_what_the_cli_writes(reference_fmu: Path, tmp_path: Path) -> None:
    from gaavoid_cosim.cli import main

    cli_out, api_out = tmp_path / "cli", tmp_path / "api"
    args = ["run", "--seed", "2", "--duration", "1", "--pid", "adaptive", "--out", str(cli_out)]
    assert main([*args, "--plant", str(reference_fmu)]) == 0
    config = gc.RunConfig(seed=2, duration=1.0, pid="adaptive", plant=reference_fmu)
    written = gc.run(config).save(api_out)
    # the command adds its folder's manifest (and holds the folder's lock while it runs)
    cli_files = sorted(p.name for p in cli_out.iterdir() if p.name != "manifest.json")
    assert (cli_out / "manifest.json").is_file()
    assert sorted(p.name for p in api_out.iterdir()) == cli_files
    assert sorted(p.name for p in written.values()) == sorted(p.name for p in api_out.iterdir())
    cli_log = gc.RunLog.read_csv(cli_out / "log_adaptive_pid.csv")
    api_log = gc.RunLog.read_csv(api_out / "log_adaptive_pid.csv")
    for name in cli_log.columns:
        if name != "planner_time":  # wall time: differs between any two runs
            np.testing.assert_array_equal(api_log[name], cli_log[name], err_msg=name)
    header = (api_out / "log_adaptive_pid.csv").read_text().splitlines()[0]
    assert header.startswith("t [s],x [m],y [m],psi [rad],v [m/s]")


def test_metrics_of_a_run_that_never_started_name_the_cause(tmp_path: Path) -> None:
    class FailsAtReset:
        info = None

        def reset_pose(self, x0, y0, course0):
            raise gc.PlantError("the FMU refused to instantiate")

        def step(self, h, inputs):  # pragma: no cover - never reached
            raise AssertionError

        def speed_sensitivity(self, h):  # pragma: no cover - never reached
            return None

    result = gc.run(gc.RunConfig(duration=1.0), plant=FailsAtReset())
    assert result.error == "the FMU refused to instantiate" and len(result.log) == 0
    with pytest.raises(ValueError, match="no frame to measure: the FMU refused to instantiate"):
        result.metrics()


def test_a_sweep_from_an_unguarded_script_says_what_to_write(
    reference_fmu: Path, tmp_path: Path
) -> None:
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(
        "import gaavoid_cosim as gc\n"
        f"grid = {{'base': {{'duration': 0.5, 'plant': {str(reference_fmu)!r}}},"
        " 'grid': {'seed': [0, 1]}}\n"
        f"gc.sweep(grid, jobs=2, out={str(tmp_path / 'out')!r}, progress=False)\n"
    )
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
    assert proc.returncode != 0
    assert 'if __name__ == "__main__":' in proc.stderr and "worker process died" not in proc.stderr
    results = tmp_path / "out" / "results.csv"
    assert not results.exists() or len(results.read_text().splitlines()) <= 1  # no run was made
