"""Paths the tests use: the repository root and the test data folder (one definition, so that a
test's place in the tree does not change what it reads)."""

from pathlib import Path

#: The repository root (holds README.md, docs/, certificates/, reports/).
ROOT = Path(__file__).resolve().parents[1]
#: ``tests/data``.
DATA = ROOT / "tests" / "data"
