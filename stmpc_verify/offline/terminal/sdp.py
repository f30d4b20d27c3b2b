"""Common-Lyapunov SDP for the terminal ingredients (docs/math.md §5.4, 6; issue 3 item 1).

Find ``P > 0`` and ``K`` with, at every linearisation ``(A_i, B_i, Q_i)`` (reference samples and,
optionally, box vertices of the error),

    (A_i - B_i K)^T P + P (A_i - B_i K) + Q_i + K^T R K + 2 lam P  <=  -eps I     (*)

i.e. the linearised Assumption-2 decrease ``V_dot + E <= -2 lam V`` (docs/math.md §5.4).
With ``X = P^{-1}`` and ``Y = K X`` (congruence by ``X``, Schur complement on the quadratic
terms) (*) is the LMI

    [[A X + X A^T - B Y - Y^T B^T + 2 lam X,  X Q^{1/2},  Y^T R^{1/2}],
     [Q^{1/2} X,                              -I,         0          ],
     [R^{1/2} Y,                              0,          -I         ]]  <=  -eps I.

The problem is solved in scaled units (cost divided by ``c = lambda_max(Q)``, inputs divided
by their admissible margins ``m_j``, states scaled so that ``Q/c`` has a unit diagonal); the
answer is mapped back exactly.
Input admissibility on the normalised region ``{e^T P~ e <= 1}`` is the LMI
``[[1, Y~_j], [Y~_j^T, X]] >= 0`` (``|K~_j e| <= 1``, spec H4).

Objectives (``terminal.objective``): ``"decay"`` largest ``lam`` (bisection on feasibility,
then the largest region at 0.9 of it), ``"min-lambda-max"`` smallest ``lambda_max(P)``
(``X >= s I``, max ``s``), ``"max-region"`` largest ``trace X`` (sum of squared semi-axes of
the normalised region, scaled coordinates) under the input LMIs.

Every answer is re-checked in plain numpy (:func:`recheck`): ``P`` positive definite and
``lambda_max`` of (*) negative at every linearisation. A failed re-check raises
:class:`~stmpc_verify.core.errors.SolverError`; it is never used.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from stmpc_verify.core.errors import ScenarioError, SolverError

#: Strictness of the LMIs in scaled units.
EPS = 1e-6
#: Accepted solver statuses; the numpy re-check decides whether the answer is used.
_OK = ("optimal", "optimal_inaccurate")
#: Default cost margin: the LMIs use ``(1 + rho) Q`` and ``(1 + rho) R`` so the linearised
#: decrease dominates ``(1 + rho) E``, a margin for the nonlinear remainder and for the
#: times between reference samples.
COST_MARGIN = 1.0


@dataclass
class SDPResult:
    """Answer of :func:`solve_common_lyapunov` (already re-checked)."""

    P: np.ndarray
    K: np.ndarray
    objective: str
    solver: str
    status: str
    decay: float
    r_normalised: float
    recheck: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)


def _psd_sqrt(M: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def input_margins(u_d: np.ndarray, u_lb: np.ndarray, u_ub: np.ndarray) -> np.ndarray:
    """Smallest distance of the feed-forward ``u_d`` (``nu x n`` samples) to the bounds, per
    input: ``m_j = min_t min(u_ub_j - u_d,j(t), u_d,j(t) - u_lb_j)`` (asymmetric bounds)."""
    u_d = np.atleast_2d(u_d)
    return np.minimum((u_ub[:, None] - u_d).min(axis=1), (u_d - u_lb[:, None]).min(axis=1))


def recheck(P: np.ndarray, K: np.ndarray, As: list, Bs: list, Qs: list, R: np.ndarray,
            lam: float = 0.0) -> dict[str, Any]:
    """Plain-numpy re-check of an SDP answer (issue 3 item 1).

    Returns ``ok`` (bool), ``lambda_min_P``, ``max_block_eig`` (largest eigenvalue of (*)
    over all linearisations, relative to ``lambda_max(P)`` in ``max_block_eig_rel``) and the
    index of the worst linearisation.
    """
    P = 0.5 * (P + P.T)
    lp = np.linalg.eigvalsh(P)
    worst, arg = -np.inf, -1
    for i, (A, B, Q) in enumerate(zip(As, Bs, Qs, strict=True)):
        AK = A - B @ K
        N = AK.T @ P + P @ AK + Q + K.T @ R @ K + 2 * lam * P
        v = float(np.linalg.eigvalsh(0.5 * (N + N.T)).max())
        if v > worst:
            worst, arg = v, i
    finite = bool(np.all(np.isfinite(P)) and np.all(np.isfinite(K)))
    return {"ok": bool(finite and lp.min() > 0 and worst < 0), "lambda_min_P": float(lp.min()),
            "lambda_max_P": float(lp.max()), "max_block_eig": worst,
            "max_block_eig_rel": worst / float(lp.max()), "worst_index": arg,
            "n_blocks": len(As)}


def recheck_dense(system: Any, P: np.ndarray, K: np.ndarray, n_ref: int, points: Any,
                  solver: str) -> dict[str, Any]:
    """The linearised decrease of an SDP answer re-checked on a 4x denser reference grid than
    the one it was solved on (plain numpy; docs/math.md §6.2); an answer that fails it is not
    used.

    Parameters
    ----------
    system : TerminalSystem
        The error system in the design frame.
    P, K : ndarray
        The SDP's terminal weight and gain.
    n_ref : int
        Reference samples the SDP was solved on.
    points : ndarray or None
        Extra linearisation points (box vertices), as for the SDP.
    solver : str
        The solver that produced the answer (named in the error).

    Returns
    -------
    dict
        :func:`recheck` on the dense grid.

    Raises
    ------
    SolverError
        When the decrease fails between the SDP samples.
    """
    from stmpc_verify.offline.terminal.linearize import linearizations

    As, Bs, Qs = linearizations(system, system.times(4 * n_ref), points)
    dense = recheck(P, K, As, Bs, Qs, system.R)
    if not dense["ok"]:
        raise SolverError(solver.lower(), "recheck-failed",
                          "the linearised decrease fails between the SDP samples "
                          f"(max block eigenvalue {dense['max_block_eig']:.3g}); raise "
                          "terminal.reference_samples")
    return dense


class _Scaled:
    """The LMI data in scaled units, with a cvxpy problem factory."""

    def __init__(self, As: list, Bs: list, Qs: list, R: np.ndarray, margins: np.ndarray,
                 cost_margin: float = 0.0):
        if np.any(margins <= 0):
            j = int(np.argmin(margins))
            raise ScenarioError("inputs", f"the feed-forward of input {j} reaches its bound "
                                f"(margin {margins[j]:.4g}): no admissible terminal law")
        self.c = float(max(np.linalg.eigvalsh(q).max() for q in Qs))
        self.Du = np.diag(margins)
        qd = np.mean([np.diag(q) for q in Qs], axis=0) / self.c
        if np.any(qd <= 0):
            raise ScenarioError("weights.Q", "diagonal entries must be > 0")
        self.Dx = np.diag(1.0 / np.sqrt(qd))  # e = Dx e~, so Q~ has unit diagonal
        Dxi = np.diag(np.sqrt(qd))
        self.As = [Dxi @ A @ self.Dx for A in As]
        self.Bs = [Dxi @ B @ self.Du for B in Bs]
        g = 1.0 + float(cost_margin)
        self.Qh = [_psd_sqrt(g * self.Dx @ q @ self.Dx / self.c) for q in Qs]
        self.Rh = _psd_sqrt(g * self.Du @ R @ self.Du / self.c)
        self.nx = As[0].shape[0]
        self.nu = Bs[0].shape[1]

    def problem(self, objective: str, lam: float, with_inputs: bool):
        nx, nu = self.nx, self.nu
        X = cp.Variable((nx, nx), symmetric=True)
        Y = cp.Variable((nu, nx))
        cons = [X >> EPS * np.eye(nx)]
        Ix, Iu = np.eye(nx), np.eye(nu)
        for A, B, Qh in zip(self.As, self.Bs, self.Qh, strict=True):
            top = A @ X + X @ A.T - B @ Y - Y.T @ B.T + 2 * lam * X
            M = cp.bmat([[top, X @ Qh, Y.T @ self.Rh],
                         [Qh @ X, -Ix, np.zeros((nx, nu))],
                         [self.Rh @ Y, np.zeros((nu, nx)), -Iu]])
            M = 0.5 * (M + M.T)
            cons.append(M << -EPS * np.eye(2 * nx + nu))
        if with_inputs:
            for j in range(nu):
                Mj = cp.bmat([[np.ones((1, 1)), Y[j:j + 1, :]], [Y[j:j + 1, :].T, X]])
                cons.append(0.5 * (Mj + Mj.T) >> 0)
        s = None
        if objective == "min-lambda-max":
            s = cp.Variable()
            cons.append(X >> s * Ix)
            obj = cp.Maximize(s)
        elif objective in ("max-region", "decay"):
            # trace X = sum of the squared semi-axes of {e~^T X^-1 e~ <= 1}: linear, so the
            # problem stays a pure SDP (log det X needs exponential cones, on which Clarabel
            # stalled for these badly scaled data).
            obj = cp.Maximize(cp.trace(X))
        else:  # feasibility
            obj = cp.Minimize(0)
        return cp.Problem(obj, cons), X, Y

    def unscale(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = 0.5 * (X + X.T)
        Pn = np.linalg.inv(X)
        Pn = 0.5 * (Pn + Pn.T)
        Dxi = np.linalg.inv(self.Dx)
        K = self.Du @ Y @ Pn @ Dxi  # K~ = Y X^-1; u = Du u~, e~ = Dx^-1 e
        P = self.c * Dxi @ Pn @ Dxi
        return 0.5 * (P + P.T), K


#: Solver settings (tolerances a little looser than the defaults: the LMIs are badly scaled in
#: physical units and the numpy re-check, not the solver's status, decides).
SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-7, "max_iter": 300},
    "SCS": {"eps": 1e-6, "max_iters": 20000},
}
#: Second Clarabel rung of the fallback ladder (issue 9 lever 6): a larger static
#: regularisation of the KKT system and more iterations. On the shipped LMIs it turns the
#: max-region ``solver_error`` (Case II) and ``optimal_inaccurate`` (Case I) into ``optimal``.
REGULARISED_OPTIONS: dict[str, Any] = {**SOLVER_OPTIONS["CLARABEL"], "max_iter": 1000,
                                       "static_regularization_constant": 1e-7}
#: Solver settings by rung name.
SETTINGS: dict[tuple[str, str], dict[str, Any]] = {
    ("CLARABEL", "default"): SOLVER_OPTIONS["CLARABEL"],
    ("CLARABEL", "regularised"): REGULARISED_OPTIONS,
    ("SCS", "default"): SOLVER_OPTIONS["SCS"],
}
#: Scaling of every rung (module docstring): cost by ``lambda_max(Q)``, inputs by their
#: margins, states so that the scaled ``Q`` has a unit diagonal.
SCALING = "cost/lambda_max(Q), inputs/margins, states to unit diag(Q)"


def _solve(prob: cp.Problem, solver: str, settings: str = "default") -> tuple[str, dict]:
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # "inaccurate" is recorded in the status instead
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver, **SETTINGS.get((solver, settings), {}))
    except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
        return "solver_error", {"message": str(exc), "time": time.perf_counter() - t0}
    except BaseException as exc:
        # Clarabel's Rust core can panic (pyo3 ``PanicException``, a BaseException, e.g.
        # "Eigval error" in the PSD cone step): a solver failure, never a crash.
        if type(exc).__name__ != "PanicException":
            raise
        return "solver_error", {"message": f"solver panic: {exc}",
                                "time": time.perf_counter() - t0}
    stats = prob.solver_stats
    info = {"time": time.perf_counter() - t0, "iterations": getattr(stats, "num_iters", None),
            "solve_time": getattr(stats, "solve_time", None)}
    return str(prob.status), info


#: Solver order of the fallback: the requested solver first, then the others.
SOLVERS = ("CLARABEL", "SCS")


def ladder(solver: str, fallback: bool = True) -> list[tuple[str, str]]:
    """The ``(solver, settings)`` rungs tried in order (issue 9 lever 6): the requested
    solver's rungs first (Clarabel: ``default``, then ``regularised``), then, with
    ``fallback``, the other solver's."""
    rungs = [k for k in SETTINGS if k[0] == solver]
    if fallback:
        rungs += [k for k in SETTINGS if k[0] != solver]
    return rungs


def solve_common_lyapunov(As: list, Bs: list, Qs: list, R: np.ndarray, u_d: np.ndarray,
                          u_lb: np.ndarray, u_ub: np.ndarray, *, objective: str = "max-region",
                          solver: str = "CLARABEL", decay_max: float = 10.0,
                          decay_steps: int = 8, cost_margin: float = COST_MARGIN,
                          fallback: bool = True) -> SDPResult:
    """Solve the common-Lyapunov LMI in scaled units along the rungs of :func:`ladder`.

    The first rung whose status is ``optimal`` and whose answer passes the numpy re-check is
    used. An ``optimal_inaccurate`` answer that passes the re-check is kept and used only if
    no later rung of the *same* solver gives ``optimal`` (the other solver is not tried for
    it). ``SDPResult.solver`` names the solver, ``info["solved_by"]`` / ``info["settings"]`` /
    ``info["scaling"]`` the rung; ``info["attempts"]`` records every attempt with its status
    or error.

    Raises
    ------
    SolverError
        Every rung failed (the message lists each attempt).
    ScenarioError
        Unknown objective/solver, or a feed-forward that touches an input bound.
    """
    if solver not in SOLVERS:
        raise ScenarioError("terminal.sdp_solver", f"unknown solver {solver!r}")
    attempts: list[dict[str, Any]] = []
    kept: SDPResult | None = None
    for sv, settings in ladder(solver, fallback):
        if kept is not None and sv != kept.solver:
            break
        try:
            res = _solve_common_lyapunov(As, Bs, Qs, R, u_d, u_lb, u_ub, objective=objective,
                                         solver=sv, decay_max=decay_max,
                                         decay_steps=decay_steps, cost_margin=cost_margin,
                                         settings=settings)
        except SolverError as exc:
            attempts.append({"solver": sv, "settings": settings, "ok": False,
                             "error": str(exc)})
            continue
        attempts.append({"solver": sv, "settings": settings, "ok": True,
                         "status": res.status})
        res.info.update(solved_by=sv, settings=settings, scaling=SCALING)
        if res.status == "optimal":
            kept = res
            break
        if kept is None:
            kept = res
    if kept is not None:
        kept.info["attempts"] = attempts
        return kept
    raise SolverError(solver.lower(), "all-solvers-failed",
                      "; ".join(f"{a['solver']} ({a['settings']}): {a['error']}"
                                for a in attempts))


def _solve_common_lyapunov(As: list, Bs: list, Qs: list, R: np.ndarray, u_d: np.ndarray,
                           u_lb: np.ndarray, u_ub: np.ndarray, *, objective: str = "max-region",
                           solver: str = "CLARABEL", decay_max: float = 10.0,
                           decay_steps: int = 8, cost_margin: float = COST_MARGIN,
                           settings: str = "default") -> SDPResult:
    """Solve the common-Lyapunov LMI (module docstring) with one solver and re-check it.

    Parameters
    ----------
    As, Bs, Qs : lists of arrays
        Linearisations ``A_i``, ``B_i`` and frame weights ``Q_e(t_i)``.
    R : (nu, nu) array
    u_d : (nu, n) array
        Feed-forward samples (for the input margins).
    u_lb, u_ub : (nu,) arrays
    objective : {"decay", "min-lambda-max", "max-region"}
    solver : {"CLARABEL", "SCS"}
    cost_margin : float
        ``rho`` of :data:`COST_MARGIN`.
    settings : {"default", "regularised"}
        Solver settings of :data:`SETTINGS`.

    Raises
    ------
    SolverError
        Solver failure or infeasibility, or an answer that fails the numpy re-check.
    ScenarioError
        Unknown objective/solver, or a feed-forward that touches an input bound.
    """
    if objective not in ("decay", "min-lambda-max", "max-region"):
        raise ScenarioError("terminal.objective", f"unknown objective {objective!r}")
    if solver not in ("CLARABEL", "SCS"):
        raise ScenarioError("terminal.sdp_solver", f"unknown solver {solver!r}")
    R = np.atleast_2d(np.asarray(R, float))
    margins = input_margins(u_d, np.asarray(u_lb, float), np.asarray(u_ub, float))
    sc = _Scaled(As, Bs, Qs, R, margins, cost_margin)
    info: dict[str, Any] = {"n_lmis": len(As), "cost_scale": sc.c, "input_margins":
                            margins.tolist(), "eps": EPS, "cost_margin": cost_margin}
    lam = 0.0
    if objective == "decay":
        lo, hi = 0.0, float(decay_max)
        feas: list[dict] = []
        st, _ = _solve(sc.problem("feasibility", 0.0, True)[0], solver, settings)
        if st not in _OK:
            raise SolverError(solver.lower(), st, "common-Lyapunov LMI infeasible at decay 0")
        for _ in range(int(decay_steps)):
            mid = 0.5 * (lo + hi)
            st, _ = _solve(sc.problem("feasibility", mid, True)[0], solver, settings)
            feas.append({"lam": mid, "status": st})
            if st in _OK:
                lo = mid
            else:
                hi = mid
        lam = 0.9 * lo
        info["decay_bisection"] = feas
    prob, X, Y = sc.problem(objective, lam, True)
    status, sinfo = _solve(prob, solver, settings)
    info.update(sinfo)
    if status not in _OK or X.value is None:
        raise SolverError(solver.lower(), status, f"common-Lyapunov LMI ({objective}) over "
                          f"{len(As)} linearisations")
    # residuals: largest constraint violation reported by cvxpy
    info["max_constraint_violation"] = float(max(c.violation().max() for c in prob.constraints))
    P, K = sc.unscale(np.asarray(X.value), np.asarray(Y.value))
    chk = recheck(P, K, As, Bs, Qs, R, lam)
    chk["input_lmi_min_eig"] = float(min(
        np.linalg.eigvalsh(np.block([[np.ones((1, 1)), Y.value[j:j + 1, :]],
                                     [Y.value[j:j + 1, :].T, X.value]])).min()
        for j in range(sc.nu)))
    if not chk["ok"]:
        raise SolverError(solver.lower(), "recheck-failed",
                          f"numpy re-check: lambda_min(P) = {chk['lambda_min_P']:.3g}, "
                          f"max block eigenvalue = {chk['max_block_eig']:.3g}")
    return SDPResult(P=P, K=K, objective=objective, solver=solver, status=status, decay=lam,
                     r_normalised=float(np.sqrt(sc.c)), recheck=chk, info=info)
