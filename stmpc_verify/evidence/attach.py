"""The certificate's ``evidence`` section (docs/evidence.md §4).

:func:`attach` runs the falsifier on a certificate's design at its certified ``eta`` (and,
optionally, bisects on ``eta``), records what was exercised and found, and re-decides the
verdict with :func:`stmpc_verify.core.certificate.certificate_verdict`: a counterexample at the
certified ``eta`` makes ``certified`` impossible.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stmpc_verify.core.certificate import Certificate, certificate_verdict
from stmpc_verify.core.design import Design
from stmpc_verify.core.scenario import scenario_from_data
from stmpc_verify.evidence.falsify import (
    FalsifyResult,
    eta_search,
    falsify,
    operating_box,
    search_data,
    write_results,
)
from stmpc_verify.evidence.properties import STATE_PROPERTIES

METHOD = ("falsifier: hypothesis search (one find per property, shrinking) over initial states "
          "in and outside X_r and near x0, and admissible piecewise-constant, bang-bang, "
          "sinusoidal and zero disturbances; then a CasADi worst case over piecewise-constant "
          "disturbance sequences (P1, P2, P5), replayed in closed loop; P1-P5 checked on the "
          "running STMPC (docs/evidence.md)")
#: Worst-case optimiser starts per property in the attached evidence (the audit runs on about
#: 12 certificates and every probe of the eta search; each start is one IPOPT solve and one
#: closed-loop replay).
ATTACH_STARTS = 2
#: ... and per property in each probe of the eta search (it probes about 8 etas).
ATTACH_SEARCH_STARTS = 1


def evidence_section(res: FalsifyResult, *, budget: int, seed: int, eta_max: float | None,
                     duration: float | None, files: list[str] | None = None,
                     search: dict[str, Any] | None = None) -> dict[str, Any]:
    """Plain data of the ``evidence`` section from a falsifier run at the certified eta."""
    files = files or []
    cxs = []
    for n, s in enumerate(res.counterexamples):
        assert s.found is not None
        cxs.append({"property": s.prop, "file": files[n] if n < len(files) else None,
                    "eta": res.eta, "at_certified_eta": True, "t": s.found["t"],
                    "excess": float(s.found["excess"]), "detail": s.found["detail"],
                    "method": s.found.get("method"),
                    "predicted_excess": s.found.get("predicted_excess")})
    if search is not None:
        ef = search.get("eta_falsified")
    else:
        ef = res.eta if cxs else None
    return {"method": METHOD, "search_method": res.method, "eta": res.eta,
            "budget": int(budget), "seed": int(seed), "duration": duration,
            "properties": {p: search_data(s) for p, s in res.searches.items()},
            "counterexamples": cxs, "eta_max": eta_max, "eta_falsified": ef,
            "ratio": (ef / eta_max) if (ef is not None and eta_max) else None,
            "eta_search": search}


def attach(cert: Certificate, budget: int = 20, *, seed: int = 0, jobs: int = -1,
           search_eta: bool = False, eta_hi: float | None = None,
           out_dir: str | Path | None = None, duration: float | None = None,
           method: str = "both", starts: int = ATTACH_STARTS,
           search_starts: int = ATTACH_SEARCH_STARTS) -> Certificate:
    """A copy of ``cert`` with its ``evidence`` section and the re-decided verdict.

    Parameters
    ----------
    cert : Certificate
    budget : int
        Examples per property.
    seed : int
        Search seed (recorded).
    jobs : int
        joblib worker processes (``-1``: all cores).
    search_eta : bool
        Also bisect on ``eta`` (``eta_falsified``, over the state properties P1-P5 -- P2r, the
        trigger rule's bookkeeping, fails as soon as the grid cannot honour the rule, which the
        certificate's ``trigger.grid`` check bounds; upper end ``eta_hi``, default 100 x eta).
    out_dir : path, optional
        Where the counterexample files ``cx-<property>-<n>.json`` go (none written without).
    duration : float, optional
        Run length of each example (default: the scenario's).
    method : {"random", "worst-case", "both"}
        Search method (docs/evidence.md §7).
    starts : int
        Worst-case optimiser starts per property at the certified ``eta`` (the probe that
        decides the verdict).
    search_starts : int
        Worst-case starts per property in the other probes of the eta search (bounds the
        audit's cost).

    Returns
    -------
    Certificate
        A copy with the ``evidence`` section; its verdict re-decided by
        :func:`stmpc_verify.core.certificate.certificate_verdict`.
    """
    sc = scenario_from_data(cert.scenario)
    design = Design.from_data(cert.quantities["design"])
    eta_max = cert.quantities.get("eta_max")
    box = operating_box(cert.quantities)
    res = falsify(sc, design, eta=design.eta, budget=budget, seed=seed, jobs=jobs,
                  duration=duration, box=box, method=method, starts=starts)
    search = None
    if search_eta:
        hi = eta_hi if eta_hi is not None else 100 * max(design.eta, 1e-12)
        # without optimiser starts the probes are the randomised search alone: say so
        search_method = method if search_starts > 0 else "random"
        search = eta_search(sc, design, eta_hi=hi, budget=budget, seed=seed, jobs=jobs,
                            duration=duration, first=res, box=box,
                            properties=STATE_PROPERTIES, method=search_method,
                            starts=search_starts)
        search.update(method=search_method, starts=int(search_starts))
    files: list[str] = []
    if out_dir is not None:
        summary = write_results(res, Path(out_dir), sc, {"certificate": cert.name})
        files = list(summary["counterexamples"])
    ev = evidence_section(res, budget=budget, seed=seed, eta_max=eta_max, duration=duration,
                          files=files, search=search)
    verdict, reasons = certificate_verdict(cert.checks, design.bound, ev)
    data = cert.to_data()
    data.update(evidence=ev, verdict=verdict, verdict_reasons=reasons)
    return Certificate.from_data(data)
