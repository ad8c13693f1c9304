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
(checked by ``tests/test_controllers_speed.py``).  The state starts at rest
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

__all__ = [
    "N_WHEELS",
    "ANTI_WINDUP_MODES",
    "SpeedConfig",
    "SpeedCommand",
    "SpeedController",
    "pid_discrete_coefficients",
]

#: Number of driven wheels; the total torque is split equally over them.
N_WHEELS = 4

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


class SpeedController:
    """Discrete PID speed controller with optional MIT-rule self-tuning.

    Parameters
    ----------
    config : SpeedConfig
        Gains, limits and adaptation settings.
    """

    def __init__(self, config: SpeedConfig | None = None) -> None:
        self.config = config if config is not None else SpeedConfig()
        bounds = (self.config.kp_bounds, self.config.ki_bounds, self.config.kd_bounds)
        self._lo = np.array([b[0] for b in bounds], dtype=float)
        self._hi = np.array([b[1] for b in bounds], dtype=float)
        self._eta = np.asarray(self.config.learning_rates, dtype=float)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Return to rest: initial gains, zero integral, derivative and history."""
        c = self.config
        self._gains = np.array([c.kp, c.ki, c.kd], dtype=float)
        self._integral = 0.0  # m
        self._deriv = 0.0  # m/s^2
        self._e_prev = 0.0  # m/s
        self._ref_prev = math.nan  # m/s
        self._phi_prev = np.zeros(3)  # (e, I, d) used in the previous output
        self._sat_prev = True  # no gradient before a first output exists
        self._last_di = 0.0
        self._last_error = math.nan
        self._adapt_error = math.nan
        self._paper_ratio = math.nan
        self._last_command: SpeedCommand | None = None

    @property
    def kp(self) -> float:
        """Current proportional gain, N.m per m/s."""
        return float(self._gains[0])

    @property
    def ki(self) -> float:
        """Current integral gain, N.m per m."""
        return float(self._gains[1])

    @property
    def kd(self) -> float:
        """Current derivative gain, N.m.s per m/s."""
        return float(self._gains[2])

    @property
    def gains(self) -> tuple[float, float, float]:
        """Current ``(kp, ki, kd)``."""
        return (self.kp, self.ki, self.kd)

    @property
    def integral(self) -> float:
        """Integral of the speed error, m."""
        return self._integral

    @property
    def loop_state(self) -> dict[str, object]:
        """Everything the next :meth:`step` starts from, for predicting it.

        Keys: ``integral`` (m), ``deriv`` (filtered derivative, m/s^2),
        ``e_prev`` (m/s), ``r_prev`` (previous set point, m/s, NaN before the
        first step), ``sat_prev`` (no adaptation from the previous frame),
        ``phi_prev`` (the (e, I, d) regressor of the previous output).
        """
        return {
            "integral": self._integral,
            "deriv": self._deriv,
            "e_prev": self._e_prev,
            "r_prev": self._ref_prev,
            "sat_prev": bool(self._sat_prev),
            "phi_prev": tuple(float(x) for x in self._phi_prev),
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
        r = float(np.linalg.norm(np.asarray(v_ref, dtype=float)))
        v = float(v)
        if not (math.isfinite(r) and math.isfinite(v)):
            raise ValueError(f"SpeedController.step: non-finite v_ref={v_ref!r} or v={v!r}")
        if c.adaptive:
            if sensitivity is None or not math.isfinite(float(sensitivity)):
                raise ValueError(
                    "SpeedController.step: adaptive mode needs a finite sensitivity "
                    f"(m/s per N.m), got {sensitivity!r}"
                )

        # --- judge the previous output (Eq. 10 ratio, MIT rule)
        if math.isnan(self._ref_prev):
            self._adapt_error = math.nan
            self._paper_ratio = math.nan
        else:
            ea = self._ref_prev - v
            self._adapt_error = ea
            self._paper_ratio = ea / self._e_prev if abs(self._e_prev) >= c.error_min else math.nan
            if c.adaptive and not self._sat_prev:
                grad = (ea / c.error_scale**2) * (-float(sensitivity)) * self._phi_prev
                self._gains = np.clip(self._gains - self._eta * grad, self._lo, self._hi)

        # --- PID
        kp, ki, kd = (float(g) for g in self._gains)
        e = r - v
        h = c.sample_time
        tf = c.derivative_time_constant
        d = (tf * self._deriv + (e - self._e_prev)) / (tf + h)
        i_new = self._integral + h * e
        u_raw = kp * e + ki * i_new + kd * d
        if c.anti_windup == "conditional" and (
            (u_raw > c.u_max and e > 0.0) or (u_raw < c.u_min and e < 0.0)
        ):
            i_new = self._integral
            u_raw = kp * e + ki * i_new + kd * d
        u = min(max(u_raw, c.u_min), c.u_max)
        saturated = bool(u != u_raw)

        self._last_di = i_new - self._integral
        self._integral = i_new
        self._deriv = d
        self._phi_prev = np.array([e, i_new, d])
        self._e_prev = e
        self._ref_prev = r
        self._sat_prev = saturated
        self._last_error = e

        cmd = SpeedCommand(
            drive_torque_per_wheel=max(u, 0.0) / N_WHEELS,
            brake_torque_per_wheel=max(-u, 0.0) / N_WHEELS,
            u_total=u,
            saturated=saturated,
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
        gap = cmd.u_total - float(u_applied)
        if abs(gap) <= 1e-9 * max(1.0, abs(cmd.u_total)):
            return False
        self._sat_prev = True
        if self._last_di != 0.0 and math.copysign(1.0, self._last_di) == math.copysign(1.0, gap):
            self._integral -= self._last_di
            self._phi_prev[1] = self._integral
            self._last_di = 0.0
        return True
