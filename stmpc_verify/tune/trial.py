"""One trial, run in a worker: scenario data in, plain result data out (docs/tune.md §3).

``evaluate`` builds the trial scenario from the user's scenario data and the trial's updates,
certifies it (``fail_fast=True`` when :func:`stmpc_verify.offline.certify.certify` offers it, so the
cheap stages decide first), and only for a certified design runs the closed loop from the
scenario's ``x0`` under its disturbance profile. Nothing unpicklable crosses the process
boundary: arguments and result are dicts, lists and numbers. Each worker process keeps its
built problems in a small cache keyed on the scenario's sha256 (never on ``id``).
"""

from __future__ import annotations

import copy
import inspect
import math
import time
from collections import OrderedDict
from typing import Any

from stmpc_verify.core.errors import ScenarioError, SolverError

#: Built problems per worker process, keyed on the scenario's sha256.
_PROBLEMS: OrderedDict[str, Any] = OrderedDict()
_PROBLEM_CACHE_SIZE = 4
#: Placeholder objective values of a trial that has none (infeasible); never reported as
#: results (``feasible`` is false and the constraint is violated).
WORST = {"ocp_solves": 1e12, "position_rmse": 1e12, "delta_min": 0.0, "log10_eta_max": -400.0}


def _problem(sc: Any) -> Any:
    from stmpc_verify.core.problem import build

    key = sc.sha256()
    if key not in _PROBLEMS:
        _PROBLEMS[key] = build(sc)
        while len(_PROBLEMS) > _PROBLEM_CACHE_SIZE:
            _PROBLEMS.popitem(last=False)
    return _PROBLEMS[key]


def _certify(sc: Any, fail_fast: bool) -> Any:
    from stmpc_verify.offline.certify import certify

    params = inspect.signature(certify).parameters
    kw: dict[str, Any] = {}
    if "fail_fast" in params:
        kw["fail_fast"] = fail_fast
    if "show_progress" in params:
        kw["show_progress"] = False
    return certify(sc, **kw)


def failed_required(cert: Any) -> list[dict[str, Any]]:
    """The required checks of ``cert`` that do not hold at their level, with their amounts."""
    required = cert.solver_settings.get("required", {})
    out = []
    by = {c.id: c for c in cert.checks}
    for cid in required:
        c = by.get(cid)
        if c is None:
            out.append({"id": cid, "verdict": "missing", "margin": None, "value": None,
                        "threshold": None, "sense": None, "note": "not evaluated"})
        elif c.verdict == "inconclusive" and "fail-fast" in (c.note or ""):
            continue  # not computed: an earlier stage already failed (certify fail_fast)
        elif c.verdict != "holds" or c.evidence is None \
                or c.evidence.rank < _rank(required[cid]):
            out.append({"id": cid, "verdict": c.verdict if c.verdict != "holds"
                        else "holds-weakly", "margin": c.margin, "value": c.value,
                        "threshold": c.threshold, "sense": c.sense,
                        "note": (c.note or "")[:200]})
    if not out and cert.verdict != "certified":  # never let an uncertified design pass
        out.append({"id": "verdict", "verdict": cert.verdict, "margin": None, "value": None,
                    "threshold": None, "sense": None,
                    "note": "; ".join(cert.verdict_reasons)[:200]})
    return out


def _rank(level: str) -> int:
    from stmpc_verify.core.certificate import Evidence

    return Evidence(level).rank


def constraint_value(failed: list[dict[str, Any]]) -> float:
    """``0`` when nothing failed, else the number of failed required checks plus a relative
    deficit in ``[0, 1)`` (optuna: ``<= 0`` is feasible)."""
    if not failed:
        return 0.0
    deficit = 0.0
    for f in failed:
        m, t = f.get("margin"), f.get("threshold")
        if m is not None and m < 0:
            deficit += -m / (abs(t) + 1.0) if t is not None else 1.0
        else:
            deficit += 1.0
    return float(len(failed)) + 1.0 - math.exp(-deficit)


def apply_updates(data: dict[str, Any], updates: dict[str, Any]) -> dict[str, Any]:
    """A deep copy of scenario ``data`` with dotted-path ``updates`` (as
    :meth:`~stmpc_verify.core.scenario.Scenario.with_updates`, validated once by the caller)."""
    out = copy.deepcopy(data)
    for path, value in updates.items():
        node = out
        keys = path.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return out


def eta_limiting(failed: list[dict[str, Any]], blockers: list[str], *, no_eta: bool
                 ) -> list[dict[str, Any]]:
    """What keeps a design from any certifiable eta (``--maximise-eta``).

    Parameters
    ----------
    failed : list of dict
        Required checks failing at the declared eta (:func:`failed_required`).
    blockers : list of str
        The certificate's ``eta_max_blockers`` (checks, or reasons, independent of eta).
    no_eta : bool
        The eta-dependent closed forms hold at no eta (``eta_max_closed_form`` is None).

    Returns
    -------
    list of dict
        The blockers, plus, with ``no_eta``, every failed eta-dependent check (noted).
    """
    keep = set(blockers)
    out = []
    for f in failed:
        if f["id"] in keep:
            out.append(f)
        elif no_eta:
            out.append({**f, "note": "fails at every eta (no eta_max of the closed forms)"})
    seen = {f["id"] for f in out}
    out += [{"id": b, "verdict": "blocks", "margin": None, "value": None, "threshold": None,
             "sense": None, "note": b} for b in blockers if b not in seen]
    return out


def evaluate(base: dict[str, Any], updates: dict[str, Any], mode: str) -> dict[str, Any]:
    """Certify (and for survivors simulate) one trial design.

    Parameters
    ----------
    base : dict
        The user's resolved scenario (``Scenario.to_data()``).
    updates : dict
        Dotted updates of the trial (:meth:`SearchSpace.updates`).
    mode : {"design", "maximise-eta"}
        ``design``: constraint = certified at the declared eta, objectives from the closed
        loop; ``maximise-eta``: constraint = some eta certifiable, objective ``eta_max``.

    Returns
    -------
    dict
        ``feasible``, ``constraint``, ``objectives``, ``failed`` (required checks with their
        margins), ``stage_times``, ``verdict``, ``scenario`` and, when feasible,
        ``certificate`` (data); ``error`` for an invalid parameter combination.
    """
    from stmpc_verify.core.scenario import scenario_from_data

    t0 = time.perf_counter()
    times: dict[str, float] = {}
    res: dict[str, Any] = {"feasible": False, "objectives": {}, "failed": [], "error": None,
                           "certificate": None, "scenario": None, "verdict": None}
    try:
        sc = scenario_from_data(apply_updates(base, updates), source="tune trial")
    except ScenarioError as exc:
        res.update(error=f"invalid combination: {exc}", constraint=100.0,
                   failed=[{"id": "scenario", "verdict": "invalid", "margin": None,
                            "value": None, "threshold": None, "sense": None,
                            "note": str(exc)}])
        times["scenario"] = time.perf_counter() - t0
        return _finish(res, mode, times, t0)
    res["scenario"] = sc.to_data()
    times["scenario"] = time.perf_counter() - t0
    try:
        cert = _certify(sc, fail_fast=(mode == "design"))
    except (SolverError, ScenarioError) as exc:
        res.update(error=f"certify failed: {exc}", constraint=100.0,
                   failed=[{"id": "certify", "verdict": "error", "margin": None,
                            "value": None, "threshold": None, "sense": None,
                            "note": str(exc)[:200]}])
        return _finish(res, mode, times, t0)
    stage_times = getattr(cert, "stage_times", None) or cert.timings
    times.update({f"certify.{k}": float(v) for k, v in stage_times.items() if k != "total"})
    res["verdict"] = cert.verdict
    q = cert.quantities
    from stmpc_verify.core.design import Design

    design = Design.from_data(q["design"]) if "design" in q else None
    res["failed"] = failed_required(cert)
    eta_max = q.get("eta_max")
    res["eta_max"] = eta_max
    res["eta_max_blockers"] = list(q.get("eta_max_blockers") or [])
    res["delta_min"] = None if design is None else float(design.delta_min)
    if mode == "maximise-eta":
        # what blocks every eta: the certificate's eta_max blockers (not the eta checks)
        res["failed_at_declared_eta"] = [f["id"] for f in res["failed"]]
        res["eta_max_closed_form"] = q.get("eta_max_closed_form")
        res["failed"] = eta_limiting(res["failed"], res["eta_max_blockers"],
                                     no_eta=res["eta_max_closed_form"] is None
                                     and "closed_form_inputs" in q)
        ok = eta_max is not None and eta_max > 0
        res["constraint"] = 0.0 if ok else constraint_value(res["failed"]) or 1.0
        res["feasible"] = ok
        res["objectives"] = {"log10_eta_max": math.log10(eta_max) if ok
                             else WORST["log10_eta_max"]}
        if ok:
            res["certificate"] = cert.to_data()
        return _finish(res, mode, times, t0)
    res["constraint"] = constraint_value(res["failed"])
    if cert.verdict == "certified" and design is not None:
        t1 = time.perf_counter()
        try:
            from stmpc_verify.runtime.simulate import simulate

            summ = simulate(_problem(sc), design, "stmpc").summary
        except (SolverError, ScenarioError) as exc:
            res["error"] = f"closed loop failed: {exc}"
            res["constraint"] = 1.0
            summ = None
        times["simulate"] = time.perf_counter() - t1
        if summ is not None:
            res["feasible"] = True
            res["certificate"] = cert.to_data()
            res["summary"] = {k: summ.get(k) for k in (
                "ocp_solves", "solves_before_Xr", "t_enter_Xr", "samples", "failures",
                "soft_solves", "fallback_steps")}
            rmse = summ["tracking"]["position_rmse"]
            res["objectives"] = {"ocp_solves": float(summ["ocp_solves"]),
                                 "position_rmse": float(rmse) if rmse is not None else 1e12,
                                 "delta_min": res["delta_min"]}
    return _finish(res, mode, times, t0)


def _finish(res: dict[str, Any], mode: str, times: dict[str, float], t0: float
            ) -> dict[str, Any]:
    """Placeholder objectives for a trial without any (never reported: it is infeasible)."""
    keys = ("log10_eta_max",) if mode == "maximise-eta" else (
        "ocp_solves", "position_rmse", "delta_min")
    if not res["feasible"]:
        res["objectives"] = {k: WORST[k] for k in keys}
    res["stage_times"] = times
    res["seconds"] = time.perf_counter() - t0
    return res
