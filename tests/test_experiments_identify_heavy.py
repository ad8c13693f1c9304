"""Identification that scales with the plant: the 300 kg all-wheel-steer robot (heavy_awd).

Its motors saturate at 5 N.m per wheel and its steering servo is a 0.2 s
first-order lag with a 60 deg/s rate limit (``fmu/foreign/heavy_awd.py``);
with today's 1 N.m per wheel probe it barely creeps.  The experiments raise
the probe torque until the speed is measurable and find each of these numbers.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.experiments import identify
from gaavoid_cosim.fmi.mapping import MappingError, load_mapping
from gaavoid_cosim.fmi.plant import Plant
from gaavoid_cosim.reports.plants import FOREIGN_DIR, PlantEntry, prepare_plants

# the truth, from fmu/foreign/heavy_awd.py
MASS, RADIUS, WHEEL_J, C_RR, DRAG = 300.0, 0.1, 0.02, 0.015, 12.0
M_EFF = MASS + 4 * WHEEL_J / RADIUS**2
MOTOR_MAX, STEER_RATE, STEER_LAG = 5.0, math.radians(60.0), 0.2


@pytest.fixture(scope="session")
def heavy(tmp_path_factory: pytest.TempPathFactory) -> PlantEntry:
    """The heavy plant, built once per session (shared work directory)."""
    (entry,) = prepare_plants(tmp_path_factory.getbasetemp() / "plants", ["heavy_awd"])
    return entry


def _mapping(tmp_path: Path, extra: str, version: int = 2) -> Path:
    """heavy_awd's own mapping with ``extra`` TOML appended (as version ``version``)."""
    text = (
        (FOREIGN_DIR / "heavy_awd.map.toml")
        .read_text()
        .replace("version = 1", f"version = {version}")
    )
    path = tmp_path / "heavy.map.toml"
    path.write_text(text + "\n" + extra)
    return path


def _model(monkeypatch, entry: PlantEntry, mapping: Path | None = None, clock=None):
    monkeypatch.setattr(identify, "_MODELS", {})
    if clock is not None:
        monkeypatch.setattr(identify, "_clock", clock)
    with Plant(entry.path, mapping=mapping or entry.mapping) as plant:
        return identify.plant_model(plant, 1 / 30)


def test_the_heavy_plant_is_identified(heavy, monkeypatch) -> None:
    model = _model(monkeypatch, heavy)
    assert model.problems == () and model.vehicle_source == "identified"
    ident = model.identity
    assert ident is not None
    assert ident.probe_torque == 4.0  # 1 and 2 N.m per wheel were too slow to measure
    assert 1 / ident.b == pytest.approx(RADIUS * M_EFF, rel=1e-3)  # inertia: r m_eff
    assert ident.a == pytest.approx(DRAG / M_EFF, rel=1e-2)  # losses (coast-down)
    assert ident.c == pytest.approx(C_RR * MASS * 9.81 / M_EFF, rel=1e-2)
    assert ident.torque_tested == 8.0
    assert ident.torque_max == pytest.approx(MOTOR_MAX, rel=1e-3)  # where the motors saturate
    assert ident.w_max == pytest.approx(STEER_RATE, rel=1e-3)
    assert ident.tau_steer == pytest.approx(STEER_LAG, rel=1e-3)  # the servo's lag
    assert model.kinematics == Kinematics("all_wheel_steer", source="identified")  # no limit
    assert (model.torque_max, model.torque_source) == (ident.torque_max, "identified")
    record = model.record()
    assert record["torque_max"] == ident.torque_max and record["torque_source"] == "identified"
    assert record["identified"]["r_m_eff"] == pytest.approx(RADIUS * M_EFF, rel=1e-3)
    assert record["identified"]["m_eff"] is None  # no wheel radius declared: no kg
    assert model.plant_calls <= identify.CALL_BUDGET
    assert model.simulated_time <= identify.TIME_BUDGET


def test_a_declared_wheel_radius_gives_kilograms_and_newtons(heavy, monkeypatch, tmp_path) -> None:
    model = _model(monkeypatch, heavy, _mapping(tmp_path, "[plant]\nwheel_radius = 0.1\n"))
    phys = model.record()["identified"]
    assert phys["m_eff"] == pytest.approx(M_EFF, rel=1e-3)
    assert phys["b_v"] == pytest.approx(DRAG, rel=1e-2)
    assert phys["rolling_force"] == pytest.approx(C_RR * MASS * 9.81, rel=1e-2)
    assert model.kinematics.source == "identified"  # [plant] without a class: identified


def test_a_declared_torque_limit_bounds_the_probe_and_is_the_cap(
    heavy, monkeypatch, tmp_path
) -> None:
    from gaavoid_cosim.controllers.stack import StackConfig

    model = _model(monkeypatch, heavy, _mapping(tmp_path, "[plant]\ntorque_max = 3.0\n"))
    assert model.identity is not None and model.identity.probe_torque == 3.0  # 1, 2, then 3
    assert model.identity.torque_tested == 0.0  # declared: no saturation test
    assert (model.torque_max, model.torque_source) == (3.0, "declared")
    stack = identify.stack_for_plant(StackConfig.paper(), None, 1 / 30, model=model)  # type: ignore[arg-type]
    assert stack.speed.drive_torque_max == 3.0 and stack.speed.u_max == 12.0


def test_the_stack_caps_torque_where_the_plant_saturates(heavy, monkeypatch) -> None:
    from dataclasses import replace

    from gaavoid_cosim.controllers.stack import StackConfig

    model = _model(monkeypatch, heavy)
    base = StackConfig.paper(planner_mode="rollout")
    stack = identify.stack_for_plant(base, None, 1 / 30, model=model)  # type: ignore[arg-type]
    assert stack.speed.drive_torque_max == model.torque_max
    assert stack.vehicle == model.vehicle and stack.vehicle.tau_steer == pytest.approx(0.2)
    # a cap the caller chose is kept
    own = replace(base, speed=replace(base.speed, drive_torque_max=2.5))
    kept = identify.stack_for_plant(own, None, 1 / 30, model=model)  # type: ignore[arg-type]
    assert kept.speed.drive_torque_max == 2.5


def test_a_steering_limit_of_an_all_wheel_steer_plant_is_found(
    heavy, monkeypatch, tmp_path
) -> None:
    # the body heads +y, the experiments' start course: the wheels start straight
    path = _mapping(tmp_path, "[parameters]\nsteer_limit = 1.0\nbody_yaw = 1.5707963267948966\n")
    text = path.read_text().replace(
        'course0 = "steer_init"',
        'course0 = { variable = "steer_init", offset = 1.5707963267948966 }',
    )
    path.write_text(text)
    model = _model(monkeypatch, heavy, path)
    k = model.kinematics
    assert (k.kind, k.source) == ("all_wheel_steer", "identified")
    assert k.steer_max == pytest.approx(1.0, abs=1e-5)  # reached after the slow servo settles


def test_the_same_heavy_model_at_any_load(heavy, monkeypatch) -> None:
    """A clock that jumps 0.25 s per plant call (92 s in all, under the 120 s fault guard)."""

    class Jumping:
        now = 0.0

        def __call__(self) -> float:
            self.now += 0.25
            return self.now

    quiet = _model(monkeypatch, heavy)
    loaded = _model(monkeypatch, heavy, clock=Jumping())
    assert loaded.problems == () and loaded.record() == quiet.record()


def test_check_fmu_probe_raises_its_torque_on_the_heavy_plant(heavy) -> None:
    from gaavoid_cosim.fmi.check import PROBE_SPEED, PROBE_TORQUE, probe_plant

    result = probe_plant(heavy.path, heavy.mapping)
    assert result["problems"] == [], result
    facts = result["facts"]
    assert facts["probe_torque"] == 8 * PROBE_TORQUE  # 0.5, 1, 2 N.m per wheel were too slow
    assert facts["v_after_straight"] >= PROBE_SPEED
    assert facts["kinematics_guess"] == "all_wheel_steer"


def test_mapping_drive_fields(tmp_path) -> None:
    mapping = load_mapping(_mapping(tmp_path, "[plant]\ntorque_max = 5.0\nwheel_radius = 0.1\n"))
    assert (mapping.torque_max, mapping.wheel_radius, mapping.kinematics) == (5.0, 0.1, None)
    with pytest.raises(MappingError, match=r"plant\.torque_max.*10,000\] N\.m"):
        load_mapping(_mapping(tmp_path, "[plant]\ntorque_max = -1.0\n"))
    with pytest.raises(MappingError, match=r"plant\.kinematics.*only torque_max and wheel_radius"):
        load_mapping(_mapping(tmp_path, "[plant]\ntorque_max = 5.0\nsteer_max = 1.0\n"))
    with pytest.raises(MappingError, match=r"version 2"):
        load_mapping(_mapping(tmp_path, "[plant]\ntorque_max = 5.0\n", 1))


def test_a_robot_that_rolls_backwards_is_not_probed_harder() -> None:
    """A sign error (v < 0 under drive) is not a heavy plant: no doubling, one experiment."""

    class Backwards:
        info = None

        def reset_pose(self, x0, y0, course0):
            self.v = 0.0
            return {"x": x0, "y": y0, "psi": 0.0, "v": 0.0, "course": course0, "delta": 0.0}

        def step(self, h, inputs):
            self.v -= 0.25 * h * sum(inputs[n] for n in ("tau_fl", "tau_fr", "tau_rl", "tau_rr"))
            return {"x": 5.0, "y": 5.0, "psi": 0.0, "v": self.v, "course": 0.0, "delta": 0.0}

    with pytest.raises(identify.IdentificationError, match=r"with 4 N.m of total drive torque"):
        identify.identify_plant(Backwards())
