"""Subcommands ``certify``, ``report`` and ``certify-audit`` (registered with
:func:`stmpc_verify.cli.app.command`).

* ``stmpc-verify certify SCENARIO [--out DIR] [--seed N] [--quiet]`` writes
  ``DIR/<name>.json`` and ``DIR/<name>/index.md``, ``index.html`` (default DIR:
  ``stmpc-verify-out/``, an untracked working folder -- never the shipped audit); exit 0 when
  certified, 1 when not (or inconclusive), 2 on bad input, 3 on an internal error.
* ``stmpc-verify report CERT.json [--out DIR]`` renders the pages again from a certificate
  into ``DIR/<name>/`` (default ``stmpc-verify-out/``).
* ``stmpc-verify certify-audit [--certificates DIR] [--reports DIR]`` regenerates the shipped
  audit in ``certificates/`` and ``reports/``.
* ``stmpc-verify levers SCENARIO [--out DIR] [--reuse DIR] [--jobs N]`` certifies the design
  with its reach levers added one at a time (:mod:`stmpc_verify.offline.certify.levers`) and writes
  ``levers.json`` and ``levers.md`` (default ``stmpc-verify-out/levers-<name>``); exit 0 when
  the table was made, whatever the rows' verdicts.

Progress: one line per stage on stderr (a rich spinner on a terminal, plain lines with the
stage's time otherwise); ``--quiet`` silences it (:mod:`stmpc_verify.core.stages`).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from stmpc_verify.cli.app import EXIT_NOT_CERTIFIED, EXIT_OK, command
from stmpc_verify.cli.common import (
    WORK_DIR,
    check_input_dir,
    check_input_file,
    check_output_dir,
    check_output_file,
)
from stmpc_verify.core.errors import ScenarioError


def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="processes for the sound Taylor branch and bound (docs/sound-region.md "
                        "§10.5; the same result for every count when the leaf budget "
                        "terminal.sound_evals stops it; default $STMPC_VERIFY_WORKERS or 1)")


def _set_workers(args: argparse.Namespace) -> None:
    """``--workers N``: the environment variable the Taylor branch and bound reads; the
    variable itself is checked here, before any work (one line and exit 2 when bad)."""
    from stmpc_verify.offline.sound.bnb import WORKERS_ENV, default_workers

    n = getattr(args, "workers", None)
    if n is not None:
        if n < 1:
            raise ScenarioError("--workers", f"must be >= 1, got {n}")
        os.environ[WORKERS_ENV] = str(n)
    default_workers()


def _cfg_certify(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a scenario .toml")
    p.add_argument("--out", type=Path, default=None,
                   help="write DIR/<name>.json and DIR/<name>/index.{md,html} "
                        f"(default: {WORK_DIR}/, an untracked working folder)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (default: one line per stage with its time)")
    _add_workers(p)


def check_certify_outputs(out: Path, name: str) -> None:
    """``out/<name>.json`` and the report folder ``out/<name>/``, checked before the work."""
    check_output_dir(out)
    check_output_file(out / f"{name}.json")
    check_output_dir(out / name)


def _run_certify(args: argparse.Namespace) -> int:
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.certify import certify, write_outputs

    _set_workers(args)
    if args.seed is not None and args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")
    from stmpc_verify.cli.progress import progress_for

    sc = load_scenario(args.scenario)
    out = args.out if args.out is not None else WORK_DIR
    check_certify_outputs(out, sc.name)
    prog = progress_for(args.quiet, "certify")
    try:
        cert = certify(sc, seed=args.seed, progress=prog)
    finally:
        prog.close()
    path, pages = write_outputs(cert, out, out)
    print(f"{cert.name}: {cert.verdict}")
    for line in summary_lines(cert):
        print(line)
    print(f"certificate: {path}\nreport:      {pages / 'index.html'}")
    return EXIT_OK if cert.verdict == "certified" else EXIT_NOT_CERTIFIED


def summary_lines(cert) -> list[str]:  # noqa: ANN001 - a Certificate
    """What ``certify`` prints under the verdict: for a certified design ``eta`` against
    ``eta_max`` and the margin; otherwise the root causes of the failing or inconclusive
    required checks (the root's line with its amounts, its consequences indented under it)."""
    from stmpc_verify.core.certificate import required_checks
    from stmpc_verify.offline.report.hints import num
    from stmpc_verify.offline.report.roots import FIXED, root_entries

    q = cert.quantities
    lines = []
    eta, eta_max = q.get("eta"), q.get("eta_max")
    if cert.verdict == "certified" and eta is not None and eta_max is not None:
        share = f"{100 * eta / eta_max:.3g} % of eta_max" if eta_max > 0 else "n/a"
        lines.append(f"  eta = {num(eta)}, eta_max = {num(eta_max)} (units of dx/dt): margin "
                     f"eta_max - eta = {num(eta_max - eta)} (eta is {share})")
    req = set(required_checks(q.get("design", {}).get("bound", "gronwall")))
    failing = [c for c in cert.checks if c.id in req and c.verdict != "holds"]
    roots = root_entries(cert, failing, short=True)
    if roots:
        lines.append(f"  root causes ({len(roots)}):")
    for r in roots:
        lines.append(f"  - {r['line']}")
        if r["amounts"]:
            lines.append(f"      passes at ({FIXED}): {r['amounts']}")
        elif r["no_amount"]:
            lines.append(f"      {r['no_amount']}")
        if r["consequences"]:
            lines.append(f"      fail with it, through {r['quantity']}:")
            lines.extend(f"        - {c}" for c in r["consequences"])
    return lines


def _cfg_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("certificate", type=Path, help="a certificate .json")
    p.add_argument("--out", type=Path, default=None,
                   help=f"write DIR/<name>/index.{{md,html}} (default: {WORK_DIR}/)")


def _run_report(args: argparse.Namespace) -> int:
    from stmpc_verify.core.certificate import load_certificate
    from stmpc_verify.offline.report import render_report

    check_input_file(args.certificate, "certificate")
    cert = load_certificate(args.certificate)
    base = check_output_dir(args.out or WORK_DIR)
    out = render_report(cert, check_output_dir(base / cert.name))
    print(f"report: {out / 'index.html'}")
    return EXIT_OK


def _cfg_audit(p: argparse.ArgumentParser) -> None:
    p.add_argument("--certificates", type=Path, default=Path("certificates"))
    p.add_argument("--reports", type=Path, default=Path("reports"))
    p.add_argument("--case", action="append", default=None,
                   help="only this paper case and its family, or one shipped scenario of it "
                        "(e.g. paper-case1-sound); repeatable; default paper-case1, paper-case2")
    p.add_argument("--quiet", action="store_true", help="no per-stage progress on stderr")
    p.add_argument("--evidence-budget", type=int, default=None,
                   help="falsifier examples per property attached to each certificate "
                        "(default 5; 0: no evidence section)")
    _add_workers(p)


def _run_audit(args: argparse.Namespace) -> int:
    from stmpc_verify.cli.progress import progress_for
    from stmpc_verify.evidence.audit import AUDIT_CASES, EVIDENCE_BUDGET, run_audit

    _set_workers(args)
    budget = EVIDENCE_BUDGET if args.evidence_budget is None else args.evidence_budget
    if budget < 0:
        raise ScenarioError("--evidence-budget", f"must be >= 0, got {budget}")
    check_output_dir(args.certificates, "--certificates")
    check_output_dir(args.reports, "--reports")
    prog = progress_for(args.quiet, "audit")
    try:
        run_audit(args.certificates, args.reports, tuple(args.case or AUDIT_CASES),
                  progress=prog, evidence_budget=budget)
    finally:
        prog.close()
    return EXIT_OK


def _cfg_levers(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a scenario .toml")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default: {WORK_DIR}/levers-<name>)")
    p.add_argument("--reuse", type=Path, default=None,
                   help="a folder of certificates (e.g. certificates/) reused for the rows "
                        "whose scenario hash they carry")
    p.add_argument("--compare", type=Path, default=None,
                   help="the design's compare.json for the closed-loop rows (used only when "
                        "its scenario hash is the design's)")
    p.add_argument("--jobs", type=int, default=1,
                   help="rows certified in parallel processes (default 1)")
    _add_workers(p)
    p.add_argument("--quiet", action="store_true", help="no line per finished row on stderr")


def _read_compare(path: Path, sha: str) -> dict:
    """A ``compare.json`` of the scenario with hash ``sha`` (else one line, exit 2)."""
    import json

    check_input_file(path, "--compare")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ScenarioError("--compare", f"cannot read {path}: {exc}") from None
    ctl = data.get("controllers") if isinstance(data, dict) else None
    if (not isinstance(ctl, dict) or not ctl
            or not all(isinstance(c, dict) and {"ocp_solves", "solves_before_Xr"} <= set(c)
                       for c in ctl.values())):
        raise ScenarioError("--compare", f"{path} is not a compare.json (no controllers with "
                            "ocp_solves and solves_before_Xr)")
    if not isinstance(data.get("scenario"), dict) or data["scenario"].get("sha256") != sha:
        raise ScenarioError("--compare", f"{path} is not a run of this scenario (its scenario "
                            "sha256 differs)")
    return data


def _run_levers(args: argparse.Namespace) -> int:
    import sys

    from stmpc_verify.core.io import atomic_write_json, atomic_write_text
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.certify.levers import lever_markdown, lever_table

    _set_workers(args)
    if args.reuse is not None:
        check_input_dir(args.reuse, "--reuse")
    sc = load_scenario(args.scenario)
    compare = None if args.compare is None else _read_compare(args.compare, sc.sha256())
    out = check_output_dir(args.out if args.out is not None else WORK_DIR / f"levers-{sc.name}")
    say = None if args.quiet else (lambda text: print(f"levers: {text}", file=sys.stderr))
    data = lever_table(sc, reuse=args.reuse, jobs=args.jobs, progress=say)
    md = lever_markdown(data, compare)
    atomic_write_json(out / "levers.json", data)
    atomic_write_text(out / "levers.md", md)
    for r in data["rows"]:
        print(f"{r['label']}: eta_max {r.get('eta_max')}, {r['verdict']}")
    print(f"-> {out}")
    return EXIT_OK


command("certify", "certify a scenario: every condition of the paper, certificate + report")(
    (_cfg_certify, _run_certify))
command("report", "render the markdown/HTML report of a certificate again")(
    (_cfg_report, _run_report))
command("certify-audit", "regenerate the shipped audit certificates and reports")(
    (_cfg_audit, _run_audit))
command("levers", "eta_max of a design with its reach levers added one at a time")(
    (_cfg_levers, _run_levers))
