"""Table 2: the four controllers on one scenario, plant and disturbance (docs/math.md §7, 8).

:func:`run_compare` runs ``stmpc``, ``bound-stmpc``, ``periodic`` and ``tube`` with the same
design, seed and ``eta`` and collects, per controller, the counts and metrics of
``summary.json`` (:mod:`stmpc_verify.runtime.simulate`). :func:`compare_markdown` renders them and,
for the paper's Case I, sets them beside the paper's Table 2 (30 / 74 / 180 / 180 solves before
entering the terminal set) with the reasons for every (mis)match.

``compare.json`` keys (schema ``stmpc-verify/compare/1``): ``scenario`` (``name``, ``sha256``),
``seed``, ``eta``, ``duration``, ``backend``, ``design`` (summary of the shared design),
``controllers`` (name -> the :data:`COMPARE_KEYS` of that run's summary), ``paper_table2``
(name -> the paper's count, only for ``paper-case1``), ``table2`` (name -> ``paper``,
``solves_before_Xr``, ``ocp_solves``, ``match_solves_before_Xr``, ``match_ocp_solves``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.simulate import SimResult, simulate

COMPARE_SCHEMA = "stmpc-verify/compare/1"

#: Controllers in the order of the paper's Table 2.
ORDER: tuple[str, ...] = ("stmpc", "bound-stmpc", "periodic", "tube")

#: The paper's Table 2 (OCP solves before entering the terminal set), Case I (docs/math.md §7).
PAPER_TABLE2: dict[str, int] = {"stmpc": 30, "bound-stmpc": 74, "periodic": 180, "tube": 180}

#: Summary keys copied into ``compare.json`` per controller.
COMPARE_KEYS: tuple[str, ...] = (
    "ocp_solves", "solves_before_Xr", "samples", "samples_before_Xr", "t_enter_Xr",
    "t_first_in_Xr", "dual_mode_switch", "tracking", "peak_input", "solve_time", "failures",
    "soft_solves", "slack_total", "inter_trigger", "samples_per_trigger", "controller_stats")


def run_compare(problem: Problem, design: Design, *, controllers: tuple[str, ...] = ORDER,
                duration: float | None = None, eta: float | None = None,
                seed: int | None = None, backend: str | None = None,
                progress: Callable[[str, int, int], None] | None = None
                ) -> tuple[dict[str, Any], dict[str, SimResult]]:
    """Run every controller on the same plant / disturbance and collect ``compare.json``.

    Parameters
    ----------
    problem : Problem
    design : Design
        The design every controller uses (terminal ingredients, trigger constants).
    controllers : tuple of str
        Controllers to run (default: all four, in the paper's order).
    duration, eta, seed, backend : optional
        As for :func:`stmpc_verify.runtime.simulate.simulate`.
    progress : callable, optional
        ``progress(controller, j, n)`` after each plant step.

    Returns
    -------
    (dict, dict)
        The ``compare.json`` data and the individual :class:`SimResult` objects.
    """
    results: dict[str, SimResult] = {}
    for name in controllers:
        cb = None if progress is None else (lambda j, n, _c=name: progress(_c, j, n))
        results[name] = simulate(problem, design, name, duration=duration, eta=eta, seed=seed,
                                 backend=backend, progress=cb)
    first = results[controllers[0]].summary
    data: dict[str, Any] = {
        "schema": COMPARE_SCHEMA,
        "scenario": first["scenario"],
        "seed": first["seed"],
        "eta": first["eta"],
        "disturbance_profile": first["disturbance_profile"],
        "duration": first["duration"],
        "control_period": first["control_period"],
        "sampling_period": first["sampling_period"],
        "backend": first["backend"],
        "input_units": ", ".join(f"{n} {u}" for n, u in zip(
            problem.model.input_names, problem.model.input_units, strict=False)),
        "design": {k: first["design"][k] for k in ("label", "frame", "r", "d", "L", "L_source",
                                                   "eta", "wbar", "bound", "theta",
                                                   "delta_min", "delta_min_capped")},
        "controllers": {n: {k: r.summary[k] for k in COMPARE_KEYS} for n, r in results.items()},
    }
    if problem.scenario.name == "paper-case1":
        data["paper_table2"] = dict(PAPER_TABLE2)
        data["table2"] = {
            n: {"paper": PAPER_TABLE2[n],
                "solves_before_Xr": data["controllers"][n]["solves_before_Xr"],
                "ocp_solves": data["controllers"][n]["ocp_solves"],
                "match_solves_before_Xr":
                    data["controllers"][n]["solves_before_Xr"] == PAPER_TABLE2[n],
                "match_ocp_solves": data["controllers"][n]["ocp_solves"] == PAPER_TABLE2[n]}
            for n in results if n in PAPER_TABLE2}
    return data, results


def _f(v: Any, fmt: str = ".4g", none: str = "n/a") -> str:
    """A table value; ``none`` says what a missing one means (``n/a``, ``never``, ``∞``)."""
    if v is None:
        return none
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, fmt)
    return str(v)


def _t(v: float | None) -> str:
    return "never in this run" if v is None else f"t = {v:.4g} s"


def compare_markdown(data: dict[str, Any]) -> str:
    """``compare.md``: the per-controller table and, for ``paper-case1``, Table 2 discussed."""
    ds = data["design"]
    tr0 = next(iter(data["controllers"].values()), {}).get("tracking", {})
    pos_states = tr0.get("position_states") or ["x", "y"]
    pos_unit = tr0.get("position_unit", "m")
    pos_name = "pos" if pos_unit == "m" else f"norm e({', '.join(pos_states)})"
    iae_unit = f"{pos_unit} s" if pos_unit not in ("-", "mixed") else f"{pos_unit}, times s"
    in_units = data.get("input_units") or "the inputs' own units"
    lines = [
        f"# Controller comparison: `{data['scenario']['name']}`",
        "",
        f"Scenario sha256 `{data['scenario']['sha256']}`; seed {data['seed']}; "
        f"eta = {data['eta']:.4g} (bound on ||G w||_2, units of dx/dt; profile "
        f"`{data['disturbance_profile']}`); "
        f"duration {data['duration']:g} s; control period {data['control_period']:g} s; "
        f"OCP backend `{data['backend']}`.",
        "",
        f"Design: {ds['label'] or 'design'} (frame `{ds['frame']}`), r = {ds['r']:.6g}, "
        f"d = {ds['d']:.6g} (r - d = {ds['r'] - ds['d']:.4g}; P-norm of the error), "
        f"L = {ds['L']:.4g} 1/s ({ds['L_source']}), w_bar = {ds['wbar']:.4g} P-norm/s, "
        f"bound `{ds['bound']}`, theta = {ds['theta']:.4g} (P-norm), delta_min = "
        f"{_f(ds['delta_min'], none='∞')} s (capped: {ds['delta_min_capped']:.4g} s).",
        "",
        "| controller | OCP solves | solves before X_r | samples | samples before X_r | "
        "t enter X_r (s) | "
        f"RMSE {pos_name} ({pos_unit}) | IAE {pos_name} ({iae_unit}) | peak input ({in_units}) | "
        "solve median (ms) | solve max (ms) | "
        "failures | soft solves |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n, c in data["controllers"].items():
        st = c["solve_time"]
        med = None if st["median"] is None else 1e3 * st["median"]
        mx = None if st["max"] is None else 1e3 * st["max"]
        lines.append(
            f"| `{n}` | {c['ocp_solves']} | {c['solves_before_Xr']} | {c['samples']} | "
            f"{c['samples_before_Xr']} | "
            f"{_f(c['t_enter_Xr'], none='never')} | {_f(c['tracking']['position_rmse'])} | "
            f"{_f(c['tracking']['position_iae'])} | {_f(c['peak_input'])} | "
            f"{_f(med, '.1f')} | {_f(mx, '.1f')} | {c['failures']} | {c['soft_solves']} |")
    lines += [
        "",
        "Definitions: *OCP solves* = instants at which an OCP was solved in the whole run; "
        "*solves before X_r* = solves before the first sample at which the measured "
        "||x_e||_P <= r (for `stmpc` / `bound-stmpc` the dual-mode switch, after which no OCP "
        "is solved); *samples* = state measurements / transmissions (triggers included); "
        f"RMSE / IAE of the Euclidean norm of the errors of {pos_states[0]} and {pos_states[1]} "
        "(for a path model the position error) on the plant grid; solve times are wall "
        "times (hard + soft fallback) on this machine.",
    ]
    if "table2" in data:
        lines += ["", *table2_discussion(data)]
    return "\n".join(lines) + "\n"


def table2_discussion(data: dict[str, Any]) -> list[str]:
    """The Table-2 paragraph of ``compare.md`` (paper-case1): what matches and why not."""
    t2 = data["table2"]
    ds = data["design"]
    c = data["controllers"]
    out = [
        "## The paper's Table 2 (solves before entering the terminal set)",
        "",
        "| controller | paper | ours: solves before X_r | match | ours: OCP solves in run | "
        "match |",
        "|---|---|---|---|---|---|",
    ]
    for n, row in t2.items():
        out.append(f"| `{n}` | {row['paper']} | {row['solves_before_Xr']} | "
                   f"{_f(row['match_solves_before_Xr'])} | {row['ocp_solves']} | "
                   f"{_f(row['match_ocp_solves'])} |")
    dur, dt = data["duration"], data["control_period"]
    out += ["", "Why (computed from this run):", ""]
    for n in ("periodic", "tube"):
        if n in t2:
            row = t2[n]
            out.append(
                f"- `{n}` solves every {dt:g} s, so it solves {row['ocp_solves']} times in "
                f"{dur:g} s (= duration / control period"
                f"{', the paper' + chr(39) + 's 180' if row['ocp_solves'] == 180 else ''}). "
                f"It has no dual mode and keeps solving after its measured error enters X_r "
                f"({_t(c[n]['t_enter_Xr'])}, after {row['solves_before_Xr']} solves). "
                "The paper's 180 therefore matches the *total* count of an 18 s run at 0.1 s, "
                "not a count before entering X_r; the 18 s and 0.1 s are themselves inferred "
                "from this very number (docs/math.md §7), so this match is by construction.")
    dmin = math.inf if ds["delta_min"] is None else ds["delta_min"]  # null = infinite
    dcap = ds["delta_min_capped"]
    ds_s = data.get("sampling_period", 0.01)
    if "bound-stmpc" in t2:
        row = t2["bound-stmpc"]
        bs = c["bound-stmpc"]["controller_stats"]
        iv = bs.get("interval")
        raised = bs.get("grid_violations", 0)
        floor_txt = (f"which floors to 0 on the {dt:g} s control grid and is raised to one "
                     f"period, {_f(iv)} s (counted as a grid violation: the worst-case bound "
                     "is exceeded between triggers)" if raised else
                     f"floored to the {dt:g} s control grid: {_f(iv)} s")
        out.append(
            f"- `bound-stmpc` triggers every min(delta_min, T) = {dcap:.4g} s, {floor_txt} "
            f"(delta_min = {dmin:.4g} s with L = {ds['L']:.4g}, w_bar = {ds['wbar']:.4g}). "
            "The paper's 74 solves in 18 s need a mean interval of 0.243 s, which depends on "
            "the paper's unreported eta, r and the meaning of its l_f (docs/math.md §7: e.g. "
            "eta ~ 0.011 with the corrected delta_min, l_f = 1.86 as a P-norm constant and "
            f"w_bar = sqrt(lambda_max(P)) eta at r = 0.2). Here it solves {row['ocp_solves']} "
            f"times, {row['solves_before_Xr']} of them before X_r (entered: "
            f"{_t(c['bound-stmpc']['t_enter_Xr'])}).")
    if "stmpc" in t2:
        row = t2["stmpc"]
        cs = c["stmpc"]["controller_stats"]
        it = c["stmpc"]["inter_trigger"]
        gv = cs.get("grid_violations", 0) or 0
        line = (
            f"- `stmpc` solved {row['ocp_solves']} times ({row['solves_before_Xr']} before "
            f"X_r, entered: {_t(c['stmpc']['t_enter_Xr'])}); inter-trigger times "
            f"{_f(it['min'])}-{_f(it['max'])} s (cap-T terminations: "
            f"{cs.get('cap_terminations')}, epsilon terminations: "
            f"{cs.get('proximate_terminations')}, grid violations: {gv}).")
        if dmin < ds_s:
            line += (
                f" With L = {ds['L']:.4g} the threshold theta = (r - d) e^(-L T) = "
                f"{ds['theta']:.3g} and delta_min = {dmin:.3g} s lie far below the "
                f"{ds_s:g} s sensor grid: the rule cannot be honoured on the grid, every "
                "first sample comes one grid step late and already exceeds theta, so the loop "
                f"triggers every {ds_s:g} s -- more solves than periodic MPC before X_r. "
                "This is the trigger rule's verdict on this design, not a simulator "
                "artefact (compare a run with the paper's l_f: --set lipschitz.use=paper).")
        else:
            line += (" The paper's 30 solves in 18 s mean 0.6 s per interval, close to the cap "
                     "T = 0.7 s (at least 26 if the run never entered X_r); a run that "
                     "switches to the terminal law early stops solving and gives fewer.")
        out.append(line)
    te = {n: c[n]["t_enter_Xr"] for n in t2}
    if all(v is not None for v in te.values()):
        out.append(
            "- Entering X_r: here at t = "
            + ", ".join(f"{v:.3g} s (`{n}`)" for n, v in te.items())
            + ". Read as solves *before entering X_r*, the paper's 180 periodic solves at "
            f"{dt:g} s would mean its loop needed {180 * dt:g} s to get there; constraint (10) "
            "(whose j = N instance is the terminal constraint) drives the *predicted* error "
            "into X_d within T of the first feasible solve, so in this toolkit's reading the "
            "counts before X_r are small for every controller with a feasible OCP.")
    out += [
        "",
        "The paper does not report what these counts depend on (docs/math.md §8): the control / "
        "sampling period, the simulation length, R, r (alpha), eta and the disturbance "
        "signal, whether its l_f = 1.86 is a 2-norm or P-norm constant, and the exact "
        "formulations of the comparators [31], [36], [41] (emulated here as docs/math.md §8 "
        "describes). A count that matches is therefore evidence of consistent *assumptions*, "
        "not a reproduction; a count that differs is not by itself an error of either side.",
    ]
    return out
