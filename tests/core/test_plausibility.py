"""The motion check's jump tests: one bad frame stops the run and names the variable.

On plain numbers (no FMU): a robot driving at 2 m/s along a course, then one
output changed.  The check through a real FMU is in ``tests/test_fault_injection.py``
(the chaos plant's ``jump_y``, ``spin`` and ``teleport_x`` faults).
"""

from __future__ import annotations

import math

import pytest

from gaavoid_cosim.core.plausibility import (
    MAX_ACCEL,
    MAX_TURN_RATE,
    POSITION_SLACK,
    MotionCheck,
)

H = 1.0 / 30.0


def frame(
    x: float = 5.0,
    y: float = 3.0,
    psi: float = 0.0,
    v: float = 2.0,
    course: float = 1.2,
    delta: float = 1.2,
) -> dict[str, float]:
    return {"x": x, "y": y, "psi": psi, "v": v, "course": course, "delta": delta}


def moved(before: dict[str, float], **change: float) -> dict[str, float]:
    """``before`` one frame on at its speed and course, then ``change`` applied."""
    after = dict(before)
    after["x"] += H * before["v"] * math.cos(before["course"])
    after["y"] += H * before["v"] * math.sin(before["course"])
    after.update(change)
    return after


def check(before: dict[str, float], after: dict[str, float], t: float = 1.0) -> str | None:
    return MotionCheck(H).check(before, after, t)


def test_a_smooth_frame_passes() -> None:
    b = frame()
    assert check(b, moved(b)) is None


# --------------------------------------------------------------------- position


def test_a_jump_of_y_by_5_m_stops_at_once_naming_y_its_values_and_the_frame() -> None:
    b = frame()
    a = moved(b)
    a["y"] += 5.0
    msg = check(b, a, t=30 * H)
    assert msg is not None
    assert f"the plant's y went from 3 m to {a['y']:.6g} m in frame 30 (t = 1 s to" in msg
    assert "teleported" in msg
    assert "10 g" in msg


def test_x_of_1e300_is_named_as_x_not_as_a_small_move() -> None:
    b = frame()
    msg = check(b, moved(b, x=1e300))
    assert msg is not None and "the plant's x went from 5 m to 1e+300 m" in msg


@pytest.mark.parametrize("v", [0.0, 1.0, 3.5, 20.0])
def test_the_position_bound_is_the_speed_and_10_g_over_the_frame(v: float) -> None:
    """Just inside the bound passes, just outside fails, at several speeds."""
    b = frame(v=v, course=0.0)
    reach = 0.5 * H * (2 * v + MAX_ACCEL * H) + POSITION_SLACK
    inside = dict(b, x=b["x"] + 0.999 * reach)
    outside = dict(b, x=b["x"] + 1.001 * reach)
    # the consistency test is over 3 frames: one frame of either is no consistency fault
    assert check(b, inside) is None
    assert check(b, outside) is not None


# --------------------------------------------------------------------- velocity


def test_a_speed_jump_beyond_10_g_stops_and_names_v() -> None:
    b = frame(v=1.0)
    msg = check(b, moved(b, v=1.0 + 1.01 * MAX_ACCEL * H))
    assert msg is not None
    assert "the plant's velocity jumped in frame 30" in msg and "v went from 1 to" in msg
    assert "v jumped" in msg


def test_a_speed_change_within_10_g_passes() -> None:
    b = frame(v=1.0)
    assert check(b, moved(b, v=1.0 + 0.99 * MAX_ACCEL * H)) is None


def test_a_course_swing_at_speed_is_a_velocity_jump_naming_course() -> None:
    b = frame(v=3.0, course=0.0, delta=0.0)
    msg = check(b, moved(b, course=2.0, delta=2.0))
    assert msg is not None and "course jumped" in msg and "course from 0 to 2 rad" in msg


def test_a_course_that_flips_at_rest_passes() -> None:
    """At rest the course is undefined: a plant with v >= 0 flips it by pi to reverse."""
    b = frame(v=0.0, course=1.0)
    assert check(b, moved(b, course=1.0 + math.pi, v=0.1)) is None


# ----------------------------------------------------------------------- angles


@pytest.mark.parametrize("name", ["course", "delta", "psi"])
def test_an_angle_of_1e6_rad_stops_at_once_naming_it(name: str) -> None:
    b = frame(v=0.0)
    msg = check(b, moved(b, **{name: 1e6}))
    assert msg is not None
    assert f"the plant's {name} went from {b[name]:.6g} rad to 1e+06 rad in frame 30" in msg
    assert "not a wrap by whole turns" in msg


def test_a_yaw_faster_than_the_grip_bound_stops_within_it_passes() -> None:
    b = frame()
    assert check(b, moved(b, psi=0.99 * MAX_TURN_RATE * H)) is None
    msg = check(b, moved(b, psi=1.01 * MAX_TURN_RATE * H))
    assert msg is not None and "the plant's psi went from 0 rad to" in msg


@pytest.mark.parametrize(("a0", "a1"), [(3.13, -3.13), (6.27, 0.01), (-3.13, 3.13), (0.01, 6.27)])
def test_angles_that_wrap_by_a_turn_pass(a0: float, a1: float) -> None:
    b = frame(psi=a0, course=a0, delta=a0)
    assert check(b, moved(b, psi=a1, course=a1, delta=a1)) is None


def test_a_long_unwrapped_yaw_passes_when_it_grows_by_small_steps() -> None:
    """A robot circling for long reports psi of hundreds of radians (the bicycle: 155)."""
    m = MotionCheck(H)
    step = 0.9 * MAX_TURN_RATE * H
    b = frame(psi=150.0, v=0.0)
    for k in range(100):
        a = dict(b, psi=b["psi"] + step)
        assert m.check(b, a, k * H) is None
        b = a
    assert b["psi"] > 190.0


def test_a_jump_by_whole_turns_far_from_zero_is_no_wrap() -> None:
    b = frame(psi=0.1, v=0.0)
    assert check(b, moved(b, psi=0.1 + 1000 * 2 * math.pi)) is not None


# ------------------------------------------------------------------ non-finite


@pytest.mark.parametrize("name", ["x", "y", "psi", "v", "course", "delta"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_output_is_named(name: str, value: float) -> None:
    b = frame()
    msg = check(b, moved(b, **{name: value}))
    assert msg is not None and "not finite at the end of frame 30" in msg
    assert f"{name} = {value!r}" in msg


def test_finite_outputs_whose_sum_overflows_are_no_false_alarm() -> None:
    """The finite test adds the outputs; 1e308 + 1e308 is inf while each is finite."""
    b = frame(x=1e308, y=1e308, v=0.0)
    msg = check(b, dict(b))
    assert msg is None


def test_bounds_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_accel must be finite and > 0"):
        MotionCheck(H, max_accel=0.0)
    with pytest.raises(ValueError, match="max_turn_rate must be finite and > 0"):
        MotionCheck(H, max_turn_rate=math.nan)
