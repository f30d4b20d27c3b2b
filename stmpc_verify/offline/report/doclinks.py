"""Links from a report's checks to the section of the documentation that derives them.

Every check's ``equation`` cites its section as ``docs/<file>.md §N.M``. When the report is
written inside a checkout of the repository (the shipped audit in ``reports/``), each citation
becomes a relative link to the heading's anchor (GitHub's rule: lower case, punctuation
dropped, spaces to hyphens); elsewhere (a user's working folder, an installed package without
``docs/``) the citation stays plain text.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

CITATION = re.compile(r"docs/(?P<file>[A-Za-z0-9_\-]+\.md)\s*§\s*(?P<num>\d+(?:\.\d+)*)")
_HEADING = re.compile(r"^#{1,6}\s+(?P<text>.+?)\s*#*\s*$")
_FENCE = re.compile(r"^\s*(```|~~~)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading text."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@functools.lru_cache(maxsize=16)
def section_anchors(doc: Path) -> dict[str, str]:
    """Section number -> anchor for every numbered heading of ``doc`` (``## 5.`` / ``### 5.3``).

    Parameters
    ----------
    doc : Path
        A Markdown file.

    Returns
    -------
    dict
    """
    out: dict[str, str] = {}
    seen: dict[str, int] = {}
    fenced = False
    for line in doc.read_text(encoding="utf-8").splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else _HEADING.match(line)
        if not m:
            continue
        text = m.group("text")
        s = slug(text)
        n = seen.get(s, 0)
        seen[s] = n + 1
        anchor = s if n == 0 else f"{s}-{n}"
        num = re.match(r"^§?\s*(\d+(?:\.\d+)*)\.?(\s|$)", text)
        if num and num.group(1) not in out:
            out[num.group(1)] = anchor
    return out


def find_docs(out_dir: Path) -> Path | None:
    """The ``docs/`` folder of the repository that holds ``out_dir``, if any."""
    for parent in [out_dir.resolve(), *out_dir.resolve().parents]:
        if (parent / "docs" / "math.md").is_file() and (parent / "stmpc_verify").is_dir():
            return parent / "docs"
    return None


def doc_links(equation: str, out_dir: Path) -> list[dict[str, str]]:
    """The documentation links of one check's ``equation`` text.

    Parameters
    ----------
    equation : str
        The check's citation text.
    out_dir : Path
        The folder the report is written to (links are relative to it).

    Returns
    -------
    list of dict
        ``{"text": ..., "href": ...}`` (the citation and the relative link to its heading) per
        citation whose section exists; empty outside a checkout.
    """
    docs = find_docs(out_dir)
    if docs is None:
        return []
    links = []
    for m in CITATION.finditer(equation or ""):
        doc = docs / m.group("file")
        if not doc.is_file():
            continue
        anchor = section_anchors(doc).get(m.group("num"))
        if anchor is None:
            continue
        rel = os.path.relpath(doc, out_dir.resolve()).replace(os.sep, "/")
        links.append({"text": m.group(0), "href": f"{rel}#{anchor}"})
    return links
