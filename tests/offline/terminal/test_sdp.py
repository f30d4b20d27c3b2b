"""Common-Lyapunov SDP: the numpy re-check, infeasibility reported as a solver failure, and
the paper-case1 reference-frame design (re-checked independently along the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify import ScenarioError, SolverError, build, load_scenario
from stmpc_verify.offline.terminal import (
    assumption2_evidence,
    clear_cache,
    design_terminal,
    linearize_error,
    lqr_gain,
    recheck,
    solve_common_lyapunov,
)


def test_recheck_accepts_lyapunov_pair_and_rejects_a_corrupted_one() -> None:
    A = np.array([[0.0, 1.0], [2.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.eye(2), np.eye(1)
    K, P = lqr_gain(A, B, Q, R)
    good = recheck(2 * P, K, [A], [B], [Q], R)        # V_dot + E = -(Q + K^T R K)
    assert good["ok"] and good["max_block_eig"] < 0
    bad = recheck(2 * P, -K, [A], [B], [Q], R)        # sign error in the gain
    assert not bad["ok"] and bad["max_block_eig"] > 0
    indefinite = recheck(np.diag([1.0, -1.0]), K, [A], [B], [Q], R)
    assert not indefinite["ok"]


def test_sdp_on_a_linear_system_satisfies_every_block() -> None:
    A1 = np.array([[0.0, 1.0], [1.0, -0.5]])
    A2 = np.array([[0.0, 1.0], [-1.0, 0.5]])
    B = np.array([[0.0], [1.0]])
    res = solve_common_lyapunov([A1, A2], [B, B], [np.eye(2)] * 2, np.eye(1),
                                np.zeros((1, 3)), np.array([-10.0]), np.array([10.0]),
                                objective="min-lambda-max")
    for A in (A1, A2):
        AK = A - B @ res.K
        N = AK.T @ res.P + res.P @ AK + np.eye(2) + res.K.T @ res.K
        assert np.linalg.eigvalsh(N).max() < 0
    assert np.linalg.eigvalsh(res.P).min() > 0
    assert res.recheck["ok"] and res.status in ("optimal", "optimal_inaccurate")


def test_sdp_infeasible_is_a_solver_error() -> None:
    # unstable and uncontrollable: no P, K can satisfy the decrease
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(SolverError, match="clarabel"):
        solve_common_lyapunov([A], [B], [np.eye(2)], np.eye(1), np.zeros((1, 2)),
                              np.array([-1.0]), np.array([1.0]), objective="min-lambda-max")


def test_sdp_bad_objective_names_the_field() -> None:
    A, B = np.array([[-1.0]]), np.array([[1.0]])
    with pytest.raises(ScenarioError, match="terminal.objective"):
        solve_common_lyapunov([A], [B], [np.eye(1)], np.eye(1), np.zeros((1, 2)),
                              np.array([-1.0]), np.array([1.0]), objective="biggest")


def test_feedforward_on_the_bound_is_rejected() -> None:
    A, B = np.array([[-1.0]]), np.array([[1.0]])
    with pytest.raises(ScenarioError, match="inputs"):
        solve_common_lyapunov([A], [B], [np.eye(1)], np.eye(1), np.array([[1.0, 0.0]]),
                              np.array([-1.0]), np.array([1.0]))


@pytest.fixture(scope="module")
def case1_sdp():
    clear_cache()
    sc = load_scenario("paper-case1").with_updates({"terminal.design": "sdp",
                                                    "terminal.frame": "reference"})
    problem = build(sc)
    return problem, design_terminal(problem)


def test_case1_sdp_passes_recheck_along_the_reference(case1_sdp) -> None:
    problem, term = case1_sdp
    assert term.method == "sdp" and term.frame == "reference"
    assert term.info["sdp"]["recheck"]["ok"] and term.info["sdp"]["recheck_dense"]["ok"]
    # independent check at times that are not SDP samples (linearisation from the problem)
    Q, R = problem.Q, problem.R
    for t in np.linspace(0.05, problem.scenario.simulation.duration + problem.T - 0.05, 23):
        A, B = linearize_error(problem, float(t), "reference")
        T = problem.frame("reference").matrix(problem.reference.state(float(t)))
        AK = A - B @ term.K
        N = AK.T @ term.P + term.P @ AK + T @ Q @ T.T + term.K.T @ R @ term.K
        assert np.linalg.eigvalsh(0.5 * (N + N.T)).max() < 0
    # the diagonal-P obstruction does not apply: P couples positions and velocities
    assert np.abs(term.P[:3, 3:]).max() > 0


def test_case1_sdp_region_and_scaled_up_radius(case1_sdp) -> None:
    problem, term = case1_sdp
    assert term.r is not None and term.r > 0 and term.r_level == "worst-case-search"
    region = term.region
    assert region.r["sampled"] >= region.r["worst-case-search"] > 0
    ev = assumption2_evidence(problem, term.P, term.K, "reference", 4.0 * term.r,
                              levels=("sampled", "worst-case-search"), samples=1000, starts=6)
    assert not ev["worst-case-search"]["holds"]
    data = term.to_data()
    assert data["r"] == term.r and len(data["region"]["plot"]["e"]) <= 400
    assert design_terminal(problem) is term            # cached per process


# -- SDP over the vertices of an error box (issue 3, item 1: "optionally, over vertices") ----
def test_sdp_over_box_vertices_decreases_at_every_vertex() -> None:
    from stmpc_verify import build, load_scenario
    from stmpc_verify.offline.terminal import box_vertices, compute_terminal, terminal_system
    from stmpc_verify.offline.terminal.linearize import linearize_system

    h = [0.01, 0.01, 0.02, 0.02, 0.01, 0.02]
    sc = load_scenario("paper-case1-computed").with_updates({
        "terminal.box_vertices": True, "terminal.box_halfwidth": h,
        "terminal.reference_samples": 20, "terminal.objective": "min-lambda-max"})
    p = build(sc)
    system = terminal_system(p)
    pts, info = box_vertices(system, np.asarray(h))
    # the AUV linearisation depends on heading and velocities, not on the position
    assert info["coordinates"] == [2, 3, 4, 5] and len(pts) == 16
    res = compute_terminal(p)
    P, K = res.P, res.K
    R = np.asarray(system.R)
    # independent numpy check of the linearised Assumption-2 decrease at every vertex and time
    for t in system.times(40):
        Q = system.Q_at(float(t))
        for e in pts:
            A, B = linearize_system(system, float(t), e)
            Acl = A - B @ K
            M = Acl.T @ P + P @ Acl + Q + K.T @ R @ K
            assert np.linalg.eigvalsh((M + M.T) / 2).max() < 0


@pytest.mark.parametrize("updates, match", [
    ({"terminal.box_vertices": True}, "box_vertices = true needs box_halfwidth"),
    ({"terminal.box_vertices": True, "terminal.design": "lqr",
      "terminal.box_halfwidth": [0.1] * 6}, "applies to design = 'sdp' or"),
    ({"terminal.box_halfwidth": [0.1] * 5}, r"terminal\.box_halfwidth: has 5 entries"),
])
def test_box_vertices_bad_input(updates: dict, match: str) -> None:
    from stmpc_verify import build, load_scenario
    from stmpc_verify.core.errors import ScenarioError

    with pytest.raises(ScenarioError, match=match):   # shapes need the model: build checks them
        build(load_scenario("paper-case1-computed").with_updates(updates))
