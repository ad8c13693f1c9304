r"""The speed loop's stability window: which plant gains a reading's PID keeps stable.

The fidelity study searches readings of the PID's units (``gain_basis``,
``pid_time``), the wheel radius and the torque limits together.  Not every
combination is a loop: Table 4's gains, read per wheel and per frame, drive a
small-wheeled plant unstable.  This module finds, for one reading, the plant
gains -- and so the wheel radii -- at which the linear speed loop is
Schur-stable, and how slow its slowest poles are there.

The loop
--------
Around a cruising speed ``v0`` (1 m/s) the reference plant
(:mod:`plant_models.reference`) obeys ``m_eff dv/dt = u / r_w - b_v v`` (the
rolling resistance and the brake carry ``tanh(v / v_eps)``, whose slope
vanishes at cruise), with ``u`` the total drive torque, N.m, and
``m_eff = m + 4 J_w / r_w^2``.  Over one frame ``h`` (zero-order hold)::

    v_{k+1} = a_d v_k + b_d u_k,   a_d = exp(-b_v h / m_eff),
    b_d = (1 - a_d) / (b_v r_w)         (m/s per N.m; ~ h / (r_w m_eff))

``b_d`` is the speed one newton-metre of total torque buys in one frame: 0.0083
with today's 0.1 m wheels, 0.0145 with 0.05 m.  The PID is the reading's
(:meth:`~gaavoid_cosim.experiments.readings.Reading.apply_stack`: per-wheel
gains are 4x, per-frame gains ``Ki / h`` and ``Kd h`` without the derivative
filter), exactly as implemented
(:func:`~gaavoid_cosim.controllers.speed.pid_discrete_coefficients`), limits
off.  With ``C(z^{-1}) = N / D`` the closed-loop poles are the roots of

.. math::

    D(z^{-1}) (1 - a_d z^{-1}) + b_d z^{-1} N(z^{-1}) = 0

(degree 3; the loop's one frame of delay is the plant's ``z^{-1}``).  The
loop is Schur-stable when every root lies inside the unit circle.  At
``b_d -> 0`` the PID's integrator pole sits at ``z = 1``; the **window** is the
interval ``0 < b_d < b_max`` of gains the loop stays stable over, found on a
logarithmic grid and refined by bisection to a relative ``1e-9``.  Measured
here, not proven: the roots are numerical (``numpy.roots``) and the grid
could in principle step over a stable island beyond ``b_max``; the tests
check the poles against python-control's closed loop at grid points.

Torque limits do not enter the linear loop: they bound how far it can be
pushed, not whether its small-signal poles are stable.  A reading whose
plant lies outside its window oscillates until the limits hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gaavoid_cosim.controllers.speed import SpeedConfig, pid_discrete_coefficients
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.readings import OPTIONS, Reading, load_reading

__all__ = [
    "CRUISE_SPEED",
    "StabilityWindow",
    "closed_loop_poles",
    "inside_window",
    "plant_gain",
    "stability_window",
]

#: Operating speed of the linearisation, m/s.
CRUISE_SPEED = 1.0


def plant_gain(
    wheel_radius: float, drag: float | None = None, h: float = 1.0 / 30.0
) -> tuple[float, float]:
    """``(a_d, b_d)`` of the reference plant's speed over one frame (module docstring).

    Parameters
    ----------
    wheel_radius : float
        ``r_w``, m, > 0.
    drag : float, optional
        ``b_v``, N.s/m, > 0 (default the plant's 4).
    h : float
        Frame period, s.

    Returns
    -------
    a_d : float
        Dimensionless.
    b_d : float
        m/s per N.m of total torque.
    """
    from plant_models.reference import ReferencePlantParams

    params = ReferencePlantParams(r_w=float(wheel_radius))
    if drag is not None:
        params = replace(params, b_v=float(drag))
    m_eff = params.m_eff
    a = -params.b_v / m_eff
    b = 1.0 / (params.r_w * m_eff)
    a_d = math.exp(a * h)
    return a_d, b * math.expm1(a * h) / a


def closed_loop_poles(speed: SpeedConfig, a_d: float, b_d: float) -> np.ndarray:
    """Closed-loop poles of the speed PID ``speed`` on the plant ``b_d / (z - a_d)``."""
    num, den = pid_discrete_coefficients(speed)
    char = np.convolve(den, [1.0, -a_d])
    char[1:] += b_d * num
    return np.roots(char)


def _radius(speed: SpeedConfig, a_d: float, b_d: float) -> float:
    return float(np.max(np.abs(closed_loop_poles(speed, a_d, b_d))))


def _smallest_stable_radius(
    speed: SpeedConfig, radii: np.ndarray, stable: np.ndarray, drag: float, h: float
) -> float:
    """The smallest stable radius of the grid, refined by bisection below it (NaN: none)."""
    if not stable.any():
        return math.nan
    first = int(np.argmax(stable))
    if first == 0:
        return float(radii[0])
    lo, hi = float(radii[first - 1]), float(radii[first])
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _radius(speed, *plant_gain(mid, drag, h)) < 1.0 else (mid, hi)
    return hi


@dataclass(frozen=True)
class StabilityWindow:
    """The stability window of one reading's speed loop (module docstring).

    Attributes
    ----------
    reading : str
        The reading (its spec).
    kp, ki, kd, tf : float
        The PID as the reading runs it, in SI units of the total torque
        (N.m.s/m, N.m/m, N.m.s2/m) and the derivative filter's time constant, s.
    a_d : float
        The plant's one-frame speed retention at the reading's wheel radius.
    b : numpy.ndarray
        Plant gains of the grid, m/s per N.m per frame, increasing.
    radius, second : numpy.ndarray
        Largest and second-largest pole modulus at each ``b``.
    b_max : float
        The window's upper end, m/s per N.m: stable for ``0 < b_d < b_max``
        (``inf`` when no grid gain destabilises it).
    b_reading : float
        The reading's own ``b_d``.
    wheel_radii : numpy.ndarray
        Wheel radii across the option's physical range, m.
    b_of_radius : numpy.ndarray
        ``b_d`` at each of those radii.
    radius_min : float
        The smallest wheel radius of the range whose loop is stable, m, to
        1e-7 m (NaN: none is; b_d falls as the radius grows over the range).
    slow_poles : tuple of float
        ``(min, max)`` over the stable grid gains of the second-largest pole
        modulus: how slowly the slowest two poles decay where the loop is stable.
    """

    reading: str
    kp: float
    ki: float
    kd: float
    tf: float
    a_d: float
    b: np.ndarray
    radius: np.ndarray
    second: np.ndarray
    b_max: float
    b_reading: float
    wheel_radii: np.ndarray
    b_of_radius: np.ndarray
    radius_min: float
    slow_poles: tuple[float, float]

    @property
    def stable(self) -> bool:
        """Whether the reading's own plant lies inside its window."""
        return self.b_reading < self.b_max

    @property
    def kp_b_max(self) -> float:
        """``Kp b_max``: the proportional gain times the largest stable plant gain."""
        return self.kp * self.b_max

    def record(self) -> dict[str, float | str | bool]:
        """The window's numbers as plain values (for a report table)."""
        return {
            "reading": self.reading,
            "kp": self.kp,
            "ki": self.ki,
            "kd": self.kd,
            "tf": self.tf,
            "b_max": self.b_max,
            "kp_b_max": self.kp_b_max,
            "b_reading": self.b_reading,
            "stable": self.stable,
            "radius_min": self.radius_min,
            "slow_min": self.slow_poles[0],
            "slow_max": self.slow_poles[1],
        }


def stability_window(
    reading: str | Reading | None = None,
    *,
    frame_rate: float = 30.0,
    points: int = 400,
    b_range: tuple[float, float] = (1e-4, 1.0),
) -> StabilityWindow:
    """The stability window of a reading's speed loop (module docstring).

    Parameters
    ----------
    reading : str or Reading, optional
        The reading (default today's); its ``gain_basis``, ``pid_time`` and
        ``wheel_radius`` (and ``drag``) matter.
    frame_rate : float
        Frames per second, Hz.
    points : int
        Grid points over ``b_range`` (logarithmic), >= 10.
    b_range : tuple of float
        Plant gains scanned, m/s per N.m per frame, ``0 < low < high``.

    Returns
    -------
    StabilityWindow
    """
    if not (isinstance(points, int) and points >= 10):
        raise ValueError(f"points must be an integer >= 10, got {points!r}")
    lo, hi = b_range
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ValueError(f"b_range must be (low, high) with 0 < low < high, got {b_range!r}")
    r = load_reading(reading) if not isinstance(reading, Reading) else reading
    h = 1.0 / frame_rate
    # Table 4's gains as the reading runs them (the self-tuning PID starts from them)
    speed = RunConfig(reading=None if r.is_default else r.spec).stack_config(frame_rate).speed
    drag = float(r["drag"])
    a_d, b_reading = plant_gain(float(r["wheel_radius"]), drag, h)
    b = np.geomspace(lo, hi, points)
    poles = [np.sort(np.abs(closed_loop_poles(speed, a_d, x)))[::-1] for x in b]
    radius = np.array([p[0] for p in poles])
    second = np.array([p[1] for p in poles])
    unstable = np.flatnonzero(radius >= 1.0)
    if unstable.size == 0:
        b_max = math.inf
    elif unstable[0] == 0:
        b_max = 0.0
    else:
        a, c = float(b[unstable[0] - 1]), float(b[unstable[0]])
        while c - a > 1e-9 * c:
            mid = 0.5 * (a + c)
            a, c = (mid, c) if _radius(speed, a_d, mid) < 1.0 else (a, mid)
        b_max = 0.5 * (a + c)
    inside = b < b_max
    slow = (
        (float(np.min(second[inside])), float(np.max(second[inside])))
        if inside.any()
        else (math.nan, math.nan)
    )
    option = OPTIONS["wheel_radius"]
    radii = np.linspace(option.minimum, option.maximum, 69)
    plants = [plant_gain(x, drag, h) for x in radii]
    b_r = np.array([bd for _, bd in plants])
    stable_r = np.array([_radius(speed, ad, bd) < 1.0 for ad, bd in plants])  # own a_d each
    radius_min = _smallest_stable_radius(speed, radii, stable_r, drag, h)
    return StabilityWindow(
        reading=r.spec,
        kp=speed.kp,
        ki=speed.ki,
        kd=speed.kd,
        tf=speed.derivative_time_constant,
        a_d=a_d,
        b=b,
        radius=radius,
        second=second,
        b_max=b_max,
        b_reading=b_reading,
        wheel_radii=radii,
        b_of_radius=b_r,
        radius_min=radius_min,
        slow_poles=slow,
    )


def inside_window(reading: str | Reading | None) -> bool:
    """Whether the reading's speed loop is stable at its own wheel radius and drag.

    The calibration's ``admissible`` test
    (:func:`~gaavoid_cosim.experiments.fidelity.calibrate`): the joint space of
    PID units, wheel radius and torque limits searched inside the window.
    """
    r = load_reading(reading) if not isinstance(reading, Reading) else reading
    speed = RunConfig(reading=None if r.is_default else r.spec).stack_config().speed
    a_d, b_d = plant_gain(float(r["wheel_radius"]), float(r["drag"]), speed.sample_time)
    return _radius(speed, a_d, b_d) < 1.0
