"""The end of a ``tune`` run: choose the best trial and write every output (docs/tune.md §6);
without a certified trial, certify the one closest to feasibility again in full."""

from __future__ import annotations

import json
from typing import Any

from stmpc_verify.tune.outputs import ETA_FRACTION, best_row, trial_rows, write_outputs
from stmpc_verify.tune.study import TuneRun

#: Exit status of :func:`finish` (as the CLI's): a certified design found, or none.
EXIT_OK, EXIT_NOT_CERTIFIED = 0, 1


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
    from stmpc_verify.core.certificate import Certificate
    from stmpc_verify.core.scenario import scenario_from_data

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
            from stmpc_verify.offline.certify import certify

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
    from stmpc_verify.core.io import atomic_write_text
    from stmpc_verify.core.scenario import scenario_from_data
    from stmpc_verify.offline.certify import certify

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
