"""Self-trigger rule (14): the trigger threshold, docs/math.md §5.2.

The feasibility proof needs step (20): ``||e(t_{k+1})||_P e^{L T} <= r - d``. A trigger that
samples whenever the Lemma-1 bound reaches ``theta`` delivers it iff ``theta e^{L T} <= r - d``
and (for a non-Zeno rule) ``theta > 0``.
"""

from __future__ import annotations

import math

from stmpc_verify.core import bounds
from stmpc_verify.core.certificate import Check, Evidence, make_check
from stmpc_verify.offline.conditions._common import closed_form_method

_EQ = "rule (14), step (20); docs/math.md §5.2"


def rule14_paper(*, r: float, d: float, eta: float, lam_max_P: float, L: float, T: float,
                 evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Printed threshold ``(r - d) / (eta sqrt(lambda_max(P)) e^{l_f T})`` against step (20)
    (docs/math.md §5.2 [ERROR]: units of time compared with a P-norm).

    Step (20) holds only when ``eta sqrt(lambda_max(P)) >= 1`` (in whatever units).
    """
    theta_p = bounds.threshold_paper(r, d, eta, lam_max_P, L, T) if eta > 0 else math.inf
    return make_check(
        id="rule14.paper", condition="rule14", form="paper",
        title="Printed trigger threshold delivers step (20)", equation=_EQ,
        formula="theta_paper e^{L T} <= r - d,  theta_paper = (r-d)/(eta sqrt(lmax(P)) e^{LT})",
        value=theta_p * math.exp(L * T), threshold=r - d, sense="<=", evidence=evidence,
        method=closed_form_method(L_label), rtol=1e-12,
        data={"theta": theta_p})


def rule14_consistent(*, r: float, d: float, L: float, T: float,
                      evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Consistent threshold ``theta = (r - d) e^{-L T}`` (docs/math.md §5.2 [RECON]).

    ``theta e^{L T} = r - d`` holds by construction; the check is ``theta > 0`` (``r > d``).
    """
    theta = bounds.threshold(r, d, L, T)
    return make_check(
        id="rule14.consistent", condition="rule14", form="consistent",
        title="Consistent trigger threshold is positive (delivers step (20))", equation=_EQ,
        formula="theta = (r - d) e^{-L T} > 0", value=theta, threshold=0.0, sense=">",
        evidence=evidence, method=closed_form_method(L_label),
        data={"theta": theta, "step20": theta * math.exp(L * T), "r_minus_d": r - d})
