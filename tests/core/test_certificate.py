"""Certificate model, the verdict rule, the shipped JSON Schema and the JSON round trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stmpc_verify.core.certificate import (
    CERTIFICATE_SCHEMA,
    Certificate,
    Check,
    Evidence,
    certificate_schema,
    certificate_verdict,
    load_certificate,
    make_check,
    required_checks,
    validate_certificate_data,
)
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.scenario import load_scenario


def _check(cid: str, verdict: str = "holds", evidence: Evidence = Evidence.SOUND) -> Check:
    value = 1.0 if verdict == "holds" else -1.0
    c = make_check(id=cid, condition=cid.split(".")[0], form="consistent", title=cid,
                   equation="test", formula="x >= 0", value=value, threshold=0.0, sense=">=",
                   evidence=evidence, method="test")
    if verdict == "inconclusive":
        c = c.model_copy(update={"verdict": "inconclusive", "value": None, "margin": None})
    return c


def _all_required(bound: str = "gronwall") -> list[Check]:
    return [_check(cid) for cid in required_checks(bound)]


def test_make_check_margin_sign_and_nonfinite():
    c = make_check(id="a.b", condition="a", form="paper", title="t", equation="e", formula="f",
                   value=2.0, threshold=3.0, sense="<=", evidence=Evidence.ANALYTIC, method="m")
    assert c.verdict == "holds" and c.margin == pytest.approx(1.0)
    c = make_check(id="a.b", condition="a", form="paper", title="t", equation="e", formula="f",
                   value=math.inf, threshold=3.0, sense="<=", evidence=Evidence.ANALYTIC,
                   method="m")
    assert c.verdict == "fails" and c.value is None and "inf" in c.note
    c = make_check(id="a.b", condition="a", form="paper", title="t", equation="e", formula="f",
                   value=math.nan, threshold=3.0, sense="<=", evidence=Evidence.ANALYTIC,
                   method="m")
    assert c.verdict == "inconclusive"


def test_verdict_certified_only_when_every_required_check_holds():
    checks = _all_required()
    assert certificate_verdict(checks) == ("certified", [])
    # one failing required check
    bad = [*checks[:-1], _check(checks[-1].id, "fails")]
    v, why = certificate_verdict(bad)
    assert v == "not-certified" and checks[-1].id in why[0]
    # inconclusive is never counted as holds
    open_ = [*checks[:-1], _check(checks[-1].id, "inconclusive")]
    assert certificate_verdict(open_)[0] == "inconclusive"
    # missing
    assert certificate_verdict(checks[1:])[0] == "inconclusive"


def test_verdict_needs_the_required_evidence_level():
    checks = [c if c.id != "A2.region" else _check("A2.region", evidence=Evidence.SAMPLED)
              for c in _all_required()]
    v, why = certificate_verdict(checks)
    assert v == "inconclusive" and "A2.region" in why[0] and "worst-case-search" in why[0]


def test_paper_forms_are_not_required():
    req = required_checks("gronwall")
    assert not any(cid.endswith(".paper") for cid in req)
    assert "lemma2.gronwall" in req and "lemma2.linexp" in required_checks("paper-linexp")


def test_evidence_is_a_type_with_an_order():
    assert Evidence.weakest(Evidence.SOUND, Evidence.SAMPLED) == Evidence.SAMPLED
    assert Evidence.ANALYTIC.rank == Evidence.SOUND.rank > Evidence.WORST_CASE.rank
    with pytest.raises(ValueError):
        Evidence("guessed")


def _certificate() -> Certificate:
    sc = load_scenario("paper-case1")
    checks = _all_required()
    verdict, reasons = certificate_verdict(checks)
    P = np.diag([10.0, 10.0, 1.0, 0.1, 0.1, 0.1])
    K = np.ones((3, 6))
    design = {"P": P.tolist(), "K": K.tolist(), "frame": "reference", "r": 0.2, "d": 0.16,
              "alpha": 0.8, "L": 1.86, "L_source": "paper", "eta": 0.003, "wbar": 0.001,
              "bound": "gronwall", "label": "test", "T": 0.7}
    q = {"P": P.tolist(), "K": K.tolist(), "r": 0.2, "alpha": 0.8, "d": 0.16, "eta": 0.003,
         "T": 0.7, "eta_max": None, "design": design,
         "lipschitz": {"l2": {"sampled_set": 1.0}, "LP": {"sampled_set": 2.0},
                       "mu": {"sampled_set": None}, "used": {"value": 1.86, "source": "paper"}},
         "delta_min": {k: {"value": 0.5, "capped": 0.5}
                       for k in ("paper-literal", "gronwall", "paper-linexp")}}
    return Certificate(schema=CERTIFICATE_SCHEMA, name=sc.name, verdict=verdict,
                       verdict_reasons=reasons, scenario=sc.to_data(),
                       scenario_sha256=sc.sha256(),
                       versions={"stmpc-verify": "0", "python": "3", "numpy": "x", "scipy": "x",
                                 "casadi": "x"},
                       solver_settings={}, seed=0, timings={"total": 1.0}, quantities=q,
                       checks=checks)


def test_schema_validates_and_round_trips(tmp_path):
    cert = _certificate()
    data = json.loads(cert.to_json())
    validate_certificate_data(data)
    assert data["schema"] == "stmpc-verify/certificate/1"
    path = tmp_path / "c.json"
    path.write_text(cert.to_json())
    back = load_certificate(path)
    assert back == cert
    assert back.checks[0].evidence is Evidence(cert.checks[0].evidence.value)
    assert back.to_data() == cert.to_data()


@pytest.mark.parametrize("path, value, field", [
    (("verdict",), "maybe", "verdict"),
    (("checks", 0, "evidence"), "guessed", "checks.0.evidence"),
    (("quantities", "alpha"), 1.5, "quantities.alpha"),
    (("scenario_sha256",), "xyz", "scenario_sha256"),
])
def test_schema_rejects_bad_certificates(path, value, field):
    data = _certificate().to_data()
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        validate_certificate_data(data)


def test_schema_requires_the_key_quantities():
    data = _certificate().to_data()
    del data["quantities"]["delta_min"]
    with pytest.raises(ScenarioError, match="delta_min"):
        validate_certificate_data(data)
    assert "eta_max" in certificate_schema()["properties"]["quantities"]["required"]


def test_load_certificate_bad_files(tmp_path):
    with pytest.raises(ScenarioError, match="certificate"):
        load_certificate(tmp_path / "missing.json")
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_certificate(p)
