"""The leaf bounds of the origin Taylor bound (docs/sound-region.md §10.2-§10.5): on a box of
cube-face directions times a time slab, the separate, joint and corrected radii that the
quadratic, cubic and quartic terms prove, and the split of a leaf."""

from __future__ import annotations

from typing import Any

import numpy as np

from stmpc_verify.offline.sound.bnb import cut_leaf
from stmpc_verify.offline.terminal.taylor_programs import PAD, Slabs, _down, _up

#: Deepest split of a leaf.
MAX_DEPTH = 60




#: Radius at which the split rule weighs the cubic part (§10.5); a constant, so that the
#: tree of leaves does not depend on the target radius.
HINT_RADIUS = 1.0


#: Halvings of the bisections for the joint and corrected radii (§10.2, §10.3): a leaf's
#: radius is then at most ``S / 2^16`` below the largest its bound proves.
BISECT_STEPS = 16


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


def leaf_radii(slabs: Slabs, leaves: list[Leaf], r_target: float) -> None:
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


def _corrected_radius(slabs: Slabs, j: int, i: int, rows: np.ndarray, si: np.ndarray,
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


class Leaf:
    __slots__ = ("lo", "hi", "t0", "t1", "r", "depth", "split_time")

    def __init__(self, lo: np.ndarray, hi: np.ndarray, t0: float, t1: float,
                 depth: int) -> None:
        self.lo, self.hi, self.t0, self.t1, self.depth = lo, hi, t0, t1, depth
        self.r, self.split_time = 0.0, False


def splittable(leaf: Leaf, fixed: int) -> bool:
    w = leaf.hi - leaf.lo
    w[fixed] = 0.0
    return leaf.depth < MAX_DEPTH and bool(w.max() > 0.0 or leaf.t1 > leaf.t0)


def split(leaf: Leaf, fixed: int) -> tuple[Leaf, Leaf]:
    """Halve the time slab when the slab's part of the bound is the larger (§10.5), else the
    widest free direction coordinate."""
    w = leaf.hi - leaf.lo
    w[fixed] = -1.0
    j = int(np.argmax(w))
    return cut_leaf(leaf, None if (leaf.split_time and leaf.t1 > leaf.t0) or w[j] <= 0.0 else j)
