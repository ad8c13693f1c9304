"""The rollout planner's one-second prediction error on every plant of the corpus.

Each plant runs through its mapping with the stack a run gives it (its
kinematic class and the rollout's model, identified or read from the FMU:
:func:`gaavoid_cosim.experiments.identify.stack_for_plant`) and the rollout
planner, on N seeds of the paper scenario.  At every frame ``k`` the
controllers' state the planner was handed is kept; after the run the
rollout's model predicts the next second (30 frames) from that state, driven
by the reference velocities the stack actually computed over that second
(the run log's ``v_ref``; the rollout's own Eq. 12 coefficients are replaced
by them), and the prediction is compared with what the plant did.  So the
error is the model's (plant and controllers), not the planner's change of
mind.  Windows with an emergency brake in them (a different actuation
rule) and windows that run past the end of the run are left out.

Per window the largest deviation over its 30 frames is taken for the
position of the body centre (m), the speed (m/s) and the course (rad); the
table gives the median, the 95th percentile and the largest of those over
every window of every seed.  The largest are where a small course error
flips one of the controllers' thresholds (the brake rule's 2 degrees) in the
prediction and not in the plant, or the other way round.

    python analysis/prediction_error.py                  # seeds 0-4, every plant
    python analysis/prediction_error.py --seeds 2 --plants skid_steer heavy_awd

Plants: ``reference`` (the CasADi reference plant, its parameters read), and from
``fmu/foreign/`` with their shipped mappings ``rear_axle_bicycle`` (rate
steered, rear-axle reference, no angle limit), ``ackermann_car`` (rear-wheel
drive, km/h and degrees, 0.15 s servo lag), ``heavy_awd`` (300 kg, 5 N.m
motors, 0.2 s steering lag) and ``skid_steer`` (50 kg, differential).
The Python-built FMUs are exported once into ``--work-dir`` (a folder of the
system's temporary directory by default) and reused while newer than their sources.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.controllers import rollout as R
from gaavoid_cosim.controllers.stack import PaperController, StackConfig
from gaavoid_cosim.core.planning import source_code
from gaavoid_cosim.core.signals import ObstacleSet
from gaavoid_cosim.experiments.cosim import simulate
from gaavoid_cosim.experiments.identify import plant_model, stack_for_plant
from gaavoid_cosim.experiments.plants import open_run_plant
from gaavoid_cosim.experiments.runner import resolve_scenario
from gaavoid_cosim.studies.plant_catalogue import FOREIGN_DIR, build_python_fmus, prepare_plants

#: The corpus: name -> (FMU source script under fmu/foreign, or None for the packaged FMU).
PLANTS: dict[str, str | None] = {
    "reference": None,
    "rear_axle_bicycle": "rear_axle_bicycle.py",
    "ackermann_car": "ackermann_car.py",
    "heavy_awd": "heavy_awd.py",
    "skid_steer": "skid_steer.py",
}

#: Frames of one prediction (1 s at 30 Hz).
FRAMES = 30


class _Recorder:
    """The run's planner, with the inputs of every frame kept (``inputs[k]``)."""

    def __init__(self, planner: Any) -> None:
        self._planner = planner
        self.inputs: list[Any] = []

    def reset(self, seed: int) -> None:
        self.inputs = []
        self._planner.reset(seed)

    def step(self, t: float, inputs: Any) -> Any:
        self.inputs.append(inputs)
        return self._planner.step(t, inputs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._planner, name)


def _build(names: Sequence[str], work_dir: Path) -> dict[str, tuple[Path, Path | None]]:
    """FMU and mapping per plant; the Python ones exported when missing or older than the script."""
    work_dir.mkdir(parents=True, exist_ok=True)
    jobs, out = [], {}
    for name in names:
        script = PLANTS[name]
        if script is None:  # the CasADi reference plant, exported as the catalogue does
            (entry,) = prepare_plants(work_dir, [name])
            out[name] = (entry.path, None)
            continue
        src, dest = FOREIGN_DIR / script, work_dir / f"{name}.fmu"
        if not (dest.is_file() and dest.stat().st_mtime > src.stat().st_mtime):
            jobs.append({"script": src, "dest": dest, "tool": "pythonfmu3", "state": True})
        out[name] = (dest, FOREIGN_DIR / f"{name}.map.toml")
    build_python_fmus(jobs)
    return out


def _errors(pred: np.ndarray, real: np.ndarray) -> tuple[float, float, float]:
    """Largest position (m), speed (m/s) and course (rad) deviation over the window."""
    pos = float(np.hypot(*(pred[:, :2] - real[:, :2]).T).max())
    speed = float(np.abs(pred[:, 2] - real[:, 2]).max())
    course = float(np.abs(np.angle(np.exp(1j * (pred[:, 3] - real[:, 3])))).max())
    return pos, speed, course


def plant_errors(
    fmu: Path, mapping: Path | None, seeds: Sequence[int], stride: int = 1
) -> dict[str, Any]:
    """The per-window errors of one plant over ``seeds`` (module docstring).

    Returns
    -------
    dict
        ``errors`` (array (n, 3): position m, speed m/s, course rad per window),
        ``skipped_brake`` (windows with an emergency brake), ``kinematics`` and
        ``model_source`` (what the stack was told), ``arrived`` (runs that reached the goal).
    """
    scenario = resolve_scenario("paper")
    h = scenario.run.frame_period
    # in a child process, as a run steps it (a pythonfmu3 library cannot then reach this one)
    plant = open_run_plant(fmu, mapping=mapping)
    model = plant_model(plant, h)
    cfg = stack_for_plant(StackConfig.paper(planner_mode="rollout"), plant, h, model=model)
    settings = dataclasses.replace(cfg.rollout, horizon=FRAMES, resume_after=0)
    half = 0.5 * np.asarray(scenario.robot.footprint, dtype=float)
    brake = source_code("brake")
    rows: list[tuple[float, float, float]] = []
    skipped, arrived = 0, 0
    for seed in seeds:
        ctrl = PaperController(cfg)
        recorder = _Recorder(ctrl.planner)
        ctrl.planner = recorder
        result = simulate(plant, ctrl, scenario, seed)
        arrived += int(result.goal_time is not None)
        log = result.log
        x, y = np.asarray(log["x"]), np.asarray(log["y"])
        v, course = np.asarray(log["v"]), np.asarray(log["course"])
        vref = np.column_stack([log["v_ref_x"], log["v_ref_y"]])
        source = np.asarray(log["planner_source"])
        n = min(len(recorder.inputs), len(x))
        for k in range(0, n - FRAMES, stride):
            inp = recorder.inputs[k]
            if inp.loop is None:
                continue
            if not (abs(inp.position[0] - x[k]) < 1e-9 and abs(inp.position[1] - y[k]) < 1e-9):
                raise RuntimeError(f"the log's row {k} is not the frame the planner saw")
            if np.any(source[k : k + FRAMES] == brake):
                skipped += 1
                continue
            problem = R.RolloutProblem.build(
                cfg.loop,
                settings,
                inp.loop,
                inp.position,
                inp.goal,
                np.zeros(2),  # no goal box: the prediction is not cut at the goal
                ObstacleSet.empty(),
                inp.bounds,
                half,
            )
            # the reference the stack computed, frame by frame, in place of Eq. 12's
            replayed = dataclasses.replace(
                problem,
                ref_a=np.zeros(FRAMES),
                ref_b=np.ascontiguousarray(vref[k : k + FRAMES]),
                ref_s=np.zeros(0),
            )
            res = R.rollout(replayed, np.zeros((1, 2)), trajectory=True)
            assert res.trajectory is not None
            pred = res.trajectory[0]
            sl = slice(k + 1, k + 1 + FRAMES)
            real = np.column_stack([x[sl], y[sl], v[sl], course[sl]])
            rows.append(_errors(pred, real))
    return {
        "errors": np.asarray(rows, dtype=float).reshape(-1, 3),
        "skipped_brake": skipped,
        "kinematics": cfg.kinematics.describe(),
        "model_source": model.vehicle_source,
        "arrived": arrived,
        "runs": len(seeds),
    }


def table(results: dict[str, dict[str, Any]], seeds: Sequence[int]) -> str:
    """The Markdown table: median, 95th percentile and largest error per plant."""
    lines = [
        f"One-second prediction error, rollout planner, paper scenario, seeds "
        f"{seeds[0]}-{seeds[-1]} (median / 95th percentile / largest over every window "
        f"of every seed)",
        "",
        "| plant | model | windows | position, mm | speed, m/s | course, mrad |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        e = r["errors"]
        if len(e) == 0:
            lines.append(f"| {name} | {r['model_source']} | 0 | - | - | - |")
            continue
        qs = np.quantile(e, [0.5, 0.95, 1.0], axis=0)  # rows: median, p95, largest
        pos = " / ".join(f"{q:.2f}" for q in qs[:, 0] * 1e3)
        speed = " / ".join(f"{q:.4f}" for q in qs[:, 1])
        course = " / ".join(f"{q:.2f}" for q in qs[:, 2] * 1e3)
        lines.append(f"| {name} | {r['model_source']} | {len(e)} | {pos} | {speed} | {course} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument(
        "--plants", nargs="+", choices=sorted(PLANTS), default=list(PLANTS), metavar="PLANT"
    )
    parser.add_argument(
        "--stride", type=int, default=1, help="predict from every STRIDE-th frame (default 1)"
    )
    parser.add_argument(
        "--work-dir",
        type=Path,
        default=Path(tempfile.gettempdir()) / "gaavoid-prediction-error",
        help="where the Python-built FMUs are exported (default: gaavoid-prediction-error "
        "in the system's temporary folder)",
    )
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.stride < 1:
        parser.error("--seeds and --stride must be >= 1")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    built = _build(args.plants, args.work_dir)
    results = {}
    for name in args.plants:
        fmu, mapping = built[name]
        results[name] = r = plant_errors(fmu, mapping, seeds, args.stride)
        print(
            f"{name}: {r['kinematics']}; model {r['model_source']}; arrived "
            f"{r['arrived']}/{r['runs']}; {len(r['errors'])} windows, "
            f"{r['skipped_brake']} with an emergency brake left out",
            file=sys.stderr,
        )
    print(table(results, seeds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
