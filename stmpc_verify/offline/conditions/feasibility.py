"""Conditions the feasibility proof needs that the paper does not state: H1-H5 (docs/math.md
§5.4-5.5). H1-H3 have a paper form (the paper's rate ``c``, its printed ``delta_min`` and
disturbance term, uncapped) and a consistent form; H4 and H5 exist only in the toolkit's form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence, inconclusive_check, make_check
from stmpc_verify.offline.conditions._common import capped, closed_form_method


# -- H1 ------------------------------------------------------------------------------------------
def _h1(cid: str, form: str, title: str, delta: float, alpha: float, T: float,
        evidence: Evidence, L_label: str, text: str) -> Check:
    return make_check(
        id=cid, condition="H1", form=form, title=title,  # type: ignore[arg-type]
        equation="(23) at s = t_k + T; docs/math.md §5.5 (H1)",
        formula=f"{text} >= (1 - alpha) T", value=delta, threshold=(1 - alpha) * T,
        sense=">=", evidence=evidence, method=closed_form_method(L_label))


def h1_paper(*, delta_min_paper: float, alpha: float, T: float,
             evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """(H1) with the printed ``delta_min`` (uncapped): ``delta_min >= (1 - alpha) T``."""
    return _h1("H1.paper", "paper", "Inter-trigger time long enough for (23) (printed "
               "delta_min)", delta_min_paper, alpha, T, evidence, L_label, "delta_min_paper")


def h1_consistent(*, delta_min: float, alpha: float, T: float,
                  evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """(H1): ``t_{k+1} - t_k >= (1 - alpha) T``; sufficient ``min(delta_min, T) >= (1-alpha)T``
    (docs/math.md §5.5)."""
    return _h1("H1.consistent", "consistent", "Inter-trigger time long enough for (23)",
               capped(delta_min, T), alpha, T, evidence, L_label, "min(delta_min, T)")


# -- H2 ------------------------------------------------------------------------------------------
def h2_sup(delta: float, c: float, T: float) -> tuple[float, float]:
    """``sup_{tau in [0, delta]} (T - delta + tau) e^{-c tau / 2}`` and its argmax.

    The derivative vanishes at ``tau* = 2/c - T + delta``; the supremum is at ``tau*`` clipped
    to ``[0, delta]`` (the function is unimodal).
    """
    t_star = min(max(2.0 / c - T + delta, 0.0), delta) if c > 0 else delta
    return (T - delta + t_star) * math.exp(-c * t_star / 2.0), t_star


def _h2(cid: str, form: str, title: str, delta: float, c: float, alpha: float, T: float,
        evidence: Evidence, L_label: str, text: str) -> Check:
    val, t_star = h2_sup(delta, c, T)
    return make_check(
        id=cid, condition="H2", form=form, title=title,  # type: ignore[arg-type]
        equation="Sec. 4.1, s in [t_k + T, t_{k+1} + T]; docs/math.md §5.5 (H2)",
        formula=f"sup_(tau in [0, d]) (T - d + tau) e^(-{text} tau / 2) <= alpha T, "
                "d = shortest inter-trigger time",
        value=val, threshold=alpha * T, sense="<=", evidence=evidence, rtol=1e-12,
        method=closed_form_method(L_label) + "; supremum in closed form (unimodal)",
        data={"delta": delta, "c": c, "tau_star": t_star,
              "reduces_to_endpoints": bool(2.0 / c >= T) if c > 0 else True})


def h2_paper(*, c: float, delta_min_paper: float, alpha: float, T: float,
             evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """(H2) with the paper's rate ``c`` and printed ``delta_min`` (uncapped)."""
    return _h2("H2.paper", "paper", "Terminal-set decay between triggers (printed delta_min, "
               "rate c)", delta_min_paper, c, alpha, T, evidence, L_label, "c")


def h2_consistent(*, c_star: float, delta_min: float, alpha: float, T: float,
                  evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """(H2): ``sup_{tau in [0, delta]} (T - delta + tau) e^{-c* tau/2} <= alpha T`` for every
    admissible inter-trigger time ``delta in [min(delta_min, T), T]``.

    The supremum decreases in ``delta`` (both the interior and the boundary branch of
    :func:`h2_sup` do), so the shortest interval ``min(delta_min, T)`` is the worst case.
    """
    return _h2("H2.consistent", "sharp", "Terminal-set decay between triggers (rate c*)",
               capped(delta_min, T), c_star, alpha, T, evidence, L_label, "c*")


# -- H3 ------------------------------------------------------------------------------------------
def h3_paper(*, c: float, r: float, eta: float, lam_max_P: float,
             evidence: Evidence = Evidence.ANALYTIC) -> Check:
    """Robust invariance of ``X_r`` with the paper's quantities: rate ``c`` and the printed
    Lemma-1 disturbance term ``eta lambda_max(P)``: ``c r >= 2 eta lambda_max(P)``. (The paper
    asserts invariance without any condition on ``eta``, docs/math.md §5.4.)"""
    return make_check(
        id="H3.paper", condition="H3", form="paper",
        title="Robust invariance of X_r (paper's rate and printed disturbance term)",
        equation="Assumption 2 / [38]; docs/math.md §5.4 (H3)",
        formula="c r >= 2 eta lmax(P)", value=c * r, threshold=2 * eta * lam_max_P,
        sense=">=", evidence=evidence, method="closed form")


def h3_consistent(*, c_star: float, r: float, wbar: float,
                  evidence: Evidence = Evidence.ANALYTIC) -> Check:
    """(H3): ``d/dt ||x_e||_P <= -(c*/2) ||x_e||_P + w_bar`` under kappa, so ``X_r`` is robustly
    invariant iff ``c* r >= 2 w_bar`` (docs/math.md §5.4)."""
    return make_check(
        id="H3.consistent", condition="H3", form="sharp",
        title="Robust invariance of X_r under kappa with disturbance",
        equation="Assumption 2 / [38]; docs/math.md §5.4 (H3)",
        formula="c* r >= 2 w_bar", value=c_star * r, threshold=2 * wbar, sense=">=",
        evidence=evidence, method="closed form")


# -- H4 ------------------------------------------------------------------------------------------
def kappa_reach(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Per input ``i``, ``max_{e^T P e <= 1} |K_i e| = sqrt(K_i P^{-1} K_i^T)``: the reach of the
    local law on the unit P-ellipsoid (H4; docs/math.md §5.4). On ``X_r`` it scales with ``r``.
    """
    K = np.atleast_2d(np.asarray(K, float))
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", K, np.linalg.inv(P), K), 0.0))


def h4_radius(P: np.ndarray, K: np.ndarray, ud_max: np.ndarray, ud_min: np.ndarray,
              u_lb: np.ndarray, u_ub: np.ndarray) -> tuple[float, np.ndarray]:
    """Largest ``r`` for which H4 holds, given the extremes of the feed-forward over time:
    ``min_i (min(u_ub,i - max_t u_d,i, min_t u_d,i - u_lb,i) / reach_i)`` (``0`` when the
    feed-forward alone leaves the bounds; ``inf`` for an input the law does not move).

    Returns
    -------
    (float, ndarray)
        The radius and the per-input radii.
    """
    s = kappa_reach(P, K)
    margin = np.minimum(np.asarray(u_ub, float) - ud_max, ud_min - np.asarray(u_lb, float))
    with np.errstate(divide="ignore"):
        per = np.where(s > 0, margin / np.where(s > 0, s, 1.0), np.inf)
    per = np.where(margin < 0, 0.0, per)
    return float(max(per.min(), 0.0)), per


def h4_input_admissibility(*, tau_d: np.ndarray, K: np.ndarray, P: np.ndarray, r: float,
                           u_lb: np.ndarray, u_ub: np.ndarray, times: np.ndarray | None = None,
                           evidence: Evidence = Evidence.WORST_CASE,
                           method: str = "") -> Check:
    """(H4): ``tau_d(t) + kappa(x_e) in U`` for every ``x_e`` in ``X_r`` (docs/math.md §5.4).

    For ``kappa = -K e`` on ``{e^T P e <= r^2}`` the extreme of input ``i`` is exact:
    ``tau_d,i(t) +- r sqrt(K_i P^{-1} K_i^T)``. ``tau_d`` is given on a time grid
    (``(n_t, n_u)``); the value is the largest excess over the bounds (``<= 0`` holds).
    """
    tau_d = np.atleast_2d(np.asarray(tau_d, float))
    s = kappa_reach(P, K)
    hi = tau_d + r * s - np.asarray(u_ub, float)
    lo = np.asarray(u_lb, float) - (tau_d - r * s)
    excess = np.maximum(hi, lo)
    k_t, k_i = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return make_check(
        id="H4.toolkit", condition="H4", form="toolkit",
        title="Terminal law keeps the input admissible on X_r",
        equation="Assumption 2 (tau_d + kappa in U); docs/math.md §5.4 (H4)",
        formula="max_t max_i max_(x_e in X_r) [ |tau_d,i(t) + kappa_i(x_e)| - bound_i ] <= 0",
        value=float(excess[k_t, k_i]), threshold=0.0, sense="<=", evidence=evidence,
        method=method or "exact maximum over the ellipsoid, time grid", samples=tau_d.shape[0],
        data={"input": int(k_i), "t": None if times is None else float(times[k_t]),
              "kappa_reach": (r * s).tolist(),
              "tau_d_absmax": np.abs(tau_d).max(axis=0).tolist()})


# -- H5 ------------------------------------------------------------------------------------------
def h5_initial_feasibility(*, starts: Sequence[dict[str, Any]], slack: float | None,
                           tol: float = 1e-6, seed: int | None = None,
                           reason: str = "") -> Check:
    """(H5): the OCP with constraint (10) and the terminal constraint is feasible at ``t_0``
    (docs/math.md §5.5, §6).

    ``starts``: one record per multi-start solve with ``success`` (bool), ``status`` and
    ``violation`` (largest constraint violation of the returned point, re-checked). Holds when a
    start returns a point with ``violation <= tol``; fails when none does and the exact-L1 soft
    OCP needs ``slack > tol``; inconclusive otherwise (no solver, or solvers disagree).
    """
    title = "OCP (6)-(10) feasible at t_0"
    eq = "Sec. 4.1 (initial feasibility); docs/math.md §5.5 (H5), §6"
    formula = "exists u: (6)-(10) hold at t_0 (min violation over starts <= tol)"
    if not starts:
        return inconclusive_check(id="H5.toolkit", condition="H5", form="toolkit", title=title,
                                  equation=eq, formula=formula, sense="<=",
                                  method="multi-start NLP", reason=reason or "no solve ran",
                                  evidence=Evidence.WORST_CASE)
    viol = [float(s.get("violation", math.inf)) if s.get("success") else math.inf
            for s in starts]
    best = min(viol)
    statuses = [str(s.get("status", "")) for s in starts]
    n_ok = sum(v <= tol for v in viol)
    data = {"statuses": statuses, "feasible_starts": n_ok, "slack": slack,
            "violations": [None if not math.isfinite(v) else v for v in viol]}
    method = f"multi-start NLP ({len(starts)} starts), feasible point re-checked"
    if n_ok:
        return make_check(id="H5.toolkit", condition="H5", form="toolkit", title=title,
                          equation=eq, formula=formula, value=best, threshold=tol, sense="<=",
                          evidence=Evidence.WORST_CASE, method=method, samples=len(starts),
                          seed=seed, data=data)
    if slack is not None and slack > tol:
        return make_check(id="H5.toolkit", condition="H5", form="toolkit", title=title,
                          equation=eq, formula="soft OCP: minimal L1 slack of (10) <= tol",
                          value=slack, threshold=tol, sense="<=",
                          evidence=Evidence.WORST_CASE, method=method + "; exact-L1 soft OCP",
                          samples=len(starts), seed=seed, data=data,
                          note="no start found a feasible point; the soft OCP needs the slack "
                               "shown (local solver: infeasibility not proven)")
    return inconclusive_check(id="H5.toolkit", condition="H5", form="toolkit", title=title,
                              equation=eq, formula=formula, sense="<=", method=method,
                              reason=reason or (
                                  "hard OCP failed at every start but the soft OCP reports "
                                  f"slack {slack!r}: solvers disagree"),
                              evidence=Evidence.WORST_CASE)
