"""A car-like plant from "another tool": steered by a steering *rate*, no units, no start pose.

A kinematic bicycle (front wheels steer, the body yaws, nothing slips) as a
vehicle-dynamics team might ship it, written with pythonfmu3 (FMI 3.0
Co-Simulation).  Nothing matches the plant contract by name, no variable
declares a unit, and:

* the steering input ``steer_rate`` is a rate (rad/s, positive to the left);
  the FMU integrates it and holds the angle within +-``max_steer``, the rate
  within +-``max_steer_rate``;
* one total drive torque ``throttle`` (N.m, all wheels together) and one total
  brake torque ``brake`` (N.m, all wheels together);
* the speed ``speed_kph`` is in km/h;
* positions ``pos_x``, ``pos_y`` (m) are in the car's own frame: the car
  always starts at the origin heading along its +x axis (``yaw = 0``), at
  rest, wheels straight -- it has no start parameters;
* ``yaw`` (rad, counter-clockwise) is the body's heading; there is no course
  output: the velocity of the body centre points along
  ``yaw + atan(lr / wheelbase * tan(steer))``;
* the body centre lies ``lr`` ahead of the rear axle, between the axles.

Variables (FMU names; SI unless said otherwise, but none declares a unit):

* inputs ``throttle``, ``brake``, ``steer_rate``;
* outputs ``pos_x``, ``pos_y``, ``yaw``, ``speed_kph``, ``steer``;
* parameters ``mass`` (kg), ``wheel_radius`` (m), ``wheel_inertia`` (kg.m2),
  ``rolling_coeff``, ``gravity`` (m/s2), ``drag`` (N.s/m), ``wheelbase`` (m),
  ``lr`` (m), ``max_steer`` (rad), ``max_steer_rate`` (rad/s), ``speed_eps`` (m/s).

Built by ``gaavoid_cosim.reports.plants.build_foreign_fmu("rate_car", out_dir)``.
Its mapping, ``rate_car.map.toml``, was written from ``fmu/README.md`` alone.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

_PARAMETERS = {
    # name: (default, description)
    "mass": (45.0, "mass of the car, kg"),
    "wheel_radius": (0.12, "wheel radius, m"),
    "wheel_inertia": (0.006, "inertia of one wheel about its axle, kg.m2"),
    "rolling_coeff": (0.02, "rolling-resistance coefficient"),
    "gravity": (9.81, "gravitational acceleration, m/s2"),
    "drag": (5.0, "viscous drive-line loss, N.s/m"),
    "wheelbase": (0.6, "front to rear axle, m"),
    "lr": (0.3, "rear axle to body centre, m"),
    "max_steer": (0.6, "steering angle limit, rad"),
    "max_steer_rate": (1.2, "steering rate limit, rad/s"),
    "speed_eps": (0.05, "speed scale of the smoothed sign tanh(v/speed_eps), m/s"),
}


class RateCar(Fmi3Slave):
    """Rate-steered kinematic bicycle, FMI 3.0 Co-Simulation, no units, no start pose."""

    author = "gaavoid-cosim"
    description = (
        "Car-like robot steered by a steering rate (rad/s, left positive); total drive and "
        "brake torques (N.m); speed in km/h; own frame, starts at the origin heading +x; "
        "no course output: course = yaw + atan(lr/wheelbase*tan(steer))"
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
            "throttle": "total drive torque of the four wheels, N.m",
            "brake": "total brake torque of the four wheels, N.m (>= 0)",
            "steer_rate": "steering rate command, rad/s, positive to the left",
        }
        for name, text in inputs.items():
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, description=text))
        self.speed = 0.0
        self._start()
        outputs = {
            "pos_x": "position of the body centre, m, car frame (start at the origin)",
            "pos_y": "position of the body centre, m, car frame",
            "yaw": "body heading, rad, counter-clockwise from the car frame's +x",
            "speed_kph": "speed of the body centre, km/h",
            "steer": "front steering angle, rad, positive to the left",
        }
        for name, text in outputs.items():
            self.register_variable(Float64(name, causality=Fmi3Causality.output, description=text))
        # internal state, registered so that FMU state save/restore covers it
        self.register_variable(
            Float64("speed", causality=Fmi3Causality.local, description="speed, m/s")
        )

    def _start(self):
        self.pos_x = self.pos_y = self.yaw = self.steer = 0.0
        self.speed = 0.0
        self.speed_kph = 0.0

    def exit_initialization_mode(self):
        self._start()

    def _rate(self, steer):
        rate = max(-self.max_steer_rate, min(self.max_steer_rate, self.steer_rate))
        if (steer >= self.max_steer and rate > 0) or (steer <= -self.max_steer and rate < 0):
            return 0.0
        return rate

    def _rhs(self, state, rate):
        _, _, yaw, v, steer = state
        m_eff = self.mass + 4 * self.wheel_inertia / self.wheel_radius**2
        sign_v = math.tanh(v / self.speed_eps)
        brake = max(self.brake, 0.0) / self.wheel_radius * sign_v
        rolling = self.rolling_coeff * self.mass * self.gravity * sign_v
        dv = (self.throttle / self.wheel_radius - brake - rolling - self.drag * v) / m_eff
        beta = math.atan(self.lr / self.wheelbase * math.tan(steer))
        return (
            v * math.cos(yaw + beta),
            v * math.sin(yaw + beta),
            v * math.cos(beta) * math.tan(steer) / self.wheelbase,
            dv,
            rate,
        )

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        s = [self.pos_x, self.pos_y, self.yaw, self.speed, self.steer]
        for _ in range(n):
            rate = self._rate(s[4])  # the steering rate is held over each sub-step
            k1 = self._rhs(s, rate)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)], rate)
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)], rate)
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)], rate)
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
            s[4] = max(-self.max_steer, min(self.max_steer, s[4]))
        self.pos_x, self.pos_y, self.yaw, self.speed, self.steer = s
        self.speed_kph = 3.6 * self.speed
        self.time = current_time + step_size
        return True
