"""LQR terminal ingredients: analytic oracles (scalar Riccati, Chen & Allgoewer 1998) and the
linearisation of the reference-frame error dynamics against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stmpc_verify import SolverError, load_problem
from stmpc_verify.offline.terminal import chen_allgower_P, linearize_error, lqr_gain


@pytest.mark.parametrize(("a", "b", "q", "r"), [(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 3.0, 0.1),
                                                (0.3, 2.0, 10.0, 4.0)])
def test_scalar_lqr_matches_closed_form(a: float, b: float, q: float, r: float) -> None:
    # xdot = a x + b u, J = int q x^2 + r u^2: S = (a + sqrt(a^2 + b^2 q / r)) r / b^2, K = b S / r
    S = (a + math.sqrt(a * a + b * b * q / r)) * r / (b * b)
    K, P = lqr_gain(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert P[0, 0] == pytest.approx(S, rel=1e-9)
    assert K[0, 0] == pytest.approx(b * S / r, rel=1e-9)


def test_lqr_unstabilisable_raises() -> None:
    with pytest.raises(SolverError, match="control.lqr"):
        lqr_gain(np.array([[1.0]]), np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]))


def test_chen_allgower_published_terminal_weight() -> None:
    # Chen & Allgoewer, Automatica 34(10) 1998, example: linearisation at the origin of
    # x1' = x2 + u (mu + (1 - mu) x1), x2' = x1 + u (mu - 4 (1 - mu) x2), mu = 0.5,
    # Q = 0.5 I, R = 1, kappa = 0.95. Published: K = [2.118, 2.118],
    # P = [[16.5926, 11.5926], [11.5926, 16.5926]].
    mu = 0.5
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    B = np.array([[mu], [mu]])
    K, P = chen_allgower_P(A, B, 0.5 * np.eye(2), np.eye(1), 0.95)
    assert np.allclose(K, [[2.118, 2.118]], atol=5e-4)
    assert np.allclose(P, [[16.5926, 11.5926], [11.5926, 16.5926]], atol=5e-4)


def test_chen_allgower_kappa_too_large_raises() -> None:
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    B = np.array([[0.5], [0.5]])
    with pytest.raises(SolverError, match="kappa"):
        chen_allgower_P(A, B, 0.5 * np.eye(2), np.eye(1), 100.0)


@pytest.fixture(scope="module")
def case1():
    return load_problem("paper-case1")


@pytest.mark.parametrize("t", [0.5, 3.7, 11.2])
def test_reference_frame_linearisation_has_rotation_term(case1, t: float) -> None:
    # A_ref = T A_in T^T + Tdot T^T, B_ref = T B_in; Tdot by central differences of the
    # numpy frame matrix along the (unwrapped) reference -- an independent path.
    A_in, B_in = linearize_error(case1, t, "inertial")
    A_ref, B_ref = linearize_error(case1, t, "reference")
    T = case1.frame("reference").matrix(case1.reference.state(t))
    h = 1e-5
    Tdot = (case1.frame("reference").matrix(case1.reference.state(t + h))
            - case1.frame("reference").matrix(case1.reference.state(t - h))) / (2 * h)
    assert np.allclose(B_ref, T @ B_in, atol=1e-12)
    assert np.allclose(A_ref, T @ A_in @ T.T + Tdot @ T.T, atol=1e-7)
    assert np.abs(Tdot).max() > 0


def test_inertial_linearisation_matches_finite_differences(case1) -> None:
    t = 5.0
    A, B = linearize_error(case1, t, "inertial")
    xd, ud = case1.reference.state(t), case1.reference.input(t)
    f = case1.errors.f_e
    n0 = np.zeros(6)
    h = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        col = (np.array(f(d, np.zeros(3), n0, xd, ud)).ravel()
               - np.array(f(-d, np.zeros(3), n0, xd, ud)).ravel()) / (2 * h)
        assert np.allclose(A[:, i], col, atol=1e-6)
    assert B.shape == (6, 3)
