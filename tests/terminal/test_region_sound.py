"""Sound level of Assumption 2 by ray-wise Taylor bounds (docs/sound-region.md): analytic
oracles with known radii, the C^1 precondition, a broken variant (remainder dropped) that the
sampled level refutes, and the AUV design (sound radius never above the worst-case radius)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import stmpc_verify.terminal.region_sound as rs
from stmpc_verify.terminal import TerminalSystem, assumption2_sampled
from stmpc_verify.terminal.region_sound import NotC1Error, check_c1, sound_radius

ROOT = Path(__file__).resolve().parents[2]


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

    monkeypatch.setattr(rs, "_order3", no_remainder)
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
    from stmpc_verify.terminal import terminal_system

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
    from stmpc_verify import interval, load_problem
    from stmpc_verify.terminal import terminal_system

    q = json.loads((ROOT / "certificates" / "paper-case1-tuned.json").read_text())["quantities"]
    P, K = np.array(q["P"]), np.array(q["K"])
    r_w = q["region"]["r_by_level"]["worst-case-search"]
    sysm = terminal_system(load_problem("paper-case1-tuned"), q["frame"])
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    prog = interval.compile_interval(rs.ray_function(sysm, P, K, W))
    hprog = interval.compile_interval(rs.hessian_near_zero(sysm, P, K))
    lo, hi = -0.125 * np.ones(6), 0.125 * np.ones(6)
    lo[0] = hi[0] = 1.0
    lam = rs.quadratic_bound_adaptive(hprog, W, 3.0, 3.5, 1e-9 * r_w)
    leaf = rs._Leaf(lo, hi, 3.0, 3.5, 0)
    rs._evaluate(prog, lam, leaf, 2.0 * r_w)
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
