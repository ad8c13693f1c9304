"""A car-like alternative plant: kinematic bicycle with front steering, body yaws.

The two front wheels steer to one angle ``delta`` (limited to ``delta_max``),
the rear wheels do not steer, and nothing slips.  The rear axle lies ``l_r``
behind the body centre (wheelbase ``L``), so the velocity of the body centre
makes the side-slip angle ``beta`` with the body axis, and the body yaws: the
0.8 x 0.8 m footprint rotates with ``psi``.  At rest the robot cannot turn its
body; steering alone swings its course by ``beta`` (at most
``atan(l_r tan(delta_max) / L)``).

Default geometry: a car's -- the body centre lies halfway between the axles
(``L = 0.6`` m, ``l_r = L / 2 = 0.3`` m), both axles inside the 0.8 x 0.8 m
footprint.  The course of the body centre then follows only part of the
steering angle, ``beta = atan(tan(delta) / 2)`` (19.3 degrees at
``delta_max``), and the body centre turns on a circle of radius
``L / (cos(beta) tan(delta)) = l_r / sin(beta)`` (0.91 m at ``delta_max``);
at rest steering swings the course by ``beta`` only, the rest of any turn is
yaw, which needs motion.  The
controllers know this from the plant's kinematic class (``front_steer``,
``fmu/README.md``).  ``l_r = L`` puts the steered axle under the body centre:
then ``beta = delta`` and the course is ``psi + delta``, like a robot that
steers all its wheels.

States ``(x, y, psi, v, delta)``; inputs and outputs are those of the plant
interface contract v1 (``fmu/CONTRACT.md``).  Dynamics::

    beta          = atan(l_r tan(delta) / L)
    dx/dt         = v cos(psi + beta),   dy/dt = v sin(psi + beta)
    dpsi/dt       = v cos(beta) tan(delta) / L
    m_eff dv/dt   = (tau_fl + tau_fr + tau_rl + tau_rr) / r_w
                    - 4 max(tau_brake, 0) / r_w * tanh(v / v_eps)
                    - c_rr m g tanh(v / v_eps) - b_v v
    d(delta)/dt   = w_max tanh((sat(delta_cmd) - delta) / (w_max tau_steer))
    sat(u)        = min(max(u, -delta_max), delta_max)
    course        = psi + beta

The longitudinal dynamics and the steering servo are the reference plant's
(:mod:`plant_models.reference`), with the same default constants, so the two
plants differ only in how steering turns the robot.

Start values: ``course0`` is the start value of the yaw ``psi``.  With the
default ``delta0 = 0`` (straight wheels) the body, the velocity and the course
all point along it, so ``course0`` is the start course asked for by the
master's start-value convention (``fmu/README.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

import casadi as ca

from plant_models.definition import (
    PlantDefinition,
    StateSpec,
    symbolic_plant,
)
from plant_models.integrate import StepIntegrator
from plant_models.integrate import make_integrator as _make_integrator
from plant_models.reference import INPUTS, OUTPUTS

__all__ = [
    "BicyclePlantParams",
    "INPUTS",
    "OUTPUTS",
    "STATES",
    "build_bicycle_plant",
    "make_integrator",
    "max_side_slip",
]


def _p(value: float, unit: str, description: str) -> float:
    return field(default=value, metadata={"unit": unit, "description": description})


_START_FIELDS = frozenset({"x0", "y0", "course0", "v0", "delta0"})
_POSITIVE = frozenset({"m", "r_w", "g", "w_max", "tau_steer", "v_eps", "L", "l_r", "delta_max"})
_NON_NEGATIVE = frozenset({"J_w", "c_rr", "b_v"})


@dataclass(frozen=True)
class BicyclePlantParams:
    """Physical constants and start values of the front-steered robot (SI units).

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
        Viscous drive-line loss, N.s/m.
    w_max : float
        Steering rate limit, rad/s (paper Table 1: pi/2 rad/s).
    tau_steer : float
        Time constant of the steering servo near the command, s.
    v_eps : float
        Speed scale of the smoothed sign ``tanh(v / v_eps)``, m/s.
    L : float
        Wheelbase (front to rear axle), m.
    l_r : float
        Distance from the body centre back to the rear axle, m (``0 < l_r <= L``).
    delta_max : float
        Front steering angle limit, rad (``< pi/2``).
    x0, y0 : float
        Start position of the body centre, m.
    course0 : float
        Start yaw of the body, rad; the start course when ``delta0 = 0``.
    v0 : float
        Start speed, m/s.
    delta0 : float
        Start steering angle, rad.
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
    L: float = _p(0.6, "m", "wheelbase")
    l_r: float = _p(0.3, "m", "distance from the body centre back to the rear axle")
    delta_max: float = _p(math.radians(35.0), "rad", "front steering angle limit")
    x0: float = _p(5.0, "m", "start value of x")
    y0: float = _p(1.0, "m", "start value of y")
    course0: float = _p(math.pi / 2, "rad", "start value of psi (the start course if delta0 = 0)")
    v0: float = _p(0.0, "m/s", "start value of v")
    delta0: float = _p(0.0, "rad", "start value of delta")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"BicyclePlantParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"BicyclePlantParams.{f.name} must be finite, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ValueError(f"BicyclePlantParams.{f.name} must be > 0, got {value!r}")
            if f.name in _NON_NEGATIVE and value < 0:
                raise ValueError(f"BicyclePlantParams.{f.name} must be >= 0, got {value!r}")
        if self.l_r > self.L:
            raise ValueError(f"BicyclePlantParams.l_r must be <= L = {self.L!r}, got {self.l_r!r}")
        if self.delta_max >= math.pi / 2:
            raise ValueError(f"BicyclePlantParams.delta_max must be < pi/2, got {self.delta_max!r}")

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
    StateSpec("psi", "rad", "body yaw (orients the 0.8 x 0.8 m footprint)", "course0"),
    StateSpec("v", "m/s", "speed of the body centre along its direction of travel", "v0"),
    StateSpec("delta", "rad", "actual front steering angle (rate limited)", "delta0"),
)
"""States, in vector order; all are outputs too."""


def max_side_slip(params: BicyclePlantParams | None = None) -> float:
    """Largest side-slip angle ``atan(l_r tan(delta_max) / L)``, rad.

    This is how far the course can swing by steering alone, at rest.
    """
    p = BicyclePlantParams() if params is None else params
    return math.atan(p.l_r * math.tan(p.delta_max) / p.L)


def _equations(x: ca.MX, u: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX]:
    """Right-hand side and outputs, symbolic; ``p`` in field order."""
    par = {f.name: p[i] for i, f in enumerate(fields(BicyclePlantParams))}
    _, _, psi, v, delta = (x[i] for i in range(5))
    tau_fl, tau_fr, tau_rl, tau_rr, tau_brake, delta_cmd = (u[i] for i in range(6))
    m, r_w, g = par["m"], par["r_w"], par["g"]
    m_eff = m + 4 * par["J_w"] / r_w**2
    sign_v = ca.tanh(v / par["v_eps"])
    drive = (tau_fl + tau_fr + tau_rl + tau_rr) / r_w
    brake = 4 * ca.fmax(tau_brake, 0) / r_w * sign_v
    rolling = par["c_rr"] * m * g * sign_v
    viscous = par["b_v"] * v
    beta = ca.atan(par["l_r"] * ca.tan(delta) / par["L"])
    course = psi + beta
    w_max = par["w_max"]
    target = ca.fmin(ca.fmax(delta_cmd, -par["delta_max"]), par["delta_max"])
    xdot = ca.vertcat(
        v * ca.cos(course),
        v * ca.sin(course),
        v * ca.cos(beta) * ca.tan(delta) / par["L"],
        (drive - brake - rolling - viscous) / m_eff,
        w_max * ca.tanh((target - delta) / (w_max * par["tau_steer"])),
    )
    y = ca.vertcat(x[0], x[1], psi, v, course, delta)
    return xdot, y


def build_bicycle_plant(params: BicyclePlantParams | None = None) -> PlantDefinition:
    """The front-steered bicycle plant as a :class:`~plant_models.definition.PlantDefinition`.

    Parameters
    ----------
    params : BicyclePlantParams, optional
        Default parameter values (the FMU's parameter start values).

    Returns
    -------
    PlantDefinition
        ``x = (x, y, psi, v, delta)``, ``u`` and ``y`` as in the contract,
        ``p`` in the field order of :class:`BicyclePlantParams`.
    """
    params = BicyclePlantParams() if params is None else params
    if not isinstance(params, BicyclePlantParams):
        raise TypeError(f"params must be BicyclePlantParams, got {type(params).__name__}")
    return symbolic_plant(
        "bicycle",
        (
            "Car-like robot (kinematic bicycle): front wheels steer to one rate-limited, "
            "angle-limited angle, the body yaws, no slip; longitudinal dynamics of the "
            "reference plant."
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
    params: BicyclePlantParams | Mapping[str, float] | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> StepIntegrator:
    """Direct CasADi (CVODES) integration of the bicycle plant over one step.

    Parameters
    ----------
    h : float
        Step length, s; inputs are held constant over the step.
    params : BicyclePlantParams or mapping, optional
        Parameter values (a mapping overrides the defaults by name).
    rtol, atol : float
        CVODES tolerances.

    Returns
    -------
    StepIntegrator
        ``step(state, inputs) -> next_state`` with ``state = (x, y, psi, v, delta)``.
    """
    if isinstance(params, BicyclePlantParams):
        return _make_integrator(build_bicycle_plant(params), h, None, rtol=rtol, atol=atol)
    return _make_integrator(build_bicycle_plant(), h, params, rtol=rtol, atol=atol)
