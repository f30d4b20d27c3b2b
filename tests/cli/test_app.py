"""Small things a newcomer sees first (issue 24): ``--help`` never splits a word (a path or an
option with hyphens stays whole), and ``show`` prints each value as stored, explaining a long
one that binary floating point made when deriving it."""

from __future__ import annotations

import argparse
import re

import pytest

from stmpc_verify.cli import app


def _help_texts(parser: argparse.ArgumentParser) -> dict[str, tuple[str, list[str]]]:
    """``command -> (formatted help, the words of every help string)``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = {}
    for name, p in sub.choices.items():
        words = [w for a in p._actions if a.help and a.help != argparse.SUPPRESS
                 for w in (a.help % {"default": a.default, "prog": p.prog}
                           if "%(" in a.help else a.help).split()]
        out[name] = (p.format_help(), words)
    return out


def _split_words(parser: argparse.ArgumentParser) -> list[str]:
    bad = []
    for name, (text, words) in _help_texts(parser).items():
        flat = re.sub(r"\s+", " ", text)
        tokens = set(flat.split(" "))
        bad += [f"{name}: {w}" for w in words if w not in tokens]
    return bad


def test_help_never_splits_a_word(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "80")
    parser = app.build_parser()
    assert _split_words(parser) == []
    assert "stmpc-verify-out/tune-<scenario>)" in _help_texts(parser)["tune"][0]


def test_argparse_default_formatter_splits_words(monkeypatch: pytest.MonkeyPatch) -> None:
    """Broken variant: argparse's own formatter breaks at hyphens, and the test above fails."""
    monkeypatch.setenv("COLUMNS", "80")
    monkeypatch.setattr(app, "HelpFormatter", argparse.HelpFormatter)
    assert any(w.startswith("tune:") for w in _split_words(app.build_parser()))


def test_show_prints_the_stored_alpha_and_says_why(capsys: pytest.CaptureFixture[str]) -> None:
    from stmpc_verify.core.scenario import load_scenario

    assert load_scenario("paper-case1").terminal.alpha == 0.16 / 0.2 == 0.7999999999999999
    assert app.main(["show", "paper-case1"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("alpha = "))
    assert line.startswith("alpha = 0.7999999999999999  # stored as computed")
    assert "alpha = 0.8 in the file would store 0.8" in line
    assert "\nr = 0.2\n" in out and "\nd = 0.16\n" in out         # given values: no comment
    import tomllib

    assert tomllib.loads(out)["terminal"]["alpha"] == 0.7999999999999999   # still valid TOML
