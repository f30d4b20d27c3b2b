"""Every path a command takes is checked before any work (issue 24): an output folder that is
a file, cannot be created or cannot be written, and an input file or folder that is missing or
of the wrong kind give one line naming the option and exit status 2 -- never exit 3 after the
computation. The work itself is replaced by a sentinel that raises: a check made after the
work (or not at all) turns the exit status into 3, which the broken variant below shows."""

from __future__ import annotations

from pathlib import Path

import pytest

from stmpc_verify.cli import common
from stmpc_verify.cli.app import main
from tests.paths import ROOT

CERT = ROOT / "certificates" / "paper-case1-reach.json"

#: (command line with {bad} for the path under test, the option named, the work to replace)
OUT_CASES = [
    (["certify", "paper-case1", "--out", "{bad}"], "--out",
     "stmpc_verify.offline.certify.certify"),
    (["report", str(CERT), "--out", "{bad}"], "--out",
     "stmpc_verify.offline.report.render_report"),
    (["certify-audit", "--certificates", "{bad}"], "--certificates",
     "stmpc_verify.evidence.audit.run_audit"),
    (["certify-audit", "--reports", "{bad}"], "--reports",
     "stmpc_verify.evidence.audit.run_audit"),
    (["levers", "paper-case1", "--out", "{bad}"], "--out",
     "stmpc_verify.offline.certify.levers.lever_table"),
    (["simulate", "paper-case1", "--out", "{bad}"], "--out",
     "stmpc_verify.cli.simulate.load_design"),
    (["compare", "paper-case1", "--out", "{bad}"], "--out",
     "stmpc_verify.cli.simulate.load_design"),
    (["falsify", "paper-case1", "--out", "{bad}"], "--out",
     "stmpc_verify.cli.common.load_design"),
    (["tune", "paper-case1", "--out", "{bad}"], "--out", "stmpc_verify.cli.tune.run_tune"),
]


def _bad_outputs(tmp: Path) -> dict[str, tuple[str, str]]:
    """``kind -> (path, expected reason)``; ``/proc`` refuses new entries even for root."""
    f = tmp / "a-file"
    f.write_text("x")
    return {"existing file": (str(f), "exists and is not a folder"),
            "under a file": (str(f / "sub"), "is a file, not a folder"),
            "cannot be created": ("/proc/stmpc-verify-out", "cannot create")}


def _no_work(monkeypatch: pytest.MonkeyPatch, target: str) -> None:
    def work(*a, **k):  # noqa: ANN002,ANN003,ANN202
        raise AssertionError("the work started before the paths were checked")

    monkeypatch.setattr(target, work)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("argv, option, target", OUT_CASES, ids=lambda v: str(v)[:40])
@pytest.mark.parametrize("kind", ["existing file", "under a file", "cannot be created"])
def test_bad_output_folder_exits_2_before_the_work(tmp_path: Path, monkeypatch, capsys,
                                                   argv, option, target, kind) -> None:  # noqa: ANN001
    path, reason = _bad_outputs(tmp_path)[kind]
    _no_work(monkeypatch, target)
    code, err = _run([a.replace("{bad}", path) for a in argv], capsys)
    assert code == 2, err
    assert len(err.splitlines()) == 1 and option in err and reason in err, err


IN_CASES = [
    (["report", "{bad}"], "certificate"),
    (["simulate", "paper-case1", "--certificate", "{bad}"], "--certificate"),
    (["simulate", "paper-case1", "--replay", "{bad}"], "--replay"),
    (["compare", "paper-case1", "--certificate", "{bad}"], "--certificate"),
    (["falsify", "paper-case1", "--certificate", "{bad}"], "--certificate"),
    (["levers", "paper-case1", "--compare", "{bad}"], "--compare"),
]


@pytest.mark.parametrize("argv, option", IN_CASES, ids=lambda v: str(v)[:40])
@pytest.mark.parametrize("kind", ["missing", "a folder"])
def test_bad_input_file_exits_2_before_the_work(tmp_path: Path, monkeypatch, capsys, argv,
                                                option, kind) -> None:  # noqa: ANN001
    path = tmp_path / "nope.json" if kind == "missing" else tmp_path
    for target in ("stmpc_verify.cli.simulate.load_design", "stmpc_verify.cli.common.load_design",
                   "stmpc_verify.offline.certify.levers.lever_table"):
        _no_work(monkeypatch, target)
    code, err = _run([a.replace("{bad}", str(path)) for a in argv], capsys)
    assert code == 2, err
    why = "does not exist" if kind == "missing" else "is a folder, not a file"
    assert len(err.splitlines()) == 1 and option in err and why in err, err


def test_reuse_must_be_a_folder(tmp_path: Path, monkeypatch, capsys) -> None:  # noqa: ANN001
    _no_work(monkeypatch, "stmpc_verify.offline.certify.levers.lever_table")
    f = tmp_path / "f"
    f.write_text("")
    for bad, why in ((f, "is not a folder"), (tmp_path / "none", "does not exist")):
        code, err = _run(["levers", "paper-case1", "--reuse", str(bad)], capsys)
        assert code == 2 and "--reuse" in err and why in err, err


def test_the_checks_accept_good_paths(tmp_path: Path) -> None:
    assert common.check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()          # nothing is created by the check
    assert common.check_output_dir(tmp_path) == tmp_path
    assert common.check_input_file(CERT, "--certificate") == CERT


def test_broken_variant_without_the_check_is_caught(tmp_path: Path, monkeypatch,
                                                    capsys) -> None:  # noqa: ANN001
    """With the output check disabled, the sentinel work runs and the command exits 3: the
    tests above would fail on such a command."""
    path, _ = _bad_outputs(tmp_path)["existing file"]
    monkeypatch.setattr("stmpc_verify.cli.simulate.check_output_dir", lambda p, *a: Path(p))
    _no_work(monkeypatch, "stmpc_verify.cli.simulate.load_design")
    code, err = _run(["simulate", "paper-case1", "--out", path], capsys)
    assert code == 3 and "the work started" in err
