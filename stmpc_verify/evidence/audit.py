"""The shipped audit (``stmpc-verify certify-audit``): every certificate and report under
``certificates/`` and ``reports/``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stmpc_verify.core.certificate import Certificate
from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import Scenario, load_scenario
from stmpc_verify.offline.certify.outputs import write_outputs
from stmpc_verify.offline.certify.pipeline import ProgressFn, certify

# -- the shipped audit ------------------------------------------------------------------------
AUDIT_CASES = ("paper-case1", "paper-case2")
#: The falsifier's evidence for every shipped certificate (docs/evidence.md §4): examples per
#: property, run length (s) and the top of the eta search.
EVIDENCE_BUDGET, EVIDENCE_DURATION, EVIDENCE_ETA_HI = 5, 4.0, 1.0
#: Worst-case optimiser starts in the probes of the eta search above the certified eta: none
#: (the randomised search alone; the probe at the certified eta, which decides the verdict,
#: keeps the worst case). On the shipped designs the worst case never lowered eta_falsified
#: (docs/evidence.md §7) and with it the audit took over 20 min per design. The eta search
#: runs for certified designs only (eta_falsified / eta_max is their conservatism); the others
#: get the falsifier at their own eta (a counterexample there is their eta_falsified).
EVIDENCE_SEARCH_STARTS = 0
#: Further built-in scenarios of each case, certified as they are (``<case><suffix>``).
AUDIT_EXTRA_SUFFIXES = ("-reach", "-sound", "-offset")


def certifiable_variant(cert: Certificate, base: Scenario) -> Scenario:
    """A variant of a computed design that the conditions can certify, derived from its
    certificate (docs/math.md §5.5):

    * ``alpha`` from the necessary condition of Assumption 3, ``alpha >= exp(-c* T / 2)``:
      ``alpha = max(base alpha, exp(-c* T / 4))`` (so A3 holds once ``delta_min >= T / 2``);
    * ``x0 = x_d(0)`` (start on the reference, where the OCP is feasible; the paper's ``x0``
      is outside the OCP's reach with the computed ``P``, H5);
    * ``eta`` is set afterwards to half of the resulting ``eta_max``.
    Every change is recorded in the scenario's ``assumptions``.

    Parameters
    ----------
    cert : Certificate
        The certificate of ``base``.
    base : Scenario
        A ``-computed`` scenario.

    Returns
    -------
    Scenario
        Named ``<base>-certifiable``.
    """
    q = cert.quantities
    T = float(q["T"])
    alpha = max(float(base.terminal.alpha), math.exp(-float(q["c_star"]) * T / 4))  # type: ignore[arg-type]
    problem = build(base)
    x0 = np.asarray(problem.reference.state(0.0), float).ravel().tolist()
    assumptions = dict(base.assumptions)
    assumptions.update({
        "terminal.alpha": f"chosen by the toolkit: exp(-c* T / 4) with c* = {q['c_star']:.4g} "
                          "of the computed P, so that Assumption 3 can hold (paper: 0.8)",
        "x0": "x_d(0): start on the reference (the paper's x0 is outside the OCP's reach "
              "with the computed P, H5 fails there)",
    })
    return base.with_updates({"name": f"{base.name}-certifiable", "terminal.alpha": alpha,
                              "terminal.d": None, "x0": x0, "assumptions": assumptions,
                              "description": f"{base.description}; toolkit-chosen alpha, "
                              "x0 on the reference, eta at half eta_max"})


def at_half_eta(cert: Certificate, sc: Scenario) -> Scenario:
    """``sc`` with ``disturbance.eta`` = half the closed-form ``eta_max`` of ``cert``.

    Parameters
    ----------
    cert : Certificate
        A certificate of ``sc`` (or of the same design).
    sc : Scenario

    Returns
    -------
    Scenario
        With the change listed in ``assumptions``.
    """
    eta = cert.quantities.get("eta_max_closed_form")
    if eta is None:
        raise SolverError("audit", "no-eta", f"{cert.name}: no eta makes the closed-form "
                          "conditions hold; no certifiable disturbance bound")
    assumptions = dict(sc.assumptions)
    assumptions["disturbance.eta"] = (f"half of eta_max = {eta:.6g} of the same design "
                                      "(the largest eta for which every required check holds)")
    return sc.with_updates({"disturbance.eta": float(eta) / 2, "assumptions": assumptions})


def audit_target(name: str) -> tuple[str, str | None]:
    """What ``certify-audit --case name`` regenerates: ``(case, None)`` for a paper case of
    :data:`AUDIT_CASES` (its whole family), ``(case, suffix)`` for one shipped scenario of a
    family (``-tuned``: re-run at half its ``eta_max`` as in the full audit;
    ``-computed`` / ``-computed-certifiable``: that pair; a suffix of
    :data:`AUDIT_EXTRA_SUFFIXES`: that scenario alone).

    Raises
    ------
    ScenarioError
        ``name`` is none of these.
    """
    from stmpc_verify.core.scenario import builtin_scenarios

    if name in AUDIT_CASES:
        return name, None
    for case in AUDIT_CASES:
        suffix = name[len(case):] if name.startswith(case) else ""
        if suffix in ("-tuned", "-computed", "-computed-certifiable") + AUDIT_EXTRA_SUFFIXES \
                and (suffix == "-computed-certifiable" or name in builtin_scenarios()):
            return case, suffix
    names = sorted(AUDIT_CASES) + sorted(n for n in builtin_scenarios()
                                         if any(n.startswith(c + "-") for c in AUDIT_CASES))
    raise ScenarioError("--case", f"{name!r} is not a case of the audit ({', '.join(names)})")


def run_audit(json_dir: Path = Path("certificates"), report_dir: Path = Path("reports"),
              cases: tuple[str, ...] = AUDIT_CASES, progress: ProgressFn | None = None,
              evidence_budget: int = EVIDENCE_BUDGET) -> dict[str, Certificate]:
    """Regenerate every shipped certificate and report (``stmpc-verify certify-audit``).

    Per case: the paper's P (``<case>``), the toolkit's computed ingredients
    (``<case>-computed``), the computed design made certifiable
    (``<case>-computed-certifiable``: :func:`certifiable_variant` at half its ``eta_max``),
    and the tuned design (``<case>-tuned``, the built-in scenario of that name: horizon,
    alpha, terminal design, Lipschitz set and x0 tuned, every change in its
    ``assumptions``). The tuned scenario ships at half its ``eta_max``; when its certificate
    finds another ``eta_max`` (code or library changes), it is re-run at half of that one.
    Built-in ``<case><suffix>`` scenarios for each suffix of :data:`AUDIT_EXTRA_SUFFIXES`
    are certified as they are.

    Parameters
    ----------
    json_dir, report_dir : Path
        Where the certificates and the report folders go.
    cases : tuple of str
        The paper cases (each with its family), or single shipped scenarios of a family
        (:func:`audit_target`).
    progress : callable, optional
        The certify progress callback.
    evidence_budget : int
        Falsifier examples per property attached to each certificate (``0``: none); the
        counterexample files go to ``report_dir/<name>/evidence/``.

    Returns
    -------
    dict
        Certificate per scenario name.
    """
    done: dict[str, Certificate] = {}

    def run(sc: Scenario) -> Certificate | None:
        try:
            cert = certify(sc, progress=progress)
        except SolverError as exc:
            print(f"{sc.name:<34} FAILED: {exc}", flush=True)
            return None
        if evidence_budget > 0:
            from stmpc_verify.evidence.attach import attach

            cert = attach(cert, evidence_budget, jobs=-1, duration=EVIDENCE_DURATION,
                          search_eta=cert.verdict == "certified",
                          search_starts=EVIDENCE_SEARCH_STARTS,
                          eta_hi=max(100 * float(cert.quantities["eta"]), EVIDENCE_ETA_HI),
                          out_dir=Path(report_dir) / sc.name / "evidence")
        write_outputs(cert, json_dir, report_dir)
        done[sc.name] = cert
        ev = cert.evidence or {}
        print(f"{sc.name:<34} {cert.verdict:<14} eta = {cert.quantities['eta']:.4g}  "
              f"eta_max = {cert.quantities.get('eta_max')}  "
              f"eta_falsified = {ev.get('eta_falsified')}  ({cert.timings['total']:.1f} s)",
              flush=True)
        return cert

    def run_certifiable(case: str) -> None:
        computed = load_scenario(f"{case}-computed")
        cert = run(computed)
        if cert is None:
            return
        variant = certifiable_variant(cert, computed)
        probe = certify(variant, progress=progress)
        try:
            half = at_half_eta(probe, variant)
        except SolverError as exc:
            print(f"{variant.name}: {exc}; its certificate at the scenario's eta is written")
            write_outputs(probe, json_dir, report_dir)
            done[variant.name] = probe
            return
        run(half)

    def run_tuned(case: str) -> None:
        from stmpc_verify.core.scenario import builtin_scenarios

        if f"{case}-tuned" not in builtin_scenarios():
            print(f"{case}-tuned: no built-in tuned scenario", flush=True)
            return
        tuned = load_scenario(f"{case}-tuned")
        cert = run(tuned)
        if cert is None:
            return
        eta_max = cert.quantities.get("eta_max")
        if eta_max is not None and not math.isclose(float(cert.quantities["eta"]),
                                                    float(eta_max) / 2, rel_tol=1e-3):
            print(f"{tuned.name}: eta_max = {eta_max:.6g} differs from the shipped one; "
                  "re-run at half of it", flush=True)
            run(at_half_eta(cert, tuned))

    def run_extra(case: str) -> None:
        from stmpc_verify.core.scenario import builtin_scenarios

        for suffix in AUDIT_EXTRA_SUFFIXES:
            if f"{case}{suffix}" in builtin_scenarios():
                run(load_scenario(f"{case}{suffix}"))

    targets = [audit_target(case) for case in cases]   # a bad name fails before any work
    for base, suffix in targets:
        if suffix is None:
            run(load_scenario(base))
            run_certifiable(base)
            run_tuned(base)
            run_extra(base)
        elif suffix == "-tuned":
            run_tuned(base)
        elif suffix in ("-computed", "-computed-certifiable"):
            run_certifiable(base)
        else:
            run(load_scenario(base + suffix))
    return done
