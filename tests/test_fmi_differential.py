"""Differential drive (skid steer): kinematic class, mapping, steering law, draft, plant."""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gaavoid_cosim.controllers.actuation import combine
from gaavoid_cosim.controllers.speed import SpeedCommand
from gaavoid_cosim.controllers.steering import SteeringConfig, SteeringController
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.fmi.mapping import MappingError, PlantMapping, load_mapping
from gaavoid_cosim.reports.plants import FOREIGN_DIR

SKID_MAP = FOREIGN_DIR / "skid_steer.map.toml"
H = 1.0 / 30.0


def _shipped() -> dict:
    return tomllib.loads(SKID_MAP.read_text())


# ------------------------------------------------------------------ kinematic class


def test_differential_needs_a_track_and_has_no_steering() -> None:
    kin = Kinematics("differential", track=0.5)
    assert not kin.steers and kin.turns_in_place
    assert kin.side_slip(0.4) == 0.0 and kin.yaw_rate(2.0, 0.4) == 0.0
    assert kin.describe() == "differential, track 0.5 m (default)"
    assert kin.as_dict()["track"] == 0.5
    with pytest.raises(ValueError, match="track is required"):
        Kinematics("differential")
    with pytest.raises(ValueError, match="steer_max: a differential plant has no steering"):
        Kinematics("differential", track=0.5, steer_max=0.5)
    with pytest.raises(ValueError, match="track is for differential only"):
        Kinematics("all_wheel_steer", track=0.5)


# ------------------------------------------------------------------ mapping


def test_shipped_skid_steer_mapping() -> None:
    m = load_mapping(SKID_MAP)
    assert m.kinematics == Kinematics("differential", track=0.5, source="declared")
    assert m.inputs["delta_cmd"].ignore
    sides = {f.variable: f.sources for f in m.fan_in}
    assert sides == {"TqLeft": ("tau_fl", "tau_rl"), "TqRight": ("tau_fr", "tau_rr")}


def test_differential_defaults_drop_the_steering() -> None:
    data = _shipped()
    del data["inputs"]["delta_cmd"]
    del data["outputs"]["delta"]
    m = PlantMapping.from_dict(data, "skid.toml")
    assert m.inputs["delta_cmd"].ignore and m.inputs["delta_cmd"].variable is None
    assert "delta" in m.derived and m.derived["delta"]({}) == 0.0


def _bad(change) -> str:
    data = _shipped()
    change(data)
    with pytest.raises(MappingError) as info:
        PlantMapping.from_dict(data, "skid.toml")
    return str(info.value)


def test_differential_schema_errors_name_the_key() -> None:
    msg = _bad(lambda d: d["plant"].pop("track"))
    assert msg.startswith("skid.toml: [plant.track] missing: a differential plant needs its track")
    msg = _bad(lambda d: d["plant"].update(steer_max=0.5))
    assert "[plant.steer_max] is for a plant that steers" in msg
    msg = _bad(lambda d: d["inputs"].update(delta_cmd="steer"))
    assert "[inputs.delta_cmd] a differential plant has no steering input" in msg
    msg = _bad(lambda d: d["fan_in"][0].update(sources=["tau_fl", "tau_fr"]))
    assert "[fan_in.0.sources] 'TqLeft' sums wheels of both sides ['tau_fl', 'tau_fr']" in msg
    msg = _bad(lambda d: d["plant"].update(track=-1.0))
    assert "[plant.track]" in msg

    def to_front(d: dict) -> None:
        d["plant"].update(kinematics="front_steer", wheelbase=0.6)

    assert "[plant.track] is for kinematics = 'differential'" in _bad(to_front)


# ------------------------------------------------------------------ steering law


def _state(psi: float, v: float = 0.0) -> RobotState:
    return RobotState(x=1.0, y=1.0, psi=psi, v=v, course=psi, delta=0.0)


def _heading(angle: float, speed: float = 1.0) -> np.ndarray:
    return speed * np.array([math.cos(angle), math.sin(angle)])


def test_heading_error_becomes_a_torque_difference() -> None:
    cfg = SteeringConfig()
    ctl = SteeringController(cfg, Kinematics("differential", track=0.5))
    cmd = ctl.step(0.0, _heading(0.1), _state(0.0))
    assert cmd.delta_cmd == 0.0
    assert cmd.turn_torque == pytest.approx(cfg.yaw_gain * 0.1)
    assert cmd.braking  # 0.1 rad > 2 deg: the paper's rule, the robot turns in place
    # a reference to the right turns clockwise, capped
    cmd = ctl.step(H, _heading(-2.5), _state(0.0))
    assert cmd.turn_torque == -cfg.turn_torque_max
    # the yaw rate measured between frames damps the turn
    ctl.reset()
    ctl.step(0.0, _heading(0.2), _state(0.0))
    cmd = ctl.step(H, _heading(0.2), _state(0.01))
    expected = cfg.yaw_gain * 0.19 - cfg.yaw_damping * 0.01 / H
    assert cmd.turn_torque == pytest.approx(expected)


def test_without_a_reference_direction_the_heading_goal_is_held() -> None:
    ctl = SteeringController(kinematics=Kinematics("differential", track=0.5))
    ctl.step(0.0, _heading(0.1), _state(0.0))
    cmd = ctl.step(H, np.zeros(2), _state(0.005))
    # goal 0.1 rad held, 0.095 rad to go, yaw rate 0.005 rad per frame
    assert cmd.turn_torque == pytest.approx(20.0 * 0.095 - 5.0 * 0.005 / H)
    ctl.reset()
    assert ctl.step(0.0, np.zeros(2), _state(0.7)).turn_torque == 0.0  # no goal yet: hold


def test_combine_drives_the_sides_apart() -> None:
    speed = SpeedCommand(2.0, 0.0, 8.0, False)
    ctl = SteeringController(kinematics=Kinematics("differential", track=0.5))
    steer = ctl.step(0.0, _heading(0.1), _state(0.1))  # on course: no cut
    assert not steer.cuts_drive
    steer = type(steer)(0.0, 0.0, False, 0.0, turn_torque=1.5)
    act = combine(speed, steer)
    assert (act.tau_fl, act.tau_rl) == (0.5, 0.5)
    assert (act.tau_fr, act.tau_rr) == (3.5, 3.5)
    assert act.u_applied == pytest.approx(8.0) and act.delta_cmd == 0.0


def test_other_classes_have_no_turn_torque() -> None:
    cmd = SteeringController().step(0.0, _heading(0.3), _state(0.0))
    assert cmd.turn_torque == 0.0 and cmd.delta_cmd == pytest.approx(0.3)


def test_config_rejects_bad_turn_gains() -> None:
    for name in ("yaw_gain", "yaw_damping", "turn_torque_max"):
        with pytest.raises(ValueError, match=name):
            SteeringConfig(**{name: -1.0})


# ------------------------------------------------------------------ draft


def _description(*variables: tuple[str, str, str]):
    def var(name: str, causality: str, text: str) -> SimpleNamespace:
        return SimpleNamespace(
            name=name,
            causality=causality,
            type="Float64",
            unit=None,
            declaredType=None,
            description=text,
            start="0.45" if causality == "parameter" else None,
            initial="exact" if causality == "parameter" else None,
        )

    return SimpleNamespace(modelVariables=[var(*v) for v in variables])


_SKID_VARIABLES = (
    ("TqLeft", "input", "drive torque of the left side, N.m"),
    ("TqRight", "input", "drive torque of the right side, N.m"),
    ("Brake", "input", "brake torque per wheel, N.m"),
    ("x", "output", ""),
    ("y", "output", ""),
    ("yaw", "output", ""),
    ("speed", "output", ""),
    ("x0", "parameter", ""),
    ("y0", "parameter", ""),
    ("yaw0", "parameter", ""),
)


def test_draft_proposes_differential_for_left_and_right_inputs() -> None:
    from gaavoid_cosim.fmi.draft import draft_from_description, render_draft

    md = _description(*_SKID_VARIABLES, ("track", "parameter", "left to right wheels, m"))
    draft = draft_from_description("skid.fmu", md)
    assert draft.kinematics == Kinematics("differential", track=0.45, source="declared")
    assert not any("delta" in p or "steer" in p for p in draft.problems), draft.problems
    mapping = PlantMapping.from_dict(tomllib.loads(render_draft(draft)), "draft.toml")
    assert mapping.kinematics is not None and mapping.kinematics.kind == "differential"
    assert mapping.inputs["delta_cmd"].ignore
    assert {f.variable: f.sources for f in mapping.fan_in} == {
        "TqLeft": ("tau_fl", "tau_rl"),
        "TqRight": ("tau_fr", "tau_rr"),
    }
    assert mapping.derived["course"]({"yaw": 0.7}) == 0.7  # the body moves along its heading
    assert mapping.derived["delta"]({}) == 0.0


def test_draft_without_a_track_parameter_says_so() -> None:
    from gaavoid_cosim.fmi.draft import TRACK_GUESS, draft_from_description

    draft = draft_from_description("skid.fmu", _description(*_SKID_VARIABLES))
    assert draft.kinematics.track == TRACK_GUESS
    assert any(p.startswith("[plant] track = 0.5 is a guess") for p in draft.problems)


def test_draft_with_a_steering_input_stays_a_steering_class() -> None:
    from gaavoid_cosim.fmi.draft import draft_from_description

    md = _description(*_SKID_VARIABLES, ("steer_cmd", "input", "steering angle, rad"))
    assert draft_from_description("x.fmu", md).kinematics.kind == "all_wheel_steer"


# ------------------------------------------------------------------ the FMU


@pytest.fixture(scope="session")
def skid_steer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The pythonfmu3 skid steer with its shipped mapping as the sidecar."""
    from gaavoid_cosim.reports.plants import build_python_fmus

    out = tmp_path_factory.mktemp("skid")
    job = {
        "script": FOREIGN_DIR / "skid_steer.py",
        "dest": out / "skid_steer.fmu",
        "tool": "pythonfmu3",
        "state": True,
    }
    (path,) = build_python_fmus([job])
    shutil.copyfile(SKID_MAP, out / "skid_steer.map.toml")
    return path


@pytest.mark.slow
def test_the_stack_turns_the_skid_steer_by_its_torque_difference(skid_steer: Path) -> None:
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.fmi.plant import Plant

    kin = load_mapping(SKID_MAP).kinematics
    assert kin is not None
    stack = PaperController(StackConfig(kinematics=kin))
    stack.reset(0)
    goal = math.radians(90.0)
    with Plant(skid_steer) as plant:
        out = plant.reset_pose(0.0, 0.0, 0.0)
        lefts, rights = [], []
        for k in range(90):  # 3 s at 30 Hz toward +y at 1 m/s
            state = RobotState(**{n: out[n] for n in ("x", "y", "psi", "v", "course", "delta")})
            cmd = stack.follow(k * H, state, _heading(goal), None)
            lefts.append(cmd.inputs["tau_fl"])
            rights.append(cmd.inputs["tau_fr"])
            out = plant.step(H, cmd.inputs)
    state = RobotState(**{n: out[n] for n in ("x", "y", "psi", "v", "course", "delta")})
    assert max(r - le for r, le in zip(rights, lefts, strict=True)) > 1.0  # turned left
    assert abs(wrap(state.psi - goal)) < math.radians(5.0)
    assert state.course == pytest.approx(state.psi) and state.delta == 0.0
    assert state.v > 0.5 and state.y > 0.2 and abs(state.x) < 0.05  # turned in place


@pytest.mark.slow
def test_identification_steps_the_heading_of_a_differential_plant(skid_steer: Path) -> None:
    from gaavoid_cosim.experiments.identify import plant_model
    from gaavoid_cosim.fmi.plant import Plant

    with Plant(skid_steer) as plant:
        model = plant_model(plant, H)
    assert model.problems == ()
    assert model.vehicle_source == "identified"
    assert model.kinematics.kind == "differential"
    assert model.identity is not None
    # the heading loop (yaw_gain 20, yaw_damping 5) turns at well under its 4 N.m cap's 10 rad/s
    assert 0.5 < model.identity.w_max < 10.0


@pytest.mark.slow
def test_check_fmu_turns_a_differential_plant_by_its_sides(skid_steer: Path, tmp_path) -> None:
    from gaavoid_cosim.fmi.check import check_fmu

    report = check_fmu(skid_steer, isolate=False)
    assert report.problems == ()
    assert report.probe["course_change_deg"] > 1.0
    # left and right swapped: the probe's left turn goes right, and it says what to change
    swapped = SKID_MAP.read_text().replace('"TqLeft"', '"TMP"')
    swapped = swapped.replace('"TqRight"', '"TqLeft"').replace('"TMP"', '"TqRight"')
    path = tmp_path / "swapped.toml"
    path.write_text(swapped)
    (problem,) = check_fmu(skid_steer, path, isolate=False).problems
    assert "it must turn counter-clockwise (swap the variables of the left and right" in problem


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
