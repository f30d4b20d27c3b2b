"""The evidence levels of Assumption 2(2) at one radius and the input radius of H4
(docs/math.md §5.4, §6; the conditions are stated in :mod:`stmpc_verify.offline.terminal.region`):
the closed-form input radius, the seeded samples of ``X_r`` x t, the multi-start worst-case
search, and the interval-Hessian test of the sound level."""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.terminal.system import TerminalSystem, terminal_system

LEVELS = ("sampled", "worst-case-search", "sound")


#: Time slabs per second of reference for the sound level.
SOUND_SLABS_PER_S = 8.0


# -- helpers ---------------------------------------------------------------------------------
def _as_system(obj: Problem | TerminalSystem, frame: str | None) -> TerminalSystem:
    return obj if isinstance(obj, TerminalSystem) else terminal_system(obj, frame)


def _chol(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError as exc:
        raise ScenarioError("weights.P", "terminal weight P must be positive definite") from exc
    return P, np.linalg.inv(L).T  # e = r W z  =>  e^T P e = r^2 |z|^2


# -- H4 ---------------------------------------------------------------------------------------
def _ud_extremes(system: TerminalSystem, n_grid: int = 2001) -> tuple[np.ndarray, np.ndarray]:
    """Per input, ``max_t u_d`` and ``min_t u_d`` on a dense grid refined by bounded scalar
    optimisation around the grid extremes."""
    from scipy.optimize import minimize_scalar

    ts = system.times(n_grid)
    U = system.u_d_at(ts)
    hi, lo = U.max(axis=1), U.min(axis=1)
    if system.time_invariant:
        return hi, lo
    dt = ts[1] - ts[0]
    for j in range(system.nu):
        for sign, k in ((-1.0, int(np.argmax(U[j]))), (1.0, int(np.argmin(U[j])))):
            a, b = max(ts[0], ts[k] - dt), min(ts[-1], ts[k] + dt)
            res = minimize_scalar(lambda s, j=j, sg=sign: sg * float(system.u_d(s)[j]),
                                  bounds=(a, b), method="bounded", options={"xatol": 1e-9})
            val = sign * float(res.fun)
            if sign < 0:
                hi[j] = max(hi[j], val)
            else:
                lo[j] = min(lo[j], val)
    return hi, lo


def input_radius(system: TerminalSystem, P: np.ndarray, K: np.ndarray) -> dict[str, Any]:
    """Largest ``r`` with ``u_d(t) - K e`` admissible on ``{e^T P e <= r^2}`` (H4, closed form
    in the module docstring; asymmetric bounds handled per side)."""
    from stmpc_verify.offline.conditions.feasibility import h4_radius, kappa_reach

    P, _ = _chol(P)
    hi, lo = _ud_extremes(system)
    r_u, per = h4_radius(P, K, hi, lo, system.u_lb, system.u_ub)
    return {"r_u": r_u, "per_input": per.tolist(),
            "gain_norms": kappa_reach(P, K).tolist(), "feedforward_max": hi.tolist(),
            "feedforward_min": lo.tolist(), "method": "closed-form, dense-t-grid"}


def input_admissibility(problem: Problem | TerminalSystem, P: np.ndarray, K: np.ndarray,
                        frame: str | None, r: float) -> tuple[float, float]:
    """H4 at a given ``(P, K, r)``: ``(max_abs_input, margin)``.

    ``max_abs_input = max_{j, t, e in X_r} |u_d,j(t) - K_j e|``; ``margin`` is the smallest
    distance to the bounds (negative when violated).
    """
    from stmpc_verify.offline.conditions.feasibility import kappa_reach

    system = _as_system(problem, frame)
    P, _ = _chol(P)
    s = float(r) * kappa_reach(P, K)
    hi, lo = _ud_extremes(system)
    top, bot = hi + s, lo - s
    margin = float(np.minimum(system.u_ub - top, bot - system.u_lb).min())
    return float(np.maximum(np.abs(top), np.abs(bot)).max()), margin


# -- Assumption 2: sampled ---------------------------------------------------------------------
def _unit_samples(nx: int, n: int, rng: np.random.Generator) -> np.ndarray:
    Z = rng.normal(size=(nx, n))
    Z /= np.linalg.norm(Z, axis=0)
    rad = np.ones(n)
    half = n // 2
    rad[half:] = rng.uniform(size=n - half) ** (1.0 / nx)
    return Z * rad


def _probes(P: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Unit-``z`` probes: signed coordinate axes and eigenvectors of ``P`` on the boundary."""
    nx = P.shape[0]
    dirs = np.hstack([np.eye(nx), np.linalg.eigh(P)[1]])
    Winv = np.linalg.inv(W)
    Z = Winv @ dirs
    Z /= np.linalg.norm(Z, axis=0)
    return np.hstack([Z, -Z])


def assumption2_sampled(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r: float, *,
                        n: int = 4000, seed: int = 0, n_probe_times: int = 16,
                        _cache: dict | None = None) -> dict[str, Any]:
    """``sampled`` level at radius ``r`` (module docstring). Returns ``max_value``,
    ``argmax_e``, ``argmax_t``, ``n``, ``seed``, the samples ``e`` (``nx x n``), ``t`` and
    ``values``."""
    P, W = _chol(P)
    if _cache is not None and "Z" in _cache:
        Z, ts = _cache["Z"], _cache["t"]
    else:
        rng = np.random.default_rng(seed)
        Zs = _unit_samples(system.nx, int(n), rng)
        t0, t1 = system.t_range
        tr = rng.uniform(t0, t1, size=Zs.shape[1])
        Zp = _probes(P, W)
        tp = system.times(n_probe_times)
        Z = np.hstack([Zs, np.repeat(Zp, tp.size, axis=1)])
        ts = np.concatenate([tr, np.tile(tp, Zp.shape[1])])
        if _cache is not None:
            _cache.update(Z=Z, t=ts)
    E = float(r) * (W @ Z)
    vals = system.vdot_plus_e(E, ts, P, K)
    k = int(np.argmax(vals))
    return {"level": "sampled", "r": float(r), "max_value": float(vals[k]),
            "argmax_e": E[:, k].tolist(), "argmax_t": float(ts[k]), "n": int(vals.size),
            "n_random": int(n), "seed": int(seed), "e": E, "t": ts, "values": vals,
            "holds": bool(vals[k] <= 0.0)}


# -- Assumption 2: worst-case search ----------------------------------------------------------
def _worst_case_solver(system: TerminalSystem) -> ca.Function:
    cache = system.__dict__
    if "_wc_solver" in cache:
        return cache["_wc_solver"]
    nx, nu = system.nx, system.nu
    z = ca.SX.sym("z", nx)
    t = ca.SX.sym("t")
    W = ca.SX.sym("W", nx, nx)
    P = ca.SX.sym("P", nx, nx)
    K = ca.SX.sym("K", nu, nx)
    r = ca.SX.sym("r")
    scale = ca.SX.sym("s")
    e = r * ca.mtimes(W, z)
    g = system.closed_loop_terms(e, t, ca.vec(P), ca.vec(K))
    # Maximise the ratio (V_dot + E) / V: the origin (where V_dot + E = 0 is a local maximum
    # whenever the condition holds) is then no attractor; sign(ratio) = sign(V_dot + E).
    zz = ca.dot(z, z)
    nlp = {"x": ca.vertcat(z, t), "p": ca.vertcat(ca.vec(W), ca.vec(P), ca.vec(K), r, scale),
           "f": -g / (scale * zz), "g": zz}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": 200, "ipopt.tol": 1e-9}
    solver = ca.nlpsol("terminal_worst_case", "ipopt", nlp, opts)
    cache["_wc_solver"] = solver
    return solver


def assumption2_worst_case(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r: float, *,
                           starts: int = 16, seed: int = 0,
                           init: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """``worst-case-search`` level at radius ``r``: multi-start IPOPT maximisation of
    ``V_dot + E`` over ``X_r x [t0, t1]``. ``init`` = (``e`` samples ``nx x m``, ``t``) of the
    best sampled points, used as the first starts (scaled to the radius ``r``)."""
    P, W = _chol(P)
    K = np.atleast_2d(np.asarray(K, float))
    solver = _worst_case_solver(system)
    rng = np.random.default_rng(seed)
    t0, t1 = system.t_range
    Winv = np.linalg.inv(W)
    x0s: list[np.ndarray] = []
    if init is not None:
        Ei, ti = init
        for k in range(min(Ei.shape[1], max(starts // 2, 1))):
            z = Winv @ Ei[:, k]
            nz = np.linalg.norm(z)
            x0s.append(np.concatenate([z / max(nz, 1.0), [ti[k]]]))
    while len(x0s) < starts:
        z = _unit_samples(system.nx, 1, rng)[:, 0]
        x0s.append(np.concatenate([z, [rng.uniform(t0, t1)]]))
    lamQ = float(np.linalg.eigvalsh(system.Q_at(t0)).max())
    scale = float(r) ** 2 * lamQ / float(np.linalg.eigvalsh(P).max())
    p = np.concatenate([W.ravel(order="F"), P.ravel(order="F"), K.ravel(order="F"),
                        [float(r), scale]])
    best_v, best_e, best_t, statuses, best_q = -np.inf, None, None, [], -np.inf
    for x0 in x0s:
        sol = solver(x0=x0, p=p, lbx=np.r_[-np.inf * np.ones(system.nx), t0],
                     ubx=np.r_[np.inf * np.ones(system.nx), t1], lbg=1e-6, ubg=1.0)
        statuses.append(solver.stats()["return_status"])
        x = np.array(sol["x"]).ravel()
        z = x[:-1] / max(np.linalg.norm(x[:-1]), 1.0)  # project into the ball (feasibility)
        tt = float(np.clip(x[-1], t0, t1))
        e = float(r) * (W @ z)
        v = float(system.vdot_plus_e(e[:, None], np.array([tt]), P, K)[0])
        q = v / max(float(e @ P @ e), 1e-300)
        if q > best_q or (q == best_q and v > best_v):
            best_v, best_e, best_t, best_q = v, e, tt, q
    return {"level": "worst-case-search", "r": float(r), "max_value": best_v,
            "argmax_e": best_e.tolist(), "argmax_t": best_t, "max_ratio": best_q,
            "starts": len(x0s),
            "seed": int(seed), "statuses": statuses, "holds": bool(best_v <= 0.0)}


# -- Assumption 2: sound (Hessian / interval) ---------------------------------------------------
def _hessian_function(system: TerminalSystem, P: np.ndarray, K: np.ndarray) -> ca.Function:
    cache = system.__dict__.setdefault("_hess", {})
    key = (P.tobytes(), np.asarray(K, float).tobytes())
    if key not in cache:
        e = ca.SX.sym("e", system.nx)
        t = ca.SX.sym("t")
        g = system.closed_loop_terms(e, t, ca.DM(P).reshape((-1, 1)),
                                     ca.DM(np.asarray(K, float)).reshape((-1, 1)))
        H = ca.hessian(g, e)[0]
        cache.clear()
        cache[key] = ca.Function("hess_VdotE", [e, t], [H])
    return cache[key]


def assumption2_sound(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r: float, *,
                      slabs: int | None = None, time_budget: float = 60.0) -> dict[str, Any]:
    """``sound`` level at radius ``r`` (Hessian/interval argument of the module docstring).

    Returns ``verdict`` in ``{"holds", "fails-test", "inconclusive"}`` ("fails-test" means
    the sufficient test did not pass; it is *not* a proof that the condition fails), the
    largest enclosed ``lambda_max`` bound and the worst slab.
    """
    from stmpc_verify.offline.sound.enclosure import enclose
    from stmpc_verify.offline.sound.errors import IntervalDomainError, UnsupportedOperationError

    P, _ = _chol(P)
    t0_wall = time.perf_counter()
    t0, t1 = system.t_range
    if slabs is None:
        slabs = 1 if system.time_invariant else max(1, int(np.ceil((t1 - t0) * SOUND_SLABS_PER_S)))
    half = float(r) * np.sqrt(np.diag(np.linalg.inv(P)))
    edges = np.linspace(t0, t1, slabs + 1)
    out: dict[str, Any] = {"level": "sound", "r": float(r), "slabs": int(slabs),
                           "method": "interval Hessian over the bounding box of X_r "
                                     "(outward-rounded numpy intervals, "
                                     "stmpc_verify.offline.sound.enclosure)"}
    try:
        H = _hessian_function(system, P, K)
        worst, worst_slab = -np.inf, -1
        for j in range(slabs):
            (L, U), = enclose(H, [-half, np.array([edges[j]])],
                              [half, np.array([edges[j + 1]])])
            C, D = 0.5 * (L + U), 0.5 * (U - L)
            C = 0.5 * (C + C.T)
            D = np.maximum(D, D.T)
            # Congruence by a positive diagonal S (exact on interval matrices) keeps the sign
            # of definiteness and sharpens the test when the entries differ in scale.
            S = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(C)), 1e-300))
            C, D = C * np.outer(S, S), D * np.outer(S, S)
            lam = np.linalg.eigvalsh(C).max()
            bound = lam + np.linalg.norm(D, 2) + 1e-12 * (np.abs(C).sum() + np.abs(D).sum())
            if bound > worst:
                worst, worst_slab = float(bound), j
            if bound > 0:
                break
            if time.perf_counter() - t0_wall > time_budget:
                out.update(verdict="inconclusive", reason=f"time budget {time_budget} s "
                           f"exhausted after {j + 1} of {slabs} slabs")
                return out
    except (UnsupportedOperationError, IntervalDomainError) as exc:
        out.update(verdict="inconclusive", reason=f"{type(exc).__name__}: {exc}")
        return out
    out.update(max_value=worst, worst_slab=[float(edges[worst_slab]),
                                            float(edges[worst_slab + 1])],
               verdict="holds" if worst <= 0 else "fails-test",
               holds=bool(worst <= 0), time=time.perf_counter() - t0_wall)
    return out
