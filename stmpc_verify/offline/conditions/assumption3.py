"""Assumption 3 (feasibility, Sec. 4.1), docs/math.md §5.5.

From ``V(x_bar_e(t_{k+1} + T)) <= r^2 e^{-c (t_{k+1} - t_k)} <= d^2 = alpha^2 r^2`` with the
inter-trigger time at least ``min(delta_min, T)``.
"""

from __future__ import annotations

import math

from stmpc_verify.core.certificate import Check, Evidence, make_check
from stmpc_verify.offline.conditions._common import capped, closed_form_method, ln_inv_alpha2

_EQ = "Assumption 3, Sec. 4.1; docs/math.md §5.5"


def assumption3_paper(*, lam_min_Q: float, lam_max_P: float, alpha: float,
                      delta_min_paper: float, evidence: Evidence = Evidence.ANALYTIC,
                      L_label: str = "") -> Check:
    """Assumption 3 as extracted: ``lambda_min(Q) >= ln(alpha^2) lambda_max(P) / delta_min``.

    The minus sign is lost (docs/math.md §5.5 [ERROR, extraction]): the right side is negative and
    the condition holds vacuously for every ``alpha in (0, 1)``. Reported so that a reader
    sees it; never required.
    """
    thr = math.log(alpha**2) * lam_max_P / delta_min_paper if delta_min_paper > 0 \
        else -math.inf
    restored = -thr
    return make_check(
        id="A3.paper", condition="A3", form="paper",
        title="Assumption 3 as printed (minus sign lost: vacuous)", equation=_EQ,
        formula="lmin(Q) >= ln(alpha^2) lmax(P) / delta_min_paper",
        value=lam_min_Q, threshold=thr, sense=">=", evidence=evidence,
        method=closed_form_method(L_label),
        note="vacuous: ln(alpha^2) < 0 makes the threshold negative",
        data={"restored_minus_threshold": restored,
              "restored_minus_holds": bool(lam_min_Q >= restored),
              "delta_min_paper": delta_min_paper})


def _a3(cid: str, form: str, title: str, rate_text: str, c: float, alpha: float,
        delta_min: float, T: float, evidence: Evidence, L_label: str) -> Check:
    dl = capped(delta_min, T)
    return make_check(
        id=cid, condition="A3", form=form, title=title, equation=_EQ,  # type: ignore[arg-type]
        formula=f"{rate_text} min(delta_min, T) >= 2 ln(1/alpha)",
        value=c * dl, threshold=ln_inv_alpha2(alpha), sense=">=", evidence=evidence,
        method=closed_form_method(L_label),
        data={"c": c, "delta_capped": dl, "delta_min": delta_min,
              "alpha_necessary": math.exp(-c * T / 2),
              "note_necessary": "necessary: alpha >= exp(-c T / 2)"})


def assumption3_consistent(*, lam_min_Q: float, lam_max_P: float, alpha: float,
                           delta_min: float, T: float, evidence: Evidence = Evidence.ANALYTIC,
                           L_label: str = "") -> Check:
    """Consistent Assumption 3 with the paper's rate ``c = lambda_min(Q)/lambda_max(P)``:
    ``c min(delta_min, T) >= 2 ln(1/alpha)`` (docs/math.md §5.5 [RECON])."""
    return _a3("A3.consistent", "consistent",
               "Assumption 3 (paper's rate c = lmin(Q)/lmax(P), delta capped at T)",
               "(lmin(Q)/lmax(P))", lam_min_Q / lam_max_P, alpha, delta_min, T, evidence,
               L_label)


def assumption3_sharp(*, c_star: float, alpha: float, delta_min: float, T: float,
                      evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Assumption 3 with the sharp rate ``c* = lambda_min(P^{-1/2} Q P^{-1/2})`` (docs/math.md
    §5.4): ``c* min(delta_min, T) >= 2 ln(1/alpha)``. Valid because ``V_dot <= -E <=
    -||x||_Q^2 <= -c* V`` on ``X_r`` once Assumption 2 holds."""
    return _a3("A3.sharp", "sharp", "Assumption 3 (sharp rate c*, delta capped at T)", "c*",
               c_star, alpha, delta_min, T, evidence, L_label)
