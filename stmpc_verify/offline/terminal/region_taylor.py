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

Preconditions, checked (else ``inconclusive``): ``g`` is ``C^1``
(:func:`stmpc_verify.offline.sound.graph.check_c1`), ``F(0, 0, t) = 0``, every ``fabs`` argument
that depends on ``z`` is affine in ``z``, ``V_dot + E`` is jointly affine in those ``fabs`` (no
products of two of them), no ``atan2`` depends on ``z``, and every enclosure exists.

Modules: the branch programs and their slab enclosures (:mod:`.taylor_programs`), the leaf
bounds (:mod:`.taylor_leaves`) and the branch-and-bound driver with its worker pool, shared with
the ray-wise bound (:mod:`stmpc_verify.offline.sound.bnb`); this module holds the search.
"""

from __future__ import annotations

import heapq
import time
from typing import Any

import numpy as np

from stmpc_verify.offline.sound.bnb import (
    INCONCLUSIVE_ERRORS,
    LeafPool,
    default_workers,
    face_leaves,
    inconclusive,
    refine,
    search_frame,
)
from stmpc_verify.offline.terminal.system import TerminalSystem, check_reference_solution
from stmpc_verify.offline.terminal.taylor_leaves import Leaf, leaf_radii, split, splittable
from stmpc_verify.offline.terminal.taylor_programs import Slabs, branch_programs

#: Time slabs per second of reference at the start of the branch and bound.
SLABS_PER_S = 10.0
#: Leaves split per round of the branch and bound.
BATCH = 1024


#: Cube half-widths for the remainder bounds, as fractions of the target radius (§10.2).
TIERS = (1.0, 0.5, 0.25)


def _evaluate_leaves(slabs: Slabs, leaves: list[Leaf], r_target: float) -> None:
    """The leaf evaluation of a round (in this process or a worker of :class:`LeafPool`)."""
    leaf_radii(slabs, leaves, r_target)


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
        sl = Slabs(progs, nx, np.array(TIERS) * float(r_target))
        edges = np.linspace(t0, t1, slabs + 1)
        init = face_leaves(nx, edges, Leaf)
        radii = LeafPool(_evaluate_leaves, sl, Leaf, workers, param=r_target,
                         fields=("r", "split_time"))
        radii.serial([lf for _, lf in init])
        evals = len(init)
        heap = [(lf.r, k, i, lf) for k, (i, lf) in enumerate(init)]
        heapq.heapify(heap)
        uid = len(heap)
        try:
            evals, _, stopped = refine(heap, uid, r_target, batch, splittable, split, radii,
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
