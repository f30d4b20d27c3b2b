"""End-to-end: ``stmpc-verify simulate`` / ``compare`` in a subprocess (short runs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

#: The console script's entry point, run by this interpreter.
ENTRY = "import sys; from stmpc_verify.cli import main; sys.exit(main())"
FAST = ["--set", "lipschitz.use=paper"]  # the paper's l_f: skips the sound Lipschitz search


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", ENTRY, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def test_simulate_writes_log_summary_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = cli("simulate", "paper-case1", "--controller", "periodic", "--duration", "0.5",
            "--seed", "2", "--out", str(out), *FAST, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["controller"] == "periodic" and s["seed"] == 2
    assert s["ocp_solves"] == 5
    with np.load(out / "log.npz", allow_pickle=False) as z:
        assert int(z["trigger"].sum()) == 5 and z["t"].size == 51
    assert (out / "log.csv").read_text().startswith("t,x_x,x_y,")
    for f in ("path", "states", "errors", "inputs", "intervals", "samples"):
        assert (out / f"{f}.png").stat().st_size > 1000
    assert "5 OCP solves" in p.stdout


def test_compare_writes_json_markdown_figure(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    p = cli("compare", "paper-case1", "--duration", "0.3", "--out", str(out), *FAST,
            cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    data = json.loads((out / "compare.json").read_text())
    assert list(data["controllers"]) == ["stmpc", "bound-stmpc", "periodic", "tube"]
    assert data["controllers"]["periodic"]["ocp_solves"] == 3
    assert data["paper_table2"] == {"stmpc": 30, "bound-stmpc": 74, "periodic": 180,
                                    "tube": 180}
    t2 = data["table2"]["periodic"]
    assert t2 == {"paper": 180, "solves_before_Xr": data["controllers"]["periodic"][
        "solves_before_Xr"], "ocp_solves": 3, "match_solves_before_Xr": False,
        "match_ocp_solves": False}
    md = (out / "compare.md").read_text()
    assert "Table 2" in md and "| `tube` |" in md
    assert (out / "paths.png").stat().st_size > 1000


@pytest.mark.parametrize("args,needle", [
    (["simulate", "paper-case1", "--duration", "-1"], "duration"),
    (["simulate", "paper-case1", "--eta", "nan"], "eta"),
    (["simulate", "paper-case1", "--controller", "pid"], "unknown controller"),
    (["simulate", "no-such-scenario"], "no-such-scenario"),
    (["simulate", "paper-case1", "--set", "disturbance.eta=-1"], "disturbance.eta"),
    (["compare", "paper-case1", "--duration", "0"], "duration"),
])
def test_bad_input_exits_2(tmp_path: Path, args: list[str], needle: str) -> None:
    p = cli(*args, "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert needle in p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "x").exists()


def test_certificate_must_exist(tmp_path: Path) -> None:
    p = cli("simulate", "paper-case1", "--certificate", str(tmp_path / "none.json"),
            "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert p.returncode == 2 and "certificate" in p.stderr


VERSIONS = {k: "test" for k in ("stmpc-verify", "python", "numpy", "scipy", "casadi")}


def _write_certificate(path: Path) -> None:
    """A minimal schema-valid certificate for paper-case1 carrying a test design (L = 1.86,
    L_source 'test'), so the run can only show these values if it read the file."""
    from stmpc_verify import load_problem
    from stmpc_verify.core.certificate import Certificate, inconclusive_check
    from tests.runtime.controllers.test_controllers import lqr_reference_design

    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    chk = inconclusive_check(id="note.toolkit", condition="note", form="toolkit", title="test",
                             equation="-", formula="-", sense=">=", method="test",
                             reason="test certificate")
    dd = des.to_data()
    quantities = {
        "P": dd["P"], "K": dd["K"], "r": dd["r"], "alpha": dd["alpha"], "d": dd["d"],
        "eta": dd["eta"], "T": dd["T"], "eta_max": None,
        "lipschitz": {"l2": {}, "LP": {}, "mu": {}, "used": {"value": 1.86, "source": "test"}},
        "delta_min": {f: {"value": None, "capped": None}
                      for f in ("paper-literal", "gronwall", "paper-linexp")},
        "design": dd}
    cert = Certificate(name="test", verdict="inconclusive", scenario=pb.scenario.to_data(),
                       scenario_sha256=pb.scenario.sha256(), versions=VERSIONS, solver_settings={},
                       seed=0, timings={}, quantities=quantities, checks=[chk])
    path.write_text(cert.to_json())


def test_design_from_certificate(tmp_path: Path) -> None:
    cert = tmp_path / "cert.json"
    _write_certificate(cert)
    out = tmp_path / "run"
    p = cli("simulate", "paper-case1", "--certificate", str(cert), "--duration", "0.2",
            "--no-figures", "--out", str(out), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["design"]["L"] == 1.86 and s["design"]["L_source"] == "test"
    # the same certificate for another resolved scenario is refused
    p = cli("simulate", "paper-case1", "--certificate", str(cert), "--set",
            "disturbance.eta=0.004", "--out", str(tmp_path / "y"), cwd=tmp_path)
    assert p.returncode == 2 and "issued for scenario" in p.stderr
