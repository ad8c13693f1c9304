"""Robust margins over the uncertainty box, stability limits, noise, certified gain sets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis import robust
from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ, GainSet
from gaavoid_cosim.controllers.speed import SpeedConfig

T4 = (20.0, 0.8, 8.0)
H = 1.0 / 30.0


def _point(**kw) -> robust.PlantPoint:
    base = {
        "mass": 38.0,
        "wheel_radius": 0.1,
        "viscous_loss": 4.0,
        "latency": 0.0,
        "frame_rate": 30.0,
        "derivative_time_constant": 0.1,
    }
    return robust.PlantPoint(**{**base, **kw})


def _ms(gains=T4, **kw) -> float:
    return robust.robust_margins(gains, [_point(**kw)], n_theta=4000).ms_max


def test_nominal_point_is_the_loop_of_the_loops_module() -> None:
    p = _point()
    lin = linear.linearise_casadi(2.0)
    assert p.a == pytest.approx(lin.a, rel=1e-9) and p.b == pytest.approx(lin.b, rel=1e-9)
    ad, g1, g2, n = p.coefficients()
    assert (ad, g1) == pytest.approx(lin.zoh(H), rel=1e-12) and g2 == 0.0 and n == 0
    loop = linear.speed_loop(SpeedConfig(), lin)
    theta = robust.theta_grid(500)
    np.testing.assert_allclose(
        robust.loop_response(T4, [p], theta)[0], loop.loop_response(theta / H), rtol=1e-7
    )
    m = linear.loop_margins(loop)
    rm = robust.robust_margins(T4, [p], n_theta=4000)
    assert rm.ms_max == pytest.approx(m.ms, rel=1e-6)
    assert rm.gain_margin_min == pytest.approx(m.gain_margin, rel=1e-9)
    assert rm.phase_margin_min == pytest.approx(m.phase_margin, abs=0.01)
    assert rm.spectral_radius_max == pytest.approx(m.spectral_radius, rel=1e-9)


def test_one_frame_of_latency_is_the_extra_delay_loop() -> None:
    lin = linear.linearise_casadi(2.0)
    loop = linear.speed_loop(SpeedConfig(), lin, extra_delay=1)
    theta = robust.theta_grid(300)
    np.testing.assert_allclose(
        robust.loop_response(T4, [_point(latency=1.0)], theta)[0],
        loop.loop_response(theta / H),
        rtol=1e-7,
    )
    assert _ms(latency=1.0) == pytest.approx(linear.loop_margins(loop).ms, rel=1e-4)


@pytest.mark.parametrize("latency", [0.0, 0.3, 0.75, 1.0])
@pytest.mark.parametrize("gains", [T4, (32.0, 2.0, 1.0), (2.0, 4.0, 16.0)])
def test_poles_two_ways(latency: float, gains) -> None:
    """Characteristic-polynomial roots vs eigenvalues of the expm state-space loop."""
    p = _point(latency=latency, mass=30.0)
    rho = robust.spectral_radius(gains, [p])[0]
    a = robust.closed_loop_matrix(gains, p)
    assert float(np.max(np.abs(np.linalg.eigvals(a)))) == pytest.approx(rho, rel=1e-7)


@pytest.mark.parametrize(
    "kw,expected",
    [
        ({}, 1.585),
        ({"mass": 30.0}, 1.857),
        ({"mass": 20.0}, 3.040),
        ({"frame_rate": 20.0}, 2.106),
        ({"frame_rate": 15.0}, 3.002),
        ({"latency": 0.75}, 2.151),
        ({"latency": 1.0}, 3.118),
        ({"derivative_time_constant": H}, 4.001),
    ],
)
def test_sensitivity_of_table4_to_what_the_paper_leaves_open(kw, expected) -> None:
    assert _ms(**kw) == pytest.approx(expected, abs=2e-3)


def test_robust_margins_over_a_box_find_the_light_latent_corner() -> None:
    rm = robust.robust_margins(T4, robust.PLANT_BOX, n_theta=800)
    assert rm.points == 3 * 3 * 3 * 5 and rm.unstable == 0
    assert rm.ms_at["mass"] == 30.0 and rm.ms_at["wheel_radius"] == 0.09
    assert rm.ms_at["latency"] == 1.0
    assert rm.ms_max > 10  # Table 4 is far from robust over the plant box
    assert rm.ms_max == pytest.approx(float(np.max(rm.ms)))
    full = robust.robust_margins(T4, robust.FULL_BOX, n_theta=300)
    assert full.unstable > 0 and math.isinf(full.ms_max)


def test_frame_rate_and_latency_limits_are_stability_boundaries() -> None:
    fr = robust.frame_rate_limit(T4)
    assert 5.0 < fr < 15.0
    assert robust.spectral_radius(T4, [_point(frame_rate=fr * 1.01)])[0] < 1.0
    assert robust.spectral_radius(T4, [_point(frame_rate=fr * 0.99)])[0] > 1.0
    lat = robust.latency_limit(T4)
    assert 1.0 < lat < 5.0
    assert robust.spectral_radius(T4, [_point(latency=lat - 0.01)])[0] < 1.0
    assert robust.spectral_radius(T4, [_point(latency=lat + 0.01)])[0] > 1.0


def test_noise_to_torque_two_ways() -> None:
    n = robust.noise_sensitivity(T4)
    beta = 0.1 / (0.1 + H)
    assert n["c_nyquist"] == pytest.approx(20 + 0.8 * H / 2 + 2 * 8 / ((0.1 + H) * (1 + beta)))
    assert n["c_nyquist"] == pytest.approx(88.585, abs=1e-3)
    assert n["cs_h2"] == pytest.approx(n["cs_h2_frequency"], rel=1e-6)
    assert n["cs_peak"] >= n["c_nyquist"] / 1.6


def test_box_validation() -> None:
    with pytest.raises(ValueError, match="mass"):
        robust.UncertaintyBox(mass=(40.0, 30.0))
    with pytest.raises(ValueError, match="points"):
        robust.UncertaintyBox(points=1)
    with pytest.raises(ValueError, match="frame_rates"):
        robust.UncertaintyBox(frame_rates=(100.0,))
    b = robust.FULL_BOX.with_timing(30.0, 0.1)
    assert b.grid("frame_rate").tolist() == [30.0]
    assert robust.FULL_BOX.grid("frame_rate").tolist() == [15.0, 20.0, 30.0, 45.0, 60.0]


def test_certified_box_keeps_ms_below_two_on_a_grid() -> None:
    ms, gains, where = robust.gain_set_worst_ms(CERTIFIED_30HZ, robust.PLANT_BOX, n=3, n_theta=600)
    assert ms <= 2.0
    assert gains == (32.0, 2.0, 1.0) and where["latency"] == 1.0
    # a slightly larger Kd breaks it, so the bound is not loose by much
    wider = replace(CERTIFIED_30HZ, kd=(0.0, 2.0))
    assert robust.gain_set_worst_ms(wider, robust.PLANT_BOX, n=2, n_theta=600)[0] > 2.0


@pytest.mark.slow
def test_lyapunov_certificate_of_the_packaged_box() -> None:
    cert = robust.common_lyapunov(CERTIFIED_30HZ, robust.PLANT_BOX, rho=0.9999)
    assert cert.feasible and cert.groups == 15 and cert.vertices == 15 * 16
    assert cert.rho <= 0.9999 * (1 + 1e-9)
    # the solver's P really is a certificate: recheck one vertex group by hand
    t = np.diag(cert.scaling)
    ti = np.diag(1.0 / cert.scaling)
    assert np.all(np.linalg.eigvalsh(cert.p) > 0)
    worst = max(float(np.max(np.linalg.eigvals(ti @ m @ t).real)) for m in _any_group_matrices())
    assert worst < 1.0


def _any_group_matrices() -> list[np.ndarray]:
    return robust._vertex_groups(CERTIFIED_30HZ, robust.PLANT_BOX)[0][2]


@pytest.mark.slow
def test_lyapunov_fails_for_the_mit_box_and_rejects_bad_sets() -> None:
    mit = GainSet(kp=(2.0, 40.0), ki=(0.1, 4.0), kd=(0.0, 16.0))
    assert not robust.common_lyapunov(mit, robust.PLANT_BOX, rho=0.99999).feasible
    with pytest.raises(ValueError, match="Ki = 0"):
        robust.common_lyapunov(GainSet(kp=(16, 32), ki=(0.0, 2.0), kd=(0, 1)))
    with pytest.raises(ValueError, match="one frame rate"):
        robust.common_lyapunov(CERTIFIED_30HZ, robust.FULL_BOX)


def test_switching_between_vertices_decays() -> None:
    """Gains jumping between the certified corners every frame: the state still decays."""
    rng = np.random.default_rng(1)
    p = _point(mass=30.0, wheel_radius=0.09, viscous_loss=2.0, latency=1.0)
    mats = [robust.closed_loop_matrix(k, p) for k in CERTIFIED_30HZ.vertices()]
    x = np.array([1.0, 5.0, 1.0, 2.0, 0.5])
    for _ in range(30 * 120):
        x = mats[int(rng.integers(8))] @ x
    assert np.linalg.norm(x) < 0.5 * np.linalg.norm([1.0, 5.0, 1.0, 2.0, 0.5])


@pytest.mark.slow
def test_certify_and_design_reproduce_the_packaged_box() -> None:
    out = robust.certify_gain_set(CERTIFIED_30HZ, robust.PLANT_BOX, n=5, samples=40)
    assert out["certified"] and out["ms_grid"] <= 2.0 and out["ms_sample"] <= out["ms_grid"]
    found = robust.design_gain_set(30.0, 0.1, robust.FULL_BOX)
    assert found is not None
    designed, scale = found
    assert scale >= 1.0 and designed.kp[1] >= CERTIFIED_30HZ.kp[1]
    slow = robust.design_gain_set(15.0, 0.1, robust.FULL_BOX)
    assert slow is not None and slow[1] < 1.0  # fewer frames per second: smaller gains


def test_worst_ms_over_gains_is_robust_margins_batched() -> None:
    # rows: Table 4, an unstable corner, no integral action, a Theta corner; two frame
    # rates, two T_f and whole-frame latencies beyond one in the box
    gains = np.array([[20.0, 0.8, 8.0], [40.0, 4.0, 16.0], [10.0, 0.0, 4.0], [32.0, 2.0, 1.0]])
    box = robust.UncertaintyBox(
        latency=(0.0, 2.0), frame_rate=(20.0, 30.0), derivative_time_constant=(0.05, 0.1), points=2
    )
    pts = robust.plant_points(box)
    ms, at = robust.worst_ms_over_gains(gains, pts, n_theta=300)
    one = [robust.robust_margins(tuple(g), pts, n_theta=300) for g in gains]
    assert math.isinf(one[1].ms_max) and math.isinf(ms[1])
    for i, rm in enumerate(one):
        if math.isfinite(rm.ms_max):
            assert ms[i] == pytest.approx(rm.ms_max, rel=1e-12, abs=0.0)
        assert pts[int(at[i])].as_dict() == rm.ms_at
    rho = robust._spectral_radii(gains, pts)
    for i, g in enumerate(gains):
        np.testing.assert_array_equal(rho[i], robust.spectral_radius(tuple(g), pts))
    # the gain-set scan picks the first of equal worst values, as a loop in grid order
    worst, g_at, p_at = robust.gain_set_worst_ms(CERTIFIED_30HZ, robust.PLANT_BOX, 2)
    scan = [
        robust.robust_margins(tuple(g), robust.PLANT_BOX, n_theta=400)
        for g in robust._gain_grid(CERTIFIED_30HZ, 2)
    ]
    best = max(range(len(scan)), key=lambda i: (scan[i].ms_max, -i))
    assert worst == pytest.approx(scan[best].ms_max, rel=1e-12)
    assert g_at == scan[best].gains and p_at == scan[best].ms_at
    with pytest.raises(ValueError, match="no plant points or no gains"):
        robust.worst_ms_over_gains(np.zeros((0, 3)), pts)
