"""Every bad-input case of issue 2 through the console script: one clear message naming the
field and the reason, exit status 2, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import tomli_w

from stmpc_verify.core.scenario import load_scenario
from tests.paths import ROOT


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # so tests.toy_models is importable
    return subprocess.run([sys.executable, "-m", "stmpc_verify.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _base() -> dict:
    return load_scenario("paper-case1").to_data()


def _set(data: dict, path: str, value) -> dict:  # noqa: ANN001
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


_DELETE = object()
NAN, INF = float("nan"), float("inf")

CASES = [
    ("unknown top-level key", "colour", "blue", r"colour: unknown key"),
    ("unknown nested key", "horizon.Tp", 0.7, r"horizon\.Tp: unknown key"),
    ("Q wrong shape", "weights.Q", [1.0, 2.0], r"weights\.Q: diagonal has 2 entries, expected 6"),
    ("R wrong full shape", "weights.R", [[1.0, 0.0], [0.0, 1.0]], r"weights\.R: shape"),
    ("Q not symmetric", "weights.Q", [[1.0 if i == j else (0.5 if i < j else 0.0)
                                       for j in range(6)] for i in range(6)],
     r"weights\.Q: must be symmetric"),
    ("P not PD", "weights.P", [10.0, 10.0, 1.0, 0.1, 0.1, -0.1],
     r"weights\.P: must be positive definite"),
    ("R zero", "weights.R", [0.0, 1e-4, 1e-4], r"weights\.R: must be positive definite"),
    ("NaN in Q", "weights.Q", [NAN, 1.0, 1.0, 1.0, 1.0, 1.0], r"weights\.Q.*finite"),
    ("inf eta", "disturbance.eta", INF, r"disturbance\.eta.*finite"),
    ("negative T", "horizon.T", -0.7, r"horizon\.T: .*greater than 0"),
    ("zero period", "horizon.control_period", 0.0, r"horizon\.control_period: .*greater than 0"),
    ("T not whole periods", "horizon.T", 0.75,
     r"horizon: T = 0\.75 is not a whole number of control periods"),
    ("x0 wrong length", "x0", [0.0, 0.0], r"x0: has 2 entries, expected 6"),
    ("missing user module", "model.factory", "nosuch_pkg.dyn:make",
     r"model\.factory: cannot import module 'nosuch_pkg\.dyn'"),
    ("infeasible input bound", "inputs.lower", [-1000.0, 2000.0, -1000.0],
     r"inputs\.lower: lower bound 2000\.0 >= upper bound 1000\.0"),
    ("alpha out of range", "terminal", {"r": 0.1, "d": 0.16, "design": "given"},
     r"terminal: alpha = d / r = 1\.6 must lie in"),
    ("inconsistent r, alpha, d", "terminal.r", 0.1,
     r"terminal: inconsistent: d = 0\.16 but alpha \* r = 0\.08"),
    ("missing required", "weights.Q", _DELETE, r"weights\.Q: Field required"),
    ("unknown path parameter", "trajectory.params", {"amplitude": 2.0},
     r"trajectory: unknown parameter 'amplitude'"),
    ("unsafe path expression", "trajectory", {"kind": "expr", "x": "__import__('os')",
                                              "y": "t"}, r"trajectory\.x: unsupported syntax"),
]


@pytest.mark.parametrize("label, path, value, match", CASES, ids=[c[0] for c in CASES])
def test_bad_scenario_exits_2(tmp_path: Path, label: str, path: str, value, match: str) -> None:  # noqa: ANN001
    data = _set(_base(), path, value)
    text = tomli_w.dumps(data)
    f = tmp_path / "bad.toml"
    f.write_text(text)
    assert tomllib.loads(text)  # the file itself is valid TOML
    res = run_cli("show", str(f))
    assert res.returncode == 2, res.stdout + res.stderr
    assert "Traceback" not in res.stderr
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    import re

    assert re.search(match, err), err


def test_not_a_file_or_builtin() -> None:
    res = run_cli("show", "no-such-scenario")
    assert res.returncode == 2
    assert "neither a built-in scenario" in res.stderr and "Traceback" not in res.stderr


def test_malformed_toml(tmp_path: Path) -> None:
    f = tmp_path / "broken.toml"
    f.write_text("name = [unclosed\n")
    res = run_cli("show", str(f))
    assert res.returncode == 2 and "not valid TOML" in res.stderr


def test_show_and_scenarios_succeed() -> None:
    res = run_cli("scenarios")
    assert res.returncode == 0 and "paper-case1" in res.stdout and "paper-case2" in res.stdout
    res = run_cli("show", "paper-case1", "--json")
    assert res.returncode == 0
    import json

    assert json.loads(res.stdout)["terminal"]["d"] == 0.16
    res = run_cli("show", "tests/data/toy-scenario.toml")
    assert res.returncode == 0 and 'factory = "tests.toy_models:damped_point"' in res.stdout


MODEL_CASES = [c for c in CASES if c[0] in ("Q wrong shape", "missing user module",
                                            "x0 wrong length")]


@pytest.mark.parametrize("command", [["certify", "--quiet"], ["simulate", "--duration", "0.1"],
                                     ["compare", "--duration", "0.1"]])
@pytest.mark.parametrize("label, path, value, match", MODEL_CASES,
                         ids=[c[0] for c in MODEL_CASES])
def test_model_checks_exit_2_in_every_command(tmp_path: Path, command: list[str], label: str,
                                              path: str, value, match: str) -> None:  # noqa: ANN001
    """The checks that need the model run once, when the command builds the problem: every
    command that takes a scenario reports them as bad input."""
    import re

    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(_set(_base(), path, value)))
    res = run_cli(command[0], str(f), *command[1:], "--out", str(tmp_path / "out"))
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert re.search(match, err), err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.json"))
