"""``stmpc-verify tune`` end to end through the console entry point (issue 10 tests)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from stmpc_verify import cli
from stmpc_verify.core.scenario import load_scenario
from tests.cli.test_bad_input import ROOT, run_cli

TOY = "tests/data/toy-tune.toml"


def _trials(db: Path) -> dict[int, tuple[str, dict]]:
    """Finished trials in the optuna storage: number -> (state, params), read with sqlite3."""
    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT trial_id, number, state FROM trials").fetchall()
        out = {}
        for tid, num, state in rows:
            ps = con.execute("SELECT param_name, param_value FROM trial_params "
                             "WHERE trial_id = ?", (tid,)).fetchall()
            out[num] = (state, dict(ps))
        return out
    finally:
        con.close()


def _n_complete(db: Path) -> int:
    try:
        return sum(s == "COMPLETE" for s, _ in _trials(db).values()) if db.exists() else 0
    except sqlite3.OperationalError:  # the storage is still being created
        return 0


def test_killed_tune_resumes_keeping_every_trial_and_best_certifies(tmp_path: Path) -> None:
    """SIGKILL a run after its first finished trial, resume it; then the best design's
    ``best.toml`` is certified by a separate ``certify`` process, keeps the user's x0 and
    eta, and is no worse than the user's own design (trial 0)."""
    out = tmp_path / "r"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "stmpc_verify.cli", "tune", TOY, "--budget", "8", "--jobs",
           "1", "--seed", "1", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            if _n_complete(out / "study.db"):
                break
            time.sleep(0.2)
        else:
            pytest.fail("no finished trial within 120 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    before = {n: p for n, (s, p) in _trials(out / "study.db").items() if s == "COMPLETE"}
    assert 1 <= len(before) < 8
    assert not (out / "pareto.json").exists()  # the killed run wrote no result
    # resumed on two local worker processes
    res = run_cli("tune", TOY, "--budget", str(len(before) + 2), "--jobs", "2", "--out",
                  str(out), "--resume", "--seed", "1")
    assert res.returncode == 0, res.stdout + res.stderr
    after = {n: p for n, (s, p) in _trials(out / "study.db").items() if s == "COMPLETE"}
    assert all(after.get(n) == p for n, p in before.items())  # kept, unchanged
    assert len(after) == len(before) + 2
    data = json.loads((out / "pareto.json").read_text())
    assert {t["number"] for t in data["trials"]} == set(after)
    assert data["executor"] == "local" and data["workers"] == 2
    for name in ("best.toml", "best.json", "pareto.md", "pareto.png"):
        assert (out / name).exists(), name
    # a separate certify process on best.toml says certified
    cres = run_cli("certify", str(out / "best.toml"), "--out", str(tmp_path / "c"), "--quiet")
    assert cres.returncode == 0, cres.stdout + cres.stderr
    cert = json.loads(next((tmp_path / "c").glob("*.json")).read_text())
    assert cert["verdict"] == "certified"
    best = tomllib.loads((out / "best.toml").read_text())
    user = tomllib.loads((ROOT / TOY).read_text())
    assert best["x0"] == user["x0"]
    assert best["disturbance"]["eta"] == user["disturbance"]["eta"]
    start = [t for t in data["trials"] if t["start"]]
    assert len(start) == 1 and start[0]["number"] == 0
    chosen = next(t for t in data["trials"] if t["number"] == data["best"])
    assert chosen["feasible"] and chosen["number"] in data["pareto"]
    if start[0]["feasible"]:  # no worse than the user's own design in the primary objective
        s, b = start[0]["objectives"], chosen["objectives"]
        assert (b["ocp_solves"], b["position_rmse"]) <= (s["ocp_solves"], s["position_rmse"])
    assert data["opened_user_fields"] == {}
    assert data["stage_seconds_median"]["certify.terminal"] > 0


def _main(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, list[str]]:
    code = cli.main(list(args))
    err = capsys.readouterr().err
    return code, [ln for ln in err.splitlines() if ln.strip()]


@pytest.mark.parametrize("args, field", [
    (["--budget", "0"], "--budget"),
    (["--dask-scheduler", "tcp://127.0.0.1:9"], "--dask-scheduler"),
    (["--resume"], "--resume"),
])
def test_bad_options_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                         args: list[str], field: str) -> None:
    code, lines = _main(capsys, "tune", TOY, "--out", str(tmp_path / "x"), "--quiet", *args)
    assert code == 2
    assert len(lines) == 1 and lines[0].startswith(f"stmpc-verify: error: {field}:"), lines


@pytest.mark.parametrize("table, field", [
    ('designs = []', "tune.designs"),
    ('alpha = [0.99, 0.9]', "tune.alpha"),
    ('R_scale = [1.0, 1.0]\nT_periods = [1, 1]\nalpha = [0.99, 0.99]\ndesigns = ["lqr"]\n'
     'bounds = ["gronwall"]', "tune"),
])
def test_empty_or_contradictory_space_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture,
                                            table: str, field: str) -> None:
    text = (ROOT / TOY).read_text().split("[tune]")[0] + "[tune]\n" + table + "\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, lines = _main(capsys, "tune", str(path), "--out", str(tmp_path / "x"))
    assert code == 2
    assert len(lines) == 1 and lines[0].startswith(f"stmpc-verify: error: {field}:"), lines
    assert not (tmp_path / "x" / "study.db").exists()


@pytest.mark.slow
def test_tune_builtin_scenario_best_certifies(tmp_path: Path) -> None:
    """The built-in certified design paper-case1-tuned: a 2-trial tune keeps its x0 and
    returns a best.toml that a separate certify process certifies."""
    out = tmp_path / "b"
    res = run_cli("tune", "paper-case1-tuned", "--budget", "2", "--jobs", "1", "--out",
                  str(out), "--quiet")
    assert res.returncode == 0, res.stdout + res.stderr
    cres = run_cli("certify", str(out / "best.toml"), "--out", str(tmp_path / "c"), "--quiet")
    assert cres.returncode == 0, cres.stdout + cres.stderr
    best = tomllib.loads((out / "best.toml").read_text())
    assert best["x0"] == load_scenario("paper-case1-tuned").x0


def test_maximise_eta_declares_half_eta_max_and_certifies(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "e"
    code = cli.main(["tune", TOY, "--maximise-eta", "--budget", "1", "--jobs", "1", "--out",
                     str(out), "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 0, stdout
    data = json.loads((out / "pareto.json").read_text())
    best = next(t for t in data["trials"] if t["number"] == data["best"])
    sc = tomllib.loads((out / "best.toml").read_text())
    assert sc["disturbance"]["eta"] == pytest.approx(0.5 * best["eta_max"], rel=1e-12)
    assert sc["assumptions"]["disturbance.eta"].startswith("OPENED")
    assert sc["x0"] == tomllib.loads((ROOT / TOY).read_text())["x0"]
    assert json.loads((out / "best.json").read_text())["verdict"] == "certified"
    assert best["start"]  # the user's own design, with its eta_max


def test_no_certified_design_exits_1_with_the_limiting_checks(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    # a Lipschitz box far too small for the initial error: lipschitz.set fails in every trial
    text = (ROOT / TOY).read_text().replace("box_halfwidth = [2.0, 2.0, 2.0, 2.0]",
                                            "box_halfwidth = [0.01, 0.01, 0.01, 0.01]")
    path = tmp_path / "tight.toml"
    path.write_text(text)
    out = tmp_path / "n"
    code = cli.main(["tune", str(path), "--budget", "1", "--jobs", "1", "--out", str(out),
                     "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 1, stdout
    assert "limiting checks:" in stdout and "lipschitz.set" in stdout
    assert not (out / "best.toml").exists()
    data = json.loads((out / "pareto.json").read_text())
    assert data["best"] is None and data["n_feasible"] == 0
    lim = {a["id"]: a for a in data["limiting"]}
    assert lim["lipschitz.set"]["trials"] == 1
    assert json.loads((out / "closest.json").read_text())["verdict"] != "certified"
