"""Stage ``h5``: the hard start polished from the soft optimum (docs/bound-forms.md §7.2).

The OCP is replaced by a stand-in whose cold hard solves always fail (as the fast backend's
iteration cap does on the 55-node Case-I horizon) and whose hard solve from the soft optimum
succeeds only when the stand-in says so; the problem and design are the toy's.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stmpc_verify.offline.certify.h5_stage import h5_checks


class _StandInOCP:
    def __init__(self, problem, *, soft: bool, soft_slack: float,  # noqa: ANN001
                 polish_ok: bool) -> None:
        self.problem, self.soft = problem, soft
        self.soft_slack, self.polish_ok = soft_slack, polish_ok
        self.soft_solution = None
        self.warm_seen: list[object] = []

    def reference_window(self, t0: float) -> tuple[np.ndarray, np.ndarray]:
        m = self.problem.model
        return np.zeros((m.nx, self.problem.N + 1)), np.zeros((m.nu, self.problem.N))

    def solve(self, x, t0, warm=None, fallback=True):  # noqa: ANN001, ANN201
        self.warm_seen.append(warm)
        if self.soft:
            return SimpleNamespace(success=True, status="Solve_Succeeded", backend="fast",
                                   slack=self.soft_slack,
                                   slacks=np.full(self.problem.N, self.soft_slack))
        polished = warm is not None and warm is self.soft_solution
        ok = polished and self.polish_ok
        return SimpleNamespace(success=ok, status="Solve_Succeeded" if ok else
                               "Maximum_Iterations_Exceeded", backend="fast",
                               violation=1e-12 if ok else 3.0, cost=1.0, iterations=5)


def _run(monkeypatch, toy, *, soft_slack: float, polish_ok: bool):  # noqa: ANN001, ANN202
    _, problem, design = toy
    ocps: dict[bool, _StandInOCP] = {}

    def get_ocp(pb, ds, backend, soft):  # noqa: ANN001, ANN202
        if soft not in ocps:
            ocps[soft] = _StandInOCP(pb, soft=soft, soft_slack=soft_slack, polish_ok=polish_ok)
        return ocps[soft]

    real_soft_solve = _StandInOCP.solve

    def soft_solve(self, x, t0, warm=None, fallback=True):  # noqa: ANN001, ANN202
        sol = real_soft_solve(self, x, t0, warm, fallback)
        if self.soft:
            ocps[False].soft_solution = sol
        return sol

    monkeypatch.setattr("stmpc_verify.core.ocp.get_ocp", get_ocp)
    monkeypatch.setattr(_StandInOCP, "solve", soft_solve)
    return h5_checks(problem, design, 0), ocps


def test_a_soft_optimum_with_zero_slack_is_polished_into_a_feasible_hard_start(
        monkeypatch, toy) -> None:  # noqa: ANN001
    data, ocps = _run(monkeypatch, toy, soft_slack=0.0, polish_ok=True)
    starts = data.quantities["h5_starts"]
    n = toy[0].solver.starts
    assert len(starts) == n + 1 and starts[-1]["warm"] == "soft"
    assert not any(s["success"] for s in starts[:n])
    assert ocps[False].warm_seen[-1] is ocps[False].soft_solution
    check = data.checks[-1]
    assert check.id == "H5.toolkit" and check.verdict == "holds"
    assert check.data["feasible_starts"] == 1


def test_a_soft_optimum_that_needs_slack_is_not_polished(monkeypatch, toy) -> None:  # noqa: ANN001
    data, _ = _run(monkeypatch, toy, soft_slack=2.5, polish_ok=True)
    assert len(data.quantities["h5_starts"]) == toy[0].solver.starts
    check = data.checks[-1]
    assert check.verdict == "fails" and check.value == pytest.approx(2.5)


def test_a_polish_that_does_not_converge_is_no_feasible_point_FAILS_IF_COUNTED(
        monkeypatch, toy) -> None:  # noqa: ANN001
    """Broken variant: the soft optimum alone (slack 0) is not a hard solve; when the hard
    solve from it fails, H5 stays inconclusive (solvers disagree), never holds."""
    data, _ = _run(monkeypatch, toy, soft_slack=0.0, polish_ok=False)
    assert data.quantities["h5_starts"][-1]["warm"] == "soft"
    assert data.checks[-1].verdict == "inconclusive"
