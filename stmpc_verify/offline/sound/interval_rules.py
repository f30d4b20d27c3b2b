"""The operation rules of the numpy interval engine (docs/sound-bounds.md §4): outward-rounded
float64 interval arithmetic on arrays ``(lo, hi)`` of many boxes at once, one rule per CasADi
operation (:data:`UNARY`, :data:`BINARY`); the rounding argument is in
:mod:`stmpc_verify.offline.sound.interval_np`."""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.rounding import down as _down
from stmpc_verify.offline.sound.rounding import up as _up

#: Outward widening of libm results, in ulp (see the module docstring).
TRANSCENDENTAL_ULPS = 8


_EPS = np.finfo(float).eps


_WIDEN = TRANSCENDENTAL_ULPS * _EPS


_PI_HI = np.nextafter(np.pi, np.inf)


#: Margin (in periods) when locating extrema of sin / cos: far above the rounding of
#: ``x / (2 pi)`` for |x| < 1e6.
_PERIOD_MARGIN = 1e-9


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
