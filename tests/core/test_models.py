"""Falcon model: CasADi dynamics against an independent numpy implementation of docs/math.md §2,
Jacobians against finite differences, and the Model contract for user factories."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import FALCON_PARAMS, falcon, load_model

# docs/math.md §2 table, typed in again here (not imported) so the oracle is independent.
M_U, M_V, M_R = 116.0 + 167.6, 116.0 + 477.2, 13.1 + 15.9
XU, YV, NR, DU, DV, DR = 26.9, 35.8, 3.5, 241.3, 503.8, 76.9


def falcon_numpy(x: np.ndarray, tau: np.ndarray, n_r: np.ndarray) -> np.ndarray:
    """docs/math.md §2 in matrix form: eta_dot = S(psi) nu, M nu_dot + C nu + D nu = tau + n_r."""
    psi, nu = x[2], x[3:]
    u, v, r = nu
    S = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    M = np.diag([M_U, M_V, M_R])
    C = np.array([[0, 0, -M_V * v], [0, 0, M_U * u], [M_V * v, -M_U * u, 0]])
    D = np.diag([XU + DU * abs(u), YV + DV * abs(v), NR + DR * abs(r)])
    nu_dot = np.linalg.solve(M, tau + n_r - C @ nu - D @ nu)
    return np.concatenate([S @ nu, nu_dot])


finite = st.floats(-3, 3, allow_nan=False)


@given(x=st.lists(finite, min_size=6, max_size=6), tau=st.lists(
    st.floats(-1000, 1000), min_size=3, max_size=3), w=st.lists(
    st.floats(-50, 50), min_size=3, max_size=3))
def test_falcon_matches_numpy(x: list[float], tau: list[float], w: list[float]) -> None:
    m = falcon()
    got = np.array(m.f(x, tau, w)).ravel()
    want = falcon_numpy(np.array(x), np.array(tau), np.array(w))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_derived_masses_match_spec() -> None:
    m = falcon()
    # G = [0; M^-1]: the spec's "DeducedCoef" [283.6; 593.2; 29.0].
    np.testing.assert_allclose(1 / np.diag(m.G[3:]), [283.6, 593.2, 29.0], rtol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_jacobians_match_finite_differences(seed: int) -> None:
    m = falcon()
    rng = np.random.default_rng(seed)
    # Keep velocities away from 0, where |.| has a kink.
    x = rng.uniform(-2, 2, 6)
    x[3:] = np.sign(x[3:]) * (0.1 + np.abs(x[3:]))
    tau = rng.uniform(-500, 500, 3)
    w = np.zeros(3)
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    J = ca.Function("J", [xs, us], [ca.jacobian(m.f(xs, us, w), ca.vertcat(xs, us))])
    Jad = np.array(J(x, tau))
    h = 1e-6
    z = np.concatenate([x, tau])
    Jfd = np.zeros_like(Jad)
    for k in range(9):
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        Jfd[:, k] = (falcon_numpy(zp[:6], zp[6:], w) - falcon_numpy(zm[:6], zm[6:], w)) / (2 * h)
    np.testing.assert_allclose(Jad, Jfd, rtol=1e-6, atol=1e-6)


def test_parameter_override_changes_dynamics() -> None:
    base, heavy = falcon(), falcon(m=200.0)
    x, tau = [0, 0, 0, 0.5, 0, 0], [100, 0, 0]
    assert float(heavy.f(x, tau, [0, 0, 0])[3]) < float(base.f(x, tau, [0, 0, 0])[3])
    assert heavy.params["m"] == 200.0 and base.params == FALCON_PARAMS


def test_unknown_parameter_is_rejected() -> None:
    with pytest.raises(ScenarioError, match=r"model\.params\.mass.*unknown Falcon parameter"):
        falcon(mass=1.0)


def test_nonpositive_added_mass_is_rejected() -> None:
    with pytest.raises(ScenarioError, match="added-mass"):
        falcon(m=-500.0)


def test_user_model_by_import_path() -> None:
    m = load_model("tests.toy_models:damped_point", {"c": 0.3})
    assert (m.nx, m.nu, m.nw) == (4, 2, 2)
    np.testing.assert_allclose(np.array(m.f([0, 0, 1, 0], [0, 0], [0, 0])).ravel(),
                               [1, 0, -0.3, 0])


@pytest.mark.parametrize("spec, match", [
    ("nosuchmodel", "unknown model 'nosuchmodel'"),
    ("no_such_pkg.mod:factory", "cannot import module 'no_such_pkg.mod'"),
    ("tests.toy_models:missing", "has no callable 'missing'"),
    ("tests.toy_models:not_a_model", "returned str, expected"),
])
def test_bad_model_specs(spec: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_model(spec)


def test_contract_violation_nonaffine_disturbance() -> None:
    from dataclasses import replace

    m = falcon()
    x, u, w = ca.SX.sym("x", 6), ca.SX.sym("u", 3), ca.SX.sym("w", 3)
    bad = ca.Function("bad", [x, u, w], [m.f(x, u, w) + ca.vertcat(w**2, ca.SX.zeros(3))])
    with pytest.raises(ScenarioError, match=r"model\.G.*affinely"):
        replace(m, f=bad).validate()
