"""Subcommands ``certify``, ``report`` and ``certify-audit`` (registered with
:func:`stmpc_verify.cli.command`).

* ``stmpc-verify certify SCENARIO [--out DIR] [--seed N]`` writes ``DIR/<name>.json`` and
  ``DIR/<name>/index.md``, ``index.html`` (default: ``certificates/<name>.json`` and
  ``reports/<name>/``); exit 0 when certified, 1 when not (or inconclusive), 2 on bad input.
* ``stmpc-verify report CERT.json [--out DIR]`` renders the pages again from a certificate
  (default ``reports/<name>/``; with ``--out``, ``DIR/<name>/``).
* ``stmpc-verify certify-audit [--certificates DIR] [--reports DIR]`` regenerates the shipped
  audit (paper cases with the paper's P, with computed ingredients, and at half eta_max).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .cli import EXIT_NOT_CERTIFIED, EXIT_OK, command
from .errors import ScenarioError


def stage_printer(quiet: bool = False):  # noqa: ANN201 - returns the certify progress callback
    """The progress display of ``certify``: a rich spinner per stage when stderr is a terminal
    (a "done" line for stages over 1 s); nothing with ``quiet`` or without a terminal."""
    if quiet:
        return None
    from rich.console import Console

    console = Console(stderr=True)
    if not console.is_terminal:
        return None
    status: dict[str, object] = {}

    def progress(stage: str, text: str, seconds: float | None) -> None:
        if seconds is None:
            status["s"] = console.status(f"[bold]{stage}[/]: {text}", spinner="dots")
            status["s"].__enter__()  # type: ignore[attr-defined]
            return
        s = status.pop("s", None)
        if s is not None:
            s.__exit__(None, None, None)  # type: ignore[attr-defined]
        if seconds > 1.0:
            console.print(f"  [green]done[/] {stage:<13} {seconds:6.1f} s  {text}")

    return progress


def _cfg_certify(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a scenario .toml")
    p.add_argument("--out", type=Path, default=None,
                   help="write DIR/<name>.json and DIR/<name>/index.{md,html} "
                        "(default: certificates/ and reports/)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _run_certify(args: argparse.Namespace) -> int:
    from .certify import certify, write_outputs

    if args.seed is not None and args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")
    cert = certify(args.scenario, seed=args.seed, progress=stage_printer(args.quiet))
    json_dir = args.out if args.out is not None else Path("certificates")
    rep_dir = args.out if args.out is not None else Path("reports")
    path, pages = write_outputs(cert, json_dir, rep_dir)
    print(f"{cert.name}: {cert.verdict}")
    for r in cert.verdict_reasons:
        print(f"  - {r}")
    print(f"certificate: {path}\nreport:      {pages / 'index.html'}")
    return EXIT_OK if cert.verdict == "certified" else EXIT_NOT_CERTIFIED


def _cfg_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("certificate", type=Path, help="a certificate .json")
    p.add_argument("--out", type=Path, default=None,
                   help="write DIR/<name>/index.{md,html} (default: reports/)")


def _run_report(args: argparse.Namespace) -> int:
    from .certificate import load_certificate
    from .report import render_report

    cert = load_certificate(args.certificate)
    out = render_report(cert, (args.out or Path("reports")) / cert.name)
    print(f"report: {out / 'index.html'}")
    return EXIT_OK


def _cfg_audit(p: argparse.ArgumentParser) -> None:
    p.add_argument("--certificates", type=Path, default=Path("certificates"))
    p.add_argument("--reports", type=Path, default=Path("reports"))
    p.add_argument("--case", action="append", default=None,
                   help="only this built-in case (repeatable; default paper-case1, paper-case2)")


def _run_audit(args: argparse.Namespace) -> int:
    from .certify import AUDIT_CASES, run_audit

    run_audit(args.certificates, args.reports, tuple(args.case or AUDIT_CASES),
              progress=stage_printer())
    return EXIT_OK


command("certify", "certify a scenario: every condition of the paper, certificate + report")(
    (_cfg_certify, _run_certify))
command("report", "render the markdown/HTML report of a certificate again")(
    (_cfg_report, _run_report))
command("certify-audit", "regenerate the shipped audit certificates and reports")(
    (_cfg_audit, _run_audit))
