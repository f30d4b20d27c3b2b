"""Vectorised interval enclosures of CasADi ``SX`` functions in numpy (docs/sound-bounds.md §4).

The same instruction list as :mod:`stmpc_verify.interval` (the :mod:`mpmath.iv` reference
evaluator), evaluated on *all boxes at once*: every register holds two float64 arrays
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
``[-pi, pi]`` on its branch cut, flagged as a jump as in :mod:`stmpc_verify.interval`.

Failures are per box: a box that leaves an operation's domain (``sqrt`` / ``log`` of a
possibly negative number, a division by an interval containing 0) gets NaN entries, and
:meth:`NumpyIntervalProgram.evaluate` reports it in ``failed``; the caller bounds it by
``inf``.  Operations without a rule here (e.g. ``tan``) raise
:class:`stmpc_verify.interval.UnsupportedOperationError` at compile time.

One exact rewrite: ``a * sign(a)`` (or ``a * (c * sign(a))``), which CasADi emits for the
derivative of ``|a| a``, is evaluated as ``|a|`` (times ``c``) -- equal for every real ``a``
(``0 * sign(0) = 0``), continuous, and without the dependency loss of multiplying two
intervals of the same variable.

The mpmath evaluator stays the reference: tests/lipschitz/test_interval_np.py checks that
this enclosure contains the mpmath one's point values and agrees with it on random boxes.

Size: over 400 lines because it is one interpreter, like :mod:`stmpc_verify.interval`: the
operation rules, the compiler with its rewrite and the batch evaluator belong together.
"""

from __future__ import annotations

import weakref

import casadi as ca
import numpy as np

from .interval import UnsupportedOperationError, _op_name

__all__ = ["NumpyIntervalProgram", "TRANSCENDENTAL_ULPS", "compile_numpy", "numpy_eval"]

#: Outward widening of libm results, in ulp (see the module docstring).
TRANSCENDENTAL_ULPS = 8
_EPS = np.finfo(float).eps
_WIDEN = TRANSCENDENTAL_ULPS * _EPS
_PI_HI = np.nextafter(np.pi, np.inf)
#: Margin (in periods) when locating extrema of sin / cos: far above the rounding of
#: ``x / (2 pi)`` for |x| < 1e6.
_PERIOD_MARGIN = 1e-9


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -np.inf)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, np.inf)


def _wdown(x: np.ndarray) -> np.ndarray:
    return _down(x - np.abs(x) * _WIDEN)


def _wup(x: np.ndarray) -> np.ndarray:
    return _up(x + np.abs(x) * _WIDEN)


def _mono(fn, a, b):  # noqa: ANN001,ANN202 - increasing libm function
    with np.errstate(all="ignore"):
        return _wdown(fn(a)), _wup(fn(b))


def _sum_err(a, b):  # noqa: ANN001,ANN202
    """``s = fl(a + b)`` and the sign of the rounding error ``a + b - s`` (Knuth's TwoSum,
    exact in round-to-nearest without overflow); NaN error where ``s`` is not finite."""
    with np.errstate(invalid="ignore", over="ignore"):
        s = a + b
        bb = s - a
        e = (a - (s - bb)) + (b - bb)
    return s, np.where(np.isfinite(s), e, np.nan)


def _sum_lo(a, b):  # noqa: ANN001,ANN202
    s, e = _sum_err(a, b)
    return np.where(e >= 0, s, _down(s))   # exact sums (e = 0) are not widened


def _sum_hi(a, b):  # noqa: ANN001,ANN202
    s, e = _sum_err(a, b)
    return np.where(e <= 0, s, _up(s))


def _add(x, y):  # noqa: ANN001,ANN202
    return _sum_lo(x[0], y[0]), _sum_hi(x[1], y[1])


def _sub(x, y):  # noqa: ANN001,ANN202
    return _sum_lo(x[0], -y[1]), _sum_hi(x[1], -y[0])


def _outward(p, exact):  # noqa: ANN001,ANN202
    """Hull of the candidate products / quotients ``p``, each rounded outward unless it is
    exact (a zero factor or dividend gives an exact 0: keeping it keeps the sign of a
    product such as ``s c`` with ``s >= 0``, ``c < 0``)."""
    lo = [np.where(e, q, _down(q)) for q, e in zip(p, exact, strict=True)]
    hi = [np.where(e, q, _up(q)) for q, e in zip(p, exact, strict=True)]
    return (np.minimum(np.minimum(lo[0], lo[1]), np.minimum(lo[2], lo[3])),
            np.maximum(np.maximum(hi[0], hi[1]), np.maximum(hi[2], hi[3])))


def _mul(x, y):  # noqa: ANN001,ANN202
    with np.errstate(invalid="ignore"):
        p = (x[0] * y[0], x[0] * y[1], x[1] * y[0], x[1] * y[1])
    exact = [(a == 0) | (b == 0) for a in x for b in y]
    return _outward(p, exact)


def _div(x, y):  # noqa: ANN001,ANN202
    zero = (y[0] <= 0) & (y[1] >= 0)
    with np.errstate(all="ignore"):
        p = (x[0] / y[0], x[0] / y[1], x[1] / y[0], x[1] / y[1])
    lo, hi = _outward(p, [x[0] == 0] * 2 + [x[1] == 0] * 2)
    return np.where(zero, np.nan, lo), np.where(zero, np.nan, hi)


def _sq(x):  # noqa: ANN001,ANN202
    a, b = x
    a2, b2 = a * a, b * b
    lo = np.where(a >= 0, a2, np.where(b <= 0, b2, 0.0))
    hi = np.maximum(a2, b2)
    return np.where(lo > 0, _down(lo), lo), _up(hi)


def _inv(x):  # noqa: ANN001,ANN202
    one = (np.ones_like(x[0]), np.ones_like(x[0]))
    return _div(one, x)


def _sqrt(x):  # noqa: ANN001,ANN202
    bad = x[0] < 0
    with np.errstate(invalid="ignore"):
        lo, hi = np.sqrt(np.maximum(x[0], 0.0)), np.sqrt(x[1])
    return np.where(bad, np.nan, np.maximum(_down(lo), 0.0)), np.where(bad, np.nan, _up(hi))


def _log(x):  # noqa: ANN001,ANN202
    bad = x[0] <= 0
    lo, hi = _mono(np.log, np.where(bad, 1.0, x[0]), x[1])
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _log1p(x):  # noqa: ANN001,ANN202
    bad = x[0] <= -1
    lo, hi = _mono(np.log1p, np.where(bad, 0.0, x[0]), x[1])
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _contains_point(a, b, offset):  # noqa: ANN001,ANN202
    """Whether ``[a, b]`` may contain ``offset + 2 k pi`` for an integer ``k`` (with margin)."""
    ka = (a - offset) / (2 * np.pi)
    kb = (b - offset) / (2 * np.pi)
    return np.floor(kb + _PERIOD_MARGIN) >= np.ceil(ka - _PERIOD_MARGIN)


def _sincos(fn, peak, trough):  # noqa: ANN001,ANN202
    def rule(x):  # noqa: ANN001,ANN202
        a, b = x
        with np.errstate(invalid="ignore"):
            fa, fb = fn(a), fn(b)
        lo = _wdown(np.minimum(fa, fb))
        hi = _wup(np.maximum(fa, fb))
        full = ~np.isfinite(a) | ~np.isfinite(b) | (b - a >= 2 * np.pi)
        hi = np.where(full | _contains_point(a, b, peak), 1.0, np.minimum(hi, 1.0))
        lo = np.where(full | _contains_point(a, b, trough), -1.0, np.maximum(lo, -1.0))
        return lo, hi
    return rule


def _fabs(x):  # noqa: ANN001,ANN202
    a, b = x
    lo = np.where(a >= 0, a, np.where(b <= 0, -b, 0.0))
    return lo, np.maximum(np.abs(a), np.abs(b))


def _sign(x):  # noqa: ANN001,ANN202
    a, b = x
    lo = np.where(a > 0, 1.0, np.where(a == 0, 0.0, -1.0))
    hi = np.where(b < 0, -1.0, np.where(b == 0, 0.0, 1.0))
    return lo, hi


def _atan2(y, x):  # noqa: ANN001,ANN202
    cut = (y[0] <= 0) & (y[1] >= 0) & (x[0] < 0)
    with np.errstate(invalid="ignore"):
        c = [np.arctan2(yy, xx) for yy in y for xx in x]
    lo = np.minimum(np.minimum(c[0], c[1]), np.minimum(c[2], c[3]))
    hi = np.maximum(np.maximum(c[0], c[1]), np.maximum(c[2], c[3]))
    lo = np.maximum(_wdown(lo), -_PI_HI)
    hi = np.minimum(_wup(hi), _PI_HI)
    return np.where(cut, -_PI_HI, lo), np.where(cut, _PI_HI, hi), cut


def _pow(x, y):  # noqa: ANN001,ANN202
    a, b = x
    n0, n1 = y
    point_int = (n0 == n1) & (np.floor(n0) == n0)
    # integer exponent: even powers like sq, odd powers monotone
    n = np.where(point_int, n0, 0.0)
    even = np.mod(n, 2) == 0
    with np.errstate(all="ignore"):
        pa, pb = np.power(a, n), np.power(b, n)
        neg = n < 0
        zero_in = (a <= 0) & (b >= 0)
        lo_e = np.where(a >= 0, pa, np.where(b <= 0, pb, 0.0))
        hi_e = np.maximum(pa, pb)
        lo_e, hi_e = np.where(neg, np.minimum(pa, pb), lo_e), np.where(neg, np.maximum(pa, pb),
                                                                        hi_e)
        lo_o, hi_o = np.where(neg, pb, pa), np.where(neg, pa, pb)
        lo_i = np.where(even, lo_e, lo_o)
        hi_i = np.where(even, hi_e, hi_o)
        bad_i = neg & zero_in
        # real exponent: exp(y log x) for x > 0
        ll, lh = _log(x)
        el, eh = _mul((ll, lh), y)
        lo_r, hi_r = _mono(np.exp, el, eh)
    lo = np.where(point_int, np.where(lo_i > 0, _wdown(lo_i), lo_i), lo_r)
    hi = np.where(point_int, _wup(hi_i), hi_r)
    lo = np.where(point_int & (n == 0), 1.0, lo)
    hi = np.where(point_int & (n == 0), 1.0, hi)
    bad = np.where(point_int, bad_i, a <= 0)
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _fmin(x, y):  # noqa: ANN001,ANN202
    return np.minimum(x[0], y[0]), np.minimum(x[1], y[1])


def _fmax(x, y):  # noqa: ANN001,ANN202
    return np.maximum(x[0], y[0]), np.maximum(x[1], y[1])


def _hypot(x, y):  # noqa: ANN001,ANN202
    return _sqrt(_add(_sq(x), _sq(y)))


_UNARY = {
    ca.OP_NEG: lambda x: (-x[1], -x[0]),
    ca.OP_SQ: _sq,
    ca.OP_TWICE: lambda x: (2 * x[0], 2 * x[1]),
    ca.OP_INV: _inv,
    ca.OP_SQRT: _sqrt,
    ca.OP_SIN: _sincos(np.sin, np.pi / 2, -np.pi / 2),
    ca.OP_COS: _sincos(np.cos, 0.0, np.pi),
    ca.OP_EXP: lambda x: _mono(np.exp, *x),
    ca.OP_EXPM1: lambda x: _mono(np.expm1, *x),
    ca.OP_LOG: _log,
    ca.OP_LOG1P: _log1p,
    ca.OP_FABS: _fabs,
    ca.OP_SIGN: _sign,
    ca.OP_ATAN: lambda x: _mono(np.arctan, *x),
    ca.OP_ASSIGN: lambda x: x,
}
_BINARY = {
    ca.OP_ADD: _add,
    ca.OP_SUB: _sub,
    ca.OP_MUL: _mul,
    ca.OP_DIV: _div,
    ca.OP_POW: _pow,
    ca.OP_CONSTPOW: _pow,
    ca.OP_FMIN: _fmin,
    ca.OP_FMAX: _fmax,
    ca.OP_HYPOT: _hypot,
}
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
    weakly, as :func:`stmpc_verify.interval.compile_interval` does).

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
