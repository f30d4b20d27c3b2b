"""Terminal ingredients: ``P``, ``kappa = -K e`` and the region ``X_r`` (docs/math.md §5.4, 6).

Design methods (``terminal.design``):

* ``"given"``: ``P`` from ``weights.P`` (the paper's diagonal one), ``K`` the single LQR gain
  (:func:`~stmpc_verify.offline.terminal.lqr.lqr_single`) in the scenario's frame; ``r`` is *not*
  computed here (``None``: the scenario's ``r`` is used and checked by the conditions).
* ``"lqr"``: ``K`` the single LQR gain on the average linearisation; ``P = (1 + rho) P_ric``
  with ``P_ric`` its Riccati solution, i.e. the Riccati solution of the weights
  ``(1 + rho) Q, (1 + rho) R`` (same gain), so that ``V_dot + E = -rho E`` at the design point
  and the decrease has a margin elsewhere; ``rho`` =
  :data:`~stmpc_verify.offline.terminal.sdp.COST_MARGIN`.
* ``"lqr-scheduled"``: LQR at every reference sample; ``V`` needs one constant ``P`` for
  Assumption 2, so ``P = (1 + rho) mean_i P_i`` and ``K = mean_i K_i``; the schedule
  ``(t_i, K_i)`` is kept in ``info["schedule"]``.
* ``"sdp"``: the common-Lyapunov LMI of :mod:`~stmpc_verify.offline.terminal.sdp` over
  ``terminal.reference_samples`` linearisations on ``[0, duration + T]``.
* ``"lognorm-codesign"``: the same LMIs plus the log-norm LMIs of
  :mod:`~stmpc_verify.offline.terminal.metric` at ``terminal.codesign_samples`` seeded Jacobian
  samples of the operating set (docs/metric-codesign.md): a metric with a small log-norm.

For the computed designs ``r`` is the largest radius of :func:`terminal_region` at the best
available evidence level: ``sound`` when the interval-Hessian test certified a radius, else
``worst-case-search`` (named in ``r_level``). A worst-case-search radius is a local-search
result and depends on the seed of its starts, so the design radius is not the search radius
itself but :func:`robust_radius`: ``RADIUS_SAFETY`` times it, re-verified (sampled and
worst-case search with ``RECHECK_STARTS_FACTOR`` times the starts) under
``RECHECK_SEEDS`` seeds independent of the search seed, and shrunk (halving, then
bisection) until every re-check holds (record: ``info["radius"]``). A computed design
without a positive radius raises :class:`~stmpc_verify.core.errors.SolverError` from
:func:`design_terminal`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.terminal.linearize import (
    linearizations,
    linearize_error,
    linearize_system,
)
from stmpc_verify.offline.terminal.lqr import chen_allgower_P, lqr_gain, lqr_schedule, lqr_single
from stmpc_verify.offline.terminal.region import RegionResult, assumption2_evidence, terminal_region
from stmpc_verify.offline.terminal.region_levels import (
    assumption2_sampled,
    assumption2_sound,
    assumption2_worst_case,
    input_admissibility,
    input_radius,
)
from stmpc_verify.offline.terminal.sdp import (
    COST_MARGIN,
    SDPResult,
    recheck,
    recheck_dense,
    solve_common_lyapunov,
)
from stmpc_verify.offline.terminal.system import TerminalSystem, terminal_system

__all__ = [
    "TerminalResult", "TerminalSystem", "RegionResult", "SDPResult", "design_terminal",
    "compute_terminal", "terminal_system", "linearize_error", "linearize_system",
    "linearizations", "lqr_gain", "lqr_single", "lqr_schedule", "chen_allgower_P",
    "solve_common_lyapunov", "recheck", "terminal_region", "assumption2_evidence",
    "assumption2_sampled", "assumption2_worst_case", "assumption2_sound",
    "input_admissibility", "input_radius", "clear_cache", "robust_radius", "RADIUS_SAFETY",
]

_CACHE: dict[str, TerminalResult] = {}

#: Safety factor between the worst-case-search radius and the design radius (and between
#: successive re-check trials).
RADIUS_SAFETY = 0.9
#: Number of independent seeds of the re-check at the design radius.
RECHECK_SEEDS = 2
#: The re-check runs the worst-case search with this many times the scenario's starts.
RECHECK_STARTS_FACTOR = 2
#: Shrink factor after a failed re-check, and the largest number of shrink steps before the
#: design is declared without a region.
RECHECK_SHRINK = 0.5
RECHECK_MAX_TRIALS = 12
#: Geometric bisections between the confirmed and the last failed radius.
RECHECK_BISECTIONS = 3
#: With ``terminal.radius_rule = "bisection"``: at most this many bisections, stopping when
#: the failed and the confirmed radius are within :data:`RADIUS_RTOL`.
RECHECK_BISECTIONS_FINE = 10
RADIUS_RTOL = 0.01
#: Extra entropy word that makes the re-check seeds independent of the search seed (and of
#: the seeds the certificate spawns from the scenario seed).
_RECHECK_ENTROPY = 0xA2A2


@dataclass
class TerminalResult:
    """Terminal ingredients of one scenario.

    Attributes
    ----------
    P, K : arrays
        ``V = e^T P e``, ``kappa = -K e`` in ``frame`` coordinates.
    frame : str
    method : str
        ``terminal.design``.
    label : str
    r : float or None
        Largest region radius at level ``r_level`` (``None`` for ``"given"``).
    r_level : str or None
    region : RegionResult or None
    info : dict
        Solver status/residuals/re-check (SDP), LQR point, schedule.
    timings : dict
        Seconds per stage.
    usable : bool
        False when a computed design found no positive radius.
    """

    P: np.ndarray
    K: np.ndarray
    frame: str
    method: str
    label: str
    r: float | None
    r_level: str | None = None
    region: RegionResult | None = None
    info: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    usable: bool = True

    def to_data(self) -> dict[str, Any]:
        from stmpc_verify.offline.terminal.region import _jsonable

        return {"P": self.P.tolist(), "K": self.K.tolist(), "frame": self.frame,
                "method": self.method, "label": self.label, "r": self.r,
                "r_level": self.r_level, "usable": self.usable,
                "eig_P": np.linalg.eigvalsh(self.P).tolist(),
                "region": None if self.region is None else self.region.to_data(),
                "info": _jsonable(self.info), "timings": self.timings}


def clear_cache() -> None:
    """Forget every cached :class:`TerminalResult` of this process."""
    _CACHE.clear()


def compute_terminal(problem: Problem) -> TerminalResult:
    """Compute the terminal ingredients of ``terminal.design`` (module docstring); no cache,
    no exception for an unusable region (see :attr:`TerminalResult.usable`)."""
    sc = problem.scenario
    ts = sc.terminal
    frame = ts.frame
    timings: dict[str, float] = {}
    tic = time.perf_counter()
    system = terminal_system(problem, frame)
    timings["build"] = time.perf_counter() - tic
    n_ref = ts.reference_samples
    info: dict[str, Any] = {}
    tic = time.perf_counter()
    if ts.design == "given":
        if problem.P_given is None:
            raise ScenarioError("weights.P", "terminal.design = 'given' needs weights.P")
        K, _, linfo = lqr_single(system, n_ref)
        info["lqr"] = linfo
        timings["lqr"] = time.perf_counter() - tic
        return TerminalResult(P=np.asarray(problem.P_given, float), K=K, frame=frame,
                              method="given", label="given P (scenario weights.P), LQR K",
                              r=None, info=info, timings=timings)
    if ts.design == "lqr":
        K, Pr, linfo = lqr_single(system, n_ref)
        P = (1.0 + COST_MARGIN) * Pr
        info["lqr"] = {**linfo, "cost_margin": COST_MARGIN}
        label = "LQR (average linearisation)"
        timings["lqr"] = time.perf_counter() - tic
    elif ts.design == "chen-allgower":
        tref = system.times(n_ref)
        As, Bs, Qs = linearizations(system, tref)
        A, B, Q = np.mean(As, axis=0), np.mean(Bs, axis=0), np.mean(Qs, axis=0)
        Q = 0.5 * (Q + Q.T)
        kappa = ts.kappa_shift
        if kappa is None:
            K0, _ = lqr_gain(A, B, Q, system.R)
            kappa = -0.5 * float(np.max(np.linalg.eigvals(A - B @ K0).real))
        K, P = chen_allgower_P(A, B, Q, system.R, kappa)
        info["chen_allgower"] = {"kappa": kappa, "point": "average linearisation",
                                 "samples": int(tref.size)}
        label = f"Chen-Allgower (kappa = {kappa:.4g}, average linearisation)"
        timings["lqr"] = time.perf_counter() - tic
    elif ts.design == "lqr-scheduled":
        sch = lqr_schedule(system, n_ref)
        P = (1.0 + COST_MARGIN) * np.mean(sch["P"], axis=0)
        K = np.mean(sch["K"], axis=0)
        info["schedule"] = {"t": sch["t"].tolist(), "K": [k.tolist() for k in sch["K"]]}
        info["lqr"] = {"point": "mean of the schedule", "cost_margin": COST_MARGIN}
        label = "LQR schedule (mean gain, mean Riccati P)"
        timings["lqr"] = time.perf_counter() - tic
    elif ts.design == "lognorm-codesign":
        from stmpc_verify.offline.terminal.metric import design_codesign

        P, K, label = design_codesign(problem, system, info, timings)
    else:  # sdp
        tref = system.times(n_ref)
        points = None
        if ts.box_vertices:
            points, info["box_vertices"] = box_vertices(system, np.asarray(ts.box_halfwidth))
        As, Bs, Qs = linearizations(system, tref, points)
        timings["linearize"] = time.perf_counter() - tic
        tic = time.perf_counter()
        res = solve_common_lyapunov(As, Bs, Qs, system.R, system.u_d_at(system.times(2001)),
                                    system.u_lb, system.u_ub, objective=ts.objective,
                                    solver=ts.sdp_solver)
        timings["sdp"] = time.perf_counter() - tic
        P, K = res.P, res.K
        info["sdp"] = {"status": res.status, "solver": res.solver, "objective": res.objective,
                       "decay": res.decay, "recheck": res.recheck, **res.info}
        # Re-check between the SDP samples (4x denser grid), plain numpy: reported, and an
        # answer that fails it is not used.
        info["sdp"]["recheck_dense"] = recheck_dense(system, P, K, n_ref, points, res.solver)
        label = f"SDP common Lyapunov ({ts.objective}, {res.solver})"
    tic = time.perf_counter()
    region = terminal_region(problem, P, K, frame)
    timings["region"] = time.perf_counter() - tic
    timings["region_stages"] = dict(region.timings)
    r, level = region.best()
    if level == "worst-case-search" and r > 0:
        tic = time.perf_counter()
        r, info["radius"] = robust_radius(problem, P, K, frame, r)
        timings["radius_recheck"] = time.perf_counter() - tic
    return TerminalResult(P=P, K=K, frame=frame, method=ts.design, label=label, r=r,
                          r_level=level, region=region, info=info, timings=timings,
                          usable=r > 0)


#: Most box coordinates whose vertices the SDP covers (2**k linearisations per time sample).
MAX_BOX_COORDINATES = 6


def box_vertices(system: TerminalSystem, halfwidth: np.ndarray
                 ) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Vertices of the error box ``|e_i| <= h_i`` over the coordinates the linearisation
    depends on (docs/math.md §6, "over vertices of a box of error states").

    A coordinate is kept when moving it to its bound changes ``A`` or ``B`` at some of a few
    reference times (for the AUV: heading and the three velocities, not the position); the
    others do not change the linearisation, so their vertices would repeat LMIs.

    Raises
    ------
    ScenarioError
        When more than :data:`MAX_BOX_COORDINATES` coordinates matter (too many LMIs).
    """
    import itertools

    if halfwidth.shape != (system.nx,):
        raise ScenarioError("terminal.box_halfwidth",
                            f"has {halfwidth.size} entries, expected {system.nx}")
    probe = system.times(5)
    base = [linearize_system(system, float(t)) for t in probe]
    active = []
    for i in range(system.nx):
        e = np.zeros(system.nx)
        e[i] = halfwidth[i]
        for (A0, B0), t in zip(base, probe, strict=True):
            A1, B1 = linearize_system(system, float(t), e)
            if not (np.allclose(A1, A0, rtol=1e-12, atol=1e-12)
                    and np.allclose(B1, B0, rtol=1e-12, atol=1e-12)):
                active.append(i)
                break
    if len(active) > MAX_BOX_COORDINATES:
        raise ScenarioError("terminal.box_vertices", f"the linearisation depends on "
                            f"{len(active)} coordinates: 2**{len(active)} vertices per sample "
                            f"is too many (at most {MAX_BOX_COORDINATES} coordinates)")
    points = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(active)):
        e = np.zeros(system.nx)
        e[active] = np.asarray(signs) * halfwidth[active]
        points.append(e)
    return points, {"coordinates": active, "halfwidth": halfwidth.tolist(),
                    "n_vertices": len(points)}


def robust_radius(problem: Problem, P: np.ndarray, K: np.ndarray, frame: str,
                  r_search: float) -> tuple[float, dict[str, Any]]:
    """Design radius from a worst-case-search radius (docs/math.md §5.4, Assumption 2(2)).

    ``r = RADIUS_SAFETY * r_search``; Assumption 2(2) is re-checked at ``r`` (sampled level
    and worst-case search with ``RECHECK_STARTS_FACTOR`` times the starts) under each of
    ``RECHECK_SEEDS`` seeds drawn from ``SeedSequence((scenario seed, _RECHECK_ENTROPY))``,
    independent of the search seed. If any re-check fails, ``r`` is halved
    (``RECHECK_SHRINK``) until every re-check holds (at most ``RECHECK_MAX_TRIALS`` steps; then
    ``r = 0``), followed by ``RECHECK_BISECTIONS`` geometric bisections towards the last failed
    radius. A radius the re-check does not confirm is never returned.

    With ``terminal.radius_rule = "bisection"`` the first trial is ``r_search`` itself and the
    geometric bisection runs until the confirmed and the failed radius are within
    ``RADIUS_RTOL`` (at most ``RECHECK_BISECTIONS_FINE`` steps) instead of a fixed 0.9 factor.

    Returns
    -------
    (float, dict)
        The design radius and the record (``r_search``, ``factor``, ``seeds``, ``trials``).
    """
    sc = problem.scenario
    ss = np.random.SeedSequence([int(sc.seed), _RECHECK_ENTROPY])
    seeds = [int(c.generate_state(1)[0]) for c in ss.spawn(RECHECK_SEEDS)]
    starts = RECHECK_STARTS_FACTOR * sc.terminal.worst_case_starts
    trials: list[dict[str, Any]] = []

    def confirmed(r: float) -> bool:
        worst, ok = -np.inf, True
        for s in seeds:
            ev = assumption2_evidence(problem, P, K, frame, r, seed=s, starts=starts,
                                      levels=("sampled", "worst-case-search"))
            worst = max(worst, float(ev["sampled"]["max_value"]),
                        float(ev["worst-case-search"]["max_value"]))
            ok = ok and bool(ev["sampled"]["holds"]) and bool(ev["worst-case-search"]["holds"])
        trials.append({"r": r, "max_value": worst, "holds": ok})
        return ok

    bisection = sc.terminal.radius_rule == "bisection"
    accepted, bad = 0.0, (1.0 if bisection else RADIUS_SAFETY) * float(r_search)
    if confirmed(bad):
        accepted = bad
    else:
        r = bad
        for _ in range(RECHECK_MAX_TRIALS):
            r *= RECHECK_SHRINK
            if confirmed(r):
                accepted = r
                break
            bad = r
        if accepted > 0:   # geometric bisection between the confirmed and the failed radius
            for _ in range(RECHECK_BISECTIONS_FINE if bisection else RECHECK_BISECTIONS):
                if bisection and bad / accepted < 1 + RADIUS_RTOL:
                    break
                mid = (accepted * bad) ** 0.5
                if confirmed(mid):
                    accepted = mid
                else:
                    bad = mid
    rec = {"r_search": float(r_search), "r": accepted,
           "factor": 1.0 if bisection else RADIUS_SAFETY, "radius_rule": sc.terminal.radius_rule,
           "seeds": seeds, "starts": starts, "trials": trials,
           "rule": "RADIUS_SAFETY * r_search if the re-check confirms it; else halve until it "
                   "does, then RECHECK_BISECTIONS geometric bisections towards the last "
                   "failed radius; every returned radius passed sampling and the worst-case "
                   "search under every independent re-check seed"}
    return accepted, rec


def design_terminal(problem: Problem) -> TerminalResult:
    """Terminal ingredients of the scenario, cached per process by the scenario's sha256.

    Raises
    ------
    ScenarioError
        Bad terminal settings.
    SolverError
        LQR/SDP failure, a failed SDP re-check, or a computed design with no positive radius.
    """
    key = problem.scenario.sha256()
    hit = _CACHE.get(key)
    if hit is None:
        hit = compute_terminal(problem)
        _CACHE[key] = hit
    if not hit.usable:
        raise SolverError("terminal-region", "no-region",
                          f"{hit.label}: no radius r > 0 with H4 and V_dot + E <= 0 "
                          f"(region notes: {'; '.join(hit.region.notes) if hit.region else ''})")
    return hit
