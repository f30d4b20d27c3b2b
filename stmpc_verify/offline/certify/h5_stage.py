"""Stage ``h5``: initial feasibility of the hard OCP at ``x0`` (multi-start) and, when it
fails, the L1 slack of the soft OCP (H5; docs/math.md §5.5).

The starts are solved by the ``fast`` backend (:data:`H5_BACKEND`, without its IPOPT
fallback: the multi-start is the search, and a start counts as feasible only when it converged
and passed the numpy re-check of every constraint); the soft solve that supplies the slack of
a failed H5 keeps the fallback, so its slack is always that of a converged solve (IPOPT's when
the fast solve fails).  The backend of each start is recorded.

When every start fails and the soft OCP reaches slack ``<= H5_TOL`` (its optimum satisfies
constraint (10) to the tolerance), one more hard start is solved from the soft optimum
(``"warm": "soft"`` in its record; fast backend, no fallback): on long horizons the fast
backend's iteration cap stops the cold starts before they converge (docs/bound-forms.md §7.2).
That start counts, as every start does, only when it converged and passed the re-check.
"""

from __future__ import annotations

import math

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import SolverError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.results import StageResult
from stmpc_verify.offline.conditions import h5_initial_feasibility

#: OCP backend of the H5 multi-start (docs/perf.md §4).
H5_BACKEND = "fast"

#: Feasibility tolerance of H5 (the default of
#: :func:`~stmpc_verify.offline.conditions.h5_initial_feasibility`).
H5_TOL = 1e-6


# -- stage 5: H5 ---------------------------------------------------------------------------
def h5_stage(problem: Problem, design: Design, seed: int) -> StageResult:
    """Stage ``h5``: :func:`h5_checks`; an OCP engine that fails leaves H5 ``inconclusive``
    with the reason (a note says so).

    Parameters
    ----------
    problem : Problem
    design : Design
    seed : int
        Seed of the perturbed warm starts.

    Returns
    -------
    StageResult
    """
    try:
        return h5_checks(problem, design, seed)
    except (SolverError, ImportError) as exc:
        return StageResult(checks=[h5_initial_feasibility(starts=[], slack=None,
                                                          reason=f"OCP error: {exc!r}")],
                           notes=[f"H5 stage failed: {exc!r}"])


def h5_checks(problem: Problem, design: Design, seed: int) -> StageResult:
    """H5 at ``x0``: the hard OCP from ``solver.starts`` seeded starts (the first cold), the
    soft OCP's slack when none is feasible, and one hard start from the soft optimum when that
    slack is within tolerance; the check and ``quantities.h5_starts`` (``h5_soft``).

    Parameters
    ----------
    problem : Problem
    design : Design
    seed : int

    Returns
    -------
    StageResult
    """
    from stmpc_verify.core.ocp import OCPSolution, get_ocp

    quantities: dict = {}

    sc = problem.scenario
    backend = H5_BACKEND
    ocp = get_ocp(problem, design, backend=backend, soft=False)
    rng = np.random.default_rng(seed)
    x0 = problem.x0
    starts = []
    xd, ud = ocp.reference_window(0.0)
    lb, ub = problem.model.u_lb, problem.model.u_ub
    for k in range(sc.solver.starts):
        warm = None
        if k > 0:
            U = np.clip(ud.T + rng.normal(scale=0.25 * (ub - lb) / 2, size=ud.T.shape), lb, ub)
            X = problem.rollout(x0, U)
            warm = OCPSolution(success=False, status="guess", backend=backend, t0=0.0,
                               cost=0.0, u=U, x=X, slack=0.0, iterations=0,
                               solve_time=0.0, dt=problem.dt, slacks=np.zeros(U.shape[0]))
        try:
            sol = ocp.solve(x0, 0.0, warm=warm, fallback=False)
            starts.append({"success": bool(sol.success), "status": sol.status,
                           "backend": sol.backend,
                           "violation": float(sol.violation), "cost": float(sol.cost),
                           "iterations": int(sol.iterations)})
        except SolverError as exc:
            starts.append({"success": False, "status": f"error: {exc}",
                           "violation": math.inf})
    slack = None
    if not any(s["success"] for s in starts):
        soft = get_ocp(problem, design, backend=backend, soft=True)
        ssol = soft.solve(x0, 0.0)
        slack = float(ssol.slack) if ssol.success else None
        quantities["h5_soft"] = {"success": bool(ssol.success), "status": ssol.status,
                                      "backend": ssol.backend,
                                      "slack": float(ssol.slack),
                                      "slacks": np.asarray(ssol.slacks, float).tolist()}
        if slack is not None and slack <= H5_TOL:   # polish the soft optimum in the hard OCP
            try:
                sol = ocp.solve(x0, 0.0, warm=ssol, fallback=False)
                starts.append({"success": bool(sol.success), "status": sol.status,
                               "backend": sol.backend, "warm": "soft",
                               "violation": float(sol.violation), "cost": float(sol.cost),
                               "iterations": int(sol.iterations)})
            except SolverError as exc:
                starts.append({"success": False, "status": f"error: {exc}", "warm": "soft",
                               "violation": math.inf})
    quantities["h5_starts"] = starts
    return StageResult(checks=[h5_initial_feasibility(starts=starts, slack=slack, tol=H5_TOL,
                                                      seed=seed)], quantities=quantities)
