"""A second, small model that honours the Model contract, used to show that everything
downstream works for a user model named by import path (``tests.toy_models:damped_point``).

Planar damped point mass: state ``[x, y, vx, vy]``, input ``[ax, ay]``,
``xdot = [vx, vy, ax - c vx + w1, ay - c vy + w2]``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.core.models import Model, path_derivatives


def damped_point(c: float = 0.5, a_max: float = 5.0) -> Model:
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    w = ca.SX.sym("w", 2)
    xdot = ca.vertcat(x[2], x[3], u[0] - c * x[2] + w[0], u[1] - c * x[3] + w[1])
    f = ca.Function("damped_point", [x, u, w], [xdot])
    G = np.zeros((4, 2))
    G[2, 0] = G[3, 1] = 1.0

    def reference(p: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        p0, p1, p2 = path_derivatives(p, t, 2)
        return ca.vertcat(p0, p1), p2 + c * p1

    return Model(
        name="damped-point",
        state_names=("x", "y", "vx", "vy"), state_units=("m", "m", "m/s", "m/s"),
        input_names=("ax", "ay"), input_units=("m/s2", "m/s2"),
        disturbance_names=("wx", "wy"),
        f=f, G=G, u_lb=-a_max * np.ones(2), u_ub=a_max * np.ones(2),
        reference=reference, params={"c": c, "a_max": a_max},
    )


def not_a_model() -> str:
    return "nope"
