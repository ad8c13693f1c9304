"""FMU export of the reference plant: validators, one test per repair, determinism.

The FMU is built once per module into a temporary directory.  Calls that used
to crash the process (reading ``time``, bad value references) run in a
subprocess, so a regression fails one test instead of the whole session.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from plant_models import export, get_plant
from plant_models.export import FmuBuildError, build_fmu
from plant_models.reference import make_integrator

TIME_VR = 4294967295
INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
STATES = ("x", "y", "v", "delta")


@pytest.fixture(scope="module")
def fmu(reference_fmu: Path) -> Path:
    """The run's reference FMU (built with ``force=True`` once per run, conftest.py)."""
    return reference_fmu


@pytest.fixture(scope="module")
def md(fmu: Path):
    return read_model_description(str(fmu))


@pytest.fixture(scope="module")
def vr(md) -> dict[str, int]:
    return {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture
def model(fmu: Path, md, tmp_path: Path) -> Iterator[FMU3Model]:
    """An instantiated (not yet initialised) FMU."""
    m = FMU3Model(
        guid=md.guid,
        unzipDirectory=extract(str(fmu), str(tmp_path / "unzip")),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="test",
    )
    m.instantiate()
    yield m
    m.freeInstance()


def _initialise(m: FMU3Model, start: dict[int, float] | None = None) -> None:
    if start:
        m.setFloat64(list(start), list(start.values()))
    m.enterInitializationMode(startTime=0.0)
    m.exitInitializationMode()
    m.enterContinuousTimeMode()


def _rk4(m: FMU3Model, t: float, h: float, n: int = 4) -> float:
    """One RK4 step through the FMI calls; returns the new time."""
    x = (ctypes.c_double * n)()
    dx = (ctypes.c_double * n)()
    m.getContinuousStates(x, n)
    x0 = np.array(x)

    def f(tt: float, xx: np.ndarray) -> np.ndarray:
        m.setTime(tt)
        m.setContinuousStates((ctypes.c_double * n)(*xx), n)
        m.getContinuousStateDerivatives(dx, n)
        return np.array(dx)

    k1 = f(t, x0)
    k2 = f(t + h / 2, x0 + h / 2 * k1)
    k3 = f(t + h / 2, x0 + h / 2 * k2)
    k4 = f(t + h, x0 + h * k3)
    x1 = x0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    m.setTime(t + h)
    m.setContinuousStates((ctypes.c_double * n)(*x1), n)
    m.completedIntegratorStep()
    return t + h


def _run_in_subprocess(fmu: Path, body: str) -> subprocess.CompletedProcess[str]:
    prelude = f"""
        import sys
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Model
        md = read_model_description({str(fmu)!r})
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        m = FMU3Model(guid=md.guid, unzipDirectory=extract({str(fmu)!r}),
                      modelIdentifier="reference", instanceName="sub")
        m.instantiate()
        m.enterInitializationMode(startTime=0.0)
        m.exitInitializationMode()
        m.enterContinuousTimeMode()
    """
    code = textwrap.dedent(prelude) + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


# ----------------------------------------------------------------------------- validators


@pytest.mark.slow
def test_fmpy_validate_fmu_reports_no_problem(fmu: Path) -> None:
    assert validate_fmu(str(fmu)) == []


from support.tools import fmutool as _fmutool  # noqa: E402


@pytest.mark.slow
def test_fmutool_check_reports_no_error(fmu: Path) -> None:
    proc = subprocess.run(
        [_fmutool(), "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120
    )
    log = proc.stdout + proc.stderr
    # fmutool signals a failed check by a non-zero exit code and ERROR/FATAL log lines.
    assert proc.returncode == 0, log
    assert not re.search(r"\b(ERROR|FATAL|CRITICAL)\b", log), log
    assert "This FMU seems to be compliant with FMI-3.0." in log
    assert "No semantic error against the FMI-3 standard." in log


@pytest.mark.slow
def test_fmutool_check_detects_a_broken_fmu(fmu: Path, tmp_path: Path) -> None:
    """The assertion above can fail: a broken model description is reported."""
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'causality="input"', b'causality="inputs"', 1)
            dst.writestr(item, data)
    proc = subprocess.run(
        [_fmutool(), "-input", str(broken), "-check"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0
    assert "ERROR" in proc.stdout + proc.stderr


# ----------------------------------------------------------------------------- XML repairs


def test_no_illegal_assign_names(fmu: Path, md) -> None:
    names = [v.name for v in md.modelVariables]
    assert not [n for n in names if "__assign__" in n]
    assert md.variableNamingConvention == "structured"
    legal = re.compile(r"^(time|[A-Za-z_][A-Za-z0-9_]*|der\([A-Za-z_][A-Za-z0-9_]*\))$")
    assert all(legal.match(n) for n in names), names


def test_states_have_exact_start_equal_to_parameter_defaults(md) -> None:
    plant = get_plant("reference")
    by_name = {v.name: v for v in md.modelVariables}
    for s in plant.states:
        var, par = by_name[s.name], by_name[s.start_parameter]
        assert var.initial == "exact"
        assert float(var.start) == float(par.start)
        assert par.variability == "fixed"
    # Full precision (CasADi wrote 6 digits): pi/2 round-trips exactly.
    assert float(by_name["delta"].start) == math.pi / 2
    assert float(by_name["w_max"].start) == math.pi / 2


def test_initial_unknowns_are_complete(md, vr) -> None:
    names = {v.valueReference: v.name for v in md.modelVariables}
    iu = {names[u.variable.valueReference]: u for u in md.initialUnknowns}
    assert set(iu) == {"psi", "course", "der(x)", "der(y)", "der(v)", "der(delta)"}
    # Initialisation dependencies include the parameters (here psi0 for course).
    deps = {n: {d.name for d in (u.dependencies or [])} for n, u in iu.items()}
    assert deps["course"] == {"delta", "psi0"}
    assert {"m", "r_w", "tau_fl", "v"} <= deps["der(v)"]


def test_units_are_defined(md) -> None:
    defined = {u.name for u in md.unitDefinitions}
    used = {v.unit for v in md.modelVariables if v.unit}
    assert used and used <= defined
    units = {v.name: v.unit for v in md.modelVariables}
    assert {n: units[n] for n in INPUTS} == dict.fromkeys(INPUTS[:5], "N.m") | {"delta_cmd": "rad"}
    assert {n: units[n] for n in ("x", "y", "psi", "v", "course", "delta")} == {
        "x": "m",
        "y": "m",
        "psi": "rad",
        "v": "m/s",
        "course": "rad",
        "delta": "rad",
    }


def test_contract_causalities(md) -> None:
    caus = {v.name: v.causality for v in md.modelVariables}
    assert all(caus[n] == "input" for n in INPUTS)
    assert all(caus[n] == "output" for n in ("x", "y", "psi", "v", "course", "delta"))


def test_header_is_deterministic_and_capabilities_declared(fmu: Path, md) -> None:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        build = zf.read("sources/buildDescription.xml").decode()
        names = set(zf.namelist())
    assert "generationDateAndTime" not in root.attrib
    assert re.fullmatch(r"\{[0-9a-f]{8}(-[0-9a-f]{4}){3}-[0-9a-f]{12}\}", md.guid)
    me = root.find("ModelExchange")
    assert me.get("canGetAndSetFMUState") == "true"
    assert me.get("canSerializeFMUState") == "true"
    assert me.get("providesDirectionalDerivatives") == "true"
    listed = set(re.findall(r'<SourceFile name="([^"]+)"/>', build))
    assert listed == {"reference.c", "reference_wrap.c"}
    assert {f"sources/{n}" for n in listed} <= names


# ----------------------------------------------------------------------------- C repairs


def test_reading_time_returns_time(fmu: Path) -> None:
    proc = _run_in_subprocess(
        fmu,
        f"""
        m.setTime(1.25)
        print(repr(m.getFloat64([{TIME_VR}])[0]))
        print(repr(m.getFloat64([vr["x"], {TIME_VR}])[1]))
        """,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1.25", "1.25"]


def test_bad_value_references_are_errors_not_crashes(fmu: Path) -> None:
    proc = _run_in_subprocess(
        fmu,
        f"""
        def status(call):
            try:
                call()
                return "ok"
            except Exception as exc:
                return "error" if "status 3" in str(exc) else "other:" + str(exc)
        print("RESULT", status(lambda: m.getFloat64([100000])))
        print("RESULT", status(lambda: m.getFloat64([0])))
        print("RESULT", status(lambda: m.setFloat64([100000], [1.0])))
        print("RESULT", status(lambda: m.setFloat64([{TIME_VR}], [1.0])))
        print("RESULT", status(lambda: m.setFloat64([vr["course"]], [1.0])))
        dd = m.getDirectionalDerivative
        print("RESULT", status(lambda: dd([vr["der(v)"]], [{TIME_VR}], [1.0])))
        print("RESULT", status(lambda: dd([100000], [vr["tau_fl"]], [1.0])))
        print("RESULT", status(lambda: m.getFloat64([vr["x"]])))
        """,
    )
    assert proc.returncode == 0, proc.stderr
    results = [ln.split()[1] for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert results == ["error"] * 7 + ["ok"]
    # Each error is explained through the importer's logger.
    assert "is not a value reference of a model variable" in proc.stdout
    assert "time (4294967295) cannot be set" in proc.stdout


def test_fixed_start_parameters_set_states_only_before_initialisation(model, vr) -> None:
    assert model.getFloat64([vr["x"]]) == [5.0]
    model.setFloat64([vr["x0"], vr["delta0"]], [2.0, 0.25])
    assert model.getFloat64([vr["x"], vr["delta"]]) == [2.0, 0.25]
    model.setFloat64([vr["y"]], [3.0])  # setting the state itself works too
    _initialise(model)
    assert model.getFloat64([vr["x"], vr["y"], vr["delta"]]) == [2.0, 3.0, 0.25]
    with pytest.raises(Exception, match="status 3"):
        model.setFloat64([vr["x0"]], [1.0])
    assert model.getFloat64([vr["x"]]) == [2.0]


def test_zero_event_indicators_return_ok(model) -> None:
    _initialise(model)
    status = model.dll.fmi3GetEventIndicators(model.component, None, ctypes.c_size_t(0))
    assert status == 0  # fmi3OK


def test_completed_integrator_step_sets_its_flags(model) -> None:
    _initialise(model)
    enter, terminate = ctypes.c_bool(True), ctypes.c_bool(True)
    status = model.dll.fmi3CompletedIntegratorStep(
        model.component, ctypes.c_bool(True), ctypes.byref(enter), ctypes.byref(terminate)
    )
    assert status == 0
    assert (enter.value, terminate.value) == (False, False)


def test_unsupported_calls_return_error_not_fatal(model, vr) -> None:
    n = ctypes.c_size_t()
    f = model.dll.fmi3GetNumberOfVariableDependencies
    assert f(model.component, ctypes.c_uint32(vr["v"]), ctypes.byref(n)) == 3  # fmi3Error
    assert model.dll.fmi3EnterConfigurationMode(model.component) == 3


def test_wrong_instantiation_token_is_refused(fmu: Path, md, tmp_path: Path) -> None:
    m = FMU3Model(
        guid="{00000000-0000-0000-0000-000000000000}",
        unzipDirectory=extract(str(fmu), str(tmp_path / "u")),
        modelIdentifier="reference",
        instanceName="bad",
    )
    with pytest.raises(Exception, match="[Ff]ailed to instantiate"):
        m.instantiate()


def test_euler_solver_runs(fmu: Path) -> None:
    res = simulate_fmu(
        str(fmu),
        solver="Euler",
        step_size=1e-3,
        stop_time=1.0,
        output_interval=0.1,
        start_values={"tau_fl": 0.5, "tau_fr": 0.5, "tau_rl": 0.5, "tau_rr": 0.5},
    )
    assert res["time"][-1] == pytest.approx(1.0)
    assert 0.0 < res["v"][-1] < 3.6
    assert res["delta"][-1] < 0.1  # steered from pi/2 towards delta_cmd = 0 in 1 s


def test_fmu_state_restore_reproduces_trajectory(model, vr) -> None:
    u = [vr[n] for n in INPUTS]
    s_vr = [vr[n] for n in STATES]
    _initialise(model)
    model.setFloat64(u, [0.6, 0.6, 0.5, 0.5, 0.0, 0.4])
    t = 0.0
    for _ in range(10):
        t = _rk4(model, t, 1 / 30)
    saved = model.getFMUState()
    dd_before = model.getDirectionalDerivative([vr["der(x)"]], [vr["delta"]], [1.0])

    def run(t0: float) -> list[list[float]]:
        model.setFloat64(u, [1.0, 1.0, 1.0, 1.0, 0.2, -0.3])
        out, tt = [], t0
        for _ in range(20):
            tt = _rk4(model, tt, 1 / 30)
            out.append(model.getFloat64(s_vr + [TIME_VR]))
        return out

    first = run(t)
    # After a run the inputs differ; restoring must bring inputs, states and time back.
    model.setFMUState(saved)
    assert model.getFloat64([TIME_VR])[0] == pytest.approx(t, abs=0)
    assert model.getFloat64(u) == [0.6, 0.6, 0.5, 0.5, 0.0, 0.4]
    assert model.getDirectionalDerivative([vr["der(x)"]], [vr["delta"]], [1.0]) == dd_before
    second = run(t)
    assert second == first
    # Serialised round trip.
    blob = model.serializeFMUState(saved)
    restored = model.deserializeFMUState(blob)
    model.setFMUState(restored)
    assert run(t) == first
    model.freeFMUState(restored)
    model.freeFMUState(saved)
    assert not saved  # FreeFMUState nulls the pointer
    with pytest.raises(Exception, match="status 3"):
        model.deserializeFMUState(blob[:-1])


def test_directional_derivatives_match_casadi(model, vr) -> None:
    plant = get_plant("reference")
    x = [1.0, 2.0, 1.5, 0.7]
    u = [0.4, 0.5, 0.6, 0.7, 0.3, -0.2]
    _initialise(model)
    model.setContinuousStates((ctypes.c_double * 4)(*x), 4)
    model.setFloat64([vr[n] for n in INPUTS], u)
    xs, us = ca.MX.sym("x", 4), ca.MX.sym("u", 6)
    p = plant.parameter_vector()
    jac = ca.Function("j", [xs, us], [ca.jacobian(plant.ode(xs, us, p), ca.vertcat(xs, us))])
    expected = np.asarray(jac(x, u))
    unknowns = [vr[f"der({s})"] for s in STATES]
    for j, known in enumerate(STATES + INPUTS):
        got = model.getDirectionalDerivative(unknowns, [vr[known]], [1.0])
        np.testing.assert_allclose(got, expected[:, j], rtol=1e-12, atol=1e-12, err_msg=known)
    # Adjoint: one reverse sweep per unknown gives a row of the Jacobian.
    knowns = [vr[n] for n in STATES + INPUTS]
    for i, name in enumerate(STATES):
        row = model.getAdjointDerivative([vr[f"der({name})"]], knowns, [1.0], len(knowns))
        np.testing.assert_allclose(row, expected[i, :], rtol=1e-12, atol=1e-12, err_msg=name)
    # The speed sensitivity the adapter uses: d(der v)/d(tau_fl) = 1 / (r_w m_eff).
    dv = model.getDirectionalDerivative([vr["der(v)"]], [vr["tau_fl"]], [1.0])
    assert dv == [pytest.approx(1 / (0.1 * 40.0), rel=1e-12)]


def test_fmu_agrees_with_direct_casadi_integration(fmu: Path) -> None:
    u = dict(zip(INPUTS, [0.6, 0.5, 0.55, 0.45, 0.0, 0.3], strict=True))
    res = simulate_fmu(
        str(fmu),
        solver="CVode",
        relative_tolerance=1e-11,
        stop_time=2.0,
        output_interval=0.5,
        start_values=u,
    )
    step = make_integrator(2.0)
    plant = get_plant("reference")
    direct = step(plant.start_state(), list(u.values()))
    assert res["time"][-1] == pytest.approx(2.0)
    fmu_final = [res[n][-1] for n in STATES]
    np.testing.assert_allclose(fmu_final, direct, rtol=0, atol=1e-6)
    y = step.outputs(direct, list(u.values()))
    assert res["course"][-1] == pytest.approx(y[4], abs=1e-6)
    assert res["psi"][-1] == 0.0


# ----------------------------------------------------------------------------- build behaviour


@pytest.mark.slow
def test_build_is_deterministic(fmu: Path, tmp_path: Path) -> None:
    a = build_fmu("reference", tmp_path / "a", force=True)
    b = build_fmu("reference", tmp_path / "b", force=True)
    assert a.read_bytes() == b.read_bytes() == fmu.read_bytes()
    with zipfile.ZipFile(a) as zf:
        infos = zf.infolist()
    assert [i.filename for i in infos] == sorted(i.filename for i in infos)
    assert {i.date_time for i in infos} == {(1980, 1, 1, 0, 0, 0)}
    # Only the FMU is left behind.
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["reference.fmu"]


@pytest.mark.slow
def test_skip_when_fresh(tmp_path: Path) -> None:
    path = build_fmu("reference", tmp_path)
    newest_source = max(p.stat().st_mtime for p in export._source_files())
    fresh = newest_source + 100.0
    os.utime(path, (fresh, fresh))
    assert build_fmu("reference", tmp_path) == path
    assert path.stat().st_mtime == fresh  # skipped: not rewritten
    build_fmu("reference", tmp_path, force=True)
    assert path.stat().st_mtime != fresh  # force rebuilds
    os.utime(path, (0.0, 0.0))  # older than the sources: stale
    build_fmu("reference", tmp_path)
    assert path.stat().st_mtime > newest_source


def test_default_out_dir_is_repo_fmu() -> None:
    assert export.default_out_dir() == Path(export.__file__).resolve().parents[1] / "fmu"


def test_missing_compiler_is_one_clear_error(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("CC", "no-such-c-compiler")
    with pytest.raises(FmuBuildError, match="no C compiler: 'no-such-c-compiler'"):
        build_fmu("reference", tmp_path, force=True)
    assert list(tmp_path.iterdir()) == []


def test_compile_failure_is_one_clear_error(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    with pytest.raises(FmuBuildError, match="compiling reference.c, reference_wrap.c failed"):
        build_fmu("reference", tmp_path, force=True)
    assert list(tmp_path.iterdir()) == []


def test_unknown_plant_is_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown plant"):
        build_fmu("no-such-plant", tmp_path)


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory):
    plant = get_plant("reference")
    gen = export._export(plant, tmp_path_factory.mktemp("gen") / "export")
    return plant, gen, export._Layout.from_generated(plant, gen)


def test_repairs_apply_to_untouched_export(generated) -> None:
    plant, gen, layout = generated
    assert "__assign__" not in export._repair_model_description(plant, gen, layout)
    assert "pm_fmu_state" in export._repair_wrapper(plant, gen, layout)


@pytest.mark.parametrize(
    ("field", "old", "new", "message"),
    [
        ("wrap_c", "  // Not implemented\n  return fmi3Fatal;\n}\nFMI3_Export fmi3Status "
         "fmi3SetFMUState", "  return fmi3Fatal;\n}\nFMI3_Export fmi3Status fmi3SetFMUState",
         "repair 'fmi3GetFMUState'"),
        ("wrap_c", "  double w[SZ_W];\n} casadi_fmi_memory;", "} casadi_fmi_memory;",
         "repair 'memory struct'"),
        ("wrap_c", "  // No zero crossings\n  return fmi3Fatal;", "  return fmi3Fatal;",
         "fmi3GetEventIndicators: edit"),
        ("model_description", "__assign__der(", "__assign__der_", "repair 'names'"),
        ("model_description", "<ModelVariables>", "<UnitDefinitions/><ModelVariables>",
         "repair 'units'"),
        ("model_description", 'initial="exact" name="v" start="0"', 'initial="calculated" name="v"',
         "repair 'state start'"),
    ],
)  # fmt: skip
def test_repairs_fail_loudly_on_unexpected_code(generated, field, old, new, message) -> None:
    plant, gen, layout = generated
    text = getattr(gen, field)
    assert old in text
    tampered = dataclasses.replace(gen, **{field: text.replace(old, new)})
    layout = export._Layout.from_generated(plant, tampered)
    with pytest.raises(FmuBuildError, match=re.escape(message)):
        export._repair_model_description(plant, tampered, layout)
        export._repair_wrapper(plant, tampered, layout)
