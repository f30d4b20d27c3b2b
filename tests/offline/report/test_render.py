"""Rendered reports (issue 11): the HTML is valid for a strict HTML5 parser (html5lib) and
carries everything the Markdown carries; no "-" for missing values; by-construction checks
are not counted as passed."""

from __future__ import annotations

import html
import re

import html5lib
import pytest

from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report import render_report
from stmpc_verify.offline.report.hints import by_construction
from tests.paths import ROOT


def strict_parse(text: str) -> None:
    """Raise ``html5lib.html5parser.ParseError`` on the first HTML5 parse error."""
    html5lib.HTMLParser(strict=True).parse(text)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    cert = load_certificate(ROOT / "certificates" / "paper-case1.json")
    out = render_report(cert, tmp_path_factory.mktemp("rep") / cert.name)
    return cert, (out / "index.md").read_text(), (out / "index.html").read_text()


def test_html_is_valid_html5(rendered: tuple) -> None:
    strict_parse(rendered[2])


def test_the_strict_parser_rejects_broken_html() -> None:
    """Broken variant: unescaped '<' (the old template's autoescape bug) is an error."""
    with pytest.raises(html5lib.html5parser.ParseError):
        strict_parse("<!DOCTYPE html><html><head><title>t</title></head>"
                     "<body><p>V_dot + E < = 0 <3</p></body></html>")


def _norm(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def _text(page: str) -> str:
    """The visible text of an HTML page (tags removed, entities unescaped)."""
    return _norm(html.unescape(re.sub(r"<[^>]+>", "", page)))


def test_html_carries_every_markdown_section_and_line(rendered: tuple) -> None:
    cert, md, page = rendered
    body = _text(page)
    for heading in re.findall(r"^#+ (.+)$", md, flags=re.M):
        assert _norm(heading.replace("`", "")) in body, heading
    for line in re.findall(r"^- (.+)$", md, flags=re.M):
        plain = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", line)   # a link reads as its text
        plain = re.sub(r"\*\*|`", "", plain)
        plain = re.sub(r"^WARNING: ", "WARNING: ", plain)
        assert _norm(plain) in body, plain[:80]
    assert "Every check in detail" in body
    for c in cert.checks:
        assert f'id="check-{c.id}"' in page


def test_no_dash_for_missing_values(rendered: tuple) -> None:
    _cert, md, _page = rendered
    cells = [c.strip() for row in re.findall(r"^\|(.+)\|$", md, flags=re.M)
             for c in row.split("|")]
    assert "-" not in cells and "inf" not in cells


def test_by_construction_not_counted_as_passed(rendered: tuple) -> None:
    cert, md, _page = rendered
    n_cons = sum(by_construction(c) for c in cert.checks)
    assert n_cons >= 1
    n_holds = sum(c.verdict == "holds" for c in cert.checks) - n_cons
    n_fails = sum(c.verdict == "fails" for c in cert.checks)
    n_open = sum(c.verdict == "inconclusive" for c in cert.checks)
    assert f"| {n_holds} / {n_fails} / {n_open} (+ {n_cons}:" in md
    assert "holds by construction" in md


def test_why_not_and_blockers_on_the_first_screen(rendered: tuple) -> None:
    cert, md, _page = rendered
    first = md[:md.index("What the verdict rests on")]
    assert "## Why not certified" in first and "## What blocks eta_max" in first
    grid = cert.check("trigger.grid").value
    assert f"`trigger.grid` fails: {grid:.3e} s < 0.01 s" in first


def test_states_and_inputs_named_with_units_never_indexed(rendered: tuple) -> None:
    _cert, md, page = rendered
    assert "worst coordinate" not in md and "worst coordinate" not in page
    assert "worst state v (m/s)" in md
    assert "`H4.toolkit` fails: 1228 N > 0 N (worst: input F_v (N) at t = 5.61 s)" in md
    assert "States: `x` (m), `y` (m), `psi` (rad)" in md


def test_grid_floor_shown_where_the_floored_delta_is_used(rendered: tuple) -> None:
    """A3.sharp shows 0 against c* min(delta_min, T) with delta_min below one sensor period
    (1.5e-5 s): the table says the value uses delta floored to the sensor grid (0 s), the
    detail gives the numbers."""
    cert, md, _page = rendered
    row = next(ln for ln in md.splitlines() if ln.startswith("| Assumption 3"))
    assert "`A3.sharp`: 0 >= 0.4463" in row and "at delta = 0 s" in row
    assert "floored to the 0.01 s grid" in row
    delta_min = cert.check("trigger.grid").value
    assert 0 < delta_min < 0.01
    assert f"floor_0.01 s(min({delta_min:.3e} s, 0.7 s)) = 0 s" in md
