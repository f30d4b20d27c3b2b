"""Offline assembly of a :class:`~stmpc_verify.core.design.Design`: terminal ingredients from
:mod:`stmpc_verify.offline.terminal`, the trigger constant from
:mod:`stmpc_verify.offline.lipschitz`.

The runtime consumes the result as data (``Design.to_data`` / a certificate); it imports
nothing of this module.
"""

from __future__ import annotations

from typing import Any

from stmpc_verify.core.design import ConstantEvidence, Design, make_design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem

__all__ = ["design_from_scenario", "design_from_terminal", "make_design", "paper_constant",
           "trigger_constant", "trigger_mu"]


def trigger_constant(problem: Problem, P: Any, frame: str,
                     seed: int | None = None) -> tuple[float, ConstantEvidence, str]:
    """The Lipschitz constant the trigger uses, its evidence and its label.

    Parameters
    ----------
    problem : Problem
    P : ndarray
        Terminal weight (the P-norm the constant is measured in).
    frame : str
        Error frame.
    seed : int, optional
        Seed of the sampled estimates (default the scenario's).

    Returns
    -------
    (float, ConstantEvidence, str)
        The paper's value (evidence ``paper``) when ``lipschitz.use = "paper"``, else
        :func:`stmpc_verify.offline.lipschitz.trigger_lipschitz`.
    """
    paper = paper_constant(problem)
    if paper is not None:
        return paper
    from stmpc_verify.offline.lipschitz import trigger_lipschitz

    tc = trigger_lipschitz(problem, P, frame, seed=seed)
    return tc.value, tc.evidence, tc.label


def paper_constant(problem: Problem) -> tuple[float, ConstantEvidence, str] | None:
    """The paper's ``l_f`` as the trigger constant when ``lipschitz.use = "paper"``, else
    ``None``.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    (float, ConstantEvidence, str) or None
        Value, evidence ``paper`` (nothing backs it) and label.
    """
    sc = problem.scenario
    if sc.lipschitz.use != "paper":
        return None
    return float(sc.lipschitz.paper_value), ConstantEvidence.PAPER, "paper"  # type: ignore[arg-type]


def design_from_terminal(problem: Problem, term: Any, L: float, L_evidence: ConstantEvidence,
                         L_source: str, *, mu: float | None = None,
                         mu_evidence: ConstantEvidence | str | None = None) -> Design:
    """Assemble the design from terminal ingredients and the trigger constant.

    Parameters
    ----------
    problem : Problem
    term : TerminalDesign
        ``P``, ``K``, ``frame``, ``label`` and the engine's radius ``r`` (``None`` for the
        scenario's).
    L, L_evidence, L_source
        The trigger constant (:func:`trigger_constant`).
    mu, mu_evidence : optional
        The log-norm constant of the ``lognorm`` bound form (:func:`trigger_mu`).

    Returns
    -------
    Design
        ``d = alpha r`` with the scenario's ``alpha``.
    """
    r = problem.r if getattr(term, "r", None) is None else float(term.r)
    return make_design(problem, term.P, term.K, L=L, L_evidence=L_evidence, L_source=L_source,
                       frame=term.frame, r=r, d=problem.alpha * r,
                       label=getattr(term, "label", ""), mu=mu, mu_evidence=mu_evidence)


def design_from_scenario(problem: Problem) -> Design:
    """The scenario's design, computed offline: terminal ingredients and Lipschitz constant.

    * ``terminal.design = "given"``: ``P`` from ``weights.P``, ``r`` and ``d`` from the scenario;
      ``K`` is the LQR gain of :func:`stmpc_verify.offline.terminal.design_terminal`.
    * otherwise: ``P``, ``K`` and the region radius ``r`` computed by
      :func:`stmpc_verify.offline.terminal.design_terminal`, ``d = alpha r`` with the scenario's
      ``alpha``.
    * ``L``: :func:`trigger_constant`.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    Design
    """
    from stmpc_verify.offline.terminal import design_terminal

    term = design_terminal(problem)
    L, ev, source = trigger_constant(problem, term.P, term.frame)
    mu, mu_ev, _ = trigger_mu(problem, term.P, term.frame)
    return design_from_terminal(problem, term, L, ev, source, mu=mu, mu_evidence=mu_ev)


def trigger_mu(problem: Problem, P: Any, frame: str, seed: int | None = None
               ) -> tuple[float | None, ConstantEvidence | None, str]:
    """``(mu, evidence, label)`` of the ``lognorm`` bound form
    (:func:`stmpc_verify.offline.lipschitz.trigger_lognorm`; docs/bound-forms.md §1); ``(None, None,
    "")`` for the other forms.

    Parameters
    ----------
    problem : Problem
    P : ndarray
        Terminal weight (the P-norm of the log-norm).
    frame : str
        Error frame.
    seed : int, optional
        Seed of the sampled estimates (default the scenario's).

    Returns
    -------
    (float or None, ConstantEvidence or None, str)

    Raises
    ------
    ScenarioError
        ``trigger.bound = "lognorm"`` with ``lipschitz.use = "paper"`` (the paper gives no
        log-norm).
    """
    sc = problem.scenario
    if sc.trigger.bound != "lognorm":
        return None, None, ""
    if sc.lipschitz.use == "paper":
        raise ScenarioError("trigger.bound", "'lognorm' needs a computed mu; the paper gives "
                            "none (set lipschitz.use = 'computed')")
    from stmpc_verify.offline.lipschitz import trigger_lognorm

    tc = trigger_lognorm(problem, P, frame, seed=seed)
    return tc.value, tc.evidence, tc.label
