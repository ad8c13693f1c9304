"""Fault injection: a hostile corpus thrown at every entry point, judged case by case.

Each :class:`Case` builds one bad (or tricky-but-valid) input -- a corrupt archive
or XML, an FMU that breaks the contract, a plant that crashes, hangs, exits,
returns NaN or lies about its units (the chaos plant of ``tests/support/hostile.py``), a
broken mapping, a broken scenario, an absurd run value, a corrupted sweep
results file, a bad command line -- and feeds it to the entry point a user would
use: loading the plant, :func:`gaavoid_cosim.run`, ``load_scenario``, a sweep
resume, or the ``gaavoid`` command in a child process.

Every outcome is judged on six counts, all of which must be zero:

* **crash**: the calling process died (a CLI child ended by a signal);
* **hang**: the case took longer than its budget (the watchdog's limit + start-up);
* **traceback**: an exception that is not a user error (or a Python traceback on
  the command line's stderr);
* **frames lost**: a run that faults at a known time must keep every frame before
  it, in the result and in the log streamed to disk;
* **misleading**: the error does not match what is wrong (or says "RunLog is
  empty", "NoneType", "has no attribute");
* **accepted**: a bad input ran to its end without an error (and, for the valid
  inputs in the corpus, **rejected**: a valid input refused).

The whole corpus is marked slow (it still runs in CI); a sample of it is not.
``test_the_corpus_totals_are_zero`` checks the totals of the cases run, the
temp directory afterwards (no unpacked FMU left behind), and, with the
environment variable ``GAAVOID_FAULTS_TABLE=FILE``, writes the table of every
case and its outcome (``docs/faults.md`` holds the one from a full run).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from support import hostile

from gaavoid_cosim.core.runlog import RunLog
from gaavoid_cosim.experiments import runner, sweep
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.experiments.limits import RunLimits
from gaavoid_cosim.fmi.isolated import IsolatedPlant
from gaavoid_cosim.fmi.mapping import MappingError
from gaavoid_cosim.fmi.plant import EXTRACT_PREFIX, PlantError
from gaavoid_cosim.world import ScenarioError, load_scenario

#: Exceptions a bad input may raise: one clear message, no traceback needed.
USER_ERRORS = (PlantError, MappingError, ScenarioError, sweep.SweepError, ValueError, OSError)

#: Words that make a message misleading whatever the case.
BANNED = ("RunLog is empty", "NoneType", "has no attribute", "Traceback")

#: Watchdog of the corpus's runs (short, so that the hangs are quick to judge).
STEP_TIMEOUT, START_TIMEOUT = 2.0, 10.0
LIMITS = RunLimits(step_timeout=STEP_TIMEOUT, start_timeout=START_TIMEOUT)

#: Simulated time of a run case, s (the chaos plant's faults come at t = 1 s).
DURATION = 1.5

#: Rows kept when a fault ends the step that starts at t = 1 s (t = 0, 1/30, ..., 1).
ROWS_AT_1S = 31

REPO = Path(__file__).resolve().parents[1]


# ============================================================================ the corpus


@dataclass(frozen=True)
class Case:
    """One entry of the corpus.

    Attributes
    ----------
    name : str
        ``class/what``.
    entry : str
        ``"load"`` (open the plant), ``"run"`` (:func:`gaavoid_cosim.run`),
        ``"scenario"`` (``load_scenario``, then a run if valid), ``"resume"`` (a
        sweep resumed on a corrupted results folder), ``"cli"`` (the command).
    make : callable
        ``make(env, where) -> dict``: builds the files in ``where``, returns the
        entry's arguments.
    expect : str
        ``"refused"`` (an error before anything runs), ``"fails"`` (the run ends
        with an error), ``"runs"`` (a valid input: it must run).
    message : str
        Regex the error must match.
    rows : int, optional
        Rows a failing run must keep (exactly), in the result and on disk.
    budget : float
        Seconds the case may take.
    slow : bool
        Part of the slow (full) corpus only.
    """

    name: str
    entry: str
    make: Callable[[Any, Path], dict[str, Any]]
    expect: str
    message: str = ""
    rows: int | None = None
    budget: float = 60.0
    slow: bool = True


CASES: list[Case] = []


def case(*args: Any, **kwargs: Any) -> None:
    CASES.append(Case(*args, **kwargs))


# ---------------------------------------------------------------- archives


def _raw(data: bytes) -> Callable[[Any, Path], dict[str, Any]]:
    def make(env: Any, where: Path) -> dict[str, Any]:
        fmu = where / "bad.fmu"
        fmu.write_bytes(data)
        return {"fmu": fmu}

    return make


def _edited(edit: Callable[[str, bytes], bytes | None], source: str = "reference", **extra: Any):
    def make(env: Any, where: Path) -> dict[str, Any]:
        fmu = hostile.rewrite(env.fmus[source], where / "bad.fmu", edit)
        return {"fmu": fmu, **extra}

    return make


def _post(
    post: Callable[[Path], Path], edit: Callable[[str, bytes], bytes | None] | None = None
) -> Callable[[Any, Path], dict[str, Any]]:
    def make(env: Any, where: Path) -> dict[str, Any]:
        fmu = hostile.rewrite(env.fmus["reference"], where / "bad.fmu", edit or (lambda n, d: d))
        return {"fmu": post(fmu)}

    return make


def _truncated(fraction: float) -> Callable[[Any, Path], dict[str, Any]]:
    def make(env: Any, where: Path) -> dict[str, Any]:
        data = env.fmus["reference"].read_bytes()
        fmu = where / "bad.fmu"
        fmu.write_bytes(data[: int(len(data) * fraction)])
        return {"fmu": fmu}

    return make


def _member(name: str, data: bytes) -> Callable[[Any, Path], dict[str, Any]]:
    """The reference FMU with one more archive member (by raw name)."""

    def make(env: Any, where: Path) -> dict[str, Any]:
        fmu = hostile.rewrite(env.fmus["reference"], where / "bad.fmu", lambda n, d: d)
        with zipfile.ZipFile(fmu, "a") as zf:
            zf.writestr(zipfile.ZipInfo(name), data)
        return {"fmu": fmu}

    return make


def _missing(env: Any, where: Path) -> dict[str, Any]:
    return {"fmu": where / "nowhere.fmu"}


def _folder(env: Any, where: Path) -> dict[str, Any]:
    (where / "folder.fmu").mkdir()
    return {"fmu": where / "folder.fmu"}


NOT_FMU = r"is not an FMU \(not a zip archive\)"
case("archive/random bytes", "load", _raw(bytes(range(256)) * 40), "refused", NOT_FMU, slow=False)
case("archive/empty file", "load", _raw(b""), "refused", NOT_FMU)
case("archive/text file", "load", _raw(b"plant = reference\n" * 10), "refused", NOT_FMU)
case("archive/Windows executable", "load", _raw(b"MZ\x90\x00" + bytes(500)), "refused", NOT_FMU)
for fraction in (0.1, 0.5, 0.9, 0.999):
    case(
        f"archive/truncated at {fraction:.1%}",
        "load",
        _truncated(fraction),
        "refused",
        r"is not an FMU \((not a zip archive|unreadable zip archive|modelDescription.xml cannot)",
    )
case(
    "archive/no modelDescription.xml",
    "load",
    _edited(lambda n, d: None if n == "modelDescription.xml" else d),
    "refused",
    r"no modelDescription.xml in the archive",
    slow=False,
)
case("archive/no such file", "load", _missing, "refused", r"nowhere.fmu: no such FMU file")
case("archive/a folder", "load", _folder, "refused", r"folder.fmu: is a folder, not an FMU file")
for label, name in (
    ("a member escaping the folder (..)", "../../evil.py"),
    ("an absolute member", "/absolute/evil.py"),
    ("a member with backslashes", "binaries\\x86_64-linux\\evil.so"),
):
    case(
        f"archive/{label}",
        "load",
        _member(name, b"print('pwned')"),
        "refused",
        r"would be written outside the FMU's folder",
    )
case(
    "archive/zip bomb (10 GB declared)",
    "load",
    _post(lambda p: hostile.set_fake_size(p, "modelDescription.xml", 10**10)),
    "refused",
    r"unpacks to [\d.]+ GB, more than the 2.15 GB an FMU may take",
)
case(
    "archive/corrupt modelDescription.xml member (CRC)",
    "load",
    _post(lambda p: hostile.corrupt_member(p, "modelDescription.xml")),
    "refused",
    r"(modelDescription.xml cannot be unpacked|unreadable zip archive)",
)
case(
    "archive/corrupt binary member (CRC)",
    "run",
    _post(lambda p: hostile.corrupt_member(p, _so(p))),
    "refused",
    r"cannot extract the archive",
)


def _so(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return next(n for n in zf.namelist() if n.startswith("binaries/") and n.endswith(".so"))


# ---------------------------------------------------------------- XML


def _xml(fn: Callable[[str], str | bytes], **extra: Any) -> Callable[[Any, Path], dict[str, Any]]:
    def edit(name: str, data: bytes) -> bytes:
        if name != "modelDescription.xml":
            return data
        out = fn(data.decode())
        return out if isinstance(out, bytes) else out.encode()

    return _edited(edit, **extra)


INVALID = r"invalid modelDescription.xml: "
case("xml/empty", "load", _xml(lambda t: ""), "refused", INVALID + "the file is empty")
case("xml/blank", "load", _xml(lambda t: "  \n\t\n"), "refused", INVALID + "the file is empty")
case("xml/garbage text", "load", _xml(lambda t: "hello"), "refused", INVALID + "not well-formed")
case("xml/binary", "load", _xml(lambda t: bytes(range(1, 256))), "refused", INVALID + "not well")
for fraction in (0.05, 0.3, 0.5, 0.7, 0.95):
    case(
        f"xml/truncated at {fraction:.0%}",
        "load",
        _xml(lambda t, f=fraction: t[: int(len(t) * f)]),
        "refused",
        INVALID + r"not well-formed XML \(.* at line \d+, column \d+\)",
        slow=fraction != 0.5,
    )
case(
    "xml/wrong root element",
    "load",
    _xml(
        lambda t: t.replace("<fmiModelDescription", "<modelDescription", 1).replace(
            "</fmiModelDescription>", "</modelDescription>"
        )
    ),
    "refused",
    INVALID + r"the root element is <modelDescription>, not <fmiModelDescription>",
    slow=False,
)
case(
    "xml/no fmiVersion",
    "load",
    _xml(lambda t: t.replace(' fmiVersion="3.0"', "", 1)),
    "refused",
    INVALID + "<fmiModelDescription> has no fmiVersion attribute",
    slow=False,
)
for version in ("1.0", "4.0", "", "three", "3.1", " 3.0 ", "3.0x"):
    case(
        f"xml/fmiVersion {version!r}",
        "load",
        _xml(lambda t, v=version: t.replace('fmiVersion="3.0"', f'fmiVersion="{v}"', 1)),
        "refused",
        rf"fmiVersion={re.escape(repr(version))} is not a version this reader knows: it reads "
        r"FMI 2.0 and 3.0" + (r".*without the spaces" if version == " 3.0 " else ""),
    )
_LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
    '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]>'
    '<fmiModelDescription fmiVersion="&c;"/>'
)
case(
    "xml/entity expansion (billion laughs)",
    "load",
    _xml(lambda t: _LAUGHS),
    "refused",
    INVALID + "it declares a DTD or entities",
)
case(
    "xml/external entity (XXE)",
    "load",
    _xml(
        lambda t: t.replace(
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<?xml version="1.0"?><!DOCTYPE f [<!ENTITY x SYSTEM "file:///etc/passwd">]>',
            1,
        ).replace('modelName="reference"', 'modelName="&x;"', 1)
    ),
    "refused",
    INVALID + "it declares a DTD or entities",
)
case(
    "xml/unknown encoding",
    "load",
    _xml(lambda t: t.replace('encoding="UTF-8"', 'encoding="EBCDIC-ZZ"', 1)),
    "refused",
    INVALID + "cannot be decoded",
)
for attr in ("modelName", "instantiationToken"):
    case(
        f"xml/no {attr}",
        "load",
        _xml(lambda t, a=attr: re.sub(rf' {a}="[^"]*"', "", t, count=1)),
        "refused",
        INVALID + rf".*'{attr}' is required but missing",
    )
case(
    "xml/no modelIdentifier",
    "load",
    _xml(lambda t: re.sub(r' modelIdentifier="[^"]*"', "", t, count=1)),
    "refused",
    INVALID + r".*'modelIdentifier' is required but missing",
)
case(
    "xml/valueReference not a number",
    "load",
    _xml(
        lambda t: hostile.replace_in_variable(
            t, "x", 'valueReference="15"', 'valueReference="fifteen"'
        )
    ),
    "refused",
    INVALID + r".*'fifteen' is not a valid value",
)
case(
    "xml/no interface element",
    "load",
    _xml(lambda t: re.sub(r"<(ModelExchange|CoSimulation) [^>]*/>", "", t)),
    "refused",
    r"(has no (CS|ME) interface \(offers: none\)|" + INVALID + ")",
)
case(
    "xml/unclosed element",
    "load",
    _xml(lambda t: t.replace("</ModelVariables>", "", 1)),
    "refused",
    INVALID + "not well-formed",
)
case(
    "xml/duplicate attribute",
    "load",
    _xml(lambda t: t.replace('modelName="reference"', 'modelName="a" modelName="b"', 1)),
    "refused",
    INVALID + "not well-formed",
)

# ---------------------------------------------------------------- contract

_OUTPUT_VR = {"x": "15", "y": "16", "v": "17", "delta": "18", "psi": "33", "course": "35"}
_INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
_UNITS = {
    **dict.fromkeys(_INPUTS[:5], "N.m"),
    "delta_cmd": "rad",
    "x": "m",
    "y": "m",
    "v": "m/s",
    "delta": "rad",
    "psi": "rad",
    "course": "rad",
}

for var in (*_INPUTS, *_OUTPUT_VR):
    role = "input" if var in _INPUTS else "output"
    case(
        f"contract/{var} missing",
        "load",
        _xml(lambda t, v=var: hostile.replace_in_variable(t, v, f'name="{v}"', f'name="{v}_x"')),
        "refused",
        rf"^{var}: missing \(contract {role}, unit {re.escape(_UNITS[var])}\)$",
        slow=var != "tau_brake",
    )
    wrong_unit = "rad" if _UNITS[var] != "rad" else "m"
    case(
        f"contract/{var} in {wrong_unit}",
        "load",
        _xml(
            lambda t, v=var, u=wrong_unit: hostile.replace_in_variable(
                t, v, f'unit="{_UNITS[v]}"', f'unit="{u}"'
            )
        ),
        "refused",
        rf"^{var}: (unit is '{wrong_unit}', contract says '{re.escape(_UNITS[var])}'|"
        rf"{var} is in '{wrong_unit}' .* the contract's {var} is {re.escape(_UNITS[var])})",
        slow=var != "v",
    )
for var in _INPUTS:
    case(
        f"contract/{var} declared an output",
        "load",
        _xml(
            lambda t, v=var: hostile.replace_in_variable(
                t, v, 'causality="input"', 'causality="output"'
            )
        ),
        "refused",
        rf"({var}: causality is output, contract says input|{INVALID})",
    )
for var in ("x", "v", "course"):
    case(
        f"contract/{var} declared an input",
        "load",
        _xml(
            lambda t, v=var: hostile.replace_in_variable(
                t, v, 'causality="output"', 'causality="input"'
            )
        ),
        "refused",
        rf"({var}: causality is input, contract says output|{INVALID})",
    )
case(
    "contract/Co-Simulation asked of a Model Exchange FMU",
    "load",
    # The project's FMUs offer both interfaces: this one is the reference FMU without
    # its <CoSimulation> element.
    _xml(lambda t: re.sub(r"<CoSimulation [^>]*/>", "", t), kind="CS"),
    "refused",
    r"has no CS interface \(offers: ME\)",
)

# ---------------------------------------------------------------- binaries


def _binary(fn: Callable[[bytes], bytes | None]) -> Callable[[Any, Path], dict[str, Any]]:
    return _edited(hostile.binary_edit(fn))


LOAD_FAIL = r"(the FMU's binary cannot be loaded|could not be instantiated)"
case(
    "binary/none for this platform",
    "load",
    _binary(lambda d: None),
    "refused",
    r"no binary for this platform \(expected binaries/",
    slow=False,
)
case("binary/truncated to 100 bytes", "run", _binary(lambda d: d[:100]), "fails", LOAD_FAIL, 0)
case(
    "binary/truncated to half",
    "run",
    _binary(lambda d: d[: len(d) // 2]),
    "fails",
    r"(the FMU's binary cannot be loaded|plant process crashed \(SIGBUS\) in stage)",
    0,
)
case("binary/empty", "run", _binary(lambda d: b""), "fails", LOAD_FAIL, 0)
case("binary/random bytes", "run", _binary(lambda d: os.urandom(len(d))), "fails", LOAD_FAIL, 0)
case("binary/a text file", "run", _binary(lambda d: b"#!/bin/sh\necho hi\n"), "fails", LOAD_FAIL, 0)
case(
    "binary/instantiation token the binary refuses",
    "run",
    _xml(lambda t: re.sub(r'instantiationToken="[^"]+"', 'instantiationToken="{nope}"', t)),
    "fails",
    r"the FMU could not be instantiated",
    0,
)

# ---------------------------------------------------------------- the chaos plant


def _chaos(
    fault: str,
    *,
    stage: int = 1,
    at: float = 1.0,
    value: float = 0.0,
    fmu: str = "chaos",
    fmi3: bool = False,
    **extra: Any,
):
    def make(env: Any, where: Path) -> dict[str, Any]:
        mapping = hostile.chaos_mapping(
            where / "chaos.map.toml", fault, stage=stage, at=at, value=value, fmi3=fmi3
        )
        return {"fmu": env.fmus[fmu], "mapping": mapping, **extra}

    return make


HUNG = rf"the plant did not answer within {STEP_TIMEOUT:g} s in stage '{{stage}}' at t = {{t}} s"
CRASHES = {
    "segfault": r"crashed \(SIGSEGV\)",
    "sigbus": r"crashed \(SIGBUS\)",
    "abort": r"crashed \(SIGABRT\)",
    "exit": r"exited with code 3",
    "sigkill": r"crashed \(SIGKILL\)",
}
RAISES = r"(doStep|reading outputs) failed at t = 1 s: .*(wheel encoder lost|SystemExit)"
for stage, stage_name, t, rows in (
    (1, "doStep", "1", ROWS_AT_1S),
    (2, "read outputs", "1", ROWS_AT_1S - 1),
    (0, "initialise", "0", 0),
):
    where = f"in {stage_name}" if stage else "at reset"
    for fault, how in CRASHES.items():
        case(
            f"plant/{fault} {where}",
            "run",
            _chaos(fault, stage=stage),
            "fails",
            rf"the plant process {how} in stage '{stage_name}' at t = {t} s",
            rows,
            slow=(fault, stage) != ("segfault", 1),
        )
    for fault in ("hang", "busy"):
        case(
            f"plant/{fault} {where}",
            "run",
            _chaos(fault, stage=stage),
            "fails",
            HUNG.format(stage=stage_name, t=t).replace(
                f"within {STEP_TIMEOUT:g} s",
                f"within {START_TIMEOUT:g} s" if stage == 0 else f"within {STEP_TIMEOUT:g} s",
            ),
            rows,
            budget=STEP_TIMEOUT + START_TIMEOUT + 20,
            slow=(fault, stage) != ("hang", 1),
        )
    for fault in ("raise", "sysexit"):
        what = r"initialisation failed: .*(wheel encoder lost|SystemExit)" if stage == 0 else RAISES
        case(f"plant/{fault} {where}", "run", _chaos(fault, stage=stage), "fails", what, rows)
for stage, rows in ((1, ROWS_AT_1S), (0, 0)):
    t = {1: "1.03333", 0: "0"}[stage]
    where = "in doStep" if stage else "at reset"
    case(
        f"plant/NaN speed {where}",
        "run",
        _chaos("nan", stage=stage),
        "fails",
        rf"non-finite outputs at t = {t} s: v = nan",
        rows,
        slow=stage != 1,
    )
    case(
        f"plant/infinite position {where}",
        "run",
        _chaos("inf", stage=stage),
        "fails",
        rf"non-finite outputs at t = {t} s: x = inf",
        rows,
    )
case(
    "plant/absurd speed 1e300 in doStep",
    "run",
    _chaos("huge"),
    "fails",
    r"reports v = 1e\+300 m/s at t = 1.03333 s, faster than 100 m/s",
    ROWS_AT_1S,
)
case(
    "plant/absurd speed 1e300 at reset",
    "run",
    _chaos("huge", stage=0),
    "fails",
    r"does not start at rest: v = 1e\+300 m/s",
    0,
)
case(
    "plant/segfault in the first step",
    "run",
    _chaos("segfault", at=0.0),
    "fails",
    r"crashed \(SIGSEGV\) in stage 'doStep' at t = 0 s",
    1,
)
case(
    "plant/hang in the first step",
    "run",
    _chaos("hang", at=0.0),
    "fails",
    HUNG.format(stage="doStep", t="0"),
    1,
    budget=STEP_TIMEOUT + START_TIMEOUT + 20,
)
case(
    "plant/slow steps past the wall-clock limit",
    "run",
    _chaos("slow", at=0.5, value=0.4, limits=RunLimits(wall_limit=4.0)),
    "fails",
    r"the run exceeded its wall-clock limit of 4 s at t = [\d.]+ s \(frame \d+ of 45\)|"
    r"the run's wall-clock limit ran out",
    None,
    # identification counts plant calls, not wall time: at 0.4 s a step from t = 0.5 s its
    # experiments take about 40 s before the run's own limit of 4 s can fire
    budget=75,
)
for fault, what in (
    ("raise", r"could not be instantiated.*licence server not found"),
    ("segfault", r"crashed \(SIGSEGV\) in stage 'instantiate' at t = 0 s"),
    ("exit", r"exited with code 4 in stage 'instantiate'"),
    ("hang", r"did not answer within 10 s in stage 'instantiate'"),
):
    case(
        f"plant/{fault} at instantiation",
        "run",
        lambda env, where, f=fault: {"fmu": env.fmus[f"inst_{f}"]},
        "fails",
        what,
        0,
        budget=START_TIMEOUT + 30,
        slow=fault != "raise",
    )
for fault, what in (
    ("error_status", r"doStep failed at t = 1 s: .*status 3 \(error\)"),
    ("terminate", r"the FMU asked to terminate at t = 1.03333 s"),
    ("segfault", r"crashed \(SIGSEGV\) in stage 'doStep' at t = 1 s"),
):
    case(
        f"plant/FMI 3 {fault} in doStep",
        "run",
        _chaos(fault, fmu="chaos3", fmi3=True),
        "fails",
        what,
        ROWS_AT_1S,
    )

# ---------------------------------------------------------------- lies

MOTION = r"do not describe one motion in 3 frames in a row"
case("lies/speed in km/h", "run", _chaos("lie_kmh"), "fails", MOTION, None, slow=False)
case("lies/position frozen while driving", "run", _chaos("lie_frozen"), "fails", MOTION, None)
# Jumps: one frame is enough (the motion check's bounds, core/plausibility.py); the
# step that starts at t = 1 s ends the run, so the rows up to it are kept.
JUMP_FRAME = r"in frame 30 \(t = 1 s to 1.03333 s\)"
case(
    "lies/y jumps 5 m in one frame",
    "run",
    _chaos("jump_y", value=5.0),
    "fails",
    r"the plant's y went from [\d.]+ m to [\d.]+ m " + JUMP_FRAME + r".*teleported",
    ROWS_AT_1S,
    slow=False,
)
case(
    "lies/steering and course of 1e6 rad",
    "run",
    _chaos("spin"),
    "fails",
    r"the plant's course went from [\d.]+ rad to 1e\+06 rad " + JUMP_FRAME,
    ROWS_AT_1S,
    slow=False,
)
case(
    "lies/x teleported to 1e300 m",
    "run",
    _chaos("teleport_x"),
    "fails",
    r"the plant's x went from [\d.]+ m to 1e\+300 m " + JUMP_FRAME,
    ROWS_AT_1S,
)
for fault, what in (
    ("lie_deg", r"does not start at the scenario's start pose: course = 90 rad"),
    ("lie_cm", r"does not start at the scenario's start pose: x = 500 m \(asked 5\)"),
    ("lie_course", r"does not start at the scenario's start pose: course = 3.14159 rad"),
):
    case(f"lies/{fault}", "run", _chaos(fault), "fails", what, 0)


def _rover_map(edit: Callable[[str], str], **extra: Any) -> Callable[[Any, Path], dict[str, Any]]:
    def make(env: Any, where: Path) -> dict[str, Any]:
        mapping = where / "rover.map.toml"
        mapping.write_text(edit(env.rover_map.read_text()))
        return {"fmu": env.fmus["cs3_rover"], "mapping": mapping, **extra}

    return make


_COURSE = 'course = { variable = "track", unit = "deg", scale = -0.017453292519943295'
case(
    "lies/mapping: course sign flipped",
    "run",
    # caught once the robot turns: seed 0 turns within 10 s
    _rover_map(
        lambda t: t.replace(_COURSE, _COURSE.replace("-0.0174", "0.0174")),
        config={"duration": 10.0, "seed": 0},
    ),
    "fails",
    r"(does not start at the scenario's start pose: course|" + MOTION + ")",
    None,
)
case(
    "lies/mapping: y mirrored",
    "run",
    _rover_map(
        lambda t: t.replace('y = "north"', 'y = { variable = "north", scale = -1, offset = 2 }')
    ),
    "fails",
    MOTION,
    None,
)
case(
    "lies/mapping: drive torque reversed",
    "run",
    _rover_map(
        lambda t: t.replace(
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]',
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]\nweights = [-1, -1, -1, -1]',
        )
    ),
    "fails",
    r"moves backwards \(v = -[\d.e-]+ m/s at t = [\d.]+ s\) after 10 frames of forward drive",
    None,
)

# ---------------------------------------------------------------- mappings

_STEER = "scale = -0.017453292519943295 }"
for label, edit, what in (
    ("not TOML", lambda t: t.replace("[outputs]", "[outputs"), r"not valid TOML"),
    ("empty file", lambda t: "", r"\[version\] missing"),
    ("version 99", lambda t: t.replace("version = 1", "version = 99"), r"version"),
    ("unknown table", lambda t: t + "\n[extras]\nx = 1\n", r"extras"),
    ("scale 0", lambda t: t.replace(_STEER, "scale = 0 }", 1), r"must not be 0"),
    ("scale NaN", lambda t: t.replace(_STEER, "scale = nan }", 1), r"must be finite"),
    ("scale infinite", lambda t: t.replace(_STEER, "scale = inf }", 1), r"must be finite"),
    (
        "scale 1e-320 (subnormal)",
        lambda t: t.replace(_STEER, "scale = 1e-320 }", 1),
        r"is subnormal",
    ),
    (
        "offset NaN",
        lambda t: t.replace(_STEER, "scale = -0.0174, offset = nan }", 1),
        r"must be finite",
    ),
    (
        "offset infinite",
        lambda t: t.replace(_STEER, "scale = -0.0174, offset = -inf }", 1),
        r"must be finite",
    ),
    (
        "fan-in weights all zero",
        lambda t: t.replace(
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]',
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]\nweights = [0, 0, 0, 0]',
        ),
        r"are all zero",
    ),
    (
        "fan-in weights of the wrong length",
        lambda t: t.replace(
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]',
            'sources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]\nweights = [1, 1]',
        ),
        r"weights",
    ),
    (
        "onto a missing variable",
        lambda t: t.replace('x = "east"', 'x = "easting"'),
        r"x: mapped to 'easting', which the FMU does not declare",
    ),
    (
        "unit disagreeing with the FMU",
        lambda t: t.replace(
            'variable = "steer_cmd", unit = "deg"', 'variable = "steer_cmd", unit = "grad"'
        ),
        r"steer_cmd has unit 'deg', the mapping says 'grad'",
    ),
    (
        "start onto an output",
        lambda t: t.replace('x0 = "east0"', 'x0 = "east"'),
        r"x0: mapped to east, which cannot be set before initialisation",
    ),
    (
        "parameter the FMU lacks",
        lambda t: t + "gain = 2.0\n",
        r"\[parameters\] gain: the FMU declares no such variable",
    ),
    ("parameter NaN", lambda t: t.replace("motor_lag = 0.05", "motor_lag = nan"), r"(finite|gain)"),
    ("a table where a value belongs", lambda t: t.replace('x = "east"', "x = 5"), r"x"),
):
    case(
        f"mapping/{label}",
        "load",
        _rover_map(edit),
        "refused",
        what,
        slow=label not in ("scale 1e-320 (subnormal)", "fan-in weights all zero"),
    )

# ---------------------------------------------------------------- scenarios

PAPER = (REPO / "gaavoid_cosim" / "world" / "scenarios" / "paper.toml").read_text()


def _scenario(edit: Callable[[str], str], name: str = "bad.toml"):
    def make(env: Any, where: Path) -> dict[str, Any]:
        path = where / name
        path.write_text(edit(PAPER))
        return {"scenario": path}

    return make


def _no_groups(text: str) -> str:
    head, rest = text.split("[[obstacles]]", 1)
    return head.replace("[plane]", "obstacles = []\n\n[plane]", 1) + rest[rest.index("[spawn]") :]


case(
    "scenario/no obstacle groups (obstacles = [])",
    "scenario",
    _scenario(_no_groups),
    "runs",
    slow=False,
)
case(
    "scenario/clearance 0 (no obstacle may then start on the robot)",
    "scenario",
    _scenario(lambda t: t.replace("clearance = 1.5", "clearance = 0.0")),
    "runs",
)
case(
    "scenario/every count 0",
    "scenario",
    _scenario(lambda t: t.replace("count = 9", "count = 0").replace("count = 6", "count = 0")),
    "runs",
)
for label, edit, what in (
    ("not TOML", lambda t: t.replace("[plane]", "[plane"), r"not valid TOML"),
    ("no [plane]", lambda t: t.replace("[plane]", "[plain]"), r"plain"),
    ("unknown key", lambda t: t.replace("width = 10.0", "width = 10.0\ndepth = 3.0"), r"depth"),
    (
        "width negative",
        lambda t: t.replace("width = 10.0", "width = -10.0"),
        r"plane.width = -10.0: must be a number in \(0, 10,000\] m \(a test ground",
    ),
    ("width NaN", lambda t: t.replace("width = 10.0", "width = nan"), r"plane.width = nan"),
    ("width infinite", lambda t: t.replace("width = 10.0", "width = inf"), r"plane.width = inf"),
    ("width a string", lambda t: t.replace("width = 10.0", 'width = "ten"'), r"plane.width"),
    (
        "start outside the plane",
        lambda t: t.replace("start = [5.0, 1.0]", "start = [50.0, 1.0]"),
        r"robot.start = \[50.0, 1.0\]: the start must lie inside the plane",
    ),
    (
        "goal outside the plane",
        lambda t: t.replace("center = [5.0, 19.0]", "center = [5.0, 25.0]"),
        r"goal.center = \[5.0, 25.0\]: the goal box .* must lie inside the plane",
    ),
    (
        "start inside the goal",
        lambda t: t.replace("center = [5.0, 19.0]", "center = [5.0, 1.5]"),
        r"(the start lies inside the goal box|goal)",
    ),
    (
        "obstacle wider than the plane",
        lambda t: t.replace("radius = 0.25", "radius = 6.0"),
        r"obstacles\[0\].radius = 6.0: the diameter must be smaller",
    ),
    (
        "count negative",
        lambda t: t.replace("count = 9", "count = -9"),
        r"obstacles(\[0\])?.count = -9: must be >= 0",
    ),
    (
        "count not an integer",
        lambda t: t.replace("count = 9", "count = 9.5"),
        r"count = 9.5: must be an integer",
    ),
    (
        "count 10^12",
        lambda t: t.replace("count = 9", "count = 1000000000000"),
        r"1,000,000,000,006 obstacles in all, more than the 100,000",
    ),
    (
        "disks covering the plane",
        lambda t: t.replace("count = 9", "count = 3000"),
        r"the obstacles' disks cover [\d.]+ m2 together, more than 90% of the plane's 200 m2",
    ),
    ("no speeds", lambda t: t.replace("speeds = [1.0, 2.0]", "speeds = []", 1), r"speeds"),
    ("negative speed", lambda t: t.replace("speeds = [1.0, 2.0]", "speeds = [-1.0]", 1), r"speeds"),
    (
        "frame rate 1e9 Hz",
        lambda t: t.replace("frame_rate = 30.0", "frame_rate = 1e9"),
        r"run.frame_rate = 1000000000.0: must be a number in \[1, 1,000\] Hz \(below 1 Hz",
    ),
    (
        "frame rate 0",
        lambda t: t.replace("frame_rate = 30.0", "frame_rate = 0.0"),
        r"run.frame_rate = 0.0: must be a number in \[1, 1,000\] Hz",
    ),
    (
        "frame rate 1e-9 Hz",
        lambda t: t.replace("frame_rate = 30.0", "frame_rate = 1e-9"),
        r"run.frame_rate = 1e-09: must be a number in \[1, 1,000\] Hz",
    ),
    (
        "timeout 0",
        lambda t: t.replace("timeout = 60.0", "timeout = 0.0"),
        r"run.timeout = 0.0: must be a number in \(0, 1,000,000\] s",
    ),
    ("timeout NaN", lambda t: t.replace("timeout = 60.0", "timeout = nan"), r"run.timeout = nan"),
    (
        "timeout 1e300 s",
        lambda t: t.replace("timeout = 60.0", "timeout = 1e300"),
        r"run.timeout = 1e\+300: must be a number in \(0, 1,000,000\] s",
    ),
    (
        "perception range negative",
        lambda t: t.replace("range = 4.0", "range = -4.0"),
        r"perception.range = -4.0",
    ),
    (
        "unknown perception measure",
        lambda t: t.replace('measure = "surface"', 'measure = "edge"'),
        r"perception.measure",
    ),
    (
        "clearance leaving no room",
        lambda t: t.replace("clearance = 1.5", "clearance = 100.0"),
        r"no position in the plane keeps an obstacle",
    ),
    (
        "obstacle speed 1e308 m/s",
        lambda t: t.replace("speeds = [1.0, 2.0]", "speeds = [1.0, 1e308]", 1),
        r"obstacles\[0\].speeds = \[1.0, 1e\+308\]: every element must be a number in \(0, 100\]",
    ),
    (
        "start course 1e300 rad",
        lambda t: re.sub(r"course = [-\d.e+]+", "course = 1e300", t, count=1),
        r"robot.course = 1e\+300: must be a number in \[-6.28319, 6.28319\] rad",
    ),
    (
        "a 5,000-character name",
        lambda t: t.replace('name = "paper"', f'name = "{"n" * 5000}"', 1),
        r"name = 'n{40}\.\.\.': must be 1 to 100 printable characters \(it names the run's output",
    ),
    (
        "arrays nested 5,000 deep",
        lambda t: t + "\n[junk]\na = " + "[" * 5000 + "]" * 5000 + "\n",
        r"not read: its tables or arrays nest too deeply for the TOML parser",
    ),
):
    case(
        f"scenario/{label}",
        "scenario",
        _scenario(edit),
        "refused",
        what,
        slow=label not in ("frame rate 1e9 Hz", "count 10^12"),
    )

# ---------------------------------------------------------------- run values


def _values(config: dict[str, Any] | None = None, **kw: Any):
    def make(env: Any, where: Path) -> dict[str, Any]:
        return {"fmu": env.fmus["reference"], "config": config or {}, **kw}

    return make


for label, config, what in (
    (
        "duration 1e9 s",
        {"duration": 1e9},
        r"RunConfig.duration must be a number in \(0, 1,000,000\] s \(11.6 days",
    ),
    ("duration 1e-9 s", {"duration": 1e-9}, r"is shorter than one frame"),
    ("duration 0", {"duration": 0.0}, r"duration must be a number in \(0, 1,000,000\] s"),
    ("duration NaN", {"duration": math.nan}, r"duration"),
    ("duration negative", {"duration": -1.0}, r"duration must be a number in \(0, 1,000,000\]"),
    ("seed negative", {"seed": -1}, r"seed must be an integer in \[0, 4,294,967,296\)"),
    ("seed not an integer", {"seed": 1.5}, r"seed must be an integer in \[0, 4,294,967,296\)"),
    ("period 1e9 frames", {"period": 10**9}, r"period must be an integer in \[1, 1,000,000\]"),
    ("period beyond the run", {"period": 1000, "duration": 1.0}, r"longer than the run's 30 "),
    ("a negative weight", {"weights": (-1.0, 1.0, 1.0)}, r"weights must be a number in \[0, 1\]"),
    ("rtol 1", {"rtol": 1.0}, r"rtol must be a number in \[1e-12, 0.01\]"),
    ("weights not summing to 1", {"weights": (0.5, 0.6, 0.0)}, r"sum to 1"),
    ("unknown PID mode", {"pid": "fuzzy"}, r"pid must be one of"),
    ("unknown planner", {"planner": "psychic"}, r"unknown planner 'psychic'"),
):
    case(f"values/{label}", "run", _values(config), "refused", what, slow=label != "duration 1e9 s")
for label, limits, what in (
    ("step timeout 0", {"step_timeout": 0}, r"step_timeout must be a finite time > 0 s"),
    ("step timeout 1e-9 s", {"step_timeout": 1e-9}, r"step_timeout must be a number in \[0.1, "),
    ("wall limit NaN", {"wall_limit": math.nan}, r"wall_limit must be a finite time > 0 s"),
    ("isolation 'maybe'", {"isolate": "maybe"}, r"isolate must be one of auto, always, never"),
):
    case(f"values/{label}", "run", _values(limits_kw=limits), "refused", what)
case(
    "values/a valid run, isolated (reference FMU)",
    "run",
    _values({"duration": 2.0}),
    "runs",
    slow=False,
)

# ---------------------------------------------------------------- sweep results files


def _results(edit: Callable[[Path], None], expect_runs: bool = False):
    def make(env: Any, where: Path) -> dict[str, Any]:
        out = where / "sweep"
        shutil.copytree(env.finished_sweep, out)
        edit(out)
        return {"out": out}

    return make


def _edit_field(column: str, value: str, line: int = 2):
    def edit(out: Path) -> None:
        path = out / "results.csv"
        lines = path.read_text().splitlines(keepends=True)
        fields = lines[line - 1].rstrip("\n").split(",")
        i = sweep.COLUMNS.index(column)
        fields[i] = value if fields[i] != value else value + "0"
        lines[line - 1] = ",".join(fields) + "\n"
        path.write_text("".join(lines))

    return edit


def _lines(fn: Callable[[list[str]], list[str]]):
    def edit(out: Path) -> None:
        path = out / "results.csv"
        path.write_text("".join(fn(path.read_text().splitlines(keepends=True))))

    return edit


def _sidecar(fn: Callable[[dict], dict | str]):
    def edit(out: Path) -> None:
        path = out / "sweep.json"
        new = fn(json.loads(path.read_text()))
        path.write_text(new if isinstance(new, str) else json.dumps(new))

    return edit


CHECKSUM = r"line 2 \(run 0\) does not match its checksum"
for column, value in (
    ("travel_time", "7.25"),
    ("collisions", "0"),
    ("min_clearance", "0.3"),
    ("status", "ok"),
    ("control_error_paper", "0.5"),
):
    case(
        f"results/hand-edited {column}",
        "resume",
        _results(_edit_field(column, value)),
        "refused",
        CHECKSUM,
        slow=column != "travel_time",
    )
for label, edit, expect, what in (
    (
        "a field deleted",
        _lines(lambda ls: [ls[0], ls[1].replace(",", "", 1), *ls[2:]]),
        "refused",
        r"corrupt at line 2: \d+ fields, expected",
    ),
    (
        "a garbage line",
        _lines(lambda ls: [ls[0], "garbage\n", *ls[1:]]),
        "refused",
        r"corrupt at line 2: 1 fields",
    ),
    (
        "binary garbage",
        lambda out: (out / "results.csv").write_bytes(
            (out / "results.csv").read_bytes().replace(b"\n", b"\n\xff\xfe\x00\n", 1)
        ),
        "refused",
        r"corrupt at line 2: not UTF-8 text",
    ),
    (
        "header changed",
        _lines(lambda ls: ["index,run\n", *ls[1:]]),
        "refused",
        r"not a sweep results file",
    ),
    ("empty results file", _lines(lambda ls: []), "refused", r"it is empty \(no header\)"),
    (
        "row of another grid position",
        _edit_field("index", "3"),
        "refused",
        r"(is not a run of sweep|does not match its checksum)",
    ),
    (
        "torn last line (a kill while writing)",
        _lines(lambda ls: [*ls[:-1], ls[-1][:40]]),
        "runs",
        "",
    ),
    ("the same row twice", _lines(lambda ls: [*ls, ls[1]]), "runs", ""),
    (
        "results.csv missing (sweep.json kept): a fresh start",
        lambda out: (out / "results.csv").unlink(),
        "runs",
        "",
    ),
):
    case(f"results/{label}", "resume", _results(edit), expect, what)
for label, fn, what in (
    ("sweep.json missing", None, r"sweep.json is missing"),
    ("sweep.json not JSON", lambda d: "{not json", r"sweep.json is not valid JSON"),
    (
        "sweep.json of another sweep",
        lambda d: {**d, "sweep": {**d["sweep"], "name": "other"}},
        r"holds results of a different sweep \(name: 'other' there, 'mini' here\)",
    ),
    (
        "sweep.json of another format version",
        lambda d: {**d, "version": 1},
        r"format version 1, this version reads 2",
    ),
):
    edit = (lambda out: (out / "sweep.json").unlink()) if fn is None else _sidecar(fn)
    case(f"results/{label}", "resume", _results(edit), "refused", what)

# ---------------------------------------------------------------- the command line


def _cli(*args: str, **extra: Any):
    def make(env: Any, where: Path) -> dict[str, Any]:
        subs = {
            "{ref}": str(env.fmus["reference"]),
            "{chaos}": str(env.fmus["chaos"]),
            "{out}": str(where / "out"),
            "{where}": str(where),
        }
        argv = list(args)
        for key, value in subs.items():
            argv = [a.replace(key, value) for a in argv]
        for key, (fault, stage) in extra.pop("maps", {}).items():
            argv[argv.index(key)] = str(
                hostile.chaos_mapping(where / f"{fault}.map.toml", fault, stage=stage, at=1.0)
            )
        return {"argv": argv, **extra}

    return make


CLI_RUN = ("run", "--pid", "fixed", "--duration", "1.5", "--no-progress", "--step-timeout", "2")
for fault, what in (
    ("segfault", r"crashed \(SIGSEGV\) in stage 'doStep' at t = 1 s"),
    ("hang", r"did not answer within 2 s in stage 'doStep' at t = 1 s"),
    ("exit", r"exited with code 3 in stage 'doStep' at t = 1 s"),
    ("sigbus", r"crashed \(SIGBUS\) in stage 'doStep'"),
):
    case(
        f"cli/gaavoid run, plant {fault} mid-run",
        "cli",
        _cli(
            *CLI_RUN,
            "--plant",
            "{chaos}",
            "--map",
            "MAP",
            "--out",
            "{out}",
            maps={"MAP": (fault, 1)},
            log="log_fixed_pid.csv",
        ),
        "fails",
        what,
        ROWS_AT_1S,
        budget=90,
        slow=fault != "segfault",
    )
case(
    "cli/gaavoid simulate, plant segfault mid-run",
    "cli",
    _cli(
        "simulate",
        "--duration",
        "1.5",
        "--plant",
        "{chaos}",
        "--map",
        "MAP",
        "--out",
        "{out}",
        maps={"MAP": ("segfault", 1)},
        log="log.csv",
    ),
    "fails",
    r"crashed \(SIGSEGV\) in stage 'doStep' at t = 1 s",
    ROWS_AT_1S,
    budget=90,
)
case(
    "cli/gaavoid run, fault at reset: the cause, not an empty log",
    "cli",
    _cli(
        *CLI_RUN,
        "--plant",
        "{chaos}",
        "--map",
        "MAP",
        "--out",
        "{out}",
        maps={"MAP": ("raise", 0)},
        log="log_fixed_pid.csv",
    ),
    "fails",
    r"initialisation failed: .*wheel encoder lost",
    0,
    budget=90,
)
for label, argv, what in (
    ("--weights 0.3,0.7", ("run", "--weights", "0.3,0.7"), r"--weights must be three numbers"),
    ("--seed -1", ("run", "--seed", "-1"), r"--seed must be an integer >= 0, got '-1'"),
    (
        "--duration 1e9",
        ("simulate", "--duration", "1e9"),
        r"--duration must be a number in \(0, 1,000,000\] s \(11.6 days",
    ),
    (
        "--duration 1e5 (3,000,000 frames)",
        ("simulate", "--duration", "1e5"),
        r"--duration: duration 100000 s at 30 Hz would be 3,000,000 frames",
    ),
    (
        "--seeds 10^12",
        ("sweep", "table3", "--seeds", "1000000000000"),
        r"--seeds must be an integer in \[0, 10,000,000\] seeds",
    ),
    (
        "--weights -1,1,1 (a negative value reaches its check)",
        ("run", "--weights", "-1,1,1"),
        r"--weights must be three numbers alpha,beta,gamma, each >= 0, summing to 1; got '-1,1,1'",
    ),
    (
        "--period 1e9 --duration 1",
        ("run", "--period", "1000000000", "--duration", "1"),
        r"--period must be an integer in \[1, 1,000,000\] frames",
    ),
    ("--step-timeout 1e-9", ("run", "--step-timeout", "1e-9"), r"--step-timeout must be a number"),
    ("--planner os:system", ("run", "--planner", "os:system", "--duration", "0.3"), r"os:system"),
    ("--out under a file", ("run", "--out", "{where}/f/sub"), r"--out: cannot write to .*/f/sub"),
    ("--jobs 0", ("sweep", "table3", "--jobs", "0"), r"--jobs must be an integer >= 1"),
):
    case(
        f"cli/{label}",
        "cli",
        _cli(*argv, blocker=True),
        "refused",
        what,
        budget=60,
        slow=label != "--weights 0.3,0.7",
    )
case(
    "cli/gaavoid sweep, one plant hangs: a failed row naming the step",
    "cli",
    _cli(
        "sweep",
        "{where}/grid.toml",
        "--jobs",
        "1",
        "--out",
        "{out}",
        "--step-timeout",
        "2",
        grid=("hang", 1),
    ),
    "fails",
    r"run 0 \(seed 0\) failed: plant fault: .*did not answer within 2 s in stage "
    r"'doStep' at t = 1 s",
    None,
    budget=120,
)
case(
    "cli/gaavoid sweep --jobs 2, one plant hangs and one segfaults: two failed rows",
    "cli",
    _cli(
        "sweep",
        "{where}/grid.toml",
        "--jobs",
        "2",
        "--out",
        "{out}",
        "--step-timeout",
        "2",
        grid=("hang", 1),
    ),
    "fails",
    r"(?s)(?=.*did not answer within 2 s in stage 'doStep' at t = 1 s)"
    r"(?=.*crashed \(SIGSEGV\) in stage 'doStep' at t = 1 s)",
    None,
    budget=180,
)


# ============================================================================ running a case


@dataclass
class Observation:
    outcome: str  # "refused", "fails", "runs", "crash", "traceback"
    message: str = ""
    rows: int | None = None
    streamed_rows: int | None = None
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error_text(exc: BaseException) -> str:
    problems = getattr(exc, "problems", None)
    return "\n".join(problems) if problems else str(exc)


def _observe_load(env: Any, args: dict[str, Any]) -> Observation:
    try:
        with IsolatedPlant(args["fmu"], mapping=args.get("mapping"), kind=args.get("kind", "auto")):
            pass
    except USER_ERRORS as exc:
        return Observation("refused", _error_text(exc))
    except Exception as exc:  # noqa: BLE001 - judged as a traceback
        return Observation("traceback", f"{type(exc).__name__}: {exc}")
    return Observation("runs")


def _observe_run(env: Any, args: dict[str, Any], where: Path) -> Observation:
    from gaavoid_cosim.experiments.runner import run

    log = where / "log.csv"
    try:
        limits = args.get("limits") or RunLimits(
            **{
                "step_timeout": STEP_TIMEOUT,
                "start_timeout": START_TIMEOUT,
                **args.get("limits_kw", {}),
            }
        )
        fields = {
            "scenario": args.get("scenario", "paper"),
            "duration": DURATION,
            "pid": "fixed",
            **args.get("config", {}),
        }
        config = RunConfig(plant=args["fmu"], plant_map=args.get("mapping"), **fields)
        result = run(config, limits=limits, log_file=log)
    except USER_ERRORS as exc:
        return Observation("refused", _error_text(exc))
    except Exception as exc:  # noqa: BLE001
        return Observation("traceback", f"{type(exc).__name__}: {exc}")
    finally:
        runner.close_plants()
    streamed = len(RunLog.read_csv(log)) if log.is_file() else None
    if result.error:
        return Observation("fails", result.error, len(result.log), streamed)
    return Observation("runs", "", len(result.log), streamed)


def _observe_scenario(env: Any, args: dict[str, Any], where: Path) -> Observation:
    try:
        load_scenario(args["scenario"])
    except USER_ERRORS as exc:
        return Observation("refused", str(exc))
    except Exception as exc:  # noqa: BLE001
        return Observation("traceback", f"{type(exc).__name__}: {exc}")
    return _observe_run(
        env,
        {
            "fmu": env.fmus["reference"],
            "scenario": args["scenario"],
            "limits": RunLimits(isolate="never"),
        },
        where,
    )


class _FakeRun:
    """The sweep's run function replaced by a quick, deterministic fake."""

    def __call__(self, index, config, ident, limits=None):
        row = dict.fromkeys(sweep.COLUMNS)
        row.update(sweep._config_row(index, config), run_id=ident, status="ok", wall_time=0.1)
        row.update(
            success=True,
            travel_time=7.0 + index / 10,
            collisions=index % 2,
            min_clearance=0.25,
            control_error_paper=0.9,
        )
        return row


def _observe_resume(env: Any, args: dict[str, Any], monkeypatch: Any) -> Observation:
    monkeypatch.setattr(sweep, "execute_run", _FakeRun())
    try:
        res = sweep.run_sweep(
            env.mini_spec, args["out"], resume=True, plant=env.stub, progress=False
        )
    except USER_ERRORS as exc:
        return Observation("refused", str(exc))
    except Exception as exc:  # noqa: BLE001
        return Observation("traceback", f"{type(exc).__name__}: {exc}")
    obs = Observation("runs", rows=len(res))
    if not res.complete:
        obs.notes.append(f"resume left {len(res)}/{len(res.spec)} runs")
        obs.outcome = "fails"
    return obs


def _observe_cli(env: Any, args: dict[str, Any], where: Path) -> Observation:
    argv = list(args["argv"])
    if args.get("blocker"):
        (where / "f").write_text("a file, not a folder")
        if "--out" not in argv:
            argv += ["--out", str(where / "out")]
        if argv[0] in ("run", "simulate") and "--plant" not in argv:
            argv += ["--plant", str(env.fmus["reference"])]
    if "grid" in args:
        fault, stage = args["grid"]
        first = hostile.chaos_mapping(where / "first.map.toml", fault, stage=stage, at=1.0)
        second = hostile.chaos_mapping(where / "second.map.toml", "segfault", stage=1, at=1.0)
        (where / "grid.toml").write_text(
            f'[base]\nduration = 1.5\nplant = "{env.fmus["chaos"]}"\n'
            f'[grid]\nplant_map = ["{first}", "{second}"]\n'
        )
    proc = subprocess.run(
        [sys.executable, "-m", "gaavoid_cosim.cli", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=dict(os.environ, TMPDIR=str(env.temp)),
        cwd=where,
    )
    err = proc.stderr
    errors = [ln for ln in err.splitlines() if ln.startswith("gaavoid: error:")]
    if proc.returncode < 0:
        return Observation("crash", f"{signal.Signals(-proc.returncode).name}: {err[-300:]}")
    if "Traceback" in err:
        return Observation("traceback", err[-500:])
    message = "\n".join(errors) or err.strip()
    if "grid" in args:  # the failed rows are reported on stderr as they happen
        message = "\n".join(ln[ln.index("run ") :] for ln in err.splitlines() if " failed: " in ln)
    if proc.returncode == 0:
        return Observation("runs", message)
    if proc.returncode == 2:
        return Observation("traceback", f"usage error (exit 2): {message}")
    out = where / "out"
    log = out / args["log"] if "log" in args else None
    rows = len(RunLog.read_csv(log)) if log is not None and log.is_file() else None
    kind = "refused" if not out.exists() or not any(out.iterdir()) else "fails"
    obs = Observation(
        kind if "log" not in args and "grid" not in args else "fails", message, rows, rows
    )
    if len(errors) > 1 and "grid" not in args and "log" in args and "--pid" not in argv:
        obs.notes.append(f"{len(errors)} error lines")
    return obs


def judge(c: Case, obs: Observation) -> dict[str, bool]:
    """The six counts of one case (True: that count is hit)."""
    text = obs.message
    bad = {
        "crash": obs.outcome == "crash",
        "hang": obs.seconds > c.budget,
        "traceback": obs.outcome == "traceback",
        "frames lost": False,
        "misleading": False,
        "accepted": False,
        "rejected": False,
    }
    if obs.outcome in ("crash", "traceback"):
        return bad
    if c.expect == "runs":
        bad["rejected"] = obs.outcome != "runs"
        return bad
    if obs.outcome == "runs":
        bad["accepted"] = True
        return bad
    bad["misleading"] = not re.search(c.message, text, re.M) or any(w in text for w in BANNED)
    if c.expect == "fails" and c.rows is not None:
        bad["frames lost"] = obs.rows != c.rows or (
            obs.streamed_rows is not None and obs.streamed_rows != obs.rows
        )
    if c.expect == "fails" and c.rows is None and c.entry in ("run", "cli"):
        bad["frames lost"] = obs.streamed_rows is not None and obs.streamed_rows != obs.rows
    return bad


# ============================================================================ fixtures


class Env:
    """Everything the cases build on, made once per test session."""

    def __init__(self, root: Path) -> None:
        from gaavoid_cosim.reports.plants import FOREIGN_DIR, prepare_plants

        self.root = root
        self.temp = root / "temp"  # the temp dir of this module: leftovers are counted here
        self.temp.mkdir()
        plants = {
            e.name: e.path for e in prepare_plants(root / "plants", ["reference", "cs3_rover"])
        }
        self.fmus: dict[str, Path] = {**plants, **hostile.build_chaos(root / "chaos")}
        self.rover_map = FOREIGN_DIR / "cs3_rover.map.toml"
        self.stub = root / "stub.fmu"
        self.stub.write_bytes(b"not opened by the fake runs")
        self.mini_spec = sweep.SweepSpec(
            "mini", base=(("duration", 1.0),), grid=(("period", (5, 10)), ("seed", (0, 1)))
        )
        self.finished_sweep = root / "finished"


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("faults")
    environment = Env(root)
    saved = tempfile.tempdir
    tempfile.tempdir = str(environment.temp)  # this process's unpacked FMUs go there too
    mp = pytest.MonkeyPatch()
    mp.setattr(sweep, "execute_run", _FakeRun())
    sweep.run_sweep(
        environment.mini_spec, environment.finished_sweep, plant=environment.stub, progress=False
    )
    mp.undo()
    yield environment
    runner.close_plants()
    tempfile.tempdir = saved


OBSERVED: dict[str, tuple[Case, Observation, dict[str, bool]]] = {}


def _params() -> list[Any]:
    return [pytest.param(c, id=c.name, marks=[pytest.mark.slow] if c.slow else []) for c in CASES]


@pytest.mark.parametrize("c", _params())
def test_case(c: Case, env: Env, tmp_path: Path, monkeypatch) -> None:
    args = c.make(env, tmp_path)
    t0 = time.monotonic()
    if c.entry == "load":
        obs = _observe_load(env, args)
    elif c.entry == "run":
        obs = _observe_run(env, args, tmp_path)
    elif c.entry == "scenario":
        obs = _observe_scenario(env, args, tmp_path)
    elif c.entry == "resume":
        obs = _observe_resume(env, args, monkeypatch)
    else:
        obs = _observe_cli(env, args, tmp_path)
    obs.seconds = time.monotonic() - t0
    verdict = judge(c, obs)
    OBSERVED[c.name] = (c, obs, verdict)
    hit = [k for k, v in verdict.items() if v]
    assert not hit, (
        f"{c.name}: {', '.join(hit)}; expected {c.expect} /{c.message}/ rows {c.rows}; got "
        f"{obs.outcome}, rows {obs.rows} (streamed {obs.streamed_rows}), {obs.seconds:.1f} s: "
        f"{obs.message[:600]}"
    )


def test_the_corpus_is_big_and_covers_every_class() -> None:
    names = [c.name for c in CASES]
    assert len(names) == len(set(names))
    assert len(CASES) >= 150, len(CASES)
    classes = {n.split("/")[0] for n in names}
    assert classes == {
        "archive",
        "xml",
        "contract",
        "binary",
        "plant",
        "lies",
        "mapping",
        "scenario",
        "values",
        "results",
        "cli",
    }
    assert {c.expect for c in CASES} == {"refused", "fails", "runs"}
    assert 10 <= sum(not c.slow for c in CASES) <= 40  # the quick sample


def test_the_corpus_totals_are_zero(env: Env) -> None:
    """Totals of the cases run in this session; no unpacked FMU left in the temp dir."""
    runner.close_plants()
    assert OBSERVED, "no case ran"
    counts = {k: sum(v[2][k] for v in OBSERVED.values()) for k in next(iter(OBSERVED.values()))[2]}
    leftovers = sorted(p.name for p in env.temp.glob(EXTRACT_PREFIX + "*"))
    table = os.environ.get("GAAVOID_FAULTS_TABLE")
    if table:
        Path(table).write_text(_table(counts, leftovers))
    assert leftovers == [], leftovers
    assert all(v == 0 for v in counts.values()), counts


def _table(counts: dict[str, int], leftovers: list[str]) -> str:
    rows = []
    for name, (c, obs, verdict) in OBSERVED.items():
        klass, what = name.split("/", 1)
        hit = [k for k, v in verdict.items() if v]
        message = _one_line(obs.message).replace("|", "\\|")
        # the test's temp folders say nothing: cut them (and the unpacked FMU's folder) out
        message = re.sub(r"/[^\s'\"]*?pytest-\d+/[^/\s'\"]+/", "", message)
        message = re.sub(r"temp/gaavoid-fmu-p\d+-[^/\s]+/", "(unpacked)/", message)
        if len(message) > 160:
            message = message[:157] + "..."
        rows.append(
            f"| {klass} | {what.replace('|', '/')} | {c.entry} | {c.expect} | {obs.outcome} | "
            f"{'' if obs.rows is None else obs.rows} | {obs.seconds:.1f} | "
            f"{'**' + ', '.join(hit) + '**' if hit else 'ok'} | {message} |"
        )
    head = (
        f"Cases run: {len(OBSERVED)}.  Totals: "
        + ", ".join(f"{k} {v}" for k, v in counts.items())
        + f"; unpacked FMUs left in the temp dir: {len(leftovers)}.\n\n"
        "| class | case | entry | expected | outcome | rows kept | s | verdict | message |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    return head + "\n".join(rows) + "\n"


@pytest.mark.slow
def test_without_isolation_a_crash_ends_the_process_but_the_log_survives(env: Env, tmp_path):
    """--isolate never: the FMU runs in gaavoid's process; its crash ends it, not the log."""
    mapping = hostile.chaos_mapping(tmp_path / "crash.map.toml", "segfault", at=1.0)
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gaavoid_cosim.cli",
            *CLI_RUN,
            "--isolate",
            "never",
            "--plant",
            str(env.fmus["chaos"]),
            "--map",
            str(mapping),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=dict(os.environ, TMPDIR=str(env.temp)),
    )
    assert proc.returncode == -signal.SIGSEGV, proc.stderr
    log = RunLog.read_csv(out / "log_fixed_pid.csv")
    assert len(log) == ROWS_AT_1S and log["t"][-1] == pytest.approx(1.0)
    # its unpacked FMU is left behind, and the next extraction (any process) removes it
    assert len(list(env.temp.glob(EXTRACT_PREFIX + "*"))) == 1
    with IsolatedPlant(env.fmus["reference"]):
        pass
    runner.close_plants()
    assert list(env.temp.glob(EXTRACT_PREFIX + "*")) == []
