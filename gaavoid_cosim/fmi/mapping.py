"""Mapping files: how a foreign FMU's variables stand in for the plant contract.

A mapping file is TOML, schema version 2 (version 1 files are read too; the
schema is documented in ``fmu/README.md``).  Per variable it renames, scales
and offsets the FMU's own variables onto the contract names, with one
convention whatever the direction::

    contract value = scale * FMU value + offset

so a variable in degrees always has ``scale = pi / 180``; the adapter inverts
it for inputs (``FMU value = (contract value - offset) / scale``).  A fan-in
input receives ``(sum_k weight_k * contract_k - offset) / scale``.

Version 2 adds what a plant built unlike the reference robot needs:

* ``[plant]``: its kinematic class (``all_wheel_steer``, ``front_steer`` with
  ``wheelbase`` and ``rear_axle``, ``differential`` with ``track``) and its
  steering limits (``steer_max``, ``steer_rate_max``), which the controllers
  use; its drive torque limit per wheel (``torque_max``, the speed
  controller's cap) and wheel radius (``wheel_radius``), which may be given
  without the class.  A ``differential`` plant (skid steer) has no steering
  input: ``delta_cmd`` is dropped unless the file maps it (which is an
  error), the ``delta`` output is 0 unless the file maps it, and its left
  and right torque inputs are ``[[fan_in]]`` blocks that each sum one side's
  wheels (``tau_fl + tau_rl``, ``tau_fr + tau_rr``), never both sides;
* ``[inputs.delta_cmd] command = "rate"``: the FMU takes a steering *rate*;
  the co-simulation closes the steering servo itself each frame, with the
  declared rate limit;
* ``[outputs] NAME = { expr = "..." }``: an output computed from the FMU's
  variables (parsed by :mod:`gaavoid_cosim.fmi.expressions`, never ``eval``);
* ``[frame]``: a rotation and an offset from the FMU's world frame to the
  plane's;
* ``[start] strategy = "transform"``: for a plant that cannot be told where
  to start, the adapter moves the frame so that the plant's own start pose
  lands on the scenario's.

Example (version 2)::

    version = 2
    description = "rate-steered car, no units"

    [plant]
    kinematics = "front_steer"
    wheelbase = 0.6                      # m
    rear_axle = 0.3                      # m, body centre ahead of the rear axle
    steer_max = 0.55                     # rad
    steer_rate_max = 1.2                 # rad/s

    [inputs]
    tau_brake = "brk"
    delta_cmd = { variable = "steer_rate", command = "rate" }

    [[fan_in]]
    variable = "throttle"
    sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]

    [outputs]
    x = "px"
    y = "py"
    psi = "yaw"
    v = "spd"
    course = { expr = "yaw + atan(0.5 * tan(steer))" }
    delta = "steer"

    [start]
    strategy = "transform"

This module only reads and validates the file; binding it to an FMU (does the
variable exist, is it an input, does its unit agree) is the plant adapter's
job (:mod:`gaavoid_cosim.fmi.plant`), and the per-frame work of version 2
(servo, expressions, frame) is :mod:`gaavoid_cosim.fmi.adapters`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaavoid_cosim.core import contract
from gaavoid_cosim.core.kinematics import KINEMATIC_CLASSES, Kinematics
from gaavoid_cosim.core.ranges import Range
from gaavoid_cosim.core.tomlfile import TomlFileError, read_toml
from gaavoid_cosim.fmi.expressions import Expression, ExpressionError, parse_expression

__all__ = [
    "Conversion",
    "FanIn",
    "Frame",
    "MAPPING_RANGES",
    "MAPPING_VERSION",
    "MappingError",
    "PlantMapping",
    "RATE_UNIT",
    "START_STRATEGIES",
    "STEERING_COMMANDS",
    "SUPPORTED_VERSIONS",
    "UNIT_CONVERSIONS",
    "Target",
    "load_mapping",
    "sidecar_path",
]

#: Schema version this module writes and documents.
MAPPING_VERSION = 2

#: Schema versions this module reads.
SUPPORTED_VERSIONS = (1, 2)

#: Contract unit of a steering-rate input (``command = "rate"``).
RATE_UNIT = "rad/s"

#: What an FMU's steering input means: an angle (the contract's) or a rate.
STEERING_COMMANDS = ("angle", "rate")

#: How the start pose reaches the plant.
START_STRATEGIES = ("variables", "transform")

#: Built-in scales ``(FMU unit, contract unit) -> scale`` used when an entry
#: names a ``unit`` but no ``scale``: contract value = scale * FMU value.
UNIT_CONVERSIONS: dict[tuple[str, str], float] = {
    ("deg", "rad"): math.pi / 180.0,
    ("deg/s", "rad/s"): math.pi / 180.0,
    ("km/h", "m/s"): 1.0 / 3.6,
    ("mm/s", "m/s"): 1e-3,
    ("cm/s", "m/s"): 1e-2,
    ("mm", "m"): 1e-3,
    ("cm", "m"): 1e-2,
    ("km", "m"): 1e3,
    ("N.mm", "N.m"): 1e-3,
    ("N.cm", "N.m"): 1e-2,
    ("kN.m", "N.m"): 1e3,
}

#: The admissible range of every number of a mapping file, and why (``fmu/README.md``
#: lists them).  The entries of :data:`MAGNITUDES` bound the absolute value (a scale
#: or an offset may be negative); ``[parameters]`` values are the FMU's own, in its
#: units, and only need to be finite.
MAPPING_RANGES: dict[str, Range] = {
    "scale": Range(
        1e-9,
        1e9,
        "",
        "the unit conversions a plant needs span at most 1e6 (km to mm); a larger factor "
        "is a typo, and would overflow the commands sent to the FMU",
    ),
    "offset": Range(
        0.0, 1e6, "contract units", "a million m, rad or N.m is beyond any plant's offset"
    ),
    "fan_in.weights": Range(0.0, 1e6, "", "a share of a command, not an amplifier of it"),
    "time_constant": Range(
        0.0, 60.0, "s", "a steering servo slower than a minute steers nothing", lo_open=True
    ),
    "frame.rotation": Range(
        -2 * math.pi,
        2 * math.pi,
        "rad",
        "one turn either way names every rotation; a larger angle is most likely in degrees",
    ),
    "frame.offset": Range(
        0.0,
        1e7,
        "m",
        "enough for a map frame of the whole Earth, whose UTM northings reach 10,000 km; "
        "positions there keep a resolution of 1e-9 m",
    ),
    "plant.wheelbase": Range(
        0.0, 100.0, "m", "from a toy to a 100 m vehicle; the robot is 0.8 m long", lo_open=True
    ),
    "plant.rear_axle": Range(0.0, 100.0, "m", "and at most the wheelbase"),
    "plant.track": Range(
        0.0, 100.0, "m", "from a toy to a 100 m vehicle; the robot is 0.6 m wide", lo_open=True
    ),
    "plant.steer_max": Range(
        0.0, math.pi, "rad", "a wheel turned more than half a turn steers backwards", lo_open=True
    ),
    "plant.steer_rate_max": Range(
        0.0,
        100.0,
        "rad/s",
        "a full turn in 63 ms; the reference robot steers at pi/2 rad/s",
        lo_open=True,
    ),
    "plant.torque_max": Range(
        0.0,
        10_000.0,
        "N.m",
        "per wheel, the contract's range of a wheel torque (10 kN.m); the reference "
        "robot's controllers cap it at 5 N.m",
        lo_open=True,
    ),
    "plant.wheel_radius": Range(
        0.0,
        10.0,
        "m",
        "from a toy's wheel to a mining truck's; the reference robot's is 0.1 m",
        lo_open=True,
    ),
}

#: Keys of :data:`MAPPING_RANGES` that bound the absolute value.
MAGNITUDES = frozenset({"scale", "offset", "fan_in.weights", "frame.offset"})

_V1_TOP = frozenset(
    {"version", "description", "inputs", "fan_in", "outputs", "start", "parameters"}
)
_V2_TOP = _V1_TOP | {"plant", "frame"}
_ENTRY_KEYS = frozenset({"variable", "unit", "scale", "offset", "ignore"})
_STEER_KEYS = frozenset({"command", "time_constant"})
_FAN_KEYS = frozenset({"variable", "sources", "weights", "unit", "scale", "offset"})
_DRIVE_KEYS = frozenset({"torque_max", "wheel_radius"})
_PLANT_KEYS = (
    frozenset({"kinematics", "wheelbase", "rear_axle", "steer_max", "steer_rate_max", "track"})
    | _DRIVE_KEYS
)
_FRAME_KEYS = frozenset({"rotation", "offset"})
_PLANT_UNITS = {
    "wheelbase": "m",
    "rear_axle": "m",
    "steer_max": "rad",
    "steer_rate_max": "rad/s",
    "track": "m",
}
_LEFT = frozenset({"tau_fl", "tau_rl"})
_RIGHT = frozenset({"tau_fr", "tau_rr"})


class MappingError(ValueError):
    """A mapping file is unreadable or breaks the schema; the message names file and key."""


def sidecar_path(fmu_path: str | Path) -> Path:
    """The mapping file used automatically for an FMU: ``<stem>.map.toml`` beside it."""
    p = Path(fmu_path)
    return p.with_name(p.stem + ".map.toml")


def _normal_problem(value: float, zero_ok: bool) -> str | None:
    """Why ``value`` cannot be a scale / offset, or None (finite, not subnormal)."""
    if not math.isfinite(value):
        return "must be finite"
    if value == 0.0:
        return None if zero_ok else "must not be 0"
    if abs(value) < sys.float_info.min:
        return f"is subnormal (|value| < {sys.float_info.min:.3g}): it would overflow the FMU"
    return None


@dataclass(frozen=True)
class Conversion:
    """``contract value = scale * FMU value + offset``.

    Parameters
    ----------
    scale : float
        Non-zero, finite, normal (not subnormal) factor (contract units per FMU unit).
    offset : float
        Finite offset, contract units (0 or a normal number).
    unit : str or None
        The unit the FMU variable declares, as the mapping expects it;
        ``None`` when the FMU variable is in the contract's unit.
    """

    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None

    def __post_init__(self) -> None:
        why = _normal_problem(self.scale, zero_ok=False)
        if why is not None:
            raise ValueError(f"Conversion.scale {why}, got {self.scale!r}")
        why = _normal_problem(self.offset, zero_ok=True)
        if why is not None:
            raise ValueError(f"Conversion.offset {why}, got {self.offset!r}")

    @property
    def is_identity(self) -> bool:
        """True when no scaling or offset is applied."""
        return self.scale == 1.0 and self.offset == 0.0

    def to_contract(self, fmu_value: float) -> float:
        """An FMU value in contract units."""
        return self.scale * fmu_value + self.offset

    def to_fmu(self, contract_value: float) -> float:
        """A contract value in FMU units."""
        return (contract_value - self.offset) / self.scale

    def describe(self) -> str:
        """Short text such as ``"x 0.0175 + 1.57"`` (empty for the identity)."""
        if self.is_identity:
            return ""
        text = f"x {self.scale:.6g}"
        if self.offset:
            text += f" {'+' if self.offset > 0 else '-'} {abs(self.offset):.6g}"
        return text


@dataclass(frozen=True)
class Target:
    """One contract name bound to one FMU variable.

    Parameters
    ----------
    contract : str
        Contract name (an input, an output or a start value).
    variable : str or None
        FMU variable name; ``None`` for an ignored input.
    conversion : Conversion
        How the FMU value relates to the contract value.
    ignore : bool
        Inputs only: the FMU has no such input and the commands are dropped.
    command : {"angle", "rate"}
        ``delta_cmd`` only: whether the FMU variable takes a steering angle
        (rad, the contract's) or a steering rate (rad/s, the adapter closes
        the servo loop).
    time_constant : float or None
        ``command = "rate"`` only: time constant of the adapter's servo, s;
        ``None`` for one frame (dead-beat on a pure rate integrator).
    """

    contract: str
    variable: str | None
    conversion: Conversion = field(default_factory=Conversion)
    ignore: bool = False
    command: str = "angle"
    time_constant: float | None = None

    @property
    def contract_unit(self) -> str:
        """The contract-side unit of this entry (``rad/s`` for a rate command)."""
        if self.command == "rate":
            return RATE_UNIT
        for table in (contract.INPUTS, contract.OUTPUTS, contract.START):
            if self.contract in table:
                return table[self.contract]
        return ""


@dataclass(frozen=True)
class FanIn:
    """One FMU input fed from a weighted sum of contract inputs.

    Parameters
    ----------
    variable : str
        FMU input name.
    sources : tuple of str
        Contract inputs summed.
    weights : tuple of float
        One finite weight per source (default 1 each), not all zero.
    conversion : Conversion
        ``sum_k w_k * contract_k = scale * FMU value + offset``.
    """

    variable: str
    sources: tuple[str, ...]
    weights: tuple[float, ...]
    conversion: Conversion = field(default_factory=Conversion)


@dataclass(frozen=True)
class Frame:
    """From the FMU's world frame to the plane's: rotate by ``rotation``, then shift.

    ``[x, y]_plane = R(rotation) [x, y]_FMU + offset``; yaw and course gain
    ``rotation``; speed and steering angle do not change.

    Parameters
    ----------
    rotation : float
        Rad, counter-clockwise.
    offset : tuple of float
        ``(dx, dy)``, m.
    """

    rotation: float = 0.0
    offset: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        dx, dy = self.offset
        for label, value in (("rotation", self.rotation), ("dx", dx), ("dy", dy)):
            why = _normal_problem(float(value), zero_ok=True)
            if why is not None:
                raise ValueError(f"Frame.{label} {why}, got {value!r}")

    @property
    def is_identity(self) -> bool:
        """True when the two frames agree."""
        return self.rotation == 0.0 and self.offset == (0.0, 0.0)

    def to_world(self, x: float, y: float) -> tuple[float, float]:
        """An FMU-frame position in the plane's frame, m."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return c * x - s * y + self.offset[0], s * x + c * y + self.offset[1]

    def to_fmu(self, x: float, y: float) -> tuple[float, float]:
        """A plane position in the FMU's frame, m."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        dx, dy = x - self.offset[0], y - self.offset[1]
        return c * dx + s * dy, -s * dx + c * dy

    def then(self, outer: Frame) -> Frame:
        """This frame followed by ``outer`` (``outer.to_world(self.to_world(p))``)."""
        ox, oy = outer.to_world(*self.offset)
        return Frame(outer.rotation + self.rotation, (ox, oy))


@dataclass(frozen=True)
class PlantMapping:
    """A validated mapping; the default instance maps every name onto itself.

    Parameters
    ----------
    inputs : dict of str to Target
        Contract inputs renamed / scaled / ignored (one FMU variable each).
    fan_in : tuple of FanIn
        FMU inputs fed from several contract inputs.
    outputs : dict of str to Target
        Contract outputs renamed / scaled.
    start : dict of str to Target
        Contract start values (``x0``, ``y0``, ``course0``) routed to FMU variables.
    parameters : dict of str to float
        FMU variables set to these values (FMU units) at every reset.
    description : str
        Free text from the file.
    source : pathlib.Path or None
        The file it was read from.
    version : int
        Schema version of the file (1 or 2).
    kinematics : Kinematics or None
        The ``[plant]`` table: kinematic class and steering limits; ``None``
        when the file declares none.
    derived : dict of str to Expression
        Contract outputs computed from FMU variables (``expr``).
    frame : Frame
        FMU world frame -> plane frame.
    start_strategy : {"variables", "transform"}
        ``"variables"``: the start pose goes to FMU start variables and the
        plant must start there; ``"transform"``: what can be routed is, and
        the frame is moved so that the plant's own start pose is the asked one.
    torque_max : float or None
        ``[plant] torque_max``: the drive torque limit per wheel, N.m.  The
        speed controller's cap follows it and identification probes no higher;
        None: identified (or the controllers' own cap).
    wheel_radius : float or None
        ``[plant] wheel_radius``, m: gives the identified inertia and losses in
        kg and N (the plant model record); None: not declared.
    """

    inputs: dict[str, Target] = field(default_factory=dict)
    fan_in: tuple[FanIn, ...] = ()
    outputs: dict[str, Target] = field(default_factory=dict)
    start: dict[str, Target] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    description: str = ""
    source: Path | None = None
    version: int = MAPPING_VERSION
    kinematics: Kinematics | None = None
    derived: dict[str, Expression] = field(default_factory=dict)
    frame: Frame = field(default_factory=Frame)
    start_strategy: str = "variables"
    torque_max: float | None = None
    wheel_radius: float | None = None

    def __post_init__(self) -> None:
        if self.start_strategy not in START_STRATEGIES:
            raise ValueError(
                f"PlantMapping.start_strategy must be one of {START_STRATEGIES}, "
                f"got {self.start_strategy!r}"
            )
        both = sorted(set(self.derived) & set(self.outputs))
        if both:
            raise ValueError(f"PlantMapping: outputs {both} are both mapped and derived")

    @property
    def is_identity(self) -> bool:
        """True for a mapping that changes nothing."""
        return not (
            self.inputs
            or self.fan_in
            or self.outputs
            or self.start
            or self.parameters
            or self.derived
            or self.kinematics is not None
            or self.torque_max is not None
            or self.wheel_radius is not None
            or not self.frame.is_identity
            or self.start_strategy != "variables"
        )

    @property
    def steering(self) -> Target | None:
        """The ``delta_cmd`` entry, if the file has one."""
        return self.inputs.get("delta_cmd")

    @property
    def rate_steering(self) -> bool:
        """True when ``delta_cmd`` drives a steering-rate input (the adapter's servo)."""
        target = self.steering
        return target is not None and target.command == "rate"

    @property
    def needs_adapter(self) -> bool:
        """True when the per-frame adapter has work: a servo, expressions or a frame."""
        return (
            self.rate_steering
            or bool(self.derived)
            or not self.frame.is_identity
            or self.start_strategy == "transform"
            or (self.kinematics is not None and self.kinematics.steer_max is not None)
        )

    def fan_in_of(self, name: str) -> FanIn | None:
        """The fan-in that consumes contract input ``name``, if any."""
        return next((f for f in self.fan_in if name in f.sources), None)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str | Path | None = None) -> PlantMapping:
        """Validate a parsed mapping (the TOML's top-level table).

        Raises
        ------
        MappingError
            With one message naming the file, the key and the bad value.
        """
        where = str(source) if source is not None else "mapping"
        return _parse(data, where, Path(source) if source is not None else None)


def load_mapping(path: str | Path) -> PlantMapping:
    """Read and validate a mapping file.

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML file.

    Returns
    -------
    PlantMapping

    Raises
    ------
    MappingError
        The file is missing, not TOML, or breaks the schema.
    """
    p = Path(path)
    try:
        data = read_toml(p, "mapping file")
    except FileNotFoundError:
        raise MappingError(f"{p}: no such mapping file") from None
    except TomlFileError as exc:
        raise MappingError(str(exc)) from None
    return PlantMapping.from_dict(data, p)


# ------------------------------------------------------------------ parsing


def _fail(where: str, key: str, message: str) -> MappingError:
    return MappingError(f"{where}: [{key}] {message}")


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(where, key, f"must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise _fail(where, key, f"must be finite, got {value!r}")
    return float(value)


def _normal(where: str, key: str, value: Any, zero_ok: bool, bound: str | None = None) -> float:
    number = _number(where, key, value)
    why = _normal_problem(number, zero_ok)
    if why is not None:
        raise _fail(where, key, f"{why}, got {value!r}")
    return number if bound is None else _bounded(where, key, number, bound)


def _bounded(where: str, key: str, number: float, bound: str) -> float:
    """``number`` checked against :data:`MAPPING_RANGES` ``[bound]`` (0 passes a magnitude)."""
    rng = MAPPING_RANGES[bound]
    if bound in MAGNITUDES:
        if number != 0.0 and not rng.contains(abs(number)):
            raise _fail(
                where, key, f"must have |value| in {rng.text()} ({rng.why}), got {number!r}"
            )
        return number
    why = rng.problem(number)
    if why is not None:
        raise _fail(where, key, why)
    return number


def _name(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(where, key, f"must be a non-empty variable name, got {value!r}")
    return value.strip()


def _conversion(where: str, key: str, entry: Mapping[str, Any], contract_unit: str) -> Conversion:
    unit = entry.get("unit")
    if unit is not None:
        unit = _name(where, f"{key}.unit", unit)
    if "scale" in entry:
        scale = _normal(where, f"{key}.scale", entry["scale"], zero_ok=False, bound="scale")
    elif unit is not None and not contract.unit_matches(contract_unit, unit):
        known_scale = UNIT_CONVERSIONS.get((unit, contract_unit))
        if known_scale is None:
            known = ", ".join(f"{a} -> {b}" for a, b in UNIT_CONVERSIONS)
            raise _fail(
                where,
                key,
                f"no built-in conversion from {unit!r} to the contract's {contract_unit!r}; "
                f"give 'scale' (known conversions: {known})",
            )
        scale = known_scale
    else:
        scale = 1.0
    offset = (
        _normal(where, f"{key}.offset", entry["offset"], zero_ok=True, bound="offset")
        if "offset" in entry
        else 0.0
    )
    return Conversion(scale=scale, offset=offset, unit=unit)


def _entry(
    where: str,
    section: str,
    name: str,
    raw: Any,
    contract_unit: str,
    allow_ignore: bool,
    version: int,
) -> Target:
    key = f"{section}.{name}"
    if isinstance(raw, str):
        return Target(name, _name(where, key, raw))
    if not isinstance(raw, Mapping):
        raise _fail(
            where, key, f"must be a variable name or a table {{variable = ...}}, got {raw!r}"
        )
    steer = section == "inputs" and name == "delta_cmd"
    allowed = set(_ENTRY_KEYS) | (_STEER_KEYS if steer and version >= 2 else set())
    unknown = sorted(set(raw) - allowed)
    if unknown:
        hint = ""
        if steer and version < 2 and set(unknown) & _STEER_KEYS:
            hint = "; 'command' and 'time_constant' need version = 2"
        raise _fail(
            where,
            key,
            f"unknown keys {unknown} (allowed: {sorted(allowed - {'ignore'})}"
            + (", ignore" if allow_ignore else "")
            + ")"
            + hint,
        )
    if "ignore" in raw:
        if not allow_ignore:
            raise _fail(where, key, "'ignore' is allowed for inputs only")
        if raw["ignore"] is not True:
            raise _fail(where, f"{key}.ignore", f"must be true, got {raw['ignore']!r}")
        if set(raw) != {"ignore"}:
            raise _fail(where, key, "an ignored input takes no other keys")
        return Target(name, None, Conversion(), ignore=True)
    if "variable" not in raw:
        raise _fail(where, key, "needs 'variable' (the FMU variable's name)")
    variable = _name(where, f"{key}.variable", raw["variable"])
    command = raw.get("command", "angle")
    if command not in STEERING_COMMANDS:
        raise _fail(
            where, f"{key}.command", f"must be one of {list(STEERING_COMMANDS)}, got {command!r}"
        )
    time_constant = None
    if "time_constant" in raw:
        if command != "rate":
            raise _fail(where, f"{key}.time_constant", "is for command = 'rate' only")
        time_constant = _number(where, f"{key}.time_constant", raw["time_constant"])
        _bounded(where, f"{key}.time_constant", time_constant, "time_constant")
    unit = RATE_UNIT if command == "rate" else contract_unit
    return Target(
        name,
        variable,
        _conversion(where, key, raw, unit),
        command=command,
        time_constant=time_constant,
    )


def _table(where: str, data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise _fail(where, key, f"must be a table, got {value!r}")
    return value


def _plant(where: str, data: Mapping[str, Any]) -> Kinematics | None:
    if "plant" not in data:
        return None
    table = _table(where, data, "plant")
    unknown = sorted(set(table) - _PLANT_KEYS)
    if unknown:
        raise _fail(where, "plant", f"unknown keys {unknown} (allowed: {sorted(_PLANT_KEYS)})")
    kind = table.get("kinematics")
    if kind is None and set(table) <= _DRIVE_KEYS:
        return None  # only the drive's numbers (_drive): the class is identified
    if kind is None:
        raise _fail(
            where,
            "plant.kinematics",
            f"missing; one of {', '.join(KINEMATIC_CLASSES)} (only torque_max and "
            "wheel_radius may go without it)",
        )
    if kind not in KINEMATIC_CLASSES:
        raise _fail(
            where,
            "plant.kinematics",
            f"must be one of {', '.join(KINEMATIC_CLASSES)}, got {kind!r}",
        )
    values: dict[str, float] = {}
    for key in _PLANT_UNITS:
        if key not in table:
            continue
        value = _number(where, f"plant.{key}", table[key])
        values[key] = _bounded(where, f"plant.{key}", value, f"plant.{key}")
    if kind == "differential":
        if "track" not in values:
            raise _fail(
                where,
                "plant.track",
                "missing: a differential plant needs its track (left to right wheels, m)",
            )
        extra = sorted({"steer_max", "steer_rate_max"} & set(values))
        if extra:
            raise _fail(
                where,
                f"plant.{extra[0]}",
                "is for a plant that steers; a differential plant turns by its torque "
                "difference (remove the key)",
            )
    elif "track" in values:
        raise _fail(where, "plant.track", f"is for kinematics = 'differential', not {kind!r}")
    steer_only = {"wheelbase", "rear_axle"}
    if kind != "front_steer":
        extra = sorted(steer_only & set(values))
        if extra:
            raise _fail(
                where, f"plant.{extra[0]}", f"is for kinematics = 'front_steer', not {kind!r}"
            )
    else:
        if "wheelbase" not in values:
            raise _fail(
                where,
                "plant.wheelbase",
                "missing: a front_steer plant needs its wheelbase (front to rear axle, m)",
            )
        lr = values.get("rear_axle", 0.5 * values["wheelbase"])
        if lr > values["wheelbase"]:
            raise _fail(
                where,
                "plant.rear_axle",
                f"must be <= wheelbase = {values['wheelbase']!r} m, got {lr!r}",
            )
        if values.get("steer_max", 0.0) >= math.pi / 2:
            raise _fail(
                where,
                "plant.steer_max",
                f"must be < pi/2 rad for a front_steer plant, got {values['steer_max']!r}",
            )
    try:
        return Kinematics(kind=kind, source="declared", **values)
    except ValueError as exc:  # pragma: no cover - every case is checked above
        raise _fail(where, "plant", str(exc)) from None


def _drive(where: str, data: Mapping[str, Any]) -> dict[str, float]:
    """``torque_max`` (N.m per wheel) and ``wheel_radius`` (m) of the ``[plant]`` table."""
    table = _table(where, data, "plant") if "plant" in data else {}
    values = {}
    for key in sorted(_DRIVE_KEYS & set(table)):
        value = _number(where, f"plant.{key}", table[key])
        values[key] = _bounded(where, f"plant.{key}", value, f"plant.{key}")
    return values


def _frame(where: str, data: Mapping[str, Any]) -> Frame:
    if "frame" not in data:
        return Frame()
    table = _table(where, data, "frame")
    unknown = sorted(set(table) - _FRAME_KEYS)
    if unknown:
        raise _fail(where, "frame", f"unknown keys {unknown} (allowed: {sorted(_FRAME_KEYS)})")
    rotation = (
        _normal(where, "frame.rotation", table["rotation"], zero_ok=True, bound="frame.rotation")
        if "rotation" in table
        else 0.0
    )
    offset = table.get("offset", [0.0, 0.0])
    if not isinstance(offset, list) or len(offset) != 2:
        raise _fail(where, "frame.offset", f"must be [dx, dy] in m, got {offset!r}")
    dx, dy = (_normal(where, "frame.offset", o, zero_ok=True, bound="frame.offset") for o in offset)
    return Frame(rotation, (dx, dy))


def _outputs(
    where: str, data: Mapping[str, Any], version: int
) -> tuple[dict[str, Target], dict[str, Expression]]:
    outputs: dict[str, Target] = {}
    derived: dict[str, Expression] = {}
    for name, raw in _table(where, data, "outputs").items():
        key = f"outputs.{name}"
        if name not in contract.OUTPUTS:
            raise _fail(
                where,
                key,
                f"is not a contract output (outputs: {', '.join(contract.OUTPUTS)})",
            )
        if isinstance(raw, Mapping) and "expr" in raw:
            if version < 2:
                raise _fail(where, f"{key}.expr", "output expressions need version = 2")
            if set(raw) != {"expr"}:
                raise _fail(
                    where,
                    key,
                    f"an expression takes no other keys, got {sorted(set(raw) - {'expr'})} "
                    "(write the scale into the expression)",
                )
            try:
                derived[name] = parse_expression(raw["expr"])
            except ExpressionError as exc:
                raise _fail(where, f"{key}.expr", str(exc)) from None
            continue
        outputs[name] = _entry(where, "outputs", name, raw, contract.OUTPUTS[name], False, version)
    return outputs, derived


def _start(where: str, data: Mapping[str, Any], version: int) -> tuple[dict[str, Target], str]:
    table = dict(_table(where, data, "start"))
    strategy = table.pop("strategy", "variables")
    if "strategy" in _table(where, data, "start") and version < 2:
        raise _fail(where, "start.strategy", "needs version = 2")
    if strategy not in START_STRATEGIES:
        raise _fail(
            where, "start.strategy", f"must be one of {list(START_STRATEGIES)}, got {strategy!r}"
        )
    start = {}
    for name, raw in table.items():
        if name not in contract.START:
            raise _fail(
                where,
                f"start.{name}",
                f"is not a contract start value (start values: {', '.join(contract.START)}"
                + (", or strategy" if version >= 2 else "")
                + ")",
            )
        start[name] = _entry(where, "start", name, raw, contract.START[name], False, version)
    return start, strategy


def _parse(data: Mapping[str, Any], where: str, source: Path | None) -> PlantMapping:
    if not isinstance(data, Mapping):
        raise MappingError(f"{where}: a mapping must be a table, got {type(data).__name__}")
    version = data.get("version")
    if version is None:
        raise _fail(
            where, "version", f"missing; this reader understands versions 1 and {MAPPING_VERSION}"
        )
    if isinstance(version, bool) or not isinstance(version, int):
        raise _fail(
            where,
            "version",
            f"must be the integer 1 or {MAPPING_VERSION} (write version = {MAPPING_VERSION}, "
            f"no decimal point or quotes), got {version!r}",
        )
    if version not in SUPPORTED_VERSIONS:
        raise _fail(
            where,
            "version",
            f"is {version!r}; this reader understands versions 1 and {MAPPING_VERSION}",
        )
    top = _V2_TOP if version >= 2 else _V1_TOP
    unknown = sorted(set(data) - top)
    if unknown:
        hint = ""
        if version < 2 and set(unknown) <= _V2_TOP:
            hint = (
                "; [plant] and [frame] are version 2 tables: write version = 2 "
                "(every version 1 entry means the same in version 2)"
            )
        raise MappingError(
            f"{where}: unknown top-level keys {unknown} (allowed: {sorted(top)}){hint}"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(where, "description", f"must be a string, got {description!r}")

    kinematics = _plant(where, data) if version >= 2 else None
    drive = _drive(where, data) if version >= 2 else {}
    inputs: dict[str, Target] = {}
    for name, raw in _table(where, data, "inputs").items():
        if name not in contract.INPUTS:
            raise _fail(
                where,
                f"inputs.{name}",
                f"is not a contract input (inputs: {', '.join(contract.INPUTS)})",
            )
        inputs[name] = _entry(where, "inputs", name, raw, contract.INPUTS[name], True, version)
    differential = kinematics is not None and kinematics.kind == "differential"
    steer = inputs.get("delta_cmd")
    if differential:
        if steer is not None and not steer.ignore:
            raise _fail(
                where,
                "inputs.delta_cmd",
                "a differential plant has no steering input: it turns by the torque "
                "difference of its sides (remove the entry or write { ignore = true })",
            )
        if steer is None:
            inputs["delta_cmd"] = steer = Target("delta_cmd", None, Conversion(), ignore=True)
    if steer is not None and steer.command == "rate":
        if kinematics is None or kinematics.steer_rate_max is None:
            raise _fail(
                where,
                "inputs.delta_cmd.command",
                "= 'rate' needs the plant's steering rate limit: give [plant] steer_rate_max "
                "(rad/s) and the kinematics",
            )

    fans = data.get("fan_in", [])
    if not isinstance(fans, list):
        raise _fail(where, "fan_in", "must be an array of tables ([[fan_in]])")
    fan_in: list[FanIn] = []
    fed: dict[str, str] = {n: f"inputs.{n}" for n in inputs}
    for i, raw in enumerate(fans):
        key = f"fan_in.{i}"
        if not isinstance(raw, Mapping):
            raise _fail(where, key, f"must be a table, got {raw!r}")
        unknown = sorted(set(raw) - _FAN_KEYS)
        if unknown:
            raise _fail(where, key, f"unknown keys {unknown} (allowed: {sorted(_FAN_KEYS)})")
        if "variable" not in raw or "sources" not in raw:
            raise _fail(where, key, "needs 'variable' and 'sources'")
        variable = _name(where, f"{key}.variable", raw["variable"])
        sources = raw["sources"]
        if not isinstance(sources, list) or len(sources) < 1:
            raise _fail(where, f"{key}.sources", f"must be a non-empty list, got {sources!r}")
        for s in sources:
            if s not in contract.INPUTS:
                raise _fail(
                    where,
                    f"{key}.sources",
                    f"{s!r} is not a contract input (inputs: {', '.join(contract.INPUTS)})",
                )
            if s in fed:
                raise _fail(where, f"{key}.sources", f"{s!r} is already fed by [{fed[s]}]")
            fed[s] = key
        if len(set(sources)) != len(sources):
            raise _fail(where, f"{key}.sources", f"lists a source twice: {sources!r}")
        units = {contract.INPUTS[s] for s in sources}
        if len(units) != 1:
            raise _fail(where, f"{key}.sources", f"mixes units {sorted(units)}")
        weights_raw = raw.get("weights", [1.0] * len(sources))
        if not isinstance(weights_raw, list) or len(weights_raw) != len(sources):
            raise _fail(
                where, f"{key}.weights", f"must list one number per source, got {weights_raw!r}"
            )
        weights = tuple(
            _normal(where, f"{key}.weights", w, zero_ok=True, bound="fan_in.weights")
            for w in weights_raw
        )
        if not any(weights):
            raise _fail(
                where,
                f"{key}.weights",
                f"are all zero ({weights_raw!r}): {variable!r} would never receive a command",
            )
        if differential:
            fed_by = {s for s, w in zip(sources, weights, strict=True) if w != 0.0}
            if fed_by & _LEFT and fed_by & _RIGHT:
                raise _fail(
                    where,
                    f"{key}.sources",
                    f"{variable!r} sums wheels of both sides {sorted(fed_by)}; a differential "
                    "plant turns by the difference of its sides: feed the left input from "
                    "tau_fl and tau_rl, the right from tau_fr and tau_rr",
                )
        conversion = _conversion(where, key, raw, units.pop())
        fan_in.append(FanIn(variable, tuple(sources), weights, conversion))
    targets = [t.variable for t in inputs.values() if t.variable] + [f.variable for f in fan_in]
    dup = sorted({v for v in targets if targets.count(v) > 1})
    if dup:
        raise _fail(where, "inputs", f"FMU inputs {dup} are fed twice; use one [[fan_in]]")

    outputs, derived = _outputs(where, data, version)
    if differential and "delta" not in outputs and "delta" not in derived:
        derived["delta"] = parse_expression("0")  # no wheel steers
    start, strategy = _start(where, data, version)
    frame = _frame(where, data) if version >= 2 else Frame()

    parameters = {}
    for name, value in _table(where, data, "parameters").items():
        parameters[_name(where, "parameters", name)] = _number(where, f"parameters.{name}", value)

    return PlantMapping(
        inputs=inputs,
        fan_in=tuple(fan_in),
        outputs=outputs,
        start=start,
        parameters=parameters,
        description=description,
        source=source,
        version=int(version),
        kinematics=kinematics,
        derived=derived,
        frame=frame,
        start_strategy=strategy,
        torque_max=drive.get("torque_max"),
        wheel_radius=drive.get("wheel_radius"),
    )
