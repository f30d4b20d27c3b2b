"""The certify pipeline: scenario in, :class:`~stmpc_verify.certificate.Certificate` out.

Stages (each timed; a rich progress line on a terminal):

1. ``problem``   -- build the scenario's problem;
2. ``terminal``  -- terminal ingredients ``P``, ``K``
   (:func:`stmpc_verify.terminal.design_terminal`);
3. ``lipschitz`` -- the trigger's ``L`` and the full report ``l2``, ``L_P``, ``mu``;
4. ``region``    -- Assumption 2 on ``X_r`` (sampled / worst-case search / sound), the
   structural check, H4;
5. ``h5``        -- initial feasibility of the OCP (multi-start) and the soft slack;
6. ``theorem1``  -- optimal predictions from points just outside ``X_r``;
7. ``closed-forms`` -- every eta-dependent check, ``eta_max`` (bisection) and the
   ``(r, eta)`` map;

then the verdict (:func:`stmpc_verify.certificate.certificate_verdict`). A stage whose engine
is missing or fails leaves its checks ``inconclusive`` with the reason, never ``holds``.

Audit: :func:`run_audit` (``stmpc-verify certify-audit``) regenerates every shipped
certificate and report.
"""

from __future__ import annotations

import contextlib
import math
import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .certificate import (
    CERTIFICATE_SCHEMA,
    Certificate,
    Check,
    Evidence,
    certificate_verdict,
    inconclusive_check,
    required_checks,
)
from .conditions import (
    ClosedFormInputs,
    closed_form_checks,
    delta_min_readings,
    h4_input_admissibility,
    h5_initial_feasibility,
    lipschitz_paper_value,
    lipschitz_validity,
    lognorm_segment,
    lognorm_validity,
    lyapunov_region,
    lyapunov_structural,
    operating_set_containment,
    reachable_radius,
)
from .design import Design, design_from_terminal, make_design, trigger_constant, trigger_mu
from .errors import ScenarioError, SolverError
from .problem import Problem, build
from .scenario import Scenario, load_scenario

#: Packages whose versions every certificate records.
VERSIONED = ("numpy", "scipy", "casadi", "cvxpy", "control", "clarabel", "scs", "pydantic",
             "mpmath", "matplotlib", "jinja2", "jsonschema")
#: Boundary points for the Theorem-1 check and how far outside X_r they are.
THEOREM1_SAMPLES = 6
THEOREM1_OUTSIDE = 1.02
#: (r, eta) map resolution.
MAP_R, MAP_ETA = 36, 36
#: Time grid for H4 and the frame-dependent eigenvalue bounds.
TIME_GRID = 2001
#: Smallest disturbance bound the eta_max search considers (below it: "no eta").
ETA_FLOOR = 1e-120


# -- progress ---------------------------------------------------------------------------------
class Stages:
    """Times named stages; shows a rich spinner per stage when stderr is a terminal."""

    def __init__(self, show: bool | None = None) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.show = self.console.is_terminal if show is None else show
        self.timings: dict[str, float] = {}

    @contextlib.contextmanager
    def stage(self, name: str, text: str) -> Iterator[None]:
        tic = time.perf_counter()
        if self.show:
            with self.console.status(f"[bold]{name}[/]: {text}", spinner="dots"):
                yield
        else:
            yield
        self.timings[name] = time.perf_counter() - tic
        if self.show and self.timings[name] > 1.0:
            self.console.print(f"  [green]done[/] {name:<13} {self.timings[name]:6.1f} s  {text}")


# -- results of the stages --------------------------------------------------------------------
@dataclass
class StageData:
    """What the stages hand to the certificate (plain data)."""

    checks: list[Check] = field(default_factory=list)
    quantities: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _versions() -> dict[str, str]:
    out = {"stmpc-verify": __version__, "python": platform.python_version()}
    for pkg in VERSIONED:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _seeds(seed: int, n: int) -> list[int]:
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


def _L_evidence(source: str) -> Evidence:
    """Evidence level of the trigger's L from its label (``lipschitz.trigger_lipschitz``)."""
    s = source.lower()
    if s.startswith("sound"):
        return Evidence.SOUND
    return Evidence.SAMPLED   # evt estimate, sampled maximum, or the paper's value


def _set_containment(problem: Problem, design: Design, rep: Any) -> Check:
    """``lipschitz.set``: the Lipschitz operating set contains the reachable errors."""
    oset = rep.operating_set
    times = np.linspace(0.0, problem.scenario.simulation.duration + problem.T, 401)
    xd = problem.reference.state(times).T
    frames = np.array([design.frame_matrix(problem, x) for x in xd])
    lower, upper = np.asarray(oset["z_lower"], float), np.asarray(oset["z_upper"], float)
    if oset["kind"] == "reference-box":
        centers, point = np.zeros_like(xd), problem.error(problem.x0, 0.0)
    else:
        centers, point = xd, problem.x0
    return operating_set_containment(
        P=design.P, frames=frames, rho=reachable_radius(design.r, design.d, problem.N),
        lower=lower, upper=upper, centers=centers, x0_point=point, times=times)


# -- stage 2: terminal ingredients ------------------------------------------------------------
def _terminal(problem: Problem, data: StageData) -> Any:
    from .terminal import design_terminal

    term = design_terminal(problem)
    d = term.to_data()
    data.quantities["terminal"] = {k: d.get(k) for k in (
        "method", "label", "frame", "r", "r_level", "usable", "eig_P", "info", "timings")}
    return term


# -- stage 3: Lipschitz -----------------------------------------------------------------------
def _lipschitz(problem: Problem, term: Any, seed: int, data: StageData
               ) -> tuple[float, str, Any]:
    from .lipschitz import lipschitz_constants

    sc = problem.scenario
    rep = lipschitz_constants(problem, term.P, term.frame, seed=seed)
    L, source = trigger_constant(problem, term.P, term.frame, seed=seed)
    lip: dict[str, Any] = {}
    for q in ("l2", "LP", "mu"):
        lip[q] = {}
        for scope in ("set", "reference"):
            for m in ("sampled", "evt", "sound"):
                with contextlib.suppress(KeyError):
                    e = rep.get(q, m, scope)
                    lip[q][f"{m}_{scope}"] = e.value
        lip[q]["labels"] = {m: rep.get(q, m, "set").label for m in ("sampled", "evt", "sound")
                            if _has(rep, q, m)}
    lip["used"] = {"value": L, "source": source, "evidence": _L_evidence(source).value}
    lip["paper"] = sc.lipschitz.paper_value
    lip["operating_set"] = rep.operating_set
    prof = rep.profile
    step = max(1, len(prof["t"]) // 200)
    lip["profile"] = {k: _rounded(v[::step], 6) for k, v in prof.items()}
    lip["report"] = {"timings": rep.timings, "notes": rep.notes}
    data.quantities["lipschitz"] = lip
    smp = rep.get("LP", "sampled", "set")
    snd = rep.get("LP", "sound", "set")
    data.checks.append(lipschitz_validity(L=L, source=source, sampled_max=smp.value,
                                          sound=snd.value, samples=smp.samples,
                                          seed=smp.seed))
    if sc.trigger.bound == "lognorm":
        msmp, msnd = rep.get("mu", "sampled", "set"), rep.get("mu", "sound", "set")
        mu, _ev, mu_src = trigger_mu(problem, term.P, term.frame, seed=seed)
        lip["used_mu"] = {"value": mu, "source": mu_src, "evidence": _ev}
        data.checks.append(lognorm_validity(mu=mu, source=mu_src, sampled_max=msmp.value,
                                            sound=msnd.value, samples=msmp.samples,
                                            seed=msmp.seed))
    if sc.lipschitz.paper_value is not None:
        data.checks.append(lipschitz_paper_value(l_f=float(sc.lipschitz.paper_value),
                                                 sampled_max=smp.value, sound=snd.value))
    return L, source, rep


def _has(rep: Any, q: str, m: str) -> bool:
    try:
        rep.get(q, m, "set")
        return True
    except KeyError:
        return False


# -- frame-dependent constants -----------------------------------------------------------------
def _frame_constants(problem: Problem, design: Design) -> dict[str, Any]:
    """Eigenvalue quantities of ``P`` against the frame-expressed ``Q_e(t)`` over the time
    range, the disturbance-channel bound ``w_n`` per unit eta, and ``u_d`` on a time grid."""
    from .terminal.system import terminal_system

    sys = terminal_system(problem, design.frame)
    ts = sys.times(TIME_GRID)
    P = design.P
    Li = np.linalg.inv(np.linalg.cholesky(P))          # P = C C^T, C^-1 Q C^-T ~ P^-1 Q
    lo, hi = math.inf, 0.0
    U = problem.model.disturbance_basis()
    wneed = 0.0
    # every point of the time grid (these numbers feed checks labelled with L's evidence)
    for t, xd in zip(ts, problem.reference.state(ts).T, strict=True):
        M = Li @ sys.Q_at(float(t)) @ Li.T
        ev = np.linalg.eigvalsh(0.5 * (M + M.T))
        lo, hi = min(lo, float(ev[0])), max(hi, float(ev[-1]))
        B = design.frame_matrix(problem, xd) @ U
        wneed = max(wneed, math.sqrt(max(float(np.linalg.eigvalsh(B.T @ P @ B).max()), 0.0)))
    unit = make_design(problem, P, design.K, L=design.L, L_source=design.L_source,
                       frame=design.frame, eta=1.0, r=design.r, d=design.d, bound=design.bound,
                       mu=design.mu, mu_evidence=design.mu_evidence, mu_source=design.mu_source)
    lamP = np.linalg.eigvalsh(P)
    lamQ = np.linalg.eigvalsh(problem.Q)
    return {"c_star": lo, "lam_max_QP": hi, "wneed_unit": wneed, "wbar_unit": unit.wbar,
            "lam_max_P": float(lamP[-1]), "lam_min_P": float(lamP[0]),
            "lam_min_Q": float(lamQ[0]), "lam_max_Q": float(lamQ[-1]),
            "times": ts, "u_d": sys.u_d_at(ts).T, "system": sys}


# -- stage 4: Assumption 2 and H4 --------------------------------------------------------------
def _structural(problem: Problem, design: Design, fc: dict[str, Any]) -> Check:
    """Candidates for :func:`lyapunov_structural`: coordinate axes of the design frame at
    half the radius, at a few reference times, with ``V_dot`` at several inputs."""
    sys = fc["system"]
    P = design.P
    nx, nu = sys.nx, sys.nu
    ts = sys.times(7)
    span = np.maximum(np.abs(sys.u_ub - sys.u_lb), 1.0)
    inputs = [np.zeros(nu)] + [s * 0.1 * span[j] * np.eye(nu)[j] for j in range(nu)
                               for s in (1.0, -1.0)]
    cands = []
    for t in ts:
        Qe = sys.Q_at(float(t))
        for i in range(nx):
            e = np.zeros(nx)
            e[i] = 0.5 * design.r / math.sqrt(P[i, i])
            vd = [2.0 * float(e @ P @ np.array(sys.F(e, u, float(t))).ravel()) for u in inputs]
            spread = max(abs(v - vd[0]) for v in vd) / (1.0 + abs(vd[0]))
            cands.append({"t": float(t), "direction": i, "x_e": e.tolist(), "vdot": vd[0],
                          "vdot_spread": spread, "state_cost": float(e @ Qe @ e)})
    return lyapunov_structural(cands)


def _region(problem: Problem, design: Design, term: Any, seed: int, data: StageData) -> None:
    """A2.region at the design's ``r`` (evidence per level, the engine's
    ``assumption2_evidence``) and the largest radius per level (``terminal_region``; reused
    from the terminal design when it computed one)."""
    from .terminal.region import RegionResult, assumption2_evidence, terminal_region

    ev = assumption2_evidence(problem, design.P, design.K, design.frame, design.r, seed=seed)
    data.checks.append(lyapunov_region(
        r=design.r, evidence=ev,
        method="dense sampling of X_r x t (seeded), multi-start IPOPT worst-case search, "
               "interval-Hessian sound test (stmpc_verify.terminal.region)"))
    reg = _find_region(term)
    if not isinstance(reg, RegionResult):
        reg = terminal_region(problem, design.P, design.K, design.frame, seed=seed)
    rs = {k: (None if v is None else float(v)) for k, v in reg.r.items()}
    out: dict[str, Any] = {"r_by_level": rs, "r_input": float(reg.r_input),
                           "timings": reg.timings, "notes": reg.notes,
                           "worst": {k: {kk: vv for kk, vv in v.items()
                                         if kk in ("r", "max_value", "argmax_t", "starts",
                                                   "seed", "statuses")}
                                     for k, v in reg.worst.items()}}
    smp = ev.get("sampled")
    if smp is not None:
        E = np.asarray(smp["e"], float)
        vals = np.asarray(smp["values"], float)
        rng = np.random.default_rng(0)
        idx = rng.choice(E.shape[1], size=min(400, E.shape[1]), replace=False)
        idx = np.union1d(idx, np.argsort(vals)[-20:])
        out["plot_points"] = _rounded(E[:, idx].T)
        out["plot_values"] = _rounded(vals[idx])
    worst = [(v["argmax_e"], float(v["max_value"])) for k, v in ev.items()
             if k in ("sampled", "worst-case-search") and v.get("argmax_e") is not None]
    if worst:
        out["worst_points"] = [w[0] for w in worst]
        out["worst_values"] = [w[1] for w in worst]
    data.quantities["region"] = out


def _rounded(a: Any, sig: int = 5) -> Any:
    """Plot data to ``sig`` significant digits (keeps the certificate small); non-finite
    numbers become ``None``."""
    if isinstance(a, np.ndarray | list | tuple):
        return [_rounded(v, sig) for v in a]
    v = float(a)
    return float(f"{v:.{sig}g}") if math.isfinite(v) else None


def _find_region(term: Any) -> Any:
    for holder in (term, getattr(term, "info", None) or {}):
        reg = _attr(holder, "region")
        if reg is not None:
            return reg
    return None


def _attr(obj: Any, *names: str) -> Any:
    for n in names:
        if isinstance(obj, dict) and n in obj:
            return obj[n]
        if not isinstance(obj, dict) and hasattr(obj, n):
            return getattr(obj, n)
    return None


def _h4(problem: Problem, design: Design, fc: dict[str, Any]) -> Check:
    return h4_input_admissibility(
        tau_d=fc["u_d"], K=design.K, P=design.P, r=design.r, u_lb=problem.model.u_lb,
        u_ub=problem.model.u_ub, times=fc["times"], evidence=Evidence.WORST_CASE,
        method=f"exact maximum over the ellipsoid; {len(fc['times'])}-point time grid over "
               "the simulation plus one horizon")


# -- stage 5: H5 ---------------------------------------------------------------------------
def _h5(problem: Problem, design: Design, seed: int, data: StageData) -> None:
    from .ocp import OCPSolution, get_ocp

    sc = problem.scenario
    backend = sc.solver.backend
    ocp = get_ocp(problem, design, backend=backend, soft=False)
    rng = np.random.default_rng(seed)
    x0 = problem.x0
    starts = []
    xd, ud = ocp.reference_window(0.0)
    lb, ub = problem.model.u_lb, problem.model.u_ub
    w0 = np.zeros(problem.model.nw)
    for k in range(sc.solver.starts):
        warm = None
        if k > 0:
            U = np.clip(ud.T + rng.normal(scale=0.25 * (ub - lb) / 2, size=ud.T.shape), lb, ub)
            X = [x0]
            for j in range(U.shape[0]):
                X.append(np.asarray(problem.step(X[-1], U[j], w0)).ravel())
            warm = OCPSolution(success=False, status="guess", backend=backend, t0=0.0,
                               cost=0.0, u=U, x=np.array(X), slack=0.0, iterations=0,
                               solve_time=0.0, dt=problem.dt, slacks=np.zeros(U.shape[0]))
        try:
            sol = ocp.solve(x0, 0.0, warm=warm)
            starts.append({"success": bool(sol.success), "status": sol.status,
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
        data.quantities["h5_soft"] = {"success": bool(ssol.success), "status": ssol.status,
                                      "slack": float(ssol.slack),
                                      "slacks": np.asarray(ssol.slacks, float).tolist()}
    data.quantities["h5_starts"] = starts
    data.checks.append(h5_initial_feasibility(starts=starts, slack=slack, seed=seed))


# -- stage 6: Theorem-1 left side ---------------------------------------------------------------
def _theorem1_lhs(problem: Problem, design: Design, seed: int, data: StageData
                  ) -> dict[str, Any]:
    """``min over start points of int_0^tau ||x_hat_e||_Q^2 ds`` for ``tau in [0, T]``, the
    start points just outside ``X_r`` at random times; predictions by the hard OCP, integrated
    with the plant step (RK4, ZOH inputs)."""
    from .ocp import get_ocp

    sc = problem.scenario
    ocp = get_ocp(problem, design, backend=sc.solver.backend, soft=False)
    rng = np.random.default_rng(seed)
    h = sc.simulation.plant_step
    per = int(round(problem.dt / h))
    nx = problem.model.nx
    w0 = np.zeros(problem.model.nw)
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
        xs, ts = [x], [t0]
        for j in range(problem.N):
            for _k in range(per):
                xs.append(np.asarray(problem.plant_step(xs[-1], sol.u[j], w0)).ravel())
                ts.append(ts[-1] + h)
        X = np.array(xs).T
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
    data.quantities["theorem1"] = {k: v for k, v in out.items() if k not in ("taus", "lhs")}
    if "lhs" in out:
        data.quantities["theorem1"]["lhs_at_T"] = float(out["lhs"][-1])
    return out


# -- stage 7: closed forms, eta_max, (r, eta) map ------------------------------------------------
ETA_CHECKS = ("lemma1", "rule14.consistent", "lemma2", "A3.sharp", "H1.consistent",
              "H2.consistent", "H3.consistent", "theorem1.consistent")


def _eta_required(bound: str) -> list[str]:
    req = required_checks(bound)
    return [cid for cid in req if cid.startswith(ETA_CHECKS)]


def _holds(checks: list[Check], ids: list[str]) -> bool:
    by = {c.id: c for c in checks}
    return all(cid in by and by[cid].verdict == "holds" for cid in ids)


def eta_max_closed_form(inp: ClosedFormInputs, ids: list[str] | None = None,
                        eta_hi: float = 1.0, iters: int = 80) -> float | None:
    """Largest ``eta`` for which the closed-form checks ``ids`` hold (bisection in
    ``log eta``; each check is monotone in ``eta`` through ``w_bar`` and ``delta_min``).
    ``None`` when they fail even at ``eta = ETA_FLOOR`` (the bracket shrinks from ``eta_hi``
    by factors ``1e-6``); ``inf`` when they still hold at ``eta = 1e6``."""
    ids = _eta_required(inp.bound) if ids is None else ids

    def ok(eta: float) -> bool:
        return _holds(closed_form_checks(inp.at(eta=eta)), ids)

    lo = eta_hi
    while not ok(lo):
        lo *= 1e-6
        if lo < ETA_FLOOR:
            return None
    if lo < eta_hi:
        hi = lo * 1e6
    else:
        hi = eta_hi
    while ok(hi):
        lo, hi = hi, hi * 4
        if hi > 1e6:
            return math.inf
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-9:
            break
    return lo


MAP_CHECKS = ("A3.sharp", "H1.consistent", "H2.consistent", "H3.consistent", "H4.toolkit",
              "A2.region")


def rmap(inp: ClosedFormInputs, *, h4: Callable[[float], bool],
         a2: Callable[[float], bool], r_grid: np.ndarray, eta_grid: np.ndarray
         ) -> dict[str, Any]:
    """Which checks hold over an ``(r, eta)`` grid (``d`` fixed): A3, H1, H2, H3 (closed forms
    at each cell), H4 and A2 (functions of ``r`` only)."""
    masks = {k: np.zeros((len(eta_grid), len(r_grid)), bool) for k in MAP_CHECKS}
    for j, r in enumerate(r_grid):
        h4_ok, a2_ok = h4(float(r)), a2(float(r))
        for i, eta in enumerate(eta_grid):
            by = {c.id: c for c in closed_form_checks(inp.at(eta=float(eta), r=float(r)))}
            for k in MAP_CHECKS[:4]:
                masks[k][i, j] = by[k].verdict == "holds"
            masks["H4.toolkit"][i, j] = h4_ok
            masks["A2.region"][i, j] = a2_ok
    return {"r": r_grid.tolist(), "eta": eta_grid.tolist(),
            "encoding": "holds[check][i] is a string over the r grid, '1' = holds, row i = eta[i]",
            "holds": {k: ["".join("1" if b else "0" for b in row) for row in v]
                      for k, v in masks.items()}}


def _closed_forms(problem: Problem, design: Design, fc: dict[str, Any], L_source: str,
                  lhs: dict[str, Any], data: StageData, region_r: dict[str, float | None]
                  ) -> ClosedFormInputs:
    inp = ClosedFormInputs(
        r=design.r, d=design.d, T=problem.T, eta=design.eta, L=design.L, L_label=L_source,
        L_evidence=_L_evidence(L_source), lam_max_P=fc["lam_max_P"], lam_min_P=fc["lam_min_P"],
        lam_min_Q=fc["lam_min_Q"], lam_max_Q=fc["lam_max_Q"], c_star=fc["c_star"],
        lam_max_QP=fc["lam_max_QP"], wbar_unit=fc["wbar_unit"], wneed_unit=fc["wneed_unit"],
        bound=design.bound, lhs_taus=lhs.get("taus"), lhs=lhs.get("lhs"),
        lhs_samples=lhs.get("solved"), lhs_seed=lhs.get("seed"),
        lhs_reason=lhs.get("reason", ""), delta_s=problem.scenario.trigger.sampling_period,
        mu=design.mu, mu_label=design.mu_source,
        mu_evidence=None if design.mu_evidence is None else Evidence(design.mu_evidence))
    checks = closed_form_checks(inp)
    if problem.scenario.trigger.threshold == "time-varying":
        checks = [_not_for_time_varying(c) for c in checks]
    data.checks.extend(checks)
    data.quantities["closed_form_inputs"] = _inp_data(inp)
    return inp


def _not_for_time_varying(c: Check) -> Check:
    """Step (20) and the Delta-2 bound of Theorem 1 are proved for the constant threshold
    theta only (spec sec. 5.2, 5.6): with ``trigger.threshold = "time-varying"`` their
    consistent forms are not evaluated, hence ``inconclusive``."""
    if c.id not in ("rule14.consistent", "theorem1.consistent"):
        return c
    return inconclusive_check(
        id=c.id, condition=c.condition, form=c.form, title=c.title, equation=c.equation,
        formula=c.formula, sense=c.sense, method=c.method,
        reason="proved for the constant threshold only; the scenario runs the time-varying "
               "threshold (trigger.threshold)")


def _inp_data(inp: ClosedFormInputs) -> dict[str, Any]:
    out = {}
    for k, v in inp.__dict__.items():
        if isinstance(v, np.ndarray):
            out[k] = v.tolist()
        elif isinstance(v, Evidence):
            out[k] = v.value
        else:
            out[k] = v
    return out


def inputs_from_data(d: dict[str, Any]) -> ClosedFormInputs:
    """Rebuild :class:`ClosedFormInputs` from a certificate's ``quantities``."""
    kw = dict(d)
    kw["L_evidence"] = Evidence(kw["L_evidence"])
    if kw.get("mu_evidence") is not None:
        kw["mu_evidence"] = Evidence(kw["mu_evidence"])
    for k in ("lhs_taus", "lhs"):
        if kw.get(k) is not None:
            kw[k] = np.asarray(kw[k], float)
    return ClosedFormInputs(**kw)


# -- the pipeline --------------------------------------------------------------------------------
def certify(scenario: Scenario | str | Path, *, seed: int | None = None,
            show_progress: bool | None = None) -> Certificate:
    """Certify a scenario: run every stage, evaluate every check, decide the verdict.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A validated scenario, a built-in name or a path.
    seed : int, optional
        Overrides ``scenario.seed`` (recorded in the certificate).
    show_progress : bool, optional
        Rich progress on stderr (default: when stderr is a terminal).

    Raises
    ------
    ScenarioError
        Bad input.
    """
    st = Stages(show_progress)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if seed is not None:
        if seed < 0:
            raise ScenarioError("seed", "must be >= 0")
        sc = sc.with_updates({"seed": int(seed)})
    seed = sc.seed
    s_region, s_h5, s_thm = _seeds(seed, 3)
    data = StageData()
    with st.stage("problem", f"building {sc.name}"):
        problem = build(sc)
    with st.stage("terminal", f"terminal ingredients ({sc.terminal.design})"):
        term = _terminal(problem, data)
    with st.stage("lipschitz", "l2, L_P, mu: sampled, EVT, sound"):
        L, L_source, _rep = _lipschitz(problem, term, seed, data)
    design = design_from_terminal(problem, term, L, L_source, seed=seed)
    data.checks.append(_set_containment(problem, design, _rep))
    if design.bound == "lognorm":
        data.checks.append(lognorm_segment(kind=_rep.operating_set["kind"],
                                           set_check=data.checks[-1]))
    with st.stage("frame", "eigenvalue bounds along the reference"):
        fc = _frame_constants(problem, design)
    with st.stage("region", "Assumption 2 on X_r, structural check, H4"):
        data.checks.append(_structural(problem, design, fc))
        try:
            _region(problem, design, term, s_region, data)
        except (SolverError, ImportError) as exc:
            data.notes.append(f"region stage failed: {exc!r}")
            data.checks.append(lyapunov_region(r=design.r, evidence=None,
                                               reason=f"engine error: {exc!r}"))
        data.checks.append(_h4(problem, design, fc))
    with st.stage("h5", f"OCP at t_0, {sc.solver.starts} starts"):
        try:
            _h5(problem, design, s_h5, data)
        except (SolverError, ImportError) as exc:
            data.notes.append(f"H5 stage failed: {exc!r}")
            data.checks.append(h5_initial_feasibility(starts=[], slack=None,
                                                      reason=f"OCP error: {exc!r}"))
    with st.stage("theorem1", f"OCP from {THEOREM1_SAMPLES} points just outside X_r"):
        try:
            lhs = _theorem1_lhs(problem, design, s_thm, data)
        except (SolverError, ImportError) as exc:
            data.notes.append(f"Theorem-1 stage failed: {exc!r}")
            lhs = {"reason": f"OCP error: {exc!r}"}
    region_r = data.quantities.get("region", {}).get("r_by_level", {})
    with st.stage("closed-forms", "closed forms, eta_max, (r, eta) map"):
        inp = _closed_forms(problem, design, fc, L_source, lhs, data, region_r)
        _eta_and_map(problem, design, fc, inp, data, region_r)
    verdict, reasons = certificate_verdict(data.checks, design.bound)
    q = _quantities(problem, design, inp, data)
    return Certificate(
        schema=CERTIFICATE_SCHEMA, name=sc.name, verdict=verdict, verdict_reasons=reasons,
        scenario=sc.to_data(), scenario_sha256=sc.sha256(), versions=_versions(),
        solver_settings={"ocp": sc.solver.model_dump(mode="json"),
                         "terminal": sc.terminal.model_dump(mode="json"),
                         "lipschitz": sc.lipschitz.model_dump(mode="json"),
                         "trigger": sc.trigger.model_dump(mode="json"),
                         "sdp": _sdp_settings(term),
                         "theorem1_samples": THEOREM1_SAMPLES,
                         "required": {k: v.value for k, v in
                                      required_checks(design.bound).items()}},
        seed=seed, timings={**st.timings, "total": sum(st.timings.values())},
        quantities=q, checks=data.checks, notes=data.notes)


def _sdp_settings(term: Any) -> dict[str, Any] | None:
    """Which SDP solver solved the terminal LMI, and every attempt (None: no SDP)."""
    sdp = (getattr(term, "info", None) or {}).get("sdp")
    if not sdp:
        return None
    return {"solved_by": sdp.get("solved_by", sdp.get("solver")), "status": sdp.get("status"),
            "attempts": sdp.get("attempts", [])}


def _eta_and_map(problem: Problem, design: Design, fc: dict[str, Any], inp: ClosedFormInputs,
                 data: StageData, region_r: dict[str, float | None]) -> None:
    ids = _eta_required(design.bound)
    eta_cf = eta_max_closed_form(inp, ids)
    per_check = {cid: eta_max_closed_form(inp, [cid]) for cid in ids}
    req = required_checks(design.bound)
    by = {c.id: c for c in data.checks}
    blockers = [cid for cid in req if cid not in ids and not (
        cid in by and by[cid].verdict == "holds" and by[cid].evidence.rank >= req[cid].rank)]
    weak_L = inp.growth_evidence.rank < Evidence.WORST_CASE.rank
    if weak_L:
        blockers.append("L evidence below worst-case-search (closed forms not certified)")
    finite = [v for v in [eta_cf, *per_check.values()] if v is not None and math.isfinite(v)]
    eta_cf_data = None if eta_cf is None or not math.isfinite(eta_cf) else eta_cf
    data.quantities["eta_max"] = None if (blockers or eta_cf_data is None) else eta_cf_data
    data.quantities["eta_max_closed_form"] = eta_cf_data
    data.quantities["eta_max_per_check"] = {
        k: (None if v is None else (v if math.isfinite(v) else "unbounded"))
        for k, v in per_check.items()}
    data.quantities["eta_max_blockers"] = blockers
    # delta_min against eta (for the figure): from below the smallest limit to above eta
    e_lo = min([design.eta] * (design.eta > 0) + finite or [1e-3]) / 30
    e_hi = max([design.eta] + finite) * 30
    etas = np.logspace(math.log10(e_lo), math.log10(max(e_hi, 1e3 * e_lo)), 80)
    curves = [delta_min_readings(inp.at(eta=float(e))) for e in etas]
    data.quantities["delta_min_curve"] = {
        "eta": _rounded(etas, 8),
        **{k: _rounded([c[k] for c in curves], 6)
           for k in curves[0]}}
    # (r, eta) map with d fixed
    d = design.d
    # r - d log-spaced around the design's r - d (d fixed), so the design sits inside the grid
    r_grid = d + (design.r - d) * np.logspace(-1.5, 1.5, MAP_R)
    eta_grid = np.logspace(math.log10(e_lo), math.log10(max(e_hi, 1e3 * e_lo)), MAP_ETA)

    def h4(r: float) -> bool:
        return _h4(problem, _with_r(problem, design, r), fc).verdict == "holds"

    r_ok = [v for v in (region_r.get("worst-case-search"), region_r.get("sampled"))
            if v is not None]

    def a2(r: float) -> bool:
        return bool(r_ok) and r <= min(r_ok)

    data.quantities["rmap"] = rmap(inp, h4=h4, a2=a2, r_grid=r_grid, eta_grid=eta_grid)


def _with_r(problem: Problem, design: Design, r: float) -> Design:
    return make_design(problem, design.P, design.K, L=design.L, L_source=design.L_source,
                       frame=design.frame, eta=design.eta, r=r, d=design.d, bound=design.bound,
                       label=design.label, mu=design.mu, mu_evidence=design.mu_evidence,
                       mu_source=design.mu_source)


def _quantities(problem: Problem, design: Design, inp: ClosedFormInputs,
                data: StageData) -> dict[str, Any]:
    dms = delta_min_readings(inp)
    q: dict[str, Any] = {
        "P": design.P.tolist(), "K": design.K.tolist(), "frame": design.frame,
        "r": design.r, "alpha": design.alpha, "d": design.d, "eta": design.eta,
        "T": problem.T, "wbar": design.wbar, "theta": design.theta,
        "c": inp.c, "c_star": inp.c_star,
        "eig_P": np.linalg.eigvalsh(design.P).tolist(),
        "state_names": list(problem.model.state_names),
        "eig_Q": np.linalg.eigvalsh(problem.Q).tolist(),
        "paper_P": None if problem.P_given is None else problem.P_given.tolist(),
        "delta_min": {k: {"value": _fin(v), "capped": _fin(min(v, problem.T))}
                      for k, v in dms.items()},
        "design": design.to_data(),
    }
    q.update(data.quantities)
    return q


def _fin(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


# -- files ------------------------------------------------------------------------------------
def write_outputs(cert: Certificate, json_dir: Path, report_dir: Path) -> tuple[Path, Path]:
    """Write ``json_dir/<name>.json`` and ``report_dir/<name>/index.{md,html}`` atomically."""
    from .io import atomic_write_text
    from .report import render_report

    path = atomic_write_text(Path(json_dir) / f"{cert.name}.json", cert.to_json())
    out = render_report(cert, Path(report_dir) / cert.name)
    return path, out


# -- the shipped audit ------------------------------------------------------------------------
AUDIT_CASES = ("paper-case1", "paper-case2")


def certifiable_variant(cert: Certificate, base: Scenario) -> Scenario:
    """A variant of a computed design that the conditions can certify, derived from its
    certificate (spec sec. 5.5):

    * ``alpha`` from the necessary condition of Assumption 3, ``alpha >= exp(-c* T / 2)``:
      ``alpha = max(base alpha, exp(-c* T / 4))`` (so A3 holds once ``delta_min >= T / 2``);
    * ``x0 = x_d(0)`` (start on the reference, where the OCP is feasible; the paper's ``x0``
      is outside the OCP's reach with the computed ``P``, H5);
    * ``eta`` is set afterwards to half of the resulting ``eta_max``.
    Every change is recorded in the scenario's ``assumptions``.
    """
    q = cert.quantities
    T = float(q["T"])
    alpha = max(float(base.terminal.alpha), math.exp(-float(q["c_star"]) * T / 4))  # type: ignore[arg-type]
    problem = build(base)
    x0 = np.asarray(problem.reference.state(0.0), float).ravel().tolist()
    assumptions = dict(base.assumptions)
    assumptions.update({
        "terminal.alpha": f"chosen by the toolkit: exp(-c* T / 4) with c* = {q['c_star']:.4g} "
                          "of the computed P, so that Assumption 3 can hold (paper: 0.8)",
        "x0": "x_d(0): start on the reference (the paper's x0 is outside the OCP's reach "
              "with the computed P, H5 fails there)",
    })
    return base.with_updates({"name": f"{base.name}-certifiable", "terminal.alpha": alpha,
                              "terminal.d": None, "x0": x0, "assumptions": assumptions,
                              "description": f"{base.description}; toolkit-chosen alpha, "
                              "x0 on the reference, eta at half eta_max"})


def at_half_eta(cert: Certificate, sc: Scenario) -> Scenario:
    """``sc`` with ``disturbance.eta`` = half the closed-form ``eta_max`` of ``cert``."""
    eta = cert.quantities.get("eta_max_closed_form")
    if eta is None:
        raise SolverError("audit", "no-eta", f"{cert.name}: no eta makes the closed-form "
                          "conditions hold; no certifiable disturbance bound")
    assumptions = dict(sc.assumptions)
    assumptions["disturbance.eta"] = (f"half of eta_max = {eta:.6g} of the same design "
                                      "(the largest eta for which every required check holds)")
    return sc.with_updates({"disturbance.eta": float(eta) / 2, "assumptions": assumptions})


def run_audit(json_dir: Path = Path("certificates"), report_dir: Path = Path("reports"),
              cases: tuple[str, ...] = AUDIT_CASES, show_progress: bool | None = None
              ) -> dict[str, Certificate]:
    """Regenerate every shipped certificate and report (``stmpc-verify certify-audit``).

    Per case: the paper's P (``<case>``), the toolkit's computed ingredients
    (``<case>-computed``), the computed design made certifiable
    (``<case>-computed-certifiable``: :func:`certifiable_variant` at half its ``eta_max``),
    and the tuned design (``<case>-tuned``, the built-in scenario of that name: horizon,
    alpha, terminal design, Lipschitz set and x0 tuned, every change in its
    ``assumptions``). The tuned scenario ships at half its ``eta_max``; when its certificate
    finds another ``eta_max`` (code or library changes), it is re-run at half of that one.
    """
    done: dict[str, Certificate] = {}

    def run(sc: Scenario) -> Certificate | None:
        try:
            cert = certify(sc, show_progress=show_progress)
        except SolverError as exc:
            print(f"{sc.name:<34} FAILED: {exc}", flush=True)
            return None
        write_outputs(cert, json_dir, report_dir)
        done[sc.name] = cert
        print(f"{sc.name:<34} {cert.verdict:<14} eta = {cert.quantities['eta']:.4g}  "
              f"eta_max = {cert.quantities.get('eta_max')}  ({cert.timings['total']:.1f} s)",
              flush=True)
        return cert

    def run_certifiable(case: str) -> None:
        computed = load_scenario(f"{case}-computed")
        cert = run(computed)
        if cert is None:
            return
        variant = certifiable_variant(cert, computed)
        probe = certify(variant, show_progress=show_progress)
        try:
            half = at_half_eta(probe, variant)
        except SolverError as exc:
            print(f"{variant.name}: {exc}; its certificate at the scenario's eta is written")
            write_outputs(probe, json_dir, report_dir)
            done[variant.name] = probe
            return
        run(half)

    def run_tuned(case: str) -> None:
        try:
            tuned = load_scenario(f"{case}-tuned")
        except ScenarioError as exc:
            print(f"{case}-tuned: no built-in tuned scenario ({exc})", flush=True)
            return
        cert = run(tuned)
        if cert is None:
            return
        eta_max = cert.quantities.get("eta_max")
        if eta_max is not None and not math.isclose(float(cert.quantities["eta"]),
                                                    float(eta_max) / 2, rel_tol=1e-3):
            print(f"{tuned.name}: eta_max = {eta_max:.6g} differs from the shipped one; "
                  "re-run at half of it", flush=True)
            run(at_half_eta(cert, tuned))

    for case in cases:
        run(load_scenario(case))
        run_certifiable(case)
        run_tuned(case)
    return done
