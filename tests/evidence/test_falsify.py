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


def _toy():  # noqa: ANN202
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.design import design_from_scenario

    sc = load_scenario(TOY)
    pb = build(sc)
    return sc, design_from_scenario(pb)


def test_unshrunk_search_finds_the_same_replayed_violation() -> None:
    """``shrink=False`` (the eta search's probes) keeps hypothesis's first violating example:
    the same properties are refuted as with shrinking, and the kept example violates."""
    from stmpc_verify.evidence.falsify import falsify

    sc, des = _toy()
    kw = dict(eta=0.5, budget=3, seed=4, jobs=1, duration=1.0, properties=("P2r",),
              method="random")
    shrunk = falsify(sc, des, shrink=True, **kw)
    first = falsify(sc, des, shrink=False, **kw)
    assert [s.prop for s in shrunk.counterexamples] == ["P2r"]
    assert [s.prop for s in first.counterexamples] == ["P2r"]
    found = first.searches["P2r"].found
    assert found["excess"] > found["tolerance"]


def test_eta_search_probes_do_not_shrink(monkeypatch: pytest.MonkeyPatch) -> None:
    import stmpc_verify.evidence.falsify as fz

    sc, des = _toy()
    seen: list[bool] = []

    def fake(scenario, design, **kw):  # noqa: ANN001,ANN003,ANN202
        seen.append(kw["shrink"])
        s = fz.Search("P2", examples=1, best=1.0 if kw["eta"] > 0.1 else -1.0, seed=0)
        if kw["eta"] > 0.1:
            s.found = {"method": "random", "detail": "x"}
        return fz.FalsifyResult(kw["eta"], {"P2": s}, "random")

    monkeypatch.setattr(fz, "falsify", fake)
    es = fz.eta_search(sc, des, eta_hi=1.0, budget=1, seed=0, jobs=1, iterations=3,
                       properties=("P2",), method="random")
    assert seen and not any(seen)
    assert 0.1 < es["eta_falsified"] <= 1.0
