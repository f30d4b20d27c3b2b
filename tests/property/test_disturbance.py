"""Disturbance profiles never exceed the declared eta (docs/math.md §8)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core.disturbance import Disturbance
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import falcon

G_FALCON = falcon().G
G_OTHER = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.3], [0.2, 2.0]])


@given(eta=st.one_of(st.just(0.0), st.floats(1e-200, 10)),
       profile=st.sampled_from(["sinusoidal", "constant", "random", "none"]),
       seed=st.integers(0, 2**32 - 1), G=st.sampled_from([G_FALCON, G_OTHER]),
       times=st.lists(st.floats(0, 1e4), min_size=1, max_size=50))
def test_profile_bounded_by_eta(eta: float, profile: str, seed: int, G: np.ndarray,
                                times: list[float]) -> None:
    d = Disturbance(G=G, eta=eta, profile=profile, seed=seed)
    n = np.linalg.norm(G @ d(np.array(times)), axis=0)
    assert np.all(n <= eta * (1 + 1e-12))


@pytest.mark.parametrize("profile", ["sinusoidal", "constant", "random"])
def test_profile_reaches_eta(profile: str) -> None:
    """Scaled to eta, not merely below it: the bound is attained (within 1%)."""
    d = Disturbance(G=G_FALCON, eta=0.01, profile=profile, seed=3)
    n = np.linalg.norm(d.state_disturbance(np.linspace(0, 200, 20001)), axis=0)
    assert n.max() == pytest.approx(0.01, rel=1e-2)


def test_sinusoidal_shape_matches_spec() -> None:
    d = Disturbance(G=G_FALCON, eta=0.003)
    t = np.array([0.0, 1.0, 7.0])
    w = d(t)
    shape = np.vstack([np.sin(0.5 * t) + 0.5, np.cos(0.3 * t), 0.1 * np.sin(0.25 * t)])
    rho = w[1, 0] / shape[1, 0]
    np.testing.assert_allclose(w, rho * shape, rtol=1e-12)


def test_random_profile_depends_on_seed() -> None:
    t = np.linspace(0, 10, 11)
    a = Disturbance(G=G_FALCON, eta=0.01, profile="random", seed=1)(t)
    b = Disturbance(G=G_FALCON, eta=0.01, profile="random", seed=1)(t)
    c = Disturbance(G=G_FALCON, eta=0.01, profile="random", seed=2)(t)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("kw, match", [
    ({"eta": -1.0}, "disturbance.eta"), ({"eta": float("nan")}, "disturbance.eta"),
    ({"eta": 1.0, "profile": "gusty"}, "unknown profile"),
    ({"eta": 1e-250}, "too small"),
    ({"eta": 1.0, "profile": "constant", "direction": (1.0, 0.0)}, "disturbance.direction"),
])
def test_bad_disturbance(kw: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        Disturbance(G=G_FALCON, **kw)
