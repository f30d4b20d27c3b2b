"""Everything downstream works for a user model named by import path (issue 2, item 2):
certify and simulate/compare the damped point mass of ``tests/toy_models.py`` end to end
through the console entry point."""

from __future__ import annotations

import json
from pathlib import Path

from stmpc_verify.core.certificate import load_certificate, validate_certificate_data

from .test_bad_input import run_cli

TOY = "tests/data/toy-scenario.toml"


def test_certify_user_model(tmp_path: Path) -> None:
    res = run_cli("certify", TOY, "--out", str(tmp_path), "--quiet")
    assert res.returncode in (0, 1), res.stderr
    assert "Traceback" not in res.stderr
    data = json.loads((tmp_path / "toy-point.json").read_text())
    validate_certificate_data(data)
    assert data["scenario"]["model"]["factory"] == "tests.toy_models:damped_point"
    assert len(data["quantities"]["P"]) == 4 and len(data["quantities"]["K"]) == 2
    cert = load_certificate(tmp_path / "toy-point.json")
    assert cert.verdict == data["verdict"]
    assert (tmp_path / "toy-point" / "index.html").exists()


def test_simulate_and_compare_user_model(tmp_path: Path) -> None:
    res = run_cli("simulate", TOY, "--out", str(tmp_path / "sim"), "--no-figures")
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    # x0 is outside X_r: at least one OCP is solved, none fails, and X_r is reached
    assert summary["ocp_solves"] >= 1 and summary["failures"] == 0
    assert summary["t_enter_Xr"] is not None
    assert summary["nlp_calls"] >= summary["ocp_solves"]
    res = run_cli("compare", TOY, "--out", str(tmp_path / "cmp"))
    assert res.returncode == 0, res.stderr
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    periodic = cmp["controllers"]["periodic"]
    assert periodic["ocp_solves"] == round(5.0 / 0.1)
