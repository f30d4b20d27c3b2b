"""The documentation in ``docs/`` is what the code, reports and README cite (docs/README.md).

* every citation ``docs/<file>.md §N[.M]`` (also ``§a-b`` ranges, ``&sect;`` in HTML, and
  ``docs/<file>.md#anchor`` links) in ``stmpc_verify/`` (code, templates, scenarios),
  ``README.md``, ``benchmarks/``, ``reports/`` and ``docs/`` names an existing file and, when it
  has a section or anchor, an existing heading of that file;
* bare ``§N[.M]`` references inside ``docs/math.md``, ``docs/architecture.md`` and
  ``docs/README.md`` (which refer to ``math.md``) resolve;
* no file in ``stmpc_verify/``, ``README.md``, ``reports/`` or ``docs/`` cites a document outside
  the repository (``../shared``, ``spec sec.``);
* every ``docs/*.md`` is named in the index ``docs/README.md``;
* every check id of the shipped certificates and of the verdict rule is documented in ``docs/``
  (docs/math.md §9 for the paper's conditions);
* the worked example of docs/math.md §5.3 agrees with :mod:`stmpc_verify.core.bounds`.

Each checker is also run on a deliberately broken input, which it must reject.
"""

from __future__ import annotations

import functools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from stmpc_verify.core import bounds
from stmpc_verify.core.certificate import required_checks
from tests.paths import ROOT

DOCS = ROOT / "docs"

#: Where citations are resolved (brief of the docs helper, item 3).
CITING = ("stmpc_verify", "README.md", "benchmarks", "reports", "docs")
#: Where no citation may point outside the repository.
SELF_CONTAINED = ("stmpc_verify", "README.md", "reports", "docs")
#: Text files that are scanned (binary figures are not).
SUFFIXES = {".py", ".md", ".j2", ".toml", ".html", ".json", ".txt", ".rst", ".cfg", ".csv"}
#: docs files whose bare "§N" references mean docs/math.md.
BARE_TARGET = {"math.md": "math.md", "architecture.md": "math.md", "README.md": "math.md"}
#: Strings that cite the project workspace instead of the repository.
FORBIDDEN = ("../shared", "shared/spec", "spec sec.", "stmpc-math.md")

_SECT = r"(?:§|&sect;|&#167;|&#xa7;)"
_NUM = r"\d+(?:\.\d+)*"
CITATION = re.compile(
    rf"docs/(?P<file>[A-Za-z0-9_.\-]+\.md)"
    rf"(?:#(?P<anchor>[\w\-]+)|\s*{_SECT}\s*(?P<a>{_NUM})(?:\s*[-–]\s*(?P<b>{_NUM}))?)?")
BARE = re.compile(rf"(?<![\w/.\-])(?P<file>[A-Za-z0-9_\-]+\.md)?\s*{_SECT}\s*(?P<a>{_NUM})"
                  rf"(?:\s*[-–]\s*(?P<b>{_NUM}))?")
HEADING = re.compile(r"^(#{1,6})\s+(?P<text>.+?)\s*#*\s*$")
HEADING_NUMBER = re.compile(rf"^§?\s*(?P<num>{_NUM})\.?(?:\s|$)")
FENCE = re.compile(r"^\s*(```|~~~)")


# -- helpers ----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def headings(text: str) -> tuple[str, ...]:
    """Markdown ATX headings of ``text`` (outside fenced code blocks)."""
    out, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m:
            out.append(m.group("text"))
    return tuple(out)


@functools.lru_cache(maxsize=64)
def section_numbers(text: str) -> frozenset[str]:
    """The numbers that headings start with: ``## 5. Title`` -> ``5``, ``### 5.1 T`` -> ``5.1``."""
    nums = set()
    for h in headings(text):
        m = HEADING_NUMBER.match(h)
        if m:
            nums.add(m.group("num"))
    return frozenset(nums)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@functools.lru_cache(maxsize=64)
def anchors(text: str) -> frozenset[str]:
    seen: dict[str, int] = {}
    out = set()
    for h in headings(text):
        s = slug(h)
        n = seen.get(s, 0)
        out.add(s if n == 0 else f"{s}-{n}")
        seen[s] = n + 1
    return frozenset(out)


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def citation_problems(text: str, where: str, docs: dict[str, str]) -> list[str]:
    """Every ``docs/<file>.md[ §N | #anchor]`` in ``text`` that does not resolve in ``docs``
    (file name -> its text)."""
    bad = []
    for m in CITATION.finditer(text):
        f = m.group("file")
        at = f"{where}:{_line(text, m.start())}: {m.group(0).strip()!r}"
        if f not in docs:
            bad.append(f"{at}: no file docs/{f}")
            continue
        if m.group("anchor") and m.group("anchor") not in anchors(docs[f]):
            bad.append(f"{at}: no heading with anchor #{m.group('anchor')} in docs/{f}")
        nums = section_numbers(docs[f])
        for key in ("a", "b"):
            n = m.group(key)
            if n and n not in nums:
                bad.append(f"{at}: docs/{f} has no heading numbered {n}")
    return bad


def bare_problems(text: str, where: str, target: str, docs: dict[str, str]) -> list[str]:
    """Bare ``§N`` (and ``other.md §N``) references in a docs file: ``§N`` means ``target``."""
    bad = []
    for m in BARE.finditer(text):
        if m.group("file") is None and text[max(0, m.start() - 60):m.start()].rstrip() \
                .endswith(".md"):
            continue  # docs/<file>.md §N: a full citation, checked by citation_problems
        f = m.group("file") or target
        at = f"{where}:{_line(text, m.start())}: {m.group(0).strip()!r}"
        if f not in docs:
            bad.append(f"{at}: no file docs/{f}")
            continue
        nums = section_numbers(docs[f])
        for key in ("a", "b"):
            n = m.group(key)
            if n and n not in nums:
                bad.append(f"{at}: docs/{f} has no heading numbered {n}")
    return bad


def forbidden_hits(text: str, where: str) -> list[str]:
    """Places in ``text`` that cite a document outside the repository, in text order."""
    low = text.lower()
    hits = []
    for s in FORBIDDEN:
        start = 0
        while (k := low.find(s, start)) >= 0:
            hits.append((k, f"{where}:{_line(text, k)}: {s!r}"))
            start = k + len(s)
    return [h for _, h in sorted(hits)]


def undocumented(ids: set[str], text: str) -> list[str]:
    """The ids that ``text`` never names as ```id```."""
    return sorted(i for i in ids if f"`{i}`" not in text)


def _files(roots: tuple[str, ...]) -> list[Path]:
    out = []
    for r in roots:
        p = ROOT / r
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += [f for f in sorted(p.rglob("*")) if f.is_file() and f.suffix in SUFFIXES
                    and "__pycache__" not in f.parts]
    return out


def _read(p: Path) -> str:
    return p.read_text(encoding="utf-8", errors="replace")


@pytest.fixture(scope="module")
def docs() -> dict[str, str]:
    return {p.name: _read(p) for p in sorted(DOCS.glob("*.md"))}


# -- the repository -------------------------------------------------------------------------------
def test_math_md_has_every_cited_spec_section(docs: dict[str, str]) -> None:
    """The numbering the code's citations use (sections 1-8, 5.1-5.6) exists in docs/math.md."""
    nums = section_numbers(docs["math.md"])
    wanted = {str(i) for i in range(1, 9)} | {f"5.{i}" for i in range(1, 7)}
    assert wanted <= nums, f"missing headings in docs/math.md: {sorted(wanted - nums)}"


def test_every_docs_citation_resolves(docs: dict[str, str]) -> None:
    bad = []
    for p in _files(CITING):
        bad += citation_problems(_read(p), str(p.relative_to(ROOT)), docs)
    assert not bad, "unresolved documentation citations:\n" + "\n".join(bad[:50])


def test_bare_section_references_in_docs_resolve(docs: dict[str, str]) -> None:
    bad = []
    for name, target in BARE_TARGET.items():
        if name in docs:
            bad += bare_problems(docs[name], f"docs/{name}", target, docs)
    assert not bad, "unresolved section references in docs/:\n" + "\n".join(bad[:50])


def test_every_docs_file_is_in_the_index(docs: dict[str, str]) -> None:
    index = docs["README.md"]
    missing = [n for n in docs if n != "README.md" and n not in index]
    assert not missing, f"docs/README.md does not list: {missing}"


def test_every_check_id_is_documented(docs: dict[str, str]) -> None:
    """Each check a certificate can carry is named (as ```id```) in some docs/*.md."""
    ids = set()
    for form in bounds.BOUND_FORMS:
        ids |= set(required_checks(form))
    for f in sorted((ROOT / "certificates").glob("*.json")):
        ids |= {c["id"] for c in json.loads(_read(f)).get("checks", [])}
    missing = undocumented(ids, "\n".join(docs.values()))
    assert ids and not missing, f"check ids not documented in docs/: {missing}"


def test_no_citation_outside_repository_FAILS_UNTIL_LEAD_REPLACES_SPEC_SEC() -> None:
    """No file cites the workspace-only team spec (``../shared``, ``spec sec.``).

    Expected to fail on a branch where the code still says "spec sec. X.Y": the lead replaces
    every "spec sec. X.Y" by "docs/math.md §X.Y" (same numbering) and drops the README's
    ``../shared`` pointer; then this passes.
    """
    hits = []
    for p in _files(SELF_CONTAINED):
        hits += forbidden_hits(_read(p), str(p.relative_to(ROOT)))
    files = sorted({h.split(":", 1)[0] for h in hits})
    assert not hits, (f"{len(hits)} citations of documents outside the repository in "
                      f"{len(files)} files (replace 'spec sec. X.Y' by 'docs/math.md §X.Y'):\n"
                      + "\n".join(hits[:40]))


def test_math_worked_example_matches_bounds(docs: dict[str, str]) -> None:
    """docs/math.md §5.3's worked example (numbers computed by hand, independently of the
    package) agrees with :mod:`stmpc_verify.core.bounds` to the printed digits."""
    text = docs["math.md"]
    sec = text[text.index("### 5.3"):text.index("### 5.4")]
    r, d, T, eta, L = 0.2, 0.16, 0.7, 0.003, 1.86
    w_plain = bounds.w_bar(10.0 * np.eye(1), eta)
    w_ref = math.sqrt(0.1) * eta
    expected = {
        "0.01088": bounds.threshold(r, d, L, T),
        "0.009487": w_plain,
        "0.614": bounds.delta_min_gronwall(r, d, L, w_plain, T),
        "0.474": bounds.delta_min_linexp(r, d, L, w_plain, T),
        "1.670": bounds.delta_min_gronwall(r, d, L, w_ref, T),
        "1.209": bounds.delta_min_linexp(r, d, L, w_ref, T),
        "3.53": bounds.delta_min_paper(r, d, L, eta, 10.0, T),
    }
    for shown, value in expected.items():
        assert shown in sec, f"§5.3 no longer shows {shown}"
        digits = len(shown.split(".")[1])
        assert f"{value:.{digits}f}" == shown, f"§5.3 shows {shown}, bounds.py gives {value}"


# -- the checkers reject broken inputs ----------------------------------------------------------
SAMPLE_DOCS = {"math.md": "# T\n## 5. Trigger\n### 5.3 Lemma 2 (minimum time)\n"
                          "```\n## 9. not a heading (fenced)\n```\n",
               "other.md": "## 1. Other\n"}


def test_checker_accepts_good_citations() -> None:
    text = ('x = 1  # Lemma 2; docs/math.md §5.3\n"docs/math.md &sect;5" docs/math.md\n'
            "see docs/math.md §5-5.3 and [l](../docs/math.md#53-lemma-2-minimum-time)\n")
    assert citation_problems(text, "f.py", SAMPLE_DOCS) == []


@pytest.mark.parametrize("text, reason", [
    ("docs/math.md §5.4", "no heading numbered 5.4"),
    ("docs/math.md §9", "no heading numbered 9"),          # only inside a fence
    ("docs/math.md §5.3-5.7", "no heading numbered 5.7"),
    ("docs/mathh.md §5.3", "no file docs/mathh.md"),
    ("docs/math.md#53-lemma-3", "no heading with anchor"),
])
def test_checker_rejects_broken_citation(text: str, reason: str) -> None:
    bad = citation_problems(text, "f.py", SAMPLE_DOCS)
    assert bad and reason in bad[0]


def test_bare_checker_rejects_missing_section() -> None:
    assert bare_problems("as in §5.3", "docs/a.md", "math.md", SAMPLE_DOCS) == []
    bad = bare_problems("as in §5.4 and §5.3", "docs/a.md", "math.md", SAMPLE_DOCS)
    assert len(bad) == 1 and "5.4" in bad[0]


def test_forbidden_checker_finds_workspace_citations() -> None:
    assert forbidden_hits("(Spec sec. 5.1)\nsee ../shared/x", "f.py") == [
        "f.py:1: 'spec sec.'", "f.py:2: '../shared'"]
    assert forbidden_hits("docs/math.md §5.1", "f.py") == []


def test_heading_numbers_and_slugs() -> None:
    assert section_numbers("## 5. A\n### 5.1 B\n#### 5.1.2 C\n## Notes 5.9\n") == {
        "5", "5.1", "5.1.2"}
    assert slug("5.4 Assumption 2 (terminal ingredients) and H3, H4") == \
        "54-assumption-2-terminal-ingredients-and-h3-h4"
    assert slug("4. The optimal control problem (eqs. 6–10)") == \
        "4-the-optimal-control-problem-eqs-610"


def test_check_id_checker_finds_undocumented_id() -> None:
    text = "| `A3.sharp` | ... |\n mentions H3.consistent without backticks"
    assert undocumented({"A3.sharp", "H3.consistent"}, text) == ["H3.consistent"]
