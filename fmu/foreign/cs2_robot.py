"""An FMI 2.0 Co-Simulation plant written in Python and exported with pythonfmu.

The paper's robot (all four wheels steer to one angle, the body does not yaw)
with the reference plant's equations (``fmu/CONTRACT.md``), integrated by the
FMU itself: classic Runge-Kutta with ``substeps`` steps per ``doStep``.  Its
variables carry the contract names; pythonfmu 0.7 writes no units, which the
contract accepts.  It can save and restore its state (``canGetAndSetFMUstate``),
so the plant adapter takes the speed sensitivity by finite differences.

Built by ``gaavoid_cosim.reports.plants.build_foreign_fmu("cs2_robot", out_dir)``
(the tests and ``gaavoid report plants`` do it; no binary is committed).
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

_PARAMETERS = {
    # name: (default, description) -- SI units as in fmu/CONTRACT.md
    "m": (38.0, "mass of the robot, kg"),
    "r_w": (0.1, "wheel radius, m"),
    "J_w": (0.005, "rotational inertia of one wheel, kg.m2"),
    "c_rr": (0.015, "rolling-resistance coefficient"),
    "g": (9.81, "gravitational acceleration, m/s2"),
    "b_v": (4.0, "viscous drive-line loss, N.s/m"),
    "w_max": (math.pi / 2, "steering rate limit, rad/s"),
    "tau_steer": (0.02, "steering servo time constant near the command, s"),
    "v_eps": (0.05, "speed scale of the smoothed sign tanh(v/v_eps), m/s"),
    "psi0": (0.0, "body yaw (constant), rad"),
}
_START = {
    "x0": (5.0, "start value of x, m"),
    "y0": (1.0, "start value of y, m"),
    "v0": (0.0, "start value of v, m/s"),
    "delta0": (math.pi / 2, "start value of delta, rad"),
}
_INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
_OUTPUTS = ("x", "y", "psi", "v", "course", "delta")


class Cs2Robot(Fmi2Slave):
    """Four-wheel-steered robot, FMI 2.0 Co-Simulation."""

    author = "gaavoid-cosim"
    description = "Four-wheel-steered robot (reference equations), RK4 inside the FMU"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, (value, text) in _PARAMETERS.items():
            setattr(self, name, value)
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.tunable,
                    description=text,
                )
            )
        for name, (value, text) in _START.items():
            setattr(self, name, value)
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    description=text,
                )
            )
        self.substeps = 8
        self.register_variable(
            Integer(
                "substeps",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="Runge-Kutta steps per communication step",
            )
        )
        for name in _INPUTS:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        self._start_state()
        for name in _OUTPUTS:
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def _start_state(self):
        self.x, self.y, self.v, self.delta = self.x0, self.y0, self.v0, self.delta0
        self._outputs()

    def _outputs(self):
        self.psi = self.psi0
        self.course = self.psi0 + self.delta

    def exit_initialization_mode(self):
        self._start_state()

    def _rhs(self, v, delta, course):
        m_eff = self.m + 4 * self.J_w / self.r_w**2
        sign_v = math.tanh(v / self.v_eps)
        drive = (self.tau_fl + self.tau_fr + self.tau_rl + self.tau_rr) / self.r_w
        brake = 4 * max(self.tau_brake, 0.0) / self.r_w * sign_v
        rolling = self.c_rr * self.m * self.g * sign_v
        dv = (drive - brake - rolling - self.b_v * v) / m_eff
        dd = self.w_max * math.tanh((self.delta_cmd - delta) / (self.w_max * self.tau_steer))
        return v * math.cos(course), v * math.sin(course), dv, dd

    def do_step(self, current_time, step_size):
        n = max(int(self.substeps), 1)
        dt = step_size / n
        s = [self.x, self.y, self.v, self.delta]
        for _ in range(n):
            k1 = self._rhs(s[2], s[3], self.psi0 + s[3])
            s2 = [a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)]
            k2 = self._rhs(s2[2], s2[3], self.psi0 + s2[3])
            s3 = [a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)]
            k3 = self._rhs(s3[2], s3[3], self.psi0 + s3[3])
            s4 = [a + dt * b for a, b in zip(s, k3, strict=True)]
            k4 = self._rhs(s4[2], s4[3], self.psi0 + s4[3])
            s = [
                a + dt / 6 * (b + 2 * c + 2 * d + e)
                for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
            ]
        self.x, self.y, self.v, self.delta = s
        self._outputs()
        return True
