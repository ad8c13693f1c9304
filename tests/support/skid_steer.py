"""The 50 kg skid steer's equations integrated directly, behind the plant contract.

The equations and parameters of ``fmu/foreign/skid_steer.py`` (RK4, 8 steps a frame),
with the shipped mapping's fan-in applied: ``TqLeft = tau_fl + tau_rl``,
``TqRight = tau_fr + tau_rr``, ``Brake = tau_brake``; outputs in contract names
(``course = psi``, ``delta = 0``).  Fast and without an FMU, for the tests whose
subject is the rollout's model or the identification, not the FMI layer.
"""

from __future__ import annotations

import math

__all__ = ["SKID_DEFAULTS", "SkidSteer", "skid_vehicle"]

#: The FMU's parameter defaults (SI).
SKID_DEFAULTS: dict[str, float] = {
    "mass": 50.0,
    "yaw_inertia": 4.0,
    "wheel_radius": 0.1,
    "track": 0.5,
    "rolling_coeff": 0.02,
    "gravity": 9.81,
    "drag": 4.0,
    "yaw_drag": 6.0,
    "scrub": 2.0,
    "speed_eps": 0.05,
    "rate_eps": 0.05,
}


class SkidSteer:
    """A contract-level plant (``reset_pose``, ``step``) with the skid steer's dynamics.

    Parameters
    ----------
    **parameters : float
        Overrides of :data:`SKID_DEFAULTS`.
    """

    def __init__(self, **parameters: float) -> None:
        self.p = {**SKID_DEFAULTS, **parameters}
        self.state = [0.0] * 5  # x, y, yaw, v, yaw rate
        self._inputs = (0.0, 0.0, 0.0)

    def _out(self) -> dict[str, float]:
        x, y, yaw, v, _ = self.state
        return {"x": x, "y": y, "psi": yaw, "v": v, "course": yaw, "delta": 0.0}

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        self.state = [x0, y0, course0, 0.0, 0.0]
        return self._out()

    def _rhs(self, s: list[float]) -> tuple[float, ...]:
        p = self.p
        left, right, brake_in = self._inputs
        _, _, yaw, v, w = s
        r, half = p["wheel_radius"], 0.5 * p["track"]
        brake = 4.0 * max(brake_in, 0.0) / r
        sv, sw = math.tanh(v / p["speed_eps"]), math.tanh(w / p["rate_eps"])
        rolling = p["rolling_coeff"] * p["mass"] * p["gravity"]
        dv = ((left + right) / r - brake * sv - rolling * sv - p["drag"] * v) / p["mass"]
        moment = (right - left) / r * half
        dw = (moment - brake * half * sw - p["scrub"] * sw - p["yaw_drag"] * w) / p["yaw_inertia"]
        return (v * math.cos(yaw), v * math.sin(yaw), w, dv, dw)

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        self._inputs = (
            inputs["tau_fl"] + inputs["tau_rl"],
            inputs["tau_fr"] + inputs["tau_rr"],
            inputs["tau_brake"],
        )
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


def skid_vehicle(**parameters: float) -> dict[str, float]:
    """The rollout's model of :class:`SkidSteer` from its equations (VehicleModel fields).

    Speed: ``m v' = 4 drive / r - 4 brake / r - c_rr m g - drag v`` (``m_eff = m``);
    yaw: ``B = 4 (b/2) / (r Iz)`` per N.m of torque difference per wheel (the sides
    differ by four times it), ``A = yaw_drag / Iz``, ``C = scrub / Iz``, ``K = 4 (b/2) / (r Iz)``.
    ``w_max`` and ``tau_steer`` (the heading loop's) are placeholders.
    """
    p = {**SKID_DEFAULTS, **parameters}
    r, half, iz = p["wheel_radius"], 0.5 * p["track"], p["yaw_inertia"]
    return {
        "m_eff": p["mass"],
        "r_w": r,
        "b_v": p["drag"],
        "rolling_force": p["rolling_coeff"] * p["mass"] * p["gravity"],
        "w_max": 3.0,
        "tau_steer": 0.2,
        "yaw_gain": 4.0 * half / (r * iz),
        "yaw_decay": p["yaw_drag"] / iz,
        "yaw_friction": p["scrub"] / iz,
        "yaw_brake": 4.0 * half / (r * iz),
    }
