"""Centred (linearised mean-value) norm bounds (stmpc_verify.offline.lipschitz.centred;
docs/sound-bounds.md §2-§3): analytic oracles, sampled slopes, and broken variants."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from stmpc_verify.offline.lipschitz import centred as cmod
from stmpc_verify.offline.lipschitz import lipschitz_constants
from stmpc_verify.offline.lipschitz.centred import CentredMatrix, centred_bounds
from stmpc_verify.offline.lipschitz.norms import interval_bounds, point_values, weighting

from .test_lipschitz import _problem

X = ca.SX.sym("x")
Y = ca.SX.sym("y")


def _bounds(expr, lo, hi, P, **kw):
    fun = ca.Function("A", [ca.vertcat(X, Y)], [expr])
    cm = CentredMatrix(fun, [(0, 0), (0, 1)])
    enc = cm.enclose([np.atleast_2d(lo)], [np.atleast_2d(hi)])
    wt = weighting(P, 2)
    return centred_bounds(enc, wt, ("l2", "LP", "mu"), **kw)[0], enc, wt, fun


def _sampled(fun, lo, hi, wt, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    pts = lo + (hi - lo) * rng.uniform(0, 1, (n, 2))
    pts = np.vstack([pts, [lo, hi, [lo[0], hi[1]], [hi[0], lo[1]]]])
    A = np.array([np.array(fun(p)) for p in pts])
    return {q: float(v.max()) for q, v in point_values(A, wt).items()}


def test_rotation_term_adds_nothing_to_the_lognorm():
    """A = [[-1, x], [-x, -2]]: the skew part does not change mu_I = -1 (exact for every x);
    the centred form finds it exactly, the natural mid-radius form does not."""
    h = 0.5
    expr = ca.vertcat(ca.horzcat(-1.0, X), ca.horzcat(-X, -2.0))
    b, enc, wt, _ = _bounds(expr, np.array([-h, 0.0]), np.array([h, 0.0]), np.eye(2))
    assert -1.0 <= b["mu"][0] <= -1.0 + 1e-8
    nat = interval_bounds(enc["Al"], enc["Ah"], wt)
    assert nat["mu"][0] >= -1.0 + 0.9 * h   # the natural form pays ||S_r|| = h
    # l2 = ||A||: largest at |x| = h; exact for the linear model
    truth = max(np.linalg.norm(np.array([[-1, s * h], [-s * h, -2]]), 2) for s in (-1, 1))
    assert truth <= b["l2"][0] <= truth * (1 + 1e-8)


@pytest.mark.parametrize("h", [0.1, 0.4])
def test_quadratic_oracle_and_dropped_remainder(h):
    """A = diag(-1 + x^2, -3): sup mu = -1 + h^2.  The bound is above the truth and within
    the Taylor remainder 1/2 |d2A| h^2 = h^2 of it; without the remainder it is -1 (below the
    truth): the broken variant is caught."""
    expr = ca.vertcat(ca.horzcat(-1.0 + X**2, 0.0), ca.horzcat(0.0, -3.0))
    lo, hi = np.array([-h, 0.0]), np.array([h, 0.0])
    b, enc, wt, _ = _bounds(expr, lo, hi, np.eye(2))
    truth = -1.0 + h**2
    assert truth <= b["mu"][0] <= -1.0 + 2 * h**2 + 1e-9
    broken, *_ = _bounds(expr, lo, hi, np.eye(2), remainder=False)
    assert broken["mu"][0] < truth


@pytest.mark.parametrize("seed", range(4))
def test_bound_dominates_sampled_values_with_a_general_P(seed):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(2, 2))
    P = B @ B.T + 0.2 * np.eye(2)
    expr = ca.vertcat(ca.horzcat(ca.sin(X) * Y, ca.fabs(Y) * Y), ca.horzcat(X * Y, ca.cos(Y)))
    c = rng.uniform(-1, 1, 2)
    w = rng.uniform(0.05, 0.6, 2)
    lo, hi = c - w, c + w
    b, _, wt, fun = _bounds(expr, lo, hi, P)
    smp = _sampled(fun, lo, hi, wt)
    for q in ("l2", "LP", "mu"):
        assert b[q][0] >= smp[q], (q, b[q][0], smp[q])


def test_bound_tightens_quadratically():
    expr = ca.vertcat(ca.horzcat(ca.sin(X) * Y, X), ca.horzcat(-X, ca.cos(Y) - 2.0))
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    gaps = []
    for h in (0.2, 0.1, 0.05):
        lo, hi = np.array([0.3 - h, 0.5 - h]), np.array([0.3 + h, 0.5 + h])
        b, _, wt, fun = _bounds(expr, lo, hi, P)
        gaps.append(b["mu"][0] - _sampled(fun, lo, hi, wt)["mu"])
    assert all(g >= 0 for g in gaps)
    assert gaps[2] < gaps[0] / 8   # second order: about /16 for a quarter of the width


def test_vertex_enumeration_is_exact_for_a_linear_model():
    """For A affine in v the sup of mu over the box is at a vertex: the bound with all
    variables enumerated equals the best vertex value."""
    expr = ca.vertcat(ca.horzcat(X - 1.0, 2 * Y), ca.horzcat(-Y, 0.5 * X - Y))
    P = np.array([[1.5, 0.2], [0.2, 1.0]])
    lo, hi = np.array([-0.3, -0.2]), np.array([0.4, 0.5])
    b, _, wt, fun = _bounds(expr, lo, hi, P, vertex_dims=2)
    corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
    best = point_values(np.array([np.array(fun(p)) for p in corners]), wt)["mu"].max()
    # the vertices use the symmetric box |delta| <= max(c - lo, hi - c): equal here
    assert best <= b["mu"][0] <= best + 1e-8 * (1 + abs(best))


def test_convex_slope_box_needs_the_remainder(monkeypatch):
    """Whole branch and bound: on x in [2, 4] (cos convex) the sound mu of xdot = sin x
    dominates the sampled slopes; with the remainder dropped it falls below them."""
    p = _problem("tests.offline.lipschitz.test_lipschitz:sine1", 1, 1,
                 {"operating_set": "absolute-box", "box_lower": [2.0], "box_upper": [4.0],
                  "samples": 300, "evt_blocks": 10},
                 {"kind": "expr", "x": "0.1*sin(t)", "y": "t"})
    rep = lipschitz_constants(p, np.eye(1), "inertial", max_boxes=60, rtol=0.5)
    truth = np.cos(2.0)
    assert rep.value("mu", "sound") >= truth >= rep.value("mu", "sampled")
    orig = cmod.centred_bounds
    monkeypatch.setattr("stmpc_verify.offline.lipschitz.sound_space.centred_bounds",
                        lambda *a, **k: orig(*a, **{**k, "remainder": False}))
    # natural bounds of the initial grid are valid; make them useless so only the broken
    # centred form decides
    monkeypatch.setattr(cmod, "interval_bounds", lambda lo, hi, wt: {
        q: np.full(lo.shape[0], np.inf) for q in ("l2", "LP", "mu")})
    from stmpc_verify.offline.lipschitz.norms import weighting as wfun
    from stmpc_verify.offline.lipschitz.sets import matrix_function, operating_set
    from stmpc_verify.offline.lipschitz.sound import sound_bounds

    oset = operating_set(p)
    mf = matrix_function(p, oset.kind, "inertial")
    res = sound_bounds(p, mf, oset, wfun(np.eye(1), 1), along=False, lower={},
                       subdivisions=1, max_boxes=1)
    assert res.values["mu"] < truth


def test_unbounded_derivative_falls_back_to_the_natural_entry():
    """A = [[sqrt x, 0], [0, -1]] on x in [0, 1]: dA/dx has a pole at 0, so that entry uses its
    natural enclosure; the bound is finite and above the truth sup mu = 1."""
    expr = ca.vertcat(ca.horzcat(ca.sqrt(X), 0.0), ca.horzcat(0.0, -1.0))
    b, enc, *_ = _bounds(expr, np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.eye(2))
    assert not np.all(np.isfinite(enc["Dl"]))
    assert 1.0 <= b["mu"][0] <= 1.0 + 1e-6
