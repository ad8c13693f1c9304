"""Readings of the paper: every choice its text leaves open as a named option, and named sets.

The paper fixes the structure of the stack (Eq. 1-12, Tables 1, 2 and 4) but not
several numbers and conventions that decide how big its effects come out: the
units of the PID gains, the torque limits, the brake rule's gain, trigger and
drive cut, which obstacles enter the repulsion and how its safety term reads, the VO's
radius and horizon, the GA's size, the perception, the obstacles' speeds and
the plant's losses.  ``docs/decisions.md`` records the one reading the project
runs by default.  This module names each of those choices as an
:class:`Option` with its default (today's value) and the values the text
leaves plausible, and a :class:`Reading` is a set of option values.

A reading is applied on top of a run's settings: :meth:`Reading.apply_stack`
changes the :class:`~gaavoid_cosim.controllers.stack.StackConfig`,
:meth:`Reading.apply_scenario` the :class:`~gaavoid_cosim.world.Scenario`,
:meth:`Reading.plant_map` routes plant parameters to the FMU through a
generated mapping file.  The default reading (``"today"``, no option set)
changes nothing: a run without a reading and a run with ``"today"`` give the
same log, bit for bit.

Naming a reading
----------------
Everywhere a reading is accepted (``RunConfig(reading=...)``, ``gaavoid run
--reading``, ``gaavoid sweep --reading``, a sweep grid's ``reading`` axis) it is
a text of comma-separated items, applied left to right:

* a preset name (:data:`PRESETS`: ``today``, ``paper-calibrated``, ``paper-preregistered``);
* a reading file, a path ending in ``.toml``::

      name = "mine"
      base = "today"            # optional: a preset or another file
      [options]
      drive_torque_max = "inf"  # numbers as numbers or text ("inf")
      gain_basis = "per-wheel"

* ``option=value``, e.g. ``drive_torque_max=20`` or ``gain_basis=per-wheel``.

So ``"paper-calibrated,drive_torque_max=5"`` is the calibrated reading with
today's drive limit.  Unknown options and values outside an option's domain
are refused with one line naming them (:class:`ReadingError`).

The options
-----------
See :data:`OPTIONS` (and ``docs/fidelity.md``, which gives the reasons for the
plausible values): ``gain_basis``, ``pid_time``, ``drive_torque_max``,
``brake_torque_max``, ``brake_gain``, ``brake_trigger``, ``creep_speed``,
``learning_rate_scale``,
``anti_windup``, ``vo_robot_radius``, ``vo_horizon``, ``ga_size``,
``repulsion_obstacles``, ``safety_zero``, ``safety_speed``, ``perception_range``,
``perception_measure``, ``obstacle_speeds``, ``spawn_clearance``, ``drag``, ``wheel_radius``,
``reference_profile``, and the metric options ``control_error``,
``control_error_reference``, ``control_error_brake`` (:data:`METRIC_OPTIONS`), which
change how a run is scored, not the run: :meth:`Reading.control_error_form`.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gaavoid_cosim.core.tomlfile import TomlFileError, read_toml

if TYPE_CHECKING:
    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.experiments.metrics import ControlErrorForm
    from gaavoid_cosim.world import Scenario

__all__ = [
    "METRIC_OPTIONS",
    "OPTIONS",
    "PRESETS",
    "Option",
    "Reading",
    "ReadingError",
    "list_readings",
    "load_reading",
    "option_names",
]


class ReadingError(ValueError):
    """A reading that cannot be built: unknown option or preset, bad value, bad file."""


Value = str | float


@dataclass(frozen=True)
class Option:
    """One choice the paper leaves open.

    Parameters
    ----------
    name : str
        Identifier used in reading texts and files.
    target : str
        What it changes: ``"speed"``, ``"steering"``, ``"planner"``,
        ``"reference"`` (the Eq. 12 filter), ``"scenario"``, ``"plant"``, or
        ``"metric"`` (how a run is scored; the run itself is the same).
    decision : str
        The open question, in one sentence.
    default : str or float
        Today's value (``docs/decisions.md``).
    plausible : tuple
        Values the text leaves plausible (the fidelity study tries these);
        the default is among them.
    unit : str
        Unit of a numeric option (``""`` for choices).
    choices : tuple of str, optional
        For a choice option, every accepted value (default: ``plausible``);
        None for a numeric option.
    minimum : float
        Numeric options: values must be ``> minimum`` (``>=`` when
        ``inclusive``); ``inf`` is accepted when ``allow_inf``.
    maximum : float
        Numeric options: values must be ``<= maximum`` (default no bound; a
        physical range such as the wheel radius's 0.03-0.2 m).
    inclusive : bool
        Whether ``minimum`` itself is allowed.
    allow_inf : bool
        Whether ``inf`` is accepted (no limit).
    why : str
        Where the plausible values come from.
    """

    name: str
    target: str
    decision: str
    default: Value
    plausible: tuple[Value, ...]
    unit: str = ""
    choices: tuple[str, ...] | None = None
    minimum: float = 0.0
    maximum: float = math.inf
    inclusive: bool = False
    allow_inf: bool = False
    why: str = ""

    @property
    def numeric(self) -> bool:
        """True for a number-valued option."""
        return isinstance(self.default, float)

    def parse(self, value: Any) -> Value:
        """``value`` (text or number) as this option's canonical value; ReadingError if invalid."""
        if self.numeric:
            number: float
            if isinstance(value, bool):
                raise ReadingError(f"option {self.name}: {value!r} is not a number")
            if isinstance(value, int | float):
                number = float(value)
            elif isinstance(value, str):
                try:
                    number = float(value.strip())
                except ValueError:
                    raise ReadingError(
                        f"option {self.name}: {value!r} is not a number ({self.unit or 'no unit'})"
                    ) from None
            else:
                raise ReadingError(f"option {self.name}: {value!r} is not a number")
            if math.isnan(number) or (math.isinf(number) and not (self.allow_inf and number > 0)):
                raise ReadingError(
                    f"option {self.name}: {value!r} is not allowed"
                    + (" (inf is: no limit)" if self.allow_inf else " (must be finite)")
                )
            low_ok = number >= self.minimum if self.inclusive else number > self.minimum
            if not low_ok:
                op = ">=" if self.inclusive else ">"
                raise ReadingError(
                    f"option {self.name}: must be {op} {self.minimum:g} {self.unit}, got {value!r}"
                )
            if number > self.maximum:
                raise ReadingError(
                    f"option {self.name}: must be <= {self.maximum:g} {self.unit} (its physical "
                    f"range is {self.minimum:g}-{self.maximum:g} {self.unit}), got {value!r}"
                )
            return number
        text = str(value).strip() if isinstance(value, str) else None
        if text is None and isinstance(value, int | float) and not isinstance(value, bool):
            text = f"{float(value):g}"  # a choice written as a number, e.g. 2 for "2"
        allowed = self.choices if self.choices is not None else self.plausible
        if text not in allowed:
            raise ReadingError(
                f"option {self.name}: {value!r} is not one of {', '.join(map(str, allowed))}"
            )
        return text

    def text(self, value: Value) -> str:
        """``value`` as written in a reading text (``inf``, ``20``, ``per-wheel``)."""
        if isinstance(value, float):
            return "inf" if math.isinf(value) else f"{value:g}"
        return str(value)


def _opt(**kw: Any) -> Option:
    return Option(**kw)


#: Every open decision, by name, in the order readings print them.
OPTIONS: dict[str, Option] = {
    o.name: o
    for o in (
        _opt(
            name="gain_basis",
            target="speed",
            decision="Are Table 4's PID gains for the total drive torque or for each wheel?",
            default="total",
            plausible=("total", "per-wheel"),
            why="§2.2.1 says the PID 'outputs torque' for the robot; Unity's wheel colliders "
            "take a torque per wheel, so per-wheel gains (4x the total) are as plausible.",
        ),
        _opt(
            name="pid_time",
            target="speed",
            decision="Are the PID's integral and derivative taken per second or per frame?",
            default="second",
            plausible=("second", "frame"),
            why="Eq. 10-11 give no time base.  'second': integral of e dt and a derivative "
            "filtered over T_f = 0.1 s (today); 'frame': sum of e and the plain difference "
            "e_t - e_t-1, as frame-update game code often writes it (Ki x 30, Kd / 30 in SI).",
        ),
        _opt(
            name="drive_torque_max",
            target="speed",
            decision="How much drive torque may a wheel get?",
            default=5.0,
            plausible=(5.0, 10.0, 20.0, math.inf),
            unit="N.m",
            allow_inf=True,
            why="Table 1 gives no motor; 5 N.m per wheel (today) lets the 40 kg robot "
            "accelerate at 5 m/s^2; Unity's wheel torque has no limit unless the code sets one.",
        ),
        _opt(
            name="brake_torque_max",
            target="speed",
            decision="How much brake torque may a wheel get (speed PID and steering brake)?",
            default=10.0,
            plausible=(10.0, 20.0, 40.0),
            unit="N.m",
            why="Not given; 10 N.m per wheel (today) decelerates at 10 m/s^2.",
        ),
        _opt(
            name="brake_gain",
            target="steering",
            decision="How strong is the brake 'in proportion to the speed' of the steering rule?",
            default=1.0,
            plausible=(0.5, 1.0, 2.0, 4.0),
            unit="N.m per m/s per wheel",
            why="§3 gives the threshold (2 degrees per frame) but not the gain; 1 N.m per m/s "
            "(today) decelerates at about v m/s^2.",
        ),
        _opt(
            name="brake_trigger",
            target="steering",
            decision="What fires the steering brake: the course error or the reference's turn?",
            default="course_error",
            plausible=("course_error", "reference_turn"),
            why="§3: 'brake ... when the steering angle that should change per frame is more "
            "than 2 degrees'.  'course_error': the course change still needed this frame "
            "exceeds 2 degrees (today); 'reference_turn': the reference direction turned by "
            "more than 2 degrees since the previous frame, the words read literally.",
        ),
        _opt(
            name="creep_speed",
            target="steering",
            decision="Is the drive cut while the steering brake fires?",
            default=0.0,
            plausible=(0.0, 1.0, math.inf),
            unit="m/s",
            inclusive=True,
            allow_inf=True,
            why="The paper says the robot brakes, not that the drive stops.  The drive is cut "
            "only at speeds >= creep_speed: 0 always cuts it (today, for the all-wheel-steer "
            "robot), inf never does (brake and drive act together), 1 m/s lets it creep.",
        ),
        _opt(
            name="learning_rate_scale",
            target="speed",
            decision="How fast do the gains adapt (eta of Eq. 11)?",
            default=1.0,
            plausible=(0.1, 1.0, 10.0),
            unit="x (100, 10, 10)",
            why="Eq. 11 gives no eta; today's (100, 10, 10) in the gains' own units, scaled.",
        ),
        _opt(
            name="anti_windup",
            target="speed",
            decision="Does the integrator stop at the torque limit?",
            default="conditional",
            plausible=("conditional", "none"),
            why="Not mentioned; conditional integration (today) or a plain integrator.",
        ),
        _opt(
            name="vo_robot_radius",
            target="planner",
            decision="By how much is each obstacle inflated in the VO test?",
            default=0.57,
            plausible=(0.57, 0.4, 0.0),
            unit="m",
            inclusive=True,
            why="Fig. 1 draws the robot as a point beside disks; the 0.8 x 0.8 m footprint's "
            "circumscribed radius is 0.57 m (today), its inscribed one 0.4 m.",
        ),
        _opt(
            name="vo_horizon",
            target="planner",
            decision="How far ahead does the VO look?",
            default=2.0,
            plausible=(1.0, 2.0, 4.0),
            unit="s",
            why="Fig. 1's cone is untruncated; a finite horizon is needed with 15 obstacles "
            "in a closed plane.",
        ),
        _opt(
            name="ga_size",
            target="planner",
            decision="How big is the GA per frame (population x generations)?",
            default="30x8",
            plausible=("20x5", "30x8", "60x16"),
            why="Not given; applies to the paper-mode GA only.",
        ),
        _opt(
            name="repulsion_obstacles",
            target="planner",
            decision="Which obstacles enter the repulsion R of Eq. 1?",
            default="perceived",
            plausible=("perceived", "2", "4", "6", "all"),
            choices=("perceived", "all", "1", "2", "3", "4", "5", "6", "8", "10"),
            why="Eq. 1 sums over 'N obstacles' without saying which: the perceived ones "
            "(today: the same set as the VO test), every obstacle of the plane, or those "
            "within a distance of their own (m, measured like perception_measure), "
            "independently of the perception range.  Paper mode only.",
        ),
        _opt(
            name="safety_zero",
            target="planner",
            decision="What is S (Eq. 2) when R = 0, e.g. with no obstacle perceived?",
            default="zero",
            plausible=("zero", "one"),
            choices=("zero", "one", "nan"),
            why="Eq. 2 divides by |R|.  'zero': a zero vector normalises to zero, as in "
            "game-engine code (today); 'one': nothing to flee, every direction safe; 'nan' "
            "(accepted, not plausible): the literal 0/0, with which the robot keeps its "
            "previous output and never starts when nothing is in sight.  The GA ranks, so "
            "'one' decides as 'zero' does.  Paper mode only.",
        ),
        _opt(
            name="safety_speed",
            target="planner",
            decision="Does the speed of a candidate enter S (Eq. 2)?",
            default="cosine",
            plausible=("cosine", "speed"),
            why="Eq. 2 as printed is a pure cosine: a fast and a slow candidate in one "
            "direction score alike, so at high alpha nothing favours speed; 'speed': "
            "R.v / (|R| v_max), the form of G in Eq. 3.  Paper mode only.",
        ),
        _opt(
            name="perception_range",
            target="scenario",
            decision="Which obstacles does the planner see (the VO test, and R by default)?",
            default=4.0,
            plausible=(2.0, 4.0, 6.0),
            unit="m",
            allow_inf=True,
            why="§3: 'only obstacles with a distance of 4 m or less'; R takes the same "
            "obstacles unless repulsion_obstacles says otherwise.",
        ),
        _opt(
            name="perception_measure",
            target="scenario",
            decision="Is the 4 m measured to the obstacle's surface or its centre?",
            default="surface",
            plausible=("surface", "centre"),
        ),
        _opt(
            name="obstacle_speeds",
            target="scenario",
            decision="Which obstacle moves at 1 m/s and which at 2 m/s?",
            default="random",
            plausible=("random", "large-slow", "large-fast"),
            why="§3: 'Each obstacle has a speed of 2 m/s or 1 m/s': drawn per obstacle "
            "(today), or by type (large 1 m/s and small 2 m/s, or the reverse).",
        ),
        _opt(
            name="spawn_clearance",
            target="scenario",
            decision="How far from the start and the goal are obstacles placed at t = 0?",
            default=1.5,
            plausible=(1.5, 3.0),
            unit="m",
            inclusive=True,
        ),
        _opt(
            name="drag",
            target="plant",
            decision="How large are the plant's speed-proportional losses?",
            default=4.0,
            plausible=(4.0, 20.0),
            unit="N.s/m",
            inclusive=True,
            why="Not given; 4 N.s/m (today's drive-line loss) or Unity-like body drag "
            "(rigidbody drag 0.5 1/s x 38 kg ~ 20 N.s/m).",
        ),
        _opt(
            name="wheel_radius",
            target="plant",
            decision="How large are the wheels (torque to force)?",
            default=0.1,
            plausible=(0.05, 0.1, 0.2),
            unit="m",
            minimum=0.03,
            inclusive=True,
            maximum=0.2,
            why="Table 1 gives mass and size, no wheels; the radius sets how much speed a "
            "newton-metre buys per frame (the Eq. 10 ratio's plant gain h / (r_w m_eff)); "
            "any radius in the physical range 0.03-0.2 m is accepted: from 6 cm wheels, the "
            "smallest that carry 40 kg over a floor, to 40 cm ones, half the 0.8 m body",
        ),
        _opt(
            name="reference_profile",
            target="reference",
            decision="How do the Eq. 12 weights fall with the sample's age?",
            default="linear",
            plausible=("linear", "uniform", "exponential"),
            why="Eq. 12 as printed weighs the newest of the M samples most, falling linearly "
            "(today); a plain moving average (uniform) and an exponential fall "
            "(1 - 2/(M+1) per frame, an EMA of span M cut at M samples) are the other "
            "filters a 'weighted average of the last M outputs' is written as.",
        ),
        _opt(
            name="control_error",
            target="metric",
            decision="Which quantity is Eq. 10's control error?",
            default="ratio-abs",
            plausible=("ratio-abs", "ratio-signed", "ratio-pooled", "reference", "vmax"),
            why="Eq. 10 divides the speed error by something it does not define.  The ratio "
            "of the error left one frame later to the previous error, averaged absolute "
            "(today), signed, or pooled (sum over sum); or the error as a fraction of the "
            "reference speed, or of v_max.  Scores the run only: the co-simulation is the same.",
        ),
        _opt(
            name="control_error_reference",
            target="metric",
            decision="Is Eq. 10's reference the smoothed one or the planner's output?",
            default="filtered",
            plausible=("filtered", "raw"),
            why="'filtered': the Eq. 12 output, the PID's set point (today); 'raw': the "
            "planner's decision before smoothing.  Scores the run only.",
        ),
        _opt(
            name="control_error_brake",
            target="metric",
            decision="Do the frames shaped by the steering brake count in Eq. 10?",
            default="include",
            plausible=("include", "exclude"),
            why="The brake overrides the PID; 'exclude' leaves out the frames it shaped "
            "(docs/fidelity.md), 'include' keeps every frame (today).  Scores the run only.",
        ),
    )
}

#: Options that score a run without changing it (the control error's reading): a stored
#: run's log is rescored with them (``gaavoid sweep --rescore``), never rerun.
METRIC_OPTIONS = tuple(name for name, o in OPTIONS.items() if o.target == "metric")

#: Plant options and the FMU parameter each sets (reference plant, FMU units).
_PLANT_PARAMETERS = {"drag": "b_v", "wheel_radius": "r_w"}

#: Named readings: preset name -> option values (options left out keep today's value).
#: ``paper-calibrated`` is the reading the fidelity study's calibration found closest to
#: the paper (``gaavoid report fidelity``; ``docs/fidelity.md`` gives its distance).
PRESETS: dict[str, dict[str, Value]] = {
    "today": {},
    # gaavoid report fidelity --trials 80: screen seeds 1000-1001, two TPE searches of 80 trials
    # over the 12 options that moved the loss (one on the loss, one on the three claims alone),
    # every Table 2 set arriving in >= 95 % of its runs as a constraint, the best three by the
    # loss confirmed on 1002-1003: loss 27.6 over seeds 1000-1003, every set arriving (found by
    # the second search). Earlier presets on the same seeds: 28.6 (the first search's best,
    # repulsion_obstacles=2 instead of perception_range=2, no perception_measure or
    # wheel_radius), 29.2 (set 6 arriving in 14 of 16 runs); today's reading 367.9.
    "paper-calibrated": {
        "brake_gain": 0.5,
        "brake_trigger": "reference_turn",
        "creep_speed": 1.0,
        "learning_rate_scale": 10.0,
        "safety_speed": "speed",
        "perception_range": 2.0,
        "perception_measure": "centre",
        "obstacle_speeds": "large-slow",
        "wheel_radius": 0.05,
    },
    # The preregistered calibration: analysis/preregistration/fidelity-v1.toml, sha256
    # 166b4516e8b50e9535e71a4b07e727bc462ac00899617e97346a0202deb6c43f; 24 readings measured
    # (TPE, seed 0) on seeds 30000-30007 (280 runs each), each scored in the best of 20 Eq. 10
    # forms. No reading met the constraints; by the file's rule the smallest violation wins:
    # this one, violation 0.146 (worst set arrives in 88 % of its Table 3 runs, 22 of 312 rows
    # leave the plane), loss 8.07 (docs/fidelity.md gives every term and its share).
    "paper-preregistered": {
        "pid_time": "frame",
        "drive_torque_max": 20.0,
        "learning_rate_scale": 0.1,
        "vo_robot_radius": 0.4,
        "safety_speed": "speed",
        "perception_range": 2.0,
        "obstacle_speeds": "large-slow",
        "spawn_clearance": 3.0,
        "wheel_radius": 0.08,
        "reference_profile": "exponential",
        "control_error": "vmax",
        "control_error_brake": "exclude",
    },
}


def option_names() -> list[str]:
    """Names of every option, in :data:`OPTIONS` order."""
    return list(OPTIONS)


def list_readings() -> list[str]:
    """Names of the presets."""
    return list(PRESETS)


@dataclass(frozen=True)
class Reading:
    """A set of option values; options it does not set keep today's value.

    Parameters
    ----------
    values : mapping or tuple of (str, value)
        Option values (text or numbers, as :meth:`Option.parse` accepts).
        Defaults are dropped, so two readings that mean the same are equal.
    name : str
        A label (the preset or file name), not part of the identity.
    """

    values: tuple[tuple[str, Value], ...] = ()
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        raw = dict(self.values) if isinstance(self.values, Mapping) else dict(self.values)
        for key in raw:
            if key not in OPTIONS:
                raise ReadingError(_unknown(key, OPTIONS, "option"))
        parsed = {k: OPTIONS[k].parse(v) for k, v in raw.items()}
        kept = tuple(
            (k, parsed[k]) for k in OPTIONS if k in parsed and parsed[k] != OPTIONS[k].default
        )
        object.__setattr__(self, "values", kept)

    # -- access ---------------------------------------------------------------------

    def __getitem__(self, name: str) -> Value:
        if name not in OPTIONS:
            raise KeyError(_unknown(name, OPTIONS, "option"))
        return dict(self.values).get(name, OPTIONS[name].default)

    @property
    def is_default(self) -> bool:
        """True when every option has today's value."""
        return not self.values

    def with_values(self, **changes: Any) -> Reading:
        """This reading with some options changed."""
        return Reading(tuple({**dict(self.values), **changes}.items()))

    @property
    def spec(self) -> str:
        """Canonical text: ``"today"`` or ``"opt=value,..."`` (option order)."""
        if not self.values:
            return "today"
        return ",".join(f"{k}={OPTIONS[k].text(v)}" for k, v in self.values)

    def control_error_form(self) -> ControlErrorForm:
        """The reading of Eq. 10 this reading scores runs with (``control_error*`` options)."""
        from gaavoid_cosim.experiments.metrics import ControlErrorForm

        return ControlErrorForm(
            form=str(self["control_error"]),
            reference=str(self["control_error_reference"]),
            brake=str(self["control_error_brake"]),
        )

    def run_options(self) -> Reading:
        """This reading without its metric options: what decides the co-simulation."""
        return Reading(tuple((k, v) for k, v in self.values if k not in METRIC_OPTIONS))

    def metric_options(self) -> Reading:
        """Only this reading's metric options (:data:`METRIC_OPTIONS`)."""
        return Reading(tuple((k, v) for k, v in self.values if k in METRIC_OPTIONS))

    def describe(self) -> list[tuple[str, str, str]]:
        """``(option, value, default)`` of every option, as text."""
        return [(k, o.text(self[k]), o.text(o.default)) for k, o in OPTIONS.items()]

    # -- application ----------------------------------------------------------------

    def apply_stack(self, stack: StackConfig) -> StackConfig:
        """``stack`` with this reading's speed, steering and planner options applied.

        The gain units (``gain_basis``, ``pid_time``) rescale the gains, their
        bounds and learning rates so that the numbers of Table 4 keep their
        meaning in the reading's units: per wheel, the total-torque gains are
        4x; per frame, the integral gain is ``Ki / h`` and the derivative gain
        ``Kd h`` in SI units with an unfiltered difference (``T_f = 0``).  A
        learning rate ``eta`` on a gain ``K`` expressed as ``g K_SI`` becomes
        ``g^2 eta`` in SI.  ``ga_size`` and the readings of ``S`` (``repulsion_obstacles``,
        ``safety_zero``, ``safety_speed``) apply to the paper-mode GA only.
        """
        if self.is_default:
            return stack
        speed, steering, planner = stack.speed, stack.steering, stack.planner
        h = speed.sample_time
        basis = 4.0 if self["gain_basis"] == "per-wheel" else 1.0
        per_frame = self["pid_time"] == "frame"
        g = (basis, basis / h if per_frame else basis, basis * h if per_frame else basis)
        lr = float(self["learning_rate_scale"])
        if g != (1.0, 1.0, 1.0) or lr != 1.0:

            def scaled(bounds: tuple[float, float], k: float) -> tuple[float, float]:
                return (bounds[0] * k, bounds[1] * k)

            speed = replace(
                speed,
                kp=speed.kp * g[0],
                ki=speed.ki * g[1],
                kd=speed.kd * g[2],
                kp_bounds=scaled(speed.kp_bounds, g[0]),
                ki_bounds=scaled(speed.ki_bounds, g[1]),
                kd_bounds=scaled(speed.kd_bounds, g[2]),
                learning_rates=(
                    speed.learning_rates[0] * g[0] ** 2 * lr,
                    speed.learning_rates[1] * g[1] ** 2 * lr,
                    speed.learning_rates[2] * g[2] ** 2 * lr,
                ),
                derivative_time_constant=0.0 if per_frame else speed.derivative_time_constant,
            )
        given = dict(self.values)
        if "drive_torque_max" in given:
            speed = replace(speed, drive_torque_max=float(given["drive_torque_max"]))
        if "brake_torque_max" in given:
            cap = float(given["brake_torque_max"])
            speed = replace(speed, brake_torque_max=cap)
            steering = replace(steering, brake_torque_max=cap)
        if "anti_windup" in given:
            speed = replace(speed, anti_windup=str(given["anti_windup"]))
        if "brake_gain" in given:
            steering = replace(steering, brake_gain=float(given["brake_gain"]))
        if "brake_trigger" in given:
            steering = replace(steering, brake_trigger=str(given["brake_trigger"]))
        if "creep_speed" in given:
            steering = replace(steering, creep_speed=float(given["creep_speed"]))
        if "vo_robot_radius" in given:
            planner = replace(planner, robot_radius=float(given["vo_robot_radius"]))
        if "vo_horizon" in given:
            planner = replace(planner, vo_horizon=float(given["vo_horizon"]))
        paper_ga = planner.mode == "paper" and stack.replacement is None
        if "ga_size" in given and paper_ga:
            pop, gens = (int(x) for x in str(given["ga_size"]).split("x"))
            planner = replace(planner, population=pop, generations=gens)
        if paper_ga and "repulsion_obstacles" in given:
            which = str(given["repulsion_obstacles"])
            planner = replace(
                planner,
                repulsion_range=math.inf if which == "all" else float(which),
                repulsion_measure=str(self["perception_measure"]),
            )
        if paper_ga and "safety_zero" in given:
            planner = replace(planner, safety_zero=str(given["safety_zero"]))
        if paper_ga and "safety_speed" in given:
            planner = replace(planner, safety_speed=str(given["safety_speed"]))
        reference = stack.reference
        if "reference_profile" in given:
            reference = replace(reference, profile=str(given["reference_profile"]))
        return replace(stack, speed=speed, steering=steering, planner=planner, reference=reference)

    def apply_scenario(self, scenario: Scenario) -> Scenario:
        """``scenario`` with this reading's perception, obstacle and spawn options applied."""
        if not any(OPTIONS[k].target == "scenario" for k, _ in self.values):
            return scenario
        given = dict(self.values)
        perception = scenario.perception
        if "perception_range" in given:
            perception = replace(perception, range=float(given["perception_range"]))
        if "perception_measure" in given:
            perception = replace(perception, measure=str(given["perception_measure"]))
        spawn = (
            replace(scenario.spawn, clearance=float(given["spawn_clearance"]))
            if "spawn_clearance" in given
            else scenario.spawn
        )
        groups = scenario.obstacles
        mode = self["obstacle_speeds"]
        if mode != "random":
            names = {g.name for g in groups}
            if not {"large", "small"} <= names:
                raise ReadingError(
                    f"option obstacle_speeds={mode}: scenario {scenario.name!r} has no "
                    f"obstacle groups named 'large' and 'small' (it has {sorted(names)})"
                )
            fast = "small" if mode == "large-slow" else "large"
            groups = tuple(
                replace(g, speeds=(2.0,) if g.name == fast else (1.0,))
                if g.name in ("large", "small")
                else g
                for g in groups
            )
        return replace(scenario, perception=perception, spawn=spawn, obstacles=groups)

    def plant_parameters(self) -> dict[str, float]:
        """FMU parameters this reading sets (reference plant names, FMU units)."""
        return {_PLANT_PARAMETERS[k]: float(v) for k, v in self.values if k in _PLANT_PARAMETERS}

    def plant_map(self, plant_map: str | os.PathLike[str] | None) -> str | os.PathLike[str] | None:
        """The mapping file a run with this reading uses.

        Without plant options, ``plant_map`` unchanged.  With them, a mapping
        file that sets the FMU parameters (written once into the cache
        directory, ``$GAAVOID_CACHE`` or ``~/.cache/gaavoid_cosim``, named by
        its content); a run that names its own mapping cannot take plant
        options as well.
        """
        params = self.plant_parameters()
        if not params:
            return plant_map
        if plant_map is not None:
            raise ReadingError(
                f"reading {self.spec}: its plant options ({', '.join(sorted(params))}) are set "
                f"through a generated mapping file; the run already names the mapping "
                f"{os.fspath(plant_map)}: put the parameters into that file instead"
            )
        text = "# Written by gaavoid_cosim.experiments.readings for one reading.\nversion = 2\n"
        text += "[parameters]\n" + "".join(f"{k} = {v!r}\n" for k, v in sorted(params.items()))
        digest = hashlib.sha256(text.encode()).hexdigest()[:16]
        root = Path(os.environ.get("GAAVOID_CACHE") or Path.home() / ".cache" / "gaavoid_cosim")
        path = root / "readings" / f"plant-{digest}.map.toml"
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)
        return path


def _unknown(key: str, known: Mapping[str, Any] | list[str], what: str) -> str:
    import difflib

    names = list(known)
    near = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"unknown {what} {key!r} (known: {', '.join(names)}){hint}"


def _read_file(path: Path, depth: int) -> dict[str, Any]:
    if depth > 8:
        raise ReadingError(f"reading file {path}: 'base' files nest too deeply")
    try:
        data = read_toml(path, "reading file")
    except FileNotFoundError:
        raise ReadingError(f"reading file {path} does not exist") from None
    except TomlFileError as exc:
        raise ReadingError(f"reading file {exc}") from None
    for key in data:
        if key not in ("name", "description", "base", "options"):
            raise ReadingError(
                f"reading file {path}: {_unknown(key, ['name', 'description', 'base', 'options'], 'key')}"  # noqa: E501
            )
    options = data.get("options", {})
    if not isinstance(options, Mapping):
        raise ReadingError(f"reading file {path}: [options] must be a table")
    values: dict[str, Any] = {}
    base = data.get("base")
    if base is not None:
        if not isinstance(base, str):
            raise ReadingError(f"reading file {path}: base = {base!r} must be a text")
        values.update(_items(base, path.parent, depth + 1))
    for key, value in options.items():
        if key not in OPTIONS:
            raise ReadingError(f"reading file {path}: {_unknown(key, OPTIONS, 'option')}")
        try:
            values[key] = OPTIONS[key].parse(value)
        except ReadingError as exc:
            raise ReadingError(f"reading file {path}: {exc}") from None
    return values


def _items(text: str, root: Path | None, depth: int = 0) -> dict[str, Any]:
    """The options of a comma-separated reading; a later item overrides a preset or file.

    An ``option=value`` item may set an option once per text: a second one would
    silently replace the first.
    """
    values: dict[str, Any] = {}
    given: dict[str, str] = {}
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            raise ReadingError(f"reading {text!r}: empty item")
        if "=" in item:
            key, _, value = (s.strip() for s in item.partition("="))
            if key not in OPTIONS:
                raise ReadingError(f"reading {text!r}: {_unknown(key, OPTIONS, 'option')}")
            if key in given:
                raise ReadingError(
                    f"reading {text!r}: option {key} is given twice ({given[key]}, then "
                    f"{value}); give it once"
                )
            given[key] = value
            values[key] = OPTIONS[key].parse(value)
        elif item.endswith(".toml"):
            path = Path(item)
            if root is not None and not path.is_absolute():
                path = root / path
            values.update(_read_file(path, depth))
        elif item in PRESETS:
            values.update(PRESETS[item])
        else:
            raise ReadingError(
                f"reading {text!r}: {_unknown(item, list(PRESETS), 'preset')}; give a preset, "
                "a reading file (.toml) or option=value items"
            )
    return values


def load_reading(spec: str | os.PathLike[str] | Reading | None) -> Reading:
    """The reading a text names (module doc: presets, ``.toml`` files, ``option=value``).

    Parameters
    ----------
    spec : str, path, Reading or None
        None and ``"today"`` are the default reading.

    Raises
    ------
    ReadingError
        Unknown preset or option, a value outside an option's domain, a
        missing or invalid reading file.
    """
    if spec is None:
        return Reading(name="today")
    if isinstance(spec, Reading):
        return spec
    text = os.fspath(spec)
    if not isinstance(text, str) or not text.strip():
        raise ReadingError(f"reading must be a non-empty text, got {spec!r}")
    return Reading(tuple(_items(text, None).items()), name=text)
