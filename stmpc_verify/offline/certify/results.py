"""The typed, frozen results of the certify stages (docs/architecture.md §3).

Each stage is a function from typed inputs to one of these records; the pipeline
(:mod:`.pipeline`) composes them and merges what they add to the certificate: their checks,
their quantities (top-level keys of ``Certificate.quantities``, disjoint between stages) and
their notes. A stage can therefore be run and tested alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from stmpc_verify.core.certificate import Check
from stmpc_verify.core.design import ConstantEvidence


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return mapping if isinstance(mapping, MappingProxyType) else MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class StageResult:
    """What a stage adds to the certificate.

    Attributes
    ----------
    checks : tuple of Check
        The checks the stage evaluated, in order.
    quantities : Mapping
        Its entries of ``Certificate.quantities`` (read-only).
    notes : tuple of str
        Its notes (an engine that failed, say).
    """

    checks: tuple[Check, ...] = ()
    quantities: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "checks", tuple(self.checks))
        object.__setattr__(self, "quantities", _frozen(self.quantities))
        object.__setattr__(self, "notes", tuple(self.notes))


@dataclass(frozen=True)
class TerminalStage(StageResult):
    """Stage ``terminal``: the terminal ingredients (``P``, ``K``, the region radius)."""

    term: Any = None


@dataclass(frozen=True)
class LipschitzStage(StageResult):
    """Stage ``lipschitz``: the trigger's constant ``L`` with its evidence and label, the full
    report (``l2``, ``L_P``, ``mu`` per method) and, for the ``lognorm`` form, ``mu``."""

    L: float = float("nan")
    evidence: ConstantEvidence | None = None
    source: str = ""
    report: Any = None
    mu: float | None = None
    mu_evidence: str | None = None
    mu_source: str = ""


@dataclass(frozen=True)
class FrameConstants:
    """Stage ``frame``: eigenvalue quantities of ``P`` against the frame-expressed ``Q_e(t)`` on
    the time grid, the disturbance channel per unit eta, and ``u_d`` on that grid."""

    c_star: float
    lam_max_QP: float
    wneed_unit: float
    wbar_unit: float
    lam_max_P: float
    lam_min_P: float
    lam_min_Q: float
    lam_max_Q: float
    times: np.ndarray
    u_d: np.ndarray
    system: Any


@dataclass(frozen=True)
class Theorem1Stage(StageResult):
    """Stage ``theorem1``: the left side of the Theorem-1 condition (``taus``, ``lhs``,
    ``solved``, ``seed``) or the reason it is missing."""

    lhs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "lhs", _frozen(self.lhs))


@dataclass(frozen=True)
class ClosedFormStage(StageResult):
    """Stage ``closed-forms``: the inputs of the closed-form checks and the checks."""

    inputs: Any = None


def merged(results: Iterable[StageResult]) -> tuple[list[Check], dict[str, Any], list[str]]:
    """The checks, quantities and notes of ``results`` in order (a later stage's quantity of
    the same key replaces an earlier one's).

    Parameters
    ----------
    results : iterable of StageResult

    Returns
    -------
    tuple of (list of Check, dict, list of str)
    """
    checks: list[Check] = []
    quantities: dict[str, Any] = {}
    notes: list[str] = []
    for r in results:
        checks.extend(r.checks)
        quantities.update(r.quantities)
        notes.extend(r.notes)
    return checks, quantities, notes
