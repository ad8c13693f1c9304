"""Planner names: one registry for the CLI's ``--planner``, run configs, sweeps and the benchmark.

A name is either a mode of the paper's GA (its candidate evaluator:
``"paper"``, ``"rollout"``, or one added with
:func:`~gaavoid_cosim.controllers.planner.register_evaluator`) or a planner
that replaces the GA altogether: the built-in peers ``"orca"`` and
``"straight"``, or one added with :func:`register_planner`.

Registration is per process.  For sweeps that run in worker processes,
register at the top level of an importable module (or of the script, outside
its ``if __name__ == "__main__":`` block), so that each worker registers the
name again when it imports the code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from gaavoid_cosim.controllers.planner import planner_modes

if TYPE_CHECKING:
    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.core.protocols import Planner

__all__ = [
    "PlannerFactory",
    "UnknownPlannerError",
    "check_name",
    "is_ga_mode",
    "make_registered",
    "planner_names",
    "register_planner",
    "unregister_planner",
]

#: ``factory(stack_config) -> planner``: builds a fresh planner for one run.
PlannerFactory = Callable[["StackConfig"], "Planner"]


class UnknownPlannerError(ValueError):
    """A planner name that is not registered; the message lists the known ones."""


def _orca(stack: StackConfig) -> Planner:
    from gaavoid_cosim.controllers.peers import make_peer

    return make_peer("orca", stack.planner, frame_period=stack.speed.sample_time)


def _straight(stack: StackConfig) -> Planner:
    from gaavoid_cosim.controllers.peers import make_peer

    return make_peer("straight", stack.planner, frame_period=stack.speed.sample_time)


#: Planners that replace the GA, by name (the peers first).
_FACTORIES: dict[str, PlannerFactory] = {"orca": _orca, "straight": _straight}
_BUILTIN = frozenset(_FACTORIES)


def planner_names() -> tuple[str, ...]:
    """Every planner name known in this process: the GA's modes, then the others."""
    return (*planner_modes(), *_FACTORIES)


def is_ga_mode(name: str) -> bool:
    """True when ``name`` is a mode of the GA planner (an evaluator), not a replacement."""
    return name in planner_modes()


def check_name(name: object) -> str:
    """``name`` if it is a known planner, else :class:`UnknownPlannerError` listing the known."""
    if not isinstance(name, str) or name not in planner_names():
        raise UnknownPlannerError(
            f"unknown planner {name!r}; known: {', '.join(planner_names())} "
            "(add one with gaavoid_cosim.register_planner)"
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
        ``planner.v_max`` in m/s, ``speed.sample_time`` in s, ...); the planner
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


def make_registered(name: str, stack: StackConfig) -> Planner:
    """A fresh planner of the non-GA planner ``name`` for a run with ``stack``."""
    check_name(name)
    if is_ga_mode(name):
        raise ValueError(f"{name!r} is a GA mode, built by the stack itself")
    return _FACTORIES[name](stack)
