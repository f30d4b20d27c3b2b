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
