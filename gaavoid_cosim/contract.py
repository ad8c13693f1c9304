"""The plant interface contract, version 1 (see ``fmu/CONTRACT.md``).

A plant is any FMU whose variables carry these names, causalities and units,
or whose own variables are mapped onto them.  The controllers only ever see
these names.
"""

from __future__ import annotations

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

#: The four drive-torque inputs, in the order front-left, front-right, rear-left, rear-right.
WHEEL_TORQUES: tuple[str, ...] = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")

#: Spellings accepted as the same unit.  A variable that declares no unit is accepted.
UNIT_ALIASES: dict[str, frozenset[str]] = {
    "N.m": frozenset({"N.m", "N*m", "Nm", "N m", "m.N"}),
    "rad": frozenset({"rad"}),
    "m": frozenset({"m"}),
    "m/s": frozenset({"m/s", "m.s-1", "m s-1"}),
}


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
