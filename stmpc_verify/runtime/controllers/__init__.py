"""Closed-loop controllers, all driven by :func:`stmpc_verify.runtime.simulate.simulate` on the same
plant and disturbance realisation (docs/math.md §8, "Comparators").

========================  =================================================================
name                      controller
========================  =================================================================
``stmpc``                 this paper, Algorithm 1 (:mod:`.stmpc`)
``periodic``              periodic MPC of [41] (:mod:`.periodic`)
``bound-stmpc``           STMPC of [31], worst-case trigger, no sampling (:mod:`.bound_stmpc`)
``tube``                  tube MPC of [36], nominal MPC + ancillary law (:mod:`.tube`)
========================  =================================================================
"""

from __future__ import annotations

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.runtime.controllers.base import Controller, Plan, RunContext
from stmpc_verify.runtime.controllers.bound_stmpc import BoundSTMPC
from stmpc_verify.runtime.controllers.periodic import PeriodicMPC
from stmpc_verify.runtime.controllers.stmpc import STMPC
from stmpc_verify.runtime.controllers.tube import TubeMPC

CONTROLLERS: dict[str, type[Controller]] = {
    "stmpc": STMPC, "periodic": PeriodicMPC, "bound-stmpc": BoundSTMPC, "tube": TubeMPC}


def make_controller(name: str, ctx: RunContext) -> Controller:
    """Instantiate the controller ``name`` (:class:`ScenarioError` if unknown)."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ScenarioError("controller", f"unknown controller {name!r} "
                            f"(known: {', '.join(CONTROLLERS)})") from None
    return cls(ctx)


__all__ = ["CONTROLLERS", "Controller", "Plan", "RunContext", "make_controller", "STMPC",
           "PeriodicMPC", "BoundSTMPC", "TubeMPC"]
