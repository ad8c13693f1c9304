"""Do a plant's outputs describe one motion?  A check of the contract's kinematics.

Two kinds of test run on every frame, from the plant's outputs ``before`` (at
``t``) and ``after`` (at ``t + h``):

**Jumps (one frame is enough).**  Whatever the plant, a wheeled robot on the
ground moves by forces its tyres put on the ground, so its acceleration is
bounded by grip: ``mu g`` with a friction coefficient ``mu`` of about 1 (0.9
on the tyre plant), at most ~1.5 for any rubber tyre.  The check allows
:data:`MAX_ACCEL` = 10 g (98.1 m/s2), a margin of more than 6 over any tyre
and of 7.8 over the largest acceleration the project's six plants reach in
closed loop (12.5 m/s2, the bicycle; measured on seeds 0-1 of the paper
scenario with the GA and the rollout planners).  From it:

* the velocity ``v (cos course, sin course)`` changes by at most
  ``MAX_ACCEL h`` in one frame (3.27 m/s at 30 Hz): a jump in ``v``, or a
  turn of the course faster than ``MAX_ACCEL / |v|`` while moving, is a fault;
* the position moves by at most the speed integrated with that acceleration,
  ``h (|v0| + |v1| + MAX_ACCEL h) / 2`` (the largest path whose speed starts
  at ``|v0|``, ends at ``|v1|`` and changes no faster than ``MAX_ACCEL``),
  plus :data:`POSITION_SLACK` (1 cm, for integrators and rounding; the
  plants stay within 0.3 mm of the first term): a teleport is a fault;
* the body yaw ``psi`` turns at most :data:`MAX_TURN_RATE` x ``h``: a wheel
  at the edge of the 0.8 x 0.8 m footprint (0.4 m from the centre) of a body
  spinning at ``r`` needs ``r^2 x 0.4 m`` of centripetal grip, so the same
  10 g bounds ``r`` by ``sqrt(98.1 / 0.4)`` = 15.7 rad/s (0.52 rad a frame at
  30 Hz; the plants yaw at up to 3.4 rad/s);
* ``course`` (undefined at rest, it may flip by pi when the robot reverses)
  and ``delta`` (a plant without a steering servo may follow its command
  at once) change by at most ``pi + MAX_TURN_RATE h`` in one frame;
* an angle may also wrap: a change by a whole number of turns (plus the
  allowance above) is accepted when the new value lies within two turns of
  zero (``|angle| <= 2 pi`` plus the allowance), as a plant reporting its angles
  in ``(-pi, pi]`` or ``[0, 2 pi)`` does.  A value far outside that range
  (``course = 1e6`` rad) must be reached by small steps, so one that appears
  at once is a fault.  Angles are otherwise unbounded: a robot circling for
  long may report ``psi`` of hundreds of radians (the bicycle reaches 155).

A speed above :data:`MAX_SPEED` and a non-finite output are faults too.  The
message names the variable, its value before and after, the frame and its
time, and the bound with its reason.

**Consistency (3 frames in a row).**  The plant contract defines ``v`` as the
speed along the direction of travel (m/s) and ``course`` as the direction of
the velocity (rad), with ``x, y`` the position (m).  So over one frame of
``h`` seconds the position must move by about the integral of
``v (cos course, sin course)``; the trapezoidal rule over the frame's two
ends gives it to well under a millimetre for any smooth motion at the
robot's speeds.  A plant whose outputs break that -- a speed in km/h declared
as m/s, a course in degrees, a position in cm, a course off the direction of
motion, a position that does not follow the speed -- "lies about its units",
and every number the controllers compute from it is wrong.
:class:`MotionCheck` flags a frame when the displacement and its estimate
differ by more than ``abs_tol + rel_tol x`` the larger of the two (3 mm + 10 %
by default; the five plants of the project stay within 1.3 mm in every frame
of 90 runs on the paper and dense scenarios with three planners), and
reports a fault after ``frames`` flagged frames in a row (one odd frame, e.g.
a plant that resets an angle, is not a fault).

It also checks the sign of the drive: a forward drive torque with no brake
cannot drive the robot backwards.  When the wheel torques sum to more than
:data:`DRIVE_MIN` with no brake and ``v`` stays below ``-SPEED_MIN`` for
:data:`DRIVE_FRAMES` frames in a row, the torque inputs (or ``v``) have the
wrong sign -- a mapping with reversed weights or scale.

Cost: the jump tests add about 1.5-2.5 us a frame to the consistency test
(measured on a loaded 2-core machine; the command is in ``docs/faults.md``).

Numbers only: no FMI, no controllers.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping

__all__ = [
    "DRIVE_FRAMES",
    "DRIVE_MIN",
    "MAX_ACCEL",
    "MAX_SPEED",
    "MAX_TURN_RATE",
    "POSITION_SLACK",
    "SPEED_MIN",
    "MotionCheck",
]

#: Largest speed a plant may report, m/s (the paper's robot drives at up to 3.5 m/s).
MAX_SPEED = 100.0

#: Standard gravity, m/s2.
G = 9.80665

#: Largest acceleration of a wheeled robot on the ground, m/s2 (10 g; tyre grip is ~1 g).
MAX_ACCEL = 10.0 * G

#: Distance from the body centre to the edge of the 0.8 x 0.8 m footprint, m.
FOOTPRINT_HALF_SIDE = 0.4

#: Largest yaw rate, rad/s: centripetal grip of MAX_ACCEL at the footprint's edge.
MAX_TURN_RATE = math.sqrt(MAX_ACCEL / FOOTPRINT_HALF_SIDE)

#: Displacement allowed beyond the speed bound in one frame, m (integrators, rounding).
POSITION_SLACK = 0.01

#: Total forward drive torque (N.m) from which a backward motion is implausible.
DRIVE_MIN = 0.2

#: Speed (m/s) below which (negative) a forward-driven robot counts as moving backwards.
SPEED_MIN = 0.05

#: Frames in a row of backward motion under forward drive that make a fault.
DRIVE_FRAMES = 10

_WHEELS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")
_OUTPUTS = ("x", "y", "psi", "v", "course", "delta")
_TWO_PI = 2.0 * math.pi

#: The outputs as one tuple, in :data:`_OUTPUTS` order.
_values = operator.itemgetter(*_OUTPUTS)


class MotionCheck:
    """Checks, frame by frame, that the outputs move as one robot can, and ``x, y`` with ``v``.

    Parameters
    ----------
    h : float
        Frame period, s.
    frames : int
        Flagged frames in a row that make a consistency fault.
    abs_tol : float
        Displacement difference always tolerated, m.
    rel_tol : float
        Displacement difference tolerated per metre moved.
    max_speed : float
        Largest plausible ``|v|``, m/s.
    max_accel : float
        Largest plausible acceleration, m/s2 (the jump tests).
    max_turn_rate : float
        Largest plausible yaw rate, rad/s (the jump tests).
    """

    def __init__(
        self,
        h: float,
        *,
        frames: int = 3,
        abs_tol: float = 0.003,
        rel_tol: float = 0.1,
        max_speed: float = MAX_SPEED,
        max_accel: float = MAX_ACCEL,
        max_turn_rate: float = MAX_TURN_RATE,
    ) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"MotionCheck: h must be a finite time > 0 s, got {h!r}")
        for name, value in (
            ("max_speed", max_speed),
            ("max_accel", max_accel),
            ("max_turn_rate", max_turn_rate),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MotionCheck: {name} must be finite and > 0, got {value!r}")
        self.h, self.frames = float(h), int(frames)
        self.abs_tol, self.rel_tol, self.max_speed = float(abs_tol), float(rel_tol), max_speed
        self.max_accel, self.max_turn_rate = float(max_accel), float(max_turn_rate)
        # Per-frame allowances: velocity change (m/s), yaw and course/steering turns (rad).
        self._dv_max = self.max_accel * self.h
        self._yaw_max = self.max_turn_rate * self.h
        self._swing_max = math.pi + self._yaw_max
        self._flagged: list[str] = []
        self._first_t = 0.0
        self._backwards = 0
        self._half_h = 0.5 * self.h
        self._reach0 = self._half_h * self._dv_max + POSITION_SLACK  # m
        # The last outputs seen, their values and their velocity (vx, vy).
        self._last: tuple = (None, (0.0,) * 6, 0.0, 0.0)

    def reset(self) -> None:
        """Forget the flagged frames (a new run)."""
        self._flagged = []
        self._backwards = 0
        self._last = (None, (0.0,) * 6, 0.0, 0.0)

    def check(
        self,
        before: Mapping[str, float],
        after: Mapping[str, float],
        t: float,
        inputs: Mapping[str, float] | None = None,
    ) -> str | None:
        """The fault, if the frame from ``before`` (at ``t``) to ``after`` shows or completes one.

        Parameters
        ----------
        before, after : mapping
            Contract outputs at ``t`` and ``t + h``.
        t : float
            Time of ``before``, s.
        inputs : mapping, optional
            The contract inputs held over the frame (for the drive check).

        Returns
        -------
        str or None
            A message naming the frame, the variable, its values and the likely cause.
        """
        h = self.h
        # The outputs at t are last frame's (their velocity known), when they are.
        last = self._last
        if before is last[0]:
            _, (x0, y0, psi0, v0, c0, d0), vx0, vy0 = last
        else:
            x0, y0, psi0, v0, c0, d0 = _values(before)
            vx0, vy0 = v0 * math.cos(c0), v0 * math.sin(c0)
        values = _values(after)
        x1, y1, psi1, v1, c1, d1 = values
        # A NaN fails every comparison below and an inf all but the first: each fault
        # branch first names a non-finite output.
        if abs(v1) > self.max_speed:
            return self._not_finite(after, t) or (
                f"the plant reports v = {v1:.4g} m/s at t = {t + h:g} s, faster than "
                f"{self.max_speed:g} m/s, which no robot here drives: v is not in m/s, or the "
                "plant has diverged"
            )
        # Angles: a small step, or a wrap into the first two turns.
        yaw, swing = self._yaw_max, self._swing_max
        if not (
            -yaw <= psi1 - psi0 <= yaw and -swing <= c1 - c0 <= swing and -swing <= d1 - d0 <= swing
        ):
            fault = self._not_finite(after, t)
            if fault is not None:
                return fault
            for name, a0, a1, step, why in (
                ("psi", psi0, psi1, yaw, "a yaw rate of"),
                ("course", c0, c1, swing, "pi plus a turn rate of"),
                ("delta", d0, d1, swing, "pi plus a turn rate of"),
            ):
                fault = self._angle(name, a0, a1, step, t, why)
                if fault is not None:
                    return fault
        vx1, vy1 = v1 * math.cos(c1), v1 * math.sin(c1)
        self._last = (after, values, vx1, vy1)
        dvx, dvy = vx1 - vx0, vy1 - vy0
        dv_max = self._dv_max
        if not dvx * dvx + dvy * dvy <= dv_max * dv_max:
            return self._not_finite(after, t) or self._velocity_jump(
                before, after, math.hypot(dvx, dvy), t
            )
        dx, dy = x1 - x0, y1 - y0
        reach = self._half_h * (abs(v0) + abs(v1)) + self._reach0
        if not dx * dx + dy * dy <= reach * reach:
            return self._not_finite(after, t) or self._teleport(
                before, after, math.hypot(dx, dy), reach, t
            )
        if inputs is not None:
            if v1 < -SPEED_MIN:  # moving backwards: is it under forward drive?
                fault = self._drive(v1, inputs, t)
                if fault is not None:
                    return fault
            else:
                self._backwards = 0
        ex = 0.5 * h * (vx0 + vx1)
        ey = 0.5 * h * (vy0 + vy1)
        error = math.hypot(dx - ex, dy - ey)
        if error <= self.abs_tol and self.rel_tol >= 0.0:  # within it, however far it moved
            if self._flagged:
                self._flagged = []
            return None
        moved, said = math.hypot(dx, dy), math.hypot(ex, ey)
        if error <= self.abs_tol + self.rel_tol * max(moved, said):
            self._flagged = []
            return None
        if not self._flagged:
            self._first_t = t
        self._flagged.append(
            f"x, y moved {moved:.4g} m towards {math.atan2(dy, dx):.3g} rad, while v and course "
            f"say {said:.4g} m towards {math.atan2(ey, ex):.3g} rad"
        )
        if len(self._flagged) < self.frames:
            return None
        detail = self._flagged[-1]
        return (
            f"the plant's outputs do not describe one motion in {self.frames} frames in a row "
            f"from t = {self._first_t:g} s to {t + h:g} s (last frame: {detail}): one of v "
            "(m/s, speed along the course), course (rad, direction of the velocity) or x, y (m) "
            "is not in the contract's unit or convention"
        )

    # ------------------------------------------------------------- messages
    def _frame(self, t: float) -> str:
        """``frame k (t = a s to b s)`` for the frame starting at ``t``."""
        return f"frame {round(t / self.h)} (t = {t:g} s to {t + self.h:g} s)"

    def _not_finite(self, after: Mapping[str, float], t: float) -> str | None:
        bad = [f"{n} = {after[n]!r}" for n in _OUTPUTS if not math.isfinite(after[n])]
        if not bad:
            return None
        return (
            f"the plant's outputs are not finite at the end of {self._frame(t)}: "
            f"{', '.join(bad)}: the plant has diverged or failed"
        )

    def _angle(
        self, name: str, a0: float, a1: float, step: float, t: float, why: str
    ) -> str | None:
        """The fault of an angle that moved by more than ``step`` (rad), unless it wrapped."""
        d = a1 - a0
        turn = math.remainder(d, _TWO_PI)  # the change less whole turns, in [-pi, pi]
        if abs(a1) <= _TWO_PI + step and abs(turn) <= step:
            return None  # a wrap into the first two turns
        rate = f"{why} {self.max_turn_rate:.3g} rad/s over {self.h:g} s"
        return (
            f"the plant's {name} went from {a0:.6g} rad to {a1:.6g} rad in {self._frame(t)}: "
            f"a change of {d:.4g} rad in one frame, more than the {step:.3g} rad that {rate} "
            f"allows, and not a wrap by whole turns into |{name}| <= 2 pi: {name} is not an "
            "angle in rad, or the plant jumped"
        )

    def _velocity_jump(
        self, before: Mapping[str, float], after: Mapping[str, float], change: float, t: float
    ) -> str:
        accel = change / self.h
        v0, v1, c0, c1 = before["v"], after["v"], before["course"], after["course"]
        which = "v" if abs(abs(v1) - abs(v0)) >= 0.5 * change else "course"
        return (
            f"the plant's velocity jumped in {self._frame(t)}: v went from {v0:.6g} to "
            f"{v1:.6g} m/s and course from {c0:.6g} to {c1:.6g} rad, a change of "
            f"{change:.4g} m/s in one frame ({accel:.4g} m/s2, {accel / G:.3g} g), more than "
            f"the {self._dv_max:.3g} m/s that the {self.max_accel / G:.3g} g no wheeled robot "
            f"exceeds allows: {which} jumped, or is not in "
            f"{'m/s' if which == 'v' else 'rad'}, or the plant has diverged"
        )

    def _teleport(
        self,
        before: Mapping[str, float],
        after: Mapping[str, float],
        moved: float,
        reach: float,
        t: float,
    ) -> str:
        dx, dy = after["x"] - before["x"], after["y"] - before["y"]
        name = "x" if abs(dx) >= abs(dy) else "y"
        v0, v1 = abs(before["v"]), abs(after["v"])
        return (
            f"the plant's {name} went from {before[name]:.6g} m to {after[name]:.6g} m in "
            f"{self._frame(t)} (x, y moved {moved:.4g} m), while its speed (|v| = {v0:.4g} "
            f"m/s before, {v1:.4g} m/s after) and at most {self.max_accel / G:.3g} g allow "
            f"{reach:.3g} m: the plant teleported, or x, y are not the position in m"
        )

    def _drive(self, v: float, inputs: Mapping[str, float], t: float) -> str | None:
        drive = sum(float(inputs.get(w, 0.0)) for w in _WHEELS)
        if drive > DRIVE_MIN and float(inputs.get("tau_brake", 0.0)) <= 0.0 and v < -SPEED_MIN:
            self._backwards += 1
        else:
            self._backwards = 0
            return None
        if self._backwards < DRIVE_FRAMES:
            return None
        return (
            f"the plant moves backwards (v = {v:.3g} m/s at t = {t + self.h:g} s) after "
            f"{DRIVE_FRAMES} frames of forward drive ({drive:.3g} N.m in all, no brake): the "
            "sign of the torque inputs, or of v, is reversed (check the mapping's weights "
            "and scales)"
        )
