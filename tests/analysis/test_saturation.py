"""The speed loop with its torque limits: linear validity, circle criterion, describing function."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis import saturation as sat
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.fmi.plant import Plant

H = 1.0 / 30.0


def _loop(gains=(20.0, 0.8, 8.0), extra_delay: int = 0) -> linear.SpeedLoop:
    cfg = linear.with_gains(SpeedConfig(), *gains)
    return linear.speed_loop(cfg, linear.linearise_casadi(2.0), extra_delay=extra_delay)


def test_linear_validity_two_ways() -> None:
    cfg = SpeedConfig()
    lin = linear.linearise_casadi(2.0)
    v = sat.linear_validity(cfg, lin)
    first = 20 + 0.8 * H + 8 / (0.1 + H)
    assert v.first_frame == pytest.approx(first, rel=1e-12)
    assert v.peak_up == pytest.approx(first, rel=1e-9)  # the first frame is the peak
    assert v.step_up == pytest.approx((20.0 - lin.u0) / first, rel=1e-9)
    assert 0.2 < v.step_up < 0.25 and v.step_down > v.step_up


def test_circle_criterion_table4_passes_and_low_kp_high_ki_fails() -> None:
    ok = sat.circle_criterion(_loop())
    assert ok.every_k1_pass and ok.k1 == 0.0 and math.isinf(ok.overload)
    assert -1.0 < ok.min_real < 0.0
    # the minimum of Re L is at the Nyquist frequency here: -1/GM
    assert ok.min_real == pytest.approx(-1 / linear.loop_margins(_loop()).gain_margin, rel=1e-6)
    bad = sat.circle_criterion(_loop((2.0, 4.0, 0.0)))
    assert bad.stable and not bad.every_k1_pass and 0 < bad.k1 < 1
    assert bad.min_real < -1.0
    # the sector bound is tight: the disk for k1 is avoided, a slightly larger one is not
    w = np.logspace(-5, math.log10(math.pi / H), 6000)
    lv = _loop((2.0, 4.0, 0.0)).loop_response(w)
    assert sat._outside_disk(lv, bad.k1)
    assert not sat._outside_disk(lv, bad.k1 * 0.98)


def test_describing_function_values() -> None:
    assert sat.describing_function(0.5, 1.0)[0] == 1.0
    assert sat.describing_function(2.0, 1.0)[0] == pytest.approx(
        (2 / math.pi) * (math.asin(0.5) + 0.5 * math.sqrt(0.75))
    )
    a = np.linspace(1.0, 50.0, 200)
    assert np.all(np.diff(sat.describing_function(a, 1.0)) < 0)


def test_limit_cycles_none_for_table4_and_one_at_nyquist_when_kd_is_large() -> None:
    assert sat.limit_cycles(_loop(), 18.6) == []
    loop = _loop((20.0, 0.8, 30.0))  # |L(-1)| > 1: unstable without saturation
    lcs = sat.limit_cycles(loop, 18.6)
    assert len(lcs) == 1
    lc = lcs[0]
    assert lc.frequency == pytest.approx(math.pi / H) and lc.period_frames == pytest.approx(2.0)
    assert sat.describing_function(lc.amplitude, 18.6)[0] == pytest.approx(1 / lc.loop_gain)


def test_nlsys_confirms_the_nyquist_limit_cycle() -> None:
    """The predicted period-2 oscillation: the saturated loop alternates every frame."""
    cfg = replace(linear.with_gains(SpeedConfig(), 20.0, 0.8, 30.0), brake_torque_max=5.0)
    sys = linear.speed_loop_nlsys(cfg)
    run = linear.simulate_speed_loop(sys, np.full(240, 2.0), v_init=2.0)
    tail = run.u[-60:]
    # the torque alternates in sign every frame, its drive half pinned at the limit
    assert np.all(np.sign(tail[1:]) == -np.sign(tail[:-1]))
    assert np.allclose(tail[tail > 0], 20.0)
    assert np.min(tail) < -15.0
    # and the same gains with the limits off diverge (the loop is linearly unstable)
    free = linear.simulate_speed_loop(
        linear.speed_loop_nlsys(linear.limits_off(cfg)), np.full(120, 2.0), v_init=2.0
    )
    assert np.max(np.abs(free.u[-10:])) > 1e3


@pytest.mark.slow
def test_large_step_saturates_and_is_slower_than_linear(reference_fmu: Path) -> None:
    with Plant(reference_fmu) as plant:
        (small, big) = sat.cosim_large_steps(plant, SpeedConfig(), (0.05, 1.0), duration=5.0)
    assert small.saturated_frames == 0 and small.max_deviation < 1e-4
    assert big.saturated_frames == 3
    assert big.rise_linear == pytest.approx(0.667, abs=0.02)
    assert 0.95 < big.rise_cosim < 1.15
    assert big.summary()["nlsys_vs_cosim"] < 1e-4
