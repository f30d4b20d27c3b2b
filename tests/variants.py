"""Designs re-assembled with some fields replaced: the broken variants of
tests/property/test_broken_variants.py and tests/evidence/test_worst_case.py."""

from __future__ import annotations

from stmpc_verify.core.design import Design, make_design
from stmpc_verify.core.problem import Problem


def design_variant(pb: Problem, design: Design, **kw: object) -> Design:
    """``design`` re-assembled by :func:`make_design` with the fields in ``kw`` replaced
    (``w_bar`` re-derived), labelled ``broken``."""
    base: dict = dict(P=design.P, K=design.K, L=design.L, L_source=design.L_source,
                      frame=design.frame, eta=design.eta, r=design.r, d=design.d,
                      bound=design.bound, label="broken")
    base.update(kw)
    P, K = base.pop("P"), base.pop("K")
    return make_design(pb, P, K, **base)
