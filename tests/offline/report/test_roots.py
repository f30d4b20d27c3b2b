"""Root causes (issue 24): the failing checks grouped by the quantity that makes them fail,
each check once, roots with consequences first; the dependency data is one table that a new
check extends."""

from __future__ import annotations

import pytest

from stmpc_verify.core.certificate import Check, load_certificate, required_checks
from stmpc_verify.offline.report import roots
from stmpc_verify.offline.report.roots import Dependency, root_causes, root_entries
from tests.paths import ROOT


def _failing(cert) -> list[Check]:  # noqa: ANN001
    req = set(required_checks(cert.quantities["design"]["bound"]))
    return [c for c in cert.checks if c.id in req and c.verdict != "holds"]


@pytest.fixture(scope="module")
def case1():  # noqa: ANN201
    return load_certificate(ROOT / "certificates" / "paper-case1.json")


def test_delta_min_is_the_root_of_a3_h1_h2_theorem1(case1) -> None:  # noqa: ANN001
    failing = _failing(case1)
    rcs = root_causes(case1, failing)
    first = rcs[0]
    assert first.check.id == "trigger.grid"
    assert [c.id for c in first.consequences] == ["A3.sharp", "H1.consistent",
                                                  "H2.consistent", "theorem1.consistent"]
    assert "delta" in first.quantity
    by_root = {rc.check.id: rc for rc in rcs}
    assert [c.id for c in by_root["A2.structural"].consequences] == ["A2.region"]
    ids = [i for rc in rcs for i in rc.ids]
    assert sorted(ids) == sorted(c.id for c in failing) and len(ids) == len(set(ids))


def test_without_the_dependency_data_every_check_is_its_own_root(case1, monkeypatch) -> None:  # noqa: ANN001
    """Broken variant: with the dependency table empty the grouping above fails (ten roots,
    none with consequences)."""
    monkeypatch.setattr(roots, "DEPENDENCIES", ())
    rcs = root_causes(case1, _failing(case1))
    assert len(rcs) == len(_failing(case1)) and not any(rc.consequences for rc in rcs)


def test_a_new_check_is_one_entry_in_the_table(case1, monkeypatch) -> None:  # noqa: ANN001
    """A hypothetical ``A2.sampled`` evaluated with P: one consumer added, and it is shown
    under ``A2.structural``."""
    sampled = case1.check("A2.region").model_copy(update={"id": "A2.sampled"})
    monkeypatch.setattr(roots, "DEPENDENCIES", roots.DEPENDENCIES[:1] + (
        Dependency("the terminal weight P", ("A2.structural",), ("A2.region", "A2.sampled")),))
    rcs = {rc.check.id: rc for rc in root_causes(case1, [*_failing(case1), sampled])}
    assert [c.id for c in rcs["A2.structural"].consequences] == ["A2.region", "A2.sampled"]


def test_a_passing_root_leaves_its_consumers_roots_of_their_own(case1) -> None:  # noqa: ANN001
    failing = [c for c in _failing(case1) if c.id not in ("trigger.grid", "A2.structural")]
    rcs = {rc.check.id: rc for rc in root_causes(case1, failing)}
    assert "A3.sharp" in rcs and "A2.region" in rcs and not rcs["A3.sharp"].consequences


def test_report_shows_each_failing_check_once_and_blockers_not_repeated(case1, tmp_path) -> None:  # noqa: ANN001
    from stmpc_verify.offline.report import render_report

    md = (render_report(case1, tmp_path / "r") / "index.md").read_text()
    head = md.split("## Checks: the paper's form")[0]
    for c in _failing(case1):
        word = "inconclusive" if c.verdict == "inconclusive" else "fails"
        assert head.count(f"`{c.id}` {word}") == 1, c.id
    why = head.split("## Why not certified")[1].split("## What blocks eta_max")
    assert head.index("`trigger.grid` fails") < head.index("`A3.sharp` fails")
    assert "    - `A3.sharp` fails" in why[0]              # indented under its root
    assert "Passes at** (each alone, holding everything else fixed): eta <= 7.498e-06" in why[0]
    blocks = why[1]
    for b in case1.quantities["eta_max_blockers"]:
        assert f"`{b}`" in blocks and f"`{b}` fails" not in blocks


def test_terminal_lines_match_the_report(case1) -> None:  # noqa: ANN001
    from stmpc_verify.cli.certify import summary_lines

    lines = summary_lines(case1)
    entries = root_entries(case1, _failing(case1), short=True)
    assert lines[1] == f"  - {entries[0]['line']}" and "trigger.grid" in lines[1]
    assert any(ln.startswith("        - `A3.sharp` fails") for ln in lines)


def test_certified_design_prints_eta_eta_max_and_margin() -> None:
    from stmpc_verify.cli.certify import summary_lines

    cert = load_certificate(ROOT / "certificates" / "paper-case1-reach.json")
    q = cert.quantities
    (line,) = summary_lines(cert)
    margin = q["eta_max"] - q["eta"]
    assert f"eta = {q['eta']:.3e}" in line and f"eta_max = {q['eta_max']:.4g}" in line
    assert f"margin eta_max - eta = {margin:.3e}" in line
