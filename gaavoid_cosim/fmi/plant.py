"""Plant adapter: one FMU, stepped through fmpy, spoken to by contract name.

This is the only module that talks FMI.  It loads an FMU of FMI 2.0 or 3.0,
Model Exchange (ME) or Co-Simulation (CS), binds its variables to the plant
interface contract (:mod:`gaavoid_cosim.core.contract`) — directly by name, or
through a mapping file (:mod:`gaavoid_cosim.fmi.mapping`) that renames, scales,
offsets and fans in — checks the binding and steps the FMU one communication
interval at a time:

* **ME** is integrated with fmpy's CVode solver.  The inputs are held constant
  over a communication step and change at its end, so the solver is
  re-initialised at every step (otherwise its history spans the input jump
  and the error grows by orders of magnitude).
* **CS** is advanced with ``doStep``.

Mappings apply in both directions: contract inputs are converted to FMU units
before they are set (``FMU = (sum_k w_k contract_k - offset) / scale``) and
FMU outputs are converted back (``contract = scale * FMU + offset``).

Start pose: :meth:`Plant.reset_pose` takes the contract start values ``x0``,
``y0``, ``course0`` (the scenario's start, robot at rest), routes them to FMU
variables (mapping ``[start]``, else the FMU's own ``x0``/``y0``/``course0``,
else ``delta0`` for ``course0``), initialises, and checks that the plant
really starts there.

Speed sensitivity ``dv/du`` over one frame (the self-tuning PID needs it):
from the FMU's directional derivatives of its equations, under either
interface (the zero-order-hold response of the linearisation), else by a
central finite difference over one ``doStep`` with the FMU state saved and
restored (CS with ``canGetAndSetFMUState``), else ``None`` (the controller then
uses its nominal value).

The per-frame calls (set the inputs, step, read the outputs, the directional
derivatives) go through fmpy's FMI functions on buffers made once per instance
(:class:`~gaavoid_cosim.fmi.calls.FrameCalls`).

Every fault becomes one :class:`PlantError` subclass whose message names the
FMU and the variable or call at fault.
"""

from __future__ import annotations

import atexit
import math
import os
import re
import shutil
import sys
import tempfile
import zipfile
import zlib
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim.core import contract
from gaavoid_cosim.core.loop import PlantFault
from gaavoid_cosim.core.tomlfile import file_kind
from gaavoid_cosim.fmi.adapters import MappingAdapter
from gaavoid_cosim.fmi.calls import FrameCalls
from gaavoid_cosim.fmi.mapping import Conversion, PlantMapping, load_mapping, sidecar_path
from gaavoid_cosim.fmi.units import dimension_problem

__all__ = [
    "BindingRow",
    "ContractBinding",
    "ContractError",
    "Plant",
    "PlantError",
    "PlantInfo",
    "PlantLoadError",
    "PlantStepError",
    "EXTRACT_PREFIX",
    "acquire_extraction",
    "bind_contract",
    "binary_path",
    "check_platform",
    "extraction_owner",
    "read_model_description",
    "reap_stale_extractions",
    "release_extraction",
]

#: Types a contract variable may have.
_REAL_TYPES = ("Real", "Float64")

#: Total drive torque (N.m) of the finite-difference sensitivity probe, split over the wheels.
FD_TORQUE_STEP = 0.4

#: FMU log messages kept (the last ones), for the error messages.
MESSAGES_KEPT = 50

#: Tolerance of the start-pose check, m and rad.
START_TOLERANCE = 1e-6

#: Largest speed a plant may report at the start, which is at rest, m/s.
START_SPEED_TOLERANCE = 1e-3

#: Largest total size of an FMU's unpacked files, bytes (a larger archive is refused).
MAX_EXTRACTED_BYTES = 2 * 1024**3

#: Largest ``modelDescription.xml`` read, bytes.
MAX_DESCRIPTION_BYTES = 256 * 1024**2


class PlantError(PlantFault):
    """Base class of every plant fault; the message is meant for the user."""


class PlantLoadError(PlantError):
    """The file is missing, not an FMU, or cannot run on this platform."""


class ContractError(PlantError):
    """The FMU does not satisfy the plant interface contract.

    Attributes
    ----------
    problems : list of str
        One line per missing or wrong variable.
    """

    def __init__(self, path: Path, problems: list[str]) -> None:
        self.problems = problems
        lines = "\n".join(f"  - {p}" for p in problems)
        super().__init__(f"{path}: does not satisfy plant contract v1:\n{lines}")


class PlantStepError(PlantError):
    """A step failed: bad input, an error status from the FMU, or NaN outputs."""


@dataclass(frozen=True)
class PlantInfo:
    """What the adapter learned from ``modelDescription.xml``.

    Attributes
    ----------
    path : pathlib.Path
        The FMU file.
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    kind : str
        ``"ME"`` or ``"CS"``: the interface the adapter uses.
    model_name : str
        The model's name.
    generation_tool : str
        The tool that exported the FMU, if declared.
    directional_derivatives : bool
        Whether the interface provides directional derivatives.
    can_get_set_state : bool
        Whether FMU state save/restore is supported.
    mapping : str or None
        The mapping file in use, if any.
    """

    path: Path
    fmi_version: str
    kind: str
    model_name: str
    generation_tool: str
    directional_derivatives: bool
    can_get_set_state: bool
    mapping: str | None = None


# --------------------------------------------------------------------------- reading


def _fmpy():
    import fmpy

    return fmpy


def _short(text: object, limit: int = 200) -> str:
    """``text`` on one line, cut to ``limit`` characters (hostile files can hold anything)."""
    one = " ".join(str(text).split())
    return one if len(one) <= limit else one[: limit - 3] + "..."


def _archive_members(path: Path) -> list[zipfile.ZipInfo]:
    """The archive's members, refused when they could not be extracted safely."""
    try:
        with zipfile.ZipFile(path) as zf:
            members = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise PlantLoadError(
            f"{path}: is not an FMU (unreadable zip archive: {_short(exc)})"
        ) from exc
    for info in members:
        name = info.filename
        parts = name.replace("\\", "/").split("/")
        if "\\" in name or name.startswith("/") or ":" in name or ".." in parts:
            raise PlantLoadError(
                f"{path}: the archive member {_short(name, 80)!r} would be written outside the "
                "FMU's folder (absolute path, drive letter, backslash or '..'); refused"
            )
    total = sum(info.file_size for info in members)
    if total > MAX_EXTRACTED_BYTES:
        raise PlantLoadError(
            f"{path}: the archive unpacks to {total / 1e9:.3g} GB, more than the "
            f"{MAX_EXTRACTED_BYTES / 1e9:.3g} GB an FMU may take; refused"
        )
    return members


def _check_description_text(path: Path, data: bytes) -> None:
    """Refuse a model description fmpy would misreport: not XML, wrong root, no version."""
    import xml.etree.ElementTree as ET

    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise PlantLoadError(
            f"{path}: invalid modelDescription.xml: it declares a DTD or entities, which an FMI "
            "model description never does (refused: entity expansion can exhaust memory)"
        )
    if not data.strip():
        raise PlantLoadError(f"{path}: invalid modelDescription.xml: the file is empty")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        line, column = getattr(exc, "position", (0, 0))
        what = str(exc).split(":")[0]
        raise PlantLoadError(
            f"{path}: invalid modelDescription.xml: not well-formed XML ({_short(what, 80)} at "
            f"line {line}, column {column + 1})"
        ) from None
    except (LookupError, ValueError) as exc:  # an encoding Python does not know
        raise PlantLoadError(
            f"{path}: invalid modelDescription.xml: cannot be decoded ({_short(exc, 80)})"
        ) from None
    tag = root.tag.rsplit("}", 1)[-1]
    if tag != "fmiModelDescription":
        raise PlantLoadError(
            f"{path}: invalid modelDescription.xml: the root element is <{_short(tag, 60)}>, "
            "not <fmiModelDescription>"
        )
    version = root.get("fmiVersion")
    if version is None:
        raise PlantLoadError(
            f"{path}: invalid modelDescription.xml: <fmiModelDescription> has no fmiVersion "
            "attribute"
        )
    why = fmi_version_problem(version)
    if why is not None:
        raise PlantLoadError(f"{path}: invalid modelDescription.xml: {why}")


#: The ``fmiVersion`` values read: FMI 2.0, and FMI 3.0 with its patch releases.
_FMI_VERSION = re.compile(r"2\.0|3\.0(\.\d{1,3})?")


def fmi_version_problem(version: str) -> str | None:
    """Why an ``fmiVersion`` attribute is not one this project reads, or None.

    Exactly ``"2.0"``, ``"3.0"`` or ``"3.0.N"`` (a patch release) is read; any
    other value, spaces included, is refused naming it as written.
    """
    if _FMI_VERSION.fullmatch(version):
        return None
    hint = ""
    if version.strip() != version and _FMI_VERSION.fullmatch(version.strip()):
        hint = f' (write fmiVersion="{version.strip()}", without the spaces)'
    return (
        f"fmiVersion={_short(repr(version), 40)} is not a version this reader knows: it reads "
        f'FMI 2.0 and 3.0, written exactly "2.0" or "3.0"{hint}'
    )


def read_model_description(path: str | Path):
    """Read and sanity-check an FMU's model description, or raise PlantLoadError.

    Before fmpy reads the XML (with schema validation) the archive and the XML
    are checked here, so that every way they can be broken gets a message that
    says what is wrong: members that would be written outside the extraction
    folder, an archive that unpacks to more than :data:`MAX_EXTRACTED_BYTES`, a
    corrupt member, XML that is not well-formed, a DTD or entity declarations,
    a root element other than ``fmiModelDescription``, a missing or unsupported
    ``fmiVersion``.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.

    Returns
    -------
    fmpy.model_description.ModelDescription
    """
    path = Path(path)
    if not path.exists():
        raise PlantLoadError(f"{path}: no such FMU file")
    if not path.is_file():
        raise PlantLoadError(f"{path}: is {file_kind(path.stat().st_mode)}, not an FMU file")
    if not zipfile.is_zipfile(path):
        raise PlantLoadError(f"{path}: is not an FMU (not a zip archive)")
    members = {info.filename: info for info in _archive_members(path)}
    if "modelDescription.xml" not in members:
        raise PlantLoadError(f"{path}: is not an FMU (no modelDescription.xml in the archive)")
    if members["modelDescription.xml"].file_size > MAX_DESCRIPTION_BYTES:
        raise PlantLoadError(
            f"{path}: modelDescription.xml is {members['modelDescription.xml'].file_size / 1e6:.3g}"
            f" MB, more than the {MAX_DESCRIPTION_BYTES / 1e6:.3g} MB read; refused"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            data = zf.read("modelDescription.xml")
    except (
        zipfile.BadZipFile,
        zlib.error,
        OSError,
        ValueError,
        EOFError,
        NotImplementedError,
    ) as exc:
        raise PlantLoadError(
            f"{path}: is not an FMU (modelDescription.xml cannot be unpacked: {_short(exc)})"
        ) from exc
    _check_description_text(path, data)
    from fmpy.model_description import read_model_description as fmpy_read

    try:
        md = fmpy_read(str(path), validate=True)
    except Exception as exc:  # fmpy raises ValidationError, plain Exception, lxml errors
        problems = [str(p) for p in getattr(exc, "problems", None) or []]
        if problems:
            first = _short(problems[0])
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            detail = f"{first}{more}"
        else:
            text = str(exc).strip()
            detail = _short(text.splitlines()[0]) if text else type(exc).__name__
            if isinstance(exc, KeyError | IndexError | AttributeError | TypeError):
                # fmpy stumbled over a reference it could not resolve
                detail = f"inconsistent content ({type(exc).__name__}: {detail})"
        raise PlantLoadError(f"{path}: invalid modelDescription.xml: {detail}") from exc
    why = fmi_version_problem(str(md.fmiVersion))
    if why is not None:
        raise PlantLoadError(f"{path}: invalid modelDescription.xml: {why}")
    return md


_read_description = read_model_description  # the name used before the mapping support


def binary_path(md: Any, kind: str) -> str:
    """Path inside the FMU of the binary this platform needs for interface ``kind``.

    Parameters
    ----------
    md : fmpy ModelDescription
    kind : {"ME", "CS"}

    Returns
    -------
    str
        E.g. ``binaries/x86_64-linux/reference.so`` (FMI 3.0) or
        ``binaries/linux64/robot.so`` (FMI 2.0).
    """
    import sysconfig

    fmpy = _fmpy()
    iface = md.modelExchange if kind == "ME" else md.coSimulation
    fmi3 = str(md.fmiVersion).startswith("3.")
    folder = fmpy.platform_tuple if fmi3 else fmpy.platform
    suffix = sysconfig.get_config_var("SHLIB_SUFFIX") or ".so"
    if sys.platform == "darwin":
        suffix = ".dylib"
    elif sys.platform == "win32":
        suffix = ".dll"
    return f"binaries/{folder}/{iface.modelIdentifier}{suffix}"


def check_platform(path: Path, md: Any, kind: str) -> None:
    """Raise :class:`PlantLoadError` unless the FMU has a binary for this platform."""
    wanted = binary_path(md, kind)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if wanted not in names and any(n.startswith(wanted + "/") for n in names):
        raise PlantLoadError(
            f"{path}: {wanted} is a folder in the archive, not the shared library this "
            "platform needs; the FMU was packed wrongly (put the library file at that path)"
        )
    if wanted not in names:
        have = sorted(
            {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
        )
        raise PlantLoadError(
            f"{path}: no binary for this platform (expected {wanted}); "
            f"binaries in the FMU: {', '.join(have) or 'none'}"
        )


# --------------------------------------------------------------------------- extraction

#: Prefix of the folders FMUs are unpacked into, in the temp dir; ``p<pid>-`` follows.
EXTRACT_PREFIX = "gaavoid-fmu-"


@dataclass
class _Extraction:
    folder: str
    owner: int  # process id that made it (a forked child must not remove it)
    users: int = 0


#: Unpacked FMUs of this process: (resolved path, mtime_ns, size) -> extraction.
_EXTRACTIONS: dict[tuple[str, int, int], _Extraction] = {}
_EXIT_HOOKED = False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # someone else's process: alive
    return True


def extraction_owner(folder: str | Path) -> int | None:
    """The process id an extraction folder's name records, or ``None`` if it is not one."""
    name = Path(folder).name
    if not name.startswith(EXTRACT_PREFIX + "p"):
        return None
    digits = name[len(EXTRACT_PREFIX) + 1 :].split("-", 1)[0]
    return int(digits) if digits.isdigit() else None


def reap_stale_extractions(temp_dir: str | Path | None = None) -> list[Path]:
    """Remove the unpacked FMUs whose owner process is gone (it crashed or was killed).

    Every extraction folder's name holds its owner's process id; a folder
    whose owner no longer runs is left over from a process that could not
    clean up (killed with SIGKILL, crashed inside an FMU).  Called before every
    new extraction, so left-overs never pile up.

    Parameters
    ----------
    temp_dir : str or pathlib.Path, optional
        Where to look; default :func:`tempfile.gettempdir`.

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    where = Path(temp_dir if temp_dir is not None else tempfile.gettempdir())
    removed: list[Path] = []
    try:
        entries = list(where.glob(EXTRACT_PREFIX + "p*"))
    except OSError:
        return removed
    for folder in entries:
        pid = extraction_owner(folder)
        if pid is None or _pid_alive(pid) or not folder.is_dir():
            continue
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            removed.append(folder)
    return removed


def _remove_own_extractions() -> None:
    for key, entry in list(_EXTRACTIONS.items()):
        if entry.owner == os.getpid():
            shutil.rmtree(entry.folder, ignore_errors=True)
        _EXTRACTIONS.pop(key, None)


def acquire_extraction(path: str | Path) -> str:
    """The folder an FMU is unpacked into, unpacked once per process and shared.

    Each call must be paired with :func:`release_extraction`; the folder is
    removed when its last user releases it, and in any case when the process
    exits.  The binaries of the project's own FMUs that :class:`Plant` keeps
    loaded between two instances are unloaded before their folder is removed.
    A folder left by a process that died without cleaning up is removed by the
    next extraction in any process (:func:`reap_stale_extractions`).

    Raises
    ------
    PlantLoadError
        The archive cannot be unpacked.
    """
    global _EXIT_HOOKED

    fmu = Path(path).resolve()
    st = fmu.stat()
    key = (str(fmu), st.st_mtime_ns, st.st_size)
    entry = _EXTRACTIONS.get(key)
    if entry is None or entry.owner != os.getpid() or not Path(entry.folder).is_dir():
        reap_stale_extractions()
        folder = tempfile.mkdtemp(prefix=f"{EXTRACT_PREFIX}p{os.getpid()}-")
        try:
            _fmpy().extract(str(fmu), unzipdir=folder)
        except Exception as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise PlantLoadError(f"{path}: cannot extract the archive: {_short(exc)}") from exc
        entry = _Extraction(folder, os.getpid())
        _EXTRACTIONS[key] = entry
        if not _EXIT_HOOKED:
            atexit.register(_remove_own_extractions)
            _EXIT_HOOKED = True
    entry.users += 1
    return entry.folder


#: Loaded binaries of the project's own FMUs with no live instance, kept for the next instance
#: of the same FMU in this process while its unpacked folder is in use: (folder, model
#: identifier, fmpy class, instance name) -> fmpy objects.  Loading a binary (fmpy binds every
#: FMI function) costs more than a run's first hundred frames, and every run resets its plant.
_IDLE_BINARIES: dict[tuple[str, str, str, str], list[Any]] = {}
_IDLE_PER_KEY = 2


def _unload_idle(folder: str) -> None:
    """Unload the idle binaries loaded from ``folder`` (before the folder is removed)."""
    for key in [k for k in _IDLE_BINARIES if k[0] == folder]:
        for fmu in _IDLE_BINARIES.pop(key):
            try:
                fmu.freeLibrary()
            except Exception:
                pass


def release_extraction(folder: str) -> None:
    """Give back a folder from :func:`acquire_extraction`; the last user removes it."""
    for key, entry in list(_EXTRACTIONS.items()):
        if entry.folder == folder:
            entry.users -= 1
            if entry.users <= 0:
                _EXTRACTIONS.pop(key, None)
                _unload_idle(folder)
                if entry.owner == os.getpid():
                    shutil.rmtree(folder, ignore_errors=True)
            return


# --------------------------------------------------------------------------- binding


@dataclass(frozen=True)
class BindingRow:
    """One line of the contract check, as ``gaavoid check-fmu`` prints it.

    Attributes
    ----------
    role : str
        ``"input"``, ``"output"``, ``"start"`` or ``"parameter"``.
    name : str
        Contract name (for a fan-in the summed names joined by ``+``; for a
        mapping parameter the FMU name).
    unit : str
        Contract unit (``""`` for parameters).
    variable : str
        FMU variable bound to it (``""`` when none).
    fmu_unit : str
        Unit the FMU declares for it (``""`` when undeclared).
    conversion : str
        The conversion applied (``""`` for none).
    status : str
        ``found``, ``mapped``, ``fan-in``, ``ignored``, ``fallback``,
        ``default``, ``set``, ``missing``, ``wrong unit``, ``wrong causality``
        or ``wrong type``.
    problem : str or None
        The problem line, when this row fails the check.
    """

    role: str
    name: str
    unit: str
    variable: str
    fmu_unit: str
    conversion: str
    status: str
    problem: str | None = None


@dataclass(frozen=True)
class _InputChannel:
    """One FMU input: ``FMU value = (weights @ contract inputs - offset) / scale``."""

    vr: int
    variable: str
    weights: np.ndarray
    scale: float
    offset: float


@dataclass(frozen=True)
class _OutputChannel:
    """One contract output: ``contract = scale * FMU value + offset``."""

    vr: int
    variable: str
    scale: float
    offset: float
    contract: str = ""  # the contract output it carries (mapping v2: not all have a channel)


@dataclass(frozen=True)
class ContractBinding:
    """The contract bound to one FMU's variables, with every problem found.

    Attributes
    ----------
    rows : tuple of BindingRow
        One per contract variable, start value, fan-in and mapping parameter.
    problems : tuple of str
        One line per problem; empty when the FMU satisfies the contract.
    warnings : tuple of str
        Things that work but deserve a look (ignored inputs, FMU inputs fed by
        nothing, start values the plant cannot take).
    """

    rows: tuple[BindingRow, ...]
    problems: tuple[str, ...]
    warnings: tuple[str, ...]
    inputs: tuple[_InputChannel, ...] = ()
    outputs: tuple[_OutputChannel, ...] = ()
    start: dict[str, tuple[str, Conversion]] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    reads: tuple[tuple[str, int], ...] = ()  # (FMU name, vr) read for output expressions

    @property
    def ok(self) -> bool:
        """True when there is no problem."""
        return not self.problems


def _declared_unit(var: Any) -> str:
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
    return (unit or "").strip()


def _settable_start(var: Any) -> bool:
    """Whether a variable's value may be set before initialisation (a start value)."""
    if var.causality == "parameter":
        return var.variability in ("fixed", "tunable")
    if var.causality == "input":
        return True
    return var.causality in ("local", "output") and var.initial in ("exact", "approx")


def bind_contract(
    variables: Sequence[Any],
    mapping: PlantMapping | None = None,
    unit_definitions: Sequence[Any] | None = None,
) -> ContractBinding:
    """Bind the contract to an FMU's variables, directly or through a mapping.

    Parameters
    ----------
    variables : sequence of fmpy ModelVariable
        ``modelDescription.modelVariables``.
    mapping : PlantMapping, optional
        The mapping; ``None`` binds every contract name to the FMU variable of
        the same name.
    unit_definitions : sequence of fmpy Unit, optional
        ``modelDescription.unitDefinitions``: a unit whose definition is not the
        contract quantity (e.g. a rate bound to the steering angle) is a problem
        (:func:`gaavoid_cosim.fmi.units.dimension_problem`).

    Returns
    -------
    ContractBinding
        Every row and every problem (the check never stops at the first one).
    """
    mapping = mapping or PlantMapping()
    by_name = {v.name: v for v in variables}
    rows: list[BindingRow] = []
    problems: list[str] = []
    warnings: list[str] = []
    input_names = list(contract.INPUTS)
    in_channels: list[_InputChannel] = []
    out_channels: list[_OutputChannel] = []
    reads: dict[str, int] = {}  # FMU variables the mapping's output expressions read

    def check_var(
        role: str,
        name: str,
        unit: str,
        variable: str,
        conv: Conversion,
        causality: str,
        mapped: bool,
    ) -> tuple[Any | None, BindingRow]:
        """Check one bound variable; returns (variable or None, row)."""
        var = by_name.get(variable)
        label = f"{name}: mapped to {variable}, which" if mapped else f"{name}:"
        conv_text = conv.describe()
        ok_status = "mapped" if mapped else "found"
        if var is None:
            msg = (
                f"{name}: mapped to {variable!r}, which the FMU does not declare"
                if mapped
                else f"{name}: missing (contract {causality}, unit {unit})"
            )
            return None, BindingRow(role, name, unit, variable, "", conv_text, "missing", msg)
        fmu_unit = _declared_unit(var)
        if causality == "start":
            if not _settable_start(var):
                msg = (
                    f"{label} cannot be set before initialisation (causality "
                    f"{var.causality}, variability {var.variability}, initial {var.initial})"
                )
                if not mapped:
                    msg = f"{name}: {variable} " + msg[len(label) + 1 :]
                return None, BindingRow(
                    role, name, unit, variable, fmu_unit, conv_text, "wrong causality", msg
                )
        elif var.causality != causality:
            msg = (
                f"{label} has causality {var.causality}, contract says {causality}"
                if mapped
                else f"{name}: causality is {var.causality}, contract says {causality}"
            )
            return None, BindingRow(
                role, name, unit, variable, fmu_unit, conv_text, "wrong causality", msg
            )
        if var.type not in _REAL_TYPES:
            msg = (
                f"{label} has type {var.type}, contract needs a real number"
                if mapped
                else f"{name}: type is {var.type}, contract needs a real number"
            )
            return None, BindingRow(
                role, name, unit, variable, fmu_unit, conv_text, "wrong type", msg
            )
        dim = dimension_problem(name, variable, fmu_unit, unit, unit_definitions)
        if dim is not None:
            return None, BindingRow(
                role, name, unit, variable, fmu_unit, conv_text, "wrong unit", dim
            )
        expected = conv.unit or unit
        if not contract.same_unit(expected, fmu_unit or None):
            if conv.unit:
                msg = f"{name}: {variable} has unit {fmu_unit!r}, the mapping says {conv.unit!r}"
            elif mapped:
                msg = (
                    f"{name}: {variable} has unit {fmu_unit!r}, contract says {unit!r} "
                    "(give 'unit' and 'scale' in the mapping)"
                )
            else:
                msg = (
                    f"{name}: unit is {fmu_unit!r}, contract says {unit!r} "
                    "(a mapping file can convert it: unit and scale)"
                )
            return None, BindingRow(
                role, name, unit, variable, fmu_unit, conv_text, "wrong unit", msg
            )
        return var, BindingRow(role, name, unit, variable, fmu_unit, conv_text, ok_status)

    # inputs -------------------------------------------------------------------
    for name, unit in contract.INPUTS.items():
        if mapping.fan_in_of(name) is not None:
            continue
        target = mapping.inputs.get(name)
        if target is not None and target.ignore:
            rows.append(BindingRow("input", name, unit, "", "", "", "ignored"))
            warnings.append(f"{name}: ignored by the mapping; the controllers' {name} is dropped")
            continue
        variable = target.variable if target is not None else name
        conv = target.conversion if target is not None else Conversion()
        unit = target.contract_unit if target is not None else unit  # rad/s: a rate command
        var, row = check_var("input", name, unit, str(variable), conv, "input", target is not None)
        if target is not None and target.command == "rate":
            text = "rate servo" + (f"; {row.conversion}" if row.conversion else "")
            row = BindingRow(
                row.role,
                row.name,
                row.unit,
                row.variable,
                row.fmu_unit,
                text,
                row.status,
                row.problem,
            )
        rows.append(row)
        if var is None:
            problems.append(row.problem or "")
            continue
        w = np.zeros(len(input_names))
        w[input_names.index(name)] = 1.0
        in_channels.append(_InputChannel(var.valueReference, var.name, w, conv.scale, conv.offset))
    for fan in mapping.fan_in:
        label = "+".join(fan.sources)
        unit = contract.INPUTS[fan.sources[0]]
        var, row = check_var("input", label, unit, fan.variable, fan.conversion, "input", True)
        weights = ", ".join(f"{w:g}" for w in fan.weights)
        row = BindingRow(
            row.role,
            row.name,
            row.unit,
            row.variable,
            row.fmu_unit,
            (f"sum, weights {weights}" + (f"; {row.conversion}" if row.conversion else "")),
            "fan-in" if var is not None else row.status,
            row.problem,
        )
        rows.append(row)
        if var is None:
            problems.append(row.problem or "")
            continue
        w = np.zeros(len(input_names))
        for s, weight in zip(fan.sources, fan.weights, strict=True):
            w[input_names.index(s)] = weight
        in_channels.append(
            _InputChannel(
                var.valueReference, var.name, w, fan.conversion.scale, fan.conversion.offset
            )
        )
    fed = {c.variable for c in in_channels}
    for v in variables:
        if v.causality == "input" and v.name not in fed:
            warnings.append(f"FMU input {v.name} is fed by no contract input; it keeps its start")

    # outputs ------------------------------------------------------------------
    for name, unit in contract.OUTPUTS.items():
        expr = mapping.derived.get(name)
        if expr is not None:  # mapping v2: an expression over FMU variables
            bad = []
            for ref in expr.names:
                ref_var = by_name.get(ref)
                if ref_var is None:
                    bad.append(
                        f"{name}: the expression {expr.text!r} reads {ref!r}, "
                        "which the FMU does not declare"
                    )
                elif ref_var.type not in _REAL_TYPES:
                    bad.append(
                        f"{name}: the expression {expr.text!r} reads {ref}, of type "
                        f"{ref_var.type}; it needs a real number"
                    )
                else:
                    reads[ref] = ref_var.valueReference
            rows.append(
                BindingRow(
                    "output",
                    name,
                    unit,
                    ", ".join(expr.names) or "-",
                    "",
                    f"= {expr.text}",
                    "missing" if bad else "derived",
                    bad[0] if bad else None,
                )
            )
            problems.extend(bad)
            continue
        target = mapping.outputs.get(name)
        variable = target.variable if target is not None else name
        conv = target.conversion if target is not None else Conversion()
        var, row = check_var(
            "output", name, unit, str(variable), conv, "output", target is not None
        )
        rows.append(row)
        if var is None:
            problems.append(row.problem or "")
            continue
        out_channels.append(
            _OutputChannel(var.valueReference, var.name, conv.scale, conv.offset, name)
        )

    # start values -------------------------------------------------------------
    start: dict[str, tuple[str, Conversion]] = {}
    for name, unit in contract.START.items():
        target = mapping.start.get(name)
        if target is not None:
            var, row = check_var(
                "start", name, unit, str(target.variable), target.conversion, "start", True
            )
            rows.append(row)
            if var is None:
                problems.append(row.problem or "")
            else:
                start[name] = (var.name, target.conversion)
            continue
        candidates = contract.START_FALLBACKS[name]
        chosen = next((c for c in candidates if c in by_name), None)
        if chosen is None and mapping.start_strategy == "transform":
            rows.append(BindingRow("start", name, unit, "", "", "frame moved", "transform"))
            continue
        if chosen is None:
            rows.append(BindingRow("start", name, unit, "", "", "", "default"))
            warnings.append(
                f"{name}: the FMU has no {' or '.join(candidates)}; the plant starts at its "
                "own default, which must agree with the scenario"
            )
            continue
        var, row = check_var("start", name, unit, chosen, Conversion(), "start", False)
        if var is not None and chosen != name:
            row = BindingRow(
                row.role,
                row.name,
                row.unit,
                row.variable,
                row.fmu_unit,
                row.conversion,
                "fallback",
            )
        rows.append(row)
        if var is None:
            problems.append(row.problem or "")
        else:
            start[name] = (var.name, Conversion())

    # mapping parameters ---------------------------------------------------------
    for name, value in mapping.parameters.items():
        var = by_name.get(name)
        if var is None:
            msg = f"[parameters] {name}: the FMU declares no such variable"
            rows.append(BindingRow("parameter", name, "", name, "", f"= {value:g}", "missing", msg))
            problems.append(msg)
        elif not _settable_start(var) or var.type not in _REAL_TYPES:
            msg = (
                f"[parameters] {name}: cannot be set (causality {var.causality}, "
                f"variability {var.variability}, type {var.type})"
            )
            rows.append(
                BindingRow(
                    "parameter",
                    name,
                    "",
                    name,
                    _declared_unit(var),
                    f"= {value:g}",
                    "wrong causality",
                    msg,
                )
            )
            problems.append(msg)
        else:
            rows.append(
                BindingRow("parameter", name, "", name, _declared_unit(var), f"= {value:g}", "set")
            )

    return ContractBinding(
        rows=tuple(rows),
        problems=tuple(problems),
        warnings=tuple(warnings),
        inputs=tuple(in_channels),
        outputs=tuple(out_channels),
        start=start,
        parameters=dict(mapping.parameters),
        reads=tuple(reads.items()),
    )


# --------------------------------------------------------------------------- adapter


_INPUT_INDEX = {name: i for i, name in enumerate(contract.INPUTS)}


def _reraise(exc: BaseException) -> None:
    raise exc


def _scalar_sensitivity(av: float, bv: float, h: float, scale: float) -> float | None:
    """``b (e^{a h} - 1) / a`` of a scalar speed, times ``scale``; None when not finite."""
    if not (math.isfinite(av) and math.isfinite(bv)):
        return None
    sens = bv * h if abs(av * h) < 1e-9 else bv * math.expm1(av * h) / av
    return float(scale * sens)


#: The contract inputs in order, as a dict's keys compare (a full set of inputs).
_INPUT_NAMES = list(contract.INPUTS)
#: Bounds of the inputs in contract order (:data:`~gaavoid_cosim.core.contract.INPUT_RANGES`).
_INPUT_LO = tuple(contract.INPUT_RANGES[n].lo for n in _INPUT_NAMES)
_INPUT_HI = tuple(contract.INPUT_RANGES[n].hi for n in _INPUT_NAMES)


class _HeldInputs:
    """Stand-in for fmpy's input object: inputs are set once per step and held."""

    def apply(self, time: float, continuous: bool = True, discrete: bool = True) -> None:
        return None


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a degree-12 Taylor polynomial.

    Small matrices only (the plant's linearisation, n < 50); relative accuracy
    about 1e-13 for well-conditioned ones.  (scipy's ``expm`` costs ~15 ms for
    a 12 x 12 matrix here, two orders of magnitude more.)
    """
    norm = float(np.abs(m).sum(axis=1).max()) if m.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    x = m / (2.0**squarings)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 13):
        term = term @ x / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Plant:
    """A plant FMU behind the contract names.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    kind : {"auto", "ME", "CS"}
        Interface to use; ``"auto"`` prefers Co-Simulation when the FMU offers
        both, since the exporter then chose its own solver.
    rtol : float
        Relative tolerance of the CVode solver for Model Exchange (absolute
        tolerance is ``rtol`` times each state's nominal value).
    instance_name : str
        Name given to the FMU instance.
    mapping : PlantMapping, str or pathlib.Path, optional
        A mapping (or its TOML file).  ``None`` uses ``<stem>.map.toml`` beside
        the FMU when it exists, else binds the contract names directly.
    sensitivity : {"auto", "none"}
        ``"none"`` turns :meth:`speed_sensitivity` off (always ``None``).
    unzip_dir : str or pathlib.Path, optional
        A folder the FMU is already unpacked into (by another process, which
        also removes it); default: unpacked once per process
        (:func:`acquire_extraction`) and released at :meth:`close`.

    Raises
    ------
    PlantLoadError
        The file is missing, corrupt or has no binary for this platform.
    MappingError
        The mapping file is unreadable or breaks the schema.
    ContractError
        Contract variables are missing or have the wrong causality or unit.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        kind: str = "auto",
        rtol: float = 1e-6,
        instance_name: str = "plant",
        mapping: PlantMapping | str | Path | None = None,
        sensitivity: str = "auto",
        unzip_dir: str | Path | None = None,
    ) -> None:
        self.path = Path(path)
        if kind not in ("auto", "ME", "CS"):
            raise ValueError(f"Plant: kind must be 'auto', 'ME' or 'CS', got {kind!r}")
        if not (0 < rtol < 1):
            raise ValueError(f"Plant: rtol must be in (0, 1), got {rtol!r}")
        if sensitivity not in ("auto", "none"):
            raise ValueError(f"Plant: sensitivity must be 'auto' or 'none', got {sensitivity!r}")
        self.rtol = float(rtol)
        self._instance_name = instance_name
        self._unzip_dir = ""
        self._owns_dir = False
        #: Called with the name of each stage a call enters (``"doStep"``, ...), or None.
        self.stage_hook: Any = None
        self._fmu: Any = None
        self._binary_key: tuple[str, str, str, str] = ("", "", "", "")
        self._calls: FrameCalls | None = None
        self._solver: Any = None
        self._instantiated = self._initialised = self._fatal = False
        self.messages: deque[str] = deque(maxlen=MESSAGES_KEPT)
        self._md = read_model_description(self.path)
        # The project's own builds: a freed instance leaves its binary loaded for the next
        self._reuse_binary = str(self._md.generationTool or "").endswith("plant_models.export")
        self.mapping = self._resolve_mapping(mapping)
        self.info = self._choose_interface(kind)
        self._check_platform()
        self._vars = {v.name: v for v in self._md.modelVariables}
        self.binding = bind_contract(
            self._md.modelVariables, self.mapping, self._md.unitDefinitions
        )
        if self.binding.problems:
            raise ContractError(self.path, list(self.binding.problems))
        self._channels_in = self.binding.inputs
        self._channels_out = self.binding.outputs
        self._in_vrs = [c.vr for c in self._channels_in]
        self._out_vrs = [c.vr for c in self._channels_out]
        # Mapping v2 (gaavoid_cosim.fmi.adapters): steering-rate servo, output
        # expressions, frame transform, start-pose strategy.  Called in
        # _fmu_inputs, _read_outputs and reset_pose; None for a plain mapping.
        self.adapter: MappingAdapter | None = None
        self._read_vrs: list[int] = []
        self._step_h: float | None = None
        if self.mapping.needs_adapter:
            self.adapter = MappingAdapter(
                self.mapping,
                [c.contract for c in self._channels_out],
                [name for name, _ in self.binding.reads],
            )
            self._read_vrs = [vr for _, vr in self.binding.reads]
        self._in_matrix = np.array([c.weights for c in self._channels_in]).reshape(
            len(self._channels_in), len(contract.INPUTS)
        )
        self._in_scale = np.array([c.scale for c in self._channels_in])
        self._in_offset = np.array([c.offset for c in self._channels_in])
        self._out_scale = np.array([c.scale for c in self._channels_out])
        self._out_offset = np.array([c.offset for c in self._channels_out])
        # The contract names bound as they are (no mapping): no conversion per frame
        self._plain_in = (
            self.adapter is None
            and self._in_matrix.shape[0] == self._in_matrix.shape[1]
            and np.array_equal(self._in_matrix, np.eye(len(contract.INPUTS)))
            and not self._in_offset.any()
            and bool((self._in_scale == 1.0).all())
        )
        self._plain_out = (
            self.adapter is None
            and not self._out_offset.any()
            and bool((self._out_scale == 1.0).all())
        )
        # CoSimulation with the contract bound as it is: step() sets, steps and
        # reads in one Python call (_step_plain_cs).
        self._plain_cs = self._plain_in and self._plain_out and self.info.kind == "CS"
        if unzip_dir is not None:
            self._unzip_dir, self._owns_dir = str(unzip_dir), False
        else:
            self._unzip_dir, self._owns_dir = acquire_extraction(self.path), True
        self._time = 0.0
        self._held = np.zeros(len(contract.INPUTS))
        self._sens: Any = self._sensitivity_plan() if sensitivity == "auto" else None
        self._prepared: tuple[Any, ...] | None = None  # speed_sensitivity's calls, per instance

    # ------------------------------------------------------------------ loading

    def _resolve_mapping(self, mapping: PlantMapping | str | Path | None) -> PlantMapping:
        if isinstance(mapping, PlantMapping):
            return mapping
        if mapping is not None:
            return load_mapping(mapping)
        side = sidecar_path(self.path)
        return load_mapping(side) if side.is_file() else PlantMapping()

    def _choose_interface(self, kind: str) -> PlantInfo:
        md = self._md
        offers = {"ME": md.modelExchange, "CS": md.coSimulation}
        if kind == "auto":
            kind = "CS" if offers["CS"] is not None else "ME"
        iface = offers[kind]
        if iface is None:
            available = [k for k, v in offers.items() if v is not None] or ["none"]
            raise PlantLoadError(
                f"{self.path}: has no {kind} interface (offers: {', '.join(available)})"
            )
        return PlantInfo(
            path=self.path,
            fmi_version="3.0" if str(md.fmiVersion).startswith("3.") else "2.0",
            kind=kind,
            model_name=md.modelName or "",
            generation_tool=md.generationTool or "",
            directional_derivatives=self._declares_directional_derivatives(kind),
            can_get_set_state=bool(getattr(iface, "canGetAndSetFMUstate", False)),
            mapping=str(self.mapping.source) if self.mapping.source is not None else None,
        )

    def _declares_directional_derivatives(self, kind: str) -> bool:
        """Read the flag from the XML: fmpy 0.3.32 maps only FMI 2.0's spelling."""
        import xml.etree.ElementTree as ET

        with zipfile.ZipFile(self.path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        element = root.find("ModelExchange" if kind == "ME" else "CoSimulation")
        if element is None:
            return False
        flag = element.get("providesDirectionalDerivatives") or element.get(
            "providesDirectionalDerivative", "false"
        )
        return (flag or "").strip().lower() == "true"

    def _check_platform(self) -> None:
        check_platform(self.path, self._md, self.info.kind)

    def has_variable(self, name: str) -> bool:
        """Whether the FMU declares a variable of this name."""
        return name in self._vars

    # ---------------------------------------------------------------- lifecycle

    def start_values(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        """FMU start values (by FMU name, FMU units) for a start pose.

        Parameters
        ----------
        x0, y0 : float
            Start position of the body centre, m.
        course0 : float
            Start course (direction of travel), rad.

        Returns
        -------
        dict
            Only the start values the plant can take (see :data:`contract.START`).
        """
        if self.adapter is not None:  # mapping v2: the pose in the FMU's frame
            x0, y0, course0 = self.adapter.start_pose(x0, y0, course0)
        pose = {"x0": float(x0), "y0": float(y0), "course0": float(course0)}
        out = {}
        for name, (variable, conv) in self.binding.start.items():
            out[variable] = conv.to_fmu(pose[name])
        return out

    def reset_pose(
        self, x0: float, y0: float, course0: float, start_time: float = 0.0
    ) -> dict[str, float]:
        """Reset the plant to a start pose (robot at rest) and check it got there.

        Parameters
        ----------
        x0, y0 : float
            Start position of the body centre, m.
        course0 : float
            Start course, rad.
        start_time : float
            Simulation time at the start, s.

        Returns
        -------
        dict
            The contract outputs after initialisation.

        Raises
        ------
        PlantError
            The plant does not start at the pose (within 1e-6 m / rad): its
            start values could not be routed (declare ``x0``/``y0``/``course0``
            or map them in the mapping file's ``[start]`` table).
        """
        if self.adapter is not None:
            self.adapter.begin()
        out = self.reset(self.start_values(x0, y0, course0), start_time)
        if self.adapter is not None:  # mapping v2 [start] strategy = "transform": move the frame
            vector = np.array([out[n] for n in contract.OUTPUTS])
            if self.adapter.started(x0, y0, course0, vector):
                out = self.outputs()
        wrong = []
        if abs(out["x"] - x0) > START_TOLERANCE:
            wrong.append(f"x = {out['x']:.6g} m (asked {x0:.6g})")
        if abs(out["y"] - y0) > START_TOLERANCE:
            wrong.append(f"y = {out['y']:.6g} m (asked {y0:.6g})")
        if abs(_wrap(out["course"] - course0)) > START_TOLERANCE:
            wrong.append(f"course = {out['course']:.6g} rad (asked {course0:.6g})")
        if wrong:
            routes = ", ".join(f"{k} -> {v}" for k, (v, _) in self.binding.start.items())
            raise PlantError(
                f"{self.path}: the plant does not start at the scenario's start pose: "
                + "; ".join(wrong)
                + f" (start values routed: {routes or 'none'}; declare x0/y0/course0 in the "
                "FMU or route them in the mapping file's [start] table)"
            )
        if abs(out["v"]) > START_SPEED_TOLERANCE:
            raise PlantError(
                f"{self.path}: the plant does not start at rest: v = {out['v']:.6g} m/s after "
                "initialisation (a run starts with the robot standing; check the FMU's start "
                "speed, and the unit and scale of v)"
            )
        return out

    def reset(
        self, start_values: Mapping[str, float] | None = None, start_time: float = 0.0
    ) -> dict[str, float]:
        """Create a fresh instance, apply start values and initialise it.

        The mapping's ``[parameters]`` are applied first, then ``start_values``.

        Parameters
        ----------
        start_values : mapping of str to float, optional
            Values for parameters or states by FMU variable name (e.g. ``x0``),
            in FMU units.
        start_time : float
            Simulation time at the start, s.

        Returns
        -------
        dict
            The contract outputs after initialisation.
        """
        self._free_instance()
        values = dict(self.binding.parameters)
        values.update(start_values or {})
        unknown = sorted(set(values) - set(self._vars))
        if unknown:
            raise PlantError(f"{self.path}: no variables named {', '.join(unknown)}")
        for name, value in values.items():
            if not math.isfinite(float(value)):
                raise PlantError(f"{self.path}: start value of {name} is {value}")
        self._held = np.zeros(len(contract.INPUTS))
        self._time = float(start_time)
        try:
            self._stage("instantiate")
            self._instantiate()
            self._stage("initialise")
            self._initialise(values, start_time)
        except PlantError:
            self._free_instance()
            raise
        except Exception as exc:
            self._free_instance()
            detail = f"; FMU says: {self.messages[-1]}" if self.messages else ""
            raise PlantError(f"{self.path}: initialisation failed: {exc}{detail}") from exc
        try:
            self._stage("read outputs")
            return self.outputs()
        except PlantError:
            self._free_instance()
            raise

    def _instantiate(self) -> None:
        iface = self._md.modelExchange if self.info.kind == "ME" else self._md.coSimulation
        cls: Any
        if self.info.fmi_version == "3.0":
            from fmpy.fmi3 import FMU3Model, FMU3Slave

            cls = FMU3Model if self.info.kind == "ME" else FMU3Slave
        else:
            from fmpy.fmi2 import FMU2Model, FMU2Slave

            cls = FMU2Model if self.info.kind == "ME" else FMU2Slave
        key = (self._unzip_dir, iface.modelIdentifier, cls.__name__, self._instance_name)
        idle = _IDLE_BINARIES.get(key) if self._reuse_binary else None
        try:
            fmu = (
                idle.pop()
                if idle
                else cls(
                    guid=self._md.guid
                    if self.info.fmi_version == "2.0"
                    else self._md.instantiationToken,
                    unzipDirectory=self._unzip_dir,
                    modelIdentifier=iface.modelIdentifier,
                    instanceName=self._instance_name,
                )
            )
        except Exception as exc:
            raise PlantLoadError(f"{self.path}: the FMU's binary cannot be loaded: {exc}") from exc
        self._binary_key = key
        self._fmu = fmu
        self._instantiated = self._initialised = False
        try:
            # Logging on: an FMU's error messages explain its error statuses.
            if self.info.fmi_version == "3.0":
                fmu.instantiate(logMessage=self._log_message(), loggingOn=True)
            else:
                fmu.instantiate(callbacks=self._fmi2_callbacks(), loggingOn=True)
            self._instantiated = fmu.component is not None
            self._calls = FrameCalls(
                fmu, self.info.fmi_version, self._in_vrs, self._out_vrs + self._read_vrs
            )
        except Exception as exc:
            detail = f"; FMU says: {self.messages[-1]}" if self.messages else ""
            raise PlantLoadError(
                f"{self.path}: the FMU could not be instantiated: {exc}{detail}"
            ) from exc

    def _log_message(self):
        """A logger callback that keeps the FMU's last messages instead of printing them."""
        self.messages = deque(maxlen=MESSAGES_KEPT)
        messages = self.messages

        if self.info.fmi_version == "3.0":

            def log3(env, status, category, message):
                messages.append(" ".join(message.decode("utf-8", "replace").split()))

            return log3

        def log2(env, instance_name, status, category, message):
            messages.append(" ".join(message.decode("utf-8", "replace").split()))

        return log2

    def _fmi2_callbacks(self):
        """FMI 2.0 callbacks whose (variadic) logger keeps the messages in :attr:`messages`."""
        from ctypes import byref

        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log_message())
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(byref(callbacks))
        except Exception:  # pragma: no cover - the proxy ships with fmpy
            pass
        self._callbacks = callbacks  # the FMU keeps the pointer: keep the object alive
        return callbacks

    def _set_start_values(self, start_values: Mapping[str, float]) -> None:
        for name, value in start_values.items():
            var = self._vars[name]
            self._set_reals([var.valueReference], [float(value)])

    def _initialise(self, start_values: Mapping[str, float], start_time: float) -> None:
        fmu = self._fmu
        fmi3 = self.info.fmi_version == "3.0"
        self._set_start_values(start_values)
        if fmi3:
            fmu.enterInitializationMode(startTime=start_time)
        else:
            fmu.setupExperiment(startTime=start_time)
            fmu.enterInitializationMode()
        self._write_inputs()
        fmu.exitInitializationMode()
        self._initialised = True
        if self.info.kind == "ME":
            if fmi3:
                needs, terminate = True, False
                while needs and not terminate:
                    needs, terminate, *_ = fmu.updateDiscreteStates()
            else:
                needs, terminate = True, False
                while needs and not terminate:
                    needs, terminate, *_ = fmu.newDiscreteStates()
            fmu.enterContinuousTimeMode()
            self._solver = self._make_solver(start_time)

    def _make_solver(self, start_time: float):
        from fmpy.sundials import CVodeSolver

        fmu = self._fmu
        fmi3 = self.info.fmi_version == "3.0"
        return CVodeSolver(
            nx=self._md.numberOfContinuousStates,
            nz=self._md.numberOfEventIndicators,
            get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates,
            get_dx=fmu.getContinuousStateDerivatives if fmi3 else fmu.getDerivatives,
            get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates,
            set_time=fmu.setTime,
            input=_HeldInputs(),
            startTime=start_time,
            relativeTolerance=self.rtol,
            maxNumSteps=5000,
        )

    def close(self) -> None:
        """Free the instance and remove the extracted files."""
        self._free_instance()
        if getattr(self, "_unzip_dir", None):
            if getattr(self, "_owns_dir", False):
                release_extraction(self._unzip_dir)
            self._unzip_dir = ""

    def _free_instance(self) -> None:
        fmu, self._fmu, self._solver = getattr(self, "_fmu", None), None, None
        self._calls = None
        if fmu is None:
            return
        # Only undo what was done: calling an FMU function on an instance that
        # was never created (or after a fatal error) may crash the process.
        if getattr(self, "_initialised", False) and not getattr(self, "_fatal", False):
            try:
                fmu.terminate()
            except Exception:
                pass
        if getattr(self, "_fatal", False):
            # After a fatal status the FMU's memory may be corrupt: any further
            # call, freeInstance and unloading included, can crash the process.
            # The instance and its library are leaked on purpose.
            self._instantiated = self._initialised = self._fatal = False
            return
        freed = False
        if getattr(self, "_instantiated", False) and getattr(self, "_reuse_binary", False):
            idle = _IDLE_BINARIES.setdefault(getattr(self, "_binary_key", ("",) * 4), [])
            if len(idle) < _IDLE_PER_KEY:
                try:  # free the instance, keep the binary loaded for the next one
                    if self.info.fmi_version == "3.0":
                        fmu.fmi3FreeInstance(fmu.component)
                    else:
                        fmu.fmi2FreeInstance(fmu.component)
                    fmu.component = None
                    idle.append(fmu)
                    self._instantiated = self._initialised = self._fatal = False
                    return
                except Exception:
                    pass
        if getattr(self, "_instantiated", False):
            try:
                fmu.freeInstance()  # fmpy unloads the library here too
                freed = True
            except Exception:
                pass
        self._instantiated = self._initialised = self._fatal = False
        if not freed:
            try:
                fmu.freeLibrary()
            except Exception:
                pass

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ----------------------------------------------------------------- stepping

    @property
    def time(self) -> float:
        """Current simulation time, s."""
        return self._time

    def _require_instance(self) -> None:
        if self._fmu is None:
            raise PlantError(f"{self.path}: call reset() before stepping the plant")

    def _set_reals(self, vrs: list[int], values: list[float]) -> None:
        if self.info.fmi_version == "3.0":
            self._fmu.setFloat64(vrs, values)
        else:
            self._fmu.setReal(vrs, values)

    def _get_reals(self, vrs: list[int]) -> list[float]:
        if self.info.fmi_version == "3.0":
            return self._fmu.getFloat64(vrs)
        return self._fmu.getReal(vrs)

    def _fmu_inputs(self, held: np.ndarray) -> np.ndarray:
        """FMU input values (FMU units) for contract inputs ``held``."""
        if self._plain_in:
            return held
        if self.adapter is not None:  # mapping v2: steering clamp and rate servo
            held = self.adapter.inputs(held, self._step_h)
        return (self._in_matrix @ held - self._in_offset) / self._in_scale

    def _write_inputs(self) -> None:
        assert self._calls is not None  # set with the instance
        self._calls.set(self._fmu_inputs(self._held))

    def set_inputs(self, inputs: Mapping[str, float]) -> None:
        """Set contract inputs; those not given keep their held value.

        Raises
        ------
        PlantStepError
            An unknown input name, or a value that is NaN or infinite.
        """
        self._require_instance()
        held = self._held
        for name, value in inputs.items():
            index = _INPUT_INDEX.get(name)
            if index is None:
                raise PlantStepError(
                    f"{self.path}: {name!r} is not a contract input "
                    f"(inputs: {', '.join(contract.INPUTS)})"
                )
            value = float(value)
            if not math.isfinite(value):
                raise PlantStepError(
                    f"{self.path}: input {name} is {value} at t = {self._time:g} s"
                )
            why = contract.INPUT_RANGES[name].problem(value, got=False)
            if why is not None:
                raise PlantStepError(
                    f"{self.path}: input {name} = {value:g} at t = {self._time:g} s refused "
                    f"before the step: it {why}; the controller or the command line sent it"
                )
            held[index] = value
        self._call("set inputs", self._write_inputs)

    def _stage(self, name: str) -> None:
        if self.stage_hook is not None:
            self.stage_hook(name)

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except PlantError:
            raise
        except Exception as exc:
            if getattr(exc, "status", None) == 4:  # fmi2Fatal / fmi3Fatal: no terminate
                self._fatal = True
            detail = f"; FMU says: {self.messages[-1]}" if self.messages else ""
            raise PlantStepError(
                f"{self.path}: {what} failed at t = {self._time:g} s: {exc}{detail}"
            ) from exc

    def step(self, h: float, inputs: Mapping[str, float] | None = None) -> dict[str, float]:
        """Advance one communication step with the inputs held constant.

        Parameters
        ----------
        h : float
            Communication step, s (> 0).
        inputs : mapping, optional
            Contract inputs to apply before the step.

        Returns
        -------
        dict
            The contract outputs at the end of the step.
        """
        if (
            self._plain_cs
            and self.stage_hook is None
            and self._fmu is not None
            and inputs
            and list(inputs) == _INPUT_NAMES
        ):
            return self._step_plain_cs(h, inputs)
        self._require_instance()
        if not (h > 0 and math.isfinite(h)):
            raise PlantStepError(f"{self.path}: communication step must be > 0 s, got {h}")
        self._step_h = h
        if inputs:
            self._stage("set inputs")
            self.set_inputs(inputs)
        elif self.adapter is not None and self.adapter.rate:
            self._stage("set inputs")  # the servo's rate follows the measured steering
            self._call("set inputs", self._write_inputs)
        t0, t1 = self._time, self._time + h
        if self.info.kind == "ME":
            self._stage("integration")
            self._call("integration", self._step_me, t0, t1)
        else:
            self._stage("doStep")
            self._call("doStep", self._step_cs, t0, h)
        self._time = t1
        self._stage("read outputs")
        return self.outputs()

    def _step_plain_cs(self, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        """:meth:`step` of a CoSimulation plant bound as the contract is, with every input given.

        The same calls, checks and errors as the general path (``set_inputs``,
        ``doStep``, ``outputs``), in one Python call: the inputs in contract
        order set at once, no stage reports (no ``stage_hook``).
        """
        if not (h > 0 and math.isfinite(h)):
            raise PlantStepError(f"{self.path}: communication step must be > 0 s, got {h}")
        self._step_h = h
        values = list(map(float, inputs.values()))
        for v, lo, hi in zip(values, _INPUT_LO, _INPUT_HI, strict=True):
            if not lo <= v <= hi:  # NaN fails too
                self.set_inputs(inputs)  # names the bad input
        held = self._held
        held[:] = values
        calls = self._calls
        assert calls is not None  # set with the instance
        t0 = self._time
        what = "set inputs"
        try:
            calls.set(held)
            what = "doStep"
            if calls.do_step(t0, h):
                raise PlantStepError(f"{self.path}: the FMU asked to terminate at t = {t0 + h:g} s")
            self._time = t0 + h
            what = "reading outputs"
            listed = calls.get().tolist()
        except PlantError:
            raise
        except Exception as exc:
            self._call(what, _reraise, exc)  # the general path's error
            raise
        if all(map(math.isfinite, listed)):
            return dict(zip(contract.OUTPUTS, listed, strict=True))
        return self.outputs()  # names the non-finite outputs

    def _step_me(self, t0: float, t1: float) -> None:
        fmu = self._fmu
        self._solver.reset(t0)
        _, _, t_ret = self._solver.step(t0, t1)
        if not math.isclose(t_ret, t1, rel_tol=0, abs_tol=1e-9 * max(1.0, abs(t1))):
            raise PlantStepError(
                f"{self.path}: the solver stopped at t = {t_ret:g} s, not {t1:g} s"
            )
        fmu.setTime(t1)
        _, terminate = fmu.completedIntegratorStep()
        if terminate:
            raise PlantStepError(f"{self.path}: the FMU asked to terminate at t = {t1:g} s")

    def _step_cs(self, t0: float, h: float) -> None:
        assert self._calls is not None  # set with the instance
        if self._calls.do_step(t0, h):
            raise PlantStepError(f"{self.path}: the FMU asked to terminate at t = {t0 + h:g} s")

    def _read_outputs(self) -> np.ndarray:
        assert self._calls is not None  # set with the instance
        values = self._calls.get()
        if self._plain_out:
            return values
        if self.adapter is not None:  # mapping v2: expressions and the frame transform
            n = len(self._out_vrs)
            plain = self._out_scale * values[:n] + self._out_offset
            return self.adapter.outputs(plain, values[n:].copy())
        return self._out_scale * values + self._out_offset

    def outputs(self) -> dict[str, float]:
        """The contract outputs now (contract units).

        Raises
        ------
        PlantStepError
            An output is NaN or infinite.
        """
        self._require_instance()
        values = self._call("reading outputs", self._read_outputs)
        listed = values.tolist()
        out = dict(zip(contract.OUTPUTS, listed, strict=True))
        if all(map(math.isfinite, listed)):
            return out
        source = {c.contract: c.variable for c in self._channels_out}
        if self.adapter is not None:
            source |= {k: self.adapter.source_of(k) for k in self.mapping.derived}
        bad = [
            f"{k} = {v}" + (f" ({source[k]})" if source.get(k, k) != k else "")
            for k, v in out.items()
            if not math.isfinite(v)
        ]
        if bad:
            raise PlantStepError(
                f"{self.path}: the plant returned non-finite outputs at t = {self._time:g} s: "
                + ", ".join(bad)
            )
        return out

    # -------------------------------------------------------------- sensitivity

    def _wheel_seed(self) -> np.ndarray:
        """d(FMU inputs)/d(total drive torque), the total split equally over the wheels."""
        names = list(contract.INPUTS)
        split = np.zeros(len(names))
        for n in contract.WHEEL_TORQUES:
            split[names.index(n)] = 1.0 / len(contract.WHEEL_TORQUES)
        return (self._in_matrix @ split) / self._in_scale

    def _sensitivity_plan(self) -> dict[str, Any] | None:
        """How to compute dv/du: from directional derivatives, else from the FMU state (CS).

        Directional derivatives of the model's equations serve either interface
        when the FMU declares them with its state derivatives (the project's own
        FMUs do, for ModelExchange and CoSimulation alike), so both interfaces
        give the adaptive PID the same number at the same point.
        """
        seed = self._wheel_seed()
        if not np.any(seed != 0.0):
            return None  # no wheel torque reaches the FMU
        v_channel = next((c for c in self._channels_out if c.contract == "v"), None)
        if v_channel is None:
            return None  # mapping v2: v is an expression, not one FMU variable
        if self.info.directional_derivatives and self._md.derivatives:
            states, ders = [], []
            for d in self._md.derivatives:
                var = d.variable
                if var.derivative is None:
                    return None
                states.append(var.derivative.valueReference)
                ders.append(var.valueReference)
            if not states:
                return None
            used = [i for i, s in enumerate(seed) if s != 0.0]
            v_state = states.index(v_channel.vr) if v_channel.vr in states else None
            return {
                "method": "directional",
                "scalar": v_state is not None and self._speed_is_scalar(v_channel.vr),
                "states": states,
                "ders": ders,
                "v_state": v_state,
                "v": v_channel.vr,
                "v_scale": v_channel.scale,
                "in_vrs": [self._in_vrs[i] for i in used],
                "in_seed": [float(seed[i]) for i in used],
            }
        if self.info.kind == "CS" and self.info.can_get_set_state:
            return {"method": "finite difference", "v_scale": v_channel.scale}
        return None

    def derivative_name(self, state: str) -> str:
        """Name of the FMU variable that is the time derivative of ``state``."""
        var = self._vars.get(state)
        der = next(
            (
                d.variable
                for d in self._md.derivatives
                if var is not None and d.variable.derivative is var
            ),
            None,
        )
        if der is None:
            raise PlantError(f"{self.path}: declares no derivative of {state!r}")
        return der.name

    def read(self, names: Sequence[str]) -> list[float]:
        """Current values of FMU variables by their own names (no mapping applied)."""
        self._require_instance()
        vrs = [self._variable(n).valueReference for n in names]
        return [float(v) for v in self._call("reading variables", self._get_reals, vrs)]

    def directional_derivative(
        self, unknowns: Sequence[str], knowns: Sequence[str], seed: Sequence[float]
    ) -> list[float]:
        """FMU directional derivative ``d(unknowns)/d(knowns) . seed`` by variable names.

        Requires an FMU that declares directional derivatives; names are the
        FMU's own (no mapping applied).
        """
        self._require_instance()
        if not self.info.directional_derivatives:
            raise PlantError(f"{self.path}: the FMU provides no directional derivatives")
        u = [self._variable(n).valueReference for n in unknowns]
        k = [self._variable(n).valueReference for n in knowns]
        values = self._call(
            "directional derivative", self._fmu.getDirectionalDerivative, u, k, list(seed)
        )
        return [float(v) for v in values]

    def _variable(self, name: str):
        var = self._vars.get(name)
        if var is None:
            raise PlantError(f"{self.path}: no variable named {name!r}")
        return var

    @property
    def sensitivity_source(self) -> str:
        """Where :meth:`speed_sensitivity` takes its number from."""
        if self._sens is None:
            return "unavailable"
        if self._sens["method"] == "directional":
            return "directional derivatives"
        return "finite difference (FMU state)"

    def speed_sensitivity(self, h: float) -> float | None:
        """One-step sensitivity of the speed to the total drive torque, (m/s)/(N.m).

        The total torque ``u`` is split equally over the four wheels (through
        the mapping, if any).

        * Directional derivatives (either interface): the linearisation ``A = df/dx``,
          ``b = df/du``, ``c = dv/dx``, ``d = dv/du`` at the current point gives
          the zero-order-hold response ``c (int_0^h e^{A t} dt) b + d``; for a
          plant whose speed is a state with ``a = d(dv/dt)/dv`` this is
          ``b (e^{a h} - 1) / a``.
        * CS with FMU state save/restore and no directional derivatives: a
          central difference of the speed
          after one ``doStep`` of length ``h`` with the total torque changed by
          +-:data:`FD_TORQUE_STEP` / 2; the state is restored afterwards.

        Returns
        -------
        float or None
            The sensitivity, or ``None`` when neither is available (the caller
            then uses the plant's parameters).
        """
        sens = self._sens
        if sens is None:
            return None
        if sens["method"] == "directional" and sens["scalar"] and self.stage_hook is None:
            calls = self._calls
            if calls is not None and self._fmu is not None:
                prepared = self._prepared
                if prepared is None or prepared[0] is not calls:
                    prepared = self._prepared = self._prepare_scalar(calls)
                try:
                    av, bv = prepared[1](), prepared[2]()
                except PlantError:
                    raise
                except Exception as exc:
                    self._call("directional derivative", _reraise, exc)  # the general path's error
                    raise
                return _scalar_sensitivity(av, bv, h, sens["v_scale"])
        self._require_instance()
        self._stage("speed sensitivity")
        if self._sens["method"] == "directional":
            return self._call("directional derivative", self._sensitivity_directional, h)
        return self._call("finite-difference sensitivity", self._sensitivity_fd, h)

    def _speed_is_scalar(self, v_vr: int) -> bool:
        """Whether der(v) depends on no state but v (ModelStructure dependencies)."""
        states = {d.variable.derivative.valueReference for d in self._md.derivatives}
        for d in self._md.derivatives:
            if d.variable.derivative.valueReference != v_vr:
                continue
            if d.dependencies is None:  # not declared: may depend on anything
                return False
            return all(
                dep.valueReference == v_vr for dep in d.dependencies if dep.valueReference in states
            )
        return False

    def _prepare_scalar(self, calls: FrameCalls) -> tuple[FrameCalls, Any, Any]:
        """The two directional derivatives of a scalar speed, prepared on ``calls``."""
        s = self._sens
        der_v = s["ders"][s["v_state"]]
        return (
            calls,
            calls.prepared_directional(der_v, [s["v"]], [1.0]),
            calls.prepared_directional(der_v, s["in_vrs"], s["in_seed"]),
        )

    def _sensitivity_directional(self, h: float) -> float | None:
        s = self._sens
        assert self._calls is not None  # set with the instance
        dd = self._calls.directional
        if s["scalar"]:
            # der(v) = f(v, u): two calls give the exact closed form
            der_v = s["ders"][s["v_state"]]
            av = float(dd([der_v], [s["v"]], [1.0])[0])
            bv = float(dd([der_v], s["in_vrs"], s["in_seed"])[0])
            return _scalar_sensitivity(av, bv, h, s["v_scale"])
        n = len(s["states"])
        v_state = s["v_state"]
        unknowns = list(s["ders"]) if v_state is not None else [*s["ders"], s["v"]]
        a = np.zeros((n, n))
        c = np.zeros(n)
        if v_state is not None:
            c[v_state] = 1.0
        for j, vr in enumerate(s["states"]):
            col = dd(unknowns, [vr], [1.0])
            a[:, j] = col[:n]
            if v_state is None:
                c[j] = col[n]
        col = dd(unknowns, s["in_vrs"], s["in_seed"])
        b = np.array(col[:n], dtype=float)
        d = 0.0 if v_state is not None else float(col[n])
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.isfinite(d)):
            return None
        if v_state is not None and np.count_nonzero(a[v_state]) <= 1:
            # the speed's own dynamics are scalar: closed form, exact
            av = a[v_state, v_state]
            bv = b[v_state]
            sens = bv * h if abs(av * h) < 1e-9 else bv * math.expm1(av * h) / av
        else:
            m = np.zeros((n + 1, n + 1))
            m[:n, :n] = a * h
            m[:n, n] = b * h
            gamma_b = _expm(m)[:n, n]
            sens = float(c @ gamma_b + d)
        return float(s["v_scale"] * sens)

    def _sensitivity_fd(self, h: float) -> float:
        fmu, calls = self._fmu, self._calls
        assert calls is not None  # set with the instance
        names = list(contract.INPUTS)
        held = self._held.copy()
        t0 = self._time
        v_vr = next(c.vr for c in self._channels_out if c.contract == "v")
        saved = self._get_fmu_state()
        speeds = []
        try:
            for sign in (1.0, -1.0):
                probe = held.copy()
                for w in contract.WHEEL_TORQUES:
                    probe[names.index(w)] += sign * FD_TORQUE_STEP / 2 / len(contract.WHEEL_TORQUES)
                calls.set(self._fmu_inputs(probe))
                self._step_cs(t0, h)
                speeds.append(float(self._get_reals([v_vr])[0]))
                if self.info.fmi_version == "3.0":
                    fmu.setFMUState(saved)
                else:
                    fmu.setFMUstate(saved)
        finally:
            if self.info.fmi_version == "3.0":
                fmu.freeFMUState(saved)
            else:
                fmu.freeFMUstate(saved)
            calls.set(self._fmu_inputs(held))
        return float(self._sens["v_scale"] * (speeds[0] - speeds[1]) / FD_TORQUE_STEP)

    # ------------------------------------------------------------ state handling

    def _get_fmu_state(self):
        if self.info.fmi_version == "3.0":
            return self._fmu.getFMUState()
        return self._fmu.getFMUstate()

    def get_state(self) -> Any:
        """Save the FMU state (requires ``canGetAndSetFMUstate``)."""
        self._require_instance()
        if not self.info.can_get_set_state:
            raise PlantError(f"{self.path}: the FMU cannot save its state")
        return (self._call("getFMUState", self._get_fmu_state), self._time, self._held.copy())

    def set_state(self, state: Any) -> None:
        """Restore a state saved by :meth:`get_state`."""
        self._require_instance()
        fmu_state, t, held = state
        setter = self._fmu.setFMUState if self.info.fmi_version == "3.0" else self._fmu.setFMUstate
        self._call("setFMUState", setter, fmu_state)
        self._time, self._held = t, held.copy()
        if self._solver is not None:
            self._fmu.setTime(t)

    def free_state(self, state: Any) -> None:
        """Release a state saved by :meth:`get_state`."""
        if self._fmu is not None:
            free = (
                self._fmu.freeFMUState if self.info.fmi_version == "3.0" else self._fmu.freeFMUstate
            )
            self._call("freeFMUState", free, state[0])
