"""Assumption 2 (terminal ingredients), docs/math.md §5.4 and §6: the Lyapunov inequality
``V_dot + E <= 0`` on ``X_r`` under ``kappa``, for the nonlinear error dynamics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from stmpc_verify.core.certificate import Check, Evidence, inconclusive_check, make_check

_EQ = "Assumption 2; docs/math.md §5.4, §6"


def lyapunov_structural(candidates: Sequence[dict[str, Any]], *, tol: float = 1e-9) -> Check:
    """Input-blind directions (docs/math.md §6, "A structural fact about diagonal terminal costs").

    Each candidate is a point ``x_e`` in ``X_r`` with ``vdot_spread`` (how much ``V_dot =
    2 e^T P f_e`` changes over several inputs ``u_e``, relative to its size), ``vdot`` (its value
    at ``u_e = 0``) and ``state_cost`` ``||x_e||_Q^2``. Where ``V_dot`` does not depend on the
    input, ``V_dot + E >= V_dot + ||x_e||_Q^2`` for **every** law ``kappa`` (``E`` adds
    ``||kappa||_R^2 >= 0``), so a positive value there refutes Assumption 2 for every kappa.

    Fails (``analytic``: an exact counterexample) when such a point is found; holds at
    ``sampled`` level when none of the candidates is one.
    """
    blind = [c for c in candidates if float(c["vdot_spread"]) <= tol]
    worst = max(blind, key=lambda c: float(c["vdot"]) + float(c["state_cost"]), default=None)
    formula = ("max over input-blind x_e in X_r of V_dot(x_e) + ||x_e||_Q^2 <= 0 "
               "(V_dot independent of u_e)")
    if worst is None:
        return make_check(
            id="A2.structural", condition="A2", form="toolkit",
            title="No input-blind direction refutes the Lyapunov inequality", equation=_EQ,
            formula=formula, value=-math.inf, threshold=0.0, sense="<=",
            evidence=Evidence.SAMPLED, method="candidate directions (coordinate axes)",
            samples=len(candidates), note="no input-blind candidate found",
            data={"blind": 0})
    val = float(worst["vdot"]) + float(worst["state_cost"])
    return make_check(
        id="A2.structural", condition="A2", form="toolkit",
        title="No input-blind direction refutes the Lyapunov inequality", equation=_EQ,
        formula=formula, value=val, threshold=0.0, sense="<=",
        evidence=Evidence.ANALYTIC if val > 0 else Evidence.SAMPLED,
        method="candidate directions (coordinate axes); V_dot evaluated exactly",
        samples=len(candidates),
        note=("V_dot + E > 0 for every kappa at this point" if val > 0 else ""),
        data={"blind": len(blind), "x_e": list(map(float, worst.get("x_e", []))),
              "t": worst.get("t"), "direction": worst.get("direction")})


def lyapunov_region(*, r: float, evidence: Mapping[str, Mapping[str, Any]] | None,
                    method: str = "", reason: str = "") -> Check:
    """``V_dot + E <= 0`` on ``X_r = {||e||_P <= r}`` (Assumption 2(2), nonlinear dynamics),
    from the evidence per level at this ``r``
    (:func:`stmpc_verify.offline.terminal.assumption2_evidence`):

    * ``sampled`` / ``worst-case-search`` with ``holds`` false: **fails** (a point with
      ``V_dot + E > 0`` inside ``X_r`` was found; a real counterexample);
    * ``sound`` with verdict ``holds``: holds, ``sound``; else ``worst-case-search`` holding:
      holds, ``worst-case-search``; else only ``sampled``: holds, ``sampled``.

    A sound test that does not pass (``fails-test``) is no counterexample and only lowers the
    level. The value is the largest ``V_dot + E`` found (threshold 0).
    """
    title = "Lyapunov inequality V_dot + E <= 0 on X_r (nonlinear)"
    formula = "max_(x_e in X_r, t) V_dot(x_e) + E(x_e, kappa(x_e)) <= 0"
    ev = dict(evidence or {})
    smp, wcs, snd = ev.get("sampled"), ev.get("worst-case-search"), ev.get("sound")
    if smp is None and wcs is None:
        return inconclusive_check(id="A2.region", condition="A2", form="toolkit", title=title,
                                  equation=_EQ, formula=formula, sense="<=",
                                  method=method or "terminal region",
                                  reason=reason or "Assumption-2 evidence not computed")
    vals = [float(x["max_value"]) for x in (smp, wcs) if x is not None]
    value = max(vals)
    data = {"r": r, "levels": {k: {kk: vv for kk, vv in v.items()
                                   if kk in ("holds", "max_value", "verdict", "reason", "n",
                                             "starts", "seed", "argmax_t", "max_ratio")}
                               for k, v in ev.items()}}
    samples = None if smp is None else smp.get("n")
    seed = None if smp is None else smp.get("seed")
    common = dict(id="A2.region", condition="A2", form="toolkit", title=title, equation=_EQ,
                  formula=formula, value=value, threshold=0.0, sense="<=", samples=samples,
                  seed=seed, data=data, method=method or "terminal region")
    if smp is not None and not smp.get("holds", False):
        return make_check(evidence=Evidence.SAMPLED, note="sampled counterexample in X_r",
                          **common)
    if wcs is not None and not wcs.get("holds", False):
        return make_check(evidence=Evidence.WORST_CASE,
                          note="worst-case search found a violation in X_r", **common)
    if snd is not None and snd.get("verdict") == "holds":
        return make_check(evidence=Evidence.SOUND, **common)
    snd_note = "" if snd is None else (
        f"sound test: {snd.get('verdict')} {snd.get('reason', '')}".strip())
    if wcs is not None:
        return make_check(evidence=Evidence.WORST_CASE, note=snd_note, **common)
    return make_check(evidence=Evidence.SAMPLED, note=("only sampled evidence; " + snd_note)
                      .strip("; "), **common)
