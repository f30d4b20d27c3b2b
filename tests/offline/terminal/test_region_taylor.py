"""Sound level of Assumption 2 by origin Taylor bounds of the smooth branches
(docs/sound-region.md §10): exact scalar oracles, damping that crosses zero, broken variants
(remainder dropped, crossings ignored) that samples refute, the preconditions, and the AUV
design (no sampled violation inside the proved radius)."""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

import stmpc_verify.offline.sound.bnb as bnb
import stmpc_verify.offline.terminal.region_taylor as rt
import stmpc_verify.offline.terminal.taylor_leaves as tl
import stmpc_verify.offline.terminal.taylor_programs as tp
from stmpc_verify.offline.terminal import TerminalSystem, assumption2_sampled
from stmpc_verify.offline.terminal.region_taylor import taylor_radius
from tests.paths import ROOT

P1, K1 = np.eye(1), np.array([[1.0]])


def _scalar(rhs, t_range=(0.0, 0.0)) -> TerminalSystem:  # noqa: ANN001
    """``de/dt = rhs(e, u, t)``, ``Q = 1``, ``R = 0.01``; with ``u = -e`` and ``P = 1``,
    ``g = 2 e rhs(e, -e, t) + 1.01 e^2``."""
    e, u, t = ca.SX.sym("e", 1), ca.SX.sym("u", 1), ca.SX.sym("t")
    F = ca.Function("F", [e, u, t], [rhs(e, u, t)])
    return TerminalSystem(F, ca.Function("Q", [t], [ca.DM(1.0)]), 0.01 * np.eye(1),
                          ca.Function("ud", [t], [ca.DM(0.0)]), [-10.0], [10.0], t_range)


def _true_radius(system: TerminalSystem, side_max: float = 5.0) -> float:
    """Smallest ``|e|`` (either sign, every sampled time) with ``g > 0``, on a fine grid."""
    e = np.linspace(-side_max, side_max, 200001)
    ts = system.times(7)
    g = np.zeros_like(e)
    for t in ts:
        f = np.array(system.F(e[None, :], -e[None, :], t)).ravel()
        g = np.maximum(g, 2 * e * f + 1.01 * e * e)
    bad = np.abs(e[g > 0])
    return float(bad.min()) if bad.size else np.inf


@pytest.mark.parametrize("power", [2, 3])
def test_polynomial_oracles_are_exact(power: int) -> None:
    """``g = -0.99 e^2 + 2 e^(p+1)``: the quadratic-plus-cubic (p = 2) and the quartic (p = 3)
    Taylor bounds are exact, so the proved radius is the true one, 0.495^(1/(p-1))."""
    true = 0.495 ** (1.0 / (power - 1))
    res = taylor_radius(_scalar(lambda e, u, t: u + e ** power), P1, K1, 1.0)
    assert res["verdict"] == "fails-test"
    assert res["r"] == pytest.approx(true, rel=1e-6)
    assert res["r"] <= true


def test_broken_variant_without_fourth_order_remainder_is_refuted(monkeypatch) -> None:
    """Dropping ``D`` (the fourth-derivative bound) claims the whole target on the quartic
    oracle; samples refute the claim, while the real bound passes them."""
    sys3 = _scalar(lambda e, u, t: u + e ** 3)
    good = taylor_radius(sys3, P1, K1, 1.0)
    assert assumption2_sampled(sys3, P1, K1, good["r"], n=400, seed=0)["holds"]
    monkeypatch.setattr(tp, "quartic_bound", lambda *a, **k: np.zeros(a[1].shape[0]))
    bad = taylor_radius(sys3, P1, K1, 1.0)
    assert bad["verdict"] == "holds"
    assert not assumption2_sampled(sys3, P1, K1, bad["r"], n=400, seed=0)["holds"]


def _anti_damping(a0: float, c: float = 0.0) -> TerminalSystem:
    """``de/dt = u + |e + a0| (e + a0) - |a0| a0 + c e^2``: a damping-type term whose
    argument crosses zero at ``e = -a0``; with ``a0 = 0.1``, ``c = -1`` the origin's branch
    alone is negative on the whole negative side, and the radius there is set by the branch
    past the crossing."""
    def rhs(e, u, t):  # noqa: ANN001,ANN202
        x = e + a0                     # one expression: its later use is the fabs argument
        return u + ca.fabs(x) * x - abs(a0) * a0 + c * e * e
    return _scalar(rhs)


@pytest.mark.parametrize("a0, c, ratio", [(0.15, 0.0, 0.99), (-0.2, 0.0, 0.99),
                                          (0.1, -1.0, 0.75)])
def test_damping_crossing_oracle_is_below_the_true_radius(a0: float, c: float,
                                                          ratio: float) -> None:
    system = _anti_damping(a0, c)
    true = _true_radius(system)
    res = taylor_radius(system, P1, K1, 2.0)
    assert 0.0 < res["r"] <= true
    assert res["r"] >= ratio * true        # and not far below it on these oracles


def test_broken_variant_that_ignores_crossings_is_refuted(monkeypatch) -> None:
    """Treating a damping argument as never changing sign (only the origin's branch) claims
    more than the true radius; samples refute it."""
    system = _anti_damping(0.1, -1.0)
    true = _true_radius(system)
    good = taylor_radius(system, P1, K1, 2.0)
    assert good["r"] <= true
    real = tl._sign_reach

    def origin_branch_only(a0l, a0u, blo, bhi, s):  # noqa: ANN001,ANN202
        reach, rho, natural = real(a0l, a0u, blo, bhi, s)
        return reach & natural, rho, natural

    monkeypatch.setattr(tl, "_sign_reach", origin_branch_only)
    bad = taylor_radius(system, P1, K1, 2.0)
    assert bad["r"] > true
    assert not assumption2_sampled(system, P1, K1, bad["r"], n=2000, seed=0)["holds"]


def test_time_varying_crossing_oracle() -> None:
    """The argument's value at the origin, ``a0(t) = 0.1 sin t``, changes sign on the time
    range (slabs with either sign and slabs where it vanishes)."""
    def rhs(e, u, t):  # noqa: ANN001,ANN202
        a0 = 0.1 * ca.sin(t)
        x = e + a0
        return u + ca.fabs(x) * x - ca.fabs(a0) * a0

    system = _scalar(rhs, t_range=(0.0, 6.0))
    res = taylor_radius(system, P1, K1, 2.0, max_evals=20000)
    true = _true_radius(system)
    assert 0.1 < res["r"] <= true
    assert assumption2_sampled(system, P1, K1, res["r"], n=2000, seed=1)["holds"]


def test_preconditions_make_the_level_inconclusive() -> None:
    nested = _scalar(lambda e, u, t: u - ca.fabs(ca.fabs(e) - 0.1) * e)
    res = taylor_radius(nested, P1, K1, 1.0)       # not shown C^1: refused before nesting
    assert res["verdict"] == "inconclusive" and res["r"] is None
    cut = _scalar(lambda e, u, t: u - 0.1 * ca.atan2(e, -1.0 + 0 * e) * e)
    res = taylor_radius(cut, P1, K1, 1.0)
    assert res["verdict"] == "inconclusive" and "atan2" in res["reason"]
    def curved_rhs(e, u, t):  # noqa: ANN001,ANN202
        x = e * e - 0.01           # F(0, 0) = 0 thanks to the constant below
        return u - ca.fabs(x) * x - 1e-4
    curved = _scalar(curved_rhs)
    res = taylor_radius(curved, P1, K1, 1.0)
    assert res["verdict"] == "inconclusive" and "affine" in res["reason"]


def _design(name: str):  # noqa: ANN202
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.terminal.system import terminal_system

    q = json.loads((ROOT / "certificates" / f"{name}.json").read_text())["quantities"]
    system = terminal_system(build(load_scenario(name)), q["frame"])
    return system, np.array(q["P"]), np.array(q["K"])


@pytest.fixture(scope="module")
def auv_one_worker() -> dict:
    """The 20000-leaf search on paper-case1-reach's design (5 s of reference) in one process,
    shared by the tests below that compare another run with it."""
    return _run(1)


def test_auv_design_no_sampled_violation_inside_the_proved_radius(auv_one_worker) -> None:  # noqa: ANN001
    """On the Falcon design of paper-case1-reach (5 s of reference), the proved radius is
    positive, deterministic for a leaf budget, and no sampled point of the ellipsoid of that
    radius violates the condition."""
    system, P, K = _design("paper-case1-reach")
    system.t_range = (0.0, 5.0)
    a = auv_one_worker
    b = taylor_radius(system, P, K, 1.985, max_evals=20000, time_budget=600)
    assert a["r"] == b["r"] > 0.0
    assert a["limiting"] == b["limiting"]
    smp = assumption2_sampled(system, P, K, a["r"], n=4000, seed=0)
    assert smp["holds"]


def test_sound_bound_selects_and_falls_back(monkeypatch) -> None:
    """``terminal.sound_method``: ``taylor`` and ``ray`` run one bound; ``auto`` runs the
    Taylor bound and the ray-wise one only where the Taylor bound is inconclusive."""
    from stmpc_verify.offline.terminal.region import sound_bound

    smooth = _scalar(lambda e, u, t: u + e ** 2)
    assert sound_bound(smooth, P1, K1, 1.0, 10.0, method="auto")["bound"] == "taylor"
    assert sound_bound(smooth, P1, K1, 1.0, 10.0, method="ray")["bound"] == "ray"

    def curved_rhs(e, u, t):  # noqa: ANN001,ANN202
        x = e * e - 0.01
        return u - ca.fabs(x) * x - 1e-4
    curved = _scalar(curved_rhs)            # not affine in the fabs argument: Taylor refuses
    assert sound_bound(curved, P1, K1, 1.0, 10.0, method="taylor")["verdict"] == "inconclusive"
    auto = sound_bound(curved, P1, K1, 1.0, 10.0, method="auto")
    assert auto["bound"] == "ray" and "affine" in auto["fallback"]
    with pytest.raises(ValueError, match="sound method"):
        sound_bound(smooth, P1, K1, 1.0, 10.0, method="interval")


def test_scenario_rejects_an_unknown_sound_method() -> None:
    from pydantic import ValidationError

    from stmpc_verify.core.scenario import TerminalSpec

    assert TerminalSpec(r=0.2, alpha=0.9).sound_method == "auto"
    with pytest.raises(ValidationError, match="sound_method"):
        TerminalSpec(r=0.2, alpha=0.9, sound_method="fast")


def _box_samples(g: np.ndarray, H: np.ndarray, w: np.ndarray, rng: np.random.Generator,
                 n: int = 20000) -> float:
    """Largest sampled ``g.d + d^T H d / 2`` over ``|d_i| <= w_i`` (corners and interior)."""
    d = rng.uniform(-1.0, 1.0, size=(n, w.size)) * w
    d[: n // 4] = np.sign(d[: n // 4]) * w
    return float((d @ g + 0.5 * np.einsum("bi,ij,bj->b", d, H, d)).max())


def test_separable_box_bound_encloses_samples_and_is_exact_for_diagonal_forms() -> None:
    """The separable (weighted Gershgorin) bound of a quadratic over a box (docs/sound-region.md
    §10.2): never below a sampled maximum, never above the magnitude bound it replaces, and
    exact for a diagonal form, where the maximum is ``sum_i max_|x|<=w_i (g_i x + h_i x^2/2)``
    in closed form."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = 6
        A = rng.normal(size=(n, n))
        H = 0.5 * (A + A.T) - rng.uniform(0.0, 4.0) * np.eye(n)
        g = rng.normal(size=n) * rng.uniform(0.0, 2.0)
        w = rng.uniform(0.0, 1.0, size=n)
        w[rng.integers(n)] = 0.0                       # a face coordinate is fixed
        b = tl._box_quad_max(g[None], H[None], w[None])[0]
        magnitude = np.abs(g) @ w + 0.5 * (w @ np.abs(H) @ w - np.abs(np.diag(H)) @ (w * w)
                                           + np.maximum(np.diag(H), 0.0) @ (w * w))
        assert _box_samples(g, H, w, rng) <= b + 1e-12
        assert b <= magnitude + 1e-12
    h = np.array([-4.0, -1.0, 2.0])
    g, w = np.array([1.0, 3.0, -1.0]), np.array([0.5, 1.0, 0.25])
    exact = 1.0 ** 2 / 8.0 + (3.0 * 1.0 - 0.5) + (0.25 + 0.0625)   # interior, corner, convex
    assert tl._box_quad_max(g[None], np.diag(h)[None], w[None])[0] == pytest.approx(exact)


def test_broken_separable_bound_without_off_diagonal_weights_is_refuted() -> None:
    """Dropping the off-diagonal weights (``Lam = diag(H)``) gives a bound that samples
    exceed, so the sampled comparison above can fail."""
    rng = np.random.default_rng(4)
    refuted = 0
    for _ in range(50):
        A = rng.normal(size=(6, 6))
        H = 0.5 * (A + A.T) - 2.0 * np.eye(6)
        g, w = rng.normal(size=6), rng.uniform(0.2, 1.0, size=6)
        broken = tl._box_quad_max(g[None], np.diag(np.diag(H))[None], w[None])[0]
        refuted += _box_samples(g, H, w, rng) > broken
    assert refuted >= 25


def test_limiting_auv_leaf_past_a_damping_crossing_holds_on_samples(monkeypatch) -> None:
    """A leaf of paper-case1-reach just past the crossing of the yaw-rate damping (t in
    [17.83, 17.93] s): the corrected form with the natural branch's joint bound proves more
    than with its separate bound alone (docs/sound-region.md §10.3), and ``V_dot + E`` is
    negative at sampled points of the leaf up to the proved radius."""
    system, P, K = _design("paper-case1-reach")
    W = np.linalg.inv(np.linalg.cholesky(0.5 * (P + P.T))).T
    sl = tp.Slabs(tp.branch_programs(system, 0.5 * (P + P.T), K, W), system.nx,
                   np.array(rt.TIERS) * 1.985)
    lo = np.array([-0.5, -1.0, -1.0, -1.0, -1.0, -1.0])
    hi = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    t0, t1 = 17.830773480662987, 17.930386740331492

    def radius() -> float:
        leaf = tl.Leaf(lo, hi, t0, t1, 6)
        tl.leaf_radii(sl, [leaf], 1.985)
        return leaf.r

    r = radius()
    original = tl._corrected_radius
    monkeypatch.setattr(tl, "_corrected_radius",
                        lambda *a: original(*a[:-1], None))   # without the joint bound
    assert r > radius()
    rng = np.random.default_rng(0)
    c = rng.uniform(lo, hi, size=(20000, 6))
    rho = r * rng.uniform(0.0, 1.0, size=20000) ** (1.0 / 6.0)
    E = W @ (c / np.linalg.norm(c, axis=1, keepdims=True) * rho[:, None]).T
    ts = rng.uniform(t0, t1, size=20000)
    assert system.vdot_plus_e(E, ts, P, K).max() <= 0.0


def test_region_stage_reuses_a_search_that_covers_the_radius(monkeypatch) -> None:
    """The sound level at the design radius reuses the radius search's branch and bound when
    it proved a radius at least as large (same P, K; docs/sound-region.md §8), and runs its
    own otherwise; a record that proved less is never turned into a pass."""
    import stmpc_verify.offline.terminal.region as region

    system = _scalar(lambda e, u, t: u + e ** 3)
    calls = []
    real = region.sound_bound

    def counted(*a, **k):  # noqa: ANN002,ANN003,ANN202
        calls.append(a[3])
        return real(*a, **k)
    monkeypatch.setattr(region, "sound_bound", counted)
    monkeypatch.setattr(region, "assumption2_sound", lambda *a, **k: {"verdict": "fails-test"})
    searched = real(system, P1, K1, 1.0, 30.0, method="taylor")     # proves 0.7036
    out = region._sound_at(system, P1, K1, 0.5, 30.0, method="taylor", proved=searched)
    assert searched["r"] == pytest.approx(0.7036, abs=1e-4)
    assert calls == [] and out["verdict"] == "holds" and f"{searched['r']:.6g}" in out["reused"]
    out = region._sound_at(system, P1, K1, 0.8, 30.0, method="taylor", proved=searched)
    assert calls == [0.8] and out["verdict"] != "holds"


def _run(workers: int, evals: int = 20000) -> dict:
    system, P, K = _design("paper-case1-reach")
    system.t_range = (0.0, 5.0)
    return taylor_radius(system, P, K, 1.985, max_evals=evals, time_budget=600,
                         workers=workers)


def test_two_workers_give_the_same_result_as_one(auv_one_worker) -> None:  # noqa: ANN001
    """Rounds evaluated on two forked processes (§10.5) give the same radius, leaves,
    evaluations and limiting leaf as one process, to the last bit."""
    one, two = auv_one_worker, _run(2)
    assert two["workers"] == 2 and one["workers"] == 1       # the pool did evaluate rounds
    for key in ("r", "evals", "leaves", "limiting", "slabs_evaluated"):
        assert one[key] == two[key], key


def test_two_workers_match_where_slabs_are_split() -> None:
    """The same on a time-varying scalar oracle where every split halves a slab, so most
    slabs are first computed inside a worker's own cache."""
    def rhs(e, u, t):  # noqa: ANN001,ANN202
        a0 = 0.1 * ca.sin(t)
        x = e + a0
        return u + ca.fabs(x) * x - ca.fabs(a0) * a0

    system = _scalar(rhs, t_range=(0.0, 6.0))
    one, two = (taylor_radius(system, P1, K1, 2.0, max_evals=20000, slabs=200, workers=w)
                for w in (1, 2))
    assert (one["workers"], two["workers"]) == (1, 2)
    for key in ("r", "evals", "leaves", "limiting", "slabs_evaluated"):
        assert one[key] == two[key], key
    assert two["slabs_evaluated"] > 10 * two["slabs"]


_ORIG_WORKER_ROUND = bnb._worker_round


def _swapped_radii(args: tuple) -> tuple:
    """A broken worker: its radii come back in the reverse order of its leaves."""
    return tuple(col[::-1].copy() for col in _ORIG_WORKER_ROUND(args))


def test_broken_worker_split_is_caught(monkeypatch, auv_one_worker) -> None:  # noqa: ANN001
    """A variant whose workers hand their radii back in the wrong order changes the search,
    so the comparison of one and two workers can fail."""
    monkeypatch.setattr(bnb, "_worker_round", _swapped_radii)
    bad = _run(2)
    good = auv_one_worker
    assert (bad["r"], bad["evals"], bad["limiting"]) != (good["r"], good["evals"],
                                                          good["limiting"])


def _failing_radii(args: tuple) -> tuple:
    """A worker whose leaf bound meets a failed precondition."""
    raise bnb.PreconditionError("an enclosure failed in a worker")


def test_a_worker_precondition_failure_is_inconclusive(monkeypatch) -> None:  # noqa: ANN001
    """A precondition that fails inside a worker makes the level ``inconclusive`` with the
    reason, never ``holds``, and no worker process is left behind."""
    import multiprocessing

    monkeypatch.setattr(bnb, "_worker_round", _failing_radii)
    before = {p.pid for p in multiprocessing.active_children()}   # e.g. joblib's reusable pool
    res = _run(2)
    assert res["verdict"] == "inconclusive" and "in a worker" in res["reason"]
    assert {p.pid for p in multiprocessing.active_children()} <= before
    assert bnb._WORKER_STATE is None


@pytest.mark.parametrize("raw", ["0", "two", "-1"])
def test_bad_worker_count_names_the_variable(raw: str, monkeypatch) -> None:
    from stmpc_verify.core.errors import ScenarioError

    monkeypatch.setenv(bnb.WORKERS_ENV, raw)
    with pytest.raises(ScenarioError, match=bnb.WORKERS_ENV):
        bnb.default_workers()
