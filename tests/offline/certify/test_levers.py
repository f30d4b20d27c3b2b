"""The lever table (``stmpc-verify levers``): which levers a design uses, rows that differ from
the baseline only in one lever, and the table end to end on the toy design."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stmpc_verify.cli import main
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.certify import certify
from stmpc_verify.offline.certify.levers import LEVERS, lever_rows, used_levers
from tests.paths import DATA

TOY = DATA / "toy-certified.toml"


def _toy_with_levers(tmp_path: Path) -> Path:
    """The toy design with two levers: the log-norm trigger bound and the bisected radius."""
    text = TOY.read_text().replace('name = "toy-point-certified"', 'name = "toy-levers"')
    text = text.replace('frame = "inertial"', 'frame = "inertial"\nradius_rule = "bisection"')
    path = tmp_path / "toy-levers.toml"
    path.write_text(text + '\n[trigger]\nbound = "lognorm"\n')
    return path


def _flat(data: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


@pytest.mark.parametrize("name, keys", [
    ("paper-case1", []),                       # the paper's design: no lever
    ("paper-case1-reach", ["lognorm", "radius", "sound-bounds"]),
    ("paper-case1-sound", ["lognorm", "radius", "sound-region", "sound-bounds"]),
])
def test_used_levers_of_the_shipped_designs(name: str, keys: list[str]) -> None:
    """The levers named in each scenario file's fields (trigger.bound, radius_rule,
    sound_boxes, region_evidence) are found, and no other."""
    assert [lv.key for lv in used_levers(load_scenario(name))] == keys


def test_rows_differ_from_the_baseline_in_one_lever_only() -> None:
    """Baseline: every used lever field at its default; each further row changes exactly the
    fields of its lever (plus name and assumptions) back to the design's values; the last
    row is the design itself (same scenario hash)."""
    sc = load_scenario("paper-case1-sound")
    rows = lever_rows(sc)
    assert [lv for _, lv, _ in rows] == [[], ["lognorm"], ["radius"], ["sound-region"],
                                         ["sound-bounds"],
                                         ["lognorm", "radius", "sound-region", "sound-bounds"]]
    assert rows[-1][2].sha256() == sc.sha256()
    base = _flat(rows[0][2].to_data())
    design = _flat(sc.to_data())
    fields = {lv.key: set(lv.all_fields()) for lv in LEVERS}
    # the baseline is the scenario defaults in every lever field
    assert base["trigger.bound"] == "gronwall"
    assert base["terminal.radius_rule"] == "safety"
    assert base["terminal.region_evidence"] == "worst-case-search"
    assert "lipschitz.sound_boxes" not in base and "terminal.sound_evals" not in base
    ignore = {"name"}
    for _, (key,), row in rows[1:-1]:
        got = _flat(row.to_data())
        changed = {k for k in set(got) | set(base)
                   if got.get(k) != base.get(k) and k not in ignore
                   and not k.startswith("assumptions.")}
        assert changed and changed <= fields[key], (key, changed)
        assert all(got.get(k) == design.get(k) for k in fields[key])
    # the user's problem is the design's in every row
    for _, _, row in rows:
        for k in ("x0", "disturbance.eta", "horizon.T", "terminal.alpha", "seed"):
            assert _flat(row.to_data()).get(k) == design.get(k)


def test_a_design_without_levers_is_one_row() -> None:
    sc = load_scenario("paper-case1")
    rows = lever_rows(sc)
    assert len(rows) == 1 and rows[0][2].sha256() == sc.sha256()


def test_lever_table_end_to_end_on_the_toy(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """``stmpc-verify levers`` on a toy design with two levers: exit 0, both files written, the
    rows' eta_max equal an independent certify run of the same row scenario, the log-norm
    lever changes eta_max, and the design's own certificate is reused from --reuse only
    when its scenario hash matches."""
    toy = _toy_with_levers(tmp_path)
    certs = tmp_path / "certs"
    assert main(["certify", str(toy), "--out", str(certs), "--quiet"]) == 0
    out = tmp_path / "levers"
    assert main(["levers", str(toy), "--out", str(out), "--reuse", str(certs),
                 "--quiet"]) == 0
    data = json.loads((out / "levers.json").read_text())
    md = (out / "levers.md").read_text()
    assert [r["levers"] for r in data["rows"]] == [[], ["lognorm"], ["radius"],
                                                   ["lognorm", "radius"]]
    assert "| baseline + lognorm |" in md
    assert not list(out.glob("*.tmp*"))
    rows = lever_rows(load_scenario(toy))
    for rec, (_, _, sc) in zip(data["rows"][:2], rows[:2], strict=True):
        cert = certify(sc)
        assert rec["scenario_sha256"] == sc.sha256()
        assert rec["eta_max"] == pytest.approx(cert.quantities["eta_max"], rel=1e-12)
        assert rec["source"] == "certify"
    assert data["rows"][1]["eta_max"] > 2 * data["rows"][0]["eta_max"]
    assert data["rows"][-1]["source"].startswith("reused")
    # a certificate of another scenario under the design's name is not reused
    other = json.loads((certs / "toy-levers.json").read_text())
    other["scenario_sha256"] = "0" * 64
    (certs / "toy-levers.json").write_text(json.dumps(other))
    assert main(["levers", str(toy), "--out", str(out), "--reuse", str(certs),
                 "--quiet"]) == 0
    assert json.loads((out / "levers.json").read_text())["rows"][-1]["source"] == "certify"


def test_only_the_lever_values_of_a_shared_field_count() -> None:
    """``trigger.bound`` counts as lever 1 only when it is ``lognorm`` (the paper's forms are
    the design's own choice); ``terminal.design = "chen-allgower"`` belongs to lever 3 and is
    set back to the default design in the baseline, an LQR design is not."""
    sc = load_scenario("paper-case1-reach")
    linexp = sc.with_updates({"trigger.bound": "paper-linexp"})
    assert "lognorm" not in [lv.key for lv in used_levers(linexp)]
    ca = load_scenario("paper-case1").with_updates({"terminal.design": "chen-allgower",
                                                     "terminal.kappa_shift": 0.1})
    assert [lv.key for lv in used_levers(ca)] == ["radius"]
    base = lever_rows(ca)[0][2]
    assert base.terminal.design == "sdp" and base.terminal.kappa_shift is None
    lqr = lever_rows(sc)[0][2]
    assert lqr.terminal.design == sc.terminal.design == "lqr-scheduled"


def test_scenario_errors_survive_a_process_pool() -> None:
    """A row's bad input raised in a joblib worker comes back as the same error (exit 2 in
    the CLI), not as an unpickling failure."""
    import pickle

    from stmpc_verify.core.errors import ScenarioError, SolverError

    e = pickle.loads(pickle.dumps(ScenarioError("terminal.r", "must be > 0")))
    assert isinstance(e, ScenarioError) and (e.field, e.reason) == ("terminal.r", "must be > 0")
    s = pickle.loads(pickle.dumps(SolverError("ipopt", "Infeasible", "at t0")))
    assert (s.solver, s.status, s.detail) == ("ipopt", "Infeasible", "at t0")


def test_lever_table_in_two_processes_and_an_unreadable_reuse(tmp_path: Path) -> None:
    """``--jobs 2`` gives the rows of one process; a certificate in ``--reuse`` that cannot
    be read is not reused, and the row says why."""
    toy = _toy_with_levers(tmp_path)
    certs = tmp_path / "certs"
    certs.mkdir()
    (certs / "toy-levers.json").write_text("{not json")
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["levers", str(toy), "--out", str(one), "--quiet"]) == 0
    assert main(["levers", str(toy), "--out", str(two), "--jobs", "2", "--reuse", str(certs),
                 "--quiet"]) == 0
    a = json.loads((one / "levers.json").read_text())["rows"]
    b = json.loads((two / "levers.json").read_text())["rows"]
    assert [r["eta_max"] for r in a] == [r["eta_max"] for r in b]
    assert b[-1]["source"] == "certify" and "not reused" in b[-1]["note"]
    assert "not reused" in (two / "levers.md").read_text()
    scen = json.loads((two / "levers.json").read_text())["scenarios"]
    assert set(scen) == {r["scenario"] for r in b}
    assert "set back to the default" in scen["toy-levers.baseline"]


@pytest.mark.parametrize("argv, field", [
    (["levers", "no-such-scenario"], "scenario"),
    (["levers", "paper-case1", "--jobs", "0"], "--jobs"),
    (["levers", "paper-case1", "--reuse", "/nonexistent/folder"], "--reuse"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], field: str, capsys) -> None:  # noqa: ANN001
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


@pytest.mark.parametrize("content", [
    {"scenario": {"name": "paper-case1", "sha256": "0" * 64},
     "controllers": {"stmpc": {"ocp_solves": 1, "solves_before_Xr": 1}}},
    {"scenario": {"name": "paper-case1"}},
    [1, 2],
])
def test_a_compare_file_that_is_not_this_scenarios_is_refused(content, tmp_path: Path,
                                                              capsys) -> None:  # noqa: ANN001
    """Another scenario's run, a file without controllers, or not an object: one line and
    exit 2, before any certify run and before any file is written."""
    bad = tmp_path / "compare.json"
    bad.write_text(json.dumps(content))
    out = tmp_path / "out"
    assert main(["levers", "paper-case1", "--compare", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--compare" in err[0]
    assert not out.exists()
