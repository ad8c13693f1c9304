"""``gaavoid report plants``: the same seeds on every plant, in one table.

The catalogue holds six plants that satisfy the plant interface contract:

===========  =======================================================  =====================
name         what                                                     FMU
===========  =======================================================  =====================
reference    the paper's robot: four-wheel steering, body fixed       CasADi, FMI 3.0 ME
bicycle      car-like kinematic bicycle, centre between the axles     CasADi, FMI 3.0 ME
tyre         four steered wheels on slipping tyres, rigid-body yaw    CasADi, FMI 3.0 ME
cs2_robot    the reference equations in Python, RK4 inside the FMU    pythonfmu, FMI 2.0 CS
cs3_rover    compass degrees, km/h, total torque, motor lag; mapped   pythonfmu3, FMI 3.0 CS
rate_car     car steered by a rate, foreign names, no units; mapped   pythonfmu3, FMI 3.0 CS
===========  =======================================================  =====================

:func:`prepare_plants` builds them into a work directory (the CasADi ones with
:func:`plant_models.export.build_fmu`, the Python ones with
:func:`build_foreign_fmu` from the sources in ``fmu/foreign/``; no binary is
committed).  :func:`run_plants_report` runs the paper's controllers on each,
with every planner of :attr:`PlantsReportConfig.planners` (the paper's GA and
the rollout planner by default) for the same seeds; each run tells the stack
its plant (:func:`~gaavoid_cosim.experiments.identify.stack_for_plant`: the
kinematic class and the rollout's model, declared, read from the FMU or
identified).  :func:`prediction_error` measures how well the rollout planner
predicts each plant over one second.  It writes ``report.md``, ``report.html``
(figures embedded), ``runs.csv`` and ``figures/*.png``.  Plants of one's own
(:class:`UserPlant`: an FMU and its mapping; ``--plant FILE.fmu --map
FILE.toml`` on the command line) run beside the catalogue's.
"""

from __future__ import annotations

import base64
import csv
import html
import math
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.metrics import STANDSTILL_SPEED, longest_standstill
from gaavoid_cosim.experiments.outfolder import written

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

#: Sources of the Python-built plants (in the repository, not an import package).
FOREIGN_DIR = Path(__file__).resolve().parents[2] / "fmu" / "foreign"

#: Default report directory.
DEFAULT_OUT = Path("analysis/reports/plants")


@dataclass(frozen=True)
class _Foreign:
    script: str
    tool: str  # "pythonfmu" (FMI 2.0 CS) or "pythonfmu3" (FMI 3.0 CS)
    mapping: str | None
    description: str


#: The Python-built plants: name -> source, exporter, mapping file.
FOREIGN: dict[str, _Foreign] = {
    "cs2_robot": _Foreign(
        "cs2_robot.py",
        "pythonfmu",
        None,
        "reference equations in Python, RK4 inside the FMU (pythonfmu, FMI 2.0 CS)",
    ),
    "cs3_rover": _Foreign(
        "cs3_rover.py",
        "pythonfmu3",
        "cs3_rover.map.toml",
        "compass degrees, km/h, one total torque, motor lag; through its mapping "
        "(pythonfmu3, FMI 3.0 CS)",
    ),
    "rate_car": _Foreign(
        "rate_car.py",
        "pythonfmu3",
        "rate_car.map.toml",
        "car-like (front steering, body yaws), steered by a steering rate, no units, no "
        "start pose, no course output; through its version 2 mapping (pythonfmu3, FMI 3.0 CS)",
    ),
    "heavy_awd": _Foreign(
        "heavy_awd.py",
        "pythonfmu3",
        "heavy_awd.map.toml",
        "300 kg, four-wheel steering, 5 N.m motors, steering servo with a 0.2 s lag; "
        "through its mapping (pythonfmu3, FMI 3.0 CS)",
    ),
}

_CASADI = {
    "reference": "paper's robot: four-wheel steering, body does not yaw (CasADi, FMI 3.0 ME)",
    "bicycle": "kinematic bicycle, front steering, body yaws, centre between the axles "
    "(CasADi, FMI 3.0 ME)",
    "tyre": "four steered wheels on slipping tyres, rigid-body dynamics (CasADi, FMI 3.0 ME)",
}

#: Every plant of the comparison, in table order.
PLANT_NAMES: tuple[str, ...] = (*_CASADI, *FOREIGN)


class ForeignBuildError(RuntimeError):
    """A Python plant could not be exported; the message names the script and the tool."""


# ------------------------------------------------------------------ building

_DRIVER = r"""
import json, sys
jobs = json.loads(sys.argv[1])
for job in jobs:
    if job["tool"] == "pythonfmu":
        from pythonfmu import FmuBuilder
        opts = {"canGetAndSetFMUstate": True} if job["state"] else {}
    else:
        from pythonfmu3 import FmuBuilder
        opts = {"canGetAndSetFMUState": True} if job["state"] else {}
    import os, pathlib, shutil, tempfile
    with tempfile.TemporaryDirectory() as tmp:
        built = pathlib.Path(FmuBuilder.build_FMU(job["script"], dest=tmp, **opts))
        shutil.move(str(built), job["dest"] + ".partial")
        os.replace(job["dest"] + ".partial", job["dest"])
    print(job["dest"], flush=True)
"""


def build_python_fmus(jobs: Sequence[dict[str, Any]], timeout: float = 300.0) -> list[Path]:
    """Export Python plant classes to FMUs, all in one child process.

    The exporters import the script to describe it; doing that in a child
    keeps the caller's modules and ``sys.path`` clean.

    Parameters
    ----------
    jobs : sequence of dict
        Each with ``script`` (path of a ``.py`` file holding one slave class),
        ``dest`` (the ``.fmu`` path to write), ``tool`` (``"pythonfmu"`` for
        FMI 2.0 CS, ``"pythonfmu3"`` for FMI 3.0 CS) and ``state`` (bool:
        declare FMU state get/set).  Two scripts must not share a file name:
        the name is the module name inside the interpreter that runs the FMU.
    timeout : float
        Seconds for the whole batch.

    Returns
    -------
    list of pathlib.Path
        The FMUs written.

    Raises
    ------
    ForeignBuildError
        A tool is missing or a script could not be exported.
    """
    import json

    payload = []
    stems: dict[str, str] = {}
    for job in jobs:
        script = Path(job["script"]).resolve()
        if job["tool"] not in ("pythonfmu", "pythonfmu3"):
            raise ForeignBuildError(f"{script}: unknown exporter {job['tool']!r}")
        if script.stem in stems and stems[script.stem] != str(script):
            raise ForeignBuildError(f"{script}: module name {script.stem!r} is used twice")
        stems[script.stem] = str(script)
        dest = Path(job["dest"]).resolve()
        dest.parent.mkdir(parents=True, exist_ok=True)
        payload.append(
            {"script": str(script), "dest": str(dest), "tool": job["tool"], "state": job["state"]}
        )
    if not payload:
        return []
    with tempfile.TemporaryDirectory(prefix="gaavoid-pyfmu-") as cwd:
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _DRIVER, json.dumps(payload)],
                capture_output=True,
                text=True,
                timeout=timeout,
                cwd=cwd,
                check=False,
            )
        except subprocess.TimeoutExpired:
            raise ForeignBuildError(
                f"exporting {len(payload)} Python FMUs took > {timeout} s"
            ) from None
    if proc.returncode != 0:
        done = set(proc.stdout.split())
        failed = next((j["script"] for j in payload if j["dest"] not in done), "?")
        last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
        raise ForeignBuildError(f"{failed}: export failed: {last}")
    return [Path(j["dest"]) for j in payload]


def build_foreign_fmu(name: str, out_dir: str | Path) -> Path:
    """Build one of the :data:`FOREIGN` plants into ``out_dir/<name>.fmu``.

    Its mapping file, if it has one, is copied beside it as the sidecar
    ``<name>.map.toml``, which the plant adapter picks up.

    Parameters
    ----------
    name : str
        A key of :data:`FOREIGN`.
    out_dir : path
        Destination directory.

    Returns
    -------
    pathlib.Path
    """
    return _build_foreign([name], Path(out_dir))[name]


def _up_to_date(target: Path, source: Path) -> bool:
    return target.is_file() and target.stat().st_mtime > source.stat().st_mtime


def _build_foreign(names: Sequence[str], out: Path, reuse: bool = False) -> dict[str, Path]:
    unknown = sorted(set(names) - set(FOREIGN))
    if unknown:
        raise ValueError(f"unknown foreign plants {unknown}; known: {sorted(FOREIGN)}")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        {
            "script": FOREIGN_DIR / FOREIGN[n].script,
            "dest": out / f"{n}.fmu",
            "tool": FOREIGN[n].tool,
            "state": True,
        }
        for n in names
        if not (reuse and _up_to_date(out / f"{n}.fmu", FOREIGN_DIR / FOREIGN[n].script))
    ]
    build_python_fmus(jobs)
    paths = {}
    for n in names:
        paths[n] = out / f"{n}.fmu"
        side = out / f"{n}.map.toml"
        mapping = FOREIGN[n].mapping
        if mapping:
            shutil.copyfile(FOREIGN_DIR / mapping, side)
        else:
            side.unlink(missing_ok=True)
    return paths


@dataclass(frozen=True)
class PlantEntry:
    """A plant ready to run.

    Attributes
    ----------
    name : str
        Catalogue name.
    path : pathlib.Path
        Its FMU.
    mapping : pathlib.Path or None
        Its mapping file (the sidecar beside the FMU), if any.
    description : str
        One line.
    """

    name: str
    path: Path
    mapping: Path | None
    description: str


def prepare_plants(
    work_dir: str | Path, names: Sequence[str] = PLANT_NAMES, *, reuse: bool = True
) -> list[PlantEntry]:
    """Build the named plants into ``work_dir``.

    Parameters
    ----------
    work_dir : path
        Where the FMUs go (created).
    names : sequence of str
        Names from :data:`PLANT_NAMES`.
    reuse : bool
        Keep an FMU already in ``work_dir`` that is newer than its sources
        (``plant_models`` for the CasADi plants, the script for the Python ones).

    Returns
    -------
    list of PlantEntry
        In the order of ``names``.
    """
    from plant_models.export import build_fmu

    unknown = [n for n in names if n not in PLANT_NAMES]
    if unknown:
        raise ValueError(f"unknown plants {unknown}; known: {list(PLANT_NAMES)}")
    out = Path(work_dir)
    foreign = _build_foreign([n for n in names if n in FOREIGN], out, reuse=reuse)
    entries = []
    for n in names:
        if n in FOREIGN:
            side = out / f"{n}.map.toml"
            entries.append(
                PlantEntry(n, foreign[n], side if side.is_file() else None, FOREIGN[n].description)
            )
        else:
            path = build_fmu(n, out_dir=out, force=not reuse)
            entries.append(PlantEntry(n, path, None, _CASADI[n]))
    return entries


@dataclass(frozen=True)
class UserPlant:
    """A plant of one's own, compared beside the packaged ones (``report plants --plant``).

    Parameters
    ----------
    path : pathlib.Path
        Its FMU file.
    mapping : pathlib.Path, optional
        Its mapping file (``fmu/README.md``); None: the sidecar
        ``<stem>.map.toml`` beside the FMU when there is one, else no mapping.

    Raises
    ------
    ValueError
        The FMU or the mapping file does not exist, or the mapping is not valid
        (the message names the file and what is wrong).
    """

    path: Path
    mapping: Path | None = None

    def __post_init__(self) -> None:
        from gaavoid_cosim.fmi.mapping import load_mapping, sidecar_path

        path = Path(self.path)
        if not path.is_file():
            raise ValueError(f"plant FMU {path} does not exist")
        mapping = Path(self.mapping) if self.mapping is not None else sidecar_path(path)
        if self.mapping is not None and not mapping.is_file():
            raise ValueError(f"mapping file {mapping} (for {path.name}) does not exist")
        if mapping.is_file():
            load_mapping(mapping)  # a MappingError (a ValueError) names the key
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "mapping", mapping if mapping.is_file() else None)

    def entry(self, name: str) -> PlantEntry:
        """This plant as a :class:`PlantEntry` named ``name``."""
        how = f"mapping {self.mapping}" if self.mapping is not None else "no mapping"
        return PlantEntry(name, self.path, self.mapping, f"your plant: {self.path}, {how}")


def user_entries(plants: Sequence[UserPlant], taken: Sequence[str] = ()) -> list[PlantEntry]:
    """Entries for the user's plants, named by their FMU's stem (``-2``, ``-3`` ... when taken)."""
    used, out = set(taken), []
    for plant in plants:
        name, k = plant.path.stem, 1
        while name in used:
            k += 1
            name = f"{plant.path.stem}-{k}"
        used.add(name)
        out.append(plant.entry(name))
    return out


# ------------------------------------------------------------------ running


@dataclass(frozen=True)
class PlantsReportConfig:
    """What ``report plants`` runs.

    Parameters
    ----------
    seeds : tuple of int
        The seeds run on every plant.
    plants : tuple of str
        Plant names (:data:`PLANT_NAMES`).
    scenario : str
        Scenario name or TOML path.
    pid : {"fixed", "adaptive"}
        Speed controller mode.
    duration : float, optional
        Simulated time limit per run, s; default the scenario's timeout.
    workers : int
        Worker processes (1 runs in this process).
    out_dir : pathlib.Path
        Report directory.
    work_dir : pathlib.Path, optional
        Where the FMUs are built; default ``out_dir / "fmus"``.
    planners : tuple of str
        Planners run on every plant and seed (any planner name; default the
        paper's GA and the rollout planner, side by side).
    prediction : bool
        Also measure how well the rollout planner's model predicts each plant
        over one second (:func:`prediction_error`).
    user_plants : tuple of UserPlant
        Plants of one's own, run beside the packaged ones (after them, named by
        their FMU's file stem, :func:`user_entries`).
    """

    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    plants: tuple[str, ...] = PLANT_NAMES
    scenario: str = "paper"
    pid: str = "adaptive"
    duration: float | None = None
    workers: int = 1
    out_dir: Path = DEFAULT_OUT
    work_dir: Path | None = None
    planners: tuple[str, ...] = ("paper", "rollout")
    prediction: bool = True
    user_plants: tuple[UserPlant, ...] = ()

    def __post_init__(self) -> None:
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ValueError(f"PlantsReportConfig.seeds must be integers >= 0, got {self.seeds!r}")
        object.__setattr__(self, "seeds", seeds)
        user = tuple(self.user_plants)
        if any(not isinstance(u, UserPlant) for u in user):
            raise ValueError(
                f"PlantsReportConfig.user_plants must be UserPlant objects, got {user!r}"
            )
        object.__setattr__(self, "user_plants", user)
        plants = tuple(self.plants)
        bad = [p for p in plants if p not in PLANT_NAMES]
        if not (plants or user) or bad:
            raise ValueError(
                f"PlantsReportConfig.plants must be among {list(PLANT_NAMES)}, got {self.plants!r}"
            )
        object.__setattr__(self, "plants", plants)
        if self.pid not in ("fixed", "adaptive"):
            raise ValueError(f"PlantsReportConfig.pid must be fixed or adaptive, got {self.pid!r}")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"PlantsReportConfig.duration must be > 0 s, got {self.duration!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"PlantsReportConfig.workers must be >= 1, got {self.workers!r}")
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.work_dir is not None:
            object.__setattr__(self, "work_dir", Path(self.work_dir))
        from gaavoid_cosim.controllers.registry import planner_names

        planners = tuple(self.planners)
        known = planner_names()
        if (
            not planners
            or any(p not in known for p in planners)
            or len(set(planners)) < len(planners)
        ):
            raise ValueError(
                f"PlantsReportConfig.planners must be distinct names among {list(known)}, "
                f"got {self.planners!r}"
            )
        object.__setattr__(self, "planners", planners)


_RUN_KEYS = (
    "success",
    "travel_time",
    "collisions",
    "min_clearance",
    "control_error_paper",
    "mean_abs_error",
    "rmse",
    "path_length",
)


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One (plant, seed) run; returns the row and the log's arrays for the figures."""
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.runner import run

    config = RunConfig(
        scenario=job["scenario"],
        seed=job["seed"],
        pid=job["pid"],
        planner=job.get("planner", "paper"),
        plant=job["path"],
        plant_map=job["mapping"],
        duration=job["duration"],
    )
    t0 = time.perf_counter()
    row = {"plant": job["plant"], "planner": config.planner, "seed": job["seed"]}
    try:
        result = run(config)
    except Exception as exc:  # noqa: BLE001 - a plant that does not open: its row says why
        row |= dict.fromkeys(_RUN_KEYS) | {"success": False, "collisions": math.nan}
        row |= {"standstill": math.nan, "kinematics": "", "model_source": "", "frames": 0}
        row |= {"wall_time": time.perf_counter() - t0, "error": " ".join(str(exc).split())}
        return {"row": row, "trace": {}}
    wall = time.perf_counter() - t0
    metrics = result.metrics().to_dict() if len(result.log) else {}
    row |= {k: metrics.get(k) for k in _RUN_KEYS}
    log = result.log
    row["standstill"] = (
        longest_standstill(log["t"], log["v"], result.goal_time) if len(log) else math.nan
    )
    told = result.plant_model or {}
    row["kinematics"] = told.get("kinematics", "")
    row["model_source"] = told.get("vehicle_source", "")
    row["frames"] = len(result.log)
    row["wall_time"] = wall
    row["error"] = result.error or ""
    keep = ("t", "x", "y", "psi", "v", "v_ref")
    trace = {k: [float(v) for v in result.log[k]] for k in keep} if len(result.log) else {}
    return {"row": row, "trace": trace}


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


def _mean(values: list[float]) -> float:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return sum(values) / len(values) if values else math.nan


def _summarise(
    rows: list[dict[str, Any]], plants: Sequence[str], planners: Sequence[str] = ("paper",)
) -> list[dict[str, Any]]:
    out = []
    for p in plants:
        for planner in planners:
            mine = [r for r in rows if r["plant"] == p and r.get("planner", "paper") == planner]
            if mine:
                out.append(_summary_row(p, planner, mine))
    return out


def _summary_row(p: str, planner: str, mine: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in mine if r["success"]]
    return {
        "plant": p,
        "planner": planner,
        "runs": len(mine),
        "success": len(ok),
        "travel_time": _mean([r["travel_time"] for r in ok]),
        "collisions": _mean([float(r["collisions"]) for r in mine]),
        "min_clearance": min(
            (r["min_clearance"] for r in mine if r["min_clearance"] is not None),
            default=math.nan,
        ),
        "control_error_paper": _mean([r["control_error_paper"] for r in mine]),
        "mean_abs_error": _mean([r["mean_abs_error"] for r in mine]),
        "standstill": max(
            (r["standstill"] for r in mine if math.isfinite(r.get("standstill", math.nan))),
            default=math.nan,
        ),
        "faults": sum(1 for r in mine if r["error"]),
    }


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
    jobs = [
        {
            "plant": e.name,
            "path": str(e.path),
            "mapping": str(e.mapping) if e.mapping else None,
            "planner": planner,
            "seed": s,
            "scenario": config.scenario,
            "pid": config.pid,
            "duration": config.duration,
        }
        for e in entries
        for planner in config.planners
        for s in config.seeds
    ]
    with Executor(config.workers) as executor:
        results = executor.map(
            _run_one, [(job,) for job in jobs], progress="plants" if progress else None
        )
    rows = [r["row"] for r in results]
    summary = _summarise(rows, [e.name for e in entries], config.planners)
    first, shown = config.seeds[0], config.planners[-1]
    traces = {
        r["row"]["plant"]: r["trace"]
        for r in results
        if r["row"]["seed"] == first and r["row"]["planner"] == shown
    }
    figures = _figures(traces, config, out / "figures")
    prediction = []
    if config.prediction:
        with Executor(config.workers) as executor:
            prediction = executor.map(
                _prediction_both,
                [(e.path, e.mapping) for e in entries],
                progress="prediction" if progress else None,
            )
        for e, row in zip(entries, prediction, strict=True):
            row["plant"] = e.name
    csv_path = _write_csv(rows, out / "runs.csv")
    md = _write_markdown(summary, rows, entries, config, figures, out / "report.md", prediction)
    page = _write_html(summary, rows, entries, config, figures, out / "report.html", prediction)
    return PlantsReport(rows, summary, md, page, csv_path, figures, entries, prediction)


#: Constant planner outputs held for a second after the warm-up, m/s (:func:`prediction_error`).
PREDICTION_COMMANDS: tuple[tuple[float, float], ...] = (
    (0.0, 3.0),
    (3.0, 0.0),
    (0.0, -2.0),
    (0.0, 0.0),
    (-1.0, 1.0),
    (2.5, 2.5),
)


class _Scripted:
    """A planner that weaves for ``k0`` frames, then holds ``command``; keeps the inputs at k0."""

    def __init__(self, command: tuple[float, float], k0: int) -> None:
        self.command, self.k0 = command, k0
        self.k, self.saved = 0, None
        self.last_decision: Any = None

    def reset(self, seed: int) -> None:
        self.k = 0

    def step(self, t: float, inputs: Any) -> Any:
        import numpy as np

        from gaavoid_cosim.core.planning import PlannerDecision

        v = (0.3 * math.sin(self.k / 7.0), 3.0) if self.k < self.k0 else self.command
        if self.k == self.k0:
            self.saved = inputs
        self.k += 1
        out = np.asarray(v, dtype=float)
        self.last_decision = PlannerDecision(out, 0.0, True, False, "ga", 0)
        return out


def prediction_error(
    path: str | Path,
    mapping: str | Path | None = None,
    *,
    commands: Sequence[tuple[float, float]] = PREDICTION_COMMANDS,
    warmup: int = 40,
    frames: int = 30,
    told: bool = True,
) -> dict[str, Any]:
    """How well the rollout planner's model predicts a plant over ``frames`` frames (1 s).

    The stack a run would give the plant (its kinematic class and model,
    :func:`~gaavoid_cosim.experiments.identify.stack_for_plant`) drives it
    on the paper scenario's start with a weaving command for ``warmup``
    frames, then holds each of ``commands``; the rollout predicts the same
    second from the controllers' state at the switch.  The worst deviation of
    position, speed and course over the second, over all commands, is kept.

    ``told=False`` keeps the stack untold (the reference plant's kinematic
    class, model and steering law): how the rollout predicted every plant before
    it knew them.

    Returns
    -------
    dict
        ``position`` (m), ``speed`` (m/s), ``course`` (rad): the worst errors;
        ``kinematics``: the class the stack used (one line); ``model_source``:
        where the rollout's speed and steering model came from
        (:attr:`~gaavoid_cosim.experiments.identify.PlantModel.vehicle_source`).
    """
    import numpy as np

    from gaavoid_cosim.controllers import rollout as R
    from gaavoid_cosim.controllers.stack import PaperController, StackConfig
    from gaavoid_cosim.core import interrupt
    from gaavoid_cosim.core.signals import ObstacleSet
    from gaavoid_cosim.experiments.cosim import simulate
    from gaavoid_cosim.experiments.identify import plant_model, stack_for_plant
    from gaavoid_cosim.experiments.runner import open_plant, resolve_scenario

    scenario = resolve_scenario("paper")
    h = scenario.run.frame_period
    plant = open_plant(path, mapping=mapping)
    # The identification steps the plant (fmpy's C callbacks): a signal then is
    # recorded and acted on once it returns, as between two frames of a run.
    with interrupt.deferred():
        model = plant_model(plant, h)
    interrupt.check("while identifying the plant for the prediction check")
    cfg = StackConfig.paper(planner_mode="rollout")
    if told:
        cfg = stack_for_plant(cfg, plant, h, model=model)
    half = 0.5 * np.asarray(scenario.robot.footprint, dtype=float)
    worst = np.zeros(3)
    for command in commands:
        ctrl = PaperController(cfg)
        script = _Scripted(command, warmup)
        ctrl.planner = script
        result = simulate(
            plant, ctrl, scenario, 0, duration=(warmup + frames + 1) * h, stop_at_goal=False
        )
        interrupt.check("during the prediction check")
        inp = script.saved
        assert inp is not None and inp.loop is not None
        problem = R.RolloutProblem.build(
            cfg.loop,
            cfg.rollout,
            inp.loop,
            inp.position,
            inp.goal,
            np.zeros(2),
            ObstacleSet.empty(),
            inp.bounds,
            half,
        )
        pred = R.rollout(problem, np.array([command], float), trajectory=True).trajectory[0]
        log = result.log
        sl = slice(warmup + 1, warmup + 1 + frames)
        real = np.column_stack([log["x"][sl], log["y"][sl], log["v"][sl], log["course"][sl]])
        n = min(len(pred), len(real))
        err = [
            float(np.hypot(*(pred[:n, :2] - real[:n, :2]).T).max()),
            float(np.abs(pred[:n, 2] - real[:n, 2]).max()),
            float(np.abs(np.angle(np.exp(1j * (pred[:n, 3] - real[:n, 3])))).max()),
        ]
        worst = np.maximum(worst, err)
    return {
        "position": float(worst[0]),
        "speed": float(worst[1]),
        "course": float(worst[2]),
        "kinematics": cfg.kinematics.describe(),
        "model_source": model.vehicle_source if told else "default",
    }


#: The issue's targets on the paper scenario: arrival rate, contact onsets per run
#: relative to the reference plant's, longest standstill before the goal (s).
TARGET_SUCCESS, TARGET_CONTACT_RATIO, TARGET_STANDSTILL = 0.95, 2.0, 2.0


def target_rows(summary: list[dict[str, Any]], planner: str = "rollout") -> list[dict[str, Any]]:
    """Each plant against the targets, with ``planner``'s runs.

    Targets: the goal reached in at least :data:`TARGET_SUCCESS` of the runs;
    contact onsets per run at most :data:`TARGET_CONTACT_RATIO` times the
    reference plant's (with the same planner; none allowed when the reference
    has none); no standstill longer than :data:`TARGET_STANDSTILL` s before the
    goal.  Empty when ``planner`` did not run.

    Returns
    -------
    list of dict
        ``plant``, ``arrival`` (fraction), ``collisions`` (per run),
        ``reference_collisions``, ``standstill`` (s) and ``met`` (bool), per plant.
    """
    mine = [s for s in summary if s.get("planner", "paper") == planner]
    ref = next((s for s in mine if s["plant"] == "reference"), None)
    out = []
    for s in mine:
        arrival = s["success"] / s["runs"] if s["runs"] else 0.0
        ref_c = ref["collisions"] if ref is not None else math.nan
        contacts_ok = not math.isfinite(ref_c) or s["collisions"] <= TARGET_CONTACT_RATIO * ref_c
        still_ok = not (s["standstill"] > TARGET_STANDSTILL)
        met = arrival >= TARGET_SUCCESS and contacts_ok and still_ok and s["faults"] == 0
        out.append(
            {
                "plant": s["plant"],
                "arrival": arrival,
                "collisions": s["collisions"],
                "reference_collisions": ref_c,
                "standstill": s["standstill"],
                "met": met,
            }
        )
    return out


def target_table(rows: list[dict[str, Any]]) -> list[list[str]]:
    """:func:`target_rows` as text cells, a header row first."""
    head = [
        "plant",
        "arrival",
        "contact onsets / run",
        "reference's",
        "longest standstill (s)",
        "targets",
    ]
    body = [
        [
            r["plant"],
            f"{100 * r['arrival']:.0f} %",
            _fmt(r["collisions"]),
            _fmt(r["reference_collisions"]),
            _fmt(r["standstill"]),
            "met" if r["met"] else "missed",
        ]
        for r in rows
    ]
    return [head, *body]


def _targets_intro(planner: str) -> str:
    return (
        f"Targets, {planner} planner: the goal in at least {100 * TARGET_SUCCESS:.0f} % of "
        f"the runs, contact onsets per run at most {TARGET_CONTACT_RATIO:g} times the "
        f"reference plant's, no standstill longer than {TARGET_STANDSTILL:g} s before the goal."
    )


def _prediction_both(path: str | Path, mapping: str | Path | None) -> dict[str, Any]:
    """:func:`prediction_error` told the plant, and untold (``before_*`` keys).

    A plant that does not open or faults gets NaN errors and the reason as its class.
    """
    try:
        row = prediction_error(path, mapping)
        before = prediction_error(path, mapping, told=False)
    except Exception as exc:  # noqa: BLE001 - the other plants go on
        nan = dict.fromkeys(("position", "speed", "course"), math.nan)
        why = " ".join(str(exc).split())
        return {**nan, **{f"before_{k}": v for k, v in nan.items()}} | {
            "kinematics": f"not measured: {why}",
            "model_source": "",
        }
    row |= {f"before_{k}": before[k] for k in ("position", "speed", "course")}
    return row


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


# ------------------------------------------------------------------ writing


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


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


def _markdown_table(table: list[list[str]]) -> str:
    head, *body = table
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
    return "\n".join(lines)


def _html_table(table: list[list[str]]) -> str:
    head, *body = table
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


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


def _write_markdown(summary, rows, entries, config, figures, path: Path, prediction=()) -> Path:
    goal = target_rows(summary, "rollout")
    targets = (
        [
            "## Targets",
            "",
            _targets_intro("rollout"),
            "",
            _markdown_table(target_table(goal)),
            "",
        ]
        if goal
        else []
    )
    predicted = (
        [
            "## Prediction",
            "",
            _prediction_intro(),
            "",
            _markdown_table(prediction_table(list(prediction))),
            "",
        ]
        if prediction
        else []
    )
    parts = [
        "# Plant comparison",
        "",
        _intro(config),
        "",
        _markdown_table(summary_table(summary)),
        "",
        *targets,
        *predicted,
        "## Plants",
        "",
        *[f"- **{e.name}**: {e.description}. {_told(rows, e.name)}" for e in entries],
        "",
        "## Runs",
        "",
        _markdown_table(_runs_table(rows)),
        "",
        "## Figures",
        "",
        *[f"![{f.stem}](figures/{f.name})" for f in figures],
        "",
        f"Made by `{_command(config)}`.",
        "",
    ]
    with written(path) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")
    return path


def _write_html(summary, rows, entries, config, figures, path: Path, prediction=()) -> Path:
    goal = target_rows(summary, "rollout")
    targets = (
        f"<h2>Targets</h2><p>{html.escape(_targets_intro('rollout'))}</p>"
        + _html_table(target_table(goal))
        if goal
        else ""
    )
    imgs = "".join(
        f'<figure><img alt="{f.stem}" src="data:image/png;base64,'
        f'{base64.b64encode(f.read_bytes()).decode()}"/></figure>'
        for f in figures
    )
    plants = "".join(
        f"<li><b>{html.escape(e.name)}</b>: {html.escape(e.description)}. "
        f"{html.escape(_told(rows, e.name))}</li>"
        for e in entries
    )
    predicted = (
        f"<h2>Prediction</h2><p>{html.escape(_prediction_intro())}</p>"
        + _html_table(prediction_table(list(prediction)))
        if prediction
        else ""
    )
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Plant comparison</title>
<style>
body {{ font-family: sans-serif; max-width: 70em; margin: 2em auto; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
th, td {{ border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }}
th:first-child, td:first-child {{ text-align: left; }}
img {{ max-width: 100%; }}
</style></head><body>
<h1>Plant comparison</h1>
<p>{html.escape(_intro(config))}</p>
{_html_table(summary_table(summary))}
{targets}
{predicted}
<h2>Plants</h2><ul>{plants}</ul>
<h2>Figures</h2>{imgs}
<h2>Runs</h2>
{_html_table(_runs_table(rows))}
<p>Made by <code>{html.escape(_command(config))}</code>.</p>
</body></html>
"""
    with written(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return path


def _write_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    keys = ["plant", "planner", "seed", *_RUN_KEYS, "standstill", "kinematics", "model_source"]
    keys += ["frames", "wall_time", "error"]
    with written(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: r.get(k) for k in keys})
    return path


def _figures(traces: dict[str, dict], config: PlantsReportConfig, where: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from gaavoid_cosim.experiments.runner import resolve_scenario
    from gaavoid_cosim.world.geometry import footprint_corners

    where.mkdir(parents=True, exist_ok=True)
    scenario = resolve_scenario(config.scenario)
    half = np.asarray(scenario.robot.footprint, dtype=float) / 2
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    seed = config.seeds[0]

    fig, axes = plt.subplots(1, len(traces), figsize=(2.6 * len(traces), 5.2), squeeze=False)
    for ax, (k, (name, tr)) in zip(axes[0], enumerate(traces.items()), strict=True):
        w, length = scenario.plane.width, scenario.plane.length
        ax.plot([0, w, w, 0, 0], [0, 0, length, length, 0], color="k", lw=1.5)
        gx, gy = scenario.goal.center
        sx, sy = scenario.goal.size
        ax.add_patch(plt.Rectangle((gx - sx / 2, gy - sy / 2), sx, sy, color="g", alpha=0.3))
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
    fig.suptitle(
        f"{scenario.name}, seed {seed}, {config.planners[-1]} planner: path and footprint "
        "every second",
        fontsize=10,
    )
    fig.tight_layout()
    traj = where / "trajectories.png"
    with written(traj) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k, (name, tr) in enumerate(traces.items()):
        if tr:
            ax.plot(tr["t"], tr["v"], color=colours[k % len(colours)], label=name, lw=1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v (m/s)")
    ax.set_title(f"speed, seed {seed}, {config.planners[-1]} planner", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    speed = where / "speed.png"
    with written(speed) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return [traj, speed]
