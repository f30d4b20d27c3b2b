"""How falsifier results read (issue 24): 4 significant digits with the property's unit, and a
property that no example reached is "not exercised (0 of N examples reached it)", never "none
found" (which reads as passed). The old line format is kept as the broken variant."""

from __future__ import annotations

import json

from stmpc_verify.core.evidence_text import (
    EXCESS_UNITS,
    excess_text,
    exercised_text,
    number,
    property_line,
)
from stmpc_verify.evidence.properties import PROPERTIES
from tests.paths import ROOT

EVIDENCE = json.loads((ROOT / "certificates" / "paper-case1-reach.json").read_text())["evidence"]


def _old_line(p: str, s: dict) -> str:
    """The line before issue 24 (broken variant)."""
    return (f"falsify {p}: {s['examples']} examples ({s['rejected']} rejected), exercised in "
            f"{s['exercised']}, best excess {s['best_excess']}, "
            f"{'COUNTEREXAMPLE' if s['counterexample'] else 'none found'}")


def _reads_well(p: str, s: dict, line: str) -> bool:
    if "none found" in line or "None" in line:
        return False
    if not s["exercised"]:
        n = s["examples"] + ((s.get("worst_case") or {}).get("starts") or 0)
        return f"not exercised (0 of {n} examples reached it)" in line
    return number(s["best_excess"]) in line and EXCESS_UNITS[p] in line


def test_every_property_line_reads_well() -> None:
    props = EVIDENCE["properties"]
    assert set(props) == set(PROPERTIES) == set(EXCESS_UNITS)
    assert props["P3"]["exercised"] == 0          # the shipped run has an unexercised property
    for p, s in props.items():
        assert _reads_well(p, s, property_line(p, s)), property_line(p, s)


def test_the_old_format_fails_the_same_test() -> None:
    props = EVIDENCE["properties"]
    assert not all(_reads_well(p, s, _old_line(p, s)) for p, s in props.items())


def test_numbers_have_four_significant_digits() -> None:
    assert number(-1.751931932858497e-12) == "-1.752e-12"
    assert number(0.387312) == "0.3873" and number(None) == "not computed"
    s = {"examples": 5, "rejected": 0, "exercised": 0, "best_excess": None,
         "worst_case": {"starts": 2}}
    assert exercised_text(s) == "not exercised (0 of 7 examples reached it)"
    assert excess_text("P1", s) == "n/a (not exercised)"


def test_falsify_markdown_and_report_table() -> None:
    from stmpc_verify.evidence.falsify import falsify_markdown

    summary = {"scenario": "paper-case1-reach", "scenario_sha256": "0" * 64, "eta": 5.0675e-4,
               "method": "both", "seed": 0, "budget": 5, "properties": EVIDENCE["properties"],
               "counterexamples": []}
    md = falsify_markdown(summary)
    assert "eta = 5.068e-04 (bound on ||G w||_2" in md
    assert "| P3 | 5 (0) | not exercised (0 of 5 examples reached it) | n/a (not exercised) |" in md
    assert "-1.752e-12 (P-norm / constraint units)" in md and "none found" not in md


def test_compare_markdown_units_and_digits() -> None:
    from stmpc_verify.runtime.compare import compare_markdown

    data = json.loads((ROOT / "reports" / "compare-paper-case1-reach" / "compare.json")
                      .read_text())
    md = compare_markdown(data)
    assert "eta = 0.0005068 (bound on ||G w||_2, units of dx/dt" in md
    assert "r = 1.98501, d = 1.98476 (r - d = 0.0002481" in md      # not both "1.985"
    assert "L = 14.64 1/s" in md
