"""Stage ``lipschitz``: the trigger's ``L`` and the full report ``l2``, ``L_P``, ``mu``
(sampled, extreme-value, sound), the validity checks of ``L`` and the containment check
``lipschitz.set`` (docs/math.md §5.1)."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from stmpc_verify.core.certificate import Check
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import rounded
from stmpc_verify.offline.certify.results import LipschitzStage, StageResult
from stmpc_verify.offline.conditions import (
    lipschitz_paper_value,
    lipschitz_validity,
    lognorm_segment,
    lognorm_validity,
    operating_set_containment,
    reachable_radius,
)
from stmpc_verify.offline.design import paper_constant


# -- stage 3: Lipschitz -----------------------------------------------------------------------
def lipschitz_report(problem: Problem, term: Any, seed: int) -> LipschitzStage:
    """Compute the Lipschitz report of ``term.P`` in ``term.frame`` and the trigger's ``L``
    from it (the paper's value when ``lipschitz.use = "paper"``), with the validity checks and
    ``quantities.lipschitz``.

    Parameters
    ----------
    problem : Problem
    term : TerminalResult
        The terminal ingredients (``P``, ``frame``).
    seed : int
        Seed of the sampled and extreme-value estimates.

    Returns
    -------
    LipschitzStage
        ``L``, its evidence and label, the report, and for the ``lognorm`` form ``mu``.
    """
    from stmpc_verify.offline.lipschitz import lipschitz_constants, trigger_constant_from_report

    sc = problem.scenario
    rep = lipschitz_constants(problem, term.P, term.frame, seed=seed)
    L, ev, source = paper_constant(problem) or trigger_constant_from_report(rep, term.frame)
    lip: dict[str, Any] = {}
    for q in ("l2", "LP", "mu"):
        lip[q] = {}
        for scope in ("set", "reference"):
            for m in ("sampled", "evt", "sound"):
                with contextlib.suppress(KeyError):
                    e = rep.get(q, m, scope)
                    lip[q][f"{m}_{scope}"] = e.value
        lip[q]["labels"] = {m: rep.get(q, m, "set").label for m in ("sampled", "evt", "sound")
                            if _has(rep, q, m)}
    lip["used"] = {"value": L, "source": source, "evidence": ev.check_level}
    lip["paper"] = sc.lipschitz.paper_value
    lip["operating_set"] = rep.operating_set
    prof = rep.profile
    step = max(1, len(prof["t"]) // 200)
    lip["profile"] = {k: rounded(v[::step], 6) for k, v in prof.items()}
    lip["report"] = {"timings": rep.timings, "notes": rep.notes}
    smp = rep.get("LP", "sampled", "set")
    snd = rep.get("LP", "sound", "set")
    checks = [lipschitz_validity(L=L, source=source, sampled_max=smp.value, sound=snd.value,
                                 samples=smp.samples, seed=smp.seed)]
    mu = mu_ev = None
    mu_src = ""
    if sc.trigger.bound == "lognorm":
        mu, mu_ev, mu_src, check = _lognorm(problem, rep, term.frame)
        lip["used_mu"] = {"value": mu, "source": mu_src, "evidence": mu_ev}
        checks.append(check)
    if sc.lipschitz.paper_value is not None:
        checks.append(lipschitz_paper_value(l_f=float(sc.lipschitz.paper_value),
                                            sampled_max=smp.value, sound=snd.value))
    return LipschitzStage(checks=checks, quantities={"lipschitz": lip}, L=L, evidence=ev,
                          source=source, report=rep, mu=mu, mu_evidence=mu_ev,
                          mu_source=mu_src)


def _lognorm(problem: Problem, rep: Any, frame: str) -> tuple[float, str, str, Check]:
    """``mu`` of the ``lognorm`` form (docs/bound-forms.md §1), its evidence level and label,
    and its check (C1)."""
    from stmpc_verify.offline.lipschitz import lognorm_from_report

    if problem.scenario.lipschitz.use == "paper":
        raise ScenarioError("trigger.bound", "'lognorm' needs a computed mu; the paper gives "
                            "none (set lipschitz.use = 'computed')")
    mu, ev, src = lognorm_from_report(rep, frame)
    smp, snd = rep.get("mu", "sampled", "set"), rep.get("mu", "sound", "set")
    return mu, ev.value, src, lognorm_validity(mu=mu, source=src, sampled_max=smp.value,
                                               sound=snd.value, samples=smp.samples,
                                               seed=smp.seed)


def segment_check(rep: Any, set_check: Check) -> Check:
    """``lipschitz.segment`` (docs/bound-forms.md §1, (C2)) from the set's kind and
    ``lipschitz.set``."""
    return lognorm_segment(kind=rep.operating_set["kind"], set_check=set_check)


def _has(rep: Any, q: str, m: str) -> bool:
    try:
        rep.get(q, m, "set")
        return True
    except KeyError:
        return False


#: Time-grid points of ``lipschitz.set``.
SET_TIMES = 401


def reference_frames(problem: Problem, design: Design, n_times: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times, x_d, T)``: ``n_times`` points of ``[0, simulation.duration + T]``, the
    reference states there ``(n_t, nx)`` and the design's frame matrices ``(n_t, nx, nx)``."""
    times = np.linspace(0.0, problem.scenario.simulation.duration + problem.T, n_times)
    xd = problem.reference.state(times).T
    return times, xd, np.array([design.frame_matrix(problem, x) for x in xd])


def set_containment(problem: Problem, design: Design, rep: Any) -> Check:
    """``lipschitz.set``: the Lipschitz operating set contains the reachable errors."""
    oset = rep.operating_set
    times, xd, frames = reference_frames(problem, design, SET_TIMES)
    lower, upper = np.asarray(oset["z_lower"], float), np.asarray(oset["z_upper"], float)
    if oset["kind"] == "reference-box":
        centers, point = np.zeros_like(xd), problem.error(problem.x0, 0.0)
    else:
        centers, point = xd, problem.x0
    return operating_set_containment(
        P=design.P, frames=frames, rho=reachable_radius(design.r, design.d, problem.N),
        lower=lower, upper=upper, centers=centers, x0_point=point, times=times)


def set_checks(problem: Problem, design: Design, rep: Any) -> StageResult:
    """``lipschitz.set`` and, for the ``lognorm`` form, ``lipschitz.segment`` of ``design``.

    Parameters
    ----------
    problem : Problem
    design : Design
    rep : LipschitzReport
        The report of the ``lipschitz`` stage.

    Returns
    -------
    StageResult
    """
    contained = set_containment(problem, design, rep)
    checks = [contained]
    if design.bound == "lognorm":
        checks.append(segment_check(rep, contained))
    return StageResult(checks=checks)
