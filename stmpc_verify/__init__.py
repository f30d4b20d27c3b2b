"""stmpc-verify: certify and tune self-triggered MPC (STMPC).

The package is layered (docs/architecture.md): :mod:`stmpc_verify.core` (the problem and the
plain-data records both sides share), :mod:`stmpc_verify.offline` (terminal ingredients,
Lipschitz constants, conditions, certify, reports), :mod:`stmpc_verify.runtime` (OCP,
trigger, controllers, closed loop), :mod:`stmpc_verify.check` (the small trusted checker),
:mod:`stmpc_verify.evidence` and :mod:`stmpc_verify.tune` on top of both sides, and
:mod:`stmpc_verify.cli`.

The public API is re-exported here and loaded on first use (``import stmpc_verify`` loads no
solver)::

    from stmpc_verify import load_scenario, build, certify, Design, simulate
    problem = build(load_scenario("paper-case1"))
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from stmpc_verify.core.version import __version__

#: public name -> module that defines it (imported lazily by :func:`__getattr__`).
_EXPORTS = {
    "ScenarioError": "stmpc_verify.core.errors",
    "SolverError": "stmpc_verify.core.errors",
    "Problem": "stmpc_verify.core.problem",
    "build": "stmpc_verify.core.problem",
    "load_problem": "stmpc_verify.core.problem",
    "Scenario": "stmpc_verify.core.scenario",
    "load_scenario": "stmpc_verify.core.scenario",
    "Design": "stmpc_verify.core.design",
    "Certificate": "stmpc_verify.core.certificate",
    "load_certificate": "stmpc_verify.core.certificate",
    "certify": "stmpc_verify.offline.certify.pipeline",
    "design_from_scenario": "stmpc_verify.offline.design",
    "simulate": "stmpc_verify.runtime.simulate",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Load a public name of :data:`_EXPORTS` from its module on first use."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'stmpc_verify' has no attribute {name!r}") from None
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
