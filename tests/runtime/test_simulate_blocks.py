"""The block integration of the closed loop (:meth:`Controller.act_block`,
:class:`stmpc_verify.core.integrate.HeldSteps`) changes no number of the log.

* a 4 s ``stmpc`` run of ``paper-case1-reach`` (the shipped design, 3 OCP solves, then the
  terminal law) equals, to 1e-12, the log the runtime wrote *before* the block integration
  (``tests/data/runtime/paper-case1-reach-4s.json``, written at commit f174bbc by
  ``tests/data/runtime/make_golden.py``), for the ``ipopt`` and ``fast`` backends;
* every controller gives bit for bit the same log with blocks as with one plant step per call
  (``blocks=False``), on runs with open-loop phases, soft solves and failed solves.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.runtime.controllers import CONTROLLERS, STMPC
from stmpc_verify.runtime.simlog import SimLog
from stmpc_verify.runtime.simulate import simulate
from tests.paths import DATA
from tests.runtime.controllers.test_controllers import lqr_reference_design

GOLDEN = DATA / "runtime" / "paper-case1-reach-4s.json"
TOL = 1e-12
#: The scenario inputs of the golden run (paper-case1-reach as of f174bbc) that the shipped
#: scenario has since changed (docs/bound-forms.md §7.1: T = 0.03 s, x0 at 0.073 of the offset);
#: the design comes from the golden file itself.
GOLDEN_INPUTS = {"x0": [0.0, 0.035, 1.139604050424147, 0.6592721013409453, 0.0, 0.0],
                 "horizon.T": 0.05, "horizon.control_period": 0.05}


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def _golden_problem(golden: dict):  # noqa: ANN202
    return build(load_scenario(golden["scenario"]).with_updates(GOLDEN_INPUTS))


def _mismatches(log: SimLog, ref: dict) -> list[str]:
    """Columns of ``log`` that differ from the golden run ``ref`` (floats beyond TOL)."""
    bad = []
    for key, arr in (("x", log.x), ("u", log.u[:-1]), ("V", log.V)):
        want = np.array(ref[key], float)
        if arr.shape != want.shape or not np.allclose(arr, want, rtol=0, atol=TOL):
            bad.append(key)
    e = {str(j): float(log.e_sample[j]) for j in np.flatnonzero(np.isfinite(log.e_sample))}
    if e.keys() != ref["e_sample"].keys() or any(
            abs(e[k] - ref["e_sample"][k]) > TOL for k in e):
        bad.append("e_sample")
    for key in ("trigger", "sample", "soft", "failed"):
        if np.flatnonzero(getattr(log, key)).tolist() != ref[key]:
            bad.append(key)
    if log.mode.tolist() != ref["mode"] or log.iterations.tolist() != ref["iterations"]:
        bad.append("mode/iterations")
    trig = np.flatnonzero(log.trigger)
    if {str(j): str(log.solver_status[j]) for j in trig} != ref["solver_status"]:
        bad.append("solver_status")
    if any(abs(float(log.slack[j]) - ref["slack"][str(j)]) > TOL for j in trig):
        bad.append("slack")
    return bad


@pytest.mark.parametrize("backend", ["ipopt", "fast"])
def test_reach_log_equals_the_log_before_the_optimisation(golden, backend) -> None:  # noqa: ANN001
    pb = _golden_problem(golden)
    design = Design.from_data(golden["design"])
    # the golden run used the scenario's eta of its day, which was the design's eta (the
    # shipped scenario has since moved to half of a larger eta_max)
    log = simulate(pb, design, golden["controller"], duration=golden["duration"],
                   backend=backend, eta=design.eta).log
    assert _mismatches(log, golden["runs"][backend]) == []


def test_golden_comparison_detects_a_changed_run(golden) -> None:  # noqa: ANN001
    """The comparison can fail: the same run without disturbance differs from the golden."""
    pb = _golden_problem(golden)
    design = Design.from_data(golden["design"])
    log = simulate(pb, design, "stmpc", duration=golden["duration"], backend="fast",
                   eta=0.0).log
    assert "x" in _mismatches(log, golden["runs"]["fast"])


@pytest.fixture(scope="module")
def case1():  # noqa: ANN201
    """paper-case1 with L = 10: open-loop phases of 2-3 held steps between samples, soft
    solves, triggers by the sampling rule and the dual-mode switch within 1.5 s."""
    pb = load_problem("paper-case1")
    return pb, lqr_reference_design(pb, L=10.0)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_blocks_equal_single_steps(case1, controller) -> None:  # noqa: ANN001
    """paper-case1 from its infeasible start (soft solves, open-loop phases with samples)."""
    pb, des = case1
    a = simulate(pb, des, controller, duration=1.5, backend="fast")
    b = simulate(pb, des, controller, duration=1.5, backend="fast", blocks=False)
    assert a.log.equal_except_timing(b.log)
    if controller == "stmpc":
        s = a.summary
        assert s["soft_solves"] > 0 and s["samples"] > s["ocp_solves"] > 5
        assert s["dual_mode_switch"] is not None


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_blocks_equal_single_steps_with_failed_solves(controller) -> None:  # noqa: ANN001
    """Every solve fails (IPOPT capped at one iteration): the fallback input is held."""
    pb = build(load_problem("paper-case1").scenario.with_updates({"solver.max_iter": 1}))
    des = lqr_reference_design(pb)
    a = simulate(pb, des, controller, duration=0.3)
    b = simulate(pb, des, controller, duration=0.3, blocks=False)
    assert a.summary["failures"] > 0 and a.summary["fallback_steps"] > 0
    assert a.log.equal_except_timing(b.log)


def test_block_equality_detects_a_missing_prediction_step(case1, monkeypatch) -> None:  # noqa: ANN001
    """Broken variant: an ``act_block`` that does not advance ``x_hat`` over the held steps
    changes the measured sampling errors, and the comparison says so."""
    pb, des = case1
    ref = simulate(pb, des, "stmpc", duration=1.5, backend="fast", blocks=False)

    def broken(self, j, x, limit):  # noqa: ANN001,ANN202
        x_hat = self.x_hat
        u, k = good(self, j, x, limit)
        if k > 1 and not self.terminal and not self.in_fallback and x_hat is not None:
            self.x_hat = self.ctx.nominal_step(x_hat, u, 1)  # one step instead of k
        return u, k

    good = STMPC.act_block
    monkeypatch.setattr(STMPC, "act_block", broken)
    bad = simulate(pb, des, "stmpc", duration=1.5, backend="fast")
    assert not bad.log.equal_except_timing(ref.log)


def test_timing_components_are_reported(case1) -> None:  # noqa: ANN001
    pb, des = case1
    t = simulate(pb, des, "stmpc", duration=0.5, backend="fast").timing
    assert set(t) == {"setup", "plant", "solver", "prediction", "controller", "loop", "post",
                      "total"}
    assert all(v >= 0 for k, v in t.items() if k != "controller")
    assert t["plant"] + t["solver"] + t["prediction"] <= t["loop"] <= t["total"]
