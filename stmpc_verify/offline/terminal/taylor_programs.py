"""The programs of the origin Taylor bound of Assumption 2(2) (docs/sound-region.md §10.1,
§10.2): the smooth branches of ``V_dot + E`` at ``z = 0`` (Hessian, third-derivative tensor,
the damping terms), their enclosures per time slab (:class:`Slabs`, cached) and the fourth-order
remainder bound."""

from __future__ import annotations

import itertools
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.enclosure import Enclosure
from stmpc_verify.offline.sound.graph import PreconditionError, check_c1, rebuild
from stmpc_verify.offline.sound.rounding import centre_radius, padded_down, padded_up
from stmpc_verify.offline.terminal.system import TerminalSystem

#: Largest number of damping arguments that vanish at the origin (2^m branch patterns).
MAX_ZERO_ARGS = 6


#: Relative floating-point pad on every leaf bound (§10.4).
PAD = 1e-9


def _down(x: np.ndarray) -> np.ndarray:
    return padded_down(x, PAD)


def _up(x: np.ndarray) -> np.ndarray:
    return padded_up(x, PAD)


_cr = centre_radius


def _z_dependence(f: ca.Function) -> None:
    """Refuse an ``atan2`` whose arguments depend on ``z`` (input 0): its branch cut would
    make ``g`` jump in ``z`` (§10.4)."""
    dep: dict[int, bool] = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        a = f.instruction_input(k)
        o = f.instruction_output(k)
        if op == ca.OP_INPUT:
            dep[o[0]] = a[0] == 0
        elif op == ca.OP_OUTPUT:
            continue
        elif op == ca.OP_CONST:
            dep[o[0]] = False
        else:
            d = any(dep.get(x, False) for x in a if x >= 0)
            if op == ca.OP_ATAN2 and d:
                raise PreconditionError("an atan2 in V_dot + E depends on the error: its "
                                        "branch cut may make g jump (docs/sound-region.md §10.4)")
            dep[o[0]] = d


def branch_programs(system: TerminalSystem, P: np.ndarray, K: np.ndarray,
                    W: np.ndarray) -> dict[str, Any]:
    """The programs of the origin Taylor bound (docs/sound-region.md §10.1, §10.3).

    Returns a dict with ``origin`` ``(z, t, sigma) -> (hess_z g_sigma, d^3 g_sigma)``,
    ``quartic`` ``(z, t, sigma) -> d^4 g_sigma`` (``n^3 x n``), ``kink`` ``(z, t) -> (a, da/dz,
    G_w, dG_w/dz, d^2 G_w/dz^2)`` for the ``m`` damping arguments that depend on ``z`` (``m``
    may be 0) and ``m``.
    """
    nx = system.nx
    z, t = ca.SX.sym("z", nx), ca.SX.sym("t")
    g = system.closed_loop_terms(ca.mtimes(ca.DM(W), z), t, ca.DM(P).reshape((-1, 1)),
                                 ca.DM(np.asarray(K, float)).reshape((-1, 1)))
    gz = ca.Function("g_z", [z, t], [g])
    check_c1(gz)
    _z_dependence(gz)
    (z2, t2), G, ws, als, srcs = rebuild(gz, "cut")
    syms = ca.vertcat(*ws, *als) if ws else ca.SX(0, 1)
    real: list[ca.SX] = []
    for j in range(len(ws)):                 # each argument in (z, t) alone
        x = srcs[j]
        for i in reversed(range(j)):
            x = ca.substitute(x, ca.vertcat(als[i], ws[i]), ca.vertcat(real[i], ca.fabs(real[i])))
        if ca.depends_on(x, syms):
            raise PreconditionError("a fabs argument depends on another fabs (nested damping)")
        real.append(x)
    # unique z-dependent arguments; every fabs of the same argument shares one sign
    uniq: list[ca.SX] = []
    which: list[int | None] = []
    for x in real:
        if not ca.depends_on(x, z2):
            which.append(None)
            continue
        u = next((i for i, y in enumerate(uniq) if ca.is_equal(x, y, 64)), None)
        if u is None:
            if not ca.jacobian(ca.jacobian(x, z2), z2).is_zero():
                raise PreconditionError("a fabs argument is not affine in the error "
                                        "(docs/sound-region.md §10.4)")
            u = len(uniq)
            uniq.append(x)
        which.append(u)
    m = len(uniq)
    sig = ca.SX.sym("sigma", max(m, 1))
    for j in range(len(ws)):
        for i in range(len(ws)):
            if not ca.jacobian(ca.jacobian(G, ws[j]), ws[i]).is_zero():
                raise PreconditionError("V_dot + E is not jointly affine in its fabs terms "
                                        "(docs/sound-region.md §10.4)")

    def branch(X: ca.SX) -> ca.SX:
        for j in reversed(range(len(ws))):
            wj = ca.fabs(real[j]) if which[j] is None else sig[which[j]] * real[j]
            X = ca.substitute(X, ca.vertcat(als[j], ws[j]), ca.vertcat(real[j], wj))
        return X

    gs = branch(G)
    H = ca.hessian(gs, z2)[0]
    T3 = ca.jacobian(ca.vec(H), z2)
    T4 = ca.jacobian(ca.vec(T3), z2)
    out: dict[str, Any] = {
        "m": m,
        "origin": ca.Function("taylor_origin", [z2, t2, sig], [H, T3]),
        "origin_dt": ca.Function("taylor_origin_dt", [z2, t2, sig],
                                 [ca.reshape(ca.jacobian(ca.vec(H), t2), H.shape),
                                  ca.reshape(ca.jacobian(ca.vec(T3), t2), T3.shape)]),
        "quartic": ca.Function("taylor_quartic", [z2, t2, sig], [T4]),
    }
    if m:
        Gw = [ca.SX(0.0)] * m
        for j in range(len(ws)):
            if which[j] is not None:
                Gw[which[j]] = Gw[which[j]] + branch(ca.jacobian(G, ws[j]))
        Gw_v = ca.vertcat(*Gw)
        if ca.depends_on(Gw_v, sig):
            raise PreconditionError("the slope of V_dot + E in a fabs term depends on another "
                                    "fabs term (docs/sound-region.md §10.4)")
        A = ca.vertcat(*uniq)
        out["kink"] = ca.Function("taylor_kink", [z2, t2],
                                  [A, ca.jacobian(A, z2), Gw_v, ca.jacobian(Gw_v, z2),
                                   ca.vertcat(*[ca.vec(ca.hessian(x, z2)[0]).T for x in Gw])])
    return out


def _sym_tensor(L: np.ndarray, U: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Centre and radius of an enclosure of a symmetric tensor (batch first): the true tensor
    lies in every permutation of the enclosure, so the permutations are intersected."""
    axes = list(range(1, order + 1))
    lo, hi = L.copy(), U.copy()
    for p in itertools.permutations(axes):
        perm = [0, *p]
        lo = np.maximum(lo, L.transpose(perm))
        hi = np.minimum(hi, U.transpose(perm))
    bad = ~(lo <= hi)                  # rounding only: fall back to the symmetric hull
    if bad.any():
        hl, hh = L.copy(), U.copy()
        for p in itertools.permutations(axes):
            perm = [0, *p]
            hl, hh = np.minimum(hl, L.transpose(perm)), np.maximum(hh, U.transpose(perm))
        lo, hi = np.where(bad, hl, lo), np.where(bad, hh, hi)
    return _cr(lo, hi)


class Slabs:
    """Slab quantities (§10.1-§10.3), computed for many slabs at once and cached: per
    damping argument its value ``a0`` and slope ``beta`` at the origin, the value ``G0`` and
    gradient ``gamma`` of its slope ``G_w`` at the origin; per sign pattern the origin tensors;
    per cube tier the fourth-derivative bound ``D``."""

    def __init__(self, progs: dict[str, Any], nx: int, S: np.ndarray) -> None:
        self.nx, self.m, self.S = nx, progs["m"], S
        self.origin = Enclosure(progs["origin"])
        self.origin_dt = Enclosure(progs["origin_dt"])
        self.quartic = Enclosure(progs["quartic"])
        self.kink = Enclosure(progs["kink"]) if self.m else None
        self.patterns = list(itertools.product((-1.0, 1.0), repeat=self.m))
        self.index: dict[tuple[float, float], int] = {}
        self.arr: dict[str, np.ndarray] = {}

    def get(self, keys: list[tuple[float, float]]) -> np.ndarray:
        """Rows of :attr:`arr` for the slabs ``keys`` (computing the missing ones)."""
        miss = sorted({k for k in keys if k not in self.index})
        if miss:
            self._add(miss)
        return np.array([self.index[k] for k in keys], int)

    def _add(self, miss: list[tuple[float, float]]) -> None:
        n, m, nb = self.nx, self.m, len(miss)
        mm = max(m, 1)
        T0 = np.array([[a] for a, _ in miss])
        T1 = np.array([[b] for _, b in miss])
        new: dict[str, np.ndarray] = {"failed": np.zeros(nb, bool)}
        zero = np.zeros((nb, n))
        if m:
            o, _, fail = self.kink([zero, T0], [zero, T1])
            (al, au), (bl, bu), (gl, gu), (dl, du) = ((L.reshape(nb, m, -1), U.reshape(nb, m, -1))
                                                      for L, U in o[:4])
            new.update(a0l=al[..., 0], a0u=au[..., 0], G0=np.maximum(np.abs(gl[..., 0]),
                                                                   np.abs(gu[..., 0])),
                       failed=fail)
            new["bc"], new["br"] = _cr(bl, bu)
            new["gc"], new["gr"] = _cr(dl, du)
        # origin tensors for every sign pattern (one box per slab and pattern)
        npat = len(self.patterns)
        pat = np.array(self.patterns if m else [(0.0,)]).reshape(npat, mm)
        rows = np.repeat(np.arange(nb), npat)
        sg = np.tile(pat, (nb, 1))
        zr = np.zeros((rows.size, n))
        o, cont, fail = self.origin([zr, T0[rows], sg], [zr, T1[rows], sg])
        # mean-value form in t (§10.1): X(t) in X(t_c) + [t - t_c] X'(slab), intersected with
        # the natural enclosure over the slab; only for entries that are continuous on the
        # slab (no sign / atan2 of t reaches its jump there)
        tc = 0.5 * (T0 + T1)
        hw = np.nextafter(0.5 * (T1 - T0), np.inf)
        oc, _, fc = self.origin([zr, tc[rows], sg], [zr, tc[rows], sg])
        od, _, fd = self.origin_dt([zr, T0[rows], sg], [zr, T1[rows], sg])
        fail = fail | fc | fd
        mv = []
        for (L, U), (Lc, Uc), (Ld, Ud), ct in zip(o, oc, od, cont, strict=True):
            dmax = np.maximum(np.abs(Ld), np.abs(Ud)) * hw[rows].reshape(-1, 1, 1)
            lo_ = np.maximum(L, _down(Lc - dmax))
            hi_ = np.minimum(U, _up(Uc + dmax))
            use = ct & (lo_ <= hi_)
            mv.append((np.where(use, lo_, L), np.where(use, hi_, U)))
        o = mv
        Hc, Hr = _sym_tensor(o[0][0].reshape(-1, n, n), o[0][1].reshape(-1, n, n), 2)
        Tc, Tr = _sym_tensor(o[1][0].reshape(-1, n, n, n), o[1][1].reshape(-1, n, n, n), 3)
        # direction-free cap of the quadratic part: lambda_max(Hc / 2) + ||Hr / 2||_2 (Weyl)
        lam_r = 0.5 * np.linalg.norm(Hr, 2, axis=(1, 2))
        lam = np.linalg.eigvalsh(0.5 * Hc)[:, -1] + lam_r
        lam = _up(lam)
        tmax = (np.abs(Tc) + Tr).reshape(rows.size, -1).max(axis=1)
        # direction-free cap of the cubic part: |T[d, d, d]| <= ||T||_F (Cauchy-Schwarz)
        tfro = np.nextafter(np.sqrt(((np.abs(Tc) + Tr) ** 2).reshape(rows.size, -1).sum(axis=1)),
                            np.inf) * (1.0 + PAD)
        for k, v in (("Hc", Hc), ("Hr", Hr), ("Tc", Tc), ("Tr", Tr), ("tfail", fail),
                     ("lam", lam), ("lam_r", lam_r), ("tmax", tmax), ("tfro", tfro)):
            new[k] = v.reshape(nb, npat, *v.shape[1:])
        # fourth-derivative bound per tier, every sign on [-1, 1]
        new["D"] = np.stack([quartic_bound(self.quartic, T0, T1, S, mm) for S in self.S],
                            axis=1)
        if m:      # Hessian of the slopes G_w on the cube of each tier (§10.3)
            hess = []
            for S in self.S:
                o, _, fail = self.kink([np.full((nb, n), -S), T0], [np.full((nb, n), S), T1])
                L, U = o[4][0].reshape(nb, m, n, n), o[4][1].reshape(nb, m, n, n)
                L = np.where(fail[:, None, None, None], -np.inf, L)
                U = np.where(fail[:, None, None, None], np.inf, U)
                hess.append(_sym_tensor(L.reshape(nb * m, n, n), U.reshape(nb * m, n, n), 2))
            new["Hwc"] = np.stack([c.reshape(nb, m, n, n) for c, _ in hess], axis=1)
            new["Hwr"] = np.stack([r.reshape(nb, m, n, n) for _, r in hess], axis=1)
        base = len(self.index)
        for b, key in enumerate(miss):
            self.index[key] = base + b
        for k, v in new.items():
            self.arr[k] = v if k not in self.arr else np.concatenate([self.arr[k], v])


def quartic_bound(quartic: Enclosure, T0: np.ndarray, T1: np.ndarray, S: float,
                  m: int) -> np.ndarray:
    """``D >= |d^4 g_sigma / dz^4 [d, d, d, d]|`` for unit ``d`` on the cube ``|z_i| <= S`` and
    each slab ``[T0, T1]``, every sign ``sigma`` in ``[-1, 1]``: the Frobenius norm of the
    entrywise magnitude bound of the fourth-derivative tensor (Cauchy-Schwarz; §10.2);
    ``inf`` where the enclosure fails."""
    nb, n = T0.shape[0], quartic.f.size1_in(0)
    one = np.ones((nb, m))
    o, _, fail = quartic([np.full((nb, n), -S), T0, -one], [np.full((nb, n), S), T1, one])
    A = np.maximum(np.abs(o[0][0]), np.abs(o[0][1])).reshape(nb, -1)
    return np.where(fail, np.inf, np.nextafter(np.sqrt((A * A).sum(axis=1)), np.inf))
