"""What the interval engines raise: an operation without a sound interval rule (at compile
time), and a box outside an operation's domain (at evaluation time). A sound level that meets
either is ``inconclusive``, never ``holds``
(:data:`stmpc_verify.offline.sound.bnb.INCONCLUSIVE_ERRORS`)."""

from __future__ import annotations

import casadi as ca


class UnsupportedOperationError(NotImplementedError):
    """The function uses an operation without a sound interval rule in this evaluator."""


class IntervalDomainError(ArithmeticError):
    """A box leaves the domain of an operation (the function is NaN somewhere on it)."""


_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def op_name(code: int) -> str:
    """The CasADi name of an operation code (``"OP_SIN"``)."""
    return _OP_NAMES.get(code, f"opcode {code}")
