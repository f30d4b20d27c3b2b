"""Scenario loading: built-ins carry the paper's numbers; round trips; hashing."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stmpc_verify import build, load_scenario
from stmpc_verify.core.scenario import builtin_scenarios, scenario_from_data


def test_builtins_listed() -> None:
    assert {"paper-case1", "paper-case2"} <= set(builtin_scenarios())


def test_paper_case1_numbers() -> None:
    sc = load_scenario("paper-case1")
    p = build(sc)
    np.testing.assert_allclose(np.diag(p.Q), 0.1 * np.array([1e5, 1e5, 1e3, 1e2, 1e2, 1e2]))
    np.testing.assert_allclose(np.diag(p.P_given), 0.01 * np.array([1e3, 1e3, 1e2, 10, 10, 10]))
    assert (sc.horizon.T, sc.terminal.d, sc.lipschitz.paper_value) == (0.7, 0.16, 1.86)
    np.testing.assert_allclose(p.x0, [0, 0.5, math.pi / 2, 1.1, 0, 0])
    np.testing.assert_allclose(p.model.u_ub, 1000.0)
    assert p.N == 7 and sc.terminal.alpha == pytest.approx(0.8)
    # every value the paper does not print is declared an assumption
    for key in ("weights.R", "disturbance.eta", "terminal.r", "horizon.control_period"):
        assert key in sc.assumptions


def test_paper_case2_numbers() -> None:
    sc = load_scenario("paper-case2")
    assert sc.trajectory.kind == "figure-eight"
    assert sc.trajectory.params == {"A": 1.0, "B": 1.0, "w1": 0.5, "w2": 0.25, "sign": 1.0}
    np.testing.assert_allclose(sc.x0, [0, 0, math.pi / 2, 0, 0, 0])


def test_json_round_trip_and_hash_stable() -> None:
    sc = load_scenario("paper-case1")
    again = scenario_from_data(json.loads(json.dumps(sc.to_data())))
    assert again == sc and again.sha256() == sc.sha256()
    changed = sc.with_updates({"disturbance.eta": 0.01})
    assert changed.disturbance.eta == 0.01 and changed.sha256() != sc.sha256()


def test_toml_round_trip(tmp_path) -> None:  # noqa: ANN001
    sc = load_scenario("paper-case2")
    f = tmp_path / "s.toml"
    f.write_text(sc.to_toml())
    assert load_scenario(f) == sc


def test_user_model_scenario() -> None:
    p = build(load_scenario("tests/data/toy-scenario.toml"))
    assert p.model.name == "damped-point" and p.N == 10
