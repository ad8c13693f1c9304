"""Drafts that find the reference point: the probe's measure, the consistency check, the draft.

The measure and the check are exercised on closed-form turns (no FMU); the drafts on the two
plants that report their rear axle (``fmu/foreign/rear_axle_bicycle.py``,
``ackermann_car.py``), built once per session.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.fmi.check import (
    TURN_COURSE_TOLERANCE,
    _consistency,
    _course_mismatch,
    _reference_point,
    check_fmu,
)
from gaavoid_cosim.fmi.mapping import load_mapping
from gaavoid_cosim.reports.plants import FOREIGN_DIR

H = 1.0 / 30.0


def _turn(ahead: float, wheelbase: float, delta: float, speed: float, frames: int = 15):
    """Rows of a kinematic bicycle turning at constant steering: the point ``ahead`` m in
    front of the rear axle, its heading, and the course of the body centre at mid-wheelbase.

    The rear axle runs on a circle of radius ``L / tan(delta)`` at ``speed``.
    """
    rate = speed * math.tan(delta) / wheelbase
    radius = wheelbase / math.tan(delta)
    rows = []
    for k in range(frames + 1):
        psi = rate * k * H
        rx, ry = radius * math.sin(psi), radius * (1 - math.cos(psi))
        beta = math.atan(0.5 * math.tan(delta))
        rows.append(
            {
                "x": rx + ahead * math.cos(psi),
                "y": ry + ahead * math.sin(psi),
                "psi": psi,
                "delta": delta,
                "course": psi + beta,
                "v": speed,
            }
        )
    return rows


@pytest.mark.parametrize("ahead", [0.0, 0.1, 0.25, 0.5, -0.2])
@pytest.mark.parametrize(("wheelbase", "speed"), [(0.5, 0.3), (0.55, 0.04), (2.0, 3.0)])
def test_the_point_along_the_body_is_measured_from_its_motion(ahead, wheelbase, speed) -> None:
    point = _reference_point(_turn(ahead, wheelbase, 0.3, speed), H)
    assert point["ahead_of_rear_axle"] == pytest.approx(ahead, abs=1e-4)
    assert point["wheelbase"] == pytest.approx(wheelbase, rel=1e-4)


def test_no_turn_no_measure() -> None:
    rows = _turn(0.0, 0.5, 0.3, 0.3)
    still = [dict(r, psi=0.0) for r in rows]  # the body does not yaw: no car layout
    assert _reference_point(still, H) == {}
    assert _reference_point([rows[0]] * 5, H) == {}


def test_a_rear_axle_reported_as_the_centre_fails_the_turn_check() -> None:
    """The course of the centre (mid-wheelbase) against the motion of the rear axle."""
    rear = _turn(0.0, 0.5, 0.3, 0.3)
    centre = _turn(0.25, 0.5, 0.3, 0.3)
    assert math.degrees(_course_mismatch(rear)) == pytest.approx(
        math.degrees(math.atan(0.5 * math.tan(0.3))), abs=0.05
    )
    assert _course_mismatch(centre) < 1e-6
    # 5 cm off the centre is still caught; the tolerance is above the numbers of exact plants
    assert _course_mismatch(_turn(0.2, 0.5, 0.3, 0.3)) > TURN_COURSE_TOLERANCE
    facts = {"turn_course_mismatch_deg": math.degrees(_course_mismatch(rear))}
    facts |= _reference_point(rear, H)
    declared = Kinematics("front_steer", wheelbase=0.5, rear_axle=0.25)
    turn, layout = _consistency(facts, declared)
    assert "in the turn x, y moved up to 8.7" in turn and "0 m ahead of the rear axle" in turn
    assert "rear_axle = 0.25 m ahead of the rear axle, but x, y lie 0 m ahead" in layout
    ok = {"turn_course_mismatch_deg": 0.0} | _reference_point(centre, H)
    assert _consistency(ok, declared) == []
    assert len(_consistency(ok, Kinematics("front_steer", wheelbase=0.6, rear_axle=0.25))) == 1


# ------------------------------------------------------------------ the two plants


@pytest.fixture(scope="session")
def rear_axle_plants(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Both plants, built in one exporter process, without their mappings beside them."""
    from gaavoid_cosim.reports.plants import build_python_fmus

    out = tmp_path_factory.mktemp("rear_axle")
    names = ("rear_axle_bicycle", "ackermann_car")
    jobs = [
        {"script": FOREIGN_DIR / f"{n}.py", "dest": out / f"{n}.fmu", "tool": "pythonfmu3"}
        | {"state": True}
        for n in names
    ]
    return dict(zip(names, build_python_fmus(jobs), strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rear_axle_bicycle", "ackermann_car"])
def test_the_shipped_mapping_passes_and_a_rear_axle_one_does_not(
    rear_axle_plants, name, tmp_path
) -> None:
    fmu = rear_axle_plants[name]
    mapping = FOREIGN_DIR / f"{name}.map.toml"
    report = check_fmu(fmu, mapping, isolate=False)
    assert report.ok, report.problems
    lr = load_mapping(mapping).kinematics.rear_axle  # type: ignore[union-attr]
    assert report.probe["ahead_of_rear_axle"] == pytest.approx(lr, abs=1e-3)
    # x, y of the rear axle with the centre's course: what the old drafts wrote
    text = mapping.read_text()
    for axis, fmu_name in (("x", "X" if name == "ackermann_car" else "x"), ("y", None)):
        fmu_name = fmu_name or ("Y" if name == "ackermann_car" else "y")
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{axis} = "))
        text = text.replace(line, f'{axis} = "{fmu_name}"')
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(text)
    bad = check_fmu(fmu, wrong, isolate=False)
    assert any("in the turn x, y moved up to" in p for p in bad.problems), bad.problems
    assert any("but x, y lie 0 m ahead of it" in p for p in bad.problems), bad.problems


@pytest.mark.slow
def test_the_bicycle_draft_moves_the_rear_axle_to_the_centre(rear_axle_plants, tmp_path) -> None:
    bare = tmp_path / "bike.fmu"
    shutil.copy(rear_axle_plants["rear_axle_bicycle"], bare)
    report = check_fmu(bare, draft_map=tmp_path / "bike.toml", isolate=False)
    m = load_mapping(tmp_path / "bike.toml")
    k = m.kinematics
    assert k is not None and (k.kind, k.wheelbase, k.rear_axle) == ("front_steer", 0.5, 0.25)
    assert k.steer_max is None and k.steer_rate_max == 1.5
    assert {n: e.text for n, e in m.derived.items()} == {
        "x": "x + 0.25 * cos(theta)",
        "y": "y + 0.25 * sin(theta)",
        "v": "v * sqrt(1 + (0.5 * tan(delta))**2)",
        "course": "theta + atan(0.5 * tan(delta))",
    }
    assert m.start_strategy == "transform" and m.rate_steering
    # the probe passes the draft; what remains are the guesses it cannot confirm
    probe = [p for p in report.problems if not p.startswith("draft: ")]
    assert probe == [] and report.probe["ahead_of_rear_axle"] == pytest.approx(0.25, abs=1e-3)
    problems = [p for p in report.problems if p.startswith("draft: ")]
    assert len(problems) == 3
    assert any("steering-angle limit" in p and "steer_max" in p for p in problems)
    assert any(p.startswith("draft: tau_brake -> brake, scale = 0.25") for p in problems)
    assert any("puts the centre at mid-wheelbase, 0.25 m" in p for p in problems)
    assert all(
        f"# problem: {p[len('draft: ') :]}" in (tmp_path / "bike.toml").read_text()
        for p in problems
    )


@pytest.mark.slow
def test_the_ackermann_draft_names_every_guess(rear_axle_plants, tmp_path) -> None:
    bare = tmp_path / "car.fmu"
    shutil.copy(rear_axle_plants["ackermann_car"], bare)
    report = check_fmu(bare, draft_map=tmp_path / "car.toml", isolate=False)
    m = load_mapping(tmp_path / "car.toml")
    k = m.kinematics
    assert k is not None and (k.kind, k.wheelbase, k.rear_axle) == ("front_steer", 0.55, 0.275)
    assert k.steer_max == pytest.approx(math.radians(30))
    deg = repr(math.pi / 180)
    assert m.derived["x"].text == f"X + 0.275 * cos({deg} * Psi_deg)"
    assert m.derived["v"].text.startswith(f"{1 / 3.6!r} * Speed_kmh * sqrt(1 + (0.5 * tan(")
    assert "x0" not in m.start and m.start["course0"].variable == "Psi0_deg"
    assert m.start_strategy == "transform"
    assert [(f.variable, f.sources) for f in m.fan_in] == [
        ("TqRL", ("tau_fl", "tau_rl")),
        ("TqRR", ("tau_fr", "tau_rr")),
    ]
    assert m.inputs["tau_brake"].conversion.scale == 0.25
    assert [p for p in report.problems if not p.startswith("draft: ")] == []
    problems = " | ".join(report.problems)
    for what in (
        "steer_max = 0.5236 from SteerMax_deg = 30, read as deg from its name",
        "tau_brake -> BrakeTq, scale = 0.25",
        "drive torques TqRL (RL), TqRR (RR) guessed from their names",
        "start parameters X0, Y0 place the point the FMU reports, 0.275 m behind",
        "puts the centre at mid-wheelbase, 0.275 m",
    ):
        assert what in problems
    assert len(report.problems) == 5


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rear_axle_bicycle", "ackermann_car"])
def test_the_draft_describes_the_motion_of_the_shipped_mapping(
    rear_axle_plants, name, tmp_path
) -> None:
    """Draft and hand-written mapping: the same layout and the same outputs, at any state."""
    bare = tmp_path / f"{name}.fmu"
    shutil.copy(rear_axle_plants[name], bare)
    check_fmu(bare, draft_map=tmp_path / "draft.toml", isolate=False)
    draft, shipped = (
        load_mapping(tmp_path / "draft.toml"),
        load_mapping(FOREIGN_DIR / f"{name}.map.toml"),
    )
    assert draft.kinematics is not None and shipped.kinematics is not None
    assert draft.kinematics.as_dict() == shipped.kinematics.as_dict()
    assert set(draft.derived) == set(shipped.derived) == {"x", "y", "v", "course"}
    for state in (
        {"x": 1.0, "y": -2.0, "X": 1.0, "Y": -2.0, "v": 0.7, "Speed_kmh": 2.5},
        {"x": 0.0, "y": 3.0, "X": 0.0, "Y": 3.0, "v": -0.2, "Speed_kmh": -0.7},
    ):
        for psi, delta in ((0.3, 0.2), (-2.0, -0.45), (3.0, 0.0)):
            values = state | {"theta": psi, "delta": delta}
            values |= {"Psi_deg": math.degrees(psi), "Steer_deg": math.degrees(delta)}
            for out in draft.derived:
                assert draft.derived[out](values) == pytest.approx(
                    shipped.derived[out](values), abs=1e-12
                )
    assert draft.start_strategy == shipped.start_strategy == "transform"
    assert set(draft.start) == set(shipped.start)


# ------------------------------------------------------------------ problem lines, no FMU


def _description(*variables: tuple[str, str, str, str]):
    """A model description: ``(name, causality, unit, description)`` of Float64 variables."""
    from types import SimpleNamespace

    def var(name: str, causality: str, unit: str, text: str) -> SimpleNamespace:
        start = "0.5" if causality == "parameter" else None
        return SimpleNamespace(
            name=name,
            causality=causality,
            type="Float64",
            unit=unit or None,
            declaredType=None,
            description=text,
            start=start,
            initial="exact" if causality == "parameter" else None,
        )

    return SimpleNamespace(modelVariables=[var(*v) for v in variables])


def test_every_unconfirmed_input_guess_is_a_problem_line() -> None:
    from gaavoid_cosim.fmi.draft import draft_from_description

    md = _description(
        ("wheelbase", "parameter", "", "front to rear axle, m"),
        ("TqRL", "input", "", "rear left drive torque"),
        ("TqRR", "input", "", "rear right drive torque"),
        ("tau_brake", "input", "N.m", "brake torque per wheel"),
        ("steer_cmd", "input", "", "steering angle command, rad"),
        ("horn", "input", "", "horn volume"),
        ("x", "output", "", ""),
        ("y", "output", "", ""),
        ("yaw", "output", "", ""),
        ("speed", "output", "", ""),
        ("steer", "output", "", ""),
    )
    draft = draft_from_description("car.fmu", md)
    text = " | ".join(draft.problems)
    assert "FMU input horn (horn volume) is not mapped" in text
    assert "drive torques TqRL (RL), TqRR (RR) guessed from their names" in text
    assert "no parameter looks like a steering-angle limit" in text
    assert "tau_brake" not in text  # the contract's own name and unit: nothing guessed
    assert draft.fan_in == [
        'variable = "TqRL"\nsources = ["tau_fl", "tau_rl"]',
        'variable = "TqRR"\nsources = ["tau_fr", "tau_rr"]',
    ]
