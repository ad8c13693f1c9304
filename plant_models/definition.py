"""Plant definition: the symbolic model every plant builder returns.

A plant is an explicit ODE ``dx/dt = f(x, u, p)`` with outputs ``y = g(x, u, p)``
written in CasADi, plus the metadata (names, units, descriptions, start values)
that the FMU export and the direct integrators need.  This module knows nothing
of any particular robot; :mod:`plant_models.reference` is one instance.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass
from typing import Any

import casadi as ca

__all__ = [
    "InputSpec",
    "OutputSpec",
    "ParameterSpec",
    "PlantDefinition",
    "StateSpec",
    "parameter_specs",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def _check_name(kind: str, name: str) -> None:
    if not _NAME.match(name):
        raise ValueError(f"{kind} name {name!r} must match {_NAME.pattern}")


@dataclass(frozen=True)
class ParameterSpec:
    """One physical constant of a plant; becomes an FMU parameter.

    Parameters
    ----------
    name : str
        Variable name (an identifier).
    value : float
        Default value, in ``unit``.
    unit : str
        Unit string as written in the FMU (``""`` for a dimensionless value).
    description : str
        One-line meaning.
    fixed : bool
        ``True`` for a value that may only be set before initialisation (the
        start values of the states); ``False`` for a tunable constant.
    """

    name: str
    value: float
    unit: str
    description: str
    fixed: bool = False

    def __post_init__(self) -> None:
        _check_name("parameter", self.name)
        if not math.isfinite(self.value):
            raise ValueError(f"parameter {self.name}: value must be finite, got {self.value!r}")


@dataclass(frozen=True)
class StateSpec:
    """One continuous state.

    Parameters
    ----------
    name : str
        Variable name.
    unit : str
        Unit string.
    description : str
        One-line meaning.
    start_parameter : str
        Name of the (fixed) parameter holding the start value of this state.
    output : bool
        ``True`` if the state is also an output of the plant (causality
        ``output``); ``False`` for an internal (local) state.
    """

    name: str
    unit: str
    description: str
    start_parameter: str
    output: bool = True

    def __post_init__(self) -> None:
        _check_name("state", self.name)
        _check_name("start parameter", self.start_parameter)


@dataclass(frozen=True)
class InputSpec:
    """One continuous input.

    Parameters
    ----------
    name : str
        Variable name.
    unit : str
        Unit string.
    description : str
        One-line meaning.
    start : float
        Value before the importer sets it, in ``unit``.
    """

    name: str
    unit: str
    description: str
    start: float = 0.0

    def __post_init__(self) -> None:
        _check_name("input", self.name)
        if not math.isfinite(self.start):
            raise ValueError(f"input {self.name}: start must be finite, got {self.start!r}")


@dataclass(frozen=True)
class OutputSpec:
    """One output.

    Parameters
    ----------
    name : str
        Variable name.  If it equals a state name, the output is that state.
    unit : str
        Unit string.
    description : str
        One-line meaning.
    """

    name: str
    unit: str
    description: str

    def __post_init__(self) -> None:
        _check_name("output", self.name)


def parameter_specs(params: Any, fixed: frozenset[str] = frozenset()) -> tuple[ParameterSpec, ...]:
    """Parameter specifications from a frozen parameter dataclass.

    Every field must carry ``metadata={"unit": ..., "description": ...}``.

    Parameters
    ----------
    params : dataclass instance
        The parameter values, in the units given by the field metadata.
    fixed : frozenset of str
        Names of the fields that are start values (FMU variability ``fixed``).

    Returns
    -------
    tuple of ParameterSpec
        One entry per field, in field order.
    """
    if not is_dataclass(params) or isinstance(params, type):
        raise TypeError(f"params must be a dataclass instance, got {type(params).__name__}")
    specs = []
    for f in fields(params):
        if "unit" not in f.metadata or "description" not in f.metadata:
            raise ValueError(f"parameter field {f.name} lacks unit/description metadata")
        specs.append(
            ParameterSpec(
                name=f.name,
                value=float(getattr(params, f.name)),
                unit=f.metadata["unit"],
                description=f.metadata["description"],
                fixed=f.name in fixed,
            )
        )
    return tuple(specs)


@dataclass(frozen=True)
class PlantDefinition:
    """A plant as an explicit ODE with outputs, symbolic in CasADi.

    Parameters
    ----------
    name : str
        Model identifier (the FMU is ``<name>.fmu``).
    description : str
        One-paragraph description, written into the FMU.
    parameters, states, inputs, outputs : tuple
        Variable specifications; the order fixes the order of the vectors
        ``p``, ``x``, ``u`` and ``y`` below.
    ode : casadi.Function
        ``ode(x, u, p) -> xdot``, the right-hand side (SI units).
    out : casadi.Function
        ``out(x, u, p) -> y``, the outputs (SI units).

    Notes
    -----
    The functions take and return dense column vectors; use
    :meth:`parameter_vector` for the default ``p`` and :meth:`start_state`
    for the start ``x`` implied by the start parameters.
    """

    name: str
    description: str
    parameters: tuple[ParameterSpec, ...]
    states: tuple[StateSpec, ...]
    inputs: tuple[InputSpec, ...]
    outputs: tuple[OutputSpec, ...]
    ode: ca.Function
    out: ca.Function

    def __post_init__(self) -> None:
        _check_name("plant", self.name)
        names = [v.name for group in (self.parameters, self.states, self.inputs) for v in group] + [
            o.name for o in self.outputs if o.name not in self.state_names
        ]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"plant {self.name}: duplicate variable names {dup}")
        if "time" in names:
            raise ValueError(f"plant {self.name}: 'time' is reserved for the independent variable")
        pnames = self.parameter_names
        for s in self.states:
            if s.start_parameter not in pnames:
                raise ValueError(
                    f"plant {self.name}: state {s.name} start_parameter "
                    f"{s.start_parameter!r} is not a parameter"
                )
        nx, nu, np_, ny = (
            len(self.states),
            len(self.inputs),
            len(self.parameters),
            len(self.outputs),
        )
        for fun, nout in ((self.ode, nx), (self.out, ny)):
            if fun.n_in() != 3 or fun.n_out() != 1:
                raise ValueError(
                    f"plant {self.name}: {fun.name()} must map (x, u, p) to one output"
                )
            if [fun.size1_in(i) for i in range(3)] != [nx, nu, np_]:
                raise ValueError(
                    f"plant {self.name}: {fun.name()} inputs must have sizes {[nx, nu, np_]}"
                )
            if fun.size1_out(0) != nout:
                raise ValueError(f"plant {self.name}: {fun.name()} output must have size {nout}")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Parameter names, in vector order."""
        return tuple(p.name for p in self.parameters)

    @property
    def state_names(self) -> tuple[str, ...]:
        """State names, in vector order."""
        return tuple(s.name for s in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        """Input names, in vector order."""
        return tuple(u.name for u in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        """Output names, in vector order."""
        return tuple(o.name for o in self.outputs)

    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> list[float]:
        """Parameter vector ``p``: the defaults, with ``overrides`` by name.

        Parameters
        ----------
        overrides : mapping of str to float, optional
            Values replacing the defaults (units as in the specification).

        Returns
        -------
        list of float
        """
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(self.parameter_names))
        if unknown:
            raise ValueError(f"plant {self.name}: unknown parameters {unknown}")
        return [float(overrides.get(p.name, p.value)) for p in self.parameters]

    def start_state(self, p: list[float] | None = None) -> list[float]:
        """Start state ``x0`` read from the start parameters of ``p``.

        Parameters
        ----------
        p : list of float, optional
            Parameter vector; the defaults if omitted.

        Returns
        -------
        list of float
        """
        p = self.parameter_vector() if p is None else list(p)
        index = {n: i for i, n in enumerate(self.parameter_names)}
        return [float(p[index[s.start_parameter]]) for s in self.states]


def symbolic_plant(
    name: str,
    description: str,
    params: Any,
    equations: Any,
    states: tuple[StateSpec, ...],
    inputs: tuple[InputSpec, ...],
    outputs: tuple[OutputSpec, ...],
    fixed: frozenset[str] = frozenset(),
) -> PlantDefinition:
    """A :class:`PlantDefinition` from a parameter dataclass and its equations.

    Parameters
    ----------
    name, description : str
        Plant name (FMU model identifier) and its description.
    params : dataclass instance
        Parameter values; field metadata gives units and descriptions.
    equations : callable
        ``equations(x, u, p) -> (xdot, y)`` on CasADi ``MX`` symbols, with
        ``p`` in the field order of ``params``.
    states, inputs, outputs : tuple
        The variable specs, in vector order.
    fixed : frozenset of str
        Parameter fields that are fixed start values (see :func:`parameter_specs`).
    """
    x = ca.MX.sym("x", len(states))
    u = ca.MX.sym("u", len(inputs))
    p = ca.MX.sym("p", len(fields(params)))
    xdot, y = equations(x, u, p)
    return PlantDefinition(
        name=name,
        description=description,
        parameters=parameter_specs(params, fixed=fixed),
        states=states,
        inputs=inputs,
        outputs=outputs,
        ode=ca.Function(f"{name}_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"]),
        out=ca.Function(f"{name}_out", [x, u, p], [y], ["x", "u", "p"], ["y"]),
    )
