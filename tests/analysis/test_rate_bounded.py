"""Rate-bounded parameter-dependent Lyapunov functions, checked along moving-gain runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaavoid_cosim.analysis import certificates, rate_bounded, robust
from gaavoid_cosim.controllers.adaptation import GainSet, ProjectedGradientConfig, step_bound

cvxpy = pytest.importorskip("cvxpy")

#: Only K_p moves (K_i, K_d points): 6 vertices, a fast LMI; the equilibrium does not move.
KP_ONLY = GainSet(kp=(16.0, 32.0), ki=(0.8, 0.8), kd=(1.0, 1.0))


def _nominal_box() -> robust.UncertaintyBox:
    return robust.UncertaintyBox(
        mass=(38.0, 38.0),
        wheel_radius=(0.1, 0.1),
        viscous_loss=(4.0, 4.0),
        rolling_resistance=(0.015, 0.015),
        latency=(0.0, 0.0),
        frame_rate=(30.0, 30.0),
        derivative_time_constant=(0.1, 0.1),
    )


def test_rate_bound_is_the_laws_step_bound_per_gain() -> None:
    cfg = ProjectedGradientConfig()
    d = rate_bounded.rate_bound(0.2, cfg)
    assert d == pytest.approx(tuple(s * step_bound(0.2, cfg) for s in cfg.scales))
    with pytest.raises(ValueError, match="e_max"):
        rate_bounded.rate_bound(0.0)


def test_pair_vertices_span_the_admissible_moves() -> None:
    v = np.array(rate_bounded._pairs(16.0, 32.0, 2.5))
    assert len(v) == 6
    assert np.all(np.abs(v[:, 1] - v[:, 0]) <= 2.5 + 1e-12)
    assert np.all((v >= 16.0) & (v <= 32.0))
    # a random admissible move lies in the hexagon (a convex combination of the vertices)
    from scipy.optimize import linprog

    rng = np.random.default_rng(3)
    for _ in range(20):
        t = rng.uniform(16, 32)
        tp = float(np.clip(t + rng.uniform(-2.5, 2.5), 16, 32))
        res = linprog(
            np.zeros(6), A_eq=np.vstack([v.T, np.ones(6)]), b_eq=[t, tp, 1.0], bounds=(0, None)
        )
        assert res.status == 0
    assert rate_bounded._pairs(1.0, 1.0, 0.1) == [(1.0, 1.0)]
    assert len(rate_bounded._pairs(0.0, 1.0, 5.0)) == 4


def _moving_run(cert, gains: GainSet, steps: int, rng, x0, u_star=None, eps=None):
    """Gains moving within the rate bound (random); V(x, theta) along the run."""
    p = robust.nominal_point()
    ad, g1, g2, _ = p.coefficients()
    h, tf = p.h, p.derivative_time_constant
    m = robust._regressor_map(h, tf)
    bu = np.array([g1, 1.0, 0.0, 0.0, 0.0])
    t = np.diag(certificates._SCALES)
    ti = np.diag(1.0 / certificates._SCALES)
    th = gains.low + rng.uniform(size=3) * (gains.high - gains.low)
    x = x0.copy()
    vs, ys = [], []
    for _ in range(steps):
        xs = ti @ x
        vs.append(float(xs @ cert.p_of(th) @ xs))
        a_cl = robust._closed_loop(th, ad, g1, g2, h, tf)
        y = float(th @ m @ x)
        ys.append(y)
        phi = 0.0 if u_star is None else y - (min(max(u_star + y, -40.0), 20.0) - u_star)
        x = a_cl @ x - bu * phi
        # the law's move: bounded by delta, extreme moves half of the time, inside the box
        move = np.asarray(cert.delta) * rng.choice([-1.0, 1.0, 0.3], size=3)
        th = np.clip(th + move, gains.low, gains.high)
    return np.array(vs), np.array(ys), t


def test_unsaturated_certificate_holds_along_moving_gains() -> None:
    cert = rate_bounded.rate_bounded_certificate(KP_ONLY, robust.nominal_point(), rho=0.9999)
    assert cert.feasible and cert.min_eig >= 0 and cert.vertices == 6
    rng = np.random.default_rng(0)
    x0 = np.array([0.1, 0.0, 0.0, 0.0, 0.0])
    v, _, _ = _moving_run(cert, KP_ONLY, 600, rng, x0)
    assert np.all(v[1:] <= v[:-1] * cert.rho**2 * (1 + 1e-9) + 1e-15)
    assert v[-1] < v[0]


def test_saturated_certificate_holds_along_a_step_with_moving_gains() -> None:
    box = _nominal_box()
    # a step that saturates needs errors near 1 m/s: the gains may move 10, 0.5, 0.5 per frame
    cert = rate_bounded.rate_bounded_certificate(
        KP_ONLY, robust.nominal_point(), e_max=1.0, rho=0.9999, eps=0.3, box=box
    )
    assert cert.feasible and cert.step > 0 and cert.delta[0] == pytest.approx(10.0)
    u_star = 0.1 * (0.015 * 38.0 * 9.81 + 4.0 * 2.0)
    z = np.array([1.0, 0.4, 0.4 / 0.8, 0.0, 0.0])
    rng = np.random.default_rng(1)
    v, y, _ = _moving_run(cert, KP_ONLY, 900, rng, -0.99 * cert.step * z, u_star=u_star)
    slab = (20.0 - (0.1 * (0.015 * 38 * 9.81 + 4 * 3.5)) - 2.0) / 0.3
    assert np.max(np.abs(y)) > 20.0 - u_star  # the step saturates
    assert np.max(v) <= 1.0 and np.max(np.abs(y)) <= slab * (1 + 1e-9)
    assert np.all(v[1:] <= v[:-1] * cert.rho**2 * (1 + 1e-9) + 1e-15)


def test_a_decay_faster_than_a_frozen_corner_is_refused() -> None:
    """Frozen gains are an admissible sequence: rho below a corner's spectral radius fails."""
    p = robust.nominal_point()
    r = max(
        float(np.max(np.abs(np.linalg.eigvals(robust.closed_loop_matrix(k, p)))))
        for k in KP_ONLY.vertices()
    )
    cert = rate_bounded.rate_bounded_certificate(KP_ONLY, p, rho=r * 0.9995)
    assert not cert.feasible and math.isnan(cert.step)


def test_rate_bounded_rejects_bad_settings() -> None:
    p = robust.nominal_point()
    with pytest.raises(ValueError, match="rho"):
        rate_bounded.rate_bounded_certificate(KP_ONLY, p, rho=1.0)
    with pytest.raises(ValueError, match="box"):
        rate_bounded.rate_bounded_certificate(KP_ONLY, p, eps=0.3)
    with pytest.raises(ValueError, match="eps"):
        rate_bounded.rate_bounded_certificate(KP_ONLY, p, eps=1.5, box=_nominal_box())
    with pytest.raises(ValueError, match="delta"):
        rate_bounded.rate_bounded_certificate(KP_ONLY, p, delta=(1.0, -1.0, 0.0))
    with pytest.raises(ValueError, match="Ki"):
        rate_bounded.rate_bounded_certificate(GainSet(kp=(1, 2), ki=(0, 1), kd=(0, 0)), p)


def test_grid_certificate_holds_at_the_plants_of_its_point() -> None:
    """One grid point with both extremes of b; the P found decreases at a plant inside."""
    box = robust.PLANT_BOX
    g = rate_bounded.grid_certificate(KP_ONLY, box, [(-0.1, 1.0)], rho=0.9999)
    assert g.feasible and g.failed == () and g.summary()["points"] == 1
    cert = g.certificates[0]
    # a plant with this loss pole and latency and an intermediate b: A(theta)' P A(theta) <= rho^2 P
    h = 1.0 / 30.0
    b = 0.5 * (
        min(p.b for p in robust.plant_points(box)) + max(p.b for p in robust.plant_points(box))
    )
    a = -0.1
    ad, g1 = math.exp(a * h), 0.0
    g2 = b * (math.exp(a * h) - 1.0) / a
    t = np.diag(certificates._SCALES)
    ti = np.diag(1.0 / certificates._SCALES)
    for kp in (16.0, 24.0, 32.0):
        k = (kp, 0.8, 1.0)
        am = ti @ robust._closed_loop(k, ad, g1, g2, h, 0.1) @ t
        for kp_next in (max(16.0, kp - cert.delta[0]), kp, min(32.0, kp + cert.delta[0])):
            pn = cert.p_of((kp_next, 0.8, 1.0))
            pc = cert.p_of(k)
            w = np.linalg.eigvalsh(cert.rho**2 * pc - am.T @ pn @ am)
            assert w[0] >= -1e-9
