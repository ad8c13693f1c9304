"""The master loop: time, order, logging, faults, and run(config)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.openloop import OpenLoopConfig, OpenLoopController
from gaavoid_cosim.core.boundary import BoundaryError
from gaavoid_cosim.core.loop import RunLimitError
from gaavoid_cosim.core.protocols import FrameCommand
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.cosim import CoSimulation, simulate
from gaavoid_cosim.experiments.limits import (
    WALL_BASE,
    WALL_PER_SIMULATED_SECOND,
    RunLimits,
    is_own_plant,
)
from gaavoid_cosim.experiments.runner import resolve_scenario, run
from gaavoid_cosim.fmi.isolated import IsolatedPlant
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


def test_a_controller_fault_names_the_controller_and_keeps_the_log_up_to_it(plant: Plant) -> None:
    sim = CoSimulation(
        controller=_FaultyController(), plant=plant, scenario=resolve_scenario("paper")
    )
    sim.reset(0, duration=5)
    with pytest.raises(BoundaryError, match=r"frame controller _FaultyController \(test_experi"):
        sim.run()
    with pytest.raises(ValueError, match=r"at t = 0.333333 s: FrameCommand: input tau_fl = nan"):
        sim.reset(0, duration=5)
        sim.run()
    result = sim.result()
    # ten frames were stepped; the eleventh was refused before it reached the plant
    assert len(result.log) == 10
    assert np.all(np.isfinite(result.log["v"]))
    assert result.log.obstacle_positions.shape[0] == 10


def test_a_controller_returning_no_frame_command_is_named(plant: Plant) -> None:
    class Dict(_FaultyController):
        def step(self, t, state, world, sensitivity):
            return {"tau_fl": 1.0}

    sim = CoSimulation(controller=Dict(), plant=plant, scenario=resolve_scenario("paper"))
    sim.reset(0, duration=1)
    with pytest.raises(
        BoundaryError,
        match=r"frame controller Dict \(test_experiments_cosim\) "
        r"returned \{'tau_fl': 1.0\} \(dict\) at t = 0 s, not a FrameCommand",
    ):
        sim.run()
    with pytest.raises(BoundaryError, match=r"returned \{'tau_fl': 1.0\} \(dict\)"):
        sim.step()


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


# ------------------------------------------------------------------ CoSimulation


class _ConstantPlanner:
    """Always asks for the same velocity."""

    def __init__(self, v: tuple[float, float]) -> None:
        self.v = np.asarray(v, dtype=float)

    def reset(self, seed: int) -> None:
        pass

    def step(self, t: float, inputs) -> np.ndarray:
        return self.v


def test_stepping_by_velocity_equals_a_run_with_that_planner(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    config = RunConfig(seed=2, plant=reference_fmu, duration=1.0)
    whole = run(config, planner=_ConstantPlanner((0.5, 1.5)))
    with CoSimulation(config) as sim:
        state = sim.reset()
        assert (state.x, state.y, state.v) == (5.0, 1.0, 0.0) and sim.t == 0.0
        while not sim.done:
            sim.step(velocity=[0.5, 1.5])
        stepped = sim.result()
    assert sim.frame == len(stepped.log) == len(whole.log) == 30 and sim.truncated
    for name in ("x", "y", "v", "course", "tau_drive", "tau_brake", "delta_cmd", "kp"):
        np.testing.assert_array_equal(stepped.log[name], whole.log[name], err_msg=name)
    assert np.all(np.isnan(stepped.log["planner_time"]))  # nobody planned inside the stack


def test_stepping_with_contract_inputs_drives_the_plant(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    with CoSimulation(RunConfig(plant=reference_fmu, duration=0.5)) as sim:
        sim.reset(seed=5)
        wheels = {n: 1.0 for n in ("tau_fl", "tau_fr", "tau_rl", "tau_rr")}
        while not sim.done:
            state = sim.step({**wheels, "delta_cmd": math.pi / 2})
        assert state.v > 0.05 and state.y > 1.0 and abs(state.x - 5.0) < 1e-9
        assert sim.world.scenario.name == "paper" and len(sim.world.obstacles()) == 15
        with pytest.raises(RuntimeError, match="has ended"):
            sim.step(wheels)


def test_stepping_with_no_decider_runs_the_whole_stack(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    config = RunConfig(seed=4, plant=reference_fmu, duration=1.0)
    whole = run(config)
    with CoSimulation(config) as sim:
        sim.reset()
        while not sim.done:
            sim.step()
        np.testing.assert_array_equal(sim.result().log["y"], whole.log["y"])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda sim: sim.step({"tau_front": 1.0}), "unknown plant inputs \\['tau_front'\\]"),
        (lambda sim: sim.step({"tau_fl": math.nan}), "input tau_fl = nan is not finite"),
        (lambda sim: sim.step({"tau_fl": "1.0"}), "input tau_fl = '1.0' \\(str\\) is not a real"),
        (lambda sim: sim.step({"tau_fl": True}), "input tau_fl = True \\(bool\\) is not a real"),
        (lambda sim: sim.step({"tau_fl": 1j}), "input tau_fl = 1j \\(complex\\) is not a real"),
        (lambda sim: sim.step({"tau_brake": -1.0}), "tau_brake = -1.0 N.m is negative"),
        (
            lambda sim: sim.step({"tau_rr": 1e308}),
            r"plant input tau_rr must be a number in \[-10,000, 10,000\] N.m .*got 1e\+308",
        ),
        (lambda sim: sim.step({"delta_cmd": 1e12}), r"delta_cmd .*unwrapped angle"),
        (lambda sim: sim.step(velocity=[1.0]), "1 items, not 2"),
        (lambda sim: sim.step(velocity=["1", "2"]), "'1' \\(str\\) is not a real number"),
        (lambda sim: sim.step(velocity=np.array([True, False])), "dtype bool is not real"),
        (lambda sim: sim.step(velocity=np.array([1j, 0])), "dtype complex128 is not real"),
        (lambda sim: sim.step(velocity=[1e300, 0.0]), "a speed of 1e\\+300 m/s, above the 100"),
        (lambda sim: sim.step({"tau_fl": 1.0}, velocity=[0, 1]), "not both"),
        (lambda sim: sim.reset(seed=-3), "seed must be an integer >= 0"),
    ],
)
def test_bad_steps_are_named(reference_fmu: Path, call, message: str) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    with CoSimulation(RunConfig(plant=reference_fmu, duration=0.5)) as sim:
        sim.reset()
        with pytest.raises(ValueError, match=message):
            call(sim)


def test_stepping_before_reset_says_so(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    sim = CoSimulation(RunConfig(plant=reference_fmu))
    with pytest.raises(RuntimeError, match="call reset"):
        sim.step()


def test_velocity_steps_need_the_paper_stack(plant: Plant) -> None:
    from gaavoid_cosim.experiments.cosim import CoSimulation

    with CoSimulation(controller=OpenLoopController(), plant=plant) as sim:
        sim.reset()
        with pytest.raises(ValueError, match="needs the paper's stack"):
            sim.step(velocity=[0.0, 1.0])
        sim.step()  # the open-loop controller decides
        assert sim.frame == 1 and sim.result().config is None


# ------------------------------------------------------------------ isolation and bounds


def test_a_run_isolates_a_foreign_fmu_and_gets_the_same_numbers(reference_fmu: Path) -> None:
    """The session's reference build lives outside fmu/: to the runner it is foreign."""
    config = RunConfig(seed=4, plant=reference_fmu, duration=2.0)
    with CoSimulation(config) as sim:
        assert isinstance(sim.plant, IsolatedPlant)
        sim.reset()
        isolated = sim.run()
    local = run(config, limits=RunLimits(isolate="never"))
    assert isolated.error is None and local.error is None and len(local.log) == 60
    for name in local.log.columns:
        if name != "planner_time":
            np.testing.assert_array_equal(isolated.log[name], local.log[name], err_msg=name)


def test_own_builds_and_foreign_fmus_are_told_apart(reference_fmu: Path) -> None:
    from gaavoid_cosim.experiments.runner import default_plant_path

    assert is_own_plant(default_plant_path())
    assert not is_own_plant(reference_fmu)
    assert RunLimits().isolates(reference_fmu)
    assert RunLimits(isolate="always").isolates(default_plant_path())
    assert not RunLimits(isolate="never").isolates(reference_fmu)


def test_the_log_file_is_written_as_the_run_goes(reference_fmu: Path, tmp_path: Path) -> None:
    streamed = tmp_path / "log.csv"
    result = run(RunConfig(seed=1, plant=reference_fmu, duration=1.0), log_file=streamed)
    assert streamed.read_text() == result.log.write_csv(tmp_path / "again.csv").read_text()


@pytest.mark.parametrize(
    ("duration", "message"),
    [
        (
            1e5,
            r"duration 100000 s at 30 Hz would be 3,000,000 frames, more than the "
            r"1,000,000 a run may have \(at most 33333.3 s at 30 Hz\)",
        ),
        (1e-6, r"duration 1e-06 s at 30 Hz is shorter than one frame"),
    ],
)
def test_absurd_durations_are_refused_before_anything_starts(duration, message) -> None:
    with pytest.raises(RunLimitError, match=message):
        CoSimulation(RunConfig(duration=duration), plant="/nonexistent.fmu")
    sim = CoSimulation(controller=OpenLoopController(), plant=_NeverPlant())
    with pytest.raises(RunLimitError, match=message):
        sim.reset(duration=duration)


class _NeverPlant:
    """A plant that must never be reached."""

    info = "never"

    def reset_pose(self, *args):
        raise AssertionError("reset_pose reached")

    step = speed_sensitivity = reset_pose


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"isolate": "sometimes"}, "isolate must be one of auto, always, never"),
        ({"step_timeout": 0}, "step_timeout must be a finite time > 0 s"),
        ({"start_timeout": math.inf}, "start_timeout must be a finite time > 0 s"),
        ({"wall_limit": -1.0}, "wall_limit must be a finite time > 0 s"),
        ({"wall_limit": "10"}, "wall_limit must be a number of seconds"),
        ({"check_motion": 1}, "check_motion must be True or False"),
    ],
)
def test_bad_limits_are_named(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        RunLimits(**kwargs)


def test_the_default_wall_limit_grows_with_the_duration() -> None:
    assert RunLimits().wall_limit_for(60.0) == WALL_BASE + 60.0 * WALL_PER_SIMULATED_SECOND
    assert RunLimits(wall_limit=5.0).wall_limit_for(60.0) == 5.0


def test_the_reference_plant_runs_as_before_it_was_identified(reference_fmu: Path) -> None:
    """The identified stack (all-wheel steering, the FMU's parameters) changes no number."""
    from gaavoid_cosim.controllers.stack import PaperController

    config = RunConfig(seed=2, plant=reference_fmu, planner="rollout", duration=2.0)
    told = run(config)
    assert told.plant_model is not None
    assert told.plant_model["kinematics"] == "all_wheel_steer (identified)"
    assert told.describe()["plant_model"]["vehicle_source"] == "fmu parameters"
    untold = run(config, controller=PaperController(config.stack_config()))
    assert untold.plant_model is None  # its own controller: nothing was told
    assert len(told.log) == len(untold.log) == 60
    for name in told.log.columns:
        if name != "planner_time":  # wall time
            np.testing.assert_array_equal(told.log[name], untold.log[name], err_msg=name)


# ----------------------------------------------------------------------------- the FMI interface


def test_the_interface_is_a_checked_setting() -> None:
    from gaavoid_cosim.experiments.config import INTERFACES, plant_kind

    assert RunConfig().interface == "auto" and INTERFACES == ("auto", "me", "cs")
    assert [RunConfig(interface=i).plant_kind for i in INTERFACES] == ["auto", "ME", "CS"]
    assert plant_kind("cs") == "CS"
    for bad in ("ME", "co-sim", "", None):
        with pytest.raises(ValueError, match="RunConfig.interface must be one of auto, me, cs"):
            RunConfig(interface=bad)


@pytest.mark.parametrize("isolate", ["never", "always"])
def test_the_interface_reaches_the_plant_and_the_metrics(
    reference_fmu: Path, tmp_path: Path, isolate: str
) -> None:
    from fmu_variants import offers, without_interface

    from gaavoid_cosim.fmi.plant import PlantLoadError

    me_only = without_interface(reference_fmu, "CS", tmp_path / "me_only.fmu")
    assert offers(me_only) == {"ME"}
    limits = RunLimits(isolate=isolate)
    result = run(RunConfig(seed=1, plant=me_only, interface="me", duration=0.3), limits=limits)
    record = result.describe()
    assert record["config"]["interface"] == "me"
    assert record["plant"]["interface"] == "ME" and record["plant"]["path"] == str(me_only)
    # "cs" on an FMU without CoSimulation: refused when the plant opens, naming what it offers
    with pytest.raises(PlantLoadError, match=r"me_only.fmu: has no CS interface \(offers: ME\)"):
        run(RunConfig(seed=1, plant=me_only, interface="cs", duration=0.3), limits=limits)


def test_auto_steps_cosimulation_when_the_fmu_has_it(reference_fmu: Path, tmp_path: Path) -> None:
    from fmu_variants import offers

    from gaavoid_cosim.experiments.runner import interface_of

    both = offers(reference_fmu)
    assert interface_of(reference_fmu, "auto") == ("CS" if "CS" in both else "ME")
    assert interface_of(reference_fmu, "me") == "ME"


def test_both_interfaces_run_and_each_is_recorded(reference_fmu: Path, tmp_path: Path) -> None:
    from fmu_variants import offers, without_interface

    from gaavoid_cosim.fmi.plant import PlantLoadError

    if offers(reference_fmu) != {"ME", "CS"}:
        pytest.skip("this build of the reference plant has one interface")
    ran = {}
    for asked in ("auto", "me", "cs"):
        result = run(RunConfig(seed=1, plant=reference_fmu, interface=asked, duration=0.3))
        ran[asked] = result.describe()["plant"]["interface"]
        assert len(result.log) == 9 and result.error is None
    assert ran == {"auto": "CS", "me": "ME", "cs": "CS"}
    cs_only = without_interface(reference_fmu, "ME", tmp_path / "cs_only.fmu")
    with pytest.raises(PlantLoadError, match=r"cs_only.fmu: has no ME interface \(offers: CS\)"):
        run(RunConfig(seed=1, plant=cs_only, interface="me", duration=0.3))


# ----------------------------------------------------------------------------- one pass from config


def test_resolve_builds_the_run_once_with_the_reading_parsed_once(monkeypatch) -> None:
    from gaavoid_cosim.experiments import readings
    from gaavoid_cosim.experiments.config import ResolvedRun

    config = RunConfig(seed=5, period=7, duration=2.0, reading="perception_range=4", population=6)
    calls: list[object] = []
    parse = readings.load_reading
    monkeypatch.setattr(readings, "load_reading", lambda spec: calls.append(spec) or parse(spec))
    resolved = config.resolve()
    assert calls == ["perception_range=4"]
    assert isinstance(resolved, ResolvedRun) and resolved.config is config and resolved.seed == 5
    assert resolved.scenario.perception.range == 4.0  # the reading applied to the scenario
    assert (resolved.limit, resolved.frames) == (2.0, 60)
    assert resolved.stack.planner.population == 6 and resolved.stack.reference.period == 7
    assert resolved.stack == config.stack_config(resolved.scenario.run.frame_rate)
    assert (resolved.plant, resolved.plant_map, resolved.plant_kind) == (None, None, "auto")
    assert RunConfig(interface="cs").resolve().plant_kind == "CS"


def test_resolve_refuses_an_absurd_run_before_anything_opens() -> None:
    with pytest.raises(RunLimitError, match="more than the 1,000,000 a run may have"):
        RunConfig(duration=1e5).resolve()
    with pytest.raises(
        ValueError, match=r"RunConfig.period = 60 frames is longer than the run.s 15"
    ):
        RunConfig(period=60, duration=0.5).resolve(resolve_scenario("dense"))


def test_a_cosimulation_reads_its_resolved_run_only(plant: Plant, monkeypatch) -> None:
    from gaavoid_cosim.experiments import config as config_module
    from gaavoid_cosim.experiments import readings

    resolved = RunConfig(seed=2, duration=1.0, reading="perception_range=4").resolve()

    def refused(*args, **kwargs):
        raise AssertionError("the configuration was read again")

    for module, name in (
        (readings, "load_reading"),
        (config_module, "resolve_scenario"),
        (config_module.RunConfig, "stack_config"),
        (config_module.RunConfig, "resolve"),
    ):
        monkeypatch.setattr(module, name, refused)
    sim = CoSimulation(resolved, plant=plant)
    assert sim.resolved is resolved and sim.scenario is resolved.scenario
    sim.reset()
    assert sim.frame == 0 and sim.run().log["t"].size == 30
    with pytest.raises(ValueError, match=r"give the scenario to RunConfig.resolve\(scenario=...\)"):
        CoSimulation(resolved, plant=plant, scenario=resolve_scenario("paper"))
