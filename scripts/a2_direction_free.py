"""Sampled caps of two direction-free sufficient conditions for Assumption 2(2)
(docs/sound-region.md §9).

For a certified design (``certificates/NAME.json``: ``P``, ``K``, frame) this script samples the
largest eigenvalue, over points ``e`` with ``||e||_P = rho`` and times ``t``, of

* the Jacobian matrix ``W^T (P J(e, t) + J^T P + Q_e(t) + K^T R K) W`` and
* the secant matrix, the same with ``J`` replaced by ``int_0^1 J(s e, t) ds`` (8-point
  Gauss-Legendre),

where ``J`` is the Jacobian of ``e -> F(e, -K e, t)`` and ``W = L^-T`` (``P = L L^T``).
Either matrix being negative semidefinite for every ``e`` in ``X_r`` is sufficient for
``V_dot + E <= 0`` on ``X_r``; the radius where the *sampled* largest eigenvalue crosses 0
is therefore an upper limit of what any sound bound built on that condition can certify. The
script bisects that radius (seeded draws; sampling can only make it too large).

Run: ``python scripts/a2_direction_free.py paper-case1-reach [--samples 4000] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import casadi as ca
import numpy as np

from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.terminal.system import terminal_system


def matrices(name: str) -> tuple[ca.Function, ca.Function, np.ndarray, tuple, float]:
    """The two matrix functions ``(e, t) -> W^T (...) W``, ``W``, the time range and ``r``."""
    q = json.loads(Path(f"certificates/{name}.json").read_text())["quantities"]
    P, K = np.array(q["P"]), np.array(q["K"])
    S = terminal_system(build(load_scenario(name)), q["frame"])
    e, t = ca.SX.sym("e", S.nx), ca.SX.sym("t")
    J = ca.jacobian(S.F(e, -ca.mtimes(ca.DM(K), e), t), e)
    xg, wg = np.polynomial.legendre.leggauss(8)
    A = sum(0.5 * float(w) * ca.substitute(J, e, 0.5 * (float(x) + 1.0) * e)
            for x, w in zip(xg, wg, strict=True))
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    extra = S.Qe(t) + ca.DM(K.T @ S.R @ K)

    def norm(X: ca.SX) -> ca.SX:
        M = ca.mtimes(ca.DM(P), X)
        return ca.mtimes([ca.DM(W).T, M + M.T + extra, ca.DM(W)])

    jac = ca.Function("jacobian_matrix", [e, t], [norm(J)])
    sec = ca.Function("secant_matrix", [e, t], [norm(A)])
    return jac, sec, W, S.t_range, float(q["r"])


def sampled_max(f: ca.Function, W: np.ndarray, t_range: tuple, rho: float, n: int,
                rng: np.random.Generator) -> float:
    """Largest eigenvalue of ``f`` over ``n`` seeded points of the sphere ``||e||_P = rho``
    (directions uniform) and uniform times."""
    nx = W.shape[0]
    z = rng.normal(size=(nx, n))
    z /= np.linalg.norm(z, axis=0)
    ts = rng.uniform(t_range[0], t_range[1], n)
    M = np.array(f.map(n)(W @ (rho * z), ts[None, :])).reshape(nx, n, nx).transpose(1, 0, 2)
    return float(np.linalg.eigvalsh(M).max())


def crossing(f: ca.Function, W: np.ndarray, t_range: tuple, r: float, n: int, seed: int
             ) -> float:
    """Bisection (12 steps) for the radius in ``[0, r]`` where the sampled maximum crosses 0;
    the sphere of each radius is sampled with its own seed (recorded: ``seed + step``)."""
    if sampled_max(f, W, t_range, 1e-6 * r, n, np.random.default_rng(seed)) > 0:
        return 0.0
    lo, hi = 0.0, r
    if sampled_max(f, W, t_range, r, n, np.random.default_rng(seed)) <= 0:
        return r
    for k in range(12):
        mid = 0.5 * (lo + hi)
        if sampled_max(f, W, t_range, mid, n, np.random.default_rng(seed + 1 + k)) <= 0:
            lo = mid
        else:
            hi = mid
    return hi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="+")
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    print("| design | r (worst-case search) | Jacobian condition | secant condition |")
    print("|---|---|---|---|")
    for name in a.names:
        jac, sec, W, tr, r = matrices(name)
        cj = crossing(jac, W, tr, r, a.samples, a.seed)
        cs = crossing(sec, W, tr, r, a.samples, a.seed)
        print(f"| {name} | {r:.4g} | {cj:.3g} | {cs:.3g} |")


if __name__ == "__main__":
    main()
