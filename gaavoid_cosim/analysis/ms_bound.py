r"""A certified upper bound of Ms over a plant box: branch and bound with disk arithmetic.

The worst Ms of :func:`gaavoid_cosim.analysis.robust.robust_margins` is a
maximum over a grid: a measurement.  :func:`certified_ms` bounds
``|S(e^{j theta})|`` from above over every point of the continuous box
``mass x wheel radius x viscous loss x latency (0..1 frame) x theta in [0, pi]``
at fixed gains, frame rate and ``T_f``.

Enclosures
----------
A cell of the box is a product of intervals.  Every quantity of the loop is
enclosed in a disk of the complex plane (centre, radius): sums add radii,
products use ``|c_1| r_2 + |c_2| r_1 + r_1 r_2``, and the inverse of a disk
not containing 0 is the disk of centre ``conj(c) / (|c|^2 - r^2)`` and radius
``r / (|c|^2 - r^2)`` (exact).  The inputs:

* ``q = e^{-j theta}`` over ``[theta_0, theta_1]``: centre at the midpoint,
  radius the chord ``2 sin(d / 4)`` of the arc ``d = theta_1 - theta_0``;
* ``a = -b_v / m_eff`` and ``b = 1 / (r_w m + 4 J_w / r_w)`` by interval
  arithmetic on the cell; ``a_d = e^{a h}``, ``Gamma = (e^{a h} - 1) / a``
  increasing in ``a``, ``gamma_2 = (e^{a h} - e^{a (h - tau)}) / a``
  increasing in ``a`` and ``tau`` (exact ranges from the corners);
* the loop is written so that nothing is divided by a disk that may hold 0:
  ``S = (1 - q) / ((1 - q) + M)`` with
  ``M = (1 - q) L = [K_p (1 - q) + K_i h + K_d' (1 - q)^2 / (1 - beta q)]
  q b (Gamma - gamma_2 (1 - q)) / (1 - a_d q)``
  (``K_d' = K_d / (T_f + h)``, ``beta = T_f / (T_f + h)``; ``|1 - beta q| >=
  1 - beta`` and ``|1 - a_d q| >= 1 - a_d``), which also holds at
  ``theta = 0``, where the integrator makes ``L`` infinite and ``S = 0``.

So ``|S| <= (|c_N| + r_N) / (|c_D| - r_D)`` on the cell, and the value at the
cell's centre (the same formulas on point intervals) is a lower bound of the
box's supremum.

Branch and bound
----------------
Cells whose upper bound exceeds ``(1 + gap)`` times the best value found
are halved along their widest coordinate (plant ranges relative to the box's
width, ``theta`` relative to ``0.01 pi``); the others are closed.  When none is left the
largest upper bound of the closed cells is the certified Ms: at most
``(1 + gap)`` times a value attained in the box, and not below any sample of
the box (grid or random).  If ``max_cells`` is reached first the bound
returned is the largest upper bound of every cell, still valid, with the
gap actually reached.  The bounds are inflated by ``1e-9`` relative against
floating-point rounding.

Robust stability follows: a finite bound means ``1 + L != 0`` on the unit
circle for every plant of the box; the characteristic polynomial is monic of
fixed degree and ``chi(1) = K_i h b Gamma != 0``; so no closed-loop pole
crosses the unit circle anywhere in the (connected) box, and the loop is
stable at every point when it is at one (the centre is checked).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaavoid_cosim.analysis.robust import PlantPoint, UncertaintyBox, plant_points, spectral_radius
from gaavoid_cosim.controllers.adaptation import GainSet

__all__ = ["MsBound", "certified_ms", "sensitivity_enclosure"]

_INFLATE = 1e-9

#: Width of theta (rad) that counts as much as a plant range's full width when splitting.
_THETA_SCALE = 0.01 * math.pi


@dataclass(frozen=True)
class MsBound:
    """A certified upper bound of Ms over a continuous plant box.

    Attributes
    ----------
    gains : tuple of float
        ``(K_p, K_i, K_d)``.
    bound : float
        Certified ``sup |S|`` over the box and ``0 <= theta <= pi`` (inf when
        no finite bound was found).
    attained : float
        Largest ``|S|`` evaluated at a point of the box (a lower bound).
    attained_at : dict
        That point: mass, wheel radius, viscous loss, latency, ``theta``.
    gap : float
        ``bound / attained - 1`` reached.
    target_gap : float
        The gap asked for.
    converged : bool
        The target gap was reached before ``max_cells``.
    stable : bool
        The closed loop is stable at every point of the box (finite bound and
        the centre stable; see the module docstring).
    cells : int
        Cells evaluated.
    box : UncertaintyBox
    """

    gains: tuple[float, float, float]
    bound: float
    attained: float
    attained_at: dict[str, float]
    gap: float
    target_gap: float
    converged: bool
    stable: bool
    cells: int
    box: UncertaintyBox

    def summary(self) -> dict[str, Any]:
        """JSON-ready values."""
        return {
            "gains": list(self.gains),
            "bound": self.bound,
            "attained": self.attained,
            "attained_at": self.attained_at,
            "gap": self.gap,
            "target_gap": self.target_gap,
            "converged": self.converged,
            "stable": self.stable,
            "cells": self.cells,
        }


# ------------------------------------------------------------------ disk arithmetic


def _mul(c1: np.ndarray, r1: np.ndarray, c2: np.ndarray, r2: np.ndarray) -> tuple[Any, Any]:
    return c1 * c2, np.abs(c1) * r2 + np.abs(c2) * r1 + r1 * r2


def _inv(c: np.ndarray, r: np.ndarray) -> tuple[Any, Any]:
    den = np.abs(c) ** 2 - r**2
    ok = den > 0
    safe = np.where(ok, den, 1.0)
    return np.where(ok, np.conj(c) / safe, 0.0), np.where(ok, r / safe, np.inf)


def _real(lo: np.ndarray, hi: np.ndarray) -> tuple[Any, Any]:
    return (0.5 * (lo + hi)).astype(complex), 0.5 * (hi - lo)


def _gamma(a: np.ndarray, h: float) -> np.ndarray:
    return np.expm1(a * h) / a


def _gamma2(a: np.ndarray, h: float, tau: np.ndarray) -> np.ndarray:
    return (np.exp(a * h) - np.exp(a * (h - tau))) / a


def sensitivity_enclosure(
    gains: Sequence[float],
    lo: np.ndarray,
    hi: np.ndarray,
    frame_rate: float,
    tf: float,
    wheel_inertia: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Upper bound and centre value of ``|S|`` on each cell.

    Parameters
    ----------
    gains : sequence of float
        ``(K_p, K_i, K_d)``.
    lo, hi : numpy.ndarray
        Cells, shape ``(n, 5)``: mass (kg), wheel radius (m), viscous loss
        (N.s/m), latency (frames, 0..1), ``theta = omega h`` (rad, 0..pi);
        or ``(n, 8)`` with the gains ``K_p, K_i, K_d`` as three more
        intervals (then ``gains`` is ignored).
    frame_rate, tf : float
        Hz and the derivative filter's time constant, s.
    wheel_inertia : float
        ``J_w``, kg.m^2.

    Returns
    -------
    upper, centre : numpy.ndarray
        ``sup |S|`` bound per cell (inf where the enclosure fails) and
        ``|S|`` at the cell's centre.
    """
    gains = tuple(float(g) for g in gains) if lo.shape[1] == 5 else (0.0, 0.0, 0.0)
    h = 1.0 / frame_rate
    beta = tf / (tf + h)

    def evaluate(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m0, m1 = lo[:, 0], hi[:, 0]
        r0, r1 = lo[:, 1], hi[:, 1]
        bv0, bv1 = lo[:, 2], hi[:, 2]
        t0, t1 = lo[:, 3] * h, hi[:, 3] * h
        th0, th1 = lo[:, 4], hi[:, 4]
        if lo.shape[1] == 8:
            kp = _real(lo[:, 5], hi[:, 5])
            ki = _real(lo[:, 6] * h, hi[:, 6] * h)
            kdp = _real(lo[:, 7] / (tf + h), hi[:, 7] / (tf + h))
        else:
            kp = _real(np.full(lo.shape[0], gains[0]), np.full(lo.shape[0], gains[0]))
            ki = _real(np.full(lo.shape[0], gains[1] * h), np.full(lo.shape[0], gains[1] * h))
            kdv = gains[2] / (tf + h)
            kdp = _real(np.full(lo.shape[0], kdv), np.full(lo.shape[0], kdv))
        a0 = -bv1 / (m0 + 4 * wheel_inertia / r1**2)
        a1 = -bv0 / (m1 + 4 * wheel_inertia / r0**2)
        b0 = 1.0 / (r1 * m1 + 4 * wheel_inertia / r0)
        b1 = 1.0 / (r0 * m0 + 4 * wheel_inertia / r1)
        ad = _real(np.exp(a0 * h), np.exp(a1 * h))
        gam = _real(_gamma(a0, h), _gamma(a1, h))
        g2 = _real(_gamma2(a0, h, t0), _gamma2(a1, h, t1))
        b = _real(b0, b1)
        tm, d = 0.5 * (th0 + th1), th1 - th0
        rq = 2.0 * np.sin(d / 4.0)
        q = (np.exp(-1j * tm), rq)
        oq = (-np.expm1(-1j * tm), rq)  # 1 - q, exact near theta = 0
        # (1 - q) C
        oq2 = _mul(*oq, *oq)
        fb = _inv((1.0 - beta) + beta * oq[0], beta * oq[1])  # 1 / (1 - beta q)
        dterm = _mul(*_mul(*kdp, *oq2), *fb)
        kpoq = _mul(*kp, *oq)
        cc = (kpoq[0] + ki[0] + dterm[0], kpoq[1] + ki[1] + dterm[1])
        # q b (Gamma - gamma_2 (1 - q)) / (1 - a_d q)
        g2oq = _mul(*g2, *oq)
        num = _mul(*b, gam[0] - g2oq[0], gam[1] + g2oq[1])
        num = _mul(*num, *q)
        one_ad = (1.0 - ad[0], ad[1])
        adoq = _mul(*ad, *oq)
        pden = _inv(one_ad[0] + adoq[0], one_ad[1] + adoq[1])
        plant = _mul(*num, *pden)
        mm = _mul(*cc, *plant)
        dc, dr = oq[0] + mm[0], oq[1] + mm[1]
        return np.abs(oq[0]), oq[1], np.abs(dc) - dr

    n_abs, n_r, d_low = evaluate(lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        upper = np.where(d_low > 0, (n_abs + n_r) / np.where(d_low > 0, d_low, 1.0), np.inf)
    mid = 0.5 * (lo + hi)
    c_abs, _, c_den = evaluate(mid, mid)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = np.where(c_den > 0, c_abs / np.where(c_den > 0, c_den, 1.0), np.inf)
    return upper * (1.0 + _INFLATE), centre


def certified_ms(
    gains: Sequence[float] | GainSet,
    box: UncertaintyBox,
    *,
    gap: float = 0.01,
    max_cells: int = 400_000,
    theta_pieces: int = 48,
    batch: int = 20_000,
    seeds: Sequence[Sequence[float]] = (),
    seed_theta: int = 600,
) -> MsBound:
    """Certified upper bound of Ms over the continuous plant box (branch and bound).

    Parameters
    ----------
    gains : sequence of float or GainSet
        ``(K_p, K_i, K_d)``, or a box of gains (its timing the box's, ``K_i``
        low > 0): then the gains are three more coordinates of the branch and
        bound, and :attr:`MsBound.gains` are the gains where the worst value
        was attained.
    box : UncertaintyBox
        Mass, wheel radius, viscous loss and latency ranges (latency within
        ``[0, 1]`` frame); one frame rate and one ``T_f``.
    gap : float
        Stop when the bound is within ``(1 + gap)`` of a value attained in the box.
    max_cells : int
        Cells evaluated at most (a fault guard on work, counted, not timed).
    theta_pieces : int
        Initial log-spaced pieces of ``theta`` (plus ``[0, theta_min]``).
    batch : int
        Cells split per round (memory).
    seeds : sequence of points
        Extra points ``(mass, wheel radius, viscous loss, latency, theta)`` of
        the box where ``|S|`` is evaluated to start the lower bound (fewer
        cells are split).  The box's own grid (:func:`~gaavoid_cosim.analysis.robust.plant_points`)
        times ``seed_theta`` frequencies always is.
    seed_theta : int
        Frequencies of that grid.

    Returns
    -------
    MsBound
    """
    if box.frame_rate[0] != box.frame_rate[1] or (
        box.derivative_time_constant[0] != box.derivative_time_constant[1]
    ):
        raise ValueError("certified_ms: the box must fix one frame rate and one T_f")
    if box.latency[1] > 1.0:
        raise ValueError(f"certified_ms: latency must be <= 1 frame, got {box.latency}")
    if not (gap > 0 and math.isfinite(gap)):
        raise ValueError(f"certified_ms: gap must be > 0, got {gap!r}")
    rate, tf = box.frame_rate[0], box.derivative_time_constant[0]
    ranges = [box.mass, box.wheel_radius, box.viscous_loss, box.latency]
    gain_set = gains if isinstance(gains, GainSet) else None
    if gain_set is not None:
        if not gain_set.matches(1.0 / rate, tf):
            raise ValueError("certified_ms: the gain set's timing is not the box's")
        if gain_set.ki[0] <= 0:
            raise ValueError("certified_ms: the gain set needs Ki low > 0")
        g = tuple(float(x) for x in 0.5 * (gain_set.low + gain_set.high))
        extra = [gain_set.kp, gain_set.ki, gain_set.kd]
        corners = [tuple(float(x) for x in v) for v in np.unique(gain_set.vertices(), axis=0)]
    else:
        g = tuple(float(x) for x in gains)  # type: ignore[union-attr]
        if len(g) != 3 or g[1] <= 0:
            raise ValueError(f"certified_ms: gains must be (Kp, Ki > 0, Kd), got {gains!r}")
        extra, corners = [], [()]
    edges = np.r_[0.0, np.logspace(-4, math.log10(math.pi), theta_pieces)]
    lo = np.array(
        [[r[0] for r in ranges] + [edges[i]] + [e[0] for e in extra] for i in range(edges.size - 1)]
    )
    hi = np.array(
        [
            [r[1] for r in ranges] + [edges[i + 1]] + [e[1] for e in extra]
            for i in range(edges.size - 1)
        ]
    )
    # theta is split on a 100x finer scale: |S| peaks sharply in frequency, and the
    # disk enclosure's width grows with the arc (measured: 30 to 400 times fewer cells)
    scale = np.array(
        [max(r[1] - r[0], 1e-12) for r in ranges]
        + [_THETA_SCALE]
        + [max(e[1] - e[0], 1e-12) for e in extra]
    )
    jw = box.wheel_inertia
    closed = 0.0
    grid = [
        (p.mass, p.wheel_radius, p.viscous_loss, p.latency, t, *k)
        for p in plant_points(box)
        for t in np.r_[np.logspace(-4, math.log10(math.pi), seed_theta - 1), math.pi]
        for k in corners
    ]
    pts = np.array(grid + [tuple(float(x) for x in s) for s in seeds], dtype=float)
    low = np.r_[[r[0] for r in ranges], 0.0, [e[0] for e in extra]]
    high = np.r_[[r[1] for r in ranges], math.pi, [e[1] for e in extra]]
    if pts.shape[1] != low.size or not np.all((pts >= low) & (pts <= high)):
        raise ValueError("certified_ms: a seed point lies outside the box")
    _, vals = sensitivity_enclosure(g, pts, pts, rate, tf, box.wheel_inertia)
    j = int(np.argmax(vals))
    best, best_at = float(vals[j]), pts[j]
    up, cen = sensitivity_enclosure(g, lo, hi, rate, tf, jw)
    count = lo.shape[0]
    converged = True
    while True:
        i = int(np.argmax(cen)) if cen.size else -1
        if i >= 0 and cen[i] > best:
            best, best_at = float(cen[i]), 0.5 * (lo[i] + hi[i])
        keep = up > best * (1.0 + gap)
        if np.any(~keep):
            closed = max(closed, float(np.max(up[~keep])))
        lo, hi, up = lo[keep], hi[keep], up[keep]
        if not lo.shape[0]:
            break
        if count + 2 * min(lo.shape[0], batch) > max_cells:
            converged = False
            closed = max(closed, float(np.max(up)))
            break
        # split the cells with the largest bounds; the others wait with their bounds
        order = np.argsort(-up)
        split, rest = order[:batch], order[batch:]
        slo, shi = lo[split], hi[split]
        rows = np.arange(slo.shape[0])
        dim = _split_dimension(slo, shi, scale)
        mid = 0.5 * (slo[rows, dim] + shi[rows, dim])
        lo2, hi1 = slo.copy(), shi.copy()
        hi1[rows, dim] = mid
        lo2[rows, dim] = mid
        new_lo, new_hi = np.vstack([slo, lo2]), np.vstack([hi1, shi])
        new_up, cen = sensitivity_enclosure(g, new_lo, new_hi, rate, tf, jw)
        count += new_lo.shape[0]
        # the centre values of the new cells update the lower bound on the next pass
        cen = np.r_[np.full(rest.size, -1.0), cen]
        lo = np.vstack([lo[rest], new_lo])
        hi = np.vstack([hi[rest], new_hi])
        up = np.r_[up[rest], new_up]
    # the lower bound: a dense theta scan around the best point (attained values only)
    scan = np.tile(best_at, (2001, 1))  # theta is column 4 in either layout
    scan[:, 4] = np.clip(best_at[4] + np.linspace(-0.02, 0.02, 2001), 0.0, math.pi)
    _, vals = sensitivity_enclosure(g, scan, scan, rate, tf, jw)
    if float(np.max(vals)) > best:
        best, best_at = float(np.max(vals)), scan[int(np.argmax(vals))]
    bound = closed if best >= 0 else math.inf
    mid = [0.5 * (r[0] + r[1]) for r in ranges]
    centre = PlantPoint(mid[0], mid[1], mid[2], mid[3], rate, tf)
    g_mid = g if gain_set is None else tuple(float(x) for x in 0.5 * (gain_set.low + gain_set.high))
    stable = math.isfinite(bound) and bool(spectral_radius(g_mid, [centre])[0] < 1.0)
    if gain_set is not None:
        g = (float(best_at[5]), float(best_at[6]), float(best_at[7]))
    names = ("mass", "wheel_radius", "viscous_loss", "latency", "theta", "kp", "ki", "kd")
    return MsBound(
        gains=(g[0], g[1], g[2]),
        bound=float(bound),
        attained=float(best),
        attained_at={k: float(v) for k, v in zip(names, best_at, strict=False)},
        gap=float(bound / best - 1.0) if best > 0 else math.inf,
        target_gap=float(gap),
        converged=converged and math.isfinite(bound),
        stable=stable,
        cells=int(count),
        box=box,
    )


def _split_dimension(lo: np.ndarray, hi: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Per cell, the coordinate widest relative to ``scale`` (the split rule)."""
    return np.argmax((hi - lo) / scale, axis=1)
