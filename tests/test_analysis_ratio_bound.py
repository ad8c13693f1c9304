"""The Eq. 10 ratio on the linear speed loop: windows, pole floor, step readings, report."""

from __future__ import annotations

import math
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from gaavoid_cosim.analysis.loops import linearise_casadi
from gaavoid_cosim.analysis.ratio_bound import (
    RatioLoop,
    _jury,
    certified_radius_floor,
    guarded_step_mean,
    plant_frame_gain,
    ratio_bound,
    stable_set,
)
from gaavoid_cosim.controllers.speed import SpeedController
from gaavoid_cosim.experiments.metrics import paper_control_error
from gaavoid_cosim.reports.document import ReportDocument
from gaavoid_cosim.reports.fidelity_bound import add_ratio_bound_section
from plant_models.reference import ReferencePlantParams

FORMS = ("second", "frame")


def test_frame_gain_is_the_plants_zoh_and_the_issue_numbers() -> None:
    h = 1.0 / 30.0
    g = plant_frame_gain()
    lin = linearise_casadi(1.0)  # 1 m/s: the smoothed signs are flat there
    a_d, b_d = lin.zoh(h)
    assert g.a == pytest.approx(a_d, rel=1e-9)
    assert g.b == pytest.approx(b_d, rel=1e-6)
    assert g.b == pytest.approx(0.0083, abs=5e-5)
    small = plant_frame_gain(replace(ReferencePlantParams(), r_w=0.05))
    assert small.b == pytest.approx(0.0145, abs=5e-5)
    no_drag = plant_frame_gain(replace(ReferencePlantParams(), b_v=0.0))
    assert no_drag.a == 1.0 and no_drag.b == pytest.approx(h / (40.0 * 0.1))


@pytest.mark.parametrize("form", FORMS)
def test_step_error_is_the_controller_on_the_linear_plant(form: str) -> None:
    loop = RatioLoop(pid_time=form)
    cfg = replace(loop.speed_config(), drive_torque_max=math.inf, brake_torque_max=math.inf)
    ctl = SpeedController(cfg)
    b, step, v = 0.01, 0.7, 0.0  # from rest: an equilibrium of the linear loop
    errs = []
    for _ in range(60):
        errs.append(step - v)
        u = ctl.step(0.0, step, v).u_total
        v = loop.plant_pole * v + b * u
    e = loop.step_error(b, 60) * step
    np.testing.assert_allclose(e, errs, rtol=1e-9, atol=1e-12)
    n0 = loop.coefficients()[0][0]
    assert e[1] / e[0] == pytest.approx(1.0 - b * n0, rel=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_jury_conditions_agree_with_the_roots(seed: int) -> None:
    rng = np.random.default_rng(seed)
    loop = RatioLoop(
        pid_time=FORMS[seed % 2],
        kp=float(rng.uniform(1, 40)),
        ki=float(rng.uniform(0, 4)),
        kd=float(rng.uniform(0, 16)),
        plant_pole=float(rng.uniform(0.9, 1.0)),
    )
    scale = Fraction(float(rng.uniform(0.5, 1.0)))
    conds = _jury(loop, scale)
    for b in rng.uniform(0.0, 0.2, 200):
        rho = loop.pole_moduli(float(b))[0]
        if abs(rho - float(scale)) < 1e-7:
            continue
        inside = all(sum(c * Fraction(float(b)) ** i for i, c in enumerate(p)) > 0 for p in conds)
        assert inside == (rho < float(scale)), (b, rho)


@pytest.mark.parametrize("form", FORMS)
def test_window_is_the_stable_set_and_its_edge_is_sharp(form: str) -> None:
    loop = RatioLoop(pid_time=form)
    sets = stable_set(loop)
    assert len(sets) == 1 and sets[0].lo_bracket == (0, 0)
    w = sets[0]
    assert float(w.hi_bracket[1] - w.hi_bracket[0]) < 1e-20
    assert loop.pole_moduli(w.hi * (1 - 1e-7))[0] < 1.0 < loop.pole_moduli(w.hi * (1 + 1e-7))[0]
    for b in np.linspace(w.hi * 1e-3, w.hi * 0.999, 50):
        assert loop.pole_moduli(float(b))[0] < 1.0
    # the issue's per-second statement: stable only while b Kp <= 0.45 (to 3 digits)
    if form == "second":
        assert loop.kp * w.hi == pytest.approx(0.45, abs=0.002)


@pytest.mark.parametrize("form", FORMS)
def test_radius_floor_is_below_every_grid_point_and_tight(form: str) -> None:
    loop = RatioLoop(pid_time=form)
    w = stable_set(loop)[0]
    floor, ceiling, witness = certified_radius_floor(loop, w)
    grid = np.linspace(w.hi * 1e-4, w.hi * (1 - 1e-6), 2000)
    rho = np.array([loop.pole_moduli(float(b))[0] for b in grid])
    assert float(floor) <= rho.min()
    assert loop.pole_moduli(float(witness))[0] < float(ceiling) + 1e-9
    assert rho.min() - float(floor) < 1e-3  # the grid finds nothing far above the floor
    assert float(floor) > 0.9  # both forms: a slow pole at every stable b


def test_guarded_step_mean_is_the_metric_of_the_step() -> None:
    loop = RatioLoop()
    b, step, frames = 0.009, 1.3, 300
    e = loop.step_error(b, frames) * step
    v = step - e
    ref = np.full(frames, step)
    want = paper_control_error(ref, v, e)
    assert guarded_step_mean(loop, b, step, frames) == pytest.approx(want, rel=1e-12)
    # a step just above the guard counts one frame: the first-frame ratio exactly
    n0 = loop.coefficients()[0][0]
    one, counted = guarded_step_mean(loop, 0.02, 0.051, frames)
    assert counted >= 1
    if counted == 1:
        assert one == pytest.approx(abs(1 - 0.02 * n0))
    with pytest.raises(ValueError, match="step"):
        guarded_step_mean(loop, b, -1.0, frames)


def test_ratio_bound_result_and_short_transients_reach_below_the_paper() -> None:
    r = ratio_bound(grid=60, frames=600)
    assert r.paper_range == pytest.approx((0.08479, 0.210888))
    for form in FORMS:
        fb = r.forms[form]
        assert fb.excited and fb.deadbeat_inside and fb.other_stable == 0
        assert fb.radius_floor > r.paper_range[1]
        assert np.all(fb.rho >= fb.radius_floor)
    # the honest limit: a small step near b = 1 / n0 reads far below the paper's range
    assert r.forms["second"].min_step_mean(0.1)[0] < r.paper_range[0]
    # the preset (total gains, r_w 0.05) is inside both windows; per wheel at 0.05 m in neither
    rows = {(rw, basis): ins for rw, basis, _, ins, _ in r.plants}
    assert rows[(0.05, "total")] == {"second": True, "frame": True}
    assert rows[(0.05, "per-wheel")] == {"second": False, "frame": False}


def test_report_section_renders_with_a_figure_and_rounds_bounds_down() -> None:
    r = ratio_bound(grid=30, frames=300)
    doc = ReportDocument()
    add_ratio_bound_section(doc, r)
    md = doc.markdown()
    assert "Proof where reproduction fails" in md
    assert doc.figures["ratio_bound"].startswith(b"\x89PNG")
    floor = r.forms["frame"].radius_floor
    assert f"{math.floor(floor * 1e4) / 1e4:.4f}" in md


def test_bad_loop_settings_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="pid_time"):
        RatioLoop(pid_time="minute")
    with pytest.raises(ValueError, match="plant_pole"):
        RatioLoop(plant_pole=1.5)
    with pytest.raises(ValueError, match="steps"):
        ratio_bound(steps=(0.0,))


def test_docs_state_the_certified_numbers_the_code_computes() -> None:
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fidelity.md").read_text()
    for form in FORMS:
        loop = RatioLoop(pid_time=form)
        w = stable_set(loop)[0]
        floor = float(certified_radius_floor(loop, w)[0])
        assert f"b* = {w.hi:.7f} per {form}" in text
        assert f"{math.floor(floor * 1e5) / 1e5:.5f} per {form}" in text
