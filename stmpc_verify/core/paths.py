"""Planar reference paths ``p_d(t) = [x_d(t), y_d(t)]`` as CasADi expressions.

Built-in kinds (docs/math.md §7): ``sine`` (Case I), ``figure-eight`` (Case II, with the sign
option), ``line``, ``circle``; and ``expr``: user expressions in ``t`` parsed by a small
whitelisting parser over Python's :mod:`ast` (never ``eval``).
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping

import casadi as ca

from stmpc_verify.core.errors import ScenarioError

_FUNCS: dict[str, Callable[[ca.SX], ca.SX]] = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "tanh": ca.tanh, "sinh": ca.sinh, "cosh": ca.cosh, "atan": ca.atan,
    "asin": ca.asin, "acos": ca.acos, "abs": ca.fabs,
}
_CONSTS = {"pi": math.pi, "e": math.e}
_BINOPS = {
    ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a**b,
}


def parse_expression(text: str, t: ca.SX, params: Mapping[str, float] | None = None,
                     where: str = "trajectory.x") -> ca.SX:
    """Parse an arithmetic expression in ``t`` into a CasADi ``SX``.

    Allowed: numbers, ``t``, ``pi``, ``e``, names from ``params``, ``+ - * / **``, unary
    ``+ -``, and calls to ``sin cos tan exp log sqrt tanh sinh cosh atan asin acos abs``.
    Anything else raises :class:`ScenarioError` naming ``where``.
    """
    params = dict(params or {})
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ScenarioError(where, f"cannot parse expression {text!r}: {exc.msg}") from None

    def ev(node: ast.AST) -> ca.SX | float:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id == "t":
                return t
            if node.id in params:
                return float(params[node.id])
            if node.id in _CONSTS:
                return _CONSTS[node.id]
            raise ScenarioError(where, f"unknown name {node.id!r} in {text!r}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return _BINOPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            val = ev(node.operand)
            return -val if isinstance(node.op, ast.USub) else val
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in _FUNCS and len(node.args) == 1 and not node.keywords:
            return _FUNCS[node.func.id](ev(node.args[0]))
        raise ScenarioError(where, f"unsupported syntax {ast.dump(node)[:40]}... in {text!r} "
                            "(allowed: numbers, t, + - * / **, and elementary functions)")

    out = ev(tree)
    return out if isinstance(out, ca.SX) else ca.SX(out)


def builtin_path(kind: str, t: ca.SX, params: Mapping[str, float]) -> ca.SX:
    """A built-in path as a 2x1 ``SX`` in ``t``.

    * ``sine``: ``x = b t``, ``y = a sin(b t)`` (Case I: ``a = 2, b = 0.28``).
    * ``figure-eight``: ``x = sign * A sin(w1 t)``, ``y = B sin(w2 t)``
      (Case II: ``A = B = 1, w1 = 0.5, w2 = 0.25``; ``sign = -1`` is Shen's variant).
    * ``line``: ``x = x0 + vx t``, ``y = y0 + vy t``.
    * ``circle``: ``x = cx + R sin(w t)``, ``y = cy - R cos(w t)`` (counter-clockwise).
    """
    g = dict(params)

    def get(name: str, default: float) -> float:
        return float(g.get(name, default))

    if kind == "sine":
        a, b = get("a", 2.0), get("b", 0.28)
        return ca.vertcat(b * t, a * ca.sin(b * t))
    if kind == "figure-eight":
        A, B = get("A", 1.0), get("B", 1.0)
        w1, w2, sign = get("w1", 0.5), get("w2", 0.25), get("sign", 1.0)
        if sign not in (1.0, -1.0):
            raise ScenarioError("trajectory.params.sign", "must be +1 or -1")
        return ca.vertcat(sign * A * ca.sin(w1 * t), B * ca.sin(w2 * t))
    if kind == "line":
        return ca.vertcat(get("x0", 0.0) + get("vx", 0.5) * t, get("y0", 0.0) + get("vy", 0.0) * t)
    if kind == "circle":
        R, w = get("radius", 2.0), get("omega", 0.2)
        cx, cy = get("cx", 0.0), get("cy", 0.0)
        return ca.vertcat(cx + R * ca.sin(w * t), cy - R * ca.cos(w * t))
    raise ScenarioError("trajectory.kind", f"unknown path kind {kind!r}")


BUILTIN_PATH_KINDS = ("sine", "figure-eight", "line", "circle", "expr")
BUILTIN_PATH_PARAMS: dict[str, tuple[str, ...]] = {
    "sine": ("a", "b"),
    "figure-eight": ("A", "B", "w1", "w2", "sign"),
    "line": ("x0", "y0", "vx", "vy"),
    "circle": ("radius", "omega", "cx", "cy"),
}
