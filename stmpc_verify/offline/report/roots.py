"""Root causes: the failing checks of a certificate grouped by the quantity that makes them fail.

The dependency between checks is data, in one place (:data:`DEPENDENCIES`): each entry names a
quantity, the checks that measure it (upstream first) and the checks evaluated with it. When a
check that measures the quantity fails, it is the root and every failing check downstream of
it is shown indented under it, once; a failing check that depends on no failing quantity is a
root of its own. Each root carries the amounts that would make it pass, holding everything
else fixed (:mod:`stmpc_verify.offline.report.amounts`).

To add a check (e.g. a sampled-data form of Assumption 2 that depends on ``P`` like
``A2.region``), add its id to the ``consumers`` of the quantity it uses, or a new
:class:`Dependency`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from stmpc_verify.core.certificate import Certificate, Check
from stmpc_verify.offline.report.amounts import Amount, amounts_for
from stmpc_verify.offline.report.hints import why_lines


@dataclass(frozen=True)
class Dependency:
    """``quantity`` is measured by ``sources`` (id prefixes, upstream first) and is an input of
    ``consumers`` (id prefixes)."""

    quantity: str
    sources: tuple[str, ...]
    consumers: tuple[str, ...]


#: The dependencies between checks (docs/math.md §5.2, §5.3, §5.5, §5.6, §8.1): the trigger's
#: threshold theta gives delta_min (Lemma 2), which floored to the sensor grid is the
#: inter-trigger time delta at which A3, H1, H2 and Theorem 1 are evaluated; the terminal
#: weight P decides Assumption 2 structurally before any radius does.
DEPENDENCIES: tuple[Dependency, ...] = (
    Dependency("the inter-trigger time delta = floor_(delta_s)(min(delta_min, T))",
               sources=("rule14.consistent", "lemma2", "trigger.grid"),
               consumers=("A3.sharp", "A3.consistent", "H1.consistent", "H2.consistent",
                          "theorem1.consistent")),
    Dependency("the terminal weight P",
               sources=("A2.structural",),
               consumers=("A2.region",)),
)


@dataclass(frozen=True)
class RootCause:
    """A failing check and the failing checks that follow from the quantity it measures."""

    check: Check
    quantity: str | None
    consequences: tuple[Check, ...]
    amounts: tuple[Amount, ...]
    no_amount: str | None

    @property
    def ids(self) -> list[str]:
        """The ids of the root and its consequences."""
        return [self.check.id, *(c.id for c in self.consequences)]


def _matches(cid: str, prefixes: tuple[str, ...]) -> bool:
    return any(cid == p or cid.startswith(p + ".") for p in prefixes)


def root_causes(cert: Certificate, checks: list[Check]) -> list[RootCause]:
    """Group ``checks`` (the failing or inconclusive required checks) by root cause.

    Parameters
    ----------
    cert : Certificate
        The certificate (for the amounts).
    checks : list of Check
        The checks to group, in the certificate's order.

    Returns
    -------
    list of RootCause
        Every check appears once, as a root or as a consequence; roots with consequences first
        (most first), then the others in the certificate's order.
    """
    placed: set[str] = set()
    groups: list[tuple[Check, str | None, list[Check]]] = []
    for dep in DEPENDENCIES:
        srcs = [c for p in dep.sources for c in checks
                if _matches(c.id, (p,)) and c.id not in placed]
        if not srcs:
            continue
        root, rest = srcs[0], srcs[1:]
        cons = rest + [c for c in checks if _matches(c.id, dep.consumers)
                       and c.id not in placed and c not in rest]
        placed.update([root.id, *(c.id for c in cons)])
        groups.append((root, dep.quantity if cons else None, cons))
    for c in checks:
        if c.id not in placed:
            placed.add(c.id)
            groups.append((c, None, []))
    order = {c.id: i for i, c in enumerate(checks)}
    groups.sort(key=lambda g: (-len(g[2]), order[g[0].id]))
    out = []
    for root, quantity, cons in groups:
        amounts, why = amounts_for(cert, root)
        out.append(RootCause(root, quantity, tuple(cons), tuple(amounts), why))
    return out


#: How the amounts are qualified wherever they are shown.
FIXED = "each alone, holding everything else fixed"


def root_entries(cert: Certificate, checks: list[Check], short: bool = False
                 ) -> list[dict[str, Any]]:
    """The root causes of ``checks`` as text: per root its line (value, threshold, meaning,
    moves; ``short``: the terminal's form), its amounts and its consequences' lines (value and
    threshold only: the root's moves are theirs).

    Parameters
    ----------
    cert : Certificate
    checks : list of Check
    short : bool

    Returns
    -------
    list of dict
        ``line``, ``amounts`` (each parameter's boundary alone, or ``""``), ``no_amount``
        (why none is computed, or ``""``), ``quantity``, ``consequences`` (lines), ``ids``.
    """
    out = []
    for rc in root_causes(cert, checks):
        out.append({"line": why_lines(cert, [rc.check], short=short)[0],
                    "amounts": "; or ".join(a.text() for a in rc.amounts),
                    "no_amount": "" if rc.amounts else (rc.no_amount or ""),
                    "quantity": rc.quantity, "ids": rc.ids,
                    "consequences": why_lines(cert, list(rc.consequences), short=True,
                                              moves=False)})
    return out
