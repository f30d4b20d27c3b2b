"""Perturbed certified designs (docs/evidence.md §8): only perturbations whose certification
is established are produced; anything else is refused."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings

from stmpc_verify.core.certificate import Certificate
from stmpc_verify.core.design import Design
from stmpc_verify.evidence.perturb import (
    PerturbationRefused,
    perturbation_strategy,
    perturbed_design,
)
from tests.paths import ROOT


def _cert(name: str = "paper-case1-tuned") -> Certificate:
    return Certificate.from_data(json.loads((ROOT / "certificates" / f"{name}.json").read_text()))


CERT = _cert()
D0 = Design.from_data(CERT.quantities["design"])
ETA_MAX = float(CERT.quantities["eta_max"])


def test_the_certified_point_and_smaller_eta_are_accepted() -> None:
    assert perturbed_design(CERT, D0.r, D0.eta).content_hash() == D0.content_hash()
    d = perturbed_design(CERT, D0.r, 0.99 * ETA_MAX)
    assert d.eta == 0.99 * ETA_MAX and d.d == D0.d and (d.P == D0.P).all()


@pytest.mark.parametrize("r_scale,eta_scale,why", [
    (1.0, 1.02, "trigger.grid"),        # above eta_max: a recomputed closed form fails
    (1.001, 1.0, "outside"),            # a larger X_r: A2 / H4 / lipschitz.set not established
    (0.9, 1.0, "outside"),              # below r / 1.02: Theorem 1 was not sampled there
])
def test_outside_the_certified_set_is_refused(r_scale: float, eta_scale: float,
                                              why: str) -> None:
    with pytest.raises(PerturbationRefused, match=why):
        perturbed_design(CERT, D0.r * r_scale, D0.eta * eta_scale if eta_scale == 1.0
                         else ETA_MAX * eta_scale)


def test_smaller_r_with_too_small_theta_is_refused() -> None:
    """On this design r - d = 2.2e-4 and eta = eta_max / 2, where trigger.grid binds: cutting
    r - d to a quarter cuts theta with it and Lemma 2's delta_min falls below the sensor grid,
    which the recomputed trigger.grid check catches (a half lands on the grid itself)."""
    assert D0.eta <= 0.5 * ETA_MAX * (1 + 1e-9)
    with pytest.raises(PerturbationRefused, match="trigger.grid"):
        perturbed_design(CERT, D0.d + 0.25 * (D0.r - D0.d), D0.eta)


def test_not_certified_certificate_is_refused() -> None:
    with pytest.raises(PerturbationRefused, match="not certified"):
        perturbed_design(_cert("paper-case1"), 0.1, 1e-3)


@settings(max_examples=15, suppress_health_check=[HealthCheck.filter_too_much,
                                                  HealthCheck.too_slow])
@given(perturbation_strategy(CERT))
def test_strategy_yields_only_certified_designs(d: Design) -> None:
    """Independently of the strategy: inside (r/1.02, r] x (0, eta_max], same P, K, d, and
    the design's own Lemma-2 floor meets the sensor grid (trigger.grid)."""
    assert D0.r / 1.02 < d.r <= D0.r and 0 < d.eta <= ETA_MAX
    assert d.d == D0.d and (d.P == D0.P).all() and (d.K == D0.K).all()
    ds = CERT.scenario["trigger"]["sampling_period"]
    assert min(d.delta_min, d.T) >= ds * (1 - 1e-9)
