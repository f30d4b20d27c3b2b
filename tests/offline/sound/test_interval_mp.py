"""Sound interval evaluation of CasADi SX functions (stmpc_verify.offline.sound.interval_mp)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import load_model
from stmpc_verify.offline.sound.interval_mp import (
    IntervalDomainError,
    UnsupportedOperationError,
    compile_interval,
    interval_eval,
    interval_eval_many,
)

x = ca.SX.sym("x")
y = ca.SX.sym("y")

#: A function using every supported operation, on a domain where all are defined.
MIXED = ca.Function("mixed", [x, y], [ca.vertcat(
    ca.sin(x) * ca.cos(y) + x * y - y / (x**2 + 1),
    ca.exp(0.5 * x) + ca.log(y**2 + 1) + ca.sqrt(x**2 + y**2 + 0.1),
    ca.atan2(y, x - 3.0) + ca.atan(x * y) + ca.fabs(x - y) * ca.sign(y),
    ca.fmin(x, y) + ca.fmax(x, 2 * y) + ca.hypot(x, y) + (x**2 + 1) ** 1.5 - 2 * x**3,
    ca.tan(0.3 * x) + ca.expm1(0.2 * y) + ca.log1p(y**2) + 1 / (y**2 + 2) + ca.sqrt(y**2),
)])


def _falcon_jacobian() -> ca.Function:
    m = load_model("falcon", {})
    xs = ca.SX.sym("x", 6)
    us = ca.SX.sym("u", 3)
    return ca.Function("J", [xs, us], [ca.jacobian(m.f(xs, us, ca.DM.zeros(3)), xs)])


FALCON_J = _falcon_jacobian()

box = st.tuples(st.floats(-2.0, 2.0), st.floats(0.0, 1.5))


@given(bx=box, by=box, seed=st.integers(0, 2**31 - 1))
def test_mixed_enclosure_contains_point_values(bx, by, seed):
    lo = [np.array([bx[0]]), np.array([by[0]])]
    hi = [np.array([bx[0] + bx[1]]), np.array([by[0] + by[1]])]
    (L, U), = interval_eval(MIXED, lo, hi)
    rng = np.random.default_rng(seed)
    pts = [(lo[0][0], lo[1][0]), (hi[0][0], hi[1][0]), (lo[0][0], hi[1][0])]
    pts += [(rng.uniform(lo[0][0], hi[0][0]), rng.uniform(lo[1][0], hi[1][0]))
            for _ in range(50)]
    for px, py in pts:
        v = np.array(MIXED(px, py)).ravel()
        assert np.all(L.ravel() <= v) and np.all(v <= U.ravel()), (px, py, L, v, U)


@given(c=st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4),
       w=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4), seed=st.integers(0, 2**31 - 1))
def test_falcon_jacobian_enclosure_contains_point_values(c, w, seed):
    xl = np.array([0.0, 0.0, *c[:1], *c[1:]])
    xh = xl + np.array([1.0, 1.0, *w])
    ul, uh = -1000 * np.ones(3), 1000 * np.ones(3)
    (L, U), = interval_eval(FALCON_J, [xl, ul], [xh, uh])
    rng = np.random.default_rng(seed)
    for _ in range(40):
        J = np.array(FALCON_J(rng.uniform(xl, xh), rng.uniform(ul, uh)))
        assert np.all(L <= J) and np.all(J <= U)


def test_monotone_cases_are_exact():
    f = ca.Function("f", [x, y], [ca.vertcat(ca.exp(x), x + 2 * y, x**3, ca.sqrt(y))])
    (L, U), = interval_eval(f, [np.array([0.5]), np.array([1.0])],
                            [np.array([1.5]), np.array([4.0])])
    expect_lo = np.array([np.exp(0.5), 2.5, 0.125, 1.0])
    expect_hi = np.array([np.exp(1.5), 9.5, 3.375, 2.0])
    np.testing.assert_allclose(L.ravel(), expect_lo, rtol=1e-15)
    np.testing.assert_allclose(U.ravel(), expect_hi, rtol=1e-15)
    # outward rounded: never inside the true range
    assert np.all(L.ravel() <= expect_lo) and np.all(U.ravel() >= expect_hi)


def test_non_monotone_known_ranges():
    f = ca.Function("f", [x], [ca.vertcat(ca.sin(x), x**2, ca.fabs(x), ca.cos(x))])
    (L, U), = interval_eval(f, [np.array([-1.0])], [np.array([2.0])])
    np.testing.assert_allclose(L.ravel(), [np.sin(-1.0), 0.0, 0.0, np.cos(2.0)], rtol=1e-14)
    np.testing.assert_allclose(U.ravel(), [1.0, 4.0, 2.0, 1.0], rtol=1e-14)


def test_degenerate_box_encloses_float_evaluation():
    f = ca.Function("f", [x], [0.1 * x + ca.sin(x) / 3.0])
    (L, U), = interval_eval(f, [np.array([0.7])], [np.array([0.7])])
    v = float(f(0.7))
    assert L[0, 0] <= v + 1e-15 and v - 1e-15 <= U[0, 0]
    assert U[0, 0] - L[0, 0] < 1e-14


def test_structural_zeros_and_matrix_shape():
    f = ca.Function("f", [x, y], [ca.vertcat(ca.horzcat(x, 0), ca.horzcat(2 * y, x * y))])
    (L, U), = interval_eval(f, [np.array([1.0]), np.array([2.0])],
                            [np.array([3.0]), np.array([5.0])])
    assert L.shape == (2, 2)
    np.testing.assert_array_equal(L, [[1.0, 0.0], [4.0, 2.0]])
    np.testing.assert_array_equal(U, [[3.0, 0.0], [10.0, 15.0]])


def test_unsupported_operation_raises_at_compile_time():
    f = ca.Function("g", [x], [ca.tanh(x) + x])
    with pytest.raises(UnsupportedOperationError, match="OP_TANH"):
        interval_eval(f, [np.array([0.0])], [np.array([1.0])])


def test_domain_error_is_raised_not_guessed():
    f = ca.Function("h", [x], [ca.sqrt(x)])
    with pytest.raises(IntervalDomainError, match="sqrt"):
        interval_eval(f, [np.array([-1.0])], [np.array([1.0])])
    g = ca.Function("k", [x], [ca.log(x)])
    with pytest.raises(IntervalDomainError, match="log"):
        interval_eval(g, [np.array([-1.0])], [np.array([1.0])])


def test_division_by_interval_containing_zero_is_unbounded():
    f = ca.Function("d", [x], [1 / x])
    (L, U), = interval_eval(f, [np.array([-1.0])], [np.array([1.0])])
    assert L[0, 0] == -np.inf and U[0, 0] == np.inf


def test_bad_boxes_raise_scenario_error():
    with pytest.raises(ScenarioError, match="input 0"):
        interval_eval(MIXED, [np.array([0.0, 1.0]), np.array([0.0])],
                      [np.array([1.0, 2.0]), np.array([1.0])])
    with pytest.raises(ScenarioError, match="exceeds"):
        interval_eval(MIXED, [np.array([1.0]), np.array([0.0])],
                      [np.array([0.0]), np.array([1.0])])
    with pytest.raises(ScenarioError, match="inputs"):
        interval_eval(MIXED, [np.array([1.0])], [np.array([2.0])])


def test_batch_matches_single_and_program_is_cached():
    lo = [np.array([[0.0], [1.0]]), np.array([[0.5], [0.2]])]
    hi = [np.array([[0.3], [1.2]]), np.array([[0.9], [0.4]])]
    (L, U), = interval_eval_many(MIXED, lo, hi)
    for b in range(2):
        (l1, u1), = interval_eval(MIXED, [lo[0][b], lo[1][b]], [hi[0][b], hi[1][b]])
        np.testing.assert_array_equal(L[b], l1)
        np.testing.assert_array_equal(U[b], u1)
    assert compile_interval(MIXED) is compile_interval(MIXED)


def test_continuity_flags_follow_the_jump_operations():
    f = ca.Function("j", [x, y], [ca.vertcat(ca.sign(x) * y, ca.fabs(x) + y, ca.atan2(y, x),
                                             ca.sin(y))])
    prog = compile_interval(f)
    # x away from 0 and the atan2 cut: everything continuous
    (_, ), (cont,) = prog.enclose_with_continuity([np.array([0.5]), np.array([-1.0])],
                                                  [np.array([1.0]), np.array([1.0])])
    assert cont.ravel().tolist() == [True, True, True, True]
    # x straddles 0 with y straddling 0: sign jumps, atan2 crosses its cut; |x| is continuous
    (_, ), (cont,) = prog.enclose_with_continuity([np.array([-1.0]), np.array([-1.0])],
                                                  [np.array([1.0]), np.array([1.0])])
    assert cont.ravel().tolist() == [False, True, False, True]
