"""Sound level of Assumption 2(2) by ray-wise Taylor bounds and branch and bound
(docs/sound-region.md).

``g(e, t) = V_dot + E`` (docs/math.md §5.4) is written along rays ``e = s W c`` with
``W = L^-T`` (``P = L L^T``) and ``c`` on a face of the cube ``[-1, 1]^nx``
(docs/sound-region.md §2). With ``h(s) = g(s W c, t)``, ``h(0) = 0`` and ``h'(0) = 0``
(docs/sound-region.md §3) and, on a leaf (a box of ``c`` on one face, a time slab, ``s`` in
``[0, S]``), two bounds are used (docs/sound-region.md §4):

* order 3: ``h(s) <= s^2 a / 2 + s^3 C / 6`` with ``a`` an upper enclosure of ``h''(0+)`` and
  ``C`` one of ``h'''`` on the leaf, valid when ``h''`` is continuous on the leaf (no ``sign``
  or ``atan2`` jump reachable, :meth:`IntervalProgram.enclose_with_continuity`);
* order 2: ``h(s) <= s^2 max h'' / 2`` (needs only ``g`` in ``C^1``, §5).

A leaf certifies the radius ``s* min ||c||`` in the ``P``-norm for its directions and times;
the certified radius is the minimum over the leaves, and the leaf that limits it is split
(docs/sound-region.md §6). Every enclosure is :mod:`stmpc_verify.interval` (outward-rounded
``mpmath.iv``); an enclosure that cannot be computed, or a model that is not ``C^1`` in ``e``
by the check of §5, makes the level ``inconclusive``, never ``holds``.

Size: over 400 lines because the re-traced instruction list (§4, §5), the ray program built
from it, the leaf bounds and the branch and bound are one algorithm whose parts share the
program's output layout.
"""

from __future__ import annotations

import heapq
import time
from typing import Any

import casadi as ca
import numpy as np

from .. import interval
from .system import TerminalSystem

#: Time slabs per second of reference at the start of the branch and bound.
SLABS_PER_S = 2.0
#: Half-width (relative to the radius) of the box around ``e = 0`` on which the Hessian of the
#: quadratic part is enclosed (docs/sound-region.md §3).
ZERO_BOX = 1e-9
#: Deepest split of a leaf.
MAX_DEPTH = 40
#: Extra enclosures per leaf that search the range ``S`` of the leaf (§4).
SHRINK_PASSES = 4
#: Non-smooth operations that break ``g in C^1`` (fabs is checked by §5, the others refused).
_REFUSED = {ca.OP_SIGN: "sign", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax",
            ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_FMOD: "fmod"}


class PreconditionError(ValueError):
    """A precondition of the ray-wise bound does not hold (docs/sound-region.md §3, §5)."""


class NotC1Error(PreconditionError):
    """``g`` is not shown to be continuously differentiable in ``e`` (docs/sound-region.md §5)."""


def _rebuild(f: ca.Function, mode: str) -> tuple[list, ca.SX, list, list]:
    """Re-trace the instruction list of the ``SX`` function ``f`` (one scalar output).

    ``mode = "cut"``: every ``fabs`` output becomes a fresh symbol ``w_k`` and every later use
    of its argument a fresh symbol ``alpha_k`` (docs/sound-region.md §5). ``mode = "sign"``:
    ``fabs(a_k)`` becomes ``sigma_k a_k`` with a fresh symbol ``sigma_k`` (§4). Returns the input
    symbols, the output expression, the new symbols and the arguments ``a_k`` (``alpha_k`` in
    ``cut`` mode).
    """
    ins = [ca.SX.sym(f"i{i}", f.sparsity_in(i)) for i in range(f.n_in())]
    reg: dict[int, ca.SX] = {}
    out = ca.SX.zeros(f.sparsity_out(0))
    syms, args = [], []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        a = f.instruction_input(k)
        o = f.instruction_output(k)
        if op == ca.OP_INPUT:
            reg[o[0]] = ins[a[0]].nz[a[1]]
        elif op == ca.OP_OUTPUT:
            out.nz[o[1]] = reg[a[0]]
        elif op == ca.OP_CONST:
            reg[o[0]] = ca.SX(float(f.instruction_constant(k)))
        elif op in _REFUSED:
            raise NotC1Error(f"operation {_REFUSED[op]} in V_dot + E")
        elif op == ca.OP_FABS and mode == "cut":
            w = ca.SX.sym(f"w{len(syms)}")
            al = ca.SX.sym(f"alpha{len(args)}")
            syms.append(w)
            args.append(al)
            reg[a[0]] = al
            reg[o[0]] = w
        elif op == ca.OP_FABS:
            sg = ca.SX.sym(f"sigma{len(syms)}")
            syms.append(sg)
            args.append(reg[a[0]])
            reg[o[0]] = sg * reg[a[0]]
        elif len(a) == 1 or a[1] < 0:
            reg[o[0]] = ca.SX.unary(op, reg[a[0]])
        else:
            reg[o[0]] = ca.SX.binary(op, reg[a[0]], reg[a[1]])
    return ins, out, syms, args


def check_c1(g: ca.Function) -> dict[str, Any]:
    """Sufficient check that ``g`` is ``C^1`` in its inputs (docs/sound-region.md §5).

    Every ``fabs(a)`` is cut into symbols ``w = |a|`` and ``alpha = a``; the gradient of ``g``
    jumps across ``a = 0`` only through ``dG/dw``, so ``g`` is ``C^1`` when ``dG/dw`` is
    structurally zero at ``alpha = w = 0`` (as for the damping ``|u| u``). ``sign``, ``fmin``,
    ``fmax``, ``floor``, ``ceil``, ``fmod`` are refused.

    Parameters
    ----------
    g : casadi.Function
        ``SX`` function with one scalar output.

    Returns
    -------
    dict
        ``{"fabs": number of fabs operations, "c1": True}``.

    Raises
    ------
    NotC1Error
        When the check does not pass (the offending operation is named).
    """
    _, G, ws, alphas = _rebuild(g, "cut")
    for k, (w, al) in enumerate(zip(ws, alphas, strict=True)):
        dG = ca.gradient(G, w)
        dG0 = ca.simplify(ca.substitute(dG, ca.vertcat(w, al), ca.DM.zeros(2)))
        if not dG0.is_zero():
            raise NotC1Error(f"fabs number {k} of V_dot + E enters with a slope that does not "
                             "vanish where its argument is 0 (g is not shown C^1)")
    return {"fabs": len(ws), "c1": True}


def ray_function(system: TerminalSystem, P: np.ndarray, K: np.ndarray,
                 W: np.ndarray) -> ca.Function:
    """Derivatives along the ray ``e = s W c`` (docs/sound-region.md §2, §4).

    ``(s, c, t) -> (h, h2, h3, J, a, da, dda)`` with ``h(s) = g(s W c, t)``, ``h2``, ``h3`` its
    second and third derivatives in ``s`` (almost everywhere), ``J_k`` the jump of ``h2`` where
    the argument ``a_k`` of the ``k``-th ``fabs`` changes sign (the branch ``sign(a_k) = +1``
    minus the branch ``-1``), and ``a_k`` with its first two derivatives in ``s`` to count
    such crossings.
    """
    nx = system.nx
    s, c, t = ca.SX.sym("s"), ca.SX.sym("c", nx), ca.SX.sym("t")
    e = s * ca.mtimes(ca.DM(W), c) / ca.sqrt(ca.dot(c, c))
    g = system.closed_loop_terms(e, t, ca.DM(P).reshape((-1, 1)),
                                 ca.DM(np.asarray(K, float)).reshape((-1, 1)))
    (s2, c2, t2), G, sig, args = _rebuild(ca.Function("ray_g", [s, c, t], [g]), "sign")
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
    return ca.Function("ray_VdotE", [s2, c2, t2],
                       [gb, h2, h3, ca.vertcat(*J, 0), ca.vertcat(*A, 1), ca.vertcat(*dA, 1),
                        ca.vertcat(*d2A, 0)])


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


def tensor_bound(tprog: interval.IntervalProgram, n: int, S: float, t0: float,
                 t1: float) -> float:
    """Frobenius norm of the third-derivative tensor enclosed on the cube ``|z_i| <= S`` (which
    holds the ball of radius ``S``) times the slab: a bound of ``|h'''|`` on every ray (§4)."""
    (L, U), = tprog([-S * np.ones(n), np.array([t0])], [S * np.ones(n), np.array([t1])])
    A = np.maximum(np.abs(L), np.abs(U))
    val = float(np.sqrt(np.sum(A * A)))
    return val * (1.0 + 1e-12) if np.isfinite(val) else float("inf")


def quadratic_bound(hprog: interval.IntervalProgram, W: np.ndarray, t0: float, t1: float,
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


def quadratic_bound_adaptive(hprog: interval.IntervalProgram, W: np.ndarray, t0: float,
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


def _crossing_jumps(prog: interval.IntervalProgram, leaf: _Leaf, S: float, a0: tuple,
                    outs: list) -> tuple[float, float] | None:
    """``(first, J)``: the smallest ``s`` at which a ``fabs`` argument can change sign on the
    leaf with a nonzero jump of ``h''``, and the sum of the largest such jumps
    (docs/sound-region.md §4); ``None`` if a ray may cross twice."""
    (al, au), (dl, du), (ddl, ddu) = (tuple(x.ravel() for x in o) for o in outs[4:7])
    a0l, a0u = a0
    total, first = 0.0, S
    for k in range(al.size - 1):
        if not (al[k] <= 0.0 <= au[k]):
            continue                                  # sign fixed on the leaf: no jump
        if dl[k] == du[k] == 0.0 and ddl[k] == ddu[k] == 0.0:
            continue                                  # constant along every ray
        affine = ddl[k] == ddu[k] == 0.0
        if a0l[k] == a0u[k] == 0.0 and affine:
            s_lo, s_hi = 0.0, 0.0                    # a_k = s a_k': crosses at s = 0 only
        elif dl[k] > 0.0 or du[k] < 0.0:
            q = sorted((-a0l[k] / dl[k], -a0l[k] / du[k], -a0u[k] / dl[k], -a0u[k] / du[k]))
            s_lo, s_hi = max(0.0, q[0] * (1 - 1e-12) - 1e-300), min(S, q[-1] * (1 + 1e-12))
            if s_lo > s_hi:
                continue
        elif affine:
            s_lo, s_hi = 0.0, S
        else:
            return None
        res = prog([np.array([s_lo]), leaf.lo, np.array([leaf.t0])],
                   [np.array([s_hi]), leaf.hi, np.array([leaf.t1])])
        jl, ju = float(res[3][0].ravel()[k]), float(res[3][1].ravel()[k])
        # h'' steps by +J_k where a_k increases through 0 and by -J_k where it decreases
        if dl[k] > 0.0:
            jk = max(0.0, ju)
        elif du[k] < 0.0:
            jk = max(0.0, -jl)
        else:
            jk = max(abs(jl), abs(ju))
            if jk > 0.0:
                leaf.hint = k
        if jk > 0.0:
            total += jk
            first = min(first, s_lo)
    return first, total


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


def _evaluate(prog: interval.IntervalProgram, lam: float, leaf: _Leaf,
              r_target: float, tensor: Any = None) -> None:
    """The radius a leaf certifies (docs/sound-region.md §4): order 3 with the quadratic part
    bounded by ``lam`` and the jumps of ``h''``, or order 2. ``tensor(S, t0, t1)``, when given,
    is a direction-free bound of the third derivative on the ball of radius ``S`` (§4)."""
    S = r_target
    best, how = 0.0, "none"
    zero = prog([np.array([0.0]), leaf.lo, np.array([leaf.t0])],
                [np.array([0.0]), leaf.hi, np.array([leaf.t1])])
    a0 = (zero[4][0].ravel(), zero[4][1].ravel())
    bad = np.inf
    for _ in range(SHRINK_PASSES + 1):
        outs, cont = prog.enclose_with_continuity(
            [np.array([0.0]), leaf.lo, np.array([leaf.t0])],
            [np.array([S]), leaf.hi, np.array([leaf.t1])])
        s_ok, h = 0.0, "none"
        if not bool(cont[0].all()):
            h = "g-may-jump"   # atan2 on its cut: no bound (§5)
        elif float(outs[1][1].max()) <= 0.0:
            s_ok, h = S, "order-2"
        else:
            jumps = _crossing_jumps(prog, leaf, S, a0, outs)
            if jumps is None:
                h = "non-monotone-crossing"
            else:
                C = max(float(outs[2][1].max()), 0.0)
                if tensor is not None:
                    C = min(C, tensor(S, leaf.t0, leaf.t1))
                s_ok, h = _order3(lam, C, jumps, S), "order-3"
        if s_ok > best:
            best, how = s_ok, h
        elif best == 0.0:
            how = h
        if s_ok < S:
            bad = min(bad, S)
        if bad == np.inf or bad <= best * (1.0 + 1e-2):
            break
        # every S gives a valid radius; the enclosures shrink with S: try between the best
        # proved radius and the smallest S that failed (a geometric search)
        S = float(np.sqrt(max(best, 1e-3 * bad) * bad))
    leaf.r, leaf.how = min(best, r_target), how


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
        j, m = cut
        hi1, lo2 = leaf.hi.copy(), leaf.lo.copy()
        hi1[j], lo2[j] = m, m
        return (_Leaf(leaf.lo, hi1, leaf.t0, leaf.t1, leaf.depth + 1),
                _Leaf(lo2, leaf.hi, leaf.t0, leaf.t1, leaf.depth + 1))
    w = leaf.hi - leaf.lo
    w[fixed] = -1.0
    j = int(np.argmax(w))
    if (leaf.t1 - leaf.t0) / t_scale > w[j]:
        m = 0.5 * (leaf.t0 + leaf.t1)
        return (_Leaf(leaf.lo, leaf.hi, leaf.t0, m, leaf.depth + 1),
                _Leaf(leaf.lo, leaf.hi, m, leaf.t1, leaf.depth + 1))
    m = 0.5 * (leaf.lo[j] + leaf.hi[j])
    hi1, lo2 = leaf.hi.copy(), leaf.lo.copy()
    hi1[j], lo2[j] = m, m
    return (_Leaf(leaf.lo, hi1, leaf.t0, leaf.t1, leaf.depth + 1),
            _Leaf(lo2, leaf.hi, leaf.t0, leaf.t1, leaf.depth + 1))


def sound_radius(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r_target: float, *,
                 slabs: int | None = None, max_evals: int = 6000,
                 time_budget: float = 60.0) -> dict[str, Any]:
    """Largest radius ``<= r_target`` on which ``V_dot + E <= 0`` is proved (sound level).

    Branch and bound of docs/sound-region.md §6 over (cube face boxes of ``c``, time slabs).

    Parameters
    ----------
    system : TerminalSystem
        Error dynamics in the design frame.
    P, K : numpy.ndarray
        Terminal weight (positive definite) and gain of ``kappa = -K e``.
    r_target : float
        The radius to prove (e.g. the worst-case-search radius).
    slabs : int, optional
        Initial time slabs (default :data:`SLABS_PER_S` per second; 1 if time-invariant).
    max_evals : int
        Budget of leaf evaluations.
    time_budget : float
        Wall-clock budget in seconds.

    Returns
    -------
    dict
        ``verdict`` (``holds`` at ``r_target``, ``fails-test``: only ``r`` proved, or
        ``inconclusive``), ``r`` (the proved radius; ``None`` when inconclusive), ``leaves``,
        ``evals``, ``orders`` (leaf counts per bound), the limiting leaf and ``time``.
    """
    tic = time.perf_counter()
    P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    nx = system.nx
    t0, t1 = system.t_range
    if slabs is None:
        slabs = 1 if system.time_invariant else max(1, int(np.ceil((t1 - t0) * SLABS_PER_S)))
    out: dict[str, Any] = {"level": "sound", "r_target": float(r_target), "slabs": int(slabs),
                           "method": "ray-wise Taylor bounds (order 3 / order 2) with interval "
                                     "enclosures, branch and bound over cube-face direction "
                                     "boxes and time slabs (docs/sound-region.md)"}
    try:
        out["c1"] = check_c1(system.closed_loop_terms)
        ts = system.times(11)
        f0 = np.abs(np.array(system.F.map(ts.size)(np.zeros((nx, ts.size)),
                                                    np.zeros((system.nu, ts.size)),
                                                    ts[None, :]))).max()
        if not f0 <= 1e-8:      # h'(0) = 0 needs F(0, 0, t) = 0 (§3)
            raise PreconditionError(f"F(0, 0, t) = {f0:.3g} != 0: the reference is not a solution "
                             "of the error system")
        prog = interval.compile_interval(ray_function(system, P, K, W))
        hprog = interval.compile_interval(hessian_near_zero(system, P, K))
        lams: dict[tuple[float, float], float] = {}

        tprog = interval.compile_interval(third_tensor(system, P, K, W))
        tens: dict[tuple[float, float, float], float] = {}

        def tensor(S: float, a: float, b: float) -> float:
            if (S, a, b) not in tens:
                tens[(S, a, b)] = tensor_bound(tprog, nx, S, a, b)
            return tens[(S, a, b)]

        def lam_of(lf: _Leaf) -> float:
            key = (lf.t0, lf.t1)
            if key not in lams:
                lams[key] = quadratic_bound_adaptive(hprog, W, lf.t0, lf.t1, ZERO_BOX * r_target)
            return lams[key]

        edges = np.linspace(t0, t1, slabs + 1)
        heap: list[tuple[float, int, int, _Leaf]] = []
        evals, uid = 0, 0
        for i in range(nx):
            for sg in (-1.0, 1.0):
                lo, hi = -np.ones(nx), np.ones(nx)
                lo[i] = hi[i] = sg
                for j in range(slabs):
                    leaf = _Leaf(lo, hi, float(edges[j]), float(edges[j + 1]), 0)
                    if time.perf_counter() - tic <= time_budget:
                        _evaluate(prog, lam_of(leaf), leaf, r_target, tensor)
                        evals += 1
                    else:
                        leaf.how = "not evaluated"   # proves nothing: r = 0
                    heapq.heappush(heap, (leaf.r, uid, i, leaf))
                    uid += 1
        t_scale = max((t1 - t0) / slabs, 1e-12) / 2.0
        while heap[0][0] < r_target:
            if evals >= max_evals or time.perf_counter() - tic > time_budget:
                out["stopped"] = (f"budget: {evals} leaf evaluations, "
                                  f"{time.perf_counter() - tic:.1f} s")
                break
            if heap[0][3].depth >= MAX_DEPTH or not _splittable(heap[0][3], heap[0][2]):
                out["stopped"] = "the limiting leaf cannot be split further"
                break
            _, _, i, leaf = heapq.heappop(heap)
            for child in _split(leaf, i, t_scale, prog.f):
                _evaluate(prog, lam_of(child), child, r_target, tensor)
                evals += 1
                heapq.heappush(heap, (child.r, uid, i, child))
                uid += 1
    except (interval.UnsupportedOperationError, interval.IntervalDomainError,
            PreconditionError) as exc:
        out.update(verdict="inconclusive", r=None, holds=False,
                   reason=f"{type(exc).__name__}: {exc}", time=time.perf_counter() - tic)
        return out
    r_worst, _, face, worst = heap[0]
    orders: dict[str, int] = {}
    for _, _, _, lf in heap:
        orders[lf.how] = orders.get(lf.how, 0) + 1
    out.update(r=float(r_worst), holds=bool(r_worst >= r_target),
               verdict="holds" if r_worst >= r_target else "fails-test",
               leaves=len(heap), evals=evals, orders=orders,
               limiting={"face": int(face), "c_lo": worst.lo.tolist(),
                         "c_hi": worst.hi.tolist(), "t": [worst.t0, worst.t1],
                         "bound": worst.how, "depth": worst.depth},
               time=time.perf_counter() - tic)
    return out
