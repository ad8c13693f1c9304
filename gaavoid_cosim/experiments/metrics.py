"""Per-run metrics computed from the per-frame log (:class:`~gaavoid_cosim.core.runlog.RunLog`).

Conventions
-----------
- Row ``k`` of the log is frame ``k`` at time ``t_k`` (see :mod:`gaavoid_cosim.core.runlog`).
- Collisions are *contact onsets*, counted per obstacle on the frames of the
  log: frame ``k`` is an onset for obstacle ``j`` when the exact signed distance
  between the footprint and the disk (:mod:`gaavoid_cosim.world.geometry`) is
  ``<= 0`` at frame ``k`` and ``> 0`` at frame ``k - 1`` (or ``k`` is the first
  frame).  A disk that touches, leaves and touches again counts twice.  Contact
  is sampled at the frame rate: a graze that begins and ends between two frames
  is not seen.
- Wall contacts are counted the same way against the plane's four walls:
  frame ``k`` is a wall-contact onset for a wall when the footprint's exact
  gap to it (:func:`~gaavoid_cosim.world.geometry.footprint_wall_gaps`) is
  ``<= 0`` at frame ``k`` and ``> 0`` at frame ``k - 1`` (or ``k`` is the
  first frame).  A corner that touches two walls at once is two onsets.
  Wall contacts are counted apart from obstacle contacts (``collisions``).
- A run whose robot centre left the plane (the frame loop ended it there,
  ``exit_time``, or a logged centre lies outside the closed plane) failed:
  ``left_plane`` is true, ``success`` false and ``outcome`` is
  ``"left_plane"``.
- Integrals over time (IAE) hold each frame's value until the next frame (the
  zero-order hold the controllers apply) and cover ``[t_0, t_{T-1}]``.
- The paper's control error (Eq. 10) is the mean over frames ``t >= 1`` of
  ``|(|v_ref,t-1| - v_t) / e_t-1|`` with ``e_t-1 = speed_error_t-1 =
  |v_ref,t-1| - v_t-1``: the fraction of last frame's speed error still left
  one frame later.  Frames with ``|e_t-1| < e_min`` (default 0.05 m/s) are left
  out, since the ratio of two near-zero numbers says nothing about tracking;
  it is NaN when no frame qualifies.  That is the default form of the
  reading option ``control_error``; the other forms (:class:`ControlErrorForm`,
  :func:`control_error`, ``docs/fidelity.md``) read Eq. 10 otherwise, and
  ``control_error_paper`` holds the form the run's reading names.
- The longest standstill is the longest stretch of consecutive frames at which
  the robot stands still, ``|v| <`` :data:`STANDSTILL_SPEED` (0.05 m/s), before
  the goal is reached (frames at or after the goal time do not count; a run
  that did not arrive counts all its frames), times the frame period, s.  The
  start from rest counts: a robot at rest for its first 10 frames at 30 Hz has
  stood still 0.33 s.
- Undefined values are NaN (e.g. travel time of a failed run, clearance with
  no obstacles); :meth:`RunMetrics.to_dict` turns them into ``None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.world import Scenario
from gaavoid_cosim.world.geometry import footprint_disk_distance_frames, footprint_wall_gaps

__all__ = [
    "CONTROL_ERROR_BRAKE",
    "CONTROL_ERROR_FORMS",
    "CONTROL_ERROR_REFERENCES",
    "DEFAULT_E_MIN",
    "PAPER_V_MAX",
    "ControlErrorForm",
    "control_error",
    "STANDSTILL_SPEED",
    "RunMetrics",
    "clearances",
    "compute_metrics",
    "contact_onsets",
    "first_goal_time",
    "OUTCOMES",
    "wall_gaps",
    "longest_standstill",
    "paper_control_error",
]

#: How a run ended (:attr:`RunMetrics.outcome`).
OUTCOMES = ("goal", "left_plane", "fault", "timeout")

#: Guard of the paper's control-error ratio, m/s: frames with a smaller previous error are skipped.
DEFAULT_E_MIN = 0.05

#: Top speed of the robot (Table 1; the planner's ``v_max``), m/s: the ``vmax`` form's scale.
PAPER_V_MAX = 3.5

#: Forms of the Eq. 10 control error (:class:`ControlErrorForm`), the default first.
CONTROL_ERROR_FORMS = ("ratio-abs", "ratio-signed", "ratio-pooled", "reference", "vmax")
#: Which reference the error is taken to: the Eq. 12 output (default) or the planner's output.
CONTROL_ERROR_REFERENCES = ("filtered", "raw")
#: Whether frames shaped by the steering brake count (default) or are left out.
CONTROL_ERROR_BRAKE = ("include", "exclude")

#: A robot slower than this stands still, m/s (:func:`longest_standstill`).
STANDSTILL_SPEED = 0.05


@dataclass(frozen=True)
class ControlErrorForm:
    """One reading of the paper's control error, Eq. 10 (formulas: ``docs/fidelity.md``).

    Parameters
    ----------
    form : str
        One of :data:`CONTROL_ERROR_FORMS`.  With ``e_t = r_t - v_t`` (m/s)
        and ``e'_t = r_t-1 - v_t`` (the error of frame ``t - 1`` left one
        frame later), over the frames ``t >= 1`` that pass the guard:
        ``"ratio-abs"`` mean of ``|e'_t / e_t-1|`` (today's);
        ``"ratio-signed"`` mean of ``e'_t / e_t-1``;
        ``"ratio-pooled"`` ``sum |e'_t| / sum |e_t-1|``;
        ``"reference"`` mean of ``|e_t| / r_t``;
        ``"vmax"`` mean of ``|e_t| / v_max``.
    reference : str
        ``r_t``: ``"filtered"``, the speed of the Eq. 12 output ``|v_ref,t|``
        (the PID's set point, today's), or ``"raw"``, the speed of the
        planner's output ``|v_plan,t|`` before smoothing.
    brake : str
        ``"include"`` every frame (today's) or ``"exclude"`` the frames
        shaped by the steering brake: for the ratio forms the pairs
        ``(t - 1, t)`` whose interval began with the brake firing
        (``steer_brake_t-1 = 1``), for the level forms the frames ``t``
        whose speed came out of such an interval.
    e_min : float
        Guard, m/s, > 0: the ratio forms skip ``|e_t-1| < e_min``, the
        ``reference`` form skips ``r_t < e_min``; the ``vmax`` form needs none.
    v_max : float
        Scale of the ``vmax`` form, m/s, > 0 (default Table 1's 3.5 m/s).
    """

    form: str = "ratio-abs"
    reference: str = "filtered"
    brake: str = "include"
    e_min: float = DEFAULT_E_MIN
    v_max: float = PAPER_V_MAX

    def __post_init__(self) -> None:
        for name, allowed in (
            ("form", CONTROL_ERROR_FORMS),
            ("reference", CONTROL_ERROR_REFERENCES),
            ("brake", CONTROL_ERROR_BRAKE),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"ControlErrorForm.{name} must be one of {', '.join(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        for name in ("e_min", "v_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0
            ):
                raise ValueError(
                    f"ControlErrorForm.{name} must be a finite speed > 0 m/s, got {value!r}"
                )

    @property
    def is_default(self) -> bool:
        """True for today's form (the mean absolute ratio to the filtered reference)."""
        return self == ControlErrorForm()

    @property
    def columns(self) -> tuple[str, ...]:
        """Log columns this form reads."""
        ref = ("v_plan_x", "v_plan_y") if self.reference == "raw" else ("v_ref", "speed_error")
        return ("v", *ref, *(("steer_brake",) if self.brake == "exclude" else ()))


def control_error(log: RunLog, form: ControlErrorForm | None = None) -> tuple[float, int]:
    """The Eq. 10 control error of a run's log in one form.

    Parameters
    ----------
    log : RunLog
        Needs ``v``, ``v_ref`` (``v_plan_x, v_plan_y`` for the raw
        reference, ``steer_brake`` to exclude brake frames).
    form : ControlErrorForm, optional
        The reading of Eq. 10; default today's (:func:`paper_control_error`,
        bit for bit).

    Returns
    -------
    value : float
        Dimensionless; NaN when no frame qualifies.
    frames : int
        Frames (or frame pairs) averaged.
    """
    form = form if form is not None else ControlErrorForm()
    n = len(log)
    v = _column(log, "v", n)
    if form.reference == "raw":
        r = np.hypot(_column(log, "v_plan_x", n), _column(log, "v_plan_y", n))
        e = r - v
    else:  # the error the PID saw, as logged
        r = np.abs(_column(log, "v_ref", n))
        e = _column(log, "speed_error", n)
    if (form.form, form.reference, form.brake) == ("ratio-abs", "filtered", "include"):
        # today's form, computed by the function it always was (the PID input as logged)
        return paper_control_error(log["v_ref"], v, _column(log, "speed_error", n), form.e_min)
    braked = _column(log, "steer_brake", n) >= 0.5 if form.brake == "exclude" else np.zeros(n, bool)
    if form.form.startswith("ratio"):
        e_prev, left = e[:-1], r[:-1] - v[1:]
        used = (np.abs(e_prev) >= form.e_min) & ~braked[:-1]
        if not np.any(used):
            return math.nan, 0
        frames = int(np.count_nonzero(used))
        if form.form == "ratio-pooled":
            return float(np.sum(np.abs(left[used])) / np.sum(np.abs(e_prev[used]))), frames
        ratio = left[used] / e_prev[used]
        return float(np.mean(ratio if form.form == "ratio-signed" else np.abs(ratio))), frames
    keep = np.ones(n, bool)
    keep[1:] = ~braked[:-1]
    if form.form == "reference":
        keep &= r >= form.e_min
        scale = r
    else:
        scale = np.full(n, form.v_max)
    if not np.any(keep):
        return math.nan, 0
    return float(np.mean(np.abs(e[keep]) / scale[keep])), int(np.count_nonzero(keep))


_REQUIRED = (
    "t",
    "x",
    "y",
    "psi",
    "v",
    "v_ref",
    "speed_error",
    "kp",
    "ki",
    "kd",
    "planner_time",
    "planner_fallback",
)


@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one run.

    Attributes
    ----------
    success : bool
        The goal box was reached no later than the scenario's timeout, the
        robot centre never outside the plane.
    travel_time : float
        Time at which the goal was reached, s; NaN if the run failed.
    outcome : str
        How the run ended, one of :data:`OUTCOMES`: ``"goal"`` (success),
        ``"left_plane"`` (the robot centre went through a wall), ``"fault"``
        (the plant faulted, or a limit or a signal stopped the run) or ``"timeout"`` (the
        goal was not reached within the scenario's timeout).
    collisions : int
        Contact onsets summed over obstacles (the paper's "number of collisions").
    min_clearance : float
        Smallest footprint-disk signed distance over frames and obstacles, m;
        negative is a penetration depth; NaN without obstacles.
    wall_contacts : int
        Wall-contact onsets summed over the plane's four walls (not in ``collisions``).
    min_wall_clearance : float
        Smallest footprint-wall gap over frames and walls, m; negative is how
        far the footprint reached past a wall.
    left_plane : bool
        The robot centre left the plane: the run ended there as a failure.
    path_length : float
        Length of the polyline through the logged centres, m.
    longest_standstill : float
        Longest time the robot stood still before the goal, s
        (:func:`longest_standstill`; see the module docstring).
    control_error_paper : float
        The paper's Eq. 10 control error (dimensionless) in the form the run's reading
        names (:class:`ControlErrorForm`; today's: the ratio of the module docstring);
        NaN if no frame passes the guard.
    control_error_frames : int
        Frames that entered ``control_error_paper``.
    mean_abs_error, rmse : float
        Mean of ``|speed_error|`` and root mean square of ``speed_error`` over all frames, m/s.
    iae : float
        Integral of ``|speed_error|`` over time, m.
    kp_initial, kp_final, kp_min, kp_max : float
        Proportional gain: first, last, smallest and largest logged value, N.m.s/m.
    ki_initial, ki_final, ki_min, ki_max : float
        Integral gain, N.m/m.
    kd_initial, kd_final, kd_min, kd_max : float
        Derivative gain, N.m.s2/m.
    planner_time_mean_ms, planner_time_p99_ms, planner_time_max_ms : float
        Wall time of one planner decision: mean, 99th percentile (linear
        interpolation) and maximum, ms; frames with NaN (no decision) are skipped.
    fallback_fraction : float
        Fraction of decisions for which no candidate was feasible.
    frames : int
        Number of logged frames.
    """

    success: bool
    travel_time: float
    outcome: str
    collisions: int
    min_clearance: float
    wall_contacts: int
    min_wall_clearance: float
    left_plane: bool
    path_length: float
    longest_standstill: float
    control_error_paper: float
    control_error_frames: int
    mean_abs_error: float
    rmse: float
    iae: float
    kp_initial: float
    kp_final: float
    kp_min: float
    kp_max: float
    ki_initial: float
    ki_final: float
    ki_min: float
    ki_max: float
    kd_initial: float
    kd_final: float
    kd_min: float
    kd_max: float
    planner_time_mean_ms: float
    planner_time_p99_ms: float
    planner_time_max_ms: float
    fallback_fraction: float
    frames: int

    def to_dict(self) -> dict[str, Any]:
        """The metrics as plain Python values, JSON-ready: NaN and infinities become ``None``."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, str):
                out[f.name] = value
            elif isinstance(value, bool | np.bool_):
                out[f.name] = bool(value)
            elif isinstance(value, int | np.integer):
                out[f.name] = int(value)
            else:
                value = float(value)
                out[f.name] = value if math.isfinite(value) else None
        return out


def _column(log: RunLog, name: str, n: int) -> np.ndarray:
    try:
        col = np.asarray(log[name], dtype=float)
    except KeyError:
        raise ValueError(f"RunLog has no column {name!r} (metrics need {_REQUIRED})") from None
    if col.shape != (n,):
        raise ValueError(f"RunLog column {name!r} has shape {col.shape}, expected ({n},)")
    return col


def _obstacles(log: RunLog, scenario: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(log.obstacle_positions, dtype=float)
    if pos.size == 0:
        if scenario.n_obstacles:
            raise ValueError(
                f"RunLog has no obstacle positions but the scenario has {scenario.n_obstacles}"
            )
        return np.zeros((n, 0, 2)), np.zeros(0)
    if pos.ndim != 3 or pos.shape[0] != n or pos.shape[2] != 2:
        raise ValueError(f"RunLog obstacle_positions has shape {pos.shape}, expected ({n}, N, 2)")
    m = pos.shape[1]
    radii = np.asarray(log.obstacle_radii, dtype=float)
    if radii.shape == (m,) and np.all(radii > 0):
        return pos, radii
    # A log read back from CSV without radii carries zeros: take them from the scenario.
    if scenario.n_obstacles == m:
        return pos, scenario.obstacle_radii()
    raise ValueError(
        f"RunLog obstacle_radii {radii!r} do not give {m} positive radii and the scenario has "
        f"{scenario.n_obstacles} obstacles, not {m}"
    )


def clearances(log: RunLog, scenario: Scenario) -> np.ndarray:
    """Footprint-disk signed distances per frame and obstacle, m, shape (T, N).

    The footprint is ``scenario.robot.footprint`` at the logged ``x``, ``y``, ``psi``;
    the disks are the logged obstacle positions with the log's radii (or the
    scenario's, when the log carries none).
    """
    n = len(log)
    pos, radii = _obstacles(log, scenario, n)
    return footprint_disk_distance_frames(
        _column(log, "x", n),
        _column(log, "y", n),
        _column(log, "psi", n),
        scenario.robot.half_extents,
        pos,
        radii,
    )


def wall_gaps(log: RunLog, scenario: Scenario) -> np.ndarray:
    """Footprint-wall gaps per frame and wall, m, shape (T, 4).

    The footprint is ``scenario.robot.footprint`` at the logged ``x``, ``y``,
    ``psi``; the walls are the plane's edges, in the order of
    :data:`~gaavoid_cosim.world.geometry.WALLS`.
    """
    n = len(log)
    return footprint_wall_gaps(
        _column(log, "x", n),
        _column(log, "y", n),
        _column(log, "psi", n),
        scenario.robot.half_extents,
        scenario.bounds,
    )


def contact_onsets(distances: np.ndarray) -> np.ndarray:
    """Frames at which contact with each obstacle begins.

    Parameters
    ----------
    distances : numpy.ndarray, shape (T, N)
        Signed footprint-disk distances, m.

    Returns
    -------
    numpy.ndarray of bool, shape (T, N)
        True where the distance is ``<= 0`` and was ``> 0`` one frame before
        (every contact on the first frame is an onset).
    """
    d = np.asarray(distances, dtype=float)
    if d.ndim != 2:
        raise ValueError(f"distances must have shape (T, N), got {d.shape}")
    contact = d <= 0.0
    before = np.zeros_like(contact)
    before[1:] = contact[:-1]
    return contact & ~before


def paper_control_error(
    v_ref: np.ndarray, v: np.ndarray, speed_error: np.ndarray, e_min: float = DEFAULT_E_MIN
) -> tuple[float, int]:
    """The paper's Eq. 10 ratio averaged over the frames that pass the guard.

    Parameters
    ----------
    v_ref : numpy.ndarray, shape (T,)
        Speed set point per frame (its magnitude is used), m/s.
    v : numpy.ndarray, shape (T,)
        Measured speed per frame, m/s.
    speed_error : numpy.ndarray, shape (T,)
        ``|v_ref| - v`` per frame, m/s (the PID input as logged).
    e_min : float
        Frames ``t`` with ``|speed_error_t-1| < e_min`` are skipped, m/s, > 0.

    Returns
    -------
    ratio : float
        Mean of ``|(|v_ref_t-1| - v_t) / speed_error_t-1|``; NaN if no frame qualifies.
    frames : int
        Number of frames averaged.
    """
    if not (math.isfinite(e_min) and e_min > 0):
        raise ValueError(f"e_min must be a finite speed > 0 m/s, got {e_min!r}")
    e_prev = np.asarray(speed_error, dtype=float)[:-1]
    remaining = np.abs(np.asarray(v_ref, dtype=float)[:-1]) - np.asarray(v, dtype=float)[1:]
    used = np.abs(e_prev) >= e_min
    if not np.any(used):
        return math.nan, 0
    return float(np.mean(np.abs(remaining[used] / e_prev[used]))), int(np.count_nonzero(used))


def longest_standstill(t: Any, v: Any, goal_time: float | None) -> float:
    """Longest time the robot stood still before the goal, s.

    Parameters
    ----------
    t : array_like, shape (T,)
        Frame times, s, equally spaced.
    v : array_like, shape (T,)
        Speed per frame, m/s; a frame stands still when ``|v| <``
        :data:`STANDSTILL_SPEED`.
    goal_time : float or None
        When the goal was reached, s: frames at or after it do not count.
        None: every frame counts.

    Returns
    -------
    float
        The longest stretch of consecutive standing frames times the frame
        period ``t[1] - t[0]``, s; 0 for fewer than two frames.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    if len(t) < 2:
        return 0.0
    still = np.abs(v) < STANDSTILL_SPEED
    if goal_time is not None:
        still &= t < goal_time
    edges = np.flatnonzero(np.diff(np.concatenate(([0], still.astype(np.int8), [0]))))
    longest = int(np.max(edges[1::2] - edges[::2])) if edges.size else 0
    return longest * float(t[1] - t[0])


def first_goal_time(log: RunLog, scenario: Scenario) -> float | None:
    """Time of the first logged frame whose robot centre is inside the goal box, s (or None)."""
    n = len(log)
    inside = scenario.goal.contains(np.column_stack([_column(log, "x", n), _column(log, "y", n)]))
    hits = np.flatnonzero(inside)
    return float(_column(log, "t", n)[hits[0]]) if hits.size else None


def _gain_summary(name: str, values: np.ndarray) -> dict[str, float]:
    return {
        f"{name}_initial": float(values[0]),
        f"{name}_final": float(values[-1]),
        f"{name}_min": float(np.min(values)),
        f"{name}_max": float(np.max(values)),
    }


def compute_metrics(
    log: RunLog,
    scenario: Scenario,
    goal_time: float | None,
    *,
    e_min: float = DEFAULT_E_MIN,
    exit_time: float | None = None,
    error: str | None = None,
    control_error_form: ControlErrorForm | None = None,
) -> RunMetrics:
    """Compute the metrics of one run.

    Parameters
    ----------
    log : RunLog
        The run's per-frame log; needs the columns ``t, x, y, psi, v, v_ref,
        speed_error, kp, ki, kd, planner_time, planner_fallback`` and the
        obstacle positions (and radii, else the scenario's are used).
    scenario : Scenario
        The scenario run (footprint, goal, timeout).
    goal_time : float or None
        When the goal was reached, s, or None if it was not.
    e_min : float, optional
        Guard of the paper's control error, m/s (used when
        ``control_error_form`` is not given).
    exit_time : float or None, optional
        When the frame loop ended the run because the robot centre was
        outside the plane, s (that frame is not in the log); None if it did
        not.  A logged centre outside the plane counts as leaving it too.
    error : str or None, optional
        The fault that ended the run early, if any (``outcome = "fault"``).
    control_error_form : ControlErrorForm, optional
        The reading of Eq. 10 that ``control_error_paper`` takes (the run's
        reading option ``control_error``); default today's, with ``e_min``.

    Returns
    -------
    RunMetrics

    Raises
    ------
    ValueError
        An empty log, a missing or mis-shaped column, times that do not
        increase, or a negative/non-finite ``goal_time``.
    """
    n = len(log)
    if n == 0:
        raise ValueError("RunLog is empty: no frames to measure")
    cols = {name: _column(log, name, n) for name in _REQUIRED}
    t = cols["t"]
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("RunLog column 't' must increase strictly")
    if goal_time is not None and not (math.isfinite(goal_time) and goal_time >= 0):
        raise ValueError(f"goal_time must be None or a finite time >= 0 s, got {goal_time!r}")
    if exit_time is not None and not (math.isfinite(exit_time) and exit_time >= 0):
        raise ValueError(f"exit_time must be None or a finite time >= 0 s, got {exit_time!r}")
    plane = scenario.plane
    x, y = cols["x"], cols["y"]
    outside = (x < 0.0) | (x > plane.width) | (y < 0.0) | (y > plane.length)
    left_plane = exit_time is not None or bool(np.any(outside))
    success = goal_time is not None and goal_time <= scenario.run.timeout and not left_plane
    outcome = "goal" if success else "left_plane" if left_plane else "fault" if error else "timeout"

    dist = clearances(log, scenario)
    collisions = int(np.count_nonzero(contact_onsets(dist)))
    min_clearance = float(np.min(dist)) if dist.size else math.nan
    gaps = wall_gaps(log, scenario)

    steps = np.hypot(np.diff(cols["x"]), np.diff(cols["y"]))
    e = cols["speed_error"]
    form = control_error_form if control_error_form is not None else ControlErrorForm(e_min=e_min)
    ratio, ratio_frames = control_error(log, form)

    planner_ms = cols["planner_time"] * 1e3
    decided = planner_ms[np.isfinite(planner_ms)]
    fallback = cols["planner_fallback"]
    fallback = fallback[np.isfinite(fallback)]

    return RunMetrics(
        success=bool(success),
        travel_time=float(goal_time) if success and goal_time is not None else math.nan,
        outcome=outcome,
        collisions=collisions,
        min_clearance=min_clearance,
        wall_contacts=int(np.count_nonzero(contact_onsets(gaps))),
        min_wall_clearance=float(np.min(gaps)),
        left_plane=left_plane,
        path_length=float(np.sum(steps)),
        longest_standstill=longest_standstill(t, cols["v"], goal_time),
        control_error_paper=ratio,
        control_error_frames=ratio_frames,
        mean_abs_error=float(np.mean(np.abs(e))),
        rmse=float(np.sqrt(np.mean(e**2))),
        iae=float(np.sum(np.abs(e[:-1]) * np.diff(t))),
        **_gain_summary("kp", cols["kp"]),
        **_gain_summary("ki", cols["ki"]),
        **_gain_summary("kd", cols["kd"]),
        planner_time_mean_ms=float(np.mean(decided)) if decided.size else math.nan,
        planner_time_p99_ms=float(np.percentile(decided, 99)) if decided.size else math.nan,
        planner_time_max_ms=float(np.max(decided)) if decided.size else math.nan,
        fallback_fraction=float(np.mean(fallback >= 0.5)) if fallback.size else math.nan,
        frames=n,
    )
