"""A heavy all-wheel-steer robot from "another tool": 300 kg, 5 N.m motors, a slow steering servo.

The same layout as the reference plant (four wheels steered to one angle, the
body does not yaw), but eight times heavier and with the limits of real
hardware, written with pythonfmu3 (FMI 3.0 Co-Simulation):

* each wheel's motor delivers at most ``motor_max`` = 5 N.m: a larger torque
  command saturates there;
* the steering servo is a first-order lag (``steer_lag`` = 0.2 s) whose rate
  is limited to ``steer_rate`` = 60 deg/s:
  ``d(steer)/dt = clip((steer_cmd - steer) / steer_lag, -steer_rate, steer_rate)``;
* the steering command is held within +-``steer_limit`` when that parameter is
  above 0 (default 0: no limit, the wheels turn all the way round);
* rolling resistance (``rolling_coeff`` m g) and a viscous drive-line loss
  (``drag`` v), with the smoothed sign ``tanh(v / speed_eps)`` of the
  reference plant.

None of its variables carries a contract name; it runs through its mapping,
``heavy_awd.map.toml``.

Variables (FMU names, SI units):

* inputs ``tq_fl``, ``tq_fr``, ``tq_rl``, ``tq_rr`` (N.m per wheel, motor
  command), ``brake_tq`` (N.m per wheel), ``steer_cmd`` (rad, left positive);
* outputs ``pos_x``, ``pos_y`` (m), ``yaw`` (rad, constant), ``speed`` (m/s),
  ``track`` (rad, direction of the velocity), ``steer`` (rad);
* start values ``x_init``, ``y_init`` (m), ``steer_init`` (rad); ``body_yaw``
  (rad) is the constant heading of the body.

Built by ``gaavoid_cosim.reports.plants.build_foreign_fmu("heavy_awd", out_dir)``.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability
from pythonfmu3.unit import Unit

_TUNABLE = {
    # name: (default, unit, description)
    "mass": (300.0, "kg", "mass of the robot"),
    "wheel_radius": (0.1, "m", "wheel radius"),
    "wheel_inertia": (0.02, "kg.m2", "inertia of one wheel about its axle"),
    "rolling_coeff": (0.015, "", "rolling-resistance coefficient"),
    "gravity": (9.81, "m/s2", "gravitational acceleration"),
    "drag": (12.0, "N.s/m", "viscous drive-line loss"),
    "motor_max": (5.0, "N.m", "largest torque of one wheel's motor"),
    "steer_rate": (math.radians(60.0), "rad/s", "steering rate limit"),
    "steer_lag": (0.2, "s", "time constant of the steering servo's first-order lag"),
    "steer_limit": (0.0, "rad", "steering angle limit (0: none)"),
    "speed_eps": (0.05, "m/s", "speed scale of the smoothed sign"),
    "body_yaw": (0.0, "rad", "heading of the body (constant)"),
}

_FIXED = {
    "x_init": (5.0, "m", "start x position"),
    "y_init": (1.0, "m", "start y position"),
    "steer_init": (0.0, "rad", "start steering angle"),
}

_WHEELS = ("tq_fl", "tq_fr", "tq_rl", "tq_rr")


class HeavyAwd(Fmi3Slave):
    """300 kg four-wheel-steered robot, saturating motors, lagged servo; FMI 3.0 CS."""

    author = "gaavoid-cosim"
    description = (
        "Heavy all-wheel-steer robot: 300 kg, 5 N.m motors per wheel, steering servo "
        "with a 0.2 s first-order lag and a 60 deg/s rate limit"
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_units(
            [
                Unit("m", m=1),
                Unit("s", s=1),
                Unit("kg", kg=1),
                Unit("rad", rad=1),
                Unit("rad/s", rad=1, s=-1),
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
        for table, variability in (
            (_TUNABLE, Fmi3Variability.tunable),
            (_FIXED, Fmi3Variability.fixed),
        ):
            for name, (value, unit, text) in table.items():
                setattr(self, name, value)
                self.register_variable(
                    Float64(
                        name,
                        causality=Fmi3Causality.parameter,
                        variability=variability,
                        description=text,
                        **({"unit": unit} if unit else {}),
                    )
                )
        for name in (*_WHEELS, "brake_tq"):
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, unit="N.m"))
        self.steer_cmd = 0.0
        self.register_variable(Float64("steer_cmd", causality=Fmi3Causality.input, unit="rad"))
        self.speed_state = 0.0
        self._start()
        for name, unit in (
            ("pos_x", "m"),
            ("pos_y", "m"),
            ("yaw", "rad"),
            ("speed", "m/s"),
            ("track", "rad"),
            ("steer", "rad"),
        ):
            self.register_variable(Float64(name, causality=Fmi3Causality.output, unit=unit))
        # internal state, registered so that FMU state save/restore covers it
        self.register_variable(Float64("speed_state", causality=Fmi3Causality.local, unit="m/s"))

    def _start(self):
        self.pos_x, self.pos_y, self.steer = self.x_init, self.y_init, self.steer_init
        self.speed_state = 0.0
        self._outputs()

    def _outputs(self):
        self.yaw = self.body_yaw
        self.track = self.body_yaw + self.steer
        self.speed = self.speed_state

    def exit_initialization_mode(self):
        self._start()

    def _drive(self):
        limit = self.motor_max
        return sum(min(max(getattr(self, n), -limit), limit) for n in _WHEELS)

    def _command(self):
        if self.steer_limit > 0.0:
            return min(max(self.steer_cmd, -self.steer_limit), self.steer_limit)
        return self.steer_cmd

    def _rhs(self, state, drive, command):
        _, _, v, steer = state
        r = self.wheel_radius
        m_eff = self.mass + 4 * self.wheel_inertia / r**2
        sign_v = math.tanh(v / self.speed_eps)
        brake = 4 * max(self.brake_tq, 0.0) / r * sign_v
        rolling = self.rolling_coeff * self.mass * self.gravity * sign_v
        dv = (drive / r - brake - rolling - self.drag * v) / m_eff
        rate = self.steer_rate
        dsteer = min(max((command - steer) / self.steer_lag, -rate), rate)
        track = self.body_yaw + steer
        return (v * math.cos(track), v * math.sin(track), dv, dsteer)

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        drive, command = self._drive(), self._command()
        s = [self.pos_x, self.pos_y, self.speed_state, self.steer]
        for _ in range(n):
            k1 = self._rhs(s, drive, command)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)], drive, command)
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)], drive, command)
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)], drive, command)
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.pos_x, self.pos_y, self.speed_state, self.steer = s
        self.time = current_time + step_size
        self._outputs()
        return True
