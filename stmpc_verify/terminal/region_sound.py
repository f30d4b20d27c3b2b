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
(docs/sound-region.md §6). The leaves are evaluated in batches (§6.1) by
:mod:`stmpc_verify.interval_np` (outward-rounded float64 intervals, many boxes per call); the
mpmath evaluator :mod:`stmpc_verify.interval` is the reference (``backend="mpmath"``). A box
whose enclosure fails proves nothing; an operation without an interval rule, or a model that
is not ``C^1`` in ``e`` by the check of §5, makes the level ``inconclusive``, never ``holds``.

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
from ..interval_np import NumpyIntervalProgram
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
#: Leaves split per round of the branch and bound (docs/sound-region.md §6.1).
BATCH = 256
#: Boxes per call of the batched interval evaluator.
CHUNK = 2048
#: Non-smooth operations that break ``g in C^1`` (fabs is checked by §5, the others refused).
_REFUSED = {ca.OP_SIGN: "sign", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax",
            ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_FMOD: "fmod"}


class PreconditionError(ValueError):
    """A precondition of the ray-wise bound does not hold (docs/sound-region.md §3, §5)."""


class NotC1Error(PreconditionError):
    """``g`` is not shown to be continuously differentiable in ``e`` (docs/sound-region.md §5)."""


def _rebuild(f: ca.Function, mode: str) -> tuple[list, ca.SX, list, list, list]:
    """Re-trace the instruction list of the ``SX`` function ``f`` (one scalar output).

    ``mode = "cut"``: every ``fabs`` output becomes a fresh symbol ``w_k`` and every later use
    of its argument a fresh symbol ``alpha_k`` (docs/sound-region.md §5). ``mode = "sign"``:
    ``fabs(a_k)`` becomes ``sigma_k a_k`` with a fresh symbol ``sigma_k`` (§4). Returns the input
    symbols, the output expression, the new symbols, the arguments ``a_k`` (``alpha_k`` in
    ``cut`` mode) and the argument expressions (in ``cut`` mode in the inputs and the symbols
    of earlier ``fabs``).  ``mode = "branch"``: as ``"sign"``, but ``sign(a_k)`` is accepted
    and becomes ``sigma_k``, and every ``fabs`` / ``sign`` of one argument shares one
    ``sigma_k`` (the smooth branches of docs/sound-bounds.md §7).
    """
    ins = [ca.SX.sym(f"i{i}", f.sparsity_in(i)) for i in range(f.n_in())]
    reg: dict[int, ca.SX] = {}
    out = ca.SX.zeros(f.sparsity_out(0))
    syms, args, srcs = [], [], []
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
        elif mode == "branch" and op in (ca.OP_FABS, ca.OP_SIGN):
            x = reg[a[0]]
            j = next((i for i, y in enumerate(args) if ca.is_equal(x, y, 64)), None)
            if j is None:
                j = len(syms)
                syms.append(ca.SX.sym(f"sigma{j}"))
                args.append(x)
                srcs.append(x)
            reg[o[0]] = syms[j] * x if op == ca.OP_FABS else syms[j]
        elif op in _REFUSED:
            raise NotC1Error(f"operation {_REFUSED[op]} in V_dot + E")
        elif op == ca.OP_FABS and mode == "cut":
            w = ca.SX.sym(f"w{len(syms)}")
            al = ca.SX.sym(f"alpha{len(args)}")
            syms.append(w)
            args.append(al)
            srcs.append(reg[a[0]])
            reg[a[0]] = al
            reg[o[0]] = w
        elif op == ca.OP_FABS:
            sg = ca.SX.sym(f"sigma{len(syms)}")
            syms.append(sg)
            args.append(reg[a[0]])
            srcs.append(reg[a[0]])
            reg[o[0]] = sg * reg[a[0]]
        elif len(a) == 1 or a[1] < 0:
            reg[o[0]] = ca.SX.unary(op, reg[a[0]])
        else:
            reg[o[0]] = ca.SX.binary(op, reg[a[0]], reg[a[1]])
    return ins, out, syms, args, srcs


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
    _, G, ws, alphas, _ = _rebuild(g, "cut")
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
    (s2, c2, t2), G, sig, args, _ = _rebuild(ray_g, "sign")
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
    (s3, c3, t3), G, ws, als, srcs = _rebuild(ray_g, "cut")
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


def search_frame(system: TerminalSystem, P: np.ndarray, slabs: int | None,
                 slabs_per_s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The common start of both branch and bounds: ``P`` symmetrised, ``W = L^-T``
    (``P = L L^T``, so ``||e||_P = ||W^-1 e||``) and the number of initial time slabs
    (``slabs_per_s`` per second of reference; 1 if time-invariant)."""
    P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    if slabs is None:
        t0, t1 = system.t_range
        slabs = 1 if system.time_invariant else max(1, int(np.ceil((t1 - t0) * slabs_per_s)))
    return P, W, int(slabs)


#: What makes a branch and bound ``inconclusive`` (never ``holds``): an operation the interval
#: evaluator cannot enclose, an enclosure outside its domain, or a failed precondition.
INCONCLUSIVE_ERRORS = (interval.UnsupportedOperationError, interval.IntervalDomainError,
                       PreconditionError)


def inconclusive(out: dict[str, Any], exc: Exception, tic: float) -> dict[str, Any]:
    """``out`` marked ``inconclusive`` with the reason ``exc`` (no radius)."""
    out.update(verdict="inconclusive", r=None, holds=False,
               reason=f"{type(exc).__name__}: {exc}", time=time.perf_counter() - tic)
    return out


def check_reference_solution(system: TerminalSystem) -> None:
    """Raise :class:`PreconditionError` unless ``F(0, 0, t) = 0`` at 11 sampled times: the
    reference solves the error system, so ``V_dot + E`` has zero value and gradient at
    ``e = 0`` (docs/sound-region.md §3, §10.1)."""
    ts = system.times(11)
    f0 = np.abs(np.array(system.F.map(ts.size)(np.zeros((system.nx, ts.size)),
                                                np.zeros((system.nu, ts.size)),
                                                ts[None, :]))).max()
    if not f0 <= 1e-8:
        raise PreconditionError(f"F(0, 0, t) = {f0:.3g} != 0: the reference is not a solution "
                                "of the error system")


def face_leaves(nx: int, edges: np.ndarray, leaf: Any) -> list[tuple[int, Any]]:
    """The initial cover of the branch and bounds (docs/sound-region.md §6, §10.5): each of the
    ``2 nx`` faces of the cube ``[-1, 1]^nx`` (``(i, leaf)`` with ``i`` the fixed coordinate)
    times each time slab between consecutive ``edges``; ``leaf(lo, hi, t0, t1, depth)``."""
    out: list[tuple[int, Any]] = []
    for i in range(nx):
        for sg in (-1.0, 1.0):
            lo, hi = -np.ones(nx), np.ones(nx)
            lo[i] = hi[i] = sg
            for j in range(edges.size - 1):
                out.append((i, leaf(lo, hi, float(edges[j]), float(edges[j + 1]), 0)))
    return out


def refine(heap: list, uid: int, r_target: float, batch: int, splittable: Any, split: Any,
           evaluate: Any, evals: int, max_evals: int, time_budget: float, tic: float
           ) -> tuple[int, int, str | None]:
    """The refinement loop of both branch and bounds (docs/sound-region.md §6, §10.5).

    ``heap`` holds ``(r, uid, face, leaf)``; while the smallest ``r`` is below ``r_target``,
    up to ``batch`` leaves below it that ``splittable(leaf, face)`` are split by
    ``split(leaf, face)`` into two children, which ``evaluate(children)`` gives their ``r``.
    Returns the leaf evaluations, the rounds and why it stopped (``None``: target proved).
    """
    rounds = 0
    while heap[0][0] < r_target:
        if evals >= max_evals or time.perf_counter() - tic > time_budget:
            return evals, rounds, (f"budget: {evals} leaf evaluations, "
                                   f"{time.perf_counter() - tic:.1f} s")
        if not splittable(heap[0][3], heap[0][2]):
            return evals, rounds, "the limiting leaf cannot be split further"
        popped, kept = [], []
        while heap and heap[0][0] < r_target and len(popped) < batch:
            item = heapq.heappop(heap)
            (popped if splittable(item[3], item[2]) else kept).append(item)
        for item in kept:
            heapq.heappush(heap, item)
        children = [(i, c) for _, _, i, lf in popped for c in split(lf, i)]
        evaluate([c for _, c in children])
        evals += len(children)
        rounds += 1
        for i, child in children:
            heapq.heappush(heap, (child.r, uid, i, child))
            uid += 1
    return evals, rounds, None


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


def cut_leaf(leaf: Any, j: int | None, at: float | None = None) -> tuple[Any, Any]:
    """The two children of a leaf (either bound's leaf class: ``(lo, hi, t0, t1, depth)``):
    its time slab halved (``j = None``) or its direction coordinate ``j`` cut at ``at``
    (default: the middle)."""
    cls, d = type(leaf), leaf.depth + 1
    if j is None:
        tm = 0.5 * (leaf.t0 + leaf.t1)
        return cls(leaf.lo, leaf.hi, leaf.t0, tm, d), cls(leaf.lo, leaf.hi, tm, leaf.t1, d)
    m = 0.5 * (leaf.lo[j] + leaf.hi[j]) if at is None else at
    hi1, lo2 = leaf.hi.copy(), leaf.lo.copy()
    hi1[j], lo2[j] = m, m
    return cls(leaf.lo, hi1, leaf.t0, leaf.t1, d), cls(lo2, leaf.hi, leaf.t0, leaf.t1, d)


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


class Enclosure:
    """Batched interval enclosures of an ``SX`` function (docs/sound-region.md §6.1).

    ``backend = "numpy"`` evaluates all boxes at once with
    :class:`stmpc_verify.interval_np.NumpyIntervalProgram`; ``"mpmath"`` is the reference,
    :class:`stmpc_verify.interval.IntervalProgram` box by box. A box on which an operation
    leaves its domain is *failed*: its enclosure is ``[-inf, inf]`` and it is marked
    discontinuous, so it can never prove anything.
    """

    def __init__(self, f: ca.Function, backend: str = "numpy") -> None:
        if backend not in ("numpy", "mpmath"):
            raise ValueError(f"backend must be 'numpy' or 'mpmath', got {backend!r}")
        self.f, self.backend = f, backend
        self._np = NumpyIntervalProgram(f) if backend == "numpy" else None
        self._mp = interval.compile_interval(f) if backend == "mpmath" else None

    def __call__(self, lo: list[np.ndarray], hi: list[np.ndarray]
                 ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], np.ndarray]:
        """Per output ``(L, U)`` of shape ``(n, rows, cols)``, per output the continuity flags,
        and the failed boxes, for ``n`` boxes (``lo[i]``, ``hi[i]`` of shape ``(n, numel)``)."""
        lo = [np.atleast_2d(np.asarray(a, float)) for a in lo]
        hi = [np.atleast_2d(np.asarray(b, float)) for b in hi]
        if self._np is not None:
            outs, cont, failed = self._np.evaluate(lo, hi)
        else:
            outs, cont, failed = self._mpmath(lo, hi)
        outs = [(L.copy(), U.copy()) for L, U in outs]
        for L, U in outs:
            bad = np.isnan(L) | np.isnan(U)
            failed = failed | bad.reshape(bad.shape[0], -1).any(axis=1)
        for (L, U), c in zip(outs, cont, strict=True):
            L[failed], U[failed], c[failed] = -np.inf, np.inf, False
        return outs, cont, failed

    def _mpmath(self, lo: list[np.ndarray], hi: list[np.ndarray]) -> tuple:
        n = lo[0].shape[0]
        mp = self._mp
        outs = [(np.full((n, r, c), np.nan), np.full((n, r, c), np.nan)) for r, c in
                mp.out_shapes]
        cont = [np.zeros((n, r, c), bool) for r, c in mp.out_shapes]
        failed = np.zeros(n, bool)
        for b in range(n):
            try:
                res, cb = mp.enclose_with_continuity([a[b] for a in lo], [a[b] for a in hi])
            except interval.IntervalDomainError:
                failed[b] = True
                continue
            for i, ((L, U), c) in enumerate(zip(res, cb, strict=True)):
                outs[i][0][b], outs[i][1][b], cont[i][b] = L, U, c
        return outs, cont, failed

    def single(self, lo: list[np.ndarray], hi: list[np.ndarray]
               ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The enclosure of one box, shaped like each output (``inf`` where it failed)."""
        outs, _, _ = self([np.ravel(a)[None, :] for a in lo], [np.ravel(b)[None, :] for b in hi])
        return [(L[0], U[0]) for L, U in outs]


def _as_enclosure(prog: Any) -> Enclosure:
    if isinstance(prog, Enclosure):
        return prog
    if isinstance(prog, interval.IntervalProgram):
        return Enclosure(prog.f, "mpmath")
    return Enclosure(prog)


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
    :class:`stmpc_verify.interval.IntervalProgram` (the mpmath reference) of
    :func:`ray_function`, ``tensor(S, t0, t1)`` a scalar bound (§4)."""
    tb = None
    if tensor is not None:
        def tb(S, a, b):  # noqa: ANN001,ANN202
            return np.array([tensor(float(s), float(x), float(y)) for s, x, y in zip(S, a, b,
                                                                                    strict=True)])
    _evaluate_batch(_as_enclosure(prog), np.array([lam]), [leaf], r_target, tb)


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


def sound_radius(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r_target: float, *,
                 slabs: int | None = None, max_evals: int = 10_000_000,
                 time_budget: float = 60.0, backend: str = "numpy",
                 batch: int = BATCH) -> dict[str, Any]:
    """Largest radius ``<= r_target`` on which ``V_dot + E <= 0`` is proved (sound level).

    Branch and bound of docs/sound-region.md §6 over (cube face boxes of ``c``, time slabs),
    ``batch`` leaves refined per round and evaluated together (§6.1).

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
    backend : {"numpy", "mpmath"}
        Interval evaluator: batched numpy (default) or the mpmath reference, box by box.
    batch : int
        Leaves split per round of the branch and bound.

    Returns
    -------
    dict
        ``verdict`` (``holds`` at ``r_target``, ``fails-test``: only ``r`` proved, or
        ``inconclusive``), ``r`` (the proved radius; ``None`` when inconclusive), ``leaves``,
        ``evals``, ``orders`` (leaf counts per bound), the limiting leaf and ``time``.
    """
    tic = time.perf_counter()
    P, W, slabs = search_frame(system, P, slabs, SLABS_PER_S)
    nx = system.nx
    t0, t1 = system.t_range
    out: dict[str, Any] = {"level": "sound", "r_target": float(r_target), "slabs": int(slabs),
                           "backend": backend, "batch": int(batch),
                           "method": "ray-wise Taylor bounds (order 3 / order 2) with interval "
                                     "enclosures, branch and bound over cube-face direction "
                                     "boxes and time slabs (docs/sound-region.md)"}
    try:
        out["c1"] = check_c1(system.closed_loop_terms)
        check_reference_solution(system)
        enc = Enclosure(ray_function(system, P, K, W), backend)
        henc = Enclosure(hessian_near_zero(system, P, K), backend)
        tensor = _tensor_batch(Enclosure(third_tensor(system, P, K, W), backend), nx)
        lams: dict[tuple[float, float], float] = {}

        def lam_of(lf: Any) -> float | None:
            if isinstance(lf, list):         # fill the cache for many slabs in one batch
                miss = sorted({k for k in lf if k not in lams})
                for k, v in zip(miss, quadratic_bounds_batch(henc, W, miss, ZERO_BOX * r_target),
                                strict=True):
                    lams[k] = v
                return None
            key = (lf.t0, lf.t1)
            if key not in lams:
                lam_of([key])
            return lams[key]

        edges = np.linspace(t0, t1, slabs + 1)
        heap: list[tuple[float, int, int, _Leaf]] = []
        evals, uid = 0, 0
        init = face_leaves(nx, edges, _Leaf)
        for j in range(0, len(init), CHUNK):
            part = [lf for _, lf in init[j:j + CHUNK]]
            if time.perf_counter() - tic <= time_budget:
                _evaluate_chunks(enc, lam_of, part, r_target, tensor)
                evals += len(part)
            else:
                for lf in part:
                    lf.how = "not evaluated"   # proves nothing: r = 0
        for i, leaf in init:
            heapq.heappush(heap, (leaf.r, uid, i, leaf))
            uid += 1
        t_scale = max((t1 - t0) / slabs, 1e-12) / 2.0
        evals, rounds, stopped = refine(
            heap, uid, r_target, batch,
            lambda lf, i: lf.depth < MAX_DEPTH and _splittable(lf, i),
            lambda lf, i: _split(lf, i, t_scale, enc.f),
            lambda leaves: _evaluate_chunks(enc, lam_of, leaves, r_target, tensor),
            evals, max_evals, time_budget, tic)
        if stopped is not None:
            out["stopped"] = stopped
    except INCONCLUSIVE_ERRORS as exc:
        return inconclusive(out, exc, tic)
    r_worst, _, face, worst = heap[0]
    orders: dict[str, int] = {}
    r_by_bound: dict[str, float] = {}      # smallest leaf radius per bound (a diagnostic)
    for _, _, _, lf in heap:
        orders[lf.how] = orders.get(lf.how, 0) + 1
        r_by_bound[lf.how] = min(r_by_bound.get(lf.how, np.inf), float(lf.r))
    out.update(r=float(r_worst), holds=bool(r_worst >= r_target),
               verdict="holds" if r_worst >= r_target else "fails-test",
               leaves=len(heap), evals=evals, rounds=rounds, orders=orders,
               r_by_bound=r_by_bound,
               limiting={"face": int(face), "c_lo": worst.lo.tolist(),
                         "c_hi": worst.hi.tolist(), "t": [worst.t0, worst.t1],
                         "bound": worst.how, "depth": worst.depth},
               time=time.perf_counter() - tic)
    return out
