"""Hostile plants for the fault tests: FMUs that crash, hang, exit, return NaN or lie.

Not a test module (no ``test_`` prefix): ``tests/fmi/test_isolated.py`` and
``tests/test_fault_injection.py`` import it.

The *chaos plant* is one Python FMU (FMI 2.0 Co-Simulation, built with
pythonfmu) whose fault is chosen by three real parameters, set through a
mapping file's ``[parameters]`` table, so that one build serves every case:

* ``fault_code``: what goes wrong (:data:`FAULTS`);
* ``fault_stage``: where -- 0 in ``exitInitializationMode`` (the reset),
  1 in ``doStep``, 2 in reading the outputs (the getter of ``v``);
* ``fault_time``: from which simulated time on (stages 1 and 2), s;
* ``fault_value``: a number some faults use (seconds of a slow step).

Faults at instantiation cannot be set by a parameter (nothing is set before
it); :func:`build_chaos` also builds one small FMU per :data:`INSTANTIATE_FAULTS`
entry with the fault fixed in the script.  An FMI 3.0 variant (pythonfmu3)
covers the FMI 3 status codes (:data:`FMI3_FAULTS`).

The plant itself is the existing test's simple robot: all wheels steer, no yaw,
first-order speed, rate-limited steering, start pose from ``x0``/``y0``/``delta0``.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable
from pathlib import Path

#: fault_code -> what the chaos plant does.
FAULTS: dict[str, int] = {
    "none": 0,
    "segfault": 1,  # reads address 0 (SIGSEGV)
    "sigbus": 2,  # raises SIGBUS at itself (as a truncated shared library does)
    "abort": 3,  # abort() (SIGABRT)
    "exit": 4,  # _exit(3) from inside the binary
    "hang": 5,  # sleeps for an hour
    "busy": 6,  # spins forever, holding the GIL
    "raise": 7,  # an exception inside the FMU
    "nan": 8,  # v becomes NaN
    "inf": 9,  # x becomes +inf
    "slow": 10,  # every step sleeps fault_value s
    "sigkill": 11,  # SIGKILL at itself (as the OOM killer does)
    "sysexit": 12,  # SystemExit raised inside the FMU's Python
    "huge": 13,  # v = 1e300: finite, and absurd
    "lie_kmh": 20,  # reports v in km/h (declared m/s)
    "lie_deg": 21,  # reports course in degrees (declared rad)
    "lie_cm": 22,  # reports x, y in cm (declared m)
    "lie_course": 23,  # reports a course 90 degrees off the direction it moves
    "lie_frozen": 24,  # x, y stop changing while v says it drives
    "jump_y": 25,  # y jumps by fault_value m once, at fault_time (a teleport)
    "spin": 26,  # steering angle and course become 1e6 rad
    "teleport_x": 27,  # x becomes 1e300 m: finite, and absurd
}

#: Faults at instantiation: one FMU each (the code is fixed in the script).
INSTANTIATE_FAULTS: dict[str, str] = {
    "raise": 'raise RuntimeError("licence server not found")',
    "segfault": "import ctypes\n            ctypes.string_at(0)",
    "exit": "import os\n            os._exit(4)",
    "hang": "import time\n            time.sleep(3600)",
}

#: FMI 3.0 chaos faults (fault_code of the pythonfmu3 plant).
FMI3_FAULTS: dict[str, int] = {"none": 0, "error_status": 1, "terminate": 2, "segfault": 3}

_CHAOS2 = """
import math
import os
import signal
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

INPUTS = ("tau_fl", "tau_fr", "tau_rl", "tau_rr", "tau_brake", "delta_cmd")
OUTPUTS = ("x", "y", "psi", "v", "course", "delta")
PARAMS = {{"x0": 5.0, "y0": 1.0, "delta0": math.pi / 2, "fault_code": 0.0,
          "fault_stage": 1.0, "fault_time": 1e9, "fault_value": 0.0}}


class {cls}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if kwargs.get("instance_name") != "dummyInstance":
            {instantiate}
        for n, value in PARAMS.items():
            setattr(self, n, value)
            self.register_variable(
                Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            )
        for n in INPUTS:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        self.t = 0.0
        self._start()
        for n in OUTPUTS:
            self.register_variable(
                Real(n, causality=Fmi2Causality.output, getter=(lambda n=n: self._out(n)))
            )

    def _start(self):
        self.px, self.py = self.x0, self.y0
        self.sv, self.sdelta, self.spsi = 0.0, self.delta0, 0.0
        self.scourse = self.sdelta
        self.jumped = False

    def _fault(self):
        code = int(self.fault_code)
        if code == 1:
            import ctypes
            ctypes.string_at(0)
        elif code == 2:
            os.kill(os.getpid(), signal.SIGBUS)
        elif code == 3:
            os.abort()
        elif code == 4:
            os._exit(3)
        elif code == 5:
            time.sleep(3600)
        elif code == 6:
            while True:
                pass
        elif code == 7:
            raise RuntimeError("chaos: wheel encoder lost")
        elif code == 8:
            self.sv = math.nan
        elif code == 9:
            self.px = math.inf
        elif code == 10:
            time.sleep(self.fault_value)
        elif code == 11:
            os.kill(os.getpid(), signal.SIGKILL)
        elif code == 12:
            raise SystemExit(2)
        elif code == 13:
            self.sv = 1e300
        elif code == 25 and not self.jumped:
            self.py += self.fault_value
            self.jumped = True
        elif code == 26:
            self.sdelta = self.scourse = 1e6
        elif code == 27:
            self.px = 1e300

    def exit_initialization_mode(self):
        self._start()
        if int(self.fault_stage) == 0:
            self._fault()

    def do_step(self, t, h):
        drive = (self.tau_fl + self.tau_fr + self.tau_rl + self.tau_rr) / 0.1
        brake = 4 * max(self.tau_brake, 0) / 0.1 * math.tanh(self.sv / 0.05)
        self.sv += h * (drive - brake - 4.0 * self.sv) / 40.0
        step = h * math.pi / 2
        self.sdelta += max(-step, min(step, self.delta_cmd - self.sdelta))
        self.scourse = self.spsi + self.sdelta
        if int(self.fault_code) != 24:
            self.px += h * self.sv * math.cos(self.scourse)
            self.py += h * self.sv * math.sin(self.scourse)
        self.t = t + h
        if int(self.fault_stage) == 1 and t >= self.fault_time - 1e-9:
            self._fault()
        return True

    def _out(self, n):
        code = int(self.fault_code)
        if n == "v" and int(self.fault_stage) == 2 and self.t >= self.fault_time - 1e-9:
            self._fault()
        value = {{"x": self.px, "y": self.py, "psi": self.spsi, "v": self.sv,
                 "course": self.scourse, "delta": self.sdelta}}[n]
        if code == 20 and n == "v":
            return 3.6 * value
        if code == 21 and n == "course":
            return math.degrees(value)
        if code == 22 and n in ("x", "y"):
            return 100.0 * value
        if code == 23 and n == "course":
            return value + math.pi / 2
        return value
"""

_CHAOS3 = """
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
        for n, value in (("x0", 5.0), ("y0", 1.0), ("delta0", math.pi / 2),
                         ("fault_code", 0.0), ("fault_time", 1e9)):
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
        if t >= self.fault_time - 1e-9:
            code = int(self.fault_code)
            if code == 1:
                return Fmi3StepResult(status=Fmi3Status.error)
            if code == 2:
                return Fmi3StepResult(terminateSimulation=True)
            if code == 3:
                import ctypes
                ctypes.string_at(0)
        return True
"""


def _class_name(stem: str) -> str:
    return "".join(w.title() for w in stem.split("_"))


def build_chaos(where: Path) -> dict[str, Path]:
    """Build the chaos FMUs into ``where``: ``chaos``, ``chaos3`` and ``inst_<fault>``."""
    from gaavoid_cosim.reports.plants import build_python_fmus

    where.mkdir(parents=True, exist_ok=True)
    sources = {"chaos": (_CHAOS2, "pass", "pythonfmu"), "chaos3": (_CHAOS3, "", "pythonfmu3")}
    for fault, code in INSTANTIATE_FAULTS.items():
        sources[f"inst_{fault}"] = (_CHAOS2, code, "pythonfmu")
    jobs = []
    for stem, (template, instantiate, tool) in sources.items():
        script = where / f"{stem}.py"
        script.write_text(template.format(cls=_class_name(stem), instantiate=instantiate))
        jobs.append({"script": script, "dest": where / f"{stem}.fmu", "tool": tool, "state": False})
    return {p.stem: p for p in build_python_fmus(jobs)}


def chaos_mapping(
    path: Path,
    fault: str | int,
    *,
    stage: int = 1,
    at: float = 1.0,
    value: float = 0.0,
    fmi3: bool = False,
) -> Path:
    """Write a mapping file that selects a fault of the chaos plant; its path."""
    code = fault if isinstance(fault, int) else (FMI3_FAULTS if fmi3 else FAULTS)[fault]
    lines = [
        "version = 1",
        "",
        "[parameters]",
        f"fault_code = {float(code)!r}",
        f"fault_time = {float(at)!r}",
    ]
    if not fmi3:
        lines += [f"fault_stage = {float(stage)!r}", f"fault_value = {float(value)!r}"]
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ archive and XML edits


def rewrite(src: Path, dst: Path, edit: Callable[[str, bytes], bytes | None]) -> Path:
    """Copy an FMU, passing every member's bytes through ``edit(name, data)`` (None drops it)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = edit(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item, data)
    return dst


def xml_edit(fn: Callable[[str], str]) -> Callable[[str, bytes], bytes]:
    """An archive edit that rewrites the text of ``modelDescription.xml``."""

    def edit(name: str, data: bytes) -> bytes:
        return fn(data.decode()).encode() if name == "modelDescription.xml" else data

    return edit


def binary_edit(fn: Callable[[bytes], bytes | None]) -> Callable[[str, bytes], bytes | None]:
    """An archive edit that rewrites (or drops) the platform's shared library."""

    def edit(name: str, data: bytes) -> bytes | None:
        return fn(data) if name.startswith("binaries/") and not name.endswith("/") else data

    return edit


def variable_tag(text: str, name: str) -> tuple[int, int]:
    """Start and end (exclusive, after ``>``) of the XML start tag of variable ``name``."""
    start = text.rindex("<", 0, text.index(f'name="{name}"'))
    return start, text.index(">", start) + 1


def replace_in_variable(text: str, name: str, old: str, new: str) -> str:
    """Replace ``old`` by ``new`` inside the start tag of variable ``name``."""
    start, end = variable_tag(text, name)
    tag = text[start:end]
    if old not in tag:
        raise ValueError(f"{old!r} is not in the tag of {name}: {tag}")
    return text[:start] + tag.replace(old, new, 1) + text[end:]


def set_fake_size(path: Path, member: str, size: int) -> Path:
    """Write a huge uncompressed size for ``member`` into the central directory (a zip bomb)."""
    data = bytearray(path.read_bytes())
    encoded = member.encode()
    at = 0
    while True:
        at = data.index(b"PK\x01\x02", at)
        name_len = int.from_bytes(data[at + 28 : at + 30], "little")
        if bytes(data[at + 46 : at + 46 + name_len]) == encoded:
            data[at + 24 : at + 28] = min(size, 0xFFFFFFFE).to_bytes(4, "little")
            break
        at += 4
    path.write_bytes(bytes(data))
    return path


def corrupt_member(path: Path, member: str) -> Path:
    """Flip bytes inside ``member``'s compressed data, so that its CRC check fails."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    offset = info.header_offset
    name_len = int.from_bytes(data[offset + 26 : offset + 28], "little")
    extra_len = int.from_bytes(data[offset + 28 : offset + 30], "little")
    body = offset + 30 + name_len + extra_len
    for k in range(min(16, info.compress_size)):
        data[body + k] ^= 0x5A
    path.write_bytes(bytes(data))
    return path


def near(value: float, target: float, tol: float = 1e-9) -> bool:
    return math.isclose(value, target, rel_tol=0, abs_tol=tol)
