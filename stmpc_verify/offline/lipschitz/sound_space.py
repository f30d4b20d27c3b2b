"""The leaf space of the sound Lipschitz bounds (docs/math.md §6; docs/sound-bounds.md §2-§5,
§7): the parameter box ``[t] x [z] x [u]`` of the operating set, the norm bounds of a leaf by
either evaluator, its attained values, the initial grid and the split rules that the branch and
bound of :mod:`.sound` refines."""

from __future__ import annotations

import itertools

import numpy as np

from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.lipschitz.centred import (
    VERTEX_DIMS,
    CentredMatrix,
    VectorReference,
    centred_bounds,
)
from stmpc_verify.offline.lipschitz.kinks import KinkBranches
from stmpc_verify.offline.lipschitz.norms import (
    QUANTITIES,
    Weighting,
    interval_bounds,
    point_values,
)
from stmpc_verify.offline.lipschitz.sets import MatrixFunction, OperatingSet, ReferenceEnclosure
from stmpc_verify.offline.sound.errors import IntervalDomainError

#: Evaluators: ``"centred"`` (numpy, vectorised, centred forms of docs/sound-bounds.md §2-§3
#: intersected with the natural ones) and ``"mpmath"`` (the reference: natural enclosures by
#: :mod:`mpmath.iv`, one box at a time).
EVALUATORS = ("centred", "mpmath")


#: The centred evaluator probes every axis before splitting a box wider than this fraction
#: of the set on some axis (large boxes, where the natural bound often wins); smaller boxes
#: are split along the axis with the largest split score (docs/sound-bounds.md §5).
CENTRED_PROBE = 0.6


#: Initial time slices of the centred evaluator (at least ``subdivisions``).
INITIAL_SLICES_CENTRED = 16


#: Local searches for attained values (centred evaluator, over the set): starts (the live
#: boxes with the largest bounds; docs/sound-bounds.md §7.4).
LOCAL_STARTS = 8


#: Rounds of the compass search of each start.
LOCAL_ITERS = 40


#: The local search, and the tolerance halving, run only for budgets of at least this many
#: boxes (the search costs about 2 % of the time of a 5000-box bound, a large share of a small
#: quick one).
LOCAL_MIN_BOXES = 1000


class _Space:
    """Axes of the parameter box and the leaf evaluator."""

    def __init__(self, problem: Problem, mf: MatrixFunction, oset: OperatingSet,
                 wt: Weighting, along: bool, evaluator: str = "mpmath",
                 vertex_dims: int = VERTEX_DIMS, kinks: bool = False) -> None:
        self.p, self.mf, self.oset, self.wt, self.along = problem, mf, oset, wt, along
        self.evaluator, self.vertex_dims = evaluator, vertex_dims
        self.quantities: tuple[str, ...] = QUANTITIES
        nx, nu = problem.model.nx, problem.model.nu
        self.nx, self.nu = nx, nu
        self.lo0 = np.concatenate([[oset.t_range[0]], oset.z_lower, oset.u_lower])
        self.hi0 = np.concatenate([[oset.t_range[1]], oset.z_upper, oset.u_upper])
        if along:
            self.axes = [0]
        else:
            self.axes = ([0] if mf.time_dependent else []) + [1 + i for i in mf.z_dims] \
                + [1 + nx + i for i in mf.u_dims]
        need_u = bool(mf.ud_dims or (along and mf.u_dims))
        self.enc = ReferenceEnclosure(problem, need_u=need_u)
        if evaluator == "centred":
            key = ("centred-matrix", mf.kind, mf.frame)  # owned by the problem: built once
            cm = problem._cache.get(key)
            if cm is None:
                cm = problem._cache[key] = CentredMatrix.from_matrix_function(mf)
            self.cm = cm
            self.kb = None
            self.kink_targets: dict[str, float] = {}
            if kinks:  # the smooth branches of |.| (docs/sound-bounds.md §7), built once
                key = ("kink-branches", mf.kind, mf.frame)
                kb = problem._cache.get(key)
                if kb is None:
                    kb = problem._cache[key] = KinkBranches.from_matrix_function(mf)
                self.kb = kb if kb.enabled else None
            self.vref = VectorReference(problem, need_u)
        zspan = oset.z_upper - oset.z_lower
        self.zspan = np.where(zspan > 0, zspan, 1.0)
        self.failed = 0
        self.max_boxes = 0  # set by sound_bounds (the local search depends on the budget)

    def axis_name(self, a: int) -> str:
        if a == 0:
            return "t"
        if a <= self.nx:
            return f"z[{self.p.model.state_names[a - 1]}]"
        return f"u[{self.p.model.input_names[a - 1 - self.nx]}]"

    def _leaf_inputs(self, lo: np.ndarray, hi: np.ndarray
                     ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        nx = self.nx
        xl, xh, udl, udh = self.enc(float(lo[0]), float(hi[0]))
        if self.along:
            if self.oset.kind == "reference-box":
                zl = zh = np.zeros(nx)
            else:
                zl, zh = xl, xh
            ul, uh = udl, udh
        else:
            zl, zh = lo[1:1 + nx], hi[1:1 + nx]
            ul, uh = lo[1 + nx:], hi[1 + nx:]
        return [zl, ul, xl, udl], [zh, uh, xh, udh]

    def enclose(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Natural interval enclosure ``[Al, Ah]`` of ``A`` on the leaf (the ``"mpmath"``
        reference evaluator)."""
        from stmpc_verify.offline.sound.interval_mp import interval_eval

        L, H = self._leaf_inputs(lo, hi)
        (Al, Ah), = interval_eval(self.mf.fun, L, H)
        return Al, Ah

    def bounds(self, LO: np.ndarray, HI: np.ndarray) -> tuple[dict[str, np.ndarray],
                                                               np.ndarray]:
        """Natural-enclosure norm bounds per leaf and the time-axis split score (motion of the
        reference on the slice relative to the set's width in each component ``A`` depends
        on)."""
        if self.evaluator == "centred":
            return self._bounds_vector(LO, HI)
        n = LO.shape[0]
        Al = np.empty((n, self.nx, self.nx))
        Ah = np.empty((n, self.nx, self.nx))
        tscore = np.zeros(n)
        for k in range(n):
            tscore[k] = _time_score(self, float(LO[k, 0]), float(HI[k, 0]))
            try:
                Al[k], Ah[k] = self.enclose(LO[k], HI[k])
            except IntervalDomainError:
                self.failed += 1
                Al[k], Ah[k] = -np.inf, np.inf
            bad = np.isnan(Al[k]) | np.isnan(Ah[k])
            Al[k][bad], Ah[k][bad] = -np.inf, np.inf
        return interval_bounds(Al, Ah, self.wt), tscore

    def _bounds_vector(self, LO: np.ndarray, HI: np.ndarray
                       ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """:meth:`bounds` by the vectorised centred forms (docs/sound-bounds.md §2-§4)."""
        nx = self.nx
        xl, xh, udl, udh = self.vref(LO[:, 0], HI[:, 0])
        if self.along:
            if self.oset.kind == "reference-box":
                zl = zh = np.zeros_like(xl)
            else:
                zl, zh = xl, xh
            ul, uh = udl, udh
        else:
            zl, zh = LO[:, 1:1 + nx], HI[:, 1:1 + nx]
            ul, uh = LO[:, 1 + nx:], HI[:, 1 + nx:]
        enc = self.cm.enclose([zl, ul, xl, udl], [zh, uh, xh, udh])
        self.failed += int(np.sum(enc["failed"]))
        b, vscore = centred_bounds(enc, self.wt, self.quantities, self.vertex_dims)
        if self.kb is not None:
            # boxes across a kink: max over the smooth branches, each with its second-order
            # remainder; both bounds are sound, the smaller is kept (docs/sound-bounds.md §7)
            usable = np.all(enc["cont"], axis=(1, 2)) & ~enc["failed"]
            # boxes already below every refined quantity's target need no tighter bound
            need = np.zeros(LO.shape[0], bool)
            for q, thr in self.kink_targets.items():
                need |= b[q] > thr
            usable &= need if self.kink_targets else True
            kbnd, kscore, _ = self.kb.bounds([zl, ul, xl, udl], [zh, uh, xh, udh], usable,
                                             self.wt, self.quantities, self.vertex_dims)
            better = np.zeros(LO.shape[0], bool)
            for q in self.quantities:
                better |= kbnd[q] < b[q]
                b[q] = np.minimum(b[q], kbnd[q])
            vscore = np.where(better[:, None], kscore, vscore)
        # split score per parameter axis: t collects the reference variables' scores
        score = np.zeros((LO.shape[0], LO.shape[1]))
        for k, (a, i) in enumerate(self.cm.vars):
            ax = 1 + i if a == 0 else (1 + nx + i if a == 1 else 0)
            if self.along and a in (0, 1):
                ax = 0
            score[:, ax] += vscore[:, k]
        score = np.where(np.isnan(score), np.inf, score)
        return b, score

    def point_values(self, pts: np.ndarray) -> dict[str, np.ndarray]:
        """Values of the quantities at parameter points ``(n, 1 + nx + nu)`` of the set."""
        nx, nu = self.nx, self.nu
        t = pts[:, 0]
        xd = self.p.reference.state(t).reshape(nx, t.size)
        ud = self.p.reference.input(t).reshape(nu, t.size)
        return point_values(self.mf.evaluate(pts[:, 1:1 + nx].T.copy(),
                                             pts[:, 1 + nx:].T.copy(), xd, ud), self.wt)

    def midpoint_values(self, LO: np.ndarray, HI: np.ndarray) -> dict[str, np.ndarray]:
        """Point values of the quantities at the box midpoints (lower estimates)."""
        nx, nu = self.nx, self.nu
        mid = 0.5 * (LO + HI)
        t = mid[:, 0]
        xd = self.p.reference.state(t).reshape(nx, t.size)
        ud = self.p.reference.input(t).reshape(nu, t.size)
        if self.along:
            z = np.zeros((nx, t.size)) if self.oset.kind == "reference-box" else xd.copy()
            u = ud.copy()
        else:
            z = mid[:, 1:1 + nx].T.copy()
            u = mid[:, 1 + nx:].T.copy()
        vals = point_values(self.mf.evaluate(z, u, xd, ud), self.wt)
        if self.evaluator == "centred" and self.kb is not None and not self.along:
            # the midpoints moved onto the kinks (points of the boxes; docs/sound-bounds.md §7.4)
            lo = [LO[:, 1:1 + nx], LO[:, 1 + nx:]]
            hi = [HI[:, 1:1 + nx], HI[:, 1 + nx:]]
            zk, uk, _, _ = self.kb.kink_points([z.T, u.T, xd.T, ud.T], lo + [xd.T, ud.T],
                                               hi + [xd.T, ud.T])
            kv = point_values(self.mf.evaluate(zk.T.copy(), uk.T.copy(), xd, ud), self.wt)
            vals = {q: np.maximum(vals[q], kv[q]) for q in vals}
        return vals


def _local_max(space: _Space, q: str, LO: np.ndarray, HI: np.ndarray, B: np.ndarray,
               alive: np.ndarray) -> float:
    """Best value of ``q`` found by a compass search over the set (budgets of at least
    :data:`LOCAL_MIN_BOXES`; else ``-inf``), started at the midpoints
    of the :data:`LOCAL_STARTS` live boxes with the largest bounds: each of
    :data:`LOCAL_ITERS` rounds tries ``+-step`` on every axis of every start in one batch,
    moves each start to its best improving trial, and halves the steps of the starts that did
    not improve (deterministic; every trial is a point of the set, so the value is a valid
    lower value; docs/sound-bounds.md §7.4)."""
    if space.along or not space.axes or space.max_boxes < LOCAL_MIN_BOXES:
        return -np.inf
    axes = np.array(space.axes)
    order = np.argsort(-np.where(alive, B, -np.inf))[:LOCAL_STARTS]
    x = 0.5 * (LO[order] + HI[order])
    lo0, hi0 = space.lo0, space.hi0
    f = space.point_values(x)[q]
    f = np.where(np.isfinite(f), f, -np.inf)
    ns, na = x.shape[0], axes.size
    step = np.tile(0.125 * (hi0[axes] - lo0[axes]), (ns, 1))        # (ns, na)
    for _ in range(LOCAL_ITERS):
        trial = np.repeat(x[:, None, :], 2 * na, axis=1)             # (ns, 2 na, dim)
        for k, a in enumerate(axes):
            trial[:, 2 * k, a] = np.minimum(x[:, a] + step[:, k], hi0[a])
            trial[:, 2 * k + 1, a] = np.maximum(x[:, a] - step[:, k], lo0[a])
        ft = space.point_values(trial.reshape(-1, x.shape[1]))[q].reshape(ns, 2 * na)
        ft = np.where(np.isfinite(ft), ft, -np.inf)
        j = np.argmax(ft, axis=1)
        up = ft[np.arange(ns), j] > f
        x = np.where(up[:, None], trial[np.arange(ns), j], x)
        f = np.where(up, ft[np.arange(ns), j], f)
        step = np.where(up[:, None], step, 0.5 * step)
    return float(np.max(f))


def _time_score(space: _Space, t0: float, t1: float) -> float:
    """Motion of the reference on ``[t0, t1]`` relative to the set's width (max over the
    components ``A`` depends on); ``inf`` if an enclosure is unbounded."""
    xd_dims, ud_dims = space.mf.xd_dims, space.mf.ud_dims
    xl, xh, udl, udh = space.enc(t0, t1)
    sc = [0.0]
    if xd_dims:
        sc.append(float(np.max((xh[xd_dims] - xl[xd_dims]) / space.zspan[xd_dims])))
    if ud_dims and not np.all(np.isfinite(udh[ud_dims] - udl[ud_dims])):
        sc.append(np.inf)
    v = max(sc)
    return np.inf if np.isnan(v) else v


def _time_scores(space: _Space, slices: list[tuple[float, float]]) -> list[float]:
    """:func:`_time_score` of every slice (vectorised for the centred evaluator)."""
    if space.evaluator != "centred":
        return [_time_score(space, a, b) for a, b in slices]
    arr = np.array(slices, float)
    xl, xh, udl, udh = space.vref(arr[:, 0], arr[:, 1])
    xd, ud = space.mf.xd_dims, space.mf.ud_dims
    sc = np.zeros(arr.shape[0])
    if xd:
        sc = np.maximum(sc, np.max((xh[:, xd] - xl[:, xd]) / space.zspan[xd], axis=1))
    if ud:
        sc = np.where(np.all(np.isfinite(udh[:, ud] - udl[:, ud]), axis=1), sc, np.inf)
    return np.where(np.isnan(sc), np.inf, sc).tolist()


def _time_slices(space: _Space, subdivisions: int, cap: int) -> np.ndarray:
    """Stage 1: bisect ``subdivisions`` equal time slices until the reference moves less than
    one error cell (score ``<= 1 / subdivisions``) on each, or ``cap`` slices."""
    t0, t1 = space.lo0[0], space.hi0[0]
    if not space.mf.time_dependent and not space.along:
        return np.array([[t0, t1]])
    edges = np.linspace(t0, t1, subdivisions + 1)
    slices = [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    target = 0.5 / subdivisions
    while len(slices) < cap:
        scores = _time_scores(space, slices)
        worst = int(np.argmax(scores))
        if scores[worst] <= target:
            break
        a, b = slices.pop(worst)
        m = 0.5 * (a + b)
        slices[worst:worst] = [(a, m), (m, b)]
    return np.array(slices)


def _initial_grid(space: _Space, subdivisions: int, cap: int) -> tuple[np.ndarray, np.ndarray,
                                                                         dict[str, int]]:
    """Time slices (stage 1) times a uniform grid of ``k <= subdivisions`` pieces on every other
    relevant axis, with ``k`` reduced so that the grid has at most ``cap`` boxes."""
    # the centred form linearises in x_d(t) too: coarse slices, refined by the branch and bound
    # (along the reference time is the only axis: the slices are the whole grid)
    tcap = (INITIAL_SLICES_CENTRED if space.evaluator == "centred" and not space.along
            else max(subdivisions, cap // 4))
    slices = _time_slices(space, subdivisions, max(subdivisions, tcap))
    axes = [a for a in space.axes if a != 0]
    k = subdivisions
    # centred: an even k puts a cut at the centre of a symmetric error box, where the kinks
    # of |.| in the damping of a mechanical model sit (docs/sound-bounds.md §5)
    while k > 1 and (slices.shape[0] * k ** len(axes) > cap
                     or (space.evaluator == "centred" and k % 2)):
        k -= 1
    cuts = [np.linspace(space.lo0[a], space.hi0[a], k + 1) for a in axes]
    LO, HI = [], []
    for ts in slices:
        for idx in itertools.product(range(k), repeat=len(axes)):
            lo = space.lo0.copy()
            hi = space.hi0.copy()
            lo[0], hi[0] = ts
            for a, i, c in zip(axes, idx, cuts, strict=True):
                lo[a], hi[a] = c[i], c[i + 1]
            LO.append(lo)
            HI.append(hi)
    grid = {"t": int(slices.shape[0]), **{space.axis_name(a): k for a in axes}}
    return np.array(LO), np.array(HI), grid


def _halves(LO: np.ndarray, HI: np.ndarray, ax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both halves of each box ``k`` along axis ``ax[k]`` (first halves, then second)."""
    r = np.arange(LO.shape[0])
    cut = 0.5 * (LO[r, ax] + HI[r, ax])
    lo1, hi1 = LO.copy(), HI.copy()
    hi1[r, ax] = cut
    lo2, hi2 = LO.copy(), HI.copy()
    lo2[r, ax] = cut
    return np.vstack([lo1, lo2]), np.vstack([hi1, hi2])


def _probe_split(space: _Space, LO: np.ndarray, HI: np.ndarray, active: list[str],
                 scale: dict[str, float]) -> tuple[np.ndarray, ...]:
    """Split each box along the axis whose halves have the smallest bounds (every relevant axis
    is tried; the children of the chosen axis are kept, so no evaluation is repeated)."""
    n = LO.shape[0]
    trials = []
    for a in space.axes:
        lo, hi = _halves(LO, HI, np.full(n, a))
        b, ts = space.bounds(lo, hi)
        score = np.zeros(n)
        for q in active:
            score += np.maximum(b[q][:n], b[q][n:]) / scale[q]
        trials.append((score, lo, hi, b, ts))
    scores = np.vstack([t[0] for t in trials])
    best = np.argmin(np.nan_to_num(scores, nan=np.inf, posinf=np.inf), axis=0)
    rows = np.concatenate([np.arange(n), n + np.arange(n)])
    pick = np.concatenate([best, best])
    lo = np.vstack([trials[pick[k]][1][rows[k]] for k in range(2 * n)])
    hi = np.vstack([trials[pick[k]][2][rows[k]] for k in range(2 * n)])
    b = {q: np.array([trials[pick[k]][3][q][rows[k]] for k in range(2 * n)]) for q in QUANTITIES}
    ts = np.array([trials[pick[k]][4][rows[k]] for k in range(2 * n)])
    return lo, hi, b, ts


def _split_centred(space: _Space, LO: np.ndarray, HI: np.ndarray, TS: np.ndarray,
                   idx: np.ndarray, wide: np.ndarray, active: list[str],
                   scale: dict[str, float], span: np.ndarray) -> tuple:
    """Split the boxes ``idx`` for the centred evaluator (docs/sound-bounds.md §5): wide boxes
    (``wide``) by probing every axis, the others along the axis with the largest split score
    (ties: the widest relative axis).  Returns children, their bounds and scores, and the
    parent of each child."""
    parts, parents = [], []
    ip, isc = idx[wide], idx[~wide]
    if ip.size:
        lo, hi, b, ts = _probe_split(space, LO[ip], HI[ip], active, scale)
        parts.append((lo, hi, b, ts))
        parents.append(np.concatenate([ip, ip]))
    if isc.size:
        mask = np.full(LO.shape[1], -np.inf)
        mask[space.axes] = 0.0
        sc = TS[isc] + mask + 1e-12 * ((HI[isc] - LO[isc]) / span + mask)
        lo, hi = _halves(LO[isc], HI[isc], np.argmax(sc, axis=1))
        b, ts = space.bounds(lo, hi)
        parts.append((lo, hi, b, ts))
        parents.append(np.concatenate([isc, isc]))
    nlo = np.vstack([p[0] for p in parts])
    nhi = np.vstack([p[1] for p in parts])
    nb = {q: np.concatenate([p[2][q] for p in parts]) for q in QUANTITIES}
    nts = np.concatenate([p[3] for p in parts])
    return nlo, nhi, nb, nts, np.concatenate(parents)
