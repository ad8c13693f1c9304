"""Tests of gaavoid_cosim.world.geometry: exact footprint-disk signed distance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaavoid_cosim.world.geometry import (
    circumscribed_radius,
    footprint_corners,
    footprint_disk_distance,
    footprint_disk_distance_frames,
    rectangle_sdf,
)

SQUARE = (0.4, 0.4)  # half extents of the 0.8 x 0.8 m robot


def _brute_signed_distance(x, y, psi, half, centres, radii, per_edge=1201):
    """Signed distance by sampling the rectangle's boundary densely (independent of the sdf)."""
    a, b = half
    rot = np.array([[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]])
    corners = np.array([[a, b], [-a, b], [-a, -b], [a, -b]]) @ rot.T + [x, y]  # CCW
    s = np.linspace(0.0, 1.0, per_edge)[:, None]
    boundary = np.concatenate(
        [corners[i] + s * (corners[(i + 1) % 4] - corners[i]) for i in range(4)]
    )
    dist = np.min(np.linalg.norm(centres[:, None, :] - boundary[None], axis=2), axis=1)
    # Inside a CCW convex polygon: left of (or on) every edge.
    edges = np.roll(corners, -1, axis=0) - corners
    rel = centres[:, None, :] - corners[None]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    inside = np.all(cross >= 0, axis=1)
    spacing = 2 * max(a, b) / (per_edge - 1)
    return np.where(inside, -dist, dist) - radii, spacing


def test_axis_aligned_known_values():
    centres = np.array([[1.0, 0.0], [0.0, -0.9], [1.0, 1.0], [0.0, 0.0], [0.3, 0.1]])
    radii = np.array([0.2, 0.1, 0.1, 0.1, 0.0])
    got = footprint_disk_distance(0.0, 0.0, 0.0, SQUARE, centres, radii)
    expected = [0.4, 0.4, np.hypot(0.6, 0.6) - 0.1, -0.5, -0.1]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_rectangle_orientation_matters():
    # 1.0 m long (along psi) x 0.4 m wide; a point 0.8 m ahead of the centre.
    half = (0.5, 0.2)
    ahead = np.array([[0.8, 0.0]])
    assert footprint_disk_distance(0, 0, 0.0, half, ahead, [0.0])[0] == pytest.approx(0.3)
    assert footprint_disk_distance(0, 0, np.pi / 2, half, ahead, [0.0])[0] == pytest.approx(0.6)


def test_rotated_45_degrees_corner_points_at_disk():
    d, r = 2.0, 0.25
    got = footprint_disk_distance(1.0, -2.0, np.pi / 4, SQUARE, [[1.0 + d, -2.0]], [r])
    assert got[0] == pytest.approx(d - np.hypot(0.4, 0.4) - r, abs=1e-12)


def test_symmetries_of_the_square():
    rng = np.random.default_rng(1)
    centres = rng.uniform(-3, 3, size=(200, 2))
    radii = rng.uniform(0, 0.5, size=200)
    base = footprint_disk_distance(0.2, -0.1, 0.3, SQUARE, centres, radii)
    for psi in (0.3 + 2 * np.pi, 0.3 + np.pi / 2, 0.3 - np.pi):
        np.testing.assert_allclose(
            footprint_disk_distance(0.2, -0.1, psi, SQUARE, centres, radii), base, atol=1e-12
        )


@pytest.mark.parametrize("psi", [0.0, 0.3, np.pi / 4, 1.2, -2.5, np.pi])
@pytest.mark.parametrize("half", [(0.4, 0.4), (0.6, 0.25)])
def test_matches_brute_force_sampling(psi, half):
    rng = np.random.default_rng(7)
    x, y = 3.0, 4.0
    centres = np.concatenate(
        [
            rng.uniform([1.5, 2.5], [4.5, 5.5], size=(300, 2)),  # around, many near the edges
            rng.uniform([x - 0.2, y - 0.2], [x + 0.2, y + 0.2], size=(40, 2)),  # inside
        ]
    )
    radii = rng.uniform(0.0, 0.3, size=len(centres))
    got = footprint_disk_distance(x, y, psi, half, centres, radii)
    brute, spacing = _brute_signed_distance(x, y, psi, half, centres, radii)
    np.testing.assert_allclose(got, brute, atol=spacing)
    assert np.any(got < 0) and np.any(got > 0)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5, 5),
    y=st.floats(-5, 5),
    psi=st.floats(-7, 7),
    a=st.floats(0.05, 1.0),
    b=st.floats(0.05, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_matches_brute_force(x, y, psi, a, b, seed):
    rng = np.random.default_rng(seed)
    centres = np.array([x, y]) + rng.uniform(-2, 2, size=(30, 2))
    radii = rng.uniform(0, 0.4, size=30)
    got = footprint_disk_distance(x, y, psi, (a, b), centres, radii)
    brute, spacing = _brute_signed_distance(x, y, psi, (a, b), centres, radii, per_edge=801)
    np.testing.assert_allclose(got, brute, atol=spacing + 1e-9)


def test_penetration_depth_is_the_separating_translation():
    # A disk whose centre is inside the footprint must move out by (depth) to just touch it.
    centre = np.array([[0.1, 0.25]])  # nearest edge y = 0.4 at 0.15
    depth = -footprint_disk_distance(0, 0, 0, SQUARE, centre, [0.2])[0]
    assert depth == pytest.approx(0.35)
    moved = centre + [0.0, depth]
    assert footprint_disk_distance(0, 0, 0, SQUARE, moved, [0.2])[0] == pytest.approx(0.0)


def test_frames_version_equals_per_frame_calls():
    rng = np.random.default_rng(3)
    t, n = 25, 7
    xs, ys = rng.uniform(0, 10, t), rng.uniform(0, 20, t)
    psis = rng.uniform(-np.pi, np.pi, t)
    centres = rng.uniform(0, 10, size=(t, n, 2))
    radii = rng.uniform(0.1, 0.3, n)
    half = (0.5, 0.3)
    got = footprint_disk_distance_frames(xs, ys, psis, half, centres, radii)
    assert got.shape == (t, n)
    for k in range(t):
        np.testing.assert_allclose(
            got[k], footprint_disk_distance(xs[k], ys[k], psis[k], half, centres[k], radii)
        )


def test_corners_lie_on_the_footprint_boundary():
    corners = footprint_corners(2.0, 1.0, 0.7, (0.5, 0.3))
    np.testing.assert_allclose(
        footprint_disk_distance(2.0, 1.0, 0.7, (0.5, 0.3), corners, np.zeros(4)), 0, atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.norm(corners - [2.0, 1.0], axis=1), np.hypot(0.5, 0.3))
    assert circumscribed_radius(SQUARE) == pytest.approx(0.5657, abs=1e-4)


def test_rectangle_sdf_inside_and_outside():
    pts = np.array([[0.0, 0.0], [0.4, 0.0], [0.5, 0.0], [0.5, 0.5], [0.1, 0.3]])
    np.testing.assert_allclose(
        rectangle_sdf(pts, SQUARE), [-0.4, 0.0, 0.1, np.hypot(0.1, 0.1), -0.1], atol=1e-12
    )


def test_empty_obstacle_set():
    assert footprint_disk_distance(0, 0, 0, SQUARE, np.zeros((0, 2)), np.zeros(0)).shape == (0,)
    got = footprint_disk_distance_frames(
        np.zeros(4), np.zeros(4), np.zeros(4), SQUARE, np.zeros((4, 0, 2)), np.zeros(0)
    )
    assert got.shape == (4, 0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"half_extents": (0.4, -0.1)}, "half_extents"),
        ({"half_extents": (0.4,)}, "half_extents"),
        ({"centres": np.zeros((3, 3))}, "centres"),
        ({"radii": np.zeros(2)}, "radii"),
        ({"radii": np.array([0.1, -0.1, 0.1])}, "radii"),
    ],
)
def test_bad_inputs_raise(kwargs, match):
    args = {"half_extents": SQUARE, "centres": np.zeros((3, 2)), "radii": np.full(3, 0.1)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        footprint_disk_distance(0.0, 0.0, 0.0, **args)


def test_frames_shape_mismatch_raises():
    with pytest.raises(ValueError, match="centres"):
        footprint_disk_distance_frames(
            np.zeros(3), np.zeros(3), np.zeros(3), SQUARE, np.zeros((4, 2, 2)), np.zeros(2)
        )
    with pytest.raises(ValueError, match="x, y, psi"):
        footprint_disk_distance_frames(
            np.zeros(3), np.zeros(2), np.zeros(3), SQUARE, np.zeros((3, 2, 2)), np.zeros(2)
        )


def test_wall_gaps_are_the_corners_nearest_each_wall() -> None:
    from gaavoid_cosim.core.signals import Bounds
    from gaavoid_cosim.world.geometry import WALLS, footprint_wall_gaps, footprint_wall_gaps_xy

    rng = np.random.default_rng(4)
    bounds = Bounds(0.0, 10.0, 0.0, 20.0)
    half = np.array([0.5, 0.3])
    x, y = rng.uniform(-1, 11, 200), rng.uniform(-1, 21, 200)
    psi = rng.uniform(-np.pi, np.pi, 200)
    gaps = footprint_wall_gaps(x, y, psi, half, bounds)
    assert gaps.shape == (200, len(WALLS))
    for k in range(200):
        c = footprint_corners(x[k], y[k], psi[k], half)
        want = [c[:, 0].min(), 10.0 - c[:, 0].max(), c[:, 1].min(), 20.0 - c[:, 1].max()]
        np.testing.assert_allclose(gaps[k], want, atol=1e-12)
    for k in range(0, 200, 7):  # the per-frame form: the same numbers
        xy = footprint_wall_gaps_xy(x[k], y[k], psi[k], 0.5, 0.3, (0.0, 10.0, 0.0, 20.0))
        np.testing.assert_allclose(xy, gaps[k], rtol=0, atol=1e-12)
    one = footprint_wall_gaps(0.4, 5.0, 0.0, (0.4, 0.4), (0.0, 10.0, 0.0, 20.0))
    np.testing.assert_allclose(one, [0.0, 9.2, 4.6, 14.6], atol=1e-15)
