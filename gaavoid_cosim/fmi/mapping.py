"""Mapping files: how a foreign FMU's variables stand in for the plant contract.

A mapping file is TOML (schema version 1, documented in ``fmu/README.md``).
It renames, scales and offsets the FMU's own variables onto the contract
names, feeds one FMU input from several contract inputs (fan-in), sets FMU
parameters and tells which FMU variables take the start pose.  Every
conversion uses one convention, whatever the direction::

    contract value = scale * FMU value + offset

so a variable in degrees always has ``scale = pi / 180``; the adapter inverts
it for inputs (``FMU value = (contract value - offset) / scale``).  A fan-in
input receives ``(sum_k weight_k * contract_k - offset) / scale``.

Example::

    version = 1
    description = "rover: compass angles in degrees, speed in km/h"

    [inputs]
    tau_brake = "brake_torque"                          # a plain rename
    delta_cmd = { variable = "steer_cmd", unit = "deg", scale = -0.017453292519943295 }

    [[fan_in]]                                          # one total torque
    variable = "drive_torque"
    sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]

    [outputs]
    v = { variable = "speed", unit = "km/h" }           # scale from the unit table

    [start]
    course0 = { variable = "track0", unit = "deg", scale = -0.017453292519943295,
                offset = 1.5707963267948966 }

    [parameters]                                        # FMU values, set at every reset
    motor_lag = 0.05

This module only reads and validates the file; binding it to an FMU (does the
variable exist, is it an input, does its unit agree) is the plant adapter's
job (:mod:`gaavoid_cosim.fmi.plant`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaavoid_cosim.core import contract

__all__ = [
    "Conversion",
    "FanIn",
    "MAPPING_VERSION",
    "MappingError",
    "PlantMapping",
    "UNIT_CONVERSIONS",
    "Target",
    "load_mapping",
    "sidecar_path",
]

#: Schema version of the mapping files this module reads.
MAPPING_VERSION = 1

#: Built-in scales ``(FMU unit, contract unit) -> scale`` used when an entry
#: names a ``unit`` but no ``scale``: contract value = scale * FMU value.
UNIT_CONVERSIONS: dict[tuple[str, str], float] = {
    ("deg", "rad"): math.pi / 180.0,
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

_TOP_KEYS = frozenset(
    {"version", "description", "inputs", "fan_in", "outputs", "start", "parameters"}
)
_ENTRY_KEYS = frozenset({"variable", "unit", "scale", "offset", "ignore"})
_FAN_KEYS = frozenset({"variable", "sources", "weights", "unit", "scale", "offset"})


class MappingError(ValueError):
    """A mapping file is unreadable or breaks the schema; the message names file and key."""


def sidecar_path(fmu_path: str | Path) -> Path:
    """The mapping file used automatically for an FMU: ``<stem>.map.toml`` beside it."""
    p = Path(fmu_path)
    return p.with_name(p.stem + ".map.toml")


@dataclass(frozen=True)
class Conversion:
    """``contract value = scale * FMU value + offset``.

    Parameters
    ----------
    scale : float
        Non-zero, finite factor (contract units per FMU unit).
    offset : float
        Finite offset, contract units.
    unit : str or None
        The unit the FMU variable declares, as the mapping expects it;
        ``None`` when the FMU variable is in the contract's unit.
    """

    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale != 0.0):
            raise ValueError(f"Conversion.scale must be finite and non-zero, got {self.scale!r}")
        if not math.isfinite(self.offset):
            raise ValueError(f"Conversion.offset must be finite, got {self.offset!r}")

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
    """

    contract: str
    variable: str | None
    conversion: Conversion = field(default_factory=Conversion)
    ignore: bool = False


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
        One finite weight per source (default 1 each).
    conversion : Conversion
        ``sum_k w_k * contract_k = scale * FMU value + offset``.
    """

    variable: str
    sources: tuple[str, ...]
    weights: tuple[float, ...]
    conversion: Conversion = field(default_factory=Conversion)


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
    """

    inputs: dict[str, Target] = field(default_factory=dict)
    fan_in: tuple[FanIn, ...] = ()
    outputs: dict[str, Target] = field(default_factory=dict)
    start: dict[str, Target] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    description: str = ""
    source: Path | None = None

    @property
    def is_identity(self) -> bool:
        """True for a mapping that changes nothing."""
        return not (self.inputs or self.fan_in or self.outputs or self.start or self.parameters)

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


def _contract_entries(
    where: str, data: Mapping[str, Any], section: str, names: Mapping[str, str], kind: str
) -> dict[str, Any]:
    """The entries of a ``[section]`` keyed by contract names (no ``ignore`` allowed)."""
    entries = {}
    for name, raw in _table(where, data, section).items():
        if name not in names:
            raise _fail(
                where,
                f"{section}.{name}",
                f"is not a contract {kind} ({kind}s: {', '.join(names)})",
            )
        entries[name] = _entry(where, section, name, raw, names[name], False)
    return entries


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
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MappingError(f"{p}: no such mapping file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MappingError(f"{p}: cannot read the mapping file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MappingError(f"{p}: not valid TOML: {exc}") from None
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


def _name(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(where, key, f"must be a non-empty variable name, got {value!r}")
    return value.strip()


def _conversion(where: str, key: str, entry: Mapping[str, Any], contract_unit: str) -> Conversion:
    unit = entry.get("unit")
    if unit is not None:
        unit = _name(where, f"{key}.unit", unit)
    if "scale" in entry:
        scale = _number(where, f"{key}.scale", entry["scale"])
        if scale == 0.0:
            raise _fail(where, f"{key}.scale", "must not be 0")
    elif unit is not None and not contract.unit_matches(contract_unit, unit):
        scale = UNIT_CONVERSIONS.get((unit, contract_unit))
        if scale is None:
            known = ", ".join(f"{a} -> {b}" for a, b in UNIT_CONVERSIONS)
            raise _fail(
                where,
                key,
                f"no built-in conversion from {unit!r} to the contract's {contract_unit!r}; "
                f"give 'scale' (known conversions: {known})",
            )
    else:
        scale = 1.0
    offset = _number(where, f"{key}.offset", entry["offset"]) if "offset" in entry else 0.0
    return Conversion(scale=scale, offset=offset, unit=unit)


def _entry(
    where: str, section: str, name: str, raw: Any, contract_unit: str, allow_ignore: bool
) -> Target:
    key = f"{section}.{name}"
    if isinstance(raw, str):
        return Target(name, _name(where, key, raw))
    if not isinstance(raw, Mapping):
        raise _fail(
            where, key, f"must be a variable name or a table {{variable = ...}}, got {raw!r}"
        )
    unknown = sorted(set(raw) - _ENTRY_KEYS)
    if unknown:
        raise _fail(
            where,
            key,
            f"unknown keys {unknown} (allowed: {sorted(_ENTRY_KEYS - {'ignore'})}"
            + (", ignore" if allow_ignore else "")
            + ")",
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
    return Target(name, variable, _conversion(where, key, raw, contract_unit))


def _table(where: str, data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise _fail(where, key, f"must be a table, got {value!r}")
    return value


def _parse(data: Mapping[str, Any], where: str, source: Path | None) -> PlantMapping:
    if not isinstance(data, Mapping):
        raise MappingError(f"{where}: a mapping must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise MappingError(
            f"{where}: unknown top-level keys {unknown} (allowed: {sorted(_TOP_KEYS)})"
        )
    version = data.get("version")
    if version is None:
        raise _fail(where, "version", f"missing; this reader understands version {MAPPING_VERSION}")
    if isinstance(version, bool) or version != MAPPING_VERSION:
        raise _fail(
            where, "version", f"is {version!r}; this reader understands version {MAPPING_VERSION}"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(where, "description", f"must be a string, got {description!r}")

    inputs: dict[str, Target] = {}
    for name, raw in _table(where, data, "inputs").items():
        if name not in contract.INPUTS:
            raise _fail(
                where,
                f"inputs.{name}",
                f"is not a contract input (inputs: {', '.join(contract.INPUTS)})",
            )
        inputs[name] = _entry(where, "inputs", name, raw, contract.INPUTS[name], True)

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
        weights = tuple(_number(where, f"{key}.weights", w) for w in weights_raw)
        conversion = _conversion(where, key, raw, units.pop())
        fan_in.append(FanIn(variable, tuple(sources), weights, conversion))
    targets = [t.variable for t in inputs.values() if t.variable] + [f.variable for f in fan_in]
    dup = sorted({v for v in targets if targets.count(v) > 1})
    if dup:
        raise _fail(where, "inputs", f"FMU inputs {dup} are fed twice; use one [[fan_in]]")

    outputs = _contract_entries(where, data, "outputs", contract.OUTPUTS, "output")
    start = _contract_entries(where, data, "start", contract.START, "start value")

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
    )
