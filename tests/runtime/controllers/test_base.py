"""The fast backend's IPOPT fallback in the closed loop
(:mod:`stmpc_verify.runtime.controllers.base`): logged per step in ``solver_status`` and counted in
the summary's ``backend_fallbacks``."""

from __future__ import annotations

import numpy as np

from stmpc_verify import load_problem
from stmpc_verify.core.ocp import backends, cache
from stmpc_verify.runtime.simulate import simulate
from tests.runtime.controllers.test_controllers import lqr_reference_design


def _fallback_rows(res) -> int:  # noqa: ANN001
    status = res.log.solver_status[res.log.trigger]
    return int(sum(s.count(">ipopt:") for s in status))


def test_failed_fast_solves_fall_back_to_ipopt_and_are_counted(monkeypatch):
    """With the fast backend capped at one SQP iteration every fast solve fails, so every
    solve of a periodic run must end in an IPOPT re-solve, be logged and be counted."""
    monkeypatch.setattr(cache, "_CACHE", {})
    monkeypatch.setitem(backends.FAST_DEFAULTS, "max_iter", 1)
    monkeypatch.setitem(backends.FAST_DEFAULTS, "soft_max_iter", 1)
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    res = simulate(pb, des, "periodic", duration=0.3, backend="fast")
    s = res.summary
    assert s["ocp_solves"] == 3
    assert s["backend_fallbacks"] == _fallback_rows(res) == s["ocp_solves"]
    assert s["failures"] == 0  # IPOPT's solutions were used
    assert np.all(res.log.trigger[[0, 10, 20]])


def test_without_failures_there_is_no_fallback(monkeypatch):
    monkeypatch.setattr(cache, "_CACHE", {})
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    ipopt = simulate(pb, des, "periodic", duration=0.3, backend="ipopt")
    fast = simulate(pb, des, "periodic", duration=0.3, backend="fast")
    assert fast.summary["backend_fallbacks"] == _fallback_rows(fast)
    assert ipopt.summary["backend_fallbacks"] == 0
    np.testing.assert_allclose(fast.log.u, ipopt.log.u, rtol=0, atol=1e-5)
