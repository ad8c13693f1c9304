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

The probe also compares the speed with the motion (a ``v`` in km/h mapped as
m/s moves 3.6 times less than it says), brings ``delta_cmd`` back to straight
(a steering-*rate* input mapped as an angle keeps its angle: detected), and
measures how the plant turns, from which it guesses the kinematic class and
compares it with the one the mapping declares.  On a car-like plant it also
measures where the reported point ``x, y`` lies along the body and the
wheelbase, from the motion of ``x, y`` against the heading alone
(:func:`_reference_point`), and checks that ``x, y`` move along ``course`` in
the turn within :data:`TURN_COURSE_TOLERANCE` and lie where the declared
``rear_axle`` puts the body centre (a rear axle mapped as the centre fails both).

Every ``problem:`` line says what to change.  ``draft_map=FILE``
(``gaavoid check-fmu FMU --draft-map FILE``) first writes a commented draft
mapping from the FMU's names, units and descriptions
(:mod:`gaavoid_cosim.fmi.draft`), checks the FMU with it, and rewrites the
draft with what the probe measured.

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
import threading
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
    "write_draft",
]

#: Frames of the straight-ahead part of the probe (1 s at 30 Hz).
PROBE_FRAMES = 30

#: Seconds the child process may take for the probe, counted from its first stage (the
#: FMU's loading): the interpreter's start and imports are not the FMU's time.
PROBE_TIMEOUT = 60.0

#: Seconds the child process may take to reach its first stage (start and imports; a
#: fault guard only, never the FMU's limit).
PROBE_START_GUARD = 300.0

#: Drive torque per wheel during the probe at first, N.m; doubled while the robot
#: ends the straight part slower than :data:`PROBE_SPEED` (a heavy plant), up to
#: the mapping's ``[plant] torque_max`` or :data:`PROBE_TORQUE_MAX`.
PROBE_TORQUE = 0.5

#: Speed the straight part must reach for the probe to judge the plant, m/s.
PROBE_SPEED = 0.2

#: Largest probe torque per wheel without a declared ``[plant] torque_max``, N.m.
PROBE_TORQUE_MAX = 16.0

#: Steering command step of the second part of the probe, rad.
PROBE_TURN = 0.3

#: Largest angle between the direction moved and the reported course on the straight
#: part, rad.
COURSE_TOLERANCE = math.radians(10.0)

#: Largest angle between the direction moved and the reported course during the turn,
#: rad.  A kinematic plant moves exactly along its course; a reported point 0.25 m
#: behind the body centre of a 0.5 m wheelbase misses it by 8.8 deg at the probe's
#: 0.3 rad of steering, a point 0.05 m off by 1.8 deg.
TURN_COURSE_TOLERANCE = math.radians(1.5)

#: Longest wheelbase the probe takes for a car-like plant, m (a body that yaws slower
#: than this wheelbase implies, and mostly turns its motion without yawing, is
#: all-wheel steering).
LONGEST_WHEELBASE = 3.0

#: Largest distance between the measured and the declared position of the reported
#: point along the body, as a share of the wheelbase (a front_steer plant).
REFERENCE_TOLERANCE = 0.05

#: Accepted range of (distance moved) / (integral of v) over the straight part.
SPEED_RATIO = (0.8, 1.25)

#: A steering angle that comes back less than this share of the way when ``delta_cmd``
#: returns to straight does not follow an angle command.
RETURN_SHARE = 0.2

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
    from gaavoid_cosim.fmi.adapters import MappingAdapter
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
            f"{path}: has no {chosen} interface (offers: {', '.join(offers) or 'none'}); "
            f"check it with --interface {offers[0].lower() if offers else 'auto'}"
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
            problems.append(f"{exc}; rebuild or export the FMU for this platform")
            header["binary"] = f"{binary_path(md, chosen)} (MISSING)"
    header["variables"] = str(len(md.modelVariables))
    try:
        if mapping is not None:
            plan = load_mapping(mapping)
        elif sidecar_path(path).is_file():
            plan = load_mapping(sidecar_path(path))
        else:
            plan = PlantMapping()
        header["mapping"] = (
            f"{plan.source} (version {plan.version})" if plan.source else "none (contract names)"
        )
    except MappingError as exc:
        header["mapping"] = f"{mapping or sidecar_path(path)} (INVALID)"
        return CheckReport(path, header, (), (*problems, str(exc)))
    kin = plan.kinematics
    header["kinematics"] = (
        kin.describe() if kin is not None else "not declared (the controllers identify it)"
    )
    binding = bind_contract(md.modelVariables, plan, md.unitDefinitions)
    if plan.needs_adapter and not binding.problems:
        plain = [c.contract for c in binding.outputs]
        lines = MappingAdapter(plan, plain, [n for n, _ in binding.reads]).describe()
        for i, line in enumerate(lines):
            header["adapter" if i == 0 else f"adapter ({i + 1})"] = line
    advice = {r.problem: _advice(r, md.modelVariables, plan) for r in binding.rows if r.problem}
    bound = [f"{p}; {advice[p]}" if advice.get(p) else p for p in binding.problems]
    return CheckReport(path, header, binding.rows, (*problems, *bound), binding.warnings)


_SECTION = {"input": "inputs", "output": "outputs", "start": "start", "parameter": "parameters"}


def _advice(row: Any, variables: Sequence[Any], plan: Any) -> str:
    """What to change for one failing row of the contract table (appended to its problem)."""
    from gaavoid_cosim.fmi.mapping import UNIT_CONVERSIONS

    section = _SECTION.get(row.role, row.role)
    name = row.name
    causality: tuple[str, ...]
    if row.role == "input":
        causality = ("input",)
    elif row.role == "output":
        causality = ("output", "local")
    else:
        causality = ("parameter", "input", "local", "output")
    reals = [v for v in variables if v.type in ("Real", "Float64") and v.causality in causality]
    names = ", ".join(v.name for v in reals[:12]) + (", ..." if len(reals) > 12 else "")
    listing = f" (the FMU's candidates: {names})" if names else ""
    key = f"[{section}.{name}]" if "+" not in name else "the [[fan_in]] block"
    if row.status == "derived" or (row.status == "missing" and row.conversion.startswith("= ")):
        return f"write the expression with the FMU's variable names{listing}"
    if row.role == "parameter":
        if row.status == "missing":
            return f"remove it from [parameters] or correct the name{listing}"
        return "remove it from [parameters]: only parameters and start values can be set"
    if row.status == "missing":
        mapped = name in getattr(plan, section, {}) or "+" in name
        if mapped:
            return f"correct the variable name in {key}{listing}"
        where = f"[{section}]" if row.role != "start" else "[start]"
        return (
            f'map it in a mapping file: {name} = "<FMU variable>" under {where}{listing}; '
            "gaavoid check-fmu FMU --draft-map FILE writes a draft"
        )
    if row.status == "wrong causality":
        if row.role == "start":
            return (
                f"route {name} to a parameter the FMU lets you set{listing}, or write "
                'strategy = "transform" in [start] (mapping version 2)'
            )
        return f"map it to one of the FMU's {causality[0]} variables{listing}"
    if row.status == "wrong type":
        drop = f"; or drop it with {name} = {{ ignore = true }} in [inputs]"
        return "the FMU must declare it as a real (Float64) variable: a mapping cannot convert " + (
            "integers" + (drop if row.role == "input" else "")
        )
    if row.status == "wrong unit":
        if row.problem and ("is in" in row.problem and "):" in row.problem):
            return ""  # a dimension problem: its message says what to change
        contract_unit = row.unit
        table = UNIT_CONVERSIONS.get((row.fmu_unit, contract_unit))
        scale = "" if table is not None else f", scale = <{contract_unit} per {row.fmu_unit}>"
        if name in getattr(plan, section, {}):
            return f'write unit = "{row.fmu_unit}"{scale} in {key}'
        variable = row.variable or name
        return (
            f'convert it in a mapping file: {name} = {{ variable = "{variable}", '
            f'unit = "{row.fmu_unit}"{scale} }} under [{section}]'
        )
    return ""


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
    return (flag or "").strip().lower() == "true"


# ------------------------------------------------------------------- probing


def _ratio_hint(ratio: float) -> str:
    """A likely unit mix-up behind a (distance moved) / (integral of v) ratio."""
    causes = {
        1 / 3.6: "v in km/h?",
        3.6: "v divided by 3.6 once too often?",
        1e-3: "v in mm/s, or x, y in km?",
        1e-2: "v in cm/s?",
        1e2: "x, y in cm?",
        1e3: "x, y in mm, or v in km/s?",
    }
    for r, what in causes.items():
        if abs(math.log(ratio / r)) < 0.1:
            return f", close to {r:.3g}: {what}"
    return ""


def _reference_point(rows: Sequence[dict[str, float]], h: float) -> dict[str, float]:
    """Where the reported point ``x, y`` lies along the body of a car-like plant.

    For a rigid body yawing at ``w``, every point on its long axis has the same
    longitudinal velocity ``u`` and a lateral velocity that grows by ``w`` per metre
    ahead.  On a plant whose rear axle does not slip sideways (a kinematic bicycle or
    Ackermann car), a point ``s`` ahead of the rear axle therefore moves sideways at
    ``u_lat = s w``, and the front axle, ``L`` ahead, along its wheels:
    ``w L = u tan(delta)``.  A point ``d`` behind a body centre that lies ``l_r`` ahead
    of the rear axle has ``s = l_r - d``; its velocity points at
    ``atan((l_r - d) tan(delta) / L)`` from the heading (0 at the rear axle).

    Each frame's chord gives the velocity of the reported point (its direction against
    the mean heading gives ``u`` and ``u_lat``); least squares over the frames give
    ``s = sum(u_lat w) / sum(w**2)`` and ``1 / L = sum(w u tan(delta)) / sum((u
    tan(delta))**2)``.  Only ``x, y, psi, delta`` enter: not the course or ``v``
    outputs, so a wrong course expression cannot confirm itself.

    Returns
    -------
    dict
        ``ahead_of_rear_axle`` (s, m) and ``wheelbase`` (L, m); empty when the turn
        was too slight to measure.
    """
    sw = ww = gw = gg = 0.0
    for p, q in zip(rows, rows[1:], strict=False):
        dx, dy = q["x"] - p["x"], q["y"] - p["y"]
        chord = math.hypot(dx, dy)
        if chord < 1e-7:
            continue
        turn = _wrap(q["psi"] - p["psi"])
        heading = p["psi"] + 0.5 * turn
        slip = _wrap(math.atan2(dy, dx) - heading)
        speed = chord / h
        u, u_lat, w = speed * math.cos(slip), speed * math.sin(slip), turn / h
        g = u * math.tan(0.5 * (p["delta"] + q["delta"]))
        sw, ww, gw, gg = sw + u_lat * w, ww + w * w, gw + g * w, gg + g * g
    if ww < 1e-12 or gw <= 0.0 or gg < 1e-12:
        return {}
    return {"ahead_of_rear_axle": sw / ww, "wheelbase": gg / gw}


def _heading_of_motion(rows: Sequence[dict[str, float]]) -> float | None:
    """Direction of the chord from the first to the last row, rad (None: no motion)."""
    dx, dy = rows[-1]["x"] - rows[0]["x"], rows[-1]["y"] - rows[0]["y"]
    return math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-7 else None


def _turn_facts(rows: list[dict[str, float]], h: float) -> dict[str, Any]:
    """How the plant turned: yaw rate, side slip, and the kinematic class they suggest."""
    last = rows[-6:]
    a, b = last[0], last[-1]
    span = h * (len(last) - 1)
    yaw_rate = _wrap(b["psi"] - a["psi"]) / span
    delta = b["delta"]
    beta = _wrap(b["course"] - b["psi"])
    facts: dict[str, Any] = {
        "yaw_rate": yaw_rate,
        "side_slip": beta,
        "turn_delta": delta,
        "turn_speed": b["v"],
    }
    yaw_total = abs(_wrap(rows[-1]["psi"] - rows[1]["psi"]))
    # the class from how x, y turned (not from the course output: it may be a guess)
    first, final = _heading_of_motion(rows[:2]), _heading_of_motion(rows[-2:])
    if first is None or final is None:
        return facts
    course_total = abs(_wrap(final - first))
    if abs(delta) < 0.02 or course_total < 1e-3:
        return facts
    # a car yaws at u tan(delta) / L: a slow one turns its motion mostly by side slip
    # at first, so a yaw rate that fits a wheelbase a robot can have also counts
    point = _reference_point(rows, h)
    car = 0.0 < point.get("wheelbase", math.inf) <= LONGEST_WHEELBASE
    if yaw_total < 0.2 * course_total and not car:
        facts["kinematics_guess"] = "all_wheel_steer"
    else:
        facts["kinematics_guess"] = "front_steer"
        if point:
            facts.update(point)
            facts["lever"] = point["ahead_of_rear_axle"] / point["wheelbase"]
    return facts


def _course_mismatch(rows: Sequence[dict[str, float]]) -> float:
    """Largest angle between a frame's chord and the mean course at its ends, rad."""
    worst = 0.0
    for a, b in zip(rows, rows[1:], strict=False):
        dx, dy = b["x"] - a["x"], b["y"] - a["y"]
        if math.hypot(dx, dy) > 1e-6:
            mean = a["course"] + 0.5 * _wrap(b["course"] - a["course"])
            worst = max(worst, abs(_wrap(math.atan2(dy, dx) - mean)))
    return worst


def _mm(length: float) -> str:
    """A length in m to the millimetre, without a negative zero."""
    return f"{round(length, 3) + 0.0:g}"


def _consistency(facts: dict[str, Any], declared: Any) -> list[str]:
    """Problems of a turn whose motion, course and declared layout disagree.

    Two checks: ``x, y`` move along ``course`` during the turn (within
    :data:`TURN_COURSE_TOLERANCE`), and on a declared ``front_steer`` plant the
    reported point lies where ``[plant] rear_axle`` puts the body centre, on the
    declared wheelbase (within :data:`REFERENCE_TOLERANCE` of it).  The position along
    the body and the wheelbase are measured from ``x, y, psi, delta`` alone
    (:func:`_reference_point`), never from the mapping's course.
    """
    problems = []
    mismatch = facts.get("turn_course_mismatch_deg", 0.0)
    where = ""
    if "ahead_of_rear_axle" in facts:
        where = (
            f"; the probe finds x, y {_mm(facts['ahead_of_rear_axle'])} m ahead of the rear axle "
            f"on a {facts['wheelbase']:.3g} m wheelbase"
        )
    if math.radians(mismatch) > TURN_COURSE_TOLERANCE:
        problems.append(
            f"in the turn x, y moved up to {mismatch:.2f} deg away from the reported course "
            f"(at most {math.degrees(TURN_COURSE_TOLERANCE):.1f} deg){where}: x, y and course "
            "must describe the body centre's motion -- a plant that reports another point "
            '(its rear axle) needs x, y and v moved to the centre, e.g. x = { expr = "X + '
            'd*cos(psi)" } (gaavoid check-fmu FMU --draft-map FILE writes them), or course '
            "computed for the point it reports"
        )
    if declared is None or declared.kind != "front_steer" or "wheelbase" not in facts:
        return problems
    s, length = facts["ahead_of_rear_axle"], facts["wheelbase"]
    tol = REFERENCE_TOLERANCE * declared.wheelbase
    if abs(length - declared.wheelbase) > tol:
        problems.append(
            f"the mapping declares wheelbase = {declared.wheelbase:.4g} m, the probe measured "
            f"{length:.4g} m (yaw rate against speed and steering): check [plant] wheelbase "
            "and the mapping of delta (its unit and scale)"
        )
    elif abs(s - declared.rear_axle) > tol:
        problems.append(
            f"the mapping puts the body centre rear_axle = {declared.rear_axle:.4g} m ahead of "
            f"the rear axle, but x, y lie {_mm(s)} m ahead of it (rear_axle / wheelbase "
            f"{declared.lever:.3g} declared, {s / length:.3g} measured): if x, y are the "
            f"body centre, write rear_axle = {_mm(s)} in [plant]; if they are another point, "
            "move x, y and v to the centre with expressions (fmu/README.md, section 3)"
        )
    return problems


def _describe_turn(facts: dict[str, Any]) -> str:
    parts = [
        f"yaw rate {facts.get('yaw_rate', math.nan):.3g} rad/s",
        f"side slip {facts.get('side_slip', math.nan):.3g} rad at steering "
        f"{facts.get('turn_delta', math.nan):.3g} rad",
    ]
    if "wheelbase" in facts:
        parts.append(
            f"wheelbase ~ {facts['wheelbase']:.3g} m, x, y ~ "
            f"{facts.get('ahead_of_rear_axle', math.nan):.3g} m ahead of the rear axle "
            f"(rear_axle / wheelbase ~ {facts.get('lever', math.nan):.3g})"
        )
    return ", ".join(parts)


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
        torque = PROBE_TORQUE
        ceiling = plant.mapping.torque_max or PROBE_TORQUE_MAX
        while True:
            inputs = {n: torque for n in contract.WHEEL_TORQUES}
            inputs |= {"tau_brake": 0.0, "delta_cmd": straight}
            rows = [out]
            t0 = time.perf_counter()
            for _ in range(frames):
                rows.append(plant.step(h, inputs))
            facts["step_us"] = 1e6 * (time.perf_counter() - t0) / max(frames, 1)
            end = rows[-1]
            slow = 0.0 <= end["v"] < PROBE_SPEED  # a sign error (v < 0) is judged below
            if not (slow and torque < ceiling):
                break
            torque = min(2.0 * torque, ceiling)  # a heavy plant: more torque, from rest
            out = plant.reset_pose(x0, y0, c0)
        facts["probe_torque"] = torque
        facts["v_after_straight"] = end["v"]
        facts["distance"] = math.hypot(end["x"] - x0, end["y"] - y0)
        # The semantic checks stop at the first failure: the later ones assume it.
        if not end["v"] > 1e-3:
            raise _ProbeFailed(
                f"a drive torque of {torque:g} N.m per wheel for {frames * h:.2g} s left "
                f"v = {end['v']:.4g} m/s: v must grow positive (if x, y moved backwards, negate "
                "the weights of the torque fan-in or the scales of the wheel torques; if they "
                "moved forwards, negate the scale of v)"
            )
        path_length = sum(
            math.hypot(b["x"] - a["x"], b["y"] - a["y"])
            for a, b in zip(rows, rows[1:], strict=False)
        )
        integral = sum(0.5 * h * (a["v"] + b["v"]) for a, b in zip(rows, rows[1:], strict=False))
        if path_length > 0.02 and integral > 0:
            ratio = path_length / integral
            facts["speed_ratio"] = ratio
            if not SPEED_RATIO[0] <= ratio <= SPEED_RATIO[1]:
                raise _ProbeFailed(
                    f"x, y moved {path_length:.4g} m while v integrates to {integral:.4g} m "
                    f"(ratio {ratio:.3g}{_ratio_hint(ratio)}): v or x, y is in the wrong unit; "
                    "give the right unit / scale in the mapping"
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
                "must be the direction of motion (fix the scale/offset of course -- compass "
                "angles take scale = -pi/180, offset = pi/2 -- or of x, y; a plant without a "
                'course output takes an expression, e.g. course = { expr = "yaw + slip" })'
            )
        stage("step with a turn")
        before = end
        declared = plant.mapping.kinematics
        if declared is not None and declared.kind == "differential":
            # no steering: the right side drives, the left does not (a left turn)
            turning = [end]
            turn = dict(inputs, tau_fl=0.0, tau_rl=0.0, tau_fr=2 * torque, tau_rr=2 * torque)
            for _ in range(max(frames // 2, 1)):
                turning.append(plant.step(h, turn))
            change = _wrap(turning[-1]["course"] - before["course"])
            facts["course_change_deg"] = math.degrees(change)
            if not change > 0.05:
                raise _ProbeFailed(
                    f"{2 * torque:g} N.m per wheel on the right side and none on the left "
                    f"changed the course by {change:.3g} rad; it must turn counter-clockwise "
                    "(swap the variables of the left and right [[fan_in]] blocks, or negate "
                    "the scales of psi and course)"
                )
            facts["turn_course_mismatch_deg"] = math.degrees(_course_mismatch(turning))
            problems += _consistency(facts, declared)
            stage("close")
            return {"problems": problems, "warnings": warnings, "facts": facts}
        turn = dict(inputs, delta_cmd=straight + PROBE_TURN)
        turning = [end]
        for _ in range(max(frames // 2, 1)):
            turning.append(plant.step(h, turn))
        end = turning[-1]
        change = _wrap(end["course"] - before["course"])
        facts["course_change_deg"] = math.degrees(change)
        if not change > 0.05:
            raise _ProbeFailed(
                f"raising delta_cmd by {PROBE_TURN} rad changed the course by {change:.3g} rad; "
                "it must turn counter-clockwise (steering positive to the right: negate the "
                "scales of delta_cmd and delta; else negate the scale of course)"
            )
        facts.update(_turn_facts(turning, h))
        facts["turn_course_mismatch_deg"] = math.degrees(_course_mismatch(turning))
        stage("step back to straight")
        turned = max(frames // 2, 1) * h
        held = end["delta"]
        back = dict(inputs, delta_cmd=straight)
        for _ in range(max(frames // 2, 1)):
            end = plant.step(h, back)
        swing = _wrap(held - straight)
        if abs(swing) > 0.02:
            share = 1.0 - _wrap(end["delta"] - straight) / swing
            facts["steering_return"] = share
            if share < RETURN_SHARE:
                rate = plant.adapter is not None and plant.adapter.rate
                raise _ProbeFailed(
                    f"with delta_cmd back at {straight:.3g} rad for {turned:.2g} s "
                    f"the steering angle stayed at {end['delta']:.3g} rad (it came back "
                    f"{100 * share:.0f} % of the way): "
                    + (
                        "the FMU's steering input does not take the servo's rate; it seems to "
                        'take an angle: remove command = "rate" from [inputs.delta_cmd]'
                        if rate
                        else "delta_cmd seems to drive a steering rate, not an angle: write "
                        'command = "rate" in [inputs.delta_cmd] and give [plant] '
                        "steer_rate_max (mapping version 2)"
                    )
                )
        if abs(_wrap(turning[-1]["delta"] - turn["delta_cmd"])) > 0.05:
            warnings.append(
                f"delta = {turning[-1]['delta']:.3g} rad did not reach delta_cmd = "
                f"{turn['delta_cmd']:.3g} rad within {turned:.2g} s "
                "(a steering limit or lag, or a wrong delta mapping)"
            )
        declared = plant.mapping.kinematics
        guess = facts.get("kinematics_guess")
        if declared is not None and guess and guess != declared.kind:
            warnings.append(
                f"the mapping declares kinematics = {declared.kind!r}, the probe measured "
                f"{guess!r} ({_describe_turn(facts)}); check [plant] kinematics"
            )
        problems += _consistency(facts, declared)
        stage("close")
    except (PlantError, _ProbeFailed) as exc:
        text = str(exc)
        if "does not start at the scenario's start pose" in text:
            text += (
                '; a plant that cannot be told where to start takes strategy = "transform" '
                "in [start] (mapping version 2)"
            )
        problems.append(text)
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
    child = _ProbeChild(cmd)
    hung = child.wait(timeout)
    stdout, stderr = child.output()
    if hung is not None:
        last = _last_stage(stdout)
        if hung == "start":
            problem = (
                f"{path}: the probe's process did not reach the FMU within "
                f"{PROBE_START_GUARD:g} s of starting (a fault guard: the machine or the "
                "Python installation, not the FMU); run check-fmu again"
            )
        else:
            problem = (
                f"{path}: the FMU did not finish the probe within {timeout:g} s "
                f"(stage: {last}); it hangs: the FMU needs fixing, or raise --timeout if it is "
                "only slow"
            )
        return {"problems": [problem], "warnings": [], "facts": {}}
    for line in stdout.splitlines():
        if line.startswith(_RESULT_TAG):
            return json.loads(line[len(_RESULT_TAG) :])
    last = _last_stage(stdout)
    returncode = child.returncode
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        what = f"crashed the process ({name})"
    else:
        what = f"ended the process with exit code {returncode}"
    tail = [ln for ln in stderr.strip().splitlines() if ln.strip()][-1:]
    detail = f"; last message: {tail[0].strip()}" if tail else ""
    return {
        "problems": [
            f"{path}: the FMU {what} during the probe (stage: {last}){detail}; the FMU itself "
            "needs fixing (no mapping can help; --in-process shows its own output)"
        ],
        "warnings": [],
        "facts": {},
    }


class _ProbeChild:
    """The probe's child process, its output read as it comes.

    The probe's time limit starts at the child's first stage line (the FMU's loading),
    so a slow interpreter start on a busy machine is not counted as the FMU's hang.
    """

    def __init__(self, cmd: Sequence[str]) -> None:
        self._proc = subprocess.Popen(
            list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self._out: list[str] = []
        self._err: list[str] = []
        self._first_stage = threading.Event()
        self._readers = [
            threading.Thread(target=self._read_out, daemon=True),
            threading.Thread(target=self._read_err, daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read_out(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            self._out.append(line)
            if line.startswith(_STAGE_TAG):
                self._first_stage.set()
        self._first_stage.set()  # the child ended before any stage: nothing more to wait for

    def _read_err(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            self._err.append(line)

    def wait(self, timeout: float) -> str | None:
        """Wait for the child; ``"start"`` or ``"probe"`` when it was killed for hanging."""
        if not self._first_stage.wait(PROBE_START_GUARD):
            self._kill()
            return "start"
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._kill()
            return "probe"
        return None

    def _kill(self) -> None:
        self._proc.kill()
        self._proc.wait()

    def output(self) -> tuple[str, str]:
        """The child's whole stdout and stderr (after :meth:`wait`)."""
        for reader in self._readers:
            reader.join(timeout=5.0)
        return "".join(self._out), "".join(self._err)

    @property
    def returncode(self) -> int:
        code = self._proc.returncode
        return 0 if code is None else code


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
    draft_map: str | Path | None = None,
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
    draft_map : str or pathlib.Path, optional
        Write a draft mapping to this file first and check the FMU with it
        (:func:`write_draft`); ``mapping`` must then be None.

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
    if draft_map is not None:
        if mapping is not None:
            raise ValueError("check_fmu: give a mapping or draft_map, not both")
        return write_draft(
            path, draft_map, kind=kind, frames=frames, isolate=isolate, timeout=timeout
        )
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


def write_draft(
    path: str | Path,
    draft_map: str | Path,
    *,
    kind: str = "auto",
    frames: int = PROBE_FRAMES,
    isolate: bool = True,
    timeout: float = PROBE_TIMEOUT,
) -> CheckReport:
    """Write a commented draft mapping for an FMU, check the FMU with it, refine it.

    1. The draft is guessed from the model description
       (:func:`gaavoid_cosim.fmi.draft.draft_from_description`) and written.
    2. The FMU is checked with it (read, then probed).
    3. What the probe measured -- the kinematic class, the wheelbase of a
       car-like plant and where its ``x, y`` lie along the body (moved to the
       body centre with expressions when they are another point), a steering
       input that behaves like a rate -- is written into the draft, and the FMU
       is checked once more.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU.
    draft_map : str or pathlib.Path
        The TOML file to write (overwritten).
    kind, frames, isolate, timeout
        As for :func:`check_fmu`.

    Returns
    -------
    CheckReport
        The check with the final draft; its header names the draft, and every
        guess the draft could not make or the probe could not confirm is a
        problem (``draft: ...``) saying what to write or check.
    """
    from gaavoid_cosim.fmi.draft import draft_from_description, refine_draft, render_draft
    from gaavoid_cosim.fmi.plant import PlantError, read_model_description

    path, target = Path(path), Path(draft_map)
    try:
        md = read_model_description(path)
    except PlantError as exc:
        return CheckReport(path, {"file": str(path)}, (), (str(exc),))
    draft = draft_from_description(path, md)

    def save(measured: str | None = None) -> str | None:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(render_draft(draft, measured), encoding="utf-8")
        except OSError as exc:
            return f"{target}: cannot write the draft mapping: {exc.strerror or exc}"
        return None

    failed = save()
    if failed:
        return CheckReport(path, {"file": str(path)}, (), (failed,))

    def probe() -> CheckReport:
        return check_fmu(path, target, kind=kind, frames=frames, isolate=isolate, timeout=timeout)

    report = probe()
    measured = refine_draft(draft, report.probe, report.problems)
    if measured is not None:
        failed = save(measured)
        if failed:
            return CheckReport(path, report.header, report.rows, (*report.problems, failed))
        report = probe()
    header = {**report.header, "draft written": str(target)}
    problems = (*report.problems, *(f"draft: {p}" for p in draft.problems))
    return CheckReport(path, header, report.rows, problems, report.warnings, report.probe)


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
        lines.append(
            "probe (paper scenario start, 1 s straight ahead, a 0.3 rad turn, back to straight):"
        )
        sens = p.get("sensitivity")
        facts = [
            ("reset", f"{p.get('reset_ms', math.nan):.1f} ms"),
            ("step", f"{p.get('step_us', math.nan):.0f} us per frame"),
            ("drive torque", f"{p.get('probe_torque', math.nan):.4g} N.m per wheel"),
            ("v after straight part", f"{p.get('v_after_straight', math.nan):.4g} m/s"),
            ("course mismatch", f"{p.get('course_mismatch_deg', math.nan):.2f} deg"),
            ("course change in turn", f"{p.get('course_change_deg', math.nan):.1f} deg"),
            ("distance / integral of v", f"{p.get('speed_ratio', math.nan):.3f}"),
            ("steering back to straight", f"{100 * p.get('steering_return', math.nan):.0f} %"),
            (
                "turn",
                (_describe_turn(p) + f" -> {p['kinematics_guess']}")
                if "kinematics_guess" in p
                else "nan",
            ),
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
