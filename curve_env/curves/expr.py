"""Safe expressions in x and y: an `ast` allow-list compiled to a numpy closure (never eval).

Allowed: numbers, the names x, y and pi, the operators + - * / ** and unary -/+, and calls to
abs, sqrt, sin, cos, exp, min, max. Anything else raises `CurveError` naming the offending node,
as do more than MAX_OPERATIONS operations, numbers beyond MAX_LITERAL and exponents beyond
MAX_EXPONENT that do not depend on x or y.
"""

from __future__ import annotations

import ast
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from curve_env.curves.validate import CurveError, shown

MAX_LENGTH = 10_000
"""longest accepted expression [characters]"""
MAX_LITERAL = 1e12
"""largest accepted |number| written in an expression"""
MAX_OPERATIONS = 200
"""most operators and calls in an expression: an implicit curve evaluates it on up to 4e6 grid
points, each operation costing about 10 ms there"""
MAX_EXPONENT = 100.0
"""largest accepted |exponent| of ** when the exponent does not depend on x or y"""

Fn = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]

_BINARY = {
    ast.Add: np.add,
    ast.Sub: np.subtract,
    ast.Mult: np.multiply,
    ast.Div: np.divide,
    ast.Pow: np.power,
}
_UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}
_CALLS: dict[str, tuple[Callable, int]] = {
    "abs": (np.abs, 1),
    "sqrt": (np.sqrt, 1),
    "sin": (np.sin, 1),
    "cos": (np.cos, 1),
    "exp": (np.exp, 1),
    "min": (np.minimum, 2),
    "max": (np.maximum, 2),
}
"""name -> (numpy function, least number of arguments; min/max reduce over more)"""
_CONSTANTS = {"pi": np.pi}


def compile_expression(text: str, where: str = "expression") -> Fn:
    """Compile `text`, an expression in x and y, to f(x, y) over numpy arrays (broadcasting);
    `f.operations` counts its operators and calls (the cost of one evaluation)."""
    if not isinstance(text, str):
        raise CurveError(f"{where}: expected a string, got {type(text).__name__}")
    if not text.strip():
        raise CurveError(f"{where}: the expression is empty")
    if len(text) > MAX_LENGTH:
        raise CurveError(
            f"{where}: the expression is {len(text)} characters, more than {MAX_LENGTH}"
        )
    try:
        tree = ast.parse(text.strip(), mode="eval")
        n_ops = sum(isinstance(n, (ast.BinOp, ast.UnaryOp, ast.Call)) for n in ast.walk(tree))
        if n_ops > MAX_OPERATIONS:
            raise CurveError(
                f"{where}: the expression has {n_ops} operations, more than {MAX_OPERATIONS}"
            )
        fn = _compile(tree.body, where)
    except SyntaxError as exc:
        raise CurveError(f"{where}: syntax error at column {exc.offset}: {exc.msg}") from exc
    except (RecursionError, MemoryError) as exc:
        raise CurveError(f"{where}: the expression is nested too deeply") from exc
    if not _uses_xy(tree):
        raise CurveError(f"{where}: the expression uses neither x nor y")

    def f(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        with np.errstate(all="ignore"):
            return np.broadcast_to(fn(x, y), np.broadcast_shapes(x.shape, y.shape)).astype(
                np.float64
            )

    f.operations = n_ops  # type: ignore[attr-defined]
    return f


def _uses_xy(tree: ast.AST) -> bool:
    return any(isinstance(n, ast.Name) and n.id in ("x", "y") for n in ast.walk(tree))


def _reject(node: ast.AST, where: str, why: str) -> CurveError:
    col = getattr(node, "col_offset", None)
    at = "" if col is None else f" at column {col + 1}"
    return CurveError(f"{where}: {type(node).__name__} node{at} is not allowed: {why}")


def _compile(node: ast.AST, where: str) -> Fn:
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _reject(node, where, f"constant {shown(value)} is not a real number")
        if isinstance(value, int) and value.bit_length() > 64 or abs(value) > MAX_LITERAL:
            raise _reject(node, where, f"constant {shown(value)} exceeds {MAX_LITERAL:g}")
        c = float(value)
        return lambda x, y: c
    if isinstance(node, ast.Name):
        if node.id == "x":
            return lambda x, y: x
        if node.id == "y":
            return lambda x, y: y
        if node.id in _CONSTANTS:
            c = _CONSTANTS[node.id]
            return lambda x, y: c
        raise _reject(node, where, f"unknown name {node.id!r} (only x, y, pi)")
    if isinstance(node, ast.BinOp):
        op = _BINARY.get(type(node.op))
        if op is None:
            raise _reject(node, where, f"operator {type(node.op).__name__} (only + - * / **)")
        left, right = _compile(node.left, where), _compile(node.right, where)
        if op is np.power and not _uses_xy(node.right):
            with np.errstate(all="ignore"):
                p = float(right(0.0, 0.0))  # constant float arithmetic: bounded time
            if not abs(p) <= MAX_EXPONENT:
                raise _reject(node, where, f"exponent {p:g} is beyond +-{MAX_EXPONENT:g}")
        return lambda x, y: op(left(x, y), right(x, y))
    if isinstance(node, ast.UnaryOp):
        op = _UNARY.get(type(node.op))
        if op is None:
            raise _reject(node, where, f"operator {type(node.op).__name__} (only unary - and +)")
        operand = _compile(node.operand, where)
        return lambda x, y: op(operand(x, y))
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in _CALLS:
            called = node.func.id if isinstance(node.func, ast.Name) else type(node.func).__name__
            raise _reject(node, where, f"call of {called!r} (only {', '.join(_CALLS)})")
        if node.keywords:
            raise _reject(node, where, "keyword arguments")
        fn, least = _CALLS[node.func.id]
        n = len(node.args)
        if n < least or (least == 1 and n != 1):
            raise _reject(
                node,
                where,
                f"{node.func.id}() takes {'1' if least == 1 else '2 or more'} arguments, got {n}",
            )
        args = [_compile(a, where) for a in node.args]
        if least == 1:
            (arg,) = args
            return lambda x, y: fn(arg(x, y))

        def reduce(x: NDArray, y: NDArray) -> NDArray:
            out = args[0](x, y)
            for a in args[1:]:
                out = fn(out, a(x, y))
            return out

        return reduce
    raise _reject(
        node, where, "only numbers, x, y, pi, + - * / **, and calls of " + ", ".join(_CALLS)
    )
