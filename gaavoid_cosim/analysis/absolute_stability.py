r"""A less conservative regional absolute-stability test of the saturated speed loop.

:func:`gaavoid_cosim.analysis.certificates.invariant_ellipsoid` uses a
quadratic ``V = x' P x`` and the sector of the deadzone only: the discrete
circle criterion in state-space form, made regional by a slab.  The torque
saturation is more than a sector nonlinearity: it is *monotone*, with slope
in ``[0, 1]``.  This module uses that, as the discrete Tsypkin and Jury-Lee
criteria do, in a Lyapunov form that also gives the region.

Loop transformation
-------------------
As in :mod:`~gaavoid_cosim.analysis.certificates`, in deviation coordinates
around a set point's equilibrium the applied torque is ``u* + y - phi(y)``
with ``y = C x`` (``C = K M``) the PID's command deviation and ``phi`` the
deadzone, so::

    x_{k+1} = A x_k - B phi(y_k),    A = A_0 + B C.

The integrator is inside ``A``, the loop closed with the full command, which
is asymptotically stable: this is the loop transformation that takes the
integrator out of the open loop.  ``phi`` has slope in ``[0, 1]`` everywhere
(0 inside the limits, 1 outside) and, wherever ``|y| <= s = c / eps`` (``c``
the symmetric headroom), lies in the sector ``[0, kappa]``, ``kappa = 1 - eps``.

Lur'e-Postnikov function with a slope multiplier
------------------------------------------------
``V(x) = xi' P xi`` with ``xi = (x, phi(C x))``: quadratic in the state *and*
the nonlinearity's output, the discrete analogue of the Lur'e-Postnikov
function behind the Popov and Tsypkin criteria.  With
``zeta = (x_k, phi_k, phi_{k+1})`` the S-procedure gives, for multipliers
``tau_0, tau_1, tau_2, lambda, mu >= 0`` (cvxpy):

1. decrease: ``V(x_{k+1}) - rho^2 V(x_k) + tau_1 S_k + tau_2 S_{k+1} +
   lambda S_slope <= 0`` with the sector forms
   ``S_j = phi_j (kappa y_j - phi_j) >= 0`` and the slope form
   ``S_slope = dphi (dy - dphi) >= 0`` (``dphi = phi_{k+1} - phi_k``,
   ``dy = y_{k+1} - y_k``), written with a Schur complement (``P > 0``) so
   that it is affine in the loop matrices;
2. positivity: ``xi' P xi - tau_0 S_k >= delta |x|^2``;
3. next slab: ``s^2 xi' P xi - (C x_{k+1})^2 - mu S_k >= 0`` (a Schur
   complement): from ``V <= 1`` with ``phi_k`` in its sector, the next command
   is inside the slab.

The region is ``Omega = {x : |C x| <= s, V(x) <= 1}``.  From ``x_k`` in
``Omega``, (3) puts ``y_{k+1}`` in the slab, so ``phi_{k+1}`` is in its sector,
and (1) gives ``V(x_{k+1}) <= rho^2 V(x_k) <= 1``: ``Omega`` is invariant and
``V`` decays by ``rho^2`` per frame, saturation included; (2) makes ``V``
positive definite, so the state converges to the equilibrium.  ``P``
restricted to ``(x, 0)`` with ``lambda = 0`` is the quadratic certificate
of :func:`~gaavoid_cosim.analysis.certificates.invariant_ellipsoid` (the
circle criterion): its ``P``, padded with zeros and a small ``phi^2`` term (its
inequalities hold with a margin), satisfies (1)-(3) with ``mu = s^2 tau``, so
every ``eps`` it certifies is certified here too (up to the solver's
accuracy); the report
compares the two at the same ``rho`` and ``eps``.  :func:`lure_region` with
``slope=False`` drops the slope multiplier (``lambda = 0``) to show what it
adds.  The slope multiplier uses the monotone slope-restricted property of
the saturation, the one the Tsypkin / Jury-Lee criteria use in the frequency
domain; the test here is the Lyapunov (state-space) form, not a frequency
sweep: what is proven is what the rechecked matrix inequalities prove.

Over a plant box
----------------
Every inequality is affine in ``(A, B)`` for fixed gains (``C`` fixed), and
``(A, B)`` are multi-affine in the plant's discrete coefficients (the
multipliers are one set for every corner, so no product of a multiplier and
a loop matrix varies)
(:mod:`~gaavoid_cosim.analysis.certificates`), so one ``P`` satisfying them
at the corners holds over the whole box of ``(a_d, Gamma, gamma_2, b)``, for
a plant fixed or varying from frame to frame inside it.  One cell, no
refinement.

What is covered
---------------
A set-point step ``dr`` starts at ``x_0 = -dr z`` (``z`` as in
:mod:`~gaavoid_cosim.analysis.certificates`); it is in ``Omega`` when
``dr |C z| <= s`` and ``V(x_0) <= 1``.  ``phi(y_0)`` is between ``0`` and
``kappa y_0`` and ``V`` is convex in it (``P > 0``), so checking both ends
bounds ``V(x_0)``.  Tracking: fixed gains, plant in the box, set points in
``speeds``; the integrator runs in saturated frames (``anti_windup="none"``);
the plant is linear (speeds well above ``v_eps``).  Gains that move are not
covered.  Every solver answer is rechecked with numpy eigenvalues; a
certificate counts only when the recheck passes.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaavoid_cosim.analysis.certificates import (
    _SCALES,
    _a_range,
    _b_range,
    _corner_data,
    _step_directions,
    equilibrium_torque_range,
)
from gaavoid_cosim.analysis.robust import UncertaintyBox
from gaavoid_cosim.controllers.adaptation import GainSet

__all__ = ["LureCertificate", "lure_region", "smallest_eps"]

#: Scale of ``phi`` (N.m): conditioning only.
_PHI_SCALE = 20.0

#: Margin of the solver's strict inequalities (scaled units); the recheck needs >= 0.
_MARGIN = 1e-7


@dataclass(frozen=True)
class LureCertificate:
    """Invariant region of the saturated loop from a Lur'e-Postnikov function.

    Attributes
    ----------
    feasible : bool
        The LMIs were solved and the numpy recheck passed.
    slope : bool
        The slope multiplier was used (False: sector multipliers only).
    eps : float
        Sector bound: the saturation keeps >= ``eps`` of the command.
    rho : float
        Decay of ``sqrt(V)`` per frame.
    slab : float
        ``s = c / eps``, N.m: the command deviation inside ``Omega``.
    step : float
        Largest covered set-point step, m/s.
    load : float
        Largest covered load-torque step, N.m (at most the load reserve).
    speed_peak : float
        Bound on ``|v - r|`` over ``Omega``, per m/s of covered step.
    min_eig : float
        Smallest eigenvalue of the rechecked matrices (>= 0 when feasible).
    headroom : float
        Symmetric torque headroom ``c``, N.m.
    frame_period : float
        ``h``, s.
    corners : int
        Plant corners in the LMI.
    p : numpy.ndarray
        ``P`` (6 x 6) on ``xi = (x, phi)`` in unscaled units.
    """

    feasible: bool
    slope: bool
    eps: float
    rho: float
    slab: float
    step: float
    load: float
    speed_peak: float
    min_eig: float
    headroom: float
    frame_period: float
    corners: int
    p: np.ndarray = field(repr=False)

    @property
    def halving_time(self) -> float:
        """Time for ``V`` to halve at the certified decay, s."""
        if not (self.feasible and 0.0 < self.rho < 1.0):
            return math.nan
        return self.frame_period * math.log(2.0) / (-2.0 * math.log(self.rho))

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "feasible": self.feasible,
            "slope": self.slope,
            "eps": self.eps,
            "rho": self.rho,
            "slab": self.slab,
            "step": self.step,
            "load": self.load,
            "speed_peak": self.speed_peak,
            "halving_time": self.halving_time,
            "min_eig": self.min_eig,
            "headroom": self.headroom,
            "corners": self.corners,
        }


def _sym(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)


def _forms(a: np.ndarray, b: np.ndarray, c: np.ndarray, kappa: float) -> dict[str, np.ndarray]:
    """The fixed matrices of one corner, scaled coordinates (``b`` column, ``c`` row)."""
    z51, z15 = np.zeros((5, 1)), np.zeros((1, 5))
    one, zero = np.ones((1, 1)), np.zeros((1, 1))
    e0 = np.block([[np.eye(5), z51, z51], [z15, one, zero]])  # zeta -> xi_k
    e1 = np.block([[a, -b, z51], [z15, zero, one]])  # zeta -> xi_{k+1}
    c0 = np.hstack([c, zero, zero])
    c1 = np.hstack([c @ a, -(c @ b), zero])
    f0 = np.hstack([z15, one, zero])
    f1 = np.hstack([z15, zero, one])
    ct = np.hstack([c, zero])
    ef = np.hstack([z15, one])
    return {
        "e0": e0,
        "e1": e1,
        "sk": _sym(f0.T @ (kappa * c0 - f0)),
        "sk1": _sym(f1.T @ (kappa * c1 - f1)),
        "slope": _sym((f1 - f0).T @ ((c1 - c0) - (f1 - f0))),
        "skx": _sym(ef.T @ (kappa * ct - ef)),
        "r": np.hstack([c @ a, -(c @ b)]).reshape(6, 1),
    }


def _lmis(
    p: Any, mult: dict[str, Any], f: dict[str, np.ndarray], rho: float, slab: float, bmat: Any
) -> tuple[Any, Any, Any]:
    """(decrease, positivity, next slab) matrices (cvxpy or numpy, by ``bmat``)."""
    s_terms = mult["t1"] * f["sk"] + mult["t2"] * f["sk1"] + mult["lam"] * f["slope"]
    e0, e1 = f["e0"], f["e1"]
    dec = bmat([[rho**2 * (e0.T @ p @ e0) - s_terms, e1.T @ p], [p @ e1, p]])
    pos = p - mult["t0"] * f["skx"]
    nxt = bmat([[p - mult["mu"] * f["skx"], f["r"]], [f["r"].T, np.array([[slab**2]])]])
    return dec, pos, nxt


def _directions(zs: np.ndarray, c: np.ndarray, kappa: float, ti: np.ndarray) -> list[np.ndarray]:
    """``xi_0`` per unit step at both ends of ``phi(y_0)`` (scaled)."""
    out = []
    for z in zs:
        zz = ti @ z
        y0 = float((c @ zz).item())
        for ph in (0.0, kappa * y0):
            out.append(np.r_[zz, ph])
    return out


def lure_region(
    gains: GainSet,
    box: UncertaintyBox,
    *,
    eps: float,
    rho: float | None = None,
    slope: bool = True,
    u_min: float = -40.0,
    u_max: float = 20.0,
    speeds: tuple[float, float] = (0.5, 3.5),
    load_reserve: float = 2.0,
    solver: str | None = None,
) -> LureCertificate:
    """Invariant region of the saturated loop for fixed gains over a plant box (one cell).

    Parameters
    ----------
    gains : GainSet
        A point (``low == high``) with the box's timing.
    box : UncertaintyBox
        Plant ranges; one frame rate and ``T_f``, latency <= 1 frame.
    eps : float
        Sector bound in (0, 1): the saturation keeps >= ``eps`` of the command.
    rho : float, optional
        Decay of ``sqrt(V)`` per frame (< 1); default ``r^0.5`` with ``r``
        the largest spectral radius of the corner loops (as
        :func:`~gaavoid_cosim.analysis.certificates.invariant_ellipsoid`).
    slope : bool
        Use the slope multiplier (False: the sector multipliers only).
    u_min, u_max : float
        Total torque limits, N.m.
    speeds : tuple of float
        Set points covered, m/s.
    load_reserve : float
        Headroom kept for load steps, N.m.
    solver : str, optional
        cvxpy solver (default Clarabel, else SCS).

    Returns
    -------
    LureCertificate
    """
    import cvxpy as cp

    if box.frame_rate[0] != box.frame_rate[1] or (
        box.derivative_time_constant[0] != box.derivative_time_constant[1]
    ):
        raise ValueError("lure_region: the box must fix one frame rate and one T_f")
    if not gains.matches(1.0 / box.frame_rate[0], box.derivative_time_constant[0]):
        raise ValueError("lure_region: the gain set's timing is not the box's")
    if np.any(gains.low != gains.high):
        raise ValueError(f"lure_region: the gains must be a point (fixed gains), got {gains}")
    if gains.ki[0] <= 0:
        raise ValueError("lure_region: Ki must be > 0 (integrator)")
    if box.latency[1] > 1.0:
        raise ValueError(f"lure_region: latency must be <= 1 frame, got {box.latency}")
    if not (0.0 < eps < 1.0):
        raise ValueError(f"lure_region: eps must lie in (0, 1), got {eps!r}")
    if rho is not None and not (0.0 < rho < 1.0):
        raise ValueError(f"lure_region: rho must be in (0, 1), got {rho!r}")
    if not (0.0 < speeds[0] <= speeds[1]):
        raise ValueError(f"lure_region: speeds must be 0 < low <= high m/s, got {speeds!r}")
    u_lo, u_hi = equilibrium_torque_range(box, speeds)
    headroom = min(u_max - u_hi, u_lo - u_min) - load_reserve
    if headroom <= 0:
        raise ValueError(
            f"lure_region: no torque headroom: equilibrium torque {u_lo:.3g}-{u_hi:.3g} N.m, "
            f"limits [{u_min:g}, {u_max:g}], load reserve {load_reserve:g} N.m"
        )
    h = 1.0 / box.frame_rate[0]
    tf = box.derivative_time_constant[0]
    data = _corner_data(gains, _a_range(box), _b_range(box), box.latency, h, tf)
    if rho is None:
        r_lin = max(float(np.max(np.abs(np.linalg.eigvals(a)))) for a, _, _ in data)
        rho = r_lin**0.5
    kappa = 1.0 - eps
    slab = headroom / eps
    t = np.diag(_SCALES)
    ti = np.diag(1.0 / _SCALES)
    km = data[0][2]
    c_s = (km @ t).reshape(1, 5) / _PHI_SCALE
    slab_s = slab / _PHI_SCALE
    forms = [
        _forms(ti @ a @ t, (ti @ bu).reshape(5, 1) * _PHI_SCALE, c_s, kappa) for a, bu, _ in data
    ]
    zs, zw = _step_directions(box, gains)
    dirs = _directions(zs, c_s, kappa, ti)
    ymax = max(abs(float(km @ z)) for z in zs)
    chosen = solver or ("CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS")

    p = cp.Variable((6, 6), symmetric=True)
    top = cp.Variable()
    cons = [p >> _MARGIN * np.eye(6)]
    # one set of multipliers for every corner: the inequalities are then affine in (A, B),
    # which is what makes the corners cover the box (products tau * A would not be)
    m = {k: cp.Variable(nonneg=True) for k in ("t0", "t1", "t2", "lam", "mu")}
    if not slope:
        cons += [m["lam"] == 0]
    for f in forms:
        dec, pos, nxt = _lmis(p, m, f, rho, slab_s, cp.bmat)
        cons += [
            0.5 * (dec + dec.T) >> _MARGIN * np.eye(13),
            0.5 * (pos + pos.T) >> _MARGIN * np.diag([1.0] * 5 + [0.0]),
            0.5 * (nxt + nxt.T) >> _MARGIN * np.eye(7),
        ]
    cons += [xi @ p @ xi <= top for xi in dirs]
    prob = cp.Problem(cp.Minimize(top), cons)
    nan = math.nan
    fail = LureCertificate(
        False,
        slope,
        eps,
        rho,
        slab,
        nan,
        nan,
        nan,
        nan,
        headroom,
        h,
        len(data),
        np.full((6, 6), nan),
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the numpy recheck decides
            prob.solve(solver=chosen)
    except cp.SolverError:
        return fail
    if prob.status not in ("optimal", "optimal_inaccurate") or p.value is None:
        return fail
    pv = _sym(np.asarray(p.value))
    worst = float(np.linalg.eigvalsh(pv)[0])
    mv = {k: max(float(np.asarray(v.value)), 0.0) for k, v in m.items()}
    if not slope:
        mv["lam"] = 0.0
    for f in forms:
        dec, pos, nxt = _lmis(pv, mv, f, rho, slab_s, np.block)
        pos = pos - _MARGIN * np.diag([1.0] * 5 + [0.0])
        worst = min(worst, *(float(np.linalg.eigvalsh(_sym(x))[0]) for x in (dec, pos, nxt)))
    if worst < 0:
        return LureCertificate(
            False,
            slope,
            eps,
            rho,
            slab,
            nan,
            nan,
            nan,
            worst,
            headroom,
            h,
            len(data),
            np.full((6, 6), nan),
        )
    v0 = max(float(xi @ pv @ xi) for xi in dirs)
    step = min(1.0 / math.sqrt(v0), slab / ymax)
    wdirs = _directions(zw, c_s, kappa, ti)
    wmax = max(abs(float(km @ z)) for z in zw)
    load = min(load_reserve, 1.0 / math.sqrt(max(float(xi @ pv @ xi) for xi in wdirs)), slab / wmax)
    peak = _speed_bound(pv, forms[0]["skx"]) / step
    scale = np.diag(np.r_[1.0 / _SCALES, 1.0 / _PHI_SCALE])
    return LureCertificate(
        True,
        slope,
        eps,
        rho,
        slab,
        step,
        float(load),
        peak,
        worst,
        headroom,
        h,
        len(data),
        scale @ pv @ scale,
    )


def _speed_bound(pv: np.ndarray, skx: np.ndarray, n: int = 200) -> float:
    """Bound on ``|v|`` over ``{xi' P xi <= 1, phi in its sector}`` (scaled; v's scale is 1).

    For ``m >= 0`` with ``Q = P - m S > 0`` the set lies in ``{xi' Q xi <= 1}``
    (``S >= 0`` on the sector), where ``|v| <= sqrt(Q^-1[0, 0])``; the best
    ``m`` of a grid up to the largest keeping ``Q > 0`` is taken (any ``m``
    gives a valid bound).
    """
    best = math.sqrt(float(np.linalg.inv(pv)[0, 0]))
    w, v = np.linalg.eigh(pv)
    isq = v @ np.diag(w**-0.5) @ v.T
    top = float(np.linalg.eigvalsh(isq @ skx @ isq)[-1])
    if top <= 0:
        return best
    for m in np.linspace(0.0, 1.0 / top, n, endpoint=False)[1:]:
        q = pv - m * skx
        if np.linalg.eigvalsh(q)[0] <= 0:
            break
        best = min(best, math.sqrt(float(np.linalg.inv(q)[0, 0])))
    return best


def smallest_eps(
    gains: GainSet,
    box: UncertaintyBox,
    eps_values: Sequence[float],
    **kwargs: Any,
) -> LureCertificate:
    """The first certified region over ``eps_values`` (tried in order; smallest first).

    Returns the last failure when none is certified.  ``kwargs`` go to
    :func:`lure_region`.
    """
    if not eps_values:
        raise ValueError("smallest_eps: eps_values is empty")
    last: LureCertificate | None = None
    for e in eps_values:
        last = lure_region(gains, box, eps=float(e), **kwargs)
        if last.feasible:
            return last
    assert last is not None
    return last
