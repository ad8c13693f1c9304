"""The loop's frequency response, computed three independent ways, and its exact limits.

Routes: ``SpeedLoop.loop_response`` (factored polynomials, ``z - 1 = expm1``),
``robust.loop_response`` (partial fractions from the physical parameters) and
python-control's state-space frequency response of ``C`` in series with ``P``.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis import robust
from gaavoid_cosim.analysis import saturation as sat
from gaavoid_cosim.controllers.speed import SpeedConfig

H = 1.0 / 30.0
GAINS = [(20.0, 0.8, 8.0), (40.0, 4.0, 0.0), (2.0, 4.0, 0.0), (40.0, 4.0, 16.0), (32.0, 2.0, 1.0)]


def _loop(gains: tuple[float, float, float]) -> linear.SpeedLoop:
    cfg = linear.with_gains(SpeedConfig(), *gains)
    return linear.speed_loop(cfg, linear.linearise_casadi(2.0))


def _state_space(loop: linear.SpeedLoop, w: np.ndarray) -> np.ndarray:
    series = ct.series(ct.ss(loop.C), ct.ss(loop.P))
    return np.asarray(series.frequency_response(w).complex).reshape(-1)


@pytest.mark.parametrize("gains", GAINS)
def test_three_routes_agree(gains: tuple[float, float, float]) -> None:
    loop = _loop(gains)
    # frequencies where the state-space route is itself well conditioned
    w = np.logspace(-2, math.log10(math.pi / H), 400)
    factored = loop.loop_response(w)
    ss = _state_space(loop, w)
    phys = robust.loop_response(gains, [robust.nominal_point()], w * H)[0]
    assert np.max(np.abs(factored - ss) / np.abs(ss)) < 1e-8
    # the CasADi linearisation and the box's formula for the nominal plant agree to ~1e-9
    assert np.max(np.abs(factored - phys) / np.abs(phys)) < 1e-7


@pytest.mark.parametrize("gains", GAINS)
def test_low_frequency_limit_is_exact(gains: tuple[float, float, float]) -> None:
    loop = _loop(gains)
    limit = loop.low_frequency_real_limit()
    # F'(1) - F(1)/2 with F = L (z - 1), from the expansion of 1/(e^{j theta} - 1);
    # both factored routes reach it without the digits an expanded polynomial loses
    w = np.array([1e-8, 1e-7, 1e-6])
    for values in (
        loop.loop_response(w).real,
        robust.loop_response(gains, [robust.nominal_point()], w * H)[0].real,
    ):
        assert np.allclose(values, limit, rtol=1e-6, atol=1e-9)


def test_low_frequency_limit_by_hand() -> None:
    # L = C P with C = kp + ki h z/(z - 1), P = b_d/(z - a_d): F = L (z - 1) and
    # F'(1) - F(1)/2 = (kp + ki h/2) P(1) - ki h P'(1) (in q = 1/z; written in z here)
    loop = _loop((2.0, 4.0, 0.0))
    ad, bd = linear.linearise_casadi(2.0).zoh(H)
    p1 = bd / (1 - ad)
    dp1 = -bd / (1 - ad) ** 2  # dP/dz at z = 1
    kp, ki = 2.0, 4.0
    # C(z) = kp + ki h z / (z - 1): F = (kp (z - 1) + ki h z) P, F(1) = ki h P(1),
    # F'(1) = kp P(1) + ki h (P(1) + P'(1))
    f1 = ki * H * p1
    df1 = kp * p1 + ki * H * (p1 + dp1)
    assert loop.low_frequency_real_limit() == pytest.approx(df1 - f1 / 2, rel=1e-9)
    assert loop.low_frequency_real_limit() == pytest.approx(-95.0, abs=0.01)


def test_circle_criterion_minimum_where_it_is() -> None:
    # (40, 4, 0): the minimum of Re L is at the Nyquist frequency, L(-1) from python-control
    loop = _loop((40.0, 4.0, 0.0))
    cc = sat.circle_criterion(loop)
    at_nyquist = complex(loop.L(-1.0))
    assert cc.min_real == pytest.approx(at_nyquist.real, rel=1e-9)
    assert cc.min_real_frequency == pytest.approx(math.pi / H, rel=1e-5)
    assert -0.17 < cc.min_real < -0.16
    # (2, 4, 0): the infimum is the limit w -> 0, reported at frequency 0
    low = sat.circle_criterion(_loop((2.0, 4.0, 0.0)))
    assert low.min_real_frequency == 0.0
    assert low.min_real == pytest.approx(_loop((2.0, 4.0, 0.0)).low_frequency_real_limit())


def test_box_ms_is_one_value_whatever_the_grid() -> None:
    coarse = robust.robust_margins((20.0, 0.8, 8.0), robust.PLANT_BOX, n_theta=300).ms_max
    fine = robust.robust_margins((20.0, 0.8, 8.0), robust.PLANT_BOX, n_theta=4000).ms_max
    assert coarse == pytest.approx(fine, rel=1e-6)
    assert round(coarse, 3) == 11.115
