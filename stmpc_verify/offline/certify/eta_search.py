"""The largest certifiable disturbance ``eta_max`` (bisection on the closed forms) and the
``(r, eta)`` map (docs/math.md §5.7, §6.7)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from stmpc_verify.core.bisect import geometric_bisect
from stmpc_verify.core.certificate import Check, Evidence, required_checks
from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import ETA_FLOOR, MAP_ETA, MAP_R, rounded
from stmpc_verify.offline.certify.region_stage import h4_check
from stmpc_verify.offline.certify.results import FrameConstants, StageResult
from stmpc_verify.offline.conditions import ClosedFormInputs, closed_form_checks, delta_min_readings

# -- stage 7: closed forms, eta_max, (r, eta) map ------------------------------------------------
#: Required checks that depend on eta (through w_bar and delta_min), each monotone in eta:
#: eta_max is the largest eta at which all of them hold (docs/math.md §5.7). ``trigger.grid``
#: is one of them (delta_min falls as eta grows).
ETA_CHECKS = ("lemma1", "rule14.consistent", "lemma2", "trigger.grid", "A3.sharp",
              "H1.consistent", "H2.consistent", "H3.consistent", "theorem1.consistent")


def _eta_required(bound: str) -> list[str]:
    req = required_checks(bound)
    return [cid for cid in req if cid.startswith(ETA_CHECKS)]


def _holds(checks: list[Check], ids: list[str]) -> bool:
    by = {c.id: c for c in checks}
    return all(cid in by and by[cid].verdict == "holds" for cid in ids)


def eta_max_closed_form(inp: ClosedFormInputs, ids: list[str] | None = None,
                        eta_hi: float = 1.0, iters: int = 80) -> float | None:
    """Largest ``eta`` for which the closed-form checks ``ids`` hold (bisection in
    ``log eta``; each check is monotone in ``eta`` through ``w_bar`` and ``delta_min``).
    ``None`` when they fail even at ``eta = ETA_FLOOR`` (the bracket shrinks from ``eta_hi``
    by factors ``1e-6``); ``inf`` when they still hold at ``eta = 1e6``.

    Parameters
    ----------
    inp : ClosedFormInputs
        The design's closed-form inputs.
    ids : list of str, optional
        Check ids that must hold (default: the required eta-dependent checks of the bound
        form).
    eta_hi : float
        Start of the bracket.
    iters : int
        Most bisection steps (relative precision ``1e-9``).

    Returns
    -------
    float or None
    """
    ids = _eta_required(inp.bound) if ids is None else ids

    def ok(eta: float) -> bool:
        return _holds(closed_form_checks(inp.at(eta=eta)), ids)

    lo = eta_hi
    while not ok(lo):
        lo *= 1e-6
        if lo < ETA_FLOOR:
            return None
    if lo < eta_hi:
        hi = lo * 1e6
    else:
        hi = eta_hi
    while ok(hi):
        lo, hi = hi, hi * 4
        if hi > 1e6:
            return math.inf
    return geometric_bisect(ok, lo, hi, iters, rtol=1e-9)[0]


MAP_CHECKS = ("A3.sharp", "H1.consistent", "H2.consistent", "H3.consistent", "H4.toolkit",
              "A2.region")


def rmap(inp: ClosedFormInputs, *, h4: Callable[[float], bool],
         a2: Callable[[float], bool], r_grid: np.ndarray, eta_grid: np.ndarray
         ) -> dict[str, Any]:
    """Which checks hold over an ``(r, eta)`` grid (``d`` fixed): A3, H1, H2, H3 (closed forms
    at each cell), H4 and A2 (functions of ``r`` only).

    Parameters
    ----------
    inp : ClosedFormInputs
    h4, a2 : callable
        ``h4(r)``, ``a2(r)``: whether H4 / Assumption 2 hold at radius ``r``.
    r_grid, eta_grid : ndarray
        The grid.

    Returns
    -------
    dict
        ``r``, ``eta`` and per check a string mask per ``eta`` row (``encoding`` says how).
    """
    masks = {k: np.zeros((len(eta_grid), len(r_grid)), bool) for k in MAP_CHECKS}
    for j, r in enumerate(r_grid):
        h4_ok, a2_ok = h4(float(r)), a2(float(r))
        for i, eta in enumerate(eta_grid):
            by = {c.id: c for c in closed_form_checks(inp.at(eta=float(eta), r=float(r)))}
            for k in MAP_CHECKS[:4]:
                masks[k][i, j] = by[k].verdict == "holds"
            masks["H4.toolkit"][i, j] = h4_ok
            masks["A2.region"][i, j] = a2_ok
    return {"r": r_grid.tolist(), "eta": eta_grid.tolist(),
            "encoding": "holds[check][i] is a string over the r grid, '1' = holds, row i = eta[i]",
            "holds": {k: ["".join("1" if b else "0" for b in row) for row in v]
                      for k, v in masks.items()}}


def eta_and_map(problem: Problem, design: Design, fc: FrameConstants, inp: ClosedFormInputs,
                checks: list[Check], region_r: Mapping[str, float | None]) -> StageResult:
    """``eta_max`` (bisection of the closed forms; none while a required check that does not
    depend on eta fails or L's evidence is below the worst-case search), ``eta_max`` per check,
    the ``delta_min`` curve against eta and the ``(r, eta)`` map.

    Parameters
    ----------
    problem, design : Problem, Design
    fc : FrameConstants
    inp : ClosedFormInputs
    checks : list of Check
        Every check evaluated so far (the eta-independent required ones block ``eta_max``).
    region_r : Mapping
        The largest radius per evidence level of Assumption 2 (for the map).

    Returns
    -------
    StageResult
        Its quantities: ``eta_max``, ``eta_max_closed_form``, ``eta_max_per_check``,
        ``eta_max_blockers``, ``delta_min_curve``, ``rmap``.
    """
    ids = _eta_required(design.bound)
    eta_cf = eta_max_closed_form(inp, ids)
    per_check = {cid: eta_max_closed_form(inp, [cid]) for cid in ids}
    req = required_checks(design.bound)
    by = {c.id: c for c in checks}
    q: dict[str, Any] = {}
    blockers = [cid for cid in req if cid not in ids and not (
        cid in by and by[cid].verdict == "holds" and by[cid].evidence.rank >= req[cid].rank)]
    weak_L = inp.growth_evidence.rank < Evidence.WORST_CASE.rank
    if weak_L:
        blockers.append("L evidence below worst-case-search (closed forms not certified)")
    finite = [v for v in [eta_cf, *per_check.values()] if v is not None and math.isfinite(v)]
    eta_cf_data = None if eta_cf is None or not math.isfinite(eta_cf) else eta_cf
    q["eta_max"] = None if (blockers or eta_cf_data is None) else eta_cf_data
    q["eta_max_closed_form"] = eta_cf_data
    q["eta_max_per_check"] = {
        k: (None if v is None else (v if math.isfinite(v) else "unbounded"))
        for k, v in per_check.items()}
    q["eta_max_blockers"] = blockers
    # delta_min against eta (for the figure): from below the smallest limit to above eta
    e_lo = min([design.eta] * (design.eta > 0) + finite or [1e-3]) / 30
    e_hi = max([design.eta] + finite) * 30
    etas = np.logspace(math.log10(e_lo), math.log10(max(e_hi, 1e3 * e_lo)), 80)
    curves = [delta_min_readings(inp.at(eta=float(e))) for e in etas]
    q["delta_min_curve"] = {
        "eta": rounded(etas, 8),
        **{k: rounded([c[k] for c in curves], 6)
           for k in curves[0]}}
    # (r, eta) map with d fixed
    d = design.d
    # r - d log-spaced around the design's r - d (d fixed), so the design sits inside the grid
    r_grid = d + (design.r - d) * np.logspace(-1.5, 1.5, MAP_R)
    eta_grid = np.logspace(math.log10(e_lo), math.log10(max(e_hi, 1e3 * e_lo)), MAP_ETA)

    def h4(r: float) -> bool:
        return h4_check(problem, with_r(problem, design, r), fc).verdict == "holds"

    r_ok = [v for v in (region_r.get("worst-case-search"), region_r.get("sampled"))
            if v is not None]

    def a2(r: float) -> bool:
        return bool(r_ok) and r <= min(r_ok)

    q["rmap"] = rmap(inp, h4=h4, a2=a2, r_grid=r_grid, eta_grid=eta_grid)
    return StageResult(quantities=q)


def with_r(problem: Problem, design: Design, r: float) -> Design:
    """``design`` with another radius ``r`` (``d`` kept)."""
    return design.replace(r=float(r))
