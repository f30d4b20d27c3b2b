"""Stages ``terminal`` (terminal ingredients ``P``, ``K``,
:func:`stmpc_verify.offline.terminal.design_terminal`) and ``frame`` (eigenvalue bounds of ``P``
against the frame-expressed ``Q_e(t)``)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.certify.common import TIME_GRID
from stmpc_verify.offline.certify.results import FrameConstants, TerminalStage


# -- stage 2: terminal ingredients ------------------------------------------------------------
def terminal_ingredients(problem: Problem) -> TerminalStage:
    """The terminal ingredients of the scenario (:func:`stmpc_verify.offline.terminal.
    design_terminal`, cached on the scenario hash) and their record ``quantities.terminal``.

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    TerminalStage
    """
    from stmpc_verify.offline.terminal import design_terminal

    term = design_terminal(problem)
    d = term.to_data()
    return TerminalStage(term=term, quantities={"terminal": {k: d.get(k) for k in (
        "method", "label", "frame", "r", "r_level", "usable", "eig_P", "info", "timings")}})


# -- frame-dependent constants -----------------------------------------------------------------
def frame_constants(problem: Problem, design: Design) -> FrameConstants:
    """Eigenvalue quantities of ``P`` against the frame-expressed ``Q_e(t)`` over the time
    range, the disturbance-channel bound ``w_n`` per unit eta, and ``u_d`` on a time grid.

    Parameters
    ----------
    problem : Problem
    design : Design

    Returns
    -------
    FrameConstants
    """
    from stmpc_verify.offline.terminal.system import terminal_system

    sys = terminal_system(problem, design.frame)
    ts = sys.times(TIME_GRID)
    P = design.P
    Li = np.linalg.inv(np.linalg.cholesky(P))          # P = C C^T, C^-1 Q C^-T ~ P^-1 Q
    lo, hi = math.inf, 0.0
    U = problem.model.disturbance_basis()
    wneed = 0.0
    # every point of the time grid (these numbers feed checks labelled with L's evidence)
    for t, xd in zip(ts, problem.reference.state(ts).T, strict=True):
        M = Li @ sys.Q_at(float(t)) @ Li.T
        ev = np.linalg.eigvalsh(0.5 * (M + M.T))
        lo, hi = min(lo, float(ev[0])), max(hi, float(ev[-1]))
        B = design.frame_matrix(problem, xd) @ U
        wneed = max(wneed, math.sqrt(max(float(np.linalg.eigvalsh(B.T @ P @ B).max()), 0.0)))
    lamP = np.linalg.eigvalsh(P)
    lamQ = np.linalg.eigvalsh(problem.Q)
    return FrameConstants(c_star=lo, lam_max_QP=hi, wneed_unit=wneed,
                          wbar_unit=design.wbar_gain, lam_max_P=float(lamP[-1]),
                          lam_min_P=float(lamP[0]), lam_min_Q=float(lamQ[0]),
                          lam_max_Q=float(lamQ[-1]), times=ts, u_d=sys.u_d_at(ts).T,
                          system=sys)


def sdp_settings(term: Any) -> dict[str, Any] | None:
    """Which SDP solver solved the terminal LMI, its status and every attempt (the solver
    fallback ladder of :func:`stmpc_verify.offline.terminal.sdp.solve_common_lyapunov`: solver,
    settings rung and scaling); None without SDP."""
    sdp = (getattr(term, "info", None) or {}).get("sdp")
    if not sdp:
        return None
    return {"solved_by": sdp.get("solved_by", sdp.get("solver")), "status": sdp.get("status"),
            "settings": sdp.get("settings"), "scaling": sdp.get("scaling"),
            "attempts": sdp.get("attempts", [])}
