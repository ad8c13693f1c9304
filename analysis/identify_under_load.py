"""Identify plants on a quiet machine and under CPU load; print both models and compare them.

Builds the named plants of the catalogue (:mod:`gaavoid_cosim.reports.plants`),
measures what a run tells the stack about each
(:func:`gaavoid_cosim.experiments.identify.plant_model`, the process cache
emptied each time), then starts ``--busy`` processes that spin on the CPU and
measures again.  The model depends on the plant and its mapping only, so the
two records must be equal; only the wall-clock time differs.

    python analysis/identify_under_load.py        # reference, cs3_rover, rate_car, heavy_awd
    python analysis/identify_under_load.py --plants cs3_rover --busy 16

Exit status 1 when any plant's model differs under load.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gaavoid_cosim.experiments import identify
from gaavoid_cosim.fmi.plant import Plant
from gaavoid_cosim.reports.plants import PLANT_NAMES, PlantEntry, prepare_plants


def _measure(entry: PlantEntry) -> tuple[identify.PlantModel, float]:
    """The plant's model measured anew, and the wall-clock time it took, s."""
    identify._MODELS.clear()
    t0 = time.perf_counter()
    with Plant(entry.path, mapping=entry.mapping) as plant:
        model = identify.plant_model(plant, 1 / 30)
    return model, time.perf_counter() - t0


def _line(model: identify.PlantModel) -> str:
    v = model.vehicle
    cap = "the stack's own" if model.torque_max is None else f"{model.torque_max:.6g} N.m per wheel"
    return (
        f"{model.vehicle_source}; {model.kinematics.describe()}; "
        f"1/(r_w m_eff) {1 / (v.r_w * v.m_eff):.6g} (m/s2)/(N.m), b_v/m_eff "
        f"{v.b_v / v.m_eff:.6g} 1/s, w_max {v.w_max:.6g} rad/s, tau_steer {v.tau_steer:.6g} s; "
        f"torque cap {cap} ({model.torque_source}); {model.plant_calls} plant calls, "
        f"{model.simulated_time:.4g} s simulated; problems: {list(model.problems) or 'none'}"
    )


def main(plants: Sequence[str], busy: int, work_dir: str | Path | None = None) -> int:
    """Print each plant's model quiet and under load; 0 when they agree, else 1."""
    work = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="identify-load-"))
    entries = prepare_plants(work, plants)
    quiet = [_measure(e) for e in entries]
    spinners: list[subprocess.Popen[Any]] = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)
    ]
    try:
        time.sleep(1.0)  # let the load settle in
        loaded = [_measure(e) for e in entries]
    finally:
        for proc in spinners:
            proc.kill()
            proc.wait()
    same = True
    for entry, (mq, tq), (ml, tl) in zip(entries, quiet, loaded, strict=True):
        agree = mq.record() == ml.record()
        same &= agree
        print(f"{entry.name}: quiet {tq:.3f} s: {_line(mq)}")
        print(f"{entry.name}: {busy} busy processes {tl:.3f} s: {_line(ml)}")
        print(f"{entry.name}: the same model under load: {'yes' if agree else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--plants",
        nargs="+",
        choices=PLANT_NAMES,
        default=["reference", "cs3_rover", "rate_car", "heavy_awd"],
        help="plants of the catalogue",
    )
    parser.add_argument("--busy", type=int, default=8, help="CPU-spinning processes")
    parser.add_argument("--work-dir", default=None, help="where the FMUs are built")
    args = parser.parse_args()
    sys.exit(main(args.plants, args.busy, args.work_dir))
