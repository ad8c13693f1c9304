"""The alternative plants: physics, FMU vs model, start pose, sensitivity, end-to-end runs.

Covers ``plant_models/bicycle.py``, ``plant_models/tyre.py``, the Python-built plants
in ``fmu/foreign/`` and the start-value convention and sensitivity paths of the plant
adapter that only these plants exercise.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from support.fakes import fake_figures

import plant_models
from gaavoid_cosim.bench.stepping import input_profile
from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.core import contract
from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.runner import run
from gaavoid_cosim.fmi.plant import Plant
from plant_models.bicycle import BicyclePlantParams, build_bicycle_plant, max_side_slip
from plant_models.bicycle import make_integrator as bicycle_integrator
from plant_models.reference import terminal_speed
from plant_models.tyre import TyrePlantParams, build_tyre_plant
from plant_models.tyre import make_integrator as tyre_integrator

H = 1.0 / 30.0
ALTERNATIVES = ("bicycle", "tyre", "cs2_robot", "cs3_rover")


def _u(torque: float = 0.0, brake: float = 0.0, delta_cmd: float = 0.0) -> list[float]:
    return [torque] * 4 + [brake, delta_cmd]


def _drive(plant: Plant, profile: np.ndarray) -> np.ndarray:
    rows = []
    for u in profile:
        out = plant.step(H, dict(zip(contract.INPUTS, u, strict=True)))
        rows.append([out[n] for n in contract.OUTPUTS])
    return np.array(rows)


# ------------------------------------------------------------------ bicycle physics


def test_registry_has_the_alternatives() -> None:
    assert {"reference", "bicycle", "tyre"} <= set(plant_models.PLANTS)
    assert plant_models.get_plant("bicycle").state_names == ("x", "y", "psi", "v", "delta")
    assert plant_models.get_plant("tyre").state_names[-1] == "delta"


def test_bicycle_body_yaws_on_a_circle() -> None:
    """Centre between the axles: the body centre turns on L / (cos(beta) tan(delta))."""
    p = BicyclePlantParams()
    plant = build_bicycle_plant()
    x = np.array(plant.start_state(), dtype=float)
    x[3], x[4] = 1.5, 0.4  # rolling at 1.5 m/s with the wheels at 0.4 rad
    step = bicycle_integrator(0.005)
    path = [x.copy()]
    for _ in range(400):
        x = step(x, _u(torque=0.3, delta_cmd=0.4))
        path.append(x.copy())
    path = np.array(path)
    arc = np.sum(np.hypot(np.diff(path[:, 0]), np.diff(path[:, 1])))
    turned = path[-1, 2] - path[0, 2]
    assert (p.L, p.l_r) == (0.6, 0.3)  # a car's layout
    assert turned > 1.0  # the footprint really rotated
    beta = math.atan(p.l_r / p.L * math.tan(0.4))
    assert turned / arc == pytest.approx(math.cos(beta) * math.tan(0.4) / p.L, rel=1e-4)
    # the course follows only part of the steering angle
    y = np.asarray(plant.out(x, _u(delta_cmd=0.4), plant.parameter_vector())).ravel()
    assert y[4] == pytest.approx(x[2] + beta) and beta < 0.5 * 0.4 + 0.01


@pytest.mark.parametrize("l_r", [0.4, 0.2])
def test_bicycle_at_rest_steering_swings_the_course_by_beta(l_r: float) -> None:
    params = BicyclePlantParams(l_r=l_r)
    plant = build_bicycle_plant(params)
    step = bicycle_integrator(H, params)
    x = np.array(plant.start_state(), dtype=float)
    for _ in range(60):  # two seconds: far beyond the steering limit
        x = step(x, _u(delta_cmd=1.2))
    y = np.asarray(plant.out(x, _u(delta_cmd=1.2), plant.parameter_vector())).ravel()
    assert x[4] == pytest.approx(params.delta_max, abs=1e-6)  # steering limit
    assert x[2] == params.course0 and x[0] == params.x0  # at rest: no yaw, no motion
    assert y[4] - x[2] == pytest.approx(max_side_slip(params), abs=1e-6)
    assert max_side_slip(params) == pytest.approx(
        math.atan(l_r * math.tan(params.delta_max) / params.L)
    )


def test_bicycle_longitudinal_dynamics_are_the_reference_ones() -> None:
    from plant_models.reference import make_integrator as reference_integrator

    bike, ref = bicycle_integrator(0.25), reference_integrator(0.25)
    xb = np.array(build_bicycle_plant().start_state(), dtype=float)
    xr = np.array([5.0, 1.0, 0.0, math.pi / 2])
    for k in range(120):  # 30 s: drive, then brake to rest, straight ahead
        u = _u(torque=0.5) if k < 80 else _u(brake=1.0)
        xb, xr = bike(xb, u), ref(xr, [*u[:5], math.pi / 2])
        assert xb[3] == pytest.approx(xr[2], abs=1e-8)
    assert xb[1] == pytest.approx(xr[1], abs=1e-7)  # the same distance up the plane
    assert xb[3] < 1e-3 < xr[1] - 1.0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("l_r", 0.7, "l_r must be <= L"),
        ("delta_max", math.pi / 2, "delta_max must be < pi/2"),
        ("m", -1.0, "m must be > 0"),
        ("L", math.nan, "L must be finite"),
    ],
)
def test_bicycle_params_are_validated(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=f"BicyclePlantParams.{message}"):
        BicyclePlantParams(**{field: value})


# ------------------------------------------------------------------ tyre physics


def _tyre_run(u: list[float], seconds: float, x0: np.ndarray | None = None, h: float = 0.01):
    plant = build_tyre_plant()
    step = tyre_integrator(h)
    x = np.array(plant.start_state() if x0 is None else x0, dtype=float)
    states, outs = [x.copy()], []
    for _ in range(int(round(seconds / h))):
        x = step(x, u)
        states.append(x.copy())
        outs.append(np.asarray(plant.out(x, u, plant.parameter_vector())).ravel())
    return np.array(states), np.array(outs)


def _slip(states: np.ndarray) -> np.ndarray:
    """Longitudinal slip of the front-left wheel while the robot drives along +y."""
    p = TyrePlantParams()
    u_long = states[:, 4]  # delta = pi/2, psi = 0: the wheels point along body +y (vy)
    return (states[:, 6] * p.r_w - u_long) / np.sqrt(u_long**2 + p.v_slip**2)


def test_tyre_wheels_slip_under_a_torque_step_and_settle() -> None:
    u = _u(torque=0.5, delta_cmd=math.pi / 2)
    states, _ = _tyre_run(u, 0.1, h=0.002)
    assert _slip(states)[1:].max() > 1e-3  # the wheels spin up ahead of the body
    states, outs = _tyre_run(u, 30.0, h=0.5)
    assert abs(_slip(states)[-1]) < 0.01  # and nearly roll at steady speed
    assert outs[-1, 3] == pytest.approx(terminal_speed(2.0) * -math.expm1(-30 / 10.0), rel=0.03)
    assert np.all(np.abs(states[:, 2]) < 1e-9)  # symmetric: the body does not yaw
    assert outs[-1, 4] == pytest.approx(math.pi / 2, abs=1e-6)  # course along +y


def test_tyre_traction_is_friction_limited() -> None:
    p = TyrePlantParams()
    states, outs = _tyre_run(_u(torque=20.0, delta_cmd=math.pi / 2), 0.5, h=0.002)
    accel = np.diff(outs[:, 3]) / 0.002
    assert accel.max() <= p.mu * p.g * 1.001  # four tyres at mu F_z each, at most
    assert states[-1, 6] * p.r_w > 2 * outs[-1, 3]  # the wheels spin far ahead


def test_tyre_turn_at_speed_drifts_where_the_kinematic_plant_does_not() -> None:
    plant = build_tyre_plant()
    x0 = np.array(plant.start_state(), dtype=float)
    x0[4] = 3.0  # vy: 3 m/s along +y (the wheels point that way)
    x0[6:10] = 3.0 / 0.1  # rolling wheels
    states, outs = _tyre_run(_u(torque=0.5, delta_cmd=math.pi / 2 + 0.6), 0.6, x0)
    delta = states[1:, 10]
    course = outs[:, 4]
    lag = delta - course  # the velocity trails the wheels: lateral slip
    assert lag.max() > 0.02
    assert np.all(lag > -1e-9)


def test_tyre_brake_never_reverses() -> None:
    plant = build_tyre_plant()
    x0 = np.array(plant.start_state(), dtype=float)
    x0[4], x0[6:10] = 1.0, 10.0
    states, outs = _tyre_run(_u(brake=5.0, delta_cmd=math.pi / 2), 3.0, x0)
    assert outs[-1, 3] == pytest.approx(0.0, abs=0.02)
    assert outs[:, 3].min() > -0.02 and states[:, 6:10].min() > -0.5


def test_tyre_params_are_validated() -> None:
    with pytest.raises(ValueError, match="TyrePlantParams.mu must be > 0"):
        TyrePlantParams(mu=0.0)
    assert TyrePlantParams().normal_load == pytest.approx(38.0 * 9.81 / 4)


# ------------------------------------------------------------------ FMUs


@pytest.mark.parametrize(
    ("name", "integrator"), [("bicycle", bicycle_integrator), ("tyre", tyre_integrator)]
)
def test_fmu_matches_direct_casadi_integration(plants, name, integrator) -> None:
    profile = input_profile(150)
    definition = plant_models.get_plant(name)
    step = integrator(H, rtol=1e-11, atol=1e-13)
    with Plant(plants[name].path, rtol=1e-9) as plant:
        plant.reset()
        fmu = _drive(plant, profile)
    x = np.array(definition.start_state(), dtype=float)
    direct = []
    for u in profile:
        x = step(x, u)
        direct.append(step.outputs(x, u))
    err = np.abs(fmu - np.array(direct)).max(axis=0)
    assert err.max() < 1e-5, dict(zip(contract.OUTPUTS, err, strict=True))
    assert np.ptp(fmu[:, 4]) > 0.5  # the profile turned the course


def test_pythonfmu_plant_matches_the_reference_fmu(plants) -> None:
    """Same equations, two exporters, two integrators (RK4 in the FMU vs CVode)."""
    profile = input_profile(180)
    with Plant(plants["reference"].path, rtol=1e-9) as ref, Plant(plants["cs2_robot"].path) as cs:
        ref.reset()
        cs.reset()
        a, b = _drive(ref, profile), _drive(cs, profile)
    assert cs.info.fmi_version == "2.0" and cs.info.kind == "CS"
    assert np.abs(a - b).max() < 1e-4
    assert a[:, 3].max() > 1.0  # it moved


def test_start_pose_convention(plants) -> None:
    """x0, y0, course0 reach each plant through its own start variables."""
    x0, y0, c0 = 3.0, 2.0, 1.0
    expect = {  # (psi, delta) at the start
        "reference": (0.0, c0),  # all-wheel steering: course0 -> delta0
        "tyre": (0.0, c0),
        "cs2_robot": (0.0, c0),
        "bicycle": (c0, 0.0),  # the body yaws: course0 is its start yaw
        "cs3_rover": (math.pi / 2, c0 - math.pi / 2),  # compass north, steering via mapping
    }
    for name, (psi, delta) in expect.items():
        with Plant(plants[name].path) as plant:
            out = plant.reset_pose(x0, y0, c0)
            rows = {r.name: r for r in plant.binding.rows if r.role == "start"}
        assert (out["x"], out["y"]) == (pytest.approx(x0), pytest.approx(y0)), name
        assert out["course"] == pytest.approx(c0), name
        assert (out["psi"], out["delta"]) == (pytest.approx(psi), pytest.approx(delta)), name
        assert out["v"] == 0.0, name
        route = rows["course0"]
        assert (route.variable, route.status) == {
            "bicycle": ("course0", "found"),
            "cs3_rover": ("steer0", "mapped"),
        }.get(name, ("delta0", "fallback")), name


@pytest.mark.parametrize("name", ["bicycle", "tyre", "cs2_robot"])
def test_speed_sensitivity_against_a_finite_difference(plants, name: str) -> None:
    drive = {n: 1.0 for n in contract.WHEEL_TORQUES}
    with Plant(plants[name].path, rtol=1e-10) as plant:
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        for _ in range(45):
            plant.step(H, drive | {"delta_cmd": 0.3 if name == "bicycle" else math.pi / 2})
        s = plant.speed_sensitivity(H)
        state = plant.get_state()
        v = []
        for du in (0.2, -0.2):
            plant.set_state(state)
            v.append(plant.step(H, {n: 1.0 + du / 4 for n in contract.WHEEL_TORQUES})["v"])
        plant.free_state(state)
        source = plant.sensitivity_source
    assert source == (
        "finite difference (FMU state)" if name == "cs2_robot" else "directional derivatives"
    )
    assert s == pytest.approx((v[0] - v[1]) / 0.4, rel=2e-3)
    # within a few per cent of the rigid robot's h / (r_w m_eff)
    assert s == pytest.approx(H / (0.1 * 40.0), rel=0.05)


def test_run_config_takes_an_explicit_mapping(plants, tmp_path: Path) -> None:
    import shutil

    bare = tmp_path / "rover.fmu"  # no sidecar beside this copy
    shutil.copy(plants["cs3_rover"].path, bare)
    config = RunConfig(seed=1, plant=bare, plant_map=plants["cs3_rover"].mapping, duration=1.0)
    result = run(config)
    assert result.error is None and len(result.log) == 30
    assert result.plant.mapping == str(plants["cs3_rover"].mapping)
    assert result.log["y"][-1] > result.log["y"][0]  # it drove up the plane


@pytest.mark.parametrize("name", ALTERNATIVES)
def test_gaavoid_run_on_each_alternative_plant(
    plants, name: str, tmp_path: Path, monkeypatch
) -> None:
    fake_figures(monkeypatch)  # the run on the plant is the subject, not the pictures
    out = tmp_path / name
    code = gaavoid(
        ["run", "--plant", str(plants[name].path), "--pid", "adaptive"]
        + ["--duration", "3", "--out", str(out)]
    )
    assert code == 0
    metrics = json.loads((out / "metrics_adaptive_pid.json").read_text())
    assert metrics["error"] is None and metrics["frames"] == 90
    log = RunLog.read_csv(out / "log_adaptive_pid.csv")
    assert log["y"][-1] > log["y"][0] + 1.0  # it headed up the plane
    assert np.all(np.isfinite(log["v"]))


@pytest.mark.slow
@pytest.mark.parametrize("name", ("reference", *ALTERNATIVES))
def test_controllers_reach_the_goal_on_every_plant(plants, name: str, tmp_path: Path) -> None:
    """The full paper scenario, seed 0, controllers unchanged: the goal is reached."""
    code = gaavoid(
        ["run", "--plant", str(plants[name].path), "--pid", "adaptive", "--out", str(tmp_path)]
    )
    metrics = json.loads((tmp_path / "metrics_adaptive_pid.json").read_text())
    assert code == 0 and metrics["error"] is None
    assert metrics["success"], f"{name}: no goal in {metrics['frames']} frames"
    assert metrics["travel_time"] < 20.0


def test_sweep_with_a_mapping_records_it(plants, tmp_path: Path) -> None:
    """``gaavoid sweep --plant FMU --map MAP``: the runs use it, sweep.json records it."""
    import shutil

    from gaavoid_cosim.experiments.sweep import ResultsFileError, SweepError, SweepSpec, run_sweep

    bare = tmp_path / "car.fmu"  # no sidecar: only --map makes it a plant
    shutil.copy(plants["rate_car"].path, bare)
    spec = SweepSpec.from_dict(
        {"sweep": {"name": "car"}, "base": {"duration": 0.5}, "grid": {"seed": [0, 1]}}
    )
    out = tmp_path / "sweep"
    mapping = plants["rate_car"].mapping
    results = run_sweep(spec, out, plant=bare, plant_map=mapping, progress=False)
    assert [r["status"] for r in results.rows] == ["ok", "ok"]
    meta = json.loads((out / "sweep.json").read_text())
    record = meta["plant_map"]
    assert record["path"] == str(Path(mapping).resolve())
    assert record["text"] == Path(mapping).read_text()
    assert len(record["sha256"]) == 64
    # a resume with another mapping (or none) is refused: it would be another plant
    other = tmp_path / "other.toml"
    other.write_text(Path(mapping).read_text().replace("rear_axle = 0.3", "rear_axle = 0.25"))
    with pytest.raises(ResultsFileError, match="was computed with mapping .*uses mapping"):
        run_sweep(spec, out, plant=bare, plant_map=other, resume=True, progress=False)
    with pytest.raises(SweepError, match="no such mapping file"):
        run_sweep(spec, tmp_path / "x", plant=bare, plant_map=tmp_path / "nope.toml")
    # the command line
    code = gaavoid(
        ["sweep", str(_grid(tmp_path)), "--plant", str(bare), "--map", str(mapping)]
        + ["--jobs", "1", "--out", str(tmp_path / "cli"), "--no-progress"]
    )
    assert code == 0
    assert json.loads((tmp_path / "cli" / "sweep.json").read_text())["plant_map"]["sha256"]


def _grid(where: Path) -> Path:
    path = where / "grid.toml"
    path.write_text('[sweep]\nname = "car"\n[base]\nduration = 0.5\n[grid]\nseed = [0]\n')
    return path
