"""Sound interval enclosures of CasADi ``SX`` functions (sound Lipschitz bounds;
docs/math.md §6.4).

The algorithm of an ``SX`` :class:`casadi.Function` (its list of scalar instructions:
``f.instruction_id(k)``, ``f.instruction_input(k)``, ``f.instruction_output(k)``,
``f.instruction_constant(k)``) is compiled once per function into a small program and then
evaluated instruction by instruction with :mod:`mpmath.iv`, mpmath's outward-rounded interval
arithmetic.  Every operation of the program is an :mod:`mpmath.iv` operation, except three that
mpmath does not provide for intervals and that are exact case analyses on the (exactly
representable) endpoints: ``sign``, ``fmin``, ``fmax``; and compositions of :mod:`mpmath.iv`
operations: ``atan(y) = atan2(y, 1)`` (the same function for every real ``y``),
``expm1(a) = exp(a) - 1``, ``log1p(a) = log(1 + a)``, ``hypot(a, b) = sqrt(a^2 + b^2)``.
``atan2`` on a box that touches its branch cut (``y`` containing 0, ``x < 0`` possible) is
``[-pi, pi]`` (floating point returns ``-pi`` for ``y = -0.0``).

Semantics at poles: a division by an interval that touches 0 is enclosed by mpmath's rule for
the real function on its domain (e.g. ``1/[0, 1] = [1, inf]``); the floating-point value at an
exact signed zero (``1/-0.0 = -inf``) is not included.  Such enclosures are unbounded anyway, so
every bound built on them is ``inf``.

:meth:`IntervalProgram.enclose_with_continuity` also reports which outputs are continuous on the
box (no ``sign`` / ``atan2`` reaching its jump), as mean-value forms need.

Guarantees
----------
For box inputs ``lo <= x <= hi`` the returned ``[L, U]`` satisfy ``L <= f(x) <= U`` for every
``x`` in the box (every output entry, including structural zeros which are exactly ``0``).
An operation without a sound rule raises :class:`UnsupportedOperationError` when the function
is compiled; a box that leaves an operation's domain (``sqrt`` or ``log`` of a possibly
negative number, a complex power) raises :class:`IntervalDomainError`.  No enclosure is ever
guessed.  Endpoints are converted back to ``float`` rounded outward (floor / ceiling).

Size: over 400 lines because it is one interpreter: the operation table and its compiler
belong together, and every rule is a few lines next to its neighbours.
"""

from __future__ import annotations

import operator
import weakref
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np
from mpmath import iv, libmp

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.offline.sound.errors import IntervalDomainError, UnsupportedOperationError
from stmpc_verify.offline.sound.errors import op_name as _op_name

__all__ = [
    "IntervalDomainError",
    "IntervalProgram",
    "UnsupportedOperationError",
    "compile_interval",
    "interval_eval",
    "interval_eval_many",
]


# -- elementary rules (all mpmath.iv, except the documented exact case analyses) -----------

def _real(v, what: str):  # noqa: ANN001,ANN202 - mpmath interval types
    if type(v).__name__ != "ivmpf":
        raise IntervalDomainError(f"{what}: result is complex on part of the box")
    return v


def _sqrt(a):  # noqa: ANN001,ANN202
    try:
        return iv.sqrt(a)
    except (ValueError, libmp.ComplexResult) as exc:
        raise IntervalDomainError(f"sqrt of the interval {a} (negative part): {exc}") from None


def _log(a):  # noqa: ANN001,ANN202
    try:
        return iv.log(a)
    except (ValueError, libmp.ComplexResult) as exc:
        raise IntervalDomainError(f"log of the interval {a} (non-positive part): {exc}") from None


def _log1p(a):  # noqa: ANN001,ANN202
    # log(1 + a) with outward-rounded steps (mpmath's own log1p uses an unrounded series for
    # tiny arguments, so it is not used here).
    return _log(_ONE + a)


def _expm1(a):  # noqa: ANN001,ANN202
    # exp(a) - 1 with outward-rounded steps (mpmath's expm1 truncates a series for tiny a).
    return iv.exp(a) - _ONE


def _pow(a, b):  # noqa: ANN001,ANN202
    if b.a == b.b and float(b.a) == int(float(b.a)):
        b = int(float(b.a))  # integer exponent: mpmath's exact integer-power rule
    try:
        return _real(a**b, "pow")
    except (ValueError, ZeroDivisionError, libmp.ComplexResult) as exc:
        raise IntervalDomainError(f"pow of {a} ** {b}: {exc}") from None


def _sign(a):  # noqa: ANN001,ANN202
    # Exact case analysis on the endpoints (CasADi: sign(0) = 0).
    if a.a > 0:
        return iv.mpf(1)
    if a.b < 0:
        return iv.mpf(-1)
    lo = 0 if a.a == 0 else -1
    hi = 0 if a.b == 0 else 1
    return iv.mpf([lo, hi])


def _fmin(a, b):  # noqa: ANN001,ANN202
    lo = a.a if a.a <= b.a else b.a
    hi = a.b if a.b <= b.b else b.b
    return iv.mpf([lo, hi])


def _fmax(a, b):  # noqa: ANN001,ANN202
    lo = a.a if a.a >= b.a else b.a
    hi = a.b if a.b >= b.b else b.b
    return iv.mpf([lo, hi])


_ONE = iv.mpf(1)
_PI_PM = iv.mpf([-iv.pi.b, iv.pi.b])  # [-pi, pi], rounded outward
_TWO = iv.mpf(2)

_UNARY: dict[int, Callable] = {
    ca.OP_NEG: operator.neg,
    ca.OP_SQ: lambda a: a**2,
    ca.OP_TWICE: lambda a: _TWO * a,
    ca.OP_INV: lambda a: _ONE / a,
    ca.OP_SQRT: _sqrt,
    ca.OP_SIN: iv.sin,
    ca.OP_COS: iv.cos,
    ca.OP_TAN: iv.tan,
    ca.OP_EXP: iv.exp,
    ca.OP_EXPM1: _expm1,
    ca.OP_LOG: _log,
    ca.OP_LOG1P: _log1p,
    ca.OP_FABS: iv.fabs,
    ca.OP_SIGN: _sign,
    ca.OP_ATAN: lambda a: iv.atan2(a, _ONE),
    ca.OP_ASSIGN: lambda a: a,
}

_BINARY: dict[int, Callable] = {
    ca.OP_ADD: operator.add,
    ca.OP_SUB: operator.sub,
    ca.OP_MUL: operator.mul,
    ca.OP_DIV: operator.truediv,
    ca.OP_POW: _pow,
    ca.OP_CONSTPOW: _pow,
    ca.OP_ATAN2: iv.atan2,
    ca.OP_FMIN: _fmin,
    ca.OP_FMAX: _fmax,
    ca.OP_HYPOT: lambda a, b: _sqrt(a**2 + b**2),
}

_K_INPUT, _K_OUTPUT, _K_CONST, _K_UNARY, _K_BINARY, _K_SIGN, _K_ATAN2 = range(7)

#: Operations with a jump: ``sign`` at 0, ``atan2`` on its branch cut (``y = 0, x < 0``).
_DISCONTINUOUS = {ca.OP_SIGN: _K_SIGN, ca.OP_ATAN2: _K_ATAN2}


class IntervalProgram:
    """The compiled instruction list of an ``SX`` function, evaluated in interval arithmetic.

    Parameters
    ----------
    f : casadi.Function
        An ``SX`` function (an ``MX`` function is expanded first); no free variables.

    Raises
    ------
    UnsupportedOperationError
        If an instruction has no sound interval rule here (the operation is named).
    """

    def __init__(self, f: ca.Function) -> None:
        if not isinstance(f, ca.Function):
            raise TypeError(f"expected a casadi.Function, got {type(f).__name__}")
        if not f.is_a("SXFunction"):
            try:
                f = f.expand()
            except Exception as exc:  # noqa: BLE001 - CasADi raises RuntimeError variants
                raise UnsupportedOperationError(
                    f"function {f.name()!r} is not an SX function and cannot be expanded: "
                    f"{exc}") from None
        if f.has_free():
            raise UnsupportedOperationError(f"function {f.name()!r} has free variables")
        self.f = f
        self.name = f.name()
        self.n_in = f.n_in()
        self.n_out = f.n_out()
        self.in_shapes = [(f.size1_in(i), f.size2_in(i)) for i in range(self.n_in)]
        self.out_shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(self.n_out)]
        # Column-major linear positions of the nonzeros of each input / output.
        self.in_nz = [np.asarray(f.sparsity_in(i).find(), dtype=int) for i in range(self.n_in)]
        self.out_nz = [np.asarray(f.sparsity_out(i).find(), dtype=int)
                       for i in range(self.n_out)]
        self.n_work = f.sz_w()
        prog: list[tuple] = []
        # cone[w]: bitmask of the jump operations (sign, atan2) that register w depends on
        cone: dict[int, int] = {}
        self.out_cones = [[0] * len(nz) for nz in self.out_nz]
        n_disc = 0
        for k in range(f.n_instructions()):
            code = f.instruction_id(k)
            ins = f.instruction_input(k)
            outs = f.instruction_output(k)
            if code == ca.OP_OUTPUT:
                self.out_cones[outs[0]][outs[1]] = cone.get(ins[0], 0)
            elif code in (ca.OP_INPUT, ca.OP_CONST):
                cone[outs[0]] = 0
            else:
                c = 0
                for a in ins:
                    c |= cone.get(a, 0)
                if code in _DISCONTINUOUS:
                    c |= 1 << n_disc
                cone[outs[0]] = c
            if code == ca.OP_INPUT:
                prog.append((_K_INPUT, outs[0], ins[0], ins[1]))
            elif code == ca.OP_OUTPUT:
                prog.append((_K_OUTPUT, ins[0], outs[0], outs[1]))
            elif code == ca.OP_CONST:
                c = float(f.instruction_constant(k))
                if np.isnan(c):
                    raise UnsupportedOperationError(f"function {self.name!r} has a NaN constant")
                prog.append((_K_CONST, outs[0], iv.mpf(c)))
            elif code in _DISCONTINUOUS:
                fn = _UNARY.get(code) or _BINARY[code]
                prog.append((_DISCONTINUOUS[code], outs[0], fn, ins[0],
                             ins[1] if len(ins) > 1 else None, 1 << n_disc))
                n_disc += 1
            elif code in _UNARY:
                prog.append((_K_UNARY, outs[0], _UNARY[code], ins[0], _op_name(code)))
            elif code in _BINARY:
                prog.append((_K_BINARY, outs[0], _BINARY[code], ins[0], ins[1],
                             _op_name(code)))
            else:
                raise UnsupportedOperationError(
                    f"operation {_op_name(code)} (instruction {k} of {self.name!r}) has no "
                    "sound interval rule in stmpc_verify.offline.sound.interval_mp; supported: "
                    + ", ".join(sorted(_op_name(c) for c in (*_UNARY, *_BINARY))))
        self.program = prog

    # -- evaluation ---------------------------------------------------------------------
    def _check_box(self, lo: Sequence, hi: Sequence) -> tuple[list[np.ndarray], list[np.ndarray]]:
        if len(lo) != self.n_in or len(hi) != self.n_in:
            raise ScenarioError("interval_eval.lo", f"{self.name!r} has {self.n_in} inputs, "
                                f"got {len(lo)} lower and {len(hi)} upper bounds")
        los, his = [], []
        for i in range(self.n_in):
            n = self.in_shapes[i][0] * self.in_shapes[i][1]
            a = np.asarray(lo[i], float).reshape(-1, order="F")
            b = np.asarray(hi[i], float).reshape(-1, order="F")
            if a.size != n or b.size != n:
                raise ScenarioError(f"interval_eval.lo[{i}]", f"input {i} of {self.name!r} has "
                                    f"{n} entries, got {a.size} / {b.size}")
            if np.any(np.isnan(a)) or np.any(np.isnan(b)):
                raise ScenarioError(f"interval_eval.lo[{i}]", "bounds contain NaN")
            if np.any(a > b):
                raise ScenarioError(f"interval_eval.lo[{i}]", "a lower bound exceeds its upper "
                                    "bound")
            los.append(a)
            his.append(b)
        return los, his

    def _run(self, boxes: list[list]) -> tuple[list[list], int]:
        w: list = [None] * self.n_work
        out: list[list] = [[None] * len(nz) for nz in self.out_nz]
        jumps = 0
        for ins in self.program:
            kind = ins[0]
            if kind == _K_BINARY:
                w[ins[1]] = ins[2](w[ins[3]], w[ins[4]])
            elif kind == _K_UNARY:
                w[ins[1]] = ins[2](w[ins[3]])
            elif kind == _K_CONST:
                w[ins[1]] = ins[2]
            elif kind == _K_INPUT:
                w[ins[1]] = boxes[ins[2]][ins[3]]
            elif kind == _K_OUTPUT:
                out[ins[2]][ins[3]] = w[ins[1]]
            elif kind == _K_SIGN:
                a = w[ins[3]]
                if a.a <= 0 <= a.b:
                    jumps |= ins[5]
                w[ins[1]] = ins[2](a)
            else:  # _K_ATAN2
                y, x = w[ins[3]], w[ins[4]]
                if y.a <= 0 <= y.b and x.a < 0:
                    # on the cut: floating point gives -pi for y = -0.0, so enclose both ends
                    jumps |= ins[5]
                    w[ins[1]] = _PI_PM
                else:
                    w[ins[1]] = ins[2](y, x)
        return out, jumps

    def evaluate_iv(self, boxes: list[list]) -> list[list]:
        """Evaluate on mpmath intervals: ``boxes[i][j]`` is the ``j``-th nonzero of input ``i``.

        Returns the list of output nonzeros as mpmath intervals.
        """
        return self._run(boxes)[0]

    def _boxes(self, lo: Sequence, hi: Sequence) -> list[list]:
        los, his = self._check_box(lo, hi)
        return [[iv.mpf([float(a[j]), float(b[j])]) for j in self.in_nz[i]]
                for i, (a, b) in enumerate(zip(los, his, strict=True))]

    def __call__(self, lo: Sequence, hi: Sequence) -> list[tuple[np.ndarray, np.ndarray]]:
        """Enclosure ``(L, U)`` (dense, shaped like each output) for the box ``[lo, hi]``."""
        res = self._run(self._boxes(lo, hi))[0]
        return [self._to_dense(i, vals) for i, vals in enumerate(res)]

    def enclose_with_continuity(self, lo: Sequence, hi: Sequence
                                ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray]]:
        """:meth:`__call__` plus, per output entry, whether it is continuous on the box.

        An entry is reported continuous when no jump operation (``sign`` at 0, ``atan2`` on
        its branch cut) that it depends on can reach its jump on the box; every other supported
        operation is continuous on its domain.  Mean-value forms need this.
        """
        res, jumps = self._run(self._boxes(lo, hi))
        cont = []
        for i in range(self.n_out):
            r, c = self.out_shapes[i]
            m = np.ones(r * c, bool)
            for pos, cone in zip(self.out_nz[i], self.out_cones[i], strict=True):
                m[pos] = (cone & jumps) == 0
            cont.append(m.reshape((r, c), order="F"))
        return [self._to_dense(i, vals) for i, vals in enumerate(res)], cont

    def _to_dense(self, i: int, vals: list) -> tuple[np.ndarray, np.ndarray]:
        r, c = self.out_shapes[i]
        L = np.zeros(r * c)
        U = np.zeros(r * c)
        for pos, v in zip(self.out_nz[i], vals, strict=True):
            if v is None:  # never written: CasADi leaves it 0
                continue
            L[pos], U[pos] = _floor(v), _ceil(v)
        return L.reshape((r, c), order="F"), U.reshape((r, c), order="F")


def _floor(v) -> float:  # noqa: ANN001
    a = v._mpi_[0]
    x = libmp.to_float(a, rnd=libmp.round_floor)
    return float("nan") if x != x else x


def _ceil(v) -> float:  # noqa: ANN001
    b = v._mpi_[1]
    x = libmp.to_float(b, rnd=libmp.round_ceiling)
    return float("nan") if x != x else x


_CACHE: weakref.WeakKeyDictionary[ca.Function, IntervalProgram] = weakref.WeakKeyDictionary()


def compile_interval(f: ca.Function) -> IntervalProgram:
    """The :class:`IntervalProgram` of ``f``, compiled once per function object.

    The cache holds the function weakly: an entry lives exactly as long as its function, so
    no identity can be reused while cached and nothing is kept alive by the cache.

    Parameters
    ----------
    f : casadi.Function
        An ``SX`` function.

    Returns
    -------
    IntervalProgram
    """
    prog = _CACHE.get(f)
    if prog is None:
        prog = _CACHE[f] = IntervalProgram(f)
    return prog


def interval_eval(f: ca.Function, lo: list[np.ndarray],
                  hi: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Sound enclosure of every output of ``f`` over the box ``lo <= inputs <= hi``.

    Parameters
    ----------
    f : casadi.Function
        ``SX`` function (compiled once and cached).
    lo, hi : list of numpy.ndarray
        Lower / upper bounds of each input (any shape with the input's number of entries,
        read column-major as CasADi does).

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        ``(L, U)`` per output, dense, with the output's shape; ``L <= f(x) <= U`` on the box.

    Raises
    ------
    UnsupportedOperationError
        The function uses an operation without a sound rule.
    IntervalDomainError
        The box leaves an operation's domain.
    ScenarioError
        Wrong number or shape of bounds, NaN, or ``lo > hi``.
    """
    return compile_interval(f)(lo, hi)


def interval_eval_many(f: ca.Function, lo: list[np.ndarray],
                       hi: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`interval_eval` over a batch of boxes.

    ``lo[i]`` / ``hi[i]`` have shape ``(n_boxes, numel_i)`` (row ``b`` is box ``b`` of input
    ``i``, column-major entries).  Returns per output ``(L, U)`` of shape
    ``(n_boxes, rows, cols)``.
    """
    prog = compile_interval(f)
    if len(lo) != prog.n_in or len(hi) != prog.n_in:
        raise ScenarioError("interval_eval.lo", f"{prog.name!r} has {prog.n_in} inputs")
    lo = [np.atleast_2d(np.asarray(a, float)) for a in lo]
    hi = [np.atleast_2d(np.asarray(b, float)) for b in hi]
    nb = lo[0].shape[0]
    if any(a.shape[0] != nb for a in (*lo, *hi)):
        raise ScenarioError("interval_eval.lo", "every input needs the same number of boxes")
    outs = [(np.zeros((nb, r, c)), np.zeros((nb, r, c))) for r, c in prog.out_shapes]
    for b in range(nb):
        res = prog([a[b] for a in lo], [h[b] for h in hi])
        for i, (L, U) in enumerate(res):
            outs[i][0][b] = L
            outs[i][1][b] = U
    return outs
