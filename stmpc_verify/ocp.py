"""The STMPC optimal control problem, paper eqs. (6)-(10) (spec sec. 4, 8).

Transcription (built once per ``(scenario, design, backend, soft)``, :func:`get_ocp`):

* **Multiple shooting** on the control grid ``s_j = t_k + j dt``, ``j = 0..N``, ``N = T / dt``:
  decision variables ``x_0..x_N`` (absolute states) and ``tau_0..tau_{N-1}`` (absolute inputs,
  zero-order hold), gap constraints ``x_{j+1} = F(x_j, tau_j, 0)`` with ``F`` the scenario's
  RK4 (``horizon.substeps`` substeps per period, :func:`stmpc_verify.integrate.rk4_step_expr`,
  the same discretisation as ``problem.step``), nominal dynamics (``w = 0``), and the initial
  condition ``x_0 = x(t_k)`` (the measured state).
* **Cost** (eq. 6), left-rectangle quadrature of the integral on the control grid::

      J = sum_{j=0}^{N-1} dt (||x_e(s_j)||_Q^2 + ||u_e(s_j)||_R^2) + ||x_e(s_N)||_P^2

  with ``x_e = x - x_d`` (inertial error, heading error wrapped smoothly by
  ``atan2(sin, cos)``), ``u_e = tau - tau_d(s_j)`` (``tau_d`` sampled at the left end of each
  interval, held over it).  ``Q`` and ``R`` are the scenario's weights on the inertial error;
  the terminal weight ``P`` acts on the error in the design's frame (``design.norm_P_sx``).
  The ``j = 0`` stage term is a constant of the measured state; it is kept so that ``cost`` is
  the quadrature of the paper's ``J``.
* **Input bounds** ``u_lb <= tau_j <= u_ub`` (set ``U``, eq. 9).
* **Constraint (10)**, form A (spec sec. 4): ``||x_e(s_j)||_P <= d N / j`` at ``j = 1..N``, in
  the squared form ``||x_e(s_j)||_P^2 <= (d N / j)^2`` (smooth); its ``j = N`` instance is the
  terminal constraint ``x_e(t_k + T) in X_d``.
* **Soft mode** (spec sec. 8): exact-L1 slacks ``sigma_j >= 0`` on the squared form,
  ``||x_e(s_j)||_P^2 <= (d N / j)^2 + sigma_j``, and ``+ slack_weight * sum_j sigma_j`` in the
  cost (linear in the slack, so the NLP stays smooth and well scaled).  With the weight above
  the largest multiplier of the hard problem the soft problem has the hard solution (exact
  penalty).  Reported slacks are in P-norm units: ``s_j = sqrt((d N / j)^2 + sigma_j) - d N / j``
  is by how much (10) at node ``j`` is exceeded; ``OCPSolution.slack = sum_j s_j``.

Parameters of the NLP: the measured state, the reference window ``x_d(s_0..s_N)`` and
``tau_d(s_0..s_{N-1})``, and ``vec(P)``, ``d`` and the slack weight (so one compiled library
serves every design of a scenario); one built NLP serves every solve.

Backends (``solver.backend``):

* ``ipopt`` -- the reference (interior point, exact Hessian, MUMPS).
* ``fatrop`` -- structure-exploiting interior point (``structure_detection = "auto"``; the
  variables and constraints are ordered stage-wise for it: stage ``j`` holds ``x_j`` and
  ``tau_j`` (and ``s_j``), its gap constraint first, then its path constraints).
* ``sqp`` -- the fast backend: CasADi ``sqpmethod`` (exact Hessian, full steps near the
  solution, active-set QP solver ``qrqp``), warm-started with the shifted primal *and* dual
  solution.  Its derivatives are assembled stage by stage from small per-interval functions
  (Jacobian and Hessian of one RK4 interval, of one stage cost, of one node of (10)) instead of
  differentiating the expanded NLP; the assembled Jacobian and Hessian are checked against
  CasADi's AD of the same NLP in the tests (and the backends must agree).  Its variables
  always include the slacks; the hard OCP fixes them at 0 by their bounds.  The functions
  are generated as C by CasADi and compiled once per machine with the system C compiler
  (disk cache keyed by the hash of the C source, :func:`compiled_functions`); without a
  compiler they are evaluated by CasADi's virtual machine (``OCP.compiled`` says which).

The ``ipopt`` and ``fatrop`` backends use CasADi's AD of the expanded (SX) NLP, evaluated by
CasADi's virtual machine.

Every solve records the solver's status, iterations and wall time; ``success`` is true only if
the solver reports convergence and the returned solution satisfies the initial condition, the
dynamics (``problem.step``), the input bounds and constraint (10) (relaxed by the returned
slacks in soft mode) within :data:`FEAS_TOL` when checked in numpy.  A failed solve
is returned with ``success = False``; callers decide what to do with it.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .design import Design
from .error import wrap_angle_sx
from .errors import ScenarioError
from .integrate import rk4_step_expr
from .io import atomic_write_text, atomic_write_with
from .problem import Problem

#: Backends available for the OCP.
BACKENDS: tuple[str, ...] = ("ipopt", "fatrop", "sqp")

#: Tolerance of the independent (numpy) feasibility check of a returned solution:
#: dynamics residual (inf-norm, state units), input bounds and constraint (10) (P-norm units).
FEAS_TOL = 1e-6


@dataclass
class OCPSolution:
    """Result of one OCP solve.

    Attributes
    ----------
    success : bool
        Solver converged and the constraints hold in the numpy check (:meth:`OCP.violation`;
        in soft mode (10) relaxed by the returned slacks).
    status : str
        The solver's own status string.
    backend : str
    t0 : float
        Time of the measured state.
    cost : float
        Optimal objective (with the slack penalty in soft mode).
    u : (N, nu) array
        Absolute inputs ``tau = tau_d + u_e``, piecewise constant on the grid.
    x : (N+1, nx) array
        Predicted absolute states at the grid points, ``x[0]`` the measured state.
    slack : float
        Total L1 slack on (10) (0.0 for the hard OCP).
    iterations : int
    solve_time : float
        Wall seconds of the solver call.
    dt : float
        Grid period (used by :meth:`shifted`).
    slacks : (N,) array
        Per-node slacks ``s_1..s_N`` in P-norm units, by how much (10) is exceeded at each node
        (zeros for the hard OCP).
    lam_g, lam_x : array or None
        Multipliers (NLP ordering), used to warm-start the ``sqp`` backend.
    violation : float
        Largest violation found by the numpy check (dynamics, bounds, (10)), >= 0.
    """

    success: bool
    status: str
    backend: str
    t0: float
    cost: float
    u: np.ndarray
    x: np.ndarray
    slack: float
    iterations: int
    solve_time: float
    dt: float = 0.0
    slacks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lam_g: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    violation: float = 0.0
    _stage_g: tuple[int, ...] = field(default=(), repr=False)
    _stage_w: tuple[int, ...] = field(default=(), repr=False)

    def shifted(self, steps: int) -> OCPSolution:
        """Warm-start guess for a solve ``steps`` grid points later.

        States, inputs, slacks and multipliers are shifted by ``steps`` nodes; the freed tail
        repeats the last input and state (a guess only: the next solve re-optimises it).

        Raises
        ------
        ScenarioError
            If ``steps`` is negative or larger than the horizon ``N``.
        """
        N = self.u.shape[0]
        if not 0 <= int(steps) <= N or int(steps) != steps:
            raise ScenarioError("steps", f"must be an integer in [0, N = {N}], got {steps!r}")
        k = int(steps)
        if k == 0:
            return replace(self)
        u = np.vstack([self.u[k:], np.repeat(self.u[-1:], k, axis=0)])
        x = np.vstack([self.x[k:], np.repeat(self.x[-1:], k, axis=0)])
        s = np.concatenate([self.slacks[k:], np.repeat(self.slacks[-1:], k)]) \
            if self.slacks.size else self.slacks
        lam_g = _shift_stages(self.lam_g, self._stage_g, k) if self._stage_g else None
        lam_x = _shift_stages(self.lam_x, self._stage_w, k) if self._stage_w else None
        return replace(self, t0=self.t0 + k * self.dt, u=u, x=x, slacks=s, lam_g=lam_g,
                       lam_x=lam_x)


def _shift_stages(v: np.ndarray | None, sizes: tuple[int, ...], k: int) -> np.ndarray | None:
    """Shift a stage-structured vector (``sizes`` per stage) by ``k`` stages.

    Stages of equal size are shifted into each other; a stage whose source has another size
    keeps its own values."""
    if v is None:
        return None
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    out = v.copy()
    for j in range(len(sizes)):
        src = min(j + k, len(sizes) - 1)
        if sizes[src] == sizes[j]:
            out[offs[j]:offs[j + 1]] = v[offs[src]:offs[src + 1]]
    return out


# -- per-stage functions ---------------------------------------------------------------------
@dataclass(frozen=True)
class _Stages:
    """Per-interval / per-node CasADi functions shared by the transcriptions.

    ``F(x, u) -> x+`` (RK4, ``w = 0``); ``JF -> (F, dF/dz)`` and ``HF(x, u, mu) ->
    d2(mu' F)/dz2`` with ``z = (x, u)``; ``L(x, u, x_d, u_d) -> (l, dl/dz, d2l/dz2)`` the stage
    cost ``dt (||x_e||_Q^2 + ||u_e||_R^2)``; ``C(x, x_d, Pvec) -> (c, dc/dx, d2c/dx2)`` with
    ``c = ||x_e||_P^2`` in the design frame (``P`` entering as a parameter so one compiled
    library serves every design).
    """

    F: ca.Function
    JF: ca.Function
    HF: ca.Function
    L: ca.Function
    C: ca.Function


def _stage_functions(problem: Problem, design: Design) -> _Stages:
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
    ef = problem.frame(design.frame).apply_sx(e, xd)
    c = ca.bilin(Pm, ef, ef)
    return _Stages(
        F=ca.Function("F", [x, u], [xn]),
        JF=ca.Function("JF", [x, u], [xn, ca.jacobian(xn, z)]),
        HF=ca.Function("HF", [x, u, mu], [ca.hessian(ca.dot(mu, xn), z)[0]]),
        L=ca.Function("L", [x, u, xd, ud], [l, ca.gradient(l, z), ca.hessian(l, z)[0]]),
        C=ca.Function("C", [x, xd, pv], [c, ca.gradient(c, x), ca.hessian(c, x)[0]]),
    )


def stage_error(problem: Problem, x, x_d):  # noqa: ANN001,ANN201 - CasADi symbolic
    """Symbolic tracking error ``x - x_d`` with angle errors wrapped smoothly,
    ``atan2(sin, cos)`` (spec sec. 8, "Heading")."""
    e = x - x_d
    angles = set(problem.model.angle_states)
    if not angles:
        return e
    return ca.vertcat(*[wrap_angle_sx(e[i]) if i in angles else e[i]
                        for i in range(problem.model.nx)])


# -- compiled code cache ---------------------------------------------------------------------
#: gcc flags for the generated code.
CFLAGS: tuple[str, ...] = ("-O1", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Folder of the compiled-code cache: ``$STMPC_VERIFY_CACHE`` or
    ``~/.cache/stmpc-verify/ocp``."""
    env = os.environ.get("STMPC_VERIFY_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "stmpc-verify" / "ocp"


def compiled_functions(functions: list[ca.Function], tag: str) -> dict[str, ca.Function] | None:
    """Generate C for ``functions`` (and the first-order reverse derivative of the first), compile
    it once with the system C compiler and load it; ``None`` if no compiler is available or
    the cache is not writable.

    The library is keyed by the SHA-256 of the generated source and the flags, so a changed
    formulation never loads stale code; compilation happens once per machine.
    """
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        return None
    gen = ca.CodeGenerator(f"{tag}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    gen.add(functions[0].reverse(1))
    src = gen.dump()
    key = hashlib.sha256((src + " ".join(CFLAGS) + cc).encode()).hexdigest()[:20]
    folder = cache_dir()
    so = folder / f"{tag}_{key}.so"
    if not so.exists():
        try:
            c_file = atomic_write_text(folder / f"{tag}_{key}.c", src)

            def _compile(tmp: Path) -> None:
                subprocess.run([cc, *CFLAGS, str(c_file), "-o", str(tmp), "-lm"], check=True,
                               capture_output=True)

            atomic_write_with(so, _compile)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", b"") or b""
            warnings.warn(f"compiling the OCP functions failed ({exc}; "
                          f"{detail.decode(errors='replace')[:300]}); the sqp backend runs on "
                          "CasADi's virtual machine (slower, same results)", RuntimeWarning,
                          stacklevel=3)
            return None
    return {f.name(): ca.external(f.name(), str(so)) for f in functions}


# -- the OCP ---------------------------------------------------------------------------------
class OCP:
    """The OCP of paper eqs. (6)-(10), built once and solved many times.

    Parameters
    ----------
    problem : Problem
    design : Design
        Terminal weight ``P`` (in ``design.frame``), ``d`` and the local law (cold guess).
    backend : {"ipopt", "fatrop", "sqp"}
    soft : bool
        Exact-L1 soft version of (10) (spec sec. 8).
    compile : bool, optional
        ``sqp`` only: use compiled C for its functions (default: when a C compiler is found).

    Raises
    ------
    ScenarioError
        For an unknown backend, or one this CasADi build lacks.
    """

    def __init__(self, problem: Problem, design: Design, backend: str = "ipopt",
                 soft: bool = False, compile: bool | None = None) -> None:
        if backend not in BACKENDS:
            raise ScenarioError("solver.backend", f"unknown OCP backend {backend!r} "
                                f"(known: {', '.join(BACKENDS)})")
        if not ca.has_nlpsol(_PLUGIN[backend]):
            raise ScenarioError("solver.backend", f"CasADi has no {_PLUGIN[backend]!r} plugin")
        nx = problem.model.nx
        if design.P.shape != (nx, nx):
            raise ScenarioError("design.P", f"shape {design.P.shape}, expected ({nx}, {nx})")
        if not design.d > 0:
            raise ScenarioError("design.d", f"must be > 0, got {design.d}")
        self.problem = problem
        self.design = design
        self.backend = backend
        self.soft = bool(soft)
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
        self._stages = _stage_functions(problem, design)
        self._layout()
        if backend == "sqp":
            self._build_sqp(compile)
        else:
            self._build_sx()
        self._call = self._single_vector_call()
        self.n_builds += 1

    # -- constraint (10) -------------------------------------------------------------------
    def bound10(self) -> np.ndarray:
        """Right-hand side of (10) at ``j = 1..N``: ``d N / j`` (spec sec. 4, form A)."""
        j = np.arange(1, self.N + 1, dtype=float)
        return self.design.d * self.N / j

    # -- layout ------------------------------------------------------------------------------
    def _layout(self) -> None:
        """Stage-wise ordering (fatrop's): stage ``j`` holds ``x_j``, ``tau_j`` (``j < N``) and
        ``s_j`` (slacks, ``j >= 1``); its constraints are the gap ``x_{j+1} - F(x_j, tau_j)``
        (``j < N``), then the initial condition (``j = 0``) or (10) at node ``j``.

        The ``sqp`` backend always carries the slacks; its hard OCP fixes them at 0 by bounds.
        """
        N, nx, nu = self.N, self.nx, self.nu
        model = self.problem.model
        with_s = self.soft or self.backend == "sqp"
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
                lbw.append(np.asarray(model.u_lb, float))
                ubw.append(np.asarray(model.u_ub, float))
                off += nu
            if with_s and j >= 1:
                isl.append(off)
                lbw.append(np.zeros(1))
                ubw.append(np.full(1, np.inf if self.soft else 0.0))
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
        self._with_s = with_s
        self._ix, self._iu = np.array(ix), np.array(iu)
        self._isl = np.array(isl, dtype=int)
        self._offs = np.array(offs)
        self._rows = np.array(rows)
        self._lbw, self._ubw = np.concatenate(lbw), np.concatenate(ubw)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._equality = eq
        self._stage_g = tuple(stage_g)
        self.nw, self.ng = int(off), int(r)
        self.np = nx + nx * (N + 1) + nu * N + nx * nx + 2

    def _params(self, sym):  # noqa: ANN001,ANN202 - CasADi
        """Split the parameter vector: measured state, ``x_d`` window, ``tau_d`` window,
        ``vec(P)``, ``d``, slack weight."""
        N, nx, nu = self.N, self.nx, self.nu
        a = nx
        b = a + nx * (N + 1)
        c = b + nu * N
        return (sym[:a], ca.reshape(sym[a:b], nx, N + 1), ca.reshape(sym[b:c], nu, N),
                sym[c:c + nx * nx], sym[c + nx * nx], sym[c + nx * nx + 1])

    def _param_values(self, x: np.ndarray, xd: np.ndarray, ud: np.ndarray) -> np.ndarray:
        return np.concatenate([x, xd.ravel(order="F"), ud.ravel(order="F"),
                               np.asarray(self.design.P, float).ravel(order="F"),
                               [self.design.d, self.slack_weight]])

    # -- transcription 1: expanded SX, CasADi AD (ipopt, fatrop) ---------------------------
    def _build_sx(self) -> None:
        st, N = self._stages, self.N
        W = ca.SX.sym("w", self.nw)
        p = ca.SX.sym("p", self.np)
        x_meas, Xd, Ud, Pv, d, rho = self._params(p)
        X = [W[self._ix[j]] for j in range(N + 1)]
        U = [W[self._iu[j]] for j in range(N)]
        S = [W[int(k)] for k in self._isl]
        g, J = [], 0
        for j in range(N + 1):
            if j < N:
                g.append(X[j + 1] - st.F(X[j], U[j]))
                J = J + st.L(X[j], U[j], Xd[:, j], Ud[:, j])[0]
            if j == 0:
                g.append(X[0] - x_meas)
            else:
                rhs = (d * N / j) ** 2 + (S[j - 1] if self._with_s else 0)
                g.append(st.C(X[j], Xd[:, j], Pv)[0] - rhs)
        J = J + st.C(X[N], Xd[:, N], Pv)[0]
        if self._with_s:
            J = J + rho * ca.sum1(ca.vertcat(*S))
        nlp = {"x": W, "p": p, "f": J, "g": ca.vertcat(*g)}
        self._cost_fn = ca.Function("cost", [W, p], [J])
        self._solver = ca.nlpsol(f"ocp_{self.backend}", _PLUGIN[self.backend], nlp,
                                 self._options())

    # -- transcription 2: stage-assembled derivatives (sqp) -------------------------------
    def _sqp_functions(self) -> list[ca.Function]:
        """``nlp(w, p) -> (f, g)``, ``jac_fg(w, p) -> (f, grad f, g, jac g)`` and
        ``hess_lag(w, p, lam_f, lam_g)``, assembled from the per-stage functions."""
        st, N, nx, nu = self._stages, self.N, self.nx, self.nu
        W = ca.MX.sym("w", self.nw)
        p = ca.MX.sym("p", self.np)
        x_meas, Xd, Ud, Pv, d, rho = self._params(p)
        o = self._offs
        X = [W[o[j]:o[j] + nx] for j in range(N + 1)]
        U = [W[o[j] + nx:o[j] + nx + nu] for j in range(N)]
        S = [W[int(k)] for k in self._isl]
        nzs = [int(o[j + 1] - o[j]) for j in range(N + 1)]
        XN, UN = ca.horzcat(*X[:-1]), ca.horzcat(*U)
        X1 = ca.horzcat(*X[1:])
        Fk = st.F.map(N)(XN, UN)
        _, Jk = st.JF.map(N)(XN, UN)
        lk, glk, Hlk = st.L.map(N)(XN, UN, Xd[:, :N], Ud)
        ck, gck, Hck = st.C.map(N)(X1, Xd[:, 1:], ca.repmat(Pv, 1, N))
        b = [d * N / j for j in range(1, N + 1)]
        f = ca.sum2(lk) + ck[N - 1] + rho * ca.sum1(ca.vertcat(*S))
        g = []
        for j in range(N + 1):
            if j < N:
                g.append(X[j + 1] - Fk[:, j])
            g.append(X[0] - x_meas if j == 0 else ck[j - 1] - b[j - 1] ** 2 - S[j - 1])
        G = ca.vertcat(*g)
        # gradient of f, stage by stage
        grad = []
        for j in range(N + 1):
            parts = [glk[:, j]] if j < N else [gck[:, N - 1]]
            if j >= 1:
                parts.append(rho)
            grad.append(ca.vertcat(*parts))
        # Jacobian of g, block rows per stage
        Z = ca.MX
        eye = ca.MX.eye(nx)
        rows = []
        for j in range(N + 1):
            if j < N:
                blk = -Jk[:, j * (nx + nu):(j + 1) * (nx + nu)]
                if j >= 1:
                    blk = ca.horzcat(blk, Z(nx, 1))
                nxt = ca.horzcat(eye, Z(nx, nzs[j + 1] - nx))
                rows.append([blk if k == j else nxt if k == j + 1 else Z(nx, nzs[k])
                             for k in range(N + 1)])
            if j == 0:
                rows.append([ca.horzcat(eye, Z(nx, nu))] + [Z(nx, nzs[k])
                                                           for k in range(1, N + 1)])
            else:
                dcs = ca.MX(-1.0)
                mid = [Z(1, nu)] if j < N else []
                blk = ca.horzcat(gck[:, j - 1].T, *mid, dcs)
                rows.append([blk if k == j else Z(1, nzs[k]) for k in range(N + 1)])
        JG = ca.blockcat(rows)
        # Hessian of the Lagrangian, block diagonal per stage
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.ng)
        r = self._rows
        mus = ca.horzcat(*[lam_g[r[j]:r[j] + nx] for j in range(N)])
        HFk = st.HF.map(N)(XN, UN, mus)
        blocks = []
        for j in range(N + 1):
            if j < N:
                Hj = lam_f * Hlk[:, j * (nx + nu):(j + 1) * (nx + nu)] \
                    + HFk[:, j * (nx + nu):(j + 1) * (nx + nu)] * -1
                if j >= 1:
                    lc = lam_g[r[j] + nx]
                    Hj = ca.diagcat(Hj + ca.diagcat(lc * Hck[:, (j - 1) * nx:j * nx],
                                                    Z(nu, nu)), Z(1, 1))
            else:
                lc = lam_g[r[j]]
                Hj = ca.diagcat((lam_f + lc) * Hck[:, (N - 1) * nx:N * nx], Z(1, 1))
            blocks.append(Hj)
        H = ca.diagcat(*blocks)
        return [ca.Function("nlp", [W, p], [f, G], ["x", "p"], ["f", "g"]),
                ca.Function("jac_fg", [W, p], [f, ca.vertcat(*grad), G, JG]),
                ca.Function("hess_lag", [W, p, lam_f, lam_g], [H])]

    def _build_sqp(self, compile: bool | None) -> None:
        funs = self._sqp_functions()
        tag = "ocp_sqp_" + re.sub(r"\W", "_", self.problem.model.name)
        use = funs
        if compile is None or compile:
            lib = compiled_functions(funs, tag)
            if lib is None and compile:
                raise ScenarioError("compile", "no C compiler / writable cache for the "
                                    "compiled sqp backend")
            if lib is not None:
                use = [lib[f.name()] for f in funs]
                self.compiled = True
        W = ca.MX.sym("w", self.nw)
        p = ca.MX.sym("p", self.np)
        f, g = use[0](W, p)
        opts = self._options()
        opts["jac_fg"] = use[1]
        opts["hess_lag"] = use[2]
        names = ("nlp", "jac_fg", "hess_lag")
        self._functions = dict(zip(names, use, strict=True))  # what the solver calls
        self._functions_sym = dict(zip(names, funs, strict=True))  # symbolic, for checks
        self._cost_fn = ca.Function("cost", [W, p], [f])
        self._solver = ca.nlpsol("ocp_sqp", "sqpmethod", {"x": W, "p": p, "f": f, "g": g}, opts)

    def _options(self) -> dict[str, Any]:
        tol, it = self.tol, self.max_iter
        if self.backend == "ipopt":
            # show_eval_warnings: NaN at a rejected trial point is IPOPT's business (it backs
            # off); a failed solve is still reported through its status.
            return {"print_time": False, "show_eval_warnings": False, "ipopt": {
                "print_level": 0, "sb": "yes", "tol": tol, "max_iter": it,
                "constr_viol_tol": tol, "compl_inf_tol": tol, "acceptable_iter": 0,
                "mu_strategy": "adaptive",
                # no bound relaxation: with slack weight 1e6 a relaxed slack bound of -1e-8
                # would lower the reported cost by 0.01 per node
                "bound_relax_factor": 0.0}}
        if self.backend == "fatrop":
            return {"print_time": False, "structure_detection": "auto",
                    "equality": self._equality,
                    "fatrop": {"print_level": 0, "tol": tol, "max_iter": it}}
        # In the soft OCP the 1e6 slack weight puts the rounding floor of the (absolute) dual
        # residual near 1e-7, so its stationarity tolerance is 100 tol.
        return {"print_time": False, "print_header": False, "print_iteration": False,
                "print_status": False, "qpsol": "qrqp", "max_iter": it, "tol_pr": tol,
                "tol_du": tol * (100.0 if self.soft else 1.0), "convexify_strategy": "none",
                "error_on_fail": False, "calc_lam_p": False,
                "qpsol_options": {"print_iter": False, "print_header": False,
                                  "print_info": False, "error_on_fail": False}}

    # -- guesses ----------------------------------------------------------------------------
    def reference_window(self, t0: float) -> tuple[np.ndarray, np.ndarray]:
        """``x_d`` at the ``N + 1`` grid points and ``tau_d`` at the ``N`` interval starts."""
        ts = t0 + self.dt * np.arange(self.N + 1)
        xd = np.asarray(self.problem.reference.state(ts), float).reshape(self.nx, self.N + 1)
        ud = np.asarray(self.problem.reference.input(ts[:-1]), float).reshape(self.nu, self.N)
        return xd, ud

    def cold_guess(self, x: np.ndarray, xd: np.ndarray, ud: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Rollout of ``tau_d + kappa(x_e)``, saturated to ``U``, from the measured state.

        If that rollout leaves the finite numbers (a poor local law far from the reference),
        the rollout of ``tau_d`` alone is used.  Either is only an initial guess."""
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

    def _pack(self, X: np.ndarray, U: np.ndarray, S: np.ndarray | None) -> np.ndarray:
        w = np.zeros(self.nw)
        w[self._ix.ravel()] = X.ravel()
        w[self._iu.ravel()] = U.ravel()
        if self._with_s and self.soft and S is not None and S.size == self.N:
            b = self.bound10()
            w[self._isl] = (b + np.maximum(S, 0.0)) ** 2 - b ** 2  # P-norm slack -> sigma
        return w

    # -- solving ----------------------------------------------------------------------------
    def solve(self, x: np.ndarray, t0: float, warm: OCPSolution | None = None) -> OCPSolution:
        """Solve the OCP from the measured state ``x`` at time ``t0``.

        Parameters
        ----------
        x : (nx,) array
            Measured (absolute) state.
        t0 : float
            Its time (the reference window starts here).
        warm : OCPSolution, optional
            Initial guess, normally ``previous.shifted(steps)``; without it, a rollout of the
            local law (:meth:`cold_guess`).  The ``sqp`` backend also takes its multipliers.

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
        args: dict[str, Any] = {"p": self._param_values(x, xd, ud),
                                "lam_x0": np.zeros(self.nw), "lam_g0": np.zeros(self.ng)}
        if warm is not None and warm.u.shape == (self.N, self.nu) \
                and warm.x.shape == (self.N + 1, self.nx):
            Xg = warm.x.copy()
            Xg[0] = x
            args["x0"] = self._pack(Xg, warm.u, warm.slacks)
            if self.backend == "sqp" and warm.lam_g is not None \
                    and warm.lam_g.size == self.ng and warm.backend == "sqp":
                args["lam_g0"] = warm.lam_g
                if warm.lam_x is not None and warm.lam_x.size == self.nw:
                    args["lam_x0"] = warm.lam_x
        else:
            args["x0"] = self._pack(*self.cold_guess(x, xd, ud), None)
        z = np.concatenate([args["x0"], args["p"], args["lam_x0"], args["lam_g0"]])
        tic = time.perf_counter()
        res = np.asarray(self._call(z)).ravel()
        elapsed = time.perf_counter() - tic
        nw, ng = self.nw, self.ng
        out = {"x": res[:nw], "f": res[nw], "lam_g": res[nw + 1:nw + 1 + ng],
               "lam_x": res[nw + 1 + ng:]}
        return self._result(out, self._stats(), elapsed, x, float(t0), xd, args["p"])

    def _single_vector_call(self) -> ca.Function:
        """The solver behind one vector in and one vector out (bounds embedded).

        CasADi's Python binding spends ~20 us per numpy<->DM conversion; with eight inputs and
        six outputs that was a third of a warm ``sqp`` solve.  In: ``(x0, p, lam_x0, lam_g0)``;
        out: ``(x, f, lam_g, lam_x)``."""
        nw, npar, ng = self.nw, self.np, self.ng
        z = ca.MX.sym("z", 2 * nw + npar + ng)
        r = self._solver(x0=z[:nw], p=z[nw:nw + npar], lam_x0=z[nw + npar:2 * nw + npar],
                         lam_g0=z[2 * nw + npar:], lbx=ca.DM(self._lbw), ubx=ca.DM(self._ubw),
                         lbg=ca.DM(self._lbg), ubg=ca.DM(self._ubg))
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
            b = self.bound10()
            S = np.sqrt(b ** 2 + np.maximum(wopt[self._isl], 0.0)) - b
        else:
            S = np.zeros(self.N)
        status = str(st.get("return_status", st.get("unified_return_status", "unknown")))
        converged = bool(st.get("success", False))
        viol = max(self.violation(X, U, S, x, xd), init_err)
        ok = converged and bool(np.all(np.isfinite(wopt))) and viol <= FEAS_TOL
        iters = st.get("iter_count", -1)
        lam_x = np.asarray(out["lam_x"]).ravel()
        return OCPSolution(
            success=bool(ok), status=status, backend=self.backend, t0=t0,
            cost=cost, u=U, x=X, slack=float(np.sum(np.maximum(S, 0.0))),
            iterations=int(iters) if isinstance(iters, (int, np.integer)) else -1,
            solve_time=elapsed, dt=self.dt, slacks=S,
            lam_g=np.asarray(out["lam_g"]).ravel(), lam_x=lam_x,
            violation=float(viol), _stage_g=self._stage_g,
            _stage_w=tuple(int(v) for v in np.diff(self._offs)))

    def violation(self, X: np.ndarray, U: np.ndarray, S: np.ndarray, x: np.ndarray,
                  xd: np.ndarray) -> float:
        """Largest violation of the OCP's constraints by ``(X, U, S)``, checked in numpy:
        initial state, dynamics (``problem.step`` with ``w = 0``), input bounds and (10)
        (``design.norm_P``; with the slacks ``S`` in soft mode)."""
        pb = self.problem
        w0 = np.zeros(pb.model.nw)
        v = [float(np.abs(X[0] - x).max())]
        for j in range(self.N):
            xn = np.asarray(pb.step(X[j], U[j], w0)).ravel()
            v.append(float(np.abs(X[j + 1] - xn).max()))
        v.append(float(np.max(U - pb.model.u_ub[None, :], initial=0.0)))
        v.append(float(np.max(pb.model.u_lb[None, :] - U, initial=0.0)))
        bnd = self.bound10()
        for j in range(1, self.N + 1):
            nrm = self.design.norm_P(pb, pb.errors.error(X[j], xd[:, j]), xd[:, j])
            allowed = bnd[j - 1] + (max(S[j - 1], 0.0) if self.soft else 0.0)
            v.append(nrm - allowed)
        if self.soft:
            v.append(float(np.max(-S, initial=0.0)))
        return float(max(max(v), 0.0)) if np.all(np.isfinite(v)) else float("inf")


_PLUGIN = {"ipopt": "ipopt", "fatrop": "fatrop", "sqp": "sqpmethod"}


_CACHE: dict[tuple[str, str, str, bool], OCP] = {}


def get_ocp(problem: Problem, design: Design, backend: str = "ipopt",
            soft: bool = False) -> OCP:
    """The :class:`OCP` for ``(problem, design, backend, soft)``, built once per process.

    The cache key is content: the scenario's sha256, :meth:`Design.ocp_key` (the fields the
    OCP is built from), the backend and the mode; designs that differ only in ``eta`` or the
    trigger constants share one OCP.

    Parameters
    ----------
    problem : Problem
    design : Design
    backend : str
        One of :data:`BACKENDS`.
    soft : bool
        The exact-L1 soft OCP.

    Returns
    -------
    OCP
    """
    key = (problem.scenario.sha256(), design.ocp_key(), str(backend), bool(soft))
    ocp = _CACHE.get(key)
    if ocp is None:
        ocp = OCP(problem, design, backend=backend, soft=soft)
        _CACHE[key] = ocp
    return ocp
