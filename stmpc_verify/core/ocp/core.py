"""The OCP object: built once per content key, solved many times (paper eqs. (6)-(10)).

Parameters of the NLP: the measured state, the reference window ``x_d(s_0..s_N)`` and
``tau_d(s_0..s_{N-1})``, ``vec(P)``, ``d`` and the slack weight, so one compiled library serves
every design of a scenario.  Every solve records the solver's status, iterations and wall
time; ``success`` is true only if the solver reports convergence **and** the numpy re-check
(:func:`stmpc_verify.core.ocp.solution.violation`) finds the initial condition, dynamics, input
bounds and (10) satisfied within :data:`FEAS_TOL`.  A failed solve is returned with
``success = False``; callers decide what to do with it.  Backends: :mod:`.backends`.

:func:`get_ocp` builds each OCP once per process (cached on content, :mod:`.cache`).
"""

from __future__ import annotations

import re
import time
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.ocp.backends import BACKENDS, FAST_DEFAULTS, PLUGIN, solver_options
from stmpc_verify.core.ocp.cache import cache_key, cached
from stmpc_verify.core.ocp.codegen import compiled_functions
from stmpc_verify.core.ocp.solution import FEAS_TOL, CheckMaps, OCPSolution, violation
from stmpc_verify.core.ocp.transcription import Layout, stage_assembled, stage_functions, sx_nlp

_SQP = ("sqp", "fast")
#: Reference windows kept per problem (an 18 s run at 0.01 s has 1800 possible instants).
REF_WINDOW_CACHE = 8192


class OCP:
    """The OCP of paper eqs. (6)-(10), built once and solved many times.

    Parameters
    ----------
    problem : Problem
    design : Design
        Terminal weight ``P`` (in ``design.frame``), ``d`` and the local law (cold guess).
    backend : {"ipopt", "fatrop", "sqp", "fast"}
    soft : bool
        Exact-L1 soft version of (10) (docs/math.md §8).
    compile : bool, optional
        SQP backends only: use compiled C for their functions (default: when a C compiler
        is found).
    fast : dict, optional
        ``fast`` only: levers (:data:`stmpc_verify.core.ocp.backends.FAST_DEFAULTS`).

    Raises
    ------
    ScenarioError
        For an unknown backend, or one this CasADi build lacks.
    """

    def __init__(self, problem: Any, design: Any, backend: str = "ipopt", soft: bool = False,
                 compile: bool | None = None, fast: dict[str, Any] | None = None) -> None:
        if backend not in BACKENDS:
            raise ScenarioError("solver.backend", f"unknown OCP backend {backend!r} "
                                f"(known: {', '.join(BACKENDS)})")
        if not ca.has_nlpsol(PLUGIN[backend]):
            raise ScenarioError("solver.backend", f"CasADi has no {PLUGIN[backend]!r} plugin")
        nx = problem.model.nx
        if design.P.shape != (nx, nx):
            raise ScenarioError("design.P", f"shape {design.P.shape}, expected ({nx}, {nx})")
        if not design.d > 0:
            raise ScenarioError("design.d", f"must be > 0, got {design.d}")
        self.problem = problem
        self.design = design
        self.backend = backend
        self.soft = bool(soft)
        self.fast = dict(fast or {})
        sv = problem.scenario.solver
        self.tol = float(sv.tol)
        self.max_iter = int(sv.max_iter)
        self.slack_weight = float(sv.slack_weight)
        self.N = problem.N
        self.dt = problem.dt
        self.nx = nx
        self.nu = problem.model.nu
        self.compiled = False
        self.n_builds = 0
        self._stages = stage_functions(problem, design.frame)
        lay = Layout(self.N, nx, self.nu, problem.model.u_lb, problem.model.u_ub, self.soft,
                     with_s=self.soft or backend == "sqp")
        self.layout = lay
        self._ix, self._iu, self._isl = lay.ix, lay.iu, lay.isl
        self._with_s, self._stage_g = lay.with_s, lay.stage_g
        self.nw, self.ng, self.np = lay.nw, lay.ng, lay.np
        self._bound10 = lay.bound10(design.d)
        self._check = CheckMaps(problem, design.frame, self.N)
        opts = solver_options(backend, self.tol, self.max_iter, self.soft, lay.equality,
                              self.fast, structure=(self.N, nx, self.nu))
        if backend in _SQP:
            self._build_sqp(compile, opts)
        else:
            nlp, self._cost_fn = sx_nlp(self._stages, lay)
            self._solver = ca.nlpsol(f"ocp_{backend}", PLUGIN[backend], nlp, opts)
        self._call = self._single_vector_call()
        self._fallback: OCP | None = None
        self.n_builds += 1

    # -- constraint (10) -------------------------------------------------------------------
    def bound10(self) -> np.ndarray:
        """Right-hand side of (10) at ``j = 1..N``: ``d N / j`` (docs/math.md §4, form A).

        Returns
        -------
        (N,) array
        """
        return self._bound10.copy()

    def _param_values(self, x: np.ndarray, xd: np.ndarray, ud: np.ndarray) -> np.ndarray:
        return self.layout.param_values(x, xd, ud, self.design.P, self.design.d,
                                        self.slack_weight)

    def _build_sqp(self, compile: bool | None, opts: dict[str, Any]) -> None:
        hess = self.fast.get("hessian", FAST_DEFAULTS["hessian"])
        # "auto": Gauss-Newton for the hard OCP; the exact Hessian for the soft OCP, whose
        # multipliers of (10) reach the slack weight where (10) is relaxed, so that the
        # dropped dynamics curvature (weighted by the large dynamics multipliers) matters
        gn = self.backend == "fast" and (hess == "gauss-newton"
                                         or (hess == "auto" and not self.soft))
        hpipm = opts.get("qpsol") == "hpipm"
        funs = stage_assembled(self._stages, self.layout, gauss_newton=gn,
                               gap_sign=-1 if hpipm else 1)
        # the name only labels the file; the cache key is the source's hash (same source: same
        # library, e.g. the soft OCP of sqp and fast)
        tag = f"ocp_sqp{'_gn' if gn else ''}{'_neg' if hpipm else ''}_" \
            + re.sub(r"\W", "_", self.problem.model.name)
        use = funs
        if compile is None or compile:
            lib = compiled_functions(funs, tag)
            if lib is None and compile:
                raise ScenarioError("compile", "no C compiler / writable cache for the "
                                    "compiled SQP backends")
            if lib is not None:
                use = [lib[f.name()] for f in funs]
                self.compiled = True
        W = ca.MX.sym("w", self.nw)
        p = ca.MX.sym("p", self.np)
        f, g = use[0](W, p)
        opts = dict(opts, jac_fg=use[1], hess_lag=use[2])
        names = ("nlp", "jac_fg", "hess_lag")
        self._functions = dict(zip(names, use, strict=True))  # what the solver calls
        self._functions_sym = dict(zip(names, funs, strict=True))  # symbolic, for checks
        self._cost_fn = ca.Function("cost", [W, p], [f])
        self._solver = ca.nlpsol(f"ocp_{self.backend}", "sqpmethod",
                                 {"x": W, "p": p, "f": f, "g": g}, opts)

    # -- guesses ----------------------------------------------------------------------------
    def reference_window(self, t0: float) -> tuple[np.ndarray, np.ndarray]:
        """``x_d`` at the ``N + 1`` grid points and ``tau_d`` at the ``N`` interval starts.

        Parameters
        ----------
        t0 : float

        Returns
        -------
        xd : (nx, N+1) array
        ud : (nu, N) array
        """
        # a pure function of t0: kept per problem (the hard and the soft OCP, every controller
        # of a comparison and every repeated run solve at the same instants)
        store = self.problem._cache.setdefault(("ocp_reference_window", self.N, self.dt), {})
        key = float(t0)
        hit = store.get(key)
        if hit is None:
            ts = t0 + self.dt * np.arange(self.N + 1)
            xd = np.asarray(self.problem.reference.state(ts), float).reshape(self.nx, self.N + 1)
            ud = np.asarray(self.problem.reference.input(ts[:-1]), float).reshape(self.nu,
                                                                                  self.N)
            if len(store) >= REF_WINDOW_CACHE:
                store.pop(next(iter(store)))
            hit = store[key] = (xd, ud)
        return hit[0].copy(), hit[1].copy()

    def cold_guess(self, x: np.ndarray, xd: np.ndarray, ud: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Rollout of ``tau_d + kappa(x_e)``, saturated to ``U``, from the measured state.

        If that rollout leaves the finite numbers (a poor local law far from the reference),
        the rollout of ``tau_d`` alone is used.  Either is only an initial guess.

        Parameters
        ----------
        x : (nx,) array
        xd : (nx, N+1) array
        ud : (nu, N) array

        Returns
        -------
        X : (N+1, nx) array
        U : (N, nu) array
        """
        lb, ub = self.problem.model.u_lb, self.problem.model.u_ub
        X = np.empty((self.N + 1, self.nx))
        U = np.empty((self.N, self.nu))
        for use_kappa in (True, False):
            X[0] = x
            for j in range(self.N):
                u = ud[:, j].copy()
                if use_kappa:
                    xe = self.problem.errors.error(X[j], xd[:, j])
                    u = u + self.design.kappa(self.problem, xe, xd[:, j])
                U[j] = np.clip(u, lb, ub)
                X[j + 1] = np.asarray(self._stages.F(X[j], U[j])).ravel()
            if np.all(np.isfinite(X)) and np.abs(X).max() < 1e6:
                break
        return X.copy(), U.copy()

    # -- solving ----------------------------------------------------------------------------
    def solve(self, x: np.ndarray, t0: float, warm: OCPSolution | None = None,
              fallback: bool = True) -> OCPSolution:
        """Solve the OCP from the measured state ``x`` at time ``t0``.

        Parameters
        ----------
        x : (nx,) array
            Measured (absolute) state.
        t0 : float
            Its time (the reference window starts here).
        warm : OCPSolution, optional
            Initial guess, normally ``previous.shifted(steps)``; without it, a rollout of the
            local law (:meth:`cold_guess`).  The SQP backends also take its multipliers.
        fallback : bool, optional
            ``fast`` only: solve again with IPOPT (same guess) if the fast solve fails
            (default).  ``False`` returns the failed fast solve (the caller has another
            solve to try, e.g. the soft OCP).

        Returns
        -------
        OCPSolution
            ``success = False`` if the solver failed or the solution violates the constraints.
        """
        x = np.asarray(x, float).ravel()
        if x.shape != (self.nx,) or not np.all(np.isfinite(x)):
            raise ScenarioError("x", f"measured state must be {self.nx} finite numbers")
        if not np.isfinite(t0) or t0 < 0:
            raise ScenarioError("t0", f"must be a finite time >= 0, got {t0!r}")
        xd, ud = self.reference_window(float(t0))
        sol = self._solve(x, float(t0), xd, ud, warm)
        if sol.success or self.backend != "fast" or not fallback \
                or not self.fast.get("fallback", True):
            return sol
        ref = self.ipopt_fallback()
        rsol = ref._solve(x, float(t0), xd, ud, warm)
        rsol.status = f"fast:{sol.status}>ipopt:{rsol.status}"
        rsol.solve_time += sol.solve_time
        rsol.fallback_from = "fast"
        return rsol

    def ipopt_fallback(self) -> OCP:
        """The IPOPT OCP of the same problem, design and soft flag (built on first use).

        Returns
        -------
        OCP
        """
        if self._fallback is None:

            self._fallback = get_ocp(self.problem, self.design, "ipopt", soft=self.soft)
        return self._fallback

    def _solve(self, x: np.ndarray, t0: float, xd: np.ndarray, ud: np.ndarray,
               warm: OCPSolution | None) -> OCPSolution:
        lay = self.layout
        p = self._param_values(x, xd, ud)
        lam_x0, lam_g0 = np.zeros(self.nw), np.zeros(self.ng)
        if warm is not None and warm.u.shape == (self.N, self.nu) \
                and warm.x.shape == (self.N + 1, self.nx):
            Xg = warm.x.copy()
            Xg[0] = x
            w0 = lay.pack(Xg, warm.u, warm.slacks, self.design.d)
            if self.backend in _SQP and warm.backend == self.backend \
                    and warm.lam_g is not None and warm.lam_g.size == self.ng:
                lam_g0 = warm.lam_g
                if warm.lam_x is not None and warm.lam_x.size == self.nw:
                    lam_x0 = warm.lam_x
        else:
            Xc, Uc = self.cold_guess(x, xd, ud)
            w0 = lay.pack(Xc, Uc, self._elastic_slacks(Xc, xd), self.design.d)
        z = np.concatenate([w0, p, lam_x0, lam_g0])
        tic = time.perf_counter()
        try:
            res = np.asarray(self._call(z)).ravel()
        except RuntimeError as exc:  # e.g. the QP solver aborts; a failed solve, reported
            elapsed = time.perf_counter() - tic
            msg = str(exc).strip().splitlines()[-1][-80:] if str(exc).strip() else "error"
            return self._failed(f"solver error: {msg}", elapsed, x, t0, w0)
        elapsed = time.perf_counter() - tic
        nw, ng = self.nw, self.ng
        out = {"x": res[:nw], "f": res[nw], "lam_g": res[nw + 1:nw + 1 + ng],
               "lam_x": res[nw + 1 + ng:]}
        return self._result(out, self._stats(), elapsed, x, t0, xd, p)

    def _elastic_slacks(self, X: np.ndarray, xd: np.ndarray) -> np.ndarray | None:
        """Soft OCP, cold start: the P-norm slacks that make (10) hold at the guess
        (``max(0, ||e_j||_P - d N / j)``), so that the first iterate is feasible for the
        relaxed constraint (the SQP backends; without it their cold soft solve at the
        infeasible start of ``paper-case1`` fails); ``None`` for the hard OCP and the
        interior-point backends (their start is pushed into the interior anyway)."""
        if not self.soft or self.backend not in _SQP:
            return None
        E = np.asarray(self.problem.errors.error(X[1:].T, xd[:, 1:]), float)
        _, E = self._check(X, np.zeros((self.N, self.nu)), E, xd)
        nrm = np.sqrt(np.maximum(np.einsum("ij,ik,kj->j", E, self.design.P, E), 0.0))
        return np.maximum(nrm - self._bound10, 0.0)

    def _failed(self, status: str, elapsed: float, x: np.ndarray, t0: float,
                w0: np.ndarray) -> OCPSolution:
        """A failed solve whose solver raised: the guess, ``success = False``."""
        X = w0[self._ix].copy()
        X[0] = x
        return OCPSolution(success=False, status=status, backend=self.backend, t0=t0,
                           cost=float("nan"), u=w0[self._iu].copy(), x=X, slack=0.0,
                           iterations=-1, solve_time=elapsed, dt=self.dt,
                           slacks=np.zeros(self.N), violation=float("inf"))

    def _single_vector_call(self) -> ca.Function:
        """The solver behind one vector in and one vector out (bounds embedded).

        CasADi's Python binding spends ~20 us per numpy<->DM conversion; with eight inputs and
        six outputs that was a third of a warm ``sqp`` solve.  In: ``(x0, p, lam_x0, lam_g0)``;
        out: ``(x, f, lam_g, lam_x)``."""
        nw, npar, ng = self.nw, self.np, self.ng
        lay = self.layout
        z = ca.MX.sym("z", 2 * nw + npar + ng)
        r = self._solver(x0=z[:nw], p=z[nw:nw + npar], lam_x0=z[nw + npar:2 * nw + npar],
                         lam_g0=z[2 * nw + npar:], lbx=ca.DM(lay.lbw), ubx=ca.DM(lay.ubw),
                         lbg=ca.DM(lay.lbg), ubg=ca.DM(lay.ubg))
        return ca.Function(f"ocp_{self.backend}_call", [z],
                           [ca.vertcat(r["x"], r["f"], r["lam_g"], r["lam_x"])])

    def _stats(self) -> dict[str, Any]:
        try:
            return dict(self._call.stats())  # the wrapper reports its nested solver's stats
        except RuntimeError as exc:  # CasADi raises when a plugin left no status string
            return {"success": False, "return_status": f"stats unavailable: {exc}"[:200]}

    def _result(self, out: dict, st: dict, elapsed: float, x: np.ndarray, t0: float,
                xd: np.ndarray, p: np.ndarray) -> OCPSolution:
        wopt = np.asarray(out["x"]).ravel()
        cost = float(out["f"])
        if self.soft and np.any(wopt[self._isl] < 0):
            # Interior-point solvers relax bounds (fatrop by ~1e-8); with slack weight 1e6 a
            # slack of -1e-8 would lower the cost by 0.01 per node.  Report the solution with
            # the slacks on their bound and its cost (the feasibility check below uses it).
            wopt = wopt.copy()
            wopt[self._isl] = np.maximum(wopt[self._isl], 0.0)
            cost = float(self._cost_fn(wopt, p))
        X = wopt[self._ix].copy()
        init_err = float(np.abs(X[0] - x).max())
        X[0] = x  # the measured state exactly (the solver meets x_0 = x up to init_err)
        # Interior-point solvers may return inputs outside U by their bound relaxation (fatrop:
        # ~1e-8 relative, 1e-5 N at |tau| = 1000): return the projection onto U; the dynamics
        # check below then measures its effect on the predicted states.
        U = np.clip(wopt[self._iu], self.problem.model.u_lb, self.problem.model.u_ub)
        if self.soft:  # sigma (squared form) -> P-norm slack s_j
            b = self._bound10
            S = np.sqrt(b ** 2 + np.maximum(wopt[self._isl], 0.0)) - b
        else:
            S = np.zeros(self.N)
        status = str(st.get("return_status", st.get("unified_return_status", "unknown")))
        converged = bool(st.get("success", False))
        finite = bool(np.all(np.isfinite(wopt)))
        viol = max(self.violation(X, U, S, x, xd), init_err) if finite else float("inf")
        ok = converged and finite and viol <= FEAS_TOL
        iters = st.get("iter_count", -1)
        return OCPSolution(
            success=bool(ok), status=status, backend=self.backend, t0=t0,
            cost=cost, u=U, x=X, slack=float(np.sum(np.maximum(S, 0.0))),
            iterations=int(iters) if isinstance(iters, (int, np.integer)) else -1,
            solve_time=elapsed, dt=self.dt, slacks=S,
            lam_g=np.asarray(out["lam_g"]).ravel(), lam_x=np.asarray(out["lam_x"]).ravel(),
            violation=float(viol), _stage_g=self._stage_g, _stage_w=self.layout.stage_w)

    def violation(self, X: np.ndarray, U: np.ndarray, S: np.ndarray, x: np.ndarray,
                  xd: np.ndarray) -> float:
        """Largest violation of the OCP's constraints by ``(X, U, S)``, checked in numpy
        (:func:`stmpc_verify.core.ocp.solution.violation`).

        Parameters
        ----------
        X : (N+1, nx) array
        U : (N, nu) array
        S : (N,) array
        x : (nx,) array
        xd : (nx, N+1) array

        Returns
        -------
        float
        """
        return violation(self.problem, self.design, X, U, S, x, xd, self._bound10, self.soft,
                         self._check)


def get_ocp(problem: Any, design: Any, backend: str = "ipopt", soft: bool = False,
            fast: dict[str, Any] | None = None) -> OCP:
    """The :class:`OCP` for ``(problem, design, backend, soft)``, built once per process.

    Parameters
    ----------
    problem : Problem
    design : Design
    backend : str, optional
    soft : bool, optional
    fast : dict, optional
        Levers of the ``fast`` backend (part of the key).

    Returns
    -------
    OCP
        Cached on content: the scenario's sha256, :func:`design_key`, the backend, the soft
        flag and the levers (:mod:`stmpc_verify.core.ocp.cache`).
    """
    return cached(cache_key(problem, design, backend, soft, fast),
                  lambda: OCP(problem, design, backend=backend, soft=soft, fast=fast))
