"""Strategies of the evidence suite (docs/evidence.md §2)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stmpc_verify.evidence.strategies import Space, example_strategy, initial_state


def test_initial_state_radius_and_box(toy) -> None:  # noqa: ANN001
    _sc, pb, d = toy
    sp = Space(pb, d, d.eta, 1.0)
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    for rho in (0.0, 0.5, 1.0, 3.0):
        e = initial_state(sp, rho, np.array([1.0, -2.0, 0.5, 0.0])) - xd0
        assert np.sqrt(e @ d.P @ e) == np.float64(np.sqrt(e @ d.P @ e))
        assert abs(np.sqrt(e @ d.P @ e) - rho * d.r) <= 1e-12 * max(1.0, d.r)
    boxed = Space(pb, d, d.eta, 1.0, box=([-0.1] * 4, [0.1] * 4))
    e = initial_state(boxed, 5.0, np.ones(4)) - xd0
    assert np.all(np.abs(e) <= 0.1 + 1e-15)


def test_examples_are_admissible(toy) -> None:  # noqa: ANN001
    _sc, pb, d = toy
    sp = Space(pb, d, 0.02, 2.0)
    G = np.asarray(pb.model.G, float)
    grid = np.linspace(0.0, 2.0, 201)

    @settings(max_examples=30)
    @given(example=example_strategy(sp), data=st.data())
    def check(example, data) -> None:  # noqa: ANN001
        x0, sig = example
        assert x0.shape == (4,) and np.all(np.isfinite(x0))
        assert np.all(np.linalg.norm(G @ sig(grid), axis=0) <= 0.02 * (1 + 1e-12))

    check()


def test_near_x0_draws_exercise_P1_and_P3_on_the_reach_design() -> None:
    """paper-case1-reach starts outside X_r: a draw near its x0 (90 % of the offset, 10 %
    spread) under a constant worst-direction current makes several hard solves, so P1 and P3
    are exercised (and hold: the design is certified)."""
    import json

    from stmpc_verify.evidence import signals
    from stmpc_verify.evidence.falsify import operating_box, precondition_holds
    from stmpc_verify.evidence.run import run_example
    from stmpc_verify.evidence.strategies import Space, near_state
    from tests.property.conftest import ROOT, auv_design

    sc, pb, d, verdict = auv_design("paper-case1-reach")
    box = operating_box(json.loads((ROOT / "certificates" / "paper-case1-reach.json")
                                   .read_text())["quantities"])
    space = Space(pb, d, d.eta, 1.0, box=box, near=np.asarray(sc.x0, float))
    assert np.allclose(near_state(space, 1.0, np.zeros(pb.model.nx)), sc.x0, atol=1e-12)
    x0 = near_state(space, 0.9, 0.3 * np.ones(pb.model.nx))
    sig = signals.bang_bang(pb.model.G, d.P, d.eta, np.array([0.0]), np.array([1.0]))
    ex = run_example(pb, d, x0, sig, duration=1.0)
    assert precondition_holds(ex) and ex.result.summary["ocp_solves"] >= 3
    res = ex.evidence.results
    assert res["P1"].instances >= 2 and res["P3"].instances >= 2
    if verdict == "certified":
        assert not ex.evidence.violated()


def test_no_near_draws_when_x0_is_inside_X_r(toy) -> None:  # noqa: ANN001
    from stmpc_verify.evidence.strategies import Space, near_state

    _sc, pb, d = toy
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    assert near_state(Space(pb, d, d.eta, 1.0, near=xd0), 1.0, np.ones(4)) is None
