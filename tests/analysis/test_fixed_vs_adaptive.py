"""analysis/fixed_vs_adaptive.py runs end to end with small settings."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis.robust import UncertaintyBox
from gaavoid_cosim.controllers.speed import SpeedConfig
from gaavoid_cosim.reports.control_robust import RobustReportConfig

SCRIPT = Path(__file__).resolve().parents[2] / "analysis" / "fixed_vs_adaptive.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("fixed_vs_adaptive", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_main_writes_the_report(tmp_path: Path, reference_fmu: Path, script) -> None:
    analysis = script.main(
        out_dir=tmp_path,
        seeds=1,
        duration=2.0,
        sweep_seeds=1,
        rate_scales=(1.0,),
        periods=(10,),
        plant=reference_fmu,
        n_freq=300,
        robust=RobustReportConfig(
            large_steps=(1.0,),
            large_step_run=4.0,
            box=UncertaintyBox(points=2, latency_points=2, frame_rates=(15.0,), tf_points=2),
            n_theta=300,
            design_rates=(),
            lyapunov_steps=0,
            certify_samples=0,
            envelope_stride=30,
            eq10_duration=2.0,
            windup_duration=20.0,
        ),
        show_plot=False,
    )
    for name in ("report.html", "report.md", "numbers.json"):
        assert (tmp_path / name).is_file()
    numbers = json.loads((tmp_path / "numbers.json").read_text())
    assert numbers["verdict"]["summary"] == analysis.verdict["summary"]
    assert numbers["config"]["seeds"] == [0]
    assert "gaavoid report control" in numbers["command"] and "--seeds 1" in numbers["command"]
    # the fixed-gain numbers are those of an independent loop_margins call
    loop = linear.speed_loop(SpeedConfig(), linear.linearise_casadi(2.0))
    margins = linear.loop_margins(loop)
    assert numbers["margins"]["discrete"]["gain_margin"] == pytest.approx(margins.gain_margin)
    assert numbers["margins"]["discrete"]["ms"] == pytest.approx(margins.ms, rel=1e-6)
    assert analysis.verdict["summary"] in (tmp_path / "report.md").read_text()
    # the second half is in the same report
    assert numbers["robustness"]["laws"]["seeds"] == [0]
    assert "Eq. 10-11 as printed" in (tmp_path / "report.md").read_text()
