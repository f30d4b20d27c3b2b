"""Vectorised interval enclosures of CasADi ``SX`` functions in numpy (docs/sound-bounds.md §4).

The same instruction list as :mod:`stmpc_verify.offline.sound.interval_mp` (the :mod:`mpmath.iv`
reference evaluator), evaluated on *all boxes at once*: every register holds two float64 arrays
``(lo, hi)`` with one entry per box.  Outward rounding (docs/sound-bounds.md §4):

* ``+ - * /``, ``sqrt`` and squares are correctly rounded in IEEE 754 (round to nearest), so
  one :func:`numpy.nextafter` step outward after each operation encloses the exact result;
  sums are widened only where Knuth's TwoSum shows a rounding error in that direction (an
  exact sum such as ``0 + 0`` stays exact);
* ``sin``, ``cos``, ``exp``, ``log``, ``expm1``, ``log1p``, ``atan``, ``atan2``, ``pow`` come
  from the platform's libm (or numpy's SIMD kernels), which are not correctly rounded: glibc
  documents at most 1-2 ulp for these functions on x86_64 ("Known Maximum Errors in Math
  Functions", glibc manual), numpy's SIMD float64 kernels at most 4 ulp; results are widened
  by :data:`TRANSCENDENTAL_ULPS` ulp outward (twice the larger figure);
* ``neg``, ``fabs``, ``sign``, ``fmin``, ``fmax``, copies and constants are exact.

Ranges: monotone functions on the endpoints; ``sin`` / ``cos`` by locating the extrema
``pi/2 + k pi`` with a margin (an extremum that might lie in the box is included);
``atan2`` at the four corners of its box (no critical point; monotone along each edge) and
``[-pi, pi]`` on its branch cut, flagged as a jump as in
:mod:`stmpc_verify.offline.sound.interval_mp`.

Failures are per box: a box that leaves an operation's domain (``sqrt`` / ``log`` of a
possibly negative number, a division by an interval containing 0) gets NaN entries, and
:meth:`NumpyIntervalProgram.evaluate` reports it in ``failed``; the caller bounds it by
``inf``.  Operations without a rule here (e.g. ``tan``) raise
:class:`stmpc_verify.offline.sound.interval_mp.UnsupportedOperationError` at compile time.

One exact rewrite: ``a * sign(a)`` (or ``a * (c * sign(a))``), which CasADi emits for the
derivative of ``|a| a``, is evaluated as ``|a|`` (times ``c``) -- equal for every real ``a``
(``0 * sign(0) = 0``), continuous, and without the dependency loss of multiplying two
intervals of the same variable.

The mpmath evaluator stays the reference: tests/offline/sound/test_interval_np.py checks that
this enclosure contains the mpmath one's point values and agrees with it on random boxes.

The operation rules are :mod:`stmpc_verify.offline.sound.interval_rules`; this module holds the
compiler with its rewrite and the batch evaluator.
"""

from __future__ import annotations

import weakref

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.errors import UnsupportedOperationError
from stmpc_verify.offline.sound.errors import op_name as _op_name
from stmpc_verify.offline.sound.interval_rules import (
    _BINARY,
    _UNARY,
    TRANSCENDENTAL_ULPS,
    _atan2,
    _fabs,
    _sign,
)
from stmpc_verify.offline.sound.rounding import down as _down
from stmpc_verify.offline.sound.rounding import up as _up

__all__ = ["NumpyIntervalProgram", "TRANSCENDENTAL_ULPS", "compile_numpy", "numpy_eval"]


_IN, _OUT, _CONST, _UN, _BIN, _SIGN, _ATAN2, _ABSMUL = range(8)


class NumpyIntervalProgram:
    """The instruction list of an ``SX`` function, evaluated on a batch of boxes in numpy.

    Parameters
    ----------
    f : casadi.Function
        An ``SX`` function (an ``MX`` function is expanded first); no free variables.
    rewrite : bool
        Apply the exact ``a * sign(a) = |a|`` rewrite (default; ``False`` evaluates the
        instruction list literally, as the mpmath reference evaluator does).

    Raises
    ------
    UnsupportedOperationError
        An operation without a rule in this evaluator (named).
    """

    def __init__(self, f: ca.Function, rewrite: bool = True) -> None:
        if not f.is_a("SXFunction"):
            f = f.expand()
        if f.has_free():
            raise UnsupportedOperationError(f"function {f.name()!r} has free variables")
        self.name = f.name()
        self.n_in, self.n_out = f.n_in(), f.n_out()
        self.in_shapes = [(f.size1_in(i), f.size2_in(i)) for i in range(self.n_in)]
        self.out_shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(self.n_out)]
        self.in_nz = [np.asarray(f.sparsity_in(i).find(), int) for i in range(self.n_in)]
        self.out_nz = [np.asarray(f.sparsity_out(i).find(), int) for i in range(self.n_out)]
        self.n_work = f.sz_w()
        prog: list[tuple] = []
        cone: dict[int, int] = {}
        version = [0] * self.n_work
        # register -> (source register, its version, constant factor): value = c * sign(src)
        signs: dict[int, tuple[int, int, float]] = {}
        consts: dict[int, float] = {}
        self.out_cones = [[0] * len(nz) for nz in self.out_nz]
        n_disc = 0
        for k in range(f.n_instructions()):
            code = f.instruction_id(k)
            ins = f.instruction_input(k)
            outs = f.instruction_output(k)
            if code == ca.OP_OUTPUT:
                self.out_cones[outs[0]][outs[1]] = cone.get(ins[0], 0)
                prog.append((_OUT, ins[0], outs[0], outs[1]))
                continue
            o = outs[0]
            tag = None
            const = None
            if code == ca.OP_INPUT:
                c_in = 0
                step = (_IN, o, ins[0], ins[1])
            elif code == ca.OP_CONST:
                c_in = 0
                const = float(f.instruction_constant(k))
                if np.isnan(const):
                    raise UnsupportedOperationError(f"function {self.name!r} has a NaN constant")
                step = (_CONST, o, const)
            else:
                c_in = 0
                for a in ins:
                    c_in |= cone.get(a, 0)
                if code == ca.OP_SIGN:
                    bit = 1 << min(n_disc, 62)
                    n_disc += 1
                    c_in |= bit
                    step = (_SIGN, o, ins[0], bit)
                    tag = (ins[0], version[ins[0]], 1.0)
                elif code == ca.OP_ATAN2:
                    bit = 1 << min(n_disc, 62)
                    n_disc += 1
                    c_in |= bit
                    step = (_ATAN2, o, ins[0], ins[1], bit)
                elif (rewrite and code == ca.OP_MUL
                      and self._absmul(ins, signs, version, consts) is not None):
                    src, c = self._absmul(ins, signs, version, consts)
                    c_in = cone.get(src, 0)  # c * |src|: continuous where src is
                    step = (_ABSMUL, o, src, c)
                elif code == ca.OP_MUL and any(a in consts for a in ins) and any(
                        a in signs and version[signs[a][0]] == signs[a][1] for a in ins):
                    s = ins[0] if ins[0] in signs else ins[1]
                    c = consts[ins[1] if s == ins[0] else ins[0]]
                    src, ver, c0 = signs[s]
                    tag = (src, ver, c0 * c)
                    step = (_BIN, o, _BINARY[code], ins[0], ins[1])
                elif code in _UNARY:
                    step = (_UN, o, _UNARY[code], ins[0])
                    if code == ca.OP_ASSIGN and ins[0] in consts:
                        const = consts[ins[0]]
                elif code in _BINARY:
                    step = (_BIN, o, _BINARY[code], ins[0], ins[1])
                else:
                    raise UnsupportedOperationError(
                        f"operation {_op_name(code)} (instruction {k} of {self.name!r}) has no "
                        "rule in the numpy interval evaluator")
            prog.append(step)
            version[o] += 1
            cone[o] = c_in
            signs.pop(o, None)
            consts.pop(o, None)
            if tag is not None:
                signs[o] = tag
            if const is not None:
                consts[o] = const
        self.program = prog

    @staticmethod
    def _absmul(ins, signs, version, consts):  # noqa: ANN001,ANN205
        """``(src, c)`` if the product is ``src * c sign(src)`` with both registers current."""
        for s, other in ((ins[0], ins[1]), (ins[1], ins[0])):
            t = signs.get(s)
            if t is not None and t[0] == other and version[t[0]] == t[1]:
                return other, t[2]
        return None

    def evaluate(self, lo: list[np.ndarray], hi: list[np.ndarray]
                 ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], np.ndarray]:
        """Enclosures on ``n`` boxes at once.

        Parameters
        ----------
        lo, hi : list of numpy.ndarray
            Per input, shape ``(n, numel)`` (column-major entries, as CasADi reads them).

        Returns
        -------
        outputs : list of (numpy.ndarray, numpy.ndarray)
            Per output ``(L, U)`` of shape ``(n, rows, cols)``.
        continuous : list of numpy.ndarray
            Per output, boolean ``(n, rows, cols)``: the entry is continuous on the box (no
            ``sign`` / ``atan2`` it depends on reaches its jump).
        failed : numpy.ndarray
            Boolean ``(n,)``: the box left an operation's domain (its entries are NaN).
        """
        lo = [np.atleast_2d(np.asarray(a, float)) for a in lo]
        hi = [np.atleast_2d(np.asarray(b, float)) for b in hi]
        n = lo[0].shape[0]
        w: list = [None] * self.n_work
        jumps = np.zeros(n, np.int64)
        outs = [[None] * len(nz) for nz in self.out_nz]
        for st in self.program:
            kind = st[0]
            if kind == _BIN:
                w[st[1]] = st[2](w[st[3]], w[st[4]])
            elif kind == _UN:
                w[st[1]] = st[2](w[st[3]])
            elif kind == _CONST:
                c = np.full(n, st[2])
                w[st[1]] = (c, c)
            elif kind == _IN:
                j = self.in_nz[st[2]][st[3]]
                w[st[1]] = (lo[st[2]][:, j], hi[st[2]][:, j])
            elif kind == _OUT:
                outs[st[2]][st[3]] = w[st[1]]
            elif kind == _SIGN:
                a = w[st[2]]
                jumps |= np.where((a[0] <= 0) & (a[1] >= 0), st[3], 0)
                w[st[1]] = _sign(a)
            elif kind == _ATAN2:
                l_, h_, cut = _atan2(w[st[2]], w[st[3]])
                jumps |= np.where(cut, st[4], 0)
                w[st[1]] = (l_, h_)
            else:  # _ABSMUL: c * |src|
                a, b = _fabs(w[st[2]])
                c = st[3]
                lo_, hi_ = (c * a, c * b) if c >= 0 else (c * b, c * a)
                # c * 0 = 0 exactly: not widened
                w[st[1]] = (np.where(lo_ == 0, lo_, _down(lo_)) if c >= 0 else _down(lo_),
                            np.where(hi_ == 0, hi_, _up(hi_)) if c < 0 else _up(hi_))
        results, conts = [], []
        failed = np.zeros(n, bool)
        for i, (r, c) in enumerate(self.out_shapes):
            L = np.zeros((n, r * c))
            U = np.zeros((n, r * c))
            C = np.ones((n, r * c), bool)
            for pos, v, cone in zip(self.out_nz[i], outs[i], self.out_cones[i], strict=True):
                if v is None:
                    continue
                L[:, pos], U[:, pos] = v
                C[:, pos] = (jumps & cone) == 0
            failed |= np.any(np.isnan(L) | np.isnan(U), axis=1)
            results.append((L.reshape(n, c, r).transpose(0, 2, 1),
                            U.reshape(n, c, r).transpose(0, 2, 1)))
            conts.append(C.reshape(n, c, r).transpose(0, 2, 1))
        return results, conts, failed


_CACHE: weakref.WeakKeyDictionary[ca.Function, NumpyIntervalProgram] = \
    weakref.WeakKeyDictionary()


def compile_numpy(f: ca.Function) -> NumpyIntervalProgram:
    """The :class:`NumpyIntervalProgram` of ``f``, compiled once per function object (held
    weakly, as :func:`stmpc_verify.offline.sound.interval_mp.compile_interval` does).

    Parameters
    ----------
    f : casadi.Function
        An ``SX`` function.

    Returns
    -------
    NumpyIntervalProgram
    """
    prog = _CACHE.get(f)
    if prog is None:
        prog = _CACHE[f] = NumpyIntervalProgram(f)
    return prog


def numpy_eval(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]
               ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Enclosures of every output of ``f`` on a batch of boxes (NaN on failed boxes).

    Parameters
    ----------
    f : casadi.Function
        ``SX`` function.
    lo, hi : list of numpy.ndarray
        Per input, shape ``(n, numel)``.

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        Per output ``(L, U)`` of shape ``(n, rows, cols)``.
    """
    return compile_numpy(f).evaluate(lo, hi)[0]
