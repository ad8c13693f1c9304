"""The adaptation laws: gain sets, the projected normalised gradient, Eq. 10-11 as printed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gaavoid_cosim.controllers.adaptation import (
    CERTIFIED_30HZ,
    GainSet,
    ProjectedGradientConfig,
    certified_gain_set,
    paper_eq10_step,
    projected_gradient_step,
    step_bound,
)
from gaavoid_cosim.controllers.speed import SpeedConfig, SpeedController
from gaavoid_cosim.experiments.config import PID_MODES, RunConfig

H = 1.0 / 30.0


def test_gain_set_projection_and_vertices() -> None:
    gs = GainSet(kp=(16, 32), ki=(0.4, 2), kd=(0, 1))
    np.testing.assert_allclose(gs.project((40.0, 0.1, 0.5)), (32.0, 0.4, 0.5))
    assert gs.contains((20, 0.8, 1.0)) and not gs.contains((20, 0.8, 8.0))
    v = gs.vertices()
    assert v.shape == (8, 3) and len({tuple(x) for x in v}) == 8
    assert {tuple(x) for x in v} == {
        (a, b, c) for a in (16.0, 32.0) for b in (0.4, 2.0) for c in (0.0, 1.0)
    }


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"kp": (3, 2), "ki": (0, 1), "kd": (0, 1)}, "kp"),
        ({"kp": (1, 2), "ki": (-1, 1), "kd": (0, 1)}, "ki"),
        ({"kp": (1, 2), "ki": (0, 1), "kd": (0, math.inf)}, "kd"),
        ({"kp": (1, 2), "ki": (0, 1), "kd": (0, 1), "sample_time": 0.0}, "sample_time"),
    ],
)
def test_gain_set_rejects_bad_values(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        GainSet(**kwargs)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": 2.0}, "gamma"),
        ({"scales": (1.0, -1.0, 1.0)}, "scales"),
        ({"normaliser": 0.0}, "normaliser"),
        ({"gain_set": (1, 2)}, "gain_set"),
    ],
)
def test_projection_config_rejects_bad_values(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        ProjectedGradientConfig(**kwargs)


def test_certified_set_is_only_for_its_timing() -> None:
    assert certified_gain_set(H, 0.1) is CERTIFIED_30HZ
    with pytest.raises(ValueError, match="no certified gain set.*certify_gain_set"):
        certified_gain_set(1 / 15, 0.1)
    other = GainSet(kp=(2, 3), ki=(0.1, 0.2), kd=(0, 0), sample_time=1 / 15)
    with pytest.raises(ValueError, match="certified for h"):
        ProjectedGradientConfig(gain_set=other).resolve(H, 0.1)


def test_projected_step_stays_in_the_set_and_obeys_its_bound() -> None:
    cfg = ProjectedGradientConfig()
    gs = CERTIFIED_30HZ
    rng = np.random.default_rng(3)
    sigma = np.asarray(cfg.scales)
    for _ in range(2000):
        k = gs.low + (gs.high - gs.low) * rng.random(3)
        ea = rng.normal(0, 1.0)
        s = abs(rng.normal(0.008, 0.004))
        phi = rng.normal(0, 1, 3) * (1.0, 10.0, 5.0) * 10 ** rng.uniform(-3, 2)
        new = projected_gradient_step(k, ea, s, phi, cfg, gs)
        assert gs.contains(new, tol=1e-12)
        assert np.linalg.norm((new - k) / sigma) <= step_bound(ea, cfg) * (1 + 1e-12)


def test_projected_step_is_normalised_lms() -> None:
    """Unprojected, one step shrinks an error that is affine in the gains by 1 - gamma x/(c+x)."""
    wide = GainSet(kp=(0, 1e6), ki=(0, 1e6), kd=(0, 1e6))
    cfg = ProjectedGradientConfig(gamma=0.5, gain_set=wide)
    k0 = np.array([20.0, 0.8, 1.0])
    s, phi, ea = 0.0083, np.array([0.4, 2.0, -1.5]), 0.3
    new = projected_gradient_step(k0, ea, s, phi, cfg, wide)
    psi = s * np.asarray(cfg.scales) * phi
    ea_after = ea - s * phi @ (new - k0)  # the one-frame error if it were affine in K
    x = psi @ psi
    assert ea_after == pytest.approx(ea * (1 - cfg.gamma * x / (cfg.normaliser + x)), rel=1e-12)
    # the step goes the way that lowers the error (gains up where phi > 0 for ea > 0)
    assert np.all(np.sign(new - k0) == np.sign(phi))


def test_paper_eq10_step_is_constant_in_kp() -> None:
    rates = (100.0, 10.0, 10.0)
    s = 0.0083
    for e_prev in (0.06, 0.5, -2.0):
        for ea in (-1.0, 0.0, 3.0):
            phi = np.array([e_prev, 1.2, -0.3])
            new = paper_eq10_step(np.array([20.0, 0.8, 8.0]), ea, e_prev, s, phi, rates)
            assert new[0] - 20.0 == pytest.approx(rates[0] * s, rel=1e-12)
            assert new[1] - 0.8 == pytest.approx(rates[1] * s * 1.2 / e_prev, rel=1e-12)
    same = paper_eq10_step(np.array([20.0, 0.8, 8.0]), 1.0, 0.01, s, np.ones(3), rates)
    np.testing.assert_array_equal(same, (20.0, 0.8, 8.0))


def test_speed_controller_with_the_projected_law() -> None:
    cfg = replace(SpeedConfig(), adaptive=True, adaptation="projected")
    ctl = SpeedController(cfg)
    assert ctl.gains == (20.0, 0.8, 1.0)  # Table 4 projected: Kd 8 -> 1
    rng = np.random.default_rng(5)
    v = 0.0
    gains = []
    for k in range(300):
        r = 2.0 + 0.5 * math.sin(k / 20)
        cmd = ctl.step(k * H, r, v, 0.0083)
        v = 0.9967 * v + 0.0083 * cmd.u_total + rng.normal(0, 0.002)
        gains.append(ctl.gains)
    g = np.array(gains)
    assert np.ptp(g[:, 0]) > 1.0
    assert all(CERTIFIED_30HZ.contains(x, tol=1e-12) for x in g)
    ctl.reset()
    assert ctl.gains == (20.0, 0.8, 1.0)


def test_speed_config_rejects_a_law_without_a_certified_set() -> None:
    with pytest.raises(ValueError, match="adaptation"):
        SpeedConfig(adaptation="sigma")
    with pytest.raises(ValueError, match="no certified gain set"):
        SpeedConfig(adaptive=True, adaptation="projected", sample_time=1 / 15)
    # a fixed-gain controller at another rate does not need one
    SpeedConfig(adaptation="projected", sample_time=1 / 15)


def test_run_config_selects_the_projected_law() -> None:
    assert "projected" in PID_MODES
    speed = RunConfig(pid="projected").stack_config().speed
    assert speed.adaptive and speed.adaptation == "projected"
    mit = RunConfig(pid="adaptive").stack_config().speed
    assert mit.adaptive and mit.adaptation == "mit"
    assert not RunConfig(pid="fixed").stack_config().speed.adaptive
