"""The shared layer: what both the offline side and the runtime side import.

The problem description (:mod:`.scenario`, :mod:`.problem`, :mod:`.models`, :mod:`.paths`,
:mod:`.reference`, :mod:`.error`, :mod:`.disturbance`, :mod:`.integrate`), the formulas of
Lemma 1, rule (14) and Lemma 2 (:mod:`.bounds`), the plain-data records that cross between the
layers (:mod:`.design`, :mod:`.certificate`) and small utilities (:mod:`.errors`, :mod:`.io`,
:mod:`.bisect`, :mod:`.callbuf`, :mod:`.stages`). It imports nothing of any other layer
(docs/architecture.md §1; enforced by the import-linter contracts in ``pyproject.toml``).
"""
