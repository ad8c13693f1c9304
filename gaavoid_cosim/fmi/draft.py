"""A commented draft mapping file for an FMU, from what its model description says.

``gaavoid check-fmu FMU --draft-map FILE`` writes one.  The draft is a
version 2 mapping (``fmu/README.md``) guessed from the FMU's variables:

* **names**: each contract variable is matched against a table of aliases
  (``yaw``/``heading`` for ``psi``, ``speed``/``spd`` for ``v``,
  ``throttle``/``drive_torque`` for a total torque fed from the four wheels,
  ``steer_rate`` for a steering-rate input, ...), by the whole name and by its
  words;
* **units**: a declared unit other than the contract's goes into ``unit`` (the
  built-in table gives the scale); an undeclared one is guessed from the name
  or the description (``_kph``, ``km/h``, ``deg``) and marked as a guess;
  "clockwise" or "positive to the right" in a description flips the sign;
* **kinematic class**: from parameters such as ``wheelbase`` / ``lr`` (front
  steering), else all-wheel steering; the
  probe of ``check-fmu`` then measures it (how ``x, y`` turn against the yaw),
  and the draft is rewritten with what it measured;
* **the reference point** of a car-like plant: the probe measures where ``x, y``
  lie along the body; when they are not the body centre (a rear axle), ``x``,
  ``y`` and ``v`` become expressions that move them there
  (``x = X + d*cos(psi)``), and start parameters that place that point give way
  to ``[start] strategy = "transform"``;
* **what is missing** (no course output, no start parameters): ``course``
  as an expression of yaw and steering, ``[start] strategy = "transform"``;
* **rear- or front-wheel drive** (torque inputs for some wheels only): each is
  fed the contract torques of its side;
* **differential drive** (a skid steer): a left and a right torque input and
  no steering input make the class ``differential``; each side's input is
  fed the contract torques of its wheels, ``delta_cmd`` is ignored, the
  ``delta`` output is 0 and the course is the yaw; the ``track`` comes from
  a parameter such as ``track`` / ``wheel_separation``, else it is a guess
  written as a problem line.  The probe of ``check-fmu`` steers, so it
  cannot measure this class: the draft keeps it.

Every guess that could not be made, and every guess the probe cannot confirm
(a brake's scale, a missing or name-guessed steering limit, start parameters
of another point, torque names matched by a word, unmapped inputs, a body
centre taken at mid-wheelbase), is a commented ``# problem:`` line that says
what to write or check; :attr:`Draft.problems` lists them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gaavoid_cosim.core import contract
from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.fmi.mapping import RATE_UNIT, UNIT_CONVERSIONS

__all__ = ["Draft", "Entry", "draft_from_description", "render_draft"]

DEG = math.pi / 180.0

#: The steering limit the controllers assume for a ``front_steer`` plant that declares
#: none (``controllers.steering.FRONT_STEER_MAX``), deg; named in the draft's problem line.
FRONT_STEER_LIMIT_DEG = 35.0

#: Agreement of a measured and a declared or guessed length of the layout (wheelbase,
#: position of the reported point), as a share of the wheelbase.
LAYOUT_TOLERANCE = 0.05

#: Aliases of the contract outputs (normalised: lower case, no separators).
OUTPUT_ALIASES: dict[str, tuple[str, ...]] = {
    "x": ("x", "posx", "px", "xpos", "positionx", "east", "easting", "xw", "xworld"),
    "y": ("y", "posy", "py", "ypos", "positiony", "north", "northing", "yw", "yworld"),
    "psi": ("psi", "yaw", "heading", "theta", "hdg", "yawangle", "orientation", "bodyyaw"),
    "v": ("v", "speed", "spd", "vel", "velocity", "speedkph", "speedkmh", "speedms", "u"),
    "course": ("course", "track", "chi", "cog", "courseangle", "courseoverground"),
    "delta": ("delta", "steer", "steering", "steerangle", "steeringangle", "deltaf", "wheelangle"),
}
#: Aliases of the contract inputs.
INPUT_ALIASES: dict[str, tuple[str, ...]] = {
    "delta_cmd": (
        "deltacmd",
        "steercmd",
        "steeringcmd",
        "steercommand",
        "steeringcommand",
        "steer",
        "steering",
        "steerrate",
        "steeringrate",
        "deltadot",
        "steerratecmd",
        "delta",
    ),
    "tau_brake": ("taubrake", "brake", "braketorque", "brk", "brakecmd", "braking"),
}
#: Aliases of one total drive torque (fed from the four wheel torques).
TOTAL_TORQUE_ALIASES = (
    "throttle",
    "drive",
    "drivetorque",
    "torque",
    "motortorque",
    "tau",
    "taudrive",
    "totaltorque",
    "wheeltorque",
)
#: Aliases of the start values.
START_ALIASES: dict[str, tuple[str, ...]] = {
    "x0": ("x0", "xstart", "xinit", "posx0", "east0", "startx", "px0"),
    "y0": ("y0", "ystart", "yinit", "posy0", "north0", "starty", "py0"),
    "course0": ("course0", "psi0", "yaw0", "heading0", "theta0", "track0", "delta0", "steer0"),
}
_WHEELBASE = ("wheelbase", "l", "wheelbaselength", "lwb", "axledistance")
_REAR_AXLE = ("lr", "lrear", "b", "rearaxle", "cgtorear", "distrear")
_FRONT_AXLE = ("lf", "lfront", "a", "frontaxle", "cgtofront", "distfront")
_STEER_MAX = (
    "maxsteer",
    "steermax",
    "deltamax",
    "maxsteering",
    "steeringmax",
    "steeringlimit",
    "steerlimit",
    "maxsteerangle",
    "steeranglemax",
)
#: Unit words a parameter name may end with: ``SteerMax_deg``.
_NAME_UNITS = {"deg": "deg", "degs": "deg/s", "degps": "deg/s", "rad": "", "rads": "", "m": ""}
_TRACK = ("track", "trackwidth", "tread", "wheelseparation", "wheeltrack", "axlewidth")
#: The track a ``differential`` draft writes when no parameter names one, m (a guess).
TRACK_GUESS = 0.5
_RATE_MAX = ("maxsteerrate", "steerratemax", "wmax", "steeringratelimit", "maxsteeringrate")

_MEANING = {
    "x": "position of the body centre, world x, m",
    "y": "position of the body centre, world y, m",
    "psi": "body yaw, rad",
    "v": "speed, m/s",
    "course": "direction of travel, rad",
    "delta": "actual steering angle, rad",
    "delta_cmd": "steering command, rad (or a rate, rad/s, with command = 'rate')",
    "tau_brake": "brake torque per wheel, N.m",
}


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _words(name: str) -> set[str]:
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", name)
    return {w for w in re.split(r"[^A-Za-z0-9]+", spaced.lower()) if w}


@dataclass
class Entry:
    """One line of a draft table: a contract name and the TOML value written for it."""

    name: str
    value: str | None  # the TOML value; None: not found (written as a problem)
    comment: str = ""
    problem: str | None = None


@dataclass
class Draft:
    """A draft mapping, before rendering.

    Attributes
    ----------
    fmu : pathlib.Path
        The FMU it was made for.
    variables : list of tuple
        ``(name, causality, type, unit, description)`` of every FMU variable.
    kinematics : Kinematics
        The guessed (or, after the probe, measured) kinematic class.
    kinematics_note : str
        Where the guess came from.
    plant_extra : dict
        ``[plant]`` values other than the kinematics (``steer_max``, ...), as TOML text.
    sections : dict of str to list of Entry
        ``inputs``, ``outputs``, ``start``.
    fan_in : list of str
        ``[[fan_in]]`` blocks as TOML text.
    strategy : str
        ``[start] strategy``.
    rate_input : bool
        ``delta_cmd`` drives a steering rate.
    problems : list of str
        What the user must still decide or check, one line each, saying what to write.
    terms : dict of str to str
        Each output found, as an expression text in contract units (``x``, ``psi``,
        ``delta``, ...: ``0.017453292519943295 * Psi_deg`` for a heading in degrees).
    rear_axle_declared : float or None
        The FMU's own distance from the rear axle to the body centre, m, if a
        parameter declares it.
    lr_text : str or None
        ``rear_axle / wheelbase`` as expression text over those parameters.
    """

    fmu: Path
    variables: list[tuple[str, str, str, str, str]] = field(default_factory=list)
    kinematics: Kinematics = field(default_factory=Kinematics)
    kinematics_note: str = "no wheelbase parameter found: the paper's class"
    plant_extra: dict[str, str] = field(default_factory=dict)
    sections: dict[str, list[Entry]] = field(default_factory=dict)
    fan_in: list[str] = field(default_factory=list)
    strategy: str = "variables"
    rate_input: bool = False
    problems: list[str] = field(default_factory=list)
    terms: dict[str, str] = field(default_factory=dict)
    rear_axle_declared: float | None = None
    lr_text: str | None = None


# ------------------------------------------------------------------ matching


def _score(var: Any, aliases: Sequence[str]) -> float:
    """How well a variable's name matches: 3 whole name, 2 a word, 1 a prefix/suffix, 0 none.

    Earlier aliases win ties; outputs beat locals.
    """
    n = _norm(var.name)
    local = 0.5 if var.causality == "local" else 0.0
    if n in aliases:
        return 3 + (len(aliases) - list(aliases).index(n)) / 100 - local
    words = _words(var.name)
    if any(a in words for a in aliases if len(a) > 1):
        return 2 - local
    if any(n.startswith(a) or n.endswith(a) for a in aliases if len(a) > 3):
        return 1 - local
    return 0.0


def _best(candidates: Sequence[Any], aliases: Sequence[str], taken: set[str]) -> Any | None:
    scored = [(_score(v, aliases), v) for v in candidates if v.name not in taken]
    scored = [(s, v) for s, v in scored if s > 0]
    if not scored:
        return None
    scored.sort(key=lambda sv: -sv[0])
    return scored[0][1]


def _unit(var: Any) -> str:
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
    return (unit or "").strip()


def _text(var: Any) -> str:
    return f"{var.name} {var.description or ''}".lower()


def _guess_unit(var: Any, contract_unit: str) -> tuple[str | None, str]:
    """The unit to write (None: the contract's) and a note on where it came from."""
    declared = _unit(var)
    if declared:
        if contract.unit_matches(contract_unit, declared):
            return None, ""
        return declared, f"the FMU declares {declared!r}"
    text = _text(var)
    hints = {
        "km/h": ("kph", "kmh", "km/h", "km_h"),
        "deg": ("deg", "degree"),
        "deg/s": ("deg/s", "degps", "deg_s"),
        "mm": ("_mm", " mm"),
        "cm": ("_cm", " cm"),
    }
    for unit, words in hints.items():
        if (unit, contract_unit) in UNIT_CONVERSIONS and any(w in text for w in words):
            return unit, f"guessed from the name/description (the FMU declares no unit): {unit}"
    return None, ""


def _clockwise(var: Any) -> bool:
    text = _text(var)
    return any(
        w in text
        for w in ("clockwise", "positive to the right", "right positive", "positive right", "cw")
    ) and not any(w in text for w in ("counter-clockwise", "counterclockwise", "anticlockwise"))


def _compass(var: Any) -> bool:
    text = _text(var)
    return "compass" in text or "from north" in text


def _entry_for(
    name: str, var: Any, contract_unit: str, *, signed: bool = False
) -> tuple[str, str, float, float]:
    """TOML value, comment, scale and offset for one contract name bound to ``var``."""
    unit, note = _guess_unit(var, contract_unit)
    scale = UNIT_CONVERSIONS.get((unit, contract_unit), 1.0) if unit else 1.0
    offset = 0.0
    notes = [note] if note else []
    if signed and (_clockwise(var) or _compass(var)):
        scale = -scale
        notes.append("sign flipped: the description says clockwise / to the right")
        if _compass(var) and name in ("psi", "course", "course0"):
            offset = math.pi / 2
            notes.append("compass: clockwise from north, offset pi/2")
    parts = [f'variable = "{var.name}"']
    if unit:
        parts.append(f'unit = "{unit}"')
    if scale != (UNIT_CONVERSIONS.get((unit, contract_unit), 1.0) if unit else 1.0):
        parts.append(f"scale = {scale!r}")
    if offset:
        parts.append(f"offset = {offset!r}")
    value = f'"{var.name}"' if len(parts) == 1 else "{ " + ", ".join(parts) + " }"
    return value, "; ".join(notes), scale, offset


def _parameter(params: Sequence[Any], aliases: Sequence[str]) -> Any | None:
    for v in params:
        if _norm(v.name) in aliases:
            return v
    for v in params:  # a unit word at the end of the name: SteerMax_deg
        words = re.split(r"[^A-Za-z0-9]+", v.name)
        if len(words) > 1 and words[-1].lower() in _NAME_UNITS:
            if _norm("".join(words[:-1])) in aliases:
                return v
    return None


def _name_unit(var: Any) -> str:
    """The unit a parameter's name ends with (``SteerMax_deg``: ``deg``), or ``""``."""
    words = re.split(r"[^A-Za-z0-9]+", var.name)
    return _NAME_UNITS.get(words[-1].lower(), "") if len(words) > 1 else ""


def _number(var: Any) -> float | None:
    try:
        value = float(var.start)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def draft_from_description(path: str | Path, md: Any) -> Draft:
    """Guess a mapping from an FMU's model description.

    Parameters
    ----------
    path : str or pathlib.Path
        The FMU (named in the draft's header).
    md : fmpy ModelDescription
        Its model description.

    Returns
    -------
    Draft
    """
    draft = Draft(Path(path))
    variables = [v for v in md.modelVariables if v.causality != "independent"]
    draft.variables = [
        (v.name, v.causality, v.type, _unit(v), " ".join((v.description or "").split()))
        for v in variables
    ]
    real = [v for v in variables if v.type in ("Real", "Float64")]
    ins = [v for v in real if v.causality == "input"]
    outs = [v for v in real if v.causality in ("output", "local")]
    outs.sort(key=lambda v: v.causality != "output")  # outputs before locals
    params = [v for v in real if v.causality == "parameter"]
    settable = params + [v for v in real if v.initial in ("exact", "approx") and v in outs]
    taken: set[str] = set()

    # kinematic class from the parameters -------------------------------------------------
    wheelbase = _parameter(params, _WHEELBASE)
    rear = _parameter(params, _REAR_AXLE)
    front = _parameter(params, _FRONT_AXLE)
    steer_max = _parameter(params, _STEER_MAX)
    rate_max = _parameter(params, _RATE_MAX)
    lr_expr = None
    if wheelbase is not None and _number(wheelbase):
        L = _number(wheelbase)
        assert L is not None
        lr = _number(rear) if rear is not None else None
        if lr is None and front is not None and _number(front) is not None:
            lr = L - float(_number(front))  # type: ignore[arg-type]
        lr = 0.5 * L if lr is None or not 0 <= lr <= L else lr
        draft.kinematics = Kinematics("front_steer", wheelbase=L, rear_axle=lr, source="declared")
        draft.kinematics_note = f"parameter {wheelbase.name} = {L:g} m" + (
            f", {rear.name} = {lr:g} m" if rear is not None else ", rear axle guessed at L/2"
        )
        lr_expr = f"{rear.name} / {wheelbase.name}" if rear is not None else repr(lr / L)
        if rear is not None or front is not None:
            draft.rear_axle_declared = lr
            draft.lr_text = lr_expr
    for key, var in (("steer_max", steer_max), ("steer_rate_max", rate_max)):
        limit = _number(var) if var is not None else None
        if var is not None and limit is not None and limit > 0:
            u = _unit(var)
            guessed = not u and _name_unit(var) in ("deg", "deg/s")
            if guessed:
                u = _name_unit(var)
            if u in ("deg", "deg/s"):
                limit *= DEG
            draft.plant_extra[key] = f"{limit!r}  # from {var.name}" + (f" ({u})" if u else "")
            if guessed:
                draft.problems.append(
                    f"[plant] {key} = {limit:.4g} from {var.name} = {_number(var):g}, read as "
                    f"{u} from its name (the FMU declares no unit): check the unit"
                )
    if draft.kinematics.kind == "front_steer" and steer_max is None:
        draft.problems.append(
            "no parameter looks like a steering-angle limit: if the plant limits its steering "
            "angle, write it as [plant] steer_max (rad); without one the controllers steer a "
            f"front_steer plant within +-{FRONT_STEER_LIMIT_DEG:g} deg"
        )

    # inputs -----------------------------------------------------------------------------
    inputs: list[Entry] = []
    steer = _best(ins, INPUT_ALIASES["delta_cmd"], taken)
    if steer is not None:
        taken.add(steer.name)
        rate = any(w in _words(steer.name) for w in ("rate", "dot", "speed")) or (
            "rate" in (steer.description or "").lower()
        )
        if _unit(steer) and "/s" in _unit(steer):
            rate = True
        draft.rate_input = rate
        value, note, _, _ = _entry_for(
            "delta_cmd", steer, RATE_UNIT if rate else "rad", signed=True
        )
        if rate:
            value = (
                value[:-2] + ', command = "rate" }'
                if value.startswith("{")
                else f'{{ variable = {value}, command = "rate" }}'
            )
            note = "; ".join(x for x in (note, "a steering rate: the co-simulation servo") if x)
            if "steer_rate_max" not in draft.plant_extra:
                draft.problems.append(
                    f"{steer.name} takes a steering rate: give the plant's steering rate limit "
                    "as [plant] steer_rate_max (rad/s)"
                )
        inputs.append(Entry("delta_cmd", value, note))
    else:
        missing = "no FMU input looks like a steering command"
        inputs.append(Entry("delta_cmd", None, problem=missing))
    brake = _best(ins, INPUT_ALIASES["tau_brake"], taken)
    if brake is not None:
        taken.add(brake.name)
        brake_total = "total" in _text(brake) or "all wheels" in _text(brake)
        value, note, scale, _ = _entry_for("tau_brake", brake, "N.m")
        if brake_total:
            value = "{ " + f'variable = "{brake.name}", scale = 0.25' + " }"
            note = "the description says total: per-wheel contract = 0.25 x FMU"
        if brake_total or brake.name != "tau_brake" or not _unit(brake):
            what = (
                "scale = 0.25: its description says a total of the four wheels"
                if brake_total
                else "taken as the torque of one wheel (scale 1)"
            )
            draft.problems.append(
                f"tau_brake -> {brake.name}, {what}; the probe does not brake: check whether "
                f"{brake.name} takes one wheel's brake torque (scale = 1) or the total of the "
                "four (scale = 0.25), in N.m"
            )
        inputs.append(Entry("tau_brake", value, note))
    else:
        inputs.append(Entry("tau_brake", "{ ignore = true }", "no brake input found: dropped"))
        draft.problems.append(
            "no FMU input looks like a brake: the draft ignores tau_brake; map it if the plant "
            "has one (the steering brake rule and the planner's emergency brake use it)"
        )
    wheels = {}
    for w, words in zip(
        contract.WHEEL_TORQUES,
        (("fl", "frontleft"), ("fr", "frontright"), ("rl", "rearleft"), ("rr", "rearright")),
        strict=True,
    ):
        var = next(
            (
                v
                for v in ins
                if v.name not in taken
                and (_norm(v.name) == _norm(w) or (_words(v.name) & set(words)))
            ),
            None,
        )
        if var is not None:
            wheels[w] = var
    if len(wheels) == 4:
        for w, var in wheels.items():
            taken.add(var.name)
            value, note, _, _ = _entry_for(w, var, "N.m")
            inputs.append(Entry(w, value, note))
        by_word = [f"{v.name} -> {w}" for w, v in wheels.items() if _norm(v.name) != _norm(w)]
        if by_word:
            draft.problems.append(
                f"drive torques {', '.join(by_word)} guessed from their names: check which "
                "wheel each one drives and that it takes N.m"
            )
    elif wheels:
        # only some wheels are driven (rear- or front-wheel drive): each driven wheel is
        # fed the torque of its side, so the total the controllers command still arrives
        side = {"tau_fl": "left", "tau_rl": "left", "tau_fr": "right", "tau_rr": "right"}
        for w, var in wheels.items():
            taken.add(var.name)
            feeds = [c for c in contract.WHEEL_TORQUES if side[c] == side[w]]
            feeds = feeds if sum(side[o] == side[w] for o in wheels) == 1 else [w]
            quoted = ", ".join(f'"{c}"' for c in feeds)
            draft.fan_in.append(f'variable = "{var.name}"\nsources = [{quoted}]')
        names = ", ".join(f"{v.name} ({w[-2:].upper()})" for w, v in wheels.items())
        draft.problems.append(
            f"drive torques {names} guessed from their names, the only driven wheels: each "
            "is fed the contract torques of its side (the total torque is kept); check which "
            "wheel each one drives and that it takes N.m"
        )
    else:
        left = next(
            (v for v in ins if v.name not in taken and {"left", "l"} & _words(v.name)), None
        )
        right = next(
            (v for v in ins if v.name not in taken and {"right", "r"} & _words(v.name)), None
        )
        total = _best(ins, TOTAL_TORQUE_ALIASES, taken)
        if left is not None and right is not None:
            for var, srcs in ((left, '"tau_fl", "tau_rl"'), (right, '"tau_fr", "tau_rr"')):
                taken.add(var.name)
                draft.fan_in.append(f'variable = "{var.name}"\nsources = [{srcs}]')
            if steer is None:
                _differential(draft, inputs, params, left.name, right.name)
        elif total is not None:
            taken.add(total.name)
            draft.fan_in.append(
                f'variable = "{total.name}"\nsources = ["tau_fl", "tau_fr", "tau_rl", "tau_rr"]'
            )
        else:
            draft.problems.append(
                "no FMU input looks like a drive torque: map tau_fl, tau_fr, tau_rl, tau_rr "
                "in [inputs], or one total torque with a [[fan_in]] block"
            )
    draft.sections["inputs"] = inputs
    for var in ins:
        if var.name not in taken:
            draft.problems.append(
                f"FMU input {var.name} ({var.description or 'no description'}) is not mapped: "
                "the draft could not tell what it is; if it is a drive torque, map it in "
                "[inputs] or a [[fan_in]] block, else check that the plant runs with it at "
                "its start value"
            )

    # outputs ----------------------------------------------------------------------------
    outputs: list[Entry] = []
    found: dict[str, tuple[Any, float, float]] = {}
    for name in ("x", "y", "psi", "v", "delta", "course"):
        var = _best(outs, OUTPUT_ALIASES[name], set())
        if var is None or (name == "course" and var is found.get("psi", (None,))[0]):
            continue
        signed = name in ("psi", "course", "delta")
        value, note, scale, offset = _entry_for(name, var, contract.OUTPUTS[name], signed=signed)
        found[name] = (var, scale, offset)
        draft.terms[name] = _term(var.name, scale, offset)
        outputs.append(Entry(name, value, note))
    if draft.kinematics.kind == "differential" and "delta" not in found:
        outputs.append(Entry("delta", '{ expr = "0" }', "no wheel steers"))
        found["delta"] = (None, 1.0, 0.0)
    if "course" not in found:
        expr = _course_expression(draft.kinematics, found, lr_expr)
        if expr is not None:
            outputs.append(
                Entry(
                    "course",
                    f'{{ expr = "{expr}" }}',
                    "no course output: the body moves along its heading"
                    if draft.kinematics.kind == "differential"
                    else "no course output: from yaw and steering",
                )
            )
        else:
            outputs.append(
                Entry(
                    "course",
                    None,
                    problem="no output looks like the course, and no yaw or steering "
                    "to derive it from",
                )
            )
    for name in contract.OUTPUTS:
        if name not in found and name != "course":
            outputs.append(Entry(name, None, problem=f"no FMU output looks like {name}"))
    order = list(contract.OUTPUTS)
    outputs.sort(key=lambda e: order.index(e.name))
    draft.sections["outputs"] = outputs

    # start ------------------------------------------------------------------------------
    start: list[Entry] = []
    for name in contract.START:
        aliases = START_ALIASES[name]
        if name == "course0":
            # the steering start is the course only when all wheels steer and the body is fixed
            steering = ("delta0", "steer0")
            body = tuple(a for a in aliases if a not in steering)
            aliases = steering if draft.kinematics.kind == "all_wheel_steer" else body
            if draft.kinematics.kind == "all_wheel_steer":
                aliases = ("course0", *steering)
        var = _best(settable, aliases, taken)
        if var is None:
            continue
        taken.add(var.name)
        value, note, _, _ = _entry_for(name, var, contract.START[name], signed=True)
        start.append(Entry(name, value, note))
    if len(start) < len(contract.START):
        draft.strategy = "transform"
    draft.sections["start"] = start
    for e in (*inputs, *outputs):
        if e.problem:
            draft.problems.append(
                f'{e.name}: {e.problem}; write {e.name} = "<FMU variable>" under '
                f"[{'inputs' if e.name in contract.INPUTS else 'outputs'}]"
                + ("" if e.name in contract.INPUTS else ' or an expression { expr = "..." }')
            )
    return draft


def _term(name: str, scale: float, offset: float) -> str:
    """``scale * name + offset`` as expression text (contract units)."""
    text = name if scale == 1.0 else f"{scale!r} * {name}"
    return text if not offset else f"({text} + {offset!r})"


def _course_expression(
    kin: Kinematics, found: dict[str, tuple[Any, float, float]], lr_expr: str | None
) -> str | None:
    if "psi" not in found:
        return None

    def term(name: str) -> str:
        var, scale, offset = found[name]
        return _term(var.name, scale, offset)

    if kin.kind == "differential":
        return term("psi")  # the body centre moves along the heading
    if "delta" not in found:
        return None
    if kin.kind == "all_wheel_steer":
        return f"{term('psi')} + {term('delta')}"
    return f"{term('psi')} + atan({lr_expr or repr(kin.lever)} * tan({term('delta')}))"


# ------------------------------------------------------------------ rendering


def render_draft(draft: Draft, measured: str | None = None) -> str:
    """The draft as a commented TOML mapping file (version 2).

    Parameters
    ----------
    draft : Draft
    measured : str, optional
        A line saying what the probe measured (written into the header).
    """
    lines = [
        f"# Draft mapping for {draft.fmu.name}, written by gaavoid check-fmu --draft-map.",
        "# Every value is a guess from the FMU's names, units and descriptions: read it,",
        "# correct it, then run  gaavoid check-fmu FMU --map THIS_FILE  until it passes.",
        "# Convention of every entry: contract value = scale * FMU value + offset.",
        "#",
        "# The FMU's variables (name, causality, type, unit, description):",
    ]
    for name, causality, typ, unit, text in draft.variables:
        lines.append(f"#   {name:<18} {causality:<10} {typ:<8} {unit or '-':<7} {text}"[:118])
    if measured:
        lines += ["#", f"# measured by the probe: {measured}"]
    if draft.problems:
        lines.append("#")
        lines += [f"# problem: {p}" for p in draft.problems]
    lines += ["", "version = 2", f'description = "draft for {draft.fmu.name}"', ""]
    k = draft.kinematics
    lines += ["[plant]", f"# kinematic class: {draft.kinematics_note}"]
    lines.append(f'kinematics = "{k.kind}"')
    if k.kind == "front_steer":
        lines.append(f"wheelbase = {k.wheelbase!r}  # m, front to rear axle")
        lines.append(f"rear_axle = {k.rear_axle!r}  # m, rear axle to the body centre")
    if k.kind == "differential":
        lines.append(f"track = {k.track!r}  # m, left to right wheels")
    for key, text in draft.plant_extra.items():
        lines.append(f"{key} = {text}")
    if draft.rate_input and "steer_rate_max" not in draft.plant_extra:
        lines.append(
            "steer_rate_max = 1.5707963267948966  # problem: a guess (90 deg/s); "
            "write the plant's steering rate limit, rad/s"
        )
    for section in ("inputs", "outputs"):
        lines += ["", f"[{section}]"]
        for e in draft.sections.get(section, []):
            if e.value is None:
                meaning = _MEANING.get(e.name, "")
                lines.append(f'# {e.name} = "?"  # problem: {e.problem} ({meaning})')
            else:
                lines.append(f"{e.name} = {e.value}" + (f"  # {e.comment}" if e.comment else ""))
        if section == "inputs":
            for block in draft.fan_in:
                lines += ["", "[[fan_in]]  # one FMU input fed from several contract inputs", block]
    lines += ["", "[start]"]
    if draft.strategy == "transform":
        lines.append(
            'strategy = "transform"  # the plant cannot take the whole start pose: the frame is '
            "moved onto the scenario's start"
        )
    for e in draft.sections.get("start", []):
        lines.append(f"{e.name} = {e.value}" + (f"  # {e.comment}" if e.comment else ""))
    return "\n".join(lines) + "\n"


def refine_draft(draft: Draft, facts: dict[str, Any], problems: Sequence[str]) -> str | None:
    """Write what a probe measured into a draft; a line saying what changed, or None.

    Parameters
    ----------
    draft : Draft
        Changed in place.
    facts : dict
        ``CheckReport.probe``: ``kinematics_guess``, ``wheelbase``,
        ``ahead_of_rear_axle``, ...
    problems : sequence of str
        The check's problems (a steering input that behaves like a rate is one).

    Returns
    -------
    str or None
        ``None`` when the probe taught nothing new.
    """
    changes = []
    if any("seems to drive a steering rate" in p for p in problems) and not draft.rate_input:
        entry = next(e for e in draft.sections["inputs"] if e.name == "delta_cmd")
        if entry.value is not None:
            variable = re.search(r'"([^"]+)"', entry.value)
            if variable is not None:
                entry.value = f'{{ variable = "{variable.group(1)}", command = "rate" }}'
                entry.comment = "the probe: the steering angle does not come back, a rate input"
                draft.rate_input = True
                changes.append("delta_cmd drives a steering rate")
    guess = facts.get("kinematics_guess")
    if guess is None or draft.kinematics.kind == "differential":
        # the probe turns by steering: it cannot tell a differential plant's class
        return "; ".join(changes) if changes else None
    if guess != "front_steer":
        if guess != draft.kinematics.kind:
            draft.kinematics = Kinematics(guess)
            draft.kinematics_note = "measured by the probe (the body does not yaw in a turn)"
            changes.append(f"kinematics {draft.kinematics.describe()}")
            _rewrite_course(draft, None)
        return "; ".join(changes) if changes else None
    if not facts.get("wheelbase", 0) > 0:
        return "; ".join(changes) if changes else None
    change = _refine_layout(draft, float(facts["wheelbase"]), float(facts["ahead_of_rear_axle"]))
    if change:
        changes.append(change)
    return "; ".join(changes) if changes else None


def _refine_layout(draft: Draft, measured_wheelbase: float, ahead: float) -> str | None:
    """The measured layout of a car-like plant: class, wheelbase, where ``x, y`` lie.

    ``ahead`` is where the probe found the reported point, m ahead of the rear axle.
    The body centre is the FMU's own (a parameter such as ``lr``) when it declares
    one; else the reported point when it lies between the axles; else (a point on
    an axle or outside them) mid-wheelbase, a guess written as a problem line.  When
    the reported point is not the centre, ``x``, ``y`` and ``v`` become expressions
    that move them to it and the start parameters of ``x0``, ``y0`` are dropped for
    ``[start] strategy = "transform"``.
    """
    old = draft.kinematics
    declared = old.wheelbase if old.kind == "front_steer" and old.source == "declared" else None
    if declared is not None and abs(measured_wheelbase - declared) <= LAYOUT_TOLERANCE * declared:
        length = declared
    else:
        length = float(f"{measured_wheelbase:.3g}")
        if declared is not None:
            draft.problems.append(
                f"the FMU's wheelbase parameter says {declared:g} m, the probe measured "
                f"{measured_wheelbase:.3g} m (yaw rate against speed and steering): the draft "
                "uses the measured one; check [plant] wheelbase and the unit of delta"
            )
    tol = LAYOUT_TOLERANCE * length
    # to the millimetre, and a point within the tolerance of the rear axle is on it
    ahead = 0.0 if abs(ahead) < tol else round(ahead, 3) + 0.0
    if draft.rear_axle_declared is not None:
        centre, lr_text = draft.rear_axle_declared, draft.lr_text
    elif tol < ahead < length - tol:
        centre, lr_text = round(ahead, 3), None
    else:
        centre, lr_text = round(0.5 * length, 3), None
        draft.problems.append(
            f"x, y lie {ahead:g} m ahead of the rear axle (not between the axles) and "
            f"the FMU declares no body centre: the draft puts the centre at mid-wheelbase, "
            f"{centre:g} m ahead of the rear axle; if the plant's footprint is centred "
            "elsewhere, change [plant] rear_axle and the offset in the x, y, v expressions"
        )
    draft.kinematics = Kinematics("front_steer", wheelbase=length, rear_axle=centre)
    lever = lr_text or repr(round(centre / length, 6))
    draft.kinematics_note = (
        f"measured by the probe: wheelbase {length:g} m, x, y {ahead:g} m ahead of the "
        f"rear axle, the body centre {centre:g} m ahead of it"
    )
    moved = abs(ahead - centre) > tol
    if moved:
        _move_to_centre(draft, round(centre - ahead, 4), ahead / length, lever)
    _rewrite_course(draft, lever)
    if "steer_max" not in draft.plant_extra and not any(
        "steering-angle limit" in p for p in draft.problems
    ):
        draft.problems.append(
            "no parameter looks like a steering-angle limit: if the plant limits its steering "
            "angle, write it as [plant] steer_max (rad); without one the controllers steer a "
            f"front_steer plant within +-{FRONT_STEER_LIMIT_DEG:g} deg"
        )
    if (old.kind, old.wheelbase, old.rear_axle) == (
        "front_steer",
        length,
        centre,
    ) and not moved:
        return None
    what = f"kinematics {draft.kinematics.describe()}"
    if moved:
        what += f"; x, y, v moved {centre - ahead:.3g} m forward to the body centre"
    return what


def _move_to_centre(draft: Draft, d: float, point_lever: float, lever: str) -> None:
    """Outputs ``x, y, v`` of a point ``d`` m behind the body centre moved to the centre.

    ``x_c = x + d cos(psi)``, ``y_c = y + d sin(psi)``; the speed of the centre is
    ``v sqrt((1 + (k_c tan(delta))**2) / (1 + (k_p tan(delta))**2))`` with ``k`` the
    distance ahead of the rear axle over the wheelbase (the longitudinal velocity is
    the same at every point of the body's axis, the lateral grows with ``k``).
    """
    t = draft.terms
    outputs = draft.sections["outputs"]
    if "psi" not in t:
        draft.problems.append(
            f"x, y lie {d:.3g} m behind the body centre, but no output gives the yaw to move "
            "them: map psi, then write x, y as expressions"
        )
        return
    exprs = {}
    if "x" in t:
        exprs["x"] = f"{t['x']} + {d!r} * cos({t['psi']})"
    if "y" in t:
        exprs["y"] = f"{t['y']} + {d!r} * sin({t['psi']})"
    if "v" in t and "delta" in t:
        tan = f"tan({t['delta']})"
        grow = f"(1 + ({lever} * {tan})**2)"
        if point_lever == 0.0:
            exprs["v"] = f"{t['v']} * sqrt{grow}"
        else:
            exprs["v"] = f"{t['v']} * sqrt({grow} / (1 + ({point_lever!r} * {tan})**2))"
    elif "v" in t:
        draft.problems.append(
            "no output gives the steering angle: v stays the reported point's speed (the "
            "centre moves faster in a turn); map delta and move v with an expression"
        )
    for e in outputs:
        if e.name in exprs:
            e.value = f'{{ expr = "{exprs[e.name]}" }}'
            e.comment = f"the probe: the FMU reports a point {d:g} m behind the body centre"
    start = draft.sections.get("start", [])
    dropped = [e for e in start if e.name in ("x0", "y0")]
    if dropped:
        names = ", ".join(
            m.group(1) if (m := re.search(r'"([^"]+)"', e.value or "")) else e.name for e in dropped
        )
        draft.sections["start"] = [e for e in start if e not in dropped]
        draft.problems.append(
            f"start parameters {names} place the point the FMU reports, {d:g} m behind the "
            "body centre: the draft leaves them at their defaults and moves the frame onto the "
            'scenario\'s start ([start] strategy = "transform"); check that the plant then '
            "starts at rest with its wheels straight"
        )
    draft.strategy = "transform"


def _rewrite_course(draft: Draft, lever: str | None) -> None:
    """The ``course`` expression of the body centre, when the draft derives it."""
    course = next((e for e in draft.sections["outputs"] if e.name == "course"), None)
    if course is None or (course.value is not None and "expr" not in course.value):
        return
    t = draft.terms
    if "psi" not in t or "delta" not in t:
        return
    if draft.kinematics.kind == "all_wheel_steer":
        expr = f"{t['psi']} + {t['delta']}"
    else:
        expr = f"{t['psi']} + atan({lever or repr(draft.kinematics.lever)} * tan({t['delta']}))"
    course.value = f'{{ expr = "{expr}" }}'
    course.problem = None


def _differential(
    draft: Draft, inputs: list[Entry], params: Sequence[Any], left: str, right: str
) -> None:
    """Left and right torque inputs and no steering input: the ``differential`` class."""
    track_var = _parameter(params, _TRACK)
    track = _number(track_var) if track_var is not None else None
    if track_var is not None and track is not None and track > 0:
        draft.kinematics_note = (
            f"inputs {left} and {right}, no steering input; parameter {track_var.name} = "
            f"{track:g} m"
        )
    else:
        track = TRACK_GUESS
        draft.kinematics_note = f"inputs {left} and {right}, no steering input"
        draft.problems.append(
            f"[plant] track = {TRACK_GUESS:g} is a guess (no parameter looks like the track): "
            "write the distance between the left and right wheels, m"
        )
    draft.kinematics = Kinematics("differential", track=track, source="declared")
    for i, e in enumerate(inputs):
        if e.name == "delta_cmd":
            inputs[i] = Entry(
                "delta_cmd",
                "{ ignore = true }",
                "no steering input: a differential plant turns by its torque difference",
            )
