"""Figures of a closed-loop run (``simulate``, ``simulate --replay``) and of ``compare``:
analogues of the paper's Figs. 2-7 and the paths of the four controllers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stmpc_verify.core.io import atomic_write_with
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.simlog import SimLog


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
