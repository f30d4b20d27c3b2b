"""The runtime imports nothing of the offline side (architecture: the two sides meet only in
the scenario and the :class:`~stmpc_verify.design.Design`)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

RUNTIME = ["stmpc_verify.simulate", "stmpc_verify.trigger", "stmpc_verify.controllers",
           "stmpc_verify.ocp", "stmpc_verify.compare", "stmpc_verify.design"]
OFFLINE = ("stmpc_verify.terminal", "stmpc_verify.lipschitz", "stmpc_verify.conditions",
           "stmpc_verify.interval", "stmpc_verify.certify", "stmpc_verify.offline",
           "stmpc_verify.certificate", "stmpc_verify.report")


def _loaded_after_import(module: str) -> list[str]:
    code = (f"import sys, json; import {module}; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('stmpc_verify'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(out.stdout)


def _offline(mods: list[str]) -> list[str]:
    return [m for m in mods if m == "stmpc_verify.certify_cli"
            or any(m == o or m.startswith(o + ".") for o in OFFLINE)]


@pytest.mark.parametrize("module", RUNTIME)
def test_runtime_module_loads_no_offline_module(module: str) -> None:
    loaded = _loaded_after_import(module)
    assert module in loaded
    assert _offline(loaded) == [], f"{module} pulls in the offline side"


def test_the_check_sees_an_offline_import() -> None:
    """The detector itself: importing the certify pipeline is reported."""
    assert "stmpc_verify.certify" in _offline(_loaded_after_import("stmpc_verify.certify"))
