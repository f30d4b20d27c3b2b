"""Search the (horizon T, initial-offset fraction f) trade-off of a one-step reach design.

For a scenario (default ``paper-case1-reach``) and each control period ``T`` (``N = 1``,
``horizon.T = horizon.control_period = T``) this script

1. builds the variant with ``x0`` on the reference (``f = 0``) and runs ``certify`` (seed 0);
   from its design it sets ``terminal.alpha = exp(-c* delta_s / 2)`` (the scenario's rule,
   with that design's ``c*``) and ``lipschitz.box_halfwidth`` = the exact bounding box of
   ``{||e||_P <= r}`` over the reference rotations, + 2 % (rounded up to 4 digits);
   If that run has no ``eta_max`` (e.g. the scenario's box does not hold the design's
   ellipsoid), it is repeated at ``f = 0`` with that alpha and box first;
2. bisects ``f`` on a grid of ``1 / --f-steps`` for the largest ``f`` with ``x0`` inside the
   box and the hard OCP feasible at ``x0`` (the certify pipeline's own H5 stage and seed, on
   the fixed design: the design does not depend on ``x0``);
3. runs ``certify`` at that ``f`` with the new ``alpha`` and box at ``eta = eta_max / 2`` of
   step 1 and repeats 1-3 until ``alpha`` and the box reproduce themselves (then re-runs at
   half its own ``eta_max`` if that moved below the ``eta`` used; the verdict is monotone in
   ``eta``, so it also holds at half the final ``eta_max``);
4. for a certified result, runs ``simulate`` (``stmpc``, the scenario's seed and backend) at
   ``eta = eta_max / 2``: OCP solves before ``X_r``, soft solves, failures.

With ``--scan`` it also evaluates the step-2 predicate at every grid point up to the box limit
and records whether the feasible points form an initial segment (the bisection's assumption).

``x0 = x_d(0) + f (x0_paper - x_d(0))`` with ``x0_paper`` the x0 of ``--paper`` (default
``paper-case1``). Results go to ``--out`` (JSON) and a Markdown table on stdout. Method and the
measured table: docs/bound-forms.md §7.1.

Run (from the repository root, ~2 certify runs per period)::

    python scripts/reach_search.py --periods 0.05,0.04,0.03,0.02 --scan --out reach-search.json
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.io import atomic_write_json
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import Scenario, load_scenario
from stmpc_verify.offline.certify import certify
from stmpc_verify.offline.conditions.lipschitz import reachable_radius
from stmpc_verify.offline.reach import (
    alpha_rule,
    ellipsoid_box,
    fraction_variant_ok,
    fraction_x0,
    largest_fraction,
    reach_variant,
)
from stmpc_verify.runtime.simulate import simulate


def _summary(cert: Any) -> dict[str, Any]:
    q = cert.quantities
    emax = q.get("eta_max")
    per = q.get("eta_max_per_check") or {}
    binding = sorted(k for k, v in per.items() if isinstance(v, float) and emax
                     and v <= emax * (1 + 1e-6))
    by = {c.id: c for c in cert.checks}
    h5 = by.get("H5.toolkit")
    return {"verdict": cert.verdict, "reasons": list(cert.verdict_reasons), "eta_max": emax,
            "eta": q.get("eta"), "binding": binding, "r": q.get("r"), "d": q.get("d"),
            "c_star": q.get("c_star"), "mu": (q.get("lipschitz") or {}).get("used_mu"),
            "x0_error_P": q.get("x0_error_P"),
            "H5": None if h5 is None else {"verdict": h5.verdict, "value": h5.value},
            "lipschitz.set": by["lipschitz.set"].value if "lipschitz.set" in by else None}


def _design_rules(sc: Scenario, cert: Any, alpha_decimals: int = 6
                  ) -> tuple[Design, float, list[float]]:
    """The certificate's design, the alpha rule (rounded to ``alpha_decimals``) and the
    ellipsoid box it implies."""
    pb = build(sc)
    design = Design.from_data(cert.quantities["design"])
    alpha = alpha_rule(float(cert.quantities["c_star"]), sc.trigger.sampling_period,
                       decimals=alpha_decimals)
    box = ellipsoid_box(pb, design, reachable_radius(design.r, design.d, pb.N))
    return design, alpha, box


def search_period(base: Scenario, paper_x0: np.ndarray, T: float, *, f_steps: int,
                  seed: int, max_rounds: int, log: Any, scan: bool = False,
                  alpha_decimals: int = 6) -> dict[str, Any]:
    """Steps 1-4 of the module docstring for one control period."""
    alpha = base.terminal.alpha
    box = list(base.lipschitz.box_halfwidth)
    ref = build(reach_variant(base, T=T))
    sc = reach_variant(base, T=T, x0=fraction_x0(ref, paper_x0, 0.0))
    cert = certify(sc, seed=seed)
    out: dict[str, Any] = {"T": T, "rounds": [{"f": 0.0, "alpha": alpha, "box": box,
                                                **_summary(cert)}]}
    log(f"T={T}: f=0 {cert.verdict} eta_max={cert.quantities.get('eta_max')}")
    for _ in range(max_rounds):
        # the scenario's box may not hold this design's ellipsoid (e.g. the terminal radius
        # moved): at f = 0, take the box and alpha of the design's rules and certify again
        if cert.quantities.get("eta_max") is not None or "design" not in cert.quantities:
            break
        _, alpha0, box0 = _design_rules(sc, cert, alpha_decimals)
        if alpha0 == alpha and box0 == box:
            break
        alpha, box = alpha0, box0
        sc = reach_variant(base, T=T, x0=fraction_x0(ref, paper_x0, 0.0), alpha=alpha, box=box)
        cert = certify(sc, seed=seed)
        out["rounds"].append({"f": 0.0, "alpha": alpha, "box": box, **_summary(cert)})
        log(f"T={T}: f=0 (design's box {box}, alpha {alpha}) {cert.verdict} "
            f"eta_max={cert.quantities.get('eta_max')}")
    e_paper = np.abs(ref.error(np.asarray(paper_x0, float), 0.0))
    for _ in range(max_rounds):
        design, alpha_new, box_new = _design_rules(sc, cert, alpha_decimals)
        if design.d <= 0 or cert.quantities.get("eta_max") is None:
            out["stopped"] = "no design / no eta_max at f = 0"
            return out
        with np.errstate(divide="ignore"):
            f_box = float(np.min(np.where(e_paper > 0, np.asarray(box_new) / e_paper, np.inf)))
        ok = fraction_variant_ok(base, design.replace(d=alpha_new * design.r), T=T,
                                 paper_x0=paper_x0, box=box_new, alpha=alpha_new, seed=seed)
        probes: list[dict[str, Any]] = []

        def ok_k(k: int, ok=ok, probes=probes) -> bool:
            res, info = ok(k / f_steps)
            probes.append(json.loads(json.dumps(info, default=float)))
            log(f"  f={k / f_steps:.4f}: {'ok' if res else 'no'} {info.get('value')}")
            return res

        k_hi = min(f_steps, int(np.floor(f_box * f_steps)))
        k = largest_fraction(ok_k, k_hi) if k_hi > 0 else 0
        f = k / f_steps
        if scan:   # the bisection assumes a monotone predicate: test it on the whole grid
            feas = [j for j in range(k_hi + 1) if ok(j / f_steps)[0]]
            out["scan"] = {"k_hi": k_hi, "feasible": len(feas),
                           "initial_segment": feas == list(range(len(feas))),
                           "largest": max(feas) if feas else None}
            log(f"  scan: {out['scan']}")
        eta = 0.5 * float(cert.quantities["eta_max"])
        sc = reach_variant(base, T=T, x0=fraction_x0(ref, paper_x0, f), alpha=alpha_new,
                           box=box_new, eta=eta)
        cert = certify(sc, seed=seed)
        emax = cert.quantities.get("eta_max")
        if emax is not None and emax < eta:   # eta_max moved below the eta used: re-run
            sc = sc.with_updates({"disturbance.eta": 0.5 * emax})
            cert = certify(sc, seed=seed)
        out["rounds"].append({"f": f, "f_box": f_box, "alpha": alpha_new, "box": box_new,
                              "probes": probes, **_summary(cert)})
        log(f"T={T}: f={f} {cert.verdict} eta_max={emax} {cert.verdict_reasons}")
        _, a2, b2 = _design_rules(sc, cert, alpha_decimals)
        if a2 == alpha_new and b2 == box_new:
            break
    out["final"] = out["rounds"][-1]
    out["scenario"] = sc.to_data()
    if cert.verdict == "certified":
        pb = build(sc)
        res = simulate(pb, Design.from_data(cert.quantities["design"]), "stmpc",
                       eta=0.5 * float(cert.quantities["eta_max"]))
        s = res.summary
        out["simulate"] = {k: s[k] for k in ("ocp_solves", "solves_before_Xr", "soft_solves",
                                             "failures", "t_enter_Xr", "eta")}
        log(f"  simulate: {out['simulate']}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper-case1-reach")
    ap.add_argument("--paper", default="paper-case1", help="scenario whose x0 is the paper's")
    ap.add_argument("--periods", default="0.05,0.04,0.03,0.02")
    ap.add_argument("--f-steps", type=int, default=1000, help="f grid 1/f_steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3, help="most alpha/box rounds")
    ap.add_argument("--scan", action="store_true",
                    help="also evaluate every f on the grid up to the box limit (monotonicity)")
    ap.add_argument("--alpha-decimals", type=int, default=6,
                    help="decimals of the alpha rule (Case II's c* ~ 1.5e-3 needs 7)")
    ap.add_argument("--out", default="reach-search.json")
    a = ap.parse_args(argv)
    base = load_scenario(a.scenario)
    paper_x0 = np.asarray(load_scenario(a.paper).x0, float)
    results = []
    for T in (float(t) for t in a.periods.split(",")):
        results.append(search_period(base, paper_x0, T, f_steps=a.f_steps, seed=a.seed,
                                     max_rounds=a.rounds, scan=a.scan,
                                     alpha_decimals=a.alpha_decimals,
                                     log=lambda s: print(s, file=sys.stderr, flush=True)))
        atomic_write_json(a.out, {"scenario": a.scenario, "paper": a.paper, "seed": a.seed,
                                  "f_steps": a.f_steps, "alpha_decimals": a.alpha_decimals,
                                  "results": results})
    print("| T (s) | largest f | verdict | eta_max | binding | solves before X_r "
          "| soft / failed |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        fin = r.get("final", r["rounds"][-1])
        sim = r.get("simulate") or {}
        emax = "-" if fin["eta_max"] is None else f"{fin['eta_max']:.4g}"
        print(f"| {r['T']} | {fin['f']} | {fin['verdict']} | {emax} | "
              f"{', '.join(fin['binding'])} | {sim.get('solves_before_Xr', '-')} | "
              f"{sim.get('soft_solves', '-')} / {sim.get('failures', '-')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
