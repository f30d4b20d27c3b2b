"""Lever 3 of issue 9: radius selection by bisection (``terminal.radius_rule``) and the
selectable Chen-Allgower design (``terminal.design = "chen-allgower"``)."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify import build
from stmpc_verify.core.scenario import scenario_from_data
from stmpc_verify.offline import terminal as term_mod
from stmpc_verify.offline.terminal import compute_terminal, robust_radius
from stmpc_verify.offline.terminal.linearize import linearizations
from stmpc_verify.offline.terminal.system import terminal_system


def _problem(**terminal):
    data = {
        "schema": "stmpc-verify/scenario/1", "name": "toy-radius", "x0": [0.0, 0.0],
        "model": {"factory": "tests.offline.lipschitz.test_lipschitz:linear2"},
        "trajectory": {"kind": "line", "params": {"vx": 0.5, "vy": 0.2}},
        "weights": {"Q": [1.0, 1.0], "R": [1.0, 1.0]},
        "terminal": {"r": 0.5, "alpha": 0.8, "design": "lqr", "frame": "inertial",
                     "region_samples": 50, "worst_case_starts": 1, **terminal},
        "simulation": {"duration": 2.0},
    }
    return build(scenario_from_data(data))


R_TRUE = 0.8   # the (injected) largest radius on which the re-check holds


def _fake_evidence(problem, P, K, frame, r, **kw):  # noqa: ANN001, ANN003, ANN202
    ok = r <= R_TRUE
    return {lvl: {"holds": ok, "max_value": (r - R_TRUE)}
            for lvl in ("sampled", "worst-case-search")}


@pytest.mark.parametrize("rule", ["safety", "bisection"])
def test_radius_rule(monkeypatch: pytest.MonkeyPatch, rule: str) -> None:
    monkeypatch.setattr(term_mod, "assumption2_evidence", _fake_evidence)
    p = _problem(radius_rule=rule)
    r, rec = robust_radius(p, np.eye(2), np.zeros((2, 2)), "inertial", 1.0)
    assert r <= R_TRUE                       # never a radius the re-check did not confirm
    assert all(t["holds"] == (t["r"] <= R_TRUE) for t in rec["trials"])
    if rule == "bisection":
        assert r >= R_TRUE / 1.0101          # within RADIUS_RTOL of the true radius
    else:
        assert r < 0.77                      # 0.9 fails, halving to 0.45, 3 bisections: 0.757


def test_chen_allgower_design_is_selectable() -> None:
    p = _problem(design="chen-allgower", kappa_shift=0.3)
    res = compute_terminal(p)
    assert "Chen-Allgower" in res.label and res.info["chen_allgower"]["kappa"] == 0.3
    # P solves (A_K + k I)^T P + P (A_K + k I) = -(Q + K^T R K) at the average linearisation
    sys = terminal_system(p, "inertial")
    As, Bs, Qs = linearizations(sys, sys.times(p.scenario.terminal.reference_samples))
    A, B, Q = np.mean(As, axis=0), np.mean(Bs, axis=0), np.mean(Qs, axis=0)
    Acl = A - B @ res.K + 0.3 * np.eye(2)
    lhs = Acl.T @ res.P + res.P @ Acl + Q + res.K.T @ sys.R @ res.K
    assert np.abs(lhs).max() < 1e-8 * np.abs(res.P).max()
    assert np.linalg.eigvalsh(res.P).min() > 0
