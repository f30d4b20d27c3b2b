"""Pareto front, best choice and limiting checks of the tune outputs."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from stmpc_verify.tune import outputs
from stmpc_verify.tune.trial import constraint_value, eta_limiting, failed_required


def _row(n: int, solves: float, rmse: float, dmin: float, feasible: bool = True) -> dict:
    return {"number": n, "feasible": feasible, "failed": [],
            "objectives": {"ocp_solves": solves, "position_rmse": rmse, "delta_min": dmin}}


ROWS = [_row(0, 10, 0.1, 0.5), _row(1, 5, 0.2, 0.5), _row(2, 5, 0.3, 0.4),
        _row(3, 12, 0.05, 0.9), _row(4, 1, 0.01, 0.9, feasible=False)]


def _check_front(front_fn) -> None:  # noqa: ANN001
    # 2 is dominated by 1 (same solves, worse rmse, smaller delta_min); 4 is infeasible
    assert sorted(front_fn(ROWS, "design")) == [0, 1, 3]


def test_pareto_front() -> None:
    _check_front(outputs.pareto)


def test_broken_pareto_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    # the deliberately broken variant (delta_min treated as minimised) must fail the check
    monkeypatch.setattr(outputs, "objectives_of", lambda mode: (
        ("ocp_solves", "minimize"), ("position_rmse", "minimize"), ("delta_min", "minimize")))
    with pytest.raises(AssertionError):
        _check_front(outputs.pareto)


def test_best_is_fewest_solves_then_rmse_and_on_the_front() -> None:
    best = outputs.best_row(ROWS, "design")
    assert best["number"] == 1
    assert best["number"] in outputs.pareto(ROWS, "design")
    assert outputs.best_row([r for r in ROWS if not r["feasible"]], "design") is None


def test_limiting_reports_the_closest_miss_with_amounts() -> None:
    rows = [{"number": 0, "failed": [{"id": "H5.toolkit", "verdict": "fails", "margin": -38.8,
                                      "value": 38.8, "threshold": 1e-6, "sense": "<="}]},
            {"number": 1, "failed": [{"id": "H5.toolkit", "verdict": "fails", "margin": -2.0,
                                      "value": 2.0, "threshold": 1e-6, "sense": "<="}]}]
    lim = outputs.limiting(rows)
    assert lim[0]["trials"] == 2 and lim[0]["closest"]["trial"] == 1
    line = outputs.limiting_lines(lim, 2)[0]
    assert line.startswith("H5.toolkit fails in 2/2 trials") and "value 2 <=" in line


def test_constraint_is_zero_only_without_failures() -> None:
    assert constraint_value([]) == 0.0
    f = [{"margin": -1.0, "threshold": 1.0}]
    assert 1.0 < constraint_value(f) < 2.0
    assert constraint_value(f + f) > constraint_value(f)


def _check(cid: str, verdict: str, note: str = "", margin: float | None = None):  # noqa: ANN202
    from stmpc_verify.core.certificate import Evidence

    return SimpleNamespace(id=cid, verdict=verdict, note=note, margin=margin, value=None,
                           threshold=None, sense="<=", evidence=Evidence.SOUND)


def _cert(verdict: str, checks: list) -> SimpleNamespace:
    return SimpleNamespace(verdict=verdict, verdict_reasons=["H5.toolkit: fails"],
                           checks=checks,
                           solver_settings={"required": {c.id: "sound" for c in checks}})


def test_failed_required_skips_not_computed_but_never_passes_an_uncertified_design() -> None:
    c = _cert("not-certified", [_check("H5.toolkit", "fails", margin=-3.0),
                                _check("theorem1.consistent", "inconclusive",
                                       note="not computed: fail-fast")])
    assert [f["id"] for f in failed_required(c)] == ["H5.toolkit"]
    # every failing check hidden (e.g. all marked not computed): still infeasible
    c = _cert("inconclusive", [_check("A", "inconclusive", note="not computed: fail-fast")])
    f = failed_required(c)
    assert f and constraint_value(f) > 0
    assert failed_required(_cert("certified", [_check("A", "holds")])) == []


def _f(cid: str) -> dict:
    return {"id": cid, "verdict": "fails", "margin": -1.0, "value": 2.0, "threshold": 1.0,
            "sense": "<=", "note": ""}


def test_eta_limiting_adds_the_eta_checks_only_when_no_eta_is_certifiable() -> None:
    failed = [_f("H5.toolkit"), _f("A3.sharp")]
    ids = [f["id"] for f in eta_limiting(failed, ["H5.toolkit"], no_eta=False)]
    assert ids == ["H5.toolkit"]  # A3 fails at the declared eta only: a smaller eta fixes it
    out = eta_limiting(failed, ["H5.toolkit", "L evidence below worst-case-search"],
                       no_eta=True)
    assert [f["id"] for f in out] == ["H5.toolkit", "A3.sharp",
                                      "L evidence below worst-case-search"]
    assert "every eta" in out[1]["note"]
