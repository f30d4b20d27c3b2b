"""``stmpc-verify certify`` / ``report`` end to end in a subprocess: bad input exits 2 naming
the field; one full run is compared with the committed certificate (verdicts and key numbers
within tolerance); the shipped certified design loses its verdict when its region is scaled."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from stmpc_verify.core.certificate import certificate_verdict, load_certificate
from stmpc_verify.core.scenario import load_scenario
from tests.paths import ROOT

COMMITTED = ROOT / "certificates"
GOLDEN = ROOT / "tests" / "data" / "certify-golden.json"


def run_cli(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # the console script's entry point (``python -m stmpc_verify.cli.app`` would register the
    # plugin subcommands on a second copy of the module)
    code = "import sys; from stmpc_verify.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _write_scenario(tmp_path: Path, **updates) -> Path:
    data = load_scenario("paper-case1").to_data()
    for path, value in updates.items():
        node = data
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    p = tmp_path / "bad.toml"
    p.write_text(tomli_w.dumps(data))
    return p


@pytest.mark.parametrize("path, value, field", [
    ("weights.Q", [1.0, 2.0], "weights.Q"),
    ("terminal.alpha", 1.5, "terminal.alpha"),
    ("disturbance.eta", -1.0, "disturbance.eta"),
])
def test_certify_bad_scenario_exits_2_naming_the_field(tmp_path, path, value, field):
    res = run_cli("certify", str(_write_scenario(tmp_path, **{path: value})), "--out",
                  str(tmp_path / "out"), "--quiet")
    assert res.returncode == 2, res.stderr
    assert field in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def test_certify_bad_seed_and_unknown_scenario(tmp_path):
    res = run_cli("certify", "paper-case1", "--seed", "-3", "--out", str(tmp_path))
    assert res.returncode == 2 and "--seed" in res.stderr
    res = run_cli("certify", "no-such-case", "--out", str(tmp_path))
    assert res.returncode == 2 and "scenario" in res.stderr


def test_bad_worker_counts_exit_2(tmp_path, capsys, monkeypatch):
    """``--workers 0`` and a bad ``$STMPC_VERIFY_WORKERS`` are bad input, named in one line,
    before any work."""
    res = run_cli("certify", "paper-case1", "--workers", "0", "--out", str(tmp_path))
    assert res.returncode == 2 and "--workers" in res.stderr
    res = run_cli("certify-audit", "--workers", "-1", "--certificates", str(tmp_path))
    assert res.returncode == 2 and "--workers" in res.stderr
    from stmpc_verify.cli import main

    monkeypatch.setenv("STMPC_VERIFY_WORKERS", "many")
    for argv in (["certify", "paper-case1", "--out", str(tmp_path / "o"), "--quiet"],
                 ["levers", "paper-case1", "--out", str(tmp_path / "l"), "--quiet"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "STMPC_VERIFY_WORKERS" in err[0]
    assert not (tmp_path / "o").exists() and not (tmp_path / "l").exists()


def test_report_bad_certificate_exits_2(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"schema": "stmpc-verify/certificate/1", "verdict": "perhaps"}))
    res = run_cli("report", str(p), "--out", str(tmp_path))
    assert res.returncode == 2 and "certificate" in res.stderr


@pytest.mark.skipif(not (COMMITTED / "paper-case1.json").exists(),
                    reason="committed audit not generated")
def test_report_rerenders_a_committed_certificate(tmp_path):
    res = run_cli("report", str(COMMITTED / "paper-case1.json"), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    html = (tmp_path / "paper-case1" / "index.html").read_text()
    assert "NOT-CERTIFIED" in html and "data:image/png;base64," in html


@pytest.mark.skipif(not (COMMITTED / "paper-case1.json").exists(),
                    reason="committed audit not generated")
def test_certify_paper_case1_matches_the_committed_certificate(tmp_path):
    res = run_cli("certify", "paper-case1", "--out", str(tmp_path), "--quiet")
    assert res.returncode == 1, res.stderr            # not certified
    new = load_certificate(tmp_path / "paper-case1.json")
    old = load_certificate(COMMITTED / "paper-case1.json")
    assert (tmp_path / "paper-case1" / "index.md").exists()
    assert (tmp_path / "paper-case1" / "index.html").exists()
    assert new.verdict == old.verdict
    assert new.scenario_sha256 == old.scenario_sha256
    assert {c.id: c.verdict for c in new.checks} == {c.id: c.verdict for c in old.checks}
    golden = json.loads(GOLDEN.read_text())["paper-case1"]
    for cid, ref in golden["checks"].items():
        c = new.check(cid)
        assert c.verdict == ref["verdict"], cid
        want = old.check(cid).value if ref["value"] == "committed" else ref["value"]
        if want is not None:
            assert c.value == pytest.approx(want, rel=ref["rtol"]), cid

    def get(q: dict, key: str):  # noqa: ANN202
        for k in key.split("."):
            q = q[k]
        return q

    for key, ref in golden["quantities"].items():
        want = get(old.quantities, key) if ref["value"] == "committed" else ref["value"]
        assert get(new.quantities, key) == pytest.approx(want, rel=ref["rtol"]), key


def _certified() -> Path | None:
    for p in sorted(COMMITTED.glob("*.json")):
        if json.loads(p.read_text())["verdict"] == "certified":
            return p
    return None


def test_the_audit_ships_a_certified_design() -> None:
    assert _certified() is not None, "no committed certificate has verdict 'certified'"


def test_scaling_the_certified_region_flips_the_verdict():
    if _certified() is None:
        pytest.fail("no committed certified design")
    from stmpc_verify.core.design import Design
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import scenario_from_data
    from stmpc_verify.offline.conditions import lyapunov_region
    from stmpc_verify.offline.terminal import assumption2_evidence

    cert = load_certificate(_certified())
    assert certificate_verdict(cert.checks, cert.quantities["design"]["bound"])[0] \
        == "certified"
    design = Design.from_data(cert.quantities["design"])
    problem = build(scenario_from_data(cert.scenario))
    flipped = None
    for k in (2.0, 4.0, 8.0, 16.0, 32.0, 64.0):
        r = k * design.r
        ev = assumption2_evidence(problem, design.P, design.K, design.frame, r,
                                  seed=cert.seed, levels=("sampled", "worst-case-search"))
        a2 = lyapunov_region(r=r, evidence=ev)
        checks = [a2 if c.id == "A2.region" else c for c in cert.checks]
        if certificate_verdict(checks, design.bound)[0] == "not-certified":
            flipped = k
            break
    assert flipped is not None, "scaling r by 64 never violated Assumption 2"


@pytest.mark.slow
def test_certify_the_certified_design_exits_0(tmp_path):
    p = _certified()
    if p is None:
        pytest.skip("no committed certified design")
    cert = load_certificate(p)
    sc = tmp_path / "certified.toml"
    sc.write_text(tomli_w.dumps(cert.scenario))
    assert tomllib.loads(sc.read_text())["name"] == cert.name
    res = run_cli("certify", str(sc), "--out", str(tmp_path), "--quiet", timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    new = load_certificate(tmp_path / f"{cert.name}.json")
    assert new.verdict == "certified"
    assert np.allclose(new.quantities["P"], cert.quantities["P"], rtol=1e-6)
