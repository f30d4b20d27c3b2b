"""Terminal region: closed-form admissible ellipsoid, the published Chen & Allgoewer region,
verdict flips when a certified radius is scaled up, and the structural failure of a diagonal
terminal weight (docs/math.md §6)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.offline.terminal import (
    TerminalSystem,
    assumption2_evidence,
    assumption2_sound,
    input_admissibility,
    input_radius,
    lqr_gain,
    terminal_region,
    terminal_system,
)


def _linear_system(A, B, Q, R, u_d, lb, ub) -> TerminalSystem:
    nx, nu = B.shape
    e, u, t = ca.SX.sym("e", nx), ca.SX.sym("u", nu), ca.SX.sym("t")
    F = ca.Function("F", [e, u, t], [ca.mtimes(ca.DM(A), e) + ca.mtimes(ca.DM(B), u)])
    Qf = ca.Function("Q", [t], [ca.DM(Q)])
    ud = ca.Function("ud", [t], [ca.DM(np.asarray(u_d, float))])
    return TerminalSystem(F, Qf, R, ud, lb, ub, (0.0, 0.0), name="linear")


def _chen_allgower() -> TerminalSystem:
    mu = 0.5
    e, u, t = ca.SX.sym("e", 2), ca.SX.sym("u", 1), ca.SX.sym("t")
    rhs = ca.vertcat(e[1] + u[0] * (mu + (1 - mu) * e[0]), e[0] + u[0] * (mu - 4 * (1 - mu) * e[1]))
    F = ca.Function("F", [e, u, t], [rhs])
    Qf = ca.Function("Q", [t], [ca.DM(0.5 * np.eye(2))])
    ud = ca.Function("ud", [t], [ca.DM.zeros(1)])
    return TerminalSystem(F, Qf, np.eye(1), ud, [-2.0], [2.0], (0.0, 0.0), name="chen-allgower")


# Published (Chen & Allgoewer, Automatica 1998): u = -K x, K = [2.118, 2.118],
# P = [[16.5926, 11.5926], [11.5926, 16.5926]], region x^T P x <= alpha = 0.7.
CA_K = np.array([[2.118, 2.118]])
CA_P = np.array([[16.5926, 11.5926], [11.5926, 16.5926]])
CA_ALPHA = 0.7


def test_input_radius_closed_form_symmetric_and_asymmetric() -> None:
    A = np.array([[0.0, 1.0], [-1.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    P = np.diag([2.0, 1.0])
    K = np.array([[1.0, 1.0]])
    # K P^-1 K^T = 1/2 + 1 = 1.5
    sym = _linear_system(A, B, np.eye(2), np.eye(1), [0.0], [-3.0], [3.0])
    assert input_radius(sym, P, K)["r_u"] == pytest.approx(3.0 / math.sqrt(1.5), rel=1e-12)
    # u_d = 0.3 in [-1, 2]: margin min(2 - 0.3, 0.3 + 1) = 1.3
    asym = _linear_system(A, B, np.eye(2), np.eye(1), [0.3], [-1.0], [2.0])
    r_u = input_radius(asym, P, K)["r_u"]
    assert r_u == pytest.approx(1.3 / math.sqrt(1.5), rel=1e-12)
    peak, margin = input_admissibility(asym, P, K, None, r_u)
    assert margin == pytest.approx(0.0, abs=1e-12)
    assert peak == pytest.approx(0.3 + 1.3, rel=1e-12)
    assert input_admissibility(asym, P, K, None, 1.1 * r_u)[1] < 0


def test_linear_system_region_is_the_input_ellipsoid_at_every_level() -> None:
    # With the LQR pair V_dot + E = 0 identically; with P = 2 P_ric
    # V_dot + E = -(Q + K^T R K) < 0 everywhere; only the input bound limits the region.
    A = np.array([[0.0, 1.0], [2.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    K, Pr = lqr_gain(A, B, Q, R)
    P = 2 * Pr
    sys = _linear_system(A, B, Q, R, [0.0], [-5.0], [5.0])
    expected = 5.0 / math.sqrt((K @ np.linalg.inv(P) @ K.T).item())
    res = terminal_region(sys, P, K, alpha=0.5, samples=500, starts=4, seed=3)
    assert res.r_input == pytest.approx(expected, rel=1e-12)
    for level in ("sampled", "worst-case-search", "sound"):
        assert res.r[level] == pytest.approx(expected, rel=1e-12)
        assert res.d[level] == pytest.approx(0.5 * expected, rel=1e-12)


def test_chen_allgower_published_region_holds_and_is_nearly_tight() -> None:
    sys = _chen_allgower()
    r_pub = math.sqrt(CA_ALPHA)
    ev = assumption2_evidence(sys, CA_P, CA_K, None, r_pub, seed=1, samples=3000, starts=8,
                              levels=("sampled", "worst-case-search"))
    assert ev["sampled"]["holds"] and ev["worst-case-search"]["holds"]
    res = terminal_region(sys, CA_P, CA_K, samples=3000, starts=8, seed=1,
                          levels=("sampled", "worst-case-search"))
    r2 = res.r["worst-case-search"] ** 2
    # the published alpha is a valid, slightly conservative level: our largest level is at
    # least 0.7 and within 10 % of it
    assert CA_ALPHA * 0.99 <= r2 <= CA_ALPHA * 1.1
    # the input constraint |u| <= 2 is not the active one here: 4 / (K P^-1 K^T) >> 0.7
    assert res.r_input ** 2 == pytest.approx(4.0 / (CA_K @ np.linalg.inv(CA_P) @ CA_K.T).item(),
                                             rel=1e-9)


def test_scaling_a_certified_radius_up_flips_the_verdict() -> None:
    sys = _chen_allgower()
    res = terminal_region(sys, CA_P, CA_K, samples=2000, starts=8, seed=2,
                          levels=("sampled", "worst-case-search"))
    r = res.r["worst-case-search"]
    ok = assumption2_evidence(sys, CA_P, CA_K, None, r, seed=2, samples=2000, starts=8,
                              levels=("worst-case-search",))
    bad = assumption2_evidence(sys, CA_P, CA_K, None, 1.3 * r, seed=2, samples=2000,
                               starts=8, levels=("worst-case-search",))
    assert ok["worst-case-search"]["holds"]
    assert not bad["worst-case-search"]["holds"]
    assert bad["worst-case-search"]["max_value"] > 0
    # scaling P down (the same as scaling r up) flips it as well
    bad_P = assumption2_evidence(sys, CA_P / 1.7, CA_K, None, r, seed=2, samples=2000,
                                 starts=8, levels=("worst-case-search",))
    assert not bad_P["worst-case-search"]["holds"]


def test_sound_level_certifies_small_radius_and_refuses_a_large_one() -> None:
    sys = _chen_allgower()
    small = assumption2_sound(sys, CA_P, CA_K, 0.01)
    assert small["verdict"] == "holds"
    big = assumption2_sound(sys, CA_P, CA_K, 1.5)   # beyond the true region (~0.85)
    assert big["verdict"] != "holds"


@pytest.fixture(scope="module")
def case1():
    return load_problem("paper-case1")


@pytest.mark.parametrize("r", [1e-3, 0.2])
def test_paper_diagonal_P_fails_assumption2_for_pure_position_errors(case1, r: float) -> None:
    # docs/math.md §6: with a zero position-velocity block, V_dot = 0 for a pure position error,
    # so V_dot + E = E > 0 for any kappa and any radius.
    sys = terminal_system(case1, "reference")
    P = case1.P_given
    K = lqr_gain(*[np.array(m) for m in sys.jacobians(np.zeros(6), np.zeros(3), 1.0)],
                 sys.Q_at(1.0), sys.R)[0]
    for t in (0.0, 4.0, 9.5):
        e = np.zeros(6)
        e[0] = r / math.sqrt(P[0, 0])
        g = sys.vdot_plus_e(e[:, None], np.array([t]), P, K)[0]
        E = float(e @ sys.Q_at(t) @ e + (K @ e) @ sys.R @ (K @ e))
        assert g == pytest.approx(E, rel=1e-9)
        assert g > 0
    ev = assumption2_evidence(case1, P, K, "reference", r, samples=500, starts=4,
                              levels=("sampled", "worst-case-search"))
    assert not ev["sampled"]["holds"]
    assert not ev["worst-case-search"]["holds"]
