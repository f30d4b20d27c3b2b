"""Sound level of Assumption 2 by ray-wise Taylor bounds (docs/sound-region.md): analytic
oracles with known radii, the C^1 precondition, a broken variant (remainder dropped) that the
sampled level refutes, and the AUV design (sound radius never above the worst-case radius)."""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

import stmpc_verify.offline.terminal.sound_ray as ray
import stmpc_verify.offline.terminal.sound_ray_leaves as rl
from stmpc_verify.offline.sound.enclosure import Enclosure
from stmpc_verify.offline.sound.graph import NotC1Error, check_c1
from stmpc_verify.offline.terminal import TerminalSystem, assumption2_sampled
from stmpc_verify.offline.terminal.region_sound import sound_radius
from tests.paths import ROOT


def _scalar(power: int, *, extra: ca.SX | None = None) -> TerminalSystem:
    """``de/dt = u + e^power`` with ``u = -e``: ``g = -0.99 e^2 + 2 e^(power+1)`` for
    ``P = Q = 1``, ``R = 0.01``; the true radius is ``0.495^(1/(power-1))``."""
    e, u, t = ca.SX.sym("e", 1), ca.SX.sym("u", 1), ca.SX.sym("t")
    rhs = u + e ** power if extra is None else u + extra(e)
    F = ca.Function("F", [e, u, t], [rhs])
    return TerminalSystem(F, ca.Function("Q", [t], [ca.DM(1.0)]), 0.01 * np.eye(1),
                          ca.Function("ud", [t], [ca.DM(0.0)]), [-10.0], [10.0], (0.0, 0.0))


P1, K1 = np.eye(1), np.array([[1.0]])


@pytest.mark.parametrize("power, ratio", [(2, 0.999), (3, 0.49)])
def test_scalar_oracle_sound_radius_below_true_and_within_2x(power: int, ratio: float) -> None:
    true = 0.495 ** (1.0 / (power - 1))
    res = sound_radius(_scalar(power), P1, K1, 2.0 * true)
    assert res["verdict"] == "fails-test"          # 2x the true radius is not provable
    assert 0 < res["r"] <= true
    assert res["r"] >= ratio * true
    # at the true radius g has a zero on the boundary: the sampled level agrees it holds below
    smp = assumption2_sampled(_scalar(power), P1, K1, res["r"], n=200, seed=0)
    assert smp["holds"]


def test_holds_when_the_target_is_inside() -> None:
    res = sound_radius(_scalar(2), P1, K1, 0.3)
    assert res["verdict"] == "holds" and res["r"] == pytest.approx(0.3)


def test_broken_variant_without_remainder_is_refuted_by_samples(monkeypatch) -> None:
    """Dropping the cubic remainder (C = 0) claims the target radius; samples refute it."""
    sys2 = _scalar(2)
    target = 0.9                                       # true radius 0.495
    good = sound_radius(sys2, P1, K1, target)
    assert not assumption2_sampled(sys2, P1, K1, target, n=200, seed=0)["holds"]

    def no_remainder(lam, C, jumps, S):  # noqa: ANN001,ANN202
        return S if lam < 0 else 0.0

    monkeypatch.setattr(rl, "_order3", no_remainder)
    bad = sound_radius(sys2, P1, K1, target)
    # the property "no sampled violation inside the sound radius" holds for the real bound ...
    assert assumption2_sampled(sys2, P1, K1, good["r"], n=200, seed=0)["holds"]
    # ... and fails for the broken variant
    assert bad["verdict"] == "holds"
    assert not assumption2_sampled(sys2, P1, K1, bad["r"], n=200, seed=0)["holds"]


def test_damping_abs_times_argument_is_c1_and_bare_abs_is_refused() -> None:
    x = ca.SX.sym("x", 2)
    ok = ca.Function("g", [x], [(1.0 + 2.0 * ca.fabs(x[0])) * x[0] * x[1]])
    assert check_c1(ok) == {"fabs": 1, "c1": True}
    with pytest.raises(NotC1Error):
        check_c1(ca.Function("g", [x], [ca.fabs(x[0]) * x[1]]))
    with pytest.raises(NotC1Error):
        check_c1(ca.Function("g", [x], [ca.fmax(x[0], x[1])]))


def test_non_c1_model_is_inconclusive_never_holds() -> None:
    sysk = _scalar(2, extra=lambda e: -ca.fabs(e))     # kink at 0: g not C^1
    res = sound_radius(sysk, P1, K1, 0.1)
    assert res["verdict"] == "inconclusive" and res["r"] is None
    assert "NotC1Error" in res["reason"]


def test_damping_jump_oracle() -> None:
    """``de/dt = u - |e| e`` (damping): g = -1.99 e^2 - 2 |e| e^2 <= 0 everywhere; the sound
    level proves the whole target through the jump analysis of docs/sound-region.md §4."""
    sysd = _scalar(2, extra=lambda e: -ca.fabs(e) * e)
    res = sound_radius(sysd, P1, K1, 5.0)
    assert res["verdict"] == "holds" and res["r"] == pytest.approx(5.0)


def test_auv_design_sound_radius_never_above_worst_case() -> None:
    from stmpc_verify import load_problem
    from stmpc_verify.offline.terminal import terminal_system

    q = json.loads((ROOT / "certificates" / "paper-case1-tuned.json").read_text())["quantities"]
    P, K = np.array(q["P"]), np.array(q["K"])
    r_w = q["region"]["r_by_level"]["worst-case-search"]
    sysm = terminal_system(load_problem("paper-case1-tuned"), q["frame"])
    res = sound_radius(sysm, P, K, r_w, time_budget=4.0)
    assert res["verdict"] in ("holds", "fails-test")
    assert res["r"] is not None and res["r"] <= r_w
    assert math.isfinite(res["r"])


def test_auv_leaf_radius_is_not_refuted_by_samples_in_its_directions() -> None:
    """A small direction box of the AUV design: the radius it proves (locally; it may exceed the
    global worst-case radius, which is a minimum over all directions) has no sampled violation
    among directions and times of the box, inside or on its boundary."""
    from stmpc_verify import load_problem
    from stmpc_verify.offline.sound import interval_mp as interval
    from stmpc_verify.offline.terminal import terminal_system

    q = json.loads((ROOT / "certificates" / "paper-case1-tuned.json").read_text())["quantities"]
    P, K = np.array(q["P"]), np.array(q["K"])
    r_w = q["region"]["r_by_level"]["worst-case-search"]
    sysm = terminal_system(load_problem("paper-case1-tuned"), q["frame"])
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    prog = interval.compile_interval(ray.ray_function(sysm, P, K, W))
    hprog = interval.compile_interval(ray.hessian_near_zero(sysm, P, K))
    lo, hi = -0.125 * np.ones(6), 0.125 * np.ones(6)
    lo[0] = hi[0] = 1.0
    lam = rl.quadratic_bound_adaptive(hprog, W, 3.0, 3.5, 1e-9 * r_w)
    leaf = rl._Leaf(lo, hi, 3.0, 3.5, 0)
    rl._evaluate(prog, lam, leaf, 2.0 * r_w)
    assert leaf.r > 0.0 and leaf.how == "order-3"
    rng = np.random.default_rng(1)
    C = rng.uniform(lo, hi, size=(400, 6))
    rho = leaf.r * np.r_[np.ones(200), rng.uniform(0, 1, 200)]
    E = (W @ (C / np.linalg.norm(C, axis=1)[:, None]).T) * rho
    vals = sysm.vdot_plus_e(E, rng.uniform(3.0, 3.5, 400), P, K)
    assert vals.max() <= 0.0


def test_reference_that_is_no_solution_is_inconclusive() -> None:
    """``F(0, 0, t) != 0`` breaks ``h'(0) = 0`` (docs/sound-region.md §3): never ``holds``."""
    res = sound_radius(_scalar(2, extra=lambda e: e ** 2 + 0.1), P1, K1, 0.1)
    assert res["verdict"] == "inconclusive" and "F(0, 0, t)" in res["reason"]


# -- batched numpy evaluation against the mpmath reference (docs/sound-region.md §6.1) --------

def _damped(vd: float = 0.3) -> tuple[TerminalSystem, np.ndarray, np.ndarray]:
    """2-state error system ``x' = v``, ``v' = u - (|vd(t) + v| (vd(t) + v) - |vd(t)| vd(t))``
    with ``vd(t) = vd cos(2 t)`` (the damping argument crosses 0 near the origin at
    ``t = pi / 4``), ``u = -K e``, ``P`` from the Lyapunov equation of the undamped loop."""
    from scipy.linalg import solve_continuous_lyapunov

    e, u, t = ca.SX.sym("e", 2), ca.SX.sym("u", 1), ca.SX.sym("t")
    w = vd * ca.cos(2.0 * t)
    a = w + e[1]
    F = ca.Function("F", [e, u, t], [ca.vertcat(e[1], u - (ca.fabs(a) * a - ca.fabs(w) * w))])
    K = np.array([[1.0, 1.5]])
    Acl = np.array([[0.0, 1.0], [0.0, 0.0]]) - np.array([[0.0], [1.0]]) @ K
    P = solve_continuous_lyapunov(Acl.T, -3.0 * np.eye(2))
    sysm = TerminalSystem(F, ca.Function("Q", [t], [ca.DM(np.eye(2))]), 0.1 * np.eye(1),
                          ca.Function("ud", [t], [ca.DM(0.0)]), [-50.0], [50.0], (0.0, 1.5))
    return sysm, 0.5 * (P + P.T), K


def _random_leaves(rng: np.random.Generator, n: int, nx: int, t1: float, hw: float) -> list:
    leaves = []
    for _ in range(n):
        i, sg = rng.integers(nx), rng.choice([-1.0, 1.0])
        mid = rng.uniform(-1 + hw, 1 - hw, nx)
        lo, hi = mid - hw, mid + hw
        lo[i] = hi[i] = sg
        a = rng.uniform(0.0, t1 - 0.2)
        leaves.append(rl._Leaf(lo, hi, a, a + 0.2, 0))
    return leaves


def _contains_samples(enc_outs: list, f: ca.Function, leaves: list, S: float,
                      rng: np.random.Generator, m: int = 40) -> bool:
    """Every output of ``f`` at ``m`` random points of each leaf box (``s`` in ``[0, S]``) lies
    in its enclosure."""
    for b, lf in enumerate(leaves):
        s = rng.uniform(0.0, S, m)
        c = rng.uniform(lf.lo, lf.hi, (m, lf.lo.size))
        t = rng.uniform(lf.t0, lf.t1, m)
        vals = f.map(m)(s[None, :], c.T, t[None, :])
        for (L, U), v in zip(enc_outs, vals, strict=True):
            v = np.array(v).reshape(L.shape[1] * L.shape[2], m, order="F")
            lo, hi = L[b].reshape(-1, order="F")[:, None], U[b].reshape(-1, order="F")[:, None]
            if not (np.all(lo <= v) and np.all(v <= hi)):
                return False
    return True


def _enclose(enc: Enclosure, leaves: list, S: float) -> list:
    n = len(leaves)
    outs, _, failed = enc([np.zeros((n, 1)), np.array([lf.lo for lf in leaves]),
                           np.array([[lf.t0] for lf in leaves])],
                          [np.full((n, 1), S), np.array([lf.hi for lf in leaves]),
                           np.array([[lf.t1] for lf in leaves])])
    assert not failed.any()
    return outs


@pytest.mark.parametrize("design", ["damped", "auv"])
def test_numpy_and_mpmath_enclosures_contain_sampled_points(design: str) -> None:
    """Both evaluators enclose the point values of every output of the ray program (h, h'',
    h''', the jump forms, the fabs arguments) on random leaves; a shrunk enclosure (the
    broken variant) does not."""
    rng = np.random.default_rng(7)
    if design == "damped":
        sysm, P, K = _damped()
        S = 1.0
    else:
        from stmpc_verify import load_problem
        from stmpc_verify.offline.terminal import terminal_system

        q = json.loads((ROOT / "certificates" / "paper-case1-tuned.json").read_text())
        q = q["quantities"]
        P, K = np.array(q["P"]), np.array(q["K"])
        sysm, S = terminal_system(load_problem("paper-case1-tuned"), q["frame"]), 0.5
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    f = ray.ray_function(sysm, P, K, W)
    leaves = _random_leaves(rng, 6, sysm.nx, sysm.t_range[1], 0.15)
    for backend in ("numpy", "mpmath"):
        outs = _enclose(Enclosure(f, backend), leaves, S)
        assert _contains_samples(outs, f, leaves, S, np.random.default_rng(1)), backend
    outs = _enclose(Enclosure(f, "numpy"), leaves, S)
    shrunk = [((3 * L + U) / 4, (L + 3 * U) / 4) for L, U in outs]
    assert not _contains_samples(shrunk, f, leaves, S, np.random.default_rng(1))


def test_batched_leaf_radii_never_above_mpmath_reference() -> None:
    """The batched numpy evaluation of many leaves at once gives each leaf at most the radius
    the mpmath reference evaluation gives it alone (same bound, enclosures as tight)."""
    sysm, P, K = _damped()
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    f = ray.ray_function(sysm, P, K, W)
    henc = Enclosure(ray.hessian_near_zero(sysm, P, K), "mpmath")
    leaves = _random_leaves(np.random.default_rng(3), 24, 2, 1.5, 0.25)
    lams = np.array(rl.quadratic_bounds_batch(henc, W, [(lf.t0, lf.t1) for lf in leaves],
                                              1e-9))
    target = 5.0
    ref = []
    for lf, lam in zip(leaves, lams, strict=True):
        one = rl._Leaf(lf.lo, lf.hi, lf.t0, lf.t1, 0)
        rl._evaluate(Enclosure(f, "mpmath"), float(lam), one, target)
        ref.append(one.r)
    rl._evaluate_batch(Enclosure(f, "numpy"), lams, leaves, target)
    got = np.array([lf.r for lf in leaves])
    assert np.all(got <= np.array(ref) * (1 + 1e-9) + 1e-300)
    assert np.all(got >= 0.5 * np.array(ref))       # and not needlessly weaker
    assert got.max() > 0.0


def test_batched_branch_and_bound_never_certifies_more_than_mpmath() -> None:
    """On the damped 2-state case both backends run the branch and bound to the same number of
    leaf evaluations: the numpy radius is not above the mpmath one, and neither is refuted by
    samples."""
    sysm, P, K = _damped()
    kw = {"max_evals": 300, "time_budget": 60.0, "batch": 16}
    ref = sound_radius(sysm, P, K, 5.0, backend="mpmath", **kw)
    got = sound_radius(sysm, P, K, 5.0, backend="numpy", **kw)
    assert ref["verdict"] == got["verdict"] == "fails-test"
    assert 0.0 < got["r"] <= ref["r"] * (1 + 1e-9)
    assert got["evals"] == ref["evals"]
    assert assumption2_sampled(sysm, P, K, ref["r"], n=400, seed=0)["holds"]


def test_jump_at_crossing_form_matches_the_general_jump_where_the_argument_vanishes() -> None:
    """``Jc_k`` (valid only where ``a_k = 0``, docs/sound-region.md §4.1) equals the general
    jump ``J_k`` at points where ``a_k = 0``; away from the crossing they differ."""
    sysm, P, K = _damped()
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    f = ray.ray_function(sysm, P, K, W)
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(200):
        c, t = rng.uniform(-1, 1, 2), rng.uniform(0.0, 1.5)
        a0 = np.array(f(0.0, c, t)[4]).ravel()
        da = np.array(f(0.0, c, t)[5]).ravel()
        for k in range(a0.size - 1):
            if da[k] != 0.0 and 0.0 < -a0[k] / da[k] < 3.0:
                sc = -a0[k] / da[k]
                J, Jc = (float(np.array(f(sc, c, t)[j]).ravel()[k]) for j in (3, 7))
                assert Jc == pytest.approx(J, rel=1e-9, abs=1e-12)
                hits += 1
    assert hits > 10
    far = [abs(float(np.array(f(1.0, np.array([0.3, 1.0]), 0.0)[j]).ravel()[0]))
           for j in (3, 7)]
    assert far[0] != pytest.approx(far[1])


def test_exact_zero_products_keep_their_sign_in_the_numpy_evaluator() -> None:
    """``s c`` with ``s in [0, 1]``, ``c = -1`` encloses to ``[-1, 0]`` exactly at 0 (an exact
    zero is not widened, docs/sound-region.md §6.1), so ``sign(s c)`` stays in ``[-1, 0]``;
    a nonzero product is still widened outward."""
    s, c = ca.SX.sym("s"), ca.SX.sym("c")
    enc = Enclosure(ca.Function("f", [s, c], [s * c, ca.sign(s * c), s * c / 3.0]))
    (p, sg, q), _, failed = enc([np.array([[0.0]]), np.array([[-1.0]])],
                                [np.array([[1.0]]), np.array([[-1.0]])])
    assert not failed.any()
    assert p[1].item() == 0.0 and sg[1].item() == 0.0 and q[1].item() == 0.0
    assert p[0].item() <= -1.0 and q[0].item() < -1.0 / 3.0


def test_evaluation_budget_makes_the_radius_independent_of_the_clock() -> None:
    """``terminal.sound_evals`` (docs/sound-region.md §8): the same leaf-evaluation budget gives
    the same proved radius on two runs, and a larger budget never proves less."""
    from stmpc_verify.offline.terminal.region import _evals

    sysm, P, K = _damped()
    kw = {"time_budget": 600.0, "batch": 16}
    a = sound_radius(sysm, P, K, 5.0, max_evals=100, **kw)
    b = sound_radius(sysm, P, K, 5.0, max_evals=100, **kw)
    more = sound_radius(sysm, P, K, 5.0, max_evals=200, **kw)
    assert a["r"] == b["r"] and a["evals"] == b["evals"] and a["limiting"] == b["limiting"]
    assert "leaf evaluations" in a["stopped"]
    assert more["r"] >= a["r"] and more["evals"] > a["evals"]

    class _Spec:
        sound_evals = 123

    assert _evals(_Spec()) == 123 and _evals(None) == 10_000_000
