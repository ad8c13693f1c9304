"""The reference plant: the paper's four-wheel-steered robot in CasADi.

All four wheels steer to one angle ``delta`` and the body does not yaw, so the
direction of travel is ``course = psi0 + delta`` and the robot turns its velocity
no faster than the steering rate limit ``w_max`` (on an arc ``r = v / w_max`` if
it keeps its speed).

States ``(x, y, v, delta)``; inputs ``(tau_fl, tau_fr, tau_rl, tau_rr, tau_brake,
delta_cmd)``; outputs ``(x, y, psi, v, course, delta)`` — the plant interface
contract v1 (``fmu/CONTRACT.md``).  Dynamics::

    m_eff dv/dt   = (tau_fl + tau_fr + tau_rl + tau_rr) / r_w
                    - 4 max(tau_brake, 0) / r_w * tanh(v / v_eps)
                    - c_rr m g tanh(v / v_eps) - b_v v
    d(delta)/dt   = w_max tanh((delta_cmd - delta) / (w_max tau_steer))
    dx/dt         = v cos(course),   dy/dt = v sin(course)
    course        = psi0 + delta,    psi = psi0
    m_eff         = m + 4 J_w / r_w**2

The brake and rolling-resistance forces carry the smoothed sign
``tanh(v / v_eps)``: they vanish at ``v = 0``, so braking brings the robot to
rest and never drives it backwards.  The steering law moves ``delta`` at the
rate limit ``w_max`` while the error is large and settles on the command with
the time constant ``tau_steer`` once it is smaller than ``w_max * tau_steer``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

import casadi as ca

from plant_models.definition import (
    InputSpec,
    OutputSpec,
    PlantDefinition,
    StateSpec,
    symbolic_plant,
)
from plant_models.integrate import StepIntegrator
from plant_models.integrate import make_integrator as _make_integrator

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "STATES",
    "ReferencePlantParams",
    "build_reference_plant",
    "make_integrator",
    "terminal_speed",
]


def _p(value: float, unit: str, description: str) -> float:
    return field(default=value, metadata={"unit": unit, "description": description})


_START_FIELDS = frozenset({"x0", "y0", "v0", "delta0"})
_POSITIVE = frozenset({"m", "r_w", "g", "w_max", "tau_steer", "v_eps"})
_NON_NEGATIVE = frozenset({"J_w", "c_rr", "b_v"})


@dataclass(frozen=True)
class ReferencePlantParams:
    """Physical constants and start values of the reference robot (SI units).

    Parameters
    ----------
    m : float
        Mass of the robot, kg (paper Table 1: 38 kg).
    r_w : float
        Wheel radius, m.
    J_w : float
        Rotational inertia of one wheel about its axle, kg.m2.
    c_rr : float
        Rolling-resistance coefficient, dimensionless.
    g : float
        Gravitational acceleration, m/s2.
    b_v : float
        Viscous drive-line loss, N.s/m (force per speed).
    w_max : float
        Steering rate limit, rad/s (paper Table 1: pi/2 rad/s).
    tau_steer : float
        Time constant of the steering servo near the command, s.
    v_eps : float
        Speed scale of the smoothed sign ``tanh(v / v_eps)``, m/s.
    psi0 : float
        Body yaw, rad (constant: the body does not yaw).
    x0, y0 : float
        Start position of the body centre, m.
    v0 : float
        Start speed, m/s.
    delta0 : float
        Start steering angle, rad.

    Notes
    -----
    The effective (translational plus wheel-rotational) mass is
    ``m + 4 J_w / r_w**2`` = 40 kg with the defaults.  The defaults start the
    robot at the middle of the short side of the 10 x 20 m plane, heading
    along +y.
    """

    m: float = _p(38.0, "kg", "mass of the robot")
    r_w: float = _p(0.1, "m", "wheel radius")
    J_w: float = _p(0.005, "kg.m2", "rotational inertia of one wheel about its axle")
    c_rr: float = _p(0.015, "", "rolling-resistance coefficient")
    g: float = _p(9.81, "m/s2", "gravitational acceleration")
    b_v: float = _p(4.0, "N.s/m", "viscous drive-line loss (force per speed)")
    w_max: float = _p(math.pi / 2, "rad/s", "steering rate limit")
    tau_steer: float = _p(0.02, "s", "steering servo time constant near the command")
    v_eps: float = _p(0.05, "m/s", "speed scale of the smoothed sign tanh(v/v_eps)")
    psi0: float = _p(0.0, "rad", "body yaw (constant)")
    x0: float = _p(5.0, "m", "start value of x")
    y0: float = _p(1.0, "m", "start value of y")
    v0: float = _p(0.0, "m/s", "start value of v")
    delta0: float = _p(math.pi / 2, "rad", "start value of delta")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"ReferencePlantParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"ReferencePlantParams.{f.name} must be finite, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ValueError(f"ReferencePlantParams.{f.name} must be > 0, got {value!r}")
            if f.name in _NON_NEGATIVE and value < 0:
                raise ValueError(f"ReferencePlantParams.{f.name} must be >= 0, got {value!r}")

    @property
    def m_eff(self) -> float:
        """Effective mass ``m + 4 J_w / r_w**2``, kg."""
        return self.m + 4.0 * self.J_w / self.r_w**2

    def as_dict(self) -> dict[str, float]:
        """Parameter values by name, SI units."""
        return {k: float(v) for k, v in asdict(self).items()}


STATES: tuple[StateSpec, ...] = (
    StateSpec("x", "m", "position of the body centre, world x", "x0"),
    StateSpec("y", "m", "position of the body centre, world y", "y0"),
    StateSpec("v", "m/s", "speed along the direction of travel", "v0"),
    StateSpec("delta", "rad", "actual steering angle (rate limited)", "delta0"),
)
"""States, in vector order; all are outputs too."""

INPUTS: tuple[InputSpec, ...] = (
    InputSpec("tau_fl", "N.m", "drive torque, front-left wheel"),
    InputSpec("tau_fr", "N.m", "drive torque, front-right wheel"),
    InputSpec("tau_rl", "N.m", "drive torque, rear-left wheel"),
    InputSpec("tau_rr", "N.m", "drive torque, rear-right wheel"),
    InputSpec("tau_brake", "N.m", "brake torque per wheel (>= 0; never reverses motion)"),
    InputSpec("delta_cmd", "rad", "commanded steering angle"),
)
"""Inputs, in vector order (plant interface contract v1)."""

OUTPUTS: tuple[OutputSpec, ...] = (
    OutputSpec("x", "m", "position of the body centre, world x"),
    OutputSpec("y", "m", "position of the body centre, world y"),
    OutputSpec("psi", "rad", "body yaw (orients the 0.8 x 0.8 m footprint)"),
    OutputSpec("v", "m/s", "speed along the direction of travel"),
    OutputSpec("course", "rad", "direction of the velocity in the world frame"),
    OutputSpec("delta", "rad", "actual steering angle (rate limited)"),
)
"""Outputs, in vector order (plant interface contract v1)."""


def _equations(x: ca.MX, u: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX]:
    """Right-hand side and outputs, symbolic; ``p`` in field order."""
    par = {f.name: p[i] for i, f in enumerate(fields(ReferencePlantParams))}
    _, _, v, delta = (x[i] for i in range(4))
    tau_fl, tau_fr, tau_rl, tau_rr, tau_brake, delta_cmd = (u[i] for i in range(6))
    m, r_w, g = par["m"], par["r_w"], par["g"]
    m_eff = m + 4 * par["J_w"] / r_w**2
    sign_v = ca.tanh(v / par["v_eps"])
    drive = (tau_fl + tau_fr + tau_rl + tau_rr) / r_w
    brake = 4 * ca.fmax(tau_brake, 0) / r_w * sign_v
    rolling = par["c_rr"] * m * g * sign_v
    viscous = par["b_v"] * v
    psi = par["psi0"]
    course = psi + delta
    w_max = par["w_max"]
    xdot = ca.vertcat(
        v * ca.cos(course),
        v * ca.sin(course),
        (drive - brake - rolling - viscous) / m_eff,
        w_max * ca.tanh((delta_cmd - delta) / (w_max * par["tau_steer"])),
    )
    y = ca.vertcat(x[0], x[1], psi, v, course, delta)
    return xdot, y


def build_reference_plant(params: ReferencePlantParams | None = None) -> PlantDefinition:
    """The reference plant as a :class:`~plant_models.definition.PlantDefinition`.

    Parameters
    ----------
    params : ReferencePlantParams, optional
        Default parameter values (the FMU's parameter start values).

    Returns
    -------
    PlantDefinition
        ``ode(x, u, p)`` and ``out(x, u, p)`` as CasADi functions with
        ``x = (x, y, v, delta)``, ``u = (tau_fl, tau_fr, tau_rl, tau_rr,
        tau_brake, delta_cmd)`` and ``p`` in the field order of
        :class:`ReferencePlantParams`.
    """
    params = ReferencePlantParams() if params is None else params
    if not isinstance(params, ReferencePlantParams):
        raise TypeError(f"params must be ReferencePlantParams, got {type(params).__name__}")
    return symbolic_plant(
        "reference",
        (
            "Four-wheel-steered robot (paper reference plant): all wheels steer to one "
            "rate-limited angle, the body does not yaw, longitudinal dynamics with "
            "drive, brake, rolling resistance and viscous loss."
        ),
        params,
        _equations,
        STATES,
        INPUTS,
        OUTPUTS,
        fixed=_START_FIELDS,
    )


def make_integrator(
    h: float,
    params: ReferencePlantParams | Mapping[str, float] | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> StepIntegrator:
    """Direct CasADi (CVODES) integration of the reference plant over one step.

    Parameters
    ----------
    h : float
        Step length, s; inputs are held constant over the step.
    params : ReferencePlantParams or mapping, optional
        Parameter values (a mapping overrides the defaults by name).
    rtol, atol : float
        CVODES relative and absolute tolerances.

    Returns
    -------
    StepIntegrator
        ``step(state, inputs) -> next_state`` with ``state = (x, y, v, delta)``
        and ``inputs = (tau_fl, tau_fr, tau_rl, tau_rr, tau_brake, delta_cmd)``.
    """
    if isinstance(params, ReferencePlantParams):
        plant = build_reference_plant(params)
        overrides: Mapping[str, float] | None = None
    else:
        plant = build_reference_plant()
        overrides = params
    return _make_integrator(plant, h, overrides, rtol=rtol, atol=atol)


def terminal_speed(total_torque: float, params: ReferencePlantParams | None = None) -> float:
    """Steady speed under a constant total drive torque and no brake.

    Parameters
    ----------
    total_torque : float
        Sum of the four wheel torques, N.m; must exceed the rolling resistance
        ``c_rr m g r_w``.
    params : ReferencePlantParams, optional

    Returns
    -------
    float
        ``(T / r_w - c_rr m g) / b_v``, m/s, valid when ``v >> v_eps``.
    """
    params = ReferencePlantParams() if params is None else params
    if params.b_v <= 0:
        raise ValueError(f"terminal_speed needs b_v > 0, got {params.b_v!r}")
    return (total_torque / params.r_w - params.c_rr * params.m * params.g) / params.b_v
