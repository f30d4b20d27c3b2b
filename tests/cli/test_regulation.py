"""A regulation problem with a textbook user model next to its scenario, end to end (issue 11):
certify without --out writes the untracked working folder (never certificates/), shows one
progress line per stage on a non-terminal stderr, and the report speaks in the model's own
state names and units."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import html5lib

from tests.paths import ROOT

SRC = ROOT / "tests" / "data" / "regulation"
STAGES = ("problem", "terminal", "lipschitz", "frame", "region", "h5", "theorem1",
          "closed-forms")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stmpc_verify.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_regulation_certify_default_folder_progress_and_units(tmp_path: Path) -> None:
    proj = tmp_path / "proj"
    shutil.copytree(SRC, proj)
    work = tmp_path / "work"
    work.mkdir()
    res = run("certify", str(proj / "vdp-regulation.toml"), cwd=work)
    assert res.returncode in (0, 1), res.stderr
    # one plain line per stage with its time (stderr is a pipe here, not a terminal)
    lines = res.stderr.strip().splitlines()
    assert [ln.split()[1] for ln in lines] == list(STAGES), res.stderr
    assert all(re.match(r"\[certify\] \S+\s+\d+\.\d s  ", ln) for ln in lines)
    out = work / "stmpc-verify-out"
    assert sorted(p.name for p in work.iterdir()) == ["stmpc-verify-out"]
    data = json.loads((out / "vdp-regulation.json").read_text())
    assert data["verdict"] == ("certified" if res.returncode == 0 else "not-certified")
    assert data["scenario"]["trajectory"]["kind"] == "constant"
    q = data["quantities"]
    assert q["state_units"] == ["-", "-"] and q["input_names"] == ["u"]
    md = (out / "vdp-regulation" / "index.md").read_text()
    html5lib.HTMLParser(strict=True).parse((out / "vdp-regulation" / "index.html").read_text())
    assert "States: `x1` (-), `x2` (-)." in md
    assert " m)" not in md and "(m)" not in md
    assert "P convention (terminal design 'lqr')" in md
    if q["r"] != 0.2:   # the computed LQR region replaces the file's r = 0.2: both values shown
        assert "the radius given in the file, r = 0.2, was replaced by the computed" in md

    # --quiet: tests/cli/test_exit_codes.py (one stderr line where the stage line would be)


def test_regulation_simulate_metrics_in_the_models_units(tmp_path: Path) -> None:
    proj = tmp_path / "proj"
    shutil.copytree(SRC, proj)
    res = run("simulate", str(proj / "vdp-regulation.toml"), "--no-figures", "--out",
              str(tmp_path / "sim"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert re.fullmatch(r"\[simulate\] stmpc\s+\d+\.\d s  500 plant steps\n", res.stderr)
    assert " m," not in res.stdout and "RMSE of ||(e_x1, e_x2)||" in res.stdout
    tr = json.loads((tmp_path / "sim" / "summary.json").read_text())["tracking"]
    assert tr["position_states"] == ["x1", "x2"] and tr["position_unit"] == "-"
    per = {p["name"]: p for p in tr["per_state"]}
    assert set(per) == {"x1", "x2"} and per["x1"]["unit"] == "-"
    # the stable key is the norm of the two per-state errors (same samples, same grid)
    assert abs(tr["position_rmse"] ** 2 - per["x1"]["rmse"] ** 2 - per["x2"]["rmse"] ** 2) \
        < 1e-9 * max(1.0, tr["position_rmse"] ** 2)
