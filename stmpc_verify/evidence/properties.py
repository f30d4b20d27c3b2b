"""Properties P1-P5 checked on one closed-loop run of the STMPC (docs/evidence.md §1).

Input: the run's log and the controller's inspection trace (``simulate(..., trace=[])``).
Every quantity is recomputed here from the log, independently of the controller's own
bookkeeping: the prediction ``x_hat`` (nominal plant steps from the state at ``t_k`` under the
logged inputs), the Lemma-1 bound from the design's constants, the candidate of the feasibility
proof and its constraint (10) (:func:`constraint10_margin`).

Each property returns its worst **excess** (``lhs - rhs``; ``> tol`` is a violation) and how
many instances it checked; a property with 0 instances is reported as not exercised, never as
holding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stmpc_verify.core import bounds
from stmpc_verify.core.design import Design
from stmpc_verify.core.ocp import FEAS_TOL, OCPSolution, get_ocp
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.simulate import SimResult
from stmpc_verify.runtime.trigger import GRID_TOL

PROPERTIES: tuple[str, ...] = ("P1", "P2", "P2r", "P3", "P4", "P5")
#: The properties of the closed loop's state (P2r is the trigger rule's own bookkeeping).
STATE_PROPERTIES: tuple[str, ...] = ("P1", "P2", "P3", "P4", "P5")
#: Tolerances of the checks (state / P-norm units): the solver's feasibility tolerance for
#: P1, float rounding for the others.
TOL: dict[str, float] = {"P1": FEAS_TOL, "P2": 1e-9, "P2r": 1e-9, "P3": 1e-9, "P4": 1e-6,
                         "P5": 1e-9}


@dataclass
class PropertyResult:
    """Worst excess of one property over a run (``None``: not exercised)."""

    name: str
    excess: float | None = None
    instances: int = 0
    t: float | None = None
    detail: str = ""

    def update(self, excess: float, t: float, detail: str) -> None:
        self.instances += 1
        if self.excess is None or excess > self.excess:
            self.excess, self.t, self.detail = float(excess), float(t), detail

    @property
    def violated(self) -> bool:
        return self.excess is not None and self.excess > TOL[self.name]

    def to_data(self) -> dict[str, Any]:
        return {"property": self.name, "excess": self.excess, "instances": self.instances,
                "t": self.t, "detail": self.detail, "violated": self.violated}


@dataclass
class RunEvidence:
    """P1-P5 over one run."""

    results: dict[str, PropertyResult] = field(
        default_factory=lambda: {p: PropertyResult(p) for p in PROPERTIES})

    def violated(self) -> list[PropertyResult]:
        return [r for r in self.results.values() if r.violated]


def constraint10_margin(problem: Problem, design: Design, X: np.ndarray, t0: float,
                        dt: float) -> tuple[float, int]:
    """Worst ``||x_e(s_j)||_P - d N / j`` over ``j = 1..N`` and its node (constraint (10),
    form A; docs/math.md §4), computed from the design alone (not from the OCP object)."""
    N = X.shape[0] - 1
    ts = t0 + dt * np.arange(N + 1)
    xd = np.asarray(problem.reference.state(ts), float).reshape(problem.model.nx, N + 1)
    worst, node = -math.inf, 0
    for j in range(1, N + 1):
        v = design.norm_P(problem, problem.errors.error(X[j], xd[:, j]), xd[:, j]) \
            - design.d * N / j
        if v > worst:
            worst, node = v, j
    return float(worst), node


def candidate(problem: Problem, design: Design, sol: OCPSolution, x_next: np.ndarray,
              t_next: float) -> tuple[np.ndarray, np.ndarray]:
    """The feasibility proof's candidate at ``t_{k+1}`` (Lemma 3, docs/math.md §5.5): the
    previous plan's inputs (as applied: clipped to ``U``) while they last, then
    ``tau_d + kappa(x_e)`` (not saturated), rolled out from the measured ``x(t_{k+1})`` with the
    OCP's nominal discretisation. On the OCP grid ``t_{k+1} + j dt``; a trigger off the control
    grid takes the old plan's input at each new node's left end (docs/evidence.md §1, P1)."""
    pb = problem
    N, dt = sol.u.shape[0], sol.dt
    ts = t_next + dt * np.arange(N + 1)
    xd = np.asarray(pb.reference.state(ts), float).reshape(pb.model.nx, N + 1)
    ud = np.asarray(pb.reference.input(ts[:-1]), float).reshape(pb.model.nu, N)
    w0 = np.zeros(pb.model.nw)
    X = np.empty((N + 1, pb.model.nx))
    U = np.empty((N, pb.model.nu))
    X[0] = x_next
    t_end = sol.t0 + N * dt
    for j in range(N):
        s = ts[j]
        if s < t_end - 1e-9 * dt:
            k = int(math.floor((s - sol.t0) / dt + 1e-9))
            U[j] = np.clip(sol.u[k], pb.model.u_lb, pb.model.u_ub)
        else:
            xe = pb.errors.error(X[j], xd[:, j])
            U[j] = ud[:, j] + design.kappa(pb, xe, xd[:, j])
        X[j + 1] = np.asarray(pb.step(X[j], U[j], w0)).ravel()
    return X, U


def lemma1_bound(design: Design, e0: float, tau: np.ndarray) -> np.ndarray:
    """The design's Lemma-1 bound (docs/math.md §5.1; docs/bound-forms.md for ``lognorm``)
    after a sample with error ``e0``: the bound form the design was certified with."""
    if design.bound == "gronwall":
        return bounds.lemma1_bound_gronwall(e0, tau, design.L, design.wbar)
    if design.bound == "lognorm":
        return bounds.lemma1_bound_lognorm(e0, tau, design.growth, design.wbar)
    if design.bound == "paper-linexp":
        return bounds.lemma1_bound_linexp(e0, tau, design.L, design.wbar)
    if design.bound == "paper-literal":
        return bounds.lemma1_bound_paper(e0, tau, design.L, design.eta, design.lam_max_P)
    raise ValueError(f"no Lemma-1 bound for bound form {design.bound!r}")


def check_run(problem: Problem, design: Design, res: SimResult, trace: list[dict],
              backend: str = "ipopt", properties: tuple[str, ...] = PROPERTIES) -> RunEvidence:
    """Evaluate P1-P5 (or those in ``properties``; the others stay not exercised) on one run
    (docs/evidence.md §1).

    Parameters
    ----------
    problem : Problem
    design : Design
        The design the run used (``res.design``: with the run's ``eta``).
    res : SimResult
        The run.
    trace : list of dict
        The controller's inspection trace (``simulate(..., trace=[])``).
    backend : str
        OCP backend of P1's re-check and fresh solves.
    properties : tuple of str
        Which properties to evaluate.

    Returns
    -------
    RunEvidence
    """
    ev = RunEvidence()
    R = ev.results
    if "P1" in properties:
        _p1(problem, design, res, trace, backend, R["P1"])
    if "P2" in properties or "P2r" in properties:
        _p2(problem, design, res, trace, R["P2"], R["P2r"])
    if "P3" in properties:
        _p3(problem, design, res, trace, R["P3"])
    if "P4" in properties:
        _p4(problem, design, res, trace, R["P4"])
    if "P5" in properties:
        _p5(problem, design, res, R["P5"])
    return ev


def _solves(trace: list[dict]) -> list[dict]:
    return [r for r in trace if r["kind"] == "solve"]


def _p1(pb: Problem, design: Design, res: SimResult, trace: list[dict], backend: str,
        out: PropertyResult) -> None:
    """P1, recursive feasibility (Lemma 3, docs/math.md §5.5), after every hard-feasible solve
    at ``t_k``: at the next trigger ``t_{k+1}`` and at every control node ``t_k + j dt`` before
    the next event, the plan satisfies (10) of the design, the proof's candidate from the
    measured state satisfies every OCP constraint (:meth:`OCP.violation`, and (10) recomputed
    here), and the hard OCP is feasible there (at ``t_{k+1}`` the controller's own solve, at a
    node a fresh solve). Lemma 3 covers an instant ``s`` whose measured error is at most
    ``(r - d) e^{-L (t_k + T - s)}``; instants where it is not are skipped (P2 covers them)."""
    log = res.log
    h = log.t[1] - log.t[0]
    n = log.t.size - 1
    ocp = get_ocp(pb, design, backend, soft=False)
    solves = _solves(trace)
    sw = res.summary.get("dual_mode_switch")
    j_sw = n if sw is None else int(round(sw / h))
    for k, a in enumerate(solves):
        sol = a["sol"]
        if sol is None or a["soft"]:
            continue  # precondition (a hard-feasible OCP at t_k) does not hold
        b = solves[k + 1] if k + 1 < len(solves) else None
        j_end = b["j"] if b is not None else j_sw
        m = round(sol.dt / h)
        xh = _xhat(pb, res, a["j"], min(a["j"] + ocp.N * m, n))
        for q in range(a["j"] + m, min(j_end, a["j"] + ocp.N * m), m):
            if out.violated:
                return  # one violation decides the run; the fresh solves are the cost
            e = design.norm_P(pb, pb.errors.error(log.x[q], xh[q - a["j"]]), log.x_d[q])
            if e > (design.r - design.d) * math.exp(-design.growth * (sol.t0 + design.T - q * h)):
                continue
            fresh = ocp.solve(log.x[q], q * h, sol.shifted((q - a["j"]) // m))
            _p1_at(pb, design, ocp, sol, log.x[q], q * h, fresh.success, out, h)
        if b is not None:
            q = b["j"]
            e = design.norm_P(pb, pb.errors.error(log.x[q], xh[min(q - a["j"], len(xh) - 1)]),
                              log.x_d[q]) if q - a["j"] < len(xh) else math.inf
            lim = (design.r - design.d) * math.exp(-design.growth * (sol.t0 + design.T - q * h))
            if e <= lim:
                _p1_at(pb, design, ocp, sol, b["x"], q * h, bool(b["hard_success"]), out, h)
            else:  # Lemma 3's premise fails (P2/P2r say why); the hard solve must still work
                out.update(-1.0 if b["hard_success"] else 1.0, q * h,
                           f"measured error {e:.3g} above Lemma 3's premise {lim:.3g}; hard "
                           f"OCP {'feasible' if b['hard_success'] else 'INFEASIBLE'}")


def candidate_exact(problem: Problem, design: Design, sol: OCPSolution, x_next: np.ndarray,
                    t_next: float, h: float) -> tuple[np.ndarray, float]:
    """The proof's candidate for a trigger **off** the control grid (Lemma 3, docs/math.md
    §5.5): the previous plan's inputs by time while they last, then ``tau_d + kappa`` updated
    every plant step, rolled out with the plant's nominal step ``h`` from ``x(t_{k+1})``.
    Returns its states at the OCP nodes ``t_{k+1} + j dt`` and its largest input-bound excess."""
    pb = problem
    N, dt = sol.u.shape[0], sol.dt
    m = round(dt / h)
    w0 = np.zeros(pb.model.nw)
    t_end = sol.t0 + N * dt
    x = np.array(x_next, float)
    nodes = [x.copy()]
    over = -math.inf
    for q in range(N * m):
        s = t_next + q * h
        if s < t_end - 1e-9 * h:
            u = np.clip(sol.u[int(math.floor((s - sol.t0) / dt + 1e-9))], pb.model.u_lb,
                        pb.model.u_ub)
        else:
            xd = np.asarray(pb.reference.state(s), float).ravel()
            ud = np.asarray(pb.reference.input(s), float).ravel()
            u = ud + design.kappa(pb, pb.errors.error(x, xd), xd)
        over = max(over, float(np.max(u - pb.model.u_ub)), float(np.max(pb.model.u_lb - u)))
        x = np.asarray(pb.plant_step(x, u, w0)).ravel()
        if (q + 1) % m == 0:
            nodes.append(x.copy())
    return np.array(nodes), over


def _p1_at(pb: Problem, design: Design, ocp, sol: OCPSolution, x: np.ndarray,  # noqa: ANN001
           t1: float, hard_ok: bool, out: PropertyResult, h: float | None = None) -> None:
    m10, node = constraint10_margin(pb, design, sol.x, sol.t0, sol.dt)
    shift = (t1 - sol.t0) / sol.dt
    if h is None or abs(shift - round(shift)) < 1e-9:
        X, U = candidate(pb, design, sol, x, t1)
        xd, _ud = ocp.reference_window(t1)
        viol = ocp.violation(X, U, np.zeros(ocp.N), x, xd)
    else:  # off the control grid: the exact candidate (not zero-order hold on the new grid)
        X, viol = candidate_exact(pb, design, sol, x, t1, h)
        viol = max(viol, 0.0)
    c10, cnode = constraint10_margin(pb, design, X, t1, sol.dt)
    excess = max(m10, c10, viol if viol > 0 else -math.inf, -math.inf if hard_ok else 1.0)
    out.update(excess, t1, f"plan (10) margin {m10:.3g} at node {node}; candidate "
               f"violation {viol:.3g}, (10) excess {c10:.3g} at node {cnode}; hard OCP at "
               f"t = {t1:.3f} s {'feasible' if hard_ok else 'INFEASIBLE'}")


def _xhat(pb: Problem, res: SimResult, j0: int, j1: int) -> np.ndarray:
    """Nominal prediction from ``x(t_{j0})`` under the logged inputs, plant steps j0..j1."""
    w0 = np.zeros(pb.model.nw)
    out = np.empty((j1 - j0 + 1, pb.model.nx))
    out[0] = res.log.x[j0]
    for q in range(j0, j1):
        out[q - j0 + 1] = np.asarray(pb.plant_step(out[q - j0], res.log.u[q], w0)).ravel()
    return out


def _p2(pb: Problem, design: Design, res: SimResult, trace: list[dict],
        out: PropertyResult, rule: PropertyResult) -> None:
    """P2, inter-sample bound (Lemma 1, docs/math.md §5.1): measured ``||x - x_hat||_P`` at
    every plant step after sample ``t_k^i`` is at most the design's bound ``B(s - t_k^i; e_i)``.
    P2r, the trigger rule (14) (docs/math.md §5.2): the bound at the next scheduled event is at
    most the design's threshold ``theta`` (fails when the sensor grid cannot honour it)."""
    log = res.log
    h = log.t[1] - log.t[0]
    n = log.t.size - 1
    s = round(pb.scenario.trigger.sampling_period / h)
    theta = design.theta
    cache: dict[int, np.ndarray] = {}
    for r in trace:
        if r["kind"] != "sample":
            continue
        jk, j = r["jk"], r["j"]
        j_next = min(jk + r["next_steps"] * s, n)
        if jk not in cache:
            jend = min(jk + round(design.T / h), n)
            cache = {jk: _xhat(pb, res, jk, jend)}
        xh = cache[jk]
        steps = np.arange(j, j_next + 1)
        steps = steps[steps - jk < xh.shape[0]]
        if steps.size == 0:
            continue
        if steps.size > 1:
            steps = steps[1:]  # at the sample itself both sides equal e_i
        tau = (steps - j) * h
        B = np.atleast_1d(lemma1_bound(design, r["e"], tau))
        meas = np.array([design.norm_P(pb, pb.errors.error(log.x[q], xh[q - jk]), log.x_d[q])
                         for q in steps])
        k = int(np.argmax(meas - B))
        out.update(float(meas[k] - B[k]), log.t[steps[k]],
                   f"measured {meas[k]:.6g} vs bound {B[k]:.6g} (sample i={r['i']} at "
                   f"t={log.t[j]:.3f} s, e_i={r['e']:.3g})")
        if jk + r["next_steps"] * s <= n:
            b_end = float(np.atleast_1d(lemma1_bound(design, r["e"], (j_next - j) * h))[0])
            lim = bounds.threshold_time_varying(design.r, design.d, design.growth, design.T,
                                                (j_next - jk) * h) \
                if r["cfg"].time_varying else theta
            if not (r["next_kind"] == "trigger" and r["reason"] == "proximate"):
                rule.update(b_end - lim, log.t[j_next],
                           f"bound {b_end:.6g} at the next event vs threshold {lim:.6g} "
                           f"(sample i={r['i']} at t={log.t[j]:.3f} s)")


def _p3(pb: Problem, design: Design, res: SimResult, trace: list[dict],
        out: PropertyResult) -> None:
    """P3, minimum inter-trigger time (Lemma 2, docs/math.md §5.3): every interval between
    successful solves is at least the grid-floored ``min(delta_min, T)``."""
    h = res.log.t[1] - res.log.t[0]
    ds = pb.scenario.trigger.sampling_period
    floor = ds * math.floor(min(design.delta_min, design.T) / ds + GRID_TOL)
    js = [r["j"] for r in _solves(trace) if r["sol"] is not None]
    for a, b in zip(js, js[1:], strict=False):
        gap = (b - a) * h
        out.update(floor - gap, b * h, f"t_k+1 - t_k = {gap:.6g} s vs floored "
                   f"min(delta_min, T) = {floor:.6g} s")


def _p4(pb: Problem, design: Design, res: SimResult, trace: list[dict],
        out: PropertyResult) -> None:
    """P4, cost decrease (Theorem 1 [RECON], docs/math.md §5.6):
    ``Psi(t_k+1) - Psi(t_k) <= -int_{t_k}^{t_k+1} ||x_hat_e||_Q^2 + Delta2 + Delta3`` between
    consecutive hard solves, ``Delta2 = L_Q sqrt(lmax(Q)/lmin(P)) ((r-d)/L)(1 - e^{-L(T-delta)})``,
    ``Delta3 = r^2 - d^2``; and the loop enters ``X_r`` before the end of the run."""
    from stmpc_verify.offline.conditions.theorem1 import theorem1_drift, theorem1_LQ

    h = res.log.t[1] - res.log.t[0]
    Q = np.diag(pb.scenario.weights.Q) if np.ndim(pb.scenario.weights.Q) == 1 \
        else np.asarray(pb.scenario.weights.Q, float)
    P = design.P
    lmaxQ = float(np.linalg.eigvalsh(Q).max())
    lminP = float(np.linalg.eigvalsh(P).min())
    lam_QP = float(np.max(np.real(np.linalg.eigvals(np.linalg.solve(P, Q)))))
    r_, d_, L, T = design.r, design.d, design.growth, design.T
    solves = [s for s in _solves(trace) if s["sol"] is not None and not s["soft"]]
    for a, b in zip(solves, solves[1:], strict=False):
        sa, sb = a["sol"], b["sol"]
        delta = (b["j"] - a["j"]) * h
        if delta > T + 1e-9 or delta <= 0:
            continue
        nodes = int(round(delta / sa.dt))
        E = 0.0
        for j in range(min(nodes, sa.u.shape[0])):
            tj = sa.t0 + j * sa.dt
            xd = np.asarray(pb.reference.state(tj), float).ravel()
            xe = pb.errors.error(sa.x[j], xd)
            E += sa.dt * float(xe @ Q @ xe)
        LQ = theorem1_LQ(lam_max_QP=lam_QP, r=r_, d=d_, T=T, delta=delta)
        d2 = LQ * math.sqrt(lmaxQ / lminP) * theorem1_drift(
            r_, d_, L, T, delta, lognorm=design.bound in bounds.LOGNORM_FORMS)
        d3 = r_ ** 2 - d_ ** 2
        out.update(sb.cost - sa.cost + E - d2 - d3, b["j"] * h,
                   f"Psi drop {sb.cost - sa.cost:.6g} vs bound {-E + d2 + d3:.6g}")
    t_enter = res.summary.get("t_enter_Xr")
    if solves:
        out.update(-(float(res.log.t[-1]) - t_enter) if t_enter is not None else 1.0,
                   res.log.t[-1],
                   f"entered X_r at {t_enter}" if t_enter is not None
                   else "did not enter X_r before the end of the run")


def _p5(pb: Problem, design: Design, res: SimResult, out: PropertyResult) -> None:
    """P5, invariance of ``X_r`` under ``kappa`` (Assumption 2 / H3, docs/math.md §5.4): after
    the dual-mode switch ``||x_e||_P <= r`` at every plant step, ``tau_d + kappa`` lies in
    ``U`` (unsaturated) at every terminal-law update, and the applied input is that law of the
    design (``kappa(x_e) = -K e``, recomputed here from ``K``)."""
    log = res.log
    ts = res.summary.get("dual_mode_switch")
    if ts is None:
        return
    h = log.t[1] - log.t[0]
    j0 = int(round(ts / h))
    V = log.V[j0:]
    k = int(np.argmax(V))
    nrm = math.sqrt(max(float(V[k]), 0.0))
    out.update(nrm - design.r, log.t[j0 + k], f"||x_e||_P = {nrm:.6g} vs r = {design.r:.6g}")
    m = round(pb.dt / h)
    lb, ub = pb.model.u_lb, pb.model.u_ub
    for j in range(j0, log.t.size - 1, m):
        xe = pb.errors.error(log.x[j], log.x_d[j])
        u = log.u_d[j] + -design.K @ design.frame_matrix(pb, log.x_d[j]) @ xe
        sat = float(max(np.max(u - ub), np.max(lb - u)))
        out.update(sat, log.t[j], f"tau_d + kappa exceeds U by {sat:.6g}")
        dev = float(np.max(np.abs(np.clip(u, lb, ub) - log.u[j])))
        out.update(dev - 1e-9, log.t[j], f"applied input differs from tau_d + kappa by "
                   f"{dev:.6g}")
