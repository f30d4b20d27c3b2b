"""Runtime subcommands: ``simulate`` and ``compare`` (registered with :mod:`stmpc_verify.cli`).
Over 400 lines: two subcommands with their figures (``simulate --replay``: docs/evidence.md §3).

``stmpc-verify simulate SCENARIO [--controller NAME] [--duration S] [--eta X] [--seed N]
[--out DIR] [--certificate CERT] [--backend B] [--set KEY=VALUE ...]`` writes into ``DIR``
(default ``stmpc-verify-out/sim-<scenario>-<controller>``, an untracked working folder):
``log.npz`` and ``log.csv`` (format: :mod:`stmpc_verify.simlog`), ``summary.json`` (keys:
:mod:`stmpc_verify.simulate`) and the
figures ``path.png``, ``states.png``, ``errors.png``, ``inputs.png``, ``intervals.png``,
``samples.png`` (analogues of the paper's Figs. 2-7).

``stmpc-verify compare SCENARIO [--out DIR] [...]`` runs the four controllers and writes
``compare.json``, ``compare.md`` (:mod:`stmpc_verify.compare`) and ``paths.png`` (default
``stmpc-verify-out/compare-<scenario>``); ``--logs``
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

#: Default output folder of ``simulate``/``compare`` (untracked, listed in .gitignore).
WORK_DIR = Path("stmpc-verify-out")


# -- shared options ----------------------------------------------------------------------------
def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="built-in name or path to a .toml file")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: scenario)")
    p.add_argument("--eta", type=float, default=None,
                   help="disturbance bound ||n||_2 <= eta of plant and trigger (default: scenario)")
    p.add_argument("--seed", type=int, default=None, help="disturbance seed (default: scenario)")
    p.add_argument("--backend", default=None,
                   help="OCP backend: ipopt, fatrop, sqp, fast (sqp with a "
                   "Gauss-Newton Hessian and IPOPT fallback)")
    p.add_argument("--certificate", default=None, metavar="CERT",
                   help="take the design from this certificate JSON")
    p.add_argument("--set", dest="updates", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, e.g. --set lipschitz.use=paper (repeatable)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (default: one line per controller run)")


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
    from .scenario import ETA_LIMIT

    if args.eta is not None and not (math.isfinite(args.eta) and 0 <= args.eta <= ETA_LIMIT):
        raise ScenarioError("--eta", f"must be a finite number in [0, {ETA_LIMIT:g}] (a bound "
                            f"on ||G w||_2 in the units of dx/dt), got {args.eta}")
    if args.seed is not None and args.seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {args.seed}")


def _check_duration(args: argparse.Namespace, problem: Problem) -> None:
    """``--duration`` within the plant-step limit of a scenario (bad input, not a MemoryError)."""
    from .scenario import MAX_PLANT_STEPS

    if args.duration is not None:
        steps = args.duration / problem.scenario.simulation.plant_step
        if steps > MAX_PLANT_STEPS:
            raise ScenarioError("--duration", f"{steps:.3g} plant steps; at most "
                                f"{MAX_PLANT_STEPS:g} (the log would not fit in memory)")


class _Progress:
    """Closed-loop progress on stderr: a rich bar on a terminal; otherwise one plain line per
    finished controller run with its wall time; nothing with ``--quiet``."""

    def __init__(self, quiet: bool = False, prefix: str = "simulate") -> None:
        self.bar = None
        self.quiet = quiet
        self.prefix = prefix
        self.tasks: dict[str, Any] = {}
        self.started: dict[str, float] = {}
        if sys.stderr.isatty() and not quiet:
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
        import time

        if self.quiet:
            return
        if self.bar is None:
            now = time.perf_counter()
            self.started.setdefault(name, now)
            if j == n:
                print(f"[{self.prefix}] {name:<13} {now - self.started[name]:7.1f} s  "
                      f"{n} plant steps", file=sys.stderr, flush=True)
            return
        if j % 20 and j != n:
            return
        if name not in self.tasks:
            self.tasks[name] = self.bar.add_task(f"simulating {name}", total=n)
        self.bar.update(self.tasks[name], completed=j)


def _rmse_text(tr: dict[str, Any]) -> str:
    """``position_rmse`` in the model's words: "position RMSE 0.1 m" for a planar position,
    "RMSE of ||(e_x1, e_x2)|| 0.1 (-)" for other states (never a wrong unit)."""
    states = tr.get("position_states") or ["x", "y"]
    unit = tr.get("position_unit", "m")
    v = tr["position_rmse"]
    if unit == "m":
        return f"position RMSE {v:.4g} m"
    return f"RMSE of ||(e_{states[0]}, e_{states[1]})|| {v:.4g} ({unit})"


def _label(names: dict[str, Any], units: dict[str, Any], kind: str, i: int) -> str:
    """Axis label "name (unit)" from the log's meta (unit omitted when unknown)."""
    nm = names[kind][i]
    un = (units.get(kind) or [None] * (i + 1))[i] if units else None
    return f"{nm} ({un})" if un else nm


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
    units = log.meta.get("units", {})
    ctrl = summary["controller"]
    tt = log.trigger_times
    files: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(log.x_d[:, 0], log.x_d[:, 1], "k--", lw=1, label="reference")
    ax.plot(log.x[:, 0], log.x[:, 1], lw=1.5, label=ctrl)
    ax.plot(log.x[log.trigger, 0], log.x[log.trigger, 1], "o", ms=3, label="triggers (OCP)")
    ax.set_xlabel(_label(names, units, "state", 0))
    ax.set_ylabel(_label(names, units, "state", 1))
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
            a.set_ylabel(_label(names, units, "state", i)), a.grid(alpha=0.3)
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
        a.set_ylabel(_label(names, units, "input", i)), a.grid(alpha=0.3)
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


#: Line styles of the compared controllers (distinguishable also in grey print).
_STYLES = [("tab:blue", "-"), ("tab:orange", "--"), ("tab:green", "-."), ("tab:red", ":"),
           ("tab:purple", (0, (5, 1, 1, 1)))]


def write_compare_figure(results: dict[str, Any], out: Path) -> Path:
    """``paths.png``: an overview with every controller (own colour and line style) and one
    panel per controller against the reference, axes in the model's names and units."""
    plt = _plt()
    first = next(iter(results.values())).log
    names = first.meta["names"]
    units = first.meta.get("units", {})
    n = len(results)
    fig = plt.figure(figsize=(11, 4.2 + 2.6 * ((n + 1) // 2)))
    grid = fig.add_gridspec(1 + (n + 1) // 2, 2, height_ratios=[1.6] + [1] * ((n + 1) // 2))
    ax = fig.add_subplot(grid[0, :])
    ax.plot(first.x_d[:, 0], first.x_d[:, 1], "k-", lw=2.2, alpha=0.35, label="reference")
    ax.plot(first.x_d[:1, 0], first.x_d[:1, 1], "k*", ms=11,
            label="reference at t = 0 (the equilibrium for a constant reference)")
    for k, (name, res) in enumerate(results.items()):
        col, ls = _STYLES[k % len(_STYLES)]
        ax.plot(res.log.x[:, 0], res.log.x[:, 1], color=col, ls=ls, lw=1.3, label=name)
    ax.set_aspect("equal", adjustable="datalim"), ax.grid(alpha=0.3), ax.legend(fontsize=8)
    ax.set_xlabel(_label(names, units, "state", 0))
    ax.set_ylabel(_label(names, units, "state", 1))
    ax.set_title("paths of the compared controllers (one panel each below)")
    for k, (name, res) in enumerate(results.items()):
        col, ls = _STYLES[k % len(_STYLES)]
        a = fig.add_subplot(grid[1 + k // 2, k % 2])
        a.plot(first.x_d[:, 0], first.x_d[:, 1], "k-", lw=2.2, alpha=0.35, label="reference")
        a.plot(res.log.x[:, 0], res.log.x[:, 1], color=col, ls=ls, lw=1.2, label=name)
        a.plot(res.log.x[res.log.trigger, 0], res.log.x[res.log.trigger, 1], "o", ms=2.5,
               color=col, label="OCP solves")
        a.set_title(name, fontsize=9), a.grid(alpha=0.3), a.legend(fontsize=7)
        a.set_xlabel(_label(names, units, "state", 0), fontsize=8)
        a.set_ylabel(_label(names, units, "state", 1), fontsize=8)
    fig.tight_layout()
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
    p.add_argument("--replay", metavar="FILE", help="replay a falsifier counterexample cx-*.json")
    p.add_argument("--rti", action="store_true",
                   help="real-time iteration (fast backend): one SQP iteration per trigger from "
                        "the shifted previous solution; not converged, counted in rti_solves, "
                        "no evidence for a certificate (docs/perf.md §6)")


def _run_simulate(args: argparse.Namespace) -> int:
    from .controllers import CONTROLLERS
    from .evidence.cli import run_replay
    from .simulate import simulate

    if args.replay is not None:
        if args.rti:
            raise ScenarioError("--rti", "a replay re-runs the converged runtime; drop --rti")
        return run_replay(args)
    if args.controller not in CONTROLLERS:
        raise ScenarioError("--controller", f"unknown controller {args.controller!r} "
                            f"(known: {', '.join(CONTROLLERS)})")
    _check_floats(args)
    problem = load_run_problem(args)
    _check_duration(args, problem)
    if args.rti and (args.backend or problem.scenario.solver.backend) != "fast":
        raise ScenarioError("--rti", "real-time iteration needs the fast backend "
                            "(--backend fast)")
    design = load_design(problem, args.certificate)
    out = Path(args.out or WORK_DIR / f"sim-{problem.scenario.name}-{args.controller}")
    with _Progress(args.quiet, "simulate") as prog:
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
    _add_common(p)
    p.add_argument("--out", default=None, help="output folder")
    p.add_argument("--logs", action="store_true",
                   help="also keep each controller's log and summary in OUT/<controller>/")


def _run_compare(args: argparse.Namespace) -> int:
    from .compare import compare_markdown, run_compare

    _check_floats(args)
    problem = load_run_problem(args)
    _check_duration(args, problem)
    design = load_design(problem, args.certificate)
    out = Path(args.out or WORK_DIR / f"compare-{problem.scenario.name}")
    with _Progress(args.quiet, "compare") as prog:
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
