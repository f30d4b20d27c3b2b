"""``BufferedCall`` returns bitwise what an ordinary CasADi call returns."""

from __future__ import annotations

import pickle

import casadi as ca
import numpy as np
import pytest

from stmpc_verify.core.callbuf import BufferedCall, lru


def test_buffered_call_equals_the_ordinary_call() -> None:
    x = ca.SX.sym("x", 3)
    A = ca.SX.sym("A", 3, 4)
    f = ca.Function("f", [x, A], [ca.sin(x) * 2.5, ca.mtimes(A.T, x) + ca.exp(A[0, 0])])
    g = f.map(5)
    rng = np.random.default_rng(1)
    X, M = rng.normal(size=(3, 5)), rng.normal(size=(3, 20))
    want = [np.asarray(o) for o in g(X, M)]
    got = BufferedCall(g)(X, M)
    assert [w.shape for w in want] == [o.shape for o in got]
    assert all(np.array_equal(w, o) for w, o in zip(want, got, strict=True))
    # outputs are copies: a second call does not change the first result (also for a
    # column output, whose reshape is a view of the buffer)
    again = BufferedCall(g)
    first = again(X, M)[0]
    again(X + 1.0, M)
    assert np.array_equal(first, want[0])
    col = BufferedCall(f)
    c1 = col(X[:, 0], M[:, :4])[0]
    col(X[:, 1], M[:, :4])
    assert c1.shape == (3, 1) and np.array_equal(c1, np.asarray(f(X[:, 0], M[:, :4])[0]))


def test_sparse_outputs_are_returned_dense_and_sparse_inputs_refused() -> None:
    x = ca.SX.sym("x", 3)
    z = ca.SX(1, 1)  # a structural zero
    f = ca.Function("f", [x], [ca.vertcat(ca.horzcat(ca.cos(x[0]), z, x[1]),
                                          ca.horzcat(z, z, ca.sin(x[2])))]).map(4)
    X = np.random.default_rng(2).normal(size=(3, 4))
    want = np.asarray(f(X))
    got = BufferedCall(f)(X)[0]
    assert not f.sparsity_out(0).is_dense() and np.array_equal(got, want)
    y = ca.SX.sym("y", ca.Sparsity.diag(2))
    with pytest.raises(ValueError, match="not dense"):
        BufferedCall(ca.Function("g", [y], [y * 2]))


def test_pickles_by_its_function() -> None:
    x = ca.SX.sym("x", 2)
    bc = BufferedCall(ca.Function("f", [x], [x * 3.0]))
    back = pickle.loads(pickle.dumps(bc))
    assert np.array_equal(back(np.array([1.0, 2.0]))[0], bc(np.array([1.0, 2.0]))[0])


def test_lru_keeps_the_most_recent_entries() -> None:
    cache: dict = {}
    made: list[int] = []

    def maker(k: int):  # noqa: ANN202
        return lambda: made.append(k) or k * 10

    for k in (1, 2, 3, 1, 4):  # 1 is used again before 4 arrives: 2 is dropped
        assert lru(cache, "t", k, maker(k), size=3) == k * 10
    assert made == [1, 2, 3, 4]
    assert lru(cache, "t", 1, maker(1), size=3) == 10 and made == [1, 2, 3, 4]
    assert lru(cache, "t", 2, maker(2), size=3) == 20 and made == [1, 2, 3, 4, 2]
