"""Admissible signals (docs/evidence.md §2): bounded by eta at every instant, replayable."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.evidence import signals

G = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.3], [0.2, 2.0]])
P = np.diag([3.0, 2.0, 0.5, 4.0])


@given(times=st.lists(st.floats(0, 10), max_size=6), seed=st.integers(0, 2**32 - 1),
       eta=st.floats(1e-6, 10.0))
def test_piecewise_and_bang_bang_bounded(times: list[float], seed: int, eta: float) -> None:
    rng = np.random.default_rng(seed)
    ts = np.unique(np.concatenate([[0.0], times]))
    grid = np.linspace(0, 12, 241)
    for sig in (signals.piecewise(G, eta, ts, rng.normal(size=(ts.size, 2)),
                                  rng.uniform(size=ts.size)),
                signals.bang_bang(G, P, eta, ts, rng.choice([-1.0, 1.0], size=ts.size)),
                signals.sinusoid(G, eta, 12.0, 0.05, 3.0, 0.4, rng.normal(size=2))):
        assert np.all(np.linalg.norm(G @ sig(grid), axis=0) <= eta * (1 + 1e-12))


def test_worst_direction_maximises_growth() -> None:
    w = signals.worst_direction(G, P)
    assert np.linalg.norm(G @ w) == np.float64(np.linalg.norm(G @ w))
    best = np.sqrt((G @ w) @ P @ (G @ w))
    rng = np.random.default_rng(0)
    for v in rng.normal(size=(500, 2)):
        v = signals.scale_to_ball(G, v, 1.0)
        assert np.sqrt((G @ v) @ P @ (G @ v)) <= best * (1 + 1e-9)


def test_round_trip_is_exact() -> None:
    sig = signals.piecewise(G, 0.1, np.array([0.0, 0.37, 1.2]),
                            np.array([[1.0, 2.0], [-0.3, 0.1], [0.0, 1.0]]),
                            np.array([1.0, 0.5, 0.2]))
    back = signals.PiecewiseSignal.from_data(sig.to_data(), G)
    ts = np.linspace(0, 2, 201)
    assert np.array_equal(sig(ts), back(ts))
    assert sig(0.5).shape == (2,) and np.array_equal(sig(0.5), sig.values[1])
