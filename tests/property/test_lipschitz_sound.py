"""Property: the sound Lipschitz bound is never below a sampled difference quotient.

"A sound bound below a sampled slope is a bug" (issue 3).  The slopes here are genuine
difference quotients of pairs of states (not the Jacobian norms the estimators use), computed
straight from the model's CasADi ``f`` and, for the reference frame, from the Falcon's frame map
written out by hand, so they do not share code with the bound.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify import load_problem
from stmpc_verify.offline.lipschitz import lipschitz_constants


@pytest.fixture(scope="module")
def case1():
    return load_problem("paper-case1")


def _falcon_T_and_Tdot(xd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Falcon reference-frame map blkdiag(R(psi_d)^T, 1, I3) and its time derivative."""
    c, s, rate = np.cos(xd[2]), np.sin(xd[2]), xd[5]
    T = np.eye(6)
    T[:2, :2] = [[c, s], [-s, c]]
    Td = np.zeros((6, 6))
    Td[:2, :2] = rate * np.array([[-s, c], [-c, -s]])
    return T, Td


interval = st.tuples(st.floats(-3.0, 3.0), st.floats(0.01, 1.5))


@given(psi=interval, u=interval, v=interval, r=interval,
       frame=st.sampled_from(["inertial", "reference"]), seed=st.integers(0, 2**31 - 1))
def test_sound_bound_dominates_sampled_slopes(case1, psi, u, v, r, frame, seed):
    rng = np.random.default_rng(seed)
    lower = np.array([-1.0, -1.0, psi[0], u[0], v[0], r[0]])
    upper = lower + np.array([2.0, 2.0, psi[1], u[1], v[1], r[1]])
    B = rng.normal(size=(6, 6))
    P = B @ B.T + 0.2 * np.eye(6)
    sc = case1.scenario
    sc2 = sc.model_copy(update={"lipschitz": sc.lipschitz.model_copy(update={
        "operating_set": "absolute-box", "box_lower": lower.tolist(),
        "box_upper": upper.tolist(), "box_halfwidth": None})})
    prob = dataclasses.replace(case1, scenario=sc2)
    rep = lipschitz_constants(prob, P, frame, methods=("sampled", "sound"), samples=20,
                              subdivisions=2, max_boxes=120, seed=seed % 1000)
    bound = {q: rep.value(q, "sound") for q in ("l2", "LP", "mu")}
    assert all(b is not None for b in bound.values())
    lam, V = np.linalg.eigh(P)
    W = (V * np.sqrt(lam)) @ V.T

    f = case1.model.f
    t_end = rep.operating_set["t_range"][1]
    n = 150
    X = rng.uniform(lower, upper, size=(n, 6))
    near = rng.random(n) < 0.5
    Y = np.where(near[:, None], np.clip(X + rng.normal(scale=1e-3, size=(n, 6)), lower, upper),
                 rng.uniform(lower, upper, size=(n, 6)))
    U = rng.uniform(case1.model.u_lb, case1.model.u_ub, size=(n, 3))
    ts = rng.uniform(0.0, t_end, size=n)
    for k in range(n):
        d = X[k] - Y[k]
        if np.linalg.norm(d) < 1e-6:
            continue
        df = (np.array(f(X[k], U[k], np.zeros(3))) - np.array(f(Y[k], U[k], np.zeros(3)))).ravel()
        if frame == "reference":
            T, Td = _falcon_T_and_Tdot(case1.reference.state(ts[k]))
            dg, de = Td @ d + T @ df, T @ d
        else:
            dg, de = df, d
        slope = {"l2": np.linalg.norm(dg) / np.linalg.norm(de),
                 "LP": np.linalg.norm(W @ dg) / np.linalg.norm(W @ de),
                 "mu": float(dg @ P @ de) / float(de @ P @ de)}
        for q, s in slope.items():
            # 1e-9: rounding of the slope itself (f(x) - f(y) for pairs 1e-3 apart)
            assert s <= bound[q] + 1e-9 * (1 + abs(bound[q])), (
                f"sound {q} bound {bound[q]} below the sampled slope {s}: a bug")


@given(h=st.lists(st.floats(0.02, 1.5), min_size=4, max_size=4),
       frame=st.sampled_from(["inertial", "reference"]), seed=st.integers(0, 2**31 - 1))
def test_sound_bound_dominates_slopes_around_the_reference(case1, h, frame, seed):
    """Reference-box: pairs x = x_d(t) + z1, y = x_d(t) + z2 with z in the error box."""
    rng = np.random.default_rng(seed)
    half = np.array([1.0, 1.0, *h])
    B = rng.normal(size=(6, 6))
    P = B @ B.T + 0.2 * np.eye(6)
    sc = case1.scenario
    sc2 = sc.model_copy(update={"lipschitz": sc.lipschitz.model_copy(update={
        "operating_set": "reference-box", "box_halfwidth": half.tolist()})})
    prob = dataclasses.replace(case1, scenario=sc2)
    rep = lipschitz_constants(prob, P, frame, methods=("sampled", "sound"), samples=20,
                              subdivisions=2, max_boxes=120, seed=seed % 1000)
    bound = {q: rep.value(q, "sound") for q in ("l2", "LP", "mu")}
    assert all(b is not None for b in bound.values())
    lam, V = np.linalg.eigh(P)
    W = (V * np.sqrt(lam)) @ V.T
    f = case1.model.f
    t_end = rep.operating_set["t_range"][1]
    for _ in range(100):
        t = rng.uniform(0.0, t_end)
        xd = case1.reference.state(t)
        z1, z2 = rng.uniform(-half, half), rng.uniform(-half, half)
        if rng.random() < 0.5:
            z2 = np.clip(z1 + rng.normal(scale=1e-3, size=6), -half, half)
        d = z1 - z2
        if np.linalg.norm(d) < 1e-6:
            continue
        u = rng.uniform(case1.model.u_lb, case1.model.u_ub)
        df = (np.array(f(xd + z1, u, np.zeros(3))) - np.array(f(xd + z2, u, np.zeros(3)))).ravel()
        if frame == "reference":
            T, Td = _falcon_T_and_Tdot(xd)
            dg, de = Td @ d + T @ df, T @ d
        else:
            dg, de = df, d
        slope = {"l2": np.linalg.norm(dg) / np.linalg.norm(de),
                 "LP": np.linalg.norm(W @ dg) / np.linalg.norm(W @ de),
                 "mu": float(dg @ P @ de) / float(de @ P @ de)}
        for q, s in slope.items():
            assert s <= bound[q] + 1e-9 * (1 + abs(bound[q])), (
                f"sound {q} bound {bound[q]} below the sampled slope {s}: a bug")
