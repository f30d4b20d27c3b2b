"""Links from a report's checks to the section of the documentation that derives them.

Every check's ``equation`` cites its section as ``docs/<file>.md §N.M``. The documentation
ships inside the package (``stmpc_verify/docs``, package data; in a checkout a link to the
repository's ``docs/``), and each report carries the sections it cites: for every cited
document, ``<report>/docs/<file>.md`` (an excerpt with the cited sections, headings as in the
original, so GitHub's anchors are the same) and ``<report>/docs/<file>.html`` (the same
excerpt rendered with markdown-it, each heading with its GitHub anchor as ``id``). The
Markdown report links the ``.md`` excerpt, the HTML report the ``.html`` one, so every link
works wherever the report is written or moved.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable
from importlib.resources import files
from pathlib import Path

from stmpc_verify.core.io import atomic_write_text
from stmpc_verify.core.version import __version__

CITATION = re.compile(r"docs/(?P<file>[A-Za-z0-9_\-]+\.md)\s*§\s*(?P<num>\d+(?:\.\d+)*)")
_HEADING = re.compile(r"^(?P<hashes>#{1,6})\s+(?P<text>.+?)\s*#*\s*$")
_FENCE = re.compile(r"^\s*(```|~~~)")
#: A Markdown link or image ``[text](target)``.
_LINK = re.compile(r"(?P<bang>!?)\[(?P<text>[^\]]*)\]\((?P<target>[^)\s]+)\)")
#: Folder of the excerpts inside a report.
EXCERPTS = "docs"


def slug(heading: str) -> str:
    """GitHub's anchor of a heading text."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def docs_source() -> Path | None:
    """The documentation shipped with the package (``None`` if the install carries none)."""
    p = Path(str(files("stmpc_verify") / "docs"))
    return p if (p / "math.md").is_file() else None


@functools.lru_cache(maxsize=16)
def _parse(doc: Path) -> tuple[tuple[int, int, str, str, str | None], ...]:
    """Headings of ``doc``: ``(line index, level, text, anchor, number or None)``."""
    out = []
    seen: dict[str, int] = {}
    fenced = False
    for i, line in enumerate(doc.read_text(encoding="utf-8").splitlines()):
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
        num = re.match(r"^§?\s*(\d+(?:\.\d+)*)\.?(\s|$)", text)
        out.append((i, len(m.group("hashes")), text, s if n == 0 else f"{s}-{n}",
                    num.group(1) if num else None))
    return tuple(out)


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
    for _i, _lvl, _text, anchor, num in _parse(doc):
        if num is not None and num not in out:
            out[num] = anchor
    return out


def _section_span(doc: Path, num: str) -> tuple[int, int] | None:
    """Line range ``[start, end)`` of section ``num`` with its subsections."""
    heads = _parse(doc)
    n_lines = len(doc.read_text(encoding="utf-8").splitlines())
    for k, (i, lvl, _t, _a, n) in enumerate(heads):
        if n == num:
            end = next((j for j, lv, *_ in heads[k + 1:] if lv <= lvl), n_lines)
            return i, end
    return None


def cited(equations: Iterable[str]) -> dict[str, set[str]]:
    """``file -> section numbers`` cited by ``equations`` that exist in the shipped docs."""
    src = docs_source()
    out: dict[str, set[str]] = {}
    if src is None:
        return out
    for eq in equations:
        for m in CITATION.finditer(eq or ""):
            doc = src / m.group("file")
            if doc.is_file() and m.group("num") in section_anchors(doc):
                out.setdefault(m.group("file"), set()).add(m.group("num"))
    return out


def _excerpt(doc: Path, nums: set[str]) -> tuple[list[str], list[str]]:
    """The lines of the cited sections of ``doc`` (with subsections), in document order, each
    once, and the full document's anchors of the headings among them, in order."""
    lines = doc.read_text(encoding="utf-8").splitlines()
    spans = sorted(s for s in (_section_span(doc, n) for n in nums) if s is not None)
    merged: list[list[int]] = []
    for a, b in spans:
        if merged and a < merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    out: list[str] = []
    for a, b in merged:
        out += lines[a:b] + [""]
    anchors = [anchor for i, _l, _t, anchor, _n in _parse(doc)
               if any(a <= i < b for a, b in merged)]
    return out, anchors


def _local_links(text: str, present: set[str], ext: str) -> str:
    """Links of an excerpt: to another shipped document that this report carries -> its
    excerpt (``ext``); any other relative link -> its text (it would not resolve here)."""

    def sub(m: re.Match[str]) -> str:
        target = m.group("target")
        if re.match(r"^[a-z]+:", target):
            return m.group(0)
        path, _, anchor = target.partition("#")
        name = Path(path).name
        if path == "" or name in present:
            new = (f"{Path(name).stem}.{ext}" if path else "") + (f"#{anchor}" if anchor else "")
            return f"{m.group('bang')}[{m.group('text')}]({new})"
        return m.group("text")

    return _LINK.sub(sub, text)


def write_excerpts(equations: Iterable[str], out_dir: Path) -> dict[str, set[str]]:
    """Write ``out_dir/docs/<file>.md`` and ``.html``: the sections ``equations`` cite.

    Parameters
    ----------
    equations : iterable of str
        The citation texts of the report (checks' ``equation`` and the report's own).
    out_dir : Path
        The report folder.

    Returns
    -------
    dict
        ``file -> section numbers`` written (what :func:`doc_links` may link).
    """
    import markdown_it

    from stmpc_verify.offline.report.templating import environment

    want = cited(equations)
    src = docs_source()
    if src is None:
        return {}
    present = set(want)
    md = markdown_it.MarkdownIt("commonmark").enable("table")
    page = environment().get_template("doc.html.j2")
    for name, nums in sorted(want.items()):
        doc = src / name
        lines, anchors = _excerpt(doc, nums)
        body = "\n".join(lines)
        head = (f"*Excerpt of `docs/{name}` (stmpc-verify {__version__}): the sections this "
                "report cites.*\n\n")
        atomic_write_text(out_dir / EXCERPTS / name, head + _local_links(body, present, "md"))
        tokens = md.parse(_local_links(body, present, "html"))
        heads = [k for k, tok in enumerate(tokens) if tok.type == "heading_open"]
        if len(heads) != len(anchors):   # not ATX headings only: GitHub's rule on the text
            anchors = [slug(tokens[k + 1].content) for k in heads]
        for k, anchor in zip(heads, anchors, strict=True):
            tokens[k].attrSet("id", anchor)
        html = md.renderer.render(tokens, md.options, {})
        atomic_write_text(out_dir / EXCERPTS / f"{Path(name).stem}.html",
                          page.render(name=name, version=__version__, body=html))
    return want


def doc_links(equation: str, written: dict[str, set[str]]) -> list[dict[str, str]]:
    """The documentation links of one check's ``equation`` text.

    Parameters
    ----------
    equation : str
        The check's citation text.
    written : dict
        What :func:`write_excerpts` wrote into the report folder.

    Returns
    -------
    list of dict
        ``{"text", "md", "html"}`` per citation the report carries: the citation and the links
        (relative to the report folder) into its Markdown and HTML excerpt.
    """
    src = docs_source()
    links = []
    for m in CITATION.finditer(equation or ""):
        name, num = m.group("file"), m.group("num")
        if src is None or num not in written.get(name, set()):
            continue
        anchor = section_anchors(src / name)[num]
        stem = Path(name).stem
        links.append({"text": m.group(0), "md": f"{EXCERPTS}/{name}#{anchor}",
                      "html": f"{EXCERPTS}/{stem}.html#{anchor}"})
    return links
