"""Wall time of the 18 s closed loops of the shipped scenarios per controller and OCP backend.

Usage::

    python benchmarks/closed_loop.py [--scenarios paper-case1,paper-case1-reach,paper-case2-reach]
                                     [--repeats 5] [--duration 18] [--backends ipopt,fast]
                                     [--controllers stmpc] [--compare] [--single-steps]
                                     [--against DIR] [--json OUT]

Design of each scenario: its shipped certificate ``certificates/<name>.json`` when it exists
(the certified design the runtime ships; a certificate issued for another scenario sha256 is
used as recorded and said so), else computed from the scenario (``paper-case1``: the computed
L, as the issue's figure). For every scenario, controller and backend: the **first run**
(builds the OCPs, loads or compiles the generated C code, builds the held-step and frame
functions of the run: the build cost) is timed alone; then ``--repeats`` warm runs, whose
**median** wall time is reported with the ratio to the first backend (the baseline, IPOPT by
default) in the same run, the ratio to real time, and the median of each component of
:attr:`stmpc_verify.runtime.simulate.SimResult.timing`: ``solver`` (OCP solves), ``plant`` (plant
integration), ``pred`` (nominal prediction ``x_hat``), ``ctrl`` (trigger rule, terminal law,
logging, the re-check of each solution, OCP cache lookup), ``setup`` (reference and
disturbance rows, controller) and ``post`` (errors, ``V``, summary).  ``--single-steps`` adds
the same runs with one plant step per CasADi call (``simulate(..., blocks=False)``: the
ablation of the block integration; identical logs).  ``--compare`` times
:func:`stmpc_verify.runtime.compare.run_compare` (four controllers, ``compare <scenario>`` without
writing files) per backend.  ``--against DIR`` also times the ``stmpc`` runs (and
``compare``) with the package of another checkout (``DIR/stmpc_verify``, e.g. ``git archive
f174bbc stmpc_verify | tar -x -C DIR``: the runtime before the block integration), in a child
process right before the same runs of this checkout, and prints the ratio (same machine, same
minute).  The load average is printed before and after.

Targets (issue 12): the 18 s ``stmpc`` run of a certified design that uses the MPC under 0.3 s
with the fast backend; ``compare paper-case1`` under 3 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from stmpc_verify import load_problem
from stmpc_verify.cli.simulate import load_design
from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.io import atomic_write_json
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.compare import run_compare
from stmpc_verify.runtime.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
COMPONENTS = ("solver", "plant", "prediction", "controller", "setup", "post")


def scenario_design(name: str) -> tuple[Problem, Design, str]:
    """The scenario, its design and where the design came from."""
    pb = load_problem(name)
    cert = ROOT / "certificates" / f"{name}.json"
    if not cert.exists():
        return pb, load_design(pb, None), "computed from the scenario"
    try:
        return pb, load_design(pb, str(cert)), f"certificates/{cert.name}"
    except ScenarioError as exc:  # sha256 differs (schema moved): say so, use it as recorded
        data = load_certificate(str(cert)).quantities["design"]
        return pb, Design.from_data(data), f"certificates/{cert.name} AS RECORDED ({exc})"


def time_runs(pb: Problem, design: Design, controller: str, backend: str, duration: float,
              repeats: int, blocks: bool = True) -> dict[str, Any]:
    """First run and the medians of ``repeats`` warm runs."""
    t0 = time.perf_counter()
    simulate(pb, design, controller, duration=duration, backend=backend, blocks=blocks)
    first = time.perf_counter() - t0
    walls, comps, res = [], {k: [] for k in COMPONENTS}, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = simulate(pb, design, controller, duration=duration, backend=backend,
                       blocks=blocks)
        walls.append(time.perf_counter() - t0)
        for k in COMPONENTS:
            comps[k].append(res.timing[k])
    assert res is not None
    s = res.summary
    return {"first_s": first, "median_s": statistics.median(walls), "min_s": min(walls),
            "max_s": max(walls), "components_s": {k: statistics.median(v)
                                                  for k, v in comps.items()},
            "ocp_solves": s["ocp_solves"], "backend_fallbacks": s.get("backend_fallbacks", 0),
            "t_enter_Xr": s["t_enter_Xr"], "failures": s["failures"]}


def child_times(directory: str, name: str, backend: str, duration: float, repeats: int,
                compare: bool = False) -> dict[str, float]:
    """``first_s`` and ``median_s`` of the ``stmpc`` runs (``compare``: of ``run_compare``)
    with the package in ``directory``."""
    env = {**os.environ, "PYTHONPATH": str(Path(directory).resolve())}
    cmd = [sys.executable, __file__, "--child", "--scenarios", name, "--backends", backend,
           "--duration", str(duration), "--repeats", str(repeats)]
    if compare:
        cmd.append("--compare")
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_child(args: argparse.Namespace) -> None:
    """``--child``: plain ``simulate`` timing with whatever ``stmpc_verify`` is importable."""
    pb, design, _ = scenario_design(args.scenarios)

    def once() -> None:
        if args.compare:
            run_compare(pb, design, duration=args.duration, backend=args.backends)
        else:
            simulate(pb, design, "stmpc", duration=args.duration, backend=args.backends)

    t0 = time.perf_counter()
    once()
    first = time.perf_counter() - t0
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        once()
        walls.append(time.perf_counter() - t0)
    print(json.dumps({"first_s": first, "median_s": statistics.median(walls)}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="paper-case1,paper-case1-reach,paper-case2-reach")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=18.0)
    ap.add_argument("--backends", default="ipopt,fast")
    ap.add_argument("--controllers", default="stmpc")
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--single-steps", action="store_true")
    ap.add_argument("--against", default=None, metavar="DIR")
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        run_child(args)
        return
    backends = args.backends.split(",")
    out: dict[str, Any] = {"load_before": os.getloadavg(), "duration": args.duration,
                           "repeats": args.repeats, "baseline": backends[0], "runs": [],
                           "compare": []}
    print(f"load average {os.getloadavg()[0]:.2f}; {args.duration:g} s runs; medians of "
          f"{args.repeats} warm runs; baseline {backends[0]}; times in s")
    hdr = (f"{'scenario':<18} {'controller':<11} {'backend':<12} {'first':>6} {'warm':>7} "
           f"{'base/x':>6} {'x real':>6} {'solves':>6} {'fb':>3} "
           + " ".join(f"{k[:6]:>7}" for k in COMPONENTS))
    for name in args.scenarios.split(","):
        pb, design, source = scenario_design(name)
        print(f"\n{name}: design {source}; L = {design.L:.4g}, bound {design.bound}, "
              f"delta_min = {design.delta_min:.3g} s")
        print(hdr)
        for ctrl in args.controllers.split(","):
            base = None
            variants = [(be, True) for be in backends]
            if args.single_steps:
                variants += [(be, False) for be in backends]
            for be, blocks in variants:
                old = None
                if args.against and ctrl == "stmpc" and blocks:
                    old = child_times(args.against, name, be, args.duration, args.repeats)
                r = time_runs(pb, design, ctrl, be, args.duration, args.repeats, blocks)
                base = base or r["median_s"]
                label = be if blocks else f"{be}/single"
                c = r["components_s"]
                print(f"{name:<18} {ctrl:<11} {label:<12} {r['first_s']:>6.3f} "
                      f"{r['median_s']:>7.4f} {base / r['median_s']:>6.1f} "
                      f"{args.duration / r['median_s']:>6.0f} {r['ocp_solves']:>6d} "
                      f"{r['backend_fallbacks']:>3d} "
                      + " ".join(f"{c[k]:>7.4f}" for k in COMPONENTS))
                if old is not None:
                    print(f"{'':<18} {'':<11} {'(against)':<12} {old['first_s']:>6.3f} "
                          f"{old['median_s']:>7.4f}  -> this checkout "
                          f"{old['median_s'] / r['median_s']:.1f}x faster ({args.against})")
                    r["against"] = {"dir": args.against, **old}
                out["runs"].append({"scenario": name, "controller": ctrl, "backend": be,
                                    "blocks": blocks, "design": source, **r})
        if args.compare:
            base = None
            for be in backends:
                old = None
                if args.against:
                    old = child_times(args.against, name, be, args.duration,
                                      max(1, args.repeats), compare=True)
                run_compare(pb, design, duration=args.duration, backend=be)  # build
                walls = []
                for _ in range(max(1, args.repeats)):
                    t0 = time.perf_counter()
                    run_compare(pb, design, duration=args.duration, backend=be)
                    walls.append(time.perf_counter() - t0)
                w = statistics.median(walls)
                base = base or w
                print(f"compare {name} (4 controllers) {be:<6} warm median {w:.3f} s, "
                      f"{base / w:.1f}x the baseline"
                      + ("" if old is None else f"; against: {old['median_s']:.3f} s, this "
                         f"checkout {old['median_s'] / w:.1f}x faster"))
                out["compare"].append({"scenario": name, "backend": be, "median_s": w,
                                       "against": old})
    out["load_after"] = os.getloadavg()
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    if args.json:
        atomic_write_json(Path(args.json), out)


if __name__ == "__main__":
    main()
