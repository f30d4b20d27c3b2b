"""The certify pipeline: scenario in, :class:`~stmpc_verify.core.certificate.Certificate` out.

Stages (each timed; each reported to the ``progress`` callback, whose display lives in the
CLI layer), one module per stage in this package:

1. ``problem``   -- build the scenario's problem;
2. ``terminal``  -- terminal ingredients ``P``, ``K``
   (:func:`stmpc_verify.offline.terminal.design_terminal`);
3. ``lipschitz`` -- the trigger's ``L`` and the full report ``l2``, ``L_P``, ``mu``;
4. ``region``    -- Assumption 2 on ``X_r`` (sampled / worst-case search / sound), the
   structural check, H4;
5. ``h5``        -- initial feasibility of the OCP (multi-start) and the soft slack;
6. ``theorem1``  -- optimal predictions from points just outside ``X_r``;
7. ``closed-forms`` -- every eta-dependent check, ``eta_max`` (bisection) and the
   ``(r, eta)`` map;

then the verdict (:func:`stmpc_verify.core.certificate.certificate_verdict`). A stage whose engine
is missing or fails leaves its checks ``inconclusive`` with the reason, never ``holds``.

With ``fail_fast`` the pipeline stops after the first stage at which a required check fails;
the required checks not yet evaluated are then ``inconclusive`` ("not computed: fail-fast").

The shipped audit is :mod:`stmpc_verify.evidence.audit`, the ``eta_max`` search and the
``(r, eta)`` map :mod:`stmpc_verify.offline.certify.eta_search`.
"""

from __future__ import annotations

import platform
from importlib import metadata
from pathlib import Path

from stmpc_verify.core.certificate import (
    CERTIFICATE_SCHEMA,
    Certificate,
    Check,
    certificate_verdict,
    inconclusive_check,
    required_checks,
)
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import Scenario, load_scenario
from stmpc_verify.core.stages import ProgressCallback
from stmpc_verify.core.stages import Stages as _Stages
from stmpc_verify.core.version import __version__
from stmpc_verify.offline.certify.closed_forms import (
    closed_forms,
    overflow_inputs,
    overflow_reason,
    quantities,
)
from stmpc_verify.offline.certify.common import THEOREM1_SAMPLES, VERSIONED, seeds
from stmpc_verify.offline.certify.eta_search import eta_and_map
from stmpc_verify.offline.certify.h5_stage import h5_stage
from stmpc_verify.offline.certify.lipschitz_stage import lipschitz_report, set_checks
from stmpc_verify.offline.certify.region_stage import region_stage
from stmpc_verify.offline.certify.results import ClosedFormStage, StageResult, merged
from stmpc_verify.offline.certify.terminal_stage import (
    frame_constants,
    sdp_settings,
    terminal_ingredients,
)
from stmpc_verify.offline.certify.theorem1_stage import theorem1_stage
from stmpc_verify.offline.design import design_from_terminal


def versions() -> dict[str, str]:
    """Versions of Python, this package and every package in :data:`VERSIONED`."""
    out = {"stmpc-verify": __version__, "python": platform.python_version()}
    for pkg in VERSIONED:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


#: ``progress(stage, text, seconds)``: ``seconds`` is ``None`` when the stage starts (the
#: timer is :class:`stmpc_verify.core.stages.Stages`, the display
#: :class:`~stmpc_verify.cli.progress.Progress`).
ProgressFn = ProgressCallback

FAIL_FAST_REASON = "not computed: fail-fast (an earlier stage failed a required check)"


class _FailFast(Exception):
    """Raised inside the pipeline to stop after a stage that failed a required check."""


def _required_failed(checks: list[Check], bound: str) -> list[str]:
    req = required_checks(bound)
    return [c.id for c in checks if c.id in req and c.verdict == "fails"]


def _no_eta_max(blocker: str) -> dict[str, object]:
    """No ``eta_max`` was computed (fail-fast, overflow): the quantities that say why."""
    return {"eta_max": None, "eta_max_closed_form": None, "eta_max_per_check": {},
            "eta_max_blockers": [blocker]}


def _not_evaluated(checks: list[Check], bound: str, reason: str) -> StageResult:
    """Every required check the pipeline did not reach, ``inconclusive`` with ``reason``
    (never ``holds``)."""
    done = {c.id for c in checks}
    return StageResult(checks=[inconclusive_check(
        id=cid, condition=cid, form="toolkit", title=cid, equation="", formula="", sense="<=",
        method="not evaluated", reason=reason) for cid in required_checks(bound)
        if cid not in done])


def _without_theorem1(stage: StageResult) -> StageResult:
    """A closed-forms probe's checks without the Theorem-1 ones (the probe has no OCP)."""
    return StageResult(checks=[c for c in stage.checks if not c.id.startswith("theorem1")])


def certify(scenario: Scenario | str | Path, *, seed: int | None = None,
            fail_fast: bool = False, progress: ProgressFn | None = None) -> Certificate:
    """Certify a scenario: run every stage, evaluate every check, decide the verdict.

    Each stage is a function from typed inputs to a frozen result
    (:mod:`stmpc_verify.offline.certify.results`); the certificate carries the checks,
    quantities and notes of the stages in order.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A validated scenario, a built-in name or a path.
    seed : int, optional
        Overrides ``scenario.seed`` (recorded in the certificate).
    fail_fast : bool
        Stop after the first stage at which a required check fails (the verdict is then
        ``not-certified``; required checks not evaluated are ``inconclusive`` with the reason
        :data:`FAIL_FAST_REASON`). For searches such as ``stmpc-verify tune``.
    progress : callable, optional
        ``progress(stage, text, seconds)`` at the start (``seconds = None``) and end of each
        stage.

    Returns
    -------
    Certificate

    Raises
    ------
    ScenarioError
        Bad input.
    """
    st = _Stages(progress)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if seed is not None:
        if seed < 0:
            raise ScenarioError("seed", "must be >= 0")
        sc = sc.with_updates({"seed": int(seed)})
    seed = sc.seed
    s_region, s_h5, s_thm = seeds(seed, 3)
    bound = sc.trigger.bound
    results: list[StageResult] = []
    extra: dict[str, object] = {}       # quantities that override the stages' (no eta_max)
    notes: list[str] = []
    design = fc = term = None
    inp = probe = None
    overflow: list[str] = []

    def checks_so_far() -> list[Check]:
        return merged(results)[0]

    def gate() -> None:
        if fail_fast and _required_failed(checks_so_far(), bound):
            raise _FailFast

    def probe_closed_forms() -> ClosedFormStage:
        """The closed forms before the OCP stages; past the double range only their inputs
        (the reason in ``overflow``)."""
        mu_label = lip.mu_source
        try:
            return closed_forms(problem, design, fc, {"reason": FAIL_FAST_REASON}, mu_label)
        except OverflowError as exc:
            overflow.append(overflow_reason(problem, design, exc))
            return overflow_inputs(problem, design, fc, {"reason": FAIL_FAST_REASON}, mu_label)

    try:
        with st.stage("problem", f"building {sc.name}"):
            problem = build(sc)
        with st.stage("terminal", f"terminal ingredients ({sc.terminal.design})"):
            term_stage = terminal_ingredients(problem)
        results.append(term_stage)
        term = term_stage.term
        with st.stage("lipschitz", "l2, L_P, mu: sampled, EVT, sound"):
            lip = lipschitz_report(problem, term, seed)
        results.append(lip)
        design = design_from_terminal(problem, term, lip.L, lip.evidence, lip.source,
                                      mu=lip.mu, mu_evidence=lip.mu_evidence)
        results.append(set_checks(problem, design, lip.report))
        with st.stage("frame", "eigenvalue bounds along the reference"):
            fc = frame_constants(problem, design)
        gate()
        if fail_fast:
            # cheap first: the closed forms need no OCP (the Theorem-1 check, which needs one,
            # is left out of this probe); a required one that fails stops the pipeline here,
            # and the certificate then carries every check the probe evaluated
            with st.stage("closed-forms-probe", "closed forms before the OCP stages"):
                probe = probe_closed_forms()
            if _required_failed(list(_without_theorem1(probe).checks), bound):
                results.append(_without_theorem1(probe))
                raise _FailFast
        gate()
        with st.stage("region", "Assumption 2 on X_r, structural check, H4"):
            results.append(region_stage(problem, design, term, fc, s_region))
        gate()
        with st.stage("h5", f"OCP at t_0, {sc.solver.starts} starts"):
            results.append(h5_stage(problem, design, s_h5))
        gate()
        with st.stage("theorem1", f"OCP from {THEOREM1_SAMPLES} points just outside X_r"):
            thm = theorem1_stage(problem, design, s_thm)
        results.append(thm)
        region_r = merged(results)[1].get("region", {}).get("r_by_level", {})
        with st.stage("closed-forms", "closed forms, eta_max, (r, eta) map"):
            try:
                cf = closed_forms(problem, design, fc, thm.lhs, lip.mu_source)
                results.append(cf)
                inp = cf.inputs
                results.append(eta_and_map(problem, design, fc, inp, checks_so_far(),
                                           region_r))
            except OverflowError as exc:   # e^{g T} past the double range: inconclusive
                overflow.append(overflow_reason(problem, design, exc))
                ov = overflow_inputs(problem, design, fc, thm.lhs, lip.mu_source)
                results.append(ov)
                inp = ov.inputs
    except _FailFast:
        if inp is None and probe is None and fc is not None:
            # stopped before the probe: its closed forms are cheap and give the quantities
            probe = probe_closed_forms()
            results.append(_without_theorem1(probe))
        if inp is None and probe is not None:   # quantities of the design, no eta search
            inp = probe.inputs
            if "closed_form_inputs" not in merged(results)[1]:
                extra["closed_form_inputs"] = probe.quantities.get("closed_form_inputs")
            extra.update(_no_eta_max("not computed: fail-fast"))
        notes.append("fail-fast: stopped after a stage that failed a required check ("
                     + ", ".join(_required_failed(checks_so_far(), bound)) + ")")
        results.append(_not_evaluated(checks_so_far(), bound, FAIL_FAST_REASON))
    if overflow:   # the closed forms could not be evaluated: their checks are inconclusive
        notes.append(overflow[0])
        extra.update(_no_eta_max(overflow[0]))
        results.append(_not_evaluated(checks_so_far(), bound, overflow[0]))
    checks, stage_q, stage_notes = merged(results)
    stage_q.update(extra)
    notes = stage_notes + notes
    verdict, reasons = certificate_verdict(checks, bound)
    q = (quantities(problem, design, inp, stage_q) if inp is not None
         else {**({"design": design.to_data()} if design is not None else {}), **stage_q})
    return Certificate(
        schema=CERTIFICATE_SCHEMA, name=sc.name, verdict=verdict, verdict_reasons=reasons,
        scenario=sc.to_data(), scenario_sha256=sc.sha256(), versions=versions(),
        solver_settings={"ocp": sc.solver.model_dump(mode="json"),
                         "terminal": sc.terminal.model_dump(mode="json"),
                         "lipschitz": sc.lipschitz.model_dump(mode="json"),
                         "trigger": sc.trigger.model_dump(mode="json"),
                         "sdp": sdp_settings(term),
                         "theorem1_samples": THEOREM1_SAMPLES,
                         "fail_fast": fail_fast,
                         "required": {k: v.value for k, v in
                                      required_checks(bound).items()}},
        seed=seed, timings={**st.timings, "total": sum(st.timings.values())},
        quantities=q, checks=checks, notes=notes)
