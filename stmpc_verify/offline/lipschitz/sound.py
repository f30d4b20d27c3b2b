"""Sound upper bounds of ``l2``, ``LP``, ``mu`` by interval branch and bound (docs/math.md §6).

The parameter box ``[t] x [z] x [u]`` of the operating set (see :mod:`.sets`) is cut into
time slices on which the reference moves less than one error cell (``subdivisions`` equal
slices, bisected where needed), times a uniform grid of ``subdivisions`` pieces on every other
*relevant* axis (those ``A`` depends on; fewer pieces if the grid would exceed a third of the
budget).  It is then refined adaptively: the leaves with the largest bound of a not yet
converged quantity are bisected along the axis whose two halves have the smallest bounds
(every relevant axis is tried, ``probe=True``; or the widest axis, ``probe=False``) until the
bound is within ``rtol`` of the best lower value (the sampled maximum or the value of ``A`` at a
box midpoint) or the evaluation budget ``max_boxes`` is spent.  On every leaf:

1. ``x_d(t)``, ``u_d(t)`` are enclosed over the time slice by interval-evaluating the
   reference's CasADi functions (:class:`.sets.ReferenceEnclosure`);
2. ``A`` is enclosed by :func:`stmpc_verify.offline.sound.interval_mp.interval_eval`
(:mod:`mpmath.iv`);
3. the mid-radius norm bounds of :func:`.norms.interval_bounds` are applied.

The result is the maximum over the leaves: an upper bound at *any* stopping point (the leaves
always cover the set); ``converged`` only says whether the requested tightness was reached.
A leaf whose enclosure fails (operation domain, unbounded entry) has bound ``inf`` and is
split first; an ``inf`` that survives the budget makes the bound ``inf`` (reported, never
replaced by a finite guess).

Two evaluators (``evaluator``): ``"centred"`` (default; vectorised numpy enclosures and the
centred forms of docs/sound-bounds.md §2-§3, split rule of §5, the smooth branches of ``|.|``
on boxes at a kink of §7 (:mod:`.kinks`) and attained values from kink points and a compass
search, §7.4) and ``"mpmath"`` (the reference: natural enclosures by :mod:`mpmath.iv`, steps
1-3 above).

The leaves, their bounds and the split rules are :mod:`.sound_space`; this module holds the
refinement loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.lipschitz.centred import (
    VERTEX_DIMS,
)
from stmpc_verify.offline.lipschitz.norms import (
    QUANTITIES,
    Weighting,
)
from stmpc_verify.offline.lipschitz.sets import MatrixFunction, OperatingSet
from stmpc_verify.offline.lipschitz.sound_space import (
    CENTRED_PROBE,
    EVALUATORS,
    LOCAL_MIN_BOXES,
    _halves,
    _initial_grid,
    _local_max,
    _probe_split,
    _Space,
    _split_centred,
)

#: Leaves split per quantity per refinement round (mpmath evaluator; the vectorised one
#: splits up to :data:`SPLIT_BATCH_VECTOR`).
SPLIT_BATCH = 8
SPLIT_BATCH_VECTOR = 160


#: Share of the budget the first ``focus`` quantity gets to itself (docs/sound-bounds.md §5).
PRIORITY_SHARE = 0.5


#: Smallest tolerance, as a fraction of ``rtol``, down to which the centred evaluator halves
#: its tolerance while budget remains after every refined quantity converged (§5).
ANYTIME_FLOOR = 1 / 64
#: The same for the first focus quantity during its solo share of the budget.
LEAD_FLOOR = 1 / 8




@dataclass
class SoundResult:
    """Upper bounds per quantity with their branch-and-bound diagnostics."""

    scope: str
    values: dict[str, float]
    lower: dict[str, float]
    converged: dict[str, bool]
    boxes_evaluated: int
    leaves: int
    initial_grid: dict[str, int]
    rtol: float
    max_boxes: int
    seconds: float
    failed_boxes: int = 0
    worst_box: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Whether the smooth branches of docs/sound-bounds.md §7 were available to this bound
    #: (asked for, centred evaluator, and a kink structure they apply to).
    kink_branches: bool = False

    def diagnostics(self, q: str) -> dict[str, Any]:
        v, lo = self.values[q], self.lower[q]
        return {"lower_used": lo, "gap": (v - lo) if np.isfinite(v) else None,
                "converged": self.converged[q], "boxes_evaluated": self.boxes_evaluated,
                "leaves": self.leaves, "initial_grid": self.initial_grid, "rtol": self.rtol,
                "max_boxes": self.max_boxes, "failed_boxes": self.failed_boxes,
                "worst_box": self.worst_box.get(q)}


def sound_bounds(problem: Problem, mf: MatrixFunction, oset: OperatingSet, wt: Weighting, *,
                 along: bool, lower: dict[str, float], subdivisions: int, max_boxes: int,
                 rtol: float = 0.02, probe: bool = True,
                 focus: tuple[str, ...] | None = None, evaluator: str = "centred",
                 vertex_dims: int = VERTEX_DIMS, kinks: bool = False) -> SoundResult:
    """Interval branch and bound of ``sup`` of each quantity over the set (or along x_d).

    Parameters
    ----------
    lower : dict
        Best known lower values per quantity (sampled maxima); only used to stop refining.
    subdivisions : int
        Initial pieces per relevant axis (reduced if the grid would exceed ``max_boxes / 2``).
    max_boxes : int
        Budget of leaf evaluations (interval enclosures).
    rtol : float
        Requested tightness ``bound - lower <= rtol * scale``.
    focus : tuple of str, optional
        Refine only for these quantities (the budget goes to them; the first one alone for
        the first :data:`PRIORITY_SHARE` of the budget); the others are still bounded soundly
        on the same leaves, only looser.  Default: all.
    evaluator : {"centred", "mpmath"}
        ``"centred"``: vectorised numpy enclosures with the centred forms of
        docs/sound-bounds.md §2-§3 (intersected with the natural ones); ``"mpmath"``: the
        reference evaluator (natural enclosures only).
    vertex_dims : int
        Variables whose vertices the centred form enumerates (docs/sound-bounds.md §3).
    kinks : bool
        Centred evaluator: also bound the boxes across a kink of ``|.|`` by the smooth
        branches (docs/sound-bounds.md §7; the smaller bound is kept). Default ``False``, as
        the scenario's ``lipschitz.kink_branches``; ``SoundResult.kink_branches`` says whether
        they applied.

    Returns
    -------
    SoundResult
        ``values[q]`` is an upper bound of ``sup q`` over the scope.
    """
    t0 = time.perf_counter()
    if evaluator not in EVALUATORS:
        raise ValueError(f"unknown evaluator {evaluator!r} (known: {', '.join(EVALUATORS)})")
    space = _Space(problem, mf, oset, wt, along, evaluator, vertex_dims, kinks)
    space.max_boxes = max_boxes
    # the refined quantities, and L_P and mu always, get the centred form on every leaf; l2
    # (only reported) keeps the natural bound unless it is refined (docs/sound-bounds.md §5)
    space.quantities = tuple(q for q in QUANTITIES
                             if q != "l2" or focus is None or "l2" in focus)
    batch = SPLIT_BATCH_VECTOR if evaluator == "centred" else SPLIT_BATCH
    LO, HI, grid = _initial_grid(space, subdivisions, max(1, max_boxes // 3))
    B, TS = space.bounds(LO, HI)
    mids = space.midpoint_values(LO, HI)
    best_lo = {q: max(float(lower.get(q, -np.inf)), float(np.max(mids[q]))) for q in QUANTITIES}
    alive = np.ones(LO.shape[0], bool)
    evaluated = LO.shape[0]
    if evaluator == "centred":  # attained values near the largest bounds (§7.4)
        for q in focus or QUANTITIES:
            best_lo[q] = max(best_lo[q], _local_max(space, q, LO, HI, B[q], alive))
    span = np.where(space.hi0 > space.lo0, space.hi0 - space.lo0, 1.0)
    scale = {q: max(abs(best_lo[q]), 0.1 * abs(best_lo["l2"]), 1e-12) for q in QUANTITIES}
    converged = {q: False for q in QUANTITIES}
    # the tolerance in use per quantity: rtol, halved (centred evaluator) while budget remains
    # when the quantity is within it -- the lead during its solo share, every refined one
    # when none is left to split -- so that a good lower value does not stop the refinement
    # early (the budget is the user's; docs/sound-bounds.md §5)
    tol = {q: rtol for q in QUANTITIES}
    anytime = evaluator == "centred" and max_boxes >= LOCAL_MIN_BOXES
    floor = rtol * ANYTIME_FLOOR if anytime else rtol
    lead_floor = rtol * LEAD_FLOOR if anytime else rtol
    while True:
        if evaluator == "centred":  # kink branches only where a refined bound is above target
            space.kink_targets = {q: best_lo[q] + tol[q] * scale[q] for q in QUANTITIES
                                  if focus is None or q in focus}
        to_split: set[int] = set()
        # the first focus quantity has the budget to itself for its first PRIORITY_SHARE
        lead = focus[0] if focus else None
        if lead is not None:  # the lead's convergence now (else a round with the lead just
            # converged would split nothing and end the refinement)
            top = float(np.where(alive, B[lead], -np.inf).max())
            while True:
                converged[lead] = bool(np.isfinite(top)
                                       and top - best_lo[lead] <= tol[lead] * scale[lead])
                if not (converged[lead] and tol[lead] > lead_floor and len(focus) > 1
                        and evaluated < PRIORITY_SHARE * max_boxes):
                    break
                tol[lead] *= 0.5
        solo = (lead is not None and len(focus) > 1 and not converged[lead]
                and evaluated < PRIORITY_SHARE * max_boxes)
        for q in QUANTITIES:
            if (focus is not None and q not in focus) or (solo and q != lead):
                converged[q] = False
                continue
            b = np.where(alive, B[q], -np.inf)
            top = float(b.max())
            converged[q] = bool(np.isfinite(top) and top - best_lo[q] <= tol[q] * scale[q])
            if converged[q]:
                continue
            order = np.argsort(-b)[:batch]
            for i in order:
                if b[i] > best_lo[q] + tol[q] * scale[q]:
                    to_split.add(int(i))
        idx = np.array(sorted(to_split), dtype=int)
        if evaluator == "centred":
            wide = np.zeros(idx.size, bool)
            if probe and len(space.axes) > 1:
                wide = np.max(((HI[idx] - LO[idx]) / span)[:, space.axes], axis=1) \
                    > CENTRED_PROBE
            cost = 2 * (int(wide.sum()) * len(space.axes) + int((~wide).sum()))
        else:
            cost = 2 * len(to_split) * (len(space.axes) if probe else 1)
        refined = [q for q in QUANTITIES if (focus is None or q in focus) and tol[q] > floor]
        if not to_split and refined and evaluated < max_boxes:
            for q in refined:
                tol[q] *= 0.5
            continue
        if not to_split or evaluated + cost > max_boxes:
            break
        evaluated += cost
        active = [q for q in QUANTITIES if not converged[q]
                  and (focus is None or q in focus)]
        parent = np.concatenate([idx, idx])  # _halves / _probe_split: first halves, then second
        if evaluator == "centred":
            nlo, nhi, nb, nts, parent = _split_centred(space, LO, HI, TS, idx, wide, active,
                                                       scale, span)
        elif probe and len(space.axes) > 1:
            nlo, nhi, nb, nts = _probe_split(space, LO[idx], HI[idx], active, scale)
        else:
            rel = (HI[idx] - LO[idx]) / span
            if not along:
                rel[:, 0] = TS[idx]  # time axis: the reference's motion on the slice
            mask = np.full(rel.shape[1], -np.inf)
            mask[space.axes] = 0.0
            ax = np.argmax(rel + mask, axis=1)
            nlo, nhi = _halves(LO[idx], HI[idx], ax)
            nb, nts = space.bounds(nlo, nhi)
        TS = np.concatenate([TS, nts])
        nm = space.midpoint_values(nlo, nhi)
        for q in QUANTITIES:
            best_lo[q] = max(best_lo[q], float(np.max(nm[q])))
            # a child lies in its parent, so the parent's bound also bounds the child
            B[q] = np.concatenate([B[q], np.minimum(nb[q], B[q][parent])])
        alive[idx] = False
        alive = np.concatenate([alive, np.ones(nlo.shape[0], bool)])
        LO, HI = np.vstack([LO, nlo]), np.vstack([HI, nhi])
    if evaluator == "centred":  # once more near the final largest bounds (reported)
        for q in focus or QUANTITIES:
            best_lo[q] = max(best_lo[q], _local_max(space, q, LO, HI, B[q], alive))
    values, worst = {}, {}
    for q in QUANTITIES:
        b = np.where(alive, B[q], -np.inf)
        if focus is None or q in focus:  # against the requested rtol (the loop's tol may be
            top = float(b.max())          # smaller)
            converged[q] = bool(np.isfinite(top) and top - best_lo[q] <= rtol * scale[q])
        i = int(np.argmax(b))
        values[q] = float(b[i])
        worst[q] = {"lower": LO[i].tolist(), "upper": HI[i].tolist(),
                    "axes": [space.axis_name(a) for a in range(LO.shape[1])]}
    return SoundResult(scope="reference" if along else "set", values=values, lower=best_lo,
                       converged=converged, boxes_evaluated=evaluated, leaves=int(alive.sum()),
                       initial_grid=grid, rtol=rtol, max_boxes=max_boxes,
                       seconds=time.perf_counter() - t0, failed_boxes=space.failed,
                       worst_box=worst, kink_branches=getattr(space, "kb", None) is not None)
