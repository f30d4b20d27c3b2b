"""Shared helpers of the condition functions (not a paper item)."""

from __future__ import annotations

import math

from stmpc_verify.core.certificate import Evidence


def capped(delta: float, T: float) -> float:
    """``min(delta_min, T)``: the inter-trigger time is capped at ``T`` (docs/math.md §5.3)."""
    return min(float(delta), float(T))


def ln_inv_alpha2(alpha: float) -> float:
    """``ln(1 / alpha^2) = 2 ln(1/alpha) = -ln(alpha^2) > 0`` for ``alpha in (0, 1)``."""
    return -2.0 * math.log(alpha)


def closed_form_method(L_label: str) -> str:
    return f"closed form; L from {L_label}" if L_label else "closed form"


def lower(a: Evidence, b: Evidence) -> Evidence:
    return Evidence.weakest(a, b)
