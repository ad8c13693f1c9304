"""Compiled kernels of the world: obstacle motion and perception.

The frame loop moves the obstacles and the stack perceives them once per
frame; in plain numpy each of those is a handful of small array operations
whose call overhead, not their arithmetic, is the cost.  These kernels do the
same arithmetic in one compiled call each, in the same order, so their
results are the same numbers to the last bit as the numpy forms they replace
(:func:`gaavoid_cosim.world.runtime.fold_motion` for the motion; ``np.hypot``
for the distances, which numba's ``math.hypot`` matches bit for bit).

Lengths in m, velocities in m/s, times in s.
"""

from __future__ import annotations

import math

import numpy as np

from gaavoid_cosim.core.compiled import njit_cached

__all__ = ["fold_times", "perceive_select", "step_in_place"]


def _fold(p, v, lo, hi, t):  # pragma: no cover - compiled
    """One coordinate of a disk after ``t`` s: folded into ``[lo, hi]``, and whether it flipped."""
    span = max(hi - lo, 1e-12)
    unfolded = p - lo + v * t
    k = math.floor(unfolded / span)
    rest = unfolded - k * span
    odd = k - 2.0 * math.floor(0.5 * k) == 1.0
    folded = span - rest if odd else rest
    return min(max(lo + folded, lo), hi), odd


def _step_kernel(pos, vel, lo, hi, t):  # pragma: no cover - compiled
    n = pos.shape[0]
    for i in range(n):
        for a in range(2):
            pos[i, a], odd = _fold(pos[i, a], vel[i, a], lo[i, a], hi[i, a], t)
            if odd:
                vel[i, a] = -vel[i, a]


def _motion_kernel(pos, vel, lo, hi, times, out_pos, out_vel):  # pragma: no cover - compiled
    n = pos.shape[0]
    for j in range(times.shape[0]):
        t = times[j]
        for i in range(n):
            for a in range(2):
                out_pos[j, i, a], odd = _fold(pos[i, a], vel[i, a], lo[i, a], hi[i, a], t)
                out_vel[j, i, a] = -vel[i, a] if odd else vel[i, a]


def _perceive_kernel(pos, vel, radii, px, py, reach, surface, out_pos, out_vel, out_r):
    # pragma: no cover - compiled
    n = pos.shape[0]
    j = 0
    for i in range(n):
        d = math.hypot(pos[i, 0] - px, pos[i, 1] - py)
        if surface:
            d = d - radii[i]
        if d <= reach:
            out_pos[j, 0] = pos[i, 0]
            out_pos[j, 1] = pos[i, 1]
            out_vel[j, 0] = vel[i, 0]
            out_vel[j, 1] = vel[i, 1]
            out_r[j] = radii[i]
            j += 1
    return j


# The fold is compiled into both motion kernels (numba reads the global when it compiles them).
_fold = njit_cached(_fold, inline=True)

#: ``step_in_place(pos, vel, lo, hi, t)``: move every disk by ``t`` s, bouncing off
#: its room ``[lo, hi]`` (per axis), in place; the arithmetic of ``fold_motion``.
step_in_place = njit_cached(_step_kernel)

#: ``fold_times(pos, vel, lo, hi, times, out_pos, out_vel)``: every disk at each of
#: ``times`` (s), bouncing off its room, into ``out_pos`` and ``out_vel`` (shape
#: ``(T, N, 2)``); the kernel of :func:`~gaavoid_cosim.world.runtime.fold_motion`.
fold_times = njit_cached(_motion_kernel)

#: ``perceive_select(pos, vel, radii, px, py, reach, surface, out_pos, out_vel, out_r)``:
#: writes the centres, velocities and radii (in world order) of the disks whose
#: centre (``surface`` False) or surface (True) is within ``reach`` m of
#: ``(px, py)`` to the first rows of the ``out_*`` arrays (as long as the inputs);
#: returns how many.
perceive_select = njit_cached(_perceive_kernel)


def warm_up() -> None:
    """Compile both kernels (or load them from numba's cache) on a tiny input."""
    pos = np.array([[1.0, 1.0]])
    vel = np.array([[0.5, -0.5]])
    lo, hi = np.zeros((1, 2)), np.full((1, 2), 2.0)
    step_in_place(pos, vel, lo, hi, 0.1)
    perceive_select(pos, vel, np.array([0.2]), 0.0, 0.0, 4.0, True, pos * 0, vel * 0, lo[0] * 0)
