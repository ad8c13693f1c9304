"""Exact planar geometry of the robot's footprint against disk-shaped obstacles.

The robot's footprint is a solid rectangle of half extents ``(a, b)``: ``a``
along the body's longitudinal axis (the direction ``psi``), ``b`` along its
lateral axis.  Obstacles are solid disks.  The signed distance between the two
solids is

    d = sdf_rect(c_local) - r,

where ``sdf_rect`` is the exact signed distance of the disk centre (expressed
in the body frame) to the rectangle and ``r`` the disk radius.  ``d > 0`` is
the gap between the two surfaces; ``d <= 0`` means contact, and ``-d`` is then
the penetration depth (the shortest translation of the disk that separates
the two solids), also when the disk centre lies inside the rectangle.  The
formula is exact (no sampling): the set of disk centres at signed distance
``d`` from the rectangle is the boundary of the rectangle offset by
``r + d``, a rounded rectangle.

All lengths are in m, angles in rad, in the world frame of
:mod:`gaavoid_cosim.core.signals`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from gaavoid_cosim.core.signals import Bounds

__all__ = [
    "circumscribed_radius",
    "footprint_corners",
    "footprint_disk_distance",
    "footprint_disk_distance_frames",
    "footprint_wall_gaps",
    "footprint_wall_gaps_xy",
    "rectangle_sdf",
    "WALLS",
]

#: The plane's walls, in the order of :func:`footprint_wall_gaps`' columns.
WALLS = ("x_min", "x_max", "y_min", "y_max")


def _half_extents(half_extents: ArrayLike) -> np.ndarray:
    h = np.asarray(half_extents, dtype=float)
    if h.shape != (2,) or not np.all(np.isfinite(h)) or not np.all(h > 0):
        raise ValueError(f"half_extents must be two finite positive lengths (m), got {h!r}")
    return h


def rectangle_sdf(points: ArrayLike, half_extents: ArrayLike) -> np.ndarray:
    """Exact signed distance of points to an axis-aligned rectangle at the origin.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Points in the rectangle's own frame, m.
    half_extents : array_like, shape (2,)
        Half lengths of the rectangle along its x and y axes, m.

    Returns
    -------
    numpy.ndarray, shape (...)
        Distance to the rectangle's boundary, m: positive outside, negative
        inside, zero on the boundary.
    """
    h = _half_extents(half_extents)
    p = np.asarray(points, dtype=float)
    if p.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {p.shape}")
    q = np.abs(p) - h
    outside = np.hypot(np.maximum(q[..., 0], 0.0), np.maximum(q[..., 1], 0.0))
    inside = np.minimum(np.maximum(q[..., 0], q[..., 1]), 0.0)
    return outside + inside


def circumscribed_radius(half_extents: ArrayLike) -> float:
    """Radius of the smallest disk around the footprint's centre that contains it, m."""
    h = _half_extents(half_extents)
    return float(np.hypot(h[0], h[1]))


def footprint_corners(x: float, y: float, psi: float, half_extents: ArrayLike) -> np.ndarray:
    """Corners of the footprint in the world frame, counter-clockwise.

    Parameters
    ----------
    x, y : float
        Footprint centre, m.
    psi : float
        Body yaw, rad.
    half_extents : array_like, shape (2,)
        Half length (along ``psi``) and half width, m.

    Returns
    -------
    numpy.ndarray, shape (4, 2)
        Corners, m, starting at the front-left one (body frame ``(+a, +b)``).
    """
    a, b = _half_extents(half_extents)
    local = np.array([[a, b], [-a, b], [-a, -b], [a, -b]])
    c, s = np.cos(psi), np.sin(psi)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([x, y], dtype=float)


def _to_body(dx: np.ndarray, dy: np.ndarray, psi: np.ndarray | float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def _radii(radii: ArrayLike, n: int) -> np.ndarray:
    r = np.asarray(radii, dtype=float)
    if r.shape != (n,):
        raise ValueError(f"radii must have shape ({n},) to match the centres, got {r.shape}")
    if not np.all(r >= 0):
        raise ValueError(f"radii must be >= 0 (m), got {r!r}")
    return r


def footprint_disk_distance(
    x: float,
    y: float,
    psi: float,
    half_extents: ArrayLike,
    centres: ArrayLike,
    radii: ArrayLike,
) -> np.ndarray:
    """Exact signed distance between the footprint and each of N disks.

    Parameters
    ----------
    x, y : float
        Footprint centre, m.
    psi : float
        Body yaw, rad (orients the footprint).
    half_extents : array_like, shape (2,)
        Half length (along ``psi``) and half width of the footprint, m;
        ``(0.4, 0.4)`` for the 0.8 x 0.8 m robot.
    centres : array_like, shape (N, 2)
        Disk centres, m.
    radii : array_like, shape (N,)
        Disk radii, m (0 gives the distance to a point).

    Returns
    -------
    numpy.ndarray, shape (N,)
        Surface-to-surface distance, m; negative values are penetration
        depths (contact).
    """
    cen = np.asarray(centres, dtype=float)
    if cen.ndim != 2 or cen.shape[1] != 2:
        raise ValueError(f"centres must have shape (N, 2), got {cen.shape}")
    r = _radii(radii, cen.shape[0])
    local = _to_body(cen[:, 0] - float(x), cen[:, 1] - float(y), np.float64(psi))
    return rectangle_sdf(local, half_extents) - r


def footprint_disk_distance_frames(
    x: ArrayLike,
    y: ArrayLike,
    psi: ArrayLike,
    half_extents: ArrayLike,
    centres: ArrayLike,
    radii: ArrayLike,
) -> np.ndarray:
    """Exact signed footprint-disk distances over T frames at once.

    Parameters
    ----------
    x, y, psi : array_like, shape (T,)
        Footprint centre (m) and body yaw (rad) per frame.
    half_extents : array_like, shape (2,)
        Half length (along ``psi``) and half width of the footprint, m.
    centres : array_like, shape (T, N, 2)
        Disk centres per frame, m.
    radii : array_like, shape (N,)
        Disk radii, m (constant over the frames).

    Returns
    -------
    numpy.ndarray, shape (T, N)
        Signed distances, m, as in :func:`footprint_disk_distance`.
    """
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    ps = np.asarray(psi, dtype=float)
    if xs.ndim != 1 or ys.shape != xs.shape or ps.shape != xs.shape:
        raise ValueError(
            f"x, y, psi must be 1-D of one length, got {xs.shape}, {ys.shape}, {ps.shape}"
        )
    cen = np.asarray(centres, dtype=float)
    if cen.ndim != 3 or cen.shape[0] != xs.shape[0] or cen.shape[2] != 2:
        raise ValueError(f"centres must have shape ({xs.shape[0]}, N, 2), got {cen.shape}")
    r = _radii(radii, cen.shape[1])
    local = _to_body(cen[..., 0] - xs[:, None], cen[..., 1] - ys[:, None], ps[:, None])
    return rectangle_sdf(local, half_extents) - r[None, :]


def footprint_wall_gaps(
    x: ArrayLike,
    y: ArrayLike,
    psi: ArrayLike,
    half_extents: ArrayLike,
    bounds: Bounds | tuple[float, float, float, float],
) -> np.ndarray:
    """Exact signed gaps between the footprint and each of the plane's four walls.

    Parameters
    ----------
    x, y, psi : array_like, shape (T,) or scalars
        Footprint centre (m) and body yaw (rad), per frame.
    half_extents : array_like, shape (2,)
        Half length (along ``psi``) and half width of the footprint, m.
    bounds : Bounds or tuple of float
        The plane, m: a :class:`~gaavoid_cosim.core.signals.Bounds` or
        ``(xmin, xmax, ymin, ymax)``.

    Returns
    -------
    numpy.ndarray, shape (T, 4) (or (4,) for scalars)
        Gap to the walls :data:`WALLS` (``x = xmin``, ``x = xmax``,
        ``y = ymin``, ``y = ymax``), m: positive inside the plane, ``<= 0``
        when the footprint touches or crosses that wall (see the module
        docstring).
    """
    a, b = _half_extents(half_extents)
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    ps = np.asarray(psi, dtype=float)
    if ys.shape != xs.shape or ps.shape != xs.shape or xs.ndim > 1:
        raise ValueError(
            f"x, y, psi must be scalars or 1-D of one length, got {xs.shape}, {ys.shape}, "
            f"{ps.shape}"
        )
    if isinstance(bounds, Bounds):
        bounds = (bounds.xmin, bounds.xmax, bounds.ymin, bounds.ymax)
    xmin, xmax, ymin, ymax = (float(v) for v in bounds)
    c, s = np.abs(np.cos(ps)), np.abs(np.sin(ps))
    ex = a * c + b * s
    ey = a * s + b * c
    return np.stack([xs - ex - xmin, xmax - xs - ex, ys - ey - ymin, ymax - ys - ey], axis=-1)


def footprint_wall_gaps_xy(
    x: float,
    y: float,
    psi: float,
    a: float,
    b: float,
    plane: tuple[float, float, float, float],
) -> tuple[float, float, float, float]:
    """:func:`footprint_wall_gaps` of one pose, on floats (the per-frame form).

    Parameters
    ----------
    x, y, psi : float
        Footprint centre (m) and body yaw (rad).
    a, b : float
        Half length (along ``psi``) and half width of the footprint, m, > 0.
    plane : tuple of float
        ``(xmin, xmax, ymin, ymax)``, m.

    Returns
    -------
    tuple of float
        Gaps to the walls :data:`WALLS`, m (``<= 0``: contact).
    """
    c, s = abs(math.cos(psi)), abs(math.sin(psi))
    ex, ey = a * c + b * s, a * s + b * c
    xmin, xmax, ymin, ymax = plane
    return (x - ex - xmin, xmax - x - ex, y - ey - ymin, ymax - y - ey)
