"""The plant interface contract, version 1 (see ``fmu/CONTRACT.md``).

A plant is any FMU whose variables carry these names, causalities and units,
or whose own variables are mapped onto them.  The controllers only ever see
these names.
"""

from __future__ import annotations

import math

from gaavoid_cosim.core.ranges import Range

#: Contract version implemented by this module.
CONTRACT_VERSION = 1

#: Inputs of the plant: name -> unit.
INPUTS: dict[str, str] = {
    "tau_fl": "N.m",
    "tau_fr": "N.m",
    "tau_rl": "N.m",
    "tau_rr": "N.m",
    "tau_brake": "N.m",
    "delta_cmd": "rad",
}

#: Outputs of the plant: name -> unit.
OUTPUTS: dict[str, str] = {
    "x": "m",
    "y": "m",
    "psi": "rad",
    "v": "m/s",
    "course": "rad",
    "delta": "rad",
}

#: Start values of a run (the start pose, robot at rest): name -> unit.  A plant
#: takes them through FMU variables of the same name, through a mapping file's
#: ``[start]`` table, or (``course0`` only) through ``delta0``, the steering
#: start of a plant that steers all wheels (course = psi0 + delta); see
#: :data:`START_FALLBACKS` and ``fmu/README.md``.
START: dict[str, str] = {
    "x0": "m",
    "y0": "m",
    "course0": "rad",
}

_TORQUE = Range(
    -10_000.0,
    10_000.0,
    "N.m",
    "10 kN.m on one wheel is beyond any ground robot's drive; far larger values overflow "
    "the plant's integrator",
)

#: Range of each input the co-simulation hands a plant, checked before every step so
#: that an absurd command is refused naming the input (never an integrator's failure).
INPUT_RANGES: dict[str, Range] = {
    "tau_fl": _TORQUE,
    "tau_fr": _TORQUE,
    "tau_rl": _TORQUE,
    "tau_rr": _TORQUE,
    "tau_brake": Range(
        0.0, 10_000.0, "N.m", "a brake only resists the motion, and 10 kN.m stops any robot"
    ),
    "delta_cmd": Range(
        -1e8,
        1e8,
        "rad",
        "the stack's steering command is an unwrapped angle that follows the robot's turns, "
        "so it may pass one turn; 1e8 rad is beyond any run's turning "
        "(15.7 rad/s for 10^6 s is 1.6e7 rad) and catches overflowed values",
    ),
}

#: Ranges of a constant open-loop command (``gaavoid simulate --delta``): one turn.
OPEN_LOOP_RANGES: dict[str, Range] = {
    "delta_cmd": Range(
        -2 * math.pi,
        2 * math.pi,
        "rad",
        "one turn either way names every steering angle; a larger one is most likely in degrees",
    ),
}

#: FMU variables tried, in order, for a start value the mapping does not route.
START_FALLBACKS: dict[str, tuple[str, ...]] = {
    "x0": ("x0",),
    "y0": ("y0",),
    "course0": ("course0", "delta0"),
}

#: The four drive-torque inputs, in the order front-left, front-right, rear-left, rear-right.
WHEEL_TORQUES: tuple[str, ...] = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")

#: Spellings accepted as the same unit.  A variable that declares no unit is accepted.
UNIT_ALIASES: dict[str, frozenset[str]] = {
    "N.m": frozenset({"N.m", "N*m", "Nm", "N m", "m.N"}),
    "rad": frozenset({"rad"}),
    "m": frozenset({"m"}),
    "m/s": frozenset({"m/s", "m.s-1", "m s-1"}),
}


def same_unit(expected: str, declared: str | None) -> bool:
    """Whether a declared unit is the expected one (contract spellings accepted).

    Parameters
    ----------
    expected : str
        A contract unit or any other unit string (e.g. ``"deg"`` from a mapping).
    declared : str or None
        Unit the FMU declares; ``None`` or empty means "not declared".

    Returns
    -------
    bool
        ``True`` when undeclared, equal, or an accepted spelling of a contract unit.
    """
    if not declared:
        return True
    for aliases in UNIT_ALIASES.values():
        if expected.strip() in aliases:
            return declared.strip() in aliases
    return declared.strip() == expected.strip()


def unit_matches(contract_unit: str, declared: str | None) -> bool:
    """Whether a declared unit is acceptable for a contract unit.

    Parameters
    ----------
    contract_unit : str
        Unit the contract requires, one of the keys of :data:`UNIT_ALIASES`.
    declared : str or None
        Unit the FMU declares; ``None`` or empty means "not declared".

    Returns
    -------
    bool
        ``True`` when undeclared or an accepted spelling of ``contract_unit``.
    """
    if not declared:
        return True
    return declared.strip() in UNIT_ALIASES.get(contract_unit, frozenset({contract_unit}))
