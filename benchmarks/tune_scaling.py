"""Tune throughput: trials per second with 1 and 2 local workers and through a Dask cluster.

Usage::

    PYTHONPATH=. python benchmarks/tune_scaling.py [--scenario tests/data/toy-tune.toml]
                                                   [--trials 8] [--repeats 3] [--workers 2]

The same fixed trial points (drawn once from the scenario's search space with a seeded
numpy Generator) are evaluated by the tune's own trial function
(:func:`stmpc_verify.tune.trial.evaluate`) on: ``local-1`` (one worker process), ``local-N``
(N worker processes) and ``dask-N`` (a ``dask.distributed.LocalCluster`` with N worker
processes, one thread each). Every executor is warmed up first (one untimed batch: imports and
CasADi code generation are not timed), then ``--repeats`` rounds in which each executor
in turn evaluates one timed batch of ``--trials`` trials (interleaved, so that a change of
load on a shared machine hits all executors alike). Prints the median trials/s per executor,
the parallel efficiency
``tps(local-N) / (N tps(local-1))`` (goal >= 0.8 at N = 2) and the Dask overhead
``tps(local-N) / tps(dask-N) - 1`` (goal < 10 %). On a machine shared with other jobs the
efficiency is bounded by the free cores; the load average is printed beside the table.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.tune.executors import DaskExecutor, LocalExecutor
from stmpc_verify.tune.study import make_space
from stmpc_verify.tune.trial import evaluate


def _points(space: Any, n: int, seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p: dict[str, Any] = {}
        for d in space.dims:
            if d.name == "sdp_objective" and p.get("design") != "sdp":
                continue
            if d.kind == "cat":
                p[d.name] = d.choices[int(rng.integers(len(d.choices)))]
            elif d.kind == "int":
                p[d.name] = int(rng.integers(int(d.low), int(d.high) + 1))
            elif d.log:
                p[d.name] = float(np.exp(rng.uniform(np.log(d.low), np.log(d.high))))
            else:
                p[d.name] = float(rng.uniform(d.low, d.high))
        out.append(p)
    return out


def _batch(ex: Any, base: dict, updates: list[dict]) -> float:
    """Seconds to evaluate every point with at most ``ex.workers`` in flight."""
    t0 = time.perf_counter()
    pending = [ex.submit(evaluate, base, u, "design") for u in updates]
    while pending:
        done, pending = ex.wait_one(pending)
        for f in done:
            f.result()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="tests/data/toy-tune.toml")
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    sc = load_scenario(args.scenario)
    space = make_space(sc)
    pts = _points(space, args.trials, args.seed)
    updates = [space.updates(p) for p in pts]
    base = sc.to_data()
    from distributed import LocalCluster

    # all executors alive at once; repeats interleaved (round robin) so that a change of
    # the machine's load affects every executor alike
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=50)
    exs = {"local-1": LocalExecutor(1), f"local-{args.workers}": LocalExecutor(args.workers),
           f"dask-{args.workers}": DaskExecutor(cluster.scheduler_address)}
    tps: dict[str, list[float]] = {k: [] for k in exs}
    try:
        for ex in exs.values():
            _batch(ex, base, updates)  # warm-up on every worker: imports, code generation
        for _ in range(args.repeats):
            for k, ex in exs.items():
                tps[k].append(len(updates) / _batch(ex, base, updates))
    finally:
        for ex in exs.values():
            ex.close()
        cluster.close()
    med = {k: statistics.median(v) for k, v in tps.items()}
    n = args.workers
    print(f"scenario {sc.name}, {args.trials} trials x {args.repeats} repeats, seed {args.seed}, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'executor':<10}{'median trials/s':>17}{'all repeats':>30}")
    for k, v in tps.items():
        print(f"{k:<10}{med[k]:>17.3f}{'  ' + ', '.join(f'{x:.3f}' for x in v):>30}")
    eff = med[f"local-{n}"] / (n * med["local-1"])
    ovh = med[f"local-{n}"] / med[f"dask-{n}"] - 1.0
    print(f"parallel efficiency at {n} workers: {eff:.2f} (goal >= 0.8)")
    print(f"Dask overhead against local-{n}: {100 * ovh:+.1f} % (goal < 10 %)")


if __name__ == "__main__":
    main()
