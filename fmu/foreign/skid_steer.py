"""A skid-steer robot from "another tool": left and right drive torques, no steering.

A 50 kg four-wheeled robot whose wheels do not steer: the two wheels of each
side share one drive torque, and the robot turns by driving its sides
differently (differential drive), as a field-robotics team might ship it,
written with pythonfmu3 (FMI 3.0 Co-Simulation).  Rigid body in the plane,
no side slip of the body centre (its velocity points along the heading),
yaw resisted by the wheels' scrubbing (a viscous and a Coulomb part).

* inputs ``TqLeft`` and ``TqRight``: drive torque of each side (both wheels
  together), N.m, either sign; ``Brake``: brake torque per wheel, N.m, which
  resists both the forward motion and the turn;
* outputs ``x``, ``y`` (m, body centre), ``yaw`` (rad, counter-clockwise),
  ``speed`` (m/s, signed, along the heading), ``yaw_rate`` (rad/s);
* start parameters ``x0``, ``y0`` (m) and ``yaw0`` (rad); the robot starts at rest.

Equations (``r`` wheel radius, ``b`` track, ``m`` mass, ``Iz`` yaw inertia)::

    F_L = TqLeft / r,  F_R = TqRight / r
    m dv/dt  = F_L + F_R - 4 Brake/r sgn(v) - c_rr m g sgn(v) - drag v
    Iz dw/dt = (F_R - F_L) b/2 - 4 Brake/r (b/2) sgn(w) - scrub sgn(w) - yaw_drag w
    dx/dt = v cos(yaw), dy/dt = v sin(yaw), dyaw/dt = w

with the smoothed signs ``sgn(s) = tanh(s / eps)``.

Parameters (SI): ``mass`` (kg), ``yaw_inertia`` (kg.m2), ``wheel_radius`` (m),
``track`` (m), ``rolling_coeff``, ``gravity`` (m/s2), ``drag`` (N.s/m),
``yaw_drag`` (N.m.s/rad), ``scrub`` (N.m), ``speed_eps`` (m/s), ``rate_eps`` (rad/s).

Built by the tests with :func:`gaavoid_cosim.studies.plant_catalogue.build_python_fmus`;
its mapping, ``skid_steer.map.toml``, declares ``kinematics = "differential"``.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

_PARAMETERS = {
    # name: (default, description)
    "mass": (50.0, "mass of the robot, kg"),
    "yaw_inertia": (4.0, "yaw inertia about the body centre, kg.m2"),
    "wheel_radius": (0.1, "wheel radius, m"),
    "track": (0.5, "distance between the left and right wheels, m"),
    "rolling_coeff": (0.02, "rolling-resistance coefficient"),
    "gravity": (9.81, "gravitational acceleration, m/s2"),
    "drag": (4.0, "viscous drive-line loss, N.s/m"),
    "yaw_drag": (6.0, "viscous scrubbing of the wheels in a turn, N.m.s/rad"),
    "scrub": (2.0, "Coulomb scrubbing moment of the wheels in a turn, N.m"),
    "speed_eps": (0.05, "speed scale of the smoothed sign tanh(v/speed_eps), m/s"),
    "rate_eps": (0.05, "yaw-rate scale of the smoothed sign tanh(w/rate_eps), rad/s"),
}

_START = {
    "x0": "start x of the body centre, m",
    "y0": "start y of the body centre, m",
    "yaw0": "start heading, rad",
}


class SkidSteer(Fmi3Slave):
    """Differential-drive (skid-steer) robot, FMI 3.0 Co-Simulation."""

    author = "gaavoid-cosim"
    description = (
        "Skid-steer robot, 50 kg: drive torque per side (TqLeft, TqRight, N.m), brake per "
        "wheel (Brake, N.m); no steering input; outputs x, y, yaw, speed, yaw_rate"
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
        for name, text in _START.items():
            setattr(self, name, 0.0)
            self.register_variable(
                Float64(
                    name,
                    causality=Fmi3Causality.parameter,
                    variability=Fmi3Variability.tunable,
                    description=text,
                )
            )
        inputs = {
            "TqLeft": "drive torque of the left side (both wheels), N.m",
            "TqRight": "drive torque of the right side (both wheels), N.m",
            "Brake": "brake torque per wheel, N.m (>= 0)",
        }
        for name, text in inputs.items():
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, description=text))
        self._start()
        outputs = {
            "x": "position of the body centre, m",
            "y": "position of the body centre, m",
            "yaw": "heading, rad, counter-clockwise from +x",
            "speed": "speed along the heading, m/s",
            "yaw_rate": "yaw rate, rad/s, counter-clockwise",
        }
        for name, text in outputs.items():
            self.register_variable(Float64(name, causality=Fmi3Causality.output, description=text))

    def _start(self):
        self.x, self.y, self.yaw = self.x0, self.y0, self.yaw0
        self.speed = self.yaw_rate = 0.0

    def exit_initialization_mode(self):
        self._start()

    def _rhs(self, state):
        _, _, yaw, v, w = state
        r, half = self.wheel_radius, 0.5 * self.track
        brake = 4.0 * max(self.Brake, 0.0) / r
        sv = math.tanh(v / self.speed_eps)
        sw = math.tanh(w / self.rate_eps)
        force = (self.TqLeft + self.TqRight) / r
        dv = (
            force - brake * sv - self.rolling_coeff * self.mass * self.gravity * sv - self.drag * v
        ) / self.mass
        moment = (self.TqRight - self.TqLeft) / r * half
        dw = (moment - brake * half * sw - self.scrub * sw - self.yaw_drag * w) / self.yaw_inertia
        return (v * math.cos(yaw), v * math.sin(yaw), w, dv, dw)

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        s = [self.x, self.y, self.yaw, self.speed, self.yaw_rate]
        for _ in range(n):
            k1 = self._rhs(s)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)])
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)])
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)])
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.x, self.y, self.yaw, self.speed, self.yaw_rate = s
        self.time = current_time + step_size
        return True
