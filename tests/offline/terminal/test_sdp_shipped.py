"""Issue 9 lever 6: every shipped scenario's common-Lyapunov SDP is solved to ``optimal``
status by a named solver rung, and the answer passes the numpy re-check."""

from __future__ import annotations

import pytest

from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import builtin_scenarios, load_scenario
from stmpc_verify.offline.terminal import linearizations, sdp, terminal_system


def _lmi_key(name: str) -> str:
    """Scenarios with the same LMI data (path, weights, horizon, inputs, terminal
    settings) solve the same SDP: one test each."""
    d = load_scenario(name).model_dump()
    return repr([d[k] for k in ("model", "trajectory", "weights", "horizon", "inputs",
                                "terminal", "simulation")])


_ALL_SDP = sorted(n for n in builtin_scenarios() if load_scenario(n).terminal.design == "sdp")
SDP_SCENARIOS = sorted({_lmi_key(n): n for n in reversed(_ALL_SDP)}.values())


def test_the_shipped_sdp_scenarios_are_found() -> None:
    assert {"paper-case1-computed", "paper-case2-computed"} <= set(SDP_SCENARIOS)
    assert len(_ALL_SDP) >= 4


@pytest.mark.parametrize("name", SDP_SCENARIOS)
def test_shipped_sdp_is_optimal(name: str) -> None:
    sc = load_scenario(name)
    ts = sc.terminal
    system = terminal_system(build(sc), ts.frame)
    As, Bs, Qs = linearizations(system, system.times(ts.reference_samples))
    res = sdp.solve_common_lyapunov(As, Bs, Qs, system.R,
                                    system.u_d_at(system.times(2001)), system.u_lb,
                                    system.u_ub, objective=ts.objective, solver=ts.sdp_solver)
    assert res.status == "optimal", res.info["attempts"]
    assert res.info["solved_by"] in sdp.SOLVERS and res.info["settings"] in ("default",
                                                                             "regularised")
    assert res.info["scaling"] == sdp.SCALING
    assert res.recheck["ok"] and res.recheck["max_block_eig"] < 0
    # the ladder never reaches SCS on the shipped LMIs (Clarabel rungs suffice)
    assert all(a["solver"] == "CLARABEL" for a in res.info["attempts"])


def test_default_clarabel_alone_fails_case2_max_region() -> None:
    """The known failure the ladder fixes: Case II max-region with Clarabel's default
    settings only (no fallback) is a solver error (if Clarabel ever solves it, this test
    says the regularised rung is no longer needed)."""
    sc = load_scenario("paper-case2-computed")
    system = terminal_system(build(sc), "reference")
    As, Bs, Qs = linearizations(system, system.times(sc.terminal.reference_samples))
    with pytest.raises(sdp.SolverError):
        sdp._solve_common_lyapunov(As, Bs, Qs, system.R, system.u_d_at(system.times(2001)),
                                   system.u_lb, system.u_ub, objective="max-region",
                                   solver="CLARABEL", settings="default")
