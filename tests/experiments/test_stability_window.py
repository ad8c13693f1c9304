"""The speed loop's stability window: poles against python-control, the window's edges."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from gaavoid_cosim.controllers.speed import SpeedConfig, pid_discrete_coefficients
from gaavoid_cosim.experiments.stability_window import (
    closed_loop_poles,
    inside_window,
    plant_gain,
    stability_window,
)


def test_plant_gain_is_the_frame_s_speed_per_newton_metre():
    a_d, b_d = plant_gain(0.1)
    assert b_d == pytest.approx(0.00832, abs=1e-5)  # h / (r_w m_eff), m_eff = 40 kg
    assert a_d == pytest.approx(math.exp(-4.0 / 40.0 / 30.0))
    assert plant_gain(0.05)[1] == pytest.approx(0.01447, abs=1e-5)  # m_eff = 46 kg
    assert plant_gain(0.2)[1] < plant_gain(0.1)[1] < plant_gain(0.05)[1]


@pytest.mark.parametrize("b_d", [0.002, 0.0083, 0.02, 0.03])
def test_poles_agree_with_python_control_s_closed_loop(b_d):
    speed = SpeedConfig()
    num, den = pid_discrete_coefficients(speed)
    h, a_d = speed.sample_time, 0.9967
    controller = ct.tf(num, den, h)  # ascending powers of 1/z times z^2 / z^2: same coefficients
    plant = ct.tf([b_d], [1.0, -a_d], h)
    expected = np.sort_complex(ct.poles(ct.feedback(controller * plant, 1)))
    got = np.sort_complex(closed_loop_poles(speed, a_d, b_d))
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_today_s_window_is_kp_b_below_0_45_and_its_slow_poles_stay_near_one():
    w = stability_window()
    assert w.stable and w.b_reading == pytest.approx(plant_gain(0.1)[1])
    assert w.kp_b_max == pytest.approx(0.4508, abs=1e-3)
    speed = SpeedConfig()
    a_d = w.a_d
    assert np.max(np.abs(closed_loop_poles(speed, a_d, 0.999 * w.b_max))) < 1.0
    assert np.max(np.abs(closed_loop_poles(speed, a_d, 1.001 * w.b_max))) > 1.0
    lo, hi = w.slow_poles
    assert 0.94 < lo < hi < 1.0
    assert w.radius_min == pytest.approx(0.03)  # every radius of the range is stable


def test_per_wheel_gains_put_today_s_wheels_outside_and_small_wheels_need_the_per_frame_pid():
    per_wheel = stability_window("gain_basis=per-wheel")
    assert not per_wheel.stable  # 4x the gains: b_max falls 4x below 0.0083
    assert per_wheel.b_max == pytest.approx(stability_window().b_max / 4, rel=1e-6)
    assert not inside_window("gain_basis=per-wheel")
    assert inside_window("gain_basis=per-wheel,wheel_radius=0.2")
    both = stability_window("pid_time=frame,gain_basis=per-wheel")
    assert both.radius_min == pytest.approx(0.0541, abs=1e-4)
    assert inside_window(
        f"pid_time=frame,gain_basis=per-wheel,wheel_radius={both.radius_min + 1e-6}"
    )
    assert not inside_window(
        f"pid_time=frame,gain_basis=per-wheel,wheel_radius={both.radius_min - 1e-6}"
    )
    assert inside_window("pid_time=frame,gain_basis=per-wheel,wheel_radius=0.08")
    assert not inside_window("pid_time=frame,gain_basis=per-wheel,wheel_radius=0.05")


def test_bad_grids_are_refused():
    with pytest.raises(ValueError, match="points must be an integer >= 10"):
        stability_window(points=3)
    with pytest.raises(ValueError, match="b_range"):
        stability_window(b_range=(0.1, 0.01))
