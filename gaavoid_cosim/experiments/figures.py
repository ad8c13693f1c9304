"""Figures of one co-simulation run: trajectory, speed tracking, animation.

Every function reads a :class:`~gaavoid_cosim.core.runlog.RunLog` (and, for the
plane, a scenario), writes one file and returns its path.  Figures are built
on :class:`matplotlib.figure.Figure` with the Agg canvas: nothing touches
pyplot's global state or opens a window, so the functions are safe in tests,
worker processes and headless machines.

All lengths are in m, speeds in m/s, angles in rad, in the world frame of
:mod:`gaavoid_cosim.core.signals` (origin at the lower-left corner of the plane,
x along the short side, y along the long side).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection, EllipseCollection, LineCollection
from matplotlib.colors import Normalize, to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle
from matplotlib.ticker import MaxNLocator
from PIL import Image

from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.experiments.metrics import RunMetrics
from gaavoid_cosim.experiments.metrics import contact_onsets as metrics_contact_onsets
from gaavoid_cosim.world import Scenario
from gaavoid_cosim.world.geometry import footprint_corners, footprint_disk_distance_frames

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

__all__ = [
    "animate_run",
    "contact_points",
    "gif_frame_indices",
    "plot_speed_tracking",
    "plot_trajectory",
]

_RC: dict[RcKeyType, Any] = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "legend.fontsize": 9,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
}
_REF_COLOUR = "tab:blue"  # paper Fig. 5: reference speed in blue
_ACT_COLOUR = "tab:orange"  # paper Fig. 5: actual speed in orange
_ENTRY_COLOURS = ["tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"]
_OBSTACLE_COLOUR = "tab:red"
_GOAL_COLOUR = "tab:green"


# --------------------------------------------------------------------------- log access


def _check_log(log: RunLog, needed: tuple[str, ...]) -> int:
    """Check that ``log`` has the ``needed`` columns, one length T >= 1; return T."""
    missing = [c for c in needed if c not in log.columns]
    if missing:
        raise ValueError(f"RunLog lacks column(s) {missing} needed for this plot")
    n = len(log.columns[needed[0]])
    if n < 1:
        raise ValueError("RunLog is empty (0 frames): nothing to plot")
    for c in needed:
        if np.shape(log.columns[c]) != (n,):
            raise ValueError(
                f"RunLog column {c!r} has shape {np.shape(log.columns[c])}, expected ({n},)"
            )
    return n


def _obstacles(log: RunLog, n: int, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle positions (T, N, 2) and radii (N,), m; N = 0 when the log has none.

    A log read back from CSV carries zero radii: the scenario's are used then,
    as :mod:`gaavoid_cosim.experiments.metrics` does.
    """
    pos = np.asarray(log.obstacle_positions, dtype=float)
    if pos.size == 0:
        return np.zeros((n, 0, 2)), np.zeros(0)
    radii = np.asarray(log.obstacle_radii, dtype=float).reshape(-1)
    if pos.ndim != 3 or pos.shape[0] != n or pos.shape[2] != 2:
        raise ValueError(
            f"RunLog obstacle_positions has shape {pos.shape}, expected ({n}, N, 2) for {n} frames"
        )
    m = pos.shape[1]
    if radii.shape == (m,) and np.all(radii > 0):
        return pos, radii
    if scenario.n_obstacles == m:
        return pos, scenario.obstacle_radii()
    raise ValueError(
        f"RunLog obstacle_radii {radii!r} do not give {m} positive radii and the scenario has "
        f"{scenario.n_obstacles} obstacles, not {m}"
    )


def _half_extents(scenario: Scenario) -> np.ndarray:
    return np.asarray(scenario.robot.half_extents, dtype=float)


def _frames_every(t: np.ndarray, period: float) -> np.ndarray:
    """Indices of the first frame at or after each multiple of ``period`` s, plus the last."""
    marks = np.arange(t[0], t[-1] + 1e-9, period)
    idx = np.unique(np.searchsorted(t, marks - 1e-9))
    idx = idx[idx < len(t)]
    return np.unique(np.append(idx, len(t) - 1))


def contact_points(log: RunLog, scenario: Scenario) -> list[tuple[int, int, np.ndarray]]:
    """Where and when the footprint starts touching an obstacle disk.

    The onsets are those :func:`gaavoid_cosim.experiments.metrics.contact_onsets` counts
    as collisions (exact footprint-disk distance <= 0 at a frame and > 0 at
    the frame before), so the marks on a plot match the metric.

    Parameters
    ----------
    log : RunLog
        Needs ``x``, ``y``, ``psi`` and the obstacle arrays.
    scenario : Scenario
        Supplies the footprint size, m (and the radii if the log has none).

    Returns
    -------
    list of (int, int, numpy.ndarray)
        ``(frame, obstacle index, point)`` per onset, ordered by frame then
        obstacle; ``point`` (shape (2,), m) is the point of the footprint
        nearest the disk centre at that frame (the centre itself if it lies
        inside the footprint).
    """
    n = _check_log(log, ("x", "y", "psi"))
    pos, radii = _obstacles(log, n, scenario)
    if radii.size == 0:
        return []
    x, y, psi = (np.asarray(log.columns[c], dtype=float) for c in ("x", "y", "psi"))
    half = _half_extents(scenario)
    onset = metrics_contact_onsets(footprint_disk_distance_frames(x, y, psi, half, pos, radii))
    out = []
    for k, j in zip(*np.nonzero(onset), strict=True):
        c, s = math.cos(psi[k]), math.sin(psi[k])
        dx, dy = pos[k, j, 0] - x[k], pos[k, j, 1] - y[k]
        lx = np.clip(c * dx + s * dy, -half[0], half[0])
        ly = np.clip(-s * dx + c * dy, -half[1], half[1])
        point = np.array([x[k] + c * lx - s * ly, y[k] + s * lx + c * ly])
        out.append((int(k), int(j), point))
    return out


# --------------------------------------------------------------------------- annotation

#: Units of the metrics named in titles (see :class:`gaavoid_cosim.experiments.metrics.RunMetrics`).
_METRIC_UNITS = {
    "travel_time": "s",
    "min_clearance": "m",
    "path_length": "m",
    "longest_standstill": "s",
    "iae": "m",
    "rmse": "m/s",
    "mean_abs_error": "m/s",
    "planner_time_mean_ms": "ms",
    "planner_time_p99_ms": "ms",
    "planner_time_max_ms": "ms",
    "kp_final": "N·m·s/m",
    "ki_final": "N·m/m",
    "kd_final": "N·m·s²/m",
}
#: The metrics a title shows, in order, when the mapping holds any of them.
_TRAJECTORY_KEYS = (
    "success",
    "travel_time",
    "collisions",
    "wall_contacts",
    "left_plane",
    "min_clearance",
    "path_length",
)
_TRACKING_KEYS = ("control_error_paper", "mean_abs_error", "rmse", "iae")
_METRIC_LABELS = {
    "control_error_paper": "control error (paper)",
    "mean_abs_error": "mean |e|",
    "rmse": "RMSE",
    "iae": "IAE",
}

Metrics = Mapping[str, Any] | RunMetrics


def _format_metrics(metrics: Metrics | None, keys: tuple[str, ...] = ()) -> str:
    """One line ``name value unit · ...`` from scalar metrics.

    When ``metrics`` holds any of ``keys``, only those are shown, in that
    order (a full :class:`RunMetrics` would not fit in a title); otherwise
    every scalar entry is.  NaN and ``None`` print as ``n/a``.
    """
    if metrics is None:
        return ""
    items = metrics.to_dict() if isinstance(metrics, RunMetrics) else dict(metrics)
    chosen = [k for k in keys if k in items]
    names = chosen or list(items)
    parts = []
    for key in names:
        value = items[key]
        label = _METRIC_LABELS.get(str(key), str(key).replace("_", " "))
        unit = _METRIC_UNITS.get(str(key), "")
        if value is None or (isinstance(value, float | np.floating) and not np.isfinite(value)):
            parts.append(f"{label} n/a")
        elif isinstance(value, bool | np.bool_):
            parts.append(f"{label}: {'yes' if value else 'no'}")
        elif isinstance(value, int | np.integer):
            parts.append(f"{label} {int(value)}")
        elif isinstance(value, float | np.floating):
            parts.append(f"{label} {float(value):.4g}{' ' + unit if unit else ''}")
        # arrays, strings, nested records: not title material
    return " · ".join(parts)


def _wrap(text: str, width: int) -> str:
    """Break a ``" · "``-separated line into lines of at most ``width`` characters."""
    lines: list[str] = []
    for part in text.split(" · "):
        if lines and len(lines[-1]) + 3 + len(part) <= width:
            lines[-1] += " · " + part
        else:
            lines.append(part)
    return "\n".join(lines)


# --------------------------------------------------------------------------- the plane


def _draw_plane(ax: Any, scenario: Scenario, *, lw: float = 2.0) -> None:
    """Walls, goal box and start marker; equal aspect, axes in m."""
    w, ln = float(scenario.plane.width), float(scenario.plane.length)
    ax.add_patch(Rectangle((0, 0), w, ln, fill=False, ec="black", lw=lw, zorder=5))
    gx, gy = scenario.goal.center
    sx, sy = scenario.goal.size
    ax.add_patch(
        Rectangle(
            (gx - sx / 2, gy - sy / 2),
            sx,
            sy,
            fc=_GOAL_COLOUR,
            ec="darkgreen",
            alpha=0.35,
            zorder=1,
        )
    )
    ax.plot(*scenario.robot.start, marker="o", ms=7, mfc="white", mec="black", ls="none", zorder=6)
    margin = 0.3
    ax.set_xlim(-margin, w + margin)
    ax.set_ylim(-margin, ln + margin)
    ax.set_aspect("equal")
    ax.spines[["top", "right"]].set_visible(False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_trajectory(
    log: RunLog,
    scenario: Scenario,
    path: str | Path,
    metrics: Metrics | None = None,
    title: str | None = None,
    *,
    footprint_period: float = 1.0,
    dpi: int = 110,
) -> Path:
    """Plot the robot's path over the plane, coloured by speed, with obstacles and contacts.

    Draws the walls, the start (white dot), the goal box (green), the
    robot's centre path coloured by its speed ``v`` (colorbar, m/s), the
    footprint rotated by ``psi`` every ``footprint_period`` s (and at the
    last frame), each obstacle's track as a faint line with its disk at the
    final frame (true radius), and a red cross at the onset of every
    footprint-disk contact (see :func:`contact_points`), with the footprint
    (red) and the touched disk (dashed) at that frame.  The axes widen if the
    path leaves the plane.

    Parameters
    ----------
    log : RunLog
        Needs ``t``, ``x``, ``y``, ``psi``, ``v`` and the obstacle arrays.
    scenario : Scenario
        The plane, start, goal and footprint (see :class:`Scenario`).
    path : str or pathlib.Path
        Output PNG file.
    metrics : RunMetrics or mapping, optional
        Per-run metrics printed under the title: of a
        :class:`~gaavoid_cosim.experiments.metrics.RunMetrics` (or its ``to_dict()``)
        the success, travel time (s), collisions, wall contacts, whether the
        robot left the plane, minimum clearance (m) and path length (m); of any
        other mapping every scalar entry.
    title : str, optional
        Figure title; default ``"Robot trajectory"``.
    footprint_period : float, optional
        Time between drawn footprints, s.
    dpi : int, optional
        Resolution of the PNG, dots per inch.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If the log is empty, lacks a column, or its obstacle arrays disagree.
    """
    if not footprint_period > 0:
        raise ValueError(f"footprint_period must be > 0 s, got {footprint_period!r}")
    n = _check_log(log, ("t", "x", "y", "psi", "v"))
    t, x, y, psi, v = (np.asarray(log.columns[c], dtype=float) for c in ("t", "x", "y", "psi", "v"))
    pos, radii = _obstacles(log, n, scenario)
    half = _half_extents(scenario)
    contacts = contact_points(log, scenario)

    with rc_context(_RC):
        fig = Figure(figsize=(6.4, 9.6), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        _draw_plane(ax, scenario)

        for j in range(radii.size):
            ax.plot(pos[:, j, 0], pos[:, j, 1], color=_OBSTACLE_COLOUR, lw=0.7, alpha=0.25)
            ax.add_patch(
                Circle(pos[-1, j], radii[j], fc=_OBSTACLE_COLOUR, ec="darkred", alpha=0.8, zorder=3)
            )

        for k in _frames_every(t, footprint_period):
            ax.add_patch(
                Polygon(
                    footprint_corners(x[k], y[k], psi[k], half),
                    closed=True,
                    fill=False,
                    ec="0.25",
                    lw=0.9,
                    alpha=0.7,
                    zorder=4,
                )
            )

        lo = np.minimum(
            [ax.get_xlim()[0], ax.get_ylim()[0]], [np.nanmin(x) - 0.5, np.nanmin(y) - 0.5]
        )
        hi = np.maximum(
            [ax.get_xlim()[1], ax.get_ylim()[1]], [np.nanmax(x) + 0.5, np.nanmax(y) + 0.5]
        )
        ax.set_xlim(lo[0], hi[0])  # a path that leaves the plane stays visible
        ax.set_ylim(lo[1], hi[1])
        norm = Normalize(vmin=0.0, vmax=max(float(np.nanmax(v)), 0.1))
        mappable: Collection
        if n >= 2:
            pts = np.column_stack([x, y])
            segs = np.stack([pts[:-1], pts[1:]], axis=1)  # (n - 1, 2, 2): one line per frame step
            lc = LineCollection(list(segs), cmap="viridis", norm=norm, lw=2.5, zorder=4.5)
            lc.set_array(0.5 * (v[:-1] + v[1:]))
            ax.add_collection(lc)
            mappable = lc
        else:
            mappable = ax.scatter(x, y, c=v, cmap="viridis", norm=norm, s=20, zorder=4.5)
        fig.colorbar(mappable, ax=ax, shrink=0.6, pad=0.02, label="robot speed v (m/s)")

        for k, j, point in contacts:
            ax.add_patch(
                Circle(pos[k, j], radii[j], fill=False, ec="darkred", ls="--", lw=1.0, zorder=5)
            )
            ax.add_patch(
                Polygon(
                    footprint_corners(x[k], y[k], psi[k], half),
                    closed=True,
                    fill=False,
                    ec="red",
                    lw=1.2,
                    zorder=5,
                )
            )
            ax.plot(*point, marker="X", ms=10, mfc="red", mec="black", mew=0.8, zorder=7)

        handles = [
            Line2D([], [], color=mappable.cmap(0.6), lw=2.5, label="robot path (colour = speed)"),
            Patch(fill=False, ec="0.25", label=f"footprint every {footprint_period:g} s"),
            Line2D([], [], marker="o", mfc="white", mec="black", ls="none", label="start"),
            Patch(fc=_GOAL_COLOUR, ec="darkgreen", alpha=0.35, label="goal"),
        ]
        if radii.size:
            handles += [
                Line2D([], [], color=_OBSTACLE_COLOUR, alpha=0.35, label="obstacle tracks"),
                Patch(fc=_OBSTACLE_COLOUR, ec="darkred", alpha=0.8, label="obstacles at end"),
            ]
        if contacts:
            handles.append(
                Line2D(
                    [],
                    [],
                    marker="X",
                    ms=9,
                    mfc="red",
                    mec="black",
                    ls="none",
                    label=f"contact onset ({len(contacts)}),\nfootprint and disk then",
                )
            )
        fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False)

        head = title or "Robot trajectory"
        sub = (
            _format_metrics(metrics, _TRAJECTORY_KEYS)
            or f"{radii.size} obstacles · {t[-1] - t[0]:.1f} s logged"
        )
        fig.suptitle(f"{head}\n{_wrap(sub, 60)}")
        path = Path(path)
        fig.savefig(path, dpi=dpi)
    return path


# --------------------------------------------------------------------------- speed tracking


def plot_speed_tracking(
    logs: Mapping[str, RunLog],
    path: str | Path,
    *,
    metrics: Mapping[str, Metrics] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Reference vs actual speed over frames per run, and the PID gains (paper Fig. 5).

    One panel per entry of ``logs`` (in order) shows the speed controller's
    set point ``v_ref`` (the magnitude of the smoothed reference velocity, blue) and the
    robot's speed ``v`` (orange) against the frame number, with frames
    where the steering brake rule fired shaded grey and the mean
    ``|v_ref - v|`` in the panel title.  Three panels below show ``Kp``,
    ``Ki`` and ``Kd`` over frames, one line per entry, so a fixed gain is a
    flat line and an adapted one moves.  The x axis is shared; the top
    axis also shows time in s.

    Parameters
    ----------
    logs : mapping of str to RunLog
        Run name (e.g. ``"fixed PID"``) to its log; each needs ``t``,
        ``v``, ``v_ref``, ``kp``, ``ki``, ``kd`` (``steer_brake`` is
        shaded when present).  The top time axis uses the first log's frame
        period.
    path : str or pathlib.Path
        Output PNG file.
    metrics : mapping of str to (RunMetrics or mapping), optional
        Per-run metrics keyed like ``logs``, printed in that run's panel
        title instead of the mean ``|v_ref - v|``: of a
        :class:`~gaavoid_cosim.experiments.metrics.RunMetrics` the paper's control
        error, mean ``|e|`` (m/s), RMSE (m/s) and IAE (m); of any other
        mapping every scalar entry.
    title : str, optional
        Figure title; default ``"Speed tracking: reference vs actual"``.
    dpi : int, optional
        Resolution of the PNG, dots per inch.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If ``logs`` is empty or a log is empty or lacks a column.
    """
    if not logs:
        raise ValueError("plot_speed_tracking needs at least one log")
    needed = ("t", "v", "v_ref", "kp", "ki", "kd")
    lengths = {name: _check_log(lg, needed) for name, lg in logs.items()}
    n_max = max(lengths.values())
    n_runs = len(logs)
    gains = (("kp", "Kp", "N·m·s/m"), ("ki", "Ki", "N·m/m"), ("kd", "Kd", "N·m·s²/m"))

    with rc_context(_RC):
        heights = [2.6] * n_runs + [1.3] * 3
        fig = Figure(figsize=(10, sum(heights) + 1.2), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(n_runs + 3, 1, sharex=True, height_ratios=heights)
        v_top = 0.0
        for i, (name, lg) in enumerate(logs.items()):
            ax = axes[i]
            frames = np.arange(lengths[name])
            v_ref = np.asarray(lg["v_ref"], dtype=float)
            v = np.asarray(lg["v"], dtype=float)
            marker = "o" if lengths[name] == 1 else None
            if "steer_brake" in lg.columns and np.any(lg["steer_brake"] > 0.5):
                ax.fill_between(
                    frames,
                    0,
                    1,
                    where=np.asarray(lg["steer_brake"]) > 0.5,
                    transform=ax.get_xaxis_transform(),
                    color="0.85",
                    step="mid",
                    lw=0,
                    label="steering brake on",
                )
            ax.plot(
                frames, v_ref, color=_REF_COLOUR, lw=1.6, marker=marker, label="reference |v_ref|"
            )
            ax.plot(frames, v, color=_ACT_COLOUR, lw=1.6, marker=marker, label="actual speed v")
            v_top = max(v_top, float(np.nanmax(v_ref)), float(np.nanmax(v)))
            run_metrics = (metrics or {}).get(name)
            if run_metrics:
                sub = _wrap(_format_metrics(run_metrics, _TRACKING_KEYS), 110)
            else:
                err = v_ref - v
                sub = (
                    f"mean |v_ref − v| = {np.nanmean(np.abs(err)):.3f} m/s, "
                    f"RMS = {np.sqrt(np.nanmean(err**2)):.3f} m/s"
                )
            ax.set_title(f"{name} — {sub}", loc="left", pad=22 if i == 0 else 6)
            ax.set_ylabel("speed (m/s)")
            ax.legend(loc="upper right", ncols=3)
            ax.grid(alpha=0.3)
        for i in range(n_runs):
            axes[i].set_ylim(0.0, 1.15 * max(v_top, 0.1) + 0.3)

        for g, (col, label, unit) in enumerate(gains):
            ax = axes[n_runs + g]
            for i, (name, lg) in enumerate(logs.items()):
                frames = np.arange(lengths[name])
                ax.plot(
                    frames,
                    np.asarray(lg[col], dtype=float),
                    color=_ENTRY_COLOURS[i % len(_ENTRY_COLOURS)],
                    ls=["-", "--", "-.", ":"][i % 4],
                    lw=1.5,
                    marker="o" if lengths[name] == 1 else None,
                    label=name,
                )
            ax.set_ylabel(f"{label}\n({unit})")
            ax.grid(alpha=0.3)
            ax.margins(y=0.15)
            if g == 0:
                ax.set_title("PID gains", loc="left")
                ax.legend(
                    loc="lower right",
                    bbox_to_anchor=(1.0, 1.0),
                    ncols=min(n_runs, 4),
                    frameon=False,
                )
        axes[-1].set_xlabel("frame")
        axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
        axes[-1].set_xlim(-0.5, max(n_max - 1, 1) + 0.5)

        first = next(iter(logs.values()))
        t0 = np.asarray(first["t"], dtype=float)
        h = float(np.median(np.diff(t0))) if len(t0) > 1 else 1.0 / 30.0
        top = axes[0].secondary_xaxis("top", functions=(lambda f: f * h, lambda s: s / h))
        top.set_xlabel("time (s)")
        fig.suptitle(title or "Speed tracking: reference vs actual")
        path = Path(path)
        fig.savefig(path, dpi=dpi)
    return path


# --------------------------------------------------------------------------- animation

_GIF_RC: dict[RcKeyType, Any] = {"font.size": 7, "axes.titlesize": 9, "axes.labelsize": 7}

#: Colours every GIF palette keeps exactly, besides those of the first frame.
_GIF_SWATCHES = ("red", "0.35", "black", "white", "tab:blue", _OBSTACLE_COLOUR, "darkred")


def _gif_palette(first: Image.Image, colours: int = 96) -> Image.Image:
    """One palette for all GIF frames: the first frame's colours plus fixed swatches.

    A shared palette keeps colours steady between frames and lets the GIF
    encoder store only what changed.
    """
    w, h = first.size
    strip = Image.new("RGB", (w, h + 12), "white")
    strip.paste(first, (0, 0))
    band = w // len(_GIF_SWATCHES)
    for i, colour in enumerate(_GIF_SWATCHES):
        rgb = tuple(int(round(255 * c)) for c in to_rgba(colour)[:3])
        strip.paste(Image.new("RGB", (band, 12), rgb), (i * band, h))
    return strip.quantize(colors=colours, method=Image.Quantize.MEDIANCUT)


def gif_frame_indices(n: int, stride: int, max_frames: int) -> np.ndarray:
    """Log rows shown as GIF frames.

    Every ``stride``-th row from row 0; if that gives more than
    ``max_frames`` rows, ``max_frames`` of them spread evenly (first and
    last kept), so the whole run is always shown.

    Parameters
    ----------
    n : int
        Number of log rows (frames of the run), >= 1.
    stride : int
        Rows per GIF frame, >= 1.
    max_frames : int
        Upper bound on the GIF frame count, >= 1.

    Returns
    -------
    numpy.ndarray of int
        ``min(ceil(n / stride), max_frames)`` increasing row indices.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1 log rows, got {n!r}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride!r}")
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
    idx = np.arange(0, n, stride)
    if idx.size > max_frames:
        idx = idx[np.round(np.linspace(0, idx.size - 1, max_frames)).astype(int)]
    return idx


def animate_run(
    log: RunLog,
    scenario: Scenario,
    path: str | Path,
    fps: float = 15,
    stride: int = 2,
    max_frames: int = 400,
    *,
    title: str | None = None,
    figsize: tuple[float, float] = (4.0, 6.0),
    dpi: int = 60,
    trail: float | None = None,
    sensing_range: float | None = None,
) -> Path:
    """Write an animated GIF of the run.

    Each GIF frame shows the plane and goal, the obstacles as moving disks
    (solid when perceived, by the scenario's perception rule with
    ``sensing_range``, faint otherwise), the
    footprint rotated by ``psi`` (red while it touches a disk), its trail, a
    faint circle of the sensing range, the smoothed reference velocity as an
    arrow (length = distance covered in 1 s at that velocity, m), and the
    time and speed in the title.  With the defaults (30 Hz log, ``stride``
    2, 15 fps) the GIF plays at about real time (70 ms per frame, 7 % slow).
    Frames are drawn by blitting the moving artists over a static background
    and share one 96-colour palette.

    Parameters
    ----------
    log : RunLog
        Needs ``t``, ``x``, ``y``, ``psi``, ``v``, ``v_ref_x``, ``v_ref_y``
        and the obstacle arrays.
    scenario : Scenario
        The plane, start, goal and footprint.
    path : str or pathlib.Path
        Output GIF file.
    fps : float, optional
        GIF frames per second; GIF stores delays in whole 10 ms steps, so
        the delay is ``1 / fps`` rounded to 10 ms (15 fps: 70 ms).
    stride : int, optional
        Log rows per GIF frame.
    max_frames : int, optional
        Upper bound on the GIF frame count; see :func:`gif_frame_indices`.
    title : str, optional
        Text before the time in each frame's title.
    figsize : tuple of float, optional
        Figure size, inches.
    dpi : int, optional
        Pixels per inch of the GIF.
    trail : float, optional
        Length of the drawn trail, s; default: the whole path so far.
    sensing_range : float, optional
        Radius of the drawn sensing circle, m; default the scenario's
        ``perception.range`` (4 m in the paper; no circle if infinite).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        On a bad argument, an empty log, a missing column or inconsistent
        obstacle arrays.
    """
    rng_m = float(scenario.perception.range if sensing_range is None else sensing_range)
    if not rng_m > 0:
        raise ValueError(f"sensing_range must be > 0 m, got {sensing_range!r}")
    surface = scenario.perception.measure == "surface"
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    if trail is not None and not trail > 0:
        raise ValueError(f"trail must be > 0 s or None, got {trail!r}")
    n = _check_log(log, ("t", "x", "y", "psi", "v", "v_ref_x", "v_ref_y"))
    rows = gif_frame_indices(n, int(stride), int(max_frames))
    cols = {c: np.asarray(log.columns[c], dtype=float) for c in ("t", "x", "y", "psi", "v")}
    t, x, y, psi, v = (cols[c] for c in ("t", "x", "y", "psi", "v"))
    vrx = np.asarray(log["v_ref_x"], dtype=float)
    vry = np.asarray(log["v_ref_y"], dtype=float)
    pos, radii = _obstacles(log, n, scenario)
    half = _half_extents(scenario)
    if radii.size:
        dist = footprint_disk_distance_frames(x, y, psi, half, pos, radii)
        touching = np.any(dist <= 0.0, axis=1)
    else:
        touching = np.zeros(n, bool)
    head = f"{title} — " if title else ""

    with rc_context(_GIF_RC):
        fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        _draw_plane(ax, scenario, lw=1.5)
        ax.set_xlabel("x (m)", labelpad=1)
        ax.set_ylabel("y (m)", labelpad=1)
        sensed = f"circle: {rng_m:g} m sensing" if math.isfinite(rng_m) else "all sensed"
        fig.supxlabel(
            f"arrow: v_ref over 1 s · {sensed} · faint: not sensed",
            fontsize=_GIF_RC["font.size"] - 1,
            color="0.3",
        )
        sense = Circle((x[0], y[0]), min(rng_m, 1e6), fill=False, ec="tab:blue", alpha=0.35, lw=0.8)
        sense.set_visible(math.isfinite(rng_m))
        ax.add_patch(sense)
        plane = Rectangle(
            (0, 0), scenario.plane.width, scenario.plane.length, transform=ax.transData
        )
        sense.set_clip_path(plane)
        disks = EllipseCollection(
            2 * radii,
            2 * radii,
            np.zeros(radii.size),
            units="xy",
            offsets=pos[0] if radii.size else np.zeros((0, 2)),
            offset_transform=ax.transData,
            facecolors=_OBSTACLE_COLOUR,
            edgecolors="darkred",
            linewidths=0.5,
            zorder=3,
        )
        ax.add_collection(disks)
        (trail_line,) = ax.plot([], [], color="0.3", lw=1.0, zorder=4)
        body = Polygon(
            footprint_corners(x[0], y[0], psi[0], half), closed=True, ec="black", lw=0.6, zorder=5
        )
        ax.add_patch(body)
        arrow = ax.quiver(
            [x[0]],
            [y[0]],
            [vrx[0]],
            [vry[0]],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="tab:blue",
            width=0.014,
            zorder=6,
        )
        ax.set_title(f"{head}t = {t[-1]:5.2f} s   v = {np.nanmax(v):.2f} m/s")
        # Settle the layout once (with the widest title), keep the static background,
        # then blit only the moving parts.
        canvas.draw()
        fig.set_layout_engine("none")
        moving = [sense, disks, trail_line, body, arrow, ax.title]
        for artist in moving:
            artist.set_animated(True)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)

        red = np.array(to_rgba(_OBSTACLE_COLOUR))
        palette: Image.Image | None = None
        images = []
        for k in rows:
            canvas.restore_region(background)
            sense.set_center((x[k], y[k]))
            if radii.size:
                disks.set_offsets(pos[k])
                gap = np.hypot(pos[k, :, 0] - x[k], pos[k, :, 1] - y[k]) - surface * radii
                fc = np.tile(red, (radii.size, 1))
                fc[:, 3] = np.where(gap <= rng_m, 0.9, 0.3)
                # An (N, 4) RGBA array is a valid colour list; the stub takes sequences only.
                disks.set_facecolor(fc)  # type: ignore[arg-type]
            k0 = 0 if trail is None else int(np.searchsorted(t, t[k] - trail))
            trail_line.set_data(x[k0 : k + 1], y[k0 : k + 1])
            body.set_xy(footprint_corners(x[k], y[k], psi[k], half))
            body.set_facecolor("red" if touching[k] else "0.35")
            arrow.set_offsets([[x[k], y[k]]])
            arrow.set_UVC([vrx[k]], [vry[k]])
            ax.title.set_text(f"{head}t = {t[k]:5.2f} s   v = {v[k]:.2f} m/s")
            for artist in moving:
                ax.draw_artist(artist)
            frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
            if palette is None:
                palette = _gif_palette(frame)
            images.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))

        path = Path(path)
        duration = max(10 * round(100.0 / fps), 10)  # GIF delays are whole 10 ms steps
        images[0].save(
            path,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=duration,
            loop=0,
        )
    return path
