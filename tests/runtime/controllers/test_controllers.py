"""Closed-loop behaviour of the four controllers (docs/math.md §5.2, 7, 8), short runs.

The design is built here, independently of the offline pipeline: the paper's P with an LQR
gain (python-control) of the linearised error system at x_d(0) in the reference frame, and the
paper's l_f = 1.86 as L.
"""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.design import Design, make_design
from stmpc_verify.core.problem import Problem, build
from stmpc_verify.runtime.simulate import simulate
from tests.oracles import model_jacobians


def lqr_reference_design(problem: Problem, *, L: float = 1.86, eta: float | None = None
                         ) -> Design:
    """Paper P, LQR K at x_d(0) on the reference-frame error (r_d(0) = 0 for case 1, so the
    frame's own rotation does not enter the linearisation at t = 0)."""
    A, B = model_jacobians(problem, 0.0)
    Tm = problem.frame("reference").matrix(problem.reference.state(0.0))
    K, _, _ = control.lqr(Tm @ A @ Tm.T, Tm @ B, problem.Q, problem.R)
    return make_design(problem, problem.P_given, np.asarray(K), L=L, L_source="test",
                       frame="reference", eta=eta)


def variant(updates: dict) -> Problem:
    return build(load_problem("paper-case1").scenario.with_updates(updates))


@pytest.fixture(scope="module")
def case1() -> tuple[Problem, Design]:
    pb = load_problem("paper-case1")
    return pb, lqr_reference_design(pb)


@pytest.fixture(scope="module")
def quiet() -> tuple[Problem, Design]:
    """No disturbance acting on the plant, a start from which the hard OCP is feasible
    (||x_e(0)||_P ~ 0.35 > r = 0.2), and a design that still declares eta = 0.05."""
    pb0 = load_problem("paper-case1")
    xd0 = pb0.reference.state(0.0)
    x0 = (xd0 + np.array([0.0, 0.1, 0.05, 0.05, 0.0, 0.0])).tolist()
    pb = variant({"x0": x0, "disturbance.profile": "none", "disturbance.eta": 0.05})
    return pb, lqr_reference_design(pb)


def _intervals(log) -> np.ndarray:  # noqa: ANN001
    return np.diff(np.flatnonzero(log.trigger))


def test_periodic_solves_every_control_period(case1) -> None:  # noqa: ANN001
    pb, des = case1
    res = simulate(pb, des, "periodic", duration=1.0)
    s, log = res.summary, res.log
    assert s["ocp_solves"] == 10 == round(1.0 / pb.dt)
    np.testing.assert_array_equal(np.flatnonzero(log.trigger), np.arange(0, 100, 10))
    assert s["ocp_solves"] == int(log.trigger.sum())
    assert s["samples"] == int(log.sample.sum()) == 10
    assert s["soft_solves"] == int(log.soft.sum())
    assert s["failures"] == int(log.failed.sum()) == 0
    assert s["solves_before_Xr"] <= s["ocp_solves"]
    assert s["solve_time"]["max"] == pytest.approx(np.nanmax(log.solve_time[log.trigger]))
    # inputs held over each control period and inside U
    u = log.u[:-1]
    assert np.all(u <= pb.model.u_ub) and np.all(u >= pb.model.u_lb)
    for k in range(10):
        assert np.all(u[10 * k:10 * k + 10] == u[10 * k])


def test_stmpc_enters_terminal_set_without_disturbance(quiet) -> None:  # noqa: ANN001
    pb, des = quiet
    des0 = des.with_eta(0.0)
    res = simulate(pb, des0, "stmpc", duration=3.0, eta=0.0)
    s, log = res.summary, res.log
    assert s["failures"] == 0 and s["soft_solves"] == 0
    assert s["t_enter_Xr"] is not None and s["dual_mode_switch"] == s["t_enter_Xr"]
    j = int(round(s["t_enter_Xr"] / 0.01))
    assert not log.trigger[j:].any()  # no OCP after the switch
    assert np.all(log.mode[j:-1] == 1)
    assert log.V[-1] <= des.r ** 2
    assert log.V[j] <= des.r ** 2 < log.V[0]
    # w_bar = 0: delta_min = inf (null in the strict-JSON summary); intervals are the cap T
    assert np.all(_intervals(log) == 70)
    assert s["design"]["delta_min"] is None and s["design"]["delta_min_capped"] == 0.7
    json.dumps(s, allow_nan=False)


def test_stmpc_sampling_uses_the_plant_integrator(quiet) -> None:  # noqa: ANN001
    """Plant without disturbance, design declaring eta = 0.5: the prediction x_hat is
    integrated by the same RK4 as the plant, so every measured e_i is exactly 0 and the samples
    fall every floor(delta_min / delta_s) steps (Lemma 2: the Gronwall interval from e = 0)
    until the dual-mode switch."""
    pb, des = quiet
    res = simulate(pb, des, "stmpc", duration=1.0, eta=0.5)
    log, s = res.log, res.summary
    L, w = des.L, res.design.wbar
    assert w == pytest.approx(math.sqrt(0.1) * 0.5)  # refined w_bar, velocity block of P
    dmin = math.log(1 + L * 0.04 * math.exp(-L * 0.7) / w) / L  # Lemma 2, consistent
    k = math.floor(dmin / 0.01 + 1e-9)
    assert 1 <= k < 70
    assert s["ocp_solves"] == 1 and s["t_enter_Xr"] is not None
    js = int(round(s["t_enter_Xr"] / 0.01))
    expected = np.arange(0, js + 1, k)
    assert expected[-1] == js and expected.size >= 4
    np.testing.assert_array_equal(np.flatnonzero(log.sample[:js + 1]), expected)
    np.testing.assert_array_equal(log.e_sample[expected[:-1]], 0.0)


def test_stmpc_intervals_at_least_delta_min(case1) -> None:  # noqa: ANN001
    pb, des = case1
    res = simulate(pb, des, "stmpc", duration=2.0, eta=0.05)
    log, s = res.log, res.summary
    dmin = res.design.delta_min
    assert dmin < 0.7
    trig = np.flatnonzero(log.trigger)
    ok = ~log.failed[trig[:-1]]
    iv = np.diff(trig)[ok] * 0.01
    assert iv.size >= 1
    assert np.all(iv >= min(dmin, 0.7) - 0.01 - 1e-12)
    assert np.all(iv <= 0.7 + 1e-12)
    assert s["ocp_solves"] == int(log.trigger.sum())
    assert s["samples"] == int(log.sample.sum()) > s["ocp_solves"]
    assert s["controller_stats"]["grid_violations"] == 0


def test_bound_stmpc_fixed_interval(case1) -> None:  # noqa: ANN001
    pb, des = case1
    res = simulate(pb, des, "bound-stmpc", duration=2.0, eta=0.05)
    log, s = res.log, res.summary
    L, w = des.L, res.design.wbar
    dmin = math.log(1 + L * 0.04 * math.exp(-L * 0.7) / w) / L
    q = math.floor(min(dmin, 0.7) / 0.1 + 1e-9)
    assert s["controller_stats"]["interval"] == pytest.approx(q * 0.1)
    trig = np.flatnonzero(log.trigger)
    assert trig.size >= 2
    assert np.all(np.diff(trig) == 10 * q)
    # no intermediate sampling: before the switch, samples only at triggers
    end = int(round(s["t_enter_Xr"] / 0.01)) if s["t_enter_Xr"] is not None else log.t.size
    np.testing.assert_array_equal(np.flatnonzero(log.sample[:end]), trig[trig < end])


def test_tube_equals_periodic_without_disturbance(quiet) -> None:  # noqa: ANN001
    """With w = 0 the nominal state z equals x (same integrator), the ancillary term vanishes
    and the tube MPC applies exactly what periodic MPC applies."""
    pb, des = quiet
    a = simulate(pb, des, "tube", duration=0.6).log
    b = simulate(pb, des, "periodic", duration=0.6).log
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u[:-1], b.u[:-1])


def test_tube_ancillary_feedback_with_disturbance(case1) -> None:  # noqa: ANN001
    pb, des = case1
    res = simulate(pb, des, "tube", duration=0.5, eta=0.05)
    assert res.summary["ocp_solves"] == 5
    per = simulate(pb, des, "periodic", duration=0.5, eta=0.05)
    # same first solve (z(0) = x(0)), different applied inputs afterwards (z != x)
    np.testing.assert_allclose(res.log.u[0], per.log.u[0], atol=1e-6)
    assert not np.allclose(res.log.u[10:40], per.log.u[10:40])


def test_failed_solves_are_counted_not_applied() -> None:
    pb = variant({"solver.max_iter": 1})
    des = lqr_reference_design(pb)
    res = simulate(pb, des, "stmpc", duration=0.3)
    s, log = res.summary, res.log
    assert s["failures"] == s["ocp_solves"] == 3  # retried every control period
    assert np.all(log.mode[:-1] == 2)
    assert s["fallback_steps"] == 30
    assert all("Maximum_Iterations_Exceeded" in st for st in log.solver_status[log.trigger])
    # fallback = terminal law at the measured state (no previous plan), held for a period
    j = 0
    xe = pb.errors.error(log.x[j], log.x_d[j])
    u = np.clip(log.u_d[j] + des.kappa(pb, xe, log.x_d[j]), pb.model.u_lb, pb.model.u_ub)
    np.testing.assert_allclose(log.u[0:10], np.tile(u, (10, 1)))


def test_same_seed_same_log_other_seed_other_profile() -> None:
    pb = variant({"disturbance.profile": "random", "disturbance.eta": 0.02})
    des = lqr_reference_design(pb)
    a = simulate(pb, des, "stmpc", duration=0.8, seed=3).log
    b = simulate(pb, des, "stmpc", duration=0.8, seed=3).log
    c = simulate(pb, des, "stmpc", duration=0.8, seed=4).log
    assert a.equal_except_timing(b)
    assert not np.allclose(a.w, c.w)
    assert not np.array_equal(a.x, c.x)
    assert np.all(np.linalg.norm(a.w @ pb.model.G.T, axis=1) <= 0.02 + 1e-12)


def test_soft_fallback_policy_from_infeasible_start(case1) -> None:  # noqa: ANN001
    """Case I's x(0) violates (10) at s_1 (||x_e(0)||_P ~ 1.65 > d N = 1.12): the hard OCP
    fails, the soft one is used with positive slack; later solves try soft first and return to
    the hard OCP once the slack is zero."""
    pb, des = case1
    res = simulate(pb, des, "periodic", duration=1.5)
    log, s = res.log, res.summary
    trig = np.flatnonzero(log.trigger)
    st = log.solver_status[trig]
    assert st[0].startswith("hard:") and "|soft:Solve_Succeeded" in st[0]
    assert log.soft[0] and log.slack[0] > 1e-3
    assert st[1].startswith("soft:")
    assert not log.soft[trig[-1]] and st[-1].startswith("hard:") and log.slack[trig[-1]] == 0
    assert s["soft_solves"] == int(log.soft.sum()) < s["ocp_solves"]
    assert s["slack_total"] == pytest.approx(float(np.sum(log.slack[log.soft])))
    assert s["failures"] == 0
