"""Benchmark: OCP solve time of the fast backend against IPOPT (and do-mpc) on paper-case1.

Usage::

    python benchmarks/ocp_solve.py [--steps 40] [--seed 0] [--noise 1e-3] [--json OUT]

``--json OUT`` writes the summary, with ``backends.<name>.{median_ms, ipopt_over_this,
max_du0}`` for comparisons between versions.

The same sequence of OCPs is solved by every backend in the same run: a closed loop along the
paper-case1 reference from ``x_d(0) + small error``, the measured state being the nominal RK4
prediction under the reference (IPOPT) solution's first input plus a seeded random perturbation
(``--noise`` times a fixed per-state scale; the seed is printed).  Every backend is warm-started
from its own previous solution shifted by one grid point (``OCPSolution.shifted(1)``); do-mpc
warm-starts from its previous solution as it does by default (it does not shift).

Terminal ingredients: the LQR Riccati ``P`` of the error system linearised at ``x_d(0)``
(python-control), inertial frame, the scenario's ``d = 0.16``.  The paper's own diagonal ``P`` makes
the hard OCP infeasible at ``t0`` (see ``tests/core/ocp/test_core.py`` and the H5 audit), so it is
not used for a timing sequence of hard solves.

Printed: median and max solve time per backend (the wall time of the solver call, the fast
backend's IPOPT fallback included), the ratio to IPOPT, the largest difference to IPOPT in
the first input and the cost, where the fast backend's time goes (CasADi's timers), each lever
of the fast backend alone on the same sequence (no other solver between its calls, warm
caches; ``LEVERS``), the do-mpc ratio (or why do-mpc could not run), and the H5 check at t0
with the paper's P for both paper cases (hard status, soft slack).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import casadi as ca
import control
import numpy as np

from stmpc_verify import load_problem
from stmpc_verify.core.design import make_design
from stmpc_verify.core.io import atomic_write_json
from stmpc_verify.core.ocp import OCP, get_ocp
from stmpc_verify.offline.terminal import linearize_error

#: Per-state scale of the measurement perturbation (x, y, psi, u, v, r).
NOISE_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 0.5, 0.5])


def lqr_design(pb):  # noqa: ANN001,ANN201
    A, B = linearize_error(pb, 0.0, "inertial")   # = df/dx, df/du at x_d(0)
    K, S, _ = control.lqr(A, B, pb.Q, pb.R)
    return make_design(pb, S, K, L=1.86, L_source="benchmark", frame="inertial",
                       label="lqr at x_d(0)")


#: The fast backend's levers, each measured alone: (label, builder).
LEVERS = [
    ("sqp: exact Hessian, qrqp, compiled", lambda pb, des: get_ocp(pb, des, "sqp")),
    ("sqp: exact Hessian, qrqp, CasADi VM", lambda pb, des: OCP(pb, des, "sqp", compile=False)),
    ("fast: + caps/fallback, exact Hessian", lambda pb, des: get_ocp(
        pb, des, "fast", fast={"hessian": "exact"})),
    ("fast: + Gauss-Newton Hessian, CasADi VM",
     lambda pb, des: OCP(pb, des, "fast", compile=False)),
    ("fast: QP daqp (dense dual active set)",
     lambda pb, des: get_ocp(pb, des, "fast", fast={"qpsol": "daqp"})),
    ("fast: QP hpipm (Riccati interior point)",
     lambda pb, des: get_ocp(pb, des, "fast", fast={"qpsol": "hpipm"})),
    ("fast (default: Gauss-Newton, qrqp, compiled)", lambda pb, des: get_ocp(pb, des, "fast")),
]


class DoMPC:
    """The same OCP formulated in do-mpc (discrete-time model = the same RK4 step).

    Constraint (10) at node ``k + 1`` is imposed at stage ``k`` on the predicted next state
    ``F(x_k, u_k)`` (do-mpc's nonlinear constraints act on ``x_k`` at ``k = 0..N-1`` only); the
    reference window and the bounds ``d N / j`` enter as time-varying parameters.
    """

    def __init__(self, pb, des, t_start: float) -> None:  # noqa: ANN001
        import do_mpc

        from stmpc_verify.core.integrate import rk4_step_expr
        from stmpc_verify.core.ocp import stage_error

        self.pb = pb
        nx, nu, N = pb.model.nx, pb.model.nu, pb.N
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", (nx, 1))
        u = model.set_variable("_u", "u", (nu, 1))
        xd = model.set_variable("_tvp", "xd", (nx, 1))
        ud = model.set_variable("_tvp", "ud", (nu, 1))
        xdn = model.set_variable("_tvp", "xdn", (nx, 1))
        b = model.set_variable("_tvp", "b", (1, 1))
        xn = rk4_step_expr(pb.model.f, x, u, ca.DM.zeros(pb.model.nw), pb.dt,
                           pb.scenario.horizon.substeps)
        model.set_rhs("x", xn)
        e = stage_error(pb, x, xd)
        en = stage_error(pb, xn, xdn)
        ue = u - ud
        P = ca.DM(des.P)
        model.set_expression("lterm", pb.dt * (ca.bilin(ca.DM(pb.Q), e, e)
                                               + ca.bilin(ca.DM(pb.R), ue, ue)))
        model.set_expression("mterm", ca.bilin(P, e, e))
        model.set_expression("c10", ca.bilin(P, en, en) - b ** 2)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        sv = pb.scenario.solver
        mpc.settings.n_horizon = N
        mpc.settings.t_step = pb.dt
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes",
                                    "print_time": 0, "ipopt.tol": sv.tol,
                                    "ipopt.max_iter": sv.max_iter}
        mpc.set_objective(lterm=model.aux["lterm"], mterm=model.aux["mterm"])
        mpc.set_rterm(u=np.zeros((nu, 1)))
        mpc.bounds["lower", "_u", "u"] = pb.model.u_lb.reshape(-1, 1)
        mpc.bounds["upper", "_u", "u"] = pb.model.u_ub.reshape(-1, 1)
        mpc.set_nl_cons("c10", model.aux["c10"], ub=0.0)
        tvp = mpc.get_tvp_template()
        bnd = des.d * N / np.arange(1, N + 1)

        def tvp_fun(t_now: float):  # noqa: ANN202
            ts = t_now + pb.dt * np.arange(N + 2)
            X = pb.reference.state(ts)
            U = pb.reference.input(ts)
            for k in range(N + 1):
                tvp["_tvp", k, "xd"] = X[:, k]
                tvp["_tvp", k, "ud"] = U[:, k]
                tvp["_tvp", k, "xdn"] = X[:, k + 1]
                tvp["_tvp", k, "b"] = bnd[min(k, N - 1)]
            return tvp

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        mpc.t0 = t_start
        self.mpc = mpc

    def step(self, x: np.ndarray, first: bool) -> tuple[np.ndarray, float, float, bool]:
        """One ``make_step``: first input, its wall time, IPOPT iterations, success.

        (do-mpc does not keep the optimal objective, so only the first input is compared.)"""
        if first:
            self.mpc.x0 = x.reshape(-1, 1)
            self.mpc.set_initial_guess()
        tic = time.perf_counter()
        u0 = self.mpc.make_step(x.reshape(-1, 1))
        wall = time.perf_counter() - tic
        st = self.mpc.solver_stats
        return (np.asarray(u0).ravel(), wall, float(st.get("iter_count", -1)),
                bool(st.get("success", False)))


def run(steps: int, seed: int, noise: float, with_dompc: bool) -> dict:
    pb = load_problem("paper-case1")
    des = lqr_design(pb)
    backends = ["ipopt", "sqp", "fast", "fatrop"]
    t_build = {}
    for be in backends:
        tic = time.perf_counter()
        get_ocp(pb, des, be)
        t_build[be] = time.perf_counter() - tic
    ocps = {be: get_ocp(pb, des, be) for be in backends}
    rng = np.random.default_rng(seed)
    dompc, dompc_error = None, None
    if with_dompc:
        try:
            tic = time.perf_counter()
            with warnings.catch_warnings():  # do-mpc's own numpy-on-casadi FutureWarning
                warnings.simplefilter("ignore", FutureWarning)
                dompc = DoMPC(pb, des, 0.0)
            t_build["do-mpc"] = time.perf_counter() - tic
        except Exception as exc:  # noqa: BLE001 - report, never hide
            dompc_error = f"{type(exc).__name__}: {exc}"
    x = pb.reference.state(0.0) + np.array([0.02, -0.02, 0.02, 0.01, 0.0, 0.0])
    t = 0.0
    warm = {be: None for be in backends}
    rec = {be: {"time": [], "it": [], "ok": [], "du": [], "dJ": []} for be in backends}
    rec["do-mpc"] = {"time": [], "it": [], "ok": [], "du": []}
    seq = []
    for k in range(steps):
        seq.append((x.copy(), t))
        sols = {}
        for be in backends:
            s = ocps[be].solve(x, t, warm=warm[be])
            sols[be] = s
            warm[be] = s.shifted(1)
            r = rec[be]
            r["time"].append(s.solve_time)
            r["it"].append(s.iterations)
            r["ok"].append(s.success)
            if be == "ipopt":
                r.setdefault("u0", []).append(s.u[0].copy())
            if be == "fast":  # where the fast backend's time goes (CasADi's own timers)
                st = ocps[be]._stats()
                parts = {key[7:]: v for key, v in st.items()
                         if key.startswith("t_wall_") and isinstance(v, float)}
                parts["outside the timed parts"] = s.solve_time - sum(parts.values())
                r.setdefault("parts", []).append(parts)
        ref = sols["ipopt"]
        for be in backends:
            rec[be]["du"].append(float(np.abs(sols[be].u[0] - ref.u[0]).max()))
            rec[be]["dJ"].append(abs(sols[be].cost - ref.cost))
        if dompc is not None and dompc_error is None:
            try:
                u0, wall, iters, ok = dompc.step(x, k == 0)
                r = rec["do-mpc"]
                r["time"].append(wall)
                r["it"].append(iters)
                r["ok"].append(ok)
                r["du"].append(float(np.abs(u0 - ref.u[0]).max()))
            except Exception as exc:  # noqa: BLE001 - report, never hide
                dompc_error = f"{type(exc).__name__}: {exc}"
        if not ref.success:
            print(f"step {k}: IPOPT failed ({ref.status}); stopping the sequence",
                  file=sys.stderr)
            break
        x = np.asarray(pb.step(x, ref.u[0], np.zeros(pb.model.nw))).ravel() \
            + noise * NOISE_SCALE * rng.uniform(-1.0, 1.0, pb.model.nx)
        t += pb.dt
    # The same OCP sequence once more per lever of the fast backend, each alone (no other
    # solver between its calls, so caches stay warm), warm-started the same way.
    refs = rec["ipopt"]["u0"]
    levers = {}
    for name, make in LEVERS:
        ocp = make(pb, des)
        alone, du, ok, its, w = [], [], 0, [], None
        for k, (xk, tk) in enumerate(seq):
            s = ocp.solve(xk, tk, warm=w)
            w = s.shifted(1)
            alone.append(s.solve_time)
            its.append(s.iterations)
            ok += bool(s.success)
            du.append(float(np.abs(s.u[0] - refs[k]).max()))
        levers[name] = {"median_ms": 1e3 * statistics.median(alone),
                        "max_ms": 1e3 * max(alone), "n_success": ok, "n": len(seq),
                        "median_iterations": statistics.median(its), "max_du0": max(du)}
    return {"fast_alone_median_ms": levers[LEVERS[-1][0]]["median_ms"],
            "fast_alone_max_ms": levers[LEVERS[-1][0]]["max_ms"], "levers": levers,
            "scenario": "paper-case1", "design": des.label, "steps": len(rec["ipopt"]["time"]),
            "seed": seed, "noise": noise, "sqp_compiled": ocps["sqp"].compiled,
            "fast_compiled": ocps["fast"].compiled,
            "build_seconds": t_build, "records": rec, "dompc_error": dompc_error,
            "dompc_requested": with_dompc}


def summarise(res: dict) -> dict:
    rec = res["records"]
    ip_med = statistics.median(rec["ipopt"]["time"])
    rows = {}
    for be in ("ipopt", "sqp", "fast", "fatrop", "do-mpc"):
        r = rec[be]
        if not r["time"]:
            continue
        med = statistics.median(r["time"])
        rows[be] = {
            "median_ms": 1e3 * med, "max_ms": 1e3 * max(r["time"]),
            "ipopt_over_this": ip_med / med, "all_success": bool(all(r["ok"])),
            "n_success": int(sum(r["ok"])), "n": len(r["time"]),
            "max_du0": max(r["du"]),
            "max_dcost": max(r["dJ"]) if "dJ" in r else None,
            "median_iterations": statistics.median(r["it"]) if "it" in r else None,
        }
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=1e-3)
    ap.add_argument("--no-dompc", action="store_true")
    ap.add_argument("--json", default=None, help="also write the summary here")
    a = ap.parse_args(argv)
    res = run(a.steps, a.seed, a.noise, not a.no_dompc)
    rows = summarise(res)
    print(f"paper-case1, {res['steps']} OCPs along a closed loop (seed {res['seed']}, noise "
          f"{res['noise']:g}); design: {res['design']}; sqp compiled: {res['sqp_compiled']}")
    print("build seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in res["build_seconds"].items()))
    hdr = (f"{'backend':8s} {'median ms':>10s} {'max ms':>9s} {'IPOPT/x':>8s} {'iters':>6s} "
           f"{'ok':>7s} {'max|du0|':>10s} {'max|dJ|':>10s}")
    print(hdr)
    print("-" * len(hdr))
    for be, r in rows.items():
        it = "-" if r["median_iterations"] is None else f"{r['median_iterations']:.0f}"
        dj = "-" if r["max_dcost"] is None else f"{r['max_dcost']:.2e}"
        print(f"{be:8s} {r['median_ms']:10.3f} {r['max_ms']:9.3f} {r['ipopt_over_this']:8.1f} "
              f"{it:>6s} {r['n_success']:>3d}/{r['n']:<3d} {r['max_du0']:10.2e} {dj:>10s}")
    if "do-mpc" in rows and "fast" in rows:
        ratio = rows["do-mpc"]["median_ms"] / rows["fast"]["median_ms"]
        print(f"do-mpc (IPOPT, its own MX transcription, wall time of make_step) / fast: "
              f"{ratio:.1f}x; |du0| of do-mpc is against our IPOPT")
    if res["dompc_requested"] and res["dompc_error"]:
        print(f"do-mpc could not be run: {res['dompc_error']}")
    elif not res["dompc_requested"]:
        print("do-mpc: skipped (--no-dompc)")
    parts = res["records"]["fast"].get("parts")
    if parts:
        keys = [k for k in parts[0] if statistics.median(p.get(k, 0.0) for p in parts) > 0]
        print("fast time per solve, median over the sequence (ms): " + ", ".join(
            f"{k} {1e3 * statistics.median(p.get(k, 0.0) for p in parts):.3f}" for k in keys))
    ip = rows["ipopt"]["median_ms"]
    print("levers, each alone on the same sequence (IPOPT/x against IPOPT's median above):")
    print(f"  {'configuration':<44s} {'median ms':>9s} {'max ms':>8s} {'IPOPT/x':>8s} "
          f"{'iters':>5s} {'ok':>6s} {'max|du0|':>9s}")
    for name, lv in res["levers"].items():
        print(f"  {name:<44s} {lv['median_ms']:9.3f} {lv['max_ms']:8.3f} "
              f"{ip / lv['median_ms']:8.1f} {lv['median_iterations']:5.0f} "
              f"{lv['n_success']:>2d}/{lv['n']:<3d} {lv['max_du0']:9.1e}")
    targets = rows.get("fast")
    if targets:
        alone = ip / res["fast_alone_median_ms"]
        print(f"targets (fast): >= 50x IPOPT: interleaved {targets['ipopt_over_this']:.1f}x, "
              f"alone {alone:.1f}x; same first input to 1e-6: "
              f"{targets['max_du0'] <= 1e-6} ({targets['max_du0']:.1e})")
    print("H5 at t0 (paper's P, d = 0.16, cold start from x0 of the scenario):")
    for case in ("paper-case1", "paper-case2"):
        pb = load_problem(case)
        des = make_design(pb, pb.P_given, np.zeros((pb.model.nu, pb.model.nx)), L=1.86,
                          L_source="paper", label="paper P")
        parts = []
        for be in ("ipopt", "sqp", "fast"):
            hard = get_ocp(pb, des, be).solve(pb.x0, 0.0)
            soft = get_ocp(pb, des, be, soft=True).solve(pb.x0, 0.0)
            parts.append(f"{be}: hard {hard.status} (success {hard.success}), soft success "
                         f"{soft.success} slack {soft.slack:.4f} in {1e3 * soft.solve_time:.1f} ms")
        print(f"  {case}: " + "; ".join(parts))
    if a.json:
        atomic_write_json(a.json, {k: v for k, v in res.items() if k != "records"}
                          | {"summary": rows}
                          | {"backends": {be: {k: r[k] for k in ("median_ms", "ipopt_over_this",
                                                                "max_du0")}
                                          for be, r in rows.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
