"""Real-time iteration (``simulate(..., rti=True)``, docs/perf.md §6): one SQP iteration per
trigger from the shifted previous solution, every such solution marked and counted, and never
used by a certificate check."""

from __future__ import annotations

import ast

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.ocp import RTI_LEVERS, get_ocp
from stmpc_verify.core.ocp.core import OCP
from stmpc_verify.offline.certify.h5_stage import h5_checks
from stmpc_verify.runtime.simulate import simulate
from tests.paths import ROOT
from tests.runtime.controllers.test_controllers import lqr_reference_design

PKG = ROOT / "stmpc_verify"
#: The offline side (certificate checks, evidence, tuning): none may build an RTI solver.
OFFLINE = ("certify", "conditions", "terminal", "lipschitz", "evidence", "tune", "offline")


@pytest.fixture(scope="module")
def case1():  # noqa: ANN201
    pb = load_problem("paper-case1")
    return pb, lqr_reference_design(pb, L=10.0)


def test_rti_solutions_are_marked_and_counted(case1) -> None:  # noqa: ANN001
    pb, des = case1
    rti = simulate(pb, des, "stmpc", duration=1.5, backend="fast", rti=True)
    conv = simulate(pb, des, "stmpc", duration=1.5, backend="fast")
    log, s = rti.log, rti.summary
    status = log.solver_status[log.trigger]
    marked = np.array([st.startswith("rti:") for st in status])
    assert s["solver_mode"] == "rti" and s["rti_solves"] == int(marked.sum()) > 0
    assert np.all(log.iterations[log.trigger][marked] <= 1)  # at most one SQP iteration
    assert np.any(log.iterations[log.trigger][marked] == 1)
    # RTI starts only from a hard (or RTI) solution: never right after a soft or failed one
    rows = np.flatnonzero(log.trigger)
    for k in np.flatnonzero(marked):
        assert k > 0 and not log.soft[rows[k - 1]] and not log.failed[rows[k - 1]]
    assert s["soft_solves"] > 0
    # the converged policy still solves where there is no previous solution to shift
    assert status[0].startswith("hard:") or status[0].startswith("soft:")
    assert conv.summary["solver_mode"] == "converged" and conv.summary["rti_solves"] == 0
    assert not any(st.startswith("rti:") for st in conv.log.solver_status)


def test_rti_needs_the_fast_backend(case1) -> None:  # noqa: ANN001
    pb, des = case1
    with pytest.raises(ScenarioError, match="rti"):
        simulate(pb, des, "stmpc", duration=0.2, backend="ipopt", rti=True)


def test_rti_solver_is_a_separate_cache_entry_and_not_converged(case1) -> None:  # noqa: ANN001
    pb, des = case1
    full = get_ocp(pb, des, "fast", soft=False)
    rti = get_ocp(pb, des, "fast", soft=False, fast=RTI_LEVERS)
    assert full is not rti
    x = pb.reference.state(0.0) + np.array([0.0, 0.1, 0.05, 0.05, 0.0, 0.0])  # feasible
    cold_full = full.solve(x, 0.0, fallback=False)
    one = rti.solve(x, 0.0, cold_full.shifted(0), fallback=False)
    assert cold_full.success and cold_full.iterations > 1
    assert one.iterations == 0 and one.success  # from the optimum: converged at once
    first = rti.solve(x, 0.0, None, fallback=False)  # cold: one iteration is not enough
    assert first.iterations == 1 and not first.success


def _mentions_rti(source: str) -> bool:
    """Whether the source refers to the RTI solver (name, attribute or keyword ``rti``)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Name) and node.id == "RTI_LEVERS":
            return True
        if isinstance(node, ast.Attribute) and node.attr in ("ocp_rti", "RTI_LEVERS"):
            return True
        if isinstance(node, ast.keyword) and node.arg == "rti":
            return True
        if isinstance(node, ast.alias) and node.name == "RTI_LEVERS":
            return True
    return False


def test_no_offline_module_uses_the_rti_solver() -> None:
    files = [p for sub in OFFLINE for p in (PKG / sub).rglob("*.py")]
    files += [p for p in PKG.glob("certif*.py")]
    assert len(files) > 20
    assert [str(p) for p in files if _mentions_rti(p.read_text())] == []


def test_the_rti_scan_detects_a_use() -> None:
    """Broken variant: a module that builds the RTI solver is flagged."""
    assert _mentions_rti("from ..ocp import RTI_LEVERS\nget_ocp(p, d, fast=RTI_LEVERS)\n")
    assert _mentions_rti("simulate(p, d, rti=True)\n")
    assert not _mentions_rti("get_ocp(p, d, 'fast', soft=False)\n")


def test_h5_solves_with_the_converged_solver(monkeypatch) -> None:  # noqa: ANN001
    """H5 (docs/math.md §5.5) on the shipped reach design: every OCP it solves has the
    converged levers (no ``max_iter = 1``)."""
    from stmpc_verify.cli.common import load_design

    pb = load_problem("paper-case1-reach")
    cert = PKG.parent / "certificates" / "paper-case1-reach.json"
    try:
        des = load_design(pb, str(cert))
    except ScenarioError:  # a certificate of another scenario version: design as recorded
        from stmpc_verify.core.certificate import load_certificate
        from stmpc_verify.core.design import Design

        des = Design.from_data(load_certificate(str(cert)).quantities["design"])
    used: list[dict] = []
    orig = OCP.solve

    def spy(self, *a, **kw):  # noqa: ANN001,ANN002,ANN003,ANN202
        used.append(dict(self.fast))
        return orig(self, *a, **kw)

    monkeypatch.setattr(OCP, "solve", spy)
    h5_checks(pb, des, 0)
    assert used and all(f.get("max_iter") != RTI_LEVERS["max_iter"] for f in used)


def test_cli_rti_with_ipopt_is_bad_input(tmp_path) -> None:  # noqa: ANN001
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "stmpc_verify.cli", "simulate", "paper-case1",
                        "--rti", "--backend", "ipopt", "--duration", "0.2", "--no-figures",
                        "--quiet", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "rti" in lines[0] and "fast backend" in lines[0]
