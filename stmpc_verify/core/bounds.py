"""Inter-sample error bounds, trigger threshold and minimum inter-trigger time.

The one place for the formulas of paper Lemma 1, rule (14) and Lemma 2 (docs/math.md §5.1-5.3),
shared by the runtime trigger and the offline conditions. Each reading is its own function:

* ``paper-literal``: the formulas as printed (docs/math.md shows where they are wrong);
  reproduced, never trusted.
* ``paper-linexp``: the paper-consistent linear-times-exponential bound (a reconstruction,
  docs/math.md §5.1).
* ``gronwall``: the sharp Gronwall bound (recommended default).
* ``lognorm``: the Gronwall bound with the one-sided Lipschitz constant (log-norm) ``mu`` of
  the frame-corrected Jacobian in place of ``L``, valid for ``mu`` of either sign
  (docs/bound-forms.md §1-§4).

The constant a form grows with is its *growth* constant: ``L`` for the first three, ``mu``
for ``lognorm``; every exponential below takes it as ``L``.  :func:`phi` is the one helper for
``(e^{g tau} - 1)/g`` with its limit ``tau`` at ``g = 0`` (docs/bound-forms.md §1).

Notation: ``L`` the Lipschitz constant in the P-norm (``L_P``), ``w_bar`` the bound on
``||n||_P`` (:func:`w_bar`), ``theta`` the consistent threshold (:func:`threshold`).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy.optimize import brentq
from scipy.special import lambertw

BoundForm = Literal["gronwall", "paper-literal", "paper-linexp", "lognorm"]
BOUND_FORMS: tuple[str, ...] = ("gronwall", "paper-literal", "paper-linexp", "lognorm")
#: Forms whose growth constant may be zero or negative (a log-norm, docs/bound-forms.md §1).
SIGNED_FORMS: tuple[str, ...] = ("lognorm",)
#: Bound forms whose growth constant is the log-norm ``mu`` instead of ``L`` (Design.growth).
LOGNORM_FORMS: tuple[str, ...] = ("lognorm",)
#: |g tau| below which :func:`phi` uses its series (relative error < 1e-16).
_PHI_SERIES = 1e-8


def phi(g: float, tau: float | np.ndarray):
    """``(e^{g tau} - 1) / g`` for any real ``g``, with the limit ``tau`` at ``g = 0``
    (docs/bound-forms.md §1: the disturbance term of Lemma 1 with growth ``g``)."""
    tau = np.asarray(tau, float)
    x = g * tau
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(np.abs(x) < _PHI_SERIES, tau * (1.0 + 0.5 * x),
                       np.expm1(x) / (g if g != 0 else 1.0))
    return out if out.ndim else float(out)


def w_bar(P: np.ndarray, eta: float, basis: np.ndarray | None = None) -> float:
    """Bound on ``||n||_P`` given ``||n||_2 <= eta`` (docs/math.md §5.1).

    ``sqrt(lambda_max(P)) * eta``; with ``basis`` (orthonormal basis ``U`` of the range of the
    disturbance channel) the sharper ``sqrt(lambda_max(U^T P U)) * eta``.
    """
    M = P if basis is None else basis.T @ P @ basis
    return math.sqrt(float(np.linalg.eigvalsh(M).max())) * eta


# -- Lemma 1 ------------------------------------------------------------------------------------
def lemma1_bound_gronwall(e0: float, tau: float | np.ndarray, L: float, wbar: float):
    """Sharp Gronwall bound ``B_G = e0 e^{L tau} + (w_bar / L)(e^{L tau} - 1)``
    (Lemma 1, docs/math.md §5.1 "Recommended")."""
    g = np.exp(L * np.asarray(tau))
    return e0 * g + wbar / L * (g - 1.0)


def lemma1_bound_lognorm(e0: float, tau: float | np.ndarray, mu: float, wbar: float):
    """Log-norm Lemma 1 bound ``B_mu = e0 e^{mu tau} + w_bar (e^{mu tau} - 1)/mu`` (limit
    ``e0 + w_bar tau`` at ``mu = 0``), valid for ``mu`` of either sign when ``mu`` bounds the
    ``P``-log-norm of the frame-corrected Jacobian on a set convex in ``x`` that holds ``x``
    and ``x_hat`` (Lemma 1, eq. (16); docs/bound-forms.md §1)."""
    return e0 * np.exp(mu * np.asarray(tau)) + wbar * phi(mu, tau)


def lemma1_bound_linexp(e0: float, tau: float | np.ndarray, L: float, wbar: float):
    """Paper-consistent Lemma 1 bound ``B_le = (e0 + w_bar tau) e^{L tau}`` (docs/math.md §5.1
    [RECON]; the form used in proof eq. (19))."""
    tau = np.asarray(tau)
    return (e0 + wbar * tau) * np.exp(L * tau)


def lemma1_bound_paper(e0: float, tau: float | np.ndarray, l_f: float, eta: float,
                       lam_max_P: float):
    """Lemma 1 as printed: ``e0 e^{l_f tau} + eta lambda_max(P) tau`` (docs/math.md §5.1 [ERROR]:
    not a valid bound; the disturbance term must grow like ``(e^{L tau} - 1)/L``)."""
    tau = np.asarray(tau)
    return e0 * np.exp(l_f * tau) + eta * lam_max_P * tau


# -- rule (14): threshold ------------------------------------------------------------------------
def threshold(r: float, d: float, L: float, T: float) -> float:
    """Consistent trigger threshold ``theta = (r - d) e^{-L T}`` (rule (14), docs/math.md §5.2
    [RECON]); P-norm units, delivers step (20): ``||e(t_{k+1})||_P e^{L T} <= r - d``.
    With the log-norm form ``L`` is ``mu`` (either sign; docs/bound-forms.md §2)."""
    return (r - d) * math.exp(-L * T)


def threshold_time_varying(r: float, d: float, L: float, T: float, s_minus_tk: float) -> float:
    """Less conservative variant ``theta(s) = (r - d) e^{-L (t_k + T - s)}`` (docs/math.md §5.2)."""
    return (r - d) * math.exp(-L * (T - s_minus_tk))


def threshold_paper(r: float, d: float, eta: float, lam_max_P: float, l_f: float,
                    T: float) -> float:
    """Threshold of rule (14) as printed: ``(r - d) / (eta sqrt(lambda_max(P)) e^{l_f T})``
    (docs/math.md §5.2 [ERROR]: units of time, compared against a P-norm)."""
    return (r - d) / (eta * math.sqrt(lam_max_P) * math.exp(l_f * T))


# -- next sampling instant (closed forms of rule (14)) -------------------------------------------
def next_sample_interval(e0: float, theta: float, L: float, wbar: float,
                         form: BoundForm = "gronwall", *, eta: float = 0.0,
                         lam_max_P: float = 1.0) -> float:
    """``t_k^{i+1} - t_k^i = inf{tau > 0 : B(tau) >= theta}`` for the chosen bound form.

    * ``gronwall``: ``(1/L) ln((theta + w/L) / (e0 + w/L))`` (docs/math.md §5.2).
    * ``paper-linexp``: ``[(b/L) W((L theta / b) e^{L a / b}) - a] / b``, ``a = e0, b = w``.
    * ``paper-literal``: root of ``e0 e^{l_f tau} + eta lambda_max(P) tau = theta`` (``theta``
      then is :func:`threshold_paper`, ``L`` is ``l_f``).

    Returns 0 when ``e0 >= theta`` and ``inf`` when the bound never reaches ``theta``.
    """
    if e0 >= theta:
        return 0.0
    if form == "gronwall":
        if wbar == 0 and e0 == 0:
            return math.inf
        return math.log((theta + wbar / L) / (e0 + wbar / L)) / L
    if form == "paper-linexp":
        a, b = e0, wbar
        if b == 0:
            return math.inf if a == 0 else math.log(theta / a) / L
        expo = L * a / b
        if expo < 600:
            z = float(np.real(lambertw(L * theta / b * math.exp(expo))))
            return (b / L * z - a) / b
        return _root(lambda s: lemma1_bound_linexp(a, s, L, b) - theta, theta, L)
    if form == "paper-literal":
        if eta * lam_max_P == 0 and e0 == 0:
            return math.inf
        return _root(lambda s: lemma1_bound_paper(e0, s, L, eta, lam_max_P) - theta, theta, L)
    if form == "lognorm":
        return next_sample_interval_lognorm(e0, theta, L, wbar)
    raise ValueError(f"unknown bound form {form!r}")


def next_sample_interval_lognorm(e0: float, theta: float, mu: float, wbar: float) -> float:
    """Crossing time of the log-norm bound, ``inf{tau > 0 : B_mu(tau) >= theta}`` (rule (14)
    with :func:`lemma1_bound_lognorm`; docs/bound-forms.md §2).

    ``B_mu(tau) = (e0 + w/mu) e^{mu tau} - w/mu`` gives ``e^{mu tau} = 1 + mu (theta - e0) /
    (mu e0 + w)``, i.e. ``tau = log1p(mu (theta - e0) / (mu e0 + w)) / mu`` (``(theta - e0) /
    w`` at ``mu = 0``).  For ``mu < 0`` the bound tends to ``w / |mu|`` and never reaches a
    threshold at or above it: ``inf``.  Returns 0 when ``e0 >= theta``.
    """
    if e0 >= theta:
        return 0.0
    den = mu * e0 + wbar
    if den <= 0.0:     # mu < 0 and e0 at or above the steady state w/|mu|: B_mu non-increasing
        return math.inf
    arg = mu * (theta - e0) / den
    if arg <= -1.0:    # mu < 0, theta >= w/|mu|: the bound never reaches theta
        return math.inf
    if abs(arg) < _PHI_SERIES:
        return (theta - e0) / den * (1.0 - 0.5 * arg)
    return math.log1p(arg) / mu


def _root(g, theta: float, L: float) -> float:  # noqa: ANN001
    hi = 1e-3
    while g(hi) < 0:
        hi *= 2
        if hi > 1e6:
            return math.inf
    return float(brentq(g, 0.0, hi, xtol=1e-14, rtol=1e-12))


# -- Lemma 2 -------------------------------------------------------------------------------------
def delta_min_paper(r: float, d: float, l_f: float, eta: float, lam_max_P: float,
                    T: float) -> float:
    """Lemma 2 as printed: ``(1/l_f) ln(1 + (r - d) l_f / (eta^2 sqrt(lambda_max(P)) e^{l_f T}))``
    (docs/math.md §5.3 [PAPER]/[ERROR]: eta^2 is dimensionally wrong)."""
    if eta == 0:
        return math.inf
    return math.log1p((r - d) * l_f / (eta**2 * math.sqrt(lam_max_P) * math.exp(l_f * T))) / l_f


def delta_min_gronwall(r: float, d: float, L: float, wbar: float, T: float) -> float:
    """Consistent Lemma 2: ``delta_min = (1/L) ln(1 + L (r - d) e^{-L T} / w_bar)``
    (docs/math.md §5.3 [RECON]; equals the first sampling interval of the Gronwall rule)."""
    if wbar == 0:
        return math.inf
    return math.log1p(L * threshold(r, d, L, T) / wbar) / L


def delta_min_linexp(r: float, d: float, L: float, wbar: float, T: float) -> float:
    """Lemma 2 with the linear-exp bound: ``W(L (r - d) e^{-L T} / w_bar) / L``
    (docs/math.md §5.3)."""
    if wbar == 0:
        return math.inf
    return float(np.real(lambertw(L * threshold(r, d, L, T) / wbar))) / L


def delta_min_lognorm(r: float, d: float, mu: float, wbar: float, T: float) -> float:
    """Lemma 2 with the log-norm bound: the first sampling interval from ``e0 = 0``,
    ``delta_min = log1p(mu theta / w_bar) / mu`` with ``theta = (r - d) e^{-mu T}`` (limit
    ``theta / w_bar`` at ``mu = 0``; ``inf`` when ``mu < 0`` and ``theta >= w_bar/|mu|``)
    (Lemma 2, eq. (17); docs/bound-forms.md §3)."""
    if wbar == 0:
        return math.inf
    return next_sample_interval_lognorm(0.0, threshold(r, d, mu, T), mu, wbar)


def delta_min(form: BoundForm, *, r: float, d: float, L: float, wbar: float, T: float,
              eta: float, lam_max_P: float) -> float:
    """``delta_min`` in the named reading (uncapped; callers use ``min(delta_min, T)``);
    ``L`` is the form's growth constant (``mu`` for ``lognorm``)."""
    if form == "gronwall":
        return delta_min_gronwall(r, d, L, wbar, T)
    if form == "paper-linexp":
        return delta_min_linexp(r, d, L, wbar, T)
    if form == "paper-literal":
        return delta_min_paper(r, d, L, eta, lam_max_P, T)
    if form == "lognorm":
        return delta_min_lognorm(r, d, L, wbar, T)
    raise ValueError(f"unknown bound form {form!r}")
