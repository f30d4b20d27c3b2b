"""Simulator, log format and summary (docs/math.md §7, 8)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.runtime.simlog import load_log
from stmpc_verify.runtime.simulate import SUMMARY_SCHEMA, simulate
from tests.runtime.controllers.test_controllers import lqr_reference_design


@pytest.fixture(scope="module")
def run():  # noqa: ANN201
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    return pb, des, simulate(pb, des, "stmpc", duration=1.5, eta=0.05)


@pytest.mark.parametrize("kw,match", [
    ({"duration": -1.0}, "duration"),
    ({"duration": float("nan")}, "duration"),
    ({"duration": 0.005}, "duration"),           # not a whole number of plant steps
    ({"eta": float("nan")}, "eta"),
    ({"eta": -0.1}, "eta"),
    ({"seed": -3}, "seed"),
    ({"backend": "cplex"}, "backend"),
    ({"controller": "lqr"}, "unknown controller"),
])
def test_bad_options_raise_scenario_error(kw: dict, match: str) -> None:
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    ctrl = kw.pop("controller", "stmpc")
    with pytest.raises(ScenarioError, match=match):
        simulate(pb, des, ctrl, **kw)


def test_plant_is_rk4_zoh_with_the_seeded_disturbance(run) -> None:  # noqa: ANN001
    pb, _des, res = run
    log = res.log
    dist = pb.disturbance(pb.scenario.seed, 0.05)
    np.testing.assert_array_equal(log.w, np.asarray(dist(log.t)).T)
    for j in (0, 17, 90, 149):
        xn = np.asarray(pb.plant_step(log.x[j], log.u[j], log.w[j])).ravel()
        np.testing.assert_array_equal(log.x[j + 1], xn)
    np.testing.assert_allclose(log.x_d, np.asarray(pb.reference.state(log.t)).T)
    assert np.all(np.isnan(log.u[-1]))


def test_log_V_and_errors(run) -> None:  # noqa: ANN001
    pb, _des, res = run
    log, des = res.log, res.design
    for j in (0, 40, 150):
        xe = pb.errors.error(log.x[j], log.x_d[j])
        np.testing.assert_allclose(log.x_e[j], xe)
        assert log.V[j] == pytest.approx(des.norm_P(pb, xe, log.x_d[j]) ** 2, rel=1e-12)
    assert np.all(np.abs(log.x_e[:, 2]) <= np.pi)


def test_summary_consistent_with_log(run) -> None:  # noqa: ANN001
    pb, des, res = run
    s, log = res.summary, res.log
    assert s["schema"] == SUMMARY_SCHEMA
    assert s["controller"] == "stmpc" and s["eta"] == 0.05 and s["seed"] == pb.scenario.seed
    assert s["scenario"] == {"name": "paper-case1", "sha256": pb.scenario.sha256()}
    assert s["ocp_solves"] == int(log.trigger.sum())
    assert s["samples"] == int(log.sample.sum())
    ep = np.hypot(log.x_e[:, 0], log.x_e[:, 1])
    assert s["tracking"]["position_rmse"] == pytest.approx(np.sqrt(np.mean(ep ** 2)))
    iae = float(np.sum((ep[1:] + ep[:-1]) / 2 * np.diff(log.t)))
    assert s["tracking"]["position_iae"] == pytest.approx(iae)
    assert s["peak_input"] == pytest.approx(np.max(np.abs(log.u[:-1])))
    st = log.solve_time[log.trigger]
    assert s["solve_time"]["median"] == pytest.approx(np.median(st))
    if s["t_enter_Xr"] is not None:
        j = int(round(s["t_enter_Xr"] / 0.01))
        assert log.sample[j] and log.V[j] <= des.r ** 2
        assert not np.any(log.sample[:j] & (log.V[:j] <= des.r ** 2))
        assert s["solves_before_Xr"] == int(log.trigger[:j].sum())
    tt = log.t[log.trigger]
    if tt.size > 1:
        assert s["inter_trigger"]["min"] == pytest.approx(np.diff(tt).min())
    assert s["design"]["delta_min"] == pytest.approx(res.design.delta_min)
    assert s["slack_total"] == pytest.approx(np.nansum(log.slack[log.soft]))
    json.dumps(s, allow_nan=False)  # plain JSON


def test_log_files_roundtrip(run, tmp_path) -> None:  # noqa: ANN001
    _pb, _des, res = run
    files = res.log.save(tmp_path)
    back = load_log(tmp_path)
    assert back.equal_except_timing(res.log)
    np.testing.assert_array_equal(back.solve_time, res.log.solve_time)
    assert back.meta["names"]["state"][0] == "x"
    with np.load(files["npz"], allow_pickle=False) as z:
        assert z["x"].shape == res.log.x.shape
    df = pd.read_csv(files["csv"])
    assert len(df) == res.log.t.size
    np.testing.assert_array_equal(df["t"].to_numpy(), res.log.t)
    np.testing.assert_array_equal(df["x_e_y"].to_numpy(), res.log.x_e[:, 1])
    assert df["trigger"].sum() == res.summary["ocp_solves"]
    assert df["sample"].sum() == res.summary["samples"]
    assert set(df["mode"].unique()) <= {0, 1, 2}
