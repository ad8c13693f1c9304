"""The fixed-vs-adaptive control report: its numbers against independent computations."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.analysis import loops as linear
from gaavoid_cosim.analysis import robust
from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.controllers.speed import SpeedConfig, pid_discrete_coefficients
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.metrics import compute_metrics
from gaavoid_cosim.experiments.runner import run
from gaavoid_cosim.reports import control as cr
from gaavoid_cosim.reports.control_robust import RobustReportConfig
from plant_models.reference import ReferencePlantParams

H = 1.0 / 30.0

#: A small second half: two large steps, a 2-point plant grid, one extra frame rate.
SMALL_ROBUST = RobustReportConfig(
    large_steps=(0.05, 1.0),
    large_step_run=5.0,
    box=robust.UncertaintyBox(points=2, latency_points=2, frame_rates=(15.0, 60.0), tf_points=2),
    n_theta=300,
    design_rates=(15.0,),
    lyapunov_steps=0,
    certify_samples=5,
    envelope_stride=15,
    eq10_duration=3.0,
    windup_duration=20.0,
)


@pytest.fixture(scope="module")
def report(reference_fmu: Path, tmp_path_factory: pytest.TempPathFactory):
    config = cr.ControlReportConfig(
        seeds=(0,),
        duration=3.0,
        plant=str(reference_fmu),
        operating_speeds=(0.5, 2.0, 3.5),
        step_run=6.0,
        rate_scales=(0.0, 1.0),
        sweep_periods=(10,),
        sweep_seeds=(0,),
        n_freq=400,
        robust=SMALL_ROBUST,
    )
    analysis = cr.analyse_control(config)
    out = tmp_path_factory.mktemp("control_report")
    paths = cr.write_control_report(analysis, out)
    numbers = json.loads(paths["numbers"].read_text())
    return analysis, paths, numbers


@pytest.mark.slow
def test_files_are_written_and_self_contained(report) -> None:
    analysis, paths, _ = report
    html = paths["html"].read_text()
    md = paths["markdown"].read_text()
    images = re.findall(r'<img [^>]*src="([^"]+)"', html)
    assert images and all(src.startswith("data:image/png;base64,") for src in images)
    figures = sorted(p.stem for p in paths["figures"].glob("*.png"))
    assert len(images) == len(figures)
    for name in figures:
        assert f"(figures/{name}.png)" in md
    for needle in ("step", "bode", "nyquist", "gang_of_four", "gains", "envelope"):
        assert needle in figures
    for needle in ("saturation_steps", "circle", "robust_box", "three_laws", "eq10_divergence"):
        assert needle in figures
    # definitions first, then the verdict, then the analyses
    headings = [line for line in md.splitlines() if line.startswith("## ")]
    wanted = (
        "Claims and their methods",
        "Metric definitions",
        "Verdict",
        "Linearisation",
        "Fixed gains",
        "Saturation and windup",
        "Robust margins over the uncertainty box",
        "An adaptive law on a checked gain set",
        "Eq. 10-11 as printed",
        "Caveats",
    )
    order = [next(i for i, h in enumerate(headings) if name in h) for name in wanted]
    assert order == sorted(order)
    assert analysis.verdict["summary"] in md
    md_tables = sum(1 for line in md.splitlines() if line.startswith("|---|"))
    assert html.count("<table>") == md_tables > 5


@pytest.mark.slow
def test_fixed_gain_margin_equals_a_hand_computation(report) -> None:
    """1/|L(-1)| from the plant constants and the PID coefficients, by hand."""
    _, _, numbers = report
    p = ReferencePlantParams()
    m_eff = p.m + 4 * p.J_w / p.r_w**2
    a, b = -p.b_v / m_eff, 1 / (p.r_w * m_eff)
    ad, bd = math.exp(a * H), b * math.expm1(a * H) / a
    num, den = pid_discrete_coefficients(SpeedConfig())
    q = -1.0  # z = -1, so z^-1 = -1
    c = np.polyval(num[::-1], q) / np.polyval(den[::-1], q)
    pz = bd * q / (1 - ad * q)
    gm = 1 / abs(c * pz)
    fixed = numbers["margins"]["discrete"]
    assert fixed["gain_margin"] == pytest.approx(gm, rel=1e-9)
    assert numbers["nyquist_gain_margin"]["discrete"] == pytest.approx(gm, rel=1e-9)
    assert numbers["gain_limits"]["discrete"][1] == pytest.approx(gm, rel=1e-8)
    # python-control's phase margin agrees; its discrete gain margin does not
    pc = numbers["python_control"]["discrete"]
    assert fixed["phase_margin"] == pytest.approx(pc["phase_margin"], abs=1e-6)
    assert fixed["ms"] == pytest.approx(1 / pc["stability_margin"], rel=1e-6)


@pytest.mark.slow
def test_step_validation_and_linearisation_numbers(report) -> None:
    analysis, _, numbers = report
    errors = numbers["step_validation"]["max_abs_error"]
    assert errors["discrete"] < numbers["step_validation"]["tolerance"]
    assert errors["discrete + 1 frame"] > 0.3
    for row in numbers["linearisation"]:
        assert row["max_rel_diff"] < 1e-9
        assert row["a_fmu"] == pytest.approx(linear.linearise_casadi(row["v0"]).a, rel=1e-9)
    assert [r["v0"] for r in numbers["linearisation"]] == list(analysis.config.operating_speeds)


@pytest.mark.slow
def test_cosimulation_numbers_match_a_fresh_run(report, reference_fmu: Path) -> None:
    _, _, numbers = report
    logs = {}
    for mode in ("fixed", "adaptive"):
        result = run(RunConfig(seed=0, pid=mode, plant=reference_fmu, duration=3.0))
        metrics = compute_metrics(result.log, result.scenario, result.goal_time)
        reported = numbers["runs"][0]["metrics"][mode]
        assert reported["iae"] == pytest.approx(metrics.iae, rel=1e-9)
        assert reported["rmse"] == pytest.approx(metrics.rmse, rel=1e-9)
        logs[mode] = result.log
    log = logs["adaptive"]
    # the envelope's worst Ms and GM from loop_margins on every logged frame
    cfg = RunConfig().stack_config().speed
    ms, gm = [], []
    for kp, ki, kd, v in zip(log["kp"], log["ki"], log["kd"], log["v"], strict=True):
        lin = linear.linearise_casadi(float(np.clip(v, 0.5, 3.5)))
        m = linear.loop_margins(linear.speed_loop(linear.with_gains(cfg, kp, ki, kd), lin), 600)
        ms.append(m.ms)
        gm.append(m.gain_margin)
    worst = numbers["runs"][0]["envelope_worst"]
    assert worst["ms_max"] == pytest.approx(max(ms), rel=2e-3)
    assert worst["gain_margin_min"] == pytest.approx(min(gm), rel=2e-3)
    assert numbers["runs"][0]["nlsys_error"]["adaptive"]["v"] < 1e-3


@pytest.mark.slow
def test_verdict_follows_its_rule(report) -> None:
    _, _, numbers = report
    v = numbers["verdict"]
    env, fixed = v["envelope"], v["fixed"]
    cost = (
        env["ms_max"] > fixed["ms"] * (1 + cr.ROBUSTNESS_TOLERANCE)
        or env["disk_margin_min"] < fixed["disk_margin"] * (1 - cr.ROBUSTNESS_TOLERANCE)
        or env["gain_margin_min"] < fixed["gain_margin"] * (1 - cr.ROBUSTNESS_TOLERANCE)
        or env["phase_margin_min"] < fixed["phase_margin"] - cr.PHASE_TOLERANCE
        or env["spectral_radius_max"] >= 1
    )
    assert v["robustness_cost"] is cost
    rep, charge = v["replay_iae"], v["charge_rmse"]
    better = (
        rep["adaptive_mean"] < rep["fixed_mean"]
        and charge["adaptive_mean"] < charge["fixed_mean"]
        and 2 * rep["adaptive_lower"] > rep["pairs"]
        and 2 * charge["adaptive_lower"] > charge["pairs"]
    )
    assert v["controller_better"] is better
    assert ("buys lower tracking error" in v["summary"]) is better
    assert ("without a cost in robustness" in v["summary"]) is (not cost)
    rt = v["retuned"]["replay_iae"]
    assert v["retuned_better"] is (rt["fixed_mean"] < rt["adaptive_mean"])
    assert ("better still" in v["summary"]) is v["retuned_better"]
    # the replay's numbers are those of the nlsys on the fixed run's set points
    runs = numbers["runs"][0]["replay"]
    assert rep["fixed_mean"] == pytest.approx(runs["fixed"]["iae"])


@pytest.mark.slow
def test_gain_box_worst_corner(report) -> None:
    analysis, _, numbers = report
    box = numbers["gain_box"]
    speed = analysis.speed
    kp, ki, kd = box["ms_at"]
    loop = linear.speed_loop(linear.with_gains(speed, kp, ki, kd), linear.linearise_casadi(2.0))
    assert linear.loop_margins(loop).ms == pytest.approx(box["ms"], rel=2e-3)
    assert box["ms"] >= numbers["margins"]["discrete"]["ms"]
    assert speed.kp_bounds[0] <= kp <= speed.kp_bounds[1]
    with pytest.raises(ValueError, match="points"):
        cr.gain_box_envelope(speed, 2.0, points=1)


@pytest.mark.slow
def test_sweep_cells(report) -> None:
    analysis, _, numbers = report
    cells = numbers["sweep"]
    assert [(c["period"], c["scale"]) for c in cells] == [(10, 0.0), (10, 1.0)]
    fixed_cell = cells[0]
    # scale 0 is fixed gains: every frame carries the Table-4 loop
    assert fixed_cell["ms_max"] == pytest.approx(numbers["margins"]["discrete"]["ms"], rel=2e-3)
    assert fixed_cell["ms_adapted_max"] == pytest.approx(fixed_cell["ms_max"])
    # the fixed sweep run is the comparison's fixed run (same seed, period, duration)
    assert fixed_cell["mean_abs_error"] == pytest.approx(
        numbers["runs"][0]["metrics"]["fixed"]["mean_abs_error"], rel=1e-12
    )
    assert analysis.sweep[1].scale == 1.0


def test_tracking_metrics_by_hand() -> None:
    speed = SpeedConfig()
    log = {
        "t": np.arange(5) * H,
        "speed_error": np.array([1.0, -0.5, 0.2, 0.1, 0.0]),
        "steer_brake": np.array([0.0, 1.0, 0.0, 0.0, np.nan]),
        "tau_drive": np.array([5.0, 0.0, 1.0, 0.5, 0.0]),  # frame 0 at the drive limit
        "tau_brake": np.zeros(5),
    }
    m = cr.tracking_metrics(log, speed)
    assert m["ise"] == pytest.approx((1.0 + 0.25 + 0.04 + 0.01) * H)
    assert m["charge_fraction"] == pytest.approx(3 / 5)
    assert m["charge_rmse"] == pytest.approx(math.sqrt((0.04 + 0.01 + 0.0) / 3))


@pytest.mark.parametrize(
    "field,value",
    [
        ("seeds", ()),
        ("seeds", (-1,)),
        ("duration", 0.0),
        ("period", 0),
        ("rate_scales", (-1.0,)),
        ("sweep_periods", (0,)),
        ("operating_speeds", (0.0,)),
        ("step_size", 0.0),
        ("step_run", 1.0),
        ("speed_band", (2.0, 1.0)),
        ("n_freq", 10),
        ("step_tolerance", math.nan),
        ("jobs", 0),
    ],
)
def test_config_rejects_bad_values(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        cr.ControlReportConfig(**{field: value})


def test_command_line_reproduces_the_config() -> None:
    line = cr.command_line(cr.ControlReportConfig(seeds=(0, 1), duration=4.0), "out")
    assert "--seeds 2" in line and "--duration 4" in line and "--design-lmi" not in line
    lmi = cr.ControlReportConfig(robust=RobustReportConfig(design_lmi=True))
    assert cr.command_line(lmi, "out").endswith("--design-lmi")
    with pytest.raises(ValueError, match="design_lmi must be True or False"):
        RobustReportConfig(design_lmi=1)  # type: ignore[arg-type]


@pytest.mark.slow
def test_the_other_rates_lmi_is_left_out_by_default_and_said_so(report) -> None:
    analysis, paths, _ = report
    assert not analysis.config.robust.design_lmi
    assert all(d["lyapunov"] is None for d in analysis.robust.designed)
    md = paths["markdown"].read_text()
    assert "not computed (--design-lmi)" in md
    assert "`gaavoid report control --design-lmi` fills it in" in md
    assert "their LMI not computed (--design-lmi)" in md  # the claims row


@pytest.mark.slow
def test_the_command_writes_the_report(tmp_path: Path, reference_fmu: Path, capsys) -> None:
    code = gaavoid(
        ["report", "control", "--out", str(tmp_path), "--seeds", "1", "--duration", "2"]
        + ["--sweep-seeds", "1", "--rate-scales", "0,1", "--periods", "10"]
        + ["--plant", str(reference_fmu)]
    )
    assert code == 0
    captured = capsys.readouterr()
    assert "report" in captured.out and (tmp_path / "report.html").exists()
    # a progress bar (three fixed-gain arms, one seed) and the stage lines
    assert "fixed-gain arms: 100%" in captured.err and "3/3" in captured.err
    assert "[control report" in captured.err and "] report written" in captured.err


# ------------------------------------------------------------- saturation, box, three laws


@pytest.mark.slow
def test_linear_validity_and_large_steps_in_the_report(report) -> None:
    _, _, numbers = report
    r = numbers["robustness"]
    v = r["validity"]["1"]
    first = 20 + 0.8 * H + 8 / (0.1 + H)
    assert v["first_frame"] == pytest.approx(first)
    assert v["step_up"] == pytest.approx((20.0 - v["u0"]) / first, rel=1e-9)
    small, big = r["large_steps"]
    assert small["saturated_frames"] == 0 and big["saturated_frames"] > 0
    assert big["rise_cosim"] > 1.4 * big["rise_linear"]
    assert max(small["nlsys_vs_cosim"], big["nlsys_vs_cosim"]) < 1e-4


@pytest.mark.slow
def test_robust_worst_point_two_ways(report) -> None:
    """Table 4's worst Ms over the plant box, recomputed from the CasADi linearisation."""
    _, _, numbers = report
    row = numbers["robustness"]["robust_margins"]["fixed (Table 4)"]
    pb = row["plant_box"]
    at = pb["ms_at"]
    assert at["latency"] in (0.0, 1.0)  # a latency the loops module can build
    params = ReferencePlantParams(m=at["mass"], r_w=at["wheel_radius"], b_v=at["viscous_loss"])
    lin = linear.linearise_casadi(2.0, params)
    loop = linear.speed_loop(SpeedConfig(), lin, extra_delay=int(at["latency"]))
    assert linear.loop_margins(loop).ms == pytest.approx(pb["ms_max"], rel=2e-3)
    assert row["refined_ms_at_worst"] == pytest.approx(pb["ms_max"], rel=2e-3)
    assert row["poly_rho_at_worst"] == pytest.approx(row["state_space_rho_at_worst"], rel=1e-7)
    n = row["noise"]
    assert n["c_nyquist"] == pytest.approx(row["c_nyquist_formula"], rel=1e-12)
    assert n["cs_h2"] == pytest.approx(n["cs_h2_frequency"], rel=1e-5)


@pytest.mark.slow  # the module's report fixture: the whole control analysis
def test_projected_runs_match_a_fresh_run_and_targets_follow_their_rule(
    report, reference_fmu: Path
) -> None:
    _, _, numbers = report
    laws = numbers["robustness"]["laws"]
    result = run(RunConfig(seed=0, pid="projected", plant=reference_fmu, duration=3.0))
    m = compute_metrics(result.log, result.scenario, result.goal_time)
    reported = laws["per_seed"]["projected"][0]
    assert reported["rmse"] == pytest.approx(m.rmse, rel=1e-9)
    assert reported["iae"] == pytest.approx(m.iae, rel=1e-9)
    rep = laws["comparison"]["replay_iae"]["projected_vs_mit"]
    chg = laws["comparison"]["charge_rmse"]["projected_vs_mit"]
    tracks = rep["b_mean"] <= rep["a_mean"] and chg["b_mean"] <= chg["a_mean"]
    assert laws["tracks_at_least_as_well"] is tracks
    assert laws["box_ms_target_met"] is (laws["worst_box_ms"]["projected"] <= 2.0)
    # the MIT run's replay IAE in this table is the one of section 6
    assert laws["per_seed"]["mit"][0]["replay_iae"] == pytest.approx(
        numbers["runs"][0]["replay"]["adaptive"]["iae"]
    )
    assert max(e["v"] for e in laws["nlsys_error"]) < 1e-3


@pytest.mark.slow
def test_certificate_and_eq10_numbers(report) -> None:
    _, _, numbers = report
    r = numbers["robustness"]
    cert = r["certificate"]
    assert cert["lyapunov"]["feasible"] and cert["ms_grid"] <= 2.0
    e = r["eq10"]
    assert e["kp_step_median"] == pytest.approx(e["kp_step_expected"], rel=1e-6)
    assert e["kp_steps_negative"] == 0 and e["kp_final"] > 20.0
    circle = {c["name"]: c for c in r["circle"]}
    assert circle["fixed (Table 4)"]["every_k1_pass"]
    assert not circle["MIT box corner lhl"]["every_k1_pass"]  # Kp 2, Ki 4, Kd 0


# ------------------------------------------------------------------------ claims and methods


@pytest.mark.slow
def test_claims_table_leads_and_no_sentence_claims_more(report) -> None:
    from gaavoid_cosim.reports.control_claims import CLAIM_METHODS, claims_rows

    analysis, paths, _ = report
    md = paths["markdown"].read_text()
    assert md.index("## Claims and their methods") < md.index("## 1. Metric definitions")
    rows = claims_rows(analysis)
    assert len(rows) >= 15
    for claim, domain, method, _section in rows:
        assert claim and domain
        assert any(m in method for m in (*CLAIM_METHODS, "not computed")), method
    by_claim = {r[0]: r[2] for r in rows}
    assert any("Ms <= 2" in c and m == "measurement" for c, m in by_claim.items())
    assert any("rho =" in c and m == "certified numerical bound" for c, m in by_claim.items())
    # the words the methods do not support
    for word in ("Guarantee", "pass globally", "global pass", "guaranteed"):
        assert word not in md, word
    # the LMI's decay in seconds and its transient bound are stated
    ly = analysis.robust.certificate["lyapunov"]
    assert ly["time_constant"] == pytest.approx(-H / math.log(ly["rho"]), rel=1e-12)
    assert ly["transient_bound"] == pytest.approx(math.sqrt(ly["condition"]), rel=1e-12)


@pytest.mark.slow
def test_fixed_gain_arms_and_the_baseline_in_the_report(report) -> None:
    from gaavoid_cosim.controllers.adaptation import CERTIFIED_30HZ

    analysis, paths, numbers = report
    b = numbers["baseline"]
    assert b["seeds"] == [0]
    assert b["arms"]["projected start"]["gains"] == pytest.approx([20.0, 0.8, 1.0])
    # the MIT finals arm is the retuned run of the same seed
    retuned = numbers["runs"][0]["retuned"]["metrics"]["charge_rmse"]
    assert b["arms"]["MIT finals"]["per_seed"][0]["charge_rmse"] == pytest.approx(retuned)
    assert CERTIFIED_30HZ.contains(b["tuning"]["gains"])
    assert b["ms"]["Table 4"] == pytest.approx(
        numbers["robustness"]["robust_margins"]["fixed (Table 4)"]["plant_box"]["ms_max"]
    )
    # one seed: no interval, so no verdict beyond "not resolved"
    assert {v for d in b["verdict"].values() for v in d.values()} == {"not resolved"}
    md = paths["markdown"].read_text()
    assert "Comparisons without confounds" in md and "robust fixed PID" in md


@pytest.mark.slow
def test_without_cvxpy_the_report_says_what_it_skips(report) -> None:
    from dataclasses import replace as dc_replace

    analysis, _, _ = report
    cert = {**analysis.robust.certificate, "lyapunov": None}
    designed = [{**d, "lyapunov": None} for d in analysis.robust.designed]
    bare = dc_replace(
        analysis, robust=dc_replace(analysis.robust, certificate=cert, designed=designed)
    )
    md = cr._build_doc(bare).markdown("figures")
    assert "cvxpy is not installed" in md and "skipped" in md


def test_report_halves_do_not_import_each_other() -> None:
    import ast

    import gaavoid_cosim.reports.control_robust as half

    tree = ast.parse(Path(half.__file__).read_text())
    imported = {
        node.module
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module is not None
    }
    assert "gaavoid_cosim.reports.control" not in imported
