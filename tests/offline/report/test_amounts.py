"""The amounts of the root causes are computed, not guessed (issue 24): each is re-evaluated
here by the closed-form check itself -- it holds at the value printed and fails at the next
value in its last digit -- and a deliberately wrong amount fails the same test."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report.amounts import (
    PARAMETERS,
    Amount,
    amounts_for,
    conservative,
    holds_at,
    inputs_of,
    step_beyond,
)
from tests.paths import ROOT

CERT = ROOT / "certificates" / "paper-case1.json"


def _setter(name: str):  # noqa: ANN202
    if name == "eta":
        return lambda inp, v: inp.at(eta=v)
    return PARAMETERS[name][0]


def _at_and_beyond(inp, cid: str, a: Amount) -> tuple[bool, bool]:  # noqa: ANN001
    """Whether ``cid`` holds at the printed value of ``a`` and at the next one beyond it."""
    put = _setter(a.name)
    shown = conservative(a.value, a.sense)
    return holds_at(put(inp, shown), cid), holds_at(put(inp, step_beyond(a.value, a.sense)), cid)


@pytest.fixture(scope="module")
def case1():  # noqa: ANN201
    cert = load_certificate(CERT)
    return cert, inputs_of(cert)


def test_trigger_grid_amounts_hold_there_and_fail_just_beyond(case1) -> None:  # noqa: ANN001
    cert, inp = case1
    check = cert.check("trigger.grid")
    assert check.verdict == "fails" and not holds_at(inp, "trigger.grid")
    amounts, why = amounts_for(cert, check)
    assert why is None and {a.name for a in amounts} == {"eta", "r - d", "T"}
    for a in amounts:
        at, beyond = _at_and_beyond(inp, "trigger.grid", a)
        assert at and not beyond, a.text()


def test_a_wrong_amount_is_caught(case1) -> None:  # noqa: ANN001
    """Broken variant: the eta amount 1 % too large (or the T amount 1 % too long) no longer
    holds at the value printed, so the test above would fail on it."""
    cert, inp = case1
    for a in amounts_for(cert, cert.check("trigger.grid"))[0]:
        if a.sense == "<=":
            bad = replace(a, value=a.value * 1.01)
            at, _ = _at_and_beyond(inp, "trigger.grid", bad)
            assert not at, bad.text()


def test_eta_amount_of_every_failing_closed_form_check(case1) -> None:  # noqa: ANN001
    """A3, H1, H2 (the consequences) have eta amounts too; each is re-evaluated."""
    cert, inp = case1
    for cid in ("A3.sharp", "H1.consistent", "H2.consistent"):
        amounts, _ = amounts_for(cert, cert.check(cid))
        (eta,) = [a for a in amounts if a.name == "eta"]
        at, beyond = _at_and_beyond(inp, cid, eta)
        assert at and not beyond, (cid, eta.text())


def test_region_amounts_come_from_the_region_search(case1) -> None:  # noqa: ANN001
    cert, _ = case1
    reg = cert.quantities["region"]
    (h4,) = amounts_for(cert, cert.check("H4.toolkit"))[0]
    assert h4.name == "r" and h4.sense == "<=" and h4.value == reg["r_input"] < cert.quantities["r"]
    (a2,) = amounts_for(cert, cert.check("A2.region"))[0]
    assert a2.value is None and a2.text() == "no r > 0"      # r_by_level is 0 at every level
    assert amounts_for(cert, cert.check("H5.toolkit"))[0] == []


@given(st.floats(1e-300, 1e300), st.sampled_from(["<=", ">="]))
def test_rounding_is_towards_the_passing_side(v: float, sense: str) -> None:
    c, b = conservative(v, sense), step_beyond(v, sense)
    if sense == "<=":
        assert c <= v < b
    else:
        assert b < v <= c
    assert math.isclose(c, v, rel_tol=2e-3)
