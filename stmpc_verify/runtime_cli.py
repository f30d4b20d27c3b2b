"""Runtime subcommands: ``simulate`` and ``compare`` (registered with :mod:`stmpc_verify.cli`).

``stmpc-verify simulate SCENARIO [--controller NAME] [--duration S] [--eta X] [--seed N]
[--out DIR] [--certificate CERT] [--backend B] [--set KEY=VALUE ...]`` writes into ``DIR``
(default ``sim-<scenario>-<controller>``): ``log.npz`` and ``log.csv`` (format:
:mod:`stmpc_verify.simlog`), ``summary.json`` (keys: :mod:`stmpc_verify.simulate`) and the
figures ``path.png``, ``states.png``, ``errors.png``, ``inputs.png``, ``intervals.png``,
``samples.png`` (analogues of the paper's Figs. 2-7).

``stmpc-verify compare SCENARIO [--out DIR] [...]`` runs the four controllers and writes
``compare.json``, ``compare.md`` (:mod:`stmpc_verify.compare`) and ``paths.png``; ``--logs``
also keeps every controller's log and summary under ``DIR/<controller>/``.

The design comes from ``--certificate`` (``quantities.design`` of a certificate issued for the
same resolved scenario) or else from :func:`stmpc_verify.offline.design.design_from_scenario`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .cli import EXIT_OK, command
from .design import Design
from .errors import ScenarioError
from .io import atomic_write_json, atomic_write_text, atomic_write_with
from .problem import Problem, build
from .simlog import SimLog


# -- shared options ----------------------------------------------------------------------------
def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: scenario)")
    p.add_argument("--eta", type=float, default=None,
                   help="disturbance bound ||n||_2 <= eta of plant and trigger (default: scenario)")
    p.add_argument("--seed", type=int, default=None, help="disturbance seed (default: scenario)")
    p.add_argument("--backend", default=None, help="OCP backend: ipopt, fatrop, sqp")
    p.add_argument("--certificate", default=None, metavar="CERT",
                   help="take the design from this certificate JSON")
    p.add_argument("--set", dest="updates", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. --set lipschitz.use=paper (repeatable)")


def _parse_updates(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise ScenarioError("--set", f"expected KEY=VALUE, got {it!r}")
        key, val = it.split("=", 1)
        try:
            out[key.strip()] = json.loads(val)
        except json.JSONDecodeError:
            out[key.strip()] = val
    return out


def load_run_problem(args: argparse.Namespace) -> Problem:
    """The scenario of ``args`` with its ``--set`` overrides, built."""
    from .scenario import load_scenario

    sc = load_scenario(args.scenario)
    updates = _parse_updates(args.updates)
    if updates:
        sc = sc.with_updates(updates)
    return build(sc)


def load_design(problem: Problem, certificate: str | None) -> Design:
    """Design from a certificate (checked against the scenario's sha256) or computed."""
    if certificate is None:
        from .offline.design import design_from_scenario

        return design_from_scenario(problem)
    from .certificate import load_certificate

    cert = load_certificate(certificate)
    sha = problem.scenario.sha256()
    if cert.scenario_sha256 != sha:
        raise ScenarioError("certificate", f"issued for scenario sha256 {cert.scenario_sha256}, "
                            f"not for this scenario ({sha})")
    data = cert.quantities.get("design")
    if not isinstance(data, dict):
        raise ScenarioError("certificate", "has no quantities.design")
    if "wbar_gain" not in data and {"P", "frame"} <= set(data):
        # a record from before wbar_gain: derive it from P exactly (shared layer, no offline)
        from .design import wbar_gain

        data = {**data, "wbar_gain": wbar_gain(problem, np.asarray(data["P"], float),
                                               str(data["frame"]))}
    try:
        return Design.from_data(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError("certificate", f"quantities.design is malformed: {exc}") from None


def _check_floats(args: argparse.Namespace) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ScenarioError("--duration", f"must be a finite number > 0, got {args.duration}")
    if args.eta is not None and not (math.isfinite(args.eta) and args.eta >= 0):
        raise ScenarioError("--eta", f"must be a finite number >= 0, got {args.eta}")
    if args.seed is not None and args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")


class _Progress:
    """A rich progress bar on a terminal, nothing otherwise."""

    def __init__(self) -> None:
        self.bar = None
        self.tasks: dict[str, Any] = {}
        if sys.stderr.isatty():
            from rich.progress import Progress

            self.bar = Progress(transient=True)

    def __enter__(self) -> _Progress:
        if self.bar is not None:
            self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)  # type: ignore[arg-type]

    def update(self, name: str, j: int, n: int) -> None:
        if self.bar is None or (j % 20 and j != n):
            return
        if name not in self.tasks:
            self.tasks[name] = self.bar.add_task(f"simulating {name}", total=n)
        self.bar.update(self.tasks[name], completed=j)


# -- figures -----------------------------------------------------------------------------------
def _plt():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:  # noqa: ANN001
    atomic_write_with(path, lambda p: fig.savefig(p, dpi=110, bbox_inches="tight", format="png"))
    _plt().close(fig)


def write_figures(log: SimLog, summary: dict[str, Any], problem: Problem, out: Path) -> list[Path]:
    """The run's figures (paper Figs. 2-7 analogues) into ``out``."""
    plt = _plt()
    names = log.meta["names"]
    ctrl = summary["controller"]
    tt = log.trigger_times
    files: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(log.x_d[:, 0], log.x_d[:, 1], "k--", lw=1, label="reference")
    ax.plot(log.x[:, 0], log.x[:, 1], lw=1.5, label=ctrl)
    ax.plot(log.x[log.trigger, 0], log.x[log.trigger, 1], "o", ms=3, label="triggers (OCP)")
    ax.set_xlabel(f"{names['state'][0]}"), ax.set_ylabel(f"{names['state'][1]}")
    ax.set_aspect("equal", adjustable="datalim"), ax.legend(), ax.grid(alpha=0.3)
    ax.set_title(f"{summary['scenario']['name']}: path ({ctrl})")
    files.append(out / "path.png")
    _save(fig, files[-1])

    for fname, arr, ref, title in (("states.png", log.x, log.x_d, "states"),
                                   ("errors.png", log.x_e, None, "tracking errors x - x_d")):
        nx = arr.shape[1]
        fig, axs = plt.subplots(nx, 1, figsize=(8, 1.6 * nx), sharex=True)
        for i, a in enumerate(np.atleast_1d(axs)):
            a.plot(log.t, arr[:, i], lw=1.2, label=ctrl)
            if ref is not None:
                a.plot(log.t, ref[:, i], "k--", lw=0.8, label="reference")
            for t in tt:
                a.axvline(t, color="tab:red", lw=0.4, alpha=0.4)
            a.set_ylabel(names["state"][i]), a.grid(alpha=0.3)
        np.atleast_1d(axs)[0].set_title(f"{title} (red: trigger instants)")
        np.atleast_1d(axs)[-1].set_xlabel("t (s)")
        files.append(out / fname)
        _save(fig, files[-1])

    nu = log.u.shape[1]
    fig, axs = plt.subplots(nu, 1, figsize=(8, 1.8 * nu), sharex=True)
    for i, a in enumerate(np.atleast_1d(axs)):
        a.step(log.t[:-1], log.u[:-1, i], where="post", lw=1.1, label="applied")
        a.plot(log.t, log.u_d[:, i], "k--", lw=0.8, label="feed-forward")
        a.axhline(problem.model.u_ub[i], color="gray", lw=0.8)
        a.axhline(problem.model.u_lb[i], color="gray", lw=0.8)
        a.set_ylabel(names["input"][i]), a.grid(alpha=0.3)
    np.atleast_1d(axs)[0].legend(loc="upper right")
    np.atleast_1d(axs)[0].set_title("inputs with bounds")
    np.atleast_1d(axs)[-1].set_xlabel("t (s)")
    files.append(out / "inputs.png")
    _save(fig, files[-1])

    fig, ax = plt.subplots(figsize=(8, 3))
    if tt.size > 1:
        ax.stem(tt[:-1], np.diff(tt))
    ds = summary["design"]
    ax.axhline(ds["delta_min_capped"], color="tab:red", ls="--", lw=1,
               label=f"min(delta_min, T) = {ds['delta_min_capped']:.3g} s")
    ax.axhline(problem.T, color="gray", ls=":", lw=1, label=f"T = {problem.T:g} s")
    ax.set_xlabel("t_k (s)"), ax.set_ylabel("t_{k+1} - t_k (s)"), ax.legend(), ax.grid(alpha=0.3)
    ax.set_title("inter-trigger intervals")
    files.append(out / "intervals.png")
    _save(fig, files[-1])

    fig, ax = plt.subplots(figsize=(8, 3))
    idx = np.flatnonzero(log.trigger)
    edges = np.append(idx, log.t.size)
    counts = [int(log.sample[edges[k]:edges[k + 1]].sum()) for k in range(idx.size)]
    if counts:
        ax.bar(np.arange(1, len(counts) + 1), counts)
    ax.set_xlabel("trigger k"), ax.set_ylabel("samples in [t_k, t_{k+1})"), ax.grid(alpha=0.3)
    ax.set_title("samples (transmissions) per trigger")
    files.append(out / "samples.png")
    _save(fig, files[-1])
    return files


def write_compare_figure(results: dict[str, Any], out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5))
    first = next(iter(results.values())).log
    ax.plot(first.x_d[:, 0], first.x_d[:, 1], "k--", lw=1, label="reference")
    for name, res in results.items():
        ax.plot(res.log.x[:, 0], res.log.x[:, 1], lw=1.2, label=name)
    ax.set_aspect("equal", adjustable="datalim"), ax.grid(alpha=0.3), ax.legend()
    names = first.meta["names"]["state"]
    ax.set_xlabel(names[0]), ax.set_ylabel(names[1])
    ax.set_title("paths of the four controllers")
    path = out / "paths.png"
    _save(fig, path)
    return path


# -- simulate ----------------------------------------------------------------------------------
def _cfg_simulate(p: argparse.ArgumentParser) -> None:
    _add_common(p)
    p.add_argument("--controller", default="stmpc",
                   help="stmpc (default), periodic, bound-stmpc, tube")
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--replay", default=None, metavar="FILE",
                   help="replay a falsifier counterexample cx-*.json (same violation to 1e-9)")


def _run_replay(args: argparse.Namespace) -> int:
    """``simulate SCENARIO --replay FILE``: re-run a counterexample and compare its excess."""
    from .evidence.falsify import REPLAY_TOL, replay

    problem = load_run_problem(args)
    data, excess, ex = replay(args.replay, problem.scenario)
    want = float(data["excess"])
    ok = abs(excess - want) <= REPLAY_TOL
    out = Path(args.out or f"replay-{Path(args.replay).stem}")
    ex.result.log.save(out)
    atomic_write_json(out / "summary.json", ex.result.summary)
    if not args.no_figures:
        write_figures(ex.result.log, ex.result.summary, problem, out)
    print(f"replay {Path(args.replay).name}: {data['property']} excess {excess:.12g} "
          f"(file: {want:.12g}, |diff| = {abs(excess - want):.3g}) -> "
          f"{'reproduced' if ok else 'NOT reproduced'} to {REPLAY_TOL:g}; "
          f"{ex.evidence.results[data['property']].detail}")
    return EXIT_OK if ok else 1


def _run_simulate(args: argparse.Namespace) -> int:
    from .controllers import CONTROLLERS
    from .simulate import simulate

    if args.replay is not None:
        return _run_replay(args)
    if args.controller not in CONTROLLERS:
        raise ScenarioError("--controller", f"unknown controller {args.controller!r} "
                            f"(known: {', '.join(CONTROLLERS)})")
    _check_floats(args)
    problem = load_run_problem(args)
    design = load_design(problem, args.certificate)
    out = Path(args.out or f"sim-{problem.scenario.name}-{args.controller}")
    with _Progress() as prog:
        res = simulate(problem, design, args.controller, duration=args.duration, eta=args.eta,
                       seed=args.seed, backend=args.backend,
                       progress=lambda j, n: prog.update(args.controller, j, n))
    res.log.save(out)
    atomic_write_json(out / "summary.json", res.summary)
    if not args.no_figures:
        write_figures(res.log, res.summary, problem, out)
    s = res.summary
    print(f"{args.controller}: {s['ocp_solves']} OCP solves ({s['solves_before_Xr']} before "
          f"X_r), {s['samples']} samples, position RMSE {s['tracking']['position_rmse']:.4g} m, "
          f"{s['failures']} failures, {s['soft_solves']} soft solves -> {out}")
    return EXIT_OK


# -- compare -----------------------------------------------------------------------------------
def _cfg_compare(p: argparse.ArgumentParser) -> None:
    _add_common(p)
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--logs", action="store_true",
                   help="also keep each controller's log and summary in OUT/<controller>/")


def _run_compare(args: argparse.Namespace) -> int:
    from .compare import compare_markdown, run_compare

    _check_floats(args)
    problem = load_run_problem(args)
    design = load_design(problem, args.certificate)
    out = Path(args.out or f"compare-{problem.scenario.name}")
    with _Progress() as prog:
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
              f"samples {c['samples']:>5}  RMSE {c['tracking']['position_rmse']:.4g} m")
    print(f"-> {out}")
    return EXIT_OK


command("simulate", "simulate one closed loop (log, summary.json, figures)")(
    (_cfg_simulate, _run_simulate))
command("compare", "run the four controllers and compare them (Table 2)")(
    (_cfg_compare, _run_compare))
