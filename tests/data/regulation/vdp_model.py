"""A textbook two-state user model for the regulation tests: the forced Van der Pol
oscillator in dimensionless form, ``x1' = x2``, ``x2' = -x1 + mu (1 - x1^2) x2 + u + w``.

It has no planar path (``reference=None``): a scenario gives its reference as a constant
equilibrium (``x_eq = [a, 0]``, ``u_eq = [a]``). The scenario next to this file names it
``vdp_model:vdp`` and works without PYTHONPATH (the scenario's folder is searched first).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.core.models import Model


def vdp(mu: float = 0.5, u_max: float = 2.0) -> Model:
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    w = ca.SX.sym("w", 1)
    xdot = ca.vertcat(x[1], -x[0] + mu * (1 - x[0] ** 2) * x[1] + u[0] + w[0])
    return Model(
        name="van-der-pol", state_names=("x1", "x2"), state_units=("-", "-"),
        input_names=("u",), input_units=("-",), disturbance_names=("w",),
        f=ca.Function("vdp", [x, u, w], [xdot]), G=np.array([[0.0], [1.0]]),
        u_lb=-u_max * np.ones(1), u_ub=u_max * np.ones(1), params={"mu": mu, "u_max": u_max})
