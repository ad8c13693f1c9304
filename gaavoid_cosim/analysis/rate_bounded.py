r"""Certificates of the moving-gain speed loop that use the adaptation's rate bound.

A common ``P`` over the gain box ``Theta``
(:func:`gaavoid_cosim.analysis.robust.common_lyapunov`) allows the gains to
jump anywhere in ``Theta`` at every frame.  The projected law cannot: its step
is bounded, ``||(K_t - K_{t-1}) / sigma|| <= gamma |e^a_t| / (2 sqrt(c))``
(:func:`gaavoid_cosim.controllers.adaptation.step_bound`), so while the speed
error stays below ``e_max`` every gain moves at most
``delta_i = sigma_i gamma e_max / (2 sqrt(c))`` per frame (the Euclidean
bound implies the per-gain one).  This module certifies the loop under that
rate bound.

Parameter-dependent Lyapunov function
-------------------------------------
``V(x, theta) = x' P(theta) x`` with ``P`` affine in the gains,
``P(theta) = P_0 + sum_i n_i(theta) P_i`` (``n_i`` the gain normalised to
``[-1, 1]`` over ``Theta``).  With a slack matrix ``G`` (cvxpy) the decrease
condition for ``x_{k+1} = A(theta_k) x_k - B phi_k`` is::

    [ rho^2 P(theta)      -kappa tau C(theta)'   A(theta)' G'           ]
    [ -kappa tau C(theta)  2 tau                 -B' G'                 ]  >= 0
    [ G A(theta)          -G B                   G + G' - P(theta_+)    ]

(``G + G' - P_+ <= G P_+^-1 G'``, so it implies
``V(x_{k+1}, theta_+) <= rho^2 V(x_k, theta) - 2 tau phi (kappa y - phi)``).
Every entry is affine in ``theta`` and in ``theta_+`` jointly (``G`` is
constant, ``A`` and ``C = K M`` are affine in the gains), so it holds on the
whole polytope ``{(theta, theta_+): both in Theta, |theta_+ - theta| <=
delta}`` when it holds at its vertices: per gain the hexagon
``[lo, hi]^2 cut by |t_+ - t| <= delta`` (a square when ``delta`` spans the
interval), 6^3 = 216 vertices for three moving gains.  With the saturation
(``eps`` given) two more conditions at the 8 corners of ``Theta``:
``[[P(theta), C(theta)'], [C(theta), s^2]] >= 0`` (the ellipsoid
``E(theta) = {x' P(theta) x <= 1}`` in the slab ``|C(theta) x| <= s``, where
the deadzone is in its sector) and, always,
``[[P(theta), e_0], [e_0', e_max^2]] >= 0``: ``E(theta)`` lies in
``|v - r| <= e_max``, where the rate bound holds.  Without ``eps`` the
deadzone row is dropped (the unsaturated linear loop, homogeneous, so the
``e_max`` condition only sizes the covered set).

Why the rate bound holds along the way: from ``x_k`` in ``E(theta_k)``, the
decrease at ``theta_+ = theta_k`` (an admissible move) puts ``x_{k+1}`` in
``E(theta_k)``, so ``|v_{k+1} - r| <= e_max``, so the law's next step is
within ``delta``; the decrease at the actual ``theta_{k+1}`` then puts
``x_{k+1}`` in ``E(theta_{k+1})``.  Frames after a saturated output take no
step (the law's rule), which is inside the bound.

What is and is not covered
--------------------------
The state is the deviation from one equilibrium.  Moving ``K_p`` and ``K_d``
leave the equilibrium where it is (``e = d = 0`` there), so for a gain box
whose ``K_i`` is a point the certificate gives tracking: convergence to the
set point, saturation included when ``eps`` is given, for every gain sequence
of the law inside the box.  A moving ``K_i`` moves the integrator's
equilibrium ``u*/K_i`` when ``u* != 0``; that shift is not covered: for such a
box the statement is the decay of the deviation dynamics with the equilibrium
held (exact for ``u* = 0``).  The plant is one point or the corners of a box
of ``(a_d, Gamma, gamma_2, b)`` (every inequality is multi-affine in them for
a fixed vertex of the gain polytope).  Every solver answer is rechecked with
numpy eigenvalues at every vertex.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaavoid_cosim.analysis.certificates import _SCALES, equilibrium_torque_range
from gaavoid_cosim.analysis.robust import (
    PlantPoint,
    UncertaintyBox,
    _closed_loop,
    _regressor_map,
    plant_points,
)
from gaavoid_cosim.controllers.adaptation import GainSet, ProjectedGradientConfig

__all__ = [
    "GridCertificate",
    "RateBoundedCertificate",
    "grid_certificate",
    "rate_bound",
    "rate_bounded_certificate",
]

_MARGIN = 1e-7


def _sym(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + m.T)


@dataclass(frozen=True)
class RateBoundedCertificate:
    """A parameter-dependent Lyapunov function under a bounded gain rate.

    Attributes
    ----------
    feasible : bool
        Solved and rechecked with numpy at every vertex.
    gains : GainSet
        ``Theta``.
    delta : tuple of float
        Per-frame bound on each gain's move (gain units per frame).
    e_max : float
        Speed error bound under which the rate bound holds, m/s.
    eps : float or None
        Sector bound with the saturation; None for the unsaturated loop.
    rho : float
        Decay of ``sqrt(V)`` per frame.
    frame_period : float
        ``h``, s.
    vertices : int
        Matrix inequalities of the decrease condition.
    min_eig : float
        Smallest eigenvalue of the rechecked matrices.
    step : float
        With saturation: largest covered set-point step, m/s (NaN without).
    condition : float
        Largest ``cond P(theta)`` over the corners of ``Theta`` (scaled states).
    p : numpy.ndarray
        ``(P_0, P_1, P_2, P_3)`` in scaled coordinates, shape (4, 5, 5).
    """

    feasible: bool
    gains: GainSet
    delta: tuple[float, float, float]
    e_max: float
    eps: float | None
    rho: float
    frame_period: float
    vertices: int
    min_eig: float
    step: float
    condition: float
    p: np.ndarray = field(repr=False)

    @property
    def halving_time(self) -> float:
        """Time for ``V`` to halve at the certified decay, s."""
        if not (self.feasible and 0.0 < self.rho < 1.0):
            return math.nan
        return self.frame_period * math.log(2.0) / (-2.0 * math.log(self.rho))

    def p_of(self, gains: np.ndarray | tuple[float, float, float]) -> np.ndarray:
        """``P(theta)`` in scaled coordinates for gains inside ``Theta``."""
        return self.p[0] + sum(
            n * self.p[i + 1] for i, n in enumerate(_normalised(self.gains, gains))
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        g = self.gains
        return {
            "feasible": self.feasible,
            "gains": {"kp": g.kp, "ki": g.ki, "kd": g.kd},
            "delta": self.delta,
            "e_max": self.e_max,
            "eps": self.eps,
            "rho": self.rho,
            "halving_time": self.halving_time,
            "vertices": self.vertices,
            "min_eig": self.min_eig,
            "step": self.step,
            "condition": self.condition,
        }


def rate_bound(e_max: float, config: ProjectedGradientConfig | None = None) -> tuple[float, ...]:
    """Per-gain move bound per frame of the projected law while ``|e^a| <= e_max``.

    ``sigma_i gamma e_max / (2 sqrt(c))`` (gain units per frame), from
    :func:`~gaavoid_cosim.controllers.adaptation.step_bound`.
    """
    cfg = config or ProjectedGradientConfig()
    if not (math.isfinite(e_max) and e_max > 0):
        raise ValueError(f"rate_bound: e_max must be > 0 m/s, got {e_max!r}")
    step = cfg.gamma * e_max / (2.0 * math.sqrt(cfg.normaliser))
    return tuple(float(s * step) for s in cfg.scales)


def _normalised(gs: GainSet, gains: Any) -> list[float]:
    g = np.asarray(gains, dtype=float)
    out = []
    for i, (lo, hi) in enumerate((gs.kp, gs.ki, gs.kd)):
        out.append(0.0 if hi == lo else float(2.0 * (g[i] - lo) / (hi - lo) - 1.0))
    return out


def _pairs(lo: float, hi: float, d: float) -> list[tuple[float, float]]:
    """Vertices of ``{(t, t_+) in [lo, hi]^2 : |t_+ - t| <= d}``."""
    if hi == lo:
        return [(lo, lo)]
    if d >= hi - lo:
        return [(lo, lo), (lo, hi), (hi, lo), (hi, hi)]
    return [(lo, lo), (lo, lo + d), (hi - d, hi), (hi, hi), (hi, hi - d), (lo + d, lo)]


def _plants(
    plant: PlantPoint | list[tuple[float, float, float]],
) -> list[tuple[float, float, float]]:
    if isinstance(plant, PlantPoint):
        ad, g1, g2, _ = plant.coefficients()
        return [(ad, g1, g2)]
    return [tuple(float(x) for x in p) for p in plant]  # type: ignore[misc]


def _step_dirs(box: UncertaintyBox, th: Any, ti: np.ndarray) -> list[np.ndarray]:
    """Scaled set-point step directions at the corners of ``b_v r_w`` for gains ``th``."""
    prs = {box.viscous_loss[0] * box.wheel_radius[0], box.viscous_loss[1] * box.wheel_radius[1]}
    return [ti @ np.array([1.0, pr, pr / th[1], 0.0, 0.0]) for pr in sorted(prs)]


def rate_bounded_certificate(
    gains: GainSet,
    plant: PlantPoint | list[tuple[float, float, float]],
    *,
    e_max: float = 0.25,
    delta: tuple[float, float, float] | None = None,
    rho: float = 0.9999,
    eps: float | None = None,
    box: UncertaintyBox | None = None,
    u_limits: tuple[float, float] = (-40.0, 20.0),
    speeds: tuple[float, float] = (0.5, 3.5),
    load_reserve: float = 2.0,
    solver: str | None = None,
) -> RateBoundedCertificate:
    """Parameter-dependent Lyapunov function of the loop with rate-bounded gains.

    Parameters
    ----------
    gains : GainSet
        ``Theta``; timing ``h``, ``T_f`` as the plant's.
    plant : PlantPoint or list of (a_d, g_1, g_2)
        One plant, or the corner coefficients of a plant box (all with the
        gain set's frame period).
    e_max : float
        Speed error bound (m/s) under which the rate bound holds.
    delta : tuple of float, optional
        Per-frame gain moves; default :func:`rate_bound` of ``e_max`` with the
        projected law's default settings.
    rho : float
        Decay of ``sqrt(V)`` per frame to certify, in (0, 1).
    eps : float, optional
        Sector bound in (0, 1) with the torque saturation; None: unsaturated.
    box : UncertaintyBox, optional
        With ``eps``: the plant box whose rolling resistance, mass, radius and
        losses set the equilibrium torque range (the headroom); required then.
    u_limits : tuple of float
        Total torque limits ``(u_min, u_max)``, N.m.
    speeds : tuple of float
        Set points covered, m/s.
    load_reserve : float
        Headroom kept for load steps, N.m.
    solver : str, optional
        cvxpy solver (default Clarabel, else SCS).

    Returns
    -------
    RateBoundedCertificate
    """
    import cvxpy as cp

    if not (0.0 < rho < 1.0):
        raise ValueError(f"rate_bounded_certificate: rho must be in (0, 1), got {rho!r}")
    if gains.ki[0] <= 0:
        raise ValueError("rate_bounded_certificate: the gain set needs Ki low > 0")
    d = tuple(float(x) for x in (delta if delta is not None else rate_bound(e_max)))
    if len(d) != 3 or any(not (math.isfinite(x) and x >= 0) for x in d):
        raise ValueError(
            f"rate_bounded_certificate: delta must be three values >= 0, got {delta!r}"
        )
    if eps is not None:
        if not (0.0 < eps < 1.0):
            raise ValueError(f"rate_bounded_certificate: eps must lie in (0, 1), got {eps!r}")
        if box is None:
            raise ValueError("rate_bounded_certificate: eps needs the plant box (its headroom)")
    h, tf = gains.sample_time, gains.derivative_time_constant
    if isinstance(plant, PlantPoint) and not math.isclose(plant.h, h, rel_tol=1e-9):
        raise ValueError("rate_bounded_certificate: the plant's frame period is not the gains'")
    plants = _plants(plant)
    headroom = math.nan
    if eps is not None and box is not None:
        u_lo, u_hi = equilibrium_torque_range(box, speeds)
        headroom = min(u_limits[1] - u_hi, u_lo - u_limits[0]) - load_reserve
        if headroom <= 0:
            raise ValueError(
                f"rate_bounded_certificate: no torque headroom ({u_lo:.3g}-{u_hi:.3g} N.m "
                f"within {u_limits}, reserve {load_reserve:g} N.m)"
            )
    kappa = 1.0 - eps if eps is not None else 0.0
    slab = headroom / eps if eps is not None else math.nan
    t = np.diag(_SCALES)
    ti = np.diag(1.0 / _SCALES)
    m = _regressor_map(h, tf)
    chosen = solver or ("CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS")

    def mats(k: Any, pl: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = ti @ _closed_loop(k, pl[0], pl[1], pl[2], h, tf) @ t
        b = (ti @ np.array([pl[1], 1.0, 0.0, 0.0, 0.0])).reshape(5, 1)
        c = (np.asarray(k, dtype=float) @ m @ t).reshape(1, 5)
        return a, b, c

    ps = [cp.Variable((5, 5), symmetric=True) for _ in range(4)]
    g = cp.Variable((5, 5))
    tau = cp.Variable(nonneg=True)

    def p_of(th: Any, pp: Any) -> Any:
        return pp[0] + sum(n * pp[i + 1] for i, n in enumerate(_normalised(gains, th)))

    e0 = np.zeros((5, 1))
    e0[0, 0] = 1.0  # v in scaled units (scale 1 m/s)
    corners = [tuple(float(x) for x in v) for v in {tuple(v) for v in gains.vertices()}]
    cons = []
    for th in corners:
        pt = p_of(th, ps)
        cons.append(pt >> _MARGIN * np.eye(5))
        cons.append(cp.bmat([[pt, e0], [e0.T, np.array([[e_max**2]])]]) >> 0)
        if eps is not None:
            for pl in plants:
                c = mats(th, pl)[2]
                cons.append(cp.bmat([[pt, c.T], [c, np.array([[slab**2]])]]) >> 0)
    pair_sets = [
        _pairs(lo, hi, dd) for (lo, hi), dd in zip((gains.kp, gains.ki, gains.kd), d, strict=True)
    ]
    verts = [
        (tuple(v[0] for v in vv), tuple(v[1] for v in vv)) for vv in itertools.product(*pair_sets)
    ]

    def decrease(th: Any, thp: Any, pl: Any, pp: Any, gv: Any, tv: Any, bmat: Any) -> Any:
        a, b, c = mats(th, pl)
        pt, pn = p_of(th, pp), p_of(thp, pp)
        if eps is None:
            return bmat([[rho**2 * pt, a.T @ gv.T], [gv @ a, gv + gv.T - pn]])
        tcol = -kappa * tv * c.T
        return bmat(
            [
                [rho**2 * pt, tcol, a.T @ gv.T],
                [tcol.T, 2.0 * tv * np.ones((1, 1)), -b.T @ gv.T],
                [gv @ a, -gv @ b, gv + gv.T - pn],
            ]
        )

    n_dec = 0
    size = 10 if eps is None else 11
    for th, thp in verts:
        for pl in plants:
            blk = decrease(th, thp, pl, ps, g, tau, cp.bmat)
            cons.append(0.5 * (blk + blk.T) >> _MARGIN * np.eye(size))
            n_dec += 1
    objective: Any = 0
    if eps is not None and box is not None:
        # largest set-point step: z' P(theta) z small at the corners (z of each corner's K_i)
        top = cp.Variable()
        objective = top
        for th in corners:
            for z in _step_dirs(box, th, ti):
                cons.append(z @ p_of(th, ps) @ z <= top)
    prob = cp.Problem(cp.Minimize(objective), cons)
    nan = math.nan
    h_s = float(h)

    def out(
        ok: bool, worst: float, pv: np.ndarray, step: float, cond: float
    ) -> RateBoundedCertificate:
        return RateBoundedCertificate(
            ok, gains, (d[0], d[1], d[2]), float(e_max), eps, rho, h_s, n_dec, worst, step, cond, pv
        )

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # the numpy recheck decides
            prob.solve(solver=chosen)
    except cp.SolverError:
        return out(False, nan, np.full((4, 5, 5), nan), nan, nan)
    if prob.status not in ("optimal", "optimal_inaccurate") or ps[0].value is None:
        return out(False, nan, np.full((4, 5, 5), nan), nan, nan)
    pv = np.array([_sym(np.asarray(x.value)) for x in ps])
    gv = np.asarray(g.value)
    tv = float(max(tau.value or 0.0, 0.0))
    worst = math.inf
    conds = []
    for th in corners:
        pt = p_of(th, pv)
        w = np.linalg.eigvalsh(pt)
        conds.append(float(w[-1] / w[0]) if w[0] > 0 else math.inf)
        worst = min(worst, float(w[0]))
        em = np.block([[pt, e0], [e0.T, np.array([[e_max**2]])]])
        worst = min(worst, float(np.linalg.eigvalsh(em)[0]))
        if eps is not None:
            for pl in plants:
                c = mats(th, pl)[2]
                sm = np.block([[pt, c.T], [c, np.array([[slab**2]])]])
                worst = min(worst, float(np.linalg.eigvalsh(sm)[0]))
    for th, thp in verts:
        for pl in plants:
            blk = decrease(th, thp, pl, pv, gv, tv, np.block)
            worst = min(worst, float(np.linalg.eigvalsh(0.5 * (blk + blk.T))[0]))
    if worst < 0:
        return out(False, worst, pv, nan, nan)
    step = nan
    if eps is not None and box is not None and gains.ki[0] == gains.ki[1]:
        # z' P(theta) z is affine in theta for a fixed z (K_i fixed) and convex in z
        vals = [float(z @ p_of(th, pv) @ z) for th in corners for z in _step_dirs(box, th, ti)]
        step = 1.0 / math.sqrt(max(vals))
    return out(True, worst, pv, step, max(conds))


@dataclass(frozen=True)
class GridCertificate:
    """Rate-bounded certificates at the grid points of a plant box (unsaturated loop).

    Attributes
    ----------
    gains : GainSet
        ``Theta``.
    points : tuple of (float, float)
        ``(a, latency)`` grid points (loss pole 1/s, latency frames).
    certificates : tuple of RateBoundedCertificate
        One per point, each over the two extremes of ``b`` (fixed or varying).
    """

    gains: GainSet
    points: tuple[tuple[float, float], ...]
    certificates: tuple[RateBoundedCertificate, ...]

    @property
    def feasible(self) -> bool:
        """Every grid point certified."""
        return all(c.feasible for c in self.certificates)

    @property
    def failed(self) -> tuple[tuple[float, float], ...]:
        """Grid points without a certificate."""
        return tuple(
            p for p, c in zip(self.points, self.certificates, strict=True) if not c.feasible
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "feasible": self.feasible,
            "points": len(self.points),
            "failed": [list(p) for p in self.failed],
            "delta": self.certificates[0].delta if self.certificates else None,
            "rho": self.certificates[0].rho if self.certificates else None,
        }


def grid_certificate(
    gains: GainSet,
    box: UncertaintyBox,
    points: list[tuple[float, float]] | None = None,
    **kwargs: Any,
) -> GridCertificate:
    """:func:`rate_bounded_certificate` at grid points ``(a, latency)`` of ``box``.

    The grid is that of :func:`gaavoid_cosim.analysis.robust.common_lyapunov`
    (``box.points`` loss poles x the latency grid), each point with the two
    extremes of ``b``; ``points`` selects some of them.  Between grid points
    nothing is certified.  ``kwargs`` go to :func:`rate_bounded_certificate`
    (without ``eps``: the unsaturated loop).
    """
    if box.frame_rate[0] != box.frame_rate[1]:
        raise ValueError("grid_certificate: the box must fix one frame rate")
    h = 1.0 / box.frame_rate[0]
    pts = plant_points(box)
    a_vals = [p.a for p in pts]
    bs = (min(p.b for p in pts), max(p.b for p in pts))
    if points is None:
        a_grid = np.linspace(min(a_vals), max(a_vals), max(3, box.points))
        points = [(float(a), float(lam)) for a in a_grid for lam in box.grid("latency")]
    out = []
    for a, lam in points:
        tau = lam * h
        plants = [
            (
                math.exp(a * h),
                b * math.expm1(a * (h - tau)) / a,
                b * (math.exp(a * h) - math.exp(a * (h - tau))) / a,
            )
            for b in bs
        ]
        out.append(rate_bounded_certificate(gains, plants, **kwargs))
    return GridCertificate(gains, tuple(points), tuple(out))
