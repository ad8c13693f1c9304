"""Mapping files: schema validation, conversions, and the mapping applied by the adapter."""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.adapters import MappingAdapter
from gaavoid_cosim.fmi.expressions import ExpressionError, parse_expression
from gaavoid_cosim.fmi.mapping import (
    UNIT_CONVERSIONS,
    Conversion,
    Frame,
    MappingError,
    PlantMapping,
    load_mapping,
    sidecar_path,
)
from gaavoid_cosim.fmi.plant import Plant
from gaavoid_cosim.fmi.units import dimension_problem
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
    "wrong version": (
        "version = 3\n",
        r"\[version\] is 3; this reader understands versions 1 and 2",
    ),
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


# ------------------------------------------------------------------ version 2

CAR_SCRIPT = FOREIGN_DIR / "rate_car.py"
CAR_MAP = FOREIGN_DIR / "rate_car.map.toml"


@pytest.fixture(scope="session")
def rate_car(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rate-steered pythonfmu3 car, built once per session, its mapping beside it."""
    from gaavoid_cosim.reports.plants import build_python_fmus

    out = tmp_path_factory.mktemp("rate_car")
    (path,) = build_python_fmus(
        [{"script": CAR_SCRIPT, "dest": out / "rate_car.fmu", "tool": "pythonfmu3", "state": True}]
    )
    shutil.copyfile(CAR_MAP, out / "rate_car.map.toml")
    return path


def test_shipped_rate_car_mapping_is_version_2() -> None:
    m = load_mapping(CAR_MAP)
    assert m.version == 2 and m.needs_adapter and m.rate_steering
    k = m.kinematics
    assert k is not None and (k.kind, k.wheelbase, k.rear_axle) == ("front_steer", 0.6, 0.3)
    assert (k.steer_max, k.steer_rate_max, k.source) == (0.6, 1.2, "declared")
    steer = m.inputs["delta_cmd"]
    assert (steer.variable, steer.command, steer.contract_unit) == ("steer_rate", "rate", "rad/s")
    assert m.inputs["tau_brake"].conversion.scale == 0.25
    assert set(m.derived) == {"course"} and "course" not in m.outputs
    assert m.derived["course"].names == ("yaw", "lr", "wheelbase", "steer")
    assert m.start_strategy == "transform" and m.frame.is_identity and not m.start


def test_version_1_files_still_read() -> None:
    m = load_mapping(ROVER_MAP)
    assert m.version == 1 and m.kinematics is None and not m.derived
    assert m.start_strategy == "variables" and not m.needs_adapter


def test_frame_and_start_strategy(tmp_path: Path) -> None:
    m = load_mapping(
        _write(
            tmp_path,
            "version = 2\n[frame]\nrotation = 0.5\noffset = [1.0, -2.0]\n"
            '[start]\nstrategy = "transform"\nx0 = "px0"\n',
        )
    )
    assert m.frame.rotation == 0.5 and m.frame.offset == (1.0, -2.0)
    assert m.start_strategy == "transform" and m.start["x0"].variable == "px0"
    x, y = m.frame.to_world(2.0, 3.0)
    assert m.frame.to_fmu(x, y) == pytest.approx((2.0, 3.0))
    c, s = math.cos(0.5), math.sin(0.5)
    assert (x, y) == pytest.approx((2 * c - 3 * s + 1, 2 * s + 3 * c - 2))


def test_frames_compose() -> None:
    inner, outer = Frame(0.3, (1.0, 2.0)), Frame(-1.1, (0.5, -4.0))
    both = inner.then(outer)
    for p in ((0.0, 0.0), (1.5, -2.0), (7.0, 3.0)):
        assert both.to_world(*p) == pytest.approx(outer.to_world(*inner.to_world(*p)))
    assert both.rotation == pytest.approx(-0.8)


V2 = "version = 2\n"
CAR = '[plant]\nkinematics = "front_steer"\nwheelbase = 0.6\n'
BAD_V2 = {
    "plant without kinematics": (
        V2 + "[plant]\nwheelbase = 0.6\n",
        r"\[plant.kinematics\] missing",
    ),
    "unknown kinematics": (
        V2 + '[plant]\nkinematics = "bicycle"\n',
        r"\[plant.kinematics\] must be one of all_wheel_steer, front_steer, differential, "
        r"got 'bicycle'",
    ),
    "front steer without wheelbase": (
        V2 + '[plant]\nkinematics = "front_steer"\n',
        r"\[plant.wheelbase\] missing: a front_steer plant needs its wheelbase",
    ),
    "negative wheelbase": (
        V2 + '[plant]\nkinematics = "front_steer"\nwheelbase = -0.6\n',
        r"\[plant.wheelbase\] must be a number in \(0, 100\] m .*, got -0.6",
    ),
    "rear axle beyond the wheelbase": (
        V2 + CAR + "rear_axle = 0.7\n",
        r"\[plant.rear_axle\] must be <= wheelbase = 0.6 m, got 0.7",
    ),
    "steering limit of 90 degrees": (
        V2 + CAR + "steer_max = 1.6\n",
        r"\[plant.steer_max\] must be < pi/2 rad for a front_steer plant, got 1.6",
    ),
    "wheelbase on an all-wheel-steer plant": (
        V2 + '[plant]\nkinematics = "all_wheel_steer"\nwheelbase = 0.6\n',
        r"\[plant.wheelbase\] is for kinematics = 'front_steer', not 'all_wheel_steer'",
    ),
    "unknown plant key": (V2 + CAR + "mass = 3\n", r"\[plant\] unknown keys \['mass'\]"),
    "rate without a rate limit": (
        V2 + CAR + '[inputs]\ndelta_cmd = { variable = "r", command = "rate" }\n',
        r"\[inputs.delta_cmd.command\] = 'rate' needs the plant's steering rate limit: give "
        r"\[plant\] steer_rate_max",
    ),
    "unknown steering command": (
        V2 + '[inputs]\ndelta_cmd = { variable = "r", command = "torque" }\n',
        r"\[inputs.delta_cmd.command\] must be one of \['angle', 'rate'\], got 'torque'",
    ),
    "time constant of an angle command": (
        V2 + '[inputs]\ndelta_cmd = { variable = "r", time_constant = 0.1 }\n',
        r"\[inputs.delta_cmd.time_constant\] is for command = 'rate' only",
    ),
    "command on another input": (
        V2 + '[inputs]\ntau_brake = { variable = "b", command = "rate" }\n',
        r"\[inputs.tau_brake\] unknown keys \['command'\]",
    ),
    "command in a version 1 file": (
        'version = 1\n[inputs]\ndelta_cmd = { variable = "r", command = "rate" }\n',
        r"unknown keys \['command'\].*'command' and 'time_constant' need version = 2",
    ),
    "plant table in a version 1 file": (
        'version = 1\n[plant]\nkinematics = "front_steer"\n',
        r"unknown top-level keys \['plant'\].*write version = 2",
    ),
    "expression in a version 1 file": (
        'version = 1\n[outputs]\ncourse = { expr = "yaw" }\n',
        r"\[outputs.course.expr\] output expressions need version = 2",
    ),
    "expression with a scale": (
        V2 + '[outputs]\ncourse = { expr = "yaw", scale = 2 }\n',
        r"\[outputs.course\] an expression takes no other keys, got \['scale'\]",
    ),
    "expression calling import": (
        V2 + "[outputs]\ncourse = { expr = \"__import__('os').getcwd()\" }\n",
        r"\[outputs.course.expr\] .* is not an allowed function",
    ),
    "expression with an attribute": (
        V2 + '[outputs]\ncourse = { expr = "math.pi" }\n',
        r"\[outputs.course.expr\] .*Attribute .* is not allowed",
    ),
    "expression with a comparison": (
        V2 + '[outputs]\ncourse = { expr = "yaw if yaw > 0 else 0" }\n',
        r"\[outputs.course.expr\] .*IfExp .* is not allowed",
    ),
    "expression with a lambda": (
        V2 + '[outputs]\ncourse = { expr = "(lambda: 1)()" }\n',
        r"\[outputs.course.expr\] .* is not an allowed function",
    ),
    "expression with a string": (
        V2 + "[outputs]\ncourse = { expr = \"'yaw'\" }\n",
        r"\[outputs.course.expr\] .*only numbers are allowed as literals",
    ),
    "expression with a keyword": (
        V2 + '[outputs]\ncourse = { expr = "atan2(y=1, x=2)" }\n',
        r"\[outputs.course.expr\] .*atan2\(\) takes no keyword arguments",
    ),
    "expression with a wrong arity": (
        V2 + '[outputs]\ncourse = { expr = "atan2(yaw)" }\n',
        r"\[outputs.course.expr\] .*atan2\(\) takes 2 arguments, got 1",
    ),
    "expression not Python": (
        V2 + '[outputs]\ncourse = { expr = "yaw +" }\n',
        r"\[outputs.course.expr\] is not a valid expression",
    ),
    "empty expression": (
        V2 + '[outputs]\ncourse = { expr = "" }\n',
        r"\[outputs.course.expr\] must be a non-empty expression",
    ),
    "unknown start strategy": (
        V2 + '[start]\nstrategy = "guess"\n',
        r"\[start.strategy\] must be one of \['variables', 'transform'\], got 'guess'",
    ),
    "start strategy in a version 1 file": (
        'version = 1\n[start]\nstrategy = "transform"\n',
        r"\[start.strategy\] needs version = 2",
    ),
    "frame offset of one number": (
        V2 + "[frame]\noffset = [1.0]\n",
        r"\[frame.offset\] must be \[dx, dy\] in m, got \[1.0\]",
    ),
    "frame rotation not finite": (
        V2 + "[frame]\nrotation = inf\n",
        r"\[frame.rotation\] must be finite, got inf",
    ),
    "unknown frame key": (V2 + "[frame]\nscale = 2\n", r"\[frame\] unknown keys \['scale'\]"),
    "subnormal scale": (
        V2 + '[outputs]\nx = { variable = "a", scale = 1e-320 }\n',
        r"\[outputs.x.scale\] is subnormal .*it would overflow the FMU, got 1e-320",
    ),
    "subnormal offset": (
        V2 + '[outputs]\nx = { variable = "a", offset = -5e-324 }\n',
        r"\[outputs.x.offset\] is subnormal .*got -5e-324",
    ),
    "infinite scale": (
        V2 + '[outputs]\nx = { variable = "a", scale = -inf }\n',
        r"\[outputs.x.scale\] must be finite, got -inf",
    ),
    "offset not a number": (
        V2 + '[outputs]\nx = { variable = "a", offset = nan }\n',
        r"\[outputs.x.offset\] must be finite, got nan",
    ),
    "fan-in weights all zero": (
        V2 + '[[fan_in]]\nvariable = "t"\nsources = ["tau_fl", "tau_fr"]\nweights = [0, 0.0]\n',
        r"\[fan_in.0.weights\] are all zero \(\[0, 0.0\]\): 't' would never receive a command",
    ),
    "fan-in weight subnormal": (
        V2 + '[[fan_in]]\nvariable = "t"\nsources = ["tau_fl"]\nweights = [1e-310]\n',
        r"\[fan_in.0.weights\] is subnormal",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_V2))
def test_version_2_errors_name_file_key_and_value(tmp_path: Path, case: str) -> None:
    text, pattern = BAD_V2[case]
    path = _write(tmp_path, text)
    with pytest.raises(MappingError, match=pattern) as info:
        load_mapping(path)
    assert str(info.value).startswith(f"{path}: ")
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------ expressions


def test_expressions_compute_what_they_say() -> None:
    e = parse_expression("yaw + atan(lr / wheelbase * tan(steer))")
    assert e.names == ("yaw", "lr", "wheelbase", "steer")
    values = {"yaw": 0.2, "lr": 0.3, "wheelbase": 0.6, "steer": 0.4}
    assert e(values) == pytest.approx(0.2 + math.atan(0.5 * math.tan(0.4)))
    f = parse_expression("-hypot(vx, vy) ** 2 % 3 + clip(a, -1, 1) * pi - wrap(b) + sign(-c)")
    got = f({"vx": 1.0, "vy": 2.0, "a": 4.0, "b": 7.0, "c": 2.0})
    want = -math.fmod(5.0, 3) + math.pi - (7.0 - 2 * math.pi) - 1.0
    assert got == pytest.approx(want)


@pytest.mark.parametrize("text", ["1 / a", "log(a - 1)", "sqrt(-a)", "exp(1000 * a)"])
def test_an_expression_that_cannot_be_computed_is_nan(text: str) -> None:
    assert math.isnan(parse_expression(text)({"a": 0.0 if "/" in text else 1.0}))


def test_expressions_pickle_as_their_text() -> None:
    """The isolated plant sends the mapping to its child process by pickle."""
    import pickle

    e = parse_expression("yaw + 2 * steer")
    back = pickle.loads(pickle.dumps(e))
    assert back.text == e.text and back({"yaw": 1.0, "steer": 0.5}) == 2.0
    m = pickle.loads(pickle.dumps(load_mapping(CAR_MAP)))
    assert m.derived["course"].names == ("yaw", "lr", "wheelbase", "steer")


def test_no_expression_reaches_eval() -> None:
    for text in ("().__class__", "globals()", "[a for a in b]", "a[0]", "a and b", "f'x'"):
        with pytest.raises(ExpressionError):
            parse_expression(text)


# ------------------------------------------------------------------ the adapter, alone


def _adapter(text: str) -> MappingAdapter:
    m = PlantMapping.from_dict(tomllib.loads(text), "m.toml")
    plain = [n for n in contract.OUTPUTS if n not in m.derived]
    reads = sorted({n for e in m.derived.values() for n in e.names})
    return MappingAdapter(m, plain, reads)


RATE = (
    V2
    + CAR
    + "steer_max = 0.5\nsteer_rate_max = 1.0\n"
    + ('[inputs]\ndelta_cmd = { variable = "r", command = "rate" }\n')
)


def test_rate_servo_closes_the_loop_with_the_rate_limit() -> None:
    a = _adapter(RATE)
    held = np.array([0, 0, 0, 0, 0, 0.01])
    a.outputs(np.zeros(6), np.zeros(0))  # the plant reports delta = 0
    assert a.inputs(held, H)[5] == pytest.approx(0.01 / H)  # dead-beat: 0.3 rad/s
    held[5] = 0.3
    assert a.inputs(held, H)[5] == 1.0  # the rate limit binds
    held[5] = -2.0
    assert a.inputs(held, H)[5] == -1.0
    a.outputs(np.array([0, 0, 0, 0, 0, 0.48]), np.zeros(0))  # delta = 0.48
    held[5] = 2.0  # clamped to steer_max = 0.5 first
    assert a.inputs(held, H)[5] == pytest.approx(0.02 / H)
    assert a.inputs(held, 0.01)[5] == 1.0  # a shorter step asks for more: the limit binds
    assert a.inputs(held, None)[5] == pytest.approx(0.02 * 30)  # outside a step: 1/30 s
    assert held[5] == 2.0  # the held contract inputs are not changed


def test_rate_servo_time_constant() -> None:
    a = _adapter(RATE.replace('command = "rate" }', 'command = "rate", time_constant = 0.5 }'))
    a.outputs(np.zeros(6), np.zeros(0))
    assert a.inputs(np.array([0, 0, 0, 0, 0, 0.2]), H)[5] == pytest.approx(0.4)


def test_angle_command_is_clamped_to_the_declared_limit() -> None:
    a = _adapter(V2 + CAR + "steer_max = 0.5\n")
    assert a.inputs(np.array([1, 1, 1, 1, 0, 0.8]), H).tolist() == [1, 1, 1, 1, 0, 0.5]
    assert a.inputs(np.array([1, 1, 1, 1, 0, -0.2]), H)[5] == -0.2


def test_outputs_expression_then_frame() -> None:
    a = _adapter(
        V2 + '[outputs]\ncourse = { expr = "yaw + slip" }\n[frame]\nrotation = 0.5\n'
        "offset = [1.0, 2.0]\n"
    )
    plain = np.array([1.0, 0.0, 0.2, 1.5, 0.4])  # x, y, psi, v, delta (channel order)
    out = a.outputs(plain, np.array([0.1, 0.2]))  # reads: slip, yaw
    c, s = math.cos(0.5), math.sin(0.5)
    assert out[:2] == pytest.approx([c + 1.0, s + 2.0])
    assert out[2] == pytest.approx(0.7) and out[3] == 1.5 and out[5] == 0.4
    assert out[4] == pytest.approx(0.2 + 0.1 + 0.5)


def test_transform_strategy_puts_the_plant_at_the_asked_pose() -> None:
    a = _adapter(V2 + '[start]\nstrategy = "transform"\n')
    a.begin()
    own = np.array([0.0, 0.0, 0.0, 0.0, 0.1, 0.0])  # the plant's own start: origin, course 0.1
    assert a.started(5.0, 1.0, math.pi / 2, a.outputs(own, np.zeros(0)))
    out = a.outputs(own, np.zeros(0))
    assert out[[0, 1, 4]] == pytest.approx([5.0, 1.0, math.pi / 2])
    assert out[2] == pytest.approx(math.pi / 2 - 0.1)  # the yaw turns with the frame
    # one metre along the plant's own course lands one metre along the asked course
    ahead = np.array([math.cos(0.1), math.sin(0.1), 0.0, 0.0, 0.1, 0.0])
    out = a.outputs(ahead, np.zeros(0))
    assert out[:2] == pytest.approx([5.0, 2.0])
    a.begin()  # a new reset forgets the moved frame
    assert a.outputs(own, np.zeros(0))[:2] == pytest.approx([0.0, 0.0])


# ------------------------------------------------------------------ units as defined


def test_a_rate_unit_on_the_angle_command_is_a_problem() -> None:
    """The reference FMU defines rad/s (for w_max): declare it on delta_cmd, bind, read."""
    from gaavoid_cosim.fmi.plant import bind_contract, read_model_description
    from plant_models.export import build_fmu

    md = read_model_description(build_fmu("reference"))
    steer = next(v for v in md.modelVariables if v.name == "delta_cmd")
    steer.unit = "rad/s"
    binding = bind_contract(md.modelVariables, None, md.unitDefinitions)
    (problem,) = binding.problems
    assert problem.startswith("delta_cmd: delta_cmd is in 'rad/s' (a rate (per second))")
    assert 'write command = "rate" in [inputs.delta_cmd]' in problem
    rate = PlantMapping.from_dict(
        tomllib.loads(RATE.replace('variable = "r"', 'variable = "delta_cmd"')), "m.toml"
    )
    assert bind_contract(md.modelVariables, rate, md.unitDefinitions).ok
    steer.unit = "rad"
    (problem,) = bind_contract(md.modelVariables, rate, md.unitDefinitions).problems
    assert problem.startswith("delta_cmd: delta_cmd is in 'rad'") and "remove command" in problem


def test_dimension_check_by_spelling_and_by_definition() -> None:
    assert dimension_problem("v", "s", "", "m/s", None) is None  # nothing declared
    assert dimension_problem("v", "s", "km/h", "m/s", None) is None  # unknown: the names decide
    assert "a rate" in str(dimension_problem("delta_cmd", "s", "deg/s", "rad", None))

    class Base:
        kg, m, s, A, K, mol, cd, rad, factor, offset = 0, 1, 0, 0, 0, 0, 0, 0, 1.0, 0.0

    class Unit:
        name, baseUnit = "furlong", Base()

    problem = dimension_problem("v", "s", "furlong", "m/s", [Unit()])
    assert problem is not None and "a length" in problem and "a speed" in problem
    assert dimension_problem("x", "s", "furlong", "m", [Unit()]) is None


# ------------------------------------------------------------------ through the FMU


def test_rate_car_starts_anywhere_and_steers_through_the_servo(rate_car: Path) -> None:
    with Plant(rate_car) as plant:  # the sidecar rate_car.map.toml
        assert plant.adapter is not None and plant.adapter.rate
        raw = {v.name: v.valueReference for v in plant._md.modelVariables}
        for x0, y0, c0 in ((5.0, 1.0, math.pi / 2), (2.0, 13.0, -0.4)):
            out = plant.reset_pose(x0, y0, c0)
            assert [out["x"], out["y"], out["course"]] == pytest.approx([x0, y0, c0], abs=1e-9)
            drive = {n: 0.5 for n in contract.WHEEL_TORQUES} | {"tau_brake": 0.0, "delta_cmd": 0}
            for _ in range(30):
                out = plant.step(H, drive)
            assert math.atan2(out["y"] - y0, out["x"] - x0) == pytest.approx(c0, abs=1e-9)
        # the servo: 0.3 rad at 1.2 rad/s takes 0.25 s = 7.5 frames
        turn = drive | {"delta_cmd": 0.3}
        for k in range(10):
            before = out["delta"]
            out = plant.step(H, turn)
            rate = plant._get_reals([raw["steer_rate"]])[0]
            assert rate == pytest.approx(min(1.2, (0.3 - before) / H))
            assert out["delta"] == pytest.approx(min(0.3, 1.2 * H * (k + 1)), abs=1e-9)
        yaw, steer = (plant._get_reals([raw[n]])[0] for n in ("yaw", "steer"))
        assert out["course"] - out["psi"] == pytest.approx(math.atan(0.5 * math.tan(steer)))
        assert out["psi"] == pytest.approx(yaw - 0.4)  # the frame turned by c0 - 0 = -0.4
        assert out["v"] == pytest.approx(plant._get_reals([raw["speed_kph"]])[0] / 3.6)
        for _ in range(20):  # beyond the declared steer_max = 0.6
            out = plant.step(H, drive | {"delta_cmd": 1.5})
        assert out["delta"] == pytest.approx(0.6)


def test_rate_car_without_its_course_expression_fails_to_bind(rate_car: Path, tmp_path) -> None:
    from gaavoid_cosim.fmi.plant import ContractError

    text = CAR_MAP.read_text().replace("lr / wheelbase", "l_r / wheelbase")
    with pytest.raises(ContractError, match=r"course: the expression .* reads 'l_r', which"):
        Plant(rate_car, mapping=_write(tmp_path, text))
