"""Is this FMU a plant the controllers can run on? (``gaavoid check-fmu``)

Two stages, both reported in full (the check never stops at the first problem
it can get past):

1. **Reading**, without running anything: the archive, ``modelDescription.xml``
   (FMI version, Model Exchange / Co-Simulation, capabilities), the binary for
   this platform, the mapping file, and the contract binding — every contract
   input, output and start value is *found*, *mapped*, *missing* or has the
   *wrong unit* / *wrong causality* / *wrong type*.
2. **Probing**, only when reading found no problem: the FMU is instantiated,
   reset to the start pose of the ``paper`` scenario and stepped for a second
   straight ahead, then half a second with the steering command raised by
   0.3 rad.  Checked: finite outputs and no error status, the start pose,
   that a positive drive torque makes ``v`` positive, that ``x, y`` move along
   ``course``, and that a larger ``delta_cmd`` turns the course to the left
   (counter-clockwise) — sign and offset mistakes of a mapping show up here.

The probe runs in a child process by default: a foreign FMU that crashes
(segmentation fault) or hangs is reported as one problem instead of taking the
caller down.  Exit code 0 when there is no problem, else 1; one line per
problem.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "CheckReport",
    "PROBE_FRAMES",
    "PROBE_TIMEOUT",
    "check_fmu",
    "format_report",
    "probe_plant",
]

#: Frames of the straight-ahead part of the probe (1 s at 30 Hz).
PROBE_FRAMES = 30

#: Seconds the child process may take for the probe.
PROBE_TIMEOUT = 60.0

#: Drive torque per wheel during the probe, N.m.
PROBE_TORQUE = 0.5

#: Steering command step of the second part of the probe, rad.
PROBE_TURN = 0.3

#: Largest angle between the direction moved and the reported course, rad.
COURSE_TOLERANCE = math.radians(10.0)

_RESULT_TAG = "gaavoid-probe-result: "
_STAGE_TAG = "gaavoid-probe-stage: "


@dataclass(frozen=True)
class CheckReport:
    """Everything ``check-fmu`` found.

    Attributes
    ----------
    path : pathlib.Path
        The FMU.
    header : dict of str to str
        Facts about the FMU, in print order.
    rows : tuple of BindingRow
        The contract table (empty if the FMU could not be read).
    problems : tuple of str
        One line per problem; none means the FMU passes.
    warnings : tuple of str
        Notes that do not fail the check.
    probe : dict
        Numbers measured by the probe (empty if it did not run).
    """

    path: Path
    header: dict[str, str] = field(default_factory=dict)
    rows: tuple[Any, ...] = ()
    problems: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    probe: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems


class _ProbeFailed(Exception):
    """A semantic check of the probe failed (the message is the problem line)."""


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _start_pose() -> tuple[float, float, float]:
    from gaavoid_cosim.world import load_scenario

    robot = load_scenario("paper").robot
    return float(robot.start[0]), float(robot.start[1]), float(robot.course)


# ------------------------------------------------------------------- reading


def _read(path: Path, mapping: str | Path | None, kind: str) -> CheckReport:
    """Stage 1: everything that can be learned without loading the binary."""
    from gaavoid_cosim.fmi.mapping import MappingError, PlantMapping, load_mapping, sidecar_path
    from gaavoid_cosim.fmi.plant import (
        PlantError,
        binary_path,
        bind_contract,
        check_platform,
        read_model_description,
    )

    header: dict[str, str] = {"file": str(path)}
    problems: list[str] = []
    try:
        md = read_model_description(path)
    except PlantError as exc:
        return CheckReport(path, header, (), (str(exc),))
    offers = [k for k, iface in (("ME", md.modelExchange), ("CS", md.coSimulation)) if iface]
    header["FMI version"] = str(md.fmiVersion)
    header["model"] = f"{md.modelName or '?'} ({md.generationTool or 'tool not declared'})"
    header["interfaces"] = ", ".join(offers) or "none"
    chosen = ("CS" if "CS" in offers else "ME") if kind == "auto" else kind
    if chosen not in offers:
        problems.append(
            f"{path}: has no {chosen} interface (offers: {', '.join(offers) or 'none'})"
        )
    else:
        iface = md.modelExchange if chosen == "ME" else md.coSimulation
        header["uses"] = chosen
        state = "canGetAndSetFMUstate" if hasattr(iface, "canGetAndSetFMUstate") else ""
        header["capabilities"] = (
            ", ".join(
                name
                for name, on in (
                    ("directional derivatives", _declares_dd(path, chosen)),
                    ("FMU state get/set", bool(state and iface.canGetAndSetFMUstate)),
                )
                if on
            )
            or "none"
        )
        try:
            check_platform(path, md, chosen)
            header["binary"] = f"{binary_path(md, chosen)} (present)"
        except PlantError as exc:
            problems.append(str(exc))
            header["binary"] = f"{binary_path(md, chosen)} (MISSING)"
    header["variables"] = str(len(md.modelVariables))
    try:
        if mapping is not None:
            plan = load_mapping(mapping)
        elif sidecar_path(path).is_file():
            plan = load_mapping(sidecar_path(path))
        else:
            plan = PlantMapping()
        header["mapping"] = str(plan.source) if plan.source else "none (contract names)"
    except MappingError as exc:
        header["mapping"] = f"{mapping or sidecar_path(path)} (INVALID)"
        return CheckReport(path, header, (), (*problems, str(exc)))
    binding = bind_contract(md.modelVariables, plan)
    return CheckReport(
        path,
        header,
        binding.rows,
        (*problems, *binding.problems),
        binding.warnings,
    )


def _declares_dd(path: Path, kind: str) -> bool:
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    element = root.find("ModelExchange" if kind == "ME" else "CoSimulation")
    if element is None:
        return False
    flag = element.get("providesDirectionalDerivatives") or element.get(
        "providesDirectionalDerivative", "false"
    )
    return flag.strip().lower() == "true"


# ------------------------------------------------------------------- probing


def probe_plant(
    path: str | Path,
    mapping: str | Path | None = None,
    *,
    kind: str = "auto",
    frames: int = PROBE_FRAMES,
    stage=None,
) -> dict[str, Any]:
    """Stage 2 in this process: instantiate, reset, step, check the signs.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    mapping : str or pathlib.Path, optional
        Mapping file (default: the sidecar, if any).
    kind : {"auto", "ME", "CS"}
        Interface.
    frames : int
        Frames of the straight-ahead part (the turn takes half as many).
    stage : callable, optional
        Called with the name of each stage as it starts (the child process
        reports them, so a crash names its stage).

    Returns
    -------
    dict
        ``problems`` and ``warnings`` (lists of str) and the measured numbers.
    """
    from gaavoid_cosim.core import contract
    from gaavoid_cosim.fmi.plant import Plant, PlantError

    stage = stage or (lambda name: None)
    h = 1.0 / 30.0
    x0, y0, c0 = _start_pose()
    problems: list[str] = []
    warnings: list[str] = []
    facts: dict[str, Any] = {}
    plant = None
    try:
        stage("load")
        plant = Plant(path, kind=kind, mapping=mapping)
        stage("instantiate and initialise")
        t0 = time.perf_counter()
        out = plant.reset_pose(x0, y0, c0)
        facts["reset_ms"] = 1e3 * (time.perf_counter() - t0)
        psi0 = out["psi"]
        straight = c0 - psi0
        stage("speed sensitivity")
        sens = plant.speed_sensitivity(h)
        facts["sensitivity_source"] = plant.sensitivity_source
        facts["sensitivity"] = sens
        stage("step straight ahead")
        inputs = {n: PROBE_TORQUE for n in contract.WHEEL_TORQUES}
        inputs |= {"tau_brake": 0.0, "delta_cmd": straight}
        rows = [out]
        t0 = time.perf_counter()
        for _ in range(frames):
            rows.append(plant.step(h, inputs))
        facts["step_us"] = 1e6 * (time.perf_counter() - t0) / max(frames, 1)
        end = rows[-1]
        facts["v_after_straight"] = end["v"]
        facts["distance"] = math.hypot(end["x"] - x0, end["y"] - y0)
        # The semantic checks stop at the first failure: the later ones assume it.
        if not end["v"] > 1e-3:
            raise _ProbeFailed(
                f"a drive torque of {PROBE_TORQUE:g} N.m per wheel for {frames * h:.2g} s left "
                f"v = {end['v']:.4g} m/s: v must grow positive (check the sign and scale of "
                "the torque inputs and of v)"
            )
        worst = 0.0
        for a, b in zip(rows, rows[1:], strict=False):
            dx, dy = b["x"] - a["x"], b["y"] - a["y"]
            if math.hypot(dx, dy) > 1e-3:
                moved = math.atan2(dy, dx)
                worst = max(worst, abs(_wrap(moved - 0.5 * (a["course"] + b["course"]))))
        facts["course_mismatch_deg"] = math.degrees(worst)
        if worst > COURSE_TOLERANCE:
            raise _ProbeFailed(
                f"x, y moved {math.degrees(worst):.1f} deg away from the reported course: course "
                "must be the direction of motion (check the scale/offset of x, y and course)"
            )
        stage("step with a turn")
        before = end["course"]
        turn = dict(inputs, delta_cmd=straight + PROBE_TURN)
        for _ in range(max(frames // 2, 1)):
            end = plant.step(h, turn)
        change = _wrap(end["course"] - before)
        facts["course_change_deg"] = math.degrees(change)
        if not change > 0.05:
            raise _ProbeFailed(
                f"raising delta_cmd by {PROBE_TURN} rad changed the course by {change:.3g} rad; "
                "it must turn counter-clockwise (check the signs of delta_cmd, delta and course)"
            )
        if abs(_wrap(end["delta"] - turn["delta_cmd"])) > 0.05:
            warnings.append(
                f"delta = {end['delta']:.3g} rad did not reach delta_cmd = "
                f"{turn['delta_cmd']:.3g} rad within {max(frames // 2, 1) * h:.2g} s "
                "(a steering limit or lag, or a wrong delta mapping)"
            )
        stage("close")
    except (PlantError, _ProbeFailed) as exc:
        problems.append(str(exc))
    except Exception as exc:  # a foreign FMU may raise anything; report it, do not crash
        problems.append(f"{path}: unexpected {type(exc).__name__} during the probe: {exc}")
    finally:
        if plant is not None:
            plant.close()
    return {"problems": problems, "warnings": warnings, "facts": facts}


def _probe_isolated(
    path: Path, mapping: str | Path | None, kind: str, frames: int, timeout: float
) -> dict[str, Any]:
    """Run :func:`probe_plant` in a child process; a crash or hang becomes a problem."""
    job = {
        "path": str(path),
        "map": None if mapping is None else str(mapping),
        "kind": kind,
        "frames": frames,
    }
    cmd = [sys.executable, "-m", "gaavoid_cosim.fmi.check", json.dumps(job)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        last = _last_stage(out)
        return {
            "problems": [
                f"{path}: the FMU did not finish the probe within {timeout:g} s "
                f"(stage: {last}); it hangs"
            ],
            "warnings": [],
            "facts": {},
        }
    for line in proc.stdout.splitlines():
        if line.startswith(_RESULT_TAG):
            return json.loads(line[len(_RESULT_TAG) :])
    last = _last_stage(proc.stdout)
    if proc.returncode < 0:
        try:
            name = signal.Signals(-proc.returncode).name
        except ValueError:
            name = f"signal {-proc.returncode}"
        what = f"crashed the process ({name})"
    else:
        what = f"ended the process with exit code {proc.returncode}"
    tail = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()][-1:]
    detail = f"; last message: {tail[0].strip()}" if tail else ""
    return {
        "problems": [f"{path}: the FMU {what} during the probe (stage: {last}){detail}"],
        "warnings": [],
        "facts": {},
    }


def _last_stage(stdout: str) -> str:
    stages = [ln[len(_STAGE_TAG) :] for ln in stdout.splitlines() if ln.startswith(_STAGE_TAG)]
    return stages[-1] if stages else "start"


def check_fmu(
    path: str | Path,
    mapping: str | Path | None = None,
    *,
    kind: str = "auto",
    frames: int = PROBE_FRAMES,
    isolate: bool = True,
    timeout: float = PROBE_TIMEOUT,
) -> CheckReport:
    """Check an FMU against the plant contract: read it, then probe it.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    mapping : str or pathlib.Path, optional
        Mapping file; default the sidecar ``<stem>.map.toml`` if present.
    kind : {"auto", "ME", "CS"}
        Interface to check.
    frames : int
        Frames of the straight-ahead probe (>= 1).
    isolate : bool
        Probe in a child process (a crash or hang of the FMU becomes a problem).
    timeout : float
        Seconds the child process may take, s.

    Returns
    -------
    CheckReport
    """
    if kind not in ("auto", "ME", "CS"):
        raise ValueError(f"check_fmu: kind must be 'auto', 'ME' or 'CS', got {kind!r}")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ValueError(f"check_fmu: frames must be an integer >= 1, got {frames!r}")
    if not timeout > 0:
        raise ValueError(f"check_fmu: timeout must be > 0 s, got {timeout!r}")
    path = Path(path)
    report = _read(path, mapping, kind)
    if report.problems:
        return report
    if isolate:
        result = _probe_isolated(path, mapping, kind, frames, timeout)
    else:
        result = probe_plant(path, mapping, kind=kind, frames=frames)
    return CheckReport(
        path,
        report.header,
        report.rows,
        tuple(result["problems"]),
        (*report.warnings, *result["warnings"]),
        dict(result["facts"]),
    )


# ------------------------------------------------------------------- printing


def _table(rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]


def format_report(report: CheckReport) -> str:
    """The report as text: header, contract table, probe numbers, problems."""
    lines = []
    width = max((len(k) for k in report.header), default=0)
    lines += [f"{k.ljust(width)}  {v}" for k, v in report.header.items()]
    if report.rows:
        lines.append("")
        table = [("role", "contract", "unit", "FMU variable", "FMU unit", "conversion", "status")]
        for r in report.rows:
            table.append(
                (
                    r.role,
                    r.name,
                    r.unit,
                    r.variable or "-",
                    r.fmu_unit or "-",
                    r.conversion or "-",
                    r.status,
                )
            )
        lines += _table(table)
    if report.probe:
        p = report.probe
        lines.append("")
        lines.append("probe (paper scenario start, 1 s straight ahead, then a 0.3 rad turn):")
        sens = p.get("sensitivity")
        facts = [
            ("reset", f"{p.get('reset_ms', math.nan):.1f} ms"),
            ("step", f"{p.get('step_us', math.nan):.0f} us per frame"),
            ("v after straight part", f"{p.get('v_after_straight', math.nan):.4g} m/s"),
            ("course mismatch", f"{p.get('course_mismatch_deg', math.nan):.2f} deg"),
            ("course change in turn", f"{p.get('course_change_deg', math.nan):.1f} deg"),
            (
                "speed sensitivity",
                (f"{sens:.4g} (m/s)/(N.m)" if isinstance(sens, float) else "none (nominal)")
                + f", {p.get('sensitivity_source', '?')}",
            ),
        ]
        lines += [f"  {k}: {v}" for k, v in facts if "nan" not in v]
    if report.warnings:
        lines.append("")
        lines += [f"warning: {w}" for w in report.warnings]
    lines.append("")
    if report.problems:
        lines += [f"problem: {p}" for p in report.problems]
        n = len(report.problems)
        lines.append(f"FAIL: {n} problem{'s' if n != 1 else ''}")
    else:
        lines.append("OK: the FMU satisfies plant contract v1")
    return "\n".join(lines)


# ------------------------------------------------------------------- child process


def _probe_main(argv: Sequence[str]) -> int:
    """Child-process entry: run the probe, print stages and one JSON result line.

    ``argv`` is one JSON object: ``{"path", "map", "kind", "frames"}``.
    """
    job = json.loads(argv[0])

    def stage(name: str) -> None:
        print(_STAGE_TAG + name, flush=True)

    result = probe_plant(
        job["path"], job["map"], kind=job["kind"], frames=int(job["frames"]), stage=stage
    )
    print(_RESULT_TAG + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_probe_main(sys.argv[1:]))
