"""The leaf bounds of the ray-wise sound level (docs/sound-region.md §3, §4, §6): the
quadratic part on a time slab, the order-3 and order-2 radii of a leaf (a box of cube-face
directions times a time slab) in batches, and the split of a leaf."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.bnb import cut_leaf
from stmpc_verify.offline.sound.enclosure import Enclosure, as_enclosure

#: Half-width (relative to the radius) of the box around ``e = 0`` on which the Hessian of the
#: quadratic part is enclosed (docs/sound-region.md §3).
ZERO_BOX = 1e-9


#: Deepest split of a leaf.
MAX_DEPTH = 40


#: Extra enclosures per leaf that search the range ``S`` of the leaf (§4).
SHRINK_PASSES = 4


#: Boxes per call of the batched interval evaluator.
CHUNK = 2048


def tensor_bound(tprog: Any, n: int, S: float, t0: float,
                 t1: float) -> float:
    """Frobenius norm of the third-derivative tensor enclosed on the cube ``|z_i| <= S`` (which
    holds the ball of radius ``S``) times the slab: a bound of ``|h'''|`` on every ray (§4)."""
    (L, U), = tprog([-S * np.ones(n), np.array([t0])], [S * np.ones(n), np.array([t1])])
    A = np.maximum(np.abs(L), np.abs(U))
    val = float(np.sqrt(np.sum(A * A)))
    return val * (1.0 + 1e-12) if np.isfinite(val) else float("inf")


def quadratic_bound(hprog: Any, W: np.ndarray, t0: float, t1: float,
                    delta: float) -> float:
    """Upper bound ``lambda`` of ``c^T M(t) c / ||c||^2`` over the slab, ``M = W^T H W / 2``
    with ``H`` enclosed on ``|e_i| <= delta`` (docs/sound-region.md §3)."""
    nx = W.shape[0]
    (L, U), = hprog([-delta * np.ones(nx), np.array([t0])], [delta * np.ones(nx), np.array([t1])])
    if not (np.all(np.isfinite(L)) and np.all(np.isfinite(U))):
        return float("inf")
    C, D = 0.5 * (L + U), 0.5 * (U - L)
    Mc = 0.5 * (W.T @ (0.5 * (C + C.T)) @ W)
    Md = 0.5 * (np.abs(W).T @ np.maximum(D, D.T) @ np.abs(W))
    pad = 1e-12 * (np.abs(Mc).sum() + np.abs(Md).sum()) + 1e-300
    return float(np.linalg.eigvalsh(Mc).max() + np.linalg.norm(Md, 2) + pad)


def quadratic_bound_adaptive(hprog: Any, W: np.ndarray, t0: float,
                             t1: float, delta: float, *, rel: float = 0.2,
                             depth: int = 6) -> float:
    """:func:`quadratic_bound` on a partition of ``[t0, t1]`` refined until each piece's bound is
    within ``rel`` of its value at the piece's midpoint (docs/sound-region.md §3)."""
    stack = [(t0, t1, 0)]
    worst = -np.inf
    while stack:
        a, b, d = stack.pop()
        lam = quadratic_bound(hprog, W, a, b, delta)
        mid = quadratic_bound(hprog, W, 0.5 * (a + b), 0.5 * (a + b), delta)
        if d >= depth or lam <= mid + rel * abs(mid) or b <= a:
            worst = max(worst, lam)
        else:
            m = 0.5 * (a + b)
            stack += [(a, m, d + 1), (m, b, d + 1)]
    return float(worst)


class _Leaf:
    __slots__ = ("lo", "hi", "t0", "t1", "r", "how", "depth", "hint")

    def __init__(self, lo: np.ndarray, hi: np.ndarray, t0: float, t1: float,
                 depth: int) -> None:
        self.lo, self.hi, self.t0, self.t1, self.depth = lo, hi, t0, t1, depth
        self.r, self.how = 0.0, "none"
        self.hint: int | None = None   # a fabs whose slope sign the leaf does not fix

    def __lt__(self, other: _Leaf) -> bool:
        return self.r < other.r


def _order3(lam: float, C: float, jumps: tuple[float, float], S: float) -> float:
    """Largest ``rho <= S`` with ``rho^2 lam + rho^3 C / 6 (+ rho^2 J / 2 past the first
    crossing)`` negative on ``(0, rho]`` (docs/sound-region.md §4)."""

    def root(a: float) -> float:
        if a >= 0.0:
            return 0.0
        return S if C <= 0.0 else min(S, -6.0 * a / C)

    s_cross, J = jumps
    r0 = root(lam)
    if r0 <= s_cross:
        return r0
    return max(s_cross, root(lam + 0.5 * J))


def _splittable(leaf: _Leaf, fixed: int) -> bool:
    w = leaf.hi - leaf.lo
    w[fixed] = 0.0
    return bool(w.max() > 0.0 or leaf.t1 > leaf.t0)


def _sign_split(f: ca.Function, leaf: _Leaf, fixed: int) -> tuple[int, float] | None:
    """Coordinate and point that fix the sign of the slope of the hinted ``fabs`` argument
    (docs/sound-region.md §6): the free coordinate along which the slope at the box centre
    changes most, cut where the (linearly interpolated) slope vanishes."""
    k = leaf.hint
    mid, tm = 0.5 * (leaf.lo + leaf.hi), 0.5 * (leaf.t0 + leaf.t1)
    best, out = 0.0, None
    for j in range(mid.size):
        if j == fixed or leaf.hi[j] <= leaf.lo[j]:
            continue
        ends = []
        for v in (leaf.lo[j], leaf.hi[j]):
            c = mid.copy()
            c[j] = v
            ends.append(float(np.array(f(0.0, c, tm)[5]).ravel()[k]))
        d = abs(ends[1] - ends[0])
        if d > best:
            w = leaf.hi[j] - leaf.lo[j]
            frac = ends[0] / (ends[0] - ends[1]) if ends[0] != ends[1] else 0.5
            best, out = d, (j, leaf.lo[j] + w * float(np.clip(frac, 0.1, 0.9)))
    return out


def _split(leaf: _Leaf, fixed: int, t_scale: float,
           f: ca.Function | None = None) -> tuple[_Leaf, _Leaf]:
    """Halve the widest of the free ``c`` coordinates and the (scaled) time slab, or, when a
    damping slope's sign is not fixed on the leaf, cut where it changes sign (§6)."""
    cut = _sign_split(f, leaf, fixed) if f is not None and leaf.hint is not None else None
    if cut is not None:
        return cut_leaf(leaf, *cut)
    w = leaf.hi - leaf.lo
    w[fixed] = -1.0
    j = int(np.argmax(w))
    return cut_leaf(leaf, None if (leaf.t1 - leaf.t0) / t_scale > w[j] else j)


def _crossing_jumps_batch(enc: Enclosure, leaves: list[_Leaf], S: np.ndarray, zero: list,
                          outs: list, rows: np.ndarray) -> list:
    """Per leaf ``(first, J)``: the smallest ``s`` at which a ``fabs`` argument can change sign
    on the leaf with a nonzero jump of ``h''``, and the sum of the largest such jumps; ``None``
    if a ray may cross twice (docs/sound-region.md §4). ``zero`` holds the enclosures at
    ``s = 0``. Only the leaves of ``rows`` are analysed (the others get ``None``); the jumps of
    all leaves are enclosed in one batch (§6.1)."""
    m = len(leaves)
    res: list = [None] * m
    if rows.size == 0:
        return res
    if outs[4][0].reshape(m, -1).shape[1] == 1:       # no fabs: no jumps
        for r in rows:
            res[r] = (float(S[r]), 0.0)
        return res

    def part(k: int, j: int) -> np.ndarray:
        return outs[k][j].reshape(m, -1)[rows, :-1]
    al, au, dl, du, ddl, ddu = (part(k, j) for k in (4, 5, 6) for j in (0, 1))
    def zpart(k: int, j: int) -> np.ndarray:
        return zero[k][j].reshape(m, -1)[rows, :-1]
    a0l, a0u = zpart(4, 0), zpart(4, 1)
    Sr = S[rows][:, None]
    need = (al <= 0.0) & (au >= 0.0) & ~((dl == 0) & (du == 0) & (ddl == 0) & (ddu == 0))
    affine = (ddl == 0.0) & (ddu == 0.0)
    zero = (a0l == 0.0) & (a0u == 0.0) & affine
    mono = (dl > 0.0) | (du < 0.0)
    with np.errstate(all="ignore"):
        q = np.stack([-a0l / dl, -a0l / du, -a0u / dl, -a0u / du])
    q = np.where(mono[None], q, 0.0)
    s_lo = np.where(zero | ~mono, 0.0, np.maximum(0.0, q.min(axis=0) * (1 - 1e-12) - 1e-300))
    s_hi = np.where(zero, 0.0, np.where(mono, np.minimum(Sr, q.max(axis=0) * (1 + 1e-12)), Sr))
    empty = ~zero & mono & (s_lo > s_hi)
    nonmono = need & ~zero & ~mono & ~affine
    bad_leaf = nonmono.any(axis=1)
    todo = need & ~empty & ~bad_leaf[:, None]
    ri, ki = np.nonzero(todo)
    jl = np.zeros(todo.shape)
    ju = np.zeros(todo.shape)
    if ri.size:
        lv = [leaves[rows[r]] for r in ri]
        o, _, _ = enc([s_lo[ri, ki][:, None], np.array([lf.lo for lf in lv]),
                       np.array([[lf.t0] for lf in lv])],
                      [s_hi[ri, ki][:, None], np.array([lf.hi for lf in lv]),
                       np.array([[lf.t1] for lf in lv])])
        ar = np.arange(ri.size)
        # both forms enclose the jump at every crossing in the box: intersect (§4.1)
        gl, gu = o[3][0].reshape(ri.size, -1)[ar, ki], o[3][1].reshape(ri.size, -1)[ar, ki]
        cl, cu = o[7][0].reshape(ri.size, -1)[ar, ki], o[7][1].reshape(ri.size, -1)[ar, ki]
        lo_, hi_ = np.maximum(gl, cl), np.minimum(gu, cu)
        empty = ~(lo_ <= hi_)
        jl[ri, ki] = np.where(empty, cl, lo_)
        ju[ri, ki] = np.where(empty, cu, hi_)
    # h'' steps by +J_k where a_k increases through 0 and by -J_k where it decreases
    jk = np.where(dl > 0.0, np.maximum(0.0, ju),
                  np.where(du < 0.0, np.maximum(0.0, -jl), np.maximum(np.abs(jl), np.abs(ju))))
    jk = np.where(todo, jk, 0.0)
    pos = jk > 0.0
    total = jk.sum(axis=1)
    first = np.where(pos, s_lo, np.inf).min(axis=1)
    for r in range(rows.size):
        if bad_leaf[r]:
            continue
        leaf = leaves[rows[r]]
        hk = np.nonzero(pos[r] & ~mono[r])[0]
        if hk.size:
            leaf.hint = int(hk[-1])
        res[rows[r]] = (float(min(S[rows[r]], first[r])), float(total[r]))
    return res


def _evaluate_batch(enc: Enclosure, lams: np.ndarray, leaves: list[_Leaf], r_target: float,
                    tensor: Any = None) -> None:
    """The radius each leaf certifies (docs/sound-region.md §4, §6.1), all leaves at once:
    order 3 with the quadratic part bounded by ``lams`` and the jumps of ``h''``, or order 2.
    ``tensor(S, t0, t1)`` (arrays), when given, is a direction-free bound of the third
    derivative on the ball of radius ``S`` (§4). Each leaf searches its own ``S`` (§4)."""
    n = len(leaves)
    if n == 0:
        return
    LO = np.array([lf.lo for lf in leaves])
    HI = np.array([lf.hi for lf in leaves])
    T0 = np.array([[lf.t0] for lf in leaves])
    T1 = np.array([[lf.t1] for lf in leaves])
    z = np.zeros((n, 1))
    zo, _, zfail = enc([z, LO, T0], [z, HI, T1])
    S = np.full(n, float(r_target))
    best = np.zeros(n)
    how = ["none"] * n
    bad = np.full(n, np.inf)
    active = np.arange(n)
    for _ in range(SHRINK_PASSES + 1):
        if active.size == 0:
            break
        sub = [leaves[i] for i in active]
        m = active.size
        outs, cont, failed = enc([np.zeros((m, 1)), LO[active], T0[active]],
                                 [S[active][:, None], HI[active], T1[active]])
        failed = failed | zfail[active]
        g_ok = cont[0].reshape(m, -1).all(axis=1) & ~failed
        h2max = outs[1][1].reshape(m, -1).max(axis=1)
        C3 = np.maximum(outs[2][1].reshape(m, -1).max(axis=1), 0.0)
        if tensor is not None:
            C3 = np.minimum(C3, tensor(S[active], T0[active, 0], T1[active, 0]))
        rows = np.nonzero(g_ok & ~(h2max <= 0.0))[0]
        jumps = _crossing_jumps_batch(enc, sub, S[active], [(L[active], U[active])
                                                            for L, U in zo], outs, rows)
        nxt = []
        for r, i in enumerate(active):
            s_ok = 0.0
            if failed[r]:
                h = "enclosure-failed"
            elif not g_ok[r]:
                h = "g-may-jump"      # atan2 on its cut: no bound (§5)
            elif h2max[r] <= 0.0:
                s_ok, h = float(S[i]), "order-2"
            elif jumps[r] is None:
                h = "non-monotone-crossing"
            else:
                s_ok, h = _order3(float(lams[i]), float(C3[r]), jumps[r], float(S[i])), "order-3"
            if s_ok > best[i]:
                best[i], how[i] = s_ok, h
            elif best[i] == 0.0:
                how[i] = h
            if s_ok < S[i]:
                bad[i] = min(bad[i], S[i])
            if bad[i] == np.inf or bad[i] <= best[i] * (1.0 + 1e-2):
                continue
            # every S gives a valid radius; the enclosures shrink with S: try between the best
            # proved radius and the smallest S that failed (a geometric search)
            S[i] = float(np.sqrt(max(best[i], 1e-3 * bad[i]) * bad[i]))
            nxt.append(i)
        active = np.array(nxt, int)
    for i, lf in enumerate(leaves):
        lf.r, lf.how = min(float(best[i]), float(r_target)), how[i]


def _evaluate(prog: Any, lam: float, leaf: _Leaf, r_target: float, tensor: Any = None) -> None:
    """:func:`_evaluate_batch` for one leaf; ``prog`` is an :class:`Enclosure` or an
    :class:`stmpc_verify.offline.sound.interval_mp.IntervalProgram` (the mpmath reference) of
    :func:`ray_function`, ``tensor(S, t0, t1)`` a scalar bound (§4)."""
    tb = None
    if tensor is not None:
        def tb(S, a, b):  # noqa: ANN001,ANN202
            return np.array([tensor(float(s), float(x), float(y)) for s, x, y in zip(S, a, b,
                                                                                    strict=True)])
    _evaluate_batch(as_enclosure(prog), np.array([lam]), [leaf], r_target, tb)


def _tensor_batch(tenc: Enclosure, n: int) -> Any:
    """Batched, cached direction-free bound of ``|h'''|`` (docs/sound-region.md §4, §6.1):
    ``S`` is rounded *up* to the grid ``2^(k/8)`` (a larger cube still holds the ball), so
    leaves of one slab share one enclosure."""
    cache: dict[tuple[float, float, float], float] = {}

    def up(s: float) -> float:
        k = int(np.ceil(8.0 * np.log2(s)))
        g = 2.0 ** (k / 8.0)
        return g if g >= s else 2.0 ** ((k + 1) / 8.0)

    def tensor(S: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        keys = [(up(float(s)), float(x), float(y)) for s, x, y in zip(S, a, b, strict=True)]
        miss = sorted({k for k in keys if k not in cache})
        for j in range(0, len(miss), CHUNK):
            part = miss[j:j + CHUNK]
            sg = np.array([[k[0]] for k in part])
            (L, U), = tenc([-sg * np.ones((1, n)), np.array([[k[1]] for k in part])],
                           [sg * np.ones((1, n)), np.array([[k[2]] for k in part])])[0]
            A = np.maximum(np.abs(L), np.abs(U)).reshape(len(part), -1)
            val = np.sqrt(np.sum(A * A, axis=1)) * (1.0 + 1e-12)
            for k, v in zip(part, val, strict=True):
                cache[k] = float(v) if np.isfinite(v) else float("inf")
        return np.array([cache[k] for k in keys])

    return tensor


def _quad_batch(L: np.ndarray, U: np.ndarray, W: np.ndarray) -> np.ndarray:
    """:func:`quadratic_bound` from Hessian enclosures ``(L, U)`` of shape ``(m, n, n)``."""
    ok = np.isfinite(L).all(axis=(1, 2)) & np.isfinite(U).all(axis=(1, 2))
    L, U = np.where(ok[:, None, None], L, 0.0), np.where(ok[:, None, None], U, 0.0)
    C, D = 0.5 * (L + U), 0.5 * (U - L)
    Mc = 0.5 * (W.T @ (0.5 * (C + np.swapaxes(C, 1, 2))) @ W)
    Md = 0.5 * (np.abs(W).T @ np.maximum(D, np.swapaxes(D, 1, 2)) @ np.abs(W))
    pad = 1e-12 * (np.abs(Mc).sum(axis=(1, 2)) + np.abs(Md).sum(axis=(1, 2))) + 1e-300
    lam = np.linalg.eigvalsh(Mc).max(axis=1) + np.linalg.norm(Md, 2, axis=(1, 2)) + pad
    return np.where(ok, lam, np.inf)


def quadratic_bounds_batch(henc: Enclosure, W: np.ndarray, slabs: list[tuple[float, float]],
                           delta: float, *, rel: float = 0.2, depth: int = 6) -> list[float]:
    """:func:`quadratic_bound_adaptive` for many slabs at once: every level of the adaptive
    partition of all slabs is enclosed in one batch (docs/sound-region.md §3, §6.1)."""
    n = W.shape[0]
    worst = [-np.inf] * len(slabs)
    pieces = [(k, a, b, 0) for k, (a, b) in enumerate(slabs)]
    while pieces:
        ta = np.array([p[1] for p in pieces] + [0.5 * (p[1] + p[2]) for p in pieces])
        tb = np.array([p[2] for p in pieces] + [0.5 * (p[1] + p[2]) for p in pieces])
        m = ta.size
        (L, U), = henc([-delta * np.ones((m, n)), ta[:, None]],
                       [delta * np.ones((m, n)), tb[:, None]])[0]
        q = _quad_batch(L, U, W)
        lam, mid = q[:m // 2], q[m // 2:]
        nxt = []
        for (k, a, b, d), lv, mv in zip(pieces, lam, mid, strict=True):
            if d >= depth or lv <= mv + rel * abs(mv) or b <= a:
                worst[k] = max(worst[k], float(lv))
            else:
                c = 0.5 * (a + b)
                nxt += [(k, a, c, d + 1), (k, c, b, d + 1)]
        pieces = nxt
    return worst


def _evaluate_chunks(enc: Enclosure, lam_of: Any, leaves: list[_Leaf], r_target: float,
                     tensor: Any) -> None:
    lam_of([(lf.t0, lf.t1) for lf in leaves])
    for j in range(0, len(leaves), CHUNK):
        part = leaves[j:j + CHUNK]
        _evaluate_batch(enc, np.array([lam_of(lf) for lf in part]), part, r_target, tensor)
