"""The Falcon AUV, 3-DOF horizontal-plane model (docs/math.md §2, paper eq. (1)-(3)).

State ``x = [x, y, psi, u, v, r]``, input ``tau = [F_u, F_v, F_r]``, disturbance
``n_r`` (forces and moment), entering as ``n = col(0_3, M^-1 n_r)``.
Parameters: Saab SeaEye Falcon (Shen, Shi, Buckham, IEEE TIE 2018; docs/math.md §2 table).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models.base import Model, path_derivatives

#: Falcon parameters (docs/math.md §2). Damping coefficients are positive magnitudes.
FALCON_PARAMS: dict[str, float] = {
    "m": 116.0,
    "Iz": 13.1,
    "X_udot": -167.6,
    "Y_vdot": -477.2,
    "N_rdot": -15.9,
    "X_u": 26.9,
    "Y_v": 35.8,
    "N_r": 3.5,
    "D_u": 241.3,
    "D_v": 503.8,
    "D_r": 76.9,
    "tau_max": 1000.0,
}


def _masses(p: dict[str, float]) -> tuple[float, float, float]:
    return p["m"] - p["X_udot"], p["m"] - p["Y_vdot"], p["Iz"] - p["N_rdot"]


def falcon(**overrides: float) -> Model:
    """Build the Falcon AUV model; any parameter of :data:`FALCON_PARAMS` may be overridden.

    Dynamics (docs/math.md §2)::

        eta_dot = S(psi) nu
        M nu_dot + C(nu) nu + D(nu) nu = tau + n_r
    """
    unknown = set(overrides) - set(FALCON_PARAMS)
    if unknown:
        raise ScenarioError(
            f"model.params.{sorted(unknown)[0]}",
            f"unknown Falcon parameter (known: {', '.join(FALCON_PARAMS)})",
        )
    p = {**FALCON_PARAMS, **{k: float(v) for k, v in overrides.items()}}
    Mu, Mv, Mr = _masses(p)
    for key, val in (("m - X_udot", Mu), ("m - Y_vdot", Mv), ("Iz - N_rdot", Mr)):
        if not val > 0:
            raise ScenarioError("model.params", f"added-mass term {key} = {val} must be > 0")
    for key in ("m", "Iz"):
        if not p[key] > 0:
            raise ScenarioError(f"model.params.{key}", f"must be > 0, got {p[key]:g}")
    if p["tau_max"] <= 0:
        raise ScenarioError("model.params.tau_max", "must be > 0")

    x = ca.SX.sym("x", 6)
    tau = ca.SX.sym("tau", 3)
    w = ca.SX.sym("n_r", 3)
    psi, u, v, r = x[2], x[3], x[4], x[5]
    xdot = ca.vertcat(
        ca.cos(psi) * u - ca.sin(psi) * v,
        ca.sin(psi) * u + ca.cos(psi) * v,
        r,
        (tau[0] + Mv * v * r - (p["X_u"] + p["D_u"] * ca.fabs(u)) * u + w[0]) / Mu,
        (tau[1] - Mu * u * r - (p["Y_v"] + p["D_v"] * ca.fabs(v)) * v + w[1]) / Mv,
        (tau[2] + (Mu - Mv) * u * v - (p["N_r"] + p["D_r"] * ca.fabs(r)) * r + w[2]) / Mr,
    )
    f = ca.Function("falcon", [x, tau, w], [xdot], ["x", "u", "w"], ["xdot"])
    G = np.zeros((6, 3))
    G[3, 0], G[4, 1], G[5, 2] = 1 / Mu, 1 / Mv, 1 / Mr

    def reference(pd: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Reference state and feed-forward from a planar path (docs/math.md §3)."""
        d0, d1, d2, d3 = path_derivatives(pd, t, 3)
        xd1, yd1 = d1[0], d1[1]
        xd2, yd2 = d2[0], d2[1]
        xd3, yd3 = d3[0], d3[1]
        s2 = xd1**2 + yd1**2
        ud = ca.sqrt(s2)
        psid = ca.atan2(yd1, xd1)
        cross = xd1 * yd2 - yd1 * xd2
        rd = cross / s2
        dot12 = xd1 * xd2 + yd1 * yd2
        ud_dot = dot12 / ud
        rd_dot = ((xd1 * yd3 - yd1 * xd3) * s2 - 2 * cross * dot12) / s2**2
        x_d = ca.vertcat(d0[0], d0[1], psid, ud, 0, rd)
        tau_d = ca.vertcat(
            Mu * ud_dot + (p["X_u"] + p["D_u"] * ca.fabs(ud)) * ud,
            Mu * ud * rd,
            Mr * rd_dot + (p["N_r"] + p["D_r"] * ca.fabs(rd)) * rd,
        )
        return x_d, tau_d

    def frame_map(x_d):  # noqa: ANN001 - CasADi or numpy
        """``blkdiag(R(psi_d)^T, 1, I_3)``: inertial position error into the reference frame."""
        c, s = ca.cos(x_d[2]), ca.sin(x_d[2])
        T = ca.SX.eye(6) if isinstance(x_d, ca.SX) else ca.DM.eye(6)
        if isinstance(x_d, ca.MX):
            T = ca.MX.eye(6)
        T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, s, -s, c
        return T

    tm = p["tau_max"]
    return Model(
        name="falcon",
        state_names=("x", "y", "psi", "u", "v", "r"),
        state_units=("m", "m", "rad", "m/s", "m/s", "rad/s"),
        input_names=("F_u", "F_v", "F_r"),
        input_units=("N", "N", "Nm"),
        disturbance_names=("n_u", "n_v", "n_r"),
        f=f,
        G=G,
        u_lb=-tm * np.ones(3),
        u_ub=tm * np.ones(3),
        reference=reference,
        angle_states=(2,),
        heading_index=2,
        frame_map=frame_map,
        params=p,
    )
