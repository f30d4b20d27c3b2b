"""Stage ``theorem1``: optimal predictions from points just outside ``X_r`` (the left side of
the Theorem-1 cost-decrease condition; docs/math.md §5.6)."""

from __future__ import annotations

from typing import Any

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import SolverError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import THEOREM1_OUTSIDE, THEOREM1_SAMPLES
from stmpc_verify.offline.certify.results import Theorem1Stage


# -- stage 6: Theorem-1 left side ---------------------------------------------------------------
def theorem1_stage(problem: Problem, design: Design, seed: int) -> Theorem1Stage:
    """Stage ``theorem1``: :func:`theorem1_lhs`; an OCP engine that fails leaves the left side
    missing with the reason (the Theorem-1 checks are then ``inconclusive``).

    Parameters
    ----------
    problem : Problem
    design : Design
    seed : int
        Seed of the start points.

    Returns
    -------
    Theorem1Stage
    """
    try:
        return theorem1_lhs(problem, design, seed)
    except (SolverError, ImportError) as exc:
        return Theorem1Stage(lhs={"reason": f"OCP error: {exc!r}"},
                             notes=[f"Theorem-1 stage failed: {exc!r}"])


def theorem1_lhs(problem: Problem, design: Design, seed: int) -> Theorem1Stage:
    """``min over start points of int_0^tau ||x_hat_e||_Q^2 ds`` for ``tau in [0, T]``, the
    start points just outside ``X_r`` at random times; predictions by the hard OCP, integrated
    with the plant step (RK4, ZOH inputs); with ``quantities.theorem1``.

    Parameters
    ----------
    problem : Problem
    design : Design
    seed : int

    Returns
    -------
    Theorem1Stage
    """
    from stmpc_verify.core.ocp import get_ocp

    sc = problem.scenario
    ocp = get_ocp(problem, design, backend=sc.solver.backend, soft=False)
    rng = np.random.default_rng(seed)
    h = sc.simulation.plant_step
    nx = problem.model.nx
    C = np.linalg.cholesky(design.P)
    curves, statuses = [], []
    t_hi = max(sc.simulation.duration - problem.T, 0.0)
    for _ in range(THEOREM1_SAMPLES):
        t0 = float(rng.uniform(0.0, t_hi))
        z = rng.normal(size=nx)
        e = np.linalg.solve(C.T, z / np.linalg.norm(z)) * design.r * THEOREM1_OUTSIDE
        xd0 = np.asarray(problem.reference.state(t0), float).ravel()
        x_e = design.frame_matrix(problem, xd0).T @ e
        x = xd0 + x_e
        sol = ocp.solve(x, t0)
        statuses.append(sol.status if sol.success else f"failed: {sol.status}")
        if not sol.success:
            continue
        X = problem.rollout(x, sol.u[:problem.N], grid="plant").T
        ts = [t0]
        for _k in range(X.shape[1] - 1):
            ts.append(ts[-1] + h)
        E = problem.error(X, np.array(ts))
        q = np.einsum("ik,ij,jk->k", E, problem.Q, E)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * h)])
        curves.append(cum)
    out: dict[str, Any] = {"statuses": statuses, "samples": THEOREM1_SAMPLES, "seed": seed,
                           "outside_factor": THEOREM1_OUTSIDE}
    if curves:
        taus = np.arange(len(curves[0])) * h
        out["taus"] = taus
        out["lhs"] = np.min(np.array(curves), axis=0)
        out["solved"] = len(curves)
    else:
        out["reason"] = "the OCP failed at every start point just outside X_r"
    record = {k: v for k, v in out.items() if k not in ("taus", "lhs")}
    if "lhs" in out:
        record["lhs_at_T"] = float(out["lhs"][-1])
    return Theorem1Stage(lhs=out, quantities={"theorem1": record})
