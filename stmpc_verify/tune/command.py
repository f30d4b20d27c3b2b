"""``stmpc-verify tune`` (registered with :mod:`stmpc_verify.cli`; docs/tune.md §6).

``stmpc-verify tune SCENARIO [--budget N] [--jobs N] [--dask-scheduler ADDR] [--resume]
[--maximise-eta] [--seed S] [--out DIR] [--quiet]``. Exit status 0: a certified design was
found; 1: none (the limiting checks are printed with their amounts); 2: bad input;
3: internal error (a worker raised).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from ..cli import EXIT_NOT_CERTIFIED, EXIT_OK, command
from ..errors import ScenarioError
from .outputs import ETA_FRACTION, best_row, trial_rows, write_outputs
from .study import InternalTrialError, TuneRun, run_tune

EXIT_INTERNAL = 3
#: The untracked working folder of every command's default output (as certify's).
WORK_DIR = Path("stmpc-verify-out")


def finish(run: TuneRun) -> tuple[int, dict[str, Any]]:
    """Choose the best trial and write every output of ``run`` (docs/tune.md §6).

    Parameters
    ----------
    run : TuneRun
        A finished (or resumed and finished) run.

    Returns
    -------
    tuple of (int, dict)
        The exit status (0 a certified design was found, 1 none) and the ``pareto.json`` data.
    """
    from ..certificate import Certificate
    from ..scenario import scenario_from_data

    rows = trial_rows(run)
    best = best_row(rows, run.mode)
    cert = scen = None
    if best is None:
        note = "no certified design in the trials"
    else:
        n = best["number"]
        scen = scenario_from_data(json.loads(
            (run.out / "trials" / f"{n:04d}-scenario.json").read_text()), source=f"trial {n}")
        if run.mode == "maximise-eta":
            from ..certify import certify

            eta = ETA_FRACTION * best["eta_max"]
            notes = dict(scen.assumptions)
            notes["disturbance.eta"] = (
                f"OPENED by stmpc-verify tune --maximise-eta: {ETA_FRACTION} x eta_max = "
                f"{best['eta_max']:.6g} of this design (the user's eta was "
                f"{run.space.base.disturbance.eta:g})")
            scen = scen.with_updates({"disturbance.eta": eta, "assumptions": notes})
            cert = certify(scen)
            note = (f"trial {n}: eta_max = {best['eta_max']:.4g}; best.toml declares eta = "
                    f"{eta:.4g} and its certificate says {cert.verdict}")
            if cert.verdict != "certified":
                best = cert = scen = None
        else:
            cert = Certificate.from_data(json.loads(
                (run.out / "trials" / f"{n:04d}.json").read_text()))
            o = best["objectives"]
            s = best.get("summary") or {}
            note = (f"trial {n}: {int(o['ocp_solves'])} OCP solves "
                    f"({s.get('solves_before_Xr')} before X_r), position RMSE "
                    f"{o['position_rmse']:.4g} m, delta_min {o['delta_min']:.4g} s, "
                    f"certified at eta = {scen.disturbance.eta:g}")
    if best is None:
        note += _closest(run, rows)
    data = write_outputs(run, cert, scen, best, note)
    return (EXIT_OK if best is not None else EXIT_NOT_CERTIFIED), data


def _closest(run: TuneRun, rows: list[dict[str, Any]]) -> str:
    """No certified design: certify the trial closest to feasibility (smallest constraint
    value) again in full and write ``closest.toml`` / ``closest.json`` (what limits it)."""
    from ..certify import certify
    from ..io import atomic_write_text
    from ..scenario import scenario_from_data

    cands = [r for r in rows if (run.out / "trials" / f"{r['number']:04d}-scenario.json")
             .exists() and r.get("error") is None]
    if not cands:
        return ""
    r = min(cands, key=lambda r: (r.get("constraint", 1e9), r["number"]))
    sc = scenario_from_data(json.loads(
        (run.out / "trials" / f"{r['number']:04d}-scenario.json").read_text()))
    cert = certify(sc)
    atomic_write_text(run.out / "closest.toml", sc.to_toml())
    atomic_write_text(run.out / "closest.json", cert.to_json())
    fails = ", ".join(f["id"] for f in r.get("failed") or [])
    return (f"; closest to certified: trial {r['number']} (fails {fails}; closest.toml, "
            f"closest.json: {cert.verdict})")


class _Progress:
    """Rich bar on a terminal, plain lines otherwise, nothing with ``--quiet``."""

    def __init__(self, quiet: bool, budget: int) -> None:
        self.quiet, self.bar, self.task = quiet, None, None
        if not quiet and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn("tune"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                                console=Console(stderr=True), transient=True)
            self.task = self.bar.add_task("tune", total=budget, info="")

    def __enter__(self) -> _Progress:
        if self.bar is not None:
            self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)  # type: ignore[arg-type]

    def __call__(self, p: dict[str, Any]) -> None:
        info = f"feasible {p['feasible']}, best {p['best'] or '-'}"
        if self.bar is not None:
            self.bar.update(self.task, completed=p["done"], info=info)
        elif not self.quiet:
            eta = "" if not math.isfinite(p["eta_seconds"]) else \
                f", ETA {p['eta_seconds']:.0f} s"
            print(f"tune: trial {p['done']}/{p['budget']} done, {info}{eta}", file=sys.stderr,
                  flush=True)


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
    from ..scenario import load_scenario

    if args.budget < 1:
        raise ScenarioError("--budget", f"must be >= 1, got {args.budget}")
    if args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")
    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    sc = load_scenario(args.scenario)
    out = Path(args.out) if args.out else WORK_DIR / f"tune-{sc.name}"
    try:
        with _Progress(args.quiet, args.budget) as prog:
            run = run_tune(sc, out, budget=args.budget, jobs=jobs,
                           dask_scheduler=args.dask_scheduler, resume=args.resume,
                           maximise_eta=args.maximise_eta, seed=args.seed, progress=prog)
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
