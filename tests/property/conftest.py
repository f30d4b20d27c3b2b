"""Shared closed-loop helpers of the property suite: the shipped certified AUV designs (the toy's
certified design is the session fixture ``toy`` of ``tests/conftest.py``)."""

from __future__ import annotations

import json

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import scenario_from_data
from tests.paths import ROOT

#: Shipped certified AUV designs (starting on the reference their runs solve no OCP, so the
#: strategies start them outside X_r).
AUV_CERTIFIED = ("paper-case1-tuned", "paper-case2-tuned")


def auv_design(name: str):
    """``(scenario, problem, design)`` from the shipped certificate ``certificates/<name>.json``."""
    data = json.loads((ROOT / "certificates" / f"{name}.json").read_text())
    sc = scenario_from_data(data["scenario"])
    return sc, build(sc), Design.from_data(data["quantities"]["design"]), data["verdict"]
