"""Independent oracles shared by tests: computed directly with CasADi and python-control,
not through the toolkit's terminal code, so tests of the OCP and controllers do not rest on
the code they would otherwise be checking against."""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.core.problem import Problem


def model_jacobians(problem: Problem, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``A = df/dx``, ``B = df/du`` of the nominal model at ``(x_d(t), u_d(t))``."""
    m = problem.model
    xd, ud = problem.reference.state(t), problem.reference.input(t)
    x, u = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu)
    f = m.f(x, u, ca.DM.zeros(m.nw))
    A = np.array(ca.Function("A", [x, u], [ca.jacobian(f, x)])(xd, ud))
    B = np.array(ca.Function("B", [x, u], [ca.jacobian(f, u)])(xd, ud))
    return A, B
