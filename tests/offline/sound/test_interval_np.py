"""The numpy interval evaluator against the mpmath reference (docs/sound-bounds.md §4)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.offline.lipschitz.sets import matrix_function
from stmpc_verify.offline.sound import interval_np as inp
from stmpc_verify.offline.sound import interval_rules as rules
from stmpc_verify.offline.sound.interval_mp import interval_eval
from stmpc_verify.offline.sound.interval_np import NumpyIntervalProgram, compile_numpy

X = ca.SX.sym("x")
Y = ca.SX.sym("y")
#: one function per operation family; inputs (x, y)
OPS = {
    "arith": (X * Y - X / (Y + 3.0) + X**2 - 2 * Y, (-2, 2), (-1, 2)),
    "sin": (ca.sin(X) + ca.cos(Y), (-7, 7), (-7, 7)),
    "exp_log": (ca.exp(X) + ca.log(Y + 3.0) + ca.sqrt(Y + 2.0), (-3, 3), (-1.5, 2)),
    "atan2": (ca.atan2(Y, X), (-2, 2), (-2, 2)),
    "pow": (X**3 + (Y + 2.5) ** 0.7 + ca.constpow(X, 4), (-2, 2), (-2, 2)),
    "abs_sign": (ca.fabs(X) * Y + ca.sign(Y) * X + ca.fmin(X, Y) - ca.fmax(X, Y), (-2, 2),
                 (-2, 2)),
    "atan_hypot": (ca.atan(X) + ca.hypot(X, Y), (-5, 5), (-5, 5)),
}


def _boxes(rng, xr, yr, n):
    c = np.column_stack([rng.uniform(*xr, n), rng.uniform(*yr, n)])
    w = rng.uniform(0, 1, (n, 2)) ** 3 * np.array([xr[1] - xr[0], yr[1] - yr[0]]) / 2
    lo = np.maximum(c - w, [xr[0], yr[0]])
    hi = np.minimum(c + w, [xr[1], yr[1]])
    return lo, hi


def _violations(prog, f, lo, hi, rng, points=20) -> int:
    """Point values of ``f`` outside the enclosure (corners and random points of each box)."""
    (L, U), = prog.evaluate([lo[:, :1], lo[:, 1:]], [hi[:, :1], hi[:, 1:]])[0]
    bad = 0
    for k in range(lo.shape[0]):
        pts = lo[k] + (hi[k] - lo[k]) * rng.uniform(0, 1, (points, 2))
        pts = np.vstack([pts, lo[k], hi[k], [lo[k, 0], hi[k, 1]], [hi[k, 0], lo[k, 1]]])
        v = np.array(f(pts[:, 0], pts[:, 1])).ravel()
        v = v[np.isfinite(v)]
        bad += int(np.sum((v < L[k, 0, 0]) | (v > U[k, 0, 0])))
    return bad


@pytest.mark.parametrize("name", sorted(OPS))
def test_enclosure_contains_point_values(name):
    expr, xr, yr = OPS[name]
    f = ca.Function(name, [X, Y], [expr])
    rng = np.random.default_rng(3)
    lo, hi = _boxes(rng, xr, yr, 300)
    prog = compile_numpy(f)
    assert _violations(prog, f, lo, hi, rng) == 0


@pytest.mark.parametrize("name", sorted(OPS))
def test_agrees_with_the_mpmath_reference(name):
    expr, xr, yr = OPS[name]
    f = ca.Function(name, [X, Y], [expr])
    rng = np.random.default_rng(4)
    lo, hi = _boxes(rng, xr, yr, 60)
    (L, U), = NumpyIntervalProgram(f, rewrite=False).evaluate(
        [lo[:, :1], lo[:, 1:]], [hi[:, :1], hi[:, 1:]])[0]
    for k in range(lo.shape[0]):
        try:
            (lm, um), = interval_eval(f, [lo[k, :1], lo[k, 1:]], [hi[k, :1], hi[k, 1:]])
        except ArithmeticError:
            continue
        if not (np.isfinite(lm).all() and np.isfinite(um).all()):
            continue
        scale = 1 + abs(float(lm[0, 0])) + abs(float(um[0, 0]))
        # the numpy enclosure is as wide as mpmath's up to its ulp widening
        assert L[k, 0, 0] <= lm[0, 0] + 1e-12 * scale, (name, k)
        assert U[k, 0, 0] >= um[0, 0] - 1e-12 * scale, (name, k)
        assert L[k, 0, 0] >= lm[0, 0] - 1e-9 * scale, (name, k)
        assert U[k, 0, 0] <= um[0, 0] + 1e-9 * scale, (name, k)


def test_falcon_matrix_and_reference_agree_with_mpmath():
    p = load_problem("paper-case1-tuned")
    mf = matrix_function(p, "reference-box", "reference")
    rng = np.random.default_rng(5)
    n = 40
    c = [rng.uniform(-1, 1, (n, 6)), rng.uniform(-1, 1, (n, 3)), rng.uniform(-3, 3, (n, 6)),
         rng.uniform(-1, 1, (n, 3))]
    r = [rng.uniform(0, 0.3, a.shape) for a in c]
    lo = [a - b for a, b in zip(c, r, strict=True)]
    hi = [a + b for a, b in zip(c, r, strict=True)]
    (L, U), = NumpyIntervalProgram(mf.fun, rewrite=False).evaluate(lo, hi)[0]
    (L2, U2), = compile_numpy(mf.fun).evaluate(lo, hi)[0]
    for k in range(n):
        (lm, um), = interval_eval(mf.fun, [a[k] for a in lo], [b[k] for b in hi])
        assert np.all(L[k] <= lm + 1e-12) and np.all(U[k] >= um - 1e-12)
        assert np.allclose(L[k], lm, atol=1e-9) and np.allclose(U[k], um, atol=1e-9)
        pts = [a[k] + (b[k] - a[k]) * rng.uniform(0, 1, a[k].shape) for a, b in
               zip(lo, hi, strict=True)]
        v = np.array(mf.fun(*pts))
        assert np.all(L2[k] <= v) and np.all(v <= U2[k])  # the rewritten program, too
    # the |a| a rewrite only narrows
    assert np.all(L2 >= L) and np.all(U2 <= U) and np.any(U2 - L2 < U - L - 1e-6)


def test_sign_times_self_is_evaluated_as_abs():
    f = ca.Function("f", [X], [X * (3.0 * ca.sign(X))])
    (L, U), = compile_numpy(f).evaluate([np.array([[-1.0]])], [np.array([[2.0]])])[0]
    assert L[0, 0, 0] == 0.0 and 6.0 <= U[0, 0, 0] <= 6.0 * (1 + 1e-15)
    (L, U), = NumpyIntervalProgram(f, rewrite=False).evaluate(
        [np.array([[-1.0]])], [np.array([[2.0]])])[0]
    assert L[0, 0, 0] <= -6.0  # literal evaluation: [-1, 2] * [-3, 3]


def test_domain_failures_are_reported_per_box():
    f = ca.Function("f", [X], [ca.sqrt(X) + 1 / (X - 5.0)])
    res, _, failed = compile_numpy(f).evaluate([np.array([[-1.0], [1.0], [4.0]])],
                                               [np.array([[1.0], [2.0], [6.0]])])
    assert failed.tolist() == [True, False, True]
    assert np.isfinite(res[0][0][1]).all()


def test_jumps_are_flagged():
    f = ca.Function("f", [X, Y], [ca.vertcat(ca.sign(X), ca.atan2(Y, X), X * Y)])
    lo = np.array([[-1.0, -1.0], [1.0, 1.0]])
    hi = np.array([[1.0, 1.0], [2.0, 2.0]])
    _, cont, _ = compile_numpy(f).evaluate([lo[:, :1], lo[:, 1:]], [hi[:, :1], hi[:, 1:]])
    c = cont[0][:, :, 0]
    assert c[0].tolist() == [False, False, True]   # sign at 0, atan2 on its cut
    assert c[1].tolist() == [True, True, True]


def test_unsupported_operation_is_named():
    f = ca.Function("f", [X], [ca.tan(X)])
    with pytest.raises(inp.UnsupportedOperationError, match="OP_TAN"):
        NumpyIntervalProgram(f)


def test_broken_sine_rule_is_caught(monkeypatch):
    """A deliberately broken evaluator (sin/cos without extremum detection) fails the
    containment property that the real one passes."""
    expr, xr, yr = OPS["sin"]
    f = ca.Function("sin_broken", [X, Y], [expr])
    rng = np.random.default_rng(3)
    lo, hi = _boxes(rng, xr, yr, 300)
    monkeypatch.setattr(rules, "_contains_point", lambda a, b, off: np.zeros_like(a, bool))
    broken = NumpyIntervalProgram.__new__(NumpyIntervalProgram)
    monkeypatch.setitem(inp._UNARY, ca.OP_SIN, rules._sincos(np.sin, np.pi / 2, -np.pi / 2))
    monkeypatch.setitem(inp._UNARY, ca.OP_COS, rules._sincos(np.cos, 0.0, np.pi))
    broken.__init__(f)
    assert _violations(broken, f, lo, hi, rng) > 0


def test_broken_rounding_is_caught(monkeypatch):
    """Without outward rounding, sums of values that are not exactly representable fall
    outside (checked against exact rational arithmetic)."""
    from fractions import Fraction

    f = ca.Function("f", [X, Y], [X + Y])
    lo = np.array([[0.1, 0.2]])
    exact = Fraction(0.1) + Fraction(0.2)
    (L, U), = compile_numpy(f).evaluate([lo[:, :1], lo[:, 1:]], [lo[:, :1], lo[:, 1:]])[0]
    assert Fraction(L[0, 0, 0]) <= exact <= Fraction(U[0, 0, 0])
    monkeypatch.setattr(rules, "_down", lambda x: x)
    monkeypatch.setattr(rules, "_up", lambda x: x)
    (L, U), = NumpyIntervalProgram(f).evaluate([lo[:, :1], lo[:, 1:]],
                                               [lo[:, :1], lo[:, 1:]])[0]
    assert not (Fraction(L[0, 0, 0]) <= exact <= Fraction(U[0, 0, 0]))
