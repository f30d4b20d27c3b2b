"""Closed forms past the double range (docs/bound-forms.md §7.2): ``e^{L T}`` above 1.8e308
makes every closed-form check ``inconclusive`` with the exponent in the reason; the pipeline
neither crashes nor lets such a check hold."""

from __future__ import annotations

import json

import pytest

from stmpc_verify.core.certificate import required_checks, validate_certificate_data
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.certify import certify
from stmpc_verify.offline.certify.closed_forms import OVERFLOW_REASON
from tests.paths import DATA

_TOY = DATA / "toy-certified.toml"
#: The closed forms of the toy use e^{L T} with T = 1 s: L = 800 is past exp's range (709.8).
_CHEAP = {"lipschitz.use": "paper", "lipschitz.samples": 500, "lipschitz.subdivisions": 2}


def _cert(L: float, fail_fast: bool = False):  # noqa: ANN202
    sc = load_scenario(_TOY).with_updates({**_CHEAP, "lipschitz.paper_value": L})
    return certify(sc, fail_fast=fail_fast)


@pytest.mark.parametrize("fail_fast", [False, True])
def test_closed_forms_past_the_double_range_are_inconclusive(fail_fast: bool) -> None:
    cert = _cert(800.0, fail_fast)
    assert cert.verdict != "certified"
    by = {c.id: c for c in cert.checks}
    closed = [cid for cid in required_checks("gronwall")
              if cid.split(".")[0] in ("lemma1", "rule14", "trigger", "lemma2", "A3", "H1",
                                       "H2", "H3", "theorem1")]
    assert len(closed) == 9
    for cid in closed:
        assert by[cid].verdict == "inconclusive", cid
        assert by[cid].note.startswith(OVERFLOW_REASON)
    assert "L T = 800" in by["rule14.consistent"].note
    assert "10^-348.8" in by["rule14.consistent"].note   # log10((r - d) e^{-800})
    assert cert.quantities["eta_max"] is None
    assert cert.quantities["eta_max_blockers"][0].startswith(OVERFLOW_REASON)
    validate_certificate_data(json.loads(cert.to_json()))


def test_below_the_double_range_the_closed_forms_are_evaluated() -> None:
    """The guard is no blanket: at L T = 700 every closed-form check is computed."""
    cert = _cert(700.0)
    assert not any((c.note or "").startswith(OVERFLOW_REASON) for c in cert.checks)
    by = {c.id: c for c in cert.checks}
    assert by["rule14.consistent"].verdict in ("holds", "fails")
    assert "eta_max" in cert.quantities
