"""A dynamic alternative plant: four steered wheels with per-wheel slip and tyre forces.

The paper's robot (all four wheels steer to one angle ``delta``) as a rigid
body in the plane with three degrees of freedom (body velocities ``vx`` forward,
``vy`` left, yaw rate ``r``) on four tyres.  Each wheel has its own spin
``omega_i``; the tyre force follows from the wheel's own longitudinal slip and
slip angle, so the robot skids, drifts in turns and spins its wheels under a
torque step, unlike the kinematic reference plant.  By symmetry (centre of
mass at the centre, equal loads, equal torques) it does not yaw unless pushed
to, so its course follows the steering with a slip lag.

Wheel ``i`` sits at ``(x_i, y_i) = (+-a, +-b)`` in the body frame (front/rear,
left/right).  With its velocity ``(u_i, w_i)`` in the wheel frame (along and
across the wheel, steered by ``delta``)::

    den_i    = sqrt(u_i**2 + v_slip**2)                 low-speed regularisation
    kappa_i  = (omega_i r_w - u_i) / den_i              longitudinal slip
    alpha_i  = -w_i / den_i                             lateral slip (tan of slip angle)
    s_i      = (kappa_i / kappa_s, alpha_i / alpha_s),  |s_i| its norm
    F_i      = mu F_z tanh(|s_i|) s_i / |s_i|           tyre force, friction-limited
    J_w domega_i/dt = tau_i - r_w F_x,i
                      - (max(tau_brake, 0) + c_rr F_z r_w) tanh(omega_i r_w / v_eps)
                      - (b_v / 4) r_w**2 omega_i
    m (dvx/dt - r vy) = sum F_bx,i,   m (dvy/dt + r vx) = sum F_by,i
    I_z dr/dt = sum (x_i F_by,i - y_i F_bx,i)
    dpsi/dt = r,  d(x, y)/dt = R(psi) (vx, vy)
    d(delta)/dt = w_max tanh((delta_cmd - delta) / (w_max tau_steer))

``F_z = m g / 4`` (static load, no load transfer).  At zero slip the
longitudinal dynamics are the reference plant's (same ``m``, ``J_w``, ``c_rr``,
``b_v``; the loss terms act on the wheels).

Outputs of the contract: ``psi``; the course is the direction of the body
centre's velocity, blended with the wheel direction at rest,
``beta = atan2(vy + v_c sin(delta), vx + v_c cos(delta))``, ``course = psi + beta``
(``= psi + delta`` at rest, as on the reference plant); ``v = vx cos(beta) + vy
sin(beta)`` is the speed along it.  ``v`` is not a state: the plant adapter
takes the speed sensitivity from the FMU's directional derivatives of the
whole linearisation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

import casadi as ca

from plant_models.definition import PlantDefinition, StateSpec, symbolic_plant
from plant_models.integrate import StepIntegrator
from plant_models.integrate import make_integrator as _make_integrator
from plant_models.reference import INPUTS, OUTPUTS

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "STATES",
    "TyrePlantParams",
    "WHEELS",
    "build_tyre_plant",
    "make_integrator",
]

#: Wheel suffixes in contract order: front-left, front-right, rear-left, rear-right.
WHEELS: tuple[str, ...] = ("fl", "fr", "rl", "rr")


def _p(value: float, unit: str, description: str) -> float:
    return field(default=value, metadata={"unit": unit, "description": description})


_START_FIELDS = frozenset(
    {"x0", "y0", "psi0", "vx0", "vy0", "r0", "delta0"} | {f"omega_{w}0" for w in WHEELS}
)
_POSITIVE = frozenset(
    {
        "m",
        "r_w",
        "J_w",
        "g",
        "w_max",
        "tau_steer",
        "v_eps",
        "a",
        "b",
        "I_z",
        "mu",
        "kappa_s",
        "alpha_s",
        "v_slip",
        "v_c",
    }
)
_NON_NEGATIVE = frozenset({"c_rr", "b_v"})


@dataclass(frozen=True)
class TyrePlantParams:
    """Physical constants and start values of the dynamic robot (SI units).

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
        Viscous drive-line loss of the four wheels together, N.s/m.
    w_max : float
        Steering rate limit, rad/s.
    tau_steer : float
        Time constant of the steering servo near the command, s.
    v_eps : float
        Wheel-speed scale of the smoothed sign of brake and rolling resistance, m/s.
    a : float
        Distance of the axles from the body centre (half wheelbase), m.
    b : float
        Distance of the wheels from the centre line (half track), m.
    I_z : float
        Yaw moment of inertia about the body centre, kg.m2 (a uniform
        0.8 x 0.8 m slab of 38 kg: 4.05).
    mu : float
        Tyre-road friction coefficient, dimensionless.
    kappa_s : float
        Longitudinal slip scale: the force is ``mu F_z tanh(kappa / kappa_s)``
        in pure longitudinal slip, dimensionless.
    alpha_s : float
        Lateral slip scale (tangent of the slip angle), dimensionless.
    v_slip : float
        Low-speed regularisation of the slip denominators, m/s.
    v_c : float
        Speed below which the course blends into the wheel direction, m/s.
    x0, y0 : float
        Start position of the body centre, m.
    psi0 : float
        Start yaw, rad.
    vx0, vy0 : float
        Start body velocity (forward, left), m/s.
    r0 : float
        Start yaw rate, rad/s.
    omega_fl0, omega_fr0, omega_rl0, omega_rr0 : float
        Start wheel spins, rad/s.
    delta0 : float
        Start steering angle, rad (the start course at rest is ``psi0 + delta0``).
    """

    m: float = _p(38.0, "kg", "mass of the robot")
    r_w: float = _p(0.1, "m", "wheel radius")
    J_w: float = _p(0.005, "kg.m2", "rotational inertia of one wheel about its axle")
    c_rr: float = _p(0.015, "", "rolling-resistance coefficient")
    g: float = _p(9.81, "m/s2", "gravitational acceleration")
    b_v: float = _p(4.0, "N.s/m", "viscous drive-line loss, four wheels together")
    w_max: float = _p(math.pi / 2, "rad/s", "steering rate limit")
    tau_steer: float = _p(0.02, "s", "steering servo time constant near the command")
    v_eps: float = _p(0.05, "m/s", "wheel-speed scale of the smoothed sign")
    a: float = _p(0.3, "m", "distance of the axles from the body centre")
    b: float = _p(0.3, "m", "distance of the wheels from the centre line")
    I_z: float = _p(38.0 * (0.8**2 + 0.8**2) / 12.0, "kg.m2", "yaw moment of inertia")
    mu: float = _p(0.9, "", "tyre-road friction coefficient")
    kappa_s: float = _p(0.1, "", "longitudinal slip scale")
    alpha_s: float = _p(0.1, "", "lateral slip scale (tan of the slip angle)")
    v_slip: float = _p(0.3, "m/s", "low-speed regularisation of the slip denominators")
    v_c: float = _p(0.05, "m/s", "speed below which the course blends into the wheel direction")
    x0: float = _p(5.0, "m", "start value of x")
    y0: float = _p(1.0, "m", "start value of y")
    psi0: float = _p(0.0, "rad", "start value of psi")
    vx0: float = _p(0.0, "m/s", "start value of vx")
    vy0: float = _p(0.0, "m/s", "start value of vy")
    r0: float = _p(0.0, "rad/s", "start value of r")
    omega_fl0: float = _p(0.0, "rad/s", "start value of omega_fl")
    omega_fr0: float = _p(0.0, "rad/s", "start value of omega_fr")
    omega_rl0: float = _p(0.0, "rad/s", "start value of omega_rl")
    omega_rr0: float = _p(0.0, "rad/s", "start value of omega_rr")
    delta0: float = _p(math.pi / 2, "rad", "start value of delta")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"TyrePlantParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"TyrePlantParams.{f.name} must be finite, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ValueError(f"TyrePlantParams.{f.name} must be > 0, got {value!r}")
            if f.name in _NON_NEGATIVE and value < 0:
                raise ValueError(f"TyrePlantParams.{f.name} must be >= 0, got {value!r}")

    @property
    def normal_load(self) -> float:
        """Static load on one wheel ``m g / 4``, N."""
        return self.m * self.g / 4.0

    def as_dict(self) -> dict[str, float]:
        """Parameter values by name, SI units."""
        return {k: float(v) for k, v in asdict(self).items()}


STATES: tuple[StateSpec, ...] = (
    StateSpec("x", "m", "position of the body centre, world x", "x0"),
    StateSpec("y", "m", "position of the body centre, world y", "y0"),
    StateSpec("psi", "rad", "body yaw (orients the 0.8 x 0.8 m footprint)", "psi0"),
    StateSpec("vx", "m/s", "body-frame velocity, forward", "vx0", output=False),
    StateSpec("vy", "m/s", "body-frame velocity, to the left", "vy0", output=False),
    StateSpec("r", "rad/s", "yaw rate", "r0", output=False),
    *(
        StateSpec(f"omega_{w}", "rad/s", f"spin of the {w} wheel", f"omega_{w}0", output=False)
        for w in WHEELS
    ),
    StateSpec("delta", "rad", "actual steering angle of all four wheels", "delta0"),
)
"""States, in vector order; ``x, y, psi, delta`` are outputs too."""


def _equations(x: ca.MX, u: ca.MX, p: ca.MX) -> tuple[ca.MX, ca.MX]:
    """Right-hand side and outputs, symbolic; ``p`` in field order."""
    par = {f.name: p[i] for i, f in enumerate(fields(TyrePlantParams))}
    psi, vx, vy, r = x[2], x[3], x[4], x[5]
    omega = [x[6 + i] for i in range(4)]
    delta = x[10]
    tau = [u[i] for i in range(4)]
    tau_brake, delta_cmd = u[4], u[5]
    m, r_w, g = par["m"], par["r_w"], par["g"]
    fz = m * g / 4
    a, b = par["a"], par["b"]
    positions = ((a, b), (a, -b), (-a, b), (-a, -b))
    cd, sd = ca.cos(delta), ca.sin(delta)
    # Body-frame force sums (N) and yaw moment (N m), accumulated over the four wheels.
    fbx_total: ca.MX | int = 0
    fby_total: ca.MX | int = 0
    mz: ca.MX | int = 0
    omega_dot = []
    for i, (xi, yi) in enumerate(positions):
        vwx = vx - r * yi
        vwy = vy + r * xi
        u_w = vwx * cd + vwy * sd
        w_w = -vwx * sd + vwy * cd
        den = ca.sqrt(u_w**2 + par["v_slip"] ** 2)
        sx = (omega[i] * r_w - u_w) / den / par["kappa_s"]
        sy = -w_w / den / par["alpha_s"]
        sn = ca.sqrt(sx**2 + sy**2 + 1e-12)
        f = par["mu"] * fz * ca.tanh(sn) / sn
        fx, fy = f * sx, f * sy
        fbx = fx * cd - fy * sd
        fby = fx * sd + fy * cd
        fbx_total += fbx
        fby_total += fby
        mz += xi * fby - yi * fbx
        sign_w = ca.tanh(omega[i] * r_w / par["v_eps"])
        resist = (ca.fmax(tau_brake, 0) + par["c_rr"] * fz * r_w) * sign_w
        viscous = par["b_v"] / 4 * r_w**2 * omega[i]
        omega_dot.append((tau[i] - r_w * fx - resist - viscous) / par["J_w"])
    w_max = par["w_max"]
    xdot = ca.vertcat(
        vx * ca.cos(psi) - vy * ca.sin(psi),
        vx * ca.sin(psi) + vy * ca.cos(psi),
        r,
        fbx_total / m + r * vy,
        fby_total / m - r * vx,
        mz / par["I_z"],
        *omega_dot,
        w_max * ca.tanh((delta_cmd - delta) / (w_max * par["tau_steer"])),
    )
    beta = ca.atan2(vy + par["v_c"] * sd, vx + par["v_c"] * cd)
    v = vx * ca.cos(beta) + vy * ca.sin(beta)
    y = ca.vertcat(x[0], x[1], psi, v, psi + beta, delta)
    return xdot, y


def build_tyre_plant(params: TyrePlantParams | None = None) -> PlantDefinition:
    """The dynamic tyre plant as a :class:`~plant_models.definition.PlantDefinition`.

    Parameters
    ----------
    params : TyrePlantParams, optional
        Default parameter values (the FMU's parameter start values).

    Returns
    -------
    PlantDefinition
        ``x = (x, y, psi, vx, vy, r, omega_fl, omega_fr, omega_rl, omega_rr,
        delta)``; ``u`` and ``y`` as in the contract; ``p`` in the field order
        of :class:`TyrePlantParams`.
    """
    params = TyrePlantParams() if params is None else params
    if not isinstance(params, TyrePlantParams):
        raise TypeError(f"params must be TyrePlantParams, got {type(params).__name__}")
    return symbolic_plant(
        "tyre",
        (
            "Four-wheel-steered robot as a rigid body on four tyres: per-wheel spin, "
            "longitudinal and lateral slip, friction-limited combined tyre forces, yaw "
            "dynamics; all wheels steer to one rate-limited angle."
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
    params: TyrePlantParams | Mapping[str, float] | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> StepIntegrator:
    """Direct CasADi (CVODES) integration of the tyre plant over one step.

    Parameters
    ----------
    h : float
        Step length, s; inputs are held constant over the step.
    params : TyrePlantParams or mapping, optional
        Parameter values (a mapping overrides the defaults by name).
    rtol, atol : float
        CVODES tolerances.

    Returns
    -------
    StepIntegrator
        ``step(state, inputs) -> next_state`` with the 11 states of :data:`STATES`.
    """
    if isinstance(params, TyrePlantParams):
        return _make_integrator(build_tyre_plant(params), h, None, rtol=rtol, atol=atol)
    return _make_integrator(build_tyre_plant(), h, params, rtol=rtol, atol=atol)
