"""Theorem 1 (cost decrease), docs/math.md §5.6: the inequality checked near ``X_r``.

``LHS = integral_{t_k}^{t_{k+1}} ||x_hat_e(s; t_k)||_Q^2 ds`` is evaluated by the orchestrator
from optimal predictions started just outside ``X_r`` (the inequality must hold uniformly
outside ``X_r`` for finite-time convergence). Because the integrand is non-negative and
``t_{k+1} - t_k >= min(delta_min, T)``, the integral up to ``min(delta_min, T)`` is a lower
bound; it is passed as a cumulative curve ``lhs(tau)`` (minimum over the start points).
"""

from __future__ import annotations

import math

import numpy as np

from stmpc_verify.core import bounds
from stmpc_verify.core.certificate import Check, Evidence, inconclusive_check, make_check
from stmpc_verify.offline.conditions._common import capped

_EQ = "Theorem 1, eq. (27)-(36); docs/math.md §5.6"


def theorem1_LQ(*, lam_max_QP: float, r: float, d: float, T: float, delta: float) -> float:
    """``L_Q = 2 sup ||x||_Q`` over the set holding ``x_hat_e`` and ``x_bar_e`` on
    ``[t_{k+1}, t_k + T]`` (docs/math.md §5.6, [RECON]): there ``||x_hat_e||_P <= d T / delta`` by
    (10) and ``||x_bar_e - x_hat_e||_P <= r - d``, and ``||x||_Q <= sqrt(lmax(P^-1 Q)) ||x||_P``.
    """
    return 2.0 * math.sqrt(lam_max_QP) * (d * T / delta + (r - d))


def theorem1_drift(r: float, d: float, g: float, T: float, delta: float,
                   lognorm: bool = False) -> float:
    """Bound on ``int_{t_{k+1}}^{t_k + T} ||x_bar_e - x_hat_e||_P ds`` (Theorem 1, Delta2,
    eq. (31)-(33)).

    * default (docs/math.md §5.6): ``((r-d)/L)(1 - e^{-L (T - delta)})`` (``L > 0``; it exceeds
      the exact integral of ``theta e^{L tau}`` by the factor ``e^{L delta}``);
    * ``lognorm`` (docs/bound-forms.md §4): the exact integral ``(r-d) e^{-g T}
      (e^{g (T - delta)} - 1)/g = (r-d)(e^{-g delta} - e^{-g T})/g`` (limit ``(r-d)(T -
      delta)`` at ``g = 0``), valid for either sign of ``g`` (the default form is not an
      upper bound for ``g < 0``).
    """
    if lognorm:
        return (r - d) * math.exp(-g * T) * float(bounds.phi(g, T - delta))
    return (r - d) / g * (1.0 - math.exp(-g * (T - delta)))


def _lhs(taus: np.ndarray, lhs: np.ndarray, delta: float) -> float:
    return float(np.interp(min(delta, float(taus[-1])), taus, lhs))


def theorem1_paper(*, taus: np.ndarray | None, lhs: np.ndarray | None, L_Q: float,
                   lam_max_Q: float, lam_min_P: float, r: float, d: float, l_f: float,
                   delta_min_paper: float, T: float, samples: int | None = None,
                   seed: int | None = None, reason: str = "") -> Check:
    """Printed form: ``LHS > L_Q (lmax(Q)/lmin(P)) ((r-d)/l_f)(1 - e^{-l_f(T - delta_min)})
    + (r-d)^2`` (no square root, ``Delta3 <= (r-d)^2``, printed ``delta_min`` uncapped)."""
    formula = ("int_0^delta ||x_hat_e||_Q^2 > L_Q (lmax(Q)/lmin(P)) ((r-d)/l_f) "
               "(1 - e^{-l_f (T - delta_min)}) + (r-d)^2")
    if taus is None or lhs is None:
        return inconclusive_check(id="theorem1.paper", condition="theorem1", form="paper",
                                  title="Theorem 1 cost decrease near X_r (printed form)",
                                  equation=_EQ, formula=formula, sense=">",
                                  method="OCP predictions from the boundary of X_r",
                                  reason=reason or "no OCP predictions")
    rhs = (L_Q * (lam_max_Q / lam_min_P) * (r - d) / l_f
           * (1.0 - math.exp(-l_f * (T - delta_min_paper))) + (r - d) ** 2)
    val = _lhs(taus, lhs, capped(delta_min_paper, T))
    return make_check(id="theorem1.paper", condition="theorem1", form="paper",
                      title="Theorem 1 cost decrease near X_r (printed form)", equation=_EQ,
                      formula=formula, value=val, threshold=rhs, sense=">",
                      evidence=Evidence.SAMPLED,
                      method="OCP predictions from points just outside X_r",
                      samples=samples, seed=seed,
                      data={"L_Q": L_Q, "delta": capped(delta_min_paper, T)})


def theorem1_consistent(*, taus: np.ndarray | None, lhs: np.ndarray | None, L_Q: float,
                        lam_max_Q: float, lam_min_P: float, r: float, d: float, L: float,
                        delta_min: float, T: float, samples: int | None = None,
                        seed: int | None = None, reason: str = "",
                        lognorm: bool = False) -> Check:
    """Consistent form (docs/math.md §5.6): ``LHS > L_Q sqrt(lmax(Q)/lmin(P)) ((r-d)/L)
    (1 - e^{-L (T - min(delta_min, T))}) + (r^2 - d^2)`` (square root required; ``Delta3 <=
    r^2 - d^2``).  With ``lognorm`` ``L`` is ``mu`` and the drift term is
    :func:`theorem1_drift` (docs/bound-forms.md §4)."""
    formula = ("int_0^delta ||x_hat_e||_Q^2 > L_Q sqrt(lmax(Q)/lmin(P)) ((r-d)/L) "
               "(1 - e^{-L (T - delta)}) + (r^2 - d^2),  delta = min(delta_min, T)")
    if lognorm:
        formula = ("int_0^delta ||x_hat_e||_Q^2 > L_Q sqrt(lmax(Q)/lmin(P)) (r-d) "
                   "(e^{-mu delta} - e^{-mu T})/mu + (r^2 - d^2),  delta = min(delta_min, T)")
    title = "Theorem 1 cost decrease near X_r"
    if taus is None or lhs is None:
        return inconclusive_check(id="theorem1.consistent", condition="theorem1",
                                  form="consistent", title=title, equation=_EQ,
                                  formula=formula, sense=">",
                                  method="OCP predictions from the boundary of X_r",
                                  reason=reason or "no OCP predictions")
    dl = capped(delta_min, T)
    rhs = (L_Q * math.sqrt(lam_max_Q / lam_min_P) * theorem1_drift(r, d, L, T, dl, lognorm)
           + (r * r - d * d))
    val = _lhs(taus, lhs, dl)
    return make_check(id="theorem1.consistent", condition="theorem1", form="consistent",
                      title=title, equation=_EQ, formula=formula, value=val, threshold=rhs,
                      sense=">", evidence=Evidence.SAMPLED,
                      method="OCP predictions from points just outside X_r",
                      samples=samples, seed=seed, data={"L_Q": L_Q, "delta": dl})
