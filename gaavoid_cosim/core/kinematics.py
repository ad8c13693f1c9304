"""Kinematic classes of a plant: how steering turns the robot.

The controllers drive what they are given.  To do that they need to know how a
steering angle ``delta`` (relative to the body) turns the body yaw ``psi`` and
the course (the direction of the velocity of the body centre); a mapping file
declares it (``[plant]`` table, ``fmu/README.md``), or the plant is identified
by a short open-loop experiment.

Three classes:

``all_wheel_steer``
    Every wheel steers to one angle; the body does not yaw
    (``dpsi/dt = 0``) and ``course = psi + delta``.  The robot can point its
    course anywhere at rest.  The paper's robot.
``front_steer``
    A car: the front axle steers, the rear does not, nothing slips (kinematic
    bicycle).  With the wheelbase ``L`` and the body centre ``l_r`` ahead of the
    rear axle, the side slip is ``beta = atan(l_r tan(delta) / L)``,
    ``course = psi + beta`` and ``dpsi/dt = v cos(beta) tan(delta) / L``.  At rest
    the course can swing by ``beta`` only; the rest of a turn needs motion.
``differential``
    A skid steer or differential drive: no wheel steers; the two sides are
    driven apart and the body yaws by their torque difference.  The body
    centre moves along the heading (``course = psi``) and the robot turns in
    place.  ``track`` is the distance between the left and right wheels, m.
    There is no steering angle (``delta = 0``): the steering controller's
    command becomes a torque difference between the sides.

Only numbers and formulas here; no FMI, no controllers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

__all__ = ["KINEMATIC_CLASSES", "Kinematics"]

#: The kinematic classes a plant may declare.
KINEMATIC_CLASSES: tuple[str, ...] = ("all_wheel_steer", "front_steer", "differential")

#: Where a :class:`Kinematics` came from.
SOURCES: tuple[str, ...] = ("default", "declared", "identified")


def _positive(name: str, value: float | None, allow_none: bool = True) -> None:
    if value is None:
        if not allow_none:
            raise ValueError(f"Kinematics.{name} is required")
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"Kinematics.{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"Kinematics.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class Kinematics:
    """How steering turns a plant (see the module docstring for the classes).

    Parameters
    ----------
    kind : str
        One of :data:`KINEMATIC_CLASSES`.
    wheelbase : float, optional
        ``front_steer`` only: front to rear axle, m.
    rear_axle : float, optional
        ``front_steer`` only: rear axle to body centre, m (``0 <= l_r <= L``);
        default half the wheelbase (centre between the axles).
    track : float, optional
        ``differential`` only: distance between the left and right wheels, m
        (required for that class).
    steer_max : float, optional
        Limit of ``|delta|``, rad (``< pi/2`` for ``front_steer``); ``None``:
        no limit declared.
    steer_rate_max : float, optional
        Limit of ``|d(delta)/dt|``, rad/s; ``None``: not declared.
    source : str
        ``"default"``, ``"declared"`` (a mapping file) or ``"identified"``.
    """

    kind: str = "all_wheel_steer"
    wheelbase: float | None = None
    rear_axle: float | None = None
    steer_max: float | None = None
    steer_rate_max: float | None = None
    source: str = "default"
    track: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINEMATIC_CLASSES:
            raise ValueError(
                f"Kinematics.kind must be one of {', '.join(KINEMATIC_CLASSES)}, got {self.kind!r}"
            )
        if self.source not in SOURCES:
            raise ValueError(f"Kinematics.source must be one of {SOURCES}, got {self.source!r}")
        for name in ("steer_max", "steer_rate_max"):
            _positive(name, getattr(self, name))
        if self.kind == "front_steer":
            _positive("wheelbase", self.wheelbase, allow_none=False)
            assert self.wheelbase is not None
            if self.rear_axle is None:
                object.__setattr__(self, "rear_axle", 0.5 * self.wheelbase)
            lr = self.rear_axle
            if isinstance(lr, bool) or not isinstance(lr, int | float) or not math.isfinite(lr):
                raise ValueError(f"Kinematics.rear_axle must be a finite number, got {lr!r}")
            if not 0.0 <= lr <= self.wheelbase:
                raise ValueError(
                    f"Kinematics.rear_axle must be in [0, wheelbase = {self.wheelbase!r}] m, "
                    f"got {lr!r}"
                )
            if self.steer_max is not None and self.steer_max >= math.pi / 2:
                raise ValueError(
                    f"Kinematics.steer_max must be < pi/2 for front_steer, got {self.steer_max!r}"
                )
        else:
            for name in ("wheelbase", "rear_axle"):
                if getattr(self, name) is not None:
                    raise ValueError(f"Kinematics.{name} is for front_steer only, not {self.kind}")
        if self.kind == "differential":
            _positive("track", self.track, allow_none=False)
            for name in ("steer_max", "steer_rate_max"):
                if getattr(self, name) is not None:
                    raise ValueError(
                        f"Kinematics.{name}: a differential plant has no steering to limit"
                    )
        elif self.track is not None:
            raise ValueError(f"Kinematics.track is for differential only, not {self.kind}")

    # ---------------------------------------------------------------- formulas

    @property
    def turns_in_place(self) -> bool:
        """Whether the course can be pointed anywhere at rest."""
        return self.kind != "front_steer"

    @property
    def steers(self) -> bool:
        """Whether the plant has a steering input (every class but ``differential``)."""
        return self.kind != "differential"

    @property
    def lever(self) -> float:
        """``l_r / L`` (front_steer; 1 for all-wheel steering)."""
        if self.kind == "front_steer":
            assert self.wheelbase is not None and self.rear_axle is not None
            return self.rear_axle / self.wheelbase
        return 1.0

    def side_slip(self, delta: float) -> float:
        """``course - psi`` for a steering angle ``delta`` (rad), rad (0 for differential)."""
        if self.kind == "differential":
            return 0.0
        if self.kind == "all_wheel_steer":
            return delta
        return math.atan(self.lever * math.tan(delta))

    def steering_for_slip(self, beta: float) -> float:
        """The steering angle (rad) whose side slip is ``beta`` (rad); front_steer inverse.

        For ``front_steer`` ``delta = atan(tan(beta) / lever)``; with ``l_r = 0``
        the course does not follow the steering at all and 0 is returned.
        """
        if self.kind == "all_wheel_steer":
            return beta
        if self.kind == "differential":
            return 0.0
        if self.lever == 0.0:
            return 0.0
        return math.atan(math.tan(beta) / self.lever)

    def yaw_rate(self, v: float, delta: float) -> float:
        """``dpsi/dt`` at speed ``v`` (m/s) and steering ``delta`` (rad), rad/s.

        0 for ``differential``, whose yaw follows the torque difference, not ``delta``.
        """
        if self.kind != "front_steer":
            return 0.0
        assert self.wheelbase is not None
        beta = self.side_slip(delta)
        return v * math.cos(beta) * math.tan(delta) / self.wheelbase

    def limit(self, delta: float) -> float:
        """``delta`` (rad) clamped to ``+-steer_max`` (unchanged without a limit)."""
        if self.steer_max is None:
            return delta
        return min(max(delta, -self.steer_max), self.steer_max)

    def with_source(self, source: str) -> Kinematics:
        """A copy naming where it came from."""
        return replace(self, source=source)

    def describe(self) -> str:
        """One line, e.g. ``front_steer, L 0.6 m, l_r 0.3 m, |delta| <= 35 deg (declared)``."""
        parts = [self.kind]
        if self.kind == "front_steer":
            parts.append(f"L {self.wheelbase:.4g} m, l_r {self.rear_axle:.4g} m")
        if self.kind == "differential":
            parts.append(f"track {self.track:.4g} m")
        if self.steer_max is not None:
            parts.append(f"|delta| <= {math.degrees(self.steer_max):.4g} deg")
        if self.steer_rate_max is not None:
            parts.append(f"|d delta/dt| <= {math.degrees(self.steer_rate_max):.4g} deg/s")
        return ", ".join(parts) + f" ({self.source})"

    def as_dict(self) -> dict[str, object]:
        """Plain values (JSON-ready), ``None`` for what is not declared."""
        return {
            "kind": self.kind,
            "wheelbase": self.wheelbase,
            "rear_axle": self.rear_axle,
            "steer_max": self.steer_max,
            "steer_rate_max": self.steer_rate_max,
            "source": self.source,
            "track": self.track,
        }
