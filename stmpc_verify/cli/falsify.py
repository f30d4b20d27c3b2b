"""``stmpc-verify falsify`` (registered with :mod:`stmpc_verify.cli.app`; docs/evidence.md §3).

``stmpc-verify falsify SCENARIO [--certificate CERT] [--budget N] [--eta X] [--seed S]
[--jobs N] [--duration S] [--out DIR] [--eta-search] [--eta-hi X] [--properties P1,..]
[--method random|worst-case|both] [--starts N]``
searches initial states and
admissible disturbances that break P1-P5, writes ``DIR/cx-<property>-<n>.json`` per
counterexample and ``DIR/falsify.json``; progress on stderr. Exit status 0: nothing found within
the budget; 1: a counterexample was found (at ``--eta``); 2: bad input.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from stmpc_verify.cli.app import EXIT_NOT_CERTIFIED, EXIT_OK, command
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.evidence_text import number, property_line
from stmpc_verify.evidence.properties import PROPERTIES


def run_replay(args: argparse.Namespace) -> int:
    """``simulate SCENARIO --replay FILE``: re-run a counterexample and compare its excess."""
    from stmpc_verify.cli.common import (
        WORK_DIR,
        check_input_file,
        check_output_dir,
        load_run_problem,
    )
    from stmpc_verify.cli.figures import write_figures
    from stmpc_verify.core.io import atomic_write_json
    from stmpc_verify.evidence.falsify import REPLAY_TOL, replay

    check_input_file(args.replay, "--replay")
    problem = load_run_problem(args)
    out = check_output_dir(args.out or WORK_DIR / f"replay-{Path(args.replay).stem}")
    data, excess, ex = replay(args.replay, problem.scenario)
    want = float(data["excess"])
    ok = abs(excess - want) <= REPLAY_TOL
    ex.result.log.save(out)
    atomic_write_json(out / "summary.json", ex.result.summary)
    if not args.no_figures:
        write_figures(ex.result.log, ex.result.summary, problem, out)
    print(f"replay {Path(args.replay).name}: {data['property']} excess {excess:.12g} "
          f"(file: {want:.12g}, |diff| = {abs(excess - want):.3g}) -> "
          f"{'reproduced' if ok else 'NOT reproduced'} to {REPLAY_TOL:g}; "
          f"{ex.evidence.results[data['property']].detail}")
    return EXIT_OK if ok else EXIT_NOT_CERTIFIED


def _cfg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file")
    p.add_argument("--certificate", default=None, metavar="CERT",
                   help="take the design (and eta_max) from this certificate JSON")
    p.add_argument("--budget", type=int, default=50, help="examples per property (default 50)")
    p.add_argument("--eta", type=float, default=None,
                   help="plant disturbance bound (default: the design's eta)")
    p.add_argument("--seed", type=int, default=0, help="search seed (default 0)")
    p.add_argument("--jobs", type=int, default=-1, help="worker processes (default: all cores)")
    p.add_argument("--duration", type=float, default=None, help="run length (default: scenario)")
    p.add_argument("--out", default=None,
                   help="output folder (default stmpc-verify-out/falsify-<scenario>)")
    p.add_argument("--eta-search", action="store_true",
                   help="bisect on eta for the smallest eta with a counterexample")
    p.add_argument("--eta-hi", type=float, default=None,
                   help="upper end of the eta bisection (default 100 x eta)")
    p.add_argument("--properties", default=",".join(PROPERTIES),
                   help="comma-separated subset of P1,P2,P2r,P3,P4,P5 (default all)")
    p.add_argument("--method", default="both", choices=("random", "worst-case", "both"),
                   help="randomised search, CasADi worst case (P1, P2, P5), or both "
                        "(default both)")
    p.add_argument("--starts", type=int, default=3,
                   help="worst-case optimiser starts per property (default 3)")
    p.add_argument("--set", dest="updates", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field (repeatable)")


def _run(args: argparse.Namespace) -> int:
    from stmpc_verify.cli.common import (
        WORK_DIR,
        check_input_file,
        check_output_dir,
        load_design,
        load_run_problem,
    )
    from stmpc_verify.core.certificate import load_certificate
    from stmpc_verify.evidence.falsify import eta_search, falsify, operating_box, write_results

    if args.budget < 1:
        raise ScenarioError("--budget", f"must be an integer >= 1, got {args.budget}")
    if args.eta is not None and not (math.isfinite(args.eta) and args.eta >= 0):
        raise ScenarioError("--eta", f"must be a finite number >= 0, got {args.eta}")
    if args.starts < 0:
        raise ScenarioError("--starts", f"must be an integer >= 0, got {args.starts}")
    if args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")
    if args.jobs == 0:
        raise ScenarioError("--jobs", "must be a positive count or negative (joblib: -1 = all)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ScenarioError("--duration", f"must be a finite number > 0, got {args.duration}")
    if args.eta_hi is not None and not (math.isfinite(args.eta_hi) and args.eta_hi > 0):
        raise ScenarioError("--eta-hi", f"must be a finite number > 0, got {args.eta_hi}")
    props = tuple(p.strip() for p in args.properties.split(",") if p.strip())
    if not props or any(p not in PROPERTIES for p in props):
        raise ScenarioError("--properties", f"expected a comma-separated subset of "
                            f"{','.join(PROPERTIES)}, got {args.properties!r}")
    if args.certificate is not None:
        check_input_file(args.certificate, "--certificate")
    problem = load_run_problem(args)
    sc = problem.scenario
    out = check_output_dir(args.out or WORK_DIR / f"falsify-{sc.name}")
    design = load_design(problem, args.certificate)
    eta_max, box = None, None
    if args.certificate is not None:
        cert = load_certificate(args.certificate)
        eta_max, box = cert.quantities.get("eta_max"), operating_box(cert.quantities)
    res = falsify(sc, design, eta=args.eta, budget=args.budget, seed=args.seed, jobs=args.jobs,
                  duration=args.duration, properties=props, box=box, method=args.method,
                  starts=args.starts)
    extra: dict = {"design_eta": design.eta, "eta_max": eta_max, "budget": args.budget,
                   "seed": args.seed, "certificate": args.certificate, "starts": args.starts}
    if args.eta_search:
        hi = args.eta_hi if args.eta_hi is not None else 100 * max(res.eta, 1e-12)
        es = eta_search(sc, design, eta_hi=hi, budget=args.budget, seed=args.seed,
                        jobs=args.jobs, duration=args.duration, first=res, properties=props,
                        box=box, method=args.method, starts=args.starts)
        ef = es["eta_falsified"]
        es["ratio"] = (ef / eta_max) if (ef is not None and eta_max) else None
        extra["eta_search"] = es
        print(f"eta_falsified = {number(ef)}, eta_max = {number(eta_max)}, "
              f"ratio = {number(es['ratio'])}")
    summary = write_results(res, out, sc, extra)
    n = len(summary["counterexamples"])
    for p, s in summary["properties"].items():
        print(f"  {property_line(p, s)}")
    print(f"falsify {sc.name} at eta = {number(res.eta)} (units of dx/dt): {n} "
          f"counterexample(s){' ' + ', '.join(summary['counterexamples']) if n else ''} -> "
          f"{out} (falsify.json, falsify.md)")
    return EXIT_NOT_CERTIFIED if n else EXIT_OK


command("falsify", "search counterexamples to P1-P5 (counterexample files, falsify.json)")(
    (_cfg, _run))
