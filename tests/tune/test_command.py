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


def test_small_tune_gives_a_certified_runnable_best(tmp_path: Path) -> None:
    out = tmp_path / "t"
    res = run_cli("tune", TOY, "--budget", "3", "--jobs", "1", "--seed", "1", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    for name in ("best.toml", "best.json", "pareto.json", "pareto.md", "pareto.png",
                 "study.db"):
        assert (out / name).exists(), name
    # a separate certify process on best.toml says certified
    cres = run_cli("certify", str(out / "best.toml"), "--out", str(tmp_path / "c"), "--quiet")
    assert cres.returncode == 0, cres.stdout + cres.stderr
    best = tomllib.loads((out / "best.toml").read_text())
    user = tomllib.loads((ROOT / TOY).read_text())
    assert best["x0"] == user["x0"]
    assert best["disturbance"]["eta"] == user["disturbance"]["eta"]
    cert = json.loads(next((tmp_path / "c").glob("*.json")).read_text())
    assert cert["verdict"] == "certified"
    data = json.loads((out / "pareto.json").read_text())
    start = [t for t in data["trials"] if t["start"]]
    assert len(start) == 1 and start[0]["number"] == 0
    chosen = next(t for t in data["trials"] if t["number"] == data["best"])
    assert chosen["feasible"] and chosen["number"] in data["pareto"]
    if start[0]["feasible"]:  # no worse than the user's own design in the primary objective
        s, b = start[0]["objectives"], chosen["objectives"]
        assert (b["ocp_solves"], b["position_rmse"]) <= (s["ocp_solves"], s["position_rmse"])
    assert data["opened_user_fields"] == {}
    assert data["stage_seconds_median"]["certify.terminal"] > 0


def test_resume_after_kill_keeps_every_finished_trial(tmp_path: Path) -> None:
    out = tmp_path / "r"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "stmpc_verify.cli", "tune", TOY, "--budget", "8", "--jobs",
           "1", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:
            if (out / "study.db").exists() and sum(
                    s == "COMPLETE" for s, _ in _trials(out / "study.db").values()) >= 2:
                break
            time.sleep(0.3)
        else:
            pytest.fail("no two finished trials within 90 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    before = {n: p for n, (s, p) in _trials(out / "study.db").items() if s == "COMPLETE"}
    assert len(before) >= 2
    res = run_cli("tune", TOY, "--budget", str(len(before) + 1), "--jobs", "1", "--out",
                  str(out), "--resume", "--quiet")
    assert res.returncode in (0, 1), res.stderr
    after = {n: p for n, (s, p) in _trials(out / "study.db").items() if s == "COMPLETE"}
    assert all(after.get(n) == p for n, p in before.items())  # kept, unchanged
    assert len(after) == len(before) + 1
    data = json.loads((out / "pareto.json").read_text())
    assert {t["number"] for t in data["trials"]} == set(after)


@pytest.mark.parametrize("args, field", [
    (["--budget", "0"], "--budget"),
    (["--dask-scheduler", "tcp://127.0.0.1:9"], "--dask-scheduler"),
    (["--resume"], "--resume"),
])
def test_bad_options_exit_2_with_one_line(tmp_path: Path, args: list[str], field: str) -> None:
    res = run_cli("tune", TOY, "--out", str(tmp_path / "x"), *args)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and "Warning" not in ln]
    assert len(lines) == 1 and lines[0].startswith(f"stmpc-verify: error: {field}:"), lines


@pytest.mark.parametrize("table, field", [
    ('designs = []', "tune.designs"),
    ('alpha = [0.99, 0.9]', "tune.alpha"),
    ('R_scale = [1.0, 1.0]\nT_periods = [1, 1]\nalpha = [0.99, 0.99]\ndesigns = ["lqr"]\n'
     'bounds = ["gronwall"]', "tune"),
])
def test_empty_or_contradictory_space_exit_2(tmp_path: Path, table: str, field: str) -> None:
    text = (ROOT / TOY).read_text().split("[tune]")[0] + "[tune]\n" + table + "\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    res = run_cli("tune", str(path), "--out", str(tmp_path / "x"))
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"stmpc-verify: error: {field}:"), lines
    assert not (tmp_path / "x" / "study.db").exists()
