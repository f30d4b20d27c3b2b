"""Shared closed-loop fixtures of the property suite: the toy model's certified design (its
closed loop solves OCPs) and the shipped certified AUV designs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stmpc_verify.design import Design, design_from_scenario
from stmpc_verify.problem import build
from stmpc_verify.scenario import load_scenario, scenario_from_data

ROOT = Path(__file__).resolve().parents[2]
TOY_CERTIFIED = ROOT / "tests" / "data" / "toy-certified.toml"
#: Shipped certified AUV designs (starting on the reference their runs solve no OCP, so the
#: strategies start them outside X_r).
AUV_CERTIFIED = ("paper-case1-tuned", "paper-case2-tuned")


@pytest.fixture(scope="session")
def toy():
    """``(scenario, problem, design)`` of ``tests/data/toy-certified.toml`` (certified)."""
    sc = load_scenario(TOY_CERTIFIED)
    pb = build(sc)
    return sc, pb, design_from_scenario(pb)


def auv_design(name: str):
    """``(scenario, problem, design)`` from the shipped certificate ``certificates/<name>.json``."""
    data = json.loads((ROOT / "certificates" / f"{name}.json").read_text())
    sc = scenario_from_data(data["scenario"])
    return sc, build(sc), Design.from_data(data["quantities"]["design"]), data["verdict"]
