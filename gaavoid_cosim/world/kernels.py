"""Compiled per-frame kernels of the world: obstacle motion and perception.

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

import numba
import numpy as np

__all__ = ["perceive_select", "step_in_place"]


def _step_kernel(pos, vel, lo, hi, t):  # pragma: no cover - compiled
    n = pos.shape[0]
    for i in range(n):
        for a in range(2):
            span = max(hi[i, a] - lo[i, a], 1e-12)
            unfolded = pos[i, a] - lo[i, a] + vel[i, a] * t
            k = math.floor(unfolded / span)
            rest = unfolded - k * span
            odd = k - 2.0 * math.floor(0.5 * k) == 1.0
            folded = span - rest if odd else rest
            pos[i, a] = min(max(lo[i, a] + folded, lo[i, a]), hi[i, a])
            if odd:
                vel[i, a] = -vel[i, a]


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


def _compile(fn):
    try:
        return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)
    except RuntimeError:  # no writable cache location: compile in every process
        return numba.njit(cache=False, error_model="numpy", nogil=True)(fn)


#: ``step_in_place(pos, vel, lo, hi, t)``: move every disk by ``t`` s, bouncing off
#: its room ``[lo, hi]`` (per axis), in place; the arithmetic of ``fold_motion``.
step_in_place = _compile(_step_kernel)

#: ``perceive_select(pos, vel, radii, px, py, reach, surface, out_pos, out_vel, out_r)``:
#: writes the centres, velocities and radii (in world order) of the disks whose
#: centre (``surface`` False) or surface (True) is within ``reach`` m of
#: ``(px, py)`` to the first rows of the ``out_*`` arrays (as long as the inputs);
#: returns how many.
perceive_select = _compile(_perceive_kernel)


def warm_up() -> None:
    """Compile both kernels (or load them from numba's cache) on a tiny input."""
    pos = np.array([[1.0, 1.0]])
    vel = np.array([[0.5, -0.5]])
    lo, hi = np.zeros((1, 2)), np.full((1, 2), 2.0)
    step_in_place(pos, vel, lo, hi, 0.1)
    perceive_select(pos, vel, np.array([0.2]), 0.0, 0.0, 4.0, True, pos * 0, vel * 0, lo[0] * 0)
