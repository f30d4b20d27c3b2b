"""Lemma 1 bounds, rule (14) and Lemma 2 (docs/math.md §5.1-5.3): closed forms against numerical
root finding and against the formulas written out by hand from the spec."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from stmpc_verify.core import bounds

pos = st.floats(1e-3, 5.0)


@given(e0=st.floats(0, 0.03), L=pos, wbar=st.floats(1e-4, 0.1), theta=st.floats(0.031, 0.1))
def test_gronwall_interval_is_root_of_bound(e0: float, L: float, wbar: float,
                                            theta: float) -> None:
    tau = bounds.next_sample_interval(e0, theta, L, wbar, "gronwall")
    root = brentq(lambda s: bounds.lemma1_bound_gronwall(e0, s, L, wbar) - theta, 0, 50 / L,
                  xtol=1e-14)
    assert tau == pytest.approx(root, rel=1e-9, abs=1e-12)


@given(e0=st.floats(0, 0.03), L=pos, wbar=st.floats(1e-4, 0.1), theta=st.floats(0.031, 0.1))
def test_linexp_interval_is_root_of_bound(e0: float, L: float, wbar: float,
                                          theta: float) -> None:
    tau = bounds.next_sample_interval(e0, theta, L, wbar, "paper-linexp")
    root = brentq(lambda s: bounds.lemma1_bound_linexp(e0, s, L, wbar) - theta, 0, 50 / L,
                  xtol=1e-14)
    assert tau == pytest.approx(root, rel=1e-8, abs=1e-12)


def test_linexp_large_argument_fallback() -> None:
    # L a / b > 600 would overflow exp(): the root-finding branch must give the same answer.
    e0, L, wbar, theta = 0.05, 2.0, 1e-5, 0.08
    tau = bounds.next_sample_interval(e0, theta, L, wbar, "paper-linexp")
    assert bounds.lemma1_bound_linexp(e0, tau, L, wbar) == pytest.approx(theta, rel=1e-9)


def test_paper_literal_interval() -> None:
    e0, l_f, eta, lam = 0.01, 1.86, 0.003, 10.0
    theta = bounds.threshold_paper(0.2, 0.16, eta, lam, l_f, 0.7)
    tau = bounds.next_sample_interval(e0, theta, l_f, 0.0, "paper-literal", eta=eta,
                                      lam_max_P=lam)
    assert e0 * math.exp(l_f * tau) + eta * lam * tau == pytest.approx(theta, rel=1e-9)


def test_threshold_by_hand() -> None:
    assert bounds.threshold(0.2, 0.16, 1.86, 0.7) == pytest.approx(0.04 * math.exp(-1.302))
    # printed form: (r - d) / (eta sqrt(lmax P) e^{l_f T})
    assert bounds.threshold_paper(0.2, 0.16, 0.003, 10.0, 1.86, 0.7) == pytest.approx(
        0.04 / (0.003 * math.sqrt(10.0) * math.exp(1.302)))


def test_delta_min_readings_by_hand() -> None:
    r, d, L, T, eta, lam = 0.2, 0.16, 1.86, 0.7, 0.003, 10.0
    wbar = math.sqrt(lam) * eta
    x = L * (r - d) * math.exp(-L * T) / wbar
    assert bounds.delta_min_gronwall(r, d, L, wbar, T) == pytest.approx(math.log(1 + x) / L)
    # paper: (1/l_f) ln(1 + (r - d) l_f / (eta^2 sqrt(lmax) e^{l_f T}))
    assert bounds.delta_min_paper(r, d, L, eta, lam, T) == pytest.approx(
        math.log(1 + (r - d) * L / (eta**2 * math.sqrt(lam) * math.exp(L * T))) / L)
    w = bounds.delta_min_linexp(r, d, L, wbar, T)
    assert w * L * math.exp(w * L) == pytest.approx(x)  # W(x) e^{W(x)} = x


@given(r=st.floats(0.05, 1.0), alpha=st.floats(0.05, 0.95), L=pos, wbar=st.floats(1e-5, 0.1),
       T=st.floats(0.1, 2.0))
def test_delta_min_is_first_gronwall_interval_and_linexp_is_smaller(
        r: float, alpha: float, L: float, wbar: float, T: float) -> None:
    d = alpha * r
    theta = bounds.threshold(r, d, L, T)
    dm = bounds.delta_min_gronwall(r, d, L, wbar, T)
    assert bounds.next_sample_interval(0.0, theta, L, wbar, "gronwall") == pytest.approx(dm)
    assert bounds.delta_min_linexp(r, d, L, wbar, T) <= dm * (1 + 1e-12)
    assert dm > 0


def test_delta_min_vanishes_at_r_equal_d() -> None:
    assert bounds.delta_min_gronwall(0.2, 0.2, 1.0, 0.01, 0.7) == 0.0
    assert bounds.delta_min_linexp(0.2, 0.2, 1.0, 0.01, 0.7) == 0.0


def test_w_bar_refined_uses_velocity_block() -> None:
    P = np.diag([10.0, 10.0, 1.0, 0.1, 0.1, 0.1])
    U = np.zeros((6, 3))
    U[3:, :] = np.eye(3)
    assert bounds.w_bar(P, 0.003) == pytest.approx(math.sqrt(10.0) * 0.003)
    assert bounds.w_bar(P, 0.003, U) == pytest.approx(math.sqrt(0.1) * 0.003)


def test_interval_zero_when_already_above_threshold() -> None:
    assert bounds.next_sample_interval(0.05, 0.04, 1.0, 0.01) == 0.0


# -- lognorm form (docs/bound-forms.md §1-§4) ----------------------------------------------------
signed = st.floats(-5.0, 5.0)


@given(g=signed, tau=st.floats(0.0, 2.0))
def test_phi_matches_quadrature_either_sign(g: float, tau: float) -> None:
    # phi(g, tau) = int_0^tau e^{g s} ds, written out independently by the trapezoid rule
    s = np.linspace(0.0, tau, 4001)
    ref = float(np.trapezoid(np.exp(g * s), s)) if tau > 0 else 0.0
    assert bounds.phi(g, tau) == pytest.approx(ref, rel=1e-6, abs=1e-12)


def test_phi_continuous_at_zero() -> None:
    for tau in (0.1, 1.0, 3.0):
        assert bounds.phi(1e-12, tau) == pytest.approx(tau, rel=1e-9)
        assert bounds.phi(-1e-12, tau) == pytest.approx(tau, rel=1e-9)
        assert bounds.phi(0.0, tau) == tau


@given(e0=st.floats(0, 0.03), mu=signed, wbar=st.floats(1e-4, 0.1),
       theta=st.floats(0.031, 0.1))
def test_lognorm_interval_is_first_crossing(e0: float, mu: float, wbar: float,
                                            theta: float) -> None:
    tau = bounds.next_sample_interval(e0, theta, mu, wbar, "lognorm")
    B = lambda s: bounds.lemma1_bound_lognorm(e0, s, mu, wbar) - theta  # noqa: E731
    if math.isinf(tau):
        # never reached: for mu < 0 the bound stays below its limit w/|mu| <= theta
        assert mu < 0 and wbar / -mu <= theta * (1 + 1e-9)
        assert B(1e3) < 0
        return
    assert B(tau) == pytest.approx(0.0, abs=1e-9 * theta)
    # first crossing: below theta just before
    assert B(0.999 * tau) < 0


def test_lognorm_equals_gronwall_for_positive_mu() -> None:
    for e0, mu, w, th in ((0.0, 2.0, 1e-3, 0.05), (0.01, 0.3, 0.02, 0.04)):
        assert bounds.next_sample_interval(e0, th, mu, w, "lognorm") == pytest.approx(
            bounds.next_sample_interval(e0, th, mu, w, "gronwall"), rel=1e-12)
        assert bounds.delta_min("lognorm", r=0.2, d=0.1, L=mu, wbar=w, T=0.5, eta=0,
                                lam_max_P=1) == pytest.approx(
            bounds.delta_min_gronwall(0.2, 0.1, mu, w, 0.5), rel=1e-12)


def test_lognorm_delta_min_negative_mu_closed_form() -> None:
    # hand-written: theta = (r - d) e^{-mu T}; w (1 - e^{-a tau}) / a = theta, mu = -a
    r, d, a, w, T = 0.2, 0.1, 1.5, 0.5, 0.4
    theta = (r - d) * math.exp(a * T)          # 0.182 > r - d: contraction raises it
    exact = -math.log(1 - a * theta / w) / a
    assert bounds.delta_min_lognorm(r, d, -a, w, T) == pytest.approx(exact, rel=1e-12)
    # w = 0.1: the worst-case error tends to w / a = 0.067 < theta and never triggers
    assert math.isinf(bounds.delta_min_lognorm(r, d, -a, 0.1, T))
    assert math.isfinite(bounds.delta_min_lognorm(r, d, -a, 0.3, T))   # w / a = 0.2 > theta


def _worst_case_rotation_system(a: float, b: float, e0: np.ndarray, w: float, tau: float,
                                n: int = 4000) -> float:
    """||e(tau)|| of e' = A e + n, A = [[-a, b], [-b, -a]], with the disturbance that is
    worst for the final norm: n(s) = w e^{-A^T (tau - s)} u / ||.||, u the direction of
    e^{A tau} e0 (for normal A, e^{A t} = e^{-a t} R(b t), so every contribution is aligned).
    Integrated by RK4, independently of the toolkit."""
    A = np.array([[-a, b], [-b, -a]])
    c, s = math.cos(b * tau), math.sin(b * tau)
    drift = math.exp(-a * tau) * np.array([[c, s], [-s, c]]) @ e0
    u = drift / np.linalg.norm(drift) if np.linalg.norm(drift) > 0 else np.array([1.0, 0.0])

    def dist(t: float) -> np.ndarray:
        th = b * (tau - t)       # e^{A (tau - t)} = e^{-a (tau - t)} R(th); R(th)^-1 u
        cc, ss = math.cos(th), math.sin(th)
        return w * np.array([[cc, -ss], [ss, cc]]) @ u

    h, x, t = tau / n, np.array(e0, float), 0.0
    for _ in range(n):
        k1 = A @ x + dist(t)
        k2 = A @ (x + h / 2 * k1) + dist(t + h / 2)
        k3 = A @ (x + h / 2 * k2) + dist(t + h / 2)
        k4 = A @ (x + h * k3) + dist(t + h)
        x, t = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + h
    return float(np.linalg.norm(x))


@pytest.mark.parametrize("a", [1.2, 0.0, -0.7])
def test_lognorm_bound_is_exact_on_normal_linear_system(a: float) -> None:
    """Oracle: for A = [[-a, b], [-b, -a]] and P = I, mu_P(A) = -a exactly, ||A|| = sqrt(a^2 +
    b^2); the worst-case error norm equals the log-norm bound (it is sharp), and the Gronwall
    bound with L = ||A|| is strictly larger."""
    b, w, tau = 3.0, 0.05, 0.8
    e0 = np.array([0.03, -0.01])
    measured = _worst_case_rotation_system(a, b, e0, w, tau)
    B = bounds.lemma1_bound_lognorm(float(np.linalg.norm(e0)), tau, -a, w)
    assert measured == pytest.approx(B, rel=1e-7)
    L = math.hypot(a, b)
    assert bounds.lemma1_bound_gronwall(float(np.linalg.norm(e0)), tau, L, w) > 1.5 * B


def test_lognorm_bound_with_too_small_mu_is_exceeded() -> None:
    """Broken variant: a mu below the true log-norm gives a 'bound' the worst case exceeds."""
    a, b, w, tau = 1.2, 3.0, 0.05, 0.8
    e0 = np.array([0.03, -0.01])
    measured = _worst_case_rotation_system(a, b, e0, w, tau)
    broken = bounds.lemma1_bound_lognorm(float(np.linalg.norm(e0)), tau, -a - 0.3, w)
    assert measured > broken * 1.01


def test_lognorm_delta_min_is_first_threshold_crossing_of_worst_case() -> None:
    """Lemma 2 oracle: from e0 = 0 the worst-case error reaches theta exactly at
    delta_min_lognorm (mu = -a < 0 and a > 0 system); with a too-small mu the computed
    delta_min is later than the true crossing (the trigger would sample too late)."""
    a, b, w, r, d, T = 0.8, 2.0, 0.05, 0.2, 0.19, 0.3
    theta = bounds.threshold(r, d, -a, T)
    dm = bounds.delta_min_lognorm(r, d, -a, w, T)
    assert _worst_case_rotation_system(a, b, np.zeros(2), w, dm) == pytest.approx(theta,
                                                                                rel=1e-7)
    dm_bad = bounds.delta_min_lognorm(r, d, -a - 0.5, w, T)
    assert _worst_case_rotation_system(a, b, np.zeros(2), w, dm_bad) > \
        bounds.threshold(r, d, -a - 0.5, T)
