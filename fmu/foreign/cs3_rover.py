"""An FMI 3.0 Co-Simulation plant from "another tool": pythonfmu3, its own conventions.

The same four-wheel-steered robot as the reference plant, plus a first-order
lag of the drive motors, written the way a different team would: compass
angles in degrees (heading and track measured clockwise from north = world
+y), steering in degrees positive to the right, speed in km/h, one total drive
torque instead of four wheel torques.  None of its variables carries a
contract name: it runs only through its mapping file, ``cs3_rover.map.toml``.

Variables (FMU names and units):

* inputs ``drive_torque`` (N.m, all four wheels together), ``brake_torque``
  (N.m per wheel), ``steer_cmd`` (deg, clockwise);
* outputs ``east``, ``north`` (m), ``heading`` (deg, compass), ``speed``
  (km/h), ``track`` (deg, compass), ``steer`` (deg, clockwise);
* start values ``east0``, ``north0`` (m), ``steer0`` (deg); ``heading_fixed``
  (deg) is the constant compass heading of the body; ``motor_lag`` (s).

Built by ``gaavoid_cosim.reports.plants.build_foreign_fmu("cs3_rover", out_dir)``.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability
from pythonfmu3.unit import Unit

DEG = math.pi / 180.0


class Cs3Rover(Fmi3Slave):
    """Four-wheel-steered rover with motor lag, FMI 3.0 Co-Simulation, compass conventions."""

    author = "gaavoid-cosim"
    description = "Four-wheel-steered rover: compass degrees, km/h, total torque, motor lag"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_units(
            [
                Unit("m", m=1),
                Unit("s", s=1),
                Unit("kg", kg=1),
                Unit("deg", rad=1, factor=DEG),
                Unit("deg/s", rad=1, s=-1, factor=DEG),
                Unit("km/h", m=1, s=-1, factor=1 / 3.6),
                Unit("m/s", m=1, s=-1),
                Unit("N.m", kg=1, m=2, s=-2),
                Unit("N.s/m", kg=1, s=-1),
                Unit("kg.m2", kg=1, m=2),
                Unit("m/s2", m=1, s=-2),
            ]
        )
        self.time = 0.0
        self.register_variable(
            Float64(
                "time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous
            )
        )
        tunable = {
            "mass": (38.0, "kg", "mass of the rover"),
            "wheel_radius": (0.1, "m", "wheel radius"),
            "wheel_inertia": (0.005, "kg.m2", "inertia of one wheel"),
            "rolling_coeff": (0.015, "", "rolling-resistance coefficient"),
            "gravity": (9.81, "m/s2", "gravitational acceleration"),
            "drag": (4.0, "N.s/m", "viscous drive-line loss"),
            "steer_rate": (90.0, "deg/s", "steering rate limit"),
            "steer_tau": (0.02, "s", "steering servo time constant near the command"),
            "speed_eps": (0.05, "m/s", "speed scale of the smoothed sign"),
            "motor_lag": (0.05, "s", "time constant of the drive motors"),
            "heading_fixed": (0.0, "deg", "compass heading of the body (constant)"),
        }
        for name, (value, unit, text) in tunable.items():
            setattr(self, name, value)
            self.register_variable(
                Float64(
                    name,
                    causality=Fmi3Causality.parameter,
                    variability=Fmi3Variability.tunable,
                    description=text,
                    **({"unit": unit} if unit else {}),
                )
            )
        fixed = {
            "east0": (5.0, "m", "start east position"),
            "north0": (1.0, "m", "start north position"),
            "steer0": (0.0, "deg", "start steering angle, clockwise"),
        }
        for name, (value, unit, text) in fixed.items():
            setattr(self, name, value)
            self.register_variable(
                Float64(
                    name,
                    causality=Fmi3Causality.parameter,
                    variability=Fmi3Variability.fixed,
                    description=text,
                    unit=unit,
                )
            )
        for name, unit in (("drive_torque", "N.m"), ("brake_torque", "N.m"), ("steer_cmd", "deg")):
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, unit=unit))
        self.torque_actual = 0.0
        self.speed_ms = 0.0
        self._start()
        for name, unit in (
            ("east", "m"),
            ("north", "m"),
            ("heading", "deg"),
            ("speed", "km/h"),
            ("track", "deg"),
            ("steer", "deg"),
        ):
            self.register_variable(Float64(name, causality=Fmi3Causality.output, unit=unit))
        # internal states, registered so that FMU state save/restore covers them
        self.register_variable(Float64("torque_actual", causality=Fmi3Causality.local, unit="N.m"))
        self.register_variable(Float64("speed_ms", causality=Fmi3Causality.local, unit="m/s"))

    def _start(self):
        self.east, self.north, self.steer = self.east0, self.north0, self.steer0
        self.speed_ms = 0.0
        self.torque_actual = 0.0
        self._outputs()

    def _outputs(self):
        self.heading = self.heading_fixed
        self.track = self.heading_fixed + self.steer
        self.speed = self.speed_ms * 3.6

    def exit_initialization_mode(self):
        self._start()

    def _rhs(self, state):
        _, _, v, steer, torque = state
        m_eff = self.mass + 4 * self.wheel_inertia / self.wheel_radius**2
        sign_v = math.tanh(v / self.speed_eps)
        brake = 4 * max(self.brake_torque, 0.0) / self.wheel_radius * sign_v
        rolling = self.rolling_coeff * self.mass * self.gravity * sign_v
        dv = (torque / self.wheel_radius - brake - rolling - self.drag * v) / m_eff
        rate = self.steer_rate
        dsteer = rate * math.tanh((self.steer_cmd - steer) / (rate * self.steer_tau))
        dtorque = (self.drive_torque - torque) / self.motor_lag
        # compass track (clockwise from north) -> east/north velocity
        track = (self.heading_fixed + steer) * DEG
        return (v * math.sin(track), v * math.cos(track), dv, dsteer, dtorque)

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        s = [self.east, self.north, self.speed_ms, self.steer, self.torque_actual]
        for _ in range(n):
            k1 = self._rhs(s)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)])
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)])
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)])
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.east, self.north, self.speed_ms, self.steer, self.torque_actual = s
        self.time = current_time + step_size
        self._outputs()
        return True
