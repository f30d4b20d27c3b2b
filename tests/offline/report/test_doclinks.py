"""Reports link every check's citation to the heading that derives it."""

from __future__ import annotations

from stmpc_verify.offline.report.doclinks import doc_links
from tests.paths import ROOT
from tests.test_docs import anchors


def test_links_inside_the_checkout_resolve_to_real_headings() -> None:
    out = ROOT / "reports" / "some-design"
    links = doc_links("Lemma 2, eq. (16)-(17); docs/math.md §5.3 and docs/math.md §5.6", out)
    assert [lk["text"] for lk in links] == ["docs/math.md §5.3", "docs/math.md §5.6"]
    for lk in links:
        path, anchor = lk["href"].split("#")
        doc = (out / path).resolve()
        assert doc == ROOT / "docs" / "math.md"
        assert anchor in anchors(doc.read_text(encoding="utf-8"))   # test_docs' own parser


def test_an_unknown_section_or_a_folder_outside_the_checkout_gives_no_link(tmp_path) -> None:  # noqa: ANN001
    assert doc_links("docs/math.md §99.9", ROOT / "reports" / "x") == []
    assert doc_links("docs/math.md §5.3", tmp_path) == []
