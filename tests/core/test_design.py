"""The Design object: assembled from the scenario, plain-data round trip, frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.design import Design, make_design


@pytest.fixture(scope="module")
def problem():  # noqa: ANN201
    return load_problem("paper-case1")


def test_make_design_paper_numbers(problem) -> None:  # noqa: ANN001
    K = np.zeros((3, 6))
    d = make_design(problem, problem.P_given, K, L=1.86, L_source="paper")
    assert (d.r, d.d, d.alpha, d.T) == (0.2, 0.16, pytest.approx(0.8), 0.7)
    # refined w_bar: disturbance only in the velocity rows -> sqrt(0.1) eta
    assert d.wbar == pytest.approx(math.sqrt(0.1) * 0.003)
    assert d.theta == pytest.approx(0.04 * math.exp(-1.86 * 0.7))


def test_round_trip(problem) -> None:  # noqa: ANN001
    rng = np.random.default_rng(1)
    K = rng.normal(size=(3, 6))
    d = make_design(problem, problem.P_given, K, L=2.5, L_source="sound", label="x")
    again = Design.from_data(d.to_data())
    np.testing.assert_array_equal(again.K, d.K)
    assert again.to_data() == d.to_data()


def test_reference_frame_norm_is_rotation_invariant(problem) -> None:  # noqa: ANN001
    """Equal x/y weights without cross terms: inertial and reference-frame norms agree
    (docs/math.md §3, "Frame remark")."""
    d_ref = make_design(problem, problem.P_given, np.zeros((3, 6)), L=1.0, L_source="t",
                        frame="reference")
    d_in = make_design(problem, problem.P_given, np.zeros((3, 6)), L=1.0, L_source="t",
                       frame="inertial")
    xd = problem.reference.state(3.0)
    xe = np.array([0.1, -0.2, 0.05, 0.01, 0.02, -0.03])
    assert d_ref.norm_P(problem, xe, xd) == pytest.approx(d_in.norm_P(problem, xe, xd))
    # but a position-velocity coupled K differs between frames
    K = np.zeros((3, 6))
    K[0, 0] = 1.0
    a = make_design(problem, problem.P_given, K, L=1, L_source="t", frame="reference")
    b = make_design(problem, problem.P_given, K, L=1, L_source="t", frame="inertial")
    assert not np.allclose(a.kappa(problem, xe, xd), b.kappa(problem, xe, xd))


def test_with_eta_rescales_wbar_and_keeps_the_rest(problem) -> None:  # noqa: ANN001
    """``w_bar`` is linear in ``eta`` (docs/math.md §5.1): ``with_eta`` needs no model and
    agrees with a design assembled from scratch at the new ``eta``."""
    K = np.zeros((3, 6))
    d = make_design(problem, problem.P_given, K, L=1.86, L_source="paper")
    e = d.with_eta(0.01)
    fresh = make_design(problem, problem.P_given, K, L=1.86, L_source="paper", eta=0.01)
    assert e.wbar == pytest.approx(fresh.wbar, rel=1e-15)
    assert e.wbar == pytest.approx(math.sqrt(0.1) * 0.01)
    assert (e.P is d.P, e.r, e.T, e.L) == (True, d.r, d.T, d.L)
    assert d.with_eta(d.eta) is d
    assert d.eta == 0.003  # frozen: the original is untouched


def test_json_round_trip_and_content_hash(problem) -> None:  # noqa: ANN001
    K = np.arange(18.0).reshape(3, 6)
    d = make_design(problem, problem.P_given, K, L=2.0, L_source="sound (test)", mu=-0.5,
                    mu_evidence="sampled")
    again = Design.from_json(d.to_json())
    assert again.to_json() == d.to_json()
    assert again.content_hash() == d.content_hash()
    assert again.L_evidence.value == "sound" and again.mu == -0.5
    assert d.replace(r=0.3).content_hash() != d.content_hash()


def test_design_is_frozen_and_validated(problem) -> None:  # noqa: ANN001
    d = make_design(problem, problem.P_given, np.zeros((3, 6)), L=1.0, L_source="t")
    with pytest.raises(AttributeError):
        d.r = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        d.P[0, 0] = 5.0
    with pytest.raises(ValueError, match="Design.bound"):
        d.replace(bound="nonsense")
    with pytest.raises(ValueError, match="Design.frame"):
        d.replace(frame="body")


def test_legacy_records_are_read(problem) -> None:  # noqa: ANN001
    """Certificates written before ``wbar_gain`` / ``L_evidence`` still load."""
    d = make_design(problem, problem.P_given, np.zeros((3, 6)), L=1.0, L_source="evt estimate")
    data = d.to_data()
    del data["wbar_gain"], data["L_evidence"]
    again = Design.from_data(data)
    assert again.wbar == pytest.approx(d.wbar) and again.L_evidence.value == "extreme-value"
