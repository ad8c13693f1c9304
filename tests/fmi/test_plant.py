"""The plant adapter over fmpy: contract check, stepping, faults."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from gaavoid_cosim.bench.stepping import input_profile
from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.plant import (
    EXTRACT_PREFIX,
    ContractError,
    Plant,
    PlantError,
    PlantLoadError,
    PlantStepError,
    extraction_owner,
    reap_stale_extractions,
)

H = 1.0 / 30.0


def _rewrite(src: Path, dst: Path, edit) -> Path:
    """Copy an FMU, passing every member's bytes through ``edit(name, data)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = edit(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item, data)
    return dst


def _run_profile(plant: Plant, profile: np.ndarray) -> np.ndarray:
    plant.reset()
    rows = []
    for u in profile:
        out = plant.step(H, dict(zip(contract.INPUTS, u, strict=True)))
        rows.append([out["x"], out["y"], out["v"], out["delta"]])
    return np.array(rows)


def test_fmu_matches_direct_casadi_integration(reference_fmu: Path) -> None:
    """FMU through fmpy vs CasADi CVODES on the same definition: torque, braking, steering."""
    from plant_models.reference import make_integrator

    profile = input_profile(180)  # 6 s: drive with steering sweep, then brake to rest
    with Plant(reference_fmu, rtol=1e-9) as plant:
        fmu_states = _run_profile(plant, profile)
    step = make_integrator(H, rtol=1e-11, atol=1e-13)
    x = np.array([5.0, 1.0, 0.0, math.pi / 2])
    direct = []
    for u in profile:
        x = step(x, u)
        direct.append(x)
    err = np.abs(fmu_states - np.array(direct)).max(axis=0)
    assert err.max() < 1e-6, f"max |FMU - CasADi| per state (x, y, v, delta): {err}"
    # the profile really exercised the plant: it moved, turned and came to rest
    assert fmu_states[:, 2].max() > 1.0 and fmu_states[-1, 2] < 1e-3
    assert np.ptp(fmu_states[:, 3]) > 0.5


def test_repeated_runs_in_one_process_are_identical(reference_fmu: Path) -> None:
    profile = input_profile(60)
    with Plant(reference_fmu) as plant:
        first = _run_profile(plant, profile)
        second = _run_profile(plant, profile)
    with Plant(reference_fmu) as other:
        third = _run_profile(other, profile)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, third)


def test_start_values_and_outputs(reference_fmu: Path) -> None:
    with Plant(reference_fmu) as plant:
        out = plant.reset({"x0": 2.0, "y0": 3.0, "delta0": 0.25})
        assert (out["x"], out["y"], out["delta"], out["course"]) == (2.0, 3.0, 0.25, 0.25)
        assert out["psi"] == 0.0 and out["v"] == 0.0
        with pytest.raises(PlantError, match="no variables named nope"):
            plant.reset({"nope": 1.0})


def test_speed_sensitivity_matches_parameters(reference_fmu: Path) -> None:
    """dv/du over one frame from directional derivatives vs the parameters' ZOH formula."""
    from plant_models.reference import ReferencePlantParams

    p = ReferencePlantParams()
    m_eff = p.m + 4 * p.J_w / p.r_w**2
    with Plant(reference_fmu) as plant:
        plant.reset({"v0": 2.0})
        s = plant.speed_sensitivity(H)
        assert plant.sensitivity_source == "directional derivatives"
    # at 2 m/s tanh(v/v_eps) is saturated: a = -b_v/m_eff, b = 1/(r_w m_eff)
    a, b = -p.b_v / m_eff, 1.0 / (p.r_w * m_eff)
    assert s == pytest.approx(b * math.expm1(a * H) / a, rel=1e-6)
    # and a finite difference of the FMU itself agrees
    with Plant(reference_fmu, rtol=1e-10) as plant:
        du = 0.4
        plant.reset({"v0": 2.0})
        v0 = plant.step(H, {n: 0.0 for n in contract.WHEEL_TORQUES})["v"]
        plant.reset({"v0": 2.0})
        v1 = plant.step(H, {n: du / 4 for n in contract.WHEEL_TORQUES})["v"]
    assert (v1 - v0) / du == pytest.approx(s, rel=1e-4)


def test_state_save_restore_through_adapter(reference_fmu: Path) -> None:
    inputs = {"tau_fl": 1.0, "tau_fr": 1.0, "tau_rl": 1.0, "tau_rr": 1.0, "delta_cmd": 0.3}
    with Plant(reference_fmu) as plant:
        plant.reset()
        for _ in range(10):
            plant.step(H, inputs)
        saved = plant.get_state()
        ahead = [plant.step(H, inputs) for _ in range(10)]
        plant.set_state(saved)
        again = [plant.step(H, inputs) for _ in range(10)]
        plant.free_state(saved)
    assert ahead == again


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_one_clear_error(reference_fmu: Path, value: float) -> None:
    with Plant(reference_fmu) as plant:
        plant.reset()
        with pytest.raises(PlantStepError, match=r"input tau_rl is (nan|inf|-inf)"):
            plant.step(H, {"tau_rl": value})
        # the instance is still usable afterwards
        assert plant.step(H, {"tau_rl": 0.0})["v"] == 0.0


def test_unknown_input_name(reference_fmu: Path) -> None:
    with Plant(reference_fmu) as plant:
        plant.reset()
        with pytest.raises(PlantStepError, match="'tau_front' is not a contract input"):
            plant.step(H, {"tau_front": 1.0})


def test_step_before_reset(reference_fmu: Path) -> None:
    with Plant(reference_fmu) as plant:
        with pytest.raises(PlantError, match="call reset"):
            plant.step(H)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(PlantLoadError, match="no such FMU file"):
        Plant(tmp_path / "absent.fmu")


def test_not_a_zip(tmp_path: Path) -> None:
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"this is not an FMU")
    with pytest.raises(PlantLoadError, match="not a zip archive"):
        Plant(bad)


def test_zip_without_model_description(tmp_path: Path, reference_fmu: Path) -> None:
    bad = _rewrite(
        reference_fmu,
        tmp_path / "nomd.fmu",
        lambda n, d: None if n == "modelDescription.xml" else d,
    )
    with pytest.raises(PlantLoadError, match="no modelDescription.xml"):
        Plant(bad)


def test_malformed_model_description(tmp_path: Path, reference_fmu: Path) -> None:
    bad = _rewrite(
        reference_fmu,
        tmp_path / "broken.fmu",
        lambda n, d: d[: len(d) // 2] if n == "modelDescription.xml" else d,
    )
    with pytest.raises(PlantLoadError, match="invalid modelDescription.xml"):
        Plant(bad)


def test_no_binary_for_this_platform(tmp_path: Path, reference_fmu: Path) -> None:
    bad = _rewrite(
        reference_fmu,
        tmp_path / "nobin.fmu",
        lambda n, d: None if n.startswith("binaries/") else d,
    )
    with pytest.raises(PlantLoadError, match="no binary for this platform"):
        Plant(bad)


def test_contract_mismatch_names_every_variable(tmp_path: Path, reference_fmu: Path) -> None:
    def edit(name: str, data: bytes) -> bytes:
        if name != "modelDescription.xml":
            return data
        text = data.decode()
        text = text.replace('name="tau_brake"', 'name="brake_torque"')
        text = text.replace('name="course"', 'name="heading"')
        return text.encode()

    bad = _rewrite(reference_fmu, tmp_path / "renamed.fmu", edit)
    with pytest.raises(ContractError) as info:
        Plant(bad)
    problems = info.value.problems
    assert any(p.startswith("tau_brake: missing") for p in problems)
    assert any(p.startswith("course: missing") for p in problems)
    assert len(problems) == 2


def test_wrong_unit_is_named(tmp_path: Path, reference_fmu: Path) -> None:
    def edit(name: str, data: bytes) -> bytes:
        if name != "modelDescription.xml":
            return data
        text = data.decode()
        start = text.index('name="delta_cmd"')
        end = text.index(">", start)
        tag = text[start:end].replace('unit="rad"', 'unit="deg"')
        text = text[:start] + tag + text[end:]
        text = text.replace(
            '<Unit name="rad">',
            '<Unit name="deg"><BaseUnit rad="1" factor="0.0174532925199433"/></Unit>'
            '<Unit name="rad">',
        )
        return text.encode()

    bad = _rewrite(reference_fmu, tmp_path / "deg.fmu", edit)
    with pytest.raises(ContractError, match=r"delta_cmd: unit is 'deg', contract says 'rad'"):
        Plant(bad)


def test_an_fmu_is_unpacked_once_per_process_and_removed_by_its_last_user(
    tmp_path: Path, reference_fmu: Path
) -> None:
    fmu = tmp_path / "once.fmu"  # a path of its own: no other plant of this process shares it
    shutil.copy(reference_fmu, fmu)
    first, second = Plant(fmu), Plant(fmu)
    where = Path(first._unzip_dir)
    assert second._unzip_dir == first._unzip_dir and where.is_dir()
    assert extraction_owner(where) == os.getpid()
    first.close()
    assert where.is_dir()  # the second plant still uses it
    second.close()
    assert not where.exists()


def test_folders_left_by_dead_processes_are_reaped(tmp_path: Path) -> None:
    """A process killed inside an FMU cannot clean up; the next extraction does it for it."""
    proc = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    dead = int(proc.stdout)  # that process has ended
    stale = tmp_path / f"{EXTRACT_PREFIX}p{dead}-abcd"
    mine = tmp_path / f"{EXTRACT_PREFIX}p{os.getpid()}-abcd"
    other = tmp_path / f"{EXTRACT_PREFIX}something"  # not named by this scheme: left alone
    for folder in (stale, mine, other):
        (folder / "binaries").mkdir(parents=True)
    assert reap_stale_extractions(tmp_path) == [stale]
    assert not stale.exists() and mine.is_dir() and other.is_dir()


def test_unit_aliases() -> None:
    assert contract.unit_matches("N.m", "Nm")
    assert contract.unit_matches("m/s", None)
    assert not contract.unit_matches("rad", "deg")


def test_copy_of_fmu_loads(tmp_path: Path, reference_fmu: Path) -> None:
    copy = tmp_path / "copy.fmu"
    shutil.copy(reference_fmu, copy)
    with Plant(copy) as plant:  # both interfaces are built; CoSimulation is the default
        assert plant.info.kind == "CS" and plant.info.fmi_version == "3.0"
    with Plant(copy, kind="ME") as plant:
        assert plant.info.kind == "ME"


def test_name_based_derivatives(reference_fmu: Path) -> None:
    """The public derivative API agrees with the plant's parameters."""
    from plant_models.reference import ReferencePlantParams

    p = ReferencePlantParams()
    m_eff = p.m + 4 * p.J_w / p.r_w**2
    with Plant(reference_fmu) as plant:
        plant.reset({"v0": 2.0})
        der_v = plant.derivative_name("v")
        plant.set_inputs({"tau_fl": 1.0})
        (dv,) = plant.read([der_v])
        (b,) = plant.directional_derivative([der_v], ["tau_fl"], [1.0])
        with pytest.raises(PlantError, match="no variable named 'nope'"):
            plant.read(["nope"])
        with pytest.raises(PlantError, match="no derivative of 'tau_fl'"):
            plant.derivative_name("tau_fl")
    assert b == pytest.approx(1.0 / (p.r_w * m_eff), rel=1e-12)
    rolling = p.c_rr * p.m * p.g * math.tanh(2.0 / p.v_eps)
    assert dv == pytest.approx((1.0 / p.r_w - rolling - p.b_v * 2.0) / m_eff, rel=1e-12)


def test_a_freed_instance_leaves_the_binary_of_an_own_fmu_for_the_next(
    tmp_path: Path, reference_fmu: Path
) -> None:
    """A reset reuses the loaded binary and starts afresh; the last user unloads it."""
    from gaavoid_cosim.fmi import plant as plant_module

    fmu = tmp_path / "reuse.fmu"  # a path of its own: no other plant of this process shares it
    shutil.copy(reference_fmu, fmu)
    profile = input_profile(30)
    with Plant(fmu) as plant, Plant(fmu) as other:
        assert plant._reuse_binary  # built by plant_models.export
        runs, binaries = [], []
        for _ in range(3):
            runs.append(_run_profile(plant, profile))  # each run resets the plant
            binaries.append(plant._fmu)
        assert binaries[1] is binaries[0] and binaries[2] is binaries[0]
        np.testing.assert_array_equal(runs[0], runs[1])
        np.testing.assert_array_equal(runs[0], runs[2])
        # two plants at once: each has its own binary object (an instance each)
        np.testing.assert_array_equal(_run_profile(other, profile), runs[0])
        assert other._fmu is not plant._fmu
        where = Path(plant._unzip_dir)
    assert not where.exists()  # the last user removed the unpacked files ...
    idle = [k for k, v in plant_module._IDLE_BINARIES.items() if k[0] == str(where) and v]
    assert idle == []  # ... and unloaded the binaries kept for the next instance


def test_a_foreign_fmu_unloads_its_binary_with_its_instance(
    tmp_path: Path, reference_fmu: Path
) -> None:
    def edit(name: str, data: bytes) -> bytes:
        if name != "modelDescription.xml":
            return data
        return data.replace(b"+ plant_models.export", b"+ another exporter")

    foreign = _rewrite(reference_fmu, tmp_path / "foreign.fmu", edit)
    with Plant(foreign) as plant:
        assert not plant._reuse_binary
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        first = plant._fmu
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        assert plant._fmu is not first
        where = Path(plant._unzip_dir)
    assert not where.exists()  # its last user removed the unpacked files
