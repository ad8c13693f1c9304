"""The stack below the planner in one compiled call per frame.

:meth:`~gaavoid_cosim.controllers.stack.PaperController.follow` runs the
reference filter (Eq. 12), the speed PID and the steering controller with its
brake rule, merges their commands and tells the PID what was applied.  Each of
those is a Python object around a compiled kernel of
:mod:`gaavoid_cosim.controllers.kernels`; :func:`follow_fused` calls the same
kernels, in the same order, with the same arguments, inside one compiled
function (:func:`follow_kernel`), and leaves every controller object in the
state its own ``step`` would have left it in.  Its results are therefore the
same numbers, to the last bit, as the three ``step`` calls and
:func:`~gaavoid_cosim.controllers.actuation.combine` it replaces (the stack's
tests compare both on random frames).

It applies only where nothing in Python happens between the kernels: the
speed controller's MIT rule (not the projected-gradient law, whose step is
Python) and a decision that is not the rollout's emergency brake.
:func:`can_fuse` says so; the stack takes the object path otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from gaavoid_cosim.controllers import kernels as K
from gaavoid_cosim.controllers.reference import ReferenceFilter
from gaavoid_cosim.controllers.speed import N_WHEELS, SpeedCommand, SpeedController
from gaavoid_cosim.controllers.steering import SteeringController
from gaavoid_cosim.core.compiled import njit_cached
from gaavoid_cosim.world.kernels import perceive_select

__all__ = [
    "FR_COUNT",
    "OUT_COUNT",
    "can_fuse",
    "follow_fused",
    "follow_kernel",
    "paper_decide_kernel",
]

# Slots of the kernel's output vector.
O_RX, O_RY, O_COUNT = 0, 1, 2  # smoothed reference, m/s; samples in the window
O_U, O_SAT, O_EA = 3, 4, 5  # total torque N.m, saturated (1/0), MIT-rule error m/s
O_DELTA, O_BRAKING, O_SBRAKE, O_HOLD = 6, 7, 8, 9  # steering command rad, rule, brake N.m, hold
O_DRIVE, O_BRAKE, O_UAPP = 10, 11, 12  # per wheel drive and brake N.m, applied total N.m
O_E, O_R = 13, 14  # PID error after the step m/s, set point |v_ref| m/s
O_EPREV, O_STARTED = 15, 16  # PID error before the step m/s, a set point was stored (1/0)
O_KP, O_KI, O_KD = 17, 18, 19  # gains after the frame
OUT_COUNT = 20


def _follow(
    buffer, count, weights, sp, ps, stp, vx, vy, v, sens, course, psi, held, prx, pry, out
):  # pragma: no cover - compiled
    out[O_EPREV] = ps[K.PS_E]
    out[O_STARTED] = 0.0 if math.isnan(ps[K.PS_R]) else 1.0
    rx, ry, count = K.reference_push(buffer, count, weights, vx, vy)
    r = math.sqrt(rx * rx + ry * ry)
    u, saturated, ea = K.speed_step(sp, ps, r, v, sens)
    delta, braking, sbrake, _, hold, cut = K.steer_step(
        stp, rx, ry, r, course, math.cos(course), math.sin(course), psi, v, held, prx, pry
    )
    drive, brake, u_applied = K.actuate(u, cut, sbrake)
    K.speed_override(ps, u, u_applied)
    out[O_RX] = rx
    out[O_RY] = ry
    out[O_COUNT] = count
    out[O_U] = u
    out[O_SAT] = 1.0 if saturated else 0.0
    out[O_EA] = ea
    out[O_DELTA] = delta
    out[O_BRAKING] = 1.0 if braking else 0.0
    out[O_SBRAKE] = sbrake
    out[O_HOLD] = 1.0 if hold else 0.0
    out[O_DRIVE] = drive
    out[O_BRAKE] = brake
    out[O_UAPP] = u_applied
    out[O_E] = ps[K.PS_E]
    out[O_R] = r
    out[O_KP] = ps[K.PS_KP]
    out[O_KI] = ps[K.PS_KI]
    out[O_KD] = ps[K.PS_KD]


follow_kernel = njit_cached(_follow)


# Slots of the paper decision's frame vector (what GAPlanner.step reads of its inputs).
FR_X, FR_Y = 0, 1  # robot centre, m
FR_GX, FR_GY = 2, 3  # goal point, m
FR_VX, FR_VY = 4, 5  # measured velocity, m/s
FR_PX, FR_PY, FR_HAS_PREV = 6, 7, 8  # previous output m/s; 1 when there is one
FR_LOX, FR_LOY, FR_HIX, FR_HIY = 9, 10, 11, 12  # centre limits from the walls, m
FR_COUNT = 13

# Slots of the paper decision's result.
D_VX, D_VY, D_FIT = 0, 1, 2  # the chosen velocity (clipped to the disk) m/s, its fitness
D_COUNT = 3

# The paper decision's work vector: GAPlanner.packed, PaperEvaluator.packed, the
# frame vector, the result, then every random number of the decision.
W_GA = 0
W_CFG = W_GA + 6
W_FR = W_CFG + 9
W_RES = W_FR + FR_COUNT
W_U = W_RES + D_COUNT

# Columns of the perceived-obstacle buffer: centre m, velocity m/s, radius m.
OB_X, OB_VX, OB_R = 0, 2, 4
OB_COUNT = 5


def _paper_decide(work, wpos, wvel, wrad, reach, surface, obs, pop_out):
    # pragma: no cover - compiled
    fr = work[W_FR : W_FR + FR_COUNT]
    ga = work[W_GA:W_CFG]
    opos = obs[:, OB_X : OB_X + 2]
    ovel = obs[:, OB_VX : OB_VX + 2]
    orad = obs[:, OB_R]
    # The world's perception (World.perceive_xy), into the obstacle buffer.
    k = perceive_select(wpos, wvel, wrad, fr[FR_X], fr[FR_Y], reach, surface, opos, ovel, orad)
    op = opos[:k]
    pop, fit, feas = K.ga_paper(
        work[W_U:], ga, work[W_CFG:W_FR], fr[FR_X : FR_Y + 1], fr[FR_GX : FR_GY + 1],
        fr[FR_VX : FR_VY + 1], fr[FR_PX : FR_PY + 1], fr[FR_HAS_PREV] != 0.0, op, ovel[:k],
        orad[:k], op, fr[FR_LOX : FR_LOY + 1], fr[FR_HIX : FR_HIY + 1],
    )  # fmt: skip
    # numpy.argmax: the first NaN, else the first largest.
    best = 0
    top = fit[0]
    if not math.isnan(top):
        for i in range(1, fit.shape[0]):
            f = fit[i]
            if math.isnan(f):
                best = i
                break
            if f > top:
                top = f
                best = i
    if feas[best]:
        vx, vy = K.clip_speed(pop[best, 0], pop[best, 1], ga[5])
        work[W_RES + D_VX] = vx
        work[W_RES + D_VY] = vy
        work[W_RES + D_FIT] = fit[best]
        return k
    pop_out[:, :] = pop
    return -1 - k


#: ``paper_decide_kernel(work, wpos, wvel, wrad, reach, surface, obs, pop_out) -> int``:
#: the paper mode's decision on the world's obstacles in one call.  ``work`` holds the
#: GA's and the evaluator's packed settings, the frame vector (slots ``FR_*``) and the
#: decision's random numbers at the offsets ``W_*``; ``wpos, wvel, wrad, reach,
#: surface`` are the world's obstacles and perception.  The world's perception from
#: the robot centre (``perceive_select``, into the columns ``OB_*`` of ``obs``), then
#: :func:`~gaavoid_cosim.controllers.kernels.ga_paper` on the perceived obstacles, then
#: the fittest row as ``GAPlanner.step`` picks it (``numpy.argmax``).  Returns the
#: number ``k`` of perceived obstacles, with the chosen velocity (clipped to the disk)
#: and its fitness in ``work`` (slots ``W_RES + D_*``), when that row is feasible; else
#: ``-1 - k``, with the final population in ``pop_out`` for the planner's fallback.
paper_decide_kernel = njit_cached(_paper_decide)


def can_fuse(speed: SpeedController) -> bool:
    """Whether :func:`follow_fused` may stand in for ``speed``'s step (the MIT rule or none)."""
    return speed._gain_set is None


def follow_fused(
    reference: ReferenceFilter,
    speed: SpeedController,
    steering: SteeringController,
    vx: float,
    vy: float,
    v: float,
    course: float,
    psi: float,
    delta: float,
    sensitivity: float,
    out: np.ndarray,
) -> list[float]:
    """One frame of the three controllers and the merge.

    Parameters
    ----------
    reference, speed, steering : controllers
        Updated as their ``step`` (and the speed controller's
        ``report_applied``) would update them.
    vx, vy : float
        The planner's output, m/s, finite.
    v, course, psi, delta : float
        Measured speed (m/s, finite), course, yaw and steering angle (rad).
    sensitivity : float
        ``dv/du`` of the plant over one frame, (m/s)/(N.m); finite when the
        speed controller adapts.
    out : numpy.ndarray, shape (OUT_COUNT,)
        Scratch space the kernel writes its results to.

    Returns
    -------
    list of float
        The results, by slot ``O_*``.
    """
    config = speed.config
    held = steering._last_delta_cmd
    prx, pry = steering._last_ref
    follow_kernel(
        reference._buffer,
        reference._count,
        reference._weights,
        speed._packed,
        speed._ps,
        steering._packed,
        vx,
        vy,
        v,
        sensitivity if config.adaptive else 0.0,
        course,
        psi,
        held if held is not None else delta,
        prx,
        pry,
        out,
    )
    res = out.tolist()
    rx, ry, u, ea, e_prev = res[O_RX], res[O_RY], res[O_U], res[O_EA], res[O_EPREV]
    reference._count = int(res[O_COUNT])
    speed._adapt_error = ea
    speed._paper_ratio = (
        ea / e_prev if res[O_STARTED] != 0.0 and abs(e_prev) >= config.error_min else math.nan
    )
    speed._last_error = res[O_E]
    # The command speed.step returns (SpeedCommand has no checks: its fields at once).
    command = object.__new__(SpeedCommand)
    object.__setattr__(
        command,
        "__dict__",
        {
            "drive_torque_per_wheel": max(u, 0.0) / N_WHEELS,
            "brake_torque_per_wheel": max(-u, 0.0) / N_WHEELS,
            "u_total": u,
            "saturated": res[O_SAT] != 0.0,
        },
    )
    speed._last_command = command
    steering._last_delta_cmd = res[O_DELTA]
    if res[O_HOLD] == 0.0:
        steering._last_ref = (rx, ry)
    return res
