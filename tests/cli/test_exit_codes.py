"""Exit codes a script can trust (issue 11): 2 for bad input (empty, binary, non-UTF-8, huge
eta), 3 with a log file for an internal error (never 1), and the scenario-folder import rule."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from stmpc_verify.core import bounds
from stmpc_verify.core.scenario import ETA_LIMIT, load_scenario
from tests.paths import ROOT

BOOM = '''
def boom(**params):
    raise RuntimeError("deliberate bug in a user model")
'''


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The console script in a subprocess; only the package itself on PYTHONPATH."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "stmpc_verify.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _toml(tmp_path: Path, name: str, **updates: object) -> Path:
    """paper-case1 with dotted-path updates, written unvalidated (bad values stay bad)."""
    data = load_scenario("paper-case1").to_data()
    data["name"] = name
    for path, value in updates.items():
        node = data
        *head, last = path.split(".")
        for k in head:
            node = node[k]
        node[last] = value
    p = tmp_path / f"{name}.toml"
    p.write_text(tomli_w.dumps(data))
    return p


@pytest.mark.parametrize("content, needle", [
    (b"", "is empty"),
    (b"   \n\n", "is empty"),
    (b"# only a comment\n", "is empty"),
    (b"\x7fELF\x02\x01\x01\x00\xd0\xff\xfe" * 8, "not UTF-8"),
    ("x0 = [1.0]\nname = 'caf\u00e9'\n".encode("latin-1"), "not UTF-8"),
])
def test_unreadable_scenario_is_bad_input(tmp_path: Path, content: bytes, needle: str) -> None:
    p = tmp_path / "s.toml"
    p.write_bytes(content)
    res = run("certify", str(p), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_huge_eta_rejected_with_the_limit(tmp_path: Path) -> None:
    p = _toml(tmp_path, "huge", **{"disturbance.eta": 1e308})
    res = run("certify", str(p), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "disturbance.eta" in res.stderr and "1e+06" in res.stderr
    assert "Traceback" not in res.stderr
    res = run("simulate", "paper-case1", "--eta", "1e300", "--out", str(tmp_path / "s"),
              cwd=tmp_path)
    assert res.returncode == 2 and "--eta" in res.stderr


def test_eta_at_the_limit_is_handled_by_the_closed_forms() -> None:
    """The accepted range is safe: at ETA_LIMIT Lemma 2 as printed is finite and positive
    (it overflowed at 1e308), so an accepted scenario cannot crash the closed forms."""
    sc = load_scenario("paper-case1").with_updates({"disturbance.eta": ETA_LIMIT})
    assert sc.disturbance.eta == ETA_LIMIT
    dm = bounds.delta_min_paper(0.2, 0.16, 1.86, ETA_LIMIT, 50.0, 0.7)
    assert math.isfinite(dm) and dm > 0
    with pytest.raises(OverflowError):  # the reason for the limit (broken variant)
        bounds.delta_min_paper(0.2, 0.16, 1.86, 1e308, 50.0, 0.7)


def test_internal_error_exits_3_with_a_log(tmp_path: Path) -> None:
    (tmp_path / "proj").mkdir()
    (tmp_path / "proj" / "boom_model.py").write_text(BOOM)
    p = _toml(tmp_path / "proj", "boom", **{"model.factory": "boom_model:boom"})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    loud = run("certify", str(p), "--out", str(tmp_path / "loud"), cwd=elsewhere)
    assert loud.returncode == 3 and "[certify] problem" in loud.stderr and "FAILED" in loud.stderr
    res = run("certify", str(p), "--out", str(out), "--quiet", cwd=elsewhere)   # --quiet
    assert res.returncode == 3, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "internal error" in lines[0] and "RuntimeError" in lines[0]
    log = Path(lines[0].rsplit("traceback in ", 1)[1].rstrip(")"))
    assert log.parent == out and log.is_file()
    text = log.read_text()
    assert "Traceback" in text and "deliberate bug in a user model" in text


def test_user_model_next_to_the_scenario_is_importable(tmp_path: Path) -> None:
    """Found in the scenario's folder without PYTHONPATH; the broken variant (the module in
    another folder) is bad input naming model.factory."""
    src = (ROOT / "tests" / "data" / "regulation")
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "vdp_model.py").write_text((src / "vdp_model.py").read_text())
    (proj / "vdp.toml").write_text((src / "vdp-regulation.toml").read_text())
    res = run("show", str(proj / "vdp.toml"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (proj / "vdp_model.py").rename(tmp_path / "vdp_model_moved.py")
    res = run("show", str(proj / "vdp.toml"), cwd=proj.parent)
    assert res.returncode == 2 and "model.factory" in res.stderr
    assert "cannot import module 'vdp_model'" in res.stderr


def test_binary_certificate_is_bad_input(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xd0\xff" * 4)
    for args in (("report", str(p)), ("simulate", "paper-case1", "--certificate", str(p))):
        res = run(*args, "--out", str(tmp_path / "o"), cwd=tmp_path)
        assert res.returncode == 2 and "certificate" in res.stderr and "UTF-8" in res.stderr


@pytest.mark.parametrize("path, value, field, needle", [
    ("weights.Q", [1e308] * 6, "weights.Q[0]", "exceeds the accepted magnitude"),
    ("x0", [1e300] * 6, "x0[0]", "exceeds the accepted magnitude"),
    ("horizon.T", 1e9, "horizon.T", "at most 10000"),
    ("simulation.duration", 1e12, "simulation.duration", "would not fit in memory"),
    ("weights.Q", [[1.0, 2.0], [3.0]], "weights.Q", "rows of different lengths"),
    ("model.params", {"m": -5.0}, "model.params.m", "must be > 0"),
])
def test_huge_or_malformed_numbers_are_bad_input(tmp_path: Path, path: str, value: object,
                                                 field: str, needle: str) -> None:
    """Each of these crashed (OverflowError, MemoryError, ValueError: exit 1 or 3) or ran
    with a negative mass; now one line naming the field, exit 2."""
    p = _toml(tmp_path, "bad", **{path: value})
    res = run("certify", str(p), "--quiet", "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith(f"stmpc-verify: error: {field}: ") and needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
