"""The programs of the ray-wise sound bound of Assumption 2(2) (docs/sound-region.md §2-§4):
``V_dot + E`` and its derivatives along the ray ``e = s W c``, the jumps of ``h''`` where a
``fabs`` argument changes sign, the Hessian near ``e = 0`` and the third-derivative tensor."""

from __future__ import annotations

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.graph import rebuild
from stmpc_verify.offline.terminal.system import TerminalSystem


def ray_function(system: TerminalSystem, P: np.ndarray, K: np.ndarray,
                 W: np.ndarray) -> ca.Function:
    """Derivatives along the ray ``e = s W c`` (docs/sound-region.md §2, §4).

    ``(s, c, t) -> (h, h2, h3, J, a, da, dda, Jc)`` with ``h(s) = g(s W c, t)``, ``h2``, ``h3`` its
    second and third derivatives in ``s`` (almost everywhere), ``J_k`` the jump of ``h2`` where
    the argument ``a_k`` of the ``k``-th ``fabs`` changes sign (the branch ``sign(a_k) = +1``
    minus the branch ``-1``), ``a_k`` with its first two derivatives in ``s`` to count
    such crossings, and ``Jc_k`` the same jump in the form valid only where ``a_k = 0``
    (:func:`_jumps_at_crossing`, §4.1).
    """
    nx = system.nx
    s, c, t = ca.SX.sym("s"), ca.SX.sym("c", nx), ca.SX.sym("t")
    e = s * ca.mtimes(ca.DM(W), c) / ca.sqrt(ca.dot(c, c))
    g = system.closed_loop_terms(e, t, ca.DM(P).reshape((-1, 1)),
                                 ca.DM(np.asarray(K, float)).reshape((-1, 1)))
    ray_g = ca.Function("ray_g", [s, c, t], [g])
    (s2, c2, t2), G, sig, args, _ = rebuild(ray_g, "sign")
    real = [ca.sign(a) for a in args]

    def unsign(x: ca.SX) -> ca.SX:
        for j in reversed(range(len(sig))):
            x = ca.substitute(x, sig[j], real[j])
        return x

    Phi = ca.jacobian(ca.jacobian(G, s2), s2)
    J = []
    for k in range(len(sig)):
        dPhi = ca.jacobian(Phi, sig[k])
        if ca.jacobian(dPhi, sig[k]).is_zero():       # affine in sigma_k: no cancellation
            J.append(unsign(2.0 * dPhi))
        else:
            J.append(unsign(ca.substitute(Phi, sig[k], ca.SX(1.0))
                            - ca.substitute(Phi, sig[k], ca.SX(-1.0))))
    A = [unsign(a) for a in args]
    dA = [ca.jacobian(a, s2) for a in A]
    d2A = [ca.jacobian(a, s2) for a in dA]
    gb = ca.substitute(g, ca.vertcat(s, c, t), ca.vertcat(s2, c2, t2))
    h2 = ca.jacobian(ca.jacobian(gb, s2), s2)
    h3 = ca.jacobian(h2, s2)
    Jc = [J[k] if x is None else x
          for k, x in enumerate(_jumps_at_crossing(ray_g, (s2, c2, t2)))]
    return ca.Function("ray_VdotE", [s2, c2, t2],
                       [gb, h2, h3, ca.vertcat(*J, 0), ca.vertcat(*A, 1), ca.vertcat(*dA, 1),
                        ca.vertcat(*d2A, 0), ca.vertcat(*Jc, 0)])


def _jumps_at_crossing(ray_g: ca.Function, new_ins: tuple) -> list[ca.SX | None]:
    """The jump of ``h''`` where ``a_k = 0``, written with ``a_k = |a_k| = 0`` substituted
    (docs/sound-region.md §4.1): ``J_k = 4 (d/ds G_w) a_k' + 2 G_w a_k''`` with
    ``G_w = dG/dw_k`` of the ``cut`` form; ``None`` where ``G`` is not affine in ``w_k`` or a
    later ``fabs`` argument depends on ``w_k`` (then the general form is used)."""
    (s3, c3, t3), G, ws, als, srcs = rebuild(ray_g, "cut")
    m = len(ws)
    sg = [ca.SX.sym(f"sg{j}") for j in range(m)]
    DA: list[ca.SX] = []

    def D(X: ca.SX) -> ca.SX:          # derivative along the ray, sign(a_j) held fixed
        d = ca.jacobian(X, s3)
        for j in range(len(DA)):
            d = d + (ca.jacobian(X, als[j]) + sg[j] * ca.jacobian(X, ws[j])) * DA[j]
        return d

    for j in range(m):
        DA.append(D(srcs[j]))
    out: list[ca.SX | None] = []
    for k in range(m):
        Gw = ca.jacobian(G, ws[k])
        if (not ca.jacobian(Gw, ws[k]).is_zero()
                or any(ca.depends_on(srcs[j], ws[k]) for j in range(m))):
            out.append(None)
            continue
        X = 2.0 * (2.0 * D(Gw) * DA[k] + Gw * D(DA[k]))
        for j in reversed(range(m)):
            if j == k:
                X = ca.substitute(X, ca.vertcat(als[j], ws[j], sg[j]),
                                  ca.vertcat(0, 0, ca.sign(srcs[j])))
            else:
                X = ca.substitute(X, ca.vertcat(als[j], ws[j], sg[j]),
                                  ca.vertcat(srcs[j], ca.fabs(srcs[j]), ca.sign(srcs[j])))
        out.append(ca.substitute(X, ca.vertcat(s3, c3, t3), ca.vertcat(*new_ins)))
    return out


def hessian_near_zero(system: TerminalSystem, P: np.ndarray, K: np.ndarray) -> ca.Function:
    """``(e, t) -> hess_e g(e, t)``, enclosed near ``e = 0`` for the quadratic part (§3)."""
    e, t = ca.SX.sym("e", system.nx), ca.SX.sym("t")
    g = system.closed_loop_terms(e, t, ca.DM(P).reshape((-1, 1)),
                                 ca.DM(np.asarray(K, float)).reshape((-1, 1)))
    return ca.Function("hess_VdotE", [e, t], [ca.hessian(g, e)[0]])


def third_tensor(system: TerminalSystem, P: np.ndarray, K: np.ndarray,
                 W: np.ndarray) -> ca.Function:
    """``(z, t) -> d^3 g(W z, t) / dz^3`` (``n^2 x n``), for the direction-free bound of §4."""
    z, t = ca.SX.sym("z", system.nx), ca.SX.sym("t")
    g = system.closed_loop_terms(ca.mtimes(ca.DM(W), z), t, ca.DM(P).reshape((-1, 1)),
                                 ca.DM(np.asarray(K, float)).reshape((-1, 1)))
    return ca.Function("d3_VdotE", [z, t], [ca.jacobian(ca.vec(ca.hessian(g, z)[0]), z)])
