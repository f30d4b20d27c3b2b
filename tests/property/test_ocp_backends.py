"""Property: the OCP backends agree (issue 4, "The two OCP backends agree").

IPOPT (reference, CasADi AD of the expanded NLP) against the ``sqp`` and ``fast`` backends
(stage-assembled derivatives, compiled; ``fast`` with its Gauss-Newton Hessian and without its
IPOPT fallback, so that its own answer is compared), on states drawn near the reference at
drawn times:
same success, and on success the same cost (relative 1e-7) and first input (1e-6 N / Nm plus
1e-7 relative, on inputs of order 100-1000; both solvers stop at tol = 1e-8).  Some draws
are infeasible for the tight LQR ``P`` with d = 0.16; there both must report failure.
(``fatrop`` agrees less tightly -- its interior-point termination leaves ~1e-4 on the
inputs -- and is checked in ``tests/test_ocp.py``.)
"""

from __future__ import annotations

from functools import cache

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stmpc_verify import load_problem
from stmpc_verify.core.design import make_design
from stmpc_verify.core.ocp import get_ocp
from tests.oracles import model_jacobians

#: Half-widths of the drawn error: x, y (m), psi (rad), u, v (m/s), r (rad/s).
SCALE = np.array([0.02, 0.02, 0.02, 0.02, 0.01, 0.01])


@cache
def _setup():
    pb = load_problem("paper-case1")
    A, B = model_jacobians(pb, 0.0)
    K, S, _ = control.lqr(A, B, pb.Q, pb.R)
    des = make_design(pb, S, K, L=1.86, L_source="test", frame="inertial")
    return pb, des


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(t0=st.floats(0.0, 12.0),
       z=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_backends_agree_near_the_reference(t0, z):
    pb, des = _setup()
    x0 = pb.reference.state(t0) + SCALE * np.asarray(z)
    ref = get_ocp(pb, des, "ipopt").solve(x0, t0)
    for backend in ("sqp", "fast"):
        sol = get_ocp(pb, des, backend).solve(x0, t0, fallback=False)
        assert_agree(sol, ref)


def assert_agree(sol, ref) -> None:
    """Same success; on success the same cost and first input (tolerances above)."""
    assert sol.success == ref.success, (sol.status, ref.status)
    if ref.success:
        assert abs(sol.cost - ref.cost) <= 1e-7 * max(1.0, abs(ref.cost))
        # Both converge to the scenario's tol = 1e-8, which leaves ~1e-8 relative on inputs of
        # order 100 N: compare to 1e-6 N plus 1e-7 relative.
        np.testing.assert_allclose(sol.u[0], ref.u[0], rtol=1e-7, atol=1e-6)


def test_a_broken_backend_fails_the_agreement_check():
    """The property above must be able to fail: a fast solve stopped after one SQP iteration
    (not converged, its fallback off) is not IPOPT's solution."""
    from stmpc_verify.core.ocp import OCP

    pb, des = _setup()
    x0 = pb.reference.state(1.0) + SCALE * 0.5
    ref = get_ocp(pb, des, "ipopt").solve(x0, 1.0)
    broken = OCP(pb, des, "fast", fast={"max_iter": 1, "fallback": False})
    sol = broken.solve(x0, 1.0, fallback=False)  # one SQP step from the cold guess
    sol.success = ref.success  # pretend it converged: the numbers must still disagree
    with pytest.raises(AssertionError):
        assert_agree(sol, ref)
