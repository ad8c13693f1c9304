"""A corpus of broken plants: each gives one clear error, nothing crashes.

The corpus is generated here: edits of a good FMU's archive or XML, Python plants
with a fault built by pythonfmu / pythonfmu3, and bad mapping files.  Every entry
goes through ``check-fmu`` (whose probe runs in a child process, so a crash or a
hang of the FMU is one more problem); the entries caught while reading are loaded
in this process too, and the mid-run faults are run with ``gaavoid run`` in a child
process, which must keep its log up to the fault.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from support.builds import catalogue

from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.fmi.check import check_fmu, format_report
from gaavoid_cosim.fmi.mapping import MappingError
from gaavoid_cosim.fmi.plant import ContractError, Plant, PlantError, PlantLoadError
from gaavoid_cosim.reports.plants import FOREIGN_DIR, build_python_fmus

# ------------------------------------------------------------------ Python plants with faults

_FMI2 = """
import math
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
OUTPUTS = ("x", "y", "psi", "v", "course", "delta")
START = {start}
KIND = {kind}


class {cls}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        {init_hook}
        for n, value in START.items():
            setattr(self, n, value)
            self.register_variable(
                Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            )
        for n in INPUTS:
            kind = KIND.get(n, "input")
            setattr(self, n, 0 if kind == "integer" else 0.0)
            causality = Fmi2Causality.output if kind == "output" else Fmi2Causality.input
            if kind == "integer":
                var = Integer(n, causality=causality, variability=Fmi2Variability.discrete)
            else:
                var = Real(n, causality=causality)
            self.register_variable(var)
        self._start()
        for n in OUTPUTS:
            if KIND.get(n) != "output":
                self.register_variable(Real(n, causality=Fmi2Causality.output))

    def _start(self):
        self.x, self.y = getattr(self, "x0", 0.0), getattr(self, "y0", 0.0)
        self.v, self.delta, self.psi = 0.0, getattr(self, "delta0", 0.0), 0.0
        self.course = self.delta

    def exit_initialization_mode(self):
        {exit_hook}
        self._start()

    def do_step(self, t, h):
        drive = (self.tau_fl + self.tau_fr + self.tau_rl + self.tau_rr) / 0.1
        brake = 4 * max(self.tau_brake, 0) / 0.1 * math.tanh(self.v / 0.05)
        self.v += h * (drive - brake - 4.0 * self.v) / 40.0
        step = h * math.pi / 2
        self.delta += max(-step, min(step, self.delta_cmd - self.delta))
        self.course = self.psi + self.delta
        self.x += h * self.v * math.cos(self.course)
        self.y += h * self.v * math.sin(self.course)
        {step_hook}
        return True
"""

_FMI3 = """
import math
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult, Fmi3Variability
from pythonfmu3 import Float64

INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
OUTPUTS = ("x", "y", "psi", "v", "course", "delta")


class {cls}(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.register_variable(
            Float64("time", causality=Fmi3Causality.independent,
                    variability=Fmi3Variability.continuous)
        )
        for n, value in (("x0", 5.0), ("y0", 1.0), ("delta0", math.pi / 2)):
            setattr(self, n, value)
            self.register_variable(
                Float64(n, causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed)
            )
        for n in INPUTS:
            setattr(self, n, 0.0)
            self.register_variable(Float64(n, causality=Fmi3Causality.input))
        self._start()
        for n in OUTPUTS:
            self.register_variable(Float64(n, causality=Fmi3Causality.output))

    def _start(self):
        self.x, self.y, self.v, self.delta, self.psi = self.x0, self.y0, 0.0, self.delta0, 0.0
        self.course = self.delta

    def exit_initialization_mode(self):
        self._start()

    def do_step(self, t, h):
        self.v += h * ((self.tau_fl + self.tau_fr + self.tau_rl + self.tau_rr) / 0.1
                       - 4.0 * self.v) / 40.0
        step = h * math.pi / 2
        self.delta += max(-step, min(step, self.delta_cmd - self.delta))
        self.course = self.delta
        self.x += h * self.v * math.cos(self.course)
        self.y += h * self.v * math.sin(self.course)
        self.time = t + h
        {step_hook}
        return True
"""

_START = '{"x0": 5.0, "y0": 1.0, "delta0": math.pi / 2}'

#: name -> (template, substitutions); every script gets its own module name.
PYTHON_PLANTS: dict[str, tuple[str, dict[str, str]]] = {
    "bad_input_as_output": (_FMI2, {"kind": '{"tau_fl": "output"}'}),
    "bad_integer_input": (_FMI2, {"kind": '{"tau_brake": "integer"}'}),
    "bad_no_start": (_FMI2, {"start": "{}"}),
    "bad_instantiate": (
        _FMI2,
        {
            "init_hook": 'if kwargs["instance_name"] != "dummyInstance":\n'
            '            raise RuntimeError("licence server not found")'
        },
    ),
    "bad_initialise": (_FMI2, {"exit_hook": 'raise RuntimeError("calibration table missing")'}),
    "bad_nan_mid_run": (_FMI2, {"step_hook": "if t >= 1.0 - 1e-9:\n            self.v = math.nan"}),
    "bad_raises_mid_run": (
        _FMI2,
        {"step_hook": 'if t >= 1.0 - 1e-9:\n            raise RuntimeError("wheel encoder lost")'},
    ),
    "bad_segfault": (
        _FMI2,
        {
            "step_hook": "if t >= 0.5 - 1e-9:\n"
            "            import ctypes\n"
            "            ctypes.string_at(0)"
        },
    ),
    "bad_hangs": (
        _FMI2,
        {"step_hook": "if t >= 0.5 - 1e-9:\n            import time\n            time.sleep(3600)"},
    ),
    "bad_error_status": (
        _FMI3,
        {
            "step_hook": "if t >= 1.0 - 1e-9:\n"
            "            return Fmi3StepResult(status=Fmi3Status.error)"
        },
    ),
}


def _script(name: str) -> str:
    template, subs = PYTHON_PLANTS[name]
    values = {"cls": "".join(w.title() for w in name.split("_")), "start": _START, "kind": "{}"}
    values |= {"init_hook": "pass", "exit_hook": "pass", "step_hook": "pass"}
    values |= subs
    return template.format(**values)


@pytest.fixture(scope="session")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    entries = catalogue(tmp_path_factory, ("reference", "cs3_rover"))
    return {name: e.path for name, e in entries.items()}


@pytest.fixture(scope="session")
def python_plants(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every faulty Python plant, exported in one batch."""
    where = tmp_path_factory.mktemp("bad-python")
    jobs = []
    for name, (template, _) in PYTHON_PLANTS.items():
        script = where / f"{name}.py"
        script.write_text(_script(name))
        tool = "pythonfmu3" if template is _FMI3 else "pythonfmu"
        jobs.append({"script": script, "dest": where / f"{name}.fmu", "tool": tool, "state": False})
    return {p.stem: p for p in build_python_fmus(jobs)}


# ------------------------------------------------------------------ archive and XML edits


def _rewrite(src: Path, dst: Path, edit: Callable[[str, bytes], bytes | None]) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = edit(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item, data)
    return dst


def _xml_edit(fn: Callable[[str], str]) -> Callable[[str, bytes], bytes]:
    def edit(name: str, data: bytes) -> bytes:
        return fn(data.decode()).encode() if name == "modelDescription.xml" else data

    return edit


def _deg_unit(text: str) -> str:
    start = text.index('name="delta_cmd"')
    end = text.index(">", start)
    text = text[:start] + text[start:end].replace('unit="rad"', 'unit="deg"') + text[end:]
    return text.replace(
        '<Unit name="rad">',
        '<Unit name="deg"><BaseUnit rad="1" factor="0.017453292519943295"/></Unit>'
        '<Unit name="rad">',
    )


def _token(text: str) -> str:
    return re.sub(r'instantiationToken="[^"]+"', 'instantiationToken="{not-the-binary-s}"', text)


_FMI1 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="old" modelIdentifier="old"
  guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}" numberOfContinuousStates="0"
  numberOfEventIndicators="0">
<ModelVariables>
<ScalarVariable name="x" valueReference="0" causality="output"><Real/></ScalarVariable>
</ModelVariables>
</fmiModelDescription>
"""


def _mapping(edit: Callable[[str], str]) -> Callable[[Path], str]:
    return lambda where: edit((FOREIGN_DIR / "cs3_rover.map.toml").read_text())


# ------------------------------------------------------------------ the corpus


@dataclass(frozen=True)
class Case:
    """One broken plant.

    ``source``: ``"reference"`` / ``"cs3_rover"`` (a good FMU edited by ``edit``), a
    key of :data:`PYTHON_PLANTS`, or ``"raw"`` (``raw`` bytes written as the FMU).
    ``mapping``: text of a mapping file made from the rover's (``None``: no mapping).
    ``stage``: ``"read"`` (caught without running the FMU) or ``"probe"``.
    """

    source: str
    expect: str
    stage: str
    error: type[Exception] = PlantError
    edit: Callable[[str, bytes], bytes | None] | None = None
    raw: bytes | None = None
    mapping: Callable[[Path], str] | None = None
    kind: str = "auto"
    timeout: float = 60.0


CASES: dict[str, Case] = {
    "not a zip": Case(
        "raw",
        r"is not an FMU \(not a zip archive\)",
        "read",
        PlantLoadError,
        raw=b"MZ\x90\x00 this is not an FMU",
    ),
    "zip without modelDescription.xml": Case(
        "reference",
        r"no modelDescription.xml in the archive",
        "read",
        PlantLoadError,
        edit=lambda n, d: None if n == "modelDescription.xml" else d,
    ),
    "malformed XML": Case(
        "reference",
        r"invalid modelDescription.xml",
        "read",
        PlantLoadError,
        edit=lambda n, d: d[: len(d) // 2] if n == "modelDescription.xml" else d,
    ),
    "no binary for this platform": Case(
        "reference",
        r"no binary for this platform \(expected binaries/",
        "read",
        PlantLoadError,
        edit=lambda n, d: None if n.startswith("binaries/") else d,
    ),
    "FMI 1.0": Case(
        "raw",
        r"fmiVersion='1.0' is not a version this reader knows: it reads FMI 2.0 and 3.0",
        "read",
        PlantLoadError,
        raw=b"",
    ),
    "no Co-Simulation interface": Case(
        "reference",
        r"has no CS interface \(offers: ME\)",
        "read",
        PlantLoadError,
        kind="CS",
        edit=_xml_edit(lambda t: re.sub(r"\s*<CoSimulation [^>]*/>", "", t)),
    ),
    "missing contract variable": Case(
        "reference",
        r"^tau_brake: missing \(contract input, unit N.m\)",
        "read",
        ContractError,
        edit=_xml_edit(lambda t: t.replace('name="tau_brake"', 'name="brake"')),
    ),
    "input declared as output": Case(
        "bad_input_as_output",
        r"^tau_fl: causality is output, contract says input",
        "read",
        ContractError,
    ),
    "input of integer type": Case(
        "bad_integer_input",
        r"^tau_brake: type is Integer, contract needs a real number",
        "read",
        ContractError,
    ),
    "wrong unit and no mapping": Case(
        "reference",
        r"^delta_cmd: unit is 'deg', contract says 'rad'",
        "read",
        ContractError,
        edit=_xml_edit(_deg_unit),
    ),
    "mapping onto a missing variable": Case(
        "cs3_rover",
        r"^x: mapped to 'easting', which the FMU does not declare",
        "read",
        ContractError,
        mapping=_mapping(lambda t: t.replace('x = "east"', 'x = "easting"')),
    ),
    "mapping unit disagrees with the FMU": Case(
        "cs3_rover",
        r"^delta_cmd: steer_cmd has unit 'deg', the mapping says 'grad'",
        "read",
        ContractError,
        mapping=_mapping(
            lambda t: t.replace(
                'variable = "steer_cmd", unit = "deg"', 'variable = "steer_cmd", unit = "grad"'
            )
        ),
    ),
    "mapping start onto an output": Case(
        "cs3_rover",
        r"^x0: mapped to east, which cannot be set before initialisation",
        "read",
        ContractError,
        mapping=_mapping(lambda t: t.replace('x0 = "east0"', 'x0 = "east"')),
    ),
    "mapping parameter the FMU lacks": Case(
        "cs3_rover",
        r"^\[parameters\] gain: the FMU declares no such variable",
        "read",
        ContractError,
        mapping=_mapping(lambda t: t + "gain = 2.0\n"),
    ),
    "mapping file not TOML": Case(
        "cs3_rover",
        r"not valid TOML",
        "read",
        MappingError,
        mapping=_mapping(lambda t: t.replace("[outputs]", "[outputs")),
    ),
    "mapping scale of zero": Case(
        "cs3_rover",
        r"\[inputs.delta_cmd.scale\] must not be 0",
        "read",
        MappingError,
        mapping=_mapping(lambda t: t.replace("scale = -0.017453292519943295 }", "scale = 0 }", 1)),
    ),
    "instantiation token the binary refuses": Case(
        "reference", r"the FMU could not be instantiated", "probe", edit=_xml_edit(_token)
    ),
    "instantiation raises": Case(
        "bad_instantiate", r"could not be instantiated.*licence server not found", "probe"
    ),
    "initialisation raises": Case(
        "bad_initialise", r"initialisation failed.*calibration table missing", "probe"
    ),
    "cannot take the start pose": Case(
        "bad_no_start",
        r"does not start at the scenario's start pose: x = 0 m \(asked 5\)",
        "probe",
    ),
    "outputs turn NaN mid-run": Case(
        "bad_nan_mid_run", r"non-finite outputs at t = 1.0333\d* s: v = nan", "probe"
    ),
    "error status mid-run": Case(
        "bad_error_status", r"doStep failed at t = 1 s: .*status 3 \(error\)", "probe"
    ),
    "exception mid-run": Case(
        "bad_raises_mid_run",
        r"doStep failed at t = 1 s: .*FMU says: .*wheel encoder lost",
        "probe",
    ),
    "segmentation fault mid-run": Case(
        "bad_segfault", r"crashed the process \(SIGSEGV\) during the probe \(stage: step", "probe"
    ),
    "hangs mid-run": Case(
        "bad_hangs", r"did not finish the probe within 4 s \(stage: step", "probe", timeout=4.0
    ),
    "mapping with the course's sign flipped": Case(
        "cs3_rover",
        r"changed the course by -0.3 rad; it must turn counter-clockwise",
        "probe",
        mapping=_mapping(
            lambda t: t.replace(
                'course = { variable = "track", unit = "deg", scale = -0.017453292519943295',
                'course = { variable = "track", unit = "deg", scale = 0.017453292519943295',
            )
        ),
    ),
    "mapping with y mirrored": Case(
        "cs3_rover",
        r"x, y moved 180.0 deg away from the reported course",
        "probe",
        mapping=_mapping(
            lambda t: t.replace('y = "north"', 'y = { variable = "north", scale = -1, offset = 2 }')
        ),
    ),
    "mapping with the drive torque reversed": Case(
        "cs3_rover",
        r"v must grow positive",
        "probe",
        mapping=_mapping(
            lambda t: t.replace(
                'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]',
                'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]\nweights = [-1, -1, -1, -1]',
            )
        ),
    ),
}

MID_RUN = {  # entries that fail while running, and the text of their fault
    "outputs turn NaN mid-run": "non-finite outputs",
    "error status mid-run": "status 3 (error)",
    "exception mid-run": "wheel encoder lost",
}


def _make(name: str, where: Path, good: dict[str, Path], python: dict[str, Path]):
    """The broken FMU (and mapping, if any) of a corpus entry, in ``where``."""
    case = CASES[name]
    slug = re.sub(r"\W+", "_", name)
    fmu = where / f"{slug}.fmu"
    if case.source == "raw":
        if case.raw:
            fmu.write_bytes(case.raw)
        else:
            with zipfile.ZipFile(fmu, "w") as zf:
                zf.writestr("modelDescription.xml", _FMI1)
    elif case.source in good:
        _rewrite(good[case.source], fmu, case.edit or (lambda n, d: d))
    else:
        fmu.write_bytes(python[case.source].read_bytes())
    mapping = None
    if case.mapping is not None:
        mapping = where / f"{slug}.toml"
        mapping.write_text(case.mapping(where))
    elif case.source == "cs3_rover":
        mapping = FOREIGN_DIR / "cs3_rover.map.toml"
    return fmu, mapping


def test_the_corpus_is_big_enough() -> None:
    assert len(CASES) >= 15
    assert {c.stage for c in CASES.values()} == {"read", "probe"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_check_fmu_gives_one_clear_error(name, tmp_path, good, python_plants) -> None:
    case = CASES[name]
    fmu, mapping = _make(name, tmp_path, good, python_plants)
    report = check_fmu(fmu, mapping, kind=case.kind, timeout=case.timeout)
    assert not report.ok
    assert len(report.problems) == 1, report.problems
    (problem,) = report.problems
    assert "\n" not in problem
    assert re.search(case.expect, problem), problem
    text = format_report(report)
    assert [ln for ln in text.splitlines() if ln.startswith("problem:")] == [f"problem: {problem}"]
    assert text.endswith("FAIL: 1 problem")
    if case.stage == "read":
        assert report.probe == {}  # caught before anything ran


@pytest.mark.parametrize("name", sorted(n for n, c in CASES.items() if c.stage == "read"))
def test_loading_refuses_it_before_a_run(name, tmp_path, good, python_plants, capsys) -> None:
    case = CASES[name]
    fmu, mapping = _make(name, tmp_path, good, python_plants)
    with pytest.raises(case.error) as info:
        Plant(fmu, kind=case.kind, mapping=mapping)
    problem = info.value.problems[0] if isinstance(info.value, ContractError) else str(info.value)
    assert re.search(case.expect, problem)
    if case.kind != "auto":
        return  # `gaavoid run` always uses the interface "auto" picks
    # and `gaavoid run` says so in one error, with exit code 1 (the mapping as the sidecar)
    if mapping is not None:
        fmu.with_name(fmu.stem + ".map.toml").write_text(Path(mapping).read_text())
    args = ["run", "--plant", str(fmu), "--pid", "fixed", "--duration", "1"]
    code = gaavoid([*args, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 1
    errors = [ln for ln in err.splitlines() if ln.startswith("gaavoid: error:")]
    assert len(errors) == 1, err
    assert re.search(case.expect.lstrip("^").rstrip("$"), err), err


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MID_RUN))
def test_a_run_aborted_mid_way_keeps_its_log(name, tmp_path, good, python_plants) -> None:
    """In a child process: the plant faults at t = 1 s of a 3 s run."""
    fmu, _ = _make(name, tmp_path, good, python_plants)
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", "run", "--plant", str(fmu)]
        + ["--pid", "adaptive", "--duration", "3", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("gaavoid: error:")]
    assert len(errors) == 1 and MID_RUN[name] in errors[0], proc.stderr
    log = RunLog.read_csv(out / "log_adaptive_pid.csv")
    # rows up to the fault: 0 .. 1 s, all finite, the robot under way
    assert log["t"][-1] == pytest.approx(1.0)
    assert len(log) == 31
    assert np.all(np.isfinite(log["v"])) and log["v"][-1] > 0.05
    assert (out / "metrics_adaptive_pid.json").exists()


def test_the_faulty_python_plants_are_otherwise_good(python_plants) -> None:
    """The mid-run faults pass reading: only running reveals them (as intended)."""
    for name in ("bad_nan_mid_run", "bad_raises_mid_run", "bad_error_status"):
        with Plant(python_plants[name]) as plant:
            out = plant.reset_pose(5.0, 1.0, 1.5707963267948966)
            assert out["x"] == 5.0


def test_corpus_scripts_are_distinct_modules() -> None:
    classes = {"".join(w.title() for w in n.split("_")) for n in PYTHON_PLANTS}
    assert len(classes) == len(PYTHON_PLANTS)
    assert all("class " in _script(n) for n in PYTHON_PLANTS)
    assert textwrap.dedent(_script("bad_hangs")).count("time.sleep(3600)") == 1
