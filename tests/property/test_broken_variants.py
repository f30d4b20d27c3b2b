"""Deliberately broken variants of the certified toy design (issue 8 §1): each one makes a
property of docs/evidence.md §1 fail, found by hypothesis and shrunk to a small example.

The breakage is introduced by monkeypatching the product code or by mutating the design's
data, never by flags in the product. Each test asserts that the property FAILS."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, find, settings

import stmpc_verify.core.bounds as bounds_mod
import stmpc_verify.core.ocp.core as core_mod
import stmpc_verify.runtime.controllers.base as base_mod
import stmpc_verify.runtime.controllers.stmpc as stmpc_mod
from stmpc_verify.core.ocp import OCP
from stmpc_verify.evidence.falsify import precondition_holds
from stmpc_verify.evidence.run import run_example
from stmpc_verify.evidence.strategies import Space, example_strategy
from tests.variants import design_variant

#: Run lengths: P1/P2 need the first plan (T = 1 s); P5 needs the terminal phase only.
DURATION = {"P1": 1.0, "P2": 1.0, "P2r": 1.0, "P5": 0.5}
#: Examples hypothesis may try before giving up (each variant is found well within it).
BUDGET = 150


def _falsify(pb, design, prop: str):  # noqa: ANN001,ANN202
    """Shrunk example violating ``prop`` (hypothesis ``find``; raises if none is found)."""
    dur = DURATION[prop]
    space = Space(pb, design, design.eta, dur)

    def violates(example) -> bool:  # noqa: ANN001
        ex = run_example(pb, design, example[0], example[1], duration=dur, properties=(prop,))
        return precondition_holds(ex) and ex.evidence.results[prop].violated

    x0, sig = find(example_strategy(space), violates,
                   settings=settings(max_examples=BUDGET, database=None, deadline=None,
                                     suppress_health_check=list(HealthCheck)),
                   random=random.Random(0))
    ex = run_example(pb, design, x0, sig, duration=dur)
    assert ex.evidence.results[prop].violated
    assert len(sig.times) <= 2, "shrinking should leave at most one switch"
    return ex


def test_threshold_doubled_breaks_P2r(toy, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    _sc, pb, design = toy
    orig = stmpc_mod.trigger_config

    def doubled(*a, **k):  # noqa: ANN002,ANN003,ANN202
        cfg = orig(*a, **k)
        return dataclasses.replace(cfg, theta=2 * cfg.theta)

    monkeypatch.setattr(stmpc_mod, "trigger_config", doubled)
    ex = _falsify(pb, design, "P2r")
    assert "threshold" in ex.evidence.results["P2r"].detail


def test_sqrt_dropped_from_wbar_breaks_P2(toy, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """On the toy ``lambda_max(U^T P U) = 1`` and the sqrt makes no difference; the design is
    used in the equivalent scaling ``P/20, r/sqrt(20), d/sqrt(20)`` (the same sets X_r, X_d,
    the same trigger instants), where dropping the sqrt shrinks ``w_bar`` 4.5-fold."""
    _sc, pb, design = toy
    monkeypatch.setattr(bounds_mod, "w_bar", lambda P, eta, basis=None: float(
        np.linalg.eigvalsh(P if basis is None else basis.T @ P @ basis).max()) * eta)
    s = np.sqrt(20.0)
    broken = design_variant(pb, design, P=design.P / 20, r=design.r / s, d=design.d / s)
    assert broken.wbar < design.wbar / s * 0.5  # the patch took effect
    ex = _falsify(pb, broken, "P2")
    assert "measured" in ex.evidence.results["P2"].detail


def test_P_scaled_down_breaks_P5(toy) -> None:  # noqa: ANN001
    _sc, pb, design = toy
    _falsify(pb, design_variant(pb, design, P=design.P / 2), "P5")


def test_kappa_gain_halved_breaks_P5(toy, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """The runtime's terminal law with half the certified gain (P5: applied law == design's)."""
    _sc, pb, design = toy
    orig = base_mod.terminal_input
    monkeypatch.setattr(base_mod, "terminal_input",
                        lambda u_d, kappa, lb, ub: orig(u_d, 0.5 * np.asarray(kappa), lb, ub))
    ex = _falsify(pb, design, "P5")
    assert "applied input" in ex.evidence.results["P5"].detail


def test_constraint10_dropped_breaks_P1(toy, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """(10) removed from the OCP: its ``d`` parameter and its numpy re-check both relaxed."""
    _sc, pb, design = toy
    pv, check = OCP._param_values, core_mod.violation

    def loose(self, x, xd, ud):  # noqa: ANN001,ANN202
        v = pv(self, x, xd, ud)
        v[-2] *= 1e3
        return v

    monkeypatch.setattr(OCP, "_param_values", loose)
    monkeypatch.setattr(core_mod, "violation", lambda pb_, d_, X, U, S, x, xd, b10, *a, **k:
                        check(pb_, d_, X, U, S, x, xd, b10 * 1e3, *a, **k))
    ex = _falsify(pb, design, "P1")
    assert "plan (10) margin" in ex.evidence.results["P1"].detail


def test_terminal_set_enlarged_breaks_P5(toy) -> None:  # noqa: ANN001
    _sc, pb, design = toy
    _falsify(pb, design_variant(pb, design, r=2 * design.r, d=2 * design.d), "P5")
