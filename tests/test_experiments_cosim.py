"""The master loop: time, order, logging, faults, and run(config)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.openloop import OpenLoopConfig, OpenLoopController
from gaavoid_cosim.core.protocols import FrameCommand
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.cosim import simulate
from gaavoid_cosim.experiments.runner import resolve_scenario, run
from gaavoid_cosim.fmi.plant import Plant

H = 1.0 / 30.0


@pytest.fixture(scope="module")
def plant(reference_fmu: Path):
    with Plant(reference_fmu) as p:
        yield p


def test_open_loop_twenty_seconds(plant: Plant) -> None:
    scenario = resolve_scenario("paper")
    ctrl = OpenLoopController(OpenLoopConfig(torque=0.5, delta_cmd=math.pi / 2))
    result = simulate(plant, ctrl, scenario, seed=3, duration=20.0, stop_at_goal=False)
    log = result.log
    assert result.error is None and result.goal_time is None
    assert len(log) == 600
    np.testing.assert_allclose(np.diff(log["t"]), H, rtol=0, atol=1e-12)
    assert log.obstacle_positions.shape == (600, scenario.n_obstacles, 2)
    # straight up the plane, approaching the 2 N.m terminal speed with tau = m_eff / b_v
    from plant_models.reference import ReferencePlantParams, terminal_speed

    p = ReferencePlantParams()
    tau = (p.m + 4 * p.J_w / p.r_w**2) / p.b_v
    t_end = log["t"][-1]
    assert log["v"][-1] == pytest.approx(terminal_speed(2.0) * -math.expm1(-t_end / tau), rel=2e-3)
    assert np.all(np.abs(log["x"] - 5.0) < 1e-9)
    # row k holds the outputs at t_k: the robot starts at rest at the scenario start
    assert (log["x"][0], log["y"][0], log["v"][0]) == (5.0, 1.0, 0.0)


def test_goal_stops_the_run(plant: Plant) -> None:
    scenario = resolve_scenario("paper")
    ctrl = OpenLoopController(OpenLoopConfig(torque=1.0, delta_cmd=math.pi / 2))
    result = simulate(plant, ctrl, scenario, seed=0, duration=30.0)
    assert result.goal_time is not None
    # the centre entered the goal box [18.5, 19.5] in y between the last logged frame and the stop
    assert result.log["y"][-1] < 18.5 + 1e-9
    assert result.goal_time == pytest.approx(len(result.log) * H)


class _FaultyController:
    """Sends a NaN torque at frame 10, as a broken controller would."""

    def reset(self, seed: int) -> None:
        self.k = 0

    def step(self, t, state, world, sensitivity) -> FrameCommand:
        self.k += 1
        tau = math.nan if self.k > 10 else 0.5
        names = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")
        return FrameCommand({n: tau for n in names} | {"tau_brake": 0.0, "delta_cmd": 1.57})


def test_fault_keeps_the_log_up_to_it(plant: Plant) -> None:
    result = simulate(plant, _FaultyController(), resolve_scenario("paper"), seed=0, duration=5)
    assert result.error is not None and "input tau_fl is nan" in result.error
    # ten frames were stepped; the eleventh was logged with its command, then refused
    assert len(result.log) == 11
    assert np.all(np.isfinite(result.log["v"]))
    assert result.log.obstacle_positions.shape[0] == 11


def test_run_is_deterministic(reference_fmu: Path) -> None:
    config = RunConfig(seed=4, plant=reference_fmu, duration=3.0)
    a, b = run(config), run(config)
    for name in a.log.columns:
        if name == "planner_time":
            continue
        np.testing.assert_array_equal(a.log[name], b.log[name], err_msg=name)
    np.testing.assert_array_equal(a.log.obstacle_positions, b.log.obstacle_positions)


def test_different_seeds_differ(reference_fmu: Path) -> None:
    a = run(RunConfig(seed=1, plant=reference_fmu, duration=1.0))
    b = run(RunConfig(seed=2, plant=reference_fmu, duration=1.0))
    assert not np.array_equal(a.log.obstacle_positions, b.log.obstacle_positions)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"pid": "pd"}, "pid must be one of"),
        ({"seed": -1}, "seed must be an integer"),
        ({"weights": (0.5, 0.5, 0.5)}, "weights"),
        ({"period": 0}, "period"),
        ({"duration": 0.0}, "duration"),
        ({"population": 0}, "population"),
    ],
)
def test_bad_run_config_is_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RunConfig(**kwargs)


def test_csv_round_trip(plant: Plant, tmp_path: Path) -> None:
    from gaavoid_cosim.core.runlog import RunLog

    result = simulate(plant, OpenLoopController(), resolve_scenario("paper"), seed=0, duration=1.0)
    path = result.log.write_csv(tmp_path / "log.csv")
    back = RunLog.read_csv(path, obstacle_radii=result.log.obstacle_radii)
    for name in ("t", "x", "y", "v", "tau_drive"):
        np.testing.assert_allclose(back[name], result.log[name], rtol=1e-15, err_msg=name)
    np.testing.assert_allclose(back.obstacle_positions, result.log.obstacle_positions, rtol=1e-15)
