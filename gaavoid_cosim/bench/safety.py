"""The safety table: contacts of each planner on a block of seeds, every onset classified.

:func:`safety_runs` makes one co-simulated run per planner and seed
(:func:`gaavoid_cosim.experiments.runner.run`, the same stack and plant for
every planner), finds every contact onset in the run's log and classifies it
from that log alone (:func:`classify_onsets`).  :func:`safety_table` sums the
runs per planner with Wilson 95 % intervals for the rates and an exact
(Garwood) Poisson interval for the onsets per run.

Contact onset
    A frame at which the footprint's signed distance to an obstacle disk is
    ``<= 0`` while it was ``> 0`` the frame before
    (:func:`gaavoid_cosim.experiments.metrics.contact_onsets`).

Classes of an onset (the first that applies, :data:`ONSET_CLASSES`):

``spawn``
    Every decision from the run's first frame to the onset predicted a
    contact (a finite ``predicted_contact``): from its starting state the
    planner found no plan free of contact.  :func:`spawn_escapes` checks such
    a seed against a dense grid of held commands and the emergency brake.
``late``
    The obstacle had been perceived (surface within the sensing range of the
    robot's centre) for less than ``late_time`` (1 s) of continuous frames
    before the onset, and not from the first frame: it came into view too
    late to be avoided.  The bearing
    of the obstacle from the robot's course at the frame it came into view is
    recorded (``front`` within 45 degrees, ``side``, ``behind`` beyond 135).
``unannounced``
    No decision in the ``window`` (15 frames) before the onset predicted a
    contact: the planner believed its path clear, so its prediction (model,
    margins, obstacles it could not see) was wrong.
``standing``
    Announced (a finite ``predicted_contact`` in the window) and the robot
    slower than :data:`REST_SPEED` at the onset: an obstacle drove into a
    robot that had stopped.
``braking``
    Announced, moving, and the emergency brake (``planner_source == "brake"``)
    was among the decisions of the window.
``trapped``
    Announced, moving, not braking: no plan the planner judged was free of
    contact, and it drove the one whose contact was latest.

Flags recorded beside the class: ``bounced`` (the obstacle's velocity turned
in the 2 s before the onset: a wall bounce), ``fallback_frames`` (decisions of
the window that were fallbacks), ``lead_time`` (how long before the onset the
first of the contiguous predicted-contact decisions came, s), the bearing of
the obstacle at the onset and the closing speed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.experiments.intervals import poisson_rate, wilson

__all__ = [
    "ONSET_CLASSES",
    "format_table",
    "read_rows",
    "REST_SPEED",
    "ClassifyConfig",
    "classify_onsets",
    "safety_runs",
    "safety_table",
    "spawn_escapes",
    "standing_contact",
]

#: Below this speed (m/s) the robot counts as standing at an onset.
REST_SPEED = 0.05

#: Classes of a contact onset, in the order they are tried (module docstring).
ONSET_CLASSES = ("spawn", "late", "unannounced", "standing", "braking", "trapped")


@dataclass(frozen=True)
class ClassifyConfig:
    """Thresholds of :func:`classify_onsets`.

    Parameters
    ----------
    late_time : float
        An obstacle perceived for less than this before the onset is ``late``, s.
    window : int
        Frames before the onset searched for predicted contacts and fallbacks.
    bounce_time : float
        A turn of the obstacle's velocity this long before the onset counts
        as a bounce, s.
    """

    late_time: float = 1.0
    window: int = 15
    bounce_time: float = 2.0

    def __post_init__(self) -> None:
        for name in ("late_time", "bounce_time"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"ClassifyConfig.{name} must be finite and > 0 s, got {val!r}")
        w = self.window
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise ValueError(f"ClassifyConfig.window must be an integer >= 1 frame, got {w!r}")


def _sector(angle: float) -> str:
    a = abs(math.remainder(angle, 2.0 * math.pi))
    return "front" if a <= math.pi / 4 else ("behind" if a >= 3 * math.pi / 4 else "side")


def classify_onsets(
    log: Any, scenario: Any, config: ClassifyConfig | None = None
) -> list[dict[str, Any]]:
    """Every contact onset of a run, classified from its log (module docstring).

    Parameters
    ----------
    log : RunLog
        The run's log (positions, course, speed, the planner's source and
        predicted contact, obstacle positions).
    scenario : Scenario
        The run's scenario (footprint, sensing range, frame period).
    config : ClassifyConfig, optional

    Returns
    -------
    list of dict
        One per onset, in frame order: ``frame``, ``t`` (s), ``obstacle``,
        ``cls`` (one of :data:`ONSET_CLASSES`), ``speed`` (m/s), ``seen_for``
        (s), ``seen_from`` and ``bearing`` (``front``/``side``/``behind``),
        ``lead_time`` (s, NaN when not announced), ``fallback_frames``,
        ``braking``, ``bounced``, ``closing_speed`` (m/s), ``depth`` (the
        contact's deepest signed distance, m).
    """
    from gaavoid_cosim.core.planning import DECISION_SOURCES
    from gaavoid_cosim.experiments.metrics import clearances, contact_onsets

    c = config if config is not None else ClassifyConfig()
    d = clearances(log, scenario)
    onsets = contact_onsets(d)
    if not onsets.any():
        return []
    h = scenario.run.frame_period
    x = np.asarray(log["x"], float)
    y = np.asarray(log["y"], float)
    course = np.asarray(log["course"], float)
    v = np.asarray(log["v"], float)
    src = np.asarray(log["planner_source"], float)
    pred = np.asarray(log["predicted_contact"], float)
    pos = np.asarray(log.obstacle_positions, float)
    radii = np.asarray(scenario.obstacle_radii(), float)
    centre = np.hypot(pos[:, :, 0] - x[:, None], pos[:, :, 1] - y[:, None])
    measure = scenario.perception.measure
    seen = (centre - radii[None, :] if measure == "surface" else centre) <= (
        scenario.perception.range
    )
    brake = float(DECISION_SOURCES.index("brake"))
    fallback = {float(DECISION_SOURCES.index(s)) for s in ("fan", "longest_ttc", "stop", "brake")}
    late_frames = int(round(c.late_time / h))
    bounce_frames = int(round(c.bounce_time / h))
    out: list[dict[str, Any]] = []
    for k, j in zip(*np.nonzero(onsets), strict=True):
        k, j = int(k), int(j)
        # continuous perception up to the frame before the onset
        n_seen = 0
        i = k - 1
        while i >= 0 and seen[i, j]:
            n_seen += 1
            i -= 1
        first = k - n_seen
        rel0 = pos[first, j] - (x[first], y[first])
        seen_from = _sector(math.atan2(rel0[1], rel0[0]) - course[first])
        rel = pos[k, j] - (x[k], y[k])
        bearing = _sector(math.atan2(rel[1], rel[0]) - course[k])
        lo = max(0, k - c.window)
        win_pred = pred[lo : k + 1]
        announced = bool(np.isfinite(win_pred).any())
        lead = math.nan
        pred_start = -1
        if announced:
            i = k
            while i > 0 and not np.isfinite(pred[i]):
                i -= 1
            while i > 0 and np.isfinite(pred[i - 1]):
                i -= 1
            lead = (k - i) * h
            pred_start = i
        win_src = src[lo:k]
        braking = bool(np.any(win_src == brake))
        fb = int(sum(s in fallback for s in win_src.tolist()))
        vel = np.diff(pos[max(0, k - bounce_frames) : k + 1, j], axis=0)
        turned = vel[1:] * vel[:-1] < 0.0
        bounced = bool(len(vel) > 1 and turned.any())
        # closing speed: rate of the centre distance over the last frame
        closing = (centre[k - 1, j] - centre[k, j]) / h if k > 0 else math.nan
        end = k
        while end + 1 < len(d) and d[end + 1, j] <= 0.0:
            end += 1
        if pred_start == 0:
            cls = "spawn"
        elif n_seen < late_frames and first > 0:
            cls = "late"
        elif not announced:
            cls = "unannounced"
        elif abs(v[k]) < REST_SPEED:
            cls = "standing"
        elif braking:
            cls = "braking"
        else:
            cls = "trapped"
        out.append(
            {
                "frame": k,
                "t": k * h,
                "obstacle": j,
                "cls": cls,
                "speed": float(v[k]),
                "seen_for": n_seen * h,
                "seen_from": seen_from,
                "bearing": bearing,
                "lead_time": lead,
                "fallback_frames": fb,
                "braking": braking,
                "bounced": bounced,
                "closing_speed": float(closing),
                "depth": float(d[k : end + 1, j].min()),
            }
        )
    return out


def spawn_escapes(
    seed: int,
    *,
    scenario: str = "paper",
    plant: str | Path | None = None,
    grid: int = 71,
) -> dict[str, float]:
    """Is a contact avoidable from the run's starting state? The rollout model's answer.

    The first frame of a rollout-mode run of ``seed`` is recorded; every held
    command of a ``grid x grid`` lattice over the disk ``|c| <= v_max`` (each
    judged, as the planner judges it, by the better of its held and
    sequence plans) and the emergency brake are then rolled out from that
    state over the planner's horizon and tail.

    Parameters
    ----------
    seed : int
    scenario : str
    plant : path, optional
        FMU; default the reference plant.
    grid : int
        Lattice points per axis, ``>= 2``.

    Returns
    -------
    dict
        ``commands`` (judged), ``contact_free`` (of them, no predicted contact
        within the horizon and tail), ``latest_contact`` (s, the latest first
        contact of any command or the brake; inf: some command has none),
        ``brake_contact`` (s).
    """
    from gaavoid_cosim.bench.planner import RecordingPlanner, _planner
    from gaavoid_cosim.controllers.rollout import OUTPUTS
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise ValueError(f"spawn_escapes: grid must be an integer >= 2, got {grid!r}")
    config = RunConfig(scenario=scenario, planner="rollout", seed=seed, plant=plant)
    frame_rate = config.scenario_object().run.frame_rate
    rec = RecordingPlanner(_planner(config, frame_rate))
    run(replace(config, duration=1.0 / frame_rate), planner=rec)
    ev = rec.planner.evaluator
    bound = ev.bind(rec.inputs[0])
    v_max = ev.config.v_max
    g = np.linspace(-v_max, v_max, grid)
    gx, gy = np.meshgrid(g, g)
    keep = gx**2 + gy**2 <= v_max**2 * (1 + 1e-12)
    commands = np.column_stack([gx[keep], gy[keep]])
    fc_col = OUTPUTS.index("first_contact")
    table = bound._table(commands, full=True)
    brake = bound._table(np.zeros((1, 2)), brake=True, full=True)
    total = bound._total
    h = 1.0 / frame_rate
    fc = table[:, fc_col]
    free = int((fc > total).sum())
    latest = max(float(fc.max()), float(brake[0, fc_col]))
    return {
        "commands": len(commands),
        "contact_free": free,
        "latest_contact": math.inf if latest > total else latest * h,
        "brake_contact": math.inf if brake[0, fc_col] > total else float(brake[0, fc_col]) * h,
    }


def standing_contact(seed: int, *, scenario: str = "paper", within: float = 2.0) -> float:
    """When an obstacle first touches a robot that stands at the start, s (inf: not ``within``).

    The world of ``seed`` is stepped frame by frame as a run steps it, the
    footprint held at the scenario's start pose; no plant or planner runs.  A
    short time marks a start no planner may escape (compare
    :func:`spawn_escapes`).

    Parameters
    ----------
    seed : int
    scenario : str
        Packaged scenario name or TOML path.
    within : float
        How long to look, s, ``> 0``.
    """
    from gaavoid_cosim.experiments.runner import resolve_scenario
    from gaavoid_cosim.world.geometry import footprint_disk_distance
    from gaavoid_cosim.world.runtime import World

    if not (math.isfinite(within) and within > 0.0):
        raise ValueError(f"standing_contact: within must be finite and > 0 s, got {within!r}")
    sc = resolve_scenario(scenario)
    world = World(sc, seed)
    h = sc.run.frame_period
    x, y = sc.robot.start
    for k in range(int(round(within / h)) + 1):
        obs = world.obstacles()
        d = footprint_disk_distance(
            x, y, sc.robot.course, sc.robot.half_extents, obs.positions, obs.radii
        )
        if (d <= 0.0).any():
            return k * h
        world.step(h)
    return math.inf


def _one(
    planner: str, scenario: str, seed: int, plant: str | None, interface: str = "auto"
) -> dict[str, Any]:
    """One run and its classified onsets (worker side)."""
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    config = RunConfig(
        scenario=scenario, planner=planner, seed=seed, plant=plant, interface=interface
    )
    result = run(config)
    m = result.metrics()
    onsets = classify_onsets(result.log, result.scenario) if result.error is None else []
    return {
        "planner": planner,
        "scenario": scenario,
        "seed": seed,
        "success": bool(m.success),
        "travel_time": m.travel_time,
        "onsets": len(onsets),
        "wall_contacts": m.wall_contacts,
        "left_plane": bool(m.left_plane),
        "min_clearance": m.min_clearance,
        "frames": len(result.log),
        "wall_time": result.wall_time,
        "error": result.error,
        "contacts": onsets,
    }


def safety_runs(
    planners: Sequence[str],
    seeds: Iterable[int],
    *,
    scenario: str = "paper",
    plant: str | Path | None = None,
    interface: str = "auto",
    jobs: int = 1,
    out: str | Path | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """One run per planner and seed, every onset classified.

    Parameters
    ----------
    planners : sequence of str
        Planner names (:func:`gaavoid_cosim.controllers.registry.planner_names`).
    seeds : iterable of int
        The seeds, the same for every planner.
    scenario : str
        Packaged scenario name or TOML path.
    plant : path, optional
        FMU; default the reference plant.
    interface : {"auto", "me", "cs"}
        FMI interface the runs step (:attr:`RunConfig.interface
        <gaavoid_cosim.experiments.config.RunConfig.interface>`).
    jobs : int
        Worker processes, ``>= 1``.
    out : path, optional
        JSON-lines file each run's row is appended to as it ends (a crash
        keeps the finished runs).
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    list of dict
        One row per run (:func:`_one`), in seed order, the planners in turn.
    """
    from gaavoid_cosim.controllers.registry import check_name
    from gaavoid_cosim.experiments.config import INTERFACES
    from gaavoid_cosim.experiments.executor import Executor
    from gaavoid_cosim.experiments.runner import default_plant_path

    seed_list = [int(s) for s in seeds]
    if not seed_list:
        raise ValueError("safety_runs: seeds must name at least one seed")
    for name in planners:
        check_name(name)
    if interface not in INTERFACES:
        raise ValueError(f"safety_runs: interface must be one of {INTERFACES}, got {interface!r}")
    plant_s = str(plant) if plant is not None else str(default_plant_path())
    # seed-major: a batch cut short still has every planner on the same first seeds
    tasks = [(p, scenario, s, plant_s, interface) for s in seed_list for p in planners]
    rows: list[dict[str, Any]] = []
    fh = open(out, "a", encoding="utf-8") if out is not None else None  # noqa: SIM115
    try:
        with Executor(min(jobs, os.cpu_count() or 1)) as ex:
            for row in ex.imap(_one, tasks, progress="safety runs" if progress else None):
                rows.append(row)
                if fh is not None:
                    fh.write(json.dumps(row, allow_nan=True) + "\n")
                    fh.flush()
    finally:
        if fh is not None:
            fh.close()
    return rows


def safety_table(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per planner: runs, clean share, onsets per run, arrival, each with its 95 % interval.

    Parameters
    ----------
    rows : sequence of dict
        From :func:`safety_runs` (or read back from its JSON-lines file).

    Returns
    -------
    dict
        Planner -> ``runs``, ``seeds`` (first, last), ``clean`` (arrived with no
        onset) with ``clean_ci`` (Wilson), ``onsets`` (count), ``onsets_per_run``
        with ``onsets_ci`` (Garwood), ``arrived`` with ``arrived_ci`` (Wilson),
        ``classes`` (onsets per class), ``travel_time`` (mean over the runs
        that arrived, s), ``min_clearance`` (m), ``wall_contacts`` (wall-contact
        onsets, counted apart from the obstacle onsets), ``wall_runs`` (runs
        with a wall contact), ``left_plane`` (runs whose centre left the plane,
        failures), ``errors``.  Rows written before walls were counted count
        none.
    """
    out: dict[str, dict[str, Any]] = {}
    for p in dict.fromkeys(r["planner"] for r in rows):
        rs = [r for r in rows if r["planner"] == p]
        n = len(rs)
        clean = sum(r["success"] and r["onsets"] == 0 for r in rs)
        arrived = sum(bool(r["success"]) for r in rs)
        count = sum(r["onsets"] for r in rs)
        classes = {c: 0 for c in ONSET_CLASSES}
        for r in rs:
            for o in r["contacts"]:
                classes[o["cls"]] += 1
        seeds = [r["seed"] for r in rs]
        out[p] = {
            "runs": n,
            "seeds": (min(seeds), max(seeds)),
            "clean": clean / n,
            "clean_ci": wilson(clean, n),
            "onsets": count,
            "onsets_per_run": count / n,
            "onsets_ci": poisson_rate(count, n),
            "arrived": arrived / n,
            "arrived_ci": wilson(arrived, n),
            "classes": classes,
            "travel_time": float(np.mean([r["travel_time"] for r in rs if r["success"]]))
            if arrived
            else math.nan,
            "min_clearance": float(np.nanmin([r["min_clearance"] for r in rs])),
            "wall_contacts": sum(int(r.get("wall_contacts") or 0) for r in rs),
            "wall_runs": sum(bool(r.get("wall_contacts")) for r in rs),
            "left_plane": sum(bool(r.get("left_plane")) for r in rs),
            "errors": sum(r["error"] is not None for r in rs),
        }
    return out


def format_table(table: dict[str, dict[str, Any]]) -> str:
    """The safety table as Markdown (intervals in brackets)."""
    head = (
        "| planner | runs | seeds | clean [95 % CI] | onsets/run [95 % CI] | arrived [95 % CI] "
        "| travel s | min clearance m | wall contacts (runs) | left plane | onsets by class |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for p, a in table.items():
        cls = ", ".join(f"{k} {v}" for k, v in a["classes"].items() if v) or "none"
        lines.append(
            f"| {p} | {a['runs']} | {a['seeds'][0]}-{a['seeds'][1]} "
            f"| {a['clean']:.4f} [{a['clean_ci'][0]:.4f}, {a['clean_ci'][1]:.4f}] "
            f"| {a['onsets_per_run']:.4f} [{a['onsets_ci'][0]:.4f}, {a['onsets_ci'][1]:.4f}] "
            f"| {a['arrived']:.4f} [{a['arrived_ci'][0]:.4f}, {a['arrived_ci'][1]:.4f}] "
            f"| {a['travel_time']:.2f} | {a['min_clearance']:.3f} "
            f"| {a['wall_contacts']} ({a['wall_runs']}) | {a['left_plane']} | {cls} |"
        )
    return "\n".join(lines)


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a JSON-lines file written by :func:`safety_runs`."""
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def print_safety(
    rows: Sequence[dict[str, Any]],
    *,
    scenario: str = "paper",
    plant: str | Path | None = None,
    spawn_check: bool = False,
    printer: Callable[[str], None] = print,
) -> None:
    """Print the table of ``rows``, one line per classified onset and, optionally, spawn checks.

    Parameters
    ----------
    rows : sequence of dict
        Rows of :func:`safety_runs`.
    scenario : str
        The scenario the rows ran (for the spawn checks).
    plant : path, optional
        The plant the rows ran (for the spawn checks); default the reference plant.
    spawn_check : bool
        Check every seed with a ``spawn`` onset with :func:`spawn_escapes`.
    printer : callable
        Where the lines go.
    """
    printer(format_table(safety_table(rows)))
    for r in rows:
        for o in r["contacts"]:
            printer(
                f"{r['planner']} seed {r['seed']} t {o['t']:.2f} s obstacle {o['obstacle']} "
                f"{o['cls']}: v {o['speed']:.2f} m/s, seen {o['seen_for']:.2f} s from "
                f"{o['seen_from']}, hit from {o['bearing']}, lead {o['lead_time']:.2f} s, "
                f"fallbacks {o['fallback_frames']}, bounced {o['bounced']}, "
                f"closing {o['closing_speed']:.2f} m/s, depth {o['depth']:.3f} m"
            )
    if not spawn_check:
        return
    seeds = sorted({r["seed"] for r in rows if any(o["cls"] == "spawn" for o in r["contacts"])})
    for seed in seeds:
        e = spawn_escapes(seed, scenario=scenario, plant=plant)
        printer(
            f"spawn check seed {seed}: {e['contact_free']} of {e['commands']} held commands "
            f"free of contact; latest first contact {e['latest_contact']:.3f} s "
            f"(emergency brake {e['brake_contact']:.3f} s)"
        )
