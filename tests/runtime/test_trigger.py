"""Self-trigger rule (14), flooring and termination (docs/math.md §5.2, 8): unit tests.

Oracles: the Lemma-1 bound formulas written out here from the spec (not taken from the code
under test) and solved by scipy's ``brentq``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.runtime.trigger import (
    continuous_interval,
    decide,
    default_epsilon,
    enters_terminal_set,
    sample_instants,
    terminal_input,
    trigger_config,
)

P = np.diag([10.0, 10.0, 1.0, 0.1, 0.1, 0.1])


def make(bound: str = "gronwall", *, L: float = 1.86, eta: float = 0.05, r: float = 0.2,
         d: float = 0.16, T: float = 0.7, wbar: float | None = None) -> Design:
    wb = math.sqrt(10.0) * eta if wbar is None else wbar
    return Design(P=P, K=np.zeros((3, 6)), frame="inertial", r=r, d=d, T=T, L=L,
                  L_evidence="sampled", L_source="test", eta=eta,
                  wbar_gain=wb / eta if eta > 0 else 0.0, bound=bound)


# docs/math.md §5.1 / 5.2, written out independently
def b_gronwall(e0, tau, L, w):  # noqa: ANN001,ANN201
    return e0 * math.exp(L * tau) + w / L * (math.exp(L * tau) - 1)


def b_linexp(e0, tau, L, w):  # noqa: ANN001,ANN201
    return (e0 + w * tau) * math.exp(L * tau)


def b_paper(e0, tau, L, eta, lmax):  # noqa: ANN001,ANN201
    return e0 * math.exp(L * tau) + eta * lmax * tau


def theta_consistent(r, d, L, T):  # noqa: ANN001,ANN201
    return (r - d) * math.exp(-L * T)


def root(f) -> float:  # noqa: ANN001
    hi = 1e-3
    while f(hi) < 0:
        hi *= 2
    return brentq(f, 0.0, hi, xtol=1e-15, rtol=1e-13)


@pytest.mark.parametrize("bound", ["gronwall", "paper-linexp", "paper-literal"])
@pytest.mark.parametrize("frac", [0.0, 0.1, 0.5, 0.9, 0.999])
def test_closed_form_matches_root_of_bound(bound: str, frac: float) -> None:
    des = make(bound)
    cfg = trigger_config(des, delta_s=0.01)
    L, w, eta = des.L, des.wbar, des.eta
    if bound == "paper-literal":
        th = (des.r - des.d) / (eta * math.sqrt(10.0) * math.exp(L * 0.7))  # rule (14) printed
        assert cfg.theta == pytest.approx(th, rel=1e-12)
        g = lambda tau, e0: b_paper(e0, tau, L, eta, 10.0) - th  # noqa: E731
    else:
        th = theta_consistent(des.r, des.d, L, 0.7)
        assert cfg.theta == pytest.approx(th, rel=1e-12)
        fb = b_gronwall if bound == "gronwall" else b_linexp
        g = lambda tau, e0: fb(e0, tau, L, w) - th  # noqa: E731
    e0 = frac * th
    expected = root(lambda tau: g(tau, e0))
    assert continuous_interval(cfg, e0, 0.0) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_first_interval_is_delta_min_gronwall() -> None:
    """Lemma 2 (consistent): with e(t_k) = 0 the first Gronwall interval equals delta_min,
    ``(1/L) ln(1 + L (r - d) e^{-LT} / w)`` written out here."""
    des = make()
    L, w = des.L, des.wbar
    dmin = math.log(1 + L * 0.04 * math.exp(-L * 0.7) / w) / L
    cfg = trigger_config(des, delta_s=0.01)
    assert cfg.delta_min == pytest.approx(dmin, rel=1e-12)
    assert continuous_interval(cfg, 0.0, 0.0) == pytest.approx(dmin, rel=1e-12)


@pytest.mark.parametrize("bound", ["gronwall", "paper-linexp"])
@pytest.mark.parametrize("frac,s_i", [(0.0, 0.0), (0.3, 0.2), (0.8, 0.1)])
def test_time_varying_threshold_root(bound: str, frac: float, s_i: float) -> None:
    des = make(bound)
    cfg = trigger_config(des, delta_s=0.01, threshold="time-varying")
    L, w = des.L, des.wbar
    fb = b_gronwall if bound == "gronwall" else b_linexp
    e0 = frac * theta_consistent(0.2, 0.16, L, 0.7)

    def g(tau: float) -> float:  # theta(s) = (r - d) e^{-L (t_k + T - s)}
        return fb(e0, tau, L, w) - 0.04 * math.exp(-L * (0.7 - s_i - tau))

    tau = continuous_interval(cfg, e0, s_i)
    if g(0.7 - s_i) < 0:
        assert math.isinf(tau)
    else:
        assert tau == pytest.approx(brentq(g, 0, 0.7 - s_i, xtol=1e-15), rel=1e-9)
        const = trigger_config(des, delta_s=0.01)
        assert tau >= continuous_interval(const, e0, s_i) - 1e-12  # less conservative


def test_floor_to_sensor_grid_and_sample() -> None:
    des = make()
    cfg = trigger_config(des, delta_s=0.01)
    dec = decide(cfg, 0.0, 0, 0)
    assert dec.kind == "sample"
    assert dec.steps == math.floor(cfg.delta_min / 0.01)
    assert dec.steps * 0.01 <= cfg.delta_min < (dec.steps + 1) * 0.01


def test_proximate_termination_triggers_at_current_sample() -> None:
    des = make()
    cfg = trigger_config(des, delta_s=0.01)
    # error at the threshold: next instant is now -> t_{k+1} = t_k^i
    dec = decide(cfg, cfg.theta, 1, 30)
    assert (dec.kind, dec.steps, dec.reason) == ("trigger", 30, "proximate")
    # error whose interval is below one grid step also terminates (floored interval 0)
    e = cfg.theta * 0.999
    tau = continuous_interval(cfg, e, 0.3)
    assert 0 < tau < 0.01
    assert decide(cfg, e, 2, 30).kind == "trigger"


def test_cap_at_T() -> None:
    des = make(eta=0.0005)  # delta_min > T
    cfg = trigger_config(des, delta_s=0.01)
    assert cfg.delta_min > 0.7
    dec = decide(cfg, 0.0, 0, 0)
    assert (dec.kind, dec.steps, dec.reason) == ("trigger", 70, "cap")
    no_dist = trigger_config(make(eta=0.0, wbar=0.0), delta_s=0.01)
    assert decide(no_dist, 0.0, 0, 0).steps == 70


def test_grid_violation_flagged_when_delta_min_below_grid() -> None:
    des = make(eta=5.0)
    cfg = trigger_config(des, delta_s=0.01)
    assert cfg.delta_min < 0.01
    assert cfg.epsilon == pytest.approx(cfg.delta_min / 2)
    dec = decide(cfg, 0.0, 0, 0)
    assert dec.grid_violation and dec.steps == 1


def test_epsilon_default_and_validation() -> None:
    assert default_epsilon(0.01, 0.5) == 0.01
    assert default_epsilon(0.01, 0.004) == 0.002
    des = make()
    with pytest.raises(ScenarioError, match="trigger.epsilon"):
        trigger_config(des, delta_s=0.01, epsilon=1.0)
    with pytest.raises(ScenarioError, match="not a whole multiple"):
        trigger_config(des, delta_s=0.03)
    with pytest.raises(ScenarioError, match="paper-literal"):
        trigger_config(make("paper-literal"), delta_s=0.01, threshold="time-varying")
    with pytest.raises(ScenarioError, match="r > d"):
        trigger_config(make(r=0.16, d=0.16), delta_s=0.01)


@settings(max_examples=200, deadline=None)
@given(errs=st.lists(st.floats(0.0, 0.05), min_size=1, max_size=40),
       eta=st.sampled_from([0.005, 0.02, 0.05, 0.2]),
       bound=st.sampled_from(["gronwall", "paper-linexp"]))
def test_inter_trigger_at_least_delta_min_up_to_grid(errs: list[float], eta: float,
                                                     bound: str) -> None:
    """Whatever is measured at the samples, t_{k+1} - t_k >= min(delta_min, T) up to one
    sensor step (Lemma 2 and the i >= 1 termination rule), and never more than T."""
    des = make(bound, eta=eta)
    cfg = trigger_config(des, delta_s=0.01)
    decisions = sample_instants(cfg, np.array([0.0] + errs))
    last = decisions[-1]
    assert last.kind == "trigger"
    interval = last.steps * 0.01
    assert interval >= min(cfg.delta_min, 0.7) - 0.01 - 1e-12
    assert interval <= 0.7 + 1e-12
    steps = [dd.steps for dd in decisions]
    assert all(b >= a for a, b in zip(steps, steps[1:], strict=False))


def test_dual_mode_helpers() -> None:
    assert enters_terminal_set(0.2, 0.2) and not enters_terminal_set(0.2000001, 0.2)
    u = terminal_input(np.array([100.0, 0.0, -990.0]), np.array([950.0, -5.0, -20.0]),
                       np.full(3, -1000.0), np.full(3, 1000.0))
    np.testing.assert_array_equal(u, [1000.0, -5.0, -1000.0])
