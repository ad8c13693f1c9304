"""Planner names: one registry for the CLI's ``--planner``, run configs, sweeps and the benchmark.

A name is either a mode of the paper's GA (its candidate evaluator:
``"paper"``, ``"rollout"``, or one added with
:func:`~gaavoid_cosim.controllers.planner.register_evaluator`) or a planner
that replaces the GA altogether: the built-in peers ``"orca"``, ``"dwa"``
and ``"straight"``, or one added with :func:`register_planner`.

Registration is per process.  Three ways make a planner known wherever it is
needed, worker processes and the command line included:

* **an import path** ``"package.module:factory"`` as the planner name: the
  module is imported and ``factory`` registered under that name the first time
  the name is used, in whichever process uses it (``gaavoid run --planner
  mypkg.planners:make_straight``; a sweep grid's ``planner`` axis);
* **an entry point** in the group ``gaavoid_cosim.planners`` of an installed
  distribution (``[project.entry-points."gaavoid_cosim.planners"]
  mine = "mypkg.planners:make_straight"`` in its pyproject.toml): the name
  ``mine`` is then known in every process;
* :func:`register_planner` at the top level of an importable module, or of a
  script outside its ``if __name__ == "__main__":`` block, so that each worker
  registers the name again when it imports the code.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Protocol

from gaavoid_cosim.controllers.planner import planner_modes

if TYPE_CHECKING:
    from gaavoid_cosim.controllers.planner import PlannerConfig
    from gaavoid_cosim.controllers.reference import ReferenceConfig
    from gaavoid_cosim.controllers.speed import SpeedConfig
    from gaavoid_cosim.controllers.steering import SteeringConfig
    from gaavoid_cosim.core.kinematics import Kinematics
    from gaavoid_cosim.core.protocols import Planner

__all__ = [
    "ENTRY_POINT_GROUP",
    "PlannerFactory",
    "PlannerFactoryError",
    "StackSettings",
    "UnknownPlannerError",
    "check_name",
    "is_ga_mode",
    "make_registered",
    "planner_names",
    "register_planner",
    "unregister_planner",
]


class StackSettings(Protocol):
    """What a planner factory is given: the run's stack settings.

    :class:`~gaavoid_cosim.controllers.stack.StackConfig` is one (the stack
    builds on this registry, so the registry names the settings through this
    protocol rather than the class).
    """

    @property
    def planner(self) -> PlannerConfig:
        """The GA's settings (``v_max`` in m/s, the robot radius in m, ...)."""
        ...

    @property
    def reference(self) -> ReferenceConfig:
        """The reference filter's settings (its period ``M``, frames)."""
        ...

    @property
    def speed(self) -> SpeedConfig:
        """The speed controller's settings (``sample_time``: the frame period, s)."""
        ...

    @property
    def steering(self) -> SteeringConfig:
        """The steering controller's settings."""
        ...

    @property
    def kinematics(self) -> Kinematics:
        """How steering turns the plant."""
        ...


#: ``factory(stack_config) -> planner``: builds a fresh planner for one run.
PlannerFactory = Callable[[StackSettings], "Planner"]


class UnknownPlannerError(ValueError):
    """A planner name that is not registered; the message lists the known ones."""


class PlannerFactoryError(ValueError):
    """A planner factory that cannot be called with a StackConfig or returns no planner."""


def _orca(stack: StackSettings) -> Planner:
    from gaavoid_cosim.controllers.peers import make_peer

    return make_peer("orca", stack.planner, frame_period=stack.speed.sample_time)


def _dwa(stack: StackSettings) -> Planner:
    from gaavoid_cosim.controllers.peers import make_peer

    return make_peer(
        "dwa",
        stack.planner,
        frame_period=stack.speed.sample_time,
        reference_period=stack.reference.period,
    )


def _straight(stack: StackSettings) -> Planner:
    from gaavoid_cosim.controllers.peers import make_peer

    return make_peer("straight", stack.planner, frame_period=stack.speed.sample_time)


#: Planners that replace the GA, by name (the peers first).
_FACTORIES: dict[str, PlannerFactory] = {"orca": _orca, "straight": _straight, "dwa": _dwa}
_BUILTIN = frozenset(_FACTORIES)


#: Entry-point group of planners that installed distributions provide.
ENTRY_POINT_GROUP = "gaavoid_cosim.planners"
_entry_points_loaded = False


def _load_entry_points() -> None:
    """Register the planners that installed distributions declare (once per process)."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _FACTORIES and ep.name not in planner_modes():
            _FACTORIES[ep.name] = _deferred(ep.value, ep.load)


def _deferred(spec: str, load: Callable[[], object]) -> PlannerFactory:
    """A factory that imports its target on first call and checks that it is callable."""

    def factory(stack: StackSettings) -> Planner:
        target = load()
        if not callable(target):
            raise UnknownPlannerError(f"planner {spec!r} names {target!r}, which is not callable")
        return target(stack)

    return factory


def _import_path(name: str) -> PlannerFactory:
    """The factory an import path ``"package.module:attribute"`` names; imported now."""
    module_name, _, attribute = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UnknownPlannerError(
            f"planner {name!r}: cannot import module {module_name!r} ({exc})"
        ) from None
    target: object = module
    for part in attribute.split("."):
        target = getattr(target, part, None)
        if target is None:
            raise UnknownPlannerError(
                f"planner {name!r}: module {module_name!r} has no attribute {attribute!r}"
            )
    if not callable(target):
        raise UnknownPlannerError(f"planner {name!r} names {target!r}, which is not callable")
    return target


def planner_names() -> tuple[str, ...]:
    """Every planner name known in this process: the GA's modes, then the others."""
    _load_entry_points()
    return (*planner_modes(), *_FACTORIES)


def is_ga_mode(name: str) -> bool:
    """True when ``name`` is a mode of the GA planner (an evaluator), not a replacement."""
    return name in planner_modes()


def check_name(name: object) -> str:
    """``name`` if it is a known planner, else :class:`UnknownPlannerError` listing the known.

    An import path ``"package.module:factory"`` not seen before is imported and
    registered here.
    """
    if isinstance(name, str) and name not in planner_names() and ":" in name:
        _FACTORIES[name] = _import_path(name)
    if not isinstance(name, str) or name not in planner_names():
        raise UnknownPlannerError(
            f"unknown planner {name!r}; known: {', '.join(planner_names())} "
            "(add one with gaavoid_cosim.register_planner, an entry point in the group "
            f"{ENTRY_POINT_GROUP!r}, or name it as 'package.module:factory')"
        )
    return name


def register_planner(name: str, factory: PlannerFactory, *, replace: bool = False) -> None:
    """Make ``name`` a planner everywhere a planner name is accepted.

    Parameters
    ----------
    name : str
        The new name: a non-empty identifier-like string (letters, digits,
        ``-``, ``_``).
    factory : callable
        ``factory(stack_config) -> planner``, called once per run with the
        run's :class:`~gaavoid_cosim.controllers.stack.StackConfig` (its
        ``planner.v_max`` in m/s, ``speed.sample_time`` in s, ...; typed as
        :class:`StackSettings`); the planner
        satisfies :class:`~gaavoid_cosim.core.protocols.Planner`.
    replace : bool
        Allow replacing a name registered before (never a built-in one).

    Raises
    ------
    ValueError
        For a bad name, a factory that is not callable, or a name already taken.
    """
    if (
        not isinstance(name, str)
        or not name
        or not name.replace("-", "").replace("_", "").isalnum()
    ):
        raise ValueError(f"planner name must be letters, digits, '-' or '_', got {name!r}")
    if not callable(factory):
        raise ValueError(f"planner factory for {name!r} must be callable, got {factory!r}")
    if name in planner_modes() or name in _BUILTIN:
        raise ValueError(f"planner name {name!r} is built in; choose another")
    if name in _FACTORIES and not replace:
        raise ValueError(f"planner {name!r} is already registered (pass replace=True)")
    _FACTORIES[name] = factory


def unregister_planner(name: str) -> None:
    """Remove a name added with :func:`register_planner` (built-in names stay)."""
    if name in _BUILTIN:
        raise ValueError(f"planner {name!r} is built in and cannot be removed")
    _FACTORIES.pop(name, None)


def make_registered(name: str, stack: StackSettings) -> Planner:
    """A fresh planner of the non-GA planner ``name`` for a run with ``stack``."""
    check_name(name)
    if is_ga_mode(name):
        raise ValueError(f"{name!r} is a GA mode, built by the stack itself")
    factory = _FACTORIES[name]
    what = getattr(factory, "__qualname__", None) or repr(factory)
    try:
        planner = factory(stack)
    except TypeError as exc:
        # A callable that does not take one StackConfig (an import path naming the
        # wrong function, e.g. os:system) fails here; its own faults keep their type.
        if exc.__traceback__ is not None and exc.__traceback__.tb_next is None:
            raise PlannerFactoryError(
                f"planner {name!r}: its factory {what} cannot be called as "
                f"factory(stack_config) ({exc}); a planner factory takes the run's StackConfig "
                "and returns a planner with reset(seed) and step(t, inputs)"
            ) from None
        raise
    missing = [m for m in ("reset", "step") if not callable(getattr(planner, m, None))]
    if missing:
        raise PlannerFactoryError(
            f"planner {name!r}: its factory {what} returned {_short(planner)}, which has no "
            f"{' and no '.join(m + '()' for m in missing)}; a planner factory returns a "
            "planner with reset(seed) and step(t, inputs)"
        )
    return planner


def _short(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"
