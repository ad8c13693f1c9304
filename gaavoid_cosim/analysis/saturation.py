r"""The speed loop with its torque limits: validity of the linear metrics, absolute stability.

The linear loop of :mod:`gaavoid_cosim.analysis.loops` ignores the torque
limits ``[u_min, u_max]`` (total: ``-40 .. 20`` N.m).  This module states where
that is right and what can be said beyond it.

Validity of the linear step metrics
-----------------------------------
For a reference step ``dr`` from an equilibrium ``(v0, u0)`` the linear torque
is ``u0 + dr y_u(k)`` with ``y_u`` the step response of ``CS = C / (1 + L)``;
its first frame is ``K_p + K_i h + K_d / (T_f + h)`` per m/s (about 80 N.m per
m/s for Table 4).  The linear metrics hold while the torque stays inside the
limits: ``dr <= (u_max - u0) / max_k y_u(k)`` upward (and the brake limit
downward).  :func:`linear_validity` computes both, from the first-frame formula
and from python-control's step response of ``CS``.

Circle criterion (absolute stability, regional)
-----------------------------------------------
Around the equilibrium the saturation is ``psi(du) = sat(u0 + du) - u0``, in the
sector ``[0, 1]``, and the commanded torque obeys ``du = -L psi(du)`` (the PID
and plant are linear).  The discrete circle criterion: with ``psi`` in
``[k1, 1]``, ``0 < k1 < 1``, the loop is absolutely stable when the nominal
loop (``k = 1``) is stable and the Nyquist curve of ``L`` stays outside the disk
whose diameter is ``[-1/k1, -1]`` on the real axis.  ``Re L(e^{j w h}) > -1``
for every ``w`` means the curve avoids every such disk: the criterion passes
for every ``k1 > 0``.  It does **not** pass for ``k1 = 0``: every speed loop
here has an integrator, the sector ``[0, 1]`` contains ``psi = 0`` (the
deepest saturation, which is windup), and the criterion with ``k1 -> 0``
needs a stable open loop.  So no result of this module is global.  The
saturation lies in ``[k1, 1]`` only while the command stays below ``1/k1``
times the headroom: a pass is a regional statement, and it becomes a
stability result for the saturated loop only with an invariant set that keeps
the command there: :func:`gaavoid_cosim.analysis.certificates.invariant_ellipsoid`
computes one (an invariant ellipsoid with a sector ``[eps, 1]``).
:func:`circle_criterion` returns the smallest ``k1`` that passes.  The criterion
treats the PID as linear (integrator running): it models
``anti_windup="none"``; conditional integration changes the loop only in
saturated frames, where the criterion is a sufficient check of the
unmodified integrator, not a proof for the switched one.  ``L`` is evaluated
in factored form (:meth:`~gaavoid_cosim.analysis.loops.SpeedLoop.loop_response`)
and the infimum of ``Re L`` includes the exact limit ``w -> 0``.

Describing function
-------------------
A symmetric saturation of level ``U`` driven by ``A sin`` has the describing
function ``N(A) = (2/pi)(asin(U/A) + (U/A) sqrt(1 - (U/A)^2))`` for ``A > U``
(1 below).  A limit cycle is predicted where ``L(e^{j w h}) = -1/N(A)``, i.e.
where ``L`` crosses the negative real axis left of ``-1``; the amplitude
solves ``N(A) = 1/|L|``.  At ``w = pi/h`` the sampled sine is ``+-A`` and the
describing function is exact (``sat(A)/A``).  :func:`limit_cycles` lists the
predictions; the nonlinear loop (:func:`gaavoid_cosim.analysis.loops.speed_loop_nlsys`)
checks them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import control as ct
import numpy as np
from scipy.optimize import brentq

from gaavoid_cosim.analysis import loops
from gaavoid_cosim.controllers.speed import SpeedConfig
from plant_models.reference import ReferencePlantParams

if TYPE_CHECKING:
    from gaavoid_cosim.fmi.plant import Plant

__all__ = [
    "CircleResult",
    "LargeStep",
    "LimitCycle",
    "LinearValidity",
    "circle_criterion",
    "cosim_large_steps",
    "describing_function",
    "limit_cycles",
    "linear_validity",
    "nlsys_step",
]


# ========================================================================= linear validity


@dataclass(frozen=True)
class LinearValidity:
    """Largest reference steps for which the linear loop never meets a torque limit.

    Attributes
    ----------
    v0, u0 : float
        Operating speed (m/s) and equilibrium torque (N.m).
    first_frame : float
        ``K_p + K_i h + K_d / (T_f + h)``: the torque of the first frame per
        m/s of step, N.m per m/s (the formula).
    peak_up, peak_down : float
        Largest and smallest ``y_u(k)`` of the ``CS`` step response, N.m per
        m/s (python-control ``step_response``).
    step_up, step_down : float
        Largest upward / downward step (m/s) keeping ``u`` inside the limits.
    u_max, u_min : float
        Total torque limits, N.m.
    """

    v0: float
    u0: float
    first_frame: float
    peak_up: float
    peak_down: float
    step_up: float
    step_down: float
    u_max: float
    u_min: float


def linear_validity(
    cfg: SpeedConfig, lin: loops.SpeedLinearisation, duration: float = 60.0
) -> LinearValidity:
    """Step sizes up to which the linear step metrics are those of the real loop.

    Parameters
    ----------
    cfg : SpeedConfig
        Gains, timing and the torque limits.
    lin : SpeedLinearisation
        Plant at the operating speed (its ``u0`` is the equilibrium torque).
    duration : float
        Horizon of the ``CS`` step response, s.
    """
    h, tf = cfg.sample_time, cfg.derivative_time_constant
    first = cfg.kp + cfg.ki * h + cfg.kd / (tf + h)
    loop = loops.speed_loop(loops.limits_off(replace(cfg, adaptive=False)), lin)
    t = np.arange(int(round(duration / h)) + 1) * h
    y = np.asarray(ct.step_response(loop.CS, timepts=t).outputs, dtype=float).reshape(-1)
    up, down = float(np.max(y)), float(np.min(y))
    head_up, head_down = cfg.u_max - lin.u0, lin.u0 - cfg.u_min
    # an upward step dr > 0 moves u by dr * y: limited by the peak above and the dip below
    step_up = min(head_up / up if up > 0 else math.inf, head_down / -down if down < 0 else math.inf)
    step_down = min(
        head_down / up if up > 0 else math.inf, head_up / -down if down < 0 else math.inf
    )
    return LinearValidity(
        v0=lin.v0,
        u0=lin.u0,
        first_frame=float(first),
        peak_up=up,
        peak_down=down,
        step_up=float(step_up),
        step_down=float(step_down),
        u_max=cfg.u_max,
        u_min=cfg.u_min,
    )


# ========================================================================= circle criterion


@dataclass(frozen=True)
class CircleResult:
    """The discrete circle criterion for the saturation sector.

    Attributes
    ----------
    stable : bool
        Nominal closed loop stable (``k = 1``).
    min_real : float
        ``inf_w Re L(e^{j w h})`` over ``0 < w <= pi/h``: the grid minimum,
        refined, or the exact limit ``w -> 0``
        (:meth:`~gaavoid_cosim.analysis.loops.SpeedLoop.low_frequency_real_limit`)
        when lower; ``L`` is evaluated in factored form.
    min_real_frequency : float
        Where, rad/s (0: the limit ``w -> 0``).
    every_k1_pass : bool
        ``stable`` and ``min_real > -1``: the criterion passes for every
        sector ``[k1, 1]`` with ``k1 > 0`` (each regional; not for ``k1 = 0``,
        see the module docstring).
    k1 : float
        Smallest lower sector bound that passes (0 when every ``k1 > 0``
        passes: an infimum, not a pass at 0; 1 when none, NaN when the
        nominal loop is unstable).
    overload : float
        ``1 / k1``: the sector holds for commands up to this multiple of the
        torque headroom (inf when every ``k1 > 0`` passes); a region of
        attraction that keeps the command there is not computed.
    """

    stable: bool
    min_real: float
    min_real_frequency: float
    every_k1_pass: bool
    k1: float
    overload: float


def _outside_disk(lv: np.ndarray, k1: float) -> bool:
    c = -0.5 * (1.0 / k1 + 1.0)
    r = 0.5 * (1.0 / k1 - 1.0)
    return bool(np.all(np.abs(lv - c) > r))


def circle_criterion(loop: loops.SpeedLoop, n_freq: int = 6000) -> CircleResult:
    """Absolute stability of ``loop`` with a saturating actuator (sector ``[k1, 1]``).

    Parameters
    ----------
    loop : SpeedLoop
        A discrete loop (limits off).
    n_freq : int
        Log-spaced frequencies from 1e-5 rad/s to Nyquist.
    """
    if not loop.discrete:
        raise ValueError("circle_criterion: the loop must be discrete")
    w = np.r_[
        np.logspace(-5, math.log10(loop.nyquist_frequency), n_freq - 1, endpoint=False),
        loop.nyquist_frequency,
    ]
    lv = loop.loop_response(w)
    i = int(np.argmin(lv.real))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    fine = np.linspace(lo, hi, 801)
    re = loop.loop_response(fine).real
    j = int(np.argmin(re))
    min_re, w_min = (
        (float(re[j]), float(fine[j])) if re[j] < lv.real[i] else (float(lv.real[i]), float(w[i]))
    )
    # the infimum may be the limit omega -> 0 (integrator), below every grid frequency
    limit = loop.low_frequency_real_limit()
    if math.isfinite(limit) and limit < min_re:
        min_re, w_min = limit, 0.0
    stable = loop.stable
    if not stable:
        return CircleResult(False, min_re, w_min, False, math.nan, math.nan)
    if min_re > -1.0:
        return CircleResult(True, min_re, w_min, True, 0.0, math.inf)
    # smallest k1 whose disk D(-1/k1, -1) the curve avoids (disks shrink as k1 grows)
    if not _outside_disk(lv, 1.0 - 1e-9):
        return CircleResult(True, min_re, w_min, False, 1.0, 1.0)
    a, b = 1e-9, 1.0 - 1e-9  # fails at a, passes at b
    if _outside_disk(lv, a):
        return CircleResult(True, min_re, w_min, True, 0.0, math.inf)
    for _ in range(80):
        m = math.sqrt(a * b)
        if _outside_disk(lv, m):
            b = m
        else:
            a = m
        if b / a < 1 + 1e-6:
            break
    return CircleResult(True, min_re, w_min, False, float(b), float(1.0 / b))


# ======================================================================= describing function


def describing_function(amplitude: float | np.ndarray, level: float) -> np.ndarray:
    """Describing function of a symmetric saturation at ``level`` (same units as A).

    Returns
    -------
    numpy.ndarray
        ``N(A)`` in (0, 1]; 1 for ``A <= level``.
    """
    a = np.atleast_1d(np.asarray(amplitude, dtype=float))
    x = np.clip(level / np.maximum(a, 1e-300), 0.0, 1.0)
    n = (2.0 / math.pi) * (np.arcsin(x) + x * np.sqrt(1.0 - x**2))
    return np.where(a <= level, 1.0, n)


@dataclass(frozen=True)
class LimitCycle:
    """A limit cycle predicted by the describing function.

    Attributes
    ----------
    frequency : float
        rad/s (the phase crossover where ``Re L < -1``).
    loop_gain : float
        ``|L|`` there.
    amplitude : float
        Torque amplitude at the saturation input, N.m (``N(A) = 1/|L|``).
    period_frames : float
        ``2 pi / (w h)``.
    """

    frequency: float
    loop_gain: float
    amplitude: float
    period_frames: float


def limit_cycles(loop: loops.SpeedLoop, level: float, n_freq: int = 6000) -> list[LimitCycle]:
    """Describing-function limit cycles of ``loop`` with a saturation at ``level`` (N.m)."""
    w = np.r_[
        np.logspace(-5, math.log10(loop.nyquist_frequency), n_freq - 1, endpoint=False),
        loop.nyquist_frequency,
    ]
    lv = loop.loop_response(w)
    out: list[LimitCycle] = []
    cands: list[tuple[float, complex]] = []
    for i in np.flatnonzero(np.sign(lv.imag[:-1]) * np.sign(lv.imag[1:]) < 0):
        try:
            wc = float(
                brentq(lambda x: float(loop.loop_response(x).imag), w[i], w[i + 1], xtol=1e-12)
            )
        except ValueError:
            continue
        cands.append((wc, complex(loop.loop_response(wc))))
    end = complex(lv[-1])
    if end.real < 0:
        cands.append((float(w[-1]), end))
    for wc, lc in cands:
        if lc.real < -1.0:
            g = abs(lc)
            target = 1.0 / g

            def gap(a: float, target: float = target) -> float:
                return float(describing_function(a, level)[0]) - target

            amp = float(brentq(gap, level * (1 + 1e-12), level * 1e9))
            out.append(LimitCycle(wc, g, amp, 2 * math.pi / (wc * loop.dt)))
    return out


# ============================================================================= large steps


@dataclass(frozen=True)
class LargeStep:
    """One reference step with the torque limits on, beside the linear prediction.

    Attributes
    ----------
    dv : float
        Step, m/s.
    t : numpy.ndarray
        Time since the step, s.
    cosim : numpy.ndarray
        ``(v_step - v_base) / dv`` from the co-simulation (FMU).
    nlsys : numpy.ndarray
        The same from the nonlinear loop model (:func:`nlsys_step`).
    linear : numpy.ndarray
        The linear loop's unit step response.
    saturated_frames : int
        Frames of the step run at a torque limit (co-simulation).
    rise_cosim, rise_linear : float
        10-90 % rise times (of the step, the final value with integral action), s.
    max_deviation : float
        ``max |cosim - linear|`` (per unit of step).
    """

    dv: float
    t: np.ndarray
    cosim: np.ndarray
    nlsys: np.ndarray
    linear: np.ndarray
    saturated_frames: int
    rise_cosim: float
    rise_linear: float
    max_deviation: float

    def summary(self) -> dict[str, Any]:
        """Scalars only."""
        d = asdict(self)
        for k in ("t", "cosim", "nlsys", "linear"):
            d.pop(k)
        d["nlsys_vs_cosim"] = float(np.max(np.abs(self.nlsys - self.cosim)))
        return d


def _rise(t: np.ndarray, y: np.ndarray) -> float:
    """10-90 % of the step (the final value is the step: integral action)."""
    i10 = np.flatnonzero(y >= 0.1)
    i90 = np.flatnonzero(y >= 0.9)
    if not i10.size or not i90.size:
        return math.nan
    return float(t[i90[0]] - t[i10[0]])


def nlsys_step(
    cfg: SpeedConfig,
    v0: float,
    dv: float,
    t_step: float,
    duration: float,
    params: ReferencePlantParams | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Base and step runs of the nonlinear loop model (limits on), from rest.

    ``params`` selects another plant (mass, wheel radius, losses); default the
    reference plant.

    Returns
    -------
    t, v_base, v_step : numpy.ndarray
        Frame times (s) and the two speeds (m/s), whole runs.
    """
    h = cfg.sample_time
    n = int(round(duration / h)) + 1
    k_step = int(round(t_step / h))
    sys = loops.speed_loop_nlsys(replace(cfg, adaptive=False), params=params)
    r_base = np.full(n, v0)
    r_step = r_base.copy()
    r_step[k_step:] += dv
    base = loops.simulate_speed_loop(sys, r_base)
    step = loops.simulate_speed_loop(sys, r_step)
    return base.t, base.v, step.v


def cosim_large_steps(
    plant: Plant,
    cfg: SpeedConfig,
    steps: Sequence[float] = (0.1, 0.25, 0.5, 1.0, 2.0),
    *,
    v0: float = 1.0,
    t_step: float = 3.0,
    duration: float = 7.0,
    scenario: str = "paper",
) -> list[LargeStep]:
    """Co-simulate reference steps with the torque limits on.

    For each step two runs of the speed PID alone (the FMU through the master
    loop, :func:`gaavoid_cosim.analysis.loops.cosim_speed_step`) give
    ``(v_step - v_base)/dv``; the linear prediction is the limits-off loop's
    unit step, and the nonlinear loop model repeats both runs.

    Parameters
    ----------
    plant : Plant
    cfg : SpeedConfig
        Speed controller with its limits (fixed gains).
    steps : sequence of float
        Steps, m/s (``v0 + dv`` should stay within 0.5-3.5 m/s).
    v0, t_step, duration : float
        Set point before the step (m/s), step time and run length (s).
    scenario : str
    """
    fixed = replace(cfg, adaptive=False)
    lin = loops.linearise_casadi(v0)
    h = fixed.sample_time
    out = []
    for dv in steps:
        st = loops.cosim_speed_step(
            plant, fixed, v0=v0, dv=dv, t_step=t_step, duration=duration, scenario=scenario
        )
        _, y_lin = loops.step_response(
            loops.speed_loop(loops.limits_off(fixed), lin), float(st.t[-1])
        )
        t_nl, vb, vs = nlsys_step(fixed, v0, dv, t_step, duration)
        k = int(round(t_step / h))
        m = min(st.t.size, vb.size - k)
        nl = (vs[k : k + m] - vb[k : k + m]) / dv
        # frames at a limit in the step run: the PID's own command, recomputed by the model
        sat = _saturated_frames(fixed, vs, v0, dv, k)
        out.append(
            LargeStep(
                dv=float(dv),
                t=st.t[:m],
                cosim=st.response[:m],
                nlsys=nl,
                linear=y_lin[:m],
                saturated_frames=sat,
                rise_cosim=_rise(st.t[:m], st.response[:m]),
                rise_linear=_rise(st.t[:m], y_lin[:m]),
                max_deviation=float(np.max(np.abs(st.response[:m] - y_lin[:m]))),
            )
        )
    return out


def _saturated_frames(cfg: SpeedConfig, v: np.ndarray, v0: float, dv: float, k: int) -> int:
    """Frames from the step on whose PID command met a limit (replayed on ``v``)."""
    from gaavoid_cosim.controllers.speed import SpeedController

    ctl = SpeedController(cfg)
    count = 0
    for i, vi in enumerate(v):
        r = v0 + (dv if i >= k else 0.0)
        cmd = ctl.step(i * cfg.sample_time, r, float(vi), None)
        if i >= k and cmd.saturated:
            count += 1
    return count
