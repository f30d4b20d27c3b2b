"""Time each stage of ``stmpc-verify certify`` (default: ``paper-case1``).

Usage::

    python benchmarks/certify.py [SCENARIO] [--repeat N] [--evaluators centred,mpmath]

Prints the wall time of every stage (problem, terminal ingredients, Lipschitz constants,
frame constants, Assumption 2 / H4 region evidence, H5 multi-start OCP, Theorem-1 predictions,
closed forms + eta_max + (r, eta) map) and the total, once per sound-bound evaluator
(``--evaluators``: the vectorised ``centred`` default and the ``mpmath`` reference of
docs/sound-bounds.md, in the same process, so the ratio is meaningful), then the median per
stage over the repeats. Target: ``certify paper-case1`` under 5 s on 2 cores. No files are
written.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-case1")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--evaluators", default="centred")
    args = ap.parse_args()

    import statistics

    import stmpc_verify.offline.lipschitz as lip_mod
    from stmpc_verify.offline.certify import certify

    print(f"certify {args.scenario}  (cpus: {os.cpu_count()})")
    runs: dict[str, list[dict[str, float]]] = {}
    for k in range(args.repeat):
        for ev in args.evaluators.split(","):
            lip_mod.SOUND_EVALUATOR = ev
            lip_mod._REPORT_CACHE.clear()
            tic = time.perf_counter()
            cert = certify(args.scenario)
            wall = time.perf_counter() - tic
            runs.setdefault(ev, []).append(dict(cert.timings))
            print(f"\nrun {k + 1} (sound evaluator {ev}): verdict {cert.verdict}")
            _print_run(cert, wall)
    print("\nmedians per stage (s): " + "  ".join(runs))
    stages = sorted({n for rs in runs.values() for r in rs for n in r})
    for name in stages:
        meds = [statistics.median(r.get(name, 0.0) for r in rs) for rs in runs.values()]
        print(f"  {name:<14} " + "  ".join(f"{m:8.2f}" for m in meds))


def _print_run(cert, wall: float) -> None:  # noqa: ANN001
    total = cert.timings["total"]
    for name, sec in sorted(((n, s) for n, s in cert.timings.items() if n != "total"),
                            key=lambda x: -x[1]):
        print(f"  {name:<14} {sec:8.2f} s  {100 * sec / total:5.1f} %")
    print(f"  {'total':<14} {total:8.2f} s   (wall incl. imports/first call {wall:.2f} s)")
    lip = cert.quantities.get("lipschitz", {})
    timings = lip.get("report", {}).get("timings", {})
    if timings:
        print("  lipschitz detail (one lipschitz_constants call): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in timings.items()))
        print("  sound set: " + ", ".join(f"{q} {lip[q].get('sound_set')}" for q in
                                          ("l2", "LP", "mu")))
    term = cert.quantities.get("terminal", {}).get("timings") or {}
    if term:
        print("  terminal detail: " + ", ".join(f"{k} {v:.2f} s" for k, v in term.items()))

if __name__ == "__main__":
    main()
