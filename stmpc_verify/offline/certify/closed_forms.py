"""Stage ``closed-forms``: every eta-dependent check in closed form (Lemma 1, rule (14),
Lemma 2, Assumption 3, H1-H3, Theorem 1) and the certificate's quantities."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence, inconclusive_check
from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import finite_or_none
from stmpc_verify.offline.certify.results import ClosedFormStage, FrameConstants
from stmpc_verify.offline.conditions import ClosedFormInputs, closed_form_checks, delta_min_readings


def closed_forms(problem: Problem, design: Design, fc: FrameConstants,
                 lhs: Mapping[str, Any], mu_label: str = "") -> ClosedFormStage:
    """Stage ``closed-forms``: every closed-form check of ``design`` and their inputs
    (``quantities.closed_form_inputs``).

    Parameters
    ----------
    problem, design : Problem, Design
    fc : FrameConstants
    lhs : Mapping
        Theorem 1's left side (or the reason it is missing).
    mu_label : str
        Label of ``mu`` (``lognorm`` form).

    Returns
    -------
    ClosedFormStage

    Raises
    ------
    OverflowError
        ``e^{g T}`` past the double range (:func:`overflow_inputs` then records the inputs).
    """
    inp = closed_form_inputs(problem, design, fc, lhs, mu_label)
    checks = closed_form_checks(inp)
    if problem.scenario.trigger.threshold == "time-varying":
        checks = [_not_for_time_varying(c) for c in checks]
    return ClosedFormStage(checks=checks, inputs=inp,
                           quantities={"closed_form_inputs": _inp_data(inp)})


def closed_form_inputs(problem: Problem, design: Design, fc: FrameConstants,
                       lhs: Mapping[str, Any], mu_label: str = "") -> ClosedFormInputs:
    """The inputs of the closed-form checks (no check is evaluated).

    Parameters
    ----------
    problem, design : Problem, Design
    fc : FrameConstants
        The frame constants of the certify pipeline (``lam_max_P``, ``lam_min_P``, ...).
    lhs : Mapping
        Theorem 1's left side (or the reason it is missing).
    mu_label : str
        Label of ``mu`` (``lognorm`` form).

    Returns
    -------
    ClosedFormInputs
    """
    return ClosedFormInputs(
        r=design.r, d=design.d, T=problem.T, eta=design.eta, L=design.L,
        L_label=design.L_source, L_evidence=Evidence(design.L_evidence.check_level),
        lam_max_P=fc.lam_max_P, lam_min_P=fc.lam_min_P,
        lam_min_Q=fc.lam_min_Q, lam_max_Q=fc.lam_max_Q, c_star=fc.c_star,
        lam_max_QP=fc.lam_max_QP, wbar_unit=fc.wbar_unit, wneed_unit=fc.wneed_unit,
        bound=design.bound, lhs_taus=lhs.get("taus"), lhs=lhs.get("lhs"),
        lhs_samples=lhs.get("solved"), lhs_seed=lhs.get("seed"),
        lhs_reason=lhs.get("reason", ""), delta_s=problem.scenario.trigger.sampling_period,
        mu=design.mu,
        mu_label=str(mu_label),
        mu_evidence=(None if design.mu_evidence is None
                     else Evidence(design.mu_evidence.check_level)))


def overflow_inputs(problem: Problem, design: Design, fc: FrameConstants,
                    lhs: Mapping[str, Any], mu_label: str = "") -> ClosedFormStage:
    """The inputs of closed forms that overflowed (:func:`overflow_reason`), recorded without
    any check.

    Parameters
    ----------
    problem, design, fc, lhs, mu_label
        As for :func:`closed_forms`.

    Returns
    -------
    ClosedFormStage
    """
    inp = closed_form_inputs(problem, design, fc, lhs, mu_label)
    return ClosedFormStage(inputs=inp, quantities={"closed_form_inputs": _inp_data(inp)})


#: Prefix of the reason given to the closed-form checks whose arithmetic left the double range.
OVERFLOW_REASON = "not computed: the closed forms overflow the double range"


def overflow_reason(problem: Problem, design: Design, exc: BaseException) -> str:
    """Why the closed forms could not be evaluated in double precision (``e^{g T}`` past
    ``1.8e308``), with the exponents that decide it: ``g T`` for the growth constant of the
    bound form in use (``mu`` for ``lognorm``) and for ``L``, and ``log10`` of the consistent
    threshold ``theta = (r - d) e^{-g T}`` (rule (14); docs/bound-forms.md §2, §7).  The
    checks are then ``inconclusive``, never ``holds`` or ``fails``.

    Parameters
    ----------
    problem, design : Problem, Design
    exc : BaseException
        The ``OverflowError`` raised by the closed forms.

    Returns
    -------
    str
        One line, starting with :data:`OVERFLOW_REASON`.
    """
    T = float(problem.T)
    g, L = float(design.growth), float(design.L)
    rd = design.r - design.d
    log10_theta = (math.log10(rd) - g * T / math.log(10)) if rd > 0 else -math.inf
    return (f"{OVERFLOW_REASON} ({exc}): growth {g:.4g} x T {T:.4g} = {g * T:.4g}, "
            f"L T = {L * T:.4g}; theta = (r - d) e^(-growth T) = 10^{log10_theta:.1f} "
            f"(smallest positive double 4.9e-324; double resolution at unit scale 2.2e-16)")


def _not_for_time_varying(c: Check) -> Check:
    """Step (20) and the Delta-2 bound of Theorem 1 are proved for the constant threshold
    theta only (docs/math.md §5.2, 5.6): with ``trigger.threshold = "time-varying"`` their
    consistent forms are not evaluated, hence ``inconclusive``."""
    if c.id not in ("rule14.consistent", "theorem1.consistent"):
        return c
    return inconclusive_check(
        id=c.id, condition=c.condition, form=c.form, title=c.title, equation=c.equation,
        formula=c.formula, sense=c.sense, method=c.method,
        reason="proved for the constant threshold only; the scenario runs the time-varying "
               "threshold (trigger.threshold)")


def _inp_data(inp: ClosedFormInputs) -> dict[str, Any]:
    out = {}
    for k, v in inp.__dict__.items():
        if isinstance(v, np.ndarray):
            out[k] = v.tolist()
        elif isinstance(v, Evidence):
            out[k] = v.value
        else:
            out[k] = v
    return out


def inputs_from_data(d: dict[str, Any]) -> ClosedFormInputs:
    """Rebuild :class:`ClosedFormInputs` from a certificate's ``quantities``.

    Parameters
    ----------
    d : dict
        ``quantities["closed_form_inputs"]`` of a certificate.

    Returns
    -------
    ClosedFormInputs
    """
    return ClosedFormInputs.from_data(d)


def x0_error_P(problem: Problem, design: Design) -> float:
    """``||x0 - x_d(0)||_P`` in the design's frame (``<= r``: x0 starts inside X_r, the
    report warns that the OCP is then never solved)."""
    xd0 = np.asarray(problem.reference.state(0.0), float)
    e = design.to_frame(problem, problem.error(problem.x0, 0.0), xd0)
    return float(np.sqrt(max(float(e @ design.P @ e), 0.0)))


def quantities(problem: Problem, design: Design, inp: ClosedFormInputs,
                stage_quantities: Mapping[str, Any]) -> dict[str, Any]:
    """The certificate's quantities: the design's own and the closed forms' (``delta_min`` per
    reading), then every stage's (``stage_quantities``)."""
    try:
        dms: dict[str, float | None] = dict(delta_min_readings(inp))
    except OverflowError:   # e^{L T} past the double range: not computed (overflow_reason)
        dms = dict.fromkeys(["paper-literal", "gronwall", "paper-linexp"]
                            + ([] if inp.mu is None else ["lognorm"]))
    q: dict[str, Any] = {
        "P": design.P.tolist(), "K": design.K.tolist(), "frame": design.frame,
        "r": design.r, "alpha": design.alpha, "d": design.d, "eta": design.eta,
        "T": problem.T, "wbar": design.wbar, "theta": design.theta,
        "c": inp.c, "c_star": inp.c_star,
        "eig_P": np.linalg.eigvalsh(design.P).tolist(),
        "state_names": list(problem.model.state_names),
        "state_units": list(problem.model.state_units),
        "input_names": list(problem.model.input_names),
        "input_units": list(problem.model.input_units),
        "x0_error_P": x0_error_P(problem, design),
        "eig_Q": np.linalg.eigvalsh(problem.Q).tolist(),
        "paper_P": None if problem.P_given is None else problem.P_given.tolist(),
        "delta_min": {k: ({"value": None, "capped": None} if v is None else
                          {"value": finite_or_none(v), "capped": finite_or_none(min(v, problem.T))})
                      for k, v in dms.items()},
        "design": design.to_data(),
    }
    q.update(stage_quantities)
    return q
