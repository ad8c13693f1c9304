"""The loop models' per-frame arithmetic agrees with the controllers' compiled one source.

:mod:`gaavoid_cosim.analysis.loops` writes the speed PID, the MIT rule, the
steering brake rule and the actuation rule out again as numpy (its
``_Frame.control``, the update of the ``control.nlsys`` speed loop).  The
controllers, the stack and the rollout planner all run
:mod:`gaavoid_cosim.controllers.kernels`.  Here both meet random states and
must agree to 1e-12.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gaavoid_cosim.analysis.loops import _Frame
from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.speed import SpeedConfig, pack_speed_config
from gaavoid_cosim.controllers.steering import SteeringConfig, pack_steering_config

# _Frame's state: v, I, d, e_prev, kp, ki, kd, r_prev, started, phi (3), sat_prev, drive, brake
V, INT, D, E, KP, R, STARTED, PHI, SAT, DRIVE, BRAKE = 0, 1, 2, 3, 4, 7, 8, 9, 12, 13, 14


def _random_state(rng: np.random.Generator, cfg: SpeedConfig) -> np.ndarray:
    x = np.empty(15)
    x[V] = rng.uniform(0.0, 3.5) if rng.random() < 0.9 else 0.0
    x[INT] = rng.uniform(-3.0, 3.0)
    x[D] = rng.uniform(-5.0, 5.0)
    x[E] = rng.uniform(-3.5, 3.5)
    x[KP : KP + 3] = [rng.uniform(*b) for b in (cfg.kp_bounds, cfg.ki_bounds, cfg.kd_bounds)]
    x[R] = rng.uniform(0.0, 3.5)
    x[STARTED] = float(rng.random() < 0.9)
    x[PHI : PHI + 3] = rng.uniform(-3.0, 3.0, 3)
    x[SAT] = float(rng.random() < 0.3)
    x[DRIVE] = rng.uniform(0.0, 5.0)
    x[BRAKE] = rng.uniform(0.0, 10.0) if x[DRIVE] == 0.0 else 0.0
    return x


@pytest.mark.parametrize("adaptive", [False, True])
@pytest.mark.parametrize("anti_windup", ["conditional", "none"])
def test_loop_model_frame_is_the_compiled_frame(adaptive, anti_windup):
    cfg = dataclasses.replace(SpeedConfig(), adaptive=adaptive, anti_windup=anti_windup)
    steering = SteeringConfig()
    frame = _Frame(cfg, steering, None)
    sp, stp = pack_speed_config(cfg), pack_steering_config(steering)
    rng = np.random.default_rng(2024 + adaptive + 2 * (anti_windup == "none"))
    worst = 0.0
    for _ in range(400):
        x = _random_state(rng, cfg)
        r = rng.uniform(0.0, 3.5) if rng.random() < 0.9 else 0.0
        flag = float(rng.random() < 0.4)
        ref, drive_ref, brake_ref = frame.control(x, r, flag)

        # the compiled frame, from the same state
        ps = np.empty(K.PS_COUNT)
        ps[K.PS_I], ps[K.PS_D], ps[K.PS_E] = x[INT], x[D], x[E]
        ps[K.PS_KP : K.PS_KP + 3] = x[KP : KP + 3]
        ps[K.PS_R] = x[R] if x[STARTED] > 0.5 else math.nan
        ps[K.PS_PHI : K.PS_PHI + 3] = x[PHI : PHI + 3]
        ps[K.PS_SAT] = x[SAT]
        ps[K.PS_DI] = 0.0
        v = x[V]
        sens = frame.sensitivity(v, x[DRIVE], x[BRAKE])
        u, _, _ = K.speed_step(sp, ps, r, v, sens)
        # a reference across the course fires the brake rule (flag 1), one along it does not
        course = rng.uniform(-math.pi, math.pi)
        turn = 0.5 * math.pi if flag else 0.0
        vrx, vry = math.cos(course + turn), math.sin(course + turn)
        nan = math.nan
        _, braking, steer_brake, _, _, cut = K.steer_step(
            stp, vrx, vry, 1.0, course, math.cos(course), math.sin(course), 0.0, v, 0.0, nan, nan
        )
        assert braking == bool(flag) and cut == braking  # default creep speed 0: always cut
        drive, brake, u_applied = K.actuate(u, cut, steer_brake)
        K.speed_override(ps, u, u_applied)

        mine = {
            "integral": (ps[K.PS_I], ref[1]),
            "derivative": (ps[K.PS_D], ref[2]),
            "error": (ps[K.PS_E], ref[3]),
            "kp": (ps[K.PS_KP], ref[4]),
            "ki": (ps[K.PS_KI], ref[5]),
            "kd": (ps[K.PS_KD], ref[6]),
            "set point": (ps[K.PS_R], ref[7]),
            "phi e": (ps[K.PS_PHI], ref[9]),
            "phi I": (ps[K.PS_PHI + 1], ref[10]),
            "phi d": (ps[K.PS_PHI + 2], ref[11]),
            "saturated": (ps[K.PS_SAT], ref[12]),
            "drive": (drive, drive_ref),
            "brake": (brake, brake_ref),
        }
        for name, (a, b) in mine.items():
            assert abs(a - b) <= 1e-12 * max(1.0, abs(b)), f"{name}: {a!r} vs {b!r} from {x}"
            worst = max(worst, abs(a - b))
    assert worst <= 1e-12
