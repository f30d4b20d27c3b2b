"""``HeldSteps``: ``k`` held-input RK4 steps in one call are bitwise ``k`` single steps."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.integrate import HeldSteps


@pytest.mark.parametrize("k", [1, 2, 7])
def test_held_steps_equal_single_steps(k: int) -> None:
    pb = load_problem("paper-case1")
    F = pb.plant_step
    held = HeldSteps(F)
    rng = np.random.default_rng(k)
    x = np.asarray(pb.x0, float) + rng.normal(scale=0.1, size=pb.model.nx)
    u = rng.uniform(-500, 500, size=pb.model.nu)
    W = rng.normal(scale=0.05, size=(k, pb.model.nw))
    xs = [x]
    for i in range(k):
        xs.append(np.asarray(F(xs[-1], u, W[i])).ravel())
    X = held.run(x, u, W)
    assert X.shape == (k, pb.model.nx)
    assert np.array_equal(X, np.array(xs[1:]))
    # the disturbance of step i acts on step i: reordering W changes the states
    if k > 1:
        assert not np.array_equal(held.run(x, u, W[::-1]), X)
