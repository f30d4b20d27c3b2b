"""Time each stage of ``stmpc-verify certify`` (default: ``paper-case1``).

Usage::

    python benchmarks/certify.py [SCENARIO] [--repeat N]

Prints the wall time of every stage (problem, terminal ingredients, Lipschitz constants,
frame constants, Assumption 2 / H4 region evidence, H5 multi-start OCP, Theorem-1 predictions,
closed forms + eta_max + (r, eta) map) and the total. Target: the whole ``certify
paper-case1`` under 60 s on 2 cores. No files are written.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-case1")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    from stmpc_verify.certify import certify

    print(f"certify {args.scenario}  (cpus: {os.cpu_count()})")
    for k in range(args.repeat):
        tic = time.perf_counter()
        cert = certify(args.scenario)
        wall = time.perf_counter() - tic
        print(f"\nrun {k + 1}: verdict {cert.verdict}")
        total = cert.timings["total"]
        for name, sec in sorted(((n, s) for n, s in cert.timings.items() if n != "total"),
                                key=lambda x: -x[1]):
            print(f"  {name:<14} {sec:8.2f} s  {100 * sec / total:5.1f} %")
        print(f"  {'total':<14} {total:8.2f} s   (wall incl. imports/first call {wall:.2f} s)")
        lip = cert.quantities.get("lipschitz", {}).get("report", {}).get("timings", {})
        if lip:
            print("  lipschitz detail (one lipschitz_constants call): "
                  + ", ".join(f"{k} {v:.2f} s" for k, v in lip.items()))
        term = cert.quantities.get("terminal", {}).get("timings") or {}
        if term:
            print("  terminal detail: " + ", ".join(f"{k} {v:.2f} s" for k, v in term.items()))


if __name__ == "__main__":
    main()
