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
:mod:`stmpc_verify.offline.sound.interval_np` (outward-rounded float64 intervals, many boxes per
call); the mpmath evaluator :mod:`stmpc_verify.offline.sound.interval_mp` is the reference
(``backend="mpmath"``). A box whose enclosure fails proves nothing; an operation without an interval
rule, or a model that is not ``C^1`` in ``e`` by the check of §5, makes the level ``inconclusive``,
never ``holds``.

Modules: the re-traced instruction list and the ``C^1`` test
(:mod:`stmpc_verify.offline.sound.graph`), the ray programs (:mod:`.sound_ray`), the leaf
bounds (:mod:`.sound_ray_leaves`) and the branch-and-bound driver shared with the Taylor bound
(:mod:`stmpc_verify.offline.sound.bnb`); this module holds the search.
"""

from __future__ import annotations

import heapq
import time
from typing import Any

import numpy as np

from stmpc_verify.offline.sound.bnb import (
    INCONCLUSIVE_ERRORS,
    face_leaves,
    inconclusive,
    refine,
    search_frame,
)
from stmpc_verify.offline.sound.enclosure import Enclosure
from stmpc_verify.offline.sound.graph import check_c1
from stmpc_verify.offline.terminal.sound_ray import hessian_near_zero, ray_function, third_tensor
from stmpc_verify.offline.terminal.sound_ray_leaves import (
    CHUNK,
    MAX_DEPTH,
    ZERO_BOX,
    _evaluate_chunks,
    _Leaf,
    _split,
    _splittable,
    _tensor_batch,
    quadratic_bounds_batch,
)
from stmpc_verify.offline.terminal.system import TerminalSystem, check_reference_solution

#: Time slabs per second of reference at the start of the branch and bound.
SLABS_PER_S = 2.0


#: Leaves split per round of the branch and bound (docs/sound-region.md §6.1).
BATCH = 256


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
