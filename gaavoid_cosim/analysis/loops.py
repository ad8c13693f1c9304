r"""Linear analysis of the speed loop: linearisation, loop models, margins, envelopes.

The speed loop is the self-tuning PID of :mod:`gaavoid_cosim.controllers.speed`
around the plant's longitudinal dynamics.  This module turns it into models a
control engineer can check, and checks them against the co-simulation.

Plant
-----
The speed obeys ``dv/dt = f(v, u, ...)`` with ``u`` the total drive torque of the
four wheels (N.m, split equally).  Around an equilibrium ``(v0, u0)``,
``f(v0, u0) = 0``::

    d(dv)/dt = a dv + b du,   a = df/dv (1/s),   b = df/du ((m/s^2)/(N.m))

:func:`linearise_casadi` takes ``a`` and ``b`` from the Jacobian of the CasADi
model, :func:`linearise_fmu` from the FMU's directional derivatives (the same
calls :meth:`gaavoid_cosim.fmi.plant.Plant.speed_sensitivity` makes).  The
zero-order-hold (ZOH) discretisation over one frame ``h`` is exact for this
first-order system::

    v_{k+1} = a_d v_k + b_d u_k,   a_d = e^{a h},   b_d = b (e^{a h} - 1) / a

Timing of the co-simulation, and the one frame of delay
-------------------------------------------------------
Row ``k`` of a run log holds the plant outputs at ``t_k``; the controller
computes ``u_k`` from ``v_k`` in the same frame and the plant holds ``u_k`` over
``[t_k, t_k + h)``.  So ``u_k`` first shows in ``v_{k+1}``: the loop has exactly
the one frame of delay that the ZOH plant ``P(z) = b_d / (z - a_d)`` already
contains (it is strictly proper: a ``z^-1`` between input and output).  There
is **no additional** computation delay: ``L(z) = C(z) P(z)``.  A model with an
extra ``z^-1`` (``extra_delay=1``) describes a loop that applies ``u_k`` one
frame later; :func:`cosim_speed_step` (a co-simulation: it lives in
:mod:`gaavoid_cosim.experiments.speed_step` and is importable from here) and
``tests/analysis/test_loops.py`` show that the co-simulated step matches
``extra_delay=0`` to about 1e-5 and misses ``extra_delay=1`` by more than half
the step.

Controller
----------
:func:`pid_transfer_function` is the PID exactly as implemented: backward
rectangle integral, backward-Euler filtered derivative with ``T_f``, the
coefficients of :func:`~gaavoid_cosim.controllers.speed.pid_discrete_coefficients`,
limits off.  The continuous model uses ``C(s) = K_p + K_i / s + K_d s / (T_f s + 1)``
without any delay; it flatters the loop (no frame delay at all) and is kept as
the comparison a textbook analysis would make.

Margins
-------
:func:`loop_margins` computes every frequency-domain number on its own (dense
frequency grid, crossings refined with Brent's method, the Nyquist point
``z = -1`` treated explicitly) and :func:`gain_stability_limits` finds the loop
gains at which the closed loop becomes unstable by scanning the roots of
``den_L + k num_L``.  :func:`python_control_margins` collects what python-control
says, for the cross-check: with the integrator of the PID, its discrete
``stability_margins`` reports a phase crossover at ``omega = 0`` with a gain margin
near 0, and its ``bandwidth`` evaluates a discrete system at ``z = j omega`` instead
of ``z = e^{j omega h}``; neither is used for a number this module reports.

Frozen-gain envelope
--------------------
:func:`frozen_gain_envelope` freezes the adapted gains of each logged frame and
analyses that LTI loop (spectral radius, Ms, Mt, margins), with the plant
linearised at the frame's speed clipped to an operating band.  A frozen-gain
envelope is a necessary view, not a proof: a loop whose gains move can be
unstable even if every frozen loop is stable (and the converse), so the
envelope is reported beside the nonlinear, time-varying simulation
(:func:`speed_loop_nlsys`) and the co-simulation itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import control as ct
import numpy as np
from scipy.optimize import brentq

from gaavoid_cosim.controllers.adaptation import (
    ProjectedGradientConfig,
    paper_eq10_step,
    projected_gradient_step,
)
from gaavoid_cosim.controllers.speed import N_WHEELS, SpeedConfig, pid_discrete_coefficients
from gaavoid_cosim.controllers.steering import SteeringConfig
from gaavoid_cosim.experiments.speed_step import CosimStep, SpeedStepController, cosim_speed_step
from plant_models.reference import ReferencePlantParams, build_reference_plant

if TYPE_CHECKING:
    from gaavoid_cosim.core.runlog import RunLog
    from gaavoid_cosim.fmi.plant import Plant

__all__ = [
    "NLSYS_INPUTS",
    "NLSYS_LAWS",
    "NLSYS_OUTPUTS",
    "NLSYS_STATES",
    "CosimStep",
    "GainEnvelope",
    "LoopMargins",
    "NlsysRun",
    "PythonControlMargins",
    "SpeedLinearisation",
    "SpeedLoop",
    "SpeedStepController",
    "StepMetrics",
    "cosim_speed_step",
    "frozen_gain_envelope",
    "gain_stability_limits",
    "linearise_casadi",
    "adaptation_of",
    "linearise_fmu",
    "loop_margins",
    "nyquist_point_gain_margin",
    "pid_transfer_function",
    "python_control_margins",
    "replay_log",
    "simulate_speed_loop",
    "speed_loop",
    "speed_loop_initial_state",
    "speed_loop_nlsys",
    "step_metrics",
    "step_response",
    "limits_off",
    "with_gains",
]

_WHEELS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")
_STATE_V = 2  # index of v in the reference plant's state (x, y, v, delta)


# =============================================================================== linearisation


@dataclass(frozen=True)
class SpeedLinearisation:
    """The speed dynamics linearised around one operating speed.

    Parameters
    ----------
    v0 : float
        Operating speed, m/s.
    u0 : float
        Total drive torque holding ``v0`` (equilibrium, no brake), N.m.
    a : float
        ``df/dv``, 1/s (negative: the losses slow the robot down).
    b : float
        ``df/du`` with ``u`` the total drive torque, (m/s^2)/(N.m).
    source : str
        ``"casadi"`` or ``"fmu"``.
    """

    v0: float
    u0: float
    a: float
    b: float
    source: str

    def __post_init__(self) -> None:
        for f in ("v0", "u0", "a", "b"):
            value = getattr(self, f)
            if not math.isfinite(value):
                raise ValueError(f"SpeedLinearisation.{f} must be finite, got {value!r}")
        if self.b <= 0:
            raise ValueError(f"SpeedLinearisation.b must be > 0, got {self.b!r}")

    def zoh(self, h: float) -> tuple[float, float]:
        """ZOH discretisation over one frame.

        Parameters
        ----------
        h : float
            Frame period, s.

        Returns
        -------
        a_d : float
            ``e^{a h}`` (dimensionless).
        b_d : float
            ``b (e^{a h} - 1) / a``, m/s per N.m (``b h`` when ``a = 0``).
        """
        _positive("h", h)
        ad = math.exp(self.a * h)
        bd = self.b * h if abs(self.a * h) < 1e-12 else self.b * math.expm1(self.a * h) / self.a
        return ad, bd

    def continuous_plant(self) -> ct.TransferFunction:
        """``P(s) = b / (s - a)``, (m/s) per N.m."""
        return ct.tf([self.b], [1.0, -self.a], name="P")

    def discrete_plant(self, h: float) -> ct.TransferFunction:
        """ZOH plant ``P(z) = b_d / (z - a_d)`` at sample time ``h`` (s)."""
        ad, bd = self.zoh(h)
        return ct.tf([bd], [1.0, -ad], h, name="P")


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


class _SpeedJacobian:
    """CasADi ``f``, ``df/dv``, ``df/du`` of the reference plant's speed equation."""

    def __init__(self, params: ReferencePlantParams | None) -> None:
        self.params = params if params is not None else ReferencePlantParams()
        plant = build_reference_plant(self.params)
        self.p = ca.DM(plant.parameter_vector())
        x = ca.MX.sym("x", len(plant.states))
        u = ca.MX.sym("u", len(plant.inputs))
        vdot = plant.ode(x, u, self.p)[_STATE_V]
        seed_u = ca.DM([1.0 / N_WHEELS] * N_WHEELS + [0.0, 0.0])
        dfdx = ca.jacobian(vdot, x)
        dfdu = ca.jacobian(vdot, u)
        self.function = ca.Function(
            "speed_jacobian",
            [x, u],
            [vdot, dfdx[_STATE_V], ca.mtimes(dfdu, seed_u)],
            ["x", "u"],
            ["f", "a", "b"],
        )
        self.delta0 = self.params.delta0

    def point(self, v: float, drive: float, brake: float) -> tuple[float, float, float]:
        """``(f, a, b)`` at speed ``v`` with per-wheel drive and brake torques (N.m)."""
        x = [0.0, 0.0, float(v), self.delta0]
        u = [float(drive)] * N_WHEELS + [float(brake), self.delta0]
        out = self.function(x, u)
        return float(out[0]), float(out[1]), float(out[2])

    def batch(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(a, b)`` at the equilibria of the speeds ``v`` (m/s), vectorised."""
        v = np.asarray(v, dtype=float).reshape(-1)
        n = v.size
        if n == 0:
            return np.zeros(0), np.zeros(0)
        _, _, b0 = self.point(float(v[0]), 0.0, 0.0)
        mapped = self.function.map(n)
        x = np.vstack([np.zeros(n), np.zeros(n), v, np.full(n, self.delta0)])
        # The speed equation is affine in the drive torque: u0 = -f(v, 0) / b.
        f_zero = np.asarray(
            mapped(x, np.vstack([np.zeros((N_WHEELS + 1, n)), np.full((1, n), self.delta0)]))[0]
        ).reshape(-1)
        u0 = -f_zero / b0
        u = np.vstack(
            [np.tile(u0 / N_WHEELS, (N_WHEELS, 1)), np.zeros((1, n)), np.full((1, n), self.delta0)]
        )
        out = mapped(x, u)
        return np.asarray(out[1]).reshape(-1), np.asarray(out[2]).reshape(-1)


_JACOBIANS: dict[ReferencePlantParams, _SpeedJacobian] = {}


def _jacobian(params: ReferencePlantParams | None) -> _SpeedJacobian:
    key = params if params is not None else ReferencePlantParams()
    jac = _JACOBIANS.get(key)
    if jac is None:
        jac = _JACOBIANS[key] = _SpeedJacobian(key)
    return jac


def linearise_casadi(v0: float, params: ReferencePlantParams | None = None) -> SpeedLinearisation:
    """Linearise the reference plant's speed dynamics with the CasADi Jacobian.

    Parameters
    ----------
    v0 : float
        Operating speed, m/s (> 0).
    params : ReferencePlantParams, optional
        Plant constants; the defaults if omitted.

    Returns
    -------
    SpeedLinearisation
        ``u0`` solves ``f(v0, u0) = 0`` with no brake (the speed equation is
        affine in the drive torque; the residual is checked).
    """
    _positive("v0", v0)
    jac = _jacobian(params)
    f_zero, _, b = jac.point(v0, 0.0, 0.0)
    u0 = -f_zero / b
    f, a, b = jac.point(v0, u0 / N_WHEELS, 0.0)
    if abs(f) > 1e-9 * max(1.0, abs(f_zero)):
        raise RuntimeError(f"linearise_casadi: no equilibrium at v0={v0!r} (residual {f!r})")
    return SpeedLinearisation(v0=float(v0), u0=float(u0), a=a, b=b, source="casadi")


def _require_speed_fmu(plant: Plant) -> str:
    """Check the plant can be linearised here; return the name of ``der(v)``."""
    if not plant.info.directional_derivatives:
        raise ValueError(
            f"{plant.path}: linearise_fmu needs an FMU with directional derivatives (of its "
            f"equations; the {plant.info.kind} interface declares none)"
        )
    missing = [n for n in ("v", "v0", *_WHEELS, "tau_brake") if not plant.has_variable(n)]
    if missing:
        raise ValueError(
            f"{plant.path}: linearise_fmu needs the contract's own variable names in the FMU "
            f"(a mapped plant is not supported); missing {', '.join(missing)}"
        )
    return plant.derivative_name("v")


def linearise_fmu(
    plant: Plant, v0: float, start_values: Mapping[str, float] | None = None
) -> SpeedLinearisation:
    """Linearise a plant FMU's speed dynamics with its directional derivatives.

    The plant is reset with ``v0`` as start speed (FMU parameter ``v0``), the
    equilibrium drive torque is found from the FMU's own derivative of ``v``,
    and ``a = d(der v)/dv``, ``b = d(der v)/du`` (``u`` split equally over the
    wheels) are read with ``getDirectionalDerivative``.

    Parameters
    ----------
    plant : Plant
        A loaded plant adapter (either interface, with directional derivatives
        of its equations, variables named as in the plant contract and a
        start-speed parameter ``v0``: the reference plant).
    v0 : float
        Operating speed, m/s (> 0).
    start_values : mapping, optional
        Further start values by FMU variable name.

    Returns
    -------
    SpeedLinearisation
    """
    _positive("v0", v0)
    der_v = _require_speed_fmu(plant)
    plant.reset({**dict(start_values or {}), "v0": float(v0)})
    seed = [1.0 / N_WHEELS] * N_WHEELS

    def derivatives() -> tuple[float, float, float]:
        f = plant.read([der_v])[0]
        a = plant.directional_derivative([der_v], ["v"], [1.0])[0]
        b = plant.directional_derivative([der_v], list(_WHEELS), seed)[0]
        return f, a, b

    plant.set_inputs({n: 0.0 for n in (*_WHEELS, "tau_brake")})
    f_zero, _, b = derivatives()
    u0 = -f_zero / b
    plant.set_inputs({n: u0 / N_WHEELS for n in _WHEELS})
    f, a, b = derivatives()
    if abs(f) > 1e-9 * max(1.0, abs(f_zero)):
        raise RuntimeError(f"linearise_fmu: no equilibrium at v0={v0!r} (residual {f!r})")
    return SpeedLinearisation(v0=float(v0), u0=float(u0), a=a, b=b, source="fmu")


# ================================================================================ loop models


def _strip(p: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    nz = np.flatnonzero(p != 0.0)
    return p[nz[0] :] if nz.size else np.zeros(1)


#: Roots within this distance of ``z = 1`` (``s = 0``) are taken as exactly there.
_ROOT_SNAP = 1e-9


def _factored(poly: np.ndarray, discrete: bool) -> tuple[float, np.ndarray]:
    """Leading coefficient and roots of ``poly`` (descending powers).

    A root within ``_ROOT_SNAP`` of ``z = 1`` (discrete) or ``s = 0``
    (continuous) is snapped there: the PID's integrator is exactly there by
    construction, and ``np.roots`` returns it only to rounding, which near
    ``omega = 0`` would be relative errors of ``1e-16 / (omega h)``.
    """
    p = _strip(poly)
    roots = np.roots(p) if p.size > 1 else np.zeros(0)
    target = 1.0 if discrete else 0.0
    near = np.abs(roots - target) < _ROOT_SNAP
    roots = np.where(near, target, roots)
    if np.all(np.abs(roots.imag) == 0):
        roots = roots.real
    return float(p[0]), roots


def _cancel_root(num: np.ndarray, den: np.ndarray, root: float) -> tuple[np.ndarray, np.ndarray]:
    """Divide ``(s - root)`` (or ``(z - root)``) out of both polynomials."""
    factor = np.array([1.0, -root])
    qn, rn = np.polydiv(num, factor)
    qd, rd = np.polydiv(den, factor)
    scale = max(np.max(np.abs(num)), 1.0)
    if np.max(np.abs(rn)) > 1e-9 * scale or np.max(np.abs(rd)) > 1e-9 * max(
        np.max(np.abs(den)), 1.0
    ):
        raise ArithmeticError(f"polynomials do not share the root {root}")
    return qn, qd


def _pid_polynomials(cfg: SpeedConfig, continuous: bool) -> tuple[np.ndarray, np.ndarray]:
    """PID numerator and denominator, descending powers of ``s`` or ``z``."""
    if continuous:
        tf = cfg.derivative_time_constant
        if tf <= 0:
            raise ValueError(
                "pid_transfer_function: the continuous PID needs "
                f"derivative_time_constant > 0, got {tf!r}"
            )
        num = np.array([cfg.kp * tf + cfg.kd, cfg.kp + cfg.ki * tf, cfg.ki])
        den = np.array([tf, 1.0, 0.0])
        if cfg.ki == 0.0:
            num, den = _cancel_root(num, den, 0.0)
        return num, den
    num, den = pid_discrete_coefficients(cfg)
    # Ascending powers of z^-1 times z^2: the same arrays, descending powers of z.
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if cfg.ki == 0.0:
        # Without integral action the factor (z - 1) cancels exactly; keep the
        # marginal integrator state out of the input-output model.
        num, den = _cancel_root(num, den, 1.0)
    return num, den


def pid_transfer_function(cfg: SpeedConfig, *, continuous: bool = False) -> ct.TransferFunction:
    """The speed PID as a transfer function ``U/E`` (N.m per m/s).

    Parameters
    ----------
    cfg : SpeedConfig
        Gains, ``sample_time`` and ``derivative_time_constant``; limits and
        adaptation are ignored (limits off, gains frozen).
    continuous : bool
        ``False``: the implemented discrete PID at ``cfg.sample_time``
        (coefficients of :func:`pid_discrete_coefficients`).  ``True``:
        ``K_p + K_i / s + K_d s / (T_f s + 1)``.

    Returns
    -------
    control.TransferFunction
        With ``K_i = 0`` the integrator factor is cancelled.
    """
    num, den = _pid_polynomials(cfg, continuous)
    if continuous:
        return ct.tf(num, den, name="C")
    return ct.tf(num, den, cfg.sample_time, name="C")


@dataclass(frozen=True)
class SpeedLoop:
    """One LTI speed loop: plant, controller, unit negative feedback.

    Parameters
    ----------
    p_num, p_den : numpy.ndarray
        Plant polynomials, descending powers of ``s`` (continuous) or ``z``
        (discrete); ``P`` in (m/s) per N.m.
    c_num, c_den : numpy.ndarray
        Controller polynomials; ``C`` in N.m per (m/s).
    dt : float
        Sample time, s; ``0`` for a continuous loop.
    extra_delay : int
        Frames of delay beyond the ZOH plant's own (0 is the co-simulation).
    label : str
        Name used in plots and tables.
    """

    p_num: np.ndarray
    p_den: np.ndarray
    c_num: np.ndarray
    c_den: np.ndarray
    dt: float
    extra_delay: int = 0
    label: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"SpeedLoop.dt must be >= 0 s, got {self.dt!r}")
        if self.extra_delay < 0 or (self.dt == 0 and self.extra_delay):
            raise ValueError(
                f"SpeedLoop.extra_delay must be >= 0 and only for a discrete loop, "
                f"got {self.extra_delay!r}"
            )
        for f in ("p_num", "p_den", "c_num", "c_den"):
            arr = _strip(getattr(self, f))
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"SpeedLoop.{f} must be finite, got {arr!r}")
            object.__setattr__(self, f, arr)

    # --------------------------------------------------------------- polynomials
    @property
    def discrete(self) -> bool:
        """True for a sampled loop."""
        return self.dt > 0

    @property
    def l_num(self) -> np.ndarray:
        """Numerator of ``L = C P``."""
        return np.polymul(self.c_num, self.p_num)

    @property
    def l_den(self) -> np.ndarray:
        """Denominator of ``L = C P`` (with the extra delay ``z^n``)."""
        den = np.asarray(np.polymul(self.c_den, self.p_den))
        if self.extra_delay:
            den = np.asarray(np.polymul(den, np.r_[1.0, np.zeros(self.extra_delay)]))
        return den

    @property
    def characteristic(self) -> np.ndarray:
        """Closed-loop characteristic polynomial ``den_L + num_L``."""
        return np.polyadd(self.l_den, self.l_num)

    # ------------------------------------------------------- python-control objects
    def _tf(self, num: np.ndarray, den: np.ndarray, name: str) -> ct.TransferFunction:
        if self.discrete:
            return ct.tf(num, den, self.dt, name=name)
        return ct.tf(num, den, name=name)

    @property
    def P(self) -> ct.TransferFunction:  # noqa: N802 - control notation
        """Plant including the extra delay, (m/s)/(N.m)."""
        den = self.p_den
        if self.extra_delay:
            den = np.polymul(den, np.r_[1.0, np.zeros(self.extra_delay)])
        return self._tf(self.p_num, den, "P")

    @property
    def C(self) -> ct.TransferFunction:  # noqa: N802
        """Controller, N.m/(m/s)."""
        return self._tf(self.c_num, self.c_den, "C")

    @property
    def L(self) -> ct.TransferFunction:  # noqa: N802
        """Loop transfer function ``C P`` (dimensionless)."""
        return self._tf(self.l_num, self.l_den, "L")

    @property
    def S(self) -> ct.TransferFunction:  # noqa: N802
        """Sensitivity ``1 / (1 + L)``: reference to error."""
        return self._tf(self.l_den, self.characteristic, "S")

    @property
    def T(self) -> ct.TransferFunction:  # noqa: N802
        """Complementary sensitivity ``L / (1 + L)``: reference to speed."""
        return self._tf(self.l_num, self.characteristic, "T")

    @property
    def PS(self) -> ct.TransferFunction:  # noqa: N802
        """Load-torque disturbance to speed ``P / (1 + L)``, (m/s)/(N.m)."""
        return self._tf(np.polymul(self.p_num, self.c_den), self.characteristic, "PS")

    @property
    def CS(self) -> ct.TransferFunction:  # noqa: N802
        """Reference (or noise) to torque ``C / (1 + L)``, N.m/(m/s)."""
        den = self.p_den
        if self.extra_delay:
            den = np.polymul(den, np.r_[1.0, np.zeros(self.extra_delay)])
        return self._tf(np.polymul(self.c_num, den), self.characteristic, "CS")

    # -------------------------------------------------------------------- poles
    def poles(self) -> np.ndarray:
        """Closed-loop poles (roots of :attr:`characteristic`)."""
        return np.roots(self.characteristic)

    @property
    def spectral_radius(self) -> float:
        """Largest pole magnitude (discrete) or largest real part, 1/s (continuous)."""
        p = self.poles()
        return float(np.max(np.abs(p))) if self.discrete else float(np.max(p.real))

    @property
    def stable(self) -> bool:
        """Every closed-loop pole inside the unit circle (discrete) or the left half plane."""
        return self.spectral_radius < 1.0 if self.discrete else self.spectral_radius < 0.0

    # --------------------------------------------------------------- evaluation
    @property
    def nyquist_frequency(self) -> float:
        """``pi / dt``, rad/s (inf for a continuous loop)."""
        return math.pi / self.dt if self.discrete else math.inf

    def point(self, omega: np.ndarray | float) -> np.ndarray:
        """Complex frequency variable: ``e^{j omega dt}`` or ``j omega``."""
        w = np.asarray(omega, dtype=float)
        return np.exp(1j * w * self.dt) if self.discrete else 1j * w

    @cached_property
    def _factors(self) -> dict[str, tuple[float, np.ndarray]]:
        """Leading coefficient and roots of each polynomial (see :func:`_factored`)."""
        return {
            name: _factored(getattr(self, name), self.discrete)
            for name in ("p_num", "p_den", "c_num", "c_den")
        }

    def _evaluate(self, name: str, omega: np.ndarray | float) -> np.ndarray:
        lead, roots = self._factors[name]
        w = np.asarray(omega, dtype=float)
        out = np.full(w.shape, lead, dtype=complex)
        if self.discrete:
            # z - r = (z - 1) + (1 - r), with z - 1 = expm1(j w h) free of cancellation
            d = np.expm1(1j * w * self.dt)
            for r in roots:
                out = out * (d + (1.0 - r))
        else:
            s = 1j * w
            for r in roots:
                out = out * (s - r)
        return out

    def loop_response(self, omega: np.ndarray | float) -> np.ndarray:
        """``L = C P`` at the frequencies ``omega`` (rad/s), in factored form.

        Each polynomial is evaluated as ``lead * prod (z - r_i)`` with
        ``z - 1 = expm1(j omega h)``: no expanded polynomial is evaluated near
        ``z = 1``, where the integrator pole and the slow plant pole would make
        it lose digits (see :func:`_factored`).
        """
        return self.controller_response(omega) * self.plant_response(omega)

    def plant_response(self, omega: np.ndarray | float) -> np.ndarray:
        """``P`` (with the extra delay) at ``omega`` (rad/s), factored form."""
        p = self._evaluate("p_num", omega) / self._evaluate("p_den", omega)
        if self.extra_delay:
            p = p / self.point(omega) ** self.extra_delay
        return p

    def controller_response(self, omega: np.ndarray | float) -> np.ndarray:
        """``C`` at ``omega`` (rad/s), factored form."""
        return self._evaluate("c_num", omega) / self._evaluate("c_den", omega)

    def low_frequency_real_limit(self) -> float:
        """``lim_{omega -> 0} Re L(e^{j omega h})`` of a discrete loop, exact.

        With one integrator ``L(z) = F(z) / (z - 1)`` and, from
        ``1/(e^{j theta} - 1) = -1/2 - (j/2) cot(theta/2)``, the real part
        tends to ``F'(1) - F(1)/2``.  Without an integrator it is ``Re L(1)``.
        NaN for a continuous loop or more than one pole at ``z = 1``.
        """
        if not self.discrete:
            return math.nan
        num, den = self.l_num, self.l_den
        lead, roots = _factored(den, True)
        at_one = int(np.sum(roots == 1.0))
        if at_one == 0:
            return float(np.real(np.polyval(num, 1.0) / np.polyval(den, 1.0)))
        if at_one > 1:
            return math.nan
        d1, _ = np.polydiv(den, np.array([1.0, -1.0]))
        n1, n1p = np.polyval(num, 1.0), np.polyval(np.polyder(num), 1.0)
        e1, e1p = np.polyval(d1, 1.0), np.polyval(np.polyder(d1), 1.0)
        f, fp = n1 / e1, (n1p * e1 - n1 * e1p) / e1**2
        return float(fp - f / 2.0)

    def frequency_grid(self, n: int = 4000, w_min: float = 1e-3) -> np.ndarray:
        """Log-spaced frequencies, rad/s, ending exactly at Nyquist (discrete) or at 1e4."""
        w_max = self.nyquist_frequency if self.discrete else 1e4
        return np.r_[
            np.logspace(math.log10(w_min), math.log10(w_max), n - 1, endpoint=False), w_max
        ]


def speed_loop(
    cfg: SpeedConfig,
    lin: SpeedLinearisation,
    *,
    continuous: bool = False,
    extra_delay: int = 0,
    label: str = "",
) -> SpeedLoop:
    """Build the speed loop from the PID settings and a linearisation.

    Parameters
    ----------
    cfg : SpeedConfig
        PID gains, sample time (the frame period) and derivative filter.
    lin : SpeedLinearisation
        Plant speed dynamics at the operating speed.
    continuous : bool
        Continuous loop (no delay) instead of the 30 Hz discrete loop.
    extra_delay : int
        Frames of delay beyond the ZOH plant's (0 matches the co-simulation,
        see the module docstring).
    label : str
        Name for plots and tables.

    Returns
    -------
    SpeedLoop
    """
    c_num, c_den = _pid_polynomials(cfg, continuous)
    if continuous:
        p_num, p_den, dt = np.array([lin.b]), np.array([1.0, -lin.a]), 0.0
    else:
        ad, bd = lin.zoh(cfg.sample_time)
        p_num, p_den, dt = np.array([bd]), np.array([1.0, -ad]), cfg.sample_time
    return SpeedLoop(p_num, p_den, c_num, c_den, dt, int(extra_delay), label)


# ==================================================================================== margins

#: -3 dB as an amplitude ratio, ``10^(-3/20)`` (python-control's bandwidth level).
_MINUS_3DB = 10.0 ** (-3.0 / 20.0)


@dataclass(frozen=True)
class LoopMargins:
    """Robustness and bandwidth numbers of one LTI loop, computed independently.

    Attributes
    ----------
    stable : bool
        Every closed-loop pole strictly stable.
    spectral_radius : float
        Largest closed-loop pole magnitude (discrete; dimensionless) or largest
        real part (continuous; 1/s).
    poles : tuple of complex
        Closed-loop poles (``z`` or ``s``, 1/s).
    gain_margin : float
        Factor by which the loop gain may grow before instability, from the
        phase crossovers (``arg L = -180 deg``) with ``|L| < 1``; inf if none.
    gain_margin_db : float
        ``20 log10(gain_margin)``, dB.
    phase_crossover : float
        Frequency of the gain margin, rad/s (NaN if none).
    phase_margin : float
        ``180 deg - |arg L|`` (``arg L`` in (-180, 180] deg) at the gain
        crossover (``|L| = 1``) with the smallest margin, deg (inf if ``|L|``
        never crosses 1).
    gain_crossover : float
        That crossover frequency, rad/s.
    ms, ms_frequency : float
        Peak of ``|S|`` and its frequency (rad/s).
    mt, mt_frequency : float
        Peak of ``|T|`` and its frequency (rad/s).
    disk_margin : float
        Balanced (skew 0) disk margin ``alpha = 1 / max |S - 1/2|`` (dimensionless).
    disk_gain_margin : float
        Upper end of the disk's gain range, ``(2 + alpha) / (2 - alpha)`` (factor).
    disk_phase_margin : float
        ``2 atan(alpha / 2)``, deg.
    bandwidth : float
        Lowest frequency with ``|T| = |T_DC| 10^(-3/20)`` (-3 dB; ``T_DC`` at
        ``z = 1`` or ``s = 0``), rad/s; inf if none.
    sensitivity_bandwidth : float
        Lowest frequency with ``|S| = 10^(-3/20)`` (from below), rad/s.
    """

    stable: bool
    spectral_radius: float
    poles: tuple[complex, ...]
    gain_margin: float
    gain_margin_db: float
    phase_crossover: float
    phase_margin: float
    gain_crossover: float
    ms: float
    ms_frequency: float
    mt: float
    mt_frequency: float
    disk_margin: float
    disk_gain_margin: float
    disk_phase_margin: float
    bandwidth: float
    sensitivity_bandwidth: float

    def as_dict(self) -> dict[str, Any]:
        """Plain values (poles as ``[re, im]`` pairs), JSON-ready except non-finite floats."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "poles":
                out[f.name] = [[float(p.real), float(p.imag)] for p in value]
            elif isinstance(value, bool):
                out[f.name] = value
            else:
                out[f.name] = float(value)
        return out


def _refine(fun: Callable[[float], float], w0: float, w1: float) -> float:
    try:
        return float(brentq(fun, w0, w1, xtol=1e-12, rtol=1e-12, maxiter=200))
    except ValueError:
        return 0.5 * (w0 + w1)


def _crossings(values: np.ndarray) -> np.ndarray:
    """Indices ``i`` where ``values`` changes sign between ``i`` and ``i + 1``."""
    s = np.sign(values)
    return np.flatnonzero(s[:-1] * s[1:] < 0)


def _peak(loop: SpeedLoop, w: np.ndarray, mag: np.ndarray, fun) -> tuple[float, float]:
    i = int(np.argmax(mag))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    if hi > lo:
        grid = np.linspace(lo, hi, 401)
        vals = fun(grid)
        j = int(np.argmax(vals))
        if vals[j] > mag[i]:
            return float(vals[j]), float(grid[j])
    return float(mag[i]), float(w[i])


def loop_margins(loop: SpeedLoop, n_freq: int = 4000) -> LoopMargins:
    """Margins, sensitivity peaks, disk margin and bandwidth of a loop.

    Computed with numpy on a log frequency grid from 1e-3 rad/s to the Nyquist
    frequency (discrete; the point ``z = -1`` included) or 1e4 rad/s
    (continuous), every crossing refined with Brent's method.

    Parameters
    ----------
    loop : SpeedLoop
    n_freq : int
        Grid size (>= 100).

    Returns
    -------
    LoopMargins
    """
    if n_freq < 100:
        raise ValueError(f"loop_margins: n_freq must be >= 100, got {n_freq!r}")
    w = loop.frequency_grid(n_freq)
    lv = loop.loop_response(w)

    def mag_l(x):
        return np.abs(loop.loop_response(x))

    # gain margin: phase crossovers (Im L = 0, Re L < 0), the Nyquist end explicitly
    candidates: list[tuple[float, float]] = []
    for i in _crossings(lv.imag):
        wc = _refine(lambda x: float(loop.loop_response(x).imag), w[i], w[i + 1])
        lc = loop.loop_response(wc)
        if lc.real < 0:
            candidates.append((float(abs(lc)), wc))
    if loop.discrete:
        l_end = complex(loop.loop_response(loop.nyquist_frequency))
        if l_end.real < 0:
            candidates.append((abs(l_end), loop.nyquist_frequency))
    upper = [(1.0 / m, wc) for m, wc in candidates if 0 < m < 1]
    if upper:
        gm, wpc = min(upper)
    else:
        gm, wpc = math.inf, math.nan

    # phase margin: gain crossovers |L| = 1
    pm, wgc = math.inf, math.nan
    for i in _crossings(np.abs(lv) - 1.0):
        wc = _refine(lambda x: float(mag_l(x) - 1.0), w[i], w[i + 1])
        # distance of arg L (in (-180, 180] deg) from -180 deg, either way round
        margin = 180.0 - abs(math.degrees(float(np.angle(loop.loop_response(wc)))))
        if margin < pm:
            pm, wgc = margin, wc

    s_mag = np.abs(1.0 / (1.0 + lv))
    t_mag = np.abs(lv / (1.0 + lv))
    ms, w_ms = _peak(loop, w, s_mag, lambda x: np.abs(1.0 / (1.0 + loop.loop_response(x))))
    mt, w_mt = _peak(
        loop,
        w,
        t_mag,
        lambda x: np.abs(loop.loop_response(x) / (1.0 + loop.loop_response(x))),
    )
    dm_peak, _ = _peak(
        loop,
        w,
        np.abs(1.0 / (1.0 + lv) - 0.5),
        lambda x: np.abs(1 / (1 + loop.loop_response(x)) - 0.5),
    )
    alpha = 1.0 / dm_peak
    dgm = (2.0 + alpha) / (2.0 - alpha) if alpha < 2 else math.inf
    dpm = math.degrees(2.0 * math.atan(alpha / 2.0))

    # bandwidths
    dc_point = 1.0 if loop.discrete else 0.0
    num0 = float(np.polyval(loop.l_num, dc_point))
    den0 = float(np.polyval(loop.l_den, dc_point))
    t_dc = abs(num0 / (den0 + num0))  # 1 with integral action (den0 = 0)
    level = t_dc * _MINUS_3DB

    def t_minus(x):
        lx = loop.loop_response(x)
        return float(abs(lx / (1 + lx)) - level)

    below = np.flatnonzero(t_mag < level)
    if below.size == 0:
        bw = math.inf
    elif below[0] == 0:
        bw = float(w[0])
    else:
        i = int(below[0])
        bw = _refine(t_minus, w[i - 1], w[i])
    above = np.flatnonzero(s_mag > _MINUS_3DB)
    if above.size == 0:
        bw_s = math.inf
    elif above[0] == 0:
        bw_s = float(w[0])
    else:
        i = int(above[0])
        bw_s = _refine(
            lambda x: float(abs(1 / (1 + loop.loop_response(x))) - _MINUS_3DB),
            w[i - 1],
            w[i],
        )
    poles = loop.poles()
    return LoopMargins(
        stable=loop.stable,
        spectral_radius=loop.spectral_radius,
        poles=tuple(complex(p) for p in sorted(poles, key=lambda p: (-abs(p), p.imag))),
        gain_margin=float(gm),
        gain_margin_db=20.0 * math.log10(gm) if math.isfinite(gm) else math.inf,
        phase_crossover=float(wpc),
        phase_margin=float(pm),
        gain_crossover=float(wgc),
        ms=ms,
        ms_frequency=w_ms,
        mt=mt,
        mt_frequency=w_mt,
        disk_margin=float(alpha),
        disk_gain_margin=float(dgm),
        disk_phase_margin=float(dpm),
        bandwidth=float(bw),
        sensitivity_bandwidth=float(bw_s),
    )


def nyquist_point_gain_margin(loop: SpeedLoop) -> float:
    """``1 / |L(-1)|`` of a discrete loop: its gain margin when ``L(-1) < 0``.

    Parameters
    ----------
    loop : SpeedLoop
        A discrete loop.

    Returns
    -------
    float
        ``1 / |L(z = -1)|`` (dimensionless); NaN when ``L(-1)`` is not on the
        negative real axis (then the Nyquist point is no phase crossover).
    """
    if not loop.discrete:
        raise ValueError("nyquist_point_gain_margin needs a discrete loop")
    lm1 = np.polyval(loop.l_num, -1.0) / np.polyval(loop.l_den, -1.0)
    return float(1.0 / abs(lm1)) if lm1 < 0 else math.nan


def _stable_poly(char: np.ndarray, discrete: bool) -> bool:
    r = np.roots(char)
    return bool(np.all(np.abs(r) < 1.0)) if discrete else bool(np.all(r.real < 0.0))


def gain_stability_limits(
    loop: SpeedLoop, k_range: tuple[float, float] = (1e-3, 1e3), n: int = 601
) -> tuple[float, float]:
    """Loop-gain factors at which the closed loop loses stability (a root scan).

    The roots of ``den_L + k num_L`` are computed for ``k`` on a log grid; the
    edges of the stable interval that contains ``k = 1`` are refined by
    bisection to a relative 1e-10.

    Parameters
    ----------
    loop : SpeedLoop
        A loop that is stable at ``k = 1``.
    k_range : tuple of float
        Scanned gain factors (dimensionless), ``0 < low < 1 < high``.
    n : int
        Grid points.

    Returns
    -------
    k_min, k_max : float
        Stable for ``k_min < k < k_max``; ``k_min = 0`` when stable down to
        ``k_range[0]``, ``k_max = inf`` when stable up to ``k_range[1]``.
    """
    lo, hi = k_range
    if not (0 < lo < 1 < hi):
        raise ValueError(f"gain_stability_limits: need 0 < low < 1 < high, got {k_range!r}")
    num, den = loop.l_num, loop.l_den

    def stable(k: float) -> bool:
        return _stable_poly(np.polyadd(den, k * num), loop.discrete)

    if not stable(1.0):
        raise ValueError("gain_stability_limits: the loop is unstable at k = 1")
    grid = np.logspace(math.log10(lo), math.log10(hi), n)
    ok = np.array([stable(k) for k in grid])

    def bisect(a: float, b: float) -> float:  # stable(a) != stable(b)
        sa = stable(a)
        while b / a - 1.0 > 1e-10:
            m = math.sqrt(a * b)
            if stable(m) == sa:
                a = m
            else:
                b = m
        return math.sqrt(a * b)

    i1 = int(np.searchsorted(grid, 1.0))
    up = [i for i in range(i1, n) if not ok[i]]
    k_max = bisect(grid[up[0] - 1] if up[0] > i1 else 1.0, grid[up[0]]) if up else math.inf
    down = [i for i in range(i1 - 1, -1, -1) if not ok[i]]
    k_min = bisect(grid[down[0]], grid[down[0] + 1] if down[0] + 1 < i1 else 1.0) if down else 0.0
    return float(k_min), float(k_max)


@dataclass(frozen=True)
class PythonControlMargins:
    """What python-control 0.10 reports for a loop (for cross-checks only).

    Attributes
    ----------
    gain_margin, phase_margin, stability_margin : float
        ``control.stability_margins``: gain margin (factor), phase margin
        (deg), stability margin ``1 / Ms`` (dimensionless).
    phase_crossover, gain_crossover, stability_margin_frequency : float
        Their frequencies, rad/s.
    disk_margin, disk_gain_margin_db, disk_phase_margin : float
        ``control.disk_margins`` (skew 0) on the loop's frequency grid:
        ``alpha``, gain margin in dB, phase margin in deg.
    bandwidth : float
        ``control.bandwidth(T)``, rad/s; NaN when it raised.
    bandwidth_error : str
        The exception text when ``bandwidth`` raised, else ``""``.
    """

    gain_margin: float
    phase_margin: float
    stability_margin: float
    phase_crossover: float
    gain_crossover: float
    stability_margin_frequency: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin: float
    bandwidth: float
    bandwidth_error: str


def python_control_margins(loop: SpeedLoop, n_freq: int = 4000) -> PythonControlMargins:
    """Run python-control's margin functions on a loop (see the module docstring).

    Parameters
    ----------
    loop : SpeedLoop
    n_freq : int
        Size of the frequency grid given to ``disk_margins``.

    Returns
    -------
    PythonControlMargins
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, sm, wpc, wgc, wms = ct.stability_margins(loop.L)
        w = loop.frequency_grid(n_freq)
        if loop.discrete:
            w = w[:-1]  # python-control warns at (and refuses beyond) Nyquist
        dm, dgm, dpm = ct.disk_margins(loop.L, w)
        try:
            bw, err = float(ct.bandwidth(loop.T)), ""
        except Exception as exc:  # noqa: BLE001 - recorded, not hidden
            bw, err = math.nan, f"{type(exc).__name__}: {exc}"
    return PythonControlMargins(
        gain_margin=float(gm),
        phase_margin=float(pm),
        stability_margin=float(sm),
        phase_crossover=float(wpc),
        gain_crossover=float(wgc),
        stability_margin_frequency=float(wms),
        disk_margin=float(dm),
        disk_gain_margin_db=float(dgm),
        disk_phase_margin=float(dpm),
        bandwidth=bw,
        bandwidth_error=err,
    )


# ======================================================================================= step


@dataclass(frozen=True)
class StepMetrics:
    """Step-response numbers of the linear loop, reference step to speed.

    Attributes
    ----------
    step : float
        Step size, m/s.
    duration : float
        Simulated time after the step, s.
    rise_time : float
        10 % to 90 % of the final value, s.
    settling_time : float
        Last entry into the 2 % band around the final value, s.
    overshoot : float
        Peak above the final value, % of the final value.
    peak, peak_time : float
        Largest speed deviation, m/s, and its time, s.
    steady_state : float
        Final value, m/s (DC gain times the step).
    iae, ise, itae : float
        Integrals of the error ``e_k = step - y_k`` held over each frame (ZOH;
        the continuous loop uses the trapezoid rule on its grid): ``sum |e| h``
        (m), ``sum e^2 h`` (m^2/s), ``sum t_k |e_k| h`` (m.s).
    """

    step: float
    duration: float
    rise_time: float
    settling_time: float
    overshoot: float
    peak: float
    peak_time: float
    steady_state: float
    iae: float
    ise: float
    itae: float


def step_metrics(loop: SpeedLoop, duration: float = 60.0, step: float = 1.0) -> StepMetrics:
    """Reference-step metrics of a loop, with explicit time points.

    The poles are checked first: an unstable loop raises instead of returning
    numbers from a diverging response.

    Parameters
    ----------
    loop : SpeedLoop
    duration : float
        Time simulated after the step, s.
    step : float
        Step in the reference speed, m/s (the response is linear in it).

    Returns
    -------
    StepMetrics

    Raises
    ------
    ValueError
        The closed loop is not stable.
    """
    _positive("duration", duration)
    if not math.isfinite(step) or step == 0:
        raise ValueError(f"step_metrics: step must be finite and non-zero, got {step!r}")
    if not loop.stable:
        raise ValueError(
            f"step_metrics: the loop {loop.label!r} is unstable "
            f"(spectral radius {loop.spectral_radius:.6g}); no step metrics"
        )
    t, y = _step_samples(loop, duration)
    info = ct.step_info(loop.T, timepts=t)
    e = 1.0 - y
    if loop.discrete:
        dt = loop.dt
        iae, ise, itae = (float(np.sum(x) * dt) for x in (np.abs(e), e**2, t * np.abs(e)))
    else:
        iae, ise, itae = (float(np.trapezoid(x, t)) for x in (np.abs(e), e**2, t * np.abs(e)))
    return StepMetrics(
        step=float(step),
        duration=float(duration),
        rise_time=float(info["RiseTime"]),
        settling_time=float(info["SettlingTime"]),
        overshoot=float(info["Overshoot"]),
        peak=float(info["Peak"]) * step,
        peak_time=float(info["PeakTime"]),
        steady_state=float(info["SteadyStateValue"]) * step,
        iae=iae * abs(step),
        ise=ise * step**2,
        itae=itae * abs(step),
    )


def _step_samples(loop: SpeedLoop, duration: float) -> tuple[np.ndarray, np.ndarray]:
    if loop.discrete:
        t = np.arange(int(round(duration / loop.dt)) + 1) * loop.dt
    else:
        t = np.linspace(0.0, duration, int(duration * 1000) + 1)
    resp = ct.step_response(loop.T, timepts=t)
    return np.asarray(resp.time, dtype=float), np.asarray(resp.outputs, dtype=float).reshape(-1)


def step_response(loop: SpeedLoop, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit reference-step response of a loop.

    Parameters
    ----------
    loop : SpeedLoop
    duration : float
        s.

    Returns
    -------
    t : numpy.ndarray
        s (the frames ``k h`` for a discrete loop).
    y : numpy.ndarray
        Speed per m/s of step (dimensionless).
    """
    _positive("duration", duration)
    return _step_samples(loop, duration)


# ================================================================================== envelope


@dataclass(frozen=True)
class GainEnvelope:
    """Frozen-gain analysis along a gain trajectory, one entry per frame.

    Attributes
    ----------
    t : numpy.ndarray
        Frame times, s.
    kp, ki, kd : numpy.ndarray
        Gains used in each frame (N.m.s/m... as in the run log).
    v_op : numpy.ndarray
        Operating speed of the plant linearisation, m/s (logged speed clipped
        to the band).
    spectral_radius : numpy.ndarray
        Largest closed-loop pole magnitude of the frozen loop (dimensionless).
    ms, mt : numpy.ndarray
        Peaks of ``|S|`` and ``|T|``.
    gain_margin : numpy.ndarray
        Upper gain margin (factor; inf if no phase crossover below 1).
    phase_margin : numpy.ndarray
        deg (inf if no gain crossover).
    disk_margin : numpy.ndarray
        Balanced disk margin ``alpha``.
    """

    t: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    v_op: np.ndarray
    spectral_radius: np.ndarray
    ms: np.ndarray
    mt: np.ndarray
    gain_margin: np.ndarray
    phase_margin: np.ndarray
    disk_margin: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def adapted(self) -> np.ndarray:
        """Mask of the frames whose gains differ from the first frame's (relative 1e-9)."""
        first = np.array([self.kp[0], self.ki[0], self.kd[0]]) if len(self) else np.zeros(3)
        gains = np.column_stack([self.kp, self.ki, self.kd])
        return np.any(np.abs(gains - first) > 1e-9 * np.maximum(np.abs(first), 1.0), axis=1)

    def worst(self, mask: np.ndarray | None = None) -> dict[str, float]:
        """Worst frame values: max spectral radius, Ms, Mt; min margins.

        Parameters
        ----------
        mask : numpy.ndarray of bool, optional
            Frames to consider (all if omitted); NaN everywhere when it selects none.
        """
        sel = np.ones(len(self), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if not np.any(sel):
            keys: tuple[str, ...] = ("spectral_radius_max", "ms_max", "mt_max")
            keys += ("gain_margin_min", "phase_margin_min", "disk_margin_min")
            return dict.fromkeys(keys, math.nan)
        return {
            "spectral_radius_max": float(np.max(self.spectral_radius[sel])),
            "ms_max": float(np.max(self.ms[sel])),
            "mt_max": float(np.max(self.mt[sel])),
            "gain_margin_min": float(np.min(self.gain_margin[sel])),
            "phase_margin_min": float(np.min(self.phase_margin[sel])),
            "disk_margin_min": float(np.min(self.disk_margin[sel])),
        }


def frozen_gain_envelope(
    t: Sequence[float] | np.ndarray,
    kp: Sequence[float] | np.ndarray,
    ki: Sequence[float] | np.ndarray,
    kd: Sequence[float] | np.ndarray,
    v: Sequence[float] | np.ndarray,
    cfg: SpeedConfig,
    *,
    params: ReferencePlantParams | None = None,
    speed_band: tuple[float, float] = (0.5, 3.5),
    n_freq: int = 2000,
) -> GainEnvelope:
    """Analyse the discrete loop with each frame's gains frozen.

    Vectorised over frames: the loop ``L(z) = C_k(z) P_k(z)`` of frame ``k``
    uses the gains ``(kp_k, ki_k, kd_k)``, the sample time and derivative
    filter of ``cfg``, and the ZOH plant linearised (CasADi Jacobian) at
    ``clip(v_k, *speed_band)``.  Margins come from a log grid of ``n_freq``
    frequencies up to Nyquist (endpoint included) with linear interpolation
    between grid points; :func:`loop_margins` is the refined version for one
    loop.

    Parameters
    ----------
    t, kp, ki, kd, v : array_like, shape (T,)
        Frame times (s), gains (log units) and speeds (m/s).
    cfg : SpeedConfig
        Sample time and ``T_f`` (its gains are not used).
    params : ReferencePlantParams, optional
        Plant constants for the linearisation.
    speed_band : tuple of float
        Operating band of the linearisation, m/s.
    n_freq : int
        Frequency grid size.

    Returns
    -------
    GainEnvelope
    """
    arrays = [np.asarray(x, dtype=float).reshape(-1) for x in (t, kp, ki, kd, v)]
    n = arrays[0].size
    if any(a.size != n for a in arrays):
        raise ValueError("frozen_gain_envelope: t, kp, ki, kd and v must have one length")
    if any(not np.all(np.isfinite(a)) for a in arrays):
        raise ValueError("frozen_gain_envelope: non-finite input")
    lo, hi = speed_band
    if not 0 < lo <= hi:
        raise ValueError(
            f"frozen_gain_envelope: speed_band must be 0 < low <= high, got {speed_band}"
        )
    t, kp, ki, kd, v = arrays
    h, tf = cfg.sample_time, cfg.derivative_time_constant
    v_op = np.clip(v, lo, hi)
    a, b = _jacobian(params).batch(v_op)
    ad = np.exp(a * h)
    bd = np.where(np.abs(a * h) < 1e-12, b * h, b * np.expm1(a * h) / np.where(a == 0, 1, a))
    beta = tf / (tf + h)
    kdp = kd / (tf + h)

    rho = _envelope_spectral_radius(kp, ki, kdp, ad, bd, h, beta)

    w = np.r_[np.logspace(-3, math.log10(math.pi / h), n_freq - 1, endpoint=False), math.pi / h]
    q = np.exp(-1j * w * h)[None, :]
    c = kp[:, None] + ki[:, None] * h / (1.0 - q) + kdp[:, None] * (1.0 - q) / (1.0 - beta * q)
    p = bd[:, None] * q / (1.0 - ad[:, None] * q)
    lv = c * p
    s = 1.0 / (1.0 + lv)
    ms = np.max(np.abs(s), axis=1)
    mt = np.max(np.abs(lv * s), axis=1)
    alpha = 1.0 / np.max(np.abs(s - 0.5), axis=1)
    gm, pm = _envelope_margins(lv)
    return GainEnvelope(t, kp, ki, kd, v_op, rho, ms, mt, gm, pm, alpha)


def _envelope_spectral_radius(
    kp: np.ndarray,
    ki: np.ndarray,
    kdp: np.ndarray,
    ad: np.ndarray,
    bd: np.ndarray,
    h: float,
    beta: float,
) -> np.ndarray:
    """Largest closed-loop pole magnitude per frame (batched companion eigenvalues).

    The characteristic polynomial in ``q = z^-1`` (ascending; read descending in
    ``z``) is ``den + q bd num`` with the PID's ``den``/``num`` (the integrator's
    factor cancelled when ``K_i = 0``) and the ZOH plant ``bd q / (1 - ad q)``.
    Trailing zero coefficients are roots at 0 (they leave the maximum alone) and
    are stripped as :func:`numpy.roots` does.
    """
    n = kp.size
    integral = ki > 0
    char = np.zeros((n, 4))
    # with integral action: den = (1 - q)(1 - beta q)(1 - ad q), a cubic
    d1 = np.array([1.0, -beta - 1.0, beta])
    den_i = np.column_stack([np.ones(n), d1[1] - ad, d1[2] - ad * d1[1], -ad * d1[2]])
    num_i = (
        kp[:, None] * d1
        + (ki * h)[:, None] * np.array([1.0, -beta, 0.0])
        + kdp[:, None] * np.array([1.0, -2.0, 1.0])
    )
    # without: den = (1 - beta q)(1 - ad q), num = kp (1 - beta q) + kdp (1 - q)
    den_p = np.column_stack([np.ones(n), -beta - ad, beta * ad, np.zeros(n)])
    num_p = np.column_stack([kp + kdp, -kp * beta - kdp, np.zeros(n)])
    den = np.where(integral[:, None], den_i, den_p)
    num = np.where(integral[:, None], num_i, num_p)
    char[:, 0] = den[:, 0]
    char[:, 1:] = den[:, 1:] + bd[:, None] * num
    rho = np.zeros(n)
    nonzero = char != 0.0
    last = 3 - np.argmax(nonzero[:, ::-1], axis=1)
    for size in np.unique(last + 1):
        rows = np.flatnonzero((last + 1) == size)
        if size < 2:
            continue
        deg = int(size) - 1
        comp = np.zeros((rows.size, deg, deg))
        comp[:, 0, :] = -char[rows, 1:size] / char[rows, :1]
        if deg > 1:
            comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
        rho[rows] = np.max(np.abs(np.linalg.eigvals(comp)), axis=1)
    return rho


def _envelope_margins(lv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upper gain margin and phase margin per row of ``L`` samples (last column: Nyquist).

    Phase crossovers by linear interpolation of ``Im L`` (left of -1 on the real
    axis counts), the Nyquist point included; gain crossovers by linear
    interpolation of ``|L|`` and of the phase.  ``inf`` where there is none.
    """
    n = lv.shape[0]
    gm = np.full(n, np.inf)
    pm = np.full(n, np.inf)
    im = lv.imag
    sign = np.sign(im)
    rows, cols = np.nonzero(sign[:, :-1] * sign[:, 1:] < 0)
    if rows.size:
        f = im[rows, cols] / (im[rows, cols] - im[rows, cols + 1])
        lc = lv[rows, cols] + f * (lv[rows, cols + 1] - lv[rows, cols])
        m = np.abs(lc.real)
        ok = (lc.real < 0) & (m > 0) & (m < 1)
        np.minimum.at(gm, rows[ok], 1.0 / m[ok])
    end = lv[:, -1]
    m_end = np.abs(end)
    ok = (end.real < 0) & (m_end > 0) & (m_end < 1)
    gm[ok] = np.minimum(gm[ok], 1.0 / m_end[ok])
    mag = np.abs(lv)
    sign = np.sign(mag - 1.0)
    rows, cols = np.nonzero(sign[:, :-1] * sign[:, 1:] < 0)
    if rows.size:
        f = (mag[rows, cols] - 1.0) / (mag[rows, cols] - mag[rows, cols + 1])
        ph0 = np.angle(lv[rows, cols])
        dph = np.angle(lv[rows, cols + 1] / lv[rows, cols])
        phase = np.degrees(np.angle(np.exp(1j * (ph0 + f * dph))))
        np.minimum.at(pm, rows, 180.0 - np.abs(phase))
    return gm, pm


# ===================================================================================== nlsys

#: State names of :func:`speed_loop_nlsys`, in order (units in the docstring).
NLSYS_STATES = (
    "v",
    "integral",
    "deriv",
    "e_prev",
    "kp",
    "ki",
    "kd",
    "ref_prev",
    "started",
    "phi_e",
    "phi_i",
    "phi_d",
    "sat_prev",
    "held_drive",
    "held_brake",
)
NLSYS_INPUTS = ("v_ref", "steer_brake")
NLSYS_OUTPUTS = ("v", "u", "kp", "ki", "kd", "e")


#: Laws :func:`speed_loop_nlsys` models: the two of the controller and Eq. 10-11 as printed.
NLSYS_LAWS = ("mit", "projected", "paper")


def adaptation_of(
    cfg: SpeedConfig, law: str | None = None, projection: ProjectedGradientConfig | None = None
) -> tuple[str, ProjectedGradientConfig]:
    """The adaptation law and projected-law settings a speed configuration runs.

    Parameters
    ----------
    cfg : SpeedConfig
        Its ``adaptation`` and ``projection`` fields are used when present.
    law : str, optional
        Overrides ``cfg``: one of :data:`NLSYS_LAWS`.
    projection : ProjectedGradientConfig, optional
        Overrides ``cfg``'s settings of the projected law.
    """
    name = law if law is not None else getattr(cfg, "adaptation", "mit")
    if name not in NLSYS_LAWS:
        raise ValueError(f"adaptation law must be one of {NLSYS_LAWS}, got {name!r}")
    proj = projection or getattr(cfg, "projection", None) or ProjectedGradientConfig()
    return name, proj


class _Frame:
    """One frame of the speed controller, actuation rule and plant, as pure functions."""

    def __init__(
        self,
        cfg: SpeedConfig,
        steering: SteeringConfig,
        params: ReferencePlantParams | None,
        law: str | None = None,
        projection: ProjectedGradientConfig | None = None,
    ) -> None:
        from plant_models.reference import make_integrator

        self.cfg = cfg
        self.steering = steering
        self.creep = steering.creep_for()  # m/s; the reference robot steers all its wheels
        self.params = params if params is not None else ReferencePlantParams()
        self.jac = _jacobian(self.params)
        self.step_plant = make_integrator(cfg.sample_time, self.params)
        self.lo = np.array([cfg.kp_bounds[0], cfg.ki_bounds[0], cfg.kd_bounds[0]])
        self.hi = np.array([cfg.kp_bounds[1], cfg.ki_bounds[1], cfg.kd_bounds[1]])
        self.eta = np.asarray(cfg.learning_rates, dtype=float)
        self.law, self.projection = adaptation_of(cfg, law, projection)
        self.gain_set = (
            self.projection.resolve(cfg.sample_time, cfg.derivative_time_constant)
            if self.law == "projected"
            else None
        )

    def initial_gains(self) -> tuple[float, float, float]:
        """The gains of the first frame (projected onto the gain set for that law)."""
        g = np.array([self.cfg.kp, self.cfg.ki, self.cfg.kd])
        if self.gain_set is not None and self.cfg.adaptive:
            g = self.gain_set.project(g)
        return (float(g[0]), float(g[1]), float(g[2]))

    def sensitivity(self, v: float, drive: float, brake: float) -> float:
        """``dv_{k+1}/du_k`` as the plant adapter computes it, (m/s)/(N.m)."""
        _, a, b = self.jac.point(v, drive, brake)
        h = self.cfg.sample_time
        return b * h if abs(a * h) < 1e-9 else b * math.expm1(a * h) / a

    def control(self, x: np.ndarray, r: float, flag: float) -> tuple[np.ndarray, float, float]:
        """Controller states after frame ``k``, and the applied per-wheel drive and brake."""
        c = self.cfg
        x = np.array(x, dtype=float)
        v = x[0]
        integral, deriv, e_prev = x[1], x[2], x[3]
        gains = x[4:7].copy()
        ref_prev, started = x[7], x[8] > 0.5
        phi = x[9:12].copy()
        sat_prev = x[12] > 0.5
        r = abs(float(r))
        if started and c.adaptive and not sat_prev:
            ea = ref_prev - v
            s = self.sensitivity(v, x[13], x[14])
            if self.law == "projected" and self.gain_set is not None:
                gains = projected_gradient_step(gains, ea, s, phi, self.projection, self.gain_set)
            elif self.law == "paper":
                gains = paper_eq10_step(gains, ea, e_prev, s, phi, tuple(self.eta), c.error_min)
            else:
                grad = (ea / c.error_scale**2) * (-s) * phi
                gains = np.clip(gains - self.eta * grad, self.lo, self.hi)
        kp, ki, kd = gains
        e = r - v
        h, tf = c.sample_time, c.derivative_time_constant
        d = (tf * deriv + (e - e_prev)) / (tf + h)
        i_new = integral + h * e
        u_raw = kp * e + ki * i_new + kd * d
        if c.anti_windup == "conditional" and (
            (u_raw > c.u_max and e > 0.0) or (u_raw < c.u_min and e < 0.0)
        ):
            i_new = integral
            u_raw = kp * e + ki * i_new + kd * d
        u = min(max(u_raw, c.u_min), c.u_max)
        saturated = u != u_raw
        di = i_new - integral
        phi = np.array([e, i_new, d])
        # actuation: the steering brake rule (its flag is an input) suppresses the drive
        # at speeds of at least the creep speed (0 for the reference robot: always)
        drive_req = max(u, 0.0) / N_WHEELS
        brake_req = max(-u, 0.0) / N_WHEELS
        braking = flag > 0.5
        steer_brake = (
            min(self.steering.brake_gain * abs(v), self.steering.brake_torque_max)
            if braking
            else 0.0
        )
        brake = max(brake_req, steer_brake, 0.0)
        drive = 0.0 if braking and abs(v) >= self.creep else drive_req
        u_applied = N_WHEELS * (drive - brake)
        gap = u - u_applied
        if abs(gap) > 1e-9 * max(1.0, abs(u)):
            saturated = True
            if di != 0.0 and math.copysign(1.0, di) == math.copysign(1.0, gap):
                i_new -= di
                phi[1] = i_new
        out = np.array(
            [
                v,
                i_new,
                d,
                e,
                gains[0],
                gains[1],
                gains[2],
                r,
                1.0,
                phi[0],
                phi[1],
                phi[2],
                float(saturated),
                drive,
                brake,
            ]
        )
        return out, drive, brake

    def update(self, x: np.ndarray, r: float, flag: float) -> np.ndarray:
        xc, drive, brake = self.control(x, r, flag)
        delta = self.params.delta0
        state = [0.0, 0.0, float(x[0]), delta]
        inputs = [drive] * N_WHEELS + [brake, delta]
        xc[0] = float(self.step_plant(state, inputs)[_STATE_V])
        return xc

    def output(self, x: np.ndarray, r: float, flag: float) -> np.ndarray:
        xc, drive, brake = self.control(x, r, flag)
        return np.array([x[0], N_WHEELS * (drive - brake), xc[4], xc[5], xc[6], xc[3]], dtype=float)


def speed_loop_nlsys(
    cfg: SpeedConfig,
    steering: SteeringConfig | None = None,
    params: ReferencePlantParams | None = None,
    name: str = "speed_loop",
    *,
    law: str | None = None,
    projection: ProjectedGradientConfig | None = None,
) -> ct.NonlinearIOSystem:
    """The speed loop with the adaptation law as states, as a discrete ``control.nlsys``.

    One update is one frame ``h = cfg.sample_time`` of the co-simulation: the
    self-tuning PID (MIT rule, torque limits, conditional anti-windup), the
    actuation rule (the steering brake suppresses the drive and brakes with
    ``k_brake |v|`` per wheel when the brake flag is set) and the reference
    plant's speed equation integrated over the frame (CasADi CVODES, inputs
    held).  The one-frame sensitivity of the MIT rule is computed as the plant
    adapter does, from ``df/dv`` and ``df/du`` at the current speed and the
    held torques.

    States (:data:`NLSYS_STATES`): ``v`` (m/s), ``integral`` (m), ``deriv``
    (m/s^2), ``e_prev`` (m/s), ``kp``, ``ki``, ``kd`` (gain units), ``ref_prev``
    (m/s), ``started`` (0/1), ``phi_e``, ``phi_i``, ``phi_d`` (the regressor of
    the last output: m/s, m, m/s^2), ``sat_prev`` (0/1), ``held_drive``,
    ``held_brake`` (N.m per wheel).  Inputs (:data:`NLSYS_INPUTS`): ``v_ref``
    (m/s, the speed set point), ``steer_brake`` (0/1).  Outputs
    (:data:`NLSYS_OUTPUTS`): ``v`` (m/s), ``u`` (applied total torque, N.m),
    ``kp``, ``ki``, ``kd`` (the gains used in the frame), ``e`` (PID input, m/s).

    Parameters
    ----------
    cfg : SpeedConfig
        The speed controller's settings (``adaptive`` turns the adaptation on).
    steering : SteeringConfig, optional
        Brake gain, cap and creep speed of the steering brake (the brake flag
        is an input, so ``brake_trigger`` does not apply here).
    params : ReferencePlantParams, optional
        Plant constants.
    name : str
        System name.
    law : {"mit", "projected", "paper"}, optional
        Adaptation law (:mod:`gaavoid_cosim.controllers.adaptation`); default
        the one ``cfg`` names (the MIT rule when it names none).  ``"paper"``
        is Eq. 10-11 as printed, with ``cfg.learning_rates`` and no bounds.
    projection : ProjectedGradientConfig, optional
        Settings of the projected law; default ``cfg``'s or the defaults.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete, ``dt = cfg.sample_time``; the settings are baked in, and
        ``params["initial_gains"]`` holds the first frame's ``(kp, ki, kd)``
        (``cfg``'s, projected onto the gain set for the projected law) for
        :func:`speed_loop_initial_state`.
    """
    frame = _Frame(
        cfg, steering if steering is not None else SteeringConfig(), params, law, projection
    )

    def updfcn(t, x, u, p):
        return frame.update(x, u[0], u[1])

    def outfcn(t, x, u, p):
        return frame.output(x, u[0], u[1])

    return ct.nlsys(
        updfcn,
        outfcn,
        inputs=list(NLSYS_INPUTS),
        outputs=list(NLSYS_OUTPUTS),
        states=list(NLSYS_STATES),
        dt=cfg.sample_time,
        name=name,
        params={"initial_gains": frame.initial_gains(), "law": frame.law},
    )


def speed_loop_initial_state(
    gains: tuple[float, float, float], v_init: float = 0.0, integral_init: float = 0.0
) -> np.ndarray:
    """State of :func:`speed_loop_nlsys` before the first frame.

    Parameters
    ----------
    gains : tuple of float
        ``(kp, ki, kd)`` at the start.
    v_init : float
        Speed, m/s.
    integral_init : float
        Integral of the speed error, m (``u0 / K_i`` starts at an equilibrium).

    Returns
    -------
    numpy.ndarray, shape (len(NLSYS_STATES),)
        No previous frame: no gradient step at the first frame, held torques zero.
    """
    x = np.zeros(len(NLSYS_STATES))
    x[0] = v_init
    x[1] = integral_init
    x[4:7] = gains
    x[12] = 1.0  # no gradient before a first output exists
    return x


@dataclass(frozen=True)
class NlsysRun:
    """Outputs of :func:`simulate_speed_loop`, one entry per frame.

    Attributes
    ----------
    t : numpy.ndarray
        s.
    v : numpy.ndarray
        Speed at the frame, m/s.
    u : numpy.ndarray
        Applied total torque, N.m.
    kp, ki, kd : numpy.ndarray
        Gains used in the frame.
    e : numpy.ndarray
        Speed error ``|v_ref| - v``, m/s.
    """

    t: np.ndarray
    v: np.ndarray
    u: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    e: np.ndarray


def simulate_speed_loop(
    sys: ct.NonlinearIOSystem,
    v_ref: Sequence[float] | np.ndarray,
    steer_brake: Sequence[float] | np.ndarray | None = None,
    *,
    v_init: float = 0.0,
    integral_init: float = 0.0,
) -> NlsysRun:
    """Simulate :func:`speed_loop_nlsys` with ``control.input_output_response``.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        From :func:`speed_loop_nlsys`.
    v_ref : array_like, shape (T,)
        Set point per frame, m/s.
    steer_brake : array_like, shape (T,), optional
        Steering brake flag per frame (0/1); zeros if omitted.
    v_init : float
        Speed at frame 0, m/s.
    integral_init : float
        Integral state at frame 0, m (``u0 / K_i`` starts at an equilibrium).

    Returns
    -------
    NlsysRun
    """
    r = np.asarray(v_ref, dtype=float).reshape(-1)
    flag = np.zeros_like(r) if steer_brake is None else np.asarray(steer_brake, dtype=float)
    if flag.shape != r.shape:
        raise ValueError("simulate_speed_loop: v_ref and steer_brake must have one length")
    t = np.arange(r.size) * sys.dt
    x0 = speed_loop_initial_state(tuple(sys.params["initial_gains"]), v_init, integral_init)
    resp = ct.input_output_response(sys, t, np.vstack([r, flag]), x0)
    y = np.asarray(resp.outputs)
    return NlsysRun(t=t, v=y[0], u=y[1], kp=y[2], ki=y[3], kd=y[4], e=y[5])


def replay_log(
    log: RunLog,
    cfg: SpeedConfig,
    steering: SteeringConfig | None = None,
    params: ReferencePlantParams | None = None,
    *,
    law: str | None = None,
    projection: ProjectedGradientConfig | None = None,
) -> NlsysRun:
    """Drive the nonlinear loop model with a run log's set points and brake flags.

    Parameters
    ----------
    log : RunLog
        Needs ``v_ref``, ``steer_brake`` and ``v`` (its first speed starts the model).
    cfg : SpeedConfig
        The speed controller to replay (e.g. the run's own, or the other mode's).
    steering : SteeringConfig, optional
    params : ReferencePlantParams, optional
    law, projection : optional
        Adaptation law and its settings, as for :func:`speed_loop_nlsys`.

    Returns
    -------
    NlsysRun
    """
    sys = speed_loop_nlsys(cfg, steering, params, law=law, projection=projection)
    return simulate_speed_loop(
        sys, log["v_ref"], np.nan_to_num(log["steer_brake"]), v_init=float(log["v"][0])
    )


def with_gains(cfg: SpeedConfig, kp: float, ki: float, kd: float) -> SpeedConfig:
    """``cfg`` with other (frozen) gains and adaptation off."""
    return replace(cfg, kp=float(kp), ki=float(ki), kd=float(kd), adaptive=False)


def limits_off(cfg: SpeedConfig) -> SpeedConfig:
    """``cfg`` with infinite torque limits (the linear PID)."""
    return replace(cfg, drive_torque_max=math.inf, brake_torque_max=math.inf)
