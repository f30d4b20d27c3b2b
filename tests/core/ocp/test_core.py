"""Tests of the OCP of paper eqs. (6)-(10) (docs/math.md §4, §8): :mod:`stmpc_verify.core.ocp`.

Every check of a returned solution is recomputed here in numpy from the problem's own pieces
(``problem.step``, ``problem.error``, ``design.norm_P``, the scenario's Q and R), not taken from
the OCP object.
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca
import control
import numpy as np
import pytest

from stmpc_verify import ScenarioError, load_problem
from stmpc_verify.core.design import Design, make_design
from stmpc_verify.core.ocp import OCP, OCPSolution, get_ocp
from tests.oracles import model_jacobians

#: A small error from the reference at t0 = 0 for which the hard OCP is feasible with the LQR P.
SMALL_ERROR = np.array([0.02, -0.02, 0.02, 0.01, 0.0, 0.0])


@cache
def _problem():
    return load_problem("paper-case1")


@cache
def _lqr_design() -> Design:
    """LQR Riccati ``P`` of the error system linearised at ``x_d(0)`` (CasADi jacobians),
    inertial error coordinates, by python-control."""
    pb = _problem()
    A, B = model_jacobians(pb, 0.0)
    K, S, _ = control.lqr(A, B, pb.Q, pb.R)
    return make_design(pb, S, K, L=1.86, L_source="test", frame="inertial")


@cache
def _paper_design() -> Design:
    """The paper's diagonal P (``problem.P_given``) with the LQR gain, scenario frame."""
    pb = _problem()
    return make_design(pb, pb.P_given, _lqr_design().K, L=1.86, L_source="test")


def _numpy_cost(pb, des: Design, sol: OCPSolution) -> float:
    """Left-rectangle quadrature of eq. (6) on the grid, recomputed in numpy."""
    J = 0.0
    for j in range(pb.N):
        t = sol.t0 + j * pb.dt
        e = pb.error(sol.x[j], t)
        ue = sol.u[j] - pb.reference.input(t)
        J += pb.dt * (e @ pb.Q @ e + ue @ pb.R @ ue)
    tN = sol.t0 + pb.N * pb.dt
    xdN = pb.reference.state(tN)
    return J + des.norm_P(pb, pb.error(sol.x[pb.N], tN), xdN) ** 2


def _check_solution(pb, des: Design, sol: OCPSolution, x0: np.ndarray, slack_ok: bool = False):
    N, dt = pb.N, pb.dt
    assert sol.u.shape == (N, pb.model.nu) and sol.x.shape == (N + 1, pb.model.nx)
    np.testing.assert_array_equal(sol.x[0], x0)
    assert np.all(sol.u <= pb.model.u_ub) and np.all(sol.u >= pb.model.u_lb)
    w0 = np.zeros(pb.model.nw)
    for j in range(N):
        xn = np.asarray(pb.step(sol.x[j], sol.u[j], w0)).ravel()
        np.testing.assert_allclose(sol.x[j + 1], xn, rtol=0, atol=1e-8)
    for j in range(1, N + 1):
        t = sol.t0 + j * dt
        nrm = des.norm_P(pb, pb.error(sol.x[j], t), pb.reference.state(t))
        allowed = des.d * N / j + (sol.slacks[j - 1] if slack_ok else 0.0)
        assert nrm <= allowed + 1e-7, f"(10) violated at node {j}: {nrm} > {allowed}"


@pytest.mark.parametrize("backend", ["ipopt", "sqp", "fatrop"])
def test_feasible_start_solves_and_satisfies_every_constraint(backend):
    pb, des = _problem(), _lqr_design()
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    sol = get_ocp(pb, des, backend).solve(x0, 0.0)
    assert sol.success, sol.status
    assert sol.backend == backend and sol.t0 == 0.0 and sol.slack == 0.0
    assert sol.iterations >= 1 and sol.solve_time > 0
    _check_solution(pb, des, sol, x0)
    assert sol.cost == pytest.approx(_numpy_cost(pb, des, sol), rel=1e-9)


def test_paper_P_reference_frame_feasible_start():
    pb, des = _problem(), _paper_design()
    assert des.frame == "reference"
    x0 = pb.reference.state(3.0) + np.array([0.05, -0.05, 0.05, 0.02, 0.01, 0.0])
    sol = get_ocp(pb, des, "ipopt").solve(x0, 3.0)
    assert sol.success, sol.status
    _check_solution(pb, des, sol, x0)
    assert sol.cost == pytest.approx(_numpy_cost(pb, des, sol), rel=1e-9)


@pytest.mark.parametrize("backend", ["ipopt", "sqp"])
def test_soft_ocp_has_zero_slack_and_the_hard_solution_when_feasible(backend):
    pb, des = _problem(), _lqr_design()
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    hard = get_ocp(pb, des, backend).solve(x0, 0.0)
    soft = get_ocp(pb, des, backend, soft=True).solve(x0, 0.0)
    assert hard.success and soft.success, (hard.status, soft.status)
    assert soft.slack <= 1e-7
    assert soft.cost == pytest.approx(hard.cost, rel=1e-6)
    np.testing.assert_allclose(soft.u, hard.u, rtol=0, atol=1e-3)


@pytest.mark.parametrize("backend", ["ipopt", "sqp"])
def test_soft_ocp_needs_slack_where_the_hard_ocp_is_infeasible(backend):
    """A 3 m lateral offset with the paper's P: infeasible for (10) at node 1 by an analytic
    argument, so the hard OCP must fail and the soft one must pay at least the analytic slack.

    ``||e||_P >= sqrt(10) ||e_pos||`` (P's position block is 10 I, rotation invariant).  In
    0.1 s the vehicle moves at most 0.1 * 5 m/s (its speed starts at u_d(0) = 0.63 m/s and
    |tau| <= 1000 N on masses >= 283.6 kg gives accelerations far below 40 m/s^2), the
    reference at most 0.1 * max u_d = 0.063 m, so ``||e_pos(0.1)|| >= 3 - 0.5 - 0.07``.
    """
    pb, des = _problem(), _paper_design()
    x0 = pb.reference.state(0.0) + np.array([0.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    s1_lower = math.sqrt(10.0) * (3.0 - 0.5 - 0.07) - des.d * pb.N / 1
    hard = get_ocp(pb, des, backend).solve(x0, 0.0)
    assert not hard.success
    soft = get_ocp(pb, des, backend, soft=True).solve(x0, 0.0)
    assert soft.success, soft.status
    assert soft.slacks[0] >= s1_lower
    assert soft.slack >= soft.slacks[0] > 0
    _check_solution(pb, des, soft, x0, slack_ok=True)


def test_get_ocp_builds_once_per_configuration():
    pb, des = _problem(), _lqr_design()
    a = get_ocp(pb, des, "ipopt")
    assert get_ocp(pb, des, "ipopt") is a
    assert get_ocp(pb, des, "ipopt", soft=True) is not a
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    solver = a._solver
    a.solve(x0, 0.0)
    a.solve(x0, 0.0)
    assert a.n_builds == 1 and a._solver is solver


def test_warm_start_from_own_solution_reproduces_it():
    pb, des = _problem(), _lqr_design()
    ocp = get_ocp(pb, des, "sqp")
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    cold = ocp.solve(x0, 0.0)
    warm = ocp.solve(x0, 0.0, warm=cold.shifted(0))
    assert cold.success and warm.success
    np.testing.assert_allclose(warm.u, cold.u, rtol=0, atol=1e-6)
    assert warm.iterations <= cold.iterations


def test_shifted_moves_the_guess_by_whole_grid_points():
    N, nx, nu = 7, 6, 3
    u = np.arange(N * nu, dtype=float).reshape(N, nu)
    x = np.arange((N + 1) * nx, dtype=float).reshape(N + 1, nx)
    sol = OCPSolution(success=True, status="s", backend="ipopt", t0=1.0, cost=0.0, u=u, x=x,
                      slack=0.0, iterations=1, solve_time=0.0, dt=0.1, slacks=np.zeros(N))
    sh = sol.shifted(2)
    assert sh.t0 == pytest.approx(1.2)
    np.testing.assert_array_equal(sh.u[:N - 2], u[2:])
    np.testing.assert_array_equal(sh.u[N - 2:], np.repeat(u[-1:], 2, axis=0))
    np.testing.assert_array_equal(sh.x[:N - 1], x[2:])
    np.testing.assert_array_equal(sh.x[N - 1:], np.repeat(x[-1:], 2, axis=0))
    with pytest.raises(ScenarioError, match="steps"):
        sol.shifted(N + 1)
    with pytest.raises(ScenarioError, match="steps"):
        sol.shifted(-1)


def test_bad_inputs_are_scenario_errors():
    pb, des = _problem(), _lqr_design()
    with pytest.raises(ScenarioError, match="unknown OCP backend 'acados'"):
        OCP(pb, des, backend="acados")
    ocp = get_ocp(pb, des, "ipopt")
    with pytest.raises(ScenarioError, match="6 finite numbers"):
        ocp.solve(np.full(6, np.nan), 0.0)
    with pytest.raises(ScenarioError, match="t0"):
        ocp.solve(pb.x0, -1.0)


def test_sqp_stagewise_derivatives_equal_casadi_ad():
    """The stage-assembled Jacobian and Hessian of the sqp backend against CasADi's AD of the
    same NLP functions (random point, random multipliers)."""
    pb, des = _problem(), _paper_design()
    ocp = get_ocp(pb, des, "sqp", soft=True)
    fn = ocp._functions  # compiled when a C compiler is available
    W = ca.MX.sym("w", ocp.nw)
    p = ca.MX.sym("p", ocp.np)
    lf = ca.MX.sym("lf")
    lg = ca.MX.sym("lg", ocp.ng)
    f, g = ocp._functions_sym["nlp"](W, p)
    ad_J = ca.Function("adJ", [W, p], [ca.gradient(f, W), ca.jacobian(g, W)])
    ad_H = ca.Function("adH", [W, p, lf, lg], [ca.hessian(lf * f + ca.dot(lg, g), W)[0]])
    rng = np.random.default_rng(7)
    xd, ud = ocp.reference_window(2.0)
    w = rng.normal(size=ocp.nw)
    w[ocp._iu.ravel()] *= 100
    pv = ocp._param_values(xd[:, 0] + 0.1, xd, ud)
    lam = rng.normal(size=ocp.ng)
    gf, jg = ad_J(w, pv)
    _, gf2, _, jg2 = fn["jac_fg"](w, pv)
    np.testing.assert_allclose(np.array(gf2), np.array(gf), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(np.array(jg2), np.array(jg), rtol=1e-10, atol=1e-9)
    H = np.array(ad_H(w, pv, 0.7, lam))
    H2 = np.array(fn["hess_lag"](w, pv, 0.7, lam))
    np.testing.assert_allclose(H2, H, rtol=1e-9, atol=1e-7 * np.abs(H).max())


def test_fast_backend_solves_like_ipopt_and_is_rechecked():
    pb, des = _problem(), _lqr_design()
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    ref = get_ocp(pb, des, "ipopt").solve(x0, 0.0)
    sol = get_ocp(pb, des, "fast").solve(x0, 0.0)
    assert sol.success and sol.backend == "fast" and sol.fallback_from is None, sol.status
    _check_solution(pb, des, sol, x0)
    np.testing.assert_allclose(sol.u[0], ref.u[0], rtol=1e-7, atol=1e-6)
    assert sol.cost == pytest.approx(_numpy_cost(pb, des, sol), rel=1e-9)


def test_fast_backend_falls_back_to_ipopt_when_it_fails():
    """A fast solve capped at one SQP iteration cannot converge from a cold guess: it must
    be re-solved by IPOPT, say so in its status, and give IPOPT's solution."""
    pb, des = _problem(), _lqr_design()
    x0 = pb.reference.state(0.0) + SMALL_ERROR
    capped = OCP(pb, des, "fast", fast={"max_iter": 1})
    alone = capped.solve(x0, 0.0, fallback=False)
    assert not alone.success and alone.fallback_from is None
    sol = capped.solve(x0, 0.0)
    assert sol.success and sol.backend == "ipopt" and sol.fallback_from == "fast"
    assert sol.status.startswith("fast:") and ">ipopt:" in sol.status
    ref = get_ocp(pb, des, "ipopt").solve(x0, 0.0)
    np.testing.assert_allclose(sol.u, ref.u, rtol=0, atol=1e-9)
    _check_solution(pb, des, sol, x0)


def test_ocp_cache_is_keyed_on_content_not_identity():
    pb, des = _problem(), _lqr_design()
    same = Design.from_data(des.to_data())  # another object, the same data
    assert same is not des
    assert get_ocp(pb, des, "ipopt") is get_ocp(pb, same, "ipopt")
    other = make_design(pb, des.P, des.K, L=1.86, L_source="test", frame="inertial",
                        d=0.5 * des.d)
    assert get_ocp(pb, other, "ipopt") is not get_ocp(pb, des, "ipopt")
    assert get_ocp(pb, des, "fast") is not get_ocp(pb, des, "sqp")


def test_numpy_recheck_catches_each_kind_of_violation():
    """The re-check behind ``success``: a solution with a dynamics gap, an input outside U or
    (10) exceeded must show that violation."""
    pb, des = _problem(), _paper_design()
    ocp = get_ocp(pb, des, "fast")
    x0 = pb.reference.state(3.0) + np.array([0.05, -0.05, 0.05, 0.02, 0.01, 0.0])
    sol = ocp.solve(x0, 3.0)
    assert sol.success and sol.violation <= 1e-6
    xd, _ = ocp.reference_window(3.0)
    S = np.zeros(pb.N)
    assert ocp.violation(sol.x, sol.u, S, x0, xd) <= 1e-6
    X = sol.x.copy()
    X[3, 1] += 1e-3  # dynamics gap at nodes 2->3 and 3->4
    assert ocp.violation(X, sol.u, S, x0, xd) >= 0.9e-3
    U = sol.u.copy()
    U[2, 0] = pb.model.u_ub[0] + 0.5
    assert ocp.violation(sol.x, U, S, x0, xd) >= 0.5
    # (10) alone: the same (dynamically consistent) solution against a 1000x smaller d; the
    # expected violation recomputed here with design.norm_P
    tight = make_design(pb, des.P, des.K, L=1.86, L_source="test", d=des.d * 1e-3)
    expect = max(des.norm_P(pb, pb.error(sol.x[j], 3.0 + j * pb.dt), xd[:, j])
                 - tight.d * pb.N / j for j in range(1, pb.N + 1))
    assert expect > 1e-3
    got = get_ocp(pb, tight, "fast").violation(sol.x, sol.u, S, x0, xd)
    assert got == pytest.approx(expect, rel=1e-9, abs=1e-9)
