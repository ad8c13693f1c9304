r"""The stack's per-frame arithmetic and the searches built on it, compiled with numba.

Everything the controllers compute each frame is written here once, as small
typed functions compiled by `numba <https://numba.pydata.org>`_
(``@njit``, cached on disk):

* the speed PID with its filtered derivative, conditional anti-windup and the
  MIT-rule gain step (:func:`speed_step`), and the bookkeeping when another
  rule overrides its torque (:func:`speed_override`);
* the steering command with the brake rule (:func:`steer_step`: the law of
  the plant's kinematic class, the brake trigger and the creep speed) and the
  course error it is based on (:func:`course_error`);
* the scalar cores of those three steps (:func:`pid_core`,
  :func:`override_core`, :func:`steer_core`), inlined into their callers:
  the array functions above call them, and so does the rollout, with its
  state in locals, so that its frame loop hands no array to a call;
* the actuation rule (:func:`actuate`);
* the Eq. 12 reference average (:func:`reference_push`);
* the planner's model of the reference plant over one frame (:func:`plant_frame`)
  and of a differential plant's yaw (:func:`yaw_frame`);
* the paper mode's VO and wall tests with the Eq. 5 fitness
  (:func:`paper_bind`, :func:`paper_evaluate`);
* the rollout of candidate velocities through the closed loop
  (:func:`rollout_batch`; a ``front_steer`` plant as a kinematic bicycle, a
  ``differential`` one as a unicycle);
* the genetic algorithm: initial population, tournaments, crossover, mutation,
  elites (:func:`ga_children`), and whole searches for the two built-in modes
  (:func:`ga_paper`, :func:`ga_rollout`).

The Python classes (:class:`~gaavoid_cosim.controllers.speed.SpeedController`,
:class:`~gaavoid_cosim.controllers.steering.SteeringController`,
:func:`~gaavoid_cosim.controllers.actuation.combine`,
:class:`~gaavoid_cosim.controllers.reference.ReferenceFilter`) call the same
functions the rollout calls, so a prediction repeats the controllers exactly.
The obstacles' straight-line motion with wall bounces is the world's
(:func:`gaavoid_cosim.world.runtime.fold_motion`); the rollout takes its
predictions from there.

Why one file
------------
numba's on-disk cache notices a change of the file that defines a function,
not of the files defining the functions it calls.  Keeping every compiled
function of the package's controllers in this one file means an edit here
recompiles everything that depends on it.

Compilation and its cache
-------------------------
Functions compile on their first call (seconds each, once per machine; a run
compiles only the functions it calls, and
:mod:`~gaavoid_cosim.controllers.warmup` compiles them before a run starts)
and are cached next to this file in ``__pycache__``; when that
directory is not writable numba uses ``$NUMBA_CACHE_DIR`` or the user's cache
directory (``~/.cache/numba``).  When no cache location is writable at all
the functions still compile, without a cache (so in every new process), and
:data:`gaavoid_cosim.core.compiled.CACHE_WARNING` says so once.

Packed parameters
-----------------
Configurations reach the compiled code as float64 vectors whose layouts are
the ``SP_*`` (speed PID), ``ST_*`` (steering), ``PS_*`` (PID state) and
``RP_*`` (rollout problem) index constants below; the Python side packs them
once per configuration (``pack_*`` functions of the controller modules).
Booleans are stored as 0.0 / 1.0.  All units SI: m, s, m/s, rad, N.m.
"""

from __future__ import annotations

import math

import numpy as np

from gaavoid_cosim.core.compiled import njit_cached

__all__ = [
    "actuate",
    "clip_speed",
    "course_error",
    "footprint_clearance",
    "ga_children",
    "ga_keep",
    "ga_paper",
    "ga_rollout",
    "ga_seed_population",
    "mutate_row",
    "override_core",
    "paper_bind",
    "paper_evaluate",
    "pid_core",
    "plant_constants",
    "plant_frame",
    "reference_push",
    "repulsion",
    "rollout_batch",
    "rollout_best",
    "rollout_pack",
    "speed_override",
    "speed_step",
    "steer_core",
    "steer_step",
    "yaw_constants",
    "yaw_frame",
]

#: ``numba.njit`` with the on-disk cache (:func:`~gaavoid_cosim.core.compiled.njit_cached`).
_jit = njit_cached


def _jit_inline(fn):
    """:func:`_jit` inlined into its compiled callers (numba ``inline="always"``).

    For the scalar cores of the controllers' steps: their callers keep the
    state in locals, and no array is handed over per call.
    """
    return njit_cached(fn, inline=True)


# =============================================================================== layouts
# Speed PID configuration (SpeedConfig), packed by speed.pack_speed_config.
SP_H = 0  # sample time h, s
SP_TF = 1  # derivative filter time constant T_f, s
SP_UMAX = 2  # largest total drive torque, N.m
SP_UMIN = 3  # most negative total torque (full braking), N.m
SP_AW = 4  # 1: conditional anti-windup
SP_ADAPT = 5  # 1: MIT-rule adaptation
SP_ETA = 6  # 6, 7, 8: learning rates of kp, ki, kd
SP_LO = 9  # 9, 10, 11: lower gain bounds
SP_HI = 12  # 12, 13, 14: upper gain bounds
SP_ES = 15  # error scale e_s, m/s
SP_COUNT = 16

# Speed PID state (SpeedController), one vector per controller or rollout candidate.
PS_KP, PS_KI, PS_KD = 0, 1, 2  # gains now
PS_I = 3  # integral of the error, m
PS_D = 4  # filtered derivative, m/s^2
PS_E = 5  # last error, m/s
PS_R = 6  # last set point |v_ref|, m/s; NaN before the first step
PS_SAT = 7  # 1: last frame saturated or overridden (no gain step from it)
PS_PHI = 8  # 8, 9, 10: (e, I, d) regressor of the last output
PS_DI = 11  # integration taken in the last step, m
PS_COUNT = 12

# Steering configuration (SteeringConfig), packed by steering.pack_steering_config.
ST_THR = 0  # brake threshold, rad
ST_KB = 1  # brake gain, N.m per m/s per wheel
ST_BMAX = 2  # brake cap per wheel, N.m
ST_VMIN = 3  # reference speeds below this have no direction, m/s
ST_CREEP = 4  # the brake rule cuts the drive only at |v| >= this, m/s (0: always, inf: never)
ST_TRIG = 5  # brake trigger: 0 course error, 1 turn of the reference between frames
ST_KIND = 6  # kinematic class: 0 all_wheel_steer, 1 front_steer
ST_LEVER = 7  # front_steer: l_r / L
ST_SMAX = 8  # front_steer: steering limit, rad
ST_BETAMAX = 9  # front_steer: largest side slip, atan(lever tan(steer_max)), rad
ST_L = 10  # front_steer: wheelbase L, m
ST_DIFF = 11  # 1: differential (the law above is all_wheel_steer's, giving chi* - psi)
ST_KYAW, ST_DYAW, ST_TMAX = 12, 13, 14  # differential: yaw gain, yaw damping, turn torque cap
ST_COUNT = 15

#: Codes of SteeringConfig.brake_trigger (ST_TRIG) and of the kinematic class (ST_KIND).
TRIGGERS = ("course_error", "reference_turn")
KINDS = ("all_wheel_steer", "front_steer")

#: Driven wheels (the total torque is split equally).
N_WHEELS = 4

# Rollout problem (one decision), packed by rollout.RolloutProblem.build.
RP_H = 0  # frame period, s
RP_X0, RP_Y0, RP_V0, RP_CHI0, RP_PSI = 1, 2, 3, 4, 5  # robot now: m, m, m/s, rad, rad
RP_DC0 = 6  # last steering command, rad (NaN: none)
RP_SENS = 7  # plant sensitivity dv/du, (m/s)/(N.m), held over the horizon
RP_MEFF, RP_RW, RP_BV, RP_FROLL, RP_WMAX, RP_TAU = 8, 9, 10, 11, 12, 13  # plant model
RP_GX, RP_GY, RP_GHX, RP_GHY = 14, 15, 16, 17  # goal box centre and half sizes, m
RP_XLO, RP_XHI, RP_YLO, RP_YHI = 18, 19, 20, 21  # centre limits from the walls, m
RP_FA, RP_FB, RP_CIRC = 22, 23, 24  # footprint half length, half width, circumradius, m
RP_M0, RP_KV, RP_WM, RP_CAP = 25, 26, 27, 28  # margin m, margin per speed s, wall margin m, cap m
RP_BRAKE = 29  # emergency brake per wheel, N.m
RP_TAIL, RP_TSTEP = 30, 31  # tail frames, judged every tstep
RP_ALPHA, RP_BETA, RP_GAMMA = 32, 33, 34  # Eq. 5 weights
RP_REPX, RP_REPY, RP_PREVX, RP_PREVY = 35, 36, 37, 38  # unit repulsion, unit previous output
RP_VMAX, RP_WC, RP_DGOAL = 39, 40, 41  # v_max m/s, clearance weight, goal distance now m
RP_PRX, RP_PRY = 42, 43  # last reference with a direction, m/s (NaN: none), brake trigger
RP_D0 = 44  # measured steering angle now, rad (front_steer)
RP_WXMIN, RP_WXMAX, RP_WYMIN, RP_WYMAX = 45, 46, 47, 48  # walls, m (front_steer: body yaws)
# differential plant's yaw model (NaN: none): yaw acceleration per N.m of turn torque per
# wheel (rad/s^2/N.m), decay (1/s), friction (rad/s^2), per N.m of brake per wheel (rad/s^2/N.m)
RP_YB, RP_YA, RP_YC, RP_YK = 49, 50, 51, 52
RP_W0, RP_HG = 53, 54  # differential: yaw rate the heading law measures now rad/s; held goal rad
RP_REAR = 55  # front_steer: 1 when the drive moves the rear axle (speed u = v cos(beta))
RP_LAG, RP_SRATE = 56, 57  # 1: the servo is a first-order lag clipped at SRATE rad/s (inf: none)
RP_YS = 58  # differential: yaw rate below which the friction grows linearly, rad/s (0: a sign)
RP_SAFE = 59  # 1: S is the displacement along the repulsion per second over v_max; 0: its cosine
RP_COUNT = 60

# Rollout result columns (rollout.OUTPUTS).
RO_FV, RO_FC, RO_NC, RO_MS, RO_RF, RO_XE, RO_YE, RO_VE, RO_FU, RO_FIT = range(10)
RO_COUNT = 10

#: Base of the graded fitness of infeasible rollout candidates.
INFEASIBLE = -1e6


# =============================================================================== frame
@_jit
def reference_push(buffer, count, weights, vx, vy):
    """Eq. 12: push ``(vx, vy)`` (m/s) into ``buffer`` (M, 2), newest first; the average.

    Returns ``(rx, ry, count)``: the weighted mean over the ``count`` stored
    samples with the first ``count`` weights renormalised, m/s, and the new count.
    """
    m = buffer.shape[0]
    for i in range(m - 1, 0, -1):
        buffer[i, 0] = buffer[i - 1, 0]
        buffer[i, 1] = buffer[i - 1, 1]
    buffer[0, 0] = vx
    buffer[0, 1] = vy
    count = min(count + 1, m)
    sx = 0.0
    sy = 0.0
    sw = 0.0
    for i in range(count):
        sx += weights[i] * buffer[i, 0]
        sy += weights[i] * buffer[i, 1]
        sw += weights[i]
    return sx / sw, sy / sw, count


@_jit_inline
def pid_core(
    h, tf, umax, umin, aw, adapt, eta_p, eta_i, eta_d, lo_p, lo_i, lo_d, hi_p, hi_i, hi_d, e_s,
    kp, ki, kd, i_old, d_old, e_old, r_old, sat_old, phi_e, phi_i, phi_d,
    r, v, sens,
):  # fmt: skip
    """The arithmetic of :func:`speed_step` on scalars (configuration, state, inputs).

    The configuration comes in the ``SP_*`` order, the state in the ``PS_*``
    order up to ``PS_PHI + 2``; returns ``(u, saturated, ea)`` and the new
    state ``kp, ki, kd, I, D, E, R, SAT, phi_e, phi_i, phi_d, DI``.  The
    rollout calls it with its state in locals; :func:`speed_step` with the
    state in its array.
    """
    ea = math.nan
    if not math.isnan(r_old):
        ea = r_old - v
        if adapt != 0.0 and sat_old == 0.0:
            g = (ea / (e_s * e_s)) * (-sens)
            kp = min(max(kp - eta_p * (g * phi_e), lo_p), hi_p)
            ki = min(max(ki - eta_i * (g * phi_i), lo_i), hi_i)
            kd = min(max(kd - eta_d * (g * phi_d), lo_d), hi_d)
    e = r - v
    d = (tf * d_old + (e - e_old)) / (tf + h)
    i_new = i_old + h * e
    u_raw = kp * e + ki * i_new + kd * d
    if aw != 0.0 and ((u_raw > umax and e > 0.0) or (u_raw < umin and e < 0.0)):
        i_new = i_old
        u_raw = kp * e + ki * i_new + kd * d
    u = min(max(u_raw, umin), umax)
    saturated = u != u_raw
    sat = 1.0 if saturated else 0.0
    return u, saturated, ea, kp, ki, kd, i_new, d, e, r, sat, e, i_new, d, i_new - i_old


@_jit
def speed_step(sp, ps, r, v, sens):
    """One step of the speed PID: the MIT-rule gain step, then the PID; ``ps`` in place.

    Parameters
    ----------
    sp : float64 array (SP_COUNT,)
        Packed :class:`~gaavoid_cosim.controllers.speed.SpeedConfig`.
    ps : float64 array (PS_COUNT,)
        PID state, updated.
    r : float
        Set point ``|v_ref|``, m/s.
    v : float
        Measured speed, m/s.
    sens : float
        Plant sensitivity ``dv_t / du_{t-1}``, (m/s)/(N.m) (used when adapting).

    Returns
    -------
    u : float
        Limited total torque, N.m.
    saturated : bool
        The unlimited output was beyond a limit.
    ea : float
        ``|v_ref,t-1| - v_t``, m/s (NaN at the first step).

    Notes
    -----
    The arithmetic is :func:`pid_core`'s.
    """
    u, saturated, ea, kp, ki, kd, i, d, e, rr, sat, p_e, p_i, p_d, di = pid_core(
        sp[SP_H], sp[SP_TF], sp[SP_UMAX], sp[SP_UMIN], sp[SP_AW], sp[SP_ADAPT],
        sp[SP_ETA], sp[SP_ETA + 1], sp[SP_ETA + 2], sp[SP_LO], sp[SP_LO + 1], sp[SP_LO + 2],
        sp[SP_HI], sp[SP_HI + 1], sp[SP_HI + 2], sp[SP_ES],
        ps[PS_KP], ps[PS_KI], ps[PS_KD], ps[PS_I], ps[PS_D], ps[PS_E], ps[PS_R], ps[PS_SAT],
        ps[PS_PHI], ps[PS_PHI + 1], ps[PS_PHI + 2],
        r, v, sens,
    )  # fmt: skip
    ps[PS_KP] = kp
    ps[PS_KI] = ki
    ps[PS_KD] = kd
    ps[PS_DI] = di
    ps[PS_I] = i
    ps[PS_D] = d
    ps[PS_PHI] = p_e
    ps[PS_PHI + 1] = p_i
    ps[PS_PHI + 2] = p_d
    ps[PS_E] = e
    ps[PS_R] = rr
    ps[PS_SAT] = sat
    return u, saturated, ea


@_jit_inline
def override_core(u, u_applied, sat, integral, phi_i, di):
    """The arithmetic of :func:`speed_override` on scalars.

    Returns ``(differs, sat, integral, phi_i, di)`` (state as in ``PS_*``).
    """
    gap = u - u_applied
    if abs(gap) <= 1e-9 * max(1.0, abs(u)):
        return False, sat, integral, phi_i, di
    sat = 1.0
    if di != 0.0 and math.copysign(1.0, di) == math.copysign(1.0, gap):
        integral -= di
        phi_i = integral
        di = 0.0
    return True, sat, integral, phi_i, di


@_jit
def speed_override(ps, u, u_applied):
    """The torque applied differs from the command ``u``: no gain step, undo a pushing integration.

    ``u`` and ``u_applied`` are total torques, N.m; ``ps`` is updated.  Returns
    True when they differ (beyond 1e-9 relative).  The arithmetic is
    :func:`override_core`'s.
    """
    differs, sat, integral, phi_i, di = override_core(
        u, u_applied, ps[PS_SAT], ps[PS_I], ps[PS_PHI + 1], ps[PS_DI]
    )
    if differs:
        ps[PS_SAT] = sat
        ps[PS_I] = integral
        ps[PS_PHI + 1] = phi_i
        ps[PS_DI] = di
    return differs


#: Below this square of its argument a series ``1 + x^2 P(x^2)`` (|P| <= 1/3 here) rounds
#: to exactly 1.0 (``|x^2 P| < 2^-54``, under half an ulp of 1 either side), so the
#: series' value is its argument times 1.0: returned at once, which also spares the
#: subnormal products of a course error that has decayed toward 0.
_TINY = 2.0**-54


@_jit
def _atan2(y, x):
    """``atan2(y, x)``; a series when ``|y| <= 0.1 x`` (error below 1e-17), else libm."""
    if x > 0.0 and abs(y) <= 0.1 * x:
        t = y / x
        t2 = t * t
        if t2 < _TINY:  # the series below is t * 1.0 exactly (and slow on subnormals)
            return t
        return t * (
            1.0
            + t2
            * (
                -1.0 / 3.0
                + t2
                * (
                    1.0 / 5.0
                    + t2
                    * (
                        -1.0 / 7.0
                        + t2
                        * (1.0 / 9.0 + t2 * (-1.0 / 11.0 + t2 * (1.0 / 13.0 + t2 * (-1.0 / 15.0))))
                    )
                )
            )
        )
    return math.atan2(y, x)


@_jit
def course_error(ux, uy, vrx, vry):
    """Signed angle from the course direction ``(ux, uy)`` to ``(vrx, vry)``, rad, in [-pi, pi]."""
    return _atan2(ux * vry - uy * vrx, ux * vrx + uy * vry)


@_jit
def _wrap(a):
    """``a`` (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit_inline
def steer_core(
    thr, kb, bmax, vmin, creep, trig, kind, lever, smax, betamax,
    vrx, vry, r, course, ux, uy, psi, v, held, prx, pry,
):  # fmt: skip
    """The arithmetic of :func:`steer_step` on scalars: the configuration in the ``ST_*`` order."""
    if r < vmin:
        return held, False, 0.0, 0.0, True, False
    err = course_error(ux, uy, vrx, vry)
    if trig == 0.0:
        braking = abs(err) > thr
    elif math.isnan(prx):
        braking = False
    else:
        braking = abs(course_error(prx, pry, vrx, vry)) > thr
    brake = min(kb * abs(v), bmax) if braking else 0.0
    cut = braking and abs(v) >= creep
    if kind == 0.0:
        return course + err - psi, braking, brake, err, False, cut
    e = _wrap(course + err - psi)
    if lever == 0.0:  # the course does not follow the steering: steer by the yaw error
        delta = e
    elif abs(e) < betamax:
        delta = math.atan(math.tan(e) / lever)
    else:
        delta = math.copysign(smax, e)
    return min(max(delta, -smax), smax), braking, brake, err, False, cut


@_jit
def steer_step(stp, vrx, vry, r, course, ux, uy, psi, v, held, prx, pry):
    """Steering command of one frame with the brake rule.

    Parameters
    ----------
    stp : float64 array (ST_COUNT,)
        Packed :class:`~gaavoid_cosim.controllers.steering.SteeringConfig`
        with the plant's kinematic class.
    vrx, vry : float
        Smoothed reference velocity, m/s; ``r`` its magnitude.
    course : float
        Measured course, rad; ``(ux, uy)`` its unit vector.
    psi : float
        Body yaw, rad.
    v : float
        Speed, m/s.
    held : float
        The command to hold when the reference has no direction, rad.
    prx, pry : float
        The previous frame's reference velocity with a direction, m/s (NaN:
        none); only the trigger ``reference_turn`` reads it.

    Returns
    -------
    delta_cmd : float
        Steering command, rad: ``all_wheel_steer`` ``chi* - psi``;
        ``front_steer`` the steering whose side slip is ``e = chi* - psi``
        (wrapped) while ``|e|`` is below the largest side slip, else full lock
        toward ``e``.
    braking : bool
        The brake rule fires: trigger ``course_error`` ``|chi* - chi| >
        threshold``; ``reference_turn`` the reference direction turned by more
        than the threshold since the previous frame.
    brake : float
        Steering brake per wheel, N.m.
    err : float
        Course change still needed, rad (0 when holding).
    hold : bool
        The reference had no direction (``r < v_ref_min``): ``held`` is returned.
    cut : bool
        The drive is cut: ``braking`` and ``|v| >= creep_speed``.
    """
    return steer_core(
        stp[ST_THR], stp[ST_KB], stp[ST_BMAX], stp[ST_VMIN], stp[ST_CREEP], stp[ST_TRIG],
        stp[ST_KIND], stp[ST_LEVER], stp[ST_SMAX], stp[ST_BETAMAX],
        vrx, vry, r, course, ux, uy, psi, v, held, prx, pry,
    )  # fmt: skip


@_jit
def actuate(u, cut, steer_brake):
    """Merge the speed command ``u`` (total, N.m) and the steering brake (per wheel, N.m).

    Returns ``(drive, brake, u_applied)``: drive and brake torque per wheel
    (N.m, the drive cut when ``cut``, which :func:`steer_step` sets while the
    brake rule fires at or above the creep speed) and ``4 (drive - brake)``.
    """
    brake = max(max(max(-u, 0.0) / N_WHEELS, steer_brake), 0.0)
    drive = 0.0 if cut else max(max(u, 0.0) / N_WHEELS, 0.0)
    return drive, brake, N_WHEELS * (drive - brake)


# =============================================================================== plant model
@_jit
def _servo_z(z, q):
    """``asinh(q sinh(z))`` for ``0 < q < 1``; series when ``|z| <= 0.1`` (error below 1e-17)."""
    if abs(z) <= 0.1:
        z2 = z * z
        if z2 < _TINY:  # both series below are exactly 1.0 times their argument
            return q * z
        sh = z * (1.0 + z2 * (1.0 / 6.0 + z2 * (1.0 / 120.0 + z2 * (1.0 / 5040.0 + z2 / 362880.0))))
        y = q * sh
        y2 = y * y
        return y * (
            1.0 + y2 * (-1.0 / 6.0 + y2 * (3.0 / 40.0 + y2 * (-5.0 / 112.0 + y2 * (35.0 / 1152.0))))
        )
    return math.asinh(math.sinh(z) * q)


@_jit
def _small_sincos(a):
    """``(cos a, sin a)``; a series when ``|a| <= 0.08`` rad (error below 1e-15), else libm."""
    if abs(a) > 0.08:
        return math.cos(a), math.sin(a)
    a2 = a * a
    if a2 < _TINY:  # both series below give exactly (1, a)
        return 1.0, a
    s = a * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0))))
    c = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0)))
    return c, s


@_jit
def plant_constants(p):
    """Constants of :func:`plant_frame` from the packed problem ``p``, once per batch.

    ``(h, q, dq, f_per_tau, froll, bv, wt, servo_q, wh, lag, srate, tau)``:
    frame period (s), ``exp(-b_v h / m_eff)``, ``(1 - q) m_eff / b_v`` (s),
    ``4 / r_w`` (1/m), rolling force (N), ``b_v`` (N.s/m), ``w_max tau``
    (rad), ``exp(-h / tau)``, ``w_max h`` (rad), 1.0 when the servo is a
    clipped first-order lag, its rate clip (rad/s, inf: none) and ``tau`` (s).
    """
    h = p[RP_H]
    meff = p[RP_MEFF]
    bv = p[RP_BV]
    q = math.exp(-bv / meff * h)
    return (
        h,
        q,
        (1.0 - q) * meff / bv,
        N_WHEELS / p[RP_RW],
        p[RP_FROLL],
        bv,
        p[RP_WMAX] * p[RP_TAU],
        math.exp(-h / p[RP_TAU]),
        p[RP_WMAX] * h,
        p[RP_LAG],
        p[RP_SRATE],
        p[RP_TAU],
    )


@_jit
def plant_frame(pc, v, drive, brake, es):
    """The reference plant over one frame with held inputs, in closed form.

    Speed: ``m_eff v' = 4 drive / r_w - 4 brake / r_w - c_rr m g - b_v v``
    (the ``tanh`` sign taken as 1), stopped at 0.  Steering error ``es``
    (command minus angle, rad) under ``delta' = w_max tanh(e / (w_max tau))``:
    ``sinh(e(t) / (w_max tau)) = sinh(e_0 / (w_max tau)) exp(-t / tau)``; a
    servo that is a first-order lag clipped at the rate ``srate``
    (``delta' = clip(e / tau, +-srate)``): the error falls at ``srate``
    while above ``srate tau``, then decays as ``exp(-t / tau)``.

    Parameters
    ----------
    pc : tuple
        :func:`plant_constants`.
    v : float
        Speed, m/s.
    drive, brake : float
        Torque per wheel, N.m.
    es : float
        Steering error at the start of the frame, rad.

    Returns
    -------
    v : float
        Speed at the end of the frame, m/s.
    dist : float
        Distance travelled, m.
    turn : float
        Change of the steering angle (= of the course), rad.
    """
    h, q, dq, f_per_tau, froll, bv, wt, servo_q, wh, lag, srate, tau = pc
    vinf = (f_per_tau * drive - (f_per_tau * brake + froll)) / bv
    vlin = vinf + (v - vinf) * q
    if vlin < 0.0:
        dist = 0.5 * v * (h * v / (v - vlin))
        v_new = 0.0
    else:
        dist = vinf * h + (v - vinf) * dq
        v_new = vlin
    if lag != 0.0:
        lin = srate * tau  # inf without a rate clip
        a = abs(es)
        if a <= lin:
            e1 = es * servo_q
        else:
            t1 = (a - lin) / srate
            if t1 >= h:
                e1 = es - math.copysign(srate * h, es)
            else:
                e1 = math.copysign(lin, es) * math.exp(-(h - t1) / tau)
        return v_new, dist, es - e1
    z0 = es / wt
    if abs(z0) > 20.0:
        e1 = es - math.copysign(wh, es)
    else:
        e1 = wt * _servo_z(z0, servo_q)
    return v_new, dist, es - e1


@_jit
def yaw_constants(p):
    """Constants of :func:`yaw_frame` from the packed problem ``p``: ``(h, A, B, C, K, w_s)``.

    Frame period (s), yaw decay (1/s), yaw acceleration per N.m of turn torque
    per wheel (rad/s^2 per N.m), yaw friction (rad/s^2), its growth per N.m
    of brake per wheel (rad/s^2 per N.m) and the yaw rate below which the
    friction grows linearly (rad/s, 0: a sign); NaN when the problem has no yaw model.
    """
    return p[RP_H], p[RP_YA], p[RP_YB], p[RP_YC], p[RP_YK], p[RP_YS]


@_jit
def _yaw_piece(w, winf, a, t):
    """``w(t)`` and the heading change over ``t`` of ``w' = -a (w - winf)`` from ``w``."""
    em = -math.expm1(-a * t)  # 1 - exp(-a t)
    return winf + (w - winf) * (1.0 - em), winf * t + (w - winf) * em / a


@_jit
def yaw_frame(yc, w, turn, brake):
    """A differential plant's yaw over one frame with held inputs, in closed form.

    ``w' = B turn - A w - (C + K brake) sgn(w)``: the torque difference
    ``turn`` (N.m per wheel, positive counter-clockwise) against a viscous
    and a Coulomb loss, which the brake (N.m per wheel) raises.  With
    ``w_s = 0`` the sign is sharp: at rest (``w = 0``) the body stays put
    while ``|B turn| <= C + K brake``, and a yaw rate that reaches 0 within
    the frame stops there and goes on from rest.  With ``w_s > 0`` the
    Coulomb loss grows linearly below ``|w| = w_s``, ``(C + K brake)
    clip(w / w_s, -1, 1)`` (a plant's smoothed sign): each region is linear
    and solved in closed form, the frame split where the rate crosses ``+-w_s``.

    Parameters
    ----------
    yc : tuple
        :func:`yaw_constants`.
    w : float
        Yaw rate at the start of the frame, rad/s.
    turn, brake : float
        Torque difference and brake per wheel, N.m.

    Returns
    -------
    w : float
        Yaw rate at the end of the frame, rad/s.
    dpsi : float
        Heading change over the frame, rad.
    """
    h, a, b, c, k, ws = yc
    d = b * turn
    f = c + k * brake
    left = h
    dpsi = 0.0
    if ws > 0.0:
        return _yaw_smooth(a, d, f, ws, w, left)
    for _ in range(2):
        if abs(w) < 1e-12:
            if abs(d) <= f:
                return 0.0, dpsi
            sgn = 1.0 if d > 0.0 else -1.0
            w = 0.0
        else:
            sgn = 1.0 if w > 0.0 else -1.0
        winf = (d - sgn * f) / a
        w_end, turned = _yaw_piece(w, winf, a, left)
        if w != 0.0 and w_end * sgn < 0.0:  # the rate reaches 0 within the frame
            t0 = math.log((w - winf) / (-winf)) / a
            _, turned = _yaw_piece(w, winf, a, t0)
            dpsi += turned
            left -= t0
            w = 0.0
            continue
        return w_end, dpsi + turned
    return w, dpsi


@_jit
def _yaw_smooth(a, d, f, ws, w, left):
    """:func:`yaw_frame` with the friction linear below ``|w| = ws``: ``(w, dpsi)``."""
    al = a + f / ws  # the decay inside the linear region
    dpsi = 0.0
    # inside when below ws, or on the boundary and not moving out
    inner = abs(w) < ws or (
        abs(w) <= ws * (1.0 + 1e-12) and (d - a * w - math.copysign(f, w)) * w <= 0.0
    )
    for _ in range(4):
        if inner:
            winf = d / al
            w_end, turned = _yaw_piece(w, winf, al, left)
            if abs(w_end) > ws:  # leaves the linear region within the frame
                bnd = math.copysign(ws, winf)
                t0 = math.log((w - winf) / (bnd - winf)) / al
                _, turned = _yaw_piece(w, winf, al, t0)
                dpsi += turned
                left -= t0
                w = bnd
                inner = False
                continue
            return w_end, dpsi + turned
        sgn = 1.0 if w > 0.0 else -1.0
        winf = (d - sgn * f) / a
        w_end, turned = _yaw_piece(w, winf, a, left)
        if sgn * w_end < ws:  # enters the linear region within the frame
            bnd = sgn * ws
            t0 = math.log((w - winf) / (bnd - winf)) / a
            _, turned = _yaw_piece(w, winf, a, t0)
            dpsi += turned
            left -= t0
            w = bnd
            inner = True
            continue
        return w_end, dpsi + turned
    return w, dpsi


# =============================================================================== paper mode
@_jit
def _unit(x, y):
    """``(x, y) / |(x, y)|``, or zeros for the zero vector."""
    n = math.sqrt(x * x + y * y)
    if n > 0.0:
        return x / n, y / n
    return 0.0, 0.0


@_jit
def repulsion(px, py, obs_pos):
    """Eq. 1: ``R = sum_j (P_A - P_Oj) / |P_A - P_Oj|^3``, 1/m^2.

    An obstacle at the robot's centre adds nothing; a sum below 1e-9 of the
    summed contribution magnitudes (symmetric obstacles cancelling) is zero.
    """
    rx = 0.0
    ry = 0.0
    total = 0.0
    for j in range(obs_pos.shape[0]):
        dx = px - obs_pos[j, 0]
        dy = py - obs_pos[j, 1]
        n2 = dx * dx + dy * dy
        if n2 > 0.0:
            inv2 = 1.0 / n2
            s = inv2 / math.sqrt(n2)
            rx += s * dx
            ry += s * dy
            total += inv2
    if math.sqrt(rx * rx + ry * ry) <= 1e-9 * total:
        return 0.0, 0.0
    return rx, ry


@_jit
def paper_bind(
    position, goal, previous, has_previous, obs_pos, obs_vel, obs_rad, rep_pos, lo, hi, cfg
):  # fmt: skip
    """Per-decision constants of the paper mode.

    Parameters
    ----------
    position, goal, previous : float64 arrays (2,)
        Robot centre (m), goal (m), previous output (m/s, used when ``has_previous``).
    obs_pos, obs_vel : float64 arrays (n, 2); obs_rad : (n,)
        Perceived obstacles (the VO test), m, m/s, m.
    rep_pos : float64 array (k, 2)
        Centres of the obstacles that enter the repulsion ``R`` (Eq. 1), m;
        by default the same array as ``obs_pos``.
    lo, hi : float64 arrays (2,)
        Lowest and highest centre the footprint allows (walls less half size), m.
    cfg : float64 array (9,)
        ``alpha, beta, gamma, v_max, robot_radius, vo_horizon, wall_horizon,
        s_zero, safety_speed``: ``s_zero`` is the value of ``S`` when ``R = 0``
        (0 by default; 1; NaN for a literal 0/0); ``safety_speed`` 0 for the
        pure cosine ``S = R.v / (|R| |v|)``, 1 for ``S = R.v / (|R| v_max)``
        (the speed enters ``S`` as it enters ``G``).

    Returns
    -------
    consts : float64 array (10,)
        ``a_x, a_y, b_x, b_y`` (fitness ``v.a / |v| + v.b + f_0``), the four
        wall speed limits along +x, +y, -x, -y (m/s), ``vo_horizon`` (s),
        ``f_0`` (``alpha s_zero`` when ``R = 0``, else 0).
    obst : float64 array (n, 7)
        Per obstacle ``d_x, d_y`` (robot to obstacle, m), ``c = |d|^2 - (r + r_A)^2``
        (m^2), ``v_O`` (m/s), ``v_O . d`` (m^2/s) and ``|v_O|^2`` (m^2/s^2).
    """
    alpha = cfg[0]
    beta = cfg[1]
    gamma = cfg[2]
    vmax = cfg[3]
    r_a = cfg[4]
    wall_h = cfg[6]
    px = position[0]
    py = position[1]
    rx, ry = repulsion(px, py, rep_pos)
    ux, uy = _unit(rx, ry)
    speed_s = cfg[8] != 0.0
    if speed_s:  # alpha R.v / (|R| v_max): linear in v, part of b
        ax = 0.0
        ay = 0.0
    else:
        ax = alpha * ux
        ay = alpha * uy
    if has_previous:
        qx, qy = _unit(previous[0], previous[1])
        ax = ax + gamma * qx
        ay = ay + gamma * qy
    gx = goal[0] - px
    gy = goal[1] - py
    gn = math.hypot(gx, gy)
    consts = np.empty(10)
    consts[0] = ax
    consts[1] = ay
    if gn > 0.0:
        s = beta / (gn * vmax)
        consts[2] = gx * s
        consts[3] = gy * s
    else:
        consts[2] = 0.0
        consts[3] = 0.0
    if speed_s:
        consts[2] += alpha * ux / vmax
        consts[3] += alpha * uy / vmax
    consts[9] = alpha * cfg[7] if ux == 0.0 and uy == 0.0 and cfg[7] != 0.0 else 0.0
    gaps = (
        max(hi[0] - px, 0.0),
        max(hi[1] - py, 0.0),
        max(px - lo[0], 0.0),
        max(py - lo[1], 0.0),
    )
    tiny = 5e-324
    for i in range(4):
        if wall_h > 0.0:
            consts[4 + i] = max(gaps[i] / wall_h, tiny)
        else:
            consts[4 + i] = math.inf if gaps[i] > 0.0 else tiny
    consts[8] = cfg[5]
    n = obs_pos.shape[0]
    obst = np.empty((n, 7))
    for j in range(n):
        dx = obs_pos[j, 0] - px
        dy = obs_pos[j, 1] - py
        rad = obs_rad[j] + r_a
        vx = obs_vel[j, 0]
        vy = obs_vel[j, 1]
        obst[j, 0] = dx
        obst[j, 1] = dy
        obst[j, 2] = dx * dx + dy * dy - rad * rad
        obst[j, 3] = vx
        obst[j, 4] = vy
        obst[j, 5] = vx * dx + vy * dy
        obst[j, 6] = vx * vx + vy * vy
    return consts, obst


@_jit
def _paper_one(vx, vy, consts, obst):
    """Fitness of one candidate (m/s); ``-inf`` when infeasible."""
    nrm2 = vx * vx + vy * vy
    if vx >= consts[4] or vy >= consts[5] or -vx >= consts[6] or -vy >= consts[7]:
        return -math.inf
    horizon = consts[8]
    for j in range(obst.shape[0]):
        dx = obst[j, 0]
        dy = obst[j, 1]
        c = obst[j, 2]
        if c <= 0.0:  # overlapping: only strictly separating velocities leave the VO
            if (vx - obst[j, 3]) * dx + (vy - obst[j, 4]) * dy >= 0.0:
                return -math.inf
            continue
        dw = (vx * dx + vy * dy) - obst[j, 5]  # (v - v_O) . d
        ww = (-2.0 * (vx * obst[j, 3] + vy * obst[j, 4]) + obst[j, 6]) + nrm2  # |v - v_O|^2
        disc = dw * dw - ww * c
        # with c > 0 and disc >= 0, dw <= 0 gives a root <= 0: never inside
        if disc >= 0.0 and c <= horizon * (dw + math.sqrt(disc)):
            return -math.inf
    f = (vx * consts[0] + vy * consts[1]) / max(math.sqrt(nrm2), 1e-300) + (
        vx * consts[2] + vy * consts[3]
    )
    if consts[9] != 0.0:  # S = s_zero where R = 0 (NaN included)
        f = f + consts[9]
    return f


@_jit
def paper_evaluate(cand, consts, obst, fit, feas):
    """Eq. 5 fitness and feasibility of each candidate row (m/s) into ``fit``, ``feas``."""
    for k in range(cand.shape[0]):
        f = _paper_one(cand[k, 0], cand[k, 1], consts, obst)
        fit[k] = f
        feas[k] = f != -math.inf


# =============================================================================== rollout
@_jit
def _sdf(dx, dy, cpsi, spsi, fa, fb, rad):
    """Signed distance (m) from a rectangle (half sizes ``fa`` along ``psi``, ``fb``) to a disk.

    ``(dx, dy)`` is the disk centre relative to the rectangle's, m; ``rad`` its radius.
    """
    lx = cpsi * dx + spsi * dy
    ly = -spsi * dx + cpsi * dy
    qx = abs(lx) - fa
    qy = abs(ly) - fb
    ox = max(qx, 0.0)
    oy = max(qy, 0.0)
    return math.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0) - rad


@_jit
def footprint_clearance(px, py, psi, fa, fb, obs_pos, obs_rad, shrink):
    """Per obstacle: the footprint's clearance now less ``shrink``, at least 0, m.

    The footprint is centred at ``(px, py)`` (m), yawed ``psi`` (rad), half
    sizes ``fa``, ``fb`` (m); obstacles are disks ``obs_pos`` (n, 2), ``obs_rad`` (n,).
    """
    c = math.cos(psi)
    s = math.sin(psi)
    out = np.empty(obs_pos.shape[0])
    for i in range(obs_pos.shape[0]):
        d = _sdf(obs_pos[i, 0] - px, obs_pos[i, 1] - py, c, s, fa, fb, obs_rad[i])
        out[i] = max(d - shrink, 0.0)
    return out


# Raw numbers of one decision handed to rollout_pack, in this order.
RW_X, RW_Y, RW_V, RW_CHI, RW_PSI, RW_DC, RW_SENS = 0, 1, 2, 3, 4, 5, 6  # robot, loop
RW_GX, RW_GY, RW_GHX, RW_GHY = 7, 8, 9, 10  # goal box, m
RW_XMIN, RW_XMAX, RW_YMIN, RW_YMAX = 11, 12, 13, 14  # walls, m
RW_FA, RW_FB = 15, 16  # footprint half sizes, m
RW_PREVX, RW_PREVY, RW_HAS_PREV = 17, 18, 19  # previous output, m/s
RW_SHRINK, RW_WALL_MARGIN = 20, 21  # margin shrink, wall margin, m
RW_PRX, RW_PRY, RW_DELTA = 22, 23, 24  # last reference with a direction m/s, steering rad
RW_W0, RW_HG = 25, 26  # differential: measured yaw rate rad/s, held heading goal rad (NaN: none)
RW_COUNT = 27


@_jit
def rollout_pack(static, raw, obs_pos, obs_rad):
    """The packed problem ``p`` (RP_*) and obstacle table of one decision.

    Parameters
    ----------
    static : float64 array (RP_COUNT,)
        The entries fixed by the configuration (plant model, margins, weights).
    raw : float64 array (RW_COUNT,)
        The decision's numbers (RW_* layout): robot now, loop, goal box,
        walls, footprint, previous output, margin settings.
    obs_pos, obs_rad : float64 arrays (n, 2), (n,)
        Perceived obstacles now, m.

    Returns
    -------
    p : float64 array (RP_COUNT,)
    otab : float64 array (n, 2)
        Radius and the largest margin each obstacle may ask (clearance now
        less the shrink, at least 0), m.
    """
    p = static.copy()
    px = raw[RW_X]
    py = raw[RW_Y]
    psi = raw[RW_PSI]
    fa = raw[RW_FA]
    fb = raw[RW_FB]
    cp = abs(math.cos(psi))
    sn = abs(math.sin(psi))
    ex = fa * cp + fb * sn
    ey = fa * sn + fb * cp
    p[RP_X0] = px
    p[RP_Y0] = py
    p[RP_V0] = max(raw[RW_V], 0.0)
    p[RP_CHI0] = raw[RW_CHI]
    p[RP_PSI] = psi
    p[RP_DC0] = raw[RW_DC]
    p[RP_SENS] = raw[RW_SENS]
    gx = raw[RW_GX]
    gy = raw[RW_GY]
    p[RP_GX] = gx
    p[RP_GY] = gy
    p[RP_GHX] = raw[RW_GHX]
    p[RP_GHY] = raw[RW_GHY]
    xlo = raw[RW_XMIN] + ex
    xhi = raw[RW_XMAX] - ex
    ylo = raw[RW_YMIN] + ey
    yhi = raw[RW_YMAX] - ey
    p[RP_XLO] = xlo
    p[RP_XHI] = xhi
    p[RP_YLO] = ylo
    p[RP_YHI] = yhi
    p[RP_FA] = fa
    p[RP_FB] = fb
    p[RP_CIRC] = math.hypot(fa, fb)
    rx, ry = repulsion(px, py, obs_pos)
    p[RP_REPX], p[RP_REPY] = _unit(rx, ry)
    if raw[RW_HAS_PREV] != 0.0:
        p[RP_PREVX], p[RP_PREVY] = _unit(raw[RW_PREVX], raw[RW_PREVY])
    else:
        p[RP_PREVX] = 0.0
        p[RP_PREVY] = 0.0
    p[RP_DGOAL] = math.hypot(gx - px, gy - py)
    p[RP_PRX] = raw[RW_PRX]
    p[RP_PRY] = raw[RW_PRY]
    p[RP_D0] = raw[RW_DELTA]
    p[RP_WXMIN] = raw[RW_XMIN]
    p[RP_WXMAX] = raw[RW_XMAX]
    p[RP_WYMIN] = raw[RW_YMIN]
    p[RP_WYMAX] = raw[RW_YMAX]
    p[RP_W0] = raw[RW_W0]
    p[RP_HG] = raw[RW_HG]
    # a margin never asks for more clearance than the robot has now (less a shrink)
    shrink = raw[RW_SHRINK]
    wall_now = min(min(px - xlo, xhi - px), min(py - ylo, yhi - py))
    p[RP_WM] = min(raw[RW_WALL_MARGIN], max(wall_now - shrink, 0.0))
    n = obs_pos.shape[0]
    otab = np.empty((n, 2))
    otab[:, 0] = obs_rad
    otab[:, 1] = footprint_clearance(px, py, psi, fa, fb, obs_pos, obs_rad, shrink)
    return p, otab


@_jit_inline
def _judge(p, x, y, v, opos, jo, otab, cpsi, spsi, total, frame, fv, fc, nc, ms, yaws):
    """Walls and obstacles at one judged frame (obstacle centres ``opos[jo]``).

    ``fv, fc, nc, ms`` (first violation, first contact, contact frames, min
    slack) are returned updated; ``yaws``: the footprint's yaw ``(cpsi,
    spsi)`` is this frame's, so its extents toward the walls are taken from
    it (else the decision's, packed).
    """
    if yaws:
        ex = p[RP_FA] * abs(cpsi) + p[RP_FB] * abs(spsi)
        ey = p[RP_FA] * abs(spsi) + p[RP_FB] * abs(cpsi)
        wall = min(
            min(x - (p[RP_WXMIN] + ex), (p[RP_WXMAX] - ex) - x),
            min(y - (p[RP_WYMIN] + ey), (p[RP_WYMAX] - ey) - y),
        )
    else:
        wall = min(min(x - p[RP_XLO], p[RP_XHI] - x), min(y - p[RP_YLO], p[RP_YHI] - y))
    slack = wall - p[RP_WM]
    contact = wall < 0.0
    m = p[RP_M0] + p[RP_KV] * v
    reach = p[RP_CIRC] + m + p[RP_CAP]
    fa = p[RP_FA]
    fb = p[RP_FB]
    for i in range(otab.shape[0]):
        rad = otab[i, 0]
        dx = opos[jo, i, 0] - x
        dy = opos[jo, i, 1] - y
        lim = rad + reach
        if dx * dx + dy * dy > lim * lim:
            continue
        sdf = _sdf(dx, dy, cpsi, spsi, fa, fb, rad)
        if sdf <= 0.0:
            contact = True
        mi = min(m, otab[i, 1])
        if sdf - mi < slack:
            slack = sdf - mi
    if slack < 0.0 and fv > total:
        fv = frame
    if contact:
        if fc > total:
            fc = frame
        nc += 1.0
    if slack < ms:
        ms = slack
    return fv, fc, nc, ms


# One candidate's rollout state (scratch vector of _horizon, _tail, _finish).
S_X, S_Y, S_V, S_CHI, S_UX, S_UY = 0, 1, 2, 3, 4, 5  # plant: m, m, m/s, rad, course unit
S_LDC, S_PRX, S_PRY, S_PSI, S_DL = 6, 7, 8, 9, 10  # last command; brake trigger; a car's yaw, delta
S_FV, S_FC, S_NC, S_MS = 11, 12, 13, 14  # first violation, first contact, contact frames, slack
S_REACHED, S_USED, S_ALIVE, S_SWITCHED = 15, 16, 17, 18  # goal frame, frames used, flags
S_C2X, S_C2Y = 19, 20  # the plan's command after the switch, m/s
S_W, S_WM, S_HG = 21, 22, 23  # differential: yaw rate, the law's measured rate rad/s; goal rad
S_COUNT = 24

# Constants of one batch (_rollout_constants).
C_CPSI, C_SPSI, C_TOGO0 = 0, 1, 2
C_COUNT = 3


@_jit
def _rollout_constants(p):
    """``(cos psi, sin psi, time to go now)`` of the packed problem, once per batch."""
    cst = np.empty(C_COUNT)
    psi = p[RP_PSI]
    cst[C_CPSI] = math.cos(psi)
    cst[C_SPSI] = math.sin(psi)
    x0 = p[RP_X0]
    y0 = p[RP_Y0]
    chi0 = p[RP_CHI0]
    a0 = 0.0
    if p[RP_DGOAL] > 0.0:
        g0x = p[RP_GX] - x0
        g0y = p[RP_GY] - y0
        c0 = math.cos(chi0)
        s0 = math.sin(chi0)
        a0 = abs(math.atan2(c0 * g0y - s0 * g0x, c0 * g0x + s0 * g0y))
    cst[C_TOGO0] = p[RP_DGOAL] / p[RP_VMAX] + a0 / p[RP_WMAX]
    return cst


@_jit
def _unicycle(stp, p):
    """A differential plant with a yaw model: the rollout predicts it as a unicycle."""
    return stp[ST_DIFF] != 0.0 and not math.isnan(p[RP_YB])


@_jit
def _start(s, ps, p, ps0, n_h):
    """Fill a candidate's state ``s`` and PID state ``ps`` with the robot and the loop now.

    ``n_h``: horizon frames (frame indices above horizon plus tail mean none).
    """
    big = float(n_h + int(p[RP_TAIL]) + 1)
    chi0 = p[RP_CHI0]
    s[S_X] = p[RP_X0]
    s[S_Y] = p[RP_Y0]
    s[S_V] = p[RP_V0]
    s[S_CHI] = chi0
    s[S_UX] = math.cos(chi0)
    s[S_UY] = math.sin(chi0)
    s[S_LDC] = p[RP_DC0]
    s[S_PRX] = p[RP_PRX]
    s[S_PRY] = p[RP_PRY]
    s[S_PSI] = p[RP_PSI]
    s[S_DL] = p[RP_D0]
    s[S_NC] = 0.0
    s[S_MS] = p[RP_CAP]
    s[S_USED] = 0.0
    s[S_ALIVE] = 1.0
    s[S_SWITCHED] = 0.0
    s[S_C2X] = 0.0
    s[S_C2Y] = 0.0
    s[S_W] = p[RP_W0]
    s[S_WM] = p[RP_W0]
    s[S_HG] = p[RP_HG]
    s[S_FV] = big
    s[S_FC] = big
    s[S_REACHED] = big
    for i in range(PS_COUNT):
        ps[i] = ps0[i]


@_jit
def _horizon(
    s, ps, cx, cy, j0, fork, ref_a, ref_b, ref_s, p, sp, stp, pc, cst, opos, otab,
    brake_mode, full, traj, k,
):  # fmt: skip
    """Frames ``j0 ..`` of the horizon for one candidate ``(cx, cy)``, state ``s`` and ``ps``.

    With ``fork``, stop at the start of the frame where the plan switches
    (the first ``ref_s[j] > 0``) and return that frame; else (or when the
    candidate stops first, or there is no switch) return -1.  ``traj``
    (empty: none) receives row ``k``.
    """
    n_h = ref_a.shape[0]
    total = n_h + int(p[RP_TAIL])
    psi = p[RP_PSI]
    cpsi = cst[C_CPSI]
    spsi = cst[C_SPSI]
    chi0 = p[RP_CHI0]
    sens = p[RP_SENS]
    gx = p[RP_GX]
    gy = p[RP_GY]
    ghx = p[RP_GHX]
    ghy = p[RP_GHY]
    vmax = p[RP_VMAX]
    car = stp[ST_KIND] != 0.0
    rear = car and p[RP_REAR] == 1.0
    u = 0.0
    uni = _unicycle(stp, p)
    yc = yaw_constants(p)
    h = p[RP_H]
    kyaw, dyaw, tmax = stp[ST_KYAW], stp[ST_DYAW], stp[ST_TMAX]
    lever = stp[ST_LEVER]
    wheelbase = stp[ST_L]
    smax = stp[ST_SMAX]
    want_traj = traj.shape[0] > 0
    has_seq = ref_s.shape[0] > 0
    xk = s[S_X]
    yk = s[S_Y]
    v = s[S_V]
    chi = s[S_CHI]
    ux = s[S_UX]
    uy = s[S_UY]
    ldc = s[S_LDC]
    prx = s[S_PRX]
    pry = s[S_PRY]
    psik = s[S_PSI]
    dl = s[S_DL]
    fv = s[S_FV]
    fc = s[S_FC]
    nc = s[S_NC]
    ms = s[S_MS]
    reached = s[S_REACHED]
    used = s[S_USED]
    alive = s[S_ALIVE] != 0.0
    switched = s[S_SWITCHED] != 0.0
    c2x = s[S_C2X]
    c2y = s[S_C2Y]
    wk = s[S_W]
    wm = s[S_WM]
    hg = s[S_HG]
    turn_t = 0.0
    # the speed PID's configuration and state, and the steering's configuration, in locals
    sp_h, sp_tf, sp_umax, sp_umin = sp[SP_H], sp[SP_TF], sp[SP_UMAX], sp[SP_UMIN]
    sp_aw, sp_adapt, sp_es = sp[SP_AW], sp[SP_ADAPT], sp[SP_ES]
    eta_p, eta_i, eta_d = sp[SP_ETA], sp[SP_ETA + 1], sp[SP_ETA + 2]
    lo_p, lo_i, lo_d = sp[SP_LO], sp[SP_LO + 1], sp[SP_LO + 2]
    hi_p, hi_i, hi_d = sp[SP_HI], sp[SP_HI + 1], sp[SP_HI + 2]
    kp, ki, kd = ps[PS_KP], ps[PS_KI], ps[PS_KD]
    pi_, pd_, pe_, pr_, psat = ps[PS_I], ps[PS_D], ps[PS_E], ps[PS_R], ps[PS_SAT]
    ph_e, ph_i, ph_d, pdi = ps[PS_PHI], ps[PS_PHI + 1], ps[PS_PHI + 2], ps[PS_DI]
    st_thr, st_kb, st_bmax, st_vmin = stp[ST_THR], stp[ST_KB], stp[ST_BMAX], stp[ST_VMIN]
    st_creep, st_trig, st_kind = stp[ST_CREEP], stp[ST_TRIG], stp[ST_KIND]
    st_betamax = stp[ST_BETAMAX]
    forked = -1
    j = j0
    while alive and j < n_h:
        ra = ref_a[j]
        rbx = ref_b[j, 0]
        rby = ref_b[j, 1]
        rs = ref_s[j] if has_seq else 0.0
        if rs > 0.0 and not switched:  # the plan turns toward the goal from where it is
            if fork:
                forked = j
                break
            switched = True
            dx = gx - xk
            dy = gy - yk
            dn = math.sqrt(dx * dx + dy * dy)
            if dn > 0.0:
                c2x = vmax * dx / dn
                c2y = vmax * dy / dn
        if brake_mode:
            drive = 0.0
            brk = p[RP_BRAKE]
            # the course held; a car holds its steering angle; a differential plant
            # gets no torque difference
            es = p[RP_D0] - dl if car else (0.0 if uni else chi0 - chi)
            turn_t = 0.0
        else:
            if rs > 0.0:
                vrx = (ra - rs) * cx + rs * c2x + rbx
                vry = (ra - rs) * cy + rs * c2y + rby
            else:
                vrx = ra * cx + rbx
                vry = ra * cy + rby
            r = math.sqrt(vrx * vrx + vry * vry)
            u, _, _, kp, ki, kd, pi_, pd_, pe_, pr_, psat, ph_e, ph_i, ph_d, pdi = pid_core(
                sp_h, sp_tf, sp_umax, sp_umin, sp_aw, sp_adapt, eta_p, eta_i, eta_d,
                lo_p, lo_i, lo_d, hi_p, hi_i, hi_d, sp_es,
                kp, ki, kd, pi_, pd_, pe_, pr_, psat, ph_e, ph_i, ph_d,
                r, v, sens,
            )  # fmt: skip
            held = ldc
            if car:
                if math.isnan(held):
                    held = dl
                dcmd, braking, brake_st, err, hold, cut = steer_core(
                    st_thr, st_kb, st_bmax, st_vmin, st_creep, st_trig, st_kind, lever, smax,
                    st_betamax, vrx, vry, r, chi, ux, uy, psik, v, held, prx, pry,
                )  # fmt: skip
                es = min(max(dcmd, -smax), smax) - dl
            elif uni:
                # the differential law: the heading error (held: toward the last goal)
                # becomes a torque difference, PD on the heading
                held = 0.0 if math.isnan(hg) else _wrap(hg - psik)
                dcmd, braking, brake_st, err, hold, cut = steer_core(
                    st_thr, st_kb, st_bmax, st_vmin, st_creep, st_trig, st_kind, lever, smax,
                    st_betamax, vrx, vry, r, chi, ux, uy, psik, v, held, prx, pry,
                )  # fmt: skip
                e_h = _wrap(dcmd)
                hg = psik + e_h
                turn_t = min(max(kyaw * e_h - dyaw * wm, -tmax), tmax)
                es = 0.0
            else:
                if math.isnan(held):
                    held = chi - psi
                dcmd, braking, brake_st, err, hold, cut = steer_core(
                    st_thr, st_kb, st_bmax, st_vmin, st_creep, st_trig, st_kind, lever, smax,
                    st_betamax, vrx, vry, r, chi, ux, uy, psi, v, held, prx, pry,
                )  # fmt: skip
                es = held + psi - chi if hold else err
            if not hold:
                prx = vrx
                pry = vry
            ldc = dcmd
            drive, brk, u_app = actuate(u, cut, brake_st)
            _, psat, pi_, ph_i, pdi = override_core(u, u_app, psat, pi_, ph_i, pdi)
        if car and rear:
            # the drive line moves the rear axle, at u = v cos(beta) along the heading
            tl = lever * math.tan(dl)
            u, dist, turn = plant_frame(pc, v / math.sqrt(1.0 + tl * tl), drive, brk, es)
        else:
            v, dist, turn = plant_frame(pc, v, drive, brk, es)
        if car:
            # kinematic bicycle: the servo moved the wheels by ``turn``; the body
            # yaws along the travelled distance with the mid-frame curvature
            d_old = dl
            d_mid = d_old + 0.5 * turn
            d_new = d_old + turn
            b_mid = math.atan(lever * math.tan(d_mid))
            if rear:  # the centre travels 1 / cos(beta) as far, and is that much faster
                dist = dist / math.cos(b_mid)
                tl = lever * math.tan(d_old + turn)
                v = u * math.sqrt(1.0 + tl * tl)
            dpsi = dist * math.cos(b_mid) * math.tan(d_mid) / wheelbase
            psi_old = psik
            c_mid = psi_old + 0.5 * dpsi + b_mid
            psi_new = psi_old + dpsi
            chi = psi_new + math.atan(lever * math.tan(d_new))
            xk = xk + dist * math.cos(c_mid)
            yk = yk + dist * math.sin(c_mid)
            dl = d_new
            psik = psi_new
            ux = math.cos(chi)
            uy = math.sin(chi)
            cps = math.cos(psi_new)
            sps = math.sin(psi_new)
        elif uni:
            # unicycle: the yaw rate follows the torque difference; the centre moves
            # along the heading, taken at the middle of the frame
            wk, dpsi = yaw_frame(yc, wk, turn_t, brk)
            c_mid = psik + 0.5 * dpsi
            xk = xk + dist * math.cos(c_mid)
            yk = yk + dist * math.sin(c_mid)
            psik = psik + dpsi
            chi = psik
            wm = dpsi / h
            ux = math.cos(chi)
            uy = math.sin(chi)
            cps = ux
            sps = uy
        else:
            ch, sh = _small_sincos(0.5 * turn)
            mx = ux * ch - uy * sh
            my = ux * sh + uy * ch
            xk = xk + dist * mx
            yk = yk + dist * my
            chi = chi + turn
            ux = mx * ch - my * sh
            uy = mx * sh + my * ch
            cps = cpsi
            sps = spsi
        if want_traj:
            traj[k, j, 0] = xk
            traj[k, j, 1] = yk
            traj[k, j, 2] = v
            traj[k, j, 3] = chi
        used = j + 1.0
        j += 1
        if abs(xk - gx) <= ghx and abs(yk - gy) <= ghy:
            reached = used
            alive = False
            break
        fv, fc, nc, ms = _judge(
            p, xk, yk, v, opos, j - 1, otab, cps, sps, total, used, fv, fc, nc, ms, car or uni
        )
        if not full and fv <= total:
            alive = False
    s[S_X] = xk
    s[S_Y] = yk
    s[S_V] = v
    s[S_CHI] = chi
    s[S_UX] = ux
    s[S_UY] = uy
    s[S_LDC] = ldc
    s[S_PRX] = prx
    s[S_PRY] = pry
    s[S_PSI] = psik
    s[S_DL] = dl
    s[S_FV] = fv
    s[S_FC] = fc
    s[S_NC] = nc
    s[S_MS] = ms
    s[S_REACHED] = reached
    s[S_USED] = used
    s[S_ALIVE] = 1.0 if alive else 0.0
    s[S_SWITCHED] = 1.0 if switched else 0.0
    s[S_C2X] = c2x
    s[S_C2Y] = c2y
    s[S_W] = wk
    s[S_WM] = wm
    s[S_HG] = hg
    ps[PS_KP] = kp
    ps[PS_KI] = ki
    ps[PS_KD] = kd
    ps[PS_I] = pi_
    ps[PS_D] = pd_
    ps[PS_E] = pe_
    ps[PS_R] = pr_
    ps[PS_SAT] = psat
    ps[PS_PHI] = ph_e
    ps[PS_PHI + 1] = ph_i
    ps[PS_PHI + 2] = ph_d
    ps[PS_DI] = pdi
    return forked


@_jit
def _tail(s, p, cst, opos, otab, n_h, car, full):
    """The tail of one candidate: straight on at its final speed and course (module doc)."""
    n_tail = int(p[RP_TAIL])
    t_step = max(int(p[RP_TSTEP]), 1)
    total = n_h + n_tail
    h = p[RP_H]
    gx = p[RP_GX]
    gy = p[RP_GY]
    ghx = p[RP_GHX]
    ghy = p[RP_GHY]
    xs = s[S_X]
    ys = s[S_Y]
    vs = s[S_V]
    uxs = s[S_UX]
    uys = s[S_UY]
    if car:
        cps = math.cos(s[S_PSI])
        sps = math.sin(s[S_PSI])
    else:
        cps = cst[C_CPSI]
        sps = cst[C_SPSI]
    fv = s[S_FV]
    fc = s[S_FC]
    nc = s[S_NC]
    ms = s[S_MS]
    alive = s[S_ALIVE] != 0.0
    step = t_step
    while step <= n_tail and alive:
        j = n_h + step - 1
        x = xs + vs * uxs * (step * h)
        y = ys + vs * uys * (step * h)
        if abs(x - gx) <= ghx and abs(y - gy) <= ghy:
            s[S_REACHED] = j + 1
            alive = False
            break
        nc0 = nc
        fv, fc, nc, ms = _judge(
            p, x, y, vs, opos, j, otab, cps, sps, total, j + 1.0, fv, fc, nc, ms, car
        )
        nc = nc0 + (nc - nc0) * t_step
        if not full and fv <= total:
            alive = False
        step += t_step
    s[S_FV] = fv
    s[S_FC] = fc
    s[S_NC] = nc
    s[S_MS] = ms
    s[S_ALIVE] = 1.0 if alive else 0.0


@_jit
def _finish(s, cx, cy, p, cst, n_h, o):
    """The result row ``o`` (rollout.OUTPUTS) of one candidate ``(cx, cy)`` from its state."""
    total = n_h + int(p[RP_TAIL])
    h = p[RP_H]
    cap = p[RP_CAP]
    gx = p[RP_GX]
    gy = p[RP_GY]
    vmax = p[RP_VMAX]
    wmax = p[RP_WMAX]
    fv = s[S_FV]
    ms = min(s[S_MS], cap)
    xe = s[S_X]
    ye = s[S_Y]
    ux = s[S_UX]
    uy = s[S_UY]
    reached = s[S_REACHED]
    used = s[S_USED]
    o[RO_FV] = fv
    o[RO_FC] = s[S_FC]
    o[RO_NC] = s[S_NC]
    o[RO_MS] = ms
    o[RO_RF] = reached
    o[RO_XE] = xe
    o[RO_YE] = ye
    o[RO_VE] = s[S_V]
    o[RO_FU] = used
    # fitness: trajectory S and G, the paper's C on the command, clearance term
    gdx = gx - xe
    gdy = gy - ye
    gdist = math.sqrt(gdx * gdx + gdy * gdy)
    a_end = 0.0
    if gdist > 0.0:
        a_end = abs(math.atan2(ux * gdy - uy * gdx, ux * gdx + uy * gdy))
    togo = 0.0 if reached <= n_h else gdist / vmax + a_end / wmax
    gterm = (cst[C_TOGO0] - togo) / (max(used, 1.0) * h)
    dx = xe - p[RP_X0]
    dy = ye - p[RP_Y0]
    dn = math.sqrt(dx * dx + dy * dy)
    if p[RP_SAFE] != 0.0:  # a rate, as G: standing scores 0, a slow motion little
        sterm = (dx * p[RP_REPX] + dy * p[RP_REPY]) / (max(used, 1.0) * h * vmax)
    else:  # the direction only: any motion against the repulsion scores -1
        sterm = (dx * p[RP_REPX] + dy * p[RP_REPY]) / dn if dn > 1e-9 else 0.0
    cn = math.sqrt(cx * cx + cy * cy)
    cterm = min(max((cx * p[RP_PREVX] + cy * p[RP_PREVY]) / cn, -1.0), 1.0) if cn > 0.0 else 0.0
    f = p[RP_ALPHA] * sterm + p[RP_BETA] * gterm + p[RP_GAMMA] * cterm + p[RP_WC] * (ms / cap - 1.0)
    if fv > total:
        o[RO_FIT] = f
    else:  # graded far below every feasible value: first violation, then slack
        o[RO_FIT] = INFEASIBLE + 1e3 * fv + min(max(ms, -1.0), 1.0) + 1e-3 * f


@_jit
def rollout_batch(
    cand, ref_a, ref_b, ref_s, p, sp, stp, ps0, opos, otab, brake_mode, full, out, traj
):  # fmt: skip
    """Roll candidate planner outputs through the closed loop (rollout module docstring).

    Parameters
    ----------
    cand : float64 array (K, 2)
        Candidate planner outputs, m/s, each held over the horizon (or, with
        ``ref_s``, until the switch).
    ref_a, ref_b : float64 arrays (N,), (N, 2)
        Eq. 12 over the horizon: ``v_ref,j = ref_a[j] c + ref_b[j]``
        (:func:`~gaavoid_cosim.controllers.rollout.reference_coefficients`).
    ref_s : float64 array (N,) or (0,)
        Command sequences: from the first frame ``j`` with ``ref_s[j] > 0``
        on, the plan's command is ``v_max`` toward the goal from where the
        candidate is then, and ``v_ref,j = (ref_a[j] - ref_s[j]) c +
        ref_s[j] c_2 + ref_b[j]``; empty: every command held.
    p : float64 array (RP_COUNT,)
        Packed problem.
    sp, stp : float64 arrays
        Packed speed and steering configurations.
    ps0 : float64 array (PS_COUNT,)
        PID state now.
    opos : float64 array (N + tail, n, 2)
        Predicted obstacle centres at frames 1.., m.
    otab : float64 array (n, 2)
        Per obstacle: radius and largest margin it may ask, m.
    brake_mode : bool
        Roll out the emergency brake instead of the candidates.
    full : bool
        Judge every frame; False stops a candidate at its first violation.
    out : float64 array (K, RO_COUNT)
        Results (rollout.OUTPUTS).
    traj : float64 array (K, N, 4) or (0, 0, 4)
        ``x, y, v, course`` per frame when not empty.
    """
    n_h = ref_a.shape[0]
    pc = plant_constants(p)
    cst = _rollout_constants(p)
    car = stp[ST_KIND] != 0.0 or _unicycle(stp, p)  # the body yaws
    s = np.empty(S_COUNT)
    ps = np.empty(PS_COUNT)
    for k in range(cand.shape[0]):
        cx = cand[k, 0]
        cy = cand[k, 1]
        _start(s, ps, p, ps0, n_h)
        _horizon(
            s, ps, cx, cy, 0, False, ref_a, ref_b, ref_s, p, sp, stp, pc, cst, opos, otab,
            brake_mode, full, traj, k,
        )  # fmt: skip
        _tail(s, p, cst, opos, otab, n_h, car, full)
        _finish(s, cx, cy, p, cst, n_h, out[k])


@_jit
def rollout_best(cand, ref_a, ref_b, ref_s, p, sp, stp, ps0, opos, otab, full, out, tmp):
    """Each candidate as a held command and, when ``ref_s`` is given, as a command sequence.

    ``out`` (K, RO_COUNT) receives, per candidate, the result of the better
    plan (higher fitness; a feasible plan always has the higher);
    ``tmp`` is scratch of the same shape.  Returns the number of
    candidates whose sequence was the better.

    The two plans of a candidate are the same up to the switch: that part is
    rolled out once and both plans go on from there.
    """
    n_h = ref_a.shape[0]
    pc = plant_constants(p)
    cst = _rollout_constants(p)
    car = stp[ST_KIND] != 0.0 or _unicycle(stp, p)  # the body yaws
    held = np.empty(0)
    nt = np.empty((0, 0, 4))
    s = np.empty(S_COUNT)
    ps = np.empty(PS_COUNT)
    s2 = np.empty(S_COUNT)
    ps2 = np.empty(PS_COUNT)
    seq = ref_s.shape[0] > 0
    n = 0
    for k in range(cand.shape[0]):
        cx = cand[k, 0]
        cy = cand[k, 1]
        _start(s, ps, p, ps0, n_h)
        jf = _horizon(
            s, ps, cx, cy, 0, seq, ref_a, ref_b, ref_s, p, sp, stp, pc, cst, opos, otab,
            False, full, nt, k,
        )  # fmt: skip
        if jf >= 0:  # the plans part at frame jf
            s2[:] = s
            ps2[:] = ps
            _horizon(
                s, ps, cx, cy, jf, False, ref_a, ref_b, held, p, sp, stp, pc, cst, opos, otab,
                False, full, nt, k,
            )  # fmt: skip
            _horizon(
                s2, ps2, cx, cy, jf, False, ref_a, ref_b, ref_s, p, sp, stp, pc, cst, opos,
                otab, False, full, nt, k,
            )  # fmt: skip
            _tail(s2, p, cst, opos, otab, n_h, car, full)
            _finish(s2, cx, cy, p, cst, n_h, tmp[k])
        _tail(s, p, cst, opos, otab, n_h, car, full)
        _finish(s, cx, cy, p, cst, n_h, out[k])
        if jf >= 0 and tmp[k, RO_FIT] > out[k, RO_FIT]:
            out[k, :] = tmp[k, :]
            n += 1
    return n


# =============================================================================== GA
@_jit
def clip_speed(x, y, vmax):
    """``(x, y)`` (m/s) scaled back onto the disk ``|v| <= v_max`` when longer."""
    nv = math.hypot(x, y)
    if nv > vmax:
        x = x * (vmax / nv)
        y = y * (vmax / nv)
        while math.hypot(x, y) > vmax:  # rounding: shrink by a few ulps
            x = x * (1.0 - 2.0**-52)
            y = y * (1.0 - 2.0**-52)
    return x, y


@_jit
def ga_seed_population(u, p, vmax, position, goal, velocity, previous, has_previous):
    """Initial population (p, 2), m/s: seeded rows, then uniform points of the disk.

    Seeds, in order: the previous output (when given), the measured velocity,
    the goal direction at ``v_max`` and at ``v_max / 2``, zero; every row is
    clipped to the disk.  The uniform rows use ``u[:p]`` (radius ``v_max
    sqrt(u)``) and ``u[p:2p]`` (angle ``2 pi u``).
    """
    pop = np.empty((p, 2))
    for i in range(p):
        rad = vmax * math.sqrt(u[i])
        ang = (2.0 * math.pi) * u[p + i]
        pop[i, 0] = rad * math.cos(ang)
        pop[i, 1] = rad * math.sin(ang)
    gx = goal[0] - position[0]
    gy = goal[1] - position[1]
    gn = math.hypot(gx, gy)
    dx = gx / gn if gn > 0.0 else 0.0
    dy = gy / gn if gn > 0.0 else 0.0
    seeds = np.empty((5, 2))
    ns = 0
    if has_previous:
        seeds[0, 0] = previous[0]
        seeds[0, 1] = previous[1]
        ns = 1
    seeds[ns, 0] = velocity[0]
    seeds[ns, 1] = velocity[1]
    seeds[ns + 1, 0] = dx * vmax
    seeds[ns + 1, 1] = dy * vmax
    seeds[ns + 2, 0] = dx * (0.5 * vmax)
    seeds[ns + 2, 1] = dy * (0.5 * vmax)
    seeds[ns + 3, 0] = 0.0
    seeds[ns + 3, 1] = 0.0
    for i in range(min(ns + 4, p)):
        pop[i, 0], pop[i, 1] = clip_speed(seeds[i, 0], seeds[i, 1], vmax)
    return pop


@_jit
def mutate_row(x, y, component, factor, vmax):
    """Eq. 8-9 with the square restored: redraw one component within the disk.

    ``component`` 0 redraws x, 1 redraws y, as ``factor * sqrt(v_max^2 - other^2)``
    with ``factor`` in [-1, 1].  Returns the new ``(x, y)``, m/s.
    """
    if component == 0:
        return factor * math.sqrt(max(vmax * vmax - y * y, 0.0)), y
    return x, factor * math.sqrt(max(vmax * vmax - x * x, 0.0))


@_jit
def ga_keep(fit, e):
    """Indices of the ``e`` fittest rows, fittest first, ties to the lower index."""
    keep = np.empty(e, dtype=np.int64)
    taken = np.zeros(fit.shape[0], dtype=np.bool_)
    for i in range(e):
        best = -1
        for j in range(fit.shape[0]):
            if not taken[j] and (best < 0 or fit[j] > fit[best]):
                best = j
        keep[i] = best
        taken[best] = True
    return keep


@_jit
def ga_children(pop, fit, row, nc, n_t, mutation_probability, vmax):
    """One generation's children (nc, 2), m/s, from the numbers ``row`` of that generation.

    ``row`` holds ``2 nc n_t`` tournament draws (parent, child, draw order;
    index ``floor(u P)``, ties keep the first drawn), then four blocks of
    ``nc``: the crossover factor ``k`` (Eq. 6-7, one for both components),
    the mutation draw (mutate when below ``mutation_probability``), the
    component draw (below 0.5: y) and the redraw position (``2 u - 1``).
    """
    p = pop.shape[0]
    n_pick = 2 * nc * n_t
    child = np.empty((nc, 2))
    for c in range(nc):
        w0 = 0
        w1 = 0
        for parent in range(2):
            base = (parent * nc + c) * n_t
            win = int(row[base] * p)
            best = fit[win]
            for t in range(1, n_t):
                cand = int(row[base + t] * p)
                if fit[cand] > best:
                    win = cand
                    best = fit[cand]
            if parent == 0:
                w0 = win
            else:
                w1 = win
        k = row[n_pick + c]
        x = pop[w0, 0] + k * (pop[w1, 0] - pop[w0, 0])
        y = pop[w0, 1] + k * (pop[w1, 1] - pop[w0, 1])
        if row[n_pick + nc + c] < mutation_probability:
            comp = 1 if row[n_pick + 2 * nc + c] < 0.5 else 0
            x, y = mutate_row(x, y, comp, 2.0 * row[n_pick + 3 * nc + c] - 1.0, vmax)
        child[c, 0] = x
        child[c, 1] = y
    return child


@_jit
def _next_generation(pop, fit, feas, keep, child, cfit, cfeas):
    e = keep.shape[0]
    nc = child.shape[0]
    npop = np.empty((e + nc, 2))
    nfit = np.empty(e + nc)
    nfeas = np.empty(e + nc, dtype=np.bool_)
    for i in range(e):
        npop[i, 0] = pop[keep[i], 0]
        npop[i, 1] = pop[keep[i], 1]
        nfit[i] = fit[keep[i]]
        nfeas[i] = feas[keep[i]]
    for i in range(nc):
        npop[e + i, 0] = child[i, 0]
        npop[e + i, 1] = child[i, 1]
        nfit[e + i] = cfit[i]
        nfeas[e + i] = cfeas[i]
    return npop, nfit, nfeas


@_jit
def ga_paper(
    u, ga, cfg, position, goal, velocity, previous, has_previous, obs_pos, obs_vel, obs_rad,
    rep_pos, lo, hi,
):  # fmt: skip
    """The GA with the paper's evaluator, start to end; returns ``(pop, fit, feas)``.

    ``ga`` holds ``population, elite_count, generations, tournament_size,
    mutation_probability, v_max``; ``u`` every random number of the decision
    (:meth:`~gaavoid_cosim.controllers.planner.GAPlanner.step`).  The other
    arguments are those of :func:`paper_bind`.
    """
    p = int(ga[0])
    e = int(ga[1])
    g = int(ga[2])
    n_t = int(ga[3])
    mp = ga[4]
    vmax = ga[5]
    nc = p - e
    width = 2 * nc * n_t + 4 * nc
    consts, obst = paper_bind(
        position, goal, previous, has_previous, obs_pos, obs_vel, obs_rad, rep_pos, lo, hi, cfg
    )
    pop = ga_seed_population(u, p, vmax, position, goal, velocity, previous, has_previous)
    fit = np.empty(p)
    feas = np.empty(p, dtype=np.bool_)
    paper_evaluate(pop, consts, obst, fit, feas)
    cfit = np.empty(nc)
    cfeas = np.empty(nc, dtype=np.bool_)
    for gen in range(g):
        row = u[2 * p + gen * width : 2 * p + (gen + 1) * width]
        child = ga_children(pop, fit, row, nc, n_t, mp, vmax)
        keep = ga_keep(fit, e)
        paper_evaluate(child, consts, obst, cfit, cfeas)
        pop, fit, feas = _next_generation(pop, fit, feas, keep, child, cfit, cfeas)
    return pop, fit, feas


@_jit
def ga_rollout(
    u, ga, position, goal, velocity, previous, has_previous,
    ref_a, ref_b, ref_s, p, sp, stp, ps0, opos, otab,
):  # fmt: skip
    """The GA with the rollout evaluator, start to end; returns ``(pop, fit, feas)``.

    Arguments as :func:`ga_paper`, then those of :func:`rollout_batch`;
    candidates are judged with ``full=False`` (stopped at their first
    violation), by their better plan (:func:`rollout_best`).
    """
    pn = int(ga[0])
    e = int(ga[1])
    g = int(ga[2])
    n_t = int(ga[3])
    mp = ga[4]
    vmax = ga[5]
    nc = pn - e
    width = 2 * nc * n_t + 4 * nc
    total = ref_a.shape[0] + int(p[RP_TAIL])
    pop = ga_seed_population(u, pn, vmax, position, goal, velocity, previous, has_previous)
    out = np.empty((pn, RO_COUNT))
    tmp = np.empty((pn, RO_COUNT))
    rollout_best(pop, ref_a, ref_b, ref_s, p, sp, stp, ps0, opos, otab, False, out, tmp)
    fit = out[:, RO_FIT].copy()
    feas = out[:, RO_FV] > total
    cout = np.empty((nc, RO_COUNT))
    ctmp = np.empty((nc, RO_COUNT))
    todo = np.empty((nc, 2))
    same = np.empty(nc, dtype=np.int64)
    cfit = np.empty(nc)
    cfeas = np.empty(nc, dtype=np.bool_)
    for gen in range(g):
        row = u[2 * pn + gen * width : 2 * pn + (gen + 1) * width]
        child = ga_children(pop, fit, row, nc, n_t, mp, vmax)
        keep = ga_keep(fit, e)
        # a child equal to a member (a crossover of a row with itself, not mutated) has
        # that member's result: only the others are rolled out
        n_new = 0
        for c in range(nc):
            same[c] = _same_row(pop, child[c, 0], child[c, 1])
            if same[c] < 0:
                todo[n_new, 0] = child[c, 0]
                todo[n_new, 1] = child[c, 1]
                n_new += 1
        rollout_best(
            todo[:n_new], ref_a, ref_b, ref_s, p, sp, stp, ps0, opos, otab, False, cout, ctmp
        )
        n_new = 0
        for c in range(nc):
            if same[c] < 0:
                cfit[c] = cout[n_new, RO_FIT]
                cfeas[c] = cout[n_new, RO_FV] > total
                n_new += 1
            else:
                cfit[c] = fit[same[c]]
                cfeas[c] = feas[same[c]]
        pop, fit, feas = _next_generation(pop, fit, feas, keep, child, cfit, cfeas)
    return pop, fit, feas


@_jit
def _same_row(pop, x, y):
    """The first row of ``pop`` equal to ``(x, y)`` bit for bit (the signs of zeros too), or -1."""
    for i in range(pop.shape[0]):
        px = pop[i, 0]
        py = pop[i, 1]
        if (
            px == x
            and py == y
            and math.copysign(1.0, px) == math.copysign(1.0, x)
            and math.copysign(1.0, py) == math.copysign(1.0, y)
        ):
            return i
    return -1
