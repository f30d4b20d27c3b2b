"""The log-norm (``lognorm``) forms of the closed-form conditions (docs/bound-forms.md §1-§4)
against formulas written out by hand, and the checks of its two assumptions (C1), (C2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from stmpc_verify.core.certificate import Evidence, make_check, required_checks
from stmpc_verify.offline.certify import eta_max_closed_form
from stmpc_verify.offline.conditions import (
    ClosedFormInputs,
    closed_form_checks,
    lemma1_lognorm,
    lemma2_lognorm,
    lognorm_segment,
    lognorm_validity,
)
from stmpc_verify.offline.conditions.theorem1 import theorem1_drift

R_, D_, T_ = 0.2, 0.19, 0.5


def _inputs(**kw) -> ClosedFormInputs:
    base = dict(r=R_, d=D_, T=T_, eta=1e-3, L=20.0, L_label="L test", L_evidence=Evidence.SOUND,
                lam_max_P=10.0, lam_min_P=0.1, lam_min_Q=1.0, lam_max_Q=100.0, c_star=2.0,
                lam_max_QP=1000.0, wbar_unit=1.0, wneed_unit=1.0, bound="lognorm", mu=3.0,
                mu_label="mu test", mu_evidence=Evidence.SOUND,
                lhs_taus=np.linspace(0, T_, 51), lhs=50.0 * np.linspace(0, T_, 51))
    base.update(kw)
    return ClosedFormInputs(**base)


def test_required_checks_lognorm_use_mu_not_L() -> None:
    req = required_checks("lognorm")
    assert "lipschitz.mu" in req and "lipschitz.segment" in req
    assert "lipschitz.valid" not in req
    assert "lemma1.lognorm" in req and "lemma2.lognorm" in req
    assert "lipschitz.valid" in required_checks("gronwall")


def test_closed_forms_use_mu_for_lognorm() -> None:
    inp = _inputs()
    by = {c.id: c for c in closed_form_checks(inp)}
    theta = (R_ - D_) * math.exp(-3.0 * T_)         # by hand, mu = 3 (not L = 20)
    assert by["rule14.consistent"].value == pytest.approx(theta, rel=1e-14)
    dm = math.log(1 + 3.0 * theta / 1e-3) / 3.0
    assert by["lemma2.lognorm"].value == pytest.approx(dm, rel=1e-12)
    # A3.sharp uses the lognorm delta_min: c* min(dm, T) (continuous time, delta_s = 0)
    assert by["A3.sharp"].value == pytest.approx(2.0 * min(dm, T_), rel=1e-12)
    # the gronwall reading (with L) is still reported beside it, and differs
    assert by["lemma2.gronwall"].value < dm


def test_lognorm_negative_mu_raises_threshold_above_r_minus_d() -> None:
    by = {c.id: c for c in closed_form_checks(_inputs(mu=-1.0))}
    assert by["rule14.consistent"].value == pytest.approx((R_ - D_) * math.exp(T_))
    assert by["rule14.consistent"].data["step20"] == pytest.approx(R_ - D_)


def test_lognorm_evidence_follows_mu() -> None:
    by = {c.id: c for c in closed_form_checks(_inputs(mu_evidence=Evidence.SAMPLED))}
    for cid in ("rule14.consistent", "lemma2.lognorm", "A3.sharp", "H1.consistent"):
        assert by[cid].evidence == Evidence.SAMPLED, cid
    # L's checks keep L's evidence
    assert by["lemma2.gronwall"].evidence == Evidence.SOUND


def test_eta_max_lognorm_larger_than_gronwall_when_mu_below_L() -> None:
    ids = ["A3.sharp", "H1.consistent"]
    e_mu = eta_max_closed_form(_inputs(), ids)
    e_L = eta_max_closed_form(_inputs(bound="gronwall"), ids)
    assert e_mu > 10 * e_L
    # with mu = L the two forms agree (lognorm = gronwall for mu > 0)
    e_same = eta_max_closed_form(_inputs(mu=20.0), ids)
    assert e_same == pytest.approx(e_L, rel=1e-6)


@pytest.mark.parametrize("g", [2.5, 1e-13, -1.7])
def test_theorem1_drift_is_integral_of_propagated_margin(g: float) -> None:
    # int_0^{T - delta} theta e^{g tau} dtau with theta = (r - d) e^{-g T}
    delta = 0.2
    theta = (R_ - D_) * math.exp(-g * T_)
    ref, _ = quad(lambda t: theta * math.exp(g * t), 0.0, T_ - delta)
    assert theorem1_drift(R_, D_, g, T_, delta, lognorm=True) == pytest.approx(ref, rel=1e-9)


def test_theorem1_default_drift_is_not_a_bound_for_negative_growth() -> None:
    # why the lognorm form needs its own drift term: the L form falls below the integral
    g, delta = -3.0, 0.2
    theta = (R_ - D_) * math.exp(-g * T_)
    ref, _ = quad(lambda t: theta * math.exp(g * t), 0.0, T_ - delta)
    assert theorem1_drift(R_, D_, g, T_, delta) < ref


def test_lemma1_and_lemma2_lognorm_checks() -> None:
    assert lemma1_lognorm(mu=-2.0, T=1.0, wbar_unit=1.0, wneed_unit=1.0).verdict == "holds"
    assert lemma1_lognorm(mu=-2.0, T=1.0, wbar_unit=0.9, wneed_unit=1.0).verdict == "fails"
    assert lemma2_lognorm(r=0.2, d=0.2, mu=1.0, wbar=0.1, T=1.0).verdict == "fails"
    assert lemma2_lognorm(r=0.2, d=0.1, mu=-1.0, wbar=0.1, T=1.0).verdict == "holds"


def test_lognorm_validity_levels() -> None:
    assert lognorm_validity(mu=4.0, source="x", sampled_max=5.0, sound=9.0).verdict == "fails"
    s = lognorm_validity(mu=9.0, source="sound", sampled_max=5.0, sound=9.0)
    assert s.verdict == "holds" and s.evidence == Evidence.SOUND
    m = lognorm_validity(mu=6.0, source="evt", sampled_max=5.0, sound=9.0)
    assert m.verdict == "holds" and m.evidence == Evidence.SAMPLED
    assert lognorm_validity(mu=None, source="x", sampled_max=5.0,
                            sound=None).verdict == "inconclusive"
    # negative mu: a sound bound of -1 with mu = -1 holds
    n = lognorm_validity(mu=-1.0, source="sound", sampled_max=-1.5, sound=-1.0)
    assert n.verdict == "holds" and n.evidence == Evidence.SOUND


def _set_check(value: float) -> object:
    return make_check(id="lipschitz.set", condition="lipschitz", form="toolkit", title="t",
                      equation="e", formula="f", value=value, threshold=1.0, sense="<=",
                      evidence=Evidence.SAMPLED, method="m")


def test_lognorm_segment_needs_convex_set_and_endpoints() -> None:
    assert lognorm_segment(kind="reference-box", set_check=_set_check(0.5)).verdict == "holds"
    # end points outside: never holds (inconclusive: the segment condition is unknown)
    assert lognorm_segment(kind="reference-box",
                           set_check=_set_check(1.5)).verdict == "inconclusive"
    assert lognorm_segment(kind="star-shaped",
                           set_check=_set_check(0.5)).verdict == "inconclusive"
