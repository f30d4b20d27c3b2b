"""The process-wide cache of built OCPs, keyed on content (never on object identity): the
scenario's sha256, :meth:`Design.ocp_key <stmpc_verify.design.Design.ocp_key>`, the backend,
the soft flag and the backend options (docs/perf.md §1)."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from .core import OCP


def design_key(design: Any) -> str:
    """A sha256 of the design fields the OCP is built from (``Design.ocp_key``: ``P``, ``K``,
    ``frame``, ``d``), so designs that differ only in ``eta`` or the trigger constants share
    one OCP; ``content_hash()`` or the data's hash for a record without it.

    Parameters
    ----------
    design : Design

    Returns
    -------
    str
    """
    for name in ("ocp_key", "content_hash"):
        h = getattr(design, name, None)
        if callable(h):
            return str(h())
    blob = json.dumps(design.to_data(), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


_CACHE: dict[tuple[str, str, str, bool, str], OCP] = {}


def _scenario_key(problem: Any) -> str:
    """The scenario's sha256 (``Scenario.sha256``; the Problem is built from it alone)."""
    return str(problem.scenario.sha256())


def get_ocp(problem: Any, design: Any, backend: str = "ipopt", soft: bool = False,
            fast: dict[str, Any] | None = None) -> OCP:
    """The :class:`OCP` for ``(problem, design, backend, soft)``, built once per process.

    Parameters
    ----------
    problem : Problem
    design : Design
    backend : str, optional
    soft : bool, optional
    fast : dict, optional
        Levers of the ``fast`` backend (part of the key).

    Returns
    -------
    OCP
        Cached on content: the scenario's sha256, :func:`design_key`, the backend, the soft
        flag and the levers.
    """
    key = (_scenario_key(problem), design_key(design), str(backend), bool(soft),
           json.dumps(fast or {}, sort_keys=True))
    ocp = _CACHE.get(key)
    if ocp is None:
        ocp = OCP(problem, design, backend=backend, soft=soft, fast=fast)
        _CACHE[key] = ocp
    return ocp
