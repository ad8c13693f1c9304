"""Tests of the control stack: planner selection and the emergency brake."""

from __future__ import annotations

import importlib.util
import json
import math
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.controllers.peers import StraightPlanner
from gaavoid_cosim.controllers.planner import GAPlanner, PaperEvaluator, PlannerDecision
from gaavoid_cosim.controllers.rollout import RolloutEvaluator
from gaavoid_cosim.controllers.stack import PLANNERS, PaperController, StackConfig, make_planner
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.world import World, load_scenario

HAS_PYRVO = importlib.util.find_spec("pyrvo") is not None


@pytest.mark.parametrize("name", PLANNERS)
def test_each_planner_name_selects_its_planner(name):
    if name == "orca" and not HAS_PYRVO:
        pytest.skip("pyrvo not installed")
    cfg = RunConfig(planner=name).stack_config()
    assert cfg.planner_name == name
    planner = make_planner(cfg)
    if name == "paper":
        assert isinstance(planner, GAPlanner) and type(planner.evaluator) is PaperEvaluator
    elif name == "rollout":
        assert isinstance(planner, GAPlanner) and isinstance(planner.evaluator, RolloutEvaluator)
    elif name == "orca":
        from gaavoid_cosim.controllers.peers import OrcaPlanner

        assert isinstance(planner, OrcaPlanner)
    else:
        assert isinstance(planner, StraightPlanner)


def test_unknown_planner_is_named_with_the_known_ones():
    with pytest.raises(ValueError, match="unknown planner 'nope'; known: paper, rollout, orca"):
        StackConfig.paper(planner_mode="nope")
    with pytest.raises(ValueError, match="unknown planner 'nope'; known: paper, rollout"):
        RunConfig(planner="nope")
    with pytest.raises(ValueError, match="not the GA mode 'paper'"):
        StackConfig(replacement="paper")


def test_rollout_mode_models_the_stack_it_runs_in():
    cfg = RunConfig(planner="rollout", period=5, pid="fixed").stack_config()
    evaluator = make_planner(cfg).evaluator
    assert evaluator.loop.reference.period == 5
    assert evaluator.loop.speed.adaptive is False
    assert evaluator.loop.frame_period == pytest.approx(1.0 / 30.0)
    assert PaperController(cfg)._needs_loop
    assert not PaperController(RunConfig(planner="paper").stack_config())._needs_loop


def test_configs_are_plain_and_picklable():
    for name in ("paper", "rollout", "straight"):
        cfg = RunConfig(planner=name).stack_config()
        assert pickle.loads(pickle.dumps(cfg)) == cfg


class _Braking:
    """A planner stub whose decision is the rollout mode's emergency brake."""

    last_decision = None

    def reset(self, seed=None):
        pass

    def step(self, t, inputs):
        self.last_decision = PlannerDecision(np.zeros(2), -math.inf, True, True, "brake", 3)
        return np.zeros(2)


def test_emergency_brake_cuts_drive_and_holds_course():
    cfg = RunConfig(planner="rollout").stack_config()
    ctrl = PaperController(cfg)
    ctrl.reset(0)
    ctrl.planner = _Braking()
    world = World(load_scenario("paper"), seed=0)
    state = RobotState(x=5.0, y=5.0, psi=0.0, v=2.5, course=1.4, delta=1.4)
    cmd = ctrl.step(0.0, state, world, None)
    for wheel in ("tau_fl", "tau_fr", "tau_rl", "tau_rr"):
        assert cmd.inputs[wheel] == 0.0
    assert cmd.inputs["tau_brake"] == cfg.loop.brake_torque == cfg.speed.brake_torque_max
    assert cmd.inputs["delta_cmd"] == pytest.approx(1.4)
    assert cmd.record["planner_fallback"] == 1.0


def test_emergency_brake_of_a_car_holds_its_steering():
    from gaavoid_cosim.core.kinematics import Kinematics

    car = Kinematics("front_steer", wheelbase=0.6, rear_axle=0.3)
    cfg = replace(RunConfig(planner="rollout").stack_config(), kinematics=car)
    ctrl = PaperController(cfg)
    ctrl.reset(0)
    ctrl.planner = _Braking()
    world = World(load_scenario("paper"), seed=0)
    # body yawed 1.2 rad, wheels at 0.3 rad: course = psi + atan(tan(0.3) / 2)
    state = RobotState(x=5.0, y=5.0, psi=1.2, v=2.5, course=1.2 + car.side_slip(0.3), delta=0.3)
    cmd = ctrl.step(0.0, state, world, None)
    assert cmd.inputs["tau_fl"] == 0.0 and cmd.inputs["tau_brake"] == cfg.loop.brake_torque
    assert cmd.inputs["delta_cmd"] == 0.3  # not course - psi, which a car cannot hold at rest


@pytest.mark.slow
def test_cli_run_selects_the_rollout_mode(tmp_path: Path, reference_fmu: Path):
    from gaavoid_cosim.cli import main

    out = tmp_path / "run"
    code = main(
        [
            "run",
            "--planner",
            "rollout",
            "--pid",
            "fixed",
            "--duration",
            "0.5",
            "--plant",
            str(reference_fmu),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    metrics = json.loads((out / "metrics_fixed_pid.json").read_text())
    assert metrics["config"]["planner"] == "rollout"
    assert metrics["frames"] == 15


def test_kinematics_reach_the_steering_and_the_rollout_model():
    from gaavoid_cosim.core.kinematics import Kinematics

    assert StackConfig().kinematics == Kinematics()
    car = Kinematics("front_steer", wheelbase=0.6, rear_axle=0.3, steer_max=math.radians(35))
    cfg = replace(StackConfig.paper(planner_mode="rollout"), kinematics=car)
    ctrl = PaperController(cfg)
    assert ctrl.steering.kinematics is car
    assert ctrl.planner.evaluator.loop.kinematics is car
    assert cfg.loop.kinematics is car
    with pytest.raises(ValueError, match="StackConfig.kinematics must be a Kinematics"):
        StackConfig(kinematics="front_steer")  # type: ignore[arg-type]


# ------------------------------------------------------------- the lean frame: same numbers


def _controller_state(ctrl: PaperController) -> tuple:
    """Everything the stack below the planner carries from one frame to the next."""
    speed, steering, reference = ctrl.speed, ctrl.steering, ctrl.reference
    cmd = speed.last_command
    return (
        reference.history.tobytes(),
        reference.count,
        speed.state_vector.tobytes(),
        speed.last_error,
        speed.adaptation_error,
        speed.paper_ratio,
        None if cmd is None else (cmd.drive_torque_per_wheel, cmd.brake_torque_per_wheel,
                                  cmd.u_total, cmd.saturated),
        steering.last_delta_cmd,
        steering.last_reference,
    )  # fmt: skip


def _same(a: object, b: object) -> bool:
    """Equal, with NaN equal to NaN (bit for bit for floats)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


@pytest.mark.parametrize("pid", ["fixed", "adaptive"])
def test_the_fused_stack_below_the_planner_computes_what_the_controllers_do(pid):
    """controllers.frame against the three controllers' own steps, on random frames."""
    cfg = RunConfig(pid=pid).stack_config()
    fused, objects = PaperController(cfg), PaperController(cfg)
    assert fused._fuse
    objects._fuse = False
    rng = np.random.default_rng(7)
    for ctrl in (fused, objects):
        ctrl.reset(0)
    used = {"hold": 0, "brake rule": 0}
    for k in range(400):
        # slow and fast references, sharp turns (the brake rule), tiny ones (hold)
        scale = [0.01, 0.5, 3.0][k % 3]
        v_plan = rng.normal(size=2) * scale
        state = RobotState(
            x=float(rng.uniform(0, 10)),
            y=float(rng.uniform(0, 20)),
            psi=float(rng.uniform(-3, 3)),
            v=float(rng.uniform(-0.2, 3.0)),
            course=float(rng.uniform(-3, 3)),
            delta=float(rng.uniform(-1, 1)),
        )
        s = float(rng.uniform(0.004, 0.012))
        a = fused.follow(k / 30, state, v_plan, s, planner_time=0.001)
        b = objects.follow(k / 30, state, v_plan, s, planner_time=0.001)
        assert a.inputs == b.inputs, k
        assert _same(tuple(a.record.items()), tuple(b.record.items())), k
        assert _same(_controller_state(fused), _controller_state(objects)), k
        used["brake rule"] += a.record["steer_brake"] == 1.0
        used["hold"] += scale == 0.01
    assert all(used.values()), used  # both special paths were taken


def test_a_non_finite_planner_output_is_named_on_the_fused_path_too():
    ctrl = PaperController(RunConfig().stack_config())
    ctrl.reset(0)
    state = RobotState(x=5.0, y=5.0, psi=0.0, v=1.0, course=0.0, delta=0.0)
    with pytest.raises(ValueError, match=r"the desired velocity \(v_plan\) array\(\[nan,  1\.\]\)"):
        ctrl.follow(0.0, state, np.array([math.nan, 1.0]), 0.008)


def _decision_fields(d: PlannerDecision) -> tuple:
    return (
        tuple(d.velocity.tolist()),
        d.fitness,
        d.feasible,
        d.fallback_used,
        d.source,
        d.n_obstacles,
        d.predicted_contact,
    )


@pytest.mark.parametrize("pid", ["fixed", "adaptive"])
def test_the_paper_modes_fast_path_decides_what_the_planner_decides(pid):
    """PaperController's fast path (decide_on_world) against planner.step, on random frames.

    Robot states are drawn over the plane and next to obstacles, so that the
    GA's best row is sometimes infeasible and the fallback decides.
    """
    cfg = RunConfig(pid=pid).stack_config()
    fast, general = PaperController(cfg), PaperController(cfg)
    assert fast._fast is fast.planner
    general._fast = None
    scenario = load_scenario("paper")
    worlds = [World(scenario, 3), World(scenario, 3)]
    rng = np.random.default_rng(11)
    for ctrl in (fast, general):
        ctrl.reset(5)
    sources = set()
    h = scenario.run.frame_period
    for k in range(300):
        if k % 4 == 3:  # on top of an obstacle: nothing is feasible
            ox, oy = worlds[0].obstacles().positions[k % worlds[0].n_obstacles]
            x, y = float(ox) + 0.05, float(oy) - 0.05
        else:
            x, y = float(rng.uniform(0.5, 9.5)), float(rng.uniform(0.5, 19.5))
        state = RobotState(
            x=x,
            y=y,
            psi=0.0,
            v=float(rng.uniform(0.0, 3.0)),
            course=float(rng.uniform(-3, 3)),
            delta=float(rng.uniform(-0.5, 0.5)),
        )
        s = None if k % 5 == 0 else float(rng.uniform(0.004, 0.012))
        a = fast.step(k * h, state, worlds[0], s)
        b = general.step(k * h, state, worlds[1], s)
        ra, rb = dict(a.record), dict(b.record)
        ra.pop("planner_time"), rb.pop("planner_time")
        assert a.inputs == b.inputs, k
        assert _same(tuple(ra.items()), tuple(rb.items())), k
        da, db = fast.planner.last_decision, general.planner.last_decision
        assert _same(_decision_fields(da), _decision_fields(db)), k
        sources.add(da.source)
        for w in worlds:
            w.step(h)
    assert "ga" in sources and len(sources) > 1, sources  # the fallback decided too


GOLDEN_FRAME = Path(__file__).parents[1] / "support" / "golden" / "golden_frame.json"


def _golden_runs() -> dict:
    return json.loads(GOLDEN_FRAME.read_text())["runs"]


@pytest.mark.parametrize("case", sorted(_golden_runs()))
def test_runs_compute_the_numbers_the_frame_loop_computed_before_it_was_made_lean(
    case: str, reference_fmu: Path
):
    """Stored values come from the code before the lean-frame change (golden_frame.json).

    The plant steps Model Exchange (the reference) so that only the frame code
    is under test; the tolerance allows for a rebuilt FMU's last bits.
    """
    from gaavoid_cosim.experiments.limits import RunLimits
    from gaavoid_cosim.experiments.runner import run

    want = _golden_runs()[case]
    planner, pid, seed, duration = case.split("/")
    config = RunConfig(
        scenario="paper",
        seed=int(seed),
        planner=planner,
        pid=pid,
        duration=float(duration),
        plant=reference_fmu,
        interface="me",
    )
    log = run(config, limits=RunLimits(isolate="never")).log
    assert len(log) == want["frames"]
    rows = want["rows"]
    for name in ("x", "y", "v", "tau_drive", "tau_brake", "delta_cmd", "kp", "v_ref"):
        np.testing.assert_allclose(log[name][rows], want[name], rtol=1e-7, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(
        log.obstacle_positions[rows, 0, 0], want["obs0_x"], rtol=0, atol=1e-12
    )
