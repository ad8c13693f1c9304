"""The Lur'e-Postnikov region with the slope multiplier, checked against the saturated loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaavoid_cosim.analysis import absolute_stability, certificates, robust
from gaavoid_cosim.controllers.adaptation import GainSet

cvxpy = pytest.importorskip("cvxpy")

CORNER = (32.0, 2.0, 1.0)
TABLE4 = (20.0, 0.8, 8.0)


def _nominal() -> robust.UncertaintyBox:
    return robust.UncertaintyBox(
        mass=(38.0, 38.0),
        wheel_radius=(0.1, 0.1),
        viscous_loss=(4.0, 4.0),
        rolling_resistance=(0.015, 0.015),
        latency=(0.0, 0.0),
        frame_rate=(30.0, 30.0),
        derivative_time_constant=(0.1, 0.1),
    )


def _gains(g) -> GainSet:
    return GainSet(kp=(g[0], g[0]), ki=(g[1], g[1]), kd=(g[2], g[2]))


def _run(cert, gains, dr: float, frames: int, u_star: float):
    """Saturated loop (deviation coordinates) from a set-point step; V(x, phi(Cx)) along it."""
    p = robust.nominal_point()
    ad, g1, g2, _ = p.coefficients()
    h, tf = p.h, p.derivative_time_constant
    a_cl = robust._closed_loop(gains, ad, g1, g2, h, tf)
    km = np.asarray(gains) @ robust._regressor_map(h, tf)
    bu = np.array([g1, 1.0, 0.0, 0.0, 0.0])
    z = np.array([1.0, 0.4, 0.4 / gains[1], 0.0, 0.0])
    x = -dr * z
    vs, ys = [], []
    for _ in range(frames):
        y = float(km @ x)
        phi = y - (min(max(u_star + y, -40.0), 20.0) - u_star)
        xi = np.r_[x, phi]
        vs.append(float(xi @ cert.p @ xi))
        ys.append(y)
        x = a_cl @ x - bu * phi
    return np.array(vs), np.array(ys)


def test_region_holds_along_a_deeply_saturated_step() -> None:
    cert = absolute_stability.lure_region(_gains(CORNER), _nominal(), eps=0.05)
    assert cert.feasible and cert.min_eig >= 0.0
    # the covered step is set by the slab: the first command may be 1/eps times the headroom
    assert cert.step > 3.0
    # set point 2 m/s: u* = r_w (c_rr m g + b_v v)
    u_star = 0.1 * (0.015 * 38.0 * 9.81 + 4.0 * 2.0)
    v, y = _run(cert, CORNER, 0.99 * cert.step, 2000, u_star)
    assert np.max(np.abs(y)) > 10 * cert.headroom  # far into saturation
    assert np.max(np.abs(y)) <= cert.slab  # never leaves the slab
    assert v[0] <= 1.0
    assert np.all(v[1:] <= v[:-1] * cert.rho**2 * (1 + 1e-9) + 1e-15)
    assert v[-1] < 0.5 * v[0]


def test_lure_certifies_a_smaller_eps_than_the_quadratic_ellipsoid() -> None:
    """At the Theta corner the Lur'e form reaches eps = 0.02, the quadratic one does not."""
    box = _nominal()
    lure = absolute_stability.lure_region(_gains(CORNER), box, eps=0.02)
    assert lure.feasible
    quad = certificates.invariant_ellipsoid(
        _gains(CORNER), box, eps_values=(0.02,), rho=lure.rho, max_depth=0
    )
    assert not quad.feasible
    # where the quadratic one holds, the Lur'e one holds too and covers as much
    quad = certificates.invariant_ellipsoid(
        _gains(CORNER), box, eps_values=(0.05,), rho=lure.rho, max_depth=0
    )
    lure5 = absolute_stability.lure_region(_gains(CORNER), box, eps=0.05, rho=lure.rho)
    assert quad.feasible and lure5.feasible
    assert lure5.step >= quad.step * (1 - 1e-6)
    # 1/eps more command inside the sector: the covered step grows with it
    assert lure.step == pytest.approx(lure5.step * 0.05 / 0.02, rel=1e-6)


def test_a_decay_faster_than_the_linear_loop_is_refused() -> None:
    box = _nominal()
    p = robust.nominal_point()
    r = float(np.max(np.abs(np.linalg.eigvals(robust.closed_loop_matrix(TABLE4, p)))))
    cert = absolute_stability.lure_region(_gains(TABLE4), box, eps=0.3, rho=r * 0.999)
    assert not cert.feasible and math.isnan(cert.step)


def test_smallest_eps_returns_the_first_certified() -> None:
    cert = absolute_stability.smallest_eps(_gains(CORNER), _nominal(), (0.005, 0.05))
    assert cert.feasible and cert.eps == 0.05


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"eps": 0.0}, "eps"),
        ({"eps": 1.0}, "eps"),
        ({"eps": 0.1, "rho": 1.0}, "rho"),
        ({"eps": 0.1, "speeds": (0.0, 1.0)}, "speeds"),
        ({"eps": 0.1, "u_max": 1.0}, "headroom"),
    ],
)
def test_lure_region_rejects_bad_settings(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        absolute_stability.lure_region(_gains(TABLE4), _nominal(), **kwargs)


def test_lure_region_rejects_moving_gains_and_bad_boxes() -> None:
    with pytest.raises(ValueError, match="point"):
        absolute_stability.lure_region(
            GainSet(kp=(16, 32), ki=(1, 1), kd=(0, 0)), _nominal(), eps=0.1
        )
    with pytest.raises(ValueError, match="latency"):
        absolute_stability.lure_region(
            _gains(TABLE4),
            _nominal().__class__(**{**_nominal().__dict__, "latency": (0.0, 2.0)}),
            eps=0.1,
        )
    with pytest.raises(ValueError, match="empty"):
        absolute_stability.smallest_eps(_gains(TABLE4), _nominal(), ())
