"""Runtime subcommands: ``simulate`` and ``compare`` (registered with :mod:`stmpc_verify.cli.app`;
``simulate --replay``: docs/evidence.md §3; figures: :mod:`stmpc_verify.cli.figures`).

``stmpc-verify simulate SCENARIO [--controller NAME] [--duration S] [--eta X] [--seed N]
[--out DIR] [--certificate CERT] [--backend B] [--set KEY=VALUE ...]`` writes into ``DIR``
(default ``stmpc-verify-out/sim-<scenario>-<controller>``, an untracked working folder):
``log.npz`` and ``log.csv`` (format: :mod:`stmpc_verify.runtime.simlog`), ``summary.json`` (keys:
:mod:`stmpc_verify.runtime.simulate`) and the
figures ``path.png``, ``states.png``, ``errors.png``, ``inputs.png``, ``intervals.png``,
``samples.png`` (analogues of the paper's Figs. 2-7).

``stmpc-verify compare SCENARIO [--out DIR] [...]`` runs the four controllers and writes
``compare.json``, ``compare.md`` (:mod:`stmpc_verify.runtime.compare`) and ``paths.png`` (default
``stmpc-verify-out/compare-<scenario>``); ``--logs``
also keeps every controller's log and summary under ``DIR/<controller>/``.

The design comes from ``--certificate`` (``quantities.design`` of a certificate issued for the
same resolved scenario) or else from :func:`stmpc_verify.offline.design.design_from_scenario`.
"""

from __future__ import annotations

import argparse
from typing import Any

from stmpc_verify.cli.app import EXIT_OK, command
from stmpc_verify.cli.common import (
    WORK_DIR,
    add_run_options,
    check_duration,
    check_input_file,
    check_output_dir,
    check_run_floats,
    load_design,
    load_run_problem,
)
from stmpc_verify.cli.figures import write_compare_figure, write_figures
from stmpc_verify.cli.progress import TaskBars
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.io import atomic_write_json, atomic_write_text


def _bars(quiet: bool, prefix: str) -> TaskBars:
    """Closed-loop progress: a bar per controller run on a terminal; otherwise one plain line
    per finished run with its wall time; nothing with ``--quiet``."""

    def plain(name: str, done: int, total: int, info: str, seconds: float) -> str | None:
        return (f"[{prefix}] {name:<13} {seconds:7.1f} s  {total} plant steps"
                if done == total else None)

    return TaskBars(quiet, plain, every=20)


def _rmse_text(tr: dict[str, Any]) -> str:
    """``position_rmse`` in the model's words: "position RMSE 0.1 m" for a planar position,
    "RMSE of ||(e_x1, e_x2)|| 0.1 (-)" for other states (never a wrong unit)."""
    states = tr.get("position_states") or ["x", "y"]
    unit = tr.get("position_unit", "m")
    v = tr["position_rmse"]
    if unit == "m":
        return f"position RMSE {v:.4g} m"
    return f"RMSE of ||(e_{states[0]}, e_{states[1]})|| {v:.4g} ({unit})"


# -- simulate ----------------------------------------------------------------------------------
def _cfg_simulate(p: argparse.ArgumentParser) -> None:
    add_run_options(p)
    p.add_argument("--controller", default="stmpc",
                   help="stmpc (default), periodic, bound-stmpc, tube")
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--replay", metavar="FILE", help="replay a falsifier counterexample cx-*.json")
    p.add_argument("--rti", action="store_true",
                   help="real-time iteration (fast backend): one SQP iteration per trigger from "
                        "the shifted previous solution; not converged, counted in rti_solves, "
                        "no evidence for a certificate (docs/perf.md §6)")


def _run_simulate(args: argparse.Namespace) -> int:
    from stmpc_verify.cli.falsify import run_replay
    from stmpc_verify.runtime.controllers import CONTROLLERS
    from stmpc_verify.runtime.simulate import simulate

    if args.replay is not None:
        if args.rti:
            raise ScenarioError("--rti", "a replay re-runs the converged runtime; drop --rti")
        return run_replay(args)
    if args.controller not in CONTROLLERS:
        raise ScenarioError("--controller", f"unknown controller {args.controller!r} "
                            f"(known: {', '.join(CONTROLLERS)})")
    check_run_floats(args)
    if args.certificate is not None:
        check_input_file(args.certificate, "--certificate")
    problem = load_run_problem(args)
    check_duration(args, problem)
    if args.rti and (args.backend or problem.scenario.solver.backend) != "fast":
        raise ScenarioError("--rti", "real-time iteration needs the fast backend "
                            "(--backend fast)")
    out = check_output_dir(args.out or WORK_DIR / f"sim-{problem.scenario.name}-{args.controller}")
    design = load_design(problem, args.certificate)
    with _bars(args.quiet, "simulate") as prog:
        res = simulate(problem, design, args.controller, duration=args.duration, eta=args.eta,
                       seed=args.seed, backend=args.backend, rti=args.rti,
                       progress=lambda j, n: prog.update(args.controller, j, n))
    res.log.save(out)
    atomic_write_json(out / "summary.json", res.summary)
    if not args.no_figures:
        write_figures(res.log, res.summary, problem, out)
    s = res.summary
    print(f"{args.controller}: {s['ocp_solves']} OCP solves ({s['solves_before_Xr']} before "
          f"X_r), {s['samples']} samples, {_rmse_text(s['tracking'])}, "
          f"{s['failures']} failures, {s['soft_solves']} soft solves"
          + (f", {s['rti_solves']} not converged (rti)" if args.rti else "") + f" -> {out}")
    return EXIT_OK


# -- compare -----------------------------------------------------------------------------------
def _cfg_compare(p: argparse.ArgumentParser) -> None:
    add_run_options(p)
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--logs", action="store_true",
                   help="also keep each controller's log and summary in OUT/<controller>/")


def _run_compare(args: argparse.Namespace) -> int:
    from stmpc_verify.runtime.compare import compare_markdown, run_compare

    check_run_floats(args)
    if args.certificate is not None:
        check_input_file(args.certificate, "--certificate")
    problem = load_run_problem(args)
    check_duration(args, problem)
    out = check_output_dir(args.out or WORK_DIR / f"compare-{problem.scenario.name}")
    design = load_design(problem, args.certificate)
    with _bars(args.quiet, "compare") as prog:
        data, results = run_compare(problem, design, duration=args.duration, eta=args.eta,
                                    seed=args.seed, backend=args.backend, progress=prog.update)
    atomic_write_json(out / "compare.json", data)
    atomic_write_text(out / "compare.md", compare_markdown(data))
    write_compare_figure(results, out)
    if args.logs:
        for name, res in results.items():
            res.log.save(out / name)
            atomic_write_json(out / name / "summary.json", res.summary)
    for name, c in data["controllers"].items():
        print(f"{name:<12} solves {c['ocp_solves']:>4}  before X_r {c['solves_before_Xr']:>4}  "
              f"samples {c['samples']:>5}  {_rmse_text(c['tracking'])}")
    print(f"-> {out}")
    return EXIT_OK


command("simulate", "simulate one closed loop (log, summary.json, figures)")(
    (_cfg_simulate, _run_simulate))
command("compare", "run the four controllers and compare them (Table 2)")(
    (_cfg_compare, _run_compare))
