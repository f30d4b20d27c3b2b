"""The sampled level of Assumption 2 at the radius it is asked about (issue 8 §1, first missing
test). Evaluating it at ``r/2`` (the reviewer's bug) doubles the sampled radius and nothing else
noticed; here (a) the samples lie in ``X_r`` at the requested radius, half on its boundary, and
(b) the sampled level alone refutes a radius beyond the true region of the shipped tuned AUV
design (the independent worst-case search refutes it too), while it holds at half of it."""

from __future__ import annotations

import numpy as np
import pytest

import stmpc_verify.offline.terminal.region as region
from stmpc_verify.offline.terminal.system import terminal_system

from .conftest import auv_design

BEYOND = 3.0  # x the design's r: outside the true region of paper-case1-tuned


@pytest.fixture(scope="module")
def auv():  # noqa: ANN201
    _sc, pb, design, _v = auv_design("paper-case1-tuned")
    return terminal_system(pb, design.frame), design


def _pnorms(design, e: np.ndarray) -> np.ndarray:  # noqa: ANN001
    return np.sqrt(np.einsum("in,ij,jn->n", e, design.P, e))


def test_samples_at_the_requested_radius(auv) -> None:  # noqa: ANN001
    system, design = auv
    R = 1.7 * design.r
    s = region.assumption2_sampled(system, design.P, design.K, R, n=2000, seed=3)
    nr = _pnorms(design, s["e"]) / R
    assert nr.max() == pytest.approx(1.0, abs=1e-9)
    assert np.mean(np.abs(nr - 1.0) < 1e-9) >= 0.5


def test_sampled_level_refutes_beyond_true_region(auv) -> None:  # noqa: ANN001
    system, design = auv
    R = BEYOND * design.r
    wc = region.assumption2_worst_case(system, design.P, design.K, R, starts=4, seed=0)
    assert not wc["holds"], "independent evidence: the radius is beyond the true region"
    assert not region.assumption2_sampled(system, design.P, design.K, R, n=2000,
                                          seed=0)["holds"]
    assert region.assumption2_sampled(system, design.P, design.K, R / 2, n=2000,
                                      seed=0)["holds"]


def test_half_radius_bug_is_caught(auv, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """Broken variant: the sampled level evaluated at r/2; both properties above then FAIL."""
    orig = region.assumption2_sampled
    monkeypatch.setattr(region, "assumption2_sampled",
                        lambda sy, P, K, r, **kw: orig(sy, P, K, r / 2, **kw))
    with pytest.raises(AssertionError):
        test_samples_at_the_requested_radius(auv)
    with pytest.raises(AssertionError):
        test_sampled_level_refutes_beyond_true_region(auv)
