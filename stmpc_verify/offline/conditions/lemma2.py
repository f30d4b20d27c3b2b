"""Lemma 2 (minimum inter-trigger time), docs/math.md §5.3, in its three readings.

For ``r <= d`` the threshold is not positive and the trigger fires at once: ``delta_min = 0``.
Every reading is reported uncapped (``value``) and capped at ``T`` (``data.capped``); the
conditions that use ``delta_min`` use ``min(delta_min, T)``.
"""

from __future__ import annotations

from stmpc_verify.core import bounds
from stmpc_verify.core.certificate import Check, Evidence, make_check
from stmpc_verify.offline.conditions._common import capped, closed_form_method

_EQ = "Lemma 2, eq. (16)-(17); docs/math.md §5.3"


def lemma2_paper_literal(*, r: float, d: float, l_f: float, eta: float, lam_max_P: float,
                         T: float, delta_consistent: float,
                         evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Printed ``delta_min = (1/l_f) ln(1 + (r-d) l_f / (eta^2 sqrt(lmax(P)) e^{l_f T}))``
    (docs/math.md §5.3 [ERROR]: eta^2).

    Checked as a lower bound on the first inter-trigger time of the consistent rule, which is
    ``delta_consistent`` (the Gronwall ``delta_min``): a larger value overstates it.
    """
    dm = bounds.delta_min_paper(r, d, l_f, eta, lam_max_P, T) if r > d else 0.0
    return make_check(
        id="lemma2.paper-literal", condition="lemma2", form="paper",
        title="Printed delta_min is a valid lower bound on the inter-trigger time",
        equation=_EQ,
        formula="(1/l_f) ln(1 + (r-d) l_f / (eta^2 sqrt(lmax(P)) e^{l_f T})) "
                "<= delta_min(Gronwall)",
        value=dm, threshold=delta_consistent, sense="<=", evidence=evidence, rtol=1e-12,
        method=closed_form_method(L_label),
        data={"capped": capped(dm, T), "delta_min": dm})


def lemma2_gronwall(*, r: float, d: float, L: float, wbar: float, T: float,
                    evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Consistent ``delta_min = (1/L) ln(1 + L (r-d) e^{-LT} / w_bar)`` (docs/math.md §5.3
    [RECON]); it is the first sampling interval of the Gronwall rule, so it is exact as a lower
    bound. Checked: ``delta_min > 0`` (no Zeno)."""
    dm = bounds.delta_min_gronwall(r, d, L, wbar, T) if r > d else 0.0
    return make_check(
        id="lemma2.gronwall", condition="lemma2", form="consistent",
        title="delta_min (Gronwall) is positive", equation=_EQ,
        formula="delta_min = (1/L) ln(1 + L (r - d) e^{-L T} / w_bar) > 0",
        value=dm, threshold=0.0, sense=">", evidence=evidence,
        method=closed_form_method(L_label),
        data={"capped": capped(dm, T), "delta_min": dm})


def lemma2_linexp(*, r: float, d: float, L: float, wbar: float, T: float,
                  evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Linear-exp ``delta_min = W(L (r-d) e^{-LT} / w_bar) / L`` (docs/math.md §5.3); a lower
    bound because the linear-exp bound dominates the Gronwall one. Checked: ``> 0``."""
    dm = bounds.delta_min_linexp(r, d, L, wbar, T) if r > d else 0.0
    return make_check(
        id="lemma2.linexp", condition="lemma2", form="consistent",
        title="delta_min (linear-exp) is positive", equation=_EQ,
        formula="delta_min = W(L (r - d) e^{-L T} / w_bar) / L > 0",
        value=dm, threshold=0.0, sense=">", evidence=evidence,
        method=closed_form_method(L_label),
        data={"capped": capped(dm, T), "delta_min": dm})


def lemma2_lognorm(*, r: float, d: float, mu: float, wbar: float, T: float,
                   evidence: Evidence = Evidence.ANALYTIC, mu_label: str = "") -> Check:
    """Log-norm ``delta_min = log1p(mu theta / w_bar) / mu``, ``theta = (r - d) e^{-mu T}``
    (Lemma 2, eq. (17); docs/bound-forms.md §3): the first sampling interval of the log-norm
    rule, a lower bound on every inter-trigger time. Checked: ``delta_min > 0``."""
    dm = bounds.delta_min_lognorm(r, d, mu, wbar, T) if r > d else 0.0
    return make_check(
        id="lemma2.lognorm", condition="lemma2", form="consistent",
        title="delta_min (log-norm) is positive",
        equation="Lemma 2, eq. (16)-(17); docs/bound-forms.md §3",
        formula="delta_min = log1p(mu (r - d) e^{-mu T} / w_bar) / mu > 0",
        value=dm, threshold=0.0, sense=">", evidence=evidence,
        method=closed_form_method(mu_label).replace("L from", "mu from"),
        data={"capped": capped(dm, T), "delta_min": dm, "mu": mu})
