"""The optimisation-based worst case of the falsifier (docs/evidence.md §7): it finds the
deliberately broken variants, its proposals are admissible, the closed-loop replay reproduces
what it predicted, and on the certified toy design at its certified eta it finds nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stmpc_verify.core.bounds as bounds_mod
from stmpc_verify.evidence.falsify import falsify, replay, write_results
from stmpc_verify.evidence.worst_case import initial_states, worst_case_search
from tests.variants import design_variant

DURATION = 2.0


def _search(sc, pb, design, prop, starts=2):  # noqa: ANN001,ANN202
    x0s = initial_states(pb, design, prop, np.asarray(sc.x0, float))
    return worst_case_search(pb, design, prop, design.eta, x0s, starts, 0, DURATION)


def test_sqrt_dropped_from_wbar_found_and_predicted(toy, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """P2 under the sqrt-dropped w_bar (as in tests/property/test_broken_variants.py): the
    first start already violates it, and the optimiser's prediction is the replayed excess
    (the inputs are the plan's, open loop, and the plant model is the simulator's RK4)."""
    sc, pb, design = toy
    monkeypatch.setattr(bounds_mod, "w_bar", lambda P, eta, basis=None: float(
        np.linalg.eigvalsh(P if basis is None else basis.T @ P @ basis).max()) * eta)
    s = np.sqrt(20.0)
    broken = design_variant(pb, design, P=design.P / 20, r=design.r / s, d=design.d / s)
    res = _search(sc, pb, broken, "P2", starts=1)
    assert len(res) == 1 and res[0].example is not None
    assert res[0].example.evidence.results["P2"].violated
    assert res[0].predicted > 1e-9
    assert res[0].replayed == pytest.approx(res[0].predicted, rel=1e-6, abs=1e-12)
    assert res[0].signal is not None and res[0].signal.peak() <= broken.eta * (1 + 1e-12)


def test_terminal_set_enlarged_found(toy) -> None:  # noqa: ANN001
    sc, pb, design = toy
    broken = design_variant(pb, design, r=2 * design.r, d=2 * design.d)
    res = _search(sc, pb, broken, "P5", starts=3)
    assert res[-1].example is not None and res[-1].example.evidence.results["P5"].violated


def test_P_scaled_down_found(toy) -> None:  # noqa: ANN001
    sc, pb, design = toy
    res = _search(sc, pb, design_variant(pb, design, P=design.P / 2), "P5", starts=3)
    assert res[-1].example is not None and res[-1].example.evidence.results["P5"].violated


def test_certified_toy_has_no_worst_case(toy) -> None:  # noqa: ANN001
    """At the certified eta the optimiser's proposals violate nothing (this fails if the
    design is unsound); every start is replayed and exercises its property."""
    sc, pb, design = toy
    for prop in ("P1", "P2", "P5"):
        res = _search(sc, pb, design, prop, starts=3)
        assert len(res) == 3, prop
        for r in res:
            assert r.replayed is not None, prop
            assert r.example is not None and not r.example.evidence.results[prop].violated, \
                (prop, r.to_data())
            assert r.signal is not None and r.signal.peak() <= design.eta * (1 + 1e-12)


def test_worst_case_counterexample_file_replays(toy, tmp_path) -> None:  # noqa: ANN001
    """``falsify(method="worst-case")`` writes a counterexample with the method, the predicted
    and the replayed excess; ``replay`` reproduces it to 1e-9."""
    sc, pb, design = toy
    broken = design_variant(pb, design, r=2 * design.r, d=2 * design.d)
    res = falsify(sc, broken, budget=1, jobs=1, duration=DURATION, properties=("P5",),
                  method="worst-case", starts=3)
    s = res.searches["P5"]
    assert s.found is not None and s.examples == 0  # no random example was run
    assert s.found["method"] == "worst-case" and "predicted_excess" in s.found
    summary = write_results(res, tmp_path, sc, {})
    assert summary["method"] == "worst-case"
    assert summary["properties"]["P5"]["worst_case"]["starts"] >= 1
    path = tmp_path / summary["counterexamples"][0]
    data, excess, _ = replay(path, sc)
    assert abs(excess - data["excess"]) <= 1e-9
    assert json.loads(path.read_text())["replayed_excess"] == data["excess"]
