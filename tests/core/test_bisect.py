"""Geometric bisection (the eta searches of certify and of the falsifier)."""

from __future__ import annotations

import pytest

from stmpc_verify.core.bisect import geometric_bisect


def test_brackets_the_switch_to_the_requested_precision() -> None:
    lo, hi = geometric_bisect(lambda e: e <= 3.7e-4, 1e-9, 1.0, 200, rtol=1e-9)
    assert lo <= 3.7e-4 < hi and hi / lo < 1 + 1e-9
    assert lo == pytest.approx(3.7e-4, rel=1e-9)


def test_a_fixed_number_of_steps_without_tolerance() -> None:
    calls: list[float] = []
    lo, hi = geometric_bisect(lambda e: calls.append(e) or e < 2.0, 1.0, 4.0, 3)
    assert len(calls) == 3 and calls[0] == pytest.approx(2.0)
    assert lo < 2.0 <= hi
