"""The per-frame part of a version 2 mapping: servo, expressions, frame, start pose.

A mapping file (:mod:`gaavoid_cosim.fmi.mapping`) renames and scales variable
by variable; the plant adapter (:mod:`gaavoid_cosim.fmi.plant`) applies that
itself.  What cannot be written per variable lives in a
:class:`MappingAdapter`, which the plant adapter calls at two points of every
frame and once at every reset:

``inputs(held, h)`` -- before the contract inputs are converted for the FMU
    * ``delta_cmd`` is clamped to the declared ``steer_max``;
    * with ``command = "rate"`` the co-simulation closes the steering servo:
      the FMU receives the rate ``clip((delta_cmd - delta) / T, +-steer_rate_max)``
      where ``delta`` is the steering angle the plant reported at the start of
      the frame and ``T`` the servo's time constant (default one frame: a
      plant that integrates the rate exactly lands on the command at the end
      of the frame unless the rate limit binds).  This servo is part of the
      co-simulation, not of the plant: it runs at the frame rate, outside the
      FMU, and its commands are what the FMU sees.
``outputs(plain, reads)`` -- after the FMU's outputs are read
    * outputs defined by an expression are computed from the raw FMU values;
    * the frame transform turns the FMU's world frame into the plane's
      (positions rotated and shifted, yaw and course rotated).
``begin()``, ``start_pose(...)``, ``started(...)`` -- at reset
    * the asked start pose is taken into the FMU's frame before it is routed
      to the FMU's start variables;
    * ``strategy = "transform"``: after initialisation the plant's own start
      pose is read and the frame is moved (rotation about the start and a
      shift) so that it is reported at the asked pose.  A plant that cannot be
      told where to start is then placed at any scenario's start.

Expressions give contract units in the FMU's frame; the frame transform comes
last.  Everything here is numpy and arithmetic: no FMI calls.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.mapping import Frame, PlantMapping

__all__ = ["MappingAdapter"]

_OUT = {name: i for i, name in enumerate(contract.OUTPUTS)}
_IN = {name: i for i, name in enumerate(contract.INPUTS)}
_X, _Y, _PSI, _COURSE, _DELTA = (_OUT[n] for n in ("x", "y", "psi", "course", "delta"))
_STEER = _IN["delta_cmd"]


class MappingAdapter:
    """What a version 2 mapping does each frame (see the module docstring).

    Parameters
    ----------
    mapping : PlantMapping
        The validated mapping.
    plain : sequence of str
        Contract output names of the plant adapter's per-variable output
        channels, in the order their values are handed to :meth:`outputs`.
    reads : sequence of str
        FMU variables read raw for the expressions, in the order their values
        are handed to :meth:`outputs`.
    """

    def __init__(self, mapping: PlantMapping, plain: Sequence[str], reads: Sequence[str]) -> None:
        self.mapping = mapping
        self._plain_index = np.array([_OUT[n] for n in plain], dtype=int)
        self._reads = tuple(reads)
        missing = set(contract.OUTPUTS) - set(plain) - set(mapping.derived)
        if missing:
            raise ValueError(f"MappingAdapter: no channel and no expression for {sorted(missing)}")
        self._derived = [(_OUT[name], expr) for name, expr in mapping.derived.items()]
        kin = mapping.kinematics
        self.steer_max = kin.steer_max if kin is not None else None
        self.rate_max = kin.steer_rate_max if kin is not None else None
        steering = mapping.steering
        self.rate = steering is not None and steering.command == "rate"
        self.time_constant = steering.time_constant if steering is not None else None
        self.static_frame = mapping.frame
        self.frame = mapping.frame
        self._delta = 0.0
        self.last_rate = math.nan

    # ------------------------------------------------------------------ start

    def start_pose(self, x0: float, y0: float, course0: float) -> tuple[float, float, float]:
        """The asked start pose in the FMU's frame (m, m, rad), for the start variables."""
        x, y = self.static_frame.to_fmu(x0, y0)
        return x, y, course0 - self.static_frame.rotation

    def begin(self) -> None:
        """Before a reset: forget a frame moved by an earlier :meth:`started`."""
        self.frame = self.static_frame
        self.last_rate = math.nan

    def started(self, x0: float, y0: float, course0: float, out: np.ndarray) -> bool:
        """After initialisation: move the frame if the strategy is ``"transform"``.

        Parameters
        ----------
        x0, y0, course0 : float
            The asked start pose, m and rad.
        out : numpy.ndarray
            The contract outputs just read (with the static frame applied).

        Returns
        -------
        bool
            True when the frame was moved (the caller reads the outputs again).
        """
        self._delta = float(out[_DELTA])
        if self.mapping.start_strategy != "transform":
            return False
        theta = course0 - float(out[_COURSE])
        c, s = math.cos(theta), math.sin(theta)
        px, py = float(out[_X]), float(out[_Y])
        moved = Frame(theta, (x0 - (c * px - s * py), y0 - (s * px + c * py)))
        self.frame = self.static_frame.then(moved)
        return True

    # ------------------------------------------------------------------ inputs

    def inputs(self, held: np.ndarray, h: float | None) -> np.ndarray:
        """Contract inputs (contract order) as the FMU's channels take them.

        Parameters
        ----------
        held : numpy.ndarray
            The contract inputs held over the coming step (N.m, rad).
        h : float or None
            The coming step, s (``None`` outside a step: the servo then uses
            its time constant, or 1/30 s).

        Returns
        -------
        numpy.ndarray
            A copy with ``delta_cmd`` clamped to ``steer_max`` and, for a rate
            input, replaced by the servo's rate (rad/s).
        """
        out = np.array(held, dtype=float)
        target = float(out[_STEER])
        if self.steer_max is not None:
            target = min(max(target, -self.steer_max), self.steer_max)
        if self.rate:
            assert self.rate_max is not None
            tc = self.time_constant
            if tc is None:
                tc = h if h is not None and h > 0 else 1.0 / 30.0
            rate = (target - self._delta) / tc
            rate = min(max(rate, -self.rate_max), self.rate_max)
            self.last_rate = rate
            out[_STEER] = rate
        else:
            out[_STEER] = target
        return out

    # ----------------------------------------------------------------- outputs

    def outputs(self, plain: np.ndarray, reads: np.ndarray) -> np.ndarray:
        """Contract outputs (contract order) from the channel values and the raw reads."""
        out = np.empty(len(contract.OUTPUTS))
        out[self._plain_index] = plain
        if self._derived:
            values = dict(zip(self._reads, (float(r) for r in reads), strict=True))
            for index, expr in self._derived:
                out[index] = expr(values)
        frame = self.frame
        if not frame.is_identity:
            out[_X], out[_Y] = frame.to_world(float(out[_X]), float(out[_Y]))
            out[_PSI] += frame.rotation
            out[_COURSE] += frame.rotation
        self._delta = float(out[_DELTA])
        return out

    def source_of(self, name: str) -> str:
        """How a contract output is made, for error messages (``""`` for a channel)."""
        expr = self.mapping.derived.get(name)
        return f"expr {expr.text!r}" if expr is not None else ""

    def describe(self) -> list[str]:
        """One line per thing the adapter does (for ``check-fmu``)."""
        lines = []
        if self.rate:
            tc = "one frame" if self.time_constant is None else f"{self.time_constant:g} s"
            lines.append(
                f"steering servo in the co-simulation: delta_cmd -> rate, time constant {tc}, "
                f"|rate| <= {self.rate_max:.4g} rad/s"
            )
        if self.steer_max is not None:
            lines.append(f"delta_cmd clamped to +-{self.steer_max:.4g} rad")
        for name, expr in self.mapping.derived.items():
            lines.append(f"{name} = {expr.text}")
        f = self.static_frame
        if not f.is_identity:
            dx, dy = f.offset
            lines.append(f"frame: rotate {f.rotation:.6g} rad, shift ({dx:.6g}, {dy:.6g}) m")
        if self.mapping.start_strategy == "transform":
            lines.append("start pose: the frame is moved onto the scenario's start at every reset")
        return lines
