"""Sound Lipschitz bounds: the mpmath (natural) evaluator against the vectorised centred one.

Usage::

    python benchmarks/sound_bounds.py [SCENARIO ...] [--evaluators mpmath,centred] [--json OUT]

(``centred-nokink``: the centred evaluator without the kink branches of docs/sound-bounds.md §7.)

For each scenario (default: the five shipped designs of docs/sound-bounds.md §6) and scope
``set``, prints the sampled lower value, each evaluator's sound bound of ``l2``, ``LP``,
``mu`` with the ratios sound / sampled and sound / best attained value, and the wall time,
each evaluator at the budget ``certify`` gives it (the scenario's ``lipschitz.sound_boxes``,
else 3000 boxes for mpmath and 5000 for centred; ``--budget`` overrides) (one run each, same
process; read timings as ratios).  ``P`` and the frame are read from the shipped certificate
``certificates/SCENARIO.json`` (the terminal stage is not rerun).
"""

from __future__ import annotations

import argparse
import json
import time

DESIGNS = ("paper-case1", "paper-case1-tuned", "paper-case1-reach", "paper-case2-tuned",
           "paper-case2-reach")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(DESIGNS))
    ap.add_argument("--evaluators", default="mpmath,centred")
    ap.add_argument("--budget", type=int, default=None, help="box budget (default: scenario's)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from pathlib import Path

    import numpy as np

    from stmpc_verify import load_problem
    from stmpc_verify.offline.lipschitz import (
        MAX_BOXES_SET,
        MAX_BOXES_SET_CENTRED,
        QUANTITIES,
        refinement_focus,
    )
    from stmpc_verify.offline.lipschitz.norms import weighting
    from stmpc_verify.offline.lipschitz.sampled import draw_samples
    from stmpc_verify.offline.lipschitz.sets import matrix_function, operating_set
    from stmpc_verify.offline.lipschitz.sound import sound_bounds

    out = {}
    for name in args.scenarios:
        prob = load_problem(name)
        cert = Path(__file__).resolve().parents[1] / "certificates" / f"{name}.json"
        design = json.loads(cert.read_text())["quantities"]["design"]
        lp = prob.scenario.lipschitz
        wt = weighting(np.asarray(design["P"], float), prob.model.nx)
        oset = operating_set(prob)
        mf = matrix_function(prob, oset.kind, design["frame"])
        smp = draw_samples(prob, mf, oset, wt, lp.samples, prob.scenario.seed, along=False)
        lower = {q: float(smp.values[q].max()) for q in QUANTITIES}
        focus = refinement_focus(prob.scenario.trigger.bound)
        row = {"sampled": lower, "focus": focus}
        print(f"{name}  (focus {focus})")
        print("  sampled  " + "  ".join(f"{q} {lower[q]:8.3f}" for q in QUANTITIES))
        for label in args.evaluators.split(","):
            # "centred-nokink": the centred evaluator without the branches of §7
            ev, kinks = label.removesuffix("-nokink"), not label.endswith("-nokink")
            default = MAX_BOXES_SET_CENTRED if ev == "centred" else MAX_BOXES_SET
            budget = args.budget or lp.sound_boxes or default
            t = time.perf_counter()
            res = sound_bounds(prob, mf, oset, wt, along=False, lower=lower,
                               subdivisions=lp.subdivisions, max_boxes=budget, focus=focus,
                               evaluator=ev, kinks=kinks)
            sec = time.perf_counter() - t
            row[label] = {"values": res.values, "seconds": sec, "boxes": res.boxes_evaluated,
                       "budget": budget,
                       "lower": res.lower, "converged": res.converged}
            # ratios: sound / sampled, and sound / best attained (the larger of the sampled
            # maximum and the branch and bound's point values; docs/sound-bounds.md §7.4)
            print(f"  {label:<14} " + "  ".join(
                f"{q} {res.values[q]:8.3f} ({res.values[q] / lower[q]:.3f}, "
                f"{res.values[q] / res.lower[q]:.3f})" for q in QUANTITIES)
                + f"   {sec:6.2f} s, {res.boxes_evaluated}/{budget} boxes, best lower "
                + ", ".join(f"{q} {res.lower[q]:.3f}" for q in QUANTITIES))
        out[name] = row
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=str)


if __name__ == "__main__":
    main()
