"""What user code hands back to the run, checked where it crosses into the stack.

Three things come back from code the project does not own: a planner's
velocity (:class:`~gaavoid_cosim.core.protocols.Planner`), a frame
controller's command (:class:`~gaavoid_cosim.core.protocols.FrameController`)
and a gym agent's action.  Each is checked for type, shape and value before
it is used, and a bad one is one :class:`BoundaryError` that names the object
at fault (its class, and its registered name when it has one), what it
returned, and what it should return:

* a **velocity** ``[vx, vy]`` (m/s) is a numpy array of shape ``(2,)`` with a
  real dtype (float or int; not bool, complex, str or object), or a list or
  tuple of two real numbers (``int``, ``float`` or numpy reals; not ``bool``);
  both finite and within :data:`MAX_PLAN_SPEED` (100 m/s, the largest speed a
  plant may report, :data:`~gaavoid_cosim.core.plausibility.MAX_SPEED`);
* a **command** is a :class:`~gaavoid_cosim.core.protocols.FrameCommand`
  whose ``inputs`` hold every contract input (``tau_fl``, ``tau_fr``,
  ``tau_rl``, ``tau_rr``, ``tau_brake``, ``delta_cmd``) and no other, each a
  finite real number, ``tau_brake >= 0``; its ``record`` maps log column
  names to real numbers (a ``bool`` is logged as 0/1; NaN means "not set").

The project's own planners and controllers on their compiled fast paths
build these values from finite floats they computed themselves and skip the
check (``PaperController._step_fast``, ``_follow_xy``); every other path
goes through it.

Numbers only: no FMI, no controllers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from numbers import Real
from typing import Any

import numpy as np

from gaavoid_cosim.core import contract
from gaavoid_cosim.core.plausibility import MAX_SPEED

__all__ = [
    "MAX_PLAN_SPEED",
    "BoundaryError",
    "checked_inputs",
    "checked_record",
    "checked_velocity",
    "describe",
    "pair_problem",
    "who",
]

#: Largest speed a planner (or an agent) may ask for, m/s.
MAX_PLAN_SPEED = MAX_SPEED

#: numpy dtype kinds of real numbers: float, signed and unsigned int.
_REAL_KINDS = frozenset("fiu")


class BoundaryError(TypeError, ValueError):
    """User code (planner, controller, agent) returned a value of the wrong type, shape or range.

    A :class:`TypeError` and a :class:`ValueError`, so that code catching
    either (as the project's runners do for bad input) catches it.
    """


def who(obj: object, name: str | None = None) -> str:
    """``ClassName (module)`` of ``obj``, with the registered ``name`` it was made from."""
    cls = type(obj)
    where = [] if cls.__module__ in ("builtins", "__main__") else [cls.__module__]
    if name:
        where.append(f"made by {name!r}")
    return f"{cls.__name__} ({', '.join(where)})" if where else cls.__name__


def describe(value: object) -> str:
    """``value`` for a message: its repr (cut at 120 characters) and its type and dtype."""
    text = repr(value)
    if len(text) > 120:
        text = text[:117] + "..."
    if isinstance(value, np.ndarray):
        return f"{text} (numpy array, dtype {value.dtype}, shape {value.shape})"
    return f"{text} ({type(value).__name__})"


def _is_real(x: object) -> bool:
    """A real number that is not a bool: int, float, numpy int or float."""
    return isinstance(x, Real) and not isinstance(x, bool | np.bool_)


def checked_velocity(value: Any, source: str, t: float, *, what: str = "planner") -> np.ndarray:
    """``value`` as a float array ``[vx, vy]`` (m/s), or a :class:`BoundaryError`.

    Parameters
    ----------
    value : object
        What the planner (or agent) returned.
    source : str
        The object at fault, for the message (:func:`who`); empty for a
        value with no author to name (an action, a script's velocity).
    t : float
        Simulated time of the frame, s.
    what : str
        The role, for the message: ``"planner"``, ``"action"``, ``"velocity"``.

    Returns
    -------
    numpy.ndarray
        Shape ``(2,)``, float64; ``value`` itself when it already is one.
    """
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (2,):
        arr = value
    else:
        arr = _as_pair(value, source, t, what)
    vx, vy = float(arr[0]), float(arr[1])
    limit = MAX_PLAN_SPEED
    if not (-limit <= vx <= limit and -limit <= vy <= limit):
        if math.isfinite(vx) and math.isfinite(vy):
            problem = (
                f"a speed of {math.hypot(vx, vy):.4g} m/s, above the {limit:g} m/s that no "
                "robot here drives (the paper's robot drives at up to 3.5 m/s)"
            )
        else:
            problem = "a value that is not finite"
        raise BoundaryError(f"{_head(what, source, value, t)}: {problem}; {_should(what)}")
    return arr


def _head(what: str, source: str, value: object, t: float) -> str:
    """``planner X returned V at t = ...`` (or ``the action V at t = ...`` with no source)."""
    if source:
        return f"{what} {source} returned {describe(value)} at t = {t:.6g} s"
    return f"the {what} {describe(value)} at t = {t:.6g} s"


def _should(what: str) -> str:
    lead = {"planner": "a planner must return", "action": "an action must be"}.get(
        what, f"the {what} must be"
    )
    return (
        f"{lead} a velocity [vx, vy] in m/s: a numpy array of two finite real "
        "floats (or a list or tuple of two real numbers)"
    )


def _as_pair(value: Any, source: str, t: float, what: str) -> np.ndarray:
    """A float64 copy of a real pair, or the error that says what is wrong with it."""
    problem = pair_problem(value)
    if problem is not None:
        raise BoundaryError(f"{_head(what, source, value, t)}: {problem}; {_should(what)}")
    return np.array(value, dtype=np.float64)


def pair_problem(value: Any) -> str | None:
    """What keeps ``value`` from being two real numbers (dtype, shape, type), or ``None``."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in _REAL_KINDS:
            return f"dtype {value.dtype} is not real numbers"
        if value.shape != (2,):
            return f"shape {value.shape} is not (2,)"
        return None
    if isinstance(value, list | tuple):
        if len(value) != 2:
            return f"{len(value)} items, not 2"
        bad = [x for x in value if not _is_real(x)]
        return f"{describe(bad[0])} is not a real number" if bad else None
    return f"a {type(value).__name__} is not a velocity"


#: What a frame command's inputs must be, said by every error about them.
_SHOULD_INPUTS = (
    f"a frame command's inputs are every contract input ({', '.join(contract.INPUTS)}; N.m, "
    "N.m, N.m, N.m, N.m >= 0, rad), each a finite real number"
)


def checked_inputs(inputs: object, source: str = "FrameCommand") -> dict[str, float]:
    """The contract inputs of a frame command as floats, or a :class:`BoundaryError`.

    Every contract input must be there, no other name, each a finite real
    number, ``tau_brake >= 0`` (N.m).
    """
    names = contract.INPUTS
    should = _SHOULD_INPUTS
    if not isinstance(inputs, Mapping):
        raise BoundaryError(f"{source}: inputs must be a dict, got {describe(inputs)}; {should}")
    missing = [n for n in names if n not in inputs]
    unknown = sorted(str(k) for k in inputs if k not in names)
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"lacks {', '.join(missing)}")
        if unknown:
            parts.append(f"has unknown inputs {', '.join(map(repr, unknown))}")
        raise BoundaryError(f"{source}: the inputs {' and '.join(parts)}; {should}")
    out: dict[str, float] = {}
    for name in names:
        value = inputs[name]
        if type(value) is not float and not _is_real(value):  # a float is the common case
            raise BoundaryError(
                f"{source}: input {name} = {describe(value)} is not a real number; {should}"
            )
        x = float(value)
        if not math.isfinite(x):
            raise BoundaryError(f"{source}: input {name} = {x!r} is not finite; {should}")
        out[name] = x
    if out["tau_brake"] < 0.0:
        raise BoundaryError(
            f"{source}: input tau_brake = {out['tau_brake']!r} N.m is negative: a brake "
            "torque is >= 0 (it only opposes motion; a negative drive torque reverses)"
        )
    return out


def checked_record(record: object, source: str = "FrameCommand") -> dict[str, float]:
    """A frame command's log values: names to real numbers (bool as 0/1, NaN for unset)."""
    if not isinstance(record, Mapping):
        raise BoundaryError(
            f"{source}: record must be a dict of log column names to numbers, got "
            f"{describe(record)}"
        )
    for name, value in record.items():
        if not isinstance(name, str):
            raise BoundaryError(f"{source}: record key {name!r} is not a column name (a str)")
        if type(value) is not float and not isinstance(value, Real):  # float: the common case
            raise BoundaryError(
                f"{source}: record {name!r} = {describe(value)} is not a real number "
                "(the log holds numbers only)"
            )
    return dict(record)
