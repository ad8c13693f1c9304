"""``gaavoid report plants``: the same seeds on every plant, in one report.

The plants (the catalogue, :mod:`gaavoid_cosim.studies.plant_catalogue`) are
built into a work directory, the study (:mod:`gaavoid_cosim.studies.plants`)
runs them and returns its numbers, and this module renders them through the
document model (:class:`~gaavoid_cosim.reports.document.ReportDocument`):
``report.md``, ``report.html`` (figures embedded), ``figures/*.png`` and
``runs.csv`` (one row per run).  The catalogue's and the study's names are
re-exported here, so ``gaavoid_cosim.reports.plants.prepare_plants`` and the
others keep working.
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaavoid_cosim.experiments.metrics import STANDSTILL_SPEED, longest_standstill
from gaavoid_cosim.experiments.outfolder import written
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.render import cell as _fmt
from gaavoid_cosim.reports.render import png
from gaavoid_cosim.studies.plant_catalogue import (
    FOREIGN,
    FOREIGN_DIR,
    PLANT_NAMES,
    ForeignBuildError,
    PlantEntry,
    UserPlant,
    build_foreign_fmu,
    build_python_fmus,
    prepare_plants,
    user_entries,
)
from gaavoid_cosim.studies.plants import (
    CONTACT_TEST_LEVEL,
    DEFAULT_OUT,
    RUN_KEYS,
    TARGET_CONTACT_RATIO,
    TARGET_STANDSTILL,
    TARGET_SUCCESS,
    PlantsReportConfig,
    PlantsStudy,
    prediction_error,
    run_plants_study,
    target_rows,
)

__all__ = [
    "DEFAULT_OUT",
    "FOREIGN",
    "FOREIGN_DIR",
    "ForeignBuildError",
    "PLANT_NAMES",
    "UserPlant",
    "PlantEntry",
    "PlantsReport",
    "PlantsReportConfig",
    "build_foreign_fmu",
    "build_python_fmus",
    "longest_standstill",
    "prediction_error",
    "prediction_table",
    "prepare_plants",
    "run_plants_report",
    "summary_table",
    "target_rows",
    "target_table",
    "user_entries",
]


@dataclass(frozen=True)
class PlantsReport:
    """What :func:`run_plants_report` wrote.

    Attributes
    ----------
    rows : list of dict
        One per (plant, planner, seed): the run's metrics.
    summary : list of dict
        One per (plant, planner): success rate, mean travel time, collisions,
        longest standstill, control error.
    markdown, html, csv : pathlib.Path
        The files.
    figures : list of pathlib.Path
        PNG files.
    plants : list of PlantEntry
        The plants run.
    prediction : list of dict
        Per plant: the rollout's prediction error over one second
        (:func:`prediction_error`); empty when not measured.
    """

    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    markdown: Path
    html: Path
    csv: Path
    figures: list[Path] = field(default_factory=list)
    plants: list[PlantEntry] = field(default_factory=list)
    prediction: list[dict[str, Any]] = field(default_factory=list)


def run_plants_report(
    config: PlantsReportConfig | None = None, *, progress: bool = False
) -> PlantsReport:
    """Build every plant, run the same seeds on each, write the report.

    Parameters
    ----------
    config : PlantsReportConfig, optional
    progress : bool
        Show a progress bar of the runs on stderr.

    Returns
    -------
    PlantsReport
    """
    config = config or PlantsReportConfig()
    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    work = config.work_dir or out / "fmus"
    if progress and config.plants:
        print(f"plants: building {len(config.plants)} FMUs in {work} ...", file=sys.stderr)
    entries = prepare_plants(work, config.plants) if config.plants else []
    entries += user_entries(config.user_plants, [e.name for e in entries])
    study = run_plants_study(config, entries, progress=progress)
    csv_path = _write_csv(list(study.rows), out / "runs.csv")
    html_path, md_path, figures = _document(study, config).write(out, "Plant comparison")
    return PlantsReport(
        list(study.rows),
        list(study.summary),
        md_path,
        html_path,
        csv_path,
        figures,
        list(study.plants),
        list(study.prediction),
    )


# ------------------------------------------------------------------ writing


def target_table(rows: list[dict[str, Any]]) -> list[list[str]]:
    """:func:`target_rows` as text cells, a header row first."""
    head = [
        "plant",
        "arrival",
        "contact onsets / run",
        "95 % interval",
        "reference's",
        "contacts vs reference",
        "longest standstill (s)",
        "targets",
    ]
    body = []
    for r in rows:
        lo, hi = r.get("collisions_interval", (math.nan, math.nan))
        contacts = r.get("contacts", "met" if r["met"] else "missed")
        if math.isfinite(r.get("contact_p", math.nan)):
            contacts += f" (p = {r['contact_p']:.2f})"
        body.append(
            [
                r["plant"],
                f"{100 * r['arrival']:.0f} %",
                _fmt(r["collisions"]),
                f"{_fmt(lo)}–{_fmt(hi)}",
                _fmt(r["reference_collisions"]),
                contacts,
                _fmt(r["standstill"]),
                r.get("verdict", "met" if r["met"] else "missed"),
            ]
        )
    return [head, *body]


def _targets_intro(planner: str) -> str:
    return (
        f"Targets, {planner} planner: the goal in at least {100 * TARGET_SUCCESS:.0f} % of "
        f"the runs, contact onsets per run at most {TARGET_CONTACT_RATIO:g} times the "
        f"reference plant's, no standstill longer than {TARGET_STANDSTILL:g} s before the goal. "
        "The interval is the exact Poisson 95 % interval of the onsets per run. Contacts are "
        f"'met' at most {TARGET_CONTACT_RATIO:g} times the reference's, 'missed' when the exact "
        f"one-sided test shows more than {TARGET_CONTACT_RATIO:g} times (p < "
        f"{CONTACT_TEST_LEVEL:g}), 'undecided' in between: more seeds decide."
    )


def prediction_table(prediction: list[dict[str, Any]]) -> list[list[str]]:
    """The prediction errors as text cells, a header row first.

    Rows with ``before_*`` keys (:func:`run_plants_report`) also show the
    errors of the untold stack (the reference plant's model and steering law).
    """
    before = bool(prediction) and all("before_position" in r for r in prediction)
    head = [
        "plant",
        "kinematic class the rollout predicts with",
        "its speed and steering model",
        "position (mm)",
        "speed (m/s)",
        "course (mrad)",
    ]
    if before:
        head += ["untold: position (mm)", "speed (m/s)", "course (mrad)"]
    body = []
    for r in prediction:
        cells = [r["plant"], r["kinematics"], r.get("model_source", "")]
        keys = ("", "before_") if before else ("",)
        for k in keys:
            cells += [
                f"{1e3 * r[k + 'position']:.2f}",
                f"{r[k + 'speed']:.4f}",
                f"{1e3 * r[k + 'course']:.2f}",
            ]
        body.append(cells)
    return [head, *body]


def summary_table(summary: list[dict[str, Any]]) -> list[list[str]]:
    """The per-plant summary as text cells, a header row first."""
    head = [
        "plant",
        "planner",
        "success",
        "travel time (s)",
        "collisions / run",
        "longest standstill (s)",
        "min clearance (m)",
        "control error (paper)",
        "mean abs e (m/s)",
        "faults",
    ]
    body = [
        [
            s["plant"],
            s.get("planner", "paper"),
            f"{s['success']}/{s['runs']}",
            _fmt(s["travel_time"]),
            _fmt(s["collisions"]),
            _fmt(s.get("standstill", math.nan)),
            _fmt(s["min_clearance"], 3),
            _fmt(s["control_error_paper"], 3),
            _fmt(s["mean_abs_error"], 3),
            str(s["faults"]),
        ]
        for s in summary
    ]
    return [head, *body]


def _runs_table(rows: list[dict[str, Any]]) -> list[list[str]]:
    head = [
        "plant",
        "planner",
        "seed",
        "success",
        "travel time (s)",
        "collisions",
        "standstill (s)",
        "control error",
        "fault",
    ]
    body = [
        [
            r["plant"],
            r.get("planner", "paper"),
            str(r["seed"]),
            _fmt(r["success"]),
            _fmt(r["travel_time"]),
            str(r["collisions"]),
            _fmt(r.get("standstill", math.nan)),
            _fmt(r["control_error_paper"], 3),
            (r["error"][:60] + "...") if len(r["error"]) > 60 else (r["error"] or "-"),
        ]
        for r in rows
    ]
    return [head, *body]


def _intro(config: PlantsReportConfig) -> str:
    seeds = ", ".join(str(s) for s in config.seeds)
    limit = f"{config.duration:g} s" if config.duration else "the scenario's timeout"
    return (
        f"Scenario `{config.scenario}`, seeds {seeds}, {config.pid} PID, time limit {limit}, "
        f"planners {', '.join(config.planners)}. "
        "The same controllers on every plant (they read the plant's kinematic class); travel "
        "time is the mean over the runs that reached the goal; collisions are contact onsets; "
        "the longest standstill is the longest time below "
        f"{STANDSTILL_SPEED:g} m/s before the goal; control error (paper) is the Eq. 10 ratio."
    )


def _command(config: PlantsReportConfig) -> str:
    """The command line that makes this report (its seeds as ``--seeds N --first-seed F``).

    Seeds that are not one block ``F .. F+N-1`` (given through the Python API) have no
    command line; the report then names them in words.
    """
    seeds = config.seeds
    first = seeds[0] if seeds else 0
    if tuple(seeds) != tuple(range(first, first + len(seeds))):
        shown = ", ".join(str(s) for s in seeds)
        return f"run_plants_report(PlantsReportConfig(seeds=({shown}), ...))"
    cmd = f"gaavoid report plants --seeds {len(seeds)}"
    cmd += f" --first-seed {first}" if first else ""
    cmd += f" --scenario {config.scenario} --pid {config.pid}"
    cmd += f" --planners {','.join(config.planners)}"
    if tuple(config.plants) != tuple(PLANT_NAMES):
        cmd += f" --plants {','.join(config.plants)}"
    for own in config.user_plants:
        cmd += f" --plant {own.path}" + (f" --map {own.mapping}" if own.mapping else "")
    if config.duration:
        cmd += f" --duration {config.duration:g}"
    return cmd


def _told(rows: list[dict[str, Any]], plant: str) -> str:
    """What the stack was told about ``plant`` in its runs (one sentence)."""
    told = sorted(
        {(r.get("kinematics", ""), r.get("model_source", "")) for r in rows if r["plant"] == plant}
    )
    if not told or not told[0][0]:
        return ""
    return "Controllers told: " + "; ".join(f"{k}, rollout model from {m}" for k, m in told) + "."


def _prediction_intro() -> str:
    return (
        "Rollout prediction over one second: the worst deviation of the rollout planner's "
        "prediction from the co-simulated plant, over six commands held for 1 s after a "
        "40-frame warm-up. The model is the plant's kinematic class (declared or identified) "
        "with its speed and steering model from the FMU's parameters or identified; 'untold' "
        "is the same measurement with the stack not told the plant (the reference plant's "
        "model and steering law, as before the kinematic classes)."
    )


def _document(study: PlantsStudy, config: PlantsReportConfig) -> ReportDocument:
    """The report: summary, targets, prediction, plants, runs, figures."""
    rows = list(study.rows)
    doc = ReportDocument()
    doc.h(1, "Plant comparison")
    doc.p(_intro(config))
    _table(doc, summary_table(list(study.summary)))
    goal = target_rows(list(study.summary), "rollout")
    if goal:
        doc.h(2, "Targets")
        doc.p(_targets_intro("rollout"))
        _table(doc, target_table(goal))
    if study.prediction:
        doc.h(2, "Prediction")
        doc.p(_prediction_intro())
        _table(doc, prediction_table(list(study.prediction)))
    doc.h(2, "Plants")
    doc.items([f"**{e.name}**: {e.description}. {_told(rows, e.name)}" for e in study.plants])
    doc.h(2, "Runs")
    _table(doc, _runs_table(rows))
    doc.h(2, "Figures")
    for name, fig, caption in _figures(study.traces, config):
        doc.figure(name, fig, caption)
    doc.p(f"Made by `{_command(config)}`.")
    return doc


def _table(doc: ReportDocument, table: list[list[str]]) -> None:
    """A table made as header row + body rows (the form the command line prints too)."""
    doc.table(table[0], table[1:])


def _write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    keys = ["plant", "planner", "seed", *RUN_KEYS, "standstill", "kinematics", "model_source"]
    keys += ["frames", "wall_time", "error"]
    with written(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: r.get(k) for k in keys})
    return path


def _figures(traces: dict[str, dict], config: PlantsReportConfig) -> list[tuple[str, bytes, str]]:
    """The paths and footprints, and the speeds, of the first seed on every plant."""
    import matplotlib
    import numpy as np
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    from gaavoid_cosim.experiments.runner import resolve_scenario
    from gaavoid_cosim.world.geometry import footprint_corners

    scenario = resolve_scenario(config.scenario)
    half = np.asarray(scenario.robot.footprint, dtype=float) / 2
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    seed, planner = config.seeds[0], config.planners[-1]

    fig = Figure(figsize=(2.6 * len(traces), 5.2))
    axes = fig.subplots(1, len(traces), squeeze=False)
    for ax, (k, (name, tr)) in zip(axes[0], enumerate(traces.items()), strict=True):
        w, length = scenario.plane.width, scenario.plane.length
        ax.plot([0, w, w, 0, 0], [0, 0, length, length, 0], color="k", lw=1.5)
        gx, gy = scenario.goal.center
        sx, sy = scenario.goal.size
        ax.add_patch(Rectangle((gx - sx / 2, gy - sy / 2), sx, sy, color="g", alpha=0.3))
        if tr:
            c = colours[k % len(colours)]
            ax.plot(tr["x"], tr["y"], color=c, lw=1.5)
            every = max(int(round(1.0 / scenario.run.frame_period)), 1)
            for i in range(0, len(tr["t"]), every):
                corners = footprint_corners(tr["x"][i], tr["y"][i], tr["psi"][i], half)
                ax.fill(corners[:, 0], corners[:, 1], fill=False, ec=c, lw=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-0.5, w + 0.5)
        ax.set_ylim(-0.5, length + 0.5)
        ax.tick_params(labelsize=7)
    title = f"{scenario.name}, seed {seed}, {planner} planner: path and footprint every second"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    trajectories = ("trajectories", png(fig, dpi=90, tight=False), title)

    fig = Figure(figsize=(8, 3.5))
    ax = fig.subplots()
    for k, (name, tr) in enumerate(traces.items()):
        if tr:
            ax.plot(tr["t"], tr["v"], color=colours[k % len(colours)], label=name, lw=1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v (m/s)")
    title = f"speed, seed {seed}, {planner} planner"
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return [trajectories, ("speed", png(fig, dpi=90, tight=False), title[0].upper() + title[1:])]
