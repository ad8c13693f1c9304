"""A rate-steered bicycle that reports its rear axle, with no steering-angle limit.

A kinematic bicycle (front wheel steers, the body yaws, nothing slips) in the
rear-axle form many planning textbooks use, written with pythonfmu3 (FMI 3.0
Co-Simulation).  Its names look like the plant contract's, which is the trap:

* ``x``, ``y`` (m) are the position of the **rear axle**, not of the body
  centre: the centre lies 0.25 m ahead of it, half the 0.5 m wheelbase;
* ``v`` (m/s) is the speed of the rear axle, along the heading ``theta``;
  the body centre moves faster in a turn, by ``1 / cos(atan(0.5 tan(delta)))``;
* ``theta`` (rad, counter-clockwise) is the heading; there is no course output;
* ``delta_rate`` is a steering *rate* (rad/s, positive to the left), held
  within +-``max_steer_rate``; the steering angle ``delta`` has **no limit**;
* ``torque`` is the total drive torque and ``brake`` the total brake torque
  of the four wheels (N.m);
* positions are in the bicycle's own frame: it always starts at the origin,
  heading +x, at rest, wheels straight; it has no start parameters.

Equations (rear-axle form)::

    x' = v cos(theta)      y' = v sin(theta)      theta' = v tan(delta) / wheelbase
    delta' = clip(delta_rate, -max_steer_rate, max_steer_rate)
    m_eff v' = torque / r - brake / r sgn(v) - c_rr m g sgn(v) - drag v

with ``m_eff = mass + 4 wheel_inertia / r**2`` and ``sgn(v) = tanh(v / speed_eps)``.
No variable declares a unit.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

_PARAMETERS = {
    # name: (default, description)
    "mass": (40.0, "mass of the bicycle, kg"),
    "wheel_radius": (0.1, "wheel radius, m"),
    "wheel_inertia": (0.005, "inertia of one wheel about its axle, kg.m2"),
    "rolling_coeff": (0.015, "rolling-resistance coefficient"),
    "gravity": (9.81, "gravitational acceleration, m/s2"),
    "drag": (4.0, "viscous drive-line loss, N.s/m"),
    "wheelbase": (0.5, "front to rear axle, m"),
    "max_steer_rate": (1.5, "steering rate limit, rad/s"),
    "speed_eps": (0.05, "speed scale of the smoothed sign tanh(v/speed_eps), m/s"),
}


class RearAxleBicycle(Fmi3Slave):
    """Rate-steered kinematic bicycle reporting its rear axle, FMI 3.0 Co-Simulation."""

    author = "gaavoid-cosim"
    description = (
        "Kinematic bicycle in rear-axle form: x, y, v of the rear axle, heading theta, "
        "steering rate input delta_rate (rad/s, left positive), no steering-angle limit; "
        "total drive and brake torques (N.m); own frame, starts at the origin heading +x"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.register_variable(
            Float64(
                "time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous
            )
        )
        for name, (value, text) in _PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(
                Float64(
                    name,
                    causality=Fmi3Causality.parameter,
                    variability=Fmi3Variability.tunable,
                    description=text,
                )
            )
        inputs = {
            "torque": "total drive torque of the four wheels, N.m",
            "brake": "total brake torque of the four wheels, N.m (>= 0)",
            "delta_rate": "steering rate command, rad/s, positive to the left",
        }
        for name, text in inputs.items():
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, description=text))
        self._start()
        outputs = {
            "x": "position of the rear axle, m, own frame (start at the origin)",
            "y": "position of the rear axle, m, own frame",
            "theta": "heading, rad, counter-clockwise from the own frame's +x",
            "v": "speed of the rear axle, m/s",
            "delta": "front steering angle, rad, positive to the left (no limit)",
        }
        for name, text in outputs.items():
            self.register_variable(Float64(name, causality=Fmi3Causality.output, description=text))

    def _start(self):
        self.x = self.y = self.theta = self.v = self.delta = 0.0

    def exit_initialization_mode(self):
        self._start()

    def _rhs(self, state, rate):
        _, _, theta, v, delta = state
        m_eff = self.mass + 4 * self.wheel_inertia / self.wheel_radius**2
        sign_v = math.tanh(v / self.speed_eps)
        brake = max(self.brake, 0.0) / self.wheel_radius * sign_v
        rolling = self.rolling_coeff * self.mass * self.gravity * sign_v
        dv = (self.torque / self.wheel_radius - brake - rolling - self.drag * v) / m_eff
        return (
            v * math.cos(theta),
            v * math.sin(theta),
            v * math.tan(delta) / self.wheelbase,
            dv,
            rate,
        )

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        rate = max(-self.max_steer_rate, min(self.max_steer_rate, self.delta_rate))
        s = [self.x, self.y, self.theta, self.v, self.delta]
        for _ in range(n):
            k1 = self._rhs(s, rate)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)], rate)
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)], rate)
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)], rate)
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.x, self.y, self.theta, self.v, self.delta = s
        self.time = current_time + step_size
        return True
