"""The search space of the [tune] table: updates, the user's fields, bad tables."""

from __future__ import annotations

import pytest

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.scenario import load_scenario, scenario_from_data
from stmpc_verify.tune.space import SearchSpace
from stmpc_verify.tune.trial import apply_updates

TOY = "tests/data/toy-tune.toml"
FORMS = ("gronwall", "paper-literal", "paper-linexp")


def _with_tune(**tune) -> dict:  # noqa: ANN003
    data = load_scenario(TOY).to_data()
    data["tune"] = tune
    return data


def test_updates_change_only_the_design_and_say_so() -> None:
    sc = load_scenario(TOY)
    space = SearchSpace(sc, FORMS)
    p = {"R_scale": 2.0, "T_periods": 2, "alpha": 0.97, "design": "lqr-scheduled",
         "bound": "paper-linexp", "frame": "inertial", "sampling_period": 0.01}
    up = space.updates(p)
    new = scenario_from_data(apply_updates(sc.to_data(), up))
    assert new.weights.R == [0.2, 0.2]
    assert new.horizon.T == pytest.approx(0.2) and new.horizon.N == 2
    assert new.terminal.alpha == pytest.approx(0.97)
    assert new.terminal.r == sc.terminal.r and new.terminal.d == pytest.approx(0.97 * 0.5)
    assert new.terminal.design == "lqr-scheduled" and new.trigger.bound == "paper-linexp"
    # the user's problem is untouched
    assert new.x0 == sc.x0 and new.disturbance == sc.disturbance
    assert new.model == sc.model and new.trajectory == sc.trajectory
    for field in ("weights.R", "horizon.T", "terminal.alpha", "terminal.design",
                  "trigger.bound"):
        assert new.assumptions[field].startswith("tuned")
    assert space.opened == {}


def test_start_point_is_the_users_design() -> None:
    sc = load_scenario(TOY)
    space = SearchSpace(sc, FORMS)
    start = space.start()
    assert start is not None
    assert space.updates(start) == {}


def test_opening_eta_and_x0_is_reported() -> None:
    data = _with_tune(eta=[1e-4, 1e-3], x0=[[0.1, -2.0, 0.4, 0.0], [0.15, -2.0, 0.4, 0.0]])
    sc = scenario_from_data(data)
    space = SearchSpace(sc, FORMS)
    assert set(space.opened) == {"disturbance.eta", "x0"}
    up = space.updates({**space.start(), "eta": 5e-4, "x0_index": 0})
    assert up["disturbance.eta"] == 5e-4 and up["x0"] == [0.1, -2.0, 0.4, 0.0]
    assert up["assumptions"]["x0"].startswith("OPENED")


@pytest.mark.parametrize("tune, field", [
    ({"designs": []}, "tune.designs"),
    ({"alpha": [0.9, 0.5]}, "tune.alpha"),
    ({"bounds": ["no-such-form"]}, "tune.bounds"),
    ({"R_scale": [0.0, 1.0]}, "tune.R_scale"),
    ({"sdp_objectives": ["decay"], "designs": ["lqr"]}, "tune"),
    ({"colour": "red"}, "tune.colour"),
])
def test_bad_tables_name_the_field(tune: dict, field: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        scenario_from_data(_with_tune(**tune))
    assert exc.value.field == field


def test_a_space_without_free_dimension_is_bad_input() -> None:
    sc = scenario_from_data(_with_tune(R_scale=[1.0, 1.0], T_periods=[1, 1],
                                       alpha=[0.99, 0.99], designs=["lqr"],
                                       bounds=["gronwall"]))
    with pytest.raises(ScenarioError, match="nothing to tune"):
        SearchSpace(sc, FORMS)


def test_default_space_holds_the_users_design() -> None:
    # paper-case1-tuned: alpha = 0.999875 lies above the default range's 0.9999
    sc = load_scenario("paper-case1-tuned")
    space = SearchSpace(sc, FORMS)
    start = space.start()
    assert start is not None and start["alpha"] == sc.terminal.alpha
    assert space.updates(start) == {}
