"""How a falsifier result reads (``falsify``'s lines, ``falsify.md`` and the report's evidence
table; docs/evidence.md §1): the unit of each property's excess, numbers with 4 significant
digits, and a property that no example reached said so -- never "none found"."""

from __future__ import annotations

import math
from typing import Any

#: Unit of each property's excess ``lhs - rhs`` (docs/evidence.md §1): P1 is the worst of the
#: constraint-(10) margins (P-norm) and the candidate's constraint violation; P5 the worst of
#: ``||x_e||_P - r`` and the input's excess over its bounds.
EXCESS_UNITS: dict[str, str] = {"P1": "P-norm / constraint units", "P2": "P-norm",
                                "P2r": "P-norm", "P3": "s", "P4": "cost units",
                                "P5": "P-norm / input units"}


def number(v: float | None, digits: int = 4) -> str:
    """``v`` with ``digits`` significant digits (``not computed`` for ``None``)."""
    if v is None:
        return "not computed"
    v = float(v)
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    if v == 0:
        return "0"
    if 1e-3 <= abs(v) < 1e5:
        return f"{v:.{digits}g}"
    return f"{v:.{digits - 1}e}"


def runs_of(s: dict[str, Any]) -> int:
    """Closed-loop runs a property's search made: its examples and the worst case's starts."""
    wc = s.get("worst_case") or {}
    return int(s.get("examples", 0)) + int(wc.get("starts") or 0)


def exercised_text(s: dict[str, Any]) -> str:
    """``"exercised in 3 of 7 examples"`` or ``"not exercised (0 of 5 examples reached it)"``."""
    n, k = runs_of(s), int(s.get("exercised", 0))
    if k == 0:
        return f"not exercised (0 of {n} examples reached it)"
    return f"exercised in {k} of {n} examples"


def excess_text(prop: str, s: dict[str, Any]) -> str:
    """The worst excess with its unit, or ``n/a`` for a property no example reached."""
    if not s.get("exercised") or s.get("best_excess") is None:
        return "n/a (not exercised)"
    return f"{number(s['best_excess'])} ({EXCESS_UNITS.get(prop, 'property units')})"


def outcome_text(s: dict[str, Any]) -> str:
    """``COUNTEREXAMPLE (random)``, ``no counterexample`` or ``not exercised``."""
    if s.get("counterexample"):
        return f"COUNTEREXAMPLE ({s.get('method') or 'random'})"
    return "no counterexample" if s.get("exercised") else "not exercised: no evidence"


def property_line(prop: str, s: dict[str, Any]) -> str:
    """One property of a falsifier run as a line (``s``: its ``search_data``)."""
    rej = f" ({s['rejected']} rejected)" if s.get("rejected") else ""
    wc = s.get("worst_case") or {}
    starts = f", {wc['starts']} worst-case starts" if wc.get("starts") else ""
    secs = f" ({float(s['seconds']):.1f} s)" if s.get("seconds") is not None else ""
    head = f"{prop}: {s.get('examples', 0)} examples{rej}{starts}; {exercised_text(s)}"
    if not s.get("exercised"):
        return f"{head}: no evidence either way{secs}"
    return f"{head}; worst excess {excess_text(prop, s)}; {outcome_text(s)}{secs}"
