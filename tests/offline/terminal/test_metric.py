"""The log-norm co-designed metric (issue 9 lever 2; docs/metric-codesign.md)."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.terminal import linearizations, lqr_schedule, terminal_system
from stmpc_verify.offline.terminal import metric as mt
from stmpc_verify.offline.terminal.sdp import COST_MARGIN, recheck

# A normal matrix: mu_I(A) = -a = max Re eig(A) is the smallest log-norm of any metric
# (docs/metric-codesign.md §2), attained by P = I. Q is anisotropic so that the plain SDP
# metric is not isotropic and has a larger log-norm.
A_, B_ = 0.7, 3.0
A = np.array([[-A_, B_], [-B_, -A_]])
ORACLE = ([A], [np.eye(2)], [np.diag([1.0, 100.0])], np.eye(2), np.zeros((2, 3)),
          -10 * np.ones(2), 10 * np.ones(2), np.array([A]))


def test_lognorm_and_floor_of_the_normal_matrix() -> None:
    assert mt.lognorm(np.eye(2), A[None])[0] == pytest.approx(-A_, abs=1e-12)
    assert mt.spectral_floor(A[None]) == pytest.approx(-A_, abs=1e-12)
    # a non-isotropic metric sees the rotation: larger log-norm
    assert mt.lognorm(np.diag([1.0, 4.0]), A[None])[0] > -A_ + 1.0


def test_oracle_smallest_mu_is_the_spectral_abscissa() -> None:
    res = mt.codesign_metric(*ORACLE, tradeoff=0.0)
    assert res.mu_free > -A_ + 1.0                     # the plain SDP metric is worse
    assert res.mu_min == pytest.approx(-A_, abs=5e-3)  # the known optimum
    assert res.mu_designed <= res.mu_target + 1e-6
    assert res.mu_designed == pytest.approx(-A_, abs=5e-3)
    ev = np.linalg.eigvalsh(res.P)
    assert ev[-1] / ev[0] == pytest.approx(1.0, abs=2e-2)  # P = c I
    assert recheck(res.P, res.K, *ORACLE[:4])["ok"]


def test_oracle_no_metric_below_the_floor() -> None:
    """Broken variant of the oracle: a target below max Re eig is infeasible (the solver
    must say so, never return a metric)."""
    with pytest.raises(SolverError, match="infeasible"):
        mt.codesign_metric(*ORACLE, mu=-A_ - 0.05)


def test_overshooting_answer_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    """Broken solver: an answer whose mu_P on the samples exceeds the target is never
    used (the numpy re-check raises)."""
    real = mt._Codesign.solve

    def bad(self, mu, objective):  # noqa: ANN001, ANN202
        st, X, Y, sv, settings = real(self, None, objective)   # ignores (M)
        return st, X, Y, sv, settings

    monkeypatch.setattr(mt._Codesign, "solve", bad)
    with pytest.raises(SolverError, match="recheck-failed"):
        mt.codesign_metric(*ORACLE, mu=-A_ + 0.1, mu_free=2.0)


def test_tradeoff_one_is_the_plain_sdp_mu() -> None:
    res = mt.codesign_metric(*ORACLE, tradeoff=1.0)
    assert res.mu_target == pytest.approx(res.mu_free)
    assert res.mu_designed <= res.mu_free + 1e-6


def test_auv_codesigned_mu_below_the_lqr_metric() -> None:
    """Case I reach design data (reference frame): the co-designed metric satisfies its
    terminal LMIs on re-check and has a smaller sampled log-norm than the scheduled-LQR
    metric of the shipped design, on the design samples and on independent ones."""
    sc = load_scenario("paper-case1-reach")
    pb = build(sc)
    system = terminal_system(pb, "reference")
    As, Bs, Qs = linearizations(system, system.times(8))
    Js = mt.jacobian_samples(pb, "reference", 30, seed=0)
    sch = lqr_schedule(system, sc.terminal.reference_samples)
    P_lqr = (1 + COST_MARGIN) * np.mean(sch["P"], axis=0)
    mu_lqr = float(mt.lognorm(P_lqr, Js).max())
    res = mt.codesign_metric(As, Bs, Qs, system.R, system.u_d_at(system.times(401)),
                             system.u_lb, system.u_ub, Js, mu=0.5 * mu_lqr)
    assert recheck(res.P, res.K, As, Bs, Qs, system.R)["ok"]
    assert res.mu_designed <= 0.5 * mu_lqr + mt._tol(0.5 * mu_lqr) < mu_lqr
    Jv = mt.jacobian_samples(pb, "reference", 2000, seed=1)
    assert mt.lognorm(res.P, Jv).max() < mt.lognorm(P_lqr, Jv).max()


def test_schema_fields() -> None:
    sc = load_scenario("paper-case1-reach")
    up = sc.with_updates({"terminal.design": "lognorm-codesign",
                          "terminal.codesign_tradeoff": 0.3})
    assert up.terminal.design == "lognorm-codesign" and up.terminal.codesign_tradeoff == 0.3
    with pytest.raises(ScenarioError, match="codesign_tradeoff"):
        sc.with_updates({"terminal.codesign_tradeoff": 1.5})


def test_pool_cutting_planes_cover_the_pool() -> None:
    """A pool matrix with a larger spectral abscissa than the LMI samples: a target below
    it is infeasible once the pool sample is cut in; above it the answer covers the pool."""
    A2 = np.array([[-0.3, 2.0], [-2.0, -0.3]])
    with pytest.raises(SolverError):
        mt.codesign_metric(*ORACLE, mu=-0.5, pool=A2[None])
    res = mt.codesign_metric(*ORACLE, mu=-0.2, pool=A2[None])
    assert res.info["mu_pool"] <= -0.2 + mt._tol(-0.2)
    assert res.info["n_jacobians_final"] == 2


def test_design_codesign_from_the_scenario() -> None:
    """``terminal.design = "lognorm-codesign"`` from a scenario: the record names the
    target, the seed of the samples and the solver rung; the dense re-check holds."""
    sc = load_scenario("paper-case1-reach").with_updates({
        "terminal.design": "lognorm-codesign", "terminal.reference_samples": 24,
        "terminal.codesign_samples": 30, "terminal.codesign_tradeoff": 0.2})
    pb = build(sc)
    info: dict = {}
    P, K, label = mt.design_codesign(pb, terminal_system(pb, "reference"), info, {})
    cd = info["codesign"]
    assert cd["mu_min"] <= cd["mu_designed"] <= cd["mu_target"] + mt._tol(cd["mu_target"])
    assert cd["mu_target"] == pytest.approx(cd["mu_min"] + 0.2 * (cd["mu_free"] - cd["mu_min"]))
    assert info["sdp"]["recheck_dense"]["ok"] and info["sdp"]["solved_by"] == "CLARABEL"
    assert "co-designed" in label and np.linalg.eigvalsh(P).min() > 0
