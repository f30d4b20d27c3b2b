"""The process-wide cache of built OCPs, keyed on content (never on object identity): the
scenario's sha256, :meth:`Design.ocp_key <stmpc_verify.core.design.Design.ocp_key>`, the backend,
the soft flag and the backend options (docs/perf.md §1). It holds objects and builds none:
:func:`stmpc_verify.core.ocp.core.get_ocp` builds an OCP on a miss."""

from __future__ import annotations

import hashlib
import json
from typing import Any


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


_CACHE: dict[tuple[str, str, str, bool, str], Any] = {}


def _scenario_key(problem: Any) -> str:
    """The scenario's sha256 (``Scenario.sha256``; the Problem is built from it alone)."""
    return str(problem.scenario.sha256())


def cache_key(problem: Any, design: Any, backend: str, soft: bool,
              fast: dict[str, Any] | None) -> tuple[str, str, str, bool, str]:
    """The content key of an OCP: the scenario's sha256, :func:`design_key`, the backend, the
    soft flag and the ``fast`` levers.

    Parameters
    ----------
    problem : Problem
    design : Design
    backend : str
    soft : bool
    fast : dict, optional

    Returns
    -------
    tuple
    """
    return (_scenario_key(problem), design_key(design), str(backend), bool(soft),
            json.dumps(fast or {}, sort_keys=True))


def cached(key: tuple[str, str, str, bool, str], build: Any) -> Any:
    """The object cached under ``key``; on a miss ``build()`` makes it and it is kept.

    Parameters
    ----------
    key : tuple
        From :func:`cache_key`.
    build : callable
        ``build() -> OCP``.

    Returns
    -------
    OCP
    """
    obj = _CACHE.get(key)
    if obj is None:
        obj = _CACHE[key] = build()
    return obj
