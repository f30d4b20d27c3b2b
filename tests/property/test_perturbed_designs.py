"""P1-P5 on perturbed certified designs (issue 8 §1, "seeds and small perturbations of a
certified design's parameters that keep it certified"; docs/evidence.md §8): the shipped
certified AUV design at radii and disturbance bounds inside its established certified set,
started outside X_r."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from stmpc_verify.core.certificate import Certificate
from stmpc_verify.evidence.falsify import operating_box, precondition_holds
from stmpc_verify.evidence.perturb import perturbation_strategy
from stmpc_verify.evidence.run import run_example
from stmpc_verify.evidence.strategies import Space, example_strategy

from .conftest import ROOT, auv_design

NAME = "paper-case1-tuned"
DURATION = 2.0


def _report(ex) -> str:  # noqa: ANN001
    return "; ".join(f"{r.name}: {r.detail} (excess {r.excess:.3g})"
                     for r in ex.evidence.violated())


def test_perturbed_certified_designs_hold() -> None:
    cert = Certificate.from_data(json.loads((ROOT / "certificates" / f"{NAME}.json")
                                            .read_text()))
    if cert.verdict != "certified":
        pytest.skip(f"{NAME} is {cert.verdict} in the shipped audit")
    _sc, pb, _design, _v = auv_design(NAME)
    box = operating_box(cert.quantities)

    @settings(max_examples=min(settings().max_examples, 6),
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(design=perturbation_strategy(cert), data=st.data())
    def check(design, data) -> None:  # noqa: ANN001
        x0, sig = data.draw(example_strategy(Space(pb, design, design.eta, DURATION,
                                                   rho_max=3.0, box=box)))
        ex = run_example(pb, design, np.asarray(x0), sig, duration=DURATION)
        assume(precondition_holds(ex))
        assert not ex.evidence.violated(), _report(ex)

    check()
