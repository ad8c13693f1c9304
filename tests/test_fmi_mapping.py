"""Mapping files: schema validation, conversions, and the mapping applied by the adapter."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.mapping import (
    UNIT_CONVERSIONS,
    Conversion,
    MappingError,
    PlantMapping,
    load_mapping,
    sidecar_path,
)
from gaavoid_cosim.fmi.plant import Plant
from gaavoid_cosim.reports.plants import FOREIGN_DIR, prepare_plants

DEG = math.pi / 180
H = 1.0 / 30.0
ROVER_MAP = FOREIGN_DIR / "cs3_rover.map.toml"


@pytest.fixture(scope="session")
def rover(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The pythonfmu3 rover, built once per session (shared work directory)."""
    (entry,) = prepare_plants(tmp_path_factory.getbasetemp() / "plants", ["cs3_rover"])
    return entry.path


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.toml"
    path.write_text(text)
    return path


def test_shipped_rover_mapping() -> None:
    m = load_mapping(ROVER_MAP)
    assert m.source == ROVER_MAP and "compass" in m.description
    assert m.inputs["tau_brake"].variable == "brake_torque"
    assert m.inputs["tau_brake"].conversion.is_identity
    steer = m.inputs["delta_cmd"].conversion
    assert (steer.unit, steer.scale, steer.offset) == ("deg", pytest.approx(-DEG), 0.0)
    (fan,) = m.fan_in
    assert fan.variable == "drive_torque" and fan.sources == contract.WHEEL_TORQUES
    assert fan.weights == (1.0, 1.0, 1.0, 1.0)
    # km/h without an explicit scale takes the built-in conversion
    assert m.outputs["v"].conversion.scale == pytest.approx(1 / 3.6)
    psi = m.outputs["psi"].conversion
    assert psi.to_contract(0.0) == pytest.approx(math.pi / 2)  # compass north = world +y
    assert psi.to_contract(90.0) == pytest.approx(0.0)  # compass east = world +x
    assert set(m.start) == {"x0", "y0", "course0"}
    assert m.parameters == {"heading_fixed": 0.0, "motor_lag": 0.05}
    assert m.fan_in_of("tau_rl") is fan and m.fan_in_of("tau_brake") is None


@pytest.mark.parametrize("value", [-3.0, 0.0, 0.25, 7.5])
def test_conversion_round_trip(value: float) -> None:
    conv = Conversion(scale=-DEG, offset=math.pi / 2, unit="deg")
    assert conv.to_fmu(conv.to_contract(value)) == pytest.approx(value)
    assert conv.to_contract(conv.to_fmu(value)) == pytest.approx(value)
    assert conv.describe() == "x -0.0174533 + 1.5708"
    assert Conversion().describe() == "" and Conversion().is_identity


@pytest.mark.parametrize("scale", [0.0, math.inf, math.nan])
def test_conversion_rejects_bad_scale(scale: float) -> None:
    with pytest.raises(ValueError, match="Conversion.scale"):
        Conversion(scale=scale)


def test_identity_mapping_and_sidecar_name() -> None:
    assert PlantMapping().is_identity
    assert not load_mapping(ROVER_MAP).is_identity
    assert sidecar_path("/a/b/rover.fmu") == Path("/a/b/rover.map.toml")


def test_same_unit_no_scale_and_unit_table(tmp_path: Path) -> None:
    m = load_mapping(
        _write(
            tmp_path,
            'version = 1\n[outputs]\nx = { variable = "px", unit = "mm" }\n'
            'y = { variable = "py", unit = "m" }\n'
            'v = { variable = "s", unit = "m/s", scale = 2.0 }\n',
        )
    )
    assert m.outputs["x"].conversion.scale == UNIT_CONVERSIONS[("mm", "m")]
    assert m.outputs["y"].conversion.scale == 1.0  # same unit: no conversion
    assert m.outputs["v"].conversion.scale == 2.0  # an explicit scale wins


def test_ignored_input_and_weighted_fan_in(tmp_path: Path) -> None:
    m = load_mapping(
        _write(
            tmp_path,
            "version = 1\n[inputs]\ntau_brake = { ignore = true }\n"
            '[[fan_in]]\nvariable = "front"\nsources = ["tau_fl", "tau_fr"]\nweights = [0.5, 0.5]\n'
            '[[fan_in]]\nvariable = "rear"\nsources = ["tau_rl", "tau_rr"]\nscale = 2\n',
        )
    )
    assert m.inputs["tau_brake"].ignore and m.inputs["tau_brake"].variable is None
    assert [f.weights for f in m.fan_in] == [(0.5, 0.5), (1.0, 1.0)]
    assert m.fan_in[1].conversion.scale == 2.0


BAD = {
    "unknown top-level key": ('version = 1\n[output]\nx = "a"\n', "unknown top-level keys"),
    "missing version": ('[outputs]\nx = "a"\n', r"\[version\] missing"),
    "wrong version": ("version = 2\n", r"\[version\] is 2"),
    "unknown input": (
        'version = 1\n[inputs]\ntau = "a"\n',
        r"\[inputs.tau\] is not a contract input",
    ),
    "unknown output": ('version = 1\n[outputs]\nyaw = "a"\n', r"\[outputs.yaw\] is not a contract"),
    "unknown start": (
        'version = 1\n[start]\npsi0 = "a"\n',
        r"\[start.psi0\] is not a contract start",
    ),
    "zero scale": (
        'version = 1\n[outputs]\nx = { variable = "a", scale = 0 }\n',
        r"\[outputs.x.scale\] must not be 0",
    ),
    "text scale": (
        'version = 1\n[outputs]\nx = { variable = "a", scale = "2" }\n',
        r"\[outputs.x.scale\] must be a number",
    ),
    "unknown unit, no scale": (
        'version = 1\n[outputs]\nx = { variable = "a", unit = "ft" }\n',
        r"no built-in conversion from 'ft' to the contract's 'm'; give 'scale'",
    ),
    "no variable": (
        "version = 1\n[outputs]\nx = { scale = 2 }\n",
        r"\[outputs.x\] needs 'variable'",
    ),
    "unknown entry key": (
        'version = 1\n[outputs]\nx = { variable = "a", factor = 2 }\n',
        r"\[outputs.x\] unknown keys \['factor'\]",
    ),
    "ignore on output": (
        "version = 1\n[outputs]\nx = { ignore = true }\n",
        r"'ignore' is allowed for inputs only",
    ),
    "ignore with variable": (
        'version = 1\n[inputs]\ntau_brake = { ignore = true, variable = "b" }\n',
        r"an ignored input takes no other keys",
    ),
    "fan-in source not an input": (
        'version = 1\n[[fan_in]]\nvariable = "t"\nsources = ["tau_fl", "x"]\n',
        r"\[fan_in.0.sources\] 'x' is not a contract input",
    ),
    "fan-in source fed twice": (
        'version = 1\n[inputs]\ntau_fl = "a"\n[[fan_in]]\nvariable = "t"\nsources = ["tau_fl"]\n',
        r"'tau_fl' is already fed by \[inputs.tau_fl\]",
    ),
    "fan-in weights": (
        'version = 1\n[[fan_in]]\nvariable = "t"\nsources = ["tau_fl", "tau_fr"]\nweights = [1]\n',
        r"\[fan_in.0.weights\] must list one number per source",
    ),
    "fan-in mixes units": (
        'version = 1\n[[fan_in]]\nvariable = "t"\nsources = ["tau_fl", "delta_cmd"]\n',
        r"mixes units",
    ),
    "FMU input fed twice": (
        'version = 1\n[inputs]\ntau_fl = "a"\ntau_fr = "a"\n',
        r"FMU inputs \['a'\] are fed twice",
    ),
    "parameter not a number": (
        'version = 1\n[parameters]\nlag = "fast"\n',
        r"\[parameters.lag\] must be a number",
    ),
    "not TOML": ("version = 1\n[outputs\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_schema_errors_name_file_and_key(tmp_path: Path, case: str) -> None:
    text, pattern = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(MappingError, match=pattern) as info:
        load_mapping(path)
    assert str(info.value).startswith(f"{path}: ")
    assert "\n" not in str(info.value)  # one line


def test_missing_mapping_file(tmp_path: Path) -> None:
    with pytest.raises(MappingError, match="no such mapping file"):
        load_mapping(tmp_path / "nope.toml")


# ------------------------------------------------------------------ through the adapter


def test_mapping_applies_in_both_directions(rover: Path) -> None:
    """Contract inputs reach the FMU converted; FMU outputs come back converted."""
    with Plant(rover) as plant:  # the sidecar cs3_rover.map.toml is picked up
        assert plant.info.mapping is not None and plant.info.mapping.endswith("cs3_rover.map.toml")
        out = plant.reset_pose(5.0, 1.0, math.pi / 2)
        raw = {v.name: v.valueReference for v in plant._md.modelVariables}

        def fmu(name: str) -> float:
            return plant._get_reals([raw[name]])[0]

        plant.set_inputs(
            {"tau_fl": 0.1, "tau_fr": 0.2, "tau_rl": 0.3, "tau_rr": 0.4, "tau_brake": 0.7}
            | {"delta_cmd": 0.5}
        )
        assert fmu("drive_torque") == pytest.approx(1.0)  # fan-in: the sum
        assert fmu("brake_torque") == pytest.approx(0.7)  # rename
        assert fmu("steer_cmd") == pytest.approx(-math.degrees(0.5))  # degrees, clockwise
        # the start: compass heading north and steering 0 = world course pi/2
        assert (fmu("east0"), fmu("north0"), fmu("steer0")) == (5.0, 1.0, pytest.approx(0.0))
        assert out["psi"] == pytest.approx(math.pi / 2) and out["delta"] == pytest.approx(0.0)
        drive = {n: 0.5 for n in contract.WHEEL_TORQUES} | {"tau_brake": 0.0}
        for _ in range(30):
            out = plant.step(H, drive)
        assert out["v"] == pytest.approx(fmu("speed") / 3.6)
        assert out["psi"] == pytest.approx(math.pi / 2 - math.radians(fmu("heading")))
        assert out["course"] == pytest.approx(math.pi / 2 - math.radians(fmu("track")))
        assert out["delta"] == pytest.approx(-math.radians(fmu("steer")))
        assert (out["x"], out["y"]) == (fmu("east"), fmu("north"))
        # and the conventions are right: a left command turns the course left
        assert out["course"] == pytest.approx(math.pi / 2 + 0.5, abs=1e-3)
        assert out["v"] > 0.1


def test_explicit_mapping_beats_the_sidecar(rover: Path, tmp_path: Path) -> None:
    text = ROVER_MAP.read_text().replace("motor_lag = 0.05", "motor_lag = 0.2")
    other = tmp_path / "slow.toml"
    other.write_text(text)
    with Plant(rover, mapping=other) as plant:
        assert plant.info.mapping == str(other)
        assert plant.binding.parameters["motor_lag"] == 0.2
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        raw = {v.name: v.valueReference for v in plant._md.modelVariables}
        assert plant._get_reals([raw["motor_lag"]])[0] == 0.2


def test_without_its_mapping_every_contract_name_is_missing(rover: Path, tmp_path: Path) -> None:
    bare = tmp_path / "rover.fmu"
    shutil.copy(rover, bare)  # no sidecar beside the copy
    from gaavoid_cosim.fmi.plant import ContractError

    with pytest.raises(ContractError) as info:
        Plant(bare)
    names = {p.split(":")[0] for p in info.value.problems}
    assert names == set(contract.INPUTS) | set(contract.OUTPUTS)


def test_sensitivity_is_in_contract_units(rover: Path) -> None:
    """The finite difference goes through the fan-in and the km/h scale."""
    with Plant(rover) as plant:
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        for _ in range(30):
            plant.step(H, {n: 1.0 for n in contract.WHEEL_TORQUES} | {"delta_cmd": math.pi / 2})
        s = plant.speed_sensitivity(H)
        assert plant.sensitivity_source == "finite difference (FMU state)"
        state = plant.get_state()
        speeds = []
        for du in (0.4, -0.4):
            plant.set_state(state)
            speeds.append(plant.step(H, {n: 1.0 + du / 4 for n in contract.WHEEL_TORQUES})["v"])
        plant.free_state(state)
    assert s == pytest.approx((speeds[0] - speeds[1]) / 0.8, rel=1e-9)
    assert 0 < s < H / (0.1 * 40.0)  # the motor lag makes it smaller than the lag-free plant's
    assert np.isfinite(s)
