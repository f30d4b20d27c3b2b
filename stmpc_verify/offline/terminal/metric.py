"""A terminal metric co-designed for a small log-norm (issue 9 lever 2; docs/metric-codesign.md).

The common-Lyapunov LMIs of :mod:`~stmpc_verify.offline.terminal.sdp` (in the scaled variables
``X = P~^{-1}``, ``Y = K~ X``) are joined by the log-norm LMIs

    X J~_i^T + J~_i X  <=  2 mu X,        J~_i = Dx^{-1} J_i Dx,                  (M)

one for each frame-corrected Jacobian sample ``J_i`` of the operating set
(docs/metric-codesign.md §1). For fixed ``mu`` (M) is linear in ``X``; it says
``mu_P(J_i) <= mu`` for ``P ~ X^{-1}`` (the log-norm is invariant under the state scaling
``Dx`` and under scaling ``P`` by a constant). The smallest feasible ``mu`` is found by a
geometric bisection on the gap ``mu - a``, where ``a = max_i max Re lambda(J_i)`` is a lower
bound valid for every metric (docs/metric-codesign.md §2), and the design is then solved at
the target ``mu`` with the scenario's region objective.

The samples make ``mu`` a *target* for the design only: the certificate's ``mu`` is still
computed by the sound branch and bound in the designed ``P`` (``lipschitz.mu``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from stmpc_verify.core.bisect import geometric_bisect
from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.terminal.sdp import (
    _OK,
    COST_MARGIN,
    EPS,
    SCALING,
    _Scaled,
    _solve,
    input_margins,
    ladder,
    recheck,
    recheck_dense,
)

#: Geometric bisection steps on ``mu - a`` and the relative stop tolerance.
BISECTION_STEPS = 14
BISECTION_RTOL = 0.02
#: Defaults of ``terminal.codesign_tradeoff`` and ``terminal.codesign_samples``.
DEFAULT_TRADEOFF, DEFAULT_SAMPLES = 0.1, 200
#: Re-solves at a lowered target when the region solve overshoots ``mu`` (solver tolerance).
TIGHTEN_STEPS = 3
#: Cutting-plane rounds per solve and pool samples added per round.
CUT_ROUNDS, CUTS_PER_ROUND = 4, 40


@dataclass
class CodesignResult:
    """Answer of :func:`codesign_metric` (re-checked in numpy)."""

    P: np.ndarray
    K: np.ndarray
    mu_target: float
    mu_min: float
    mu_free: float
    mu_designed: float
    status: str
    solver: str
    recheck: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)


def lognorm(P: np.ndarray, Js: np.ndarray) -> np.ndarray:
    """``mu_P(J) = lambda_max(sym(W J W^{-1}))``, ``W^T W = P``, at each matrix of ``Js``
    (docs/bound-forms.md §1; numpy, for the sampled values)."""
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    W = (V * np.sqrt(lam)) @ V.T
    Wi = (V / np.sqrt(lam)) @ V.T
    M = W @ np.asarray(Js, float) @ Wi
    return np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, -1, -2)))[..., -1]


def spectral_floor(Js: np.ndarray) -> float:
    """``a = max_i max Re lambda(J_i)``: no metric has ``mu_P(J_i) < a``
    (docs/metric-codesign.md §2)."""
    return float(max(np.linalg.eigvals(J).real.max() for J in np.asarray(Js, float)))


def jacobian_samples(problem: Problem, frame: str, n: int, seed: int,
                     vertex_times: int = 0) -> np.ndarray:
    """Frame-corrected Jacobians ``A(t, z, u)`` of the declared operating set
    (docs/bound-forms.md §1; :mod:`stmpc_verify.offline.lipschitz.sets`), shape ``(m, nx, nx)``.

    ``n`` seeded points (``numpy.random.default_rng(seed)``): a quarter along the reference
    (``z = 0``, ``u = u_d``), the rest uniform in the set; then, if ``vertex_times > 0``, the
    vertices of the box over the coordinates ``A`` depends on (``u = u_d``) at
    ``vertex_times`` equally spaced times (docs/metric-codesign.md §1: ``mu_P`` is convex in
    ``A``, so where ``A`` is affine in those coordinates the vertices carry the maximum).
    """
    import itertools

    from stmpc_verify.offline.lipschitz.sets import matrix_function, operating_set

    oset = operating_set(problem)
    mf = matrix_function(problem, oset.kind, frame)
    rng = np.random.default_rng(seed)
    nx, nu = problem.model.nx, problem.model.nu
    ts = rng.uniform(*oset.t_range, size=n)
    z = rng.uniform(oset.z_lower[:, None], oset.z_upper[:, None], size=(nx, n))
    u = rng.uniform(oset.u_lower[:, None], oset.u_upper[:, None], size=(nu, n))
    along = np.arange(n) < max(1, n // 4)
    u_along = np.zeros(n, bool)
    if vertex_times > 0:
        dims = list(mf.z_dims)
        corners = np.array(list(itertools.product((0, 1), repeat=len(dims))), float)
        tv = np.repeat(np.linspace(*oset.t_range, int(vertex_times)), len(corners))
        zv = np.zeros((nx, tv.size)) if oset.kind == "reference-box" else np.full(
            (nx, tv.size), np.nan)
        cv = np.tile(corners, (int(vertex_times), 1)).T
        lo, hi = oset.z_lower[dims, None], oset.z_upper[dims, None]
        zv[dims] = lo + cv * (hi - lo)
        ts = np.concatenate([ts, tv])
        z = np.concatenate([z, zv], axis=1)
        u = np.concatenate([u, np.zeros((nu, tv.size))], axis=1)
        along = np.concatenate([along, np.zeros(tv.size, bool)])
        u_along = np.concatenate([np.zeros(n, bool), np.ones(tv.size, bool)])
    m = ts.size
    xd = problem.reference.state(ts).reshape(nx, m)
    ud = problem.reference.input(ts).reshape(nu, m)
    if oset.kind != "reference-box":   # absolute box: unset coordinates on the reference
        z = np.where(np.isnan(z), xd, z)
    z[:, along] = 0.0 if oset.kind == "reference-box" else xd[:, along]
    u[:, along | u_along] = ud[:, along | u_along]
    return mf.evaluate(z, u, xd, ud)


class _Codesign:
    """The scaled terminal LMIs plus (M), with a solve at fixed ``mu``."""

    def __init__(self, sc: _Scaled, Js: np.ndarray, objective: str,
                 rungs: list[tuple[str, str]], c_star_min: float | None = None,
                 cost_margin: float = COST_MARGIN, pool: np.ndarray | None = None):
        self.sc = sc
        # cutting planes: the worst pool samples of each answer join the LMI samples
        self.pool = np.zeros((0,) + np.shape(Js)[1:]) if pool is None else np.asarray(pool)
        # (C): lambda_min(P^-1 Q_i) >= c_star_min  <=>  X >= c_star_min Q~_i^-1 (§4)
        g = 1.0 + float(cost_margin)
        self.Qinv = ([] if c_star_min is None else
                     [float(c_star_min) * np.linalg.inv(Qh @ Qh / g) for Qh in sc.Qh])
        Dxi = np.linalg.inv(sc.Dx)
        self.Js = [Dxi @ J @ sc.Dx for J in np.asarray(Js, float)]
        self.objective = objective
        self.rungs = rungs
        self.attempts: list[dict[str, Any]] = []

    def problem(self, mu: float | None, objective: str):
        """The scaled problem with (M) at ``mu`` (without (M) for ``mu = None``)."""
        prob, X, Y = self.sc.problem(objective, 0.0, True)
        extra = []
        for J in self.Js if mu is not None else ():
            M = X @ J.T + J @ X - 2.0 * mu * X
            extra.append(0.5 * (M + M.T) << 0)
        extra += [X >> 0.5 * (Qi + Qi.T) for Qi in self.Qinv]
        return cp.Problem(prob.objective, prob.constraints + extra), X, Y

    def solve(self, mu: float | None, objective: str) -> tuple[str, Any, Any, str, str]:
        """First rung with an accepted status; ``status`` of the last rung otherwise."""
        st = "not-run"
        for sv, settings in self.rungs:
            prob, X, Y = self.problem(mu, objective)
            st, _ = _solve(prob, sv, settings)
            self.attempts.append({"mu": mu, "objective": objective, "solver": sv,
                                  "settings": settings, "status": st})
            if st in _OK and X.value is not None:
                return st, np.asarray(X.value), np.asarray(Y.value), sv, settings
            if st == "infeasible":   # a certificate of infeasibility: no other rung
                break
        return st, None, None, "", ""

    def physical(self) -> np.ndarray:
        """The LMI samples in physical coordinates."""
        Dxi = np.linalg.inv(self.sc.Dx)
        return np.asarray([self.sc.Dx @ J @ Dxi for J in self.Js])

    def cut(self, P: np.ndarray, mu: float) -> bool:
        """Add the (at most :data:`CUTS_PER_ROUND`) worst pool samples with ``mu_P > mu``
        to the LMI samples; true if any was added (docs/metric-codesign.md §2)."""
        if not len(self.pool):
            return False
        v = lognorm(P, self.pool)
        bad = np.flatnonzero(v > mu + _tol(mu))
        if not bad.size:
            return False
        bad = bad[np.argsort(v[bad])[::-1][:CUTS_PER_ROUND]]
        Dxi = np.linalg.inv(self.sc.Dx)
        self.Js += [Dxi @ J @ self.sc.Dx for J in self.pool[bad]]
        self.pool = np.delete(self.pool, bad, axis=0)
        return True

    def feasible(self, mu: float) -> bool:
        """Feasible at ``mu`` *on numpy recheck* over the LMI samples and the pool: an
        answer whose ``P`` has ``mu_P(J_i)`` above ``mu`` on the samples (an inaccurate
        solve) counts as infeasible; pool samples above ``mu`` become cuts and the problem
        is solved again (at most :data:`CUT_ROUNDS` times, then infeasible)."""
        for _ in range(CUT_ROUNDS + 1):
            st, X, Y, _, _ = self.solve(mu, "feasibility")
            if X is None:
                return False
            P, _ = self.sc.unscale(X, Y)
            ok = float(lognorm(P, self.physical()).max()) <= mu + _tol(mu)
            self.attempts[-1]["recheck_mu"] = ok
            if not ok:
                return False
            if not self.cut(P, mu):
                return True
        return False


def _tol(mu: float) -> float:
    """Slack of the numpy re-check of (M) (solver tolerance)."""
    return 1e-6 * max(1.0, abs(mu)) + 10 * EPS


def codesign_metric(As: list, Bs: list, Qs: list, R: np.ndarray, u_d: np.ndarray,
                    u_lb: np.ndarray, u_ub: np.ndarray, Js: np.ndarray, *,
                    mu: float | None = None, tradeoff: float = 0.1,
                    objective: str = "max-region", solver: str = "CLARABEL",
                    cost_margin: float = COST_MARGIN, mu_free: float | None = None,
                    c_star_min: float | None = None, pool: np.ndarray | None = None
                    ) -> CodesignResult:
    """Terminal ``P``, ``K`` with the smallest (or a target) log-norm on the samples ``Js``.

    Parameters
    ----------
    As, Bs, Qs, R, u_d, u_lb, u_ub
        The terminal LMI data of :func:`~stmpc_verify.offline.terminal.sdp.solve_common_lyapunov`.
    Js : (m, nx, nx) array
        Frame-corrected Jacobian samples (:func:`jacobian_samples`).
    mu : float, optional
        Target log-norm; default ``mu_min + tradeoff (mu_free - mu_min)``.
    tradeoff : float
        In ``[0, 1]`` (docs/metric-codesign.md §3).
    objective : {"max-region", "min-lambda-max"}
        Region objective at the target ``mu``.
    mu_free : float, optional
        ``mu`` of the design without (M) on ``Js`` (computed with the plain SDP if omitted).
    c_star_min : float, optional
        Keep ``c* = min_i lambda_min(P^{-1} Q_i) >= c_star_min`` (constraint (C),
        docs/metric-codesign.md §4); ``mu_free`` is then the plain SDP's with (C).
    pool : (p, nx, nx) array, optional
        Further Jacobian samples, checked in numpy after each solve; the worst ones that
        exceed ``mu`` are added to the LMIs (cutting planes).

    Raises
    ------
    SolverError
        The LMIs are infeasible at the target (or at ``mu_free``), or the answer fails the
        numpy re-check (terminal LMIs, or ``mu_P(J_i) <= mu`` beyond a 1e-6 relative slack).
    """
    if objective not in ("max-region", "min-lambda-max"):
        raise ScenarioError("terminal.objective", f"{objective!r} is not available with "
                            "design = 'lognorm-codesign' (use max-region or min-lambda-max)")
    R = np.atleast_2d(np.asarray(R, float))
    Js = np.asarray(Js, float)
    margins = input_margins(u_d, np.asarray(u_lb, float), np.asarray(u_ub, float))
    sc = _Scaled(As, Bs, Qs, R, margins, cost_margin)
    cd = _Codesign(sc, Js, objective, ladder(solver), c_star_min, cost_margin, pool)
    a = spectral_floor(Js)
    if mu_free is None:
        st, X, Y, _, _ = cd.solve(None, objective)   # without (M): the plain SDP
        if X is None:
            raise SolverError(solver.lower(), st, "terminal LMIs infeasible without (M)")
        P0, _ = sc.unscale(X, Y)
        mu_free = float(lognorm(P0, Js).max())
    info: dict[str, Any] = {"spectral_floor": a, "mu_free": mu_free, "n_jacobians": len(Js),
                            "scaling": SCALING, "c_star_min": c_star_min}
    if mu is None:
        span = max(mu_free - a, 1e-9 * max(1.0, abs(a)))
        g_hi = span
        if not cd.feasible(a + g_hi):
            raise SolverError(solver.lower(), "infeasible", f"LMIs with (M) infeasible at "
                              f"mu_free = {mu_free:.6g}")
        g_lo = 1e-6 * span
        if cd.feasible(a + g_lo):
            g_hi = g_lo                      # the floor is (numerically) attained
        else:
            g_lo, g_hi = geometric_bisect(lambda g: not cd.feasible(a + g), g_lo, g_hi,
                                          BISECTION_STEPS, BISECTION_RTOL)
        mu_min = a + g_hi
        info["bracket"] = [a + g_lo, a + g_hi]
        mu_t = mu_min + float(tradeoff) * (mu_free - mu_min)
    else:
        mu_min, mu_t = float("nan"), float(mu)
    # the region objective pushes the answer onto the boundary of (M), where the solver's
    # tolerance can leave mu_P(J_i) a little above the target: solve again at a target
    # lowered by twice the excess (at most TIGHTEN_STEPS times); never accept the excess.
    mu_solve = mu_t
    for _ in range(TIGHTEN_STEPS + CUT_ROUNDS + 1):
        st, X, Y, sv, settings = cd.solve(mu_solve, objective)
        if X is None:
            raise SolverError(solver.lower(), st,
                              f"co-design LMIs infeasible at mu = {mu_solve:.6g}")
        P, K = sc.unscale(X, Y)
        mu_d = float(lognorm(P, cd.physical()).max())
        if mu_d > mu_t + _tol(mu_t):
            mu_solve -= 2.0 * (mu_d - mu_t)
        elif not cd.cut(P, mu_t):
            break
    info["attempts"] = cd.attempts
    info["mu_solved"] = mu_solve
    info["n_jacobians_final"] = len(cd.Js)
    info["mu_pool"] = float(lognorm(P, pool).max()) if pool is not None else None
    chk = recheck(P, K, As, Bs, Qs, R)
    chk["mu_designed"] = mu_d
    chk["c_star"] = float(min(np.linalg.eigvals(np.linalg.solve(P, q)).real.min() for q in Qs))
    if c_star_min is not None and chk["c_star"] < c_star_min * (1 - 1e-4):
        chk["ok"] = False
    if not chk["ok"] or mu_d > mu_t + _tol(mu_t):
        raise SolverError(sv.lower(), "recheck-failed",
                          f"numpy re-check: max block eigenvalue {chk['max_block_eig']:.3g}, "
                          f"mu_P on the samples {mu_d:.6g} against the target {mu_t:.6g}")
    info.update(solved_by=sv, settings=settings)
    return CodesignResult(P=P, K=K, mu_target=mu_t, mu_min=mu_min, mu_free=mu_free,
                          mu_designed=mu_d, status=st, solver=sv, recheck=chk, info=info)


def design_codesign(problem: Problem, system: Any, info: dict[str, Any],
                    timings: dict[str, float]) -> tuple[np.ndarray, np.ndarray, str]:
    """``terminal.design = "lognorm-codesign"`` (docs/metric-codesign.md §2-§3): the
    co-designed ``P``, ``K`` and label, with the record in ``info`` (``sdp``, ``codesign``)
    and the times in ``timings``; the dense re-check between the reference samples as for
    ``design = "sdp"``."""
    from stmpc_verify.offline.terminal import box_vertices
    from stmpc_verify.offline.terminal.linearize import linearizations

    sc = problem.scenario
    ts = sc.terminal
    tic = time.perf_counter()
    tref = system.times(ts.reference_samples)
    points = None
    if ts.box_vertices:
        points, info["box_vertices"] = box_vertices(system, np.asarray(ts.box_halfwidth))
    As, Bs, Qs = linearizations(system, tref, points)
    seed = int(np.random.SeedSequence([int(sc.seed), _CODESIGN_ENTROPY]).generate_state(1)[0])
    tradeoff = DEFAULT_TRADEOFF if ts.codesign_tradeoff is None else ts.codesign_tradeoff
    n_samples = DEFAULT_SAMPLES if ts.codesign_samples is None else ts.codesign_samples
    Js = jacobian_samples(problem, system.frame, n_samples, seed)
    timings["linearize"] = time.perf_counter() - tic
    tic = time.perf_counter()
    res = codesign_metric(As, Bs, Qs, system.R, system.u_d_at(system.times(2001)),
                          system.u_lb, system.u_ub, Js, mu=ts.codesign_mu,
                          tradeoff=tradeoff, objective=ts.objective,
                          solver=ts.sdp_solver)
    timings["sdp"] = time.perf_counter() - tic
    info["sdp"] = {"status": res.status, "solver": res.solver, "objective": ts.objective,
                   "recheck": res.recheck, **res.info}
    info["codesign"] = {"mu_target": res.mu_target, "mu_min": res.mu_min,
                        "mu_free": res.mu_free, "mu_designed": res.mu_designed,
                        "tradeoff": tradeoff, "samples": n_samples,
                        "seed": seed, "note": "sampled mu_P on the design samples: a target "
                        "only; the certificate's mu is the sound bound (lipschitz.mu)"}
    info["sdp"]["recheck_dense"] = recheck_dense(system, res.P, res.K, ts.reference_samples,
                                                 points, res.solver)
    label = (f"SDP co-designed metric (log-norm target {res.mu_target:.4g}, "
             f"{ts.objective}, {res.solver})")
    return res.P, res.K, label


#: Extra entropy word of the co-design's Jacobian samples (independent of other draws).
_CODESIGN_ENTROPY = 0xC0DE
