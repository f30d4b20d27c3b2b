"""Wall time of an 18 s closed-loop run of ``paper-case1`` per controller and OCP backend.

Usage::

    python benchmarks/closed_loop.py [--repeats 3] [--duration 18] [--backends ipopt,fast]
                                     [--controllers stmpc,...] [--lipschitz computed|paper]
                                     [--certificate CERT] [--compare]

For every backend and controller: one warm-up run (builds and caches the OCPs, compiles the
C code once per machine), then ``--repeats`` timed runs; prints the median wall time, the
ratio to real time (``duration / wall``), the ratio to the first backend (the baseline, IPOPT
by default) in the same run, the OCP solves, IPOPT fallbacks of the fast backend, the time
inside the solver calls (summed ``solve_time``) and the rest (plant integration, prediction,
trigger logic, logging, the numpy re-check of each solution).  ``--compare`` also times
:func:`stmpc_verify.compare.run_compare` (all four controllers, ``compare paper-case1``
without writing files) per backend.  Targets (issue 12): ``stmpc`` under 0.3 s with the fast
backend; ``compare`` under 3 s.
"""

from __future__ import annotations

import argparse
import statistics
import time

from stmpc_verify import load_problem
from stmpc_verify.compare import ORDER, run_compare
from stmpc_verify.problem import build
from stmpc_verify.runtime_cli import load_design
from stmpc_verify.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=18.0)
    ap.add_argument("--backends", default="ipopt,fast")
    ap.add_argument("--lipschitz", choices=["computed", "paper"], default="computed")
    ap.add_argument("--certificate", default=None)
    ap.add_argument("--controllers", default=",".join(ORDER))
    ap.add_argument("--compare", action="store_true")
    args = ap.parse_args()

    pb = load_problem("paper-case1")
    if args.lipschitz != pb.scenario.lipschitz.use:
        pb = build(pb.scenario.with_updates({"lipschitz.use": args.lipschitz}))
    t0 = time.perf_counter()
    design = load_design(pb, args.certificate)
    t_design = time.perf_counter() - t0
    backends = args.backends.split(",")
    print(f"paper-case1, {args.duration:g} s, L = {design.L:.4g} ({design.L_source}), "
          f"delta_min = {design.delta_min:.3g} s; design computed in {t_design:.2f} s (not "
          f"included below); medians of {args.repeats} runs; baseline {backends[0]}")
    print(f"{'controller':<12} {'backend':<7} {'wall (s)':>9} {'x real':>7} {'base/x':>7} "
          f"{'solves':>6} {'fallb.':>6} {'solver (s)':>10} {'other (s)':>9} {'first (s)':>9}")
    for name in args.controllers.split(","):
        base = None
        for be in backends:
            t0 = time.perf_counter()
            simulate(pb, design, name, duration=args.duration, backend=be)
            first = time.perf_counter() - t0
            walls, solver, res = [], [], None
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                res = simulate(pb, design, name, duration=args.duration, backend=be)
                walls.append(time.perf_counter() - t0)
                solver.append(res.summary["solve_time"]["total"])
            assert res is not None
            w, sv = statistics.median(walls), statistics.median(solver)
            base = base or w
            s = res.summary
            print(f"{name:<12} {be:<7} {w:>9.3f} {args.duration / w:>7.1f} {base / w:>7.1f} "
                  f"{s['ocp_solves']:>6d} {s.get('backend_fallbacks', 0):>6d} {sv:>10.3f} "
                  f"{w - sv:>9.3f} {first:>9.3f}")
    if args.compare:
        base = None
        for be in backends:
            walls = []
            for _ in range(max(1, args.repeats)):
                t0 = time.perf_counter()
                run_compare(pb, design, duration=args.duration, backend=be)
                walls.append(time.perf_counter() - t0)
            w = statistics.median(walls)
            base = base or w
            print(f"compare (4 controllers) {be:<7} wall median {w:.3f} s, {base / w:.1f}x "
                  f"the baseline")


if __name__ == "__main__":
    main()
