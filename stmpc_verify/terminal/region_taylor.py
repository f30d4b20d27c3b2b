"""Sound level of Assumption 2(2) by Taylor expansions at the origin of the smooth branches
of ``V_dot + E`` (docs/sound-region.md §10).

With ``z = L^T e`` (``P = L L^T``), ``g(z, t) = V_dot + E`` at ``e = W z`` (``W = L^-T``) and a
unit direction ``d``, every ``fabs`` whose argument ``a_k(z, t)`` depends on ``z`` is replaced
by ``sigma_k a_k``: for a fixed sign pattern ``sigma`` the *branch* ``g_sigma`` is smooth, and
``g = g_sigma`` wherever ``sign(a_k) = sigma_k``. Along the ray ``z = rho d`` (docs/sound-region.md
§10.1-§10.3)

    g_sigma(rho d, t) <= rho^2 q(d) + rho^3 c(d) / 6 + rho^4 D / 24,

``q``, ``c`` the quadratic and cubic forms of the Hessian and third-derivative tensor of
``g_sigma`` at ``z = 0`` (enclosed over a time slab), ``D`` a bound of the fourth derivative
on the cube ``|z_i| <= S``. Where a damping argument can change sign on the leaf, the
difference to the other branch, ``G_w (|a| - sigma a)``, is added with ``|a|`` bounded by its
affine form (§10.3). A leaf (a box of cube-face directions ``c``, ``d = c / |c|``, and a time
slab) proves the largest radius on which the bound is negative; a branch and bound refines the
leaf that limits the radius, as in docs/sound-region.md §6.

Unlike the ray-wise bound of :mod:`.region_sound`, no interval enclosure over a box of
directions is taken of a derivative program: the direction dependence is that of explicit
quadratic and cubic forms, bounded on the box by exact expansions about its centre (the
linear and quadratic terms together, by a separable weighted-Gershgorin bound), so the
over-estimation shrinks with the square of the box width and a leaf costs about 100-200
microseconds of batched numpy.

Preconditions, checked (else ``inconclusive``): ``g`` is ``C^1`` (:func:`.region_sound.check_c1`),
``F(0, 0, t) = 0``, every ``fabs`` argument that depends on ``z`` is affine in ``z``, ``V_dot +
E`` is jointly affine in those ``fabs`` (no products of two of them), no ``atan2`` depends on
``z``, and every enclosure exists.

Size: over 400 lines because the branch programs, the slab quantities, the three leaf bounds
(separate, joint, corrected) and the branch and bound share the layout of the slab arrays and
the sign patterns; split apart they would pass that layout through every call.
"""

from __future__ import annotations

import heapq
import itertools
import multiprocessing
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ScenarioError
from .region_sound import (
    INCONCLUSIVE_ERRORS,
    Enclosure,
    PreconditionError,
    _rebuild,
    check_c1,
    check_reference_solution,
    cut_leaf,
    face_leaves,
    inconclusive,
    refine,
    search_frame,
)
from .system import TerminalSystem

#: Time slabs per second of reference at the start of the branch and bound.
SLABS_PER_S = 10.0
#: Leaves split per round of the branch and bound.
BATCH = 1024
#: Deepest split of a leaf.
MAX_DEPTH = 60
#: Cube half-widths for the remainder bounds, as fractions of the target radius (§10.2).
TIERS = (1.0, 0.5, 0.25)
#: Relative floating-point pad on every leaf bound (§10.4).
PAD = 1e-9
#: Radius at which the split rule weighs the cubic part (§10.5); a constant, so that the
#: tree of leaves does not depend on the target radius.
HINT_RADIUS = 1.0
#: Halvings of the bisections for the joint and corrected radii (§10.2, §10.3): a leaf's
#: radius is then at most ``S / 2^16`` below the largest its bound proves.
BISECT_STEPS = 16
#: Largest number of damping arguments that vanish at the origin (2^m branch patterns).
MAX_ZERO_ARGS = 6
#: Environment variable with the default number of worker processes (§10.5).
WORKERS_ENV = "STMPC_VERIFY_WORKERS"
#: Leaves per worker below which a round is evaluated in the calling process.
MIN_LEAVES_PER_WORKER = 128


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
    (z2, t2), G, ws, als, srcs = _rebuild(gz, "cut")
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


class _Slabs:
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


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x - PAD * np.abs(x), -np.inf)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x + PAD * np.abs(x), np.inf)


def _cr(L: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and (outward) radius of an enclosure."""
    return 0.5 * (L + U), np.nextafter(0.5 * (U - L), np.inf)


def _face_ranges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Centre, half-width, ``max |c_i|`` and the range of ``|c|^2`` of direction boxes."""
    m = 0.5 * (lo + hi)
    w = 0.5 * (hi - lo)
    cab = np.maximum(np.abs(lo), np.abs(hi))
    inside = (lo <= 0.0) & (hi >= 0.0)
    c2min = np.where(inside, 0.0, np.minimum(lo * lo, hi * hi)).sum(axis=1)
    c2max = (cab * cab).sum(axis=1)
    return m, w, cab, c2min, c2max


def _box_quad_max(g: np.ndarray, H: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Upper bound of ``max g.delta + delta^T H delta / 2`` over ``|delta_i| <= w_i``, per
    batch row (docs/sound-region.md §10.2, "separable box bound"): ``H`` is dominated by the
    diagonal ``Lam_i = H_ii + sum_(j != i) |H_ij| w_j / w_i`` (weighted Gershgorin), and the
    separable bound ``sum_i max_|x| <= w_i (g_i x + Lam_i x^2 / 2)`` is maximised in closed
    form. Never above ``|g|.w + (sum_(i != j) |H_ij| w_i w_j + sum_i (H_ii)_+ w_i^2) / 2``;
    convex and non-decreasing in ``(g, H_ii, |H_ij|)``."""
    diag = np.einsum("bii->bi", H)
    # s_i = Lam_i w_i; where w_i = 0 the coordinate adds nothing (s_i >= 0, value 0)
    s = np.einsum("bij,bj->bi", np.abs(H), w) + (diag - np.abs(diag)) * w
    ag = np.abs(g)
    inner = ag < -s            # Lam_i < 0 and the maximum of that coordinate is interior
    den = np.where(inner, -2.0 * s, 1.0)
    return np.where(inner, ag * ag * w / den, w * (ag + 0.5 * s)).sum(axis=1)


def _quad_up(Hc: np.ndarray, Hr: np.ndarray, m: np.ndarray, w: np.ndarray,
             cab: np.ndarray) -> tuple[np.ndarray, ...]:
    """Upper bound of ``c^T H c / 2`` over boxes ``m +- w``, ``H`` in ``Hc +- Hr`` (§10.2),
    its parts due to the box width and to the slab (``Hr``), which decide how a leaf is
    split (§10.5), and ``H m`` (reused by :func:`_joint_pre`)."""
    Hm = np.matmul(Hc, m[..., None])[..., 0]
    centre = np.einsum("bi,bi->b", m, Hm)
    wide = 2.0 * _box_quad_max(Hm, Hc, w)
    slab = np.einsum("bi,bi->b", cab, np.matmul(Hr, cab[..., None])[..., 0])
    return 0.5 * (centre + wide + slab), 0.5 * wide, 0.5 * slab, Hm


def _cubic_up(Tc: np.ndarray, Tr: np.ndarray, m: np.ndarray, w: np.ndarray,
              cab: np.ndarray) -> tuple[np.ndarray, ...]:
    """Upper bound of ``T[c, c, c]`` over boxes ``m +- w``, ``T`` in ``Tc +- Tr`` (§10.2), as
    :func:`_quad_up`; the last item holds ``T[m]``, ``T[m, m]``, ``T[m, m, m]``,
    ``|T|[w, w, w]`` and ``Tr[|c|, |c|, |c|]`` for :func:`_joint_pre`."""

    def form(T: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Tx = np.einsum("bijk,bk->bij", T, x)
        Txx = np.einsum("bij,bj->bi", Tx, x)
        return Tx, Txx, np.einsum("bi,bi->b", Txx, x)

    Tm, Tmm, Tmmm = form(Tc, m)
    absT = np.abs(Tc)
    _, _, www = form(absT, w)
    _, _, rrr = form(Tr, cab)
    wide = _box_quad_max(3.0 * Tmm, 6.0 * Tm, w) + www
    return Tmmm + wide + rrr, wide, rrr, (Tm, Tmm, Tmmm, www, rrr)


def _lin_range(bc: np.ndarray, br: np.ndarray, m: np.ndarray, w: np.ndarray,
               cab: np.ndarray, c2min: np.ndarray, c2max: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Range of ``beta . c / |c|`` over boxes, ``beta`` in ``bc +- br`` (rows: arguments)."""
    cen = np.einsum("bki,bi->bk", bc, m)
    rad = np.einsum("bki,bi->bk", np.abs(bc), w) + np.einsum("bki,bi->bk", br, cab)
    lo, hi = cen - rad, cen + rad
    nmin, nmax = np.sqrt(c2min)[:, None], np.sqrt(c2max)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(hi >= 0.0, hi / nmin, hi / nmax)
        dn = np.where(lo <= 0.0, lo / nmin, lo / nmax)
    return _down(dn), _up(up)


def _sign_reach(a0l: np.ndarray, a0u: np.ndarray, blo: np.ndarray, bhi: np.ndarray,
                s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the sign ``s`` of a damping argument ``a = a0 + rho beta.d`` on leaves: whether it
    is reached for some ``rho`` in ``(0, inf)``, the smallest such ``rho`` (0 when it holds
    at the origin), and whether it is the origin's sign on the whole slab (§10.3)."""
    if s > 0:
        here, slope, far = a0u > 0.0, bhi, a0u
    else:
        here, slope, far = a0l < 0.0, -blo, -a0l
    zero = (a0l == 0.0) & (a0u == 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        rho = np.where(here | zero, 0.0, np.where(slope > 0.0, -far / slope, np.inf))
    rho = np.where(np.isfinite(rho), rho, np.inf)
    reach = here | (slope > 0.0)
    natural = ((a0l > 0.0) if s > 0 else (a0u < 0.0)) | zero
    return reach, np.nextafter(rho * (1.0 - PAD), 0.0), natural


def _leaf_radii(slabs: _Slabs, leaves: list[_Leaf], r_target: float) -> None:
    """The radius each leaf proves (docs/sound-region.md §10.2, §10.3), all at once: for every
    sign pattern of the damping arguments that the leaf can reach, the branch's Taylor bound
    must be negative from the smallest radius where the pattern is reached to ``r``."""
    nb = len(leaves)
    if nb == 0:
        return
    mk = slabs.m
    si = slabs.get([(lf.t0, lf.t1) for lf in leaves])
    X = slabs.arr
    lo = np.array([lf.lo for lf in leaves])
    hi = np.array([lf.hi for lf in leaves])
    m, w, cab, c2min, c2max = _face_ranges(lo, hi)
    S_all = [float(S) for S in slabs.S]
    S0 = S_all[0]
    if mk:
        blo, bhi = _lin_range(X["bc"][si], X["br"][si], m, w, cab, c2min, c2max)
        glo, ghi = _lin_range(X["gc"][si], X["gr"][si], m, w, cab, c2min, c2max)
        gam = np.maximum(np.abs(glo), np.abs(ghi))
        G0 = X["G0"][si]
        sign_info = {s: _sign_reach(X["a0l"][si], X["a0u"][si], blo, bhi, s) for s in (-1.0, 1.0)}
    pats = []
    joints: dict[int, tuple[np.ndarray, dict[str, np.ndarray]]] = {}   # natural branches
    npat = len(slabs.patterns) if mk else 1
    QC = np.full((npat, 2, nb), np.inf)           # separate bounds (Q, C) per pattern
    t_part, w_part = np.zeros(nb), np.zeros(nb)
    for j in range(npat):
        reach = np.ones(nb, bool)
        rho_lo = np.zeros(nb)
        pen = np.zeros(nb)
        cap = np.full(nb, np.inf)      # a wrong branch that cannot be bounded (G0 != 0)
        if mk:
            for k, s in enumerate(slabs.patterns[j]):
                rk, rho_k, nat = (x[:, k] for x in sign_info[s])
                reach &= rk
                rho_lo = np.maximum(rho_lo, rho_k)
                B = np.maximum(bhi[:, k] if s > 0 else -blo[:, k], 0.0)
                # a wrong sign: linear term 2 |a0| gamma.d with |a0| <= rho B (§10.3)
                pen = pen + np.where(nat, 0.0, 2.0 * B * gam[:, k] * (1.0 + PAD))
                cap = np.where(~nat & (G0[:, k] != 0.0), np.minimum(cap, rho_k), cap)
        rows = np.nonzero(reach & (rho_lo < S0))[0]   # patterns reached below the largest S
        if rows.size == 0:
            continue
        sj = si[rows]
        mr, wr, cr, c2lo, c2hi = m[rows], w[rows], cab[rows], c2min[rows], c2max[rows]
        N, Nw, Nt, Hm = _quad_up(X["Hc"][sj, j], X["Hr"][sj, j], mr, wr, cr)
        Cn, Cw, Ct, tparts = _cubic_up(X["Tc"][sj, j], X["Tr"][sj, j], mr, wr, cr)
        Qb = np.where(N >= 0.0, N / c2lo, N / c2hi)
        lam = X["lam"][sj, j]
        Q = np.minimum(Qb, lam)
        C = np.minimum(np.where(Cn >= 0.0, Cn / c2lo ** 1.5, Cn / c2hi ** 1.5),
                       X["tfro"][sj, j])
        # floating-point pad (§10.4): relative to the size of the terms
        ssum = cr.sum(axis=1)
        scale = (np.abs(N) + 0.5 * (np.abs(X["Hc"][sj, j]).max(axis=(1, 2))
                                   + X["Hr"][sj, j].max(axis=(1, 2))) * ssum ** 2
                 + X["tmax"][sj, j] * ssum ** 3) / c2lo
        tp = Nt / c2lo + HINT_RADIUS * Ct / (6.0 * c2lo ** 1.5)
        # where the eigenvalue cap is used, only a shorter slab can lower it
        tp = np.where(lam < Qb, np.maximum(tp, X["lam_r"][sj, j]), tp)
        t_part[rows] = np.maximum(t_part[rows], tp)
        w_part[rows] = np.maximum(w_part[rows], Nw / c2lo + HINT_RADIUS * Cw / (6.0 * c2lo ** 1.5))
        cap_r = np.where(X["tfail"][sj, j], 0.0, cap[rows])
        pre = _joint_pre(X["Hc"][sj, j], X["Hr"][sj, j], X["Tc"][sj, j], X["Tr"][sj, j], mr, wr,
                         cr, c2lo, c2hi, N, Hm, tparts)
        # before the wrong-sign penalty: the corrected form uses it for the leaves on which
        # this pattern is the natural one (their penalty is 0)
        pos = np.full(nb, -1)
        pos[rows] = np.arange(rows.size)
        joints[j] = (pos, dict(pre))
        pre["c0"] = pre["c0"] + pen[rows] * pre["nhi"]     # the penalty in p, times |c|^3
        QC[j, 0, rows], QC[j, 1, rows] = Q + PAD * scale, C + PAD * scale
        pats.append((j, rows, Q + pen[rows] + PAD * scale, C + PAD * scale, rho_lo[rows], cap_r,
                     pre))
    hq: list = []       # |d^T Hess(G_w,k) d| / 2 per tier and argument (§10.3)
    for i in range(len(S_all) if mk else 0):
        hq.append([])
        for k in range(mk):
            Hwc, Hwr = X["Hwc"][si, i, k], X["Hwr"][si, i, k]
            qa = _quad_up(Hwc, Hwr, m, w, cab)[0]
            qb = _quad_up(-Hwc, Hwr, m, w, cab)[0]
            hq[i].append(np.maximum(np.maximum(qa, qb), 0.0) / c2min)
    r_best = np.zeros(nb)
    for i, S in enumerate(S_all):
        D = X["D"][si, i]
        r_tier = np.full(nb, S)
        for j, rows, Q, C, rho_lo, cap, pre in pats:
            r_j = _root(Q, C, D[rows], rho_lo, S)
            # the joint and corrected forms only where they can help: below S, and on leaves
            # that an earlier (larger) tier has not already proved past S
            todo = (r_j < S) & (r_best[rows] < S)
            if todo.any():
                sub = {k: v[todo] for k, v in pre.items()}
                r_j[todo] = np.maximum(r_j[todo], _joint_radius(sub, rho_lo[todo],
                                                                D[rows][todo], S))
            todo = (r_j < S) & (r_best[rows] < S)
            if mk and todo.any():
                r_j[todo] = np.maximum(r_j[todo], _corrected_radius(
                    slabs, j, i, rows[todo], si, QC, D, rho_lo[todo], S, sign_info, blo, bhi,
                    gam, hq, joints))
            r_j = np.minimum(r_j, cap)
            # a pattern that is not reached below S does not limit the radius
            r_j = np.where(rho_lo >= S, S, r_j)
            r_tier[rows] = np.minimum(r_tier[rows], r_j)
        r_best = np.maximum(r_best, r_tier)
    r_best = np.where(X["failed"][si], 0.0, r_best)
    for b, lf in enumerate(leaves):
        lf.r = float(min(r_best[b], r_target))
        lf.split_time = bool(t_part[b] > w_part[b])


def _corrected_radius(slabs: _Slabs, j: int, i: int, rows: np.ndarray, si: np.ndarray,
                      QC: np.ndarray, D: np.ndarray, rho_lo: np.ndarray, S: float,
                      sign_info: dict, blo: np.ndarray, bhi: np.ndarray, gam: np.ndarray,
                      hq: list, joints: dict | None = None,
                      steps: int = BISECT_STEPS) -> np.ndarray:
    """Radius of pattern ``j`` on the leaves ``rows`` by the natural branch plus the damping
    correction (docs/sound-region.md §10.3): where the arguments ``k`` of ``j`` that have the
    wrong sign keep their origin sign on the slab, ``g = g_nat + sum_k G_w,k (|a_k| -
    s_k a_k)`` with ``0 <= |a_k| - s_k a_k <= 2 (rho B_k - A_k)_+`` and ``|G_w,k(rho d)| <=
    rho Gamma_k + rho^2 Hq_k`` (``G_w,k(0) = 0``; ``hq[i][k]`` per leaf). The natural branch
    is bounded by the smaller of its separate bound and, where ``joints`` holds it, its joint
    bound (§10.2). 0 where the form does not apply."""
    X = slabs.arr
    mk = slabs.m
    sj = si[rows]
    n_r = rows.size
    flip = np.zeros(n_r, int)
    ok = np.ones(n_r, bool)
    terms = []
    for k, s in enumerate(slabs.patterns[j]):
        _, _, nat = (x[rows, k] for x in sign_info[s])
        fixed = (X["a0l"][sj, k] > 0.0) | (X["a0u"][sj, k] < 0.0)
        wrong = ~nat
        ok &= ~wrong | (fixed & (X["G0"][sj, k] == 0.0))
        flip |= np.where(wrong, 1 << (mk - 1 - k), 0)
        if not wrong.any():
            continue
        B = np.maximum(bhi[rows, k] if s > 0 else -blo[rows, k], 0.0)
        A = np.where(s > 0, -X["a0u"][sj, k], X["a0l"][sj, k])   # |a0| on the slab, at least
        A = np.maximum(A, 0.0)
        terms.append((wrong, B, A, gam[rows, k], hq[i][k][rows]))
    if not terms or not ok.any():
        return np.zeros(n_r)
    jn = j ^ flip
    Qn, Cn = QC[jn, 0, rows], QC[jn, 1, rows]
    Dr = D[rows]
    # the natural branch's joint bound, grouped by natural pattern: (selection, F)
    jparts = []
    for u in np.unique(jn) if joints else ():
        if int(u) not in joints:
            continue
        pos_u, pre_u = joints[int(u)]
        sel = (jn == u) & (pos_u[rows] >= 0)
        if sel.any():
            sub = {k: v[pos_u[rows[sel]]] for k, v in pre_u.items()}
            jparts.append((sel, _joint_sup(sub, rho_lo[sel], Dr[sel])))

    def F(r: np.ndarray) -> np.ndarray:
        def p(x: np.ndarray) -> np.ndarray:
            return Qn + Cn * x / 6.0 + Dr * x * x / 24.0
        v = np.maximum(p(rho_lo), p(r))
        for sel, F_joint in jparts:
            jm = F_joint(r[sel])
            v[sel] = np.minimum(v[sel], jm)
        with np.errstate(divide="ignore", invalid="ignore"):
            for wrong, B, A, G1, Hq in terms:
                c = 2.0 * np.maximum(B - A / r, 0.0) * (G1 + r * Hq)
                v = v + np.where(wrong, np.where(np.isnan(c), np.inf, c), 0.0) * (1.0 + PAD)
        return v

    ok_lo = ok & (F(np.maximum(rho_lo, 1e-300)) < 0.0)
    return np.where(ok_lo, _bisect_up(F, rho_lo, ok_lo, S, steps), 0.0)


def _bisect_up(F: Any, lo: np.ndarray, ok_lo: np.ndarray, S: float, steps: int) -> np.ndarray:
    """Per leaf, the largest ``r <= S`` (bisection, ``steps`` halvings) with ``F(r) < 0``,
    for ``F`` non-decreasing on ``[lo, S]`` and negative at ``lo`` where ``ok_lo``: ``S`` where
    ``F(S) < 0``, else the last ``r`` found negative (``lo`` where not ``ok_lo``)."""
    hi = np.full(lo.size, S)
    ok_hi = F(hi) < 0.0
    lo = lo.copy()
    live = ok_lo & ~ok_hi
    for _ in range(steps):
        if not live.any():
            break
        mid = 0.5 * (lo + hi)
        good = F(mid) < 0.0
        lo = np.where(live & good, mid, lo)
        hi = np.where(live & ~good, mid, hi)
    return np.where(ok_lo & ok_hi, S, lo)


def _joint_pre(Hc: np.ndarray, Hr: np.ndarray, Tc: np.ndarray, Tr: np.ndarray, m: np.ndarray,
               w: np.ndarray, cab: np.ndarray, c2min: np.ndarray, c2max: np.ndarray,
               N_up: np.ndarray, Hm: np.ndarray, tparts: tuple) -> dict[str, np.ndarray]:
    """The parts of the joint bound (docs/sound-region.md §10.2) that do not depend on
    ``rho``: the expansion of ``P(c) = |c|_min c^T M c + rho T[c, c, c] / 6`` (``M = H / 2``)
    about the box centre, a bound of ``|c|^3 p(rho)``, from the contractions ``Hm``,
    ``tparts`` of :func:`_quad_up` and :func:`_cubic_up`; ``nlo``, ``nhi`` bound ``|c|^3`` on
    the box."""
    nmin, nmax = np.sqrt(c2min), np.sqrt(c2max)
    Mm = 0.5 * Hm
    Tm, Tmm, Tmmm, www, rrr = tparts
    return {"w": w, "nlo": _down(c2min * nmin), "nhi": _up(c2max * nmax),
            "P0a": nmin * np.einsum("bi,bi->b", m, Mm), "P0b": Tmmm / 6.0,
            "ga": 2.0 * nmin[:, None] * Mm, "gb": 0.5 * Tmm,
            "Ha": nmin[:, None, None] * Hc, "Hb": Tm,
            "c3": (www + rrr) / 6.0,
            "c0": nmin * 0.5 * np.einsum("bi,bij,bj->b", cab, Hr, cab)
            + (nmax - nmin) * np.maximum(N_up, 0.0),
            "scale": nmin * np.abs(Mm).sum(axis=1) * np.abs(m).sum(axis=1)
            + (np.abs(Tc) + Tr).reshape(m.shape[0], -1).max(axis=1) * cab.sum(axis=1) ** 3}


def _joint_bound(pre: dict[str, np.ndarray], rho: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Upper bound of ``p(rho)`` on each box: the bound of ``|c|^3 p`` (convex in ``rho``)
    divided by the largest ``|c|^3`` where it is negative, by the smallest otherwise (so
    non-decreasing in that bound)."""
    g = pre["ga"] + rho[:, None] * pre["gb"]
    H = pre["Ha"] + rho[:, None, None] * pre["Hb"]
    val = (pre["P0a"] + rho * pre["P0b"] + _box_quad_max(g, H, pre["w"])
           + rho * pre["c3"] + pre["c0"] + D * rho * rho / 24.0 * pre["nhi"])
    val = _up(val + PAD * (np.abs(val) + pre["scale"] * (1.0 + rho) ** 3))
    return _up(np.where(val < 0.0, val / pre["nhi"], val / pre["nlo"]))


def _joint_sup(pre: dict[str, np.ndarray], rho_lo: np.ndarray, D: np.ndarray) -> Any:
    """``F(r)``: an upper bound of ``p`` on ``[rho_lo, r]`` over each box, the larger of the
    joint bound's values at the two ends (it is convex in ``rho``), so non-decreasing in
    ``r``."""
    lo = _joint_bound(pre, rho_lo, D)

    def F(r: np.ndarray) -> np.ndarray:
        return np.maximum(lo, _joint_bound(pre, r, D))
    return F


def _joint_radius(pre: dict[str, np.ndarray], rho_lo: np.ndarray, D: np.ndarray, S: float,
                  steps: int = BISECT_STEPS) -> np.ndarray:
    """Largest ``r <= S`` (bisection) with the joint bound negative on ``[rho_lo, r]``;
    ``rho_lo`` when it is not negative at ``rho_lo``."""
    F = _joint_sup(pre, rho_lo, D)
    return _bisect_up(F, rho_lo, F(rho_lo) < 0.0, S, steps)


def _root(Q: np.ndarray, C: np.ndarray, D: np.ndarray, rho_lo: np.ndarray, S: float
          ) -> np.ndarray:
    """Largest ``r <= S`` with ``p(rho) = Q + C rho / 6 + D rho^2 / 24 < 0`` on
    ``[rho_lo, r]`` (``r = rho_lo`` when ``p(rho_lo) >= 0``; ``p`` is convex, so the
    condition is ``p(rho_lo) < 0`` and ``p(r) < 0``)."""
    a, b = D / 24.0, C / 6.0
    with np.errstate(all="ignore"):
        p_lo = Q + b * rho_lo + a * rho_lo * rho_lo
        disc = b * b - 4.0 * a * Q
        r_quad = np.where(a > 0.0, (-b + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a),
                          np.where(b > 0.0, -Q / b, np.inf))
    r = np.where(p_lo < 0.0, np.maximum(np.minimum(r_quad * (1.0 - 1e-12), S), rho_lo), rho_lo)
    return np.where(np.isnan(r), 0.0, r)


class _Leaf:
    __slots__ = ("lo", "hi", "t0", "t1", "r", "depth", "split_time")

    def __init__(self, lo: np.ndarray, hi: np.ndarray, t0: float, t1: float,
                 depth: int) -> None:
        self.lo, self.hi, self.t0, self.t1, self.depth = lo, hi, t0, t1, depth
        self.r, self.split_time = 0.0, False


def _splittable(leaf: _Leaf, fixed: int) -> bool:
    w = leaf.hi - leaf.lo
    w[fixed] = 0.0
    return leaf.depth < MAX_DEPTH and bool(w.max() > 0.0 or leaf.t1 > leaf.t0)


def _split(leaf: _Leaf, fixed: int) -> tuple[_Leaf, _Leaf]:
    """Halve the time slab when the slab's part of the bound is the larger (§10.5), else the
    widest free direction coordinate."""
    w = leaf.hi - leaf.lo
    w[fixed] = -1.0
    j = int(np.argmax(w))
    return cut_leaf(leaf, None if (leaf.split_time and leaf.t1 > leaf.t0) or w[j] <= 0.0 else j)


def default_workers() -> int:
    """Worker processes of the Taylor branch and bound: ``$STMPC_VERIFY_WORKERS`` (default 1).

    Returns
    -------
    int

    Raises
    ------
    ScenarioError
        The variable is not an integer >= 1.
    """
    raw = os.environ.get(WORKERS_ENV, "1").strip() or "1"
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ScenarioError(WORKERS_ENV, f"must be an integer >= 1, got {raw!r}")
    return n


#: The slab cache of this worker process (set by :func:`_init_worker` in each forked worker).
_WORKER_SLABS: _Slabs | None = None


def _init_worker(slabs: _Slabs) -> None:
    """Worker start: the parent's slab cache (inherited through the fork, not pickled); no
    floating-point warnings (a child must not write to a stream whose lock it inherited)."""
    global _WORKER_SLABS
    _WORKER_SLABS = slabs
    np.seterr(all="ignore")
    warnings.simplefilter("ignore")


def _worker_radii(args: tuple) -> tuple[np.ndarray, np.ndarray]:
    lo, hi, t0, t1, r_target = args
    leaves = [_Leaf(a, b, c, d, 0) for a, b, c, d in zip(lo, hi, t0, t1, strict=True)]
    _leaf_radii(_WORKER_SLABS, leaves, r_target)
    return (np.array([lf.r for lf in leaves]), np.array([lf.split_time for lf in leaves]))


def usable_workers(workers: int) -> int:
    """``workers`` capped at the machine's cores, and 1 where this process cannot fork
    children (no ``fork`` start method, or a daemonic process such as a pool worker).

    Parameters
    ----------
    workers : int
        Requested count (>= 1).

    Returns
    -------
    int
    """
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return 1
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(int(workers), os.cpu_count() or 1))


class _Radii:
    """The leaf evaluation of a round (§10.5), in this process or on ``workers`` forked
    processes. A leaf's radius is a function of the leaf alone (each row of the batched
    arithmetic is computed on its own), so the result is the same for every number of
    workers; the workers keep their own slab caches. ``used`` is the number of processes
    that evaluated rounds (1 until the pool starts); ``keys`` the slabs of every leaf
    evaluated."""

    def __init__(self, slabs: _Slabs, r_target: float, workers: int) -> None:
        self.slabs, self.r_target = slabs, r_target
        self.workers = usable_workers(workers)
        self.pool: Any = None
        self.used = 1
        self.keys: set[tuple[float, float]] = set()

    def serial(self, leaves: list[_Leaf]) -> None:
        """Evaluate ``leaves`` in this process."""
        self.keys.update((lf.t0, lf.t1) for lf in leaves)
        _leaf_radii(self.slabs, leaves, self.r_target)

    def __call__(self, leaves: list[_Leaf]) -> None:
        if self.workers == 1 or len(leaves) < self.workers * MIN_LEAVES_PER_WORKER:
            self.serial(leaves)
            return
        self.keys.update((lf.t0, lf.t1) for lf in leaves)
        if self.pool is None:
            self.pool = ProcessPoolExecutor(self.workers,
                                            mp_context=multiprocessing.get_context("fork"),
                                            initializer=_init_worker, initargs=(self.slabs,))
            self.used = self.workers
        parts = [list(range(k, len(leaves), self.workers)) for k in range(self.workers)]
        args = [(np.array([leaves[i].lo for i in ix]), np.array([leaves[i].hi for i in ix]),
                 [leaves[i].t0 for i in ix], [leaves[i].t1 for i in ix], self.r_target)
                for ix in parts]
        # a worker that dies raises BrokenProcessPool here (an internal error, never a verdict)
        for ix, (r, split_time) in zip(parts, self.pool.map(_worker_radii, args), strict=True):
            for i, ri, si in zip(ix, r, split_time, strict=True):
                leaves[i].r, leaves[i].split_time = float(ri), bool(si)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def taylor_radius(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r_target: float, *,
                  slabs: int | None = None, max_evals: int = 10_000_000,
                  time_budget: float = 60.0, batch: int = BATCH,
                  workers: int | None = None) -> dict[str, Any]:
    """Largest radius ``<= r_target`` on which ``V_dot + E <= 0`` is proved by the origin
    Taylor bound of the smooth branches (sound level; docs/sound-region.md §10).

    Parameters
    ----------
    system : TerminalSystem
        Error dynamics in the design frame.
    P, K : numpy.ndarray
        Terminal weight (positive definite) and gain of ``kappa = -K e``.
    r_target : float
        The radius to prove (e.g. the worst-case-search radius); the remainder bounds are
        taken on cubes of half-width ``TIERS * r_target``.
    slabs : int, optional
        Initial time slabs (default :data:`SLABS_PER_S` per second; 1 if time-invariant).
    max_evals : int
        Budget of leaf evaluations (deterministic).
    time_budget : float
        Wall-clock cap in seconds.
    batch : int
        Leaves split per round.
    workers : int, optional
        Processes that evaluate the leaves of a round (forked; default
        :func:`default_workers`; capped by :func:`usable_workers`). With a leaf budget that
        stops the search before ``time_budget`` does, the result does not depend on it
        (§10.5); a search stopped by the clock evaluates more leaves with more workers.

    Returns
    -------
    dict
        ``verdict`` (``holds`` at ``r_target``, ``fails-test``: only ``r`` proved, or
        ``inconclusive`` with ``reason``), ``r``, ``leaves``, ``evals``, ``slabs_evaluated``,
        the limiting leaf, ``stopped`` and ``time``.
    """
    tic = time.perf_counter()
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    P, W, slabs = search_frame(system, P, slabs, SLABS_PER_S)
    nx = system.nx
    t0, t1 = system.t_range
    out: dict[str, Any] = {"level": "sound", "r_target": float(r_target), "slabs": int(slabs),
                           "method": "origin Taylor bound of the smooth branches (order 4 "
                                     "remainder, damping corrections), branch and bound over "
                                     "cube-face direction boxes and time slabs "
                                     "(docs/sound-region.md §10)"}
    try:
        check_reference_solution(system)
        progs = branch_programs(system, P, K, W)
        sl = _Slabs(progs, nx, np.array(TIERS) * float(r_target))
        edges = np.linspace(t0, t1, slabs + 1)
        init = face_leaves(nx, edges, _Leaf)
        radii = _Radii(sl, r_target, workers)
        radii.serial([lf for _, lf in init])
        evals = len(init)
        heap = [(lf.r, k, i, lf) for k, (i, lf) in enumerate(init)]
        heapq.heapify(heap)
        uid = len(heap)
        try:
            evals, _, stopped = refine(heap, uid, r_target, batch, _splittable, _split, radii,
                                       evals, max_evals, time_budget, tic)
        finally:
            radii.close()
        out["stopped"] = stopped or "target proved"
        out["workers"] = radii.used
    except INCONCLUSIVE_ERRORS as exc:
        return inconclusive(out, exc, tic)
    r_worst, _, face, worst = heap[0]
    out.update(r=float(r_worst), holds=bool(r_worst >= r_target),
               verdict="holds" if r_worst >= r_target else "fails-test",
               leaves=len(heap), evals=evals, slabs_evaluated=len(radii.keys),
               limiting={"face": int(face), "c_lo": worst.lo.tolist(), "c_hi": worst.hi.tolist(),
                         "t": [worst.t0, worst.t1], "depth": worst.depth},
               time=time.perf_counter() - tic)
    return out
