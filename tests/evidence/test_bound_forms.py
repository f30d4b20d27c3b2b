"""The properties check each design against the bound form it was certified with."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify.core import bounds
from stmpc_verify.core.design import Design
from stmpc_verify.evidence.properties import lemma1_bound


def _design(bound: str, mu: float | None = None) -> Design:
    return Design(P=np.eye(2), K=np.zeros((1, 2)), frame="inertial", r=1.0, d=0.5, T=0.5,
                  L=8.0, L_evidence="sound", L_source="test", eta=0.01, wbar_gain=2.0,
                  bound=bound, mu=mu, mu_evidence=None if mu is None else "sound")


@pytest.mark.parametrize("bound, mu, oracle", [
    ("gronwall", None, lambda e0, t: e0 * np.exp(8 * t) + 0.02 / 8 * np.expm1(8 * t)),
    ("lognorm", -2.0, lambda e0, t: e0 * np.exp(-2 * t) + 0.02 * np.expm1(-2 * t) / -2),
    ("paper-linexp", None, lambda e0, t: (e0 + 0.02 * t) * np.exp(8 * t)),
    ("paper-literal", None, lambda e0, t: e0 * np.exp(8 * t) + 0.01 * 1.0 * t),
])
def test_lemma1_bound_is_the_designs_form(bound: str, mu: float | None, oracle) -> None:  # noqa: ANN001
    """Oracle formulas written out here (docs/math.md §5.1, docs/bound-forms.md); a lognorm
    design was once checked against the paper-literal bound, which made P2r report a
    counterexample the design does not have."""
    tau = np.linspace(0.0, 0.3, 7)
    np.testing.assert_allclose(lemma1_bound(_design(bound, mu), 0.05, tau), oracle(0.05, tau),
                               rtol=1e-12, atol=1e-15)


def test_every_bound_form_has_a_lemma1_bound() -> None:
    for form in bounds.BOUND_FORMS:
        mu = -1.0 if form in bounds.LOGNORM_FORMS else None
        assert np.all(np.isfinite(lemma1_bound(_design(form, mu), 0.1, np.array([0.1]))))
