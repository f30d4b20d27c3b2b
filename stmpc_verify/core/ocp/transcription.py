"""Transcription of the STMPC OCP, paper eqs. (6)-(10) (docs/math.md §4, §8).

* **Multiple shooting** on the control grid ``s_j = t_k + j dt``, ``j = 0..N``: decision
  variables ``x_0..x_N`` (absolute states) and ``tau_0..tau_{N-1}`` (absolute inputs, zero-order
  hold), gap constraints ``x_{j+1} = F(x_j, tau_j, 0)`` with ``F`` the scenario's RK4
  (:func:`stmpc_verify.core.integrate.rk4_step_expr`, the discretisation of ``problem.step``) and
  the initial condition ``x_0 = x(t_k)``.
* **Cost** (eq. 6), left-rectangle quadrature on the grid:
  ``J = sum_j dt (||x_e(s_j)||_Q^2 + ||u_e(s_j)||_R^2) + ||x_e(s_N)||_P^2``.
* **Input bounds** (eq. 9) and **constraint (10)**, form A: ``||x_e(s_j)||_P^2 <= (d N / j)^2``
  at ``j = 1..N`` (its ``j = N`` instance is the terminal constraint).
* **Soft mode**: exact-L1 slacks ``sigma_j >= 0`` on the squared form and
  ``+ slack_weight * sum_j sigma_j`` in the cost (docs/math.md §8).

Stage-wise ordering (fatrop's): stage ``j`` holds ``x_j``, ``tau_j`` (``j < N``) and ``s_j``
(``j >= 1``, when slacks are carried); its constraints are the gap (``j < N``), then the
initial condition (``j = 0``) or (10) at node ``j``.

Two transcriptions share the per-stage functions (:func:`stage_functions`):
:func:`sx_nlp` (the expanded SX NLP for CasADi's AD: ``ipopt``, ``fatrop``) and
:func:`stage_assembled` (Jacobian and Hessian assembled stage by stage: ``sqp``, ``fast``).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from stmpc_verify.core.error import wrap_angle_sx
from stmpc_verify.core.integrate import rk4_step_expr


@dataclass(frozen=True)
class Stages:
    """Per-interval / per-node CasADi functions shared by the transcriptions.

    ``F(x, u) -> x+`` (RK4, ``w = 0``); ``JF -> (F, dF/dz)`` and ``HF(x, u, mu) ->
    d2(mu' F)/dz2`` with ``z = (x, u)``; ``L(x, u, x_d, u_d) -> (l, dl/dz, d2l/dz2)`` the stage
    cost ``dt (||x_e||_Q^2 + ||u_e||_R^2)``; ``C(x, x_d, Pvec) -> (c, dc/dx, d2c/dx2)`` with
    ``c = ||x_e||_P^2`` in the design frame (``P`` a parameter, so one compiled library serves
    every design).
    """

    F: ca.Function
    JF: ca.Function
    HF: ca.Function
    L: ca.Function
    C: ca.Function


def stage_error(problem, x, x_d):  # noqa: ANN001,ANN201 - CasADi symbolic
    """Symbolic tracking error ``x - x_d`` with angle errors wrapped smoothly.

    ``atan2(sin, cos)`` of the angle differences (docs/math.md §8, "Heading").

    Parameters
    ----------
    problem : Problem
    x, x_d : casadi.SX or casadi.MX
        State and reference state.

    Returns
    -------
    casadi.SX or casadi.MX
        The error, same type as ``x``.
    """
    e = x - x_d
    angles = set(problem.model.angle_states)
    if not angles:
        return e
    return ca.vertcat(*[wrap_angle_sx(e[i]) if i in angles else e[i]
                        for i in range(problem.model.nx)])


def stage_functions(problem, frame: str) -> Stages:  # noqa: ANN001
    """The per-stage functions of the OCP (eqs. (6), (7), (10)) for a design in ``frame``.

    Parameters
    ----------
    problem : Problem
    frame : {"inertial", "reference"}
        Frame of the design's ``P``.

    Returns
    -------
    Stages
    """
    model = problem.model
    nx, nu = model.nx, model.nu
    dt = problem.dt
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    xd = ca.SX.sym("x_d", nx)
    ud = ca.SX.sym("u_d", nu)
    mu = ca.SX.sym("mu", nx)
    pv = ca.SX.sym("P", nx * nx)
    z = ca.vertcat(x, u)
    xn = rk4_step_expr(model.f, x, u, ca.DM.zeros(model.nw), dt, problem.scenario.horizon.substeps)
    e = stage_error(problem, x, xd)
    ue = u - ud
    l = dt * (ca.bilin(ca.DM(problem.Q), e, e) + ca.bilin(ca.DM(problem.R), ue, ue))
    Pm = ca.reshape(pv, nx, nx)
    ef = problem.frame(frame).apply_sx(e, xd)
    c = ca.bilin(Pm, ef, ef)
    return Stages(
        F=ca.Function("F", [x, u], [xn]),
        JF=ca.Function("JF", [x, u], [xn, ca.jacobian(xn, z)]),
        HF=ca.Function("HF", [x, u, mu], [ca.hessian(ca.dot(mu, xn), z)[0]]),
        L=ca.Function("L", [x, u, xd, ud], [l, ca.gradient(l, z), ca.hessian(l, z)[0]]),
        C=ca.Function("C", [x, xd, pv], [c, ca.gradient(c, x), ca.hessian(c, x)[0]]),
    )


class Layout:
    """Variable and constraint layout of the transcription, stage-wise.

    Parameters
    ----------
    N, nx, nu : int
        Horizon (grid intervals), state and input dimensions.
    u_lb, u_ub : (nu,) arrays
        Input bounds (set ``U``).
    soft : bool
        Soft (10).
    with_s : bool
        Carry the slack variables (the hard OCP then fixes them at 0 by their bounds).
    """

    def __init__(self, N: int, nx: int, nu: int, u_lb: np.ndarray, u_ub: np.ndarray,
                 soft: bool, with_s: bool) -> None:
        self.N, self.nx, self.nu, self.soft, self.with_s = N, nx, nu, soft, with_s
        ix, iu, isl, lbw, ubw, offs = [], [], [], [], [], []
        off = 0
        for j in range(N + 1):
            offs.append(off)
            ix.append(np.arange(off, off + nx))
            lbw.append(np.full(nx, -np.inf))
            ubw.append(np.full(nx, np.inf))
            off += nx
            if j < N:
                iu.append(np.arange(off, off + nu))
                lbw.append(np.asarray(u_lb, float))
                ubw.append(np.asarray(u_ub, float))
                off += nu
            if with_s and j >= 1:
                isl.append(off)
                lbw.append(np.zeros(1))
                ubw.append(np.full(1, np.inf if soft else 0.0))
                off += 1
        offs.append(off)
        lbg, ubg, eq, stage_g, rows = [], [], [], [], []
        r = 0
        for j in range(N + 1):
            rows.append(r)
            ng = 0
            if j < N:
                lbg.append(np.zeros(nx))
                ubg.append(np.zeros(nx))
                eq += [True] * nx
                ng += nx
            if j == 0:
                lbg.append(np.zeros(nx))
                ubg.append(np.zeros(nx))
                eq += [True] * nx
                ng += nx
            else:
                lbg.append(np.full(1, -np.inf))
                ubg.append(np.zeros(1))
                eq += [False]
                ng += 1
            stage_g.append(ng)
            r += ng
        self.ix, self.iu = np.array(ix), np.array(iu)
        self.isl = np.array(isl, dtype=int)
        self.offs = np.array(offs)
        self.rows = np.array(rows)
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.equality = eq
        self.stage_g = tuple(stage_g)
        self.stage_w = tuple(int(v) for v in np.diff(self.offs))
        self.nw, self.ng = int(off), int(r)
        self.np = nx + nx * (N + 1) + nu * N + nx * nx + 2

    def params(self, sym):  # noqa: ANN001,ANN201 - CasADi
        """Split the parameter vector: measured state, ``x_d`` window, ``tau_d`` window,
        ``vec(P)``, ``d``, slack weight."""
        N, nx, nu = self.N, self.nx, self.nu
        a = nx
        b = a + nx * (N + 1)
        c = b + nu * N
        return (sym[:a], ca.reshape(sym[a:b], nx, N + 1), ca.reshape(sym[b:c], nu, N),
                sym[c:c + nx * nx], sym[c + nx * nx], sym[c + nx * nx + 1])

    def param_values(self, x: np.ndarray, xd: np.ndarray, ud: np.ndarray, P: np.ndarray,
                     d: float, slack_weight: float) -> np.ndarray:
        """The numeric parameter vector (order of :meth:`params`)."""
        return np.concatenate([x, xd.ravel(order="F"), ud.ravel(order="F"),
                               np.asarray(P, float).ravel(order="F"), [d, slack_weight]])

    def bound10(self, d: float) -> np.ndarray:
        """Right-hand side of (10) at ``j = 1..N``: ``d N / j`` (docs/math.md §4, form A)."""
        j = np.arange(1, self.N + 1, dtype=float)
        return d * self.N / j

    def pack(self, X: np.ndarray, U: np.ndarray, S: np.ndarray | None, d: float) -> np.ndarray:
        """Decision vector from states, inputs and P-norm slacks (``sigma`` from ``s``)."""
        w = np.zeros(self.nw)
        w[self.ix.ravel()] = X.ravel()
        w[self.iu.ravel()] = U.ravel()
        if self.with_s and self.soft and S is not None and S.size == self.N:
            b = self.bound10(d)
            w[self.isl] = (b + np.maximum(S, 0.0)) ** 2 - b ** 2  # P-norm slack -> sigma
        return w


def sx_nlp(stages: Stages, lay: Layout) -> tuple[dict, ca.Function]:
    """The expanded SX NLP ``{"x", "p", "f", "g"}`` (for CasADi's AD) and its cost function.

    Parameters
    ----------
    stages : Stages
    lay : Layout

    Returns
    -------
    nlp : dict
    cost : casadi.Function
        ``(w, p) -> f``.
    """
    st, N = stages, lay.N
    W = ca.SX.sym("w", lay.nw)
    p = ca.SX.sym("p", lay.np)
    x_meas, Xd, Ud, Pv, d, rho = lay.params(p)
    X = [W[lay.ix[j]] for j in range(N + 1)]
    U = [W[lay.iu[j]] for j in range(N)]
    S = [W[int(k)] for k in lay.isl]
    g, J = [], 0
    for j in range(N + 1):
        if j < N:
            g.append(X[j + 1] - st.F(X[j], U[j]))
            J = J + st.L(X[j], U[j], Xd[:, j], Ud[:, j])[0]
        if j == 0:
            g.append(X[0] - x_meas)
        else:
            rhs = (d * N / j) ** 2 + (S[j - 1] if lay.with_s else 0)
            g.append(st.C(X[j], Xd[:, j], Pv)[0] - rhs)
    J = J + st.C(X[N], Xd[:, N], Pv)[0]
    if lay.with_s:
        J = J + rho * ca.sum1(ca.vertcat(*S))
    return {"x": W, "p": p, "f": J, "g": ca.vertcat(*g)}, ca.Function("cost", [W, p], [J])


def stage_assembled(stages: Stages, lay: Layout, gauss_newton: bool = False,
                    gap_sign: int = 1) -> list[ca.Function]:
    """``nlp(w, p) -> (f, g)``, ``jac_fg(w, p) -> (f, grad f, g, jac g)`` and
    ``hess_lag(w, p, lam_f, lam_g)``, assembled from the per-stage functions.

    Parameters
    ----------
    stages : Stages
    lay : Layout
        With or without the slack variables.
    gauss_newton : bool, optional
        Drop the curvature of the dynamics from the Hessian of the Lagrangian: the cost (6)
        and constraint (10) are quadratic forms of the error, so what remains,
        ``lam_f d2l + lam_c d2c``, is their exact (positive semi-definite for ``lam_c >= 0``)
        Hessian — a generalised Gauss-Newton Hessian (docs/perf.md §2).  The stationarity
        and feasibility tests of the SQP method use the exact gradients either way.
    gap_sign : {1, -1}, optional
        Sign of the gap rows: ``x_{j+1} - F`` (1) or ``F - x_{j+1}`` (-1, the ``A B -I``
        pattern HPIPM's interface expects).

    Returns
    -------
    list of casadi.Function
    """
    st, N, nx, nu = stages, lay.N, lay.nx, lay.nu
    W = ca.MX.sym("w", lay.nw)
    p = ca.MX.sym("p", lay.np)
    x_meas, Xd, Ud, Pv, d, rho = lay.params(p)
    o = lay.offs
    X = [W[o[j]:o[j] + nx] for j in range(N + 1)]
    U = [W[o[j] + nx:o[j] + nx + nu] for j in range(N)]
    S = [W[int(k)] for k in lay.isl]
    nzs = [int(o[j + 1] - o[j]) for j in range(N + 1)]
    XN, UN = ca.horzcat(*X[:-1]), ca.horzcat(*U)
    X1 = ca.horzcat(*X[1:])
    Fk = st.F.map(N)(XN, UN)
    _, Jk = st.JF.map(N)(XN, UN)
    lk, glk, Hlk = st.L.map(N)(XN, UN, Xd[:, :N], Ud)
    ck, gck, Hck = st.C.map(N)(X1, Xd[:, 1:], ca.repmat(Pv, 1, N))
    b = [d * N / j for j in range(1, N + 1)]
    ws = lay.with_s
    sgn = -1.0 if gap_sign < 0 else 1.0  # gap row: sgn (x_{j+1} - F(z_j))
    f = ca.sum2(lk) + ck[N - 1] + (rho * ca.sum1(ca.vertcat(*S)) if ws else 0)
    g = []
    for j in range(N + 1):
        if j < N:
            g.append(sgn * (X[j + 1] - Fk[:, j]))
        if j == 0:
            g.append(X[0] - x_meas)
        else:
            g.append(ck[j - 1] - b[j - 1] ** 2 - (S[j - 1] if ws else 0))
    G = ca.vertcat(*g)
    grad = []
    for j in range(N + 1):
        parts = [glk[:, j]] if j < N else [gck[:, N - 1]]
        if j >= 1 and ws:
            parts.append(rho)
        grad.append(ca.vertcat(*parts))
    Z = ca.MX
    eye = ca.MX.eye(nx)
    rows = []
    for j in range(N + 1):
        if j < N:
            blk = -sgn * Jk[:, j * (nx + nu):(j + 1) * (nx + nu)]
            if j >= 1 and ws:
                blk = ca.horzcat(blk, Z(nx, 1))
            nxt = ca.horzcat(sgn * eye, Z(nx, nzs[j + 1] - nx))
            rows.append([blk if k == j else nxt if k == j + 1 else Z(nx, nzs[k])
                         for k in range(N + 1)])
        if j == 0:
            rows.append([ca.horzcat(eye, Z(nx, nu))] + [Z(nx, nzs[k]) for k in range(1, N + 1)])
        else:
            mid = [Z(1, nu)] if j < N else []
            blk = ca.horzcat(gck[:, j - 1].T, *mid, *([ca.MX(-1.0)] if ws else []))
            rows.append([blk if k == j else Z(1, nzs[k]) for k in range(N + 1)])
    JG = ca.blockcat(rows)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", lay.ng)
    r = lay.rows
    if not gauss_newton:
        mus = sgn * ca.horzcat(*[lam_g[r[j]:r[j] + nx] for j in range(N)])
        HFk = st.HF.map(N)(XN, UN, mus)
    blocks = []
    for j in range(N + 1):
        if j < N:
            Hj = lam_f * Hlk[:, j * (nx + nu):(j + 1) * (nx + nu)]
            if not gauss_newton:
                Hj = Hj - HFk[:, j * (nx + nu):(j + 1) * (nx + nu)]
            if j >= 1:
                lc = lam_g[r[j] + nx]
                Hj = Hj + ca.diagcat(lc * Hck[:, (j - 1) * nx:j * nx], Z(nu, nu))
                if ws:
                    Hj = ca.diagcat(Hj, Z(1, 1))
        else:
            lc = lam_g[r[j]]
            Hj = (lam_f + lc) * Hck[:, (N - 1) * nx:N * nx]
            if ws:
                Hj = ca.diagcat(Hj, Z(1, 1))
        blocks.append(Hj)
    H = ca.diagcat(*blocks)
    return [ca.Function("nlp", [W, p], [f, G], ["x", "p"], ["f", "g"]),
            ca.Function("jac_fg", [W, p], [f, ca.vertcat(*grad), G, JG]),
            ca.Function("hess_lag", [W, p, lam_f, lam_g], [H])]
