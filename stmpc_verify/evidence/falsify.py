"""The falsifier: search initial states and admissible disturbances that break P1-P5
(docs/evidence.md §3), write shrunk counterexamples, replay them, bisect on ``eta``.

Randomised search: one :func:`hypothesis.find` per property over
:func:`stmpc_verify.evidence.strategies.example_strategy`, seeded from
``SeedSequence(seed).spawn`` (one child per property; the seed is recorded), no example
database; ``find`` shrinks what it finds. Properties run in parallel with joblib processes.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stmpc_verify.core.bisect import geometric_bisect
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.evidence_text import EXCESS_UNITS, number, property_line
from stmpc_verify.core.io import atomic_write_json, atomic_write_text
from stmpc_verify.core.problem import Problem, build
from stmpc_verify.core.scenario import Scenario, scenario_from_data
from stmpc_verify.evidence.properties import PROPERTIES, TOL
from stmpc_verify.evidence.run import Example, run_example
from stmpc_verify.evidence.signals import PiecewiseSignal
from stmpc_verify.evidence.strategies import Space, example_strategy
from stmpc_verify.evidence.worst_case import (
    WORST_CASE_PROPERTIES,
    initial_states,
    worst_case_search,
)

CX_SCHEMA = "stmpc-verify/counterexample/1"
SUMMARY_SCHEMA = "stmpc-verify/falsify/1"
#: Search methods of ``falsify --method``.
METHODS: tuple[str, ...] = ("random", "worst-case", "both")
#: Replay agreement required of a counterexample (absolute, on the property's excess).
REPLAY_TOL = 1e-9


@dataclass
class Search:
    """Result of the search for one property."""

    prop: str
    examples: int = 0
    rejected: int = 0
    best: float | None = None
    found: dict[str, Any] | None = None
    seconds: float = 0.0
    seed: int = 0
    #: Examples (random and worst-case replays) in which the property had an instance.
    exercised: int = 0
    #: The optimiser's starts (docs/evidence.md §7), ``None`` if it did not run.
    worst_case: dict[str, Any] | None = None


@dataclass
class FalsifyResult:
    """All properties' searches at one ``eta``."""

    eta: float
    searches: dict[str, Search] = field(default_factory=dict)
    method: str = "both"

    @property
    def counterexamples(self) -> list[Search]:
        return [s for s in self.searches.values() if s.found is not None]


def precondition_holds(ex: Example) -> bool:
    """Precondition of P1-P4: the hard OCP is feasible at ``t_0`` (or ``x0`` is in ``X_r``)."""
    if ex.result.summary.get("dual_mode_switch") == 0.0:
        return True
    return bool(ex.result.log.trigger[0] and not ex.result.log.failed[0]
                and not ex.result.log.soft[0])


def operating_box(quantities: dict[str, Any]) -> tuple[list[float], list[float]] | None:
    """The certificate's Lipschitz operating set as an error box ``(z_lower, z_upper)`` (the
    scope of its claim; docs/evidence.md §2), or ``None`` if it is not a reference box."""
    o = (quantities.get("lipschitz") or {}).get("operating_set") or {}
    if o.get("kind") != "reference-box" or "z_lower" not in o:
        return None
    return list(o["z_lower"]), list(o["z_upper"])


def search_property(scenario_data: dict[str, Any], design_data: dict[str, Any], prop: str,
                    eta: float, budget: int, seed: int, duration: float | None,
                    backend: str | None, box: tuple[list[float], list[float]] | None = None,
                    method: str = "both", starts: int = 3, shrink: bool = True) -> Search:
    """Search for a counterexample to ``prop`` (runs in a worker process): the randomised
    search, then (``method`` ``both`` or ``worst-case``, nothing found yet) the optimiser's
    ``starts`` (:func:`stmpc_verify.evidence.worst_case.worst_case_search`). ``shrink=False``
    skips hypothesis's shrinking: the first violating example is kept (it is still replayed
    and violates the property); the eta search's probes only need to know whether one exists."""
    from hypothesis import HealthCheck, Phase, settings
    from hypothesis import find as hfind
    from hypothesis.errors import NoSuchExample

    sc = scenario_from_data(scenario_data)
    pb = build(sc)
    design = Design.from_data(design_data)
    dur = float(duration if duration is not None else sc.simulation.duration)
    space = Space(pb, design, eta, dur, box=box, near=np.asarray(sc.x0, float))
    out = Search(prop, seed=seed)
    tic = time.perf_counter()

    def violates(ex_in: tuple[np.ndarray, PiecewiseSignal]) -> bool:
        x0, sig = ex_in
        out.examples += 1
        try:
            ex = run_example(pb, design, x0, sig, duration=dur, backend=backend,
                             properties=(prop,))
        except ScenarioError:
            out.rejected += 1
            return False
        if not precondition_holds(ex):
            out.rejected += 1  # bounded rejection: counts against the budget
            return False
        r = ex.evidence.results[prop]
        out.exercised += int(r.instances > 0)
        if r.excess is not None and (out.best is None or r.excess > out.best):
            out.best = r.excess
        if out.examples % 10 == 0:
            worst = ("none reached yet" if out.best is None
                     else f"{number(out.best)} ({EXCESS_UNITS[prop]})")
            print(f"falsify {prop}: {out.examples} examples, worst excess {worst}",
                  file=sys.stderr, flush=True)
        return r.violated

    cfg = settings(max_examples=budget, database=None, deadline=None, derandomize=False,
                   phases=[Phase.generate, Phase.shrink] if shrink else [Phase.generate],
                   suppress_health_check=list(HealthCheck))
    if method in ("random", "both"):
        try:
            x0, sig = hfind(example_strategy(space), violates, settings=cfg,
                            random=random.Random(seed))
        except NoSuchExample:
            pass
        else:
            ex = run_example(pb, design, x0, sig, duration=dur, backend=backend)
            out.found = counterexample_data(sc, design, ex, prop, seed, dur,
                                            ex.result.summary["backend"])
            out.found["method"] = "random"
    if out.found is None and method in ("worst-case", "both") \
            and prop in WORST_CASE_PROPERTIES and starts > 0:
        _worst_case(sc, pb, design, prop, eta, starts, seed, dur, backend, box, out)
    out.seconds = time.perf_counter() - tic
    return out


def _worst_case(sc: Scenario, pb: Problem, design: Design, prop: str, eta: float, starts: int,
                seed: int, dur: float, backend: str | None,
                box: tuple[list[float], list[float]] | None, out: Search) -> None:
    """The optimiser's starts for ``prop``; a counterexample only if the replay violates it."""
    x0s = initial_states(pb, design, prop, np.asarray(sc.x0, float), box)
    res = worst_case_search(pb, design, prop, eta, x0s, starts, seed, dur, backend)
    for r in res:
        if r.replayed is not None:
            out.exercised += 1
    best_p = max((r.predicted for r in res), default=None)
    best_r = max((r.replayed for r in res if r.replayed is not None), default=None)
    out.worst_case = {"starts": len(res), "seed": int(seed), "best_predicted_excess": best_p,
                      "best_replayed_excess": best_r,
                      "runs": [r.to_data() for r in res]}
    hit = next((r for r in res if r.example is not None
                and r.example.evidence.results[prop].violated), None)
    if best_r is not None and (out.best is None or best_r > out.best):
        out.best = best_r
    if hit is None:
        return
    assert hit.signal is not None and hit.example is not None
    ex = run_example(pb, design, hit.example.x0, hit.signal, duration=dur, backend=backend)
    out.found = counterexample_data(sc, design, ex, prop, seed, dur,
                                    ex.result.summary["backend"])
    out.found.update(method="worst-case", predicted_excess=hit.predicted,
                     replayed_excess=out.found["excess"], target=hit.to_data())


def counterexample_data(sc: Scenario, design: Design, ex: Example, prop: str, seed: int,
                        duration: float, backend: str) -> dict[str, Any]:
    r = ex.evidence.results[prop]
    return {"schema": CX_SCHEMA, "scenario": sc.to_data(), "scenario_sha256": sc.sha256(),
            "design": design.to_data(), "eta": ex.signal.eta, "x0": ex.x0.tolist(),
            "disturbance": ex.signal.to_data(), "seed": int(seed), "duration": duration,
            "backend": backend, "property": prop, "t": r.t, "excess": r.excess,
            "tolerance": TOL[prop], "detail": r.detail,
            "properties": {p: v.to_data() for p, v in ex.evidence.results.items()}}


def falsify(scenario: Scenario, design: Design, *, eta: float | None = None, budget: int = 50,
            seed: int = 0, jobs: int = -1, duration: float | None = None,
            backend: str | None = None, properties: tuple[str, ...] = PROPERTIES,
            box: tuple[list[float], list[float]] | None = None, method: str = "both",
            starts: int = 3, shrink: bool = True) -> FalsifyResult:
    """Search counterexamples to each property in parallel (docs/evidence.md §3).

    Parameters
    ----------
    scenario : Scenario
    design : Design
    eta : float, optional
        Plant disturbance bound (default the design's ``eta``).
    budget : int
        Examples per property (rejected draws count against it).
    seed : int
        Root of ``SeedSequence(seed).spawn``: one child seed per property (recorded).
    jobs : int
        joblib worker processes (``-1``: all cores; ``1``: in this process).
    duration : float, optional
        Run length of each example (default the scenario's).
    backend : str, optional
        OCP backend.
    properties : tuple of str
        Which of P1-P5 to search.
    box : (lower, upper), optional
        Initial errors are clipped into this box (the certificate's Lipschitz operating set,
        :func:`operating_box`): the certificate claims nothing outside it.
    method : {"random", "worst-case", "both"}
        The randomised search, the optimisation-based worst case (P1, P2, P5;
        docs/evidence.md §7), or both (the worst case where the random search found nothing).
    starts : int
        Optimiser starts per property (worst case).
    shrink : bool
        Shrink what the random search finds (default); ``False`` keeps the first violating
        example (used by the probes of :func:`eta_search`, which only ask whether one exists).

    Returns
    -------
    FalsifyResult

    Raises
    ------
    ScenarioError
        For a budget below 1 or a bad ``eta``.
    """
    from joblib import Parallel, delayed

    if budget < 1:
        raise ScenarioError("budget", f"must be an integer >= 1, got {budget}")
    if method not in METHODS:
        raise ScenarioError("--method", f"expected one of {', '.join(METHODS)}, got {method!r}")
    if starts < 0:
        raise ScenarioError("--starts", f"must be an integer >= 0, got {starts}")
    e = design.eta if eta is None else float(eta)
    if not math.isfinite(e) or e < 0:
        raise ScenarioError("eta", f"must be a finite number >= 0, got {eta}")
    # one child per property of PROPERTIES, so a property's seed does not depend on the subset
    children = np.random.SeedSequence(seed).spawn(len(PROPERTIES))
    seeds = [int(children[PROPERTIES.index(p)].generate_state(1)[0]) for p in properties]
    args = [(scenario.to_data(), design.to_data(), p, e, budget, s, duration, backend, box,
             method, starts, shrink) for p, s in zip(properties, seeds, strict=True)]
    if jobs == 1 or len(args) == 1:
        found = [search_property(*a) for a in args]
    else:
        found = Parallel(n_jobs=jobs, backend="loky")(delayed(search_property)(*a) for a in args)
    res = FalsifyResult(e, {s.prop: s for s in found}, method)
    for s in found:
        print(f"falsify {property_line(s.prop, search_data(s))}", file=sys.stderr, flush=True)
    return res


def write_results(res: FalsifyResult, out: Path, scenario: Scenario, extra: dict[str, Any]
                  ) -> dict[str, Any]:
    """Write ``cx-<property>-<n>.json`` per counterexample and ``falsify.json``."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for n, s in enumerate(res.counterexamples):
        path = out / f"cx-{s.prop}-{n}.json"
        atomic_write_json(path, s.found)
        files.append(path.name)
    summary = {"schema": SUMMARY_SCHEMA, "scenario": scenario.name,
               "scenario_sha256": scenario.sha256(), "eta": res.eta, "method": res.method,
               "properties": {p: search_data(s) for p, s in res.searches.items()},
               "counterexamples": files, **extra}
    atomic_write_json(out / "falsify.json", summary)
    atomic_write_text(out / "falsify.md", falsify_markdown(summary))
    return summary


def falsify_markdown(summary: dict[str, Any]) -> str:
    """``falsify.md``: one row per property, numbers with units, "not exercised" said so."""
    from stmpc_verify.core.evidence_text import excess_text, exercised_text, outcome_text

    lines = [f"# Falsifier run: `{summary['scenario']}`", "",
             f"Scenario sha256 `{summary['scenario_sha256']}`; eta = {number(summary['eta'])} "
             "(bound on ||G w||_2, units of dx/dt); method "
             f"`{summary['method']}`; seed {summary.get('seed', 'n/a')}; budget "
             f"{summary.get('budget', 'n/a')} examples per property (docs/evidence.md §3).", "",
             "| property | examples (rejected) | exercised | worst excess | result |",
             "|---|---|---|---|---|"]
    for p, s in summary["properties"].items():
        lines.append(f"| {p} | {s['examples']} ({s['rejected']}) | {exercised_text(s)} | "
                     f"{excess_text(p, s)} | {outcome_text(s)} |")
    lines += ["", "A property that no example reached gives no evidence either way. Excess = "
              "left side - right side of the property (> its tolerance: a violation)."]
    es = summary.get("eta_search")
    if es:
        lines += ["", f"eta_falsified = {number(es.get('eta_falsified'))}, eta_max = "
                  f"{number(summary.get('eta_max'))}, ratio = {number(es.get('ratio'))}."]
    files = summary.get("counterexamples") or []
    lines += ["", "Counterexample files: " + (", ".join(f"`{f}`" for f in files) or "none")]
    return "\n".join(lines) + "\n"


def search_data(s: Search) -> dict[str, Any]:
    """Plain data of one property's search (``falsify.json``, the certificate's evidence)."""
    return {"examples": s.examples, "rejected": s.rejected, "exercised": s.exercised,
            "best_excess": s.best, "counterexample": s.found is not None,
            "method": None if s.found is None else s.found.get("method"),
            "seed": s.seed, "seconds": round(s.seconds, 3), "worst_case": s.worst_case}


def replay(path: str | Path, scenario: Scenario | None = None
           ) -> tuple[dict[str, Any], float, Example]:
    """Re-run a counterexample file (docs/evidence.md §3).

    Parameters
    ----------
    path : path
        A ``cx-<property>-<n>.json`` file.
    scenario : Scenario, optional
        If given, the file must have been found on it (same sha256).

    Returns
    -------
    data : dict
        The file's content.
    excess : float
        The property's excess in the replayed run (equal to ``data["excess"]`` to 1e-9 when
        reproduced).
    example : Example
        The replayed run.

    Raises
    ------
    ScenarioError
        If the file is unreadable, or names another scenario than ``scenario``.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ScenarioError("replay", f"cannot read {str(p)!r}: {exc}") from None
    if not isinstance(data, dict) or data.get("schema") != CX_SCHEMA:
        raise ScenarioError("replay", f"{str(p)!r} is not a counterexample file ({CX_SCHEMA})")
    if scenario is not None and scenario.sha256() != data["scenario_sha256"]:
        raise ScenarioError("replay", f"{p.name} was found on scenario sha256 "
                            f"{data['scenario_sha256'][:12]}, not on {scenario.name!r} "
                            f"({scenario.sha256()[:12]})")
    sc = scenario_from_data(data["scenario"])
    pb: Problem = build(sc)
    design = Design.from_data(data["design"])
    sig = PiecewiseSignal.from_data(data["disturbance"], pb.model.G)
    ex = run_example(pb, design, np.asarray(data["x0"], float), sig,
                     duration=data["duration"], backend=data["backend"])
    return data, float(ex.evidence.results[data["property"]].excess), ex


def eta_search(scenario: Scenario, design: Design, *, eta_hi: float, budget: int, seed: int,
               jobs: int, iterations: int = 6, duration: float | None = None,
               first: FalsifyResult | None = None,
               properties: tuple[str, ...] = PROPERTIES,
               box: tuple[list[float], list[float]] | None = None, method: str = "both",
               starts: int = 3) -> dict[str, Any]:
    """Smallest ``eta`` at which the falsifier finds a counterexample within ``budget``
    (docs/evidence.md §4): bisection in ``log eta`` between the design's ``eta`` and ``eta_hi``
    (doubled, at most 8 times, until a counterexample is found).

    Parameters
    ----------
    scenario, design : Scenario, Design
    eta_hi : float
        First upper end.
    budget, seed, jobs, duration, properties, box, method, starts
        As in :func:`falsify`.
    iterations : int
        Bisection steps after bracketing.
    first : FalsifyResult, optional
        A finished run at the design's ``eta`` (reused as the lower probe).

    Returns
    -------
    dict
        ``eta_falsified`` (``None`` if no counterexample up to the last upper end) and
        ``steps`` (every probe: ``eta``, the properties with a counterexample, details).
    """
    lo, hi = (first.eta if first is not None else design.eta), max(eta_hi, design.eta)
    steps: list[dict[str, Any]] = []

    def probe(e: float) -> bool:
        if first is not None and e == first.eta:
            r = first
        else:
            r = falsify(scenario, design, eta=e, budget=budget, seed=seed, jobs=jobs,
                        duration=duration, properties=properties, box=box, method=method,
                        starts=starts, shrink=False)
        steps.append({"eta": e, "counterexamples": [s.prop for s in r.counterexamples],
                      "methods": {s.prop: s.found["method"] for s in r.counterexamples
                                  if s.found is not None},
                      "details": {s.prop: s.found["detail"] for s in r.counterexamples
                                  if s.found is not None}})
        return bool(r.counterexamples)

    if probe(lo):
        return {"eta_falsified": lo, "steps": steps}
    for _ in range(8):
        if probe(hi):
            break
        lo, hi = hi, 2 * hi
    else:
        return {"eta_falsified": None, "steps": steps}
    # no counterexample at lo, one at hi: bisect on "no counterexample"
    _, hi = geometric_bisect(lambda e: not probe(e), lo, hi, iterations)
    return {"eta_falsified": hi, "steps": steps}
