"""``certify-audit --case``: a paper case runs its family, a shipped scenario of a family
runs alone, and any other name is refused before any work (exit 2, the field named)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.evidence.audit import audit_target


@pytest.mark.parametrize("name, target", [
    ("paper-case1", ("paper-case1", None)),
    ("paper-case1-sound", ("paper-case1", "-sound")),
    ("paper-case2-offset", ("paper-case2", "-offset")),
    ("paper-case2-tuned", ("paper-case2", "-tuned")),
    ("paper-case1-computed-certifiable", ("paper-case1", "-computed-certifiable")),
])
def test_audit_target(name: str, target: tuple) -> None:
    assert audit_target(name) == target


@pytest.mark.parametrize("name", ["paper-case3", "paper-case1-nothing", "paper-case2-sound"])
def test_audit_target_refuses_other_names(name: str) -> None:
    with pytest.raises(ScenarioError, match="not a case of the audit"):
        audit_target(name)


def test_cli_refuses_a_bad_case_with_exit_2(tmp_path) -> None:
    code = "import sys; from stmpc_verify.cli import main; sys.exit(main(sys.argv[1:]))"
    res = subprocess.run([sys.executable, "-c", code, "certify-audit", "--case", "paper-case3",
                          "--certificates", str(tmp_path / "c"), "--reports", str(tmp_path / "r")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "--case" in res.stderr and "paper-case3" in res.stderr
    assert not (tmp_path / "c").exists()
