r"""Speed controller: a discrete PID on the speed error, with optional self-tuning.

The controller tracks the magnitude of the smoothed reference velocity (paper
§2.2.1): its input is the speed error ``e = |v_ref| - v`` (m/s) and its output
is the total drive torque ``u`` (N.m) of the four wheels, split equally.  A
negative ``u`` brakes; the controller never drives backwards.

Discrete form (sample time ``h``, one call per frame)
-----------------------------------------------------
.. math::

    I_k &= I_{k-1} + h\,e_k                       &\text{(backward rectangle, m)}\\
    d_k &= \frac{T_f\,d_{k-1} + e_k - e_{k-1}}{T_f + h}
                                                   &\text{(filtered derivative, m/s}^2)\\
    u_k &= K_p e_k + K_i I_k + K_d d_k             &\text{(N.m)}

The derivative is the backward-Euler discretisation of ``s / (T_f s + 1)``.
Backward Euler maps the filter pole to ``T_f / (T_f + h)`` in (0, 1): never
oscillating, for every ``T_f >= 0``, whereas Tustin puts it near ``z = -1``
when ``T_f`` is small and rings at the Nyquist frequency.  The filter is
needed: the Table-4 derivative gain ``K_d = 8`` N.m.s/m exceeds ``r m_eff``
(about 4 kg.m for the reference plant), so the unfiltered difference
(``T_f = 0``) has a high-frequency loop gain ``b K_d / h`` near 2 and the
30 Hz loop is unstable (largest closed-loop pole ~2.1).  With the default
``T_f = 0.1`` s (three frames) the Table-4 loop has poles
{0.9987, 0.952, 0.130}, and it stays stable over the whole default gain box
(checked by ``tests/controllers/test_speed.py``).  The state starts at rest
(``I = d = e_{-1} = 0``), so :func:`pid_discrete_coefficients` reproduces
:meth:`SpeedController.step` exactly when the limits are off.

Limits and anti-windup
----------------------
``u`` is clipped to ``[-n brake_max, n drive_max]`` (``n = 4`` wheels).  Anti-
windup is conditional integration: the integrator does not take this frame's
``h e`` when the unclipped output is beyond a limit and the error pushes it
further.  When the torque actually applied differs from the command (the
steering brake suppressed the drive, see :mod:`.actuation`), the caller
reports it with :meth:`SpeedController.report_applied`; the integration of
that frame is then undone if it pushed against the override, and the frame
counts as saturated for the adaptation.

Self-tuning (MIT rule, ``docs/decisions.md``)
---------------------------------------------
At frame ``t`` the controller judges the previous frame's output by the error
one frame later, ``e^a_t = |v_ref,t-1| - v_t``, with the loss
``J = 0.5 (e^a_t / e_s)^2`` and

.. math::

    \frac{\partial J}{\partial K_n} = \frac{e^a_t}{e_s^2}\,(-s_t)\,
        \frac{\partial u_{t-1}}{\partial K_n},\qquad
    \frac{\partial u_{t-1}}{\partial (K_p, K_i, K_d)} = (e_{t-1}, I_{t-1}, d_{t-1}),

where ``s_t = dv_t / du_{t-1}`` (m/s per N.m) is the plant's one-frame
sensitivity, passed in by the caller every frame (from the plant model or the
FMU's directional derivatives).  Then ``K_n <- clip(K_n - eta_n dJ/dK_n,
bounds_n)``.  No step is taken after a saturated (or overridden) frame, where
``du/dK`` is not the true sensitivity.  The paper's Eq. 10 ratio
``(|v_ref,t-1| - v_t) / e_{t-1}`` is exposed as :attr:`SpeedController.paper_ratio`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.adaptation import (
    ADAPTATION_LAWS,
    ProjectedGradientConfig,
    projected_gradient_step,
)

__all__ = [
    "N_WHEELS",
    "ANTI_WINDUP_MODES",
    "SpeedConfig",
    "SpeedCommand",
    "SpeedController",
    "initial_speed_state",
    "pack_speed_config",
    "pid_discrete_coefficients",
    "reference_speed",
]

#: Number of driven wheels; the total torque is split equally over them.
N_WHEELS = K.N_WHEELS

#: Accepted values of :attr:`SpeedConfig.anti_windup`.
ANTI_WINDUP_MODES = ("conditional", "none")


def _check_bounds(name: str, bounds: tuple[float, float]) -> None:
    if len(bounds) != 2:
        raise ValueError(f"SpeedConfig.{name} must be (low, high), got {bounds!r}")
    lo, hi = bounds
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(
            f"SpeedConfig.{name} must satisfy 0 <= low <= high, finite; got {bounds!r}"
        )


@dataclass(frozen=True)
class SpeedConfig:
    """Configuration of the speed PID.

    Parameters
    ----------
    kp : float
        Proportional gain, N.m per m/s (Table 4: 20).
    ki : float
        Integral gain, N.m per m (integral of the error in m/s over s; Table 4: 0.8).
    kd : float
        Derivative gain, N.m.s per m/s (Table 4: 8).
    sample_time : float
        Frame period ``h``, s (paper: 1/30).
    derivative_time_constant : float
        ``T_f`` of the first-order derivative filter, s; 0 gives the plain
        backward difference (unstable with the Table-4 gains at 30 Hz).
    drive_torque_max : float
        Drive torque limit per wheel, N.m (``inf`` allowed: no limit).
    brake_torque_max : float
        Brake torque limit per wheel, N.m (``inf`` allowed: no limit).
    anti_windup : str
        ``"conditional"`` (conditional integration) or ``"none"``.
    adaptive : bool
        Enable the MIT-rule gain adaptation.
    learning_rates : tuple of float
        ``(eta_p, eta_i, eta_d)``, in gain units squared per unit of ``J``
        (e.g. (N.m.s/m)^2 for ``eta_p``), each ``>= 0``.
    kp_bounds, ki_bounds, kd_bounds : tuple of float
        ``(low, high)`` of each adapted gain, same units as the gain.  The
        defaults keep the discrete loop with the reference plant stable.  With
        ``adaptive=True`` the initial gains must lie inside.
    error_scale : float
        ``e_s``, m/s, normalises the adaptation loss.
    error_min : float
        m/s; the Eq. 10 ratio is NaN when ``|e_{t-1}| < error_min``.
    adaptation : {"mit", "projected"}
        Law used when ``adaptive``: the MIT rule above, or the projected
        normalised gradient of :mod:`gaavoid_cosim.controllers.adaptation`
        (its own rates and certified gain box; the bounds and rates above
        are then unused).
    projection : ProjectedGradientConfig, optional
        Settings of the projected law; None: its defaults.
    """

    kp: float = 20.0
    ki: float = 0.8
    kd: float = 8.0
    sample_time: float = 1.0 / 30.0
    derivative_time_constant: float = 0.1
    drive_torque_max: float = 5.0
    brake_torque_max: float = 10.0
    anti_windup: str = "conditional"
    adaptive: bool = False
    learning_rates: tuple[float, float, float] = (100.0, 10.0, 10.0)
    kp_bounds: tuple[float, float] = (2.0, 40.0)
    ki_bounds: tuple[float, float] = (0.0, 4.0)
    kd_bounds: tuple[float, float] = (0.0, 16.0)
    error_scale: float = 1.0
    error_min: float = 1e-3
    adaptation: str = "mit"
    projection: ProjectedGradientConfig | None = None

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "derivative_time_constant"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"SpeedConfig.{name} must be finite and >= 0, got {val!r}")
        for name in ("sample_time", "error_scale", "error_min"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"SpeedConfig.{name} must be finite and > 0, got {val!r}")
        for name in ("drive_torque_max", "brake_torque_max"):
            val = getattr(self, name)
            if math.isnan(val) or val <= 0.0:
                raise ValueError(f"SpeedConfig.{name} must be > 0 (inf allowed), got {val!r}")
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(
                f"SpeedConfig.anti_windup must be one of {ANTI_WINDUP_MODES}, "
                f"got {self.anti_windup!r}"
            )
        eta = tuple(self.learning_rates)
        if len(eta) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in eta):
            raise ValueError(
                f"SpeedConfig.learning_rates must be three finite values >= 0, "
                f"got {self.learning_rates!r}"
            )
        for name in ("kp_bounds", "ki_bounds", "kd_bounds"):
            _check_bounds(name, getattr(self, name))
        if self.adaptation not in ADAPTATION_LAWS:
            raise ValueError(
                f"SpeedConfig.adaptation must be one of {ADAPTATION_LAWS}, got {self.adaptation!r}"
            )
        if self.adaptive and self.adaptation == "projected":
            (self.projection or ProjectedGradientConfig()).resolve(
                self.sample_time, self.derivative_time_constant
            )
        if self.adaptive:
            for gain in ("kp", "ki", "kd"):
                lo, hi = getattr(self, f"{gain}_bounds")
                val = getattr(self, gain)
                if not lo <= val <= hi:
                    raise ValueError(
                        f"SpeedConfig.{gain}={val!r} lies outside {gain}_bounds=({lo}, {hi})"
                    )

    @property
    def u_max(self) -> float:
        """Largest total drive torque, N.m."""
        return N_WHEELS * self.drive_torque_max

    @property
    def u_min(self) -> float:
        """Most negative total torque (full braking), N.m."""
        return -N_WHEELS * self.brake_torque_max


@dataclass(frozen=True)
class SpeedCommand:
    """Output of the speed controller for one frame.

    Parameters
    ----------
    drive_torque_per_wheel : float
        Drive torque for each of the four wheels, N.m, ``>= 0``.
    brake_torque_per_wheel : float
        Brake torque for each wheel, N.m, ``>= 0``.
    u_total : float
        The limited total torque, N.m: ``4 * drive`` when positive,
        ``-4 * brake`` when negative.
    saturated : bool
        True when the unlimited PID output was beyond a torque limit.
    """

    drive_torque_per_wheel: float
    brake_torque_per_wheel: float
    u_total: float
    saturated: bool


def pid_discrete_coefficients(config: SpeedConfig) -> tuple[np.ndarray, np.ndarray]:
    """Exact linear discrete transfer function ``U(z)/E(z)`` of the PID (limits off).

    Parameters
    ----------
    config : SpeedConfig
        Gains ``kp, ki, kd``, ``sample_time`` and ``derivative_time_constant``.

    Returns
    -------
    num, den : numpy.ndarray, shape (3,)
        Coefficients in ascending powers of ``z^-1`` (``den[0] == 1``), for
        ``u`` in N.m and ``e`` in m/s at sample time ``config.sample_time``;
        ``scipy.signal.lfilter(num, den, e)`` equals the outputs of
        :meth:`SpeedController.step` started from rest with infinite torque
        limits and fixed gains.  For python-control, ``control.tf(num, den,
        dt)`` after multiplying both by ``z^2`` gives the same coefficients in
        descending powers of ``z``.
    """
    h = config.sample_time
    tf = config.derivative_time_constant
    beta = tf / (tf + h)
    kdp = config.kd / (tf + h)
    kih = config.ki * h
    kp = config.kp
    num = np.array([kp + kih + kdp, -kp * (1.0 + beta) - kih * beta - 2.0 * kdp, kp * beta + kdp])
    den = np.array([1.0, -(1.0 + beta), beta])
    return num, den


def pack_speed_config(config: SpeedConfig) -> np.ndarray:
    """The configuration as the compiled code reads it (layout ``kernels.SP_*``)."""
    out = np.empty(K.SP_COUNT)
    out[K.SP_H] = config.sample_time
    out[K.SP_TF] = config.derivative_time_constant
    out[K.SP_UMAX] = config.u_max
    out[K.SP_UMIN] = config.u_min
    out[K.SP_AW] = float(config.anti_windup == "conditional")
    out[K.SP_ADAPT] = float(config.adaptive and config.adaptation == "mit")
    out[K.SP_ETA : K.SP_ETA + 3] = config.learning_rates
    out[K.SP_LO : K.SP_LO + 3] = (config.kp_bounds[0], config.ki_bounds[0], config.kd_bounds[0])
    out[K.SP_HI : K.SP_HI + 3] = (config.kp_bounds[1], config.ki_bounds[1], config.kd_bounds[1])
    out[K.SP_ES] = config.error_scale
    return out


def initial_speed_state(config: SpeedConfig) -> np.ndarray:
    """The PID state at rest (layout ``kernels.PS_*``): initial gains, zero memory."""
    out = np.zeros(K.PS_COUNT)
    out[K.PS_KP : K.PS_KP + 3] = (config.kp, config.ki, config.kd)
    out[K.PS_R] = math.nan  # no set point yet
    out[K.PS_SAT] = 1.0  # no gradient before a first output exists
    return out


class SpeedController:
    """Discrete PID speed controller with optional MIT-rule self-tuning.

    The arithmetic of a step is :func:`~gaavoid_cosim.controllers.kernels.speed_step`
    and :func:`~gaavoid_cosim.controllers.kernels.speed_override`, the same
    compiled functions the rollout planner predicts with.

    Parameters
    ----------
    config : SpeedConfig
        Gains, limits and adaptation settings.
    """

    def __init__(self, config: SpeedConfig | None = None) -> None:
        self.config = config if config is not None else SpeedConfig()
        self._packed = pack_speed_config(self.config)
        c = self.config
        self._projection = c.projection or ProjectedGradientConfig()
        self._gain_set = (
            self._projection.resolve(c.sample_time, c.derivative_time_constant)
            if c.adaptive and c.adaptation == "projected"
            else None
        )
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Return to rest: initial gains, zero integral, derivative and history."""
        self._ps = initial_speed_state(self.config)
        if self._gain_set is not None:  # the projected law starts inside its box
            g = slice(K.PS_KP, K.PS_KP + 3)
            self._ps[g] = self._gain_set.project(self._ps[g])
        self._last_error = math.nan
        self._adapt_error = math.nan
        self._paper_ratio = math.nan
        self._last_command: SpeedCommand | None = None

    @property
    def packed_config(self) -> np.ndarray:
        """The configuration as the compiled code reads it (``kernels.SP_*``); a copy."""
        return self._packed.copy()

    @property
    def state_vector(self) -> np.ndarray:
        """The PID state the next :meth:`step` starts from (``kernels.PS_*``); a copy."""
        return self._ps.copy()

    @property
    def kp(self) -> float:
        """Current proportional gain, N.m per m/s."""
        return float(self._ps[K.PS_KP])

    @property
    def ki(self) -> float:
        """Current integral gain, N.m per m."""
        return float(self._ps[K.PS_KI])

    @property
    def kd(self) -> float:
        """Current derivative gain, N.m.s per m/s."""
        return float(self._ps[K.PS_KD])

    @property
    def gains(self) -> tuple[float, float, float]:
        """Current ``(kp, ki, kd)``."""
        return (self.kp, self.ki, self.kd)

    @property
    def integral(self) -> float:
        """Integral of the speed error, m."""
        return float(self._ps[K.PS_I])

    @property
    def loop_state(self) -> dict[str, object]:
        """Everything the next :meth:`step` starts from, for predicting it.

        Keys: ``integral`` (m), ``deriv`` (filtered derivative, m/s^2),
        ``e_prev`` (m/s), ``r_prev`` (previous set point, m/s, NaN before the
        first step), ``sat_prev`` (no adaptation from the previous frame),
        ``phi_prev`` (the (e, I, d) regressor of the previous output).
        """
        ps = self._ps
        return {
            "integral": float(ps[K.PS_I]),
            "deriv": float(ps[K.PS_D]),
            "e_prev": float(ps[K.PS_E]),
            "r_prev": float(ps[K.PS_R]),
            "sat_prev": bool(ps[K.PS_SAT] != 0.0),
            "phi_prev": tuple(float(x) for x in ps[K.PS_PHI : K.PS_PHI + 3]),
        }

    @property
    def last_error(self) -> float:
        """Speed error ``|v_ref| - v`` of the last step (the PID input), m/s."""
        return self._last_error

    @property
    def adaptation_error(self) -> float:
        """``|v_ref,t-1| - v_t`` of the last step (the MIT-rule error), m/s; NaN at first."""
        return self._adapt_error

    @property
    def paper_ratio(self) -> float:
        """Eq. 10 ratio ``(|v_ref,t-1| - v_t) / e_{t-1}`` of the last step (dimensionless).

        NaN at the first step or when ``|e_{t-1}| < error_min``.
        """
        return self._paper_ratio

    @property
    def last_command(self) -> SpeedCommand | None:
        """The command returned by the last :meth:`step`, or None."""
        return self._last_command

    # ------------------------------------------------------------------- step
    def step(
        self,
        t: float,
        v_ref: np.ndarray | float,
        v: float,
        sensitivity: float | None = None,
    ) -> SpeedCommand:
        """Compute the torque command of one frame.

        Parameters
        ----------
        t : float
            Time of the frame, s (not used; the master owns time).
        v_ref : array_like, shape (2,), or float
            Smoothed reference velocity, m/s; its magnitude is the set point.
        v : float
            Measured speed along the direction of travel, m/s.
        sensitivity : float, optional
            ``dv_t / du_{t-1}``, m/s per N.m, the plant's one-frame response to
            the previous total torque.  Required when ``config.adaptive``.

        Returns
        -------
        SpeedCommand
        """
        c = self.config
        r = reference_speed(v_ref)
        v = float(v)
        if not (math.isfinite(r) and math.isfinite(v)):
            raise ValueError(f"SpeedController.step: non-finite v_ref={v_ref!r} or v={v!r}")
        if c.adaptive:
            if sensitivity is None or not math.isfinite(float(sensitivity)):
                raise ValueError(
                    "SpeedController.step: adaptive mode needs a finite sensitivity "
                    f"(m/s per N.m), got {sensitivity!r}"
                )
            sens = float(sensitivity)
        else:
            sens = 0.0
        e_prev = float(self._ps[K.PS_E])
        started = not math.isnan(self._ps[K.PS_R])
        if self._gain_set is not None and started and self._ps[K.PS_SAT] == 0.0:
            g = slice(K.PS_KP, K.PS_KP + 3)
            phi = self._ps[K.PS_PHI : K.PS_PHI + 3]
            ea = float(self._ps[K.PS_R]) - v
            self._ps[g] = projected_gradient_step(
                self._ps[g], ea, sens, phi, self._projection, self._gain_set
            )
        u, saturated, ea = K.speed_step(self._packed, self._ps, r, v, sens)
        self._adapt_error = ea
        self._paper_ratio = ea / e_prev if started and abs(e_prev) >= c.error_min else math.nan
        self._last_error = float(self._ps[K.PS_E])
        cmd = SpeedCommand(
            drive_torque_per_wheel=max(u, 0.0) / N_WHEELS,
            brake_torque_per_wheel=max(-u, 0.0) / N_WHEELS,
            u_total=u,
            saturated=bool(saturated),
        )
        self._last_command = cmd
        return cmd

    def report_applied(self, u_applied: float) -> bool:
        """Tell the controller the total torque actually applied this frame.

        Call after :meth:`step` when another rule (the steering brake) changed
        the actuation.  If ``u_applied`` differs from the command, the frame
        counts as saturated (no gain adaptation from it) and its integration
        is undone when it pushed against the override (integrating upward
        while less torque was applied, or downward while more was).

        Parameters
        ----------
        u_applied : float
            Applied total torque, N.m, in the controller's convention
            (``4 * (drive - brake)`` per wheel values).

        Returns
        -------
        bool
            True when the applied torque differed from the command.
        """
        cmd = self._last_command
        if cmd is None:
            raise RuntimeError("SpeedController.report_applied called before step")
        return bool(K.speed_override(self._ps, cmd.u_total, float(u_applied)))


def reference_speed(v_ref: np.ndarray | float) -> float:
    """The set point ``|v_ref|`` (m/s) of a reference velocity (2,) or of a speed."""
    if isinstance(v_ref, float | int):
        return abs(float(v_ref))
    a = np.asarray(v_ref, dtype=float).reshape(-1)
    if a.size == 1:
        return abs(float(a[0]))
    if a.size != 2:
        raise ValueError(f"v_ref must be a (2,) velocity or a speed, got {v_ref!r}")
    x, y = float(a[0]), float(a[1])
    return math.sqrt(x * x + y * y)
