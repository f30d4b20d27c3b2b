"""The certificate's evidence section and the verdict rule (docs/evidence.md §4)."""

from __future__ import annotations

import json
from pathlib import Path

from stmpc_verify.core.certificate import (
    Certificate,
    certificate_verdict,
    validate_certificate_data,
)
from stmpc_verify.evidence.attach import evidence_section
from stmpc_verify.evidence.falsify import FalsifyResult, Search
from stmpc_verify.offline.report import render_report
from tests.paths import ROOT


def _cert() -> Certificate:
    return Certificate.from_data(json.loads(
        (ROOT / "certificates" / "paper-case1-tuned.json").read_text()))


def _result(found: bool) -> FalsifyResult:
    s = Search("P2", examples=7, best=0.01 if found else -0.1, seed=3)
    if found:
        s.found = {"t": 0.5, "excess": 0.01, "detail": "measured 0.02 vs bound 0.01"}
    return FalsifyResult(2e-4, {"P2": s, "P5": Search("P5", examples=7, best=-1.0)})


def test_shipped_verdicts_follow_the_rule() -> None:
    for path in sorted((ROOT / "certificates").glob("*.json")):
        c = Certificate.from_data(json.loads(path.read_text()))
        bound = c.quantities["design"]["bound"]
        assert certificate_verdict(c.checks, bound, c.evidence)[0] == c.verdict, path.name


def test_counterexample_at_certified_eta_decertifies() -> None:
    c = _cert()
    assert c.verdict == "certified"
    bound = c.quantities["design"]["bound"]
    ok = evidence_section(_result(False), budget=7, seed=0, eta_max=4e-4, duration=None)
    assert certificate_verdict(c.checks, bound, ok) == ("certified", [])
    bad = evidence_section(_result(True), budget=7, seed=0, eta_max=4e-4, duration=None,
                           files=["cx-P2-0.json"])
    verdict, reasons = certificate_verdict(c.checks, bound, bad)
    assert verdict == "not-certified"
    assert any("evidence.P2" in r and "cx-P2-0.json" in r for r in reasons)
    assert bad["eta_falsified"] == 2e-4 and bad["ratio"] == 0.5


def test_evidence_section_validates_and_renders(tmp_path: Path) -> None:
    c = _cert()
    ev = evidence_section(_result(True), budget=7, seed=0, eta_max=4e-4, duration=3.0,
                          files=["cx-P2-0.json"])
    data = c.to_data()
    data.update(evidence=ev)
    validate_certificate_data(data)
    again = Certificate.from_data(json.loads(Certificate.from_data(data).to_json()))
    assert again.evidence == ev
    render_report(again, tmp_path)
    md = (tmp_path / "index.md").read_text()
    assert "eta_falsified" in md and "cx-P2-0.json" in md
    bad = dict(data, evidence=dict(ev, budget=0))
    try:
        validate_certificate_data(bad)
    except Exception as exc:  # noqa: BLE001 - ScenarioError names the field
        assert "evidence" in str(exc)
    else:
        raise AssertionError("a budget of 0 must not validate")


def test_worst_case_counterexample_renders_with_both_excesses(tmp_path: Path,
                                                             monkeypatch) -> None:  # noqa: ANN001
    c = _cert()
    res = _result(True)
    s = res.searches["P2"]
    assert s.found is not None
    s.found.update(method="worst-case", predicted_excess=0.012)
    s.exercised = 7
    s.worst_case = {"starts": 2, "seed": 3, "best_predicted_excess": 0.012,
                    "best_replayed_excess": 0.01, "runs": []}
    ev = evidence_section(res, budget=7, seed=0, eta_max=4e-4, duration=3.0,
                          files=["cx-P2-0.json"])
    assert ev["counterexamples"][0]["method"] == "worst-case"
    assert ev["properties"]["P2"]["exercised"] == 7
    data = c.to_data()
    data.update(evidence=ev)
    validate_certificate_data(data)
    import stmpc_verify.offline.report as report_mod

    monkeypatch.setattr(report_mod, "all_figures", lambda cert, names: {})  # text only
    render_report(Certificate.from_data(data), tmp_path)
    for page in ("index.md", "index.html"):
        text = (tmp_path / page).read_text()
        assert "yes (worst-case)" in text and "predicted excess 0.012" in text, page


def test_eta_search_without_starts_is_recorded_as_random(monkeypatch) -> None:  # noqa: ANN001
    """With ``search_starts=0`` (the audit) the eta search's probes are the randomised search
    alone, and the evidence section says so; the probe at the certified eta keeps ``both``."""
    import stmpc_verify.evidence.attach as at

    calls: dict[str, object] = {}

    def fake_falsify(sc, design, **kw):  # noqa: ANN001,ANN003,ANN202
        calls["falsify"] = kw["method"]
        return _result(False)

    def fake_search(sc, design, **kw):  # noqa: ANN001,ANN003,ANN202
        calls["search"] = (kw["method"], kw["starts"])
        return {"eta_falsified": 0.3, "steps": []}

    monkeypatch.setattr(at, "falsify", fake_falsify)
    monkeypatch.setattr(at, "eta_search", fake_search)
    c = at.attach(_cert(), 1, search_eta=True, search_starts=0)
    assert calls == {"falsify": "both", "search": ("random", 0)}
    assert c.evidence["eta_search"]["method"] == "random"
    assert c.evidence["eta_search"]["starts"] == 0
    assert c.evidence["search_method"] == "both"
