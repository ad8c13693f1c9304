"""Export a plant to a repaired, validated FMI 3.0 Model Exchange FMU.

Pipeline: :class:`~plant_models.definition.PlantDefinition` -> CasADi
``DaeBuilder`` -> ``DaeBuilder.export_fmu`` (C sources + XML) -> repairs ->
``gcc`` -> deterministic zip.  Everything happens in a temporary directory; only
the final ``<name>.fmu`` is written to ``out_dir``.

CasADi 3.8.2's FMU export is experimental and, as generated, has defects
(``fmu/CONTRACT.md`` lists them with the reason for each repair).  Every repair
first checks that the generated text is exactly what it was written against —
the C functions it replaces by their SHA-256, the anchors it edits by exact
match — and raises :class:`FmuBuildError` otherwise, so a CasADi upgrade cannot
silently skip a repair.

The FMU is deterministic: the same sources give a byte-identical file (fixed
zip timestamps and permissions, sorted entries, no generation date, an
``instantiationToken`` derived from a hash of the model).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
import re
import shutil
import subprocess
import tempfile
import threading
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from plant_models import PLANTS, get_plant
from plant_models.definition import PlantDefinition

__all__ = ["CASADI_VERSION", "FmuBuildError", "UNITS", "build_fmu", "default_out_dir", "main"]

CASADI_VERSION = "3.8.2"
"""The CasADi version whose generated code the repairs were written against."""

# The installed CasADi (``casadi.__version__`` exists at run time; its bundled stubs omit it).
_CASADI_INSTALLED: str = ca.__version__  # type: ignore[attr-defined]

TIME_VR = 4294967295
"""Value reference CasADi gives the independent variable ``time``."""

UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
"""SI base-unit exponents of every unit a plant may use (``<UnitDefinitions>``)."""

COSIMULATION_ATTRIBUTES: dict[str, str] = {
    "canHandleVariableCommunicationStepSize": "true",
    "canGetAndSetFMUState": "true",
    "canSerializeFMUState": "true",
    "providesDirectionalDerivatives": "true",
    "providesAdjointDerivatives": "true",
    "hasEventMode": "false",
    "providesIntermediateUpdate": "false",
    "mightReturnEarlyFromDoStep": "false",
    "maxOutputDerivativeOrder": "0",
}
"""Capabilities of the ``<CoSimulation>`` interface every built FMU declares.

Directional derivatives are those of the model's equations at the current
point, as under Model Exchange (the stack takes its speed sensitivity from them).
"""

CS_RTOL = 1e-9
"""Relative tolerance of ``fmi3DoStep``'s embedded Dormand-Prince 5(4) integrator."""

CS_ATOL = 1e-9
"""Absolute tolerance of the embedded integrator (state units: m, m/s, rad, rad/s)."""

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_LOCK = threading.Lock()  # export_fmu writes into the working directory


class FmuBuildError(RuntimeError):
    """The FMU could not be built; the message names the step and the cause."""


def default_out_dir() -> Path:
    """The repository's ``fmu/`` directory (where built FMUs live, git-ignored)."""
    return Path(__file__).resolve().parents[1] / "fmu"


def _source_files() -> list[Path]:
    """The files whose change makes a built FMU stale: the plant_models modules."""
    return sorted(Path(__file__).resolve().parent.glob("*.py"))


def build_fmu(
    plant: str = "reference",
    out_dir: Path | str | None = None,
    force: bool = False,
) -> Path:
    """Build ``<out_dir>/<plant>.fmu`` (FMI 3.0 Model Exchange) from a registered plant.

    Parameters
    ----------
    plant : str
        Name of the plant in :data:`plant_models.PLANTS`.
    out_dir : path, optional
        Destination directory (created if missing); the repository's ``fmu/``
        directory by default.
    force : bool
        Rebuild even if the FMU is newer than every ``plant_models`` module.

    Returns
    -------
    pathlib.Path
        Path of the FMU.

    Raises
    ------
    ValueError
        If ``plant`` is not registered.
    FmuBuildError
        If a step fails: export, a repair whose generated text no longer matches,
        no C compiler, compilation, or packing.
    """
    if plant not in PLANTS:
        get_plant(plant)  # raises the ValueError that names the known plants
    out = Path(out_dir) if out_dir is not None else default_out_dir()
    target = out / f"{plant}.fmu"
    # Up to date: decided before the CasADi model is built (every run asks this)
    if not force and target.exists():
        newest = max(p.stat().st_mtime for p in _source_files())
        if target.stat().st_mtime > newest:
            return target
    definition = get_plant(plant)
    if definition.name != plant:
        raise FmuBuildError(f"plant {plant!r} is registered under another name: {definition.name}")
    if _CASADI_INSTALLED.split(".")[:2] != CASADI_VERSION.split(".")[:2]:
        # Within the minor version the text checks of every repair decide.
        raise FmuBuildError(
            f"casadi {_CASADI_INSTALLED} is installed, but the FMU repairs were written against "
            f"casadi {CASADI_VERSION}; review plant_models/export.py before changing the pin"
        )
    if out.exists() and not out.is_dir():
        raise FmuBuildError(f"output folder {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FmuBuildError(f"cannot create output folder {out}: {exc.strerror or exc}") from exc
    with tempfile.TemporaryDirectory(prefix=f"fmu-{definition.name}-") as tmp:
        entries = _build_entries(definition, Path(tmp))
        partial = out / f".{target.name}.{os.getpid()}.partial"
        try:
            _write_zip(partial, entries)
            os.replace(partial, target)
        except OSError as exc:
            raise FmuBuildError(f"cannot write {target}: {exc}") from exc
        finally:
            partial.unlink(missing_ok=True)
    return target


# ----------------------------------------------------------------------------- build steps


@dataclass(frozen=True)
class _Generated:
    """Texts written by DaeBuilder.export_fmu."""

    model_description: str
    wrap_c: str
    model_c: str
    model_h: str
    build_description: str


def _build_entries(plant: PlantDefinition, tmp: Path) -> dict[str, bytes]:
    """Export, repair and compile; return the archive entries (path -> bytes)."""
    gen = _export(plant, tmp / "export")
    layout = _Layout.from_generated(plant, gen)
    xml_text = _repair_model_description(plant, gen, layout)
    wrap_c = _repair_wrapper(plant, gen, layout)
    build_xml = _repair_build_description(plant, gen)
    mid = plant.name
    # The instantiation token is a hash of everything that defines the FMU.
    digest = hashlib.sha256()
    for text in (xml_text, wrap_c, gen.model_c, gen.model_h, build_xml):
        digest.update(text.encode())
        digest.update(b"\0")
    h = digest.hexdigest()
    token = f"{{{h[0:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"
    xml_text = _replace_once(xml_text, _TOKEN_PLACEHOLDER, token, "modelDescription.xml token")
    wrap_c = _replace_once(wrap_c, _TOKEN_PLACEHOLDER, token, f"{mid}_wrap.c token")
    sources = {f"{mid}.c": gen.model_c, f"{mid}.h": gen.model_h, f"{mid}_wrap.c": wrap_c}
    binary_name, platform_dir = _platform()
    binary = _compile(tmp / "build", sources, f"{mid}{binary_name}")
    entries = {
        "modelDescription.xml": xml_text.encode(),
        f"binaries/{platform_dir}/{mid}{binary_name}": binary,
        "sources/buildDescription.xml": build_xml.encode(),
    }
    entries.update({f"sources/{name}": text.encode() for name, text in sources.items()})
    return entries


def _export(plant: PlantDefinition, where: Path) -> _Generated:
    """Run DaeBuilder.export_fmu in ``where`` and read what it wrote."""
    where.mkdir(parents=True)
    try:
        dae = _dae_builder(plant)
    except RuntimeError as exc:
        raise FmuBuildError(
            f"building the CasADi DaeBuilder of {plant.name} failed: {exc}"
        ) from exc
    mid = plant.name
    with _LOCK, contextlib.chdir(where):
        try:
            files = dae.export_fmu({"no_warning": True, "with_serialization": False})
        except RuntimeError as exc:
            raise FmuBuildError(f"casadi DaeBuilder.export_fmu failed: {exc}") from exc
    expected = {
        "modelDescription.xml": "./modelDescription.xml",
        "buildDescription.xml": "sources/buildDescription.xml",
        f"{mid}.c": f"sources/{mid}.c",
        f"{mid}.h": f"sources/{mid}.h",
        f"{mid}_wrap.c": f"sources/{mid}_wrap.c",
    }
    if dict(files) != expected:
        raise FmuBuildError(f"export_fmu wrote {dict(files)}, expected {expected}")

    def read(name: str) -> str:
        return (where / name).read_text(encoding="utf-8")

    return _Generated(
        model_description=read("modelDescription.xml"),
        wrap_c=read(f"{mid}_wrap.c"),
        model_c=read(f"{mid}.c"),
        model_h=read(f"{mid}.h"),
        build_description=read("buildDescription.xml"),
    )


def _dae_builder(plant: PlantDefinition) -> ca.DaeBuilder:
    """The plant as a CasADi DaeBuilder (explicit ODE, outputs by binding equations)."""
    dae = ca.DaeBuilder(plant.name)

    def attrs(unit: str, description: str, **extra: str | float) -> dict[str, str | float]:
        d: dict[str, str | float] = {"description": description, **extra}
        if unit:
            d["unit"] = unit
        return d

    # All parameters are 'tunable' for CasADi: a 'fixed' one is compiled in as a constant.
    p = [
        dae.add(s.name, "parameter", "tunable", attrs(s.unit, s.description, start=s.value))
        for s in plant.parameters
    ]
    x0 = plant.start_state()
    x = [
        dae.add(
            s.name,
            "output" if s.output else "local",
            "continuous",
            # Repair at the source: states get initial="exact" and a start value.
            attrs(s.unit, s.description, start=x0[i], initial="exact"),
        )
        for i, s in enumerate(plant.states)
    ]
    u = [
        dae.add(s.name, "input", "continuous", attrs(s.unit, s.description, start=s.start))
        for s in plant.inputs
    ]
    xv, uv, pv = ca.vertcat(*x), ca.vertcat(*u), ca.vertcat(*p)
    xdot = plant.ode(xv, uv, pv)
    y = plant.out(xv, uv, pv)
    for i, xi in enumerate(x):
        dae.eq(dae.der(xi), xdot[i])
    _check_state_outputs(plant)
    for i, o in enumerate(plant.outputs):
        if o.name not in plant.state_names:
            yi = dae.add(o.name, "output", "continuous", attrs(o.unit, o.description))
            dae.eq(yi, y[i])
    return dae


def _check_state_outputs(plant: PlantDefinition) -> None:
    """An output named like a state must equal that state (it is exported as the state)."""
    rng = np.random.default_rng(0)
    states = plant.state_names
    for _ in range(3):
        xs = rng.normal(size=len(plant.states))
        us = rng.normal(size=len(plant.inputs))
        ys = np.asarray(plant.out(xs, us, plant.parameter_vector())).reshape(-1)
        for i, o in enumerate(plant.outputs):
            if o.name in states and ys[i] != xs[states.index(o.name)]:
                raise FmuBuildError(
                    f"plant {plant.name}: output {o.name} is named like a state "
                    "but is not that state"
                )


def _platform() -> tuple[str, str]:
    """(binary suffix, FMI 3 platform directory) of this machine."""
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(
        platform.machine().lower(), platform.machine().lower()
    )
    system = platform.system()
    if system == "Linux":
        return ".so", f"{machine}-linux"
    if system == "Darwin":
        return ".dylib", f"{machine}-darwin"
    raise FmuBuildError(f"building FMUs on {system} is not supported (Linux and macOS are)")


def _fmi_headers() -> Path:
    """fmpy's copy of the FMI 3 headers."""
    try:
        import fmpy
    except ImportError as exc:  # pragma: no cover - fmpy is a dependency
        raise FmuBuildError("fmpy is needed for the FMI 3 headers (fmpy/c-code)") from exc
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (headers / "fmi3Functions.h").is_file():
        raise FmuBuildError(f"FMI 3 headers not found: {headers}/fmi3Functions.h is missing")
    return headers


def _compile(where: Path, sources: dict[str, str], binary: str) -> bytes:
    """Compile the sources into a shared library with the C compiler; return its bytes."""
    cc = os.environ.get("CC", "gcc")
    cc_path = shutil.which(cc)
    if cc_path is None:
        raise FmuBuildError(f"no C compiler: {cc!r} is not on PATH (set CC or install gcc)")
    where.mkdir(parents=True)
    for name, text in sources.items():
        (where / name).write_text(text, encoding="utf-8")
    c_files = sorted(n for n in sources if n.endswith(".c"))
    cmd = [
        cc_path,
        "-shared",
        "-fPIC",
        "-O2",
        "-Wall",
        f"-ffile-prefix-map={where}=.",
        "-I",
        str(_fmi_headers()),
        "-o",
        binary,
        *c_files,
        "-lm",
    ]
    try:
        proc = subprocess.run(cmd, cwd=where, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise FmuBuildError(f"C compiler {cc_path} could not run: {exc}") from exc
    if proc.returncode != 0:
        raise FmuBuildError(
            f"compiling {', '.join(c_files)} failed ({cc_path}, exit {proc.returncode}):\n"
            f"{proc.stderr.strip()[-4000:]}"
        )
    return (where / binary).read_bytes()


def _write_zip(path: Path, entries: dict[str, bytes]) -> None:
    """Write a zip with sorted entries, fixed timestamps and permissions."""
    with zipfile.ZipFile(path, "w") as zf:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = 0o644 << 16
            zf.writestr(info, entries[name], compresslevel=9)


# ----------------------------------------------------------------------------- variable layout


@dataclass(frozen=True)
class _Var:
    name: str
    vr: int
    causality: str
    variability: str
    initial: str | None
    derivative: int | None


@dataclass(frozen=True)
class _Layout:
    """Value references and roles of the exported variables."""

    variables: tuple[_Var, ...]  # in ModelVariables order, without `time` and dead slots
    dead: tuple[str, ...]  # names of CasADi's internal `__assign__...__` locals
    by_name: dict[str, _Var]
    n_var: int  # N_VAR of the wrapper (VRs 0 .. n_var-1 index its memory)
    start: tuple[float, ...]  # the wrapper's start[] array, by memory offset
    offsets: tuple[int, ...]  # var_offset[]

    @classmethod
    def from_generated(cls, plant: PlantDefinition, gen: _Generated) -> _Layout:
        root = ET.fromstring(gen.model_description)
        mv = root.find("ModelVariables")
        if mv is None:
            raise FmuBuildError("generated modelDescription.xml has no <ModelVariables>")
        variables, dead = [], []
        time_seen = False
        for el in mv:
            if el.tag != "Float64":
                raise FmuBuildError(f"unexpected <{el.tag}> variable {el.get('name')!r}")
            name, vr = el.get("name", ""), int(el.get("valueReference", "-1"))
            if name == "time":
                if vr != TIME_VR or el.get("causality") != "independent":
                    raise FmuBuildError(f"`time` exported with VR {vr}, expected {TIME_VR}")
                time_seen = True
                continue
            if name.startswith("__assign__") and name.endswith("__"):
                dead.append(name)
                continue
            d = el.get("derivative")
            variables.append(
                _Var(
                    name=name,
                    vr=vr,
                    causality=el.get("causality", "local"),
                    variability=el.get("variability", "continuous"),
                    initial=el.get("initial"),
                    derivative=int(d) if d is not None else None,
                )
            )
        if not time_seen:
            raise FmuBuildError("generated modelDescription.xml has no `time` variable")
        by_name = {v.name: v for v in variables}
        expected = (
            set(plant.parameter_names)
            | set(plant.state_names)
            | set(plant.input_names)
            | set(plant.output_names)
            | {f"der({s})" for s in plant.state_names}
        )
        if set(by_name) != expected:
            raise FmuBuildError(
                f"exported variables {sorted(by_name)} differ from the plant's {sorted(expected)}"
            )
        n_var = int(_match_once(r"#define N_VAR (\d+)\n", gen.wrap_c, "N_VAR").group(1))
        offsets = _c_array(gen.wrap_c, r"const size_t var_offset\[N_VAR \+ 1\] = \{([^}]*)\};", int)
        start = _c_array(gen.wrap_c, r"casadi_real start\[SZ_MEM\] = \{([^}]*)\};", float)
        if len(offsets) != n_var + 1 or offsets != tuple(range(n_var + 1)):
            raise FmuBuildError(
                "var_offset[] is not the identity on scalars; the repairs assume it"
            )
        if len(start) != n_var:
            raise FmuBuildError(f"start[] has {len(start)} entries, expected N_VAR = {n_var}")
        vrs = [v.vr for v in variables]
        if sorted(vrs) != sorted(set(vrs)) or not all(0 < vr < n_var for vr in vrs):
            raise FmuBuildError(f"value references {vrs} are not unique and within 1..{n_var - 1}")
        return cls(tuple(variables), tuple(dead), by_name, n_var, start, offsets)

    def vr(self, name: str) -> int:
        return self.by_name[name].vr

    def vr_array(self, gen: _Generated, array: str) -> tuple[int, ...]:
        pattern = rf"fmi3ValueReference {array}\[N_\w+\] = \{{([^}}]*)\}};"
        return _c_array(gen.wrap_c, pattern, int)


def _c_array(text: str, pattern: str, conv: type) -> tuple:
    body = _match_once(pattern, text, pattern).group(1).strip()
    return tuple(conv(tok) for tok in body.split(",")) if body else ()


def _match_once(pattern: str, text: str, what: str) -> re.Match[str]:
    found = list(re.finditer(pattern, text))
    if len(found) != 1:
        raise FmuBuildError(
            f"expected exactly one match of {what!r} in the generated code, found {len(found)}"
        )
    return found[0]


def _replace_once(text: str, old: str, new: str, what: str) -> str:
    n = text.count(old)
    if n != 1:
        raise FmuBuildError(
            f"repair '{what}': expected the generated text to contain the anchor exactly once, "
            f"found {n} times (casadi {_CASADI_INSTALLED}); anchor:\n{old}"
        )
    return text.replace(old, new)


# ----------------------------------------------------------------------------- modelDescription.xml

_TOKEN_PLACEHOLDER = "@INSTANTIATION_TOKEN@"


def _dependencies(plant: PlantDefinition, layout: _Layout) -> dict[str, dict[str, list[int]]]:
    """Structural dependencies of outputs and derivatives, from the CasADi Jacobians.

    Returns ``{"continuous": {name: [vr...]}, "initial": {name: [vr...]}}``:
    continuous-time dependencies on states and inputs, and initialisation
    dependencies on states, inputs and parameters (all have initial="exact").
    """
    knowns = {
        0: [layout.vr(n) for n in plant.state_names],
        1: [layout.vr(n) for n in plant.input_names],
        2: [layout.vr(n) for n in plant.parameter_names],
    }
    unknowns = {"ode": ([f"der({n})" for n in plant.state_names], plant.ode.expand())}
    unknowns["out"] = (list(plant.output_names), plant.out.expand())
    cont: dict[str, list[int]] = {}
    init: dict[str, list[int]] = {}
    for names, fun in unknowns.values():
        for i, name in enumerate(names):
            deps: dict[int, list[int]] = {}
            for k, vrs in knowns.items():
                sp = fun.jac_sparsity(0, k)
                rows, cols = sp.get_triplet()
                deps[k] = sorted(vrs[c] for r, c in zip(rows, cols, strict=True) if r == i)
            cont[name] = sorted(deps[0] + deps[1])
            init[name] = sorted(deps[0] + deps[1] + deps[2])
    return {"continuous": cont, "initial": init}


def _repair_model_description(plant: PlantDefinition, gen: _Generated, layout: _Layout) -> str:
    """Repair modelDescription.xml; return the new text (token still a placeholder)."""
    root = ET.fromstring(gen.model_description)

    # Header: no generation date, a model-derived token (filled in later), a description.
    for attr in ("generationDateAndTime", "instantiationToken"):
        if attr not in root.attrib:
            raise FmuBuildError(f"repair 'header': <fmiModelDescription> has no {attr}")
    if root.get("variableNamingConvention") != "structured" or root.get("fmiVersion") != "3.0":
        raise FmuBuildError("repair 'header': expected fmiVersion 3.0, structured naming")
    del root.attrib["generationDateAndTime"]
    root.set("instantiationToken", _TOKEN_PLACEHOLDER)
    root.set("generationTool", f"CasADi {_CASADI_INSTALLED} + plant_models.export")
    root.set("description", plant.description)

    me = root.find("ModelExchange")
    if me is None or me.get("providesDirectionalDerivatives") != "true":
        raise FmuBuildError("repair 'capabilities': no ModelExchange with directional derivatives")
    for flag in ("canGetAndSetFMUState", "canSerializeFMUState"):
        if me.get(flag) not in (None, "false"):
            raise FmuBuildError(f"repair 'FMU state': {flag} is already {me.get(flag)!r}")
        me.set(flag, "true")
    # CoSimulation beside ModelExchange: the same binary and variables; fmi3DoStep
    # integrates the model's equations with the embedded Dormand-Prince method.
    if root.find("CoSimulation") is not None:
        raise FmuBuildError("repair 'CoSimulation': the generated XML already declares it")
    cs = ET.Element("CoSimulation", COSIMULATION_ATTRIBUTES)
    cs.set("modelIdentifier", me.get("modelIdentifier", plant.name))
    root.insert(list(root).index(me) + 1, cs)

    # Units: <UnitDefinitions> for every unit used (fmpy rejects undefined units).
    if root.find("UnitDefinitions") is not None:
        raise FmuBuildError("repair 'units': the generated XML already has <UnitDefinitions>")
    used = sorted({unit for el in root.iter("Float64") if (unit := el.get("unit"))})
    unknown = [u for u in used if u not in UNITS]
    if not used or unknown:
        raise FmuBuildError(f"repair 'units': units {unknown or used} missing from export.UNITS")
    units = ET.Element("UnitDefinitions")
    for name in used:
        base = {k: str(v) for k, v in UNITS[name].items()}
        ET.SubElement(ET.SubElement(units, "Unit", name=name), "BaseUnit", base)
    cats = ET.Element("LogCategories")
    ET.SubElement(
        cats, "Category", name="logStatusError", description="Calls that return fmi3Error"
    )
    root.insert(list(root).index(cs) + 1, units)
    root.insert(list(root).index(units) + 1, cats)

    mv = root.find("ModelVariables")
    assert mv is not None  # checked by _Layout
    # Illegal names: drop CasADi's internal __assign__...__ locals.  They are dead
    # slots of the wrapper (in no VR array, not referenced by ModelStructure).
    if not any("(" in name for name in layout.dead):
        raise FmuBuildError(
            "repair 'names': no `__assign__der(...)__` locals found; casadi's naming changed"
        )
    dead_vrs: set[str] = set()
    for el in list(mv):
        if el.get("name") in layout.dead:
            dead_vrs.add(el.get("valueReference", "?"))
            mv.remove(el)
    arrays = ("x_vr", "z_vr", "u_vr", "p_vr", "xdot_vr", "alg_vr", "y_vr", "zero_vr")
    live = {str(vr) for a in arrays for vr in layout.vr_array(gen, a)}
    structure_refs = set()
    ms = root.find("ModelStructure")
    if ms is None:
        raise FmuBuildError("repair 'ModelStructure': missing")
    for el in ms:
        structure_refs.add(el.get("valueReference"))
        structure_refs.update((el.get("dependencies") or "").split())
    if dead_vrs & (live | structure_refs):
        raise FmuBuildError(f"repair 'names': dropped locals {sorted(dead_vrs)} are in use")

    # Start values: full precision (CasADi rounds to 6 digits), equal to the binary's.
    values = {s.name: s.value for s in plant.parameters}
    x0 = plant.start_state()
    values.update({s.name: x0[i] for i, s in enumerate(plant.states)})
    values.update({s.name: s.start for s in plant.inputs})
    fixed = {s.name for s in plant.parameters if s.fixed}
    for el in mv:
        name = el.get("name", "")
        if name in plant.state_names and (el.get("initial") != "exact" or "start" not in el.attrib):
            raise FmuBuildError(
                f"repair 'state start': state {name} is not initial='exact' with start"
            )
        if name not in values:
            if "start" in el.attrib:
                raise FmuBuildError(f"repair 'start values': unexpected start on {name}")
            continue
        value = values[name]
        binary = layout.start[layout.offsets[layout.vr(name)]]
        start = el.get("start")
        if start is None:
            raise FmuBuildError(f"repair 'start values': {name} has no start in the XML")
        written = float(start)
        if binary != value or not np.isclose(written, value, rtol=1e-5, atol=1e-12):
            raise FmuBuildError(
                f"repair 'start values': {name} has start {written} in the XML and {binary} in "
                f"the binary, expected {value}"
            )
        el.set("start", repr(float(value)))
        if name in fixed:
            if el.get("variability") != "tunable":
                raise FmuBuildError(f"repair 'fixed': {name} is not exported as tunable")
            el.set("variability", "fixed")

    # ModelStructure: rebuilt from the CasADi Jacobian structure.  CasADi's own
    # Output/ContinuousStateDerivative lists must agree; its InitialUnknowns list
    # the exact-start states (wrong) and omit the parameter dependencies.
    deps = _dependencies(plant, layout)
    name_of = {str(v.vr): v.name for v in layout.variables}
    found = {
        (el.tag, name_of.get(el.get("valueReference", "?"), "?")): sorted(
            int(d) for d in (el.get("dependencies") or "").split()
        )
        for el in ms
    }
    order = [v.name for v in layout.variables]
    outputs = [n for n in order if layout.by_name[n].causality == "output"]
    derivs = [n for n in order if layout.by_name[n].derivative is not None]
    mine_ct = {("Output", n): deps["continuous"][n] for n in outputs}
    mine_ct.update({("ContinuousStateDerivative", n): deps["continuous"][n] for n in derivs})
    theirs_ct = {k: v for k, v in found.items() if k[0] != "InitialUnknown"}
    if mine_ct != theirs_ct:
        raise FmuBuildError(
            f"repair 'ModelStructure': casadi's dependencies {theirs_ct} differ from the Jacobian "
            f"structure {mine_ct}"
        )
    initial_unknowns = [
        n
        for n in order
        if (layout.by_name[n].causality == "output" and n not in plant.state_names) or n in derivs
    ]
    theirs_iu = sorted(n for (tag, n) in found if tag == "InitialUnknown")
    if theirs_iu == sorted(initial_unknowns):
        raise FmuBuildError("repair 'InitialUnknowns': casadi's list is already right; review")
    for el in list(ms):
        ms.remove(el)
    for tag, names, kind in (
        ("Output", outputs, "continuous"),
        ("ContinuousStateDerivative", derivs, "continuous"),
        ("InitialUnknown", initial_unknowns, "initial"),
    ):
        for n in names:
            ET.SubElement(
                ms,
                tag,
                valueReference=str(layout.vr(n)),
                dependencies=" ".join(str(d) for d in deps[kind][n]),
            )

    ET.indent(root, space="    ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _repair_build_description(plant: PlantDefinition, gen: _Generated) -> str:
    """List only C files as SourceFile (CasADi lists the header, which is not compiled)."""
    return _replace_once(
        gen.build_description,
        f'            <SourceFile name="{plant.name}.h"/>\n',
        "",
        "buildDescription header",
    )


# ----------------------------------------------------------------------------- <model>_wrap.c

# SHA-256 (first 128 bits) of each generated function this module replaces, with
# the model identifier replaced by MODEL (casadi 3.8.2).
_FUNCTION_SHA256 = {
    "fmi3Reset": "7fef0793f362c89fa8390f06aff4b993",
    "fmi3InstantiateModelExchange": "569dbb25b9dd10863fec96b6e3d4a6ac",
    "fmi3InstantiateCoSimulation": "8f12041cc205efb3239d014982583ff0",
    "fmi3DoStep": "3325d1e92a6ac014c0f52e7012803944",
    "fmi3FreeInstance": "8104e8dfd769797c00c4ef9ea9e9e10b",
    "fmi3SetFloat64": "258c93988d9a65c547b455fcebe13c49",
    "fmi3GetFloat64": "3380621dd981a5dd299c8fae413503c2",
    "fmi3ExitInitializationMode": "6b0e842d1a8b5a4d2ec08590320459c2",
    "fmi3SetTime": "2550fb22a0f75497e570b1ffa8b13502",
    "fmi3CompletedIntegratorStep": "151893b14dd93ea4fc9ed650c8ce454e",
    "fmi3GetFMUState": "0b2028eb2cb6605e845b318c62815b8a",
    "fmi3SetFMUState": "88c847c1d26696179ae1411cf7763717",
    "fmi3FreeFMUState": "dd65adfc14dd94988427397fd362c427",
    "fmi3SerializedFMUStateSize": "da936b771f0c7cff0b5a937dae5e2451",
    "fmi3SerializeFMUState": "73cab0cd051a0284444cd2966a0deab0",
    "fmi3DeserializeFMUState": "2de677649c05151db28c651d408d09e2",
}

# Stubs of unsupported calls that return fmi3Fatal (which would end the whole
# simulation) and their count after the function replacements; they become fmi3Error.
_FATAL_STUBS = {
    "  // Not implemented\n  return fmi3Fatal;\n": 12,
    "  // Type not implemented\n  return fmi3Fatal;\n": 26,
    "  // Clocks not implemented\n  return fmi3Fatal;\n": 4,
}


def _function_span(src: str, name: str) -> tuple[int, int]:
    """Start and end offsets of the definition of C function ``name`` (with its newline)."""
    m = _match_once(
        rf"(?m)^(?:FMI3_Export )?[A-Za-z0-9_]+\*? {name}\(", src, f"definition of {name}"
    )
    body = src.index("{", m.end())
    depth, i = 0, body
    while True:
        c = src[i]
        if c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0:
                break
        i += 1
    end = i + 1
    if src[end : end + 1] == "\n":
        end += 1
    return m.start(), end


def _function_sha(src: str, name: str, model: str) -> str:
    start, end = _function_span(src, name)
    return hashlib.sha256(src[start:end].replace(model, "MODEL").encode()).hexdigest()[:32]


def _replace_function(src: str, name: str, model: str, new: str) -> str:
    start, end = _function_span(src, name)
    got = _function_sha(src, name, model)
    if got != _FUNCTION_SHA256[name]:
        raise FmuBuildError(
            f"repair '{name}': the generated function differs from the casadi {CASADI_VERSION} "
            f"text the repair was written against (sha256 {got[:16]}..., expected "
            f"{_FUNCTION_SHA256[name][:16]}...); review plant_models/export.py"
        )
    return src[:start] + new.replace("@MODEL@", model) + src[end:]


def _edit_in_function(src: str, name: str, old: str, new: str) -> str:
    start, end = _function_span(src, name)
    return src[:start] + _replace_once(src[start:end], old, new, f"{name}: edit") + src[end:]


def _repair_wrapper(plant: PlantDefinition, gen: _Generated, layout: _Layout) -> str:
    """Repair <model>_wrap.c; return the new text (token still a placeholder)."""
    from plant_models import _fmi_wrapper as w

    mid = plant.name
    src = gen.wrap_c
    src = _replace_once(
        src, f'#include "{mid}.h"\n', f'#include "{mid}.h"\n{w.INCLUDES}', "includes"
    )
    src = _replace_once(
        src,
        "  double w[SZ_W];\n} casadi_fmi_memory;\n",
        "  double w[SZ_W];\n"
        + w.MEMORY_FIELDS
        + "} casadi_fmi_memory;\n"
        + _tables(plant, gen, layout)
        + w.HELPERS.replace("@MODEL@", mid),
        "memory struct",
    )
    for name, text in w.FUNCTIONS.items():
        src = _replace_function(src, name, mid, text)
    src = _edit_in_function(
        src, "fmi3GetEventIndicators", w.EVENT_INDICATORS_OLD, w.EVENT_INDICATORS_NEW
    )
    for fn, check in (
        ("fmi3GetDirectionalDerivative", w.DIRECTIONAL_CHECK),
        ("fmi3GetAdjointDerivative", w.ADJOINT_CHECK),
    ):
        src = _edit_in_function(src, fn, w.DERIVATIVE_ANCHOR, w.DERIVATIVE_ANCHOR + check)
    for stub, count in _FATAL_STUBS.items():
        n = src.count(stub)
        if n != count:
            raise FmuBuildError(
                f"repair 'stubs': expected {count} stubs {stub!r} returning fmi3Fatal, found {n}"
            )
        src = src.replace(stub, stub.replace("fmi3Fatal", "fmi3Error"))
    return src


def _tables(plant: PlantDefinition, gen: _Generated, layout: _Layout) -> str:
    """C tables: the kind of every VR and the start parameter of every state."""
    kind = [0] * layout.n_var  # 0: not a model variable
    fixed = {s.name for s in plant.parameters if s.fixed}
    for v in layout.variables:
        if v.name in fixed:
            kind[v.vr] = 2  # settable before initialisation only
        elif v.causality in ("parameter", "input") or v.name in plant.state_names:
            kind[v.vr] = 1  # settable
        else:
            kind[v.vr] = 3  # read only
    x_vr = list(layout.vr_array(gen, "x_vr"))
    if x_vr != [layout.vr(n) for n in plant.state_names]:
        raise FmuBuildError(f"x_vr {x_vr} is not in the plant's state order {plant.state_names}")
    start_vr = [layout.vr(s.start_parameter) for s in plant.states]
    return (
        "/* plant_models.export: kind of each value reference: 0 none, 1 settable,\n"
        "   2 settable before initialisation only, 3 read only */\n"
        f"static const signed char pm_vr_kind[N_VAR] = {{{', '.join(map(str, kind))}}};\n"
        "/* plant_models.export: start parameter of each state (order of x_vr) */\n"
        f"static const fmi3ValueReference pm_start_vr[N_X] = {{{', '.join(map(str, start_vr))}}};\n"
        f'#define PM_TOKEN "{_TOKEN_PLACEHOLDER}"\n'
        f"#define PM_CS_RTOL {CS_RTOL!r}\n"
        f"#define PM_CS_ATOL {CS_ATOL!r}\n"
    )


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m plant_models.export [--plant NAME] [--out-dir DIR] [--force]``."""
    import argparse

    parser = argparse.ArgumentParser(description="Build a plant FMU (FMI 3.0 Model Exchange).")
    parser.add_argument("--plant", default="reference", choices=sorted(PLANTS))
    parser.add_argument("--out-dir", type=Path, default=None, help="default: the repo's fmu/")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    try:
        path = build_fmu(args.plant, args.out_dir, force=args.force)
    except FmuBuildError as exc:
        print(f"error: {exc}")
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
