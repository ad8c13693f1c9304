"""Arithmetic expressions over FMU variables, parsed safely (no ``eval``).

A mapping file may define a contract output as an expression over the FMU's
own variables, e.g. ``course = { expr = "yaw + slip" }`` or
``v = { expr = "hypot(vx, vy)" }``.  The text is parsed with :mod:`ast` and
accepted only if every node is on a short whitelist:

* numbers (``int`` / ``float`` literals), the constants ``pi``, ``e``, ``tau``;
* names of FMU variables (Python identifiers);
* ``+ - * / ** %`` and unary ``+ -``;
* calls of :data:`FUNCTIONS` (positional arguments, fixed arity): ``sin cos
  tan asin acos atan atan2 sinh cosh tanh exp log sqrt hypot abs min max
  floor ceil sign clip wrap``.

Nothing else (attributes, subscripts, comparisons, lambdas, keywords,
strings) is allowed.  The accepted tree is compiled into nested Python
closures; evaluating it never runs code from the file.  A value that cannot be
computed (division by zero, ``log`` of a negative number, overflow) comes out
as NaN, which the plant adapter reports as a non-finite output naming the
expression.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

__all__ = ["CONSTANTS", "FUNCTIONS", "Expression", "ExpressionError", "parse_expression"]

#: Longest expression text accepted, characters.
MAX_LENGTH = 1000

#: Most syntax-tree nodes accepted.
MAX_NODES = 400


def _sign(x: float) -> float:
    return math.copysign(1.0, x) if x != 0.0 else 0.0


def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


#: Functions an expression may call: name -> (function, number of arguments).
FUNCTIONS: dict[str, tuple[Callable[..., float], int]] = {
    "sin": (math.sin, 1),
    "cos": (math.cos, 1),
    "tan": (math.tan, 1),
    "asin": (math.asin, 1),
    "acos": (math.acos, 1),
    "atan": (math.atan, 1),
    "atan2": (math.atan2, 2),
    "sinh": (math.sinh, 1),
    "cosh": (math.cosh, 1),
    "tanh": (math.tanh, 1),
    "exp": (math.exp, 1),
    "log": (math.log, 1),
    "sqrt": (math.sqrt, 1),
    "hypot": (math.hypot, 2),
    "abs": (abs, 1),
    "min": (min, 2),
    "max": (max, 2),
    "floor": (math.floor, 1),
    "ceil": (math.ceil, 1),
    "sign": (_sign, 1),
    "clip": (_clip, 3),
    "wrap": (_wrap, 1),
}

#: Named constants an expression may use.
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e, "tau": 2.0 * math.pi}

_BINARY: dict[type, Callable[[float, float], float]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
    ast.Mod: lambda a, b: math.fmod(a, b),
}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.Mod: "%"}


class ExpressionError(ValueError):
    """An expression is not valid; the message says what is not allowed and where."""


Evaluator = Callable[[Mapping[str, float]], float]


@dataclass(frozen=True)
class Expression:
    """A parsed, whitelisted expression.

    Attributes
    ----------
    text : str
        The source text.
    names : tuple of str
        FMU variables it reads, in order of first use.
    """

    text: str
    names: tuple[str, ...]
    _fn: Evaluator = field(repr=False, compare=False)

    def __reduce__(self) -> tuple[Callable[[str], Expression], tuple[str]]:
        """Pickled as its text (the compiled closures are rebuilt by parsing it again)."""
        return parse_expression, (self.text,)

    def __call__(self, values: Mapping[str, float]) -> float:
        """The value for these variable values (NaN when it cannot be computed)."""
        try:
            out = float(self._fn(values))
        except (ArithmeticError, ValueError):
            return math.nan
        return out


def parse_expression(text: str) -> Expression:
    """Parse and compile an expression (see the module docstring for what is allowed).

    Parameters
    ----------
    text : str
        E.g. ``"yaw + atan(0.5 * tan(steer))"``.

    Returns
    -------
    Expression

    Raises
    ------
    ExpressionError
        Empty, too long, not Python syntax, or a construct that is not on the
        whitelist (the message names it).
    """
    if not isinstance(text, str) or not text.strip():
        raise ExpressionError(f"must be a non-empty expression, got {text!r}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"is {len(text)} characters long; at most {MAX_LENGTH} are allowed")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"is not a valid expression: {text!r} ({exc.msg})") from None
    count = sum(1 for _ in ast.walk(tree))
    if count > MAX_NODES:
        raise ExpressionError(f"has {count} terms; at most {MAX_NODES} are allowed")
    names: list[str] = []
    fn = _compile(tree.body, text, names)
    return Expression(text.strip(), tuple(names), fn)


def _compile(node: ast.AST, text: str, names: list[str]) -> Evaluator:
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ExpressionError(f"{text!r}: only numbers are allowed as literals, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ExpressionError(f"{text!r}: the literal {value!r} is not finite")
        return lambda v: number
    if isinstance(node, ast.Name):
        name = node.id
        if name in CONSTANTS:
            constant = CONSTANTS[name]
            return lambda v: constant
        if name in FUNCTIONS:
            raise ExpressionError(f"{text!r}: {name!r} is a function; call it, e.g. {name}(x)")
        if name not in names:
            names.append(name)
        return lambda v: v[name]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        inner = _compile(node.operand, text, names)
        if isinstance(node.op, ast.USub):
            return lambda v: -inner(v)
        return inner
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        op = _BINARY[type(node.op)]
        left = _compile(node.left, text, names)
        right = _compile(node.right, text, names)
        return lambda v: op(left(v), right(v))
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = ast.unparse(node.func)
            known = ", ".join(sorted(FUNCTIONS))
            raise ExpressionError(f"{text!r}: {what!r} is not an allowed function ({known})")
        name = node.func.id
        function, arity = FUNCTIONS[name]
        if node.keywords:
            raise ExpressionError(f"{text!r}: {name}() takes no keyword arguments")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise ExpressionError(f"{text!r}: {name}() takes no *arguments")
        if len(node.args) != arity:
            raise ExpressionError(
                f"{text!r}: {name}() takes {arity} argument{'s' if arity != 1 else ''}, "
                f"got {len(node.args)}"
            )
        args = [_compile(a, text, names) for a in node.args]
        if arity == 1:
            (a0,) = args
            return lambda v: function(a0(v))
        if arity == 2:
            a0, a1 = args
            return lambda v: function(a0(v), a1(v))
        return lambda v: function(*(a(v) for a in args))
    if isinstance(node, ast.BinOp):
        raise ExpressionError(
            f"{text!r}: the operator {type(node.op).__name__} is not allowed "
            f"(allowed: {' '.join(_SYMBOL.values())})"
        )
    raise ExpressionError(
        f"{text!r}: {type(node).__name__} ({ast.unparse(node)!r}) is not allowed; "
        "use numbers, variable names, + - * / ** % and the listed functions"
    )
