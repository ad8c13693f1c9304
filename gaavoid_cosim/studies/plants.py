"""The plant comparison: the same seeds on every plant, measured.

:func:`run_plants_study` runs the paper's controllers on each plant of a
:class:`PlantsReportConfig`, with every planner of
:attr:`PlantsReportConfig.planners` (the paper's GA and the rollout planner by
default) for the same seeds; each run tells the stack its plant
(:func:`~gaavoid_cosim.experiments.identify.stack_for_plant`: the kinematic
class and the rollout's model, declared, read from the FMU or identified).
:func:`prediction_error` measures how well the rollout planner predicts each
plant over one second; :func:`target_rows` holds each plant against the
targets.  The result, :class:`PlantsStudy`, is data: the rows, the summary,
the traces of the figures and the prediction errors.  Nothing here writes a
file (the plants are built by :mod:`gaavoid_cosim.studies.plant_catalogue`);
:mod:`gaavoid_cosim.reports.plants` renders the study.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gaavoid_cosim.experiments.executor import Executor
from gaavoid_cosim.experiments.metrics import longest_standstill
from gaavoid_cosim.studies.plant_catalogue import PLANT_NAMES, PlantEntry, UserPlant

__all__ = [
    "CONTACT_TEST_LEVEL",
    "DEFAULT_OUT",
    "PREDICTION_COMMANDS",
    "RUN_KEYS",
    "TARGET_CONTACT_RATIO",
    "TARGET_STANDSTILL",
    "TARGET_SUCCESS",
    "PlantsReportConfig",
    "contact_ratio_p",
    "PlantsStudy",
    "prediction_error",
    "run_plants_study",
    "summarise",
    "target_rows",
]

#: Default report directory (the config names it; the study itself writes nothing).
DEFAULT_OUT = Path("analysis/reports/plants")


@dataclass(frozen=True)
class PlantsReportConfig:
    """What ``report plants`` runs (the study's settings and where its report goes).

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


#: The metrics of a run kept in its row
#: (:meth:`~gaavoid_cosim.experiments.result.RunResult.metrics`).
RUN_KEYS = (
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
        row |= dict.fromkeys(RUN_KEYS) | {"success": False, "collisions": math.nan}
        row |= {"standstill": math.nan, "kinematics": "", "model_source": "", "frames": 0}
        row |= {"wall_time": time.perf_counter() - t0, "error": " ".join(str(exc).split())}
        return {"row": row, "trace": {}}
    wall = time.perf_counter() - t0
    metrics = result.metrics().to_dict() if len(result.log) else {}
    row |= {k: metrics.get(k) for k in RUN_KEYS}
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


def _mean(values: list[float]) -> float:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return sum(values) / len(values) if values else math.nan


def summarise(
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
        "onsets": sum(int(r["collisions"]) for r in mine if math.isfinite(r["collisions"])),
        "counted": sum(1 for r in mine if math.isfinite(r["collisions"])),
    }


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


#: The targets on the paper scenario: arrival rate, contact onsets per run
#: relative to the reference plant's, longest standstill before the goal (s).
TARGET_SUCCESS, TARGET_CONTACT_RATIO, TARGET_STANDSTILL = 0.95, 2.0, 2.0

#: One-sided level of the contact test (:func:`contact_ratio_p`): below it, a plant's
#: contact onsets are shown to exceed :data:`TARGET_CONTACT_RATIO` times the reference's.
CONTACT_TEST_LEVEL = 0.05


def contact_ratio_p(
    onsets: int, runs: int, ref_onsets: int, ref_runs: int, ratio: float = TARGET_CONTACT_RATIO
) -> float:
    """One-sided p-value of "the plant's onset rate is at most ``ratio`` times the reference's".

    The exact conditional test of two Poisson rates: given the ``k = onsets +
    ref_onsets`` onsets of both plants, under the hypothesis that the plant's
    rate per run is ``ratio`` times the reference's, the plant's share of them
    is binomial with ``p = ratio runs / (ratio runs + ref_runs)``; the p-value
    is the chance of the plant having ``onsets`` or more.  It is 1 with no
    onsets at all.  With the reference at 0 onsets over as many runs as the
    plant, ``p = (2/3)^onsets``: 20 runs against 20 need 8 onsets (0.40 per
    run) to be shown above twice the reference's.  Like
    :func:`~gaavoid_cosim.experiments.intervals.poisson_rate`, it treats onsets
    as a Poisson count, which onsets clustered in a few runs are not quite.

    Parameters
    ----------
    onsets, runs : int
        The plant's contact onsets and runs.
    ref_onsets, ref_runs : int
        The reference plant's.
    ratio : float
        The allowed ratio of the rates, ``> 0``.

    Returns
    -------
    float
        In [0, 1]; NaN when either plant has no runs.
    """
    for name, value in (
        ("onsets", onsets),
        ("runs", runs),
        ("ref_onsets", ref_onsets),
        ("ref_runs", ref_runs),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"contact_ratio_p: {name} must be an integer >= 0, got {value!r}")
    if not (math.isfinite(ratio) and ratio > 0.0):
        raise ValueError(f"contact_ratio_p: ratio must be finite and > 0, got {ratio!r}")
    if runs == 0 or ref_runs == 0:
        return math.nan
    k = onsets + ref_onsets
    share = ratio * runs / (ratio * runs + ref_runs)
    tail = sum(math.comb(k, i) * share**i * (1.0 - share) ** (k - i) for i in range(onsets, k + 1))
    return min(1.0, tail)


def target_rows(summary: list[dict[str, Any]], planner: str = "rollout") -> list[dict[str, Any]]:
    """Each plant against the targets, with ``planner``'s runs.

    Targets: the goal reached in at least :data:`TARGET_SUCCESS` of the runs;
    contact onsets per run at most :data:`TARGET_CONTACT_RATIO` times the
    reference plant's (with the same planner); no standstill longer than
    :data:`TARGET_STANDSTILL` s before the goal.  Empty when ``planner`` did
    not run.

    The contact target is judged three ways (``contacts``): ``"met"`` when the
    plant's onsets per run are at most twice the reference's (both 0
    included); ``"missed"`` when the exact one-sided test
    (:func:`contact_ratio_p`) shows them above twice the reference's at
    :data:`CONTACT_TEST_LEVEL`; otherwise ``"undecided"``: more than twice the
    reference's in these runs, but too few onsets to tell from twice (more
    seeds decide).  When the reference has no onsets, any onset is above
    twice its rate, so a plant with onsets is at best undecided.

    Returns
    -------
    list of dict
        ``plant``, ``arrival`` (fraction), ``collisions`` (per run),
        ``collisions_interval`` (exact Poisson 95 % interval, per run),
        ``reference_collisions``, ``contacts`` (``"met"``, ``"undecided"``,
        ``"missed"``), ``contact_p`` (the test's p-value), ``standstill`` (s),
        ``verdict`` (``"met"``, ``"undecided"``, ``"missed"``: every target
        met; one undecided and none missed; one missed) and ``met`` (bool:
        ``verdict == "met"``), per plant.
    """
    from gaavoid_cosim.experiments.intervals import poisson_rate

    mine = [s for s in summary if s.get("planner", "paper") == planner]
    ref = next((s for s in mine if s["plant"] == "reference"), None)
    out = []
    for s in mine:
        arrival = s["success"] / s["runs"] if s["runs"] else 0.0
        ref_c = ref["collisions"] if ref is not None else math.nan
        onsets, counted = _onsets(s)
        p_value = math.nan
        if not math.isfinite(ref_c) or s["collisions"] <= TARGET_CONTACT_RATIO * ref_c:
            contacts = "met"
        else:
            assert ref is not None
            p_value = contact_ratio_p(onsets, counted, *_onsets(ref))
            contacts = "missed" if p_value < CONTACT_TEST_LEVEL else "undecided"
        still_ok = not (s["standstill"] > TARGET_STANDSTILL)
        hard_ok = arrival >= TARGET_SUCCESS and still_ok and s["faults"] == 0
        verdict = "missed" if not hard_ok or contacts == "missed" else contacts
        out.append(
            {
                "plant": s["plant"],
                "arrival": arrival,
                "collisions": s["collisions"],
                "collisions_interval": poisson_rate(onsets, counted)
                if counted
                else (math.nan, math.nan),
                "reference_collisions": ref_c,
                "contacts": contacts,
                "contact_p": p_value,
                "standstill": s["standstill"],
                "verdict": verdict,
                "met": verdict == "met",
            }
        )
    return out


def _onsets(s: dict[str, Any]) -> tuple[int, int]:
    """(onsets, runs counted) of a summary row; from the mean when the counts are absent."""
    if "onsets" in s and "counted" in s:
        return int(s["onsets"]), int(s["counted"])
    runs = int(s["runs"])
    return (round(s["collisions"] * runs) if math.isfinite(s["collisions"]) else 0), runs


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


@dataclass(frozen=True)
class PlantsStudy:
    """What :func:`run_plants_study` measured.

    Attributes
    ----------
    rows : tuple of dict
        One per (plant, planner, seed): the run's metrics (keys :data:`RUN_KEYS` and
        ``plant``, ``planner``, ``seed``, ``standstill`` s, ``kinematics``,
        ``model_source``, ``frames``, ``wall_time`` s, ``error``).
    summary : tuple of dict
        One per (plant, planner): success count, mean travel time (s), collisions per run,
        longest standstill (s), smallest clearance (m), control error, faults.
    traces : dict
        Plant -> the log's ``t``, ``x``, ``y``, ``psi``, ``v``, ``v_ref`` of the first seed
        with the last planner (empty for a run that did not start).
    prediction : tuple of dict
        Per plant: the rollout's prediction error over one second, told the plant and
        untold (``before_*``); empty when not measured.
    plants : tuple of PlantEntry
        The plants run.
    """

    rows: tuple[dict[str, Any], ...]
    summary: tuple[dict[str, Any], ...]
    traces: dict[str, dict[str, list[float]]]
    prediction: tuple[dict[str, Any], ...]
    plants: tuple[PlantEntry, ...]


def run_plants_study(
    config: PlantsReportConfig, entries: Sequence[PlantEntry], *, progress: bool = False
) -> PlantsStudy:
    """Run the same seeds with every planner on every plant of ``entries``.

    Parameters
    ----------
    config : PlantsReportConfig
        Seeds, planners, scenario, PID, time limit, workers, whether to measure the
        prediction.
    entries : sequence of PlantEntry
        The plants, built (:func:`~gaavoid_cosim.studies.plant_catalogue.prepare_plants`,
        :func:`~gaavoid_cosim.studies.plant_catalogue.user_entries`).
    progress : bool
        Show a progress bar of the runs on stderr.
    """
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
    summary = summarise(rows, [e.name for e in entries], config.planners)
    first, shown = config.seeds[0], config.planners[-1]
    traces = {
        r["row"]["plant"]: r["trace"]
        for r in results
        if r["row"]["seed"] == first and r["row"]["planner"] == shown
    }
    prediction: list[dict[str, Any]] = []
    if config.prediction:
        with Executor(config.workers) as executor:
            prediction = executor.map(
                _prediction_both,
                [(e.path, e.mapping) for e in entries],
                progress="prediction" if progress else None,
            )
        for e, row in zip(entries, prediction, strict=True):
            row["plant"] = e.name
    return PlantsStudy(tuple(rows), tuple(summary), traces, tuple(prediction), tuple(entries))
