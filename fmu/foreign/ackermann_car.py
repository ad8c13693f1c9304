"""A 120 kg rear-wheel-drive Ackermann car that reports its rear axle in km/h and degrees.

A kinematic car (front wheels steer with Ackermann geometry, the body yaws,
nothing slips; the steering angle is the equivalent bicycle angle), written
with pythonfmu3 (FMI 3.0 Co-Simulation) as a vehicle team would ship it:

* ``X``, ``Y`` (m) are the position of the **rear axle**; the start
  parameters ``X0``, ``Y0`` are rear-axle coordinates too, ``Psi0_deg`` the
  start heading (deg);
* ``Psi_deg`` is the heading in **degrees** (counter-clockwise);
  ``Speed_kmh`` the speed of the rear axle in **km/h**; no course output;
* only the rear wheels are driven: ``TqRL``, ``TqRR`` (N.m each);
* ``BrakeTq`` is the **total** brake torque of the four wheels (N.m): a
  per-wheel torque is a quarter of it;
* ``SteerCmd_deg`` is a steering-angle command (deg, positive to the left),
  followed by a first-order servo with a time constant ``ServoLag`` of
  0.15 s and held within +-``SteerMax_deg`` (30 deg); ``Steer_deg`` is the
  actual angle.

Equations (rear-axle form, ``delta`` in rad)::

    X' = v cos(psi)      Y' = v sin(psi)      psi' = v tan(delta) / WheelBase
    delta' = (clip(delta_cmd, -delta_max, delta_max) - delta) / ServoLag
    m_eff v' = (TqRL + TqRR) / r - BrakeTq / r sgn(v) - c_rr m g sgn(v) - Drag v

with ``m_eff = Mass + 4 WheelInertia / r**2`` and ``sgn(v) = tanh(v / 0.05)``.
No variable declares a unit; names and descriptions say them.
"""

import math

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability

DEG = math.pi / 180.0

_PARAMETERS = {
    # name: (default, description)
    "Mass": (120.0, "vehicle mass, kg"),
    "WheelRadius": (0.1, "wheel radius, m"),
    "WheelInertia": (0.01, "inertia of one wheel about its axle, kg.m2"),
    "RollCoeff": (0.005, "rolling-resistance coefficient"),
    "Drag": (6.0, "viscous drive-line loss, N.s/m"),
    "WheelBase": (0.55, "front to rear axle, m"),
    "SteerMax_deg": (30.0, "steering angle limit, deg"),
    "ServoLag": (0.15, "time constant of the steering servo, s"),
    "X0": (0.0, "start position of the rear axle, m"),
    "Y0": (0.0, "start position of the rear axle, m"),
    "Psi0_deg": (0.0, "start heading, deg, counter-clockwise"),
}


class AckermannCar(Fmi3Slave):
    """Rear-wheel-drive Ackermann car reporting its rear axle, FMI 3.0 Co-Simulation."""

    author = "gaavoid-cosim"
    description = (
        "120 kg rear-wheel-drive Ackermann car: X, Y of the rear axle (m), heading Psi_deg "
        "(deg), speed Speed_kmh (km/h), drive torques TqRL/TqRR, total brake BrakeTq, "
        "steering command SteerCmd_deg with a 0.15 s servo lag"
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
            "TqRL": "drive torque, rear left wheel, N.m",
            "TqRR": "drive torque, rear right wheel, N.m",
            "BrakeTq": "total brake torque over the four wheels, N.m (>= 0)",
            "SteerCmd_deg": "steering angle command, deg, positive to the left",
        }
        for name, text in inputs.items():
            setattr(self, name, 0.0)
            self.register_variable(Float64(name, causality=Fmi3Causality.input, description=text))
        self.speed = 0.0
        self._start()
        outputs = {
            "X": "position of the rear axle, m",
            "Y": "position of the rear axle, m",
            "Psi_deg": "heading, deg, counter-clockwise",
            "Speed_kmh": "speed of the rear axle, km/h",
            "Steer_deg": "actual steering angle, deg, positive to the left",
        }
        for name, text in outputs.items():
            self.register_variable(Float64(name, causality=Fmi3Causality.output, description=text))
        # internal state in SI units, registered so that FMU state save/restore covers it
        self.register_variable(
            Float64("speed", causality=Fmi3Causality.local, description="speed, m/s")
        )

    def _start(self):
        self.X, self.Y, self.Psi_deg = self.X0, self.Y0, self.Psi0_deg
        self.speed = self.Speed_kmh = self.Steer_deg = 0.0

    def exit_initialization_mode(self):
        self._start()

    def _rhs(self, state, target):
        _, _, psi, v, delta = state
        r = self.WheelRadius
        m_eff = self.Mass + 4 * self.WheelInertia / r**2
        sign_v = math.tanh(v / 0.05)
        brake = max(self.BrakeTq, 0.0) / r * sign_v
        rolling = self.RollCoeff * self.Mass * 9.81 * sign_v
        dv = ((self.TqRL + self.TqRR) / r - brake - rolling - self.Drag * v) / m_eff
        return (
            v * math.cos(psi),
            v * math.sin(psi),
            v * math.tan(delta) / self.WheelBase,
            dv,
            (target - delta) / self.ServoLag,
        )

    def do_step(self, current_time, step_size):
        n = 8
        dt = step_size / n
        limit = self.SteerMax_deg * DEG
        target = max(-limit, min(limit, self.SteerCmd_deg * DEG))
        s = [self.X, self.Y, self.Psi_deg * DEG, self.speed, self.Steer_deg * DEG]
        for _ in range(n):
            k1 = self._rhs(s, target)
            k2 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)], target)
            k3 = self._rhs([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)], target)
            k4 = self._rhs([a + dt * b for a, b in zip(s, k3, strict=True)], target)
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.X, self.Y = s[0], s[1]
        self.Psi_deg = s[2] / DEG
        self.speed = s[3]
        self.Speed_kmh = 3.6 * s[3]
        self.Steer_deg = s[4] / DEG
        self.time = current_time + step_size
        return True
