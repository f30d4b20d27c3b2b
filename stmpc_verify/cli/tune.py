"""``stmpc-verify tune`` (registered with :mod:`stmpc_verify.cli.app`; docs/tune.md §6).

``stmpc-verify tune SCENARIO [--budget N] [--jobs N] [--dask-scheduler ADDR] [--resume]
[--maximise-eta] [--seed S] [--out DIR] [--quiet]``. Exit status 0: a certified design was
found; 1: none (the limiting checks are printed with their amounts); 2: bad input;
3: internal error (a worker raised).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any

from stmpc_verify.cli.app import EXIT_INTERNAL, EXIT_OK, command
from stmpc_verify.cli.common import WORK_DIR, check_output_dir
from stmpc_verify.cli.progress import TaskBars
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.tune.finish import finish
from stmpc_verify.tune.study import InternalTrialError, run_tune


def _bars(quiet: bool) -> TaskBars:
    """Trials on stderr: a rich bar on a terminal, one plain line per finished trial
    otherwise, nothing with ``--quiet``."""

    def columns() -> tuple:
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

        return (TextColumn("tune"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"), TimeRemainingColumn())

    def plain(name: str, done: int, total: int, info: str, seconds: float) -> str:
        return f"tune: trial {done}/{total} done, {info}"

    return TaskBars(quiet, plain, columns)


def _trial_done(bars: TaskBars, p: dict[str, Any]) -> None:
    """One finished trial (``p``: the study's progress record)."""
    eta = "" if not math.isfinite(p["eta_seconds"]) else f", ETA {p['eta_seconds']:.0f} s"
    bars.update("tune", p["done"], p["budget"],
                f"feasible {p['feasible']}, best {p['best'] or '-'}" + eta)


def _cfg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file ([tune] table: "
                   "the search space)")
    p.add_argument("--budget", type=int, default=40, help="finished trials in total (40)")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: all cores; 1 = in this process)")
    p.add_argument("--dask-scheduler", default=None, metavar="ADDR",
                   help="run the trials on this dask.distributed scheduler")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--maximise-eta", action="store_true",
                   help="objective: the largest certifiable eta (eta_max)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (0)")
    p.add_argument("--out", default=None,
                   help="output folder (default stmpc-verify-out/tune-<scenario>)")
    p.add_argument("--quiet", action="store_true", help="no progress, only the result")


def _run(args: argparse.Namespace) -> int:
    from stmpc_verify.core.scenario import load_scenario

    if args.budget < 1:
        raise ScenarioError("--budget", f"must be >= 1, got {args.budget}")
    if args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    sc = load_scenario(args.scenario)
    out = check_output_dir(Path(args.out) if args.out else WORK_DIR / f"tune-{sc.name}")
    try:
        with _bars(args.quiet) as bars:
            run = run_tune(sc, out, budget=args.budget, jobs=jobs,
                           dask_scheduler=args.dask_scheduler, resume=args.resume,
                           maximise_eta=args.maximise_eta, seed=args.seed,
                           progress=lambda p: _trial_done(bars, p))
    except KeyboardInterrupt:
        print(f"stmpc-verify: tune interrupted; finished trials are kept in {out}/study.db "
              "(continue with --resume)", file=sys.stderr)
        return 130
    except InternalTrialError as exc:
        print(f"stmpc-verify: internal error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    code, data = finish(run)
    for k, v in data["opened_user_fields"].items():
        print(f"NOTE: [tune] opens the user's {k}: {v}")
    print(f"{data['n_feasible']}/{data['n_trials']} trials certified "
          f"({'eta_max' if run.mode == 'maximise-eta' else 'at the declared eta'}); "
          f"Pareto front: {data['pareto']}")
    print(f"best: {data['best_note']}")
    med = data["stage_seconds_median"]
    if med:
        print("median seconds per trial by stage: "
              + ", ".join(f"{k} {v:.2f}" for k, v in med.items()))
    if code != EXIT_OK:
        print("limiting checks:")
        for line in data["limiting_lines"]:
            print(f"  {line}")
    print(f"wrote {out}/pareto.json, pareto.md, pareto.png, study.db"
          + (", best.toml, best.json" if (out / "best.toml").exists() and code == EXIT_OK
             else ""))
    return code


command("tune", "search certified STMPC designs (Pareto front; optuna, resumable, parallel)")(
    (_cfg, _run))
