"""Docs travel with the report (issue 24): a report written outside the clone carries the
sections it cites (``docs/<file>.md`` and ``.html`` excerpts), and every link of the rendered
report -- Markdown and HTML, figures included -- opens: the file exists and, for an anchor, the
target has that heading (Markdown: GitHub's anchor; HTML: an element with that ``id``). A
report whose excerpts are not written fails the same check (the broken variant)."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

import html5lib
import pytest

from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report import doclinks, render_report
from stmpc_verify.offline.report.doclinks import doc_links, docs_source, write_excerpts
from tests.paths import ROOT
from tests.test_docs import anchors

MD_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
NS = "{http://www.w3.org/1999/xhtml}"


def html_links(path: Path) -> tuple[list[str], set[str]]:
    """``(href/src targets, ids)`` of an HTML file (html5lib's parse)."""
    tree = html5lib.parse(path.read_text(encoding="utf-8"))
    targets = [el.get(attr) for el in tree.iter() for attr in ("href", "src")
               if el.get(attr) is not None]
    return targets, {el.get("id") for el in tree.iter() if el.get("id")}


def broken_links(folder: Path) -> list[str]:
    """Every local link of every ``.md`` and ``.html`` file under ``folder`` that does not
    open (data: URIs and external addresses are not local)."""
    bad, todo, done = [], [*folder.glob("*.md"), *folder.glob("*.html")], set()
    while todo:
        page = todo.pop()
        if page in done:
            continue
        done.add(page)
        targets = (MD_LINK.findall(page.read_text(encoding="utf-8")) if page.suffix == ".md"
                   else html_links(page)[0])
        for t in targets:
            if re.match(r"^(data|https?|mailto):", t):
                continue
            path, _, anchor = unquote(t).partition("#")
            target = (page.parent / path).resolve() if path else page
            if not target.is_file():
                bad.append(f"{page.name}: {t} (no file)")
                continue
            if target.suffix in (".md", ".html") and target not in done:
                todo.append(target)
            if anchor:
                ids = (anchors(target.read_text(encoding="utf-8")) if target.suffix == ".md"
                       else html_links(target)[1])
                if anchor not in ids:
                    bad.append(f"{page.name}: {t} (no anchor)")
    return bad


@pytest.fixture(scope="module")
def cert():  # noqa: ANN201
    return load_certificate(ROOT / "certificates" / "paper-case1.json")


def test_every_link_of_a_report_outside_the_clone_opens(cert, tmp_path_factory) -> None:  # noqa: ANN001
    out = tmp_path_factory.mktemp("outside") / "paper-case1"
    assert ROOT not in out.resolve().parents
    render_report(cert, out)
    md = (out / "index.md").read_text(encoding="utf-8")
    assert "](docs/math.md#53-lemma-2-minimum-inter-trigger-time)" in md
    html_targets, _ = html_links(out / "index.html")
    assert "docs/math.html#53-lemma-2-minimum-inter-trigger-time" in html_targets
    assert len(MD_LINK.findall(md)) > 20
    assert broken_links(out) == []


def test_without_the_excerpts_the_links_break(cert, tmp_path, monkeypatch) -> None:  # noqa: ANN001
    """Broken variant: links made but the excerpts not written -- the check above fails."""
    monkeypatch.setattr(doclinks, "atomic_write_text", lambda *a, **k: None)
    render_report(cert, tmp_path / "r")
    bad = broken_links(tmp_path / "r")
    assert bad and all("docs/math" in b for b in bad)


def test_the_package_carries_the_documentation() -> None:
    src = docs_source()
    assert src is not None
    for doc in (ROOT / "docs").glob("*.md"):
        assert (src / doc.name).read_bytes() == doc.read_bytes(), doc.name
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "docs/*.md" in data["tool"]["setuptools"]["package-data"]["stmpc_verify"]
    assert (ROOT / "stmpc_verify" / "docs").resolve() == (ROOT / "docs").resolve()


def test_excerpt_holds_the_cited_sections_only(tmp_path) -> None:  # noqa: ANN001
    written = write_excerpts(["Lemma 2; docs/math.md §5.3", "docs/bound-forms.md §1"], tmp_path)
    assert written == {"math.md": {"5.3"}, "bound-forms.md": {"1"}}
    text = (tmp_path / "docs" / "math.md").read_text(encoding="utf-8")
    assert "### 5.3 Lemma 2" in text and "### 5.4 " not in text and "## 6." not in text
    links = doc_links("docs/math.md §5.3 and docs/math.md §99.9", written)
    assert [lk["text"] for lk in links] == ["docs/math.md §5.3"]
    # outside a report only the excerpt's link back to index.html has no target
    assert [b for b in broken_links(tmp_path / "docs") if "../index.html" not in b] == []
