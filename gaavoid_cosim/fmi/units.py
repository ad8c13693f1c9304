"""Units an FMU declares, read for what they mean, not only for how they are spelled.

The contract check compares unit *names* (``deg`` is not ``rad``).  An FMU
also defines its units (``<UnitDefinitions>``: SI base-unit exponents and a
factor), and a name alone cannot tell an angle from a rate when the FMU uses a
spelling the check does not know.  :func:`dimension_problem` compares the
FMU's definition with the contract's quantity and names a mismatch --
above all a steering *rate* bound to the steering *angle* command, or the
other way round -- with what to change in the mapping.

Angles: FMI lets a definition carry a ``rad`` exponent or leave angles
dimensionless; both are accepted for an angle, so only the kg, m, s, A, K,
mol and cd exponents decide.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["CONTRACT_DIMENSIONS", "dimension_problem", "fmu_dimension", "looks_like_rate"]

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd")

#: SI exponents (kg, m, s, A, K, mol, cd) of the contract's units.
CONTRACT_DIMENSIONS: dict[str, tuple[int, ...]] = {
    "N.m": (1, 2, -2, 0, 0, 0, 0),
    "rad": (0, 0, 0, 0, 0, 0, 0),
    "m": (0, 1, 0, 0, 0, 0, 0),
    "m/s": (0, 1, -1, 0, 0, 0, 0),
    "rad/s": (0, 0, -1, 0, 0, 0, 0),
}

_QUANTITY: dict[tuple[int, ...], str] = {
    (1, 2, -2, 0, 0, 0, 0): "a torque",
    (0, 0, 0, 0, 0, 0, 0): "an angle or a pure number",
    (0, 1, 0, 0, 0, 0, 0): "a length",
    (0, 1, -1, 0, 0, 0, 0): "a speed",
    (0, 0, -1, 0, 0, 0, 0): "a rate (per second)",
    (0, 0, 1, 0, 0, 0, 0): "a time",
    (1, 1, -2, 0, 0, 0, 0): "a force",
}


def _text(dims: tuple[int, ...]) -> str:
    parts = [f"{b}{'' if e == 1 else e}" for b, e in zip(_BASE, dims, strict=True) if e]
    return ".".join(parts) or "1"


def fmu_dimension(unit_definitions: Sequence[Any] | None, unit: str) -> tuple[int, ...] | None:
    """SI exponents of a unit as the FMU defines it, or None when it does not define it.

    Parameters
    ----------
    unit_definitions : sequence of fmpy Unit, optional
        ``modelDescription.unitDefinitions``.
    unit : str
        The unit name a variable declares.
    """
    for u in unit_definitions or ():
        if getattr(u, "name", None) == unit:
            base = getattr(u, "baseUnit", None)
            if base is None:
                return None
            return tuple(int(getattr(base, b, 0) or 0) for b in _BASE)
    return None


def looks_like_rate(unit: str) -> bool:
    """Whether a unit's spelling says "per second" (``rad/s``, ``deg/s``, ``s-1``, ``rpm``)."""
    u = unit.replace(" ", "").lower()
    return u.endswith("/s") or "s-1" in u or u in ("rpm", "hz", "1/s")


def dimension_problem(
    name: str,
    variable: str,
    fmu_unit: str,
    contract_unit: str,
    unit_definitions: Sequence[Any] | None,
) -> str | None:
    """A problem line when a variable's unit cannot be the contract quantity, else None.

    Parameters
    ----------
    name : str
        Contract name (``delta_cmd``, ``v``, ...).
    variable : str
        The FMU variable bound to it.
    fmu_unit : str
        The unit the FMU declares for it (``""``: none, nothing to check).
    contract_unit : str
        The contract-side unit of the binding (``rad/s`` for a rate command).
    unit_definitions : sequence of fmpy Unit, optional
        The FMU's unit definitions.

    Returns
    -------
    str or None
        What is wrong and what to change in the mapping.
    """
    expected = CONTRACT_DIMENSIONS.get(contract_unit)
    if not fmu_unit or expected is None:
        return None
    dims = fmu_dimension(unit_definitions, fmu_unit)
    if dims is None:
        if name == "delta_cmd" and contract_unit == "rad" and looks_like_rate(fmu_unit):
            dims = CONTRACT_DIMENSIONS["rad/s"]
        elif name == "delta_cmd" and contract_unit == "rad/s" and not looks_like_rate(fmu_unit):
            dims = CONTRACT_DIMENSIONS["rad"] if fmu_unit in ("rad", "deg") else None
        if dims is None:
            return None
    if dims == expected:
        return None
    what = _QUANTITY.get(dims, f"SI {_text(dims)}")
    wanted = _QUANTITY.get(expected, f"SI {_text(expected)}")
    msg = (
        f"{name}: {variable} is in {fmu_unit!r} ({what}); the contract's {name} is "
        f"{contract_unit} ({wanted})"
    )
    if name == "delta_cmd" and dims == CONTRACT_DIMENSIONS["rad/s"]:
        return msg + (
            ': the FMU takes a steering rate; write command = "rate" in '
            "[inputs.delta_cmd] and give [plant] steer_rate_max (mapping version 2)"
        )
    if name == "delta_cmd" and contract_unit == "rad/s":
        return msg + ': the FMU takes a steering angle; remove command = "rate"'
    return msg + f": map a variable that holds {wanted}, or derive it with an expression"
