"""Dense admissibility of the ``random`` disturbance profile beyond its 400 s calibration
window (issue 8 §1, second missing test): ``||G w(t)|| <= eta`` on a 0.05 s grid over
[400, 10^4] s for several seeds and two G matrices. Without the radial clip the profile exceeds
eta there (the broken variant below, found by hypothesis and shrunk)."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import find, settings
from hypothesis import strategies as st

from stmpc_verify.core.disturbance import Disturbance
from stmpc_verify.core.models import falcon

G_FALCON = falcon().G
G_OTHER = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.3], [0.2, 2.0]])
GRID = np.arange(400.0, 1e4, 0.05)
ETA = 0.003


def peak_ratio(G: np.ndarray, seed: int) -> float:
    d = Disturbance(G=G, eta=ETA, profile="random", seed=seed)
    return float(np.max(np.linalg.norm(G @ d(GRID), axis=0)) / ETA)


@pytest.mark.parametrize("G", [G_FALCON, G_OTHER], ids=["falcon", "other"])
@pytest.mark.parametrize("seed", [0, 1, 2, 7])
def test_random_profile_dense_beyond_calibration(G: np.ndarray, seed: int) -> None:
    assert peak_ratio(G, seed) <= 1.0 + 1e-12


def test_clip_removed_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """Broken variant: the radial clip removed; some seed then exceeds eta after 400 s."""

    def unclipped(self, t):  # noqa: ANN001,ANN202
        ts = np.atleast_1d(np.asarray(t, float))
        W = self._scale * self._shape(ts)
        return W[:, 0] if np.ndim(t) == 0 else W

    monkeypatch.setattr(Disturbance, "__call__", unclipped)
    seed = find(st.integers(0, 1000), lambda s: peak_ratio(G_OTHER, s) > 1.0 + 1e-12,
                settings=settings(max_examples=50, database=None, deadline=None),
                random=random.Random(0))
    assert peak_ratio(G_OTHER, seed) > 1.0 + 1e-12
