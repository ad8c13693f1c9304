r"""Invariant-ellipsoid certificates of the saturated speed loop over continuous plant ranges.

The speed loop of :mod:`gaavoid_cosim.analysis.robust` has an integrator, so
no sector ``[0, 1]`` (global) absolute-stability result exists for it: the
saturation can sit at its limit forever (windup).  What holds is regional,
and this module computes the region.

The loop with its torque limit
------------------------------
In deviation coordinates around the equilibrium of a set point ``r`` (state
``x = (v, u_{k-1}, I_{k-1}, d_{k-1}, e_{k-1})`` minus its equilibrium, the
state of :func:`gaavoid_cosim.analysis.robust.closed_loop_matrix`) the PID's
command is ``u* + y`` with ``y = K M x`` and the applied torque is
``sat(u* + y)``.  Writing ``sat(u* + y) - u* = y - phi(y)``::

    x_{k+1} = A x_k - B phi(y_k),   A = A_0 + B K M.

With the symmetric headroom ``c = min(u_max - u*, u* - u_min)`` the
deadzone ``phi`` lies in the sector ``[0, 1 - eps]`` (``phi (phi - (1-eps) y)
<= 0``) wherever ``|y| <= c / eps``: the saturation keeps at least the
fraction ``eps`` of the command.  :func:`invariant_ellipsoid` finds ``P > 0``
and ``tau >= 0`` (cvxpy) with, after a Schur complement,

.. math::

    \begin{bmatrix} \rho^2 P & -\tau (1-\epsilon) (KM)^T & A^T P \\
    \cdot & 2 \tau & -B^T P \\ \cdot & \cdot & P \end{bmatrix} \succeq 0,
    \qquad
    \begin{bmatrix} P & (KM)^T \\ \cdot & c^2/\epsilon^2 \end{bmatrix} \succeq 0 .

The first makes ``V = x' P x`` shrink by ``rho^2`` per frame whenever ``phi``
is in its sector (S-procedure); the second puts the ellipsoid
``E = {x' P x <= 1}`` inside the slab ``|y| <= c / eps`` where it is.  So
``E`` is invariant and every trajectory from ``E`` converges to the
equilibrium at least as ``rho^k`` in ``sqrt(V)``: regional absolute stability
of the saturated loop, saturation included.

Over the continuum
------------------
Both matrix inequalities are affine in ``(A, B, KM)``, and these are
multi-affine in ``(a_d, Gamma, gamma_2, b, K_p, K_i, K_d)`` with
``Gamma = (e^{a h} - 1)/a`` and ``gamma_2 = (e^{a h} - e^{a (h - tau)})/a``
(``g_1 = b (Gamma - gamma_2)``, ``g_2 = b gamma_2``).  A multi-affine map of
a box is a convex combination of its values at the box's corners, so one
``P`` that satisfies the inequalities at the corners holds on the whole box.
Over a cell ``[a_lo, a_hi] x [lambda_lo, lambda_hi]`` of loss pole and latency
the three plant quantities are monotone (``a_d``, ``Gamma`` increase with
``a``; ``gamma_2`` increases with ``a`` and with ``tau``), so their ranges are
exact from the cell's corners, and ``b`` is bounded by interval arithmetic on
mass and wheel radius.  A cell whose LMI fails is halved (latency first), up
to ``max_depth``: the certificate is one ``P`` per cell, each proven over its
whole cell (a piecewise-constant parameter-dependent Lyapunov function), not a
value per grid point.  Inside a cell the corners include every gain in the
gain set and every ``b``, constant or varying from frame to frame.

What is covered
---------------
* A set-point step ``dr`` from the old equilibrium starts at
  ``x_0 = -dr (1, b_v r_w, b_v r_w / K_i, 0, 0)``; it is inside ``E`` when
  ``|dr| <= 1 / sqrt(max z' P z)`` over the corners of ``(b_v r_w, 1/K_i)``
  (``z' P z`` is convex, ``z`` multi-affine): the *covered step*.
* A step ``w`` of load torque starts at ``x_0 = -w (0, 1, 1/K_i, 0, 0)``; the
  headroom used in the LMI keeps ``load_reserve`` N.m back for it, so loads up
  to ``min(load_reserve, 1/sqrt(max z_w' P z_w))`` are covered.
* The equilibrium torque ``u* = r_w (c_rr m g + b_v v)`` is bounded over the
  set-point range ``speeds`` and the box: every set point in that range with
  every plant of the box keeps the headroom ``c``.
* Tracking (convergence to the set point) holds for fixed gains and fixed
  plant inside the box.  With gains that move (adaptation), ``E`` and the
  decay hold in the coordinates of one equilibrium; the integrator's
  equilibrium ``u*/K_i`` moves with ``K_i`` when ``u* != 0``, so with moving
  ``K_i`` the statement is boundedness of the error around a moving
  equilibrium, not convergence.
* Not covered: the stack's conditional integration (the model runs the
  integrator in saturated frames: ``anti_windup="none"``), speeds low enough
  for ``tanh(v / v_eps)`` to bend (the speed excursion bound
  :attr:`CellCertificate.speed_peak` says how far from the set point a
  covered step can go), whole frames of latency beyond one.

Every solver answer is rechecked with numpy eigenvalues at every corner
matrix (``P``, the LMI matrices and the slab test); a cell counts only when
the recheck passes.  cvxpy is the optional ``lmi`` extra.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaavoid_cosim.analysis.robust import UncertaintyBox, _closed_loop, _regressor_map
from gaavoid_cosim.controllers.adaptation import GainSet
from plant_models.reference import ReferencePlantParams

__all__ = [
    "CellCertificate",
    "EllipsoidCertificate",
    "equilibrium_torque_range",
    "invariant_ellipsoid",
]

_NOMINAL = ReferencePlantParams()

#: State scales of the LMI (m/s, N.m, m, m/s^2, m/s): conditioning only.
_SCALES = np.array([1.0, 20.0, 5.0, 10.0, 1.0])

#: Margin of the solver's inequalities (scaled units); the numpy recheck needs >= 0.
_MARGIN = 1e-7


@dataclass(frozen=True)
class CellCertificate:
    """One cell of loss pole and latency with its Lyapunov matrix.

    Attributes
    ----------
    a : tuple of float
        Loss pole range ``df/dv``, 1/s.
    latency : tuple of float
        Latency range, frames.
    feasible : bool
        The LMI was solved and the numpy recheck passed.
    eps : float
        Sector bound used: the saturation keeps >= ``eps`` of the command.
    rho : float
        Decay of ``sqrt(V)`` per frame.
    step : float
        Largest covered set-point step, m/s.
    load : float
        Largest covered load-torque step, N.m.
    condition : float
        ``cond(P)`` in scaled coordinates.
    speed_peak : float
        Bound on ``max_k |v_k - r|`` per m/s of covered step (the ellipsoid's
        extent in ``v`` times ``sqrt(z' P z)``).
    min_eig : float
        Smallest eigenvalue over the rechecked matrices (>= 0 when feasible).
    p : numpy.ndarray
        ``P`` in unscaled state coordinates.
    """

    a: tuple[float, float]
    latency: tuple[float, float]
    feasible: bool
    eps: float
    rho: float
    step: float
    load: float
    condition: float
    speed_peak: float
    min_eig: float
    p: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class EllipsoidCertificate:
    """Invariant-ellipsoid certificate of the saturated loop over a box (all cells).

    Attributes
    ----------
    feasible : bool
        Every cell is certified.
    cells : tuple of CellCertificate
        The partition of ``a x latency`` actually used (refined where needed).
    gains : GainSet
        The gains covered (a point when low == high).
    box : UncertaintyBox
        Plant ranges (mass, wheel radius, losses, latency, rolling resistance).
    speeds : tuple of float
        Set points covered, m/s.
    headroom : float
        Symmetric torque headroom ``c`` used, N.m (after the load reserve).
    u_star : tuple of float
        Equilibrium torque range over the speeds and the box, N.m.
    load_reserve : float
        Headroom kept for load steps, N.m.
    frame_period : float
        ``h``, s.
    solver : str
        cvxpy solver.
    solves : int
        LMI solves made.
    """

    feasible: bool
    cells: tuple[CellCertificate, ...]
    gains: GainSet
    box: UncertaintyBox
    speeds: tuple[float, float]
    headroom: float
    u_star: tuple[float, float]
    load_reserve: float
    frame_period: float
    solver: str
    solves: int

    def _worst(self, key: str, largest: bool) -> float:
        vals = [getattr(c, key) for c in self.cells if c.feasible]
        if not self.feasible or not vals:
            return math.nan
        return float(max(vals) if largest else min(vals))

    @property
    def step(self) -> float:
        """Covered set-point step over every cell, m/s."""
        return self._worst("step", False)

    @property
    def load(self) -> float:
        """Covered load step over every cell, N.m."""
        return self._worst("load", False)

    @property
    def rho(self) -> float:
        """Slowest certified decay of ``sqrt(V)`` per frame."""
        return self._worst("rho", True)

    @property
    def halving_time(self) -> float:
        """Time for ``V`` to halve at the certified decay, s (``h ln 2 / (-2 ln rho)``)."""
        r = self.rho
        if not (0.0 < r < 1.0):
            return math.nan
        return self.frame_period * math.log(2.0) / (-2.0 * math.log(r))

    @property
    def transient_bound(self) -> float:
        """``sqrt(cond P)`` worst over the cells: bound on ``|x_k| / |x_0|`` (scaled states)."""
        return math.sqrt(self._worst("condition", True))

    @property
    def speed_peak(self) -> float:
        """Worst bound on ``|v - r|`` per m/s of covered step."""
        return self._worst("speed_peak", True)

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "feasible": self.feasible,
            "cells": len(self.cells),
            "failed_cells": [[list(c.a), list(c.latency)] for c in self.cells if not c.feasible],
            "gains": {"kp": self.gains.kp, "ki": self.gains.ki, "kd": self.gains.kd},
            "mass": self.box.mass,
            "wheel_radius": self.box.wheel_radius,
            "viscous_loss": self.box.viscous_loss,
            "latency": self.box.latency,
            "speeds": self.speeds,
            "headroom": self.headroom,
            "u_star": self.u_star,
            "load_reserve": self.load_reserve,
            "eps": sorted({c.eps for c in self.cells if c.feasible}),
            "step": self.step,
            "load": self.load,
            "rho": self.rho,
            "halving_time": self.halving_time,
            "transient_bound": self.transient_bound if self.feasible else math.nan,
            "speed_peak": self.speed_peak,
            "solver": self.solver,
            "solves": self.solves,
        }


def equilibrium_torque_range(
    box: UncertaintyBox, speeds: tuple[float, float]
) -> tuple[float, float]:
    """``u* = r_w (c_rr m g + b_v v)`` over the box and the set points, N.m.

    Every factor is non-negative, so the range comes from the lowest and the
    highest corner.  ``tanh(v / v_eps)`` is taken as 1 (set points well above
    ``v_eps``).
    """
    g = _NOMINAL.g
    lo = box.wheel_radius[0] * (
        box.rolling_resistance[0] * box.mass[0] * g + box.viscous_loss[0] * speeds[0]
    )
    hi = box.wheel_radius[1] * (
        box.rolling_resistance[1] * box.mass[1] * g + box.viscous_loss[1] * speeds[1]
    )
    return float(lo), float(hi)


def _b_range(box: UncertaintyBox) -> tuple[float, float]:
    """``b = 1 / (r_w m + 4 J_w / r_w)`` bounded by interval arithmetic over the box."""
    jw = box.wheel_inertia
    (m0, m1), (r0, r1) = box.mass, box.wheel_radius
    return 1.0 / (r1 * m1 + 4 * jw / r0), 1.0 / (r0 * m0 + 4 * jw / r1)


def _a_range(box: UncertaintyBox) -> tuple[float, float]:
    """``a = -b_v / m_eff`` over the box (monotone in each factor), 1/s."""
    jw = box.wheel_inertia
    (m0, m1), (r0, r1) = box.mass, box.wheel_radius
    me_lo, me_hi = m0 + 4 * jw / r1**2, m1 + 4 * jw / r0**2
    return -box.viscous_loss[1] / me_lo, -box.viscous_loss[0] / me_hi


def _gamma(a: float, h: float) -> float:
    return math.expm1(a * h) / a


def _gamma2(a: float, h: float, tau: float) -> float:
    return (math.exp(a * h) - math.exp(a * (h - tau))) / a


def _corner_data(
    gains: GainSet,
    a: tuple[float, float],
    b: tuple[float, float],
    lat: tuple[float, float],
    h: float,
    tf: float,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(A, B, KM)`` at every corner of ``(a_d, Gamma, gamma_2, b, K)`` (duplicates dropped)."""
    ad = sorted({math.exp(a[0] * h), math.exp(a[1] * h)})
    gam = sorted({_gamma(a[0], h), _gamma(a[1], h)})
    g2 = sorted({_gamma2(a[0], h, lat[0] * h), _gamma2(a[1], h, lat[1] * h)})
    bs = sorted(set(b))
    ks = {tuple(float(x) for x in k) for k in gains.vertices()}
    m = _regressor_map(h, tf)
    out = []
    for adv, gv, g2v, bv in itertools.product(ad, gam, g2, bs):
        g1, g2b = bv * (gv - g2v), bv * g2v
        bu = np.array([g1, 1.0, 0.0, 0.0, 0.0])
        for k in sorted(ks):
            a_cl = _closed_loop(k, adv, g1, g2b, h, tf)
            out.append((a_cl, bu, np.asarray(k) @ m))
    return out


def _step_directions(box: UncertaintyBox, gains: GainSet) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the set-point and load directions ``z`` (rows), unscaled."""
    pr = sorted(
        {box.viscous_loss[0] * box.wheel_radius[0], box.viscous_loss[1] * box.wheel_radius[1]}
    )
    iki = sorted({1.0 / gains.ki[0], 1.0 / gains.ki[1]})
    zs = np.array([[1.0, p, p * q, 0.0, 0.0] for p in pr for q in iki])
    zw = np.array([[0.0, 1.0, q, 0.0, 0.0] for q in iki])
    return zs, zw


def _solve_cell(
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    zs: np.ndarray,
    zw: np.ndarray,
    slab: float,
    eps: float,
    rho: float,
    solver: str,
) -> tuple[np.ndarray, float] | None:
    """``(P, tau)`` in scaled coordinates maximising the covered step, or None."""
    import cvxpy as cp

    t = np.diag(_SCALES)
    ti = np.diag(1.0 / _SCALES)
    p = cp.Variable((5, 5), symmetric=True)
    tau = cp.Variable(nonneg=True)
    s = cp.Variable()
    cons = [p >> _MARGIN * np.eye(5)]
    for a_cl, bu, km in data:
        a_s, b_s, k_s = ti @ a_cl @ t, (ti @ bu).reshape(5, 1), (km @ t).reshape(1, 5)
        big = cp.bmat(
            [
                [rho**2 * p, -(1 - eps) * tau * k_s.T, a_s.T @ p],
                [-(1 - eps) * tau * k_s, cp.reshape(2 * tau, (1, 1), order="C"), -b_s.T @ p],
                [p @ a_s, -p @ b_s, p],
            ]
        )
        cons.append(0.5 * (big + big.T) >> _MARGIN * np.eye(11))
        slab_m = cp.bmat([[p, k_s.T], [k_s, np.array([[slab**2]])]])
        cons.append(0.5 * (slab_m + slab_m.T) >> 0)
    for z in zs:
        zs_ = ti @ z
        cons.append(zs_ @ p @ zs_ <= s)
    prob = cp.Problem(cp.Minimize(s), cons)
    try:
        with warnings.catch_warnings():
            # an inaccurate answer is fine: the numpy recheck decides
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
    except cp.SolverError:
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or p.value is None:
        return None
    return np.asarray(p.value), float(tau.value if tau.value is not None else 0.0)


def _recheck(
    p_s: np.ndarray,
    tau: float,
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    slab: float,
    eps: float,
    rho: float,
) -> tuple[np.ndarray | None, float]:
    """numpy check of the LMIs; returns ``(P scaled to fit the slab, min eigenvalue)``."""
    t = np.diag(_SCALES)
    ti = np.diag(1.0 / _SCALES)
    p_s = 0.5 * (p_s + p_s.T)
    w = np.linalg.eigvalsh(p_s)
    worst = float(w[0])
    slab_ratio = 0.0
    pinv = np.linalg.inv(p_s) if w[0] > 0 else None
    for a_cl, bu, km in data:
        a_s, b_s, k_s = ti @ a_cl @ t, (ti @ bu).reshape(5, 1), (km @ t).reshape(1, 5)
        big = np.block(
            [
                [rho**2 * p_s, -(1 - eps) * tau * k_s.T, a_s.T @ p_s],
                [-(1 - eps) * tau * k_s, np.array([[2 * tau]]), -b_s.T @ p_s],
                [p_s @ a_s, -p_s @ b_s, p_s],
            ]
        )
        worst = min(worst, float(np.linalg.eigvalsh(0.5 * (big + big.T))[0]))
        if pinv is not None:
            slab_ratio = max(slab_ratio, float((k_s @ pinv @ k_s.T).item()) / slab**2)
    if worst < 0 or pinv is None:
        return None, worst
    # the decrease LMI is homogeneous in (P, tau): scaling P (and tau) up fits the slab exactly
    scale = max(slab_ratio, 1e-300)
    return p_s * scale, worst


def _cell(
    gains: GainSet,
    a: tuple[float, float],
    b: tuple[float, float],
    lat: tuple[float, float],
    box: UncertaintyBox,
    headroom: float,
    load_reserve: float,
    eps_values: Sequence[float],
    rho: float | None,
    solver: str,
    counter: list[int],
) -> CellCertificate:
    h = 1.0 / box.frame_rate[0]
    tf = box.derivative_time_constant[0]
    data = _corner_data(gains, a, b, lat, h, tf)
    zs, zw = _step_directions(box, gains)
    ti = np.diag(1.0 / _SCALES)
    best: CellCertificate | None = None
    last_eig = math.nan
    if rho is None:
        # the slowest corner loop's pole, decay rate (log) halved, then a fifth
        r_lin = max(float(np.max(np.abs(np.linalg.eigvals(a_cl)))) for a_cl, _, _ in data)
        rhos = [r_lin**0.5, r_lin**0.2] if r_lin < 1.0 else []
    else:
        rhos = [rho]
    for rho_try, eps in itertools.product(rhos, eps_values):
        if best is not None and rho_try != best.rho:
            break
        rho = rho_try
        slab = headroom / eps
        counter[0] += 1
        found = _solve_cell(data, zs, zw, slab, eps, rho, solver)
        if found is None:
            continue
        p_fit, last_eig = _recheck(found[0], found[1], data, slab, eps, rho)
        if p_fit is None:
            continue
        p = ti @ p_fit @ ti  # V = x' P x in unscaled coordinates
        step = 1.0 / math.sqrt(max(float(z @ p @ z) for z in zs))
        load = min(load_reserve, 1.0 / math.sqrt(max(float(z @ p @ z) for z in zw)))
        w = np.linalg.eigvalsh(p_fit)
        peak = math.sqrt(float(np.linalg.inv(p)[0, 0])) / step
        cert = CellCertificate(
            a, lat, True, eps, rho, step, load, float(w[-1] / w[0]), peak, last_eig, p
        )
        if best is None or cert.step > best.step:
            best = cert
    if best is not None:
        return best
    nan = math.nan
    rho_last = rhos[-1] if rhos else nan
    return CellCertificate(
        a, lat, False, nan, rho_last, nan, nan, nan, nan, last_eig, np.full((5, 5), np.nan)
    )


def invariant_ellipsoid(
    gains: GainSet,
    box: UncertaintyBox,
    *,
    u_min: float = -40.0,
    u_max: float = 20.0,
    speeds: tuple[float, float] = (0.5, 3.5),
    load_reserve: float = 2.0,
    rho: float | None = None,
    eps_values: Sequence[float] = (0.5, 0.3, 0.15),
    max_depth: int = 3,
    solver: str | None = None,
) -> EllipsoidCertificate:
    """Invariant ellipsoid of the saturated loop over a gain set and a plant box.

    Parameters
    ----------
    gains : GainSet
        Gains covered (every gain sequence inside them); its timing must be
        the box's (one frame rate and ``T_f``).
    box : UncertaintyBox
        Mass, wheel radius, losses, rolling resistance and latency (in
        ``[0, 1]`` frame); ``frame_rate`` and ``derivative_time_constant``
        must be single values.
    u_min, u_max : float
        Total torque limits, N.m.
    speeds : tuple of float
        Set points covered (the equilibrium torque's range), m/s.
    load_reserve : float
        Headroom kept back for load steps, N.m.
    rho : float, optional
        Decay of ``sqrt(V)`` per frame to certify (< 1).  Default per cell:
        ``r^0.5``, else ``r^0.2``, with ``r`` the largest spectral radius of
        the cell's corner loops (unsaturated): half, then a fifth, of the
        linear loop's slowest decay rate.
    eps_values : sequence of float
        Sector bounds tried per cell; the one covering the largest step is kept.
    max_depth : int
        Halvings of a failing cell (latency first, then the loss pole).
    solver : str, optional
        cvxpy solver (default Clarabel, else SCS).

    Returns
    -------
    EllipsoidCertificate
    """
    import cvxpy as cp

    if box.frame_rate[0] != box.frame_rate[1] or (
        box.derivative_time_constant[0] != box.derivative_time_constant[1]
    ):
        raise ValueError("invariant_ellipsoid: the box must fix one frame rate and one T_f")
    if not gains.matches(1.0 / box.frame_rate[0], box.derivative_time_constant[0]):
        raise ValueError("invariant_ellipsoid: the gain set's timing is not the box's")
    if gains.ki[0] <= 0:
        raise ValueError("invariant_ellipsoid: the gain set needs Ki low > 0 (integrator)")
    if box.latency[1] > 1.0:
        raise ValueError(f"invariant_ellipsoid: latency must be <= 1 frame, got {box.latency}")
    if rho is not None and not (0.0 < rho < 1.0):
        raise ValueError(f"invariant_ellipsoid: rho must be in (0, 1), got {rho!r}")
    if not eps_values or any(not (0.0 < e <= 1.0) for e in eps_values):
        raise ValueError(f"invariant_ellipsoid: eps_values must lie in (0, 1], got {eps_values!r}")
    if not (0.0 < speeds[0] <= speeds[1]):
        raise ValueError(f"invariant_ellipsoid: speeds must be 0 < low <= high, got {speeds!r}")
    u_lo, u_hi = equilibrium_torque_range(box, speeds)
    headroom = min(u_max - u_hi, u_lo - u_min) - load_reserve
    if headroom <= 0:
        raise ValueError(
            f"invariant_ellipsoid: no torque headroom: equilibrium torque {u_lo:.3g}-{u_hi:.3g} "
            f"N.m, limits [{u_min:g}, {u_max:g}], load reserve {load_reserve:g} N.m"
        )
    chosen = solver or ("CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS")
    b = _b_range(box)
    counter = [0]
    done: list[CellCertificate] = []
    todo = [(_a_range(box), box.latency, 0)]
    while todo:
        a, lat, depth = todo.pop(0)
        c = _cell(gains, a, b, lat, box, headroom, load_reserve, eps_values, rho, chosen, counter)
        if c.feasible or depth >= max_depth:
            done.append(c)
            continue
        if lat[1] > lat[0]:
            mid = 0.5 * (lat[0] + lat[1])
            todo += [(a, (lat[0], mid), depth + 1), (a, (mid, lat[1]), depth + 1)]
        elif a[1] > a[0]:
            mid = 0.5 * (a[0] + a[1])
            todo += [((a[0], mid), lat, depth + 1), ((mid, a[1]), lat, depth + 1)]
        else:
            done.append(c)
    return EllipsoidCertificate(
        feasible=all(c.feasible for c in done),
        cells=tuple(done),
        gains=gains,
        box=box,
        speeds=(float(speeds[0]), float(speeds[1])),
        headroom=float(headroom),
        u_star=(u_lo, u_hi),
        load_reserve=float(load_reserve),
        frame_period=1.0 / box.frame_rate[0],
        solver=chosen,
        solves=counter[0],
    )
