"""The 120 kg Ackermann car's equations integrated directly, behind the plant contract.

The rear-axle kinematic car of ``fmu/foreign/ackermann_car.py`` (RK4, 8 steps a
frame: the drive line moves the rear axle, the steering servo is a 0.15 s
first-order lag held within 30 degrees) with its shipped mapping applied: the
outputs are the body centre's (``l_r`` = half the wheelbase ahead of the rear
axle), torques per wheel, the brake per wheel.  Fast and without an FMU, for
the tests whose subject is the rollout's model or the identification.
"""

from __future__ import annotations

import math

__all__ = ["CAR_DEFAULTS", "RearAxleCar", "car_kinematics"]

#: The FMU's parameter defaults, SI (the steering limit in rad).
CAR_DEFAULTS: dict[str, float] = {
    "mass": 120.0,
    "wheel_radius": 0.1,
    "wheel_inertia": 0.01,
    "rolling_coeff": 0.005,
    "drag": 6.0,
    "wheelbase": 0.55,
    "steer_max": math.radians(30.0),
    "servo_lag": 0.15,
}


def car_kinematics(**parameters: float):
    """The mapping's declaration: ``front_steer``, centre mid-wheelbase, the steering limit."""
    from gaavoid_cosim.core.kinematics import Kinematics

    p = {**CAR_DEFAULTS, **parameters}
    return Kinematics(
        "front_steer",
        wheelbase=p["wheelbase"],
        rear_axle=0.5 * p["wheelbase"],
        steer_max=p["steer_max"],
        source="declared",
    )


class RearAxleCar:
    """A contract-level plant (``reset_pose``, ``step``) with the rear-axle car's dynamics."""

    def __init__(self, **parameters: float) -> None:
        self.p = {**CAR_DEFAULTS, **parameters}
        self.state = [0.0] * 5  # rear axle x, y; heading; rear-axle speed; steering angle
        self._inputs = (0.0, 0.0, 0.0)

    def _out(self) -> dict[str, float]:
        x, y, psi, u, delta = self.state
        lr = 0.5 * self.p["wheelbase"]
        tb = 0.5 * math.tan(delta)
        return {
            "x": x + lr * math.cos(psi),
            "y": y + lr * math.sin(psi),
            "psi": psi,
            "v": u * math.sqrt(1.0 + tb * tb),
            "course": psi + math.atan(tb),
            "delta": delta,
        }

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        lr = 0.5 * self.p["wheelbase"]
        self.state = [x0 - lr * math.cos(course0), y0 - lr * math.sin(course0), course0, 0.0, 0.0]
        return self._out()

    def _rhs(self, s: list[float]) -> tuple[float, ...]:
        p = self.p
        drive, brake_total, target = self._inputs
        _, _, psi, u, delta = s
        r = p["wheel_radius"]
        m_eff = p["mass"] + 4.0 * p["wheel_inertia"] / r**2
        sign = math.tanh(u / 0.05)
        rolling = p["rolling_coeff"] * p["mass"] * 9.81 * sign
        du = (drive / r - brake_total / r * sign - rolling - p["drag"] * u) / m_eff
        return (
            u * math.cos(psi),
            u * math.sin(psi),
            u * math.tan(delta) / p["wheelbase"],
            du,
            (target - delta) / p["servo_lag"],
        )

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        limit = self.p["steer_max"]
        drive = inputs["tau_fl"] + inputs["tau_fr"] + inputs["tau_rl"] + inputs["tau_rr"]
        target = max(-limit, min(limit, inputs["delta_cmd"]))
        self._inputs = (drive, 4.0 * max(inputs["tau_brake"], 0.0), target)
        n = 8
        dt = h / n
        s = self.state
        for _ in range(n):
            k1 = self._rhs(s)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)])
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)])
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)])
            s = [
                a + dt / 6.0 * (b + 2.0 * c + 2.0 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.state = s
        return self._out()
