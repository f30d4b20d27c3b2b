"""Kink-aware branch bounds (stmpc_verify.offline.lipschitz.kinks; docs/sound-bounds.md §7):
analytic oracles across a kink of |.|, the branch boxes, broken variants, and the Falcon's
matrix."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.offline.lipschitz.centred import CentredMatrix, centred_bounds
from stmpc_verify.offline.lipschitz.kinks import KinkBranches
from stmpc_verify.offline.lipschitz.norms import point_values, weighting
from stmpc_verify.offline.lipschitz.sets import matrix_function, operating_set

X = ca.SX.sym("x")
Y = ca.SX.sym("y")
Q = ("l2", "LP", "mu")


def _fun(expr):
    return ca.Function("A", [ca.vertcat(X, Y)], [expr])


def _kink_bounds(fun, lo, hi, P=None, kb=None):
    kb = kb or KinkBranches(fun, [(0, 0), (0, 1)])
    wt = weighting(np.eye(2) if P is None else P, 2)
    b, _, crossing = kb.bounds([np.atleast_2d(lo)], [np.atleast_2d(hi)], np.array([True]),
                               wt, Q, 2)
    return {q: float(b[q][0]) for q in Q}, crossing, kb, wt


def _centred(fun, lo, hi, wt):
    cm = CentredMatrix(fun, [(0, 0), (0, 1)])
    enc = cm.enclose([np.atleast_2d(lo)], [np.atleast_2d(hi)])
    return {q: float(v[0]) for q, v in centred_bounds(enc, wt, Q, 2)[0].items()}


def _sampled(fun, lo, hi, wt, n=3000, seed=0, extra=()):
    rng = np.random.default_rng(seed)
    pts = np.vstack([lo + (hi - lo) * rng.uniform(0, 1, (n, 2)), *extra])
    A = np.array([np.array(fun(p)) for p in pts])
    return {q: float(v.max()) for q, v in point_values(A, wt).items()}


# A = [[-2|x| - y^2, x], [x, -2|x| - y^2]]: eigenvalues -2|x| - y^2 +- x, so
# mu_I = -|x| - y^2 (attained on the kink x = 0) and ||A||_2 = 3|x| + y^2.
COUPLED = ca.vertcat(ca.horzcat(-2 * ca.fabs(X) - Y**2, X), ca.horzcat(X, -2 * ca.fabs(X) - Y**2))


@pytest.mark.parametrize("xlo,xhi", [(-0.3, 0.2), (-0.05, 0.4)])
def test_coupled_damping_oracle_on_the_kink(xlo, xhi):
    """sup mu = -y_min^2 on the kink; the branches meet it within 2 d^2 (d = dy / 2: the
    linear model of y^2 is d^2 low at the vertex, and its remainder bound is d^2), the
    kink-free centred form pays a first-order gap (the coupling x and the damping |x| are
    enclosed independently)."""
    lo, hi = np.array([xlo, 0.1]), np.array([xhi, 0.2])
    b, crossing, _, wt = _kink_bounds(_fun(COUPLED), lo, hi)
    assert crossing.all()
    mu_true = -0.1**2
    l2_true = 3 * max(-xlo, xhi) + 0.2**2
    tol = 0.5 * (hi[1] - lo[1]) ** 2 + 1e-8   # + the rounding margin (§3)
    assert mu_true <= b["mu"] <= mu_true + tol, b["mu"]
    assert l2_true <= b["l2"] <= l2_true + tol, b["l2"]
    assert l2_true <= b["LP"] <= l2_true + tol
    old = _centred(_fun(COUPLED), lo, hi, wt)
    assert old["mu"] >= mu_true + 0.5 * min(-xlo, xhi)     # first order in the width
    # the true values are met by sampled points (the oracle is right)
    smp = _sampled(_fun(COUPLED), lo, hi, wt, extra=[[[0.0, 0.1]], [[xlo, 0.2]], [[xhi, 0.2]]])
    assert smp["mu"] == pytest.approx(mu_true, abs=1e-12)
    assert smp["l2"] == pytest.approx(l2_true, abs=1e-12)


def test_box_touching_the_kink_gets_the_one_smooth_branch():
    """x in [0, 0.3]: a = x has the exact sign (one exact term), the box touches the kink
    without crossing it; the one branch sigma = +1 meets sup mu = -y_min^2 as above, the
    kink-free form (whose sign(x) reaches its jump at x = 0) does not."""
    lo, hi = np.array([0.0, 0.1]), np.array([0.3, 0.2])
    b, crossing, kb, wt = _kink_bounds(_fun(COUPLED), lo, hi)
    assert kb.exact.all() and not crossing.any()
    assert -0.01 <= b["mu"] <= -0.01 + 0.5 * 0.1**2 + 1e-8
    assert _centred(_fun(COUPLED), lo, hi, wt)["mu"] >= -0.01 + 0.1


@pytest.mark.parametrize("seed", range(3))
def test_branch_bounds_dominate_samples_with_a_general_P(seed):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(2, 2))
    P = B @ B.T + 0.2 * np.eye(2)
    a = X + 0.3 * Y
    damp = ca.gradient(ca.fabs(a) * a, X)           # CasADi's a sign(a) + |a| form
    expr = ca.vertcat(ca.horzcat(-(1 + damp) * ca.sin(Y), a * Y),
                      ca.horzcat(ca.fabs(a) * a + X, -ca.fabs(a) - 1))
    fun = _fun(expr)
    lo, hi = np.array([-0.4, -0.3]) + rng.uniform(-0.1, 0.1, 2), np.array([0.3, 0.5])
    b, crossing, _, wt = _kink_bounds(fun, lo, hi, P)
    assert crossing.all()
    smp = _sampled(fun, lo, hi, wt, seed=seed)
    for q in Q:
        assert b[q] >= smp[q], (q, b[q], smp[q])


def test_branch_boxes_of_a_skew_kink():
    """a = x + 0.5 y on [-1, 1] x [0, 1]: the box of {a >= 0} is x >= -0.5, of {a <= 0} is
    x <= 0; every sampled point of each half lies in its box."""
    kb = KinkBranches(_fun(ca.diag(ca.vertcat(ca.fabs(X + 0.5 * Y), Y))), [(0, 0), (0, 1)])
    assert kb.enabled and kb.K == 1
    np.testing.assert_allclose(kb.alpha, [[1.0, 0.5]])
    vl, vh = np.array([[-1.0, 0.0], [-1.0, 0.0]]), np.array([[1.0, 1.0], [1.0, 1.0]])
    sl, sh = kb.shrink(vl, vh, np.array([[1.0], [-1.0]]))
    np.testing.assert_allclose(sl, [[-0.5, 0.0], [-1.0, 0.0]], atol=1e-9)
    np.testing.assert_allclose(sh, [[1.0, 1.0], [0.0, 1.0]], atol=1e-9)
    pts = np.random.default_rng(0).uniform([-1, 0], [1, 1], (5000, 2))
    a = pts[:, 0] + 0.5 * pts[:, 1]
    for r, s in enumerate((1.0, -1.0)):
        inside = pts[s * a >= 0]
        assert np.all(inside >= sl[r]) and np.all(inside <= sh[r])


def test_non_affine_or_constant_kink_is_not_branched():
    kb = KinkBranches(_fun(ca.diag(ca.vertcat(ca.fabs(X * Y), Y))), [(0, 0), (0, 1)])
    assert not kb.enabled and "affine" in kb.reason
    kb = KinkBranches(_fun(ca.diag(ca.vertcat(X, Y))), [(0, 0), (0, 1)])
    assert not kb.enabled and "no fabs" in kb.reason


# A = diag(|x| - x/2, -5): mu = |x| - x/2, on [-0.5, 1] largest at x = -0.5 (0.75), on the
# side away from the centre 0.25.
ASYM = ca.diag(ca.vertcat(ca.fabs(X) - 0.5 * X, -5.0 + 0 * Y))


def test_operation_the_tracer_refuses_disables_the_branches_without_an_error():
    """``fmax`` has no smooth-branch rule: the branches are off with a reason, and the centred
    bound alone is used (no crash of the lipschitz stage)."""
    kb = KinkBranches(_fun(ca.diag(ca.vertcat(ca.fabs(X + 0.5), ca.fmax(Y, 0.0)))),
                      [(0, 0), (0, 1)])
    assert not kb.enabled and "fmax" in kb.reason


def test_asymmetric_oracle_and_broken_variants(monkeypatch):
    """The bound is >= 0.75; only the sigma = +1 branch, or the centre's branch over the
    whole box (what a second-order Taylor model across the kink computes), gives 0.5."""
    lo, hi = np.array([-0.5, 0.0]), np.array([1.0, 0.0])
    fun = _fun(ASYM)
    b, *_ = _kink_bounds(fun, lo, hi)
    assert 0.75 <= b["mu"] <= 0.75 + 1e-8
    kb = KinkBranches(fun, [(0, 0), (0, 1)])
    kb.patterns = kb.patterns[kb.patterns.min(axis=1) > 0]          # broken: + branch only
    broken, *_ = _kink_bounds(fun, lo, hi, kb=kb)
    assert broken["mu"] < 0.75
    kb = KinkBranches(fun, [(0, 0), (0, 1)])
    kb.patterns = kb.patterns[kb.patterns.min(axis=1) > 0]          # the centre's sign
    monkeypatch.setattr(kb, "shrink", lambda vl, vh, s: (vl, vh))    # ... on the whole box
    broken, *_ = _kink_bounds(fun, lo, hi, kb=kb)
    assert broken["mu"] < 0.75


def test_falcon_branch_bounds_dominate_samples():
    """paper-case1-tuned's matrix (reference frame) on small boxes across the kinks of u, v, r
    at random times: the branch bound is >= every sampled value, incl. points on the kinks."""
    p = load_problem("paper-case1-tuned")
    oset = operating_set(p)
    mf = matrix_function(p, oset.kind, "reference")
    kb = KinkBranches.from_matrix_function(mf)
    assert kb.enabled and kb.K == 3
    rng = np.random.default_rng(7)
    nx, nu, n = p.model.nx, p.model.nu, 6
    t = rng.uniform(*oset.t_range, n)
    xd = p.reference.state(t).reshape(nx, n).T
    ud = p.reference.input(t).reshape(nu, n).T
    zc = -xd.copy()                                 # absolute u, v, r = 0: on every kink
    zc[:, :3] = rng.uniform(-0.3, 0.3, (n, 3))
    w = rng.uniform(0.02, 0.15, (n, nx))
    zl, zh = zc - w, zc + w
    ul, uh = np.tile(p.model.u_lb, (n, 1)), np.tile(p.model.u_ub, (n, 1))
    P = np.diag(rng.uniform(0.5, 2.0, nx))
    wt = weighting(P, nx)
    b, _, crossing = kb.bounds([zl, ul, xd, ud], [zh, uh, xd, ud], np.ones(n, bool), wt, Q, 3)
    assert crossing.all()
    for k in range(n):
        m = 400
        z = zl[k] + (zh[k] - zl[k]) * rng.uniform(0, 1, (m, nx))
        z[:50, 3:] = zc[k, 3:]                      # exactly on the kinks
        A = mf.evaluate(z.T.copy(), np.zeros((nu, m)), np.tile(xd[k], (m, 1)).T.copy(),
                        np.tile(ud[k], (m, 1)).T.copy())
        smp = point_values(A, wt)
        for q in Q:
            assert b[q][k] >= smp[q].max(), (k, q, b[q][k], smp[q].max())


@pytest.fixture(scope="module")
def falcon_set():
    p = load_problem("paper-case1-tuned")
    oset = operating_set(p)
    mf = matrix_function(p, oset.kind, "reference")
    wt = weighting(np.diag([5e3, 7e3, 150.0, 120.0, 390.0, 2.2]), p.model.nx)
    return p, oset, mf, wt


def test_kink_branches_tighten_the_falcon_bound_and_lower_values_are_attained(falcon_set,
                                                                              monkeypatch):
    """Same budget, with and without the branches of §7: the bound with them is not larger
    (the smaller valid bound is kept per box) and both are above every attained value; the
    attained lower values (midpoints, kink points, local search) are values of A at points of
    the set, so they lie below the sound bound."""
    from stmpc_verify.offline.lipschitz.sound import sound_bounds

    p, oset, mf, wt = falcon_set
    kw = dict(along=False, lower={}, subdivisions=2, max_boxes=800, focus=("mu",))
    on = sound_bounds(p, mf, oset, wt, kinks=True, **kw)
    off = sound_bounds(p, mf, oset, wt, kinks=False, **kw)
    assert on.values["mu"] <= off.values["mu"] + 1e-9
    assert on.values["mu"] < off.values["mu"] - 1e-3      # the branches do something here
    # with the compass search of §7.4 (budgets >= LOCAL_MIN_BOXES)
    searched = sound_bounds(p, mf, oset, wt, kinks=True, **{**kw, "max_boxes": 1000})
    assert searched.kink_branches and on.kink_branches and not off.kink_branches
    import stmpc_verify.offline.lipschitz.sound as snd

    # the same budget without the compass search
    monkeypatch.setattr(snd, "_local_max", lambda *a, **k: -np.inf)
    unsearched = sound_bounds(p, mf, oset, wt, kinks=True, **{**kw, "max_boxes": 1000})
    assert searched.lower["mu"] > unsearched.lower["mu"]
    for res in (on, off, searched):
        for q in Q:
            assert res.lower[q] <= res.values[q], (q, res.lower[q], res.values[q])


def test_refinement_continues_when_the_lead_quantity_converges_at_once(falcon_set):
    """Focus (L_P, mu) with L_P's lower value already above its bound: L_P is converged at
    the first round and mu must still get the budget (a round that split nothing used to end
    the refinement with mu unrefined)."""
    from stmpc_verify.offline.lipschitz.sound import sound_bounds

    p, oset, mf, wt = falcon_set
    res = sound_bounds(p, mf, oset, wt, kinks=True, along=False, lower={"LP": 1e9},
                       subdivisions=2, max_boxes=600, focus=("LP", "mu"))
    assert res.converged["LP"]
    assert res.boxes_evaluated > 0.8 * 600 or res.converged["mu"]


def test_scenario_switch_reaches_the_sound_bound(monkeypatch) -> None:
    """``lipschitz.kink_branches`` (docs/sound-bounds.md §6, "The default") is passed to the
    sound branch and bound, off by default, and named in the estimate's label when on."""
    import stmpc_verify.offline.lipschitz as lip
    from stmpc_verify import load_problem
    from stmpc_verify.core.problem import build

    seen: list[bool] = []
    real = lip.sound_bounds

    def spy(*args, **kw):  # noqa: ANN002,ANN003,ANN202
        seen.append(kw["kinks"])
        return real(*args, **kw)

    monkeypatch.setattr(lip, "sound_bounds", spy)
    base = load_problem("paper-case1-tuned").scenario.with_updates({"lipschitz.samples": 50})
    P = np.diag([5e3, 7e3, 150.0, 120.0, 390.0, 2.2])
    labels = {}
    for on in (False, True):
        p = build(base.with_updates({"lipschitz.kink_branches": on}))
        rep = lip.lipschitz_constants(p, P, "reference", methods=("sampled", "sound"),
                                      max_boxes=20)
        labels[on] = " ".join(e.label for e in rep.estimates if e.method == "sound")
    assert base.lipschitz.kink_branches is False
    assert set(seen) == {False, True} and seen[0] is False
    assert "kink" in labels[True] and "kink" not in labels[False]
