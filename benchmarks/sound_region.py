"""Sound level of Assumption 2(2): the ray-wise bound against the origin Taylor bound.

Usage::

    python benchmarks/sound_region.py [SCENARIO ...] [--seconds 90] [--json OUT]
    python benchmarks/sound_region.py paper-case1-reach --evals 2000000 --bounds taylor
    python benchmarks/sound_region.py paper-case1-reach --evals 200000 --bounds taylor \
        --workers 1,2 --repeat 3

For each design (default: ``paper-case1-reach``, ``paper-case2-reach``), with ``P``, ``K`` and
the frame of the shipped certificate ``certificates/SCENARIO.json`` and the worst-case-search
radius of that certificate as the target, runs both branch and bounds of
docs/sound-region.md (``sound_radius``, §2-§6; ``taylor_radius``, §10) for the same wall-clock
budget, one after the other in one process, and prints the proved radius, the leaf
evaluations, the ratio of the target to the proved radius and why each stopped. Read the
radii as "proved within this budget on this machine": both searches are anytime, and a
longer budget never proves less. With ``--evals N`` the budget is ``N`` leaf evaluations
instead (deterministic: the same radius on every machine; the seconds column is then the
machine's time for them), as a scenario's ``terminal.sound_evals`` sets it. ``--workers 1,2``
runs the Taylor bound with each worker count (docs/sound-region.md §10.5) in the same run, and
``--repeat K`` repeats every run; the table then gives the median seconds, the ratio to the
first worker count's median, and whether every run proved the same radius with the same leaf
evaluations as the first run of the first worker count (with ``--evals``, they must).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DESIGNS = ("paper-case1-reach", "paper-case2-reach")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(DESIGNS))
    ap.add_argument("--seconds", type=float, default=90.0)
    ap.add_argument("--evals", type=int, default=None,
                    help="leaf evaluations per bound instead of --seconds (deterministic)")
    ap.add_argument("--bounds", default="ray,taylor", help="comma list of ray, taylor")
    ap.add_argument("--workers", default="1",
                    help="comma list of worker counts for the Taylor bound (e.g. 1,2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (median)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import numpy as np

    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario
    from stmpc_verify.offline.terminal.region_sound import sound_radius
    from stmpc_verify.offline.terminal.region_taylor import taylor_radius
    from stmpc_verify.offline.terminal.system import terminal_system

    rows = []
    for name in args.scenarios:
        q = json.loads(Path(f"certificates/{name}.json").read_text())["quantities"]
        P, K = np.array(q["P"]), np.array(q["K"])
        target = float(q["region"]["r_by_level"]["worst-case-search"])
        system = terminal_system(build(load_scenario(name)), q["frame"])
        for key, label, fn in (("ray", "ray (§2-§6)", sound_radius),
                               ("taylor", "taylor (§10)", taylor_radius)):
            if key not in args.bounds.split(","):
                continue
            counts = [int(w) for w in args.workers.split(",")] if key == "taylor" else [1]
            base = ref = None
            for w in counts:
                kw = {"workers": w} if key == "taylor" else {}
                runs = []
                for _ in range(max(1, args.repeat)):
                    if args.evals is None:
                        runs.append(fn(system, P, K, target, time_budget=args.seconds, **kw))
                    else:
                        runs.append(fn(system, P, K, target, time_budget=1e9,
                                       max_evals=args.evals, **kw))
                res = runs[0]
                med = float(np.median([x.get("time") for x in runs]))
                base = med if base is None else base
                ref = (res.get("r"), res.get("evals")) if ref is None else ref
                same = all((x.get("r"), x.get("evals")) == ref for x in runs)
                rows.append({"design": name, "bound": label, "workers": w, "target": target,
                             "r": res.get("r"), "evals": res.get("evals"), "time": med,
                             "ratio": med / base, "same": same,
                             "stopped": res.get("stopped") or res.get("reason")})
    budget = f"{args.seconds:g} s" if args.evals is None else f"{args.evals} leaf evaluations"
    print(f"| design | bound | workers | r_wc | proved r | r_wc / r | leaf evaluations | "
          f"median seconds | ratio | same r and leaves |  (budget {budget} each, "
          f"{max(1, args.repeat)} run(s))")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for x in rows:
        ratio = "-" if not x["r"] else f"{x['target'] / x['r']:.1f}"
        r = "-" if x["r"] is None else f"{x['r']:.4g}"
        print(f"| {x['design']} | {x['bound']} | {x['workers']} | {x['target']:.4g} | {r} | "
              f"{ratio} | {x['evals']} | {x['time']:.1f} | {x['ratio']:.2f} | "
              f"{'yes' if x['same'] else 'NO'} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
