r"""What the speed loop's poles say about the Eq. 10 ratio reading.

The ratio reading of Eq. 10 (:func:`~gaavoid_cosim.experiments.metrics.paper_control_error`)
is the mean over frames ``t`` of ``|(r_t-1 - v_t) / e_t-1|``, ``e_t-1 = r_t-1 - v_t-1``,
``r = |v_ref|``, over the frames with ``|e_t-1| >= e_min`` (0.05 m/s).  This module
studies it on the *linear* speed loop: the PID of
:mod:`gaavoid_cosim.controllers.speed` with Table 4's gains, limits off, no
steering brake, around the plant's one-frame speed model

.. math::

    v_{t+1} = a\,v_t + b\,u_t,\qquad a = e^{-b_v h / m_{eff}},\qquad
    b = \frac{1 - a}{b_v\,r_w}\ \Bigl(\to \frac{h}{m_{eff}\,r_w}\ \text{as}\ b_v \to 0\Bigr),

the exact zero-order hold of ``m_eff dv/dt = u / r_w - b_v v`` (``u`` the total
torque, N.m; ``m_eff = m + 4 J_w / r_w^2``; the rolling resistance is a constant
force the integrator absorbs).  ``b`` is in m/s per N.m per frame; with
per-wheel gains the PID's output is a wheel torque and the loop sees ``4 b``.

Closed loop
-----------
With the PID's ``C(z) = (n_0 z^2 + n_1 z + n_2) / ((z - 1)(z - beta))``
(:func:`~gaavoid_cosim.controllers.speed.pid_discrete_coefficients`; per frame,
``beta = 0``), the characteristic polynomial is the monic cubic

.. math::  \chi_b(z) = (z - 1)(z - \beta)(z - a) + b\,(n_0 z^2 + n_1 z + n_2),

whose coefficients are affine in ``b``.  Jury's conditions for a monic cubic
``z^3 + A z^2 + B z + C`` (``chi(1) > 0``, ``chi(-1) < 0``, ``|C| < 1``,
``1 - C^2 > |C A - B|``) are then six polynomial inequalities of degree <= 2 in
``b``.  :func:`stable_set` solves them in exact rational arithmetic on the binary64
values of the inputs: roots of degree-1 conditions are exact, those of quadratics
are enclosed by integer square roots, and the sign of every condition between
consecutive roots is evaluated exactly at one rational point, so each interval it
reports is stable (or not) for all its points.  The same on ``chi_b(c z)`` decides
where every pole lies inside ``|z| < c``; bisection on ``c``
(:func:`certified_radius_floor`) gives a ``c`` with ``rho(b) >= c`` for every ``b``
of the window, certified, and a witness ``b`` with ``rho(b) < ceiling``, the
smallest radius tried at which one was found.

What follows for the ratio (proved in ``docs/fidelity.md``)
-----------------------------------------------------------
1. Over any stretch of ``n`` consecutive counted frames with the reference held
   constant, the numerator is ``e_t`` and, by the inequality of arithmetic and
   geometric means, the mean ratio is ``>= (|e_end| / |e_start|)^(1/n)`` (exact).
2. After a reference step from an equilibrium every closed-loop mode is excited
   (the sensitivity has no zero at a closed-loop pole), so
   ``limsup_n |e_n / e_0|^(1/n) = rho(b)``: on long counted stretches the mean
   cannot stay below the spectral radius.  This is asymptotic.
3. It does **not** hold for short stretches: the first frame after a step from
   an equilibrium leaves exactly ``|1 - b n_0|`` of the error, which is 0 at
   ``b = 1 / n_0`` inside the window.  :func:`guarded_step_mean` computes the
   metric of such a step with its guard, on a grid (computed, not certified).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np
from scipy.signal import lfilter

from gaavoid_cosim.controllers.speed import N_WHEELS, SpeedConfig, pid_discrete_coefficients
from gaavoid_cosim.core.paper_numbers import TABLE1, TABLE3, TABLE4
from gaavoid_cosim.experiments.metrics import DEFAULT_E_MIN
from plant_models.reference import ReferencePlantParams

__all__ = [
    "GAIN_BASES",
    "PID_TIME_FORMS",
    "FormBound",
    "PlantGain",
    "RatioBound",
    "RatioLoop",
    "StableInterval",
    "certified_radius_floor",
    "guarded_step_mean",
    "plant_frame_gain",
    "ratio_bound",
    "stable_set",
]

#: The PID's time bases (the ``pid_time`` reading option).
PID_TIME_FORMS = ("second", "frame")
#: What Table 4's gains are for (the ``gain_basis`` reading option): the factor on ``b``.
GAIN_BASES = {"total": 1.0, "per-wheel": float(N_WHEELS)}

#: Bits of the integer square roots that enclose the quadratic conditions' roots.
_SQRT_BITS = 96
#: Bisection steps of :func:`certified_radius_floor` (floor and ceiling 2^-30 apart at best).
_RADIUS_STEPS = 30


@dataclass(frozen=True)
class PlantGain:
    """The plant's one-frame speed model ``v_t+1 = a v_t + b u_t``.

    Attributes
    ----------
    a : float
        One-frame speed pole, dimensionless, in (0, 1].
    b : float
        Speed change per N.m of total torque per frame, m/s per N.m.
    r_w : float
        Wheel radius, m.
    m_eff : float
        Effective mass ``m + 4 J_w / r_w^2``, kg.
    """

    a: float
    b: float
    r_w: float
    m_eff: float


def plant_frame_gain(
    params: ReferencePlantParams | None = None, sample_time: float = 1.0 / 30.0
) -> PlantGain:
    """Exact zero-order-hold one-frame speed model of the reference plant (linear part).

    Parameters
    ----------
    params : ReferencePlantParams, optional
        The plant; None: its defaults (38 kg, ``r_w`` = 0.1 m, ``b_v`` = 4 N.s/m).
    sample_time : float
        Frame period ``h``, s, > 0.

    Returns
    -------
    PlantGain
        ``a = exp(-b_v h / m_eff)``, ``b = (1 - a) / (b_v r_w)`` (``h / (m_eff r_w)``
        when ``b_v = 0``).
    """
    if not (math.isfinite(sample_time) and sample_time > 0):
        raise ValueError(f"sample_time must be a finite time > 0 s, got {sample_time!r}")
    p = params or ReferencePlantParams()
    m_eff = p.m_eff
    if p.b_v > 0:
        a = math.exp(-p.b_v * sample_time / m_eff)
        b = -math.expm1(-p.b_v * sample_time / m_eff) / (p.b_v * p.r_w)
    else:
        a, b = 1.0, sample_time / (m_eff * p.r_w)
    return PlantGain(a=a, b=b, r_w=p.r_w, m_eff=m_eff)


@dataclass(frozen=True)
class RatioLoop:
    """The linear speed loop as a family in the one-frame gain ``b``.

    Parameters
    ----------
    pid_time : {"second", "frame"}
        The PID's time base: per second (backward-rectangle integral, derivative
        filtered over ``derivative_time_constant``) or per frame (sum and plain
        difference: ``Ki / h`` and ``Kd h`` in SI, no filter), as the reading option.
    kp, ki, kd : float
        Table 4's gains in the form's own units (N.m per m/s, per m/s per second or
        per frame, ...), >= 0.
    sample_time : float
        Frame period ``h``, s.
    derivative_time_constant : float
        ``T_f`` of the per-second form, s (the per-frame form has none).
    plant_pole : float
        ``a`` of the plant's one-frame model, in (0, 1].
    """

    pid_time: str = "second"
    kp: float = TABLE4["kp"]
    ki: float = TABLE4["ki"]
    kd: float = TABLE4["kd"]
    sample_time: float = 1.0 / 30.0
    derivative_time_constant: float = 0.1
    plant_pole: float = field(default_factory=lambda: plant_frame_gain().a)

    def __post_init__(self) -> None:
        if self.pid_time not in PID_TIME_FORMS:
            raise ValueError(
                f"RatioLoop.pid_time must be one of {PID_TIME_FORMS}, got {self.pid_time!r}"
            )
        for name in ("kp", "ki", "kd", "derivative_time_constant"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"RatioLoop.{name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ValueError(f"RatioLoop.sample_time must be > 0 s, got {self.sample_time!r}")
        if not (0.0 < self.plant_pole <= 1.0):
            raise ValueError(f"RatioLoop.plant_pole must lie in (0, 1], got {self.plant_pole!r}")

    def speed_config(self) -> SpeedConfig:
        """The SI-unit :class:`SpeedConfig` the co-simulation runs for this form."""
        h = self.sample_time
        if self.pid_time == "frame":
            return SpeedConfig(self.kp, self.ki / h, self.kd * h, h, 0.0)
        return SpeedConfig(self.kp, self.ki, self.kd, h, self.derivative_time_constant)

    def coefficients(self) -> tuple[tuple[float, float, float], float]:
        """``((n_0, n_1, n_2), beta)`` of ``C(z)``: N.m per m/s, dimensionless."""
        num, den = pid_discrete_coefficients(self.speed_config())
        return (float(num[0]), float(num[1]), float(num[2])), float(den[2])

    def characteristic(self, b: float) -> np.ndarray:
        """``chi_b``, descending powers of ``z`` (monic cubic)."""
        n, beta = self.coefficients()
        den = np.polymul(np.polymul([1.0, -1.0], [1.0, -beta]), [1.0, -self.plant_pole])
        return den + b * np.array([0.0, *n])

    def pole_moduli(self, b: float) -> np.ndarray:
        """Moduli of the closed-loop poles at ``b``, largest first."""
        return np.sort(np.abs(np.roots(self.characteristic(b))))[::-1]

    def step_error(self, b: float, frames: int) -> np.ndarray:
        """Error ``e_t / dr`` for ``t = 0 .. frames-1`` after a unit step from an equilibrium.

        The sensitivity ``(z-1)(z-beta)(z-a) / chi_b(z)`` driven by a unit step:
        ``e_0 = 1``, ``e_1 = 1 - b n_0``.
        """
        n, beta = self.coefficients()
        den = np.polymul(np.polymul([1.0, -1.0], [1.0, -beta]), [1.0, -self.plant_pole])
        return np.asarray(lfilter(den, self.characteristic(b), np.ones(int(frames))), dtype=float)


# ----------------------------------------------------------------------- exact part

_Poly = list[Fraction]  # ascending powers of b


def _mul(p: _Poly, q: _Poly) -> _Poly:
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, x in enumerate(p):
        for j, y in enumerate(q):
            out[i + j] += x * y
    return out


def _add(*ps: _Poly) -> _Poly:
    out = [Fraction(0)] * max(len(p) for p in ps)
    for p in ps:
        for i, x in enumerate(p):
            out[i] += x
    return out


def _neg(p: _Poly) -> _Poly:
    return [-x for x in p]


def _value(p: _Poly, b: Fraction) -> Fraction:
    acc = Fraction(0)
    for c in reversed(p):
        acc = acc * b + c
    return acc


def _jury(loop: RatioLoop, scale: Fraction) -> list[_Poly]:
    """Jury's conditions (each ``> 0``) for every pole of ``chi_b`` inside ``|z| < scale``."""
    n_f, beta_f = loop.coefficients()
    n = [Fraction(x) for x in n_f]
    beta, a = Fraction(beta_f), Fraction(loop.plant_pole)
    # (z - 1)(z - beta)(z - a) = z^3 + d2 z^2 + d1 z + d0
    d2, d1, d0 = -(1 + beta + a), beta + a + beta * a, -beta * a
    c = scale
    big_a = [d2 / c, n[0] / c]
    big_b = [d1 / c**2, n[1] / c**2]
    big_c = [d0 / c**3, n[2] / c**3]
    one = [Fraction(1)]
    cc = _mul(big_c, big_c)
    cross = _add(_mul(big_c, big_a), _neg(big_b))
    return [
        _add(one, big_a, big_b, big_c),  # chi(1) > 0
        _add(one, _neg(big_a), big_b, _neg(big_c)),  # -chi(-1) > 0
        _add(one, _neg(big_c)),  # C < 1
        _add(one, big_c),  # C > -1
        _add(one, _neg(cc), _neg(cross)),  # 1 - C^2 > C A - B
        _add(one, _neg(cc), cross),  # 1 - C^2 > -(C A - B)
    ]


def _sqrt_bracket(x: Fraction) -> tuple[Fraction, Fraction]:
    num = x.numerator * x.denominator  # sqrt(x) = sqrt(num) / denominator
    s = 1 << _SQRT_BITS
    r = math.isqrt(num * s * s)
    return Fraction(r, s * x.denominator), Fraction(r + 1, s * x.denominator)


def _roots(p: _Poly) -> list[tuple[Fraction, Fraction]]:
    """Brackets ``[lo, hi]`` of the real roots of ``p`` (degree <= 2; lo == hi when exact)."""
    while p and p[-1] == 0:
        p = p[:-1]
    if len(p) <= 1:
        return []
    if len(p) == 2:
        r = -p[0] / p[1]
        return [(r, r)]
    c0, c1, c2 = p
    disc = c1 * c1 - 4 * c2 * c0
    if disc < 0:
        return []
    if disc == 0:
        r = -c1 / (2 * c2)
        return [(r, r)]
    lo, hi = _sqrt_bracket(disc)
    out = []
    for sign in (-1, 1):
        ends = sorted(((-c1 + sign * lo) / (2 * c2), (-c1 + sign * hi) / (2 * c2)))
        out.append((ends[0], ends[1]))
    return out


@dataclass(frozen=True)
class StableInterval:
    """An open interval of ``b`` on which every condition holds, with bracketed ends.

    ``lo`` lies in ``[lo_bracket[0], lo_bracket[1]]``, ``hi`` in ``hi_bracket``;
    every ``b`` strictly between ``lo_bracket[1]`` and ``hi_bracket[0]`` is stable, m/s per N.m.
    """

    lo_bracket: tuple[Fraction, Fraction]
    hi_bracket: tuple[Fraction, Fraction]

    @property
    def lo(self) -> float:
        return float(self.lo_bracket[1])

    @property
    def hi(self) -> float:
        return float(self.hi_bracket[0])


def _classify(
    loop: RatioLoop, scale: Fraction
) -> tuple[list[StableInterval], list[tuple[Fraction, Fraction]]]:
    if scale <= 0:
        raise ValueError(f"scale must be > 0, got {scale!r}")
    conds = _jury(loop, scale)
    brackets = sorted(br for p in conds for br in _roots(p) if br[1] > 0)
    groups: list[list[Fraction]] = [[Fraction(0), Fraction(0)]]
    mixed = [False]  # a group holding brackets of different roots: a sliver may hide inside
    for lo, hi in brackets:
        lo = max(lo, Fraction(0))
        if lo <= groups[-1][1]:
            mixed[-1] = mixed[-1] or (lo, hi) != tuple(groups[-1])
            groups[-1][1] = max(groups[-1][1], hi)
        else:
            groups.append([lo, hi])
            mixed.append(False)
    out: list[StableInterval] = []
    for i, g in enumerate(groups):
        right = groups[i + 1][0] if i + 1 < len(groups) else None
        probe = (g[1] + right) / 2 if right is not None else g[1] + 1
        if all(_value(p, probe) > 0 for p in conds):
            if right is None:
                raise ArithmeticError("the stable set is unbounded in b; the loop model is wrong")
            out.append(StableInterval((g[0], g[1]), (right, groups[i + 1][1])))
    unresolved = [(g[0], g[1]) for g, m in zip(groups, mixed, strict=True) if m]
    return out, unresolved


def stable_set(loop: RatioLoop, scale: Fraction | float = 1) -> list[StableInterval]:
    """The ``b > 0`` at which every pole of ``chi_b`` lies in ``|z| < scale``, exactly.

    Parameters
    ----------
    loop : RatioLoop
    scale : Fraction or float
        Radius ``c`` > 0 (1: Schur stability).

    Returns
    -------
    list of StableInterval
        Maximal intervals between consecutive roots of the conditions, in order.
        Where root brackets of different roots overlap, the points inside the
        overlap are left out (never reported stable; :func:`certified_radius_floor`
        counts such an overlap as possibly stable).
    """
    return _classify(loop, Fraction(scale))[0]


def certified_radius_floor(
    loop: RatioLoop, window: StableInterval
) -> tuple[Fraction, Fraction, Fraction]:
    """A certified lower bound on the spectral radius over the open window.

    Returns
    -------
    floor : Fraction
        ``rho(b) >= floor`` for every ``b`` of the window: no ``b`` of it has all
        poles inside ``|z| < floor`` (by the exact classification of
        :func:`stable_set`, overlapping root brackets counted as possibly inside).
    ceiling : Fraction
        The smallest radius tried at which some ``b`` of the window was found,
        exactly, with every pole inside ``|z| < ceiling``: ``floor + 2^-30`` unless
        overlapping root brackets stopped the bisection short of a witness.
    witness : Fraction
        That ``b``, m/s per N.m.
    """
    lo, hi = Fraction(0), Fraction(1)
    found: tuple[Fraction, Fraction] | None = None  # (c, b)
    w_lo, w_hi = window.lo_bracket[0], window.hi_bracket[1]

    def inside(c: Fraction) -> tuple[bool, Fraction | None]:
        stable, unresolved = _classify(loop, c)
        for s in stable:
            a, b = max(s.lo_bracket[1], w_lo), min(s.hi_bracket[0], w_hi)
            if a < b:
                return True, (a + b) / 2
        hit = any(s.hi_bracket[1] > w_lo and s.lo_bracket[0] < w_hi for s in stable)
        hit = hit or any(g_hi > w_lo and g_lo < w_hi for g_lo, g_hi in unresolved)
        return hit, None

    for _ in range(_RADIUS_STEPS):
        mid = (lo + hi) / 2
        hit, b = inside(mid)
        if not hit:
            lo = mid
        else:
            hi = mid
            if b is not None:
                found = (mid, b)
    if found is None:
        raise ArithmeticError("no b of the window was found with all poles inside |z| < 1")
    return lo, found[0], found[1]


# ------------------------------------------------------------------- computed part


def guarded_step_mean(
    loop: RatioLoop, b: float, step: float, frames: int, e_min: float = DEFAULT_E_MIN
) -> tuple[float, int]:
    """The Eq. 10 ratio reading of a reference step from an equilibrium, with its guard.

    Parameters
    ----------
    loop : RatioLoop
    b : float
        One-frame gain seen by the PID's output, m/s per N.m.
    step : float
        Size of the reference step ``dr``, m/s (the error starts at ``dr``).
    frames : int
        Frames the reference is then held, >= 2.
    e_min : float
        The guard, m/s.

    Returns
    -------
    mean : float
        Mean of ``|e_t / e_t-1|`` over the frames with ``|e_t-1| >= e_min``; NaN if none.
    counted : int
        Frames counted.
    """
    if frames < 2 or not (math.isfinite(step) and step > 0):
        raise ValueError(f"need frames >= 2 and a step > 0 m/s, got {frames!r}, {step!r}")
    return _guarded(loop.step_error(b, frames) * step, e_min)


def _guarded(e: np.ndarray, e_min: float) -> tuple[float, int]:
    used = np.abs(e[:-1]) >= e_min
    if not used.any():
        return math.nan, 0
    return float(np.mean(np.abs(e[1:][used] / e[:-1][used]))), int(used.sum())


@dataclass(frozen=True)
class FormBound:
    """The ratio bound of one PID time base (see :func:`ratio_bound`).

    Attributes
    ----------
    loop : RatioLoop
    window : StableInterval
        The Schur-stable interval of ``b`` starting at 0 (certified), m/s per N.m.
    other_stable : int
        Further stable intervals at larger ``b`` (0 expected).
    radius_floor, radius_witness_b : float
        Certified ``min rho(b)`` over the window (to 2^-30) and the ``b`` near the minimum.
    deadbeat_b : float
        ``1 / n_0``: the first frame of a step from an equilibrium removes all the error.
    deadbeat_inside : bool
        Whether ``1 / n_0`` lies inside the window.
    excited : bool
        Certified: no closed-loop pole at any ``b > 0`` equals ``a`` or ``beta`` (``n(a)`` and
        ``n(beta)`` are nonzero, exactly), so a step from an equilibrium excites every pole
        except possibly one at 0.
    b, rho, rho2, first_ratio : numpy.ndarray
        The grid over the window and, per point, the largest and second pole
        moduli and ``|1 - b n_0|`` (computed).
    step_mean : dict of float to numpy.ndarray
        Per step size (m/s), the guarded ratio reading of that step, per grid point (computed).
    """

    loop: RatioLoop
    window: StableInterval
    other_stable: int
    radius_floor: float
    radius_witness_b: float
    deadbeat_b: float
    deadbeat_inside: bool
    excited: bool
    b: np.ndarray
    rho: np.ndarray
    rho2: np.ndarray
    first_ratio: np.ndarray
    step_mean: dict[float, np.ndarray]

    def min_step_mean(self, step: float) -> tuple[float, float]:
        """``(min over the grid of the guarded step reading, its b)`` for one step size."""
        vals = self.step_mean[step]
        k = int(np.nanargmin(vals))
        return float(vals[k]), float(self.b[k])


@dataclass(frozen=True)
class RatioBound:
    """What the poles say about the Eq. 10 ratio reading, both PID time bases.

    Attributes
    ----------
    forms : dict of str to FormBound
    plants : list of tuple
        ``(r_w m, gain basis, b seen by the PID m/s per N.m, in window per form,
        reading per form)`` for the plant's wheel radii of the reading option; the
        reading is ``{step m/s: guarded step reading}`` at that ``b`` (the plant's own
        ``a`` at that radius), empty when the form is unstable there.
    paper_range : tuple of float
        The lowest and highest Table 3 control error.
    steps : tuple of float
        The step sizes of :attr:`FormBound.step_mean`, m/s.
    frames, grid : int
        Frames each step is held (the run's length at 30 Hz) and grid points.
    """

    forms: dict[str, FormBound]
    plants: list[tuple[float, str, float, dict[str, bool], dict[str, dict[float, float]]]]
    paper_range: tuple[float, float]
    steps: tuple[float, ...]
    frames: int
    grid: int


def _excites_every_pole(loop: RatioLoop) -> bool:
    # A step from an equilibrium gives E(z) = z (z - beta)(z - a) / chi_b(z) per unit step;
    # chi_b(x) = b n(x) for x in {beta, a}, so no pole cancels when n(beta), n(a) != 0.
    n_f, beta_f = loop.coefficients()
    n = [Fraction(x) for x in n_f]
    return all(
        n[0] * x * x + n[1] * x + n[2] != 0 for x in (Fraction(beta_f), Fraction(loop.plant_pole))
    )


def _form(loop: RatioLoop, steps: Sequence[float], frames: int, grid: int) -> FormBound:
    stable = stable_set(loop)
    if not stable or stable[0].lo_bracket[0] != 0:
        raise ArithmeticError(f"the {loop.pid_time} loop is not stable for small b > 0")
    window = stable[0]
    floor, _, witness = certified_radius_floor(loop, window)
    bs = np.linspace(window.lo, window.hi, grid + 2)[1:-1]
    mods = np.array([loop.pole_moduli(float(b)) for b in bs])
    n0 = loop.coefficients()[0][0]
    unit = [loop.step_error(float(b), frames) for b in bs]
    means = {
        float(s): np.array([_guarded(e * float(s), DEFAULT_E_MIN)[0] for e in unit]) for s in steps
    }
    return FormBound(
        loop=loop,
        window=window,
        other_stable=len(stable) - 1,
        radius_floor=float(floor),
        radius_witness_b=float(witness),
        deadbeat_b=1.0 / n0,
        deadbeat_inside=window.lo < 1.0 / n0 < window.hi,
        excited=_excites_every_pole(loop),
        b=bs,
        rho=mods[:, 0],
        rho2=mods[:, 1],
        first_ratio=np.abs(1.0 - bs * n0),
        step_mean=means,
    )


def ratio_bound(
    params: ReferencePlantParams | None = None,
    *,
    steps: Sequence[float] = (0.1, 0.25, 0.5, 1.0, 2.0, float(TABLE1["v_max"])),  # type: ignore[arg-type]
    frames: int = 1800,
    grid: int = 400,
    wheel_radii: Sequence[float] = (0.05, 0.1, 0.2),
) -> RatioBound:
    """The stability windows, the certified pole floor and the computed step readings.

    Parameters
    ----------
    params : ReferencePlantParams, optional
        The plant whose one-frame pole ``a`` the loops use (``a`` hardly moves with
        ``r_w``: 0.99667 at 0.1 m, 0.99711 at 0.05 m); None: the reference plant.
    steps : sequence of float
        Reference step sizes, m/s, > 0 (default up to Table 1's v_max).
    frames : int
        Frames each step is held (1800: a 60 s run at 30 Hz), >= 2.
    grid : int
        Grid points over each window (interior), >= 2.
    wheel_radii : sequence of float
        Wheel radii, m, whose ``b`` the result places against the windows.

    Returns
    -------
    RatioBound
    """
    if frames < 2 or grid < 2:
        raise ValueError(f"frames and grid must be >= 2, got frames={frames!r}, grid={grid!r}")
    if not steps or any(not (math.isfinite(s) and s > 0) for s in steps):
        raise ValueError(f"steps must be speeds > 0 m/s, got {tuple(steps)!r}")
    p = params or ReferencePlantParams()
    gain = plant_frame_gain(p)
    forms = {
        form: _form(RatioLoop(pid_time=form, plant_pole=gain.a), steps, frames, grid)
        for form in PID_TIME_FORMS
    }
    plants = []
    for r_w in wheel_radii:
        g = plant_frame_gain(replace(p, r_w=float(r_w)))
        for basis, k in GAIN_BASES.items():
            b = k * g.b
            inside = {f: fb.window.lo < b < fb.window.hi for f, fb in forms.items()}
            readings = {
                f: {
                    float(s): guarded_step_mean(replace(fb.loop, plant_pole=g.a), b, s, frames)[0]
                    for s in steps
                }
                if inside[f]
                else {}
                for f, fb in forms.items()
            }
            plants.append((float(r_w), basis, b, inside, readings))
    errs = [v[0] for v in TABLE3.values()]
    return RatioBound(
        forms=forms,
        plants=plants,
        paper_range=(min(errs), max(errs)),
        steps=tuple(float(s) for s in steps),
        frames=int(frames),
        grid=int(grid),
    )
