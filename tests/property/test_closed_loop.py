"""P1-P5 on the running STMPC (issue 8 §1; docs/evidence.md §1): they hold for the certified
toy design (whose closed loop solves OCPs) and for the shipped certified AUV designs started
outside X_r, for initial states in and outside X_r and admissible disturbance signals."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from stmpc_verify.evidence.falsify import precondition_holds
from stmpc_verify.evidence.run import run_example
from stmpc_verify.evidence.strategies import Space, example_strategy, initial_state

from .conftest import AUV_CERTIFIED, auv_design

#: Run length of the toy examples (the toy enters X_r after about 1 s).
TOY_DURATION = 2.0
AUV_DURATION = 3.0


def _report(ex) -> str:  # noqa: ANN001
    return "; ".join(f"{r.name}: {r.detail} (excess {r.excess:.3g})"
                     for r in ex.evidence.violated())


@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_toy_properties_hold(toy, data) -> None:  # noqa: ANN001
    _sc, pb, design = toy
    x0, sig = data.draw(example_strategy(Space(pb, design, design.eta, TOY_DURATION)))
    ex = run_example(pb, design, x0, sig, duration=TOY_DURATION)
    assume(precondition_holds(ex))  # bounded by hypothesis's filter health check
    assert not ex.evidence.violated(), _report(ex)


def test_toy_exercises_the_ocp_path(toy) -> None:  # noqa: ANN001
    """From the scenario's x0 (outside X_r) the toy loop solves an OCP, checks P1 at every
    control node of its plan, samples (P2) and switches to the terminal law (P5)."""
    sc, pb, design = toy
    import numpy as np

    from stmpc_verify.evidence import signals

    sig = signals.bang_bang(pb.model.G, design.P, design.eta, np.array([0.0, 0.5]),
                            np.array([1.0, -1.0]))
    ex = run_example(pb, design, np.asarray(sc.x0, float), sig, duration=TOY_DURATION)
    assert ex.result.summary["ocp_solves"] >= 1
    res = ex.evidence.results
    assert res["P1"].instances >= 5 and res["P2"].instances >= 1 and res["P5"].instances > 10
    assert not ex.evidence.violated(), _report(ex)


@pytest.mark.parametrize("name", AUV_CERTIFIED)
def test_auv_certified_designs(name: str) -> None:
    """Shipped certified AUV designs, started in and outside X_r (OCP solves happen)."""
    _sc, pb, design, verdict = auv_design(name)
    if verdict != "certified":
        pytest.skip(f"{name} is {verdict} in the shipped audit")
    space = Space(pb, design, design.eta, AUV_DURATION, rho_max=3.0)

    @settings(max_examples=min(settings().max_examples, 8),
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(example_strategy(space))
    def check(example) -> None:  # noqa: ANN001
        ex = run_example(pb, design, example[0], example[1], duration=AUV_DURATION)
        assume(precondition_holds(ex))
        assert not ex.evidence.violated(), _report(ex)

    check()
    # and one deterministic start outside X_r that exercises P1-P4
    import numpy as np

    from stmpc_verify.evidence import signals

    x0 = initial_state(space, 3.0, np.ones(pb.model.nx))
    sig = signals.bang_bang(pb.model.G, design.P, design.eta, np.array([0.0, 1.0]),
                            np.array([1.0, -1.0]))
    ex = run_example(pb, design, x0, sig, duration=AUV_DURATION)
    assert ex.result.summary["ocp_solves"] >= 2
    assert all(ex.evidence.results[p].instances > 0 for p in ("P1", "P2", "P3", "P5"))
    assert not ex.evidence.violated(), _report(ex)
