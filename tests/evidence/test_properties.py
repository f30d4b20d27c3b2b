"""P1-P5 checkers (docs/evidence.md §1) on the certified toy: they are exercised on its loop,
and each reports a violation constructed by hand (so none of them can never fail)."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify.evidence import signals
from stmpc_verify.evidence.properties import TOL, check_run, constraint10_margin
from stmpc_verify.evidence.run import run_example
from stmpc_verify.runtime.simulate import simulate


@pytest.fixture(scope="module")
def toy2(toy):  # noqa: ANN001,ANN201
    return toy[1], toy[2]


@pytest.fixture(scope="module")
def run(toy2):  # noqa: ANN001,ANN201
    pb, d = toy2
    trace: list[dict] = []
    sig = signals.bang_bang(pb.model.G, d.P, d.eta, np.array([0.0]), np.array([1.0]))
    res = simulate(pb, d, "stmpc", duration=2.0, x0=pb.x0, disturbance=sig, trace=trace)
    return res, trace


def test_trace_does_not_change_the_run(toy2, run) -> None:  # noqa: ANN001
    pb, d = toy2
    res, _ = run
    sig = signals.bang_bang(pb.model.G, d.P, d.eta, np.array([0.0]), np.array([1.0]))
    plain = simulate(pb, d, "stmpc", duration=2.0, disturbance=sig)
    assert np.array_equal(plain.log.x, res.log.x, equal_nan=True)
    assert np.array_equal(plain.log.u, res.log.u, equal_nan=True)


def test_properties_hold_and_are_exercised(toy2, run) -> None:  # noqa: ANN001
    pb, d = toy2
    res, trace = run
    ev = check_run(pb, res.design, res, trace)
    assert not ev.violated()
    for p in ("P1", "P2", "P4", "P5"):
        assert ev.results[p].instances > 0, p


def test_P1_reports_a_plan_violating_10(toy2, run) -> None:  # noqa: ANN001
    pb, d = toy2
    res, trace = run
    sol = next(r["sol"] for r in trace if r["kind"] == "solve")
    X = sol.x.copy()
    X[-1] = X[-1] + np.array([2.0, 0.0, 0.0, 0.0])
    m, node = constraint10_margin(pb, d, X, sol.t0, sol.dt)
    assert m > 1.0 and node == X.shape[0] - 1
    from dataclasses import replace

    bad = [dict(r, sol=replace(r["sol"], x=X)) if r["kind"] == "solve" else r for r in trace]
    assert check_run(pb, res.design, res, bad, properties=("P1",)).results["P1"].violated


def test_P2_reports_an_error_above_the_bound(toy2, run) -> None:  # noqa: ANN001
    pb, d = toy2
    res, trace = run

    small = res.design.replace(wbar_gain=res.design.wbar_gain * 1e-3)
    r = check_run(pb, small, res, trace, properties=("P2",)).results["P2"]
    assert r.violated and "measured" in r.detail


def test_P3_reports_a_short_interval(toy2, run) -> None:  # noqa: ANN001
    pb, d = toy2
    res, trace = run
    solve = next(r for r in trace if r["kind"] == "solve")
    fake = [solve, dict(solve, j=solve["j"] + 1)]
    r = check_run(pb, res.design, res, fake, properties=("P3",)).results["P3"]
    assert r.violated and r.excess > TOL["P3"]


def test_P5_reports_leaving_X_r(toy2) -> None:  # noqa: ANN001
    pb, d = toy2
    from dataclasses import replace

    ex = run_example(pb, d, pb.x0, signals.zero(pb.model.G, d.eta), duration=2.0)
    res = ex.result
    log = replace(res.log)
    log.V = res.log.V.copy()
    log.V[-1] = (1.1 * d.r) ** 2
    r = check_run(pb, res.design, replace(res, log=log), [], properties=("P5",)).results["P5"]
    assert r.violated
