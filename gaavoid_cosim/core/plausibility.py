"""Do a plant's outputs describe one motion?  A check of the contract's kinematics.

The plant contract defines ``v`` as the speed along the direction of travel
(m/s) and ``course`` as the direction of the velocity (rad), with ``x, y`` the
position (m).  So over one frame of ``h`` seconds the position must move by
about the integral of ``v (cos course, sin course)``; the trapezoidal rule
over the frame's two ends gives it to well under a millimetre for any smooth
motion at the robot's speeds.  A plant whose outputs break that -- a speed in
km/h declared as m/s, a course in degrees, a position in cm, a course off the
direction of motion, a position that does not follow the speed -- "lies about
its units", and every number the controllers compute from it is wrong.

:class:`MotionCheck` flags a frame when the displacement and its estimate
differ by more than ``abs_tol + rel_tol x`` the larger of the two (3 mm + 10 %
by default; the five plants of the project stay within 1.3 mm in every frame
of 90 runs on the paper and dense scenarios with three planners), and
reports a fault after ``frames`` flagged frames in a row (one odd frame, e.g.
a plant that resets an angle, is not a fault).  A speed above
:data:`MAX_SPEED` is reported at once.

It also checks the sign of the drive: a forward drive torque with no brake
cannot drive the robot backwards.  When the wheel torques sum to more than
:data:`DRIVE_MIN` with no brake and ``v`` stays below ``-SPEED_MIN`` for
:data:`DRIVE_FRAMES` frames in a row, the torque inputs (or ``v``) have the
wrong sign -- a mapping with reversed weights or scale.

Numbers only: no FMI, no controllers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["DRIVE_FRAMES", "DRIVE_MIN", "MAX_SPEED", "SPEED_MIN", "MotionCheck"]

#: Largest speed a plant may report, m/s (the paper's robot drives at up to 3.5 m/s).
MAX_SPEED = 100.0

#: Total forward drive torque (N.m) from which a backward motion is implausible.
DRIVE_MIN = 0.2

#: Speed (m/s) below which (negative) a forward-driven robot counts as moving backwards.
SPEED_MIN = 0.05

#: Frames in a row of backward motion under forward drive that make a fault.
DRIVE_FRAMES = 10

_WHEELS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr")


class MotionCheck:
    """Checks, frame by frame, that ``x, y`` move with ``v`` along ``course``.

    Parameters
    ----------
    h : float
        Frame period, s.
    frames : int
        Flagged frames in a row that make a fault.
    abs_tol : float
        Displacement difference always tolerated, m.
    rel_tol : float
        Displacement difference tolerated per metre moved.
    max_speed : float
        Largest plausible ``|v|``, m/s.
    """

    def __init__(
        self,
        h: float,
        *,
        frames: int = 3,
        abs_tol: float = 0.003,
        rel_tol: float = 0.1,
        max_speed: float = MAX_SPEED,
    ) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"MotionCheck: h must be a finite time > 0 s, got {h!r}")
        self.h, self.frames = float(h), int(frames)
        self.abs_tol, self.rel_tol, self.max_speed = float(abs_tol), float(rel_tol), max_speed
        self._flagged: list[str] = []
        self._first_t = 0.0
        self._backwards = 0

    def reset(self) -> None:
        """Forget the flagged frames (a new run)."""
        self._flagged = []
        self._backwards = 0

    def check(
        self,
        before: Mapping[str, float],
        after: Mapping[str, float],
        t: float,
        inputs: Mapping[str, float] | None = None,
    ) -> str | None:
        """The fault, if the frame from ``before`` (at ``t``) to ``after`` completes one.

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
            A message naming the frame, the numbers and the likely cause.
        """
        v1 = after["v"]
        if abs(v1) > self.max_speed:
            return (
                f"the plant reports v = {v1:.4g} m/s at t = {t + self.h:g} s, faster than "
                f"{self.max_speed:g} m/s, which no robot here drives: v is not in m/s, or the "
                "plant has diverged"
            )
        h = self.h
        if inputs is not None:
            if v1 < -SPEED_MIN:  # moving backwards: is it under forward drive?
                fault = self._drive(v1, inputs, t)
                if fault is not None:
                    return fault
            else:
                self._backwards = 0
        dx, dy = after["x"] - before["x"], after["y"] - before["y"]
        v0, c0, c1 = before["v"], before["course"], after["course"]
        ex = 0.5 * h * (v0 * math.cos(c0) + v1 * math.cos(c1))
        ey = 0.5 * h * (v0 * math.sin(c0) + v1 * math.sin(c1))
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
