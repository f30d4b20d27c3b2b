"""How much one parameter must move, holding everything else fixed, for a failing check to
pass (the report's and ``certify``'s root causes; docs/math.md §5.7, §6.7).

Every amount is computed, never guessed, from the certificate alone:

* ``eta``: the largest eta at which the check holds, from the certificate's
  ``eta_max_per_check`` (the eta_max bisection of
  :func:`stmpc_verify.offline.certify.eta_search.eta_max_closed_form` run on that check alone);
* ``r - d`` (``d`` fixed, as in the (r, eta) map) and ``T``: a geometric bisection of the
  closed-form check itself (:func:`stmpc_verify.offline.conditions.closed_form_checks`) over
  that one input, for the checks that are monotone in it (:data:`SEARCHED`);
* ``r`` for ``A2.region`` and ``H4.toolkit``: the radii the terminal-region search recorded
  (the largest radius of Assumption 2 at the required evidence level; the closed-form H4
  radius ``r_input``).

The boundary is shown rounded towards the side where the check holds (an upper bound rounded
down, a lower bound up), so the value printed passes and the next value in its last digit
does not.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from stmpc_verify.core.bisect import geometric_bisect
from stmpc_verify.core.certificate import Certificate, Check
from stmpc_verify.offline.conditions import ClosedFormInputs, closed_form_checks

#: Significant digits of an amount.
DIGITS = 4


@dataclass(frozen=True)
class Amount:
    """One parameter's boundary: the check holds for ``name sense value`` (everything else
    fixed); ``value is None``: no value in the searched range makes it hold."""

    name: str
    sense: str
    value: float | None
    unit: str = ""
    searched: str = ""
    how: str = ""
    note: str = ""

    def text(self) -> str:
        """``"eta <= 7.498e-06"``, ``"T <= 0.05 s (...)"``, or ``"no eta down to 1e-120"``."""
        u = f" {self.unit}" if self.unit else ""
        if self.value is None:
            return f"no {self.name} {self.searched}".rstrip()
        note = f" ({self.note})" if self.note else ""
        return f"{self.name} {self.sense} {shown(self.value, self.sense)}{u}{note}"


def shown(v: float, sense: str, digits: int = DIGITS) -> str:
    """``v`` with ``digits`` significant digits, rounded towards the side where the check holds
    (down for ``<=``, up for ``>=``)."""
    return f"{conservative(v, sense, digits):.{digits}g}"


def conservative(v: float, sense: str, digits: int = DIGITS) -> float:
    """``v`` rounded to ``digits`` significant digits, down for ``<=`` and up for ``>=``."""
    if v == 0 or not math.isfinite(v):
        return v
    e = math.floor(math.log10(abs(v))) - digits + 1
    scale = 10.0 ** e
    q = v / scale
    k = math.floor(q + 1e-9) if sense == "<=" else math.ceil(q - 1e-9)
    out = float(f"{k * scale:.{digits}g}")
    # guard against the decimal step landing on the wrong side of v
    if sense == "<=" and out > v:
        out = float(f"{(k - 1) * scale:.{digits}g}")
    if sense == ">=" and out < v:
        out = float(f"{(k + 1) * scale:.{digits}g}")
    return out


def step_beyond(v: float, sense: str, digits: int = DIGITS) -> float:
    """The next value after ``shown(v)`` in its last digit, on the failing side."""
    c = conservative(v, sense, digits)
    e = math.floor(math.log10(abs(c))) - digits + 1
    return c + (10.0 ** e if sense == "<=" else -(10.0 ** e))


# -- the inputs a closed-form amount varies -----------------------------------------------------
def _set_rd(inp: ClosedFormInputs, x: float) -> ClosedFormInputs:
    return inp.at(r=inp.d + x)


def _set_T(inp: ClosedFormInputs, x: float) -> ClosedFormInputs:
    return replace(inp, T=float(x))


#: parameter -> (how to set it, direction in which the checks below improve, unit, current)
PARAMETERS: dict[str, tuple[Callable[[ClosedFormInputs, float], ClosedFormInputs], str, str,
                            Callable[[ClosedFormInputs], float]]] = {
    "r - d": (_set_rd, ">=", "", lambda inp: inp.r - inp.d),
    "T": (_set_T, "<=", "s", lambda inp: inp.T),
}

#: Closed-form checks (id prefix) and the inputs in which each is monotone: a larger ``r - d``
#: and a shorter ``T`` lengthen delta_min (docs/math.md §5.3); H3 grows with ``r``. A3, H1, H2
#: and Theorem 1 also move with alpha = d / r and with T on both sides: only their eta amount
#: (monotone, docs/math.md §5.7) is given.
SEARCHED: dict[str, tuple[str, ...]] = {
    "rule14.consistent": ("r - d", "T"),
    "lemma2": ("r - d", "T"),
    "trigger.grid": ("r - d", "T"),
    "H3.consistent": ("r - d",),
}

#: Checks whose eta amount is the certificate's ``eta_max_per_check`` entry.
ETA_PREFIXES = ("lemma1", "rule14.consistent", "lemma2", "trigger.grid", "A3.sharp",
                "H1.consistent", "H2.consistent", "H3.consistent", "theorem1.consistent")

#: Factor range of a search: ``[current / SPAN, current * SPAN]``.
SPAN = 1e6


def inputs_of(cert: Certificate) -> ClosedFormInputs | None:
    """The closed-form inputs recorded in the certificate (``None`` when absent)."""
    d = cert.quantities.get("closed_form_inputs")
    return ClosedFormInputs.from_data(d) if d else None


def holds_at(inp: ClosedFormInputs, check_id: str) -> bool:
    """Whether the closed-form check ``check_id`` holds for ``inp``."""
    try:
        by = {c.id: c for c in closed_form_checks(inp)}
    except (OverflowError, ValueError, ZeroDivisionError):
        return False
    c = by.get(check_id)
    return c is not None and c.verdict == "holds"


def closed_form_amount(inp: ClosedFormInputs, check_id: str, name: str,
                       lower: float | None = None) -> Amount:
    """The boundary of ``name`` (a key of :data:`PARAMETERS`) at which ``check_id`` starts to
    hold, by geometric bisection of the check itself, the other inputs fixed.

    Parameters
    ----------
    inp : ClosedFormInputs
        The design's inputs (the check fails there).
    check_id : str
        A closed-form check monotone in ``name``.
    name : str
        ``"r - d"`` or ``"T"``.
    lower : float, optional
        Smallest value of ``name`` worth trying (``T``: the sensor period, below which the
        grid check cannot hold).

    Returns
    -------
    Amount
    """
    setter, sense, unit, current = PARAMETERS[name]
    x0 = float(current(inp))
    how = "bisection of the closed form"

    def ok(x: float) -> bool:
        return holds_at(setter(inp, x), check_id)

    if not (x0 > 0 and math.isfinite(x0)):
        return Amount(name, sense, None, unit, "(the design's value is not positive)", how)
    if sense == ">=":
        hi = x0
        while not ok(hi):
            hi *= 4.0
            if hi > x0 * SPAN:
                return Amount(name, sense, None, unit, f"up to {x0 * SPAN:.3g}", how)
        lo, hi = geometric_bisect(lambda x: not ok(x), x0, hi, 200, rtol=1e-9)
        return Amount(name, sense, hi, unit, "", how)
    floor = max(x0 / SPAN, lower or 0.0)
    lo = x0
    while not ok(lo):
        lo = max(lo / 4.0, floor)
        if lo == floor and not ok(lo):
            u = f" {unit}" if unit else ""
            return Amount(name, sense, None, unit, f"down to {floor:.3g}{u}", how)
    lo, hi = geometric_bisect(ok, lo, x0, 200, rtol=1e-9)
    return Amount(name, sense, lo, unit, "", how)


def amounts_for(cert: Certificate, check: Check) -> tuple[list[Amount], str | None]:
    """The amounts that make ``check`` hold, each holding everything else fixed, and the reason
    when none is computed.

    Parameters
    ----------
    cert : Certificate
    check : Check
        A failing or inconclusive required check.

    Returns
    -------
    (list of Amount, str or None)
    """
    q = cert.quantities
    out: list[Amount] = []
    cid = check.id
    if cid.startswith(ETA_PREFIXES):
        per = (q.get("eta_max_per_check") or {})
        if cid in per:
            v = per[cid]
            how = "the eta_max bisection on this check alone"
            if v is None:
                out.append(Amount("eta", "<=", None, "", "down to 1e-120", how))
            elif isinstance(v, (int, float)) and math.isfinite(v):
                out.append(Amount("eta", "<=", float(v), "", "", how))
    inp = inputs_of(cert)
    prefix = next((p for p in SEARCHED if cid.startswith(p)), None)
    if inp is not None and prefix is not None and check.verdict == "fails":
        for name in SEARCHED[prefix]:
            lower = inp.delta_s if (name == "T" and cid == "trigger.grid") else None
            out.append(_with_note(closed_form_amount(inp, cid, name, lower), inp, cert))
    region = q.get("region") or {}
    if cid == "A2.region" and region:
        level = region.get("required_level", "worst-case-search")
        r_ok = (region.get("r_by_level") or {}).get(level)
        how = f"the terminal-region search's largest radius at the {level} level"
        if r_ok is not None:
            out.append(Amount("r", "<=", float(r_ok) if r_ok > 0 else None, "", "> 0", how))
    if cid == "H4.toolkit" and region.get("r_input") is not None:
        out.append(Amount("r", "<=", float(region["r_input"]), "", "",
                          "the closed-form H4 radius of the terminal-region search"))
    if out:
        return out, None
    return [], NO_AMOUNT.get(cid.split(".")[0], "no single-parameter amount is computed for "
                             "this check")


def _with_note(a: Amount, inp: ClosedFormInputs, cert: Certificate) -> Amount:
    """``r - d``: the radius it means (``d`` fixed); ``T``: the whole control periods in it."""
    if a.value is None:
        return a
    if a.name == "r - d":
        return replace(a, note=f"r >= {shown(inp.d + a.value, '>=', 6)} with d = "
                               f"{inp.d:.6g} fixed")
    dt = (cert.scenario.get("horizon") or {}).get("control_period")
    if a.name == "T" and dt:
        n = math.floor(conservative(a.value, "<=") / float(dt) + 1e-9)
        return replace(a, note=f"at most {n} control period{'s' if n != 1 else ''} of "
                               f"{float(dt):g} s" + (": the control period must shrink too"
                                                     if n < 1 else ""))
    return a


#: Why a check has no amount (by condition).
NO_AMOUNT: dict[str, str] = {
    "A2": "no amount: a structural property of P (no radius makes it hold)",
    "H5": "no amount computed: each trial value needs new OCP solves (not in the certificate)",
    "lipschitz": "no amount computed: the box, L and the tube move together (a new certify "
                 "run decides)",
}


def amount_data(a: Amount) -> dict[str, Any]:
    """Plain data of an amount (for tests and JSON consumers)."""
    return {"name": a.name, "sense": a.sense, "value": a.value, "unit": a.unit,
            "text": a.text(), "how": a.how}
