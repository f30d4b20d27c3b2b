"""``OCP.violation()`` against an independent computation (issue 8 §1, third missing test):
numpy RK4 of the toy model's right-hand side written out here, input bounds, and constraint
(10) at **every** node ``j = 1..N`` including the terminal one. A re-check that skips the
terminal node (the reviewer's bug) fails this test (the broken variant below)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core.ocp import OCP


def _f(x: np.ndarray, u: np.ndarray, c: float) -> np.ndarray:
    """tests/toy_models.py damped point, w = 0, written out independently."""
    return np.array([x[2], x[3], u[0] - c * x[2], u[1] - c * x[3]])


def independent_violation(pb, design, X, U, x, xd) -> float:  # noqa: ANN001
    sc = pb.scenario
    c = float(sc.model.params["c"])
    dt, sub = sc.horizon.control_period, sc.horizon.substeps
    N = U.shape[0]
    v = [float(np.abs(X[0] - x).max())]
    for j in range(N):
        y, hs = np.array(X[j], float), dt / sub
        for _ in range(sub):
            k1 = _f(y, U[j], c)
            k2 = _f(y + hs / 2 * k1, U[j], c)
            k3 = _f(y + hs / 2 * k2, U[j], c)
            k4 = _f(y + hs * k3, U[j], c)
            y = y + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        v.append(float(np.abs(X[j + 1] - y).max()))
    a = float(sc.model.params["a_max"])
    v.append(float(np.max(np.abs(U) - a, initial=0.0)))
    for j in range(1, N + 1):
        e = X[j] - xd[:, j]  # inertial frame, no angles on the toy
        v.append(math.sqrt(float(e @ design.P @ e)) - design.d * N / j)
    return max(max(v), 0.0)


@pytest.fixture(scope="module")
def toy_ocp(toy):  # noqa: ANN001,ANN201
    _sc, pb, design = toy
    ocp = OCP(pb, design)
    sol = ocp.solve(np.asarray(pb.x0, float), 0.0)
    assert sol.success
    return pb, design, ocp, sol


@given(node=st.integers(0, 10), comp=st.integers(0, 3),
       delta=st.floats(-3.0, 3.0, allow_nan=False), du=st.floats(-2.0, 2.0))
def test_violation_matches_independent(toy_ocp, node: int, comp: int, delta: float,
                                       du: float) -> None:  # noqa: ANN001
    pb, design, ocp, sol = toy_ocp
    X, U = sol.x.copy(), sol.u.copy()
    X[node, comp] += delta
    U[min(node, U.shape[0] - 1), comp % 2] += du
    xd, _ = ocp.reference_window(0.0)
    x = np.asarray(pb.x0, float)
    got = ocp.violation(X, U, np.zeros(ocp.N), x, xd)
    want = independent_violation(pb, design, X, U, x, xd)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


def _terminal_push(toy_ocp):  # noqa: ANN001,ANN202
    """The solution with only its terminal state moved outside X_d (by 0.5 in P-norm)."""
    pb, design, ocp, sol = toy_ocp
    X = sol.x.copy()
    xd, _ = ocp.reference_window(0.0)
    e = X[-1] - xd[:, -1]
    n = math.sqrt(float(e @ design.P @ e))
    X[-1] = xd[:, -1] + e * (design.d + 0.5) / n
    return X, xd


def test_terminal_node_is_checked(toy_ocp) -> None:  # noqa: ANN001
    pb, design, ocp, sol = toy_ocp
    X, xd = _terminal_push(toy_ocp)
    x = np.asarray(pb.x0, float)
    got = ocp.violation(X, sol.u, np.zeros(ocp.N), x, xd)
    assert got >= 0.5 - 1e-9  # the dynamics gap into node N is also seen, so >= not ==
    assert got == pytest.approx(independent_violation(pb, design, X, sol.u, x, xd), abs=1e-9)


def test_broken_recheck_skipping_terminal_node_is_caught(toy_ocp,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """Broken variant: (10) re-checked at j = 1..N-1 only, and the dynamics gap of the last
    interval ignored too (the terminal node skipped). The comparison must then fail."""
    pb, design, ocp, sol = toy_ocp
    orig = OCP.violation

    def skip_terminal(self, X, U, S, x, xd):  # noqa: ANN001,ANN202
        Xs = np.vstack([X[:-1], np.asarray(pb.step(X[-2], U[-1], np.zeros(2))).ravel()])
        return orig(self, Xs, U, S, x, xd)

    monkeypatch.setattr(OCP, "violation", skip_terminal)
    with pytest.raises(AssertionError):
        test_terminal_node_is_checked(toy_ocp)
