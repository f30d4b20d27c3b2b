"""``stmpc-verify falsify`` and ``simulate --replay`` end to end (docs/evidence.md §3)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli.test_bad_input import run_cli

TOY = "tests/data/toy-certified.toml"


@pytest.fixture(scope="module")
def found(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """Falsify the toy far above its certified eta (2e-4): counterexamples exist there."""
    out = tmp_path_factory.mktemp("fals")
    res = run_cli("falsify", TOY, "--eta", "0.5", "--budget", "3", "--duration", "1",
                  "--jobs", "1", "--seed", "4", "--properties", "P2,P2r", "--out", str(out))
    return out, res


def test_counterexample_found_and_written(found) -> None:  # noqa: ANN001
    out, res = found
    assert res.returncode == 1, res.stderr
    assert "examples" in res.stderr  # progress on stderr
    summary = json.loads((out / "falsify.json").read_text())
    assert summary["eta"] == 0.5 and summary["counterexamples"]
    assert all(set(v) >= {"examples", "seed", "counterexample"}
               for v in summary["properties"].values())
    cx = json.loads((out / summary["counterexamples"][0]).read_text())
    assert cx["schema"] == "stmpc-verify/counterexample/1"
    assert cx["excess"] > cx["tolerance"]
    assert {"scenario", "scenario_sha256", "design", "x0", "disturbance", "seed",
            "property", "t"} <= set(cx)
    assert max(abs(v) for row in cx["disturbance"]["values"] for v in row) <= 0.5 + 1e-12


def test_replay_reproduces(found) -> None:  # noqa: ANN001
    out, _ = found
    name = json.loads((out / "falsify.json").read_text())["counterexamples"][0]
    res = run_cli("simulate", TOY, "--replay", str(out / name), "--no-figures",
                  "--out", str(out / "replay"))
    assert res.returncode == 0, res.stderr
    assert "reproduced to 1e-09" in res.stdout
    assert (out / "replay" / "summary.json").exists()


def test_replay_on_another_scenario_is_bad_input(found) -> None:  # noqa: ANN001
    out, _ = found
    name = json.loads((out / "falsify.json").read_text())["counterexamples"][0]
    res = run_cli("simulate", "tests/data/toy-scenario.toml", "--replay", str(out / name))
    assert res.returncode == 2 and "replay" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("args,field", [(("--budget", "0"), "--budget"),
                                        (("--eta", "-1"), "--eta"),
                                        (("--jobs", "0"), "--jobs"),
                                        (("--properties", "P9"), "--properties"),
                                        (("--starts", "-1"), "--starts"),
                                        (("--method", "gradient"), "--method")])
def test_bad_input(args: tuple[str, ...], field: str) -> None:
    res = run_cli("falsify", TOY, *args)
    assert res.returncode == 2 and field in res.stderr and "Traceback" not in res.stderr
