"""Solver backends of the OCP and their options (docs/perf.md §1-§3).

* ``ipopt`` -- the reference (interior point, exact Hessian, MUMPS).
* ``fatrop`` -- structure-exploiting interior point (``structure_detection = "auto"`` on the
  stage-wise layout of :class:`stmpc_verify.core.ocp.transcription.Layout`).
* ``sqp`` -- CasADi ``sqpmethod``, exact Hessian, active-set QP ``qrqp``, stage-assembled
  compiled derivatives, warm-started with the shifted primal and dual solution.
* ``fast`` -- as ``sqp`` with the Gauss-Newton Hessian for the hard OCP (docs/perf.md §2; the
  soft OCP keeps the exact Hessian, ``hessian = "auto"``), iteration caps of
  :data:`FAST_MAX_ITER` (hard) and :data:`FAST_SOFT_MAX_ITER` (soft) SQP iterations and
  :data:`FAST_QP_MAX_ITER` active-set iterations per QP, and a **fallback to IPOPT**: a fast
  solve that does not converge, or whose solution fails the numpy re-check, is solved again by
  IPOPT from the same guess
  (:meth:`stmpc_verify.core.ocp.OCP.solve`); the returned solution says so (``fallback_from``,
  status ``"fast:<status>>ipopt:<status>"``).
"""

from __future__ import annotations

from typing import Any

#: Backends available for the OCP.
BACKENDS: tuple[str, ...] = ("ipopt", "fatrop", "sqp", "fast")

#: CasADi nlpsol plugin of each backend.
PLUGIN: dict[str, str] = {"ipopt": "ipopt", "fatrop": "fatrop", "sqp": "sqpmethod",
                          "fast": "sqpmethod"}

#: SQP iteration cap of the ``fast`` backend: its warm solves take 2-4 iterations, cold
#: feasible ones 4-10 (30 cold starts near the paper-case1 reference), 2x that is the cap.
FAST_MAX_ITER = 20

#: SQP iteration cap of the ``fast`` soft OCP: a cold soft solve from elastic slacks at the
#: infeasible start of paper-case1 takes 25 iterations.
FAST_SOFT_MAX_ITER = 40

#: Active-set iteration cap per QP of the ``fast`` backend (qrqp's default is 1000; an
#: infeasible linearisation at a far-off start otherwise costs seconds).
FAST_QP_MAX_ITER = 200

#: The levers of the fast backend, each measurable on its own (benchmarks/ocp_solve.py):
#: ``hessian`` ("auto": Gauss-Newton for the hard OCP, exact for the soft one; "exact";
#: "gauss-newton"), ``qpsol`` of the hard OCP ("qrqp"; "daqp" and "hpipm" load in this CasADi
#: build and were slower on the benchmark, see docs/perf.md §5), the two iteration caps and the
#: IPOPT ``fallback``.
FAST_DEFAULTS: dict[str, Any] = {"hessian": "auto", "qpsol": "qrqp",
                                 "max_iter": FAST_MAX_ITER, "soft_max_iter": FAST_SOFT_MAX_ITER,
                                 "qp_max_iter": FAST_QP_MAX_ITER,
                                 "fallback": True}


#: Real-time iteration (``simulate --rti``, docs/perf.md §6): one SQP iteration of the fast
#: backend's hard OCP from the shifted previous solution, no IPOPT fallback. Its solutions are
#: not converged; only the runtime uses them, never a certificate check.
RTI_LEVERS: dict[str, Any] = {"max_iter": 1, "fallback": False}


def solver_options(backend: str, tol: float, max_iter: int, soft: bool,
                   equality: list[bool] | None = None,
                   fast: dict[str, Any] | None = None,
                   structure: tuple[int, int, int] | None = None) -> dict[str, Any]:
    """CasADi ``nlpsol`` options of ``backend``.

    Parameters
    ----------
    backend : str
        One of :data:`BACKENDS`.
    tol : float
        Convergence tolerance (``solver.tol``).
    max_iter : int
        Iteration limit (``solver.max_iter``; the fast backend caps it at its own
        ``max_iter``).
    soft : bool
        Soft OCP (its stationarity tolerance is ``100 tol`` for the SQP backends: with the
        1e6 slack weight the rounding floor of the absolute dual residual is near 1e-7).
    equality : list of bool, optional
        Which constraints are equalities (fatrop).
    fast : dict, optional
        Levers of the fast backend (:data:`FAST_DEFAULTS` keys).
    structure : (N, nx, nu), optional
        Stage structure of the hard OCP (the ``hpipm`` QP solver needs it).

    Returns
    -------
    dict
    """
    if backend == "ipopt":
        # show_eval_warnings: NaN at a rejected trial point is IPOPT's business (it backs
        # off); a failed solve is still reported through its status.
        return {"print_time": False, "show_eval_warnings": False, "ipopt": {
            "print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter,
            "constr_viol_tol": tol, "compl_inf_tol": tol, "acceptable_iter": 0,
            "mu_strategy": "adaptive",
            # no bound relaxation: with slack weight 1e6 a relaxed slack bound of -1e-8
            # would lower the reported cost by 0.01 per node
            "bound_relax_factor": 0.0}}
    if backend == "fatrop":
        return {"print_time": False, "structure_detection": "auto", "equality": equality,
                "fatrop": {"print_level": 0, "tol": tol, "max_iter": max_iter}}
    qp = "qrqp"
    qp_opts: dict[str, Any] = {"error_on_fail": False}
    it = max_iter
    if backend == "fast":
        lev = {**FAST_DEFAULTS, **(fast or {})}
        qp = "qrqp" if soft else str(lev["qpsol"])  # the soft OCP carries slacks: qrqp
        it = min(max_iter, int(lev["soft_max_iter"] if soft else lev["max_iter"]))
        if qp == "qrqp":
            qp_opts["max_iter"] = int(lev["qp_max_iter"])
        elif qp == "hpipm" and structure is not None:
            N, nx, nu = structure
            qp_opts.update(N=N, nx=[nx] * (N + 1), nu=[nu] * N + [0], ng=[nx] + [1] * N,
                           hpipm={"mode": "speed", "iter_max": 50,
                                  "res_g_max": 1e-8, "res_b_max": 1e-8, "res_d_max": 1e-8,
                                  "res_m_max": 1e-8})
    if qp == "qrqp":
        qp_opts.update(print_iter=False, print_header=False, print_info=False)
    # show_eval_warnings: a NaN at a trial point (a random H5 start) is the solver's business;
    # a failed solve is still reported through its status
    return {"print_time": False, "print_header": False, "print_iteration": False,
            "print_status": False, "show_eval_warnings": False, "qpsol": qp, "max_iter": it,
            "tol_pr": tol,
            "tol_du": tol * (100.0 if soft else 1.0), "convexify_strategy": "none",
            "error_on_fail": False, "calc_lam_p": False, "qpsol_options": qp_opts}
