"""Tune outputs: Pareto front, best design, limiting checks (docs/tune.md §5).

``DIR/best.toml`` (complete scenario, runnable by ``certify`` and ``simulate``),
``DIR/best.json`` (its certificate), ``DIR/pareto.json``, ``DIR/pareto.md``, ``DIR/pareto.png``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from stmpc_verify.core.io import atomic_write_json, atomic_write_text, atomic_write_with
from stmpc_verify.tune.study import TuneRun, objectives_of

PARETO_SCHEMA = "stmpc-verify/tune/1"
#: In --maximise-eta mode best.toml declares this fraction of the design's eta_max.
ETA_FRACTION = 0.5


def trial_rows(run: TuneRun) -> list[dict[str, Any]]:
    """One row per finished trial: number, params, objectives, feasibility, failures."""
    from optuna.trial import TrialState

    rows = []
    for t in run.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        res = t.user_attrs.get("result", {})
        rows.append({"number": t.number, "start": bool(t.user_attrs.get("start")),
                     "params": t.user_attrs.get("params", {}), **res})
    return rows


def _dominates(a: list[float], b: list[float], senses: list[str]) -> bool:
    better = False
    for x, y, s in zip(a, b, senses, strict=True):
        if s == "maximize":
            x, y = -x, -y
        if x > y:
            return False
        better |= x < y
    return better


def pareto(rows: list[dict[str, Any]], mode: str) -> list[int]:
    """Numbers of the feasible trials no other feasible trial dominates."""
    keys = [k for k, _ in objectives_of(mode)]
    senses = [s for _, s in objectives_of(mode)]
    feas = [r for r in rows if r.get("feasible")]
    vals = {r["number"]: [r["objectives"][k] for k in keys] for r in feas}
    return [n for n, v in vals.items()
            if not any(_dominates(w, v, senses) for m, w in vals.items() if m != n)]


def best_row(rows: list[dict[str, Any]], mode: str) -> dict[str, Any] | None:
    """Design mode: fewest OCP solves, then lowest RMSE, then largest delta_min (a point of
    the front); maximise-eta: largest eta_max."""
    feas = [r for r in rows if r.get("feasible")]
    if not feas:
        return None
    if mode == "maximise-eta":
        return max(feas, key=lambda r: r["objectives"]["log10_eta_max"])
    o = "objectives"
    return min(feas, key=lambda r: (r[o]["ocp_solves"], r[o]["position_rmse"],
                                    -r[o]["delta_min"], r["number"]))


def limiting(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per required check: in how many trials it failed and the closest miss (largest
    margin) with its amounts -- what limits the design."""
    agg: dict[str, dict[str, Any]] = {}
    for r in rows:
        for f in r.get("failed") or []:
            a = agg.setdefault(f["id"], {"id": f["id"], "trials": 0, "closest": None})
            a["trials"] += 1
            m = f.get("margin")
            c = a["closest"]
            if c is None or (m is not None and (c.get("margin") is None or m > c["margin"])):
                a["closest"] = {**f, "trial": r["number"]}
    return sorted(agg.values(), key=lambda a: -a["trials"])


def limiting_lines(lim: list[dict[str, Any]], n: int, top: int = 6) -> list[str]:
    """Human lines such as ``H5.toolkit fails in 20/20 trials; closest: value 38.8 <= 0``."""
    out = []
    for a in lim[:top]:
        c = a["closest"] or {}
        amt = ""
        if c.get("value") is not None and c.get("threshold") is not None:
            amt = f"; closest (trial {c['trial']}): value {c['value']:.4g} {c['sense']} " \
                  f"{c['threshold']:.4g}, margin {c['margin']:.3g}"
        elif c.get("note"):
            amt = f"; {c['note'][:120]}"
        out.append(f"{a['id']} {c.get('verdict', 'fails')} in {a['trials']}/{n} trials{amt}")
    return out


def _plot(rows: list[dict[str, Any]], front: list[int], mode: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    feas = [r for r in rows if r.get("feasible")]
    inf = [r for r in rows if not r.get("feasible")]
    if mode == "maximise-eta":
        ax.scatter([r["number"] for r in feas], [r["eta_max"] for r in feas], label="certifiable")
        ax.set_yscale("log"), ax.set_xlabel("trial"), ax.set_ylabel("eta_max")
        ax.set_title(f"eta_max per trial ({len(inf)} trials certifiable at no eta)")
    else:
        on = [r for r in feas if r["number"] in front]
        off = [r for r in feas if r["number"] not in front]
        for group, lab, mk in ((off, "certified", "o"), (on, "Pareto front", "*")):
            if group:
                sc = ax.scatter([r["objectives"]["ocp_solves"] for r in group],
                                [r["objectives"]["position_rmse"] for r in group],
                                c=[r["objectives"]["delta_min"] for r in group], marker=mk,
                                s=60 if mk == "*" else 25, label=lab, cmap="viridis")
        if feas:
            fig.colorbar(sc, ax=ax, label="delta_min (s)")
        ax.set_xlabel("OCP solves (closed loop)"), ax.set_ylabel("position RMSE (m)")
        ax.set_title(f"certified designs ({len(feas)} of {len(rows)} trials)")
    ax.grid(alpha=0.3)
    if feas:
        ax.legend()
    atomic_write_with(path, lambda p: fig.savefig(p, dpi=110, bbox_inches="tight",
                                                  format="png"))
    plt.close(fig)


def _md(run: TuneRun, rows: list[dict[str, Any]], front: list[int], best: dict | None,
        lim_lines: list[str], best_note: str) -> str:
    keys = [k for k, _ in objectives_of(run.mode)]
    sc = run.space.base
    lines = [f"# stmpc-verify tune: {sc.name}", "",
             f"mode `{run.mode}`, {len(rows)} finished trials, sampler seed {run.seed}, "
             f"executor {run.executor} ({run.workers} workers).", ""]
    if run.space.opened:
        lines += ["**The `[tune]` table opens the user's problem:**", ""]
        lines += [f"- `{k}`: {v}" for k, v in run.space.opened.items()] + [""]
    else:
        lines += ["x0, plant, reference and disturbance bound are the scenario's "
                  "(not searched).", ""]
    lines += [f"**Best:** {best_note}", ""]
    med = _stage_medians(rows)
    if med:
        lines += ["Median seconds per trial by stage: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in med.items()) + ".", ""]
    if lim_lines:
        lines += ["## What limits the design (required checks failed)", ""]
        lines += [f"- {s}" for s in lim_lines] + [""]
    lines += ["## Trials", "", "| trial | front | feasible | " + " | ".join(keys)
              + " | params | failed |", "|" + "---|" * (5 + len(keys))]
    for r in rows:
        obj = " | ".join("" if not r.get("feasible") else f"{r['objectives'][k]:.4g}"
                         for k in keys)
        par = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in r["params"].items())
        fail = ", ".join(f["id"] for f in (r.get("failed") or []))
        lines.append(f"| {r['number']}{' (start)' if r['start'] else ''} | "
                     f"{'*' if r['number'] in front else ''} | {r.get('feasible')} | {obj} | "
                     f"{par} | {fail} |")
    return "\n".join(lines) + "\n"


def _stage_medians(rows: list[dict[str, Any]]) -> dict[str, float]:
    import numpy as np

    stages: dict[str, list[float]] = {}
    for r in rows:
        for k, v in (r.get("stage_times") or {}).items():
            stages.setdefault(k, []).append(float(v))
    return {k: float(np.median(v)) for k, v in stages.items()}


def write_outputs(run: TuneRun, best_cert: Any | None, best_scenario: Any | None,
                  best: dict | None, best_note: str) -> dict[str, Any]:
    """Write every output file of ``run``; returns the ``pareto.json`` data."""
    rows = trial_rows(run)
    front = pareto(rows, run.mode)
    lim = limiting([r for r in rows if not r.get("feasible")])
    lim_lines = limiting_lines(lim, len(rows))
    out = run.out
    if best_scenario is not None and best_cert is not None:
        atomic_write_text(out / "best.toml", best_scenario.to_toml())
        atomic_write_text(out / "best.json", best_cert.to_json())
    data = {
        "schema": PARETO_SCHEMA, "scenario": run.space.base.name,
        "scenario_sha256": run.space.base.sha256(), "mode": run.mode, "seed": run.seed,
        "sampler": run.space.spec.sampler,
        "sampler_seeds": run.study.user_attrs.get("sampler_seeds", {}),
        "objectives": [{"name": k, "direction": d} for k, d in objectives_of(run.mode)],
        "opened_user_fields": run.space.opened, "executor": run.executor,
        "workers": run.workers, "wall_seconds": run.wall_seconds,
        "stage_seconds_median": _stage_medians(rows),
        "n_trials": len(rows), "n_feasible": sum(bool(r.get("feasible")) for r in rows),
        "pareto": front, "best": None if best is None else best["number"],
        "best_note": best_note, "limiting": lim, "limiting_lines": lim_lines,
        "notes": run.notes, "trials": rows,
    }
    atomic_write_json(out / "pareto.json", json.loads(json.dumps(data, default=_jsonable)))
    atomic_write_text(out / "pareto.md", _md(run, rows, front, best, lim_lines, best_note))
    _plot(rows, front, run.mode, out / "pareto.png")
    return data


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return str(v)
