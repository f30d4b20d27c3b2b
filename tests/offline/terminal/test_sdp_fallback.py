"""SDP robustness (issue 9, lever 6): a solver that fails -- a ``solver_error`` or an answer
that fails the numpy re-check -- is replaced by the other solver, and the result says which
one solved it; when every solver fails the error lists each attempt."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify.core.errors import SolverError
from stmpc_verify.offline.terminal import sdp

A1 = np.array([[0.0, 1.0], [1.0, -0.5]])
A2 = np.array([[0.0, 1.0], [-1.0, 0.5]])
B = np.array([[0.0], [1.0]])
ARGS = ([A1, A2], [B, B], [np.eye(2)] * 2, np.eye(1), np.zeros((1, 3)), np.array([-10.0]),
        np.array([10.0]))


def _break(monkeypatch: pytest.MonkeyPatch, broken: str, how: str) -> None:
    real_solve, real_recheck = sdp._solve, sdp.recheck

    def solve(prob, solver, settings="default"):  # noqa: ANN001, ANN202
        if solver == broken and how == "solver_error":
            return "solver_error", {"message": "injected"}
        return real_solve(prob, solver, settings)

    def recheck(P, K, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        out = real_recheck(P, K, *a, **k)
        if how == "recheck" and sdp_current[0] == broken:
            out = {**out, "ok": False}
        return out

    sdp_current = [""]
    real_inner = sdp._solve_common_lyapunov

    def inner(*a, solver, **k):  # noqa: ANN002, ANN003, ANN202
        sdp_current[0] = solver
        return real_inner(*a, solver=solver, **k)

    monkeypatch.setattr(sdp, "_solve", solve)
    monkeypatch.setattr(sdp, "recheck", recheck)
    monkeypatch.setattr(sdp, "_solve_common_lyapunov", inner)


@pytest.mark.parametrize("how", ["solver_error", "recheck"])
def test_clarabel_failure_falls_back_to_scs(monkeypatch: pytest.MonkeyPatch, how: str) -> None:
    _break(monkeypatch, "CLARABEL", how)
    res = sdp.solve_common_lyapunov(*ARGS, objective="min-lambda-max", solver="CLARABEL")
    assert res.solver == "SCS" and res.info["solved_by"] == "SCS"
    assert [(a["solver"], a["settings"]) for a in res.info["attempts"]] == [
        ("CLARABEL", "default"), ("CLARABEL", "regularised"), ("SCS", "default")]
    assert res.info["attempts"][0]["ok"] is False and res.recheck["ok"]
    # the SCS answer really satisfies every block
    for A in (A1, A2):
        AK = A - B @ res.K
        N = AK.T @ res.P + res.P @ AK + np.eye(2) + res.K.T @ res.K
        assert np.linalg.eigvalsh(N).max() < 0


def test_no_fallback_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    _break(monkeypatch, "CLARABEL", "solver_error")
    with pytest.raises(SolverError, match="solver_error"):
        sdp.solve_common_lyapunov(*ARGS, objective="min-lambda-max", solver="CLARABEL",
                                  fallback=False)


def test_first_solver_ok_is_kept() -> None:
    res = sdp.solve_common_lyapunov(*ARGS, objective="min-lambda-max", solver="CLARABEL")
    assert res.info["solved_by"] == "CLARABEL" and len(res.info["attempts"]) == 1


def test_every_solver_failing_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def solve(prob, solver, settings="default"):  # noqa: ANN001, ANN202
        return "solver_error", {"message": "injected"}

    monkeypatch.setattr(sdp, "_solve", solve)
    with pytest.raises(SolverError, match="CLARABEL.*SCS"):
        sdp.solve_common_lyapunov(*ARGS, objective="min-lambda-max")
