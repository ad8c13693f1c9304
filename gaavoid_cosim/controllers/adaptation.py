r"""Gain-adaptation laws of the speed PID beside the MIT rule: one keeps its gains in a box.

The speed PID (:mod:`gaavoid_cosim.controllers.speed`) adapts its gains
``K = (K_p, K_i, K_d)`` from the error one frame after each output,
``e^a_t = |v_ref,t-1| - v_t`` (m/s), whose sensitivity to the gains is
``d e^a_t / dK = -s_t phi_{t-1}`` with ``s_t = dv_t/du_{t-1}`` (m/s per N.m,
from the plant) and ``phi_{t-1} = (e, I, d)`` the regressor of the previous
output (m/s, m, m/s^2).  Three laws use it:

``"mit"`` (in :mod:`~gaavoid_cosim.controllers.speed`)
    ``K <- clip(K + eta e^a s phi / e_s^2)``: the MIT rule on
    ``J = (e^a / e_s)^2 / 2``.  Its step grows with ``phi^2``, so the gains move
    fastest exactly when the errors are large; the clip box
    ``[2, 40] x [0, 4] x [0, 16]`` is not a stable set (its worst corner has
    Ms 3.82 on the nominal plant).

``"projected"`` (:func:`projected_gradient_step`, this module)
    The same loss, a normalised gradient step and a projection onto a gain set
    checked in advance::

        psi_t = s_t (sigma * phi_{t-1})                       (m/s)
        K_t   = Proj_Theta( K_{t-1} + gamma e^a_t sigma * psi_t / (c + psi_t . psi_t) )

    ``sigma`` are gain scales (gain units), ``c`` a normaliser ((m/s)^2) and
    ``0 < gamma < 2`` the step.  ``Theta`` is a box, so the projection (in the
    ``sigma``-weighted norm) is a clip.  What is proven of the law (1, 2), what
    motivates it (3) and what is checked of its box (4):

    1. ``K_t`` lies in ``Theta`` at every frame, the first included (the
       initial gains are projected).
    2. The step is bounded whatever the regressor:
       ``|| (K_t - K_{t-1}) / sigma || <= gamma |e^a_t| / (2 sqrt(c))``
       (:func:`step_bound`), because ``x / (c + x^2) <= 1 / (2 sqrt(c))``.
    3. If the one-frame error were affine in the gains with a zero at some
       ``K*`` in ``Theta`` (the textbook setting), ``||(K_t - K*) / sigma||``
       would never grow for ``0 < gamma < 2`` (normalised LMS, and the
       projection onto a convex set is non-expansive).  The speed loop is not in
       that setting (the reference moves), so this property motivates the law;
       what is used is 1 with the checks of ``Theta``:
    4. ``Theta`` is checked by :func:`gaavoid_cosim.analysis.robust.certify_gain_set`:
       (a) Ms <= 2 for every frozen loop with gains in ``Theta``, *measured* on
       a grid of gains and plants of the uncertainty box (mass, losses, wheel
       radius, 0-1 frame of latency) plus seeded random samples, not proven
       between grid points; (b) at each grid point of losses and latency, one
       quadratic Lyapunov function ``V = x' P x`` decreases for every vertex of
       ``Theta`` and of the plant's input gain (an LMI, solved with cvxpy, when
       the ``lmi`` extra is installed).  As the closed-loop matrix is affine in
       each gain, (b) proves the linear, unsaturated loop exponentially stable
       for gains that jump anywhere inside ``Theta`` at every frame, at those
       grid points only; with a nonzero set point it bounds the error under gain
       changes and does not give convergence, and saturation is not covered
       (``gaavoid report control`` states the domain of each claim).

``"paper"`` (:func:`paper_eq10_step`)
    Eq. 10-11 as printed: ``L = (v_ref,t-1 - v_t) / e_{t-1}`` and
    ``K <- K - eta dL/dK``.  ``dL/dK_p = -s`` is a constant, so ``K_p`` grows by
    ``eta_p s`` every frame, without end; it is here to be demonstrated, not
    used (``gaavoid report control`` shows the divergence).

As in the MIT rule, no step is taken after a frame whose torque saturated or
was overridden by the steering brake (``du/dK`` is not the sensitivity there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ADAPTATION_LAWS",
    "GainSet",
    "ProjectedGradientConfig",
    "certified_gain_set",
    "paper_eq10_step",
    "projected_gradient_step",
    "step_bound",
]

#: Adaptation laws of the speed PID: the MIT rule and the projected normalised gradient.
ADAPTATION_LAWS = ("mit", "projected")


def _interval(name: str, bounds: tuple[float, float]) -> tuple[float, float]:
    if len(bounds) != 2:
        raise ValueError(f"GainSet.{name} must be (low, high), got {bounds!r}")
    lo, hi = (float(x) for x in bounds)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(f"GainSet.{name} must satisfy 0 <= low <= high, finite; got {bounds!r}")
    return lo, hi


@dataclass(frozen=True)
class GainSet:
    """A box of PID gains certified for one controller timing.

    Parameters
    ----------
    kp, ki, kd : tuple of float
        ``(low, high)`` of each gain: N.m per m/s, N.m per m, N.m.s per m/s.
    sample_time : float
        Frame period ``h`` the box was certified for, s.
    derivative_time_constant : float
        ``T_f`` the box was certified for, s.
    note : str
        Where the certificate comes from (free text, for reports).
    """

    kp: tuple[float, float]
    ki: tuple[float, float]
    kd: tuple[float, float]
    sample_time: float = 1.0 / 30.0
    derivative_time_constant: float = 0.1
    note: str = ""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, _interval(name, getattr(self, name)))
        for name in ("sample_time", "derivative_time_constant"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GainSet.{name} must be finite and > 0, got {value!r}")

    @property
    def low(self) -> np.ndarray:
        """Lower corner ``(kp, ki, kd)``."""
        return np.array([self.kp[0], self.ki[0], self.kd[0]])

    @property
    def high(self) -> np.ndarray:
        """Upper corner ``(kp, ki, kd)``."""
        return np.array([self.kp[1], self.ki[1], self.kd[1]])

    def vertices(self) -> np.ndarray:
        """The 8 corners, shape (8, 3) (duplicates when an interval is a point)."""
        lo, hi = self.low, self.high
        return np.array(
            [
                [(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                for i in (0, 1)
                for j in (0, 1)
                for k in (0, 1)
            ]
        )

    def project(self, gains: np.ndarray | tuple[float, float, float]) -> np.ndarray:
        """Nearest gains inside the box (in any diagonally weighted norm): a clip."""
        return np.clip(np.asarray(gains, dtype=float), self.low, self.high)

    def contains(self, gains: np.ndarray | tuple[float, float, float], tol: float = 0.0) -> bool:
        """True when every gain lies in its interval (``tol`` in gain units)."""
        g = np.asarray(gains, dtype=float)
        return bool(np.all(g >= self.low - tol) and np.all(g <= self.high + tol))

    def matches(self, sample_time: float, derivative_time_constant: float) -> bool:
        """True when the box was certified for this ``h`` and ``T_f`` (relative 1e-9)."""
        return math.isclose(self.sample_time, sample_time, rel_tol=1e-9) and math.isclose(
            self.derivative_time_constant, derivative_time_constant, rel_tol=1e-9
        )


#: The certified box for the stack's timing (30 Hz, ``T_f = 0.1`` s), checked by
#: :func:`gaavoid_cosim.analysis.robust.certify_gain_set` over
#: :data:`gaavoid_cosim.analysis.robust.PLANT_BOX`: worst Ms 1.935 (at (32, 2, 1),
#: 30 kg, r_w 0.09 m, b_v 2 N.s/m, one frame of latency) and a Lyapunov function
#: at every grid point.  Why these bounds: ``K_p`` above 32 or ``K_d`` above 1
#: pushes the worst Ms past 2 (at ``K_d = 1``: 33.5); ``K_p`` below 16 with
#: ``K_i`` up to 2 admits no common Lyapunov function (the low-``K_p``,
#: high-``K_i`` corner); ``K_i`` below 0.4 makes the slow pole so slow that
#: the LMI is not solved at the margin used.  ``tests/analysis/test_robust.py``
#: repeats the checks.
CERTIFIED_30HZ = GainSet(
    kp=(16.0, 32.0),
    ki=(0.4, 2.0),
    kd=(0.0, 1.0),
    sample_time=1.0 / 30.0,
    derivative_time_constant=0.1,
    note="certify_gain_set over PLANT_BOX at 30 Hz, T_f 0.1 s",
)


def certified_gain_set(sample_time: float, derivative_time_constant: float) -> GainSet:
    """The packaged certified box for a controller timing.

    Parameters
    ----------
    sample_time, derivative_time_constant : float
        ``h`` and ``T_f`` of the speed controller, s.

    Returns
    -------
    GainSet

    Raises
    ------
    ValueError
        No box is packaged for this timing; one names the function that
        certifies a box for it.
    """
    if CERTIFIED_30HZ.matches(sample_time, derivative_time_constant):
        return CERTIFIED_30HZ
    raise ValueError(
        f"the projected adaptation law has no certified gain set for h = {sample_time!r} s, "
        f"T_f = {derivative_time_constant!r} s (packaged: h = 1/30 s, T_f = 0.1 s); compute "
        "one with gaavoid_cosim.analysis.robust.certify_gain_set and pass it as "
        "ProjectedGradientConfig(gain_set=...)"
    )


@dataclass(frozen=True)
class ProjectedGradientConfig:
    """Settings of the projected normalised-gradient law.

    Parameters
    ----------
    gamma : float
        Normalised step, dimensionless, ``0 < gamma < 2``.
    scales : tuple of float
        ``sigma``: gain scales (N.m per m/s, N.m per m, N.m.s per m/s), > 0;
        the law moves ``K / sigma``.
    normaliser : float
        ``c``, (m/s)^2, > 0: bounds the step (see :func:`step_bound`) and keeps
        it small when the regressor is small.
    gain_set : GainSet, optional
        The certified box ``Theta``; ``None`` takes :func:`certified_gain_set`
        for the controller's timing.
    """

    gamma: float = 0.5
    scales: tuple[float, float, float] = (20.0, 1.0, 1.0)
    normaliser: float = 0.25
    gain_set: GainSet | None = field(default=None)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gamma) and 0.0 < self.gamma < 2.0):
            raise ValueError(
                f"ProjectedGradientConfig.gamma must lie in (0, 2), got {self.gamma!r}"
            )
        scales = tuple(float(x) for x in self.scales)
        if len(scales) != 3 or not all(math.isfinite(x) and x > 0 for x in scales):
            raise ValueError(
                f"ProjectedGradientConfig.scales must be three values > 0, got {self.scales!r}"
            )
        object.__setattr__(self, "scales", scales)
        if not (math.isfinite(self.normaliser) and self.normaliser > 0):
            raise ValueError(
                f"ProjectedGradientConfig.normaliser must be > 0 (m/s)^2, got {self.normaliser!r}"
            )
        if self.gain_set is not None and not isinstance(self.gain_set, GainSet):
            raise ValueError(
                f"ProjectedGradientConfig.gain_set must be a GainSet, got {self.gain_set!r}"
            )

    def resolve(self, sample_time: float, derivative_time_constant: float) -> GainSet:
        """The box to project onto for a controller timing (checked against it)."""
        gs = self.gain_set or certified_gain_set(sample_time, derivative_time_constant)
        if not gs.matches(sample_time, derivative_time_constant):
            raise ValueError(
                f"ProjectedGradientConfig.gain_set was certified for h = {gs.sample_time!r} s, "
                f"T_f = {gs.derivative_time_constant!r} s, but the controller runs at "
                f"h = {sample_time!r} s, T_f = {derivative_time_constant!r} s"
            )
        return gs


def projected_gradient_step(
    gains: np.ndarray,
    adapt_error: float,
    sensitivity: float,
    phi: np.ndarray,
    config: ProjectedGradientConfig,
    gain_set: GainSet,
) -> np.ndarray:
    """One step of the projected normalised gradient.

    Parameters
    ----------
    gains : numpy.ndarray, shape (3,)
        ``(K_p, K_i, K_d)`` used for the previous output.
    adapt_error : float
        ``e^a_t = |v_ref,t-1| - v_t``, m/s.
    sensitivity : float
        ``s_t = dv_t / du_{t-1}``, m/s per N.m.
    phi : numpy.ndarray, shape (3,)
        Regressor ``(e, I, d)`` of the previous output (m/s, m, m/s^2).
    config : ProjectedGradientConfig
    gain_set : GainSet
        The box ``Theta``.

    Returns
    -------
    numpy.ndarray, shape (3,)
        The new gains, inside ``gain_set``.
    """
    sigma = np.asarray(config.scales, dtype=float)
    psi = float(sensitivity) * sigma * np.asarray(phi, dtype=float)
    step = config.gamma * float(adapt_error) * psi / (config.normaliser + float(psi @ psi))
    return gain_set.project(np.asarray(gains, dtype=float) + sigma * step)


def step_bound(adapt_error: float, config: ProjectedGradientConfig) -> float:
    """Largest ``||(K_t - K_{t-1}) / sigma||`` one step can take for this error.

    ``gamma |e^a| / (2 sqrt(c))`` (dimensionless); the projection can only
    shorten the step.
    """
    return config.gamma * abs(float(adapt_error)) / (2.0 * math.sqrt(config.normaliser))


def paper_eq10_step(
    gains: np.ndarray,
    adapt_error: float,
    previous_error: float,
    sensitivity: float,
    phi: np.ndarray,
    rates: tuple[float, float, float],
    error_min: float = 0.05,
) -> np.ndarray:
    """One step of the paper's Eq. 10-11 as printed (for demonstration only).

    ``L = e^a_t / e_{t-1}`` (Eq. 10, with ``e^a_t = v_ref,t-1 - v_t``) and
    ``K_n <- K_n - eta_n dL/dK_n`` (Eq. 11), with
    ``dL/dK_n = -s_t phi_n / e_{t-1}``.  For ``K_p`` (``phi_p = e_{t-1}``) the
    derivative is ``-s_t``: the same positive step every frame.  The step is
    skipped when ``|e_{t-1}| < error_min`` (the ratio is undefined there).
    ``adapt_error`` does not enter the gradient: Eq. 10 has no minimum, it is
    a ratio whose derivative does not depend on how large the error is.

    Parameters
    ----------
    gains : numpy.ndarray, shape (3,)
    adapt_error : float
        ``e^a_t``, m/s (kept in the signature to show it is unused).
    previous_error : float
        ``e_{t-1}``, m/s (the PID input of the previous frame).
    sensitivity : float
        ``s_t``, m/s per N.m.
    phi : numpy.ndarray, shape (3,)
        Regressor of the previous output.
    rates : tuple of float
        ``(eta_p, eta_i, eta_d)``.
    error_min : float
        m/s.

    Returns
    -------
    numpy.ndarray, shape (3,)
        The new gains (unbounded: nothing in Eq. 11 bounds them).
    """
    del adapt_error
    g = np.asarray(gains, dtype=float)
    if abs(previous_error) < error_min:
        return g.copy()
    grad = -float(sensitivity) * np.asarray(phi, dtype=float) / float(previous_error)
    return g - np.asarray(rates, dtype=float) * grad
