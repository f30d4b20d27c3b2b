"""Write ``paper-case1-reach-4s.json``: the 4 s ``stmpc`` log of ``paper-case1-reach`` as the
runtime produced it *before* the block integration of the closed loop (commit f174bbc), for
``tests/runtime/test_simulate_blocks.py``.  Run once from that commit; kept for provenance::

    python tests/data/runtime/make_golden.py tests/data/runtime/paper-case1-reach-4s.json
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from stmpc_verify import load_problem
from stmpc_verify.cli.common import load_design
from stmpc_verify.core.io import to_jsonable
from stmpc_verify.runtime.simulate import simulate


def main(out: str) -> None:
    pb = load_problem("paper-case1-reach")
    design = load_design(pb, "certificates/paper-case1-reach.json")
    runs = {}
    for be in ("ipopt", "fast"):
        log = simulate(pb, design, "stmpc", duration=4.0, backend=be).log
        runs[be] = {
            "x": log.x.tolist(), "u": log.u[:-1].tolist(), "V": log.V.tolist(),
            "e_sample": {str(j): float(log.e_sample[j])
                         for j in np.flatnonzero(np.isfinite(log.e_sample))},
            "trigger": np.flatnonzero(log.trigger).tolist(),
            "sample": np.flatnonzero(log.sample).tolist(),
            "mode": log.mode.tolist(),
            "solver_status": {str(j): str(log.solver_status[j])
                              for j in np.flatnonzero(log.trigger)},
            "iterations": log.iterations.tolist(),
            "slack": {str(j): float(log.slack[j]) for j in np.flatnonzero(log.trigger)},
            "soft": np.flatnonzero(log.soft).tolist(),
            "failed": np.flatnonzero(log.failed).tolist(),
        }
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    doc = {"scenario": "paper-case1-reach", "controller": "stmpc", "duration": 4.0,
           "made_at_commit": commit, "design": to_jsonable(design.to_data()), "runs": runs}
    with open(out, "w") as fh:
        json.dump(doc, fh, separators=(",", ":"))


if __name__ == "__main__":
    main(sys.argv[1])
