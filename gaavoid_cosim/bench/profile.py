"""The plant-input profile that the stepping and isolation benchmarks step, frame by frame."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["H", "input_profile"]

#: The communication step of the benchmarks, s (30 Hz).
H = 1.0 / 30.0


def input_profile(frames: int) -> np.ndarray:
    """A torque/brake/steering profile, shape (frames, 6), in contract input order.

    Drive for the first half with a slowly varying torque and a steering sweep,
    then brake: every input changes every frame, as under closed-loop control.
    Torques in N.m, steering in rad, one row per frame of :data:`H` seconds.
    """
    t = np.arange(frames) * H
    half = frames // 2
    tau = np.where(np.arange(frames) < half, 0.6 + 0.3 * np.sin(2.0 * t), 0.0)
    brake = np.where(np.arange(frames) < half, 0.0, 2.0)
    delta = math.pi / 2 + 0.6 * np.sin(0.8 * t)
    return np.column_stack([tau, tau, tau, tau, brake, delta])
