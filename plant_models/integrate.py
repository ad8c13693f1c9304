"""Direct CasADi integration of a plant, without any FMU in between.

Used to cross-check an exported FMU against the symbolic model it came from and
as a speed floor in benchmarks.  Inputs are held constant over each step
(zero-order hold), as a co-simulation master applies them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from plant_models.definition import PlantDefinition

__all__ = ["StepIntegrator", "make_integrator"]


@dataclass(frozen=True)
class StepIntegrator:
    """One-step CVODES integrator of a plant with piecewise-constant inputs.

    Parameters
    ----------
    plant : PlantDefinition
        The plant integrated.
    h : float
        Step length, s.
    parameters : tuple of float
        Parameter vector baked into ``function`` (plant units).
    function : casadi.Function
        The CasADi integrator: ``function(x0=state, p=inputs)["xf"]``.

    Notes
    -----
    Call it as ``step(state, inputs) -> next_state``; :meth:`outputs` maps a
    state and inputs to the plant outputs.
    """

    plant: PlantDefinition
    h: float
    parameters: tuple[float, ...]
    function: ca.Function

    def __call__(self, state: ArrayLike, inputs: ArrayLike) -> np.ndarray:
        """Integrate one step.

        Parameters
        ----------
        state : array_like, shape (nx,)
            State at the start of the step (plant units).
        inputs : array_like, shape (nu,)
            Inputs held over the step (plant units).

        Returns
        -------
        numpy.ndarray, shape (nx,)
            State at the end of the step.
        """
        x0 = np.asarray(state, dtype=float).reshape(-1)
        u = np.asarray(inputs, dtype=float).reshape(-1)
        if x0.size != len(self.plant.states) or u.size != len(self.plant.inputs):
            raise ValueError(
                f"state has {x0.size} entries (want {len(self.plant.states)}), "
                f"inputs {u.size} (want {len(self.plant.inputs)})"
            )
        return np.asarray(self.function(x0=x0, p=u)["xf"], dtype=float).reshape(-1)

    def outputs(self, state: ArrayLike, inputs: ArrayLike) -> np.ndarray:
        """Plant outputs for a state and inputs.

        Parameters
        ----------
        state : array_like, shape (nx,)
        inputs : array_like, shape (nu,)

        Returns
        -------
        numpy.ndarray, shape (ny,)
            Outputs in the order of ``plant.outputs``.
        """
        y = self.plant.out(
            np.asarray(state, dtype=float), np.asarray(inputs, dtype=float), self.parameters
        )
        return np.asarray(y, dtype=float).reshape(-1)


def make_integrator(
    plant: PlantDefinition,
    h: float,
    parameters: Mapping[str, float] | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> StepIntegrator:
    """Build a one-step CVODES integrator for a plant.

    Parameters
    ----------
    plant : PlantDefinition
        The plant.
    h : float
        Step length, s (> 0).
    parameters : mapping of str to float, optional
        Parameter values overriding the plant defaults, by name.
    rtol, atol : float
        CVODES relative and absolute tolerances (> 0).

    Returns
    -------
    StepIntegrator
    """
    for name, value in (("h", h), ("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"make_integrator: {name} must be finite and > 0, got {value!r}")
    p = plant.parameter_vector(parameters)
    x = ca.MX.sym("x", len(plant.states))
    u = ca.MX.sym("u", len(plant.inputs))
    ode = plant.ode(x, u, ca.DM(p))
    function = ca.integrator(
        f"{plant.name}_step",
        "cvodes",
        {"x": x, "p": u, "ode": ode},
        0.0,
        float(h),
        {"reltol": float(rtol), "abstol": float(atol)},
    )
    return StepIntegrator(plant=plant, h=float(h), parameters=tuple(p), function=function)
