r"""Robust margins of the speed loop over the plant's uncertainty, and certified gain sets.

The paper fixes the robot's mass (38 kg) and nothing else that the speed loop
depends on.  This module evaluates the discrete speed loop of
:mod:`gaavoid_cosim.analysis.loops` over an :class:`UncertaintyBox`:

* plant: mass ``m`` (kg), wheel radius ``r_w`` (m), viscous loss ``b_v``
  (N.s/m) -- the linear speed dynamics are ``a = -b_v / m_eff`` (1/s) and
  ``b = 1 / (r_w m_eff)`` ((m/s^2)/(N.m)) with ``m_eff = m + 4 J_w / r_w^2``;
  the rolling resistance ``c_rr`` only shifts the equilibrium torque (it
  matters for the saturation headroom, :mod:`.saturation`, not for the loop);
* latency ``lambda h`` between the controller's output and the plant, ``lambda``
  in frames (0 = as co-simulated);
* controller timing: frame rate ``1/h`` (Hz) and derivative filter ``T_f`` (s).
  These are known to the controller; they are in the box because the paper
  does not give them, and a fixed gain set is judged over them.

Plant with latency
------------------
With the torque ``u_k`` held over a frame and applied ``tau = lambda h`` later
(``0 <= lambda <= 1``), the exact discretisation of ``dv/dt = a v + b u`` is::

    v_{k+1} = a_d v_k + g_1 u_k + g_2 u_{k-1},
    g_1 = b (e^{a (h - tau)} - 1) / a,   g_2 = b (e^{a h} - e^{a (h - tau)}) / a

so ``P(z) = (g_1 z + g_2) / (z (z - a_d))`` (``lambda = 0``: the ZOH plant of
:mod:`.loops`; ``lambda = 1``: one extra frame).  Whole frames beyond one are
a further ``z^-n``.  :func:`loop_response` evaluates ``L = C P`` on the unit
circle vectorised over plant points; :func:`closed_loop_matrix` builds the
same loop as a state-space matrix with ``scipy.linalg.expm`` (the
independent route used for the cross-checks and the Lyapunov certificate).

Certified gain sets
-------------------
:func:`certify_gain_set` checks a box ``Theta`` of gains for the projected
adaptation law (:mod:`gaavoid_cosim.controllers.adaptation`): the worst Ms over
a grid of ``Theta`` times the plant box, a seeded random sample refined with
:func:`gaavoid_cosim.analysis.loops.loop_margins`, and a common quadratic
Lyapunov function ``V = x' P x`` over the vertices of ``Theta`` and of the
input gain ``b`` at every grid point of ``(a, lambda)`` (an LMI solved with
cvxpy).  The closed-loop matrix is affine in each of ``b, K_p, K_i, K_d``, so
it lies in the convex hull of its values at those vertices, and
``A' P A - rho^2 P <= 0`` (affine in ``A`` after a Schur complement) holds on
the whole hull: the unsaturated loop decays at least as ``rho^k`` for gains
that vary arbitrarily inside ``Theta`` and any fixed or varying ``b`` in its
range, at the gridded ``(a, lambda)`` only (between grid points nothing is
certified).  The Ms checks are measurements on the grid and the samples, not
bounds (:func:`gaavoid_cosim.analysis.ms_bound.certified_ms` bounds Ms over the
continuous plant box for one gain triple).  cvxpy is the optional ``lmi``
extra; :func:`lmi_available` says whether it is installed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from gaavoid_cosim.controllers.adaptation import GainSet
from plant_models.reference import ReferencePlantParams

__all__ = [
    "FULL_BOX",
    "PLANT_BOX",
    "LyapunovCertificate",
    "PlantPoint",
    "RobustMargins",
    "UncertaintyBox",
    "certify_gain_set",
    "closed_loop_matrix",
    "common_lyapunov",
    "design_gain_set",
    "frame_rate_limit",
    "gain_set_worst_ms",
    "latency_limit",
    "lmi_available",
    "loop_response",
    "noise_sensitivity",
    "plant_points",
    "robust_margins",
    "spectral_radius",
    "worst_ms_over_gains",
]

_NOMINAL = ReferencePlantParams()


def _range(name: str, value: tuple[float, float], positive: bool = True) -> tuple[float, float]:
    lo, hi = (float(x) for x in value)
    ok = math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 if positive else lo >= 0)
    if not ok:
        raise ValueError(
            f"UncertaintyBox.{name} must be (low, high) with {'0 <' if positive else '0 <='} "
            f"low <= high, got {value!r}"
        )
    return lo, hi


@dataclass(frozen=True)
class UncertaintyBox:
    """Ranges of what the speed loop depends on and the paper does not pin down.

    Parameters
    ----------
    mass : tuple of float
        Robot mass, kg (paper: 38; 30 is a lighter build, 60 carries a 22 kg load).
    wheel_radius : tuple of float
        m (0.1 +- 10 %: tyre wear and pressure).
    viscous_loss : tuple of float
        ``b_v``, N.s/m (4 halved or doubled: drive-line friction is rarely known
        better).
    rolling_resistance : tuple of float
        ``c_rr`` (0.015 halved or doubled); enters only the equilibrium torque.
    latency : tuple of float
        Delay of the torque after the frame it was computed in, frames.
    frame_rate : tuple of float
        Controller frame rate, Hz.
    derivative_time_constant : tuple of float
        ``T_f`` of the PID's derivative filter, s.
    wheel_inertia : float
        ``J_w`` of one wheel, kg.m^2 (not varied).
    points : int
        Grid points per plant range (mass, wheel radius, viscous loss; >= 2).
    latency_points : int
        Grid points of the latency range (>= 2).
    frame_rates : tuple of float, optional
        Frame rates of the grid, Hz; default ``(15, 20, 30, 45, 60)`` clipped to
        the range (or its one value).
    tf_points : int
        Grid points of the ``T_f`` range.
    """

    mass: tuple[float, float] = (30.0, 60.0)
    wheel_radius: tuple[float, float] = (0.09, 0.11)
    viscous_loss: tuple[float, float] = (2.0, 8.0)
    rolling_resistance: tuple[float, float] = (0.0075, 0.03)
    latency: tuple[float, float] = (0.0, 1.0)
    frame_rate: tuple[float, float] = (15.0, 60.0)
    derivative_time_constant: tuple[float, float] = (1.0 / 30.0, 0.2)
    wheel_inertia: float = _NOMINAL.J_w
    points: int = 3
    latency_points: int = 5
    frame_rates: tuple[float, ...] | None = None
    tf_points: int = 3

    def __post_init__(self) -> None:
        for name in ("mass", "wheel_radius", "frame_rate", "derivative_time_constant"):
            object.__setattr__(self, name, _range(name, getattr(self, name)))
        for name in ("viscous_loss", "rolling_resistance", "latency"):
            object.__setattr__(self, name, _range(name, getattr(self, name), positive=False))
        if self.viscous_loss[0] <= 0:
            raise ValueError(
                f"UncertaintyBox.viscous_loss must be > 0 N.s/m, got {self.viscous_loss!r}"
            )
        if not (math.isfinite(self.wheel_inertia) and self.wheel_inertia >= 0):
            raise ValueError(
                f"UncertaintyBox.wheel_inertia must be >= 0, got {self.wheel_inertia!r}"
            )
        for name in ("points", "latency_points", "tf_points"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 2:
                raise ValueError(f"UncertaintyBox.{name} must be an integer >= 2, got {value!r}")
        if self.frame_rates is not None:
            rates = tuple(float(x) for x in self.frame_rates)
            lo, hi = self.frame_rate
            if not rates or any(not (lo <= r <= hi) for r in rates):
                raise ValueError(
                    f"UncertaintyBox.frame_rates must lie in frame_rate {self.frame_rate}, "
                    f"got {self.frame_rates!r}"
                )
            object.__setattr__(self, "frame_rates", rates)

    def with_timing(self, frame_rate: float, derivative_time_constant: float) -> UncertaintyBox:
        """The same plant ranges with the controller timing fixed (the plant-side box)."""
        from dataclasses import replace

        return replace(
            self,
            frame_rate=(frame_rate, frame_rate),
            derivative_time_constant=(derivative_time_constant, derivative_time_constant),
            frame_rates=None,
        )

    def grid(self, name: str) -> np.ndarray:
        """Grid values of one range (``name`` as the field)."""
        lo, hi = getattr(self, name)
        if lo == hi:
            return np.array([lo])
        if name == "latency":
            return np.linspace(lo, hi, self.latency_points)
        if name == "frame_rate":
            default = (15.0, 20.0, 30.0, 45.0, 60.0)
            rates = self.frame_rates or tuple(r for r in default if lo <= r <= hi)
            return np.unique(np.r_[lo, rates, hi])
        if name == "derivative_time_constant":
            return np.linspace(lo, hi, self.tf_points)
        return np.linspace(lo, hi, self.points)

    def describe(self) -> list[tuple[str, str, str]]:
        """``(quantity, range, grid)`` rows for a report table."""
        rows = []
        units = {
            "mass": "kg",
            "wheel_radius": "m",
            "viscous_loss": "N.s/m",
            "rolling_resistance": "-",
            "latency": "frames",
            "frame_rate": "Hz",
            "derivative_time_constant": "s",
        }
        for name, unit in units.items():
            lo, hi = getattr(self, name)
            g = self.grid(name) if name != "rolling_resistance" else np.array([lo, hi])
            rows.append(
                (
                    f"{name.replace('_', ' ')} ({unit})",
                    f"{lo:.4g} - {hi:.4g}",
                    ", ".join(f"{x:.4g}" for x in g),
                )
            )
        return rows


#: The box of the report: plant ranges and controller timings (see :class:`UncertaintyBox`).
FULL_BOX = UncertaintyBox()

#: The plant-side box at the stack's timing (30 Hz, ``T_f = 0.1`` s): what the
#: controller cannot know.  The projected law's gain set is certified over it.
PLANT_BOX = FULL_BOX.with_timing(30.0, 0.1)


@dataclass(frozen=True)
class PlantPoint:
    """One point of the box with its discrete plant coefficients.

    Attributes
    ----------
    mass, wheel_radius, viscous_loss : float
        kg, m, N.s/m.
    latency : float
        Frames (any value >= 0; whole frames beyond one add ``z^-1`` each).
    frame_rate, derivative_time_constant : float
        Hz, s.
    a, b : float
        ``df/dv`` (1/s) and ``df/du`` ((m/s^2)/(N.m)).
    """

    mass: float
    wheel_radius: float
    viscous_loss: float
    latency: float
    frame_rate: float
    derivative_time_constant: float
    a: float = field(init=False)
    b: float = field(init=False)
    _coefficients: tuple[float, float, float, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        m_eff = self.mass + 4.0 * _NOMINAL.J_w / self.wheel_radius**2
        object.__setattr__(self, "a", -self.viscous_loss / m_eff)
        object.__setattr__(self, "b", 1.0 / (self.wheel_radius * m_eff))
        object.__setattr__(self, "_coefficients", self._discretise())

    @property
    def h(self) -> float:
        """Frame period, s."""
        return 1.0 / self.frame_rate

    def coefficients(self) -> tuple[float, float, float, int]:
        """``(a_d, g_1, g_2, n)``: ``P(z) = (g_1 z + g_2) / (z^(n+1) (z - a_d))``."""
        return self._coefficients

    def _discretise(self) -> tuple[float, float, float, int]:
        h, a, b = self.h, self.a, self.b
        whole = int(math.floor(self.latency))
        frac = self.latency - whole
        if whole >= 1 and frac == 0.0:
            whole, frac = whole - 1, 1.0
        tau = frac * h
        ad = math.exp(a * h)
        g1 = b * math.expm1(a * (h - tau)) / a
        g2 = b * (math.exp(a * h) - math.exp(a * (h - tau))) / a
        return ad, g1, g2, whole

    def as_dict(self) -> dict[str, float]:
        """The box coordinates, for tables."""
        return {
            "mass": float(self.mass),
            "wheel_radius": float(self.wheel_radius),
            "viscous_loss": float(self.viscous_loss),
            "latency": float(self.latency),
            "frame_rate": float(self.frame_rate),
            "derivative_time_constant": float(self.derivative_time_constant),
        }


def nominal_point(frame_rate: float = 30.0, tf: float = 0.1, latency: float = 0.0) -> PlantPoint:
    """The reference plant (38 kg, 0.1 m, 4 N.s/m) at a timing."""
    return PlantPoint(_NOMINAL.m, _NOMINAL.r_w, _NOMINAL.b_v, latency, frame_rate, tf)


def plant_points(box: UncertaintyBox) -> list[PlantPoint]:
    """Every grid point of the box (mass x radius x loss x latency x rate x T_f)."""
    return [
        PlantPoint(*p)
        for p in itertools.product(
            box.grid("mass"),
            box.grid("wheel_radius"),
            box.grid("viscous_loss"),
            box.grid("latency"),
            box.grid("frame_rate"),
            box.grid("derivative_time_constant"),
        )
    ]


# ================================================================================ frequency


def theta_grid(n: int = 1200) -> np.ndarray:
    """Normalised frequencies ``omega h`` (rad), log-spaced, ending exactly at pi."""
    return np.r_[np.logspace(-5, math.log10(math.pi), n - 1, endpoint=False), math.pi]


def _controller(gains: Sequence[float], h: float, tf: float, one_q: np.ndarray) -> np.ndarray:
    """``C`` from ``1 - q`` (``q = e^{-j theta}``), each factor written without cancellation."""
    kp, ki, kd = (float(g) for g in gains)
    beta = tf / (tf + h)
    # 1 - beta q = (1 - beta) + beta (1 - q)
    return kp + ki * h / one_q + kd / (tf + h) * one_q / ((1.0 - beta) + beta * one_q)


def loop_response(
    gains: Sequence[float], points: Sequence[PlantPoint], theta: np.ndarray
) -> np.ndarray:
    """``L(e^{j theta})`` for each plant point, shape ``(len(points), len(theta))``.

    Parameters
    ----------
    gains : sequence of float
        ``(K_p, K_i, K_d)``.
    points : sequence of PlantPoint
    theta : numpy.ndarray
        Normalised frequencies ``omega h`` in (0, pi], rad.
    """
    th = np.asarray(theta, dtype=float)
    q = np.exp(-1j * th)
    one_q = -np.expm1(-1j * th)  # 1 - q, exact near theta = 0
    out = np.empty((len(points), q.size), dtype=complex)
    cache: dict[tuple[float, float], np.ndarray] = {}
    for i, p in enumerate(points):
        key = (p.h, p.derivative_time_constant)
        c = cache.get(key)
        if c is None:
            c = cache[key] = _controller(gains, p.h, p.derivative_time_constant, one_q)
        ad, g1, g2, n = p.coefficients()
        # 1 - a_d q = (1 - a_d) + a_d (1 - q): the slow plant pole without cancellation
        out[i] = c * q ** (1 + n) * (g1 + g2 * q) / ((1.0 - ad) + ad * one_q)
    return out


def _loop_response_rows(
    gains: Sequence[float], points: Sequence[PlantPoint], theta: np.ndarray
) -> np.ndarray:
    """``L`` with one row of frequencies per plant point (``theta`` shape ``(n, k)``)."""
    kp, ki, kd = (float(g) for g in gains)
    coeff = np.array([p.coefficients() for p in points], dtype=float)
    ad, g1, g2, n = (coeff[:, i : i + 1] for i in range(4))
    h = np.array([[p.h] for p in points])
    tf = np.array([[p.derivative_time_constant] for p in points])
    beta = tf / (tf + h)
    q = np.exp(-1j * theta)
    one_q = -np.expm1(-1j * theta)
    c = kp + ki * h / one_q + kd / (tf + h) * one_q / ((1.0 - beta) + beta * one_q)
    return c * q ** (1 + n) * (g1 + g2 * q) / ((1.0 - ad) + ad * one_q)


def _refine_peaks(
    gains: Sequence[float],
    points: Sequence[PlantPoint],
    theta: np.ndarray,
    peak: np.ndarray,
    rounds: int = 3,
    k: int = 17,
) -> np.ndarray:
    """``max |S|`` per point, zooming on the grid peak (column ``peak`` of ``theta``).

    Each round samples ``k`` frequencies between the neighbours of the best
    frequency so far and keeps the best: the grid's worst Ms and a finer
    grid's agree to many digits, so one quantity has one value.
    """
    n = theta.size
    lo = theta[np.maximum(peak - 1, 0)]
    hi = theta[np.minimum(peak + 1, n - 1)]
    best_t = theta[peak]
    best = np.abs(1.0 / (1.0 + _loop_response_rows(gains, points, best_t[:, None])))[:, 0]
    frac = np.linspace(0.0, 1.0, k)
    for _ in range(rounds):
        th = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
        mag = np.abs(1.0 / (1.0 + _loop_response_rows(gains, points, th)))
        j = np.argmax(mag, axis=1)
        rows = np.arange(len(points))
        better = mag[rows, j] > best
        best = np.where(better, mag[rows, j], best)
        best_t = np.where(better, th[rows, j], best_t)
        step = (hi - lo) / (k - 1)
        lo = np.maximum(best_t - step, theta[0])
        hi = np.minimum(best_t + step, math.pi)
    return best


def _controller_polynomials(
    gains: Sequence[float], h: float, tf: float
) -> tuple[np.ndarray, np.ndarray]:
    """The PID's denominator and numerator in ``q^-1`` (coefficients of ``q^0, q^-1, ...``).

    ``h`` is the frame period, s, and ``tf`` the derivative filter's time
    constant, s; with ``ki > 0`` the integrator's factor ``1 - q^-1`` is kept,
    else it cancels.
    """
    kp, ki, kd = (float(g) for g in gains)
    beta = tf / (tf + h)
    kdp = kd / (tf + h)
    one_q = np.array([1.0, -1.0])
    fb = np.array([1.0, -beta])
    if ki > 0:
        dc = np.convolve(one_q, fb)
        return dc, kp * dc + ki * h * np.r_[fb, 0.0] + kdp * np.convolve(one_q, one_q)
    return fb, kp * fb + kdp * one_q  # the integrator factor cancels


def _characteristic(gains: Sequence[float], p: PlantPoint) -> np.ndarray:
    """Closed-loop characteristic polynomial, coefficients of ``q^0, q^1, ...``.

    Read as descending powers of ``z`` they give the closed-loop poles.
    """
    dc, nc = _controller_polynomials(gains, p.h, p.derivative_time_constant)
    ad, g1, g2, n = p.coefficients()
    dp = np.array([1.0, -ad])
    np_ = np.r_[np.zeros(1 + n), g1, g2]
    a = np.convolve(dc, dp)
    b = np.convolve(nc, np_)
    size = max(a.size, b.size)
    return np.r_[a, np.zeros(size - a.size)] + np.r_[b, np.zeros(size - b.size)]


def _characteristics(gains: Sequence[float], points: Sequence[PlantPoint]) -> dict[int, Any]:
    """:func:`_characteristic` of every point, batched: ``{size: (indices, coefficients)}``.

    Points sharing a timing and a whole-frame latency share the controller
    polynomials; the plant enters linearly through ``a_d``, ``g_1`` and ``g_2``.
    """
    groups: dict[tuple[float, float, int], list[int]] = {}
    coeff = [p.coefficients() for p in points]
    for i, p in enumerate(points):
        groups.setdefault((p.h, p.derivative_time_constant, coeff[i][3]), []).append(i)
    by_size: dict[int, tuple[list[int], list[np.ndarray]]] = {}
    for (h, tf, n), idx in groups.items():
        dc, nc = _controller_polynomials(gains, h, tf)
        ad = np.array([coeff[i][0] for i in idx])[:, None]
        g1 = np.array([coeff[i][1] for i in idx])[:, None]
        g2 = np.array([coeff[i][2] for i in idx])[:, None]
        size = max(dc.size + 1, nc.size + 2 + n)
        c = np.zeros((len(idx), size))
        c[:, : dc.size] += dc
        c[:, 1 : dc.size + 1] -= ad * dc
        c[:, 1 + n : 1 + n + nc.size] += g1 * nc
        c[:, 2 + n : 2 + n + nc.size] += g2 * nc
        entry = by_size.setdefault(size, ([], []))
        entry[0].extend(idx)
        entry[1].append(c)
    return {size: (idx, np.vstack(blocks)) for size, (idx, blocks) in by_size.items()}


def spectral_radius(gains: Sequence[float], points: Sequence[PlantPoint]) -> np.ndarray:
    """Largest closed-loop pole magnitude per plant point (batched companion eigenvalues)."""
    out = np.empty(len(points))
    for size, (idx, coeffs) in _characteristics(gains, points).items():
        deg = size - 1
        comp = np.zeros((len(idx), deg, deg))
        comp[:, 0, :] = -coeffs[:, 1:] / coeffs[:, :1]
        if deg > 1:
            comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
        out[idx] = np.max(np.abs(np.linalg.eigvals(comp)), axis=1)
    return out


def _margins_from_response(lv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ms, upper gain margin and phase margin per row of ``L`` samples (end = Nyquist)."""
    s = 1.0 / (1.0 + lv)
    ms = np.max(np.abs(s), axis=1)
    n = lv.shape[0]
    gm = np.full(n, np.inf)
    pm = np.full(n, np.inf)
    im = lv.imag
    sign = np.sign(im)
    cross = (sign[:, :-1] * sign[:, 1:]) < 0
    rows, cols = np.nonzero(cross)
    if rows.size:
        f = im[rows, cols] / (im[rows, cols] - im[rows, cols + 1])
        lc = lv[rows, cols] + f * (lv[rows, cols + 1] - lv[rows, cols])
        ok = (lc.real < 0) & (np.abs(lc.real) < 1)
        for r, m in zip(rows[ok], np.abs(lc.real[ok]), strict=True):
            gm[r] = min(gm[r], 1.0 / m)
    end = lv[:, -1]
    ok = (end.real < 0) & (np.abs(end) < 1) & (np.abs(end) > 0)
    gm[ok] = np.minimum(gm[ok], 1.0 / np.abs(end[ok]))
    mag = np.abs(lv)
    sign = np.sign(mag - 1.0)
    rows, cols = np.nonzero((sign[:, :-1] * sign[:, 1:]) < 0)
    if rows.size:
        f = (mag[rows, cols] - 1.0) / (mag[rows, cols] - mag[rows, cols + 1])
        ph0 = np.angle(lv[rows, cols])
        dph = np.angle(lv[rows, cols + 1] / lv[rows, cols])
        phase = np.degrees(np.angle(np.exp(1j * (ph0 + f * dph))))
        np.minimum.at(pm, rows, 180.0 - np.abs(phase))
    return ms, gm, pm


@dataclass(frozen=True)
class RobustMargins:
    """Worst margins of one gain set over a box (every point of its grid).

    Attributes
    ----------
    gains : tuple of float
        ``(K_p, K_i, K_d)``.
    points : int
        Plant points evaluated.
    unstable : int
        Points whose closed loop is unstable (spectral radius >= 1).
    ms_max, gain_margin_min, phase_margin_min : float
        Worst Ms (inf when a point is unstable), upper gain margin (factor) and
        phase margin (deg) over the stable points.
    spectral_radius_max : float
        Largest closed-loop pole magnitude.
    ms_at, gain_margin_at, phase_margin_at : dict
        Box coordinates of the worst point of each.
    ms : numpy.ndarray
        Ms per point (inf where unstable), in :func:`plant_points` order.
    """

    gains: tuple[float, float, float]
    points: int
    unstable: int
    ms_max: float
    gain_margin_min: float
    phase_margin_min: float
    spectral_radius_max: float
    ms_at: dict[str, float]
    gain_margin_at: dict[str, float]
    phase_margin_at: dict[str, float]
    ms: np.ndarray = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-ready values (no per-point array)."""
        return {
            "gains": list(self.gains),
            "points": self.points,
            "unstable": self.unstable,
            "ms_max": self.ms_max,
            "gain_margin_min": self.gain_margin_min,
            "phase_margin_min": self.phase_margin_min,
            "spectral_radius_max": self.spectral_radius_max,
            "ms_at": self.ms_at,
            "gain_margin_at": self.gain_margin_at,
            "phase_margin_at": self.phase_margin_at,
        }


def robust_margins(
    gains: Sequence[float],
    box: UncertaintyBox | Sequence[PlantPoint],
    n_theta: int = 1200,
    chunk: int = 256,
) -> RobustMargins:
    """Worst Ms, gain and phase margin of a gain set over a box.

    Parameters
    ----------
    gains : sequence of float
        ``(K_p, K_i, K_d)``.
    box : UncertaintyBox or sequence of PlantPoint
    n_theta : int
        Frequency-grid size (log-spaced ``omega h`` up to pi, Nyquist included);
        each point's Ms peak is then refined around its grid maximum.
    chunk : int
        Plant points per vectorised block.

    Returns
    -------
    RobustMargins
    """
    pts = plant_points(box) if isinstance(box, UncertaintyBox) else list(box)
    if not pts:
        raise ValueError("robust_margins: no plant points")
    g0, g1, g2 = (float(x) for x in gains)
    g = (g0, g1, g2)
    theta = theta_grid(n_theta)
    rho = spectral_radius(g, pts)
    ms = np.empty(len(pts))
    gm = np.empty(len(pts))
    pm = np.empty(len(pts))
    for i in range(0, len(pts), chunk):
        block = pts[i : i + chunk]
        lv = loop_response(g, block, theta)
        ms[i : i + chunk], gm[i : i + chunk], pm[i : i + chunk] = _margins_from_response(lv)
        peak = np.argmax(np.abs(1.0 / (1.0 + lv)), axis=1)
        ms[i : i + chunk] = np.maximum(ms[i : i + chunk], _refine_peaks(g, block, theta, peak))
    stable = rho < 1.0
    ms = np.where(stable, ms, np.inf)
    i_ms = int(np.argmax(ms))
    if np.any(stable):
        gm_s, pm_s = np.where(stable, gm, np.inf), np.where(stable, pm, np.inf)
        i_gm, i_pm = int(np.argmin(gm_s)), int(np.argmin(pm_s))
        gm_min, pm_min = float(gm_s[i_gm]), float(pm_s[i_pm])
        gm_at, pm_at = pts[i_gm].as_dict(), pts[i_pm].as_dict()
    else:
        gm_min = pm_min = math.nan
        gm_at = pm_at = {}
    return RobustMargins(
        gains=g,
        points=len(pts),
        unstable=int(np.sum(~stable)),
        ms_max=float(ms[i_ms]),
        gain_margin_min=gm_min,
        phase_margin_min=pm_min,
        spectral_radius_max=float(np.max(rho)),
        ms_at=pts[i_ms].as_dict(),
        gain_margin_at=gm_at,
        phase_margin_at=pm_at,
        ms=ms,
    )


def _gain_rows_response(
    gains: np.ndarray, points: Sequence[PlantPoint], theta: np.ndarray
) -> np.ndarray:
    """:func:`_loop_response_rows` for many gain triples at once: shape ``(G, P, k)``.

    ``gains`` has shape ``(G, 3)`` and ``theta`` shape ``(G, P, k)``; every element is
    the same arithmetic, in the same order, as :func:`_loop_response_rows`, so the
    values are identical.
    """
    kp, ki, kd = (gains[:, i][:, None, None] for i in range(3))
    coeff = np.array([p.coefficients() for p in points], dtype=float)
    ad, g1, g2, n = (coeff[:, i : i + 1][None] for i in range(4))
    h = np.array([[p.h] for p in points])[None]
    tf = np.array([[p.derivative_time_constant] for p in points])[None]
    beta = tf / (tf + h)
    q = np.exp(-1j * theta)
    one_q = -np.expm1(-1j * theta)
    c = kp + ki * h / one_q + kd / (tf + h) * one_q / ((1.0 - beta) + beta * one_q)
    return c * q ** (1 + n) * (g1 + g2 * q) / ((1.0 - ad) + ad * one_q)


def _worst_ms_block(
    gains: np.ndarray, points: Sequence[PlantPoint], theta: np.ndarray
) -> np.ndarray:
    """Refined Ms per (gain triple, point), shape ``(G, P)``: as :func:`robust_margins`."""
    q = np.exp(-1j * theta)
    one_q = -np.expm1(-1j * theta)
    lv = np.empty((gains.shape[0], len(points), theta.size), dtype=complex)
    groups: dict[tuple[float, float], list[int]] = {}
    for i, p in enumerate(points):
        groups.setdefault((p.h, p.derivative_time_constant), []).append(i)
    for (h, tf), idx in groups.items():
        c = np.stack([_controller(g, h, tf, one_q) for g in gains])[:, None, :]
        coeff = [points[i].coefficients() for i in idx]
        for n in sorted({cf[3] for cf in coeff}):
            sel = [i for i, cf in zip(idx, coeff, strict=True) if cf[3] == n]
            cs = [cf for cf in coeff if cf[3] == n]
            ad = np.array([cf[0] for cf in cs])[:, None]
            g1 = np.array([cf[1] for cf in cs])[:, None]
            g2 = np.array([cf[2] for cf in cs])[:, None]
            lv[:, sel] = c * q ** (1 + n) * (g1 + g2 * q) / ((1.0 - ad) + ad * one_q)
    mag = np.abs(1.0 / (1.0 + lv))
    ms = np.max(mag, axis=2)
    peak = np.argmax(mag, axis=2)
    # the refinement of _refine_peaks, with a leading axis of gains
    nt, k = theta.size, 17
    lo = theta[np.maximum(peak - 1, 0)]
    hi = theta[np.minimum(peak + 1, nt - 1)]
    best_t = theta[peak]
    best = np.abs(1.0 / (1.0 + _gain_rows_response(gains, points, best_t[..., None])))[..., 0]
    frac = np.linspace(0.0, 1.0, k)
    for _ in range(3):
        th = lo[..., None] + (hi - lo)[..., None] * frac
        m = np.abs(1.0 / (1.0 + _gain_rows_response(gains, points, th)))
        j = np.argmax(m, axis=2)
        top = np.take_along_axis(m, j[..., None], axis=2)[..., 0]
        at = np.take_along_axis(th, j[..., None], axis=2)[..., 0]
        better = top > best
        best = np.where(better, top, best)
        best_t = np.where(better, at, best_t)
        step = (hi - lo) / (k - 1)
        lo = np.maximum(best_t - step, theta[0])
        hi = np.minimum(best_t + step, math.pi)
    return np.maximum(ms, best)


def worst_ms_over_gains(
    gains: np.ndarray | Sequence[Sequence[float]],
    box: UncertaintyBox | Sequence[PlantPoint],
    n_theta: int = 1200,
    chunk: int = 1_000_000,
) -> tuple[np.ndarray, np.ndarray]:
    """``robust_margins(g, box, n_theta).ms_max`` for many gain triples, vectorised.

    Parameters
    ----------
    gains : array_like, shape (G, 3)
        ``(K_p, K_i, K_d)`` per row.
    box : UncertaintyBox or sequence of PlantPoint
    n_theta : int
        Frequency-grid size, as :func:`robust_margins`.
    chunk : int
        Largest number of complex samples per vectorised block (memory only).

    Returns
    -------
    ms_max, at : numpy.ndarray, shape (G,)
        The worst Ms of each row (inf when a point is unstable) and the index of
        the plant point that attains it (the first, as :func:`robust_margins`).
        The values equal :func:`robust_margins`'s to the last bit: the same
        arithmetic on the same grid, batched over the gains.
    """
    pts = plant_points(box) if isinstance(box, UncertaintyBox) else list(box)
    g = np.asarray(gains, dtype=float).reshape(-1, 3)
    if not pts or not g.size:
        raise ValueError("worst_ms_over_gains: no plant points or no gains")
    theta = theta_grid(n_theta)
    per = max(1, chunk // (len(pts) * theta.size))
    ms = np.empty((g.shape[0], len(pts)))
    for i in range(0, g.shape[0], per):
        ms[i : i + per] = _worst_ms_block(g[i : i + per], pts, theta)
    rho = _spectral_radii(g, pts)
    ms = np.where(rho < 1.0, ms, np.inf)
    at = np.argmax(ms, axis=1)
    return ms[np.arange(g.shape[0]), at], at


def _spectral_radii(gains: np.ndarray, points: Sequence[PlantPoint]) -> np.ndarray:
    """:func:`spectral_radius` of every row of ``gains``, shape ``(G, P)``, batched.

    The characteristic polynomials of :func:`_characteristics`, built for all
    gain rows at once (rows with ``K_i > 0`` keep the integrator's factor).
    """
    out = np.empty((gains.shape[0], len(points)))
    groups: dict[tuple[float, float, int], list[int]] = {}
    coeff = [p.coefficients() for p in points]
    for i, p in enumerate(points):
        groups.setdefault((p.h, p.derivative_time_constant, coeff[i][3]), []).append(i)
    kp, ki, kd = (gains[:, j][:, None] for j in range(3))
    for integral in (True, False):
        rows = np.flatnonzero((gains[:, 1] > 0) == integral)
        if not rows.size:
            continue
        kp_r, ki_r, kd_r = kp[rows], ki[rows], kd[rows]
        for (h, tf, n), idx in groups.items():
            beta = tf / (tf + h)
            kdp = kd_r / (tf + h)
            one_q = np.array([1.0, -1.0])
            fb = np.array([1.0, -beta])
            if integral:
                dc = np.convolve(one_q, fb)
                nc = kp_r * dc + ki_r * h * np.r_[fb, 0.0] + kdp * np.convolve(one_q, one_q)
            else:
                dc = fb
                nc = kp_r * fb + kdp * one_q
            ad = np.array([coeff[i][0] for i in idx])[None, :, None]
            g1 = np.array([coeff[i][1] for i in idx])[None, :, None]
            g2 = np.array([coeff[i][2] for i in idx])[None, :, None]
            size = max(dc.size + 1, nc.shape[1] + 2 + n)
            c = np.zeros((rows.size, len(idx), size))
            c[:, :, : dc.size] += dc
            c[:, :, 1 : dc.size + 1] -= ad * dc
            c[:, :, 1 + n : 1 + n + nc.shape[1]] += g1 * nc[:, None, :]
            c[:, :, 2 + n : 2 + n + nc.shape[1]] += g2 * nc[:, None, :]
            flat = c.reshape(-1, size)
            deg = size - 1
            comp = np.zeros((flat.shape[0], deg, deg))
            comp[:, 0, :] = -flat[:, 1:] / flat[:, :1]
            if deg > 1:
                comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
            radius = np.max(np.abs(np.linalg.eigvals(comp)), axis=1)
            out[np.ix_(rows, np.asarray(idx, dtype=np.intp))] = radius.reshape(rows.size, len(idx))
    return out


# ========================================================================= stability limits


def _stable(gains: Sequence[float], p: PlantPoint) -> bool:
    return bool(spectral_radius(gains, [p])[0] < 1.0)


def _bisect(fun, lo: float, hi: float, tol: float) -> float:
    """Boundary between ``fun(lo)`` (True) and ``fun(hi)`` (False)."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if fun(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def frame_rate_limit(
    gains: Sequence[float],
    point: PlantPoint | None = None,
    rates: tuple[float, float] = (1.0, 240.0),
    tol: float = 1e-3,
) -> float:
    """Lowest frame rate (Hz) down to which the loop stays stable.

    Scans downward from ``rates[1]`` (the plant, latency in frames and ``T_f``
    of ``point`` kept) and bisects the first loss of stability.

    Returns
    -------
    float
        Hz; ``rates[0]`` when stable down to it; NaN when unstable at ``rates[1]``.
    """
    p0 = point or nominal_point()

    def ok(rate: float) -> bool:
        return _stable(
            gains,
            PlantPoint(
                p0.mass,
                p0.wheel_radius,
                p0.viscous_loss,
                p0.latency,
                rate,
                p0.derivative_time_constant,
            ),
        )

    grid = np.geomspace(rates[1], rates[0], 200)
    if not ok(grid[0]):
        return math.nan
    for hi, lo in itertools.pairwise(grid):
        if not ok(lo):
            return _bisect(lambda r: ok(1.0 / r), 1.0 / hi, 1.0 / lo, tol / hi**2) ** -1
    return float(rates[0])


def latency_limit(
    gains: Sequence[float],
    point: PlantPoint | None = None,
    max_frames: float = 30.0,
    tol: float = 1e-4,
) -> float:
    """Largest latency (frames) the loop tolerates before it becomes unstable.

    Returns
    -------
    float
        Frames of extra delay at the stability boundary (``max_frames`` when
        stable up to it; NaN when unstable without latency).
    """
    p0 = point or nominal_point()

    def ok(lat: float) -> bool:
        return _stable(
            gains,
            PlantPoint(
                p0.mass,
                p0.wheel_radius,
                p0.viscous_loss,
                lat,
                p0.frame_rate,
                p0.derivative_time_constant,
            ),
        )

    if not ok(0.0):
        return math.nan
    grid = np.linspace(0.0, max_frames, int(max_frames * 8) + 1)
    for lo, hi in itertools.pairwise(grid):
        if not ok(hi):
            return _bisect(ok, lo, hi, tol)
    return float(max_frames)


def noise_sensitivity(
    gains: Sequence[float], point: PlantPoint | None = None, n_theta: int = 20000
) -> dict[str, float]:
    """How speed-measurement noise reaches the torque (``CS = C / (1 + L)``).

    Parameters
    ----------
    gains : sequence of float
    point : PlantPoint, optional
        Default the nominal plant at 30 Hz.
    n_theta : int
        Frequency samples of the H2 integral.

    Returns
    -------
    dict
        ``c_nyquist`` (``|C(-1)|``, N.m per m/s: the gain of a frame-to-frame
        alternating noise), ``cs_peak`` (``max |CS|``) and ``cs_h2`` (N.m per
        m/s: the torque RMS per m/s RMS of white noise on the speed, from the
        impulse response ``sqrt(sum c_k^2)``), ``cs_h2_frequency`` (the same from
        ``sqrt(1/pi integral_0^pi |CS|^2 d theta)``, the cross-check).
    """
    p = point or nominal_point()
    theta = np.linspace(0.0, math.pi, n_theta)[1:]
    c = _controller(gains, p.h, p.derivative_time_constant, -np.expm1(-1j * theta))
    lv = loop_response(gains, [p], theta)[0]
    cs = c / (1.0 + lv)
    c_nyq = abs(_controller(gains, p.h, p.derivative_time_constant, np.array([2.0 + 0j]))[0])
    h2_freq = math.sqrt(float(np.trapezoid(np.abs(cs) ** 2, theta)) / math.pi)
    # impulse response of CS from the state-space loop (independent of the above)
    a_cl, b_n, c_u, d_u = _noise_to_torque(gains, p)
    x = b_n.copy()
    total = d_u**2
    for _ in range(200000):
        y = float(c_u @ x)
        total += y * y
        x = a_cl @ x
        if np.max(np.abs(x)) < 1e-12 and abs(y) < 1e-12:
            break
    return {
        "c_nyquist": float(c_nyq),
        "cs_peak": float(np.max(np.abs(cs))),
        "cs_h2": math.sqrt(total),
        "cs_h2_frequency": h2_freq,
    }


# ============================================================================== state space


def _plant_expm(p: PlantPoint) -> tuple[float, float, float]:
    """``(a_d, g_1, g_2)`` from ``scipy.linalg.expm`` (latency <= 1 frame)."""
    if p.latency > 1.0:
        raise ValueError(f"state-space loop: latency must be <= 1 frame, got {p.latency!r}")
    h = p.h
    tau = p.latency * h
    aug = np.array([[p.a, p.b], [0.0, 0.0]])
    e1 = scipy.linalg.expm(aug * (h - tau))
    e2 = scipy.linalg.expm(aug * tau)
    # u_k acts over the last h - tau of the frame; u_{k-1} over the first tau, then decays
    return math.exp(p.a * h), float(e1[0, 1]), float(e1[0, 0] * e2[0, 1])


def closed_loop_matrix(gains: Sequence[float], p: PlantPoint) -> np.ndarray:
    """State matrix of the unsaturated loop (set point 0), latency <= 1 frame.

    State ``x_k = (v_k, u_{k-1}, I_{k-1}, d_{k-1}, e_{k-1})`` (m/s, N.m, m,
    m/s^2, m/s).  The plant coefficients come from ``scipy.linalg.expm`` of
    the augmented matrix ``[[a, b], [0, 0]]`` over ``h - tau`` and ``tau``, an
    independent route to :meth:`PlantPoint.coefficients`.
    """
    ad, g1, g2 = _plant_expm(p)
    return _closed_loop(gains, ad, g1, g2, p.h, p.derivative_time_constant)


def _regressor_map(h: float, tf: float) -> np.ndarray:
    k1 = 1.0 / (tf + h)
    beta = tf / (tf + h)
    return np.array(
        [
            [-1.0, 0.0, 0.0, 0.0, 0.0],  # e_k = -v_k
            [-h, 0.0, 1.0, 0.0, 0.0],  # I_k = I_{k-1} + h e_k
            [-k1, 0.0, 0.0, beta, -k1],  # d_k = beta d_{k-1} + (e_k - e_{k-1}) / (T_f + h)
        ]
    )


def _closed_loop(
    gains: Sequence[float], ad: float, g1: float, g2: float, h: float, tf: float
) -> np.ndarray:
    m = _regressor_map(h, tf)
    k = np.asarray(gains, dtype=float)
    a0 = np.zeros((5, 5))
    a0[0, 0], a0[0, 1] = ad, g2
    a0[2] = m[1]
    a0[3] = m[2]
    a0[4, 0] = -1.0
    bu = np.array([g1, 1.0, 0.0, 0.0, 0.0])
    return a0 + np.outer(bu, k @ m)


def _noise_to_torque(
    gains: Sequence[float], p: PlantPoint
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, D)`` from speed noise ``n`` (measured ``v + n``) to the torque ``u``.

    The measurement enters wherever ``v`` enters the regressor (column 0 of
    the regressor map), so ``u_k = K M x_k + (K M e_0) n_k``.
    """
    ad, g1, g2 = _plant_expm(p)
    h, tf = p.h, p.derivative_time_constant
    a_cl = _closed_loop(gains, ad, g1, g2, h, tf)
    m = _regressor_map(h, tf)
    k = np.asarray(gains, dtype=float)
    du = float(k @ m[:, 0])
    bn = np.array([g1 * du, du, m[1, 0], m[2, 0], m[0, 0]])
    return a_cl, bn, k @ m, du


# =========================================================================== certification


@dataclass(frozen=True)
class LyapunovCertificate:
    """A common quadratic Lyapunov function over the vertices of a gain set.

    Attributes
    ----------
    feasible : bool
        At every grid point the solver found ``P`` and the eigenvalue check
        confirms the decrease.
    rho : float
        Certified decay factor per frame: ``V(x_{k+1}) <= rho^2 V(x_k)``.
    vertices : int
        Vertex matrices in the LMI.
    max_check : float
        ``max_i lambda_max(P^-1/2 A_i' P A_i P^-1/2)`` recomputed with numpy
        (must be ``<= rho^2``).
    condition : float
        Condition number of ``P``.
    solver : str
        cvxpy solver used.
    p : numpy.ndarray
        ``P`` (5 x 5) in scaled state coordinates, at the worst grid point.
    scaling : numpy.ndarray
        State scales ``T``: ``P`` applies to ``x / T``.
    groups : int
        Grid points ``(a, latency)``, one LMI each.
    failed : tuple
        ``(a, latency)`` of the grid points without a solution.
    frame_period : float
        ``h``, s: turns ``rho`` per frame into :attr:`time_constant`.

    Notes
    -----
    What it certifies: at the solved grid points of ``(a, latency)`` only,
    the unsaturated linear loop with set point 0 under any gain sequence in
    the gain set.  With a nonzero set point the integrator's equilibrium moves
    when ``K_i`` changes: the bound is on the error while the gains move, not
    convergence.
    """

    feasible: bool
    rho: float
    vertices: int
    max_check: float
    condition: float
    solver: str
    p: np.ndarray = field(repr=False)
    scaling: np.ndarray = field(repr=False)
    groups: int = 0
    failed: tuple[tuple[float, float], ...] = ()
    frame_period: float = math.nan

    @property
    def time_constant(self) -> float:
        """``-h / ln rho``, s: the certified decay of ``sqrt(V)`` by ``1/e`` takes this long."""
        if not (0.0 < self.rho < 1.0) or not math.isfinite(self.frame_period):
            return math.nan
        return -self.frame_period / math.log(self.rho)

    @property
    def transient_bound(self) -> float:
        """``sqrt(cond P)``: the certified bound on ``|x_k| / |x_0|`` (scaled states)."""
        return math.sqrt(self.condition) if math.isfinite(self.condition) else math.nan

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "feasible": self.feasible,
            "rho": self.rho,
            "time_constant": self.time_constant,
            "transient_bound": self.transient_bound,
            "frame_period": self.frame_period,
            "vertices": self.vertices,
            "max_check": self.max_check,
            "condition": self.condition,
            "solver": self.solver,
            "groups": self.groups,
            "failed": [list(x) for x in self.failed],
        }


def _vertex_groups(
    gain_set: GainSet, box: UncertaintyBox
) -> list[tuple[float, float, list[np.ndarray]]]:
    """Per grid point ``(a, lambda)``: the loop matrices at the vertices of ``Theta`` x ``b``."""
    h = 1.0 / box.frame_rate[0]
    tf = box.derivative_time_constant[0]
    pts = plant_points(box)
    a_vals = [p.a for p in pts]
    b_vals = (min(p.b for p in pts), max(p.b for p in pts))
    a_grid = np.linspace(min(a_vals), max(a_vals), max(3, box.points))
    groups = []
    for a in a_grid:
        for lam in box.grid("latency"):
            mats = []
            for b in b_vals:
                tau = lam * h
                ad = math.exp(a * h)
                g1 = b * math.expm1(a * (h - tau)) / a
                g2 = b * (math.exp(a * h) - math.exp(a * (h - tau))) / a
                for k in gain_set.vertices():
                    mats.append(_closed_loop(k, ad, g1, g2, h, tf))
            groups.append((float(a), float(lam), mats))
    return groups


#: State scales of the Lyapunov function: m/s, N.m, m, m/s^2, m/s.
_STATE_SCALES = np.array([1.0, 20.0, 5.0, 10.0, 1.0])


def lmi_available() -> bool:
    """True when cvxpy (the optional ``lmi`` extra) can be imported."""
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        return False
    return True


class _LyapunovLmi:
    """``P >= I`` with ``A_i' P A_i <= rho^2 P`` for every matrix, ``rho`` a parameter.

    The problem is built once (``rho^2`` is a cvxpy parameter, so the
    compiled problem is reused by every solve of a bisection).
    """

    def __init__(self, mats: list[np.ndarray], solver: str) -> None:
        import cvxpy as cp

        self._cp = cp
        self.p = cp.Variable((5, 5), symmetric=True)
        self.rho2 = cp.Parameter(nonneg=True)
        cons = [self.p >> np.eye(5)] + [a.T @ self.p @ a - self.rho2 * self.p << 0 for a in mats]
        self.problem = cp.Problem(cp.Minimize(0), cons)
        self.solver = solver

    def solve(self, rho: float) -> np.ndarray | None:
        """``P`` for this ``rho``, or None (infeasible or solver failure)."""
        self.rho2.value = rho**2
        try:
            self.problem.solve(solver=self.solver)
        except self._cp.SolverError:
            return None
        if self.problem.status not in ("optimal", "optimal_inaccurate") or self.p.value is None:
            return None
        return np.asarray(self.p.value)


def _decay(pm: np.ndarray, mats: list[np.ndarray]) -> float:
    """``max_i lambda_max(P^-1/2 A_i' P A_i P^-1/2)`` with numpy (inf if P is not > 0)."""
    w, v = np.linalg.eigh(0.5 * (pm + pm.T))
    if np.min(w) <= 0:
        return math.inf
    inv_sqrt = v @ np.diag(w**-0.5) @ v.T
    return max(float(np.max(np.linalg.eigvalsh(inv_sqrt @ a.T @ pm @ a @ inv_sqrt))) for a in mats)


def common_lyapunov(
    gain_set: GainSet,
    box: UncertaintyBox = PLANT_BOX,
    rho: float | None = None,
    steps: int = 8,
    solver: str | None = None,
) -> LyapunovCertificate:
    """One ``P > 0`` per grid point ``(a, lambda)`` valid at every vertex of ``Theta`` x ``b``.

    For each grid point of the loss pole ``a`` and the latency, find (cvxpy)
    ``P >= I`` with ``A_i' P A_i <= rho^2 P`` for the 16 vertex matrices (8 gain
    corners x the two extremes of ``b``), then recompute
    ``max_i lambda_max(P^-1/2 A_i' P A_i P^-1/2)`` with numpy: it must not
    exceed ``rho^2``.  The loop matrix is affine in each of ``b, K_p, K_i,
    K_d``, so ``V = x' P x`` shrinks by at least ``rho^2`` per frame for every
    gain sequence inside ``Theta`` and every ``b`` in its range, constant or
    not.  One ``P`` for all latencies at once is not feasible; the latency is
    fixed for a plant, so it is not needed.

    Parameters
    ----------
    gain_set : GainSet
        ``Theta``; its timing must be the box's (one frame rate and ``T_f``),
        and ``K_i`` low > 0 (at ``K_i = 0`` the integrator state is marginal).
    box : UncertaintyBox
    rho : float, optional
        Decay factor to certify at every grid point; default the smallest
        found by bisection (``steps`` halvings between the largest frozen
        spectral radius and 1) per point.
    steps : int
        Bisection steps.
    solver : str, optional
        cvxpy solver (default Clarabel, else SCS).

    Returns
    -------
    LyapunovCertificate
        ``rho`` is the worst over the grid points; ``p`` that of the worst point.
    """
    import cvxpy as cp

    if box.frame_rate[0] != box.frame_rate[1] or (
        box.derivative_time_constant[0] != box.derivative_time_constant[1]
    ):
        raise ValueError("common_lyapunov: the box must fix one frame rate and one T_f")
    if not gain_set.matches(1.0 / box.frame_rate[0], box.derivative_time_constant[0]):
        raise ValueError(
            "common_lyapunov: the gain set was certified for another timing than the box's"
        )
    if gain_set.ki[0] <= 0:
        raise ValueError(
            "common_lyapunov: Ki = 0 leaves the integrator state marginally stable; "
            "the gain set needs Ki low > 0"
        )
    chosen = solver or ("CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS")
    t = np.diag(_STATE_SCALES)
    ti = np.diag(1.0 / _STATE_SCALES)
    worst: tuple[float, np.ndarray] | None = None
    failed: list[tuple[float, float]] = []
    count, conds = 0, []
    for a, lam, raw in _vertex_groups(gain_set, box):
        mats = [ti @ m @ t for m in raw]
        count += len(mats)

        lmi = _LyapunovLmi(mats, chosen)

        def attempt(
            r: float, mats: list[np.ndarray] = mats, lmi: _LyapunovLmi = lmi
        ) -> tuple[float, np.ndarray] | None:
            pm = lmi.solve(r)
            if pm is None:
                return None
            decay = _decay(pm, mats)
            return (decay, pm) if decay <= r**2 * (1 + 1e-9) and decay < 1.0 else None

        if rho is not None:
            found = attempt(rho)
        else:
            lo = max(float(np.max(np.abs(np.linalg.eigvals(m)))) for m in mats)
            hi = 1.0 - 1e-7
            found = attempt(hi)
            for _ in range(steps if found else 0):
                mid = 0.5 * (lo + hi)
                trial = attempt(mid)
                if trial is None:
                    lo = mid
                else:
                    hi, found = mid, trial
        if found is None:
            failed.append((a, lam))
            continue
        w = np.linalg.eigvalsh(0.5 * (found[1] + found[1].T))
        conds.append(float(w[-1] / w[0]))
        if worst is None or found[0] > worst[0]:
            worst = found
    groups = len(conds) + len(failed)
    if failed or worst is None:
        return LyapunovCertificate(
            False,
            math.nan,
            count,
            math.nan,
            math.nan,
            chosen,
            np.full((5, 5), np.nan),
            _STATE_SCALES,
            groups=groups,
            failed=tuple(failed),
            frame_period=1.0 / box.frame_rate[0],
        )
    decay, pm = worst
    return LyapunovCertificate(
        True,
        math.sqrt(decay),
        count,
        decay,
        max(conds),
        chosen,
        pm,
        _STATE_SCALES,
        groups=groups,
        failed=(),
        frame_period=1.0 / box.frame_rate[0],
    )


def _gain_grid(gain_set: GainSet, n: int) -> np.ndarray:
    axes = [np.linspace(lo, hi, n) for lo, hi in (gain_set.kp, gain_set.ki, gain_set.kd)]
    return np.array(list(itertools.product(*axes)))


def gain_set_worst_ms(
    gain_set: GainSet, box: UncertaintyBox = PLANT_BOX, n: int = 5, n_theta: int = 400
) -> tuple[float, tuple[float, float, float], dict[str, float]]:
    """Worst Ms over an ``n^3`` grid of the gain set times the box grid.

    Returns
    -------
    ms, gains, point
        The worst Ms (inf if any loop is unstable), the gains and the box point.
    """
    pts = plant_points(box)
    grid = _gain_grid(gain_set, n)
    ms, idx = worst_ms_over_gains(grid, pts, n_theta=n_theta)
    i = int(np.argmax(ms))  # the first of equal values, as a scan in grid order
    at = (float(grid[i, 0]), float(grid[i, 1]), float(grid[i, 2]))
    return float(ms[i]), at, pts[int(idx[i])].as_dict()


def _refined_sample(
    gain_set: GainSet, box: UncertaintyBox, samples: int, seed: int
) -> tuple[float, tuple[float, ...], dict[str, float]]:
    """Worst Ms of random (gains, plant) samples with :func:`loops.loop_margins`."""
    from gaavoid_cosim.analysis import loops
    from gaavoid_cosim.controllers.speed import SpeedConfig

    rng = np.random.default_rng(seed)
    lo, hi = gain_set.low, gain_set.high
    worst: float = -1.0
    at: tuple[float, ...] = ()
    where: dict[str, float] = {}
    for _ in range(samples):
        g = lo + (hi - lo) * rng.random(3)
        u = rng.random(4)
        mass = box.mass[0] + (box.mass[1] - box.mass[0]) * u[0]
        rw = box.wheel_radius[0] + (box.wheel_radius[1] - box.wheel_radius[0]) * u[1]
        bv = box.viscous_loss[0] + (box.viscous_loss[1] - box.viscous_loss[0]) * u[2]
        lat = box.latency[0] + (box.latency[1] - box.latency[0]) * u[3]
        p = PlantPoint(mass, rw, bv, lat, box.frame_rate[0], box.derivative_time_constant[0])
        ad, g1, g2, n = p.coefficients()
        cfg = SpeedConfig(
            kp=float(g[0]),
            ki=float(g[1]),
            kd=float(g[2]),
            sample_time=p.h,
            derivative_time_constant=p.derivative_time_constant,
        )
        c_num, c_den = loops._pid_polynomials(cfg, continuous=False)
        loop = loops.SpeedLoop(
            np.array([g1, g2]), np.r_[1.0, -ad, 0.0], c_num, c_den, p.h, n, "sample"
        )
        m = loops.loop_margins(loop, 1500)
        ms = m.ms if m.stable else math.inf
        if ms > worst:
            worst, at, where = ms, tuple(float(x) for x in g), p.as_dict()
    return worst, at, where


def certify_gain_set(
    gain_set: GainSet,
    box: UncertaintyBox = PLANT_BOX,
    ms_limit: float = 2.0,
    n: int = 5,
    samples: int = 200,
    seed: int = 0,
    lyapunov: bool = True,
    grid_worst: tuple[float, tuple[float, float, float], dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Check a gain box for the projected law: robust Ms and a common Lyapunov function.

    Parameters
    ----------
    gain_set : GainSet
    box : UncertaintyBox
        Plant ranges at the gain set's timing.
    ms_limit : float
        Largest accepted Ms.
    n : int
        Grid points per gain axis.
    samples : int
        Random (gains, plant) samples for the refined cross-check (seeded).
    seed : int
    lyapunov : bool
        Solve the LMI as well.
    grid_worst : tuple, optional
        ``gain_set_worst_ms(gain_set, box, n)`` when the caller has it already.

    Returns
    -------
    dict
        ``ms_grid`` (worst on the grid) with ``ms_grid_gains`` / ``ms_grid_point``,
        ``ms_sample`` (worst refined sample) likewise, ``lyapunov`` (summary or
        None), ``certified`` (both Ms values <= ``ms_limit`` and, if asked, the
        LMI feasible).
    """
    ms_grid, g_grid, p_grid = grid_worst or gain_set_worst_ms(gain_set, box, n)
    ms_s, g_s, p_s = (
        _refined_sample(gain_set, box, samples, seed) if samples else (math.nan, (), {})
    )
    cert = common_lyapunov(gain_set, box) if lyapunov else None
    ok = ms_grid <= ms_limit and (not samples or ms_s <= ms_limit)
    if cert is not None:
        ok = ok and cert.feasible
    return {
        "gain_set": {"kp": gain_set.kp, "ki": gain_set.ki, "kd": gain_set.kd},
        "frame_rate": 1.0 / gain_set.sample_time,
        "derivative_time_constant": gain_set.derivative_time_constant,
        "ms_limit": ms_limit,
        "ms_grid": ms_grid,
        "ms_grid_gains": list(g_grid),
        "ms_grid_point": p_grid,
        "ms_sample": ms_s,
        "ms_sample_gains": list(g_s),
        "ms_sample_point": p_s,
        "samples": samples,
        "grid": n,
        "lyapunov": cert.summary() if cert is not None else None,
        "certified": bool(ok),
    }


def design_gain_set(
    frame_rate: float,
    derivative_time_constant: float = 0.1,
    box: UncertaintyBox = FULL_BOX,
    base: GainSet | None = None,
    ms_limit: float = 2.0,
    n: int = 3,
    max_scale: float = 4.0,
    tol: float = 0.01,
) -> tuple[GainSet, float] | None:
    """The base box scaled as far as the grid's worst Ms stays <= ``ms_limit``.

    Every bound of ``base`` (default: the packaged 30 Hz box) is multiplied by
    one factor ``s``, found by bisection in ``(0, max_scale]`` over the plant
    ranges of ``box`` at ``frame_rate`` and ``T_f``, rounded down to ``tol``.
    A slower frame rate adds delay, so the loop's crossover (about ``b K_p``)
    must come down roughly in proportion: one factor keeps the box's shape.

    Returns
    -------
    (GainSet, float) or None
        The box and its factor; None when even ``s = tol`` fails.
    """
    from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ

    b0 = base or CERTIFIED_30HZ
    plant_box = box.with_timing(frame_rate, derivative_time_constant)

    def make(scale: float) -> GainSet:
        return GainSet(
            kp=(b0.kp[0] * scale, b0.kp[1] * scale),
            ki=(b0.ki[0] * scale, b0.ki[1] * scale),
            kd=(b0.kd[0] * scale, b0.kd[1] * scale),
            sample_time=1.0 / frame_rate,
            derivative_time_constant=derivative_time_constant,
            note=f"design_gain_set: the 30 Hz box x {scale:g} at {frame_rate:g} Hz",
        )

    def ok(scale: float) -> bool:
        return gain_set_worst_ms(make(scale), plant_box, n, n_theta=300)[0] <= ms_limit

    if not ok(tol):
        return None
    if ok(max_scale):
        return make(max_scale), max_scale
    scale = _bisect(ok, tol, max_scale, tol / 4)
    scale = max(tol, math.floor(scale / tol) * tol)
    return make(scale), scale
