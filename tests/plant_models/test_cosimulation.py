"""The CoSimulation interface of the built FMUs: declared, validated, safe, and in agreement.

Every plant of ``plant_models`` is built with both FMI 3.0 interfaces.  Its
``fmi3DoStep`` integrates the model's CasADi-generated equations with an
embedded Dormand-Prince 5(4) method; here it is checked against Model Exchange
stepped by CVODES at a tight tolerance and against direct CasADi integration
(two independent references), on 30 s input profiles held per frame.
"""

from __future__ import annotations

import ctypes
import math
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu
from support.builds import catalogue

from gaavoid_cosim.core import contract
from gaavoid_cosim.fmi.plant import Plant
from plant_models import PLANTS, get_plant
from plant_models.export import COSIMULATION_ATTRIBUTES
from plant_models.reference import make_integrator

H = 1.0 / 30.0
FRAMES = 900  # 30 s


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every plant of ``plant_models``, as the catalogue built it for this run."""
    return {name: entry.path for name, entry in catalogue(tmp_path_factory, tuple(PLANTS)).items()}


# ----------------------------------------------------------------------------- input profiles


def _profile(name: str, start_course: float = math.pi / 2) -> np.ndarray:
    """A 30 s profile, shape (FRAMES, 6) in contract input order, held per frame."""
    t = np.arange(FRAMES) * H
    u = np.zeros((FRAMES, len(contract.INPUTS)))
    u[:, 5] = start_course
    if name == "torque steps":  # total torque steps every 2 s, the steering sweeping slowly
        levels = np.array([0.0, 8.0, 20.0, 4.0, 12.0, 0.0, 16.0, 2.0])
        u[:, :4] = levels[(t // 2.0).astype(int) % len(levels)][:, None] / 4
        u[:, 5] = start_course + 0.4 * np.sin(0.5 * t)
    elif name == "braking to rest":  # drive 6 s, then brake hard and hold it
        u[t < 6.0, :4] = 5.0
        u[t >= 6.0, 4] = 5.0
    elif name == "full-lock steering":  # steering command jumping between +-90 deg
        u[:, :4] = 2.0
        u[:, 5] = start_course + np.where((t // 3.0) % 2 == 0, math.pi / 2, -math.pi / 2)
    elif name == "reversal":  # forward, backward, forward again
        u[:, :4] = np.where(t < 8.0, 4.0, np.where(t < 18.0, -4.0, 4.0))[:, None]
        u[:, 5] = start_course + 0.3 * np.sin(0.3 * t)
    else:  # pragma: no cover - a typo in a test
        raise ValueError(name)
    return u


PROFILES = ("torque steps", "braking to rest", "full-lock steering", "reversal")


def _run(path: Path, kind: str, profile: np.ndarray, rtol: float = 1e-6) -> np.ndarray:
    """The outputs (x, y, v, course) after every frame, shape (FRAMES, 4)."""
    names = list(contract.INPUTS)
    out = np.empty((len(profile), 4))
    with Plant(path, kind=kind, rtol=rtol) as plant:
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        for k, u in enumerate(profile):
            y = plant.step(H, dict(zip(names, u, strict=True)))
            out[k] = (y["x"], y["y"], y["v"], y["course"])
    return out


def _agreement_cases() -> list:
    # CVODES at rtol 1e-12 costs milliseconds a frame: one case runs in the quick
    # suite, the others are slow-marked (and run in CI).
    return [
        pytest.param(
            name,
            profile,
            marks=() if (name, profile) == ("reference", "torque steps") else pytest.mark.slow,
        )
        for name in sorted(PLANTS)
        for profile in PROFILES
    ]


# ----------------------------------------------------------------------------- declared and valid


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_both_interfaces_are_declared(fmus: dict[str, Path], name: str) -> None:
    with zipfile.ZipFile(fmus[name]) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    me, cs = root.find("ModelExchange"), root.find("CoSimulation")
    assert me is not None and cs is not None
    assert cs.get("modelIdentifier") == me.get("modelIdentifier") == name
    assert {k: cs.get(k) for k in COSIMULATION_ATTRIBUTES} == COSIMULATION_ATTRIBUTES
    # the schema's order: the interfaces first, then the unit definitions
    tags = [el.tag for el in root]
    assert tags.index("ModelExchange") < tags.index("CoSimulation") < tags.index("UnitDefinitions")
    md = read_model_description(str(fmus[name]))
    assert md.coSimulation.canGetAndSetFMUstate and md.modelExchange is not None


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PLANTS))
def test_fmpy_validates_every_plant(fmus: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PLANTS))
def test_fmutool_checks_every_plant(fmus: dict[str, Path], name: str) -> None:
    from support.tools import fmutool as _fmutool

    proc = subprocess.run(
        [_fmutool(), "-input", str(fmus[name]), "-check"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert not re.search(r"\b(ERROR|FATAL|CRITICAL)\b", log), log
    assert "No semantic error against the FMI-3 standard." in log


# ----------------------------------------------------------------------------- agreement


@pytest.mark.parametrize(("name", "profile"), _agreement_cases())
def test_cosimulation_agrees_with_model_exchange(
    fmus: dict[str, Path], name: str, profile: str
) -> None:
    """<= 1e-6 m in position and 1e-6 m/s in speed over 30 s, against CVODES at rtol 1e-12."""
    u = _profile(profile)
    cs = _run(fmus[name], "CS", u)
    me = _run(fmus[name], "ME", u, rtol=1e-12)
    position = np.abs(cs[:, :2] - me[:, :2]).max()
    speed = np.abs(cs[:, 2] - me[:, 2]).max()
    assert position <= 1e-6 and speed <= 1e-6, (position, speed)
    # the profile moves the robot: agreement is not that of two plants at rest
    assert np.ptp(me[:, 1]) > 1.0 and np.abs(me[:, 2]).max() > 0.2


def test_cosimulation_agrees_with_direct_casadi_integration(fmus: dict[str, Path]) -> None:
    """A second, independent reference: CasADi's CVODES on the symbolic model, no FMU."""
    u = _profile("torque steps")
    cs = _run(fmus["reference"], "CS", u)
    step = make_integrator(H, rtol=1e-12, atol=1e-12)
    plant = get_plant("reference")
    x = np.asarray(plant.start_state(), dtype=float)
    direct = np.empty((FRAMES, 3))
    for k in range(FRAMES):
        x = step(x, u[k])
        direct[k] = x[:3]  # x, y, v
    assert np.abs(cs[:, :3] - direct).max() <= 1e-6


def test_braking_never_reverses_and_comes_to_rest(fmus: dict[str, Path]) -> None:
    cs = _run(fmus["reference"], "CS", _profile("braking to rest"))
    after = cs[np.arange(FRAMES) * H >= 6.0, 2]
    assert after.min() >= -1e-9 and after[-1] < 0.01


def test_a_step_that_does_not_divide_the_frame_lands_on_time(fmus: dict[str, Path]) -> None:
    """Variable communication steps: one step of 0.1 s equals three of 1/30 s."""
    names = list(contract.INPUTS)
    u = dict(zip(names, [1.0, 1.0, 1.0, 1.0, 0.0, 2.0], strict=True))
    with Plant(fmus["reference"], kind="CS") as a, Plant(fmus["reference"], kind="CS") as b:
        a.reset_pose(5.0, 1.0, math.pi / 2)
        b.reset_pose(5.0, 1.0, math.pi / 2)
        one = a.step(0.1, u)
        for _ in range(3):
            three = b.step(0.1 / 3, u)
        assert a.time == pytest.approx(0.1) and b.time == pytest.approx(0.1)
    for key in ("x", "y", "v", "delta"):
        assert one[key] == pytest.approx(three[key], abs=1e-8)


def test_the_step_cost_is_counted_and_follows_the_stiffness(fmus: dict[str, Path]) -> None:
    """``pm_rhs_evaluations`` counts the right-hand sides: the stiff tyre plant needs more."""
    from gaavoid_cosim.bench.stepping import input_profile, rhs_evaluations

    names = list(contract.INPUTS)
    per_frame = {}
    for name in ("reference", "tyre"):
        with Plant(fmus[name], kind="CS") as plant:
            plant.reset_pose(5.0, 1.0, math.pi / 2)
            assert rhs_evaluations(plant) == 0
            for u in input_profile(60):
                plant.step(H, dict(zip(names, u, strict=True)))
            count = rhs_evaluations(plant)
            assert count is not None
            per_frame[name] = count / 60
    # at least one Dormand-Prince step (7 evaluations, the first reused) per frame
    assert per_frame["reference"] >= 7
    assert per_frame["tyre"] > 2 * per_frame["reference"]
    with Plant(fmus["reference"], kind="ME") as plant:  # Model Exchange does not count
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        plant.step(H)
        assert rhs_evaluations(plant) == 0


# ----------------------------------------------------------------------------- what the stack takes


def test_speed_sensitivity_is_the_same_under_both_interfaces(fmus: dict[str, Path]) -> None:
    names = list(contract.INPUTS)
    u = _profile("torque steps")
    # ME at a tight tolerance, so that both plants are at the same point
    with (
        Plant(fmus["reference"], kind="CS") as cs,
        Plant(fmus["reference"], kind="ME", rtol=1e-12) as me,
    ):
        assert cs.sensitivity_source == me.sensitivity_source == "directional derivatives"
        cs.reset_pose(5.0, 1.0, math.pi / 2)
        me.reset_pose(5.0, 1.0, math.pi / 2)
        for k in range(0, 300):
            inputs = dict(zip(names, u[k], strict=True))
            cs.step(H, inputs)
            me.step(H, inputs)
            s_cs, s_me = cs.speed_sensitivity(H), me.speed_sensitivity(H)
            assert s_cs is not None and s_me is not None
            assert s_cs == pytest.approx(s_me, rel=1e-6)
    # 1/(r_w m_eff) * h at rest with the defaults: b = 1/(0.1 * 40) per N.m
    assert 0 < s_cs < H / 4.0


def test_state_restore_reproduces_the_trajectory_bit_for_bit(fmus: dict[str, Path]) -> None:
    """Saved state includes the integrator's step size: a restored run repeats exactly."""
    names = list(contract.INPUTS)
    u = _profile("full-lock steering")
    with Plant(fmus["reference"], kind="CS") as plant:
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        for k in range(40):
            plant.step(H, dict(zip(names, u[k], strict=True)))
        saved = plant.get_state()
        first = [plant.step(H, dict(zip(names, u[k], strict=True))) for k in range(40, 120)]
        plant.set_state(saved)
        again = [plant.step(H, dict(zip(names, u[k], strict=True))) for k in range(40, 120)]
        plant.free_state(saved)
    assert first == again


def _slave(path: Path, tmp_path: Path, **instantiate) -> FMU3Slave:
    md = read_model_description(str(path))
    with zipfile.ZipFile(path) as zf:
        zf.extractall(tmp_path)
    slave = FMU3Slave(
        guid=md.instantiationToken,
        unzipDirectory=str(tmp_path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="test",
    )
    slave.instantiate(**instantiate)
    return slave


def test_serialized_state_round_trips(fmus: dict[str, Path], tmp_path: Path) -> None:
    slave = _slave(fmus["reference"], tmp_path)
    md = read_model_description(str(fmus["reference"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setFloat64([vr["tau_fl"], vr["delta_cmd"]], [3.0, 2.5])
    t = 0.0
    for _ in range(10):
        slave.doStep(t, H)
        t += H
    blob = slave.serializeFMUState(slave.getFMUState())
    slave.doStep(t, H)
    ahead = slave.getFloat64([vr["x"], vr["y"], vr["v"]])
    slave.setFMUState(slave.deserializeFMUState(blob))
    slave.doStep(t, H)
    assert slave.getFloat64([vr["x"], vr["y"], vr["v"]]) == ahead
    slave.terminate()
    slave.freeInstance()


# ----------------------------------------------------------------------------- bad calls


def _status_of(fn, *args) -> int:
    try:
        fn(*args)
    except Exception as exc:  # fmpy raises FMICallException with the status
        return int(getattr(exc, "status", -1))
    return 0


def test_do_step_refuses_bad_calls_with_errors(fmus: dict[str, Path], tmp_path: Path) -> None:
    messages: list[str] = []

    @ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
    def log(env, status, category, message) -> None:
        messages.append(message.decode())

    slave = _slave(fmus["reference"], tmp_path, logMessage=log)
    md = read_model_description(str(fmus["reference"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    error = 3  # fmi3Error: the call failed, the instance lives on
    assert _status_of(slave.doStep, 0.0, H) == error
    assert "fmi3ExitInitializationMode first" in messages[-1]
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    for h in (0.0, -H, math.nan, math.inf):
        assert _status_of(slave.doStep, 0.0, h) == error
        assert "communicationStepSize must be > 0 and finite" in messages[-1]
    assert _status_of(slave.doStep, 1.0, H) == error  # not the FMU's time
    assert "differs from the FMU's time" in messages[-1]
    # A non-finite input: the step fails, says why, and leaves the state as it was
    before = slave.getFloat64([vr["x"], vr["y"], vr["v"]])
    slave.setFloat64([vr["tau_fl"]], [math.nan])
    assert _status_of(slave.doStep, 0.0, H) == error
    assert "integration from t = 0 s" in messages[-1] and "not finite" in messages[-1]
    assert slave.getFloat64([vr["x"], vr["y"], vr["v"]]) == before
    slave.setFloat64([vr["tau_fl"]], [1.0])
    assert _status_of(slave.doStep, 0.0, H) == 0  # and it steps again once the input is fixed
    slave.terminate()
    slave.freeInstance()


def test_event_mode_is_refused_at_instantiation(fmus: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(Exception, match="instantiate"):
        _slave(fmus["reference"], tmp_path, eventModeUsed=True)


def test_do_step_on_a_model_exchange_instance_is_an_error(fmus: dict[str, Path]) -> None:
    with Plant(fmus["reference"], kind="ME") as plant:
        plant.reset_pose(5.0, 1.0, math.pi / 2)
        fmu = plant._fmu
        do_step = fmu.dll.fmi3DoStep
        do_step.restype = ctypes.c_int
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        status = do_step(
            ctypes.c_void_p(fmu.component),
            ctypes.c_double(0.0),
            ctypes.c_double(H),
            ctypes.c_bool(True),
            *(ctypes.byref(f) for f in flags),
            ctypes.byref(last),
        )
        assert status == 3
        assert "created for Model Exchange" in plant.messages[-1]
