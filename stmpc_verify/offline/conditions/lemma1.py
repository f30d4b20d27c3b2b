"""Lemma 1 (inter-sample error bound), docs/math.md §5.1: is the bound in use a valid bound?

Every reading has the same ``||e_i||_P e^{L tau}`` term; they differ in the disturbance term
``D(tau)``. The class of systems Lemma 1 covers (``L`` a Lipschitz constant in the P-norm,
``||n||_P <= w_n``) contains the scalar comparison system ``de/dt = L e + w_n``, whose solution
is the sharp Gronwall envelope ``E(tau) = w_n (e^{L tau} - 1) / L``. A bound is therefore valid
for the class if and only if ``D(tau) >= E(tau)`` on ``(0, T]``; each function below checks
``min over tau in (0, T] of D(tau) / E(tau) >= 1``. Both ``D`` and ``E`` are proportional to
``eta``, so the checks are evaluated per unit ``eta`` (``wbar_unit = w_bar / eta``, and
``wneed_unit`` = the largest ``||n||_P`` per unit ``||n||_2`` over the disturbance channel).
"""

from __future__ import annotations

import math

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence, make_check
from stmpc_verify.offline.conditions._common import closed_form_method

_EQ = "Lemma 1, eq. (16)-(19); docs/math.md §5.1"


def _envelope(tau: np.ndarray, L: float) -> np.ndarray:
    return np.expm1(L * tau) / L


def _tau_grid(T: float) -> np.ndarray:
    # the ratios below are monotone in tau (see each function), so the grid only guards the
    # closed-form argument; tau -> 0+ is taken as 1e-9 T.
    return np.concatenate([[1e-9 * T], np.linspace(T / 200, T, 200)])


def lemma1_paper_literal(*, L: float, T: float, lam_max_P: float, wneed_unit: float,
                         evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Lemma 1 as printed: ``D(tau) = eta lambda_max(P) tau`` (docs/math.md §5.1 [ERROR]).

    ``D / E = lambda_max(P) L tau / (w_n (e^{L tau} - 1))`` decreases in ``tau``, so the
    minimum is at ``tau = T``. Valid for these numbers only when ``lambda_max(P)`` happens to
    exceed ``sqrt(lambda_max(P)) (e^{LT} - 1)/(L T)``; dimensionally it is never right.
    """
    tau = _tau_grid(T)
    ratio = lam_max_P * tau / (wneed_unit * _envelope(tau, L)) if wneed_unit > 0 \
        else np.full_like(tau, math.inf)
    k = int(np.argmin(ratio))
    return make_check(
        id="lemma1.paper-literal", condition="lemma1", form="paper",
        title="Lemma 1 bound as printed is a valid inter-sample bound", equation=_EQ,
        formula="min_tau [eta lmax(P) tau] / [w_n (e^{L tau} - 1)/L] >= 1",
        value=float(ratio[k]), threshold=1.0, sense=">=", evidence=evidence,
        method=closed_form_method(L_label) + "; ratio decreasing in tau, minimum at T",
        data={"tau_at_min": float(tau[k]), "lam_max_P": lam_max_P, "wneed_unit": wneed_unit,
              "L": L})


def lemma1_linexp(*, L: float, T: float, wbar_unit: float, wneed_unit: float,
                  evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Paper-consistent reading ``B_le = (e0 + w_bar tau) e^{L tau}``, ``D = w_bar tau e^{L tau}``
    (docs/math.md §5.1 [RECON]).

    ``D / E = (w_bar / w_n) L tau e^{L tau} / (e^{L tau} - 1)`` increases in ``tau``; its
    infimum is ``w_bar / w_n`` (``tau -> 0+``).
    """
    tau = _tau_grid(T)
    ratio = wbar_unit * tau * np.exp(L * tau) / (wneed_unit * _envelope(tau, L)) \
        if wneed_unit > 0 else np.full_like(tau, math.inf)
    k = int(np.argmin(ratio))
    return make_check(
        id="lemma1.linexp", condition="lemma1", form="consistent",
        title="Linear-exp Lemma 1 bound is a valid inter-sample bound", equation=_EQ,
        formula="min_tau [w_bar tau e^{L tau}] / [w_n (e^{L tau} - 1)/L] >= 1",
        value=float(ratio[k]), threshold=1.0, sense=">=", evidence=evidence, rtol=1e-9,
        method=closed_form_method(L_label) + "; ratio increasing in tau, infimum at 0+",
        data={"tau_at_min": float(tau[k]), "wbar_unit": wbar_unit, "wneed_unit": wneed_unit,
              "L": L})


def lemma1_gronwall(*, L: float, T: float, wbar_unit: float, wneed_unit: float,
                    evidence: Evidence = Evidence.ANALYTIC, L_label: str = "") -> Check:
    """Sharp Gronwall bound ``B_G = e0 e^{L tau} + (w_bar / L)(e^{L tau} - 1)``
    (docs/math.md §5.1 "Recommended"). ``D / E = w_bar / w_n`` for every ``tau``."""
    ratio = wbar_unit / wneed_unit if wneed_unit > 0 else math.inf
    return make_check(
        id="lemma1.gronwall", condition="lemma1", form="sharp",
        title="Gronwall Lemma 1 bound is a valid inter-sample bound", equation=_EQ,
        formula="[w_bar (e^{L tau} - 1)/L] / [w_n (e^{L tau} - 1)/L] = w_bar / w_n >= 1",
        value=ratio, threshold=1.0, sense=">=", evidence=evidence, rtol=1e-9,
        method=closed_form_method(L_label),
        data={"wbar_unit": wbar_unit, "wneed_unit": wneed_unit, "L": L})


def lemma1_lognorm(*, mu: float, T: float, wbar_unit: float, wneed_unit: float,
                   evidence: Evidence = Evidence.ANALYTIC, mu_label: str = "") -> Check:
    """Log-norm bound ``B_mu = e0 e^{mu tau} + w_bar (e^{mu tau} - 1)/mu`` (Lemma 1, eq. (16);
    docs/bound-forms.md §1).  The comparison system of the class (log-norm ``mu``,
    ``||n||_P <= w_n``) is ``de/dt = mu e + w_n``, envelope ``w_n (e^{mu tau} - 1)/mu``, so
    ``D / E = w_bar / w_n`` for every ``tau`` and either sign of ``mu``."""
    ratio = wbar_unit / wneed_unit if wneed_unit > 0 else math.inf
    return make_check(
        id="lemma1.lognorm", condition="lemma1", form="consistent",
        title="Log-norm Lemma 1 bound is a valid inter-sample bound",
        equation="Lemma 1, eq. (16)-(19); docs/bound-forms.md §1",
        formula="[w_bar phi(mu, tau)] / [w_n phi(mu, tau)] = w_bar / w_n >= 1, "
                "phi(mu, tau) = (e^{mu tau} - 1)/mu",
        value=ratio, threshold=1.0, sense=">=", evidence=evidence, rtol=1e-9,
        method=closed_form_method(mu_label).replace("L from", "mu from"),
        data={"wbar_unit": wbar_unit, "wneed_unit": wneed_unit, "mu": mu})
