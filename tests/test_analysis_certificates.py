"""Certified Ms bounds (branch and bound) and invariant ellipsoids of the saturated loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaavoid_cosim.analysis import certificates, ms_bound, robust
from gaavoid_cosim.controllers.adaptation import GainSet

TABLE4 = (20.0, 0.8, 8.0)
CORNER = (32.0, 2.0, 1.0)
JW = robust.PLANT_BOX.wheel_inertia


def _point_box(**kw) -> robust.UncertaintyBox:
    base = dict(
        mass=(38.0, 38.0),
        wheel_radius=(0.1, 0.1),
        viscous_loss=(4.0, 4.0),
        rolling_resistance=(0.015, 0.015),
        latency=(0.0, 0.0),
        frame_rate=(30.0, 30.0),
        derivative_time_constant=(0.1, 0.1),
    )
    base.update(kw)
    return robust.UncertaintyBox(**base)


def _gains(g) -> GainSet:
    return GainSet(kp=(g[0], g[0]), ki=(g[1], g[1]), kd=(g[2], g[2]))


# ----------------------------------------------------------------------------- Ms bound


def test_point_evaluation_is_the_loop_response() -> None:
    p = robust.PlantPoint(45.0, 0.095, 3.0, 0.4, 30.0, 0.1)
    th = np.linspace(1e-3, math.pi, 9)
    pts = np.array([[45.0, 0.095, 3.0, 0.4, t] for t in th])
    _, centre = ms_bound.sensitivity_enclosure(TABLE4, pts, pts, 30.0, 0.1, JW)
    exact = np.abs(1.0 / (1.0 + robust.loop_response(TABLE4, [p], th)[0]))
    np.testing.assert_allclose(centre, exact, rtol=1e-12)


def test_enclosure_contains_every_sampled_point_of_its_cell() -> None:
    rng = np.random.default_rng(3)
    lo_box = np.array([30.0, 0.09, 2.0, 0.0, 0.0])
    hi_box = np.array([60.0, 0.11, 8.0, 1.0, math.pi])
    centre = lo_box + (hi_box - lo_box) * rng.random((200, 5))
    width = (hi_box - lo_box) * rng.random((200, 5)) * np.array([0.05, 0.05, 0.05, 0.1, 0.01])
    lo = np.clip(centre - width, lo_box, hi_box)
    hi = np.clip(centre + width, lo_box, hi_box)
    upper, _ = ms_bound.sensitivity_enclosure(CORNER, lo, hi, 30.0, 0.1, JW)
    # a wide cell may get no finite bound (that is sound); most of these do
    assert np.mean(np.isfinite(upper)) > 0.9
    for _ in range(20):
        pts = lo + (hi - lo) * rng.random(lo.shape)
        _, val = ms_bound.sensitivity_enclosure(CORNER, pts, pts, 30.0, 0.1, JW)
        assert np.all(val <= upper)


def test_nominal_bound_brackets_the_nominal_ms() -> None:
    r = ms_bound.certified_ms(TABLE4, _point_box(), gap=0.01)
    ms = robust.robust_margins(TABLE4, [robust.nominal_point()]).ms_max
    assert r.converged and r.stable
    assert ms == pytest.approx(1.585, abs=5e-4)
    assert ms <= r.bound <= ms * 1.01
    assert r.attained <= r.bound


def test_plant_box_bound_is_above_the_grid_and_within_the_gap() -> None:
    r = ms_bound.certified_ms(CORNER, robust.PLANT_BOX, gap=0.01)
    grid = robust.robust_margins(CORNER, robust.PLANT_BOX).ms_max
    assert grid == pytest.approx(1.935, abs=1e-3)
    assert r.converged and r.stable
    assert grid <= r.bound <= r.attained * 1.0101
    assert r.attained <= grid * (1 + 1e-9)


@pytest.mark.slow
def test_a_gain_box_bound_covers_every_gain_in_it() -> None:
    gs = GainSet(kp=(30.0, 32.0), ki=(1.8, 2.0), kd=(0.8, 1.0))
    r = ms_bound.certified_ms(gs, robust.PLANT_BOX, gap=0.03)
    assert r.converged and r.stable
    rng = np.random.default_rng(1)
    inside = [gs.low + (gs.high - gs.low) * rng.random(3) for _ in range(3)]
    for g in [*gs.vertices(), *inside]:
        assert robust.robust_margins(tuple(g), robust.PLANT_BOX, n_theta=400).ms_max <= r.bound
    assert gs.contains(r.gains) and r.bound <= r.attained * 1.0301


def test_an_unstable_box_gets_no_finite_bound() -> None:
    r = ms_bound.certified_ms((200.0, 2.0, 1.0), robust.PLANT_BOX, max_cells=20_000)
    assert not r.converged and not r.stable and r.bound == math.inf


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gap": 0.0}, "gap"),
        ({"gap": math.nan}, "gap"),
    ],
)
def test_ms_bound_rejects_bad_settings(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        ms_bound.certified_ms(TABLE4, _point_box(), **kwargs)


def test_ms_bound_rejects_bad_boxes() -> None:
    with pytest.raises(ValueError, match="latency"):
        ms_bound.certified_ms(TABLE4, _point_box(latency=(0.0, 2.0)))
    with pytest.raises(ValueError, match="one frame rate"):
        ms_bound.certified_ms(TABLE4, robust.FULL_BOX)
    with pytest.raises(ValueError, match="Ki > 0"):
        ms_bound.certified_ms((20.0, 0.0, 8.0), _point_box())
    with pytest.raises(ValueError, match="outside the box"):
        ms_bound.certified_ms(TABLE4, _point_box(), seeds=[(50.0, 0.1, 4.0, 0.0, 1.0)])


# ------------------------------------------------------------------------ ellipsoids

cvxpy = pytest.importorskip("cvxpy")


def _saturated_run(cert, gains, lin_point: robust.PlantPoint, dr: float, frames: int):
    """The saturated loop in deviation coordinates from a set-point step; V along it."""
    ad, g1, g2, _ = lin_point.coefficients()
    h, tf = lin_point.h, lin_point.derivative_time_constant
    a_cl = robust._closed_loop(gains, ad, g1, g2, h, tf)
    km = np.asarray(gains) @ robust._regressor_map(h, tf)
    bu = np.array([g1, 1.0, 0.0, 0.0, 0.0])
    a0 = a_cl - np.outer(bu, km)
    u_star = lin_point.wheel_radius * (0.015 * 38.0 * 9.81 + 4.0 * 2.0)  # set point 2 m/s
    z = np.array([1.0, 4.0 * 0.1, 4.0 * 0.1 / gains[1], 0.0, 0.0])
    x = -dr * z
    p = cert.cells[0].p
    vs, ys = [], []
    for _ in range(frames):
        y = float(km @ x)
        applied = min(max(u_star + y, -40.0), 20.0) - u_star
        vs.append(float(x @ p @ x))
        ys.append(y)
        x = a0 @ x + bu * applied
    return np.array(vs), np.array(ys), x


def test_nominal_ellipsoid_holds_along_a_saturated_step() -> None:
    cert = certificates.invariant_ellipsoid(_gains(TABLE4), _point_box())
    assert cert.feasible and len(cert.cells) == 1
    c = cert.cells[0]
    assert c.min_eig >= 0.0 and c.step > 0.5
    p = robust.nominal_point()
    v, y, x_end = _saturated_run(cert, TABLE4, p, 0.99 * cert.step, 3000)
    # the step saturates: the linear command exceeds the headroom
    assert np.max(np.abs(y)) > 16.0
    assert v[0] <= 1.0
    # V decreases by rho^2 per frame (up to rounding), inside the ellipsoid throughout
    assert np.all(v[1:] <= v[:-1] * c.rho**2 * (1 + 1e-9) + 1e-15)
    assert np.max(v) <= 1.0
    # 100 s of the covered step: V has halved about six times (halving time about 17 s)
    assert v[-1] < 0.05 * v[0]
    assert float(x_end @ c.p @ x_end) < v[-1]
    assert cert.halving_time == pytest.approx(
        cert.frame_period * math.log(2) / (-2 * math.log(cert.rho)), rel=1e-12
    )


def test_one_cell_holds_at_plants_inside_it() -> None:
    box = _point_box(mass=(36.0, 40.0), viscous_loss=(3.5, 4.5), latency=(0.0, 0.5))
    cert = certificates.invariant_ellipsoid(_gains(TABLE4), box, eps_values=(0.15,), max_depth=0)
    assert cert.feasible
    c = cert.cells[0]
    rng = np.random.default_rng(0)
    h, tf = 1 / 30, 0.1
    t = np.diag(certificates._SCALES)
    scale = float(np.max(np.abs(t @ c.p @ t)))
    for _ in range(20):
        u = rng.random(3)
        pt = robust.PlantPoint(36 + 4 * u[0], 0.1, 3.5 + u[1], 0.5 * u[2], 30.0, tf)
        ad, g1, g2, _ = pt.coefficients()
        a_cl = robust._closed_loop(TABLE4, ad, g1, g2, h, tf)
        # the decrease inequality at this interior plant, with the cell's P and no tau search:
        # V(x+) <= rho^2 V(x) for the linear loop (phi = 0 is in the sector)
        lhs = a_cl.T @ c.p @ a_cl - c.rho**2 * c.p
        assert np.max(np.linalg.eigvalsh(t @ lhs @ t)) <= 1e-9 * scale


def test_plant_box_cells_cover_the_latency_range() -> None:
    box = _point_box(latency=(0.0, 1.0))
    cert = certificates.invariant_ellipsoid(_gains(CORNER), box, eps_values=(0.3,))
    assert cert.feasible
    lat = sorted(c.latency for c in cert.cells)
    assert lat[0][0] == 0.0 and lat[-1][1] == 1.0
    assert all(a[1] == b[0] for a, b in zip(lat, lat[1:], strict=False))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rho": 1.0}, "rho"),
        ({"eps_values": (0.0,)}, "eps_values"),
        ({"speeds": (0.0, 1.0)}, "speeds"),
        ({"u_max": 1.0}, "headroom"),
    ],
)
def test_ellipsoid_rejects_bad_settings(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        certificates.invariant_ellipsoid(_gains(TABLE4), _point_box(), **kwargs)


def test_ellipsoid_rejects_bad_domains() -> None:
    with pytest.raises(ValueError, match="latency"):
        certificates.invariant_ellipsoid(_gains(TABLE4), _point_box(latency=(0.0, 1.5)))
    with pytest.raises(ValueError, match="Ki low"):
        certificates.invariant_ellipsoid(_gains((20.0, 0.0, 8.0)), _point_box())
    with pytest.raises(ValueError, match="timing"):
        certificates.invariant_ellipsoid(
            GainSet(kp=(20, 20), ki=(1, 1), kd=(1, 1), sample_time=0.05), _point_box()
        )
