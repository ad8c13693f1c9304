"""A co-simulated step of the speed loop: the co-simulation the loop analysis is checked by.

:func:`cosim_speed_step` runs the FMU twice through the master loop with the
speed PID alone (:class:`SpeedStepController`) and isolates the loop's step
response by superposition; :mod:`gaavoid_cosim.analysis.loops` compares it with
its linear models (its timing section says why the two agree to about 1e-5 with
no extra frame of delay).  Its names stay importable from
:mod:`gaavoid_cosim.analysis.loops`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gaavoid_cosim.controllers.speed import SpeedConfig, SpeedController
from gaavoid_cosim.core.contract import WHEEL_TORQUES
from gaavoid_cosim.core.protocols import FrameCommand
from gaavoid_cosim.experiments.config import resolve_scenario
from gaavoid_cosim.experiments.cosim import simulate
from plant_models.reference import ReferencePlantParams

if TYPE_CHECKING:
    from gaavoid_cosim.core.signals import RobotState
    from gaavoid_cosim.fmi.plant import Plant
    from gaavoid_cosim.world import World

__all__ = ["CosimStep", "SpeedStepController", "cosim_speed_step"]


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")


class SpeedStepController:
    """A frame controller that tracks a reference-speed schedule with the speed PID only.

    It holds the steering (``delta_cmd`` = the measured steering angle) and
    hands the speed controller's drive and brake torques to the plant, exactly
    as :class:`~gaavoid_cosim.controllers.stack.PaperController` does when the steering
    brake rule is idle.  The sensitivity passed by the master (the FMU's
    directional derivatives) is forwarded, so an adaptive configuration adapts
    as in the stack.

    Parameters
    ----------
    cfg : SpeedConfig
        Speed controller settings.
    reference : callable
        ``reference(t) -> v_ref`` in m/s for the frame at ``t`` (s).
    """

    def __init__(self, cfg: SpeedConfig, reference: Callable[[float], float]) -> None:
        self.cfg = cfg
        self.reference = reference
        self.controller = SpeedController(cfg)
        plant = ReferencePlantParams()
        self._fallback = cfg.sample_time / (plant.r_w * plant.m_eff)

    def reset(self, seed: int) -> None:
        """Start from rest (the seed is not used)."""
        self.controller.reset()

    def step(
        self, t: float, state: RobotState, world: World, sensitivity: float | None
    ) -> FrameCommand:
        """Torques for the frame at ``t`` (s)."""
        r = float(self.reference(t))
        s = sensitivity if sensitivity is not None else self._fallback
        cmd = self.controller.step(t, np.array([r, 0.0]), state.v, s)
        d, b = cmd.drive_torque_per_wheel, cmd.brake_torque_per_wheel
        kp, ki, kd = self.controller.gains
        inputs = {w: d for w in WHEEL_TORQUES} | {"tau_brake": b, "delta_cmd": float(state.delta)}
        record = {
            "v_ref": r,
            "speed_error": r - state.v,
            "tau_drive": d,
            "tau_brake": b,
            "kp": kp,
            "ki": ki,
            "kd": kd,
        }
        return FrameCommand(inputs, record)


@dataclass(frozen=True)
class CosimStep:
    """A reference step measured in the co-simulation, by superposition.

    Attributes
    ----------
    t : numpy.ndarray
        Time since the step, s (frames ``0, h, 2h, ...``).
    response : numpy.ndarray
        ``(v_step - v_base) / dv`` from the step frame on (dimensionless).
    v_base, v_step : numpy.ndarray
        The two runs' speeds from the step frame on, m/s.
    v0, dv, t_step : float
        Reference before the step (m/s), step (m/s), step time (s).
    """

    t: np.ndarray
    response: np.ndarray
    v_base: np.ndarray
    v_step: np.ndarray
    v0: float
    dv: float
    t_step: float


def cosim_speed_step(
    plant: Plant,
    cfg: SpeedConfig,
    *,
    v0: float = 1.0,
    dv: float = 0.05,
    t_step: float = 3.0,
    duration: float = 10.0,
    scenario: str = "paper",
) -> CosimStep:
    """Co-simulate a small reference step and isolate the loop's step response.

    Two runs of the master loop (:func:`~gaavoid_cosim.experiments.cosim.simulate`, the
    FMU through the plant adapter) with :class:`SpeedStepController`: the set
    point is ``v0`` throughout, or ``v0`` then ``v0 + dv`` from ``t_step`` on.
    Both start from rest and are identical up to ``t_step``; after it the
    robot is well above the speed where rolling resistance changes sign, where
    the plant is affine, so the difference of the two speeds divided by ``dv``
    is exactly the loop's step response from an equilibrium-free start (no
    need to start the PID's integrator at the operating point).

    Parameters
    ----------
    plant : Plant
        The plant adapter (reset by each run).
    cfg : SpeedConfig
        Speed controller; use infinite torque limits for a linear loop.
    v0, dv : float
        Set point and step, m/s.
    t_step : float
        Step time, s (rounded to a frame).
    duration : float
        Length of each run, s.
    scenario : str
        Scenario of the runs (only its start, heading and frame rate matter).

    Returns
    -------
    CosimStep
    """
    for name, value in (("v0", v0), ("t_step", t_step), ("duration", duration)):
        _positive(name, value)
    if not (math.isfinite(dv) and dv != 0):
        raise ValueError(f"cosim_speed_step: dv must be finite and non-zero, got {dv!r}")
    if duration <= t_step:
        raise ValueError(f"cosim_speed_step: duration {duration} must exceed t_step {t_step}")
    sc = resolve_scenario(scenario)
    h = sc.run.frame_period
    if not math.isclose(h, cfg.sample_time, rel_tol=1e-12):
        raise ValueError(
            f"cosim_speed_step: the scenario's frame period {h} s differs from "
            f"cfg.sample_time {cfg.sample_time} s"
        )
    k_step = int(round(t_step / h))

    def ref_base(t: float) -> float:
        return v0

    def ref_step(t: float) -> float:
        return v0 + dv if t >= (k_step - 0.5) * h else v0

    base = simulate(
        plant, SpeedStepController(cfg, ref_base), sc, 0, duration=duration, stop_at_goal=False
    )
    step = simulate(
        plant, SpeedStepController(cfg, ref_step), sc, 0, duration=duration, stop_at_goal=False
    )
    for res in (base, step):
        if res.error:
            raise RuntimeError(f"cosim_speed_step: the run failed: {res.error}")
    vb, vs = base.log["v"][k_step:], step.log["v"][k_step:]
    t = np.arange(vb.size) * h
    return CosimStep(t, (vs - vb) / dv, vb.copy(), vs.copy(), float(v0), float(dv), k_step * h)
