"""Stage ``region``: Assumption 2 on ``X_r`` (sampled / worst-case search / sound), the
structural check and H4 (docs/math.md §5.4)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import SolverError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import rounded
from stmpc_verify.offline.certify.results import FrameConstants, StageResult
from stmpc_verify.offline.conditions import (
    h4_input_admissibility,
    lyapunov_region,
    lyapunov_structural,
)


# -- stage 4: Assumption 2 and H4 --------------------------------------------------------------
def structural_check(problem: Problem, design: Design, fc: FrameConstants) -> Check:
    """Candidates for :func:`lyapunov_structural`: coordinate axes of the design frame at
    half the radius, at a few reference times, with ``V_dot`` at several inputs."""
    sys = fc.system
    P = design.P
    nx, nu = sys.nx, sys.nu
    ts = sys.times(7)
    span = np.maximum(np.abs(sys.u_ub - sys.u_lb), 1.0)
    inputs = [np.zeros(nu)] + [s * 0.1 * span[j] * np.eye(nu)[j] for j in range(nu)
                               for s in (1.0, -1.0)]
    cands = []
    for t in ts:
        Qe = sys.Q_at(float(t))
        for i in range(nx):
            e = np.zeros(nx)
            e[i] = 0.5 * design.r / math.sqrt(P[i, i])
            vd = [2.0 * float(e @ P @ np.array(sys.F(e, u, float(t))).ravel()) for u in inputs]
            spread = max(abs(v - vd[0]) for v in vd) / (1.0 + abs(vd[0]))
            cands.append({"t": float(t), "direction": i, "x_e": e.tolist(), "vdot": vd[0],
                          "vdot_spread": spread, "state_cost": float(e @ Qe @ e)})
    return lyapunov_structural(cands)


def require_level(check: Check, level: str) -> Check:
    """``A2.region`` under ``terminal.region_evidence = "sound"`` (docs/sound-region.md §6):
    a pass below the sound level becomes ``inconclusive`` (never ``holds``); a fail stays."""
    if level != "sound" or check.verdict != "holds" or check.evidence in (Evidence.SOUND,
                                                                          Evidence.ANALYTIC):
        return check
    note = (f"terminal.region_evidence = 'sound': Assumption 2(2) at r = {check.data['r']:.6g} "
            f"holds only at the {check.evidence.value} level; {check.note}").strip("; ")
    return check.model_copy(update={"verdict": "inconclusive", "margin": None, "note": note})


def region_stage(problem: Problem, design: Design, term: Any, fc: FrameConstants,
                 seed: int) -> StageResult:
    """Stage ``region``: the structural check, ``A2.region`` at the design's ``r`` and H4; an
    engine that fails leaves ``A2.region`` ``inconclusive`` with the reason (a note says so).

    Parameters
    ----------
    problem : Problem
    design : Design
    term : TerminalResult
        The terminal ingredients (their region search is reused on the same ``P``, ``K``).
    fc : FrameConstants
    seed : int
        Seed of the sampled level and the worst-case starts.

    Returns
    -------
    StageResult
        The checks and ``quantities.region``.
    """
    checks = [structural_check(problem, design, fc)]
    notes: list[str] = []
    quantities: dict[str, Any] = {}
    try:
        check, quantities = region_checks(problem, design, term, seed)
        checks.append(check)
    except (SolverError, ImportError) as exc:
        notes.append(f"region stage failed: {exc!r}")
        checks.append(lyapunov_region(r=design.r, evidence=None,
                                      reason=f"engine error: {exc!r}"))
    checks.append(h4_check(problem, design, fc))
    return StageResult(checks=checks, quantities=quantities, notes=notes)


def region_checks(problem: Problem, design: Design, term: Any, seed: int
                  ) -> tuple[Check, dict[str, Any]]:
    """A2.region at the design's ``r`` (evidence per level, the engine's
    ``assumption2_evidence``) and the largest radius per level (``terminal_region``; reused
    from the terminal design when it computed one): the check and ``quantities.region``."""
    from stmpc_verify.offline.terminal.region import (
        SOUND_RECORD_KEYS,
        RegionResult,
        assumption2_evidence,
        terminal_region,
    )

    reg = term.region
    same = (isinstance(reg, RegionResult) and getattr(term, "frame", None) == design.frame
            and np.array_equal(getattr(term, "P", None), design.P)
            and np.array_equal(getattr(term, "K", None), design.K))
    # the radius search's sound branch and bound on these P, K (reused at r when it covers r)
    proved = ((reg.worst.get("sound") or {}).get("ray") if same else None)
    ev = assumption2_evidence(problem, design.P, design.K, design.frame, design.r, seed=seed,
                              sound_proved=proved)
    check = lyapunov_region(
        r=design.r, evidence=ev,
        method="dense sampling of X_r x t (seeded), multi-start IPOPT worst-case search, "
               "interval-Hessian test and the branch and bound of the origin Taylor or "
               "ray-wise bound (stmpc_verify.offline.terminal.region, docs/sound-region.md)")
    check = require_level(check, problem.scenario.terminal.region_evidence)
    if not isinstance(reg, RegionResult):
        reg = terminal_region(problem, design.P, design.K, design.frame, seed=seed)
    rs = {k: (None if v is None else float(v)) for k, v in reg.r.items()}
    out: dict[str, Any] = {"r_by_level": rs, "r_input": float(reg.r_input),
                           "r_level": check.evidence.value if check.verdict == "holds"
                           else None,
                           "required_level": problem.scenario.terminal.region_evidence,
                           "timings": reg.timings, "notes": reg.notes,
                           "worst": {k: {kk: vv for kk, vv in v.items()
                                         if kk in ("r", "max_value", "argmax_t", "starts",
                                                   "seed", "statuses")}
                                     for k, v in reg.worst.items()}}
    snd = ev.get("sound") or {}
    if "leaves" in snd or "reason" in snd:   # a branch and bound ran (docs/sound-region.md §6, §10)
        out["sound_ray"] = {k: snd.get(k) for k in SOUND_RECORD_KEYS + ("reused",)}
    smp = ev.get("sampled")
    if smp is not None:
        E = np.asarray(smp["e"], float)
        vals = np.asarray(smp["values"], float)
        rng = np.random.default_rng(0)
        idx = rng.choice(E.shape[1], size=min(400, E.shape[1]), replace=False)
        idx = np.union1d(idx, np.argsort(vals)[-20:])
        out["plot_points"] = rounded(E[:, idx].T)
        out["plot_values"] = rounded(vals[idx])
    worst = [(v["argmax_e"], float(v["max_value"])) for k, v in ev.items()
             if k in ("sampled", "worst-case-search") and v.get("argmax_e") is not None]
    if worst:
        out["worst_points"] = [w[0] for w in worst]
        out["worst_values"] = [w[1] for w in worst]
    return check, {"region": out}


def h4_check(problem: Problem, design: Design, fc: FrameConstants) -> Check:
    """H4 (input admissibility of ``kappa`` on ``X_r``) on the frame grid."""
    return h4_input_admissibility(
        tau_d=fc.u_d, K=design.K, P=design.P, r=design.r, u_lb=problem.model.u_lb,
        u_ub=problem.model.u_ub, times=fc.times, evidence=Evidence.WORST_CASE,
        method=f"exact maximum over the ellipsoid; {len(fc.times)}-point time grid over "
               "the simulation plus one horizon")
