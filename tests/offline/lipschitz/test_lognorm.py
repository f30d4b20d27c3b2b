"""The log-norm ``mu`` of the ``lognorm`` bound form (docs/bound-forms.md §1) on a linear
system whose ``mu`` and worst-case error growth are known in closed form, and the trigger
running on it (``design.growth``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stmpc_verify import ScenarioError, build
from stmpc_verify.core.design import Design
from stmpc_verify.core.scenario import scenario_from_data
from stmpc_verify.offline.design import design_from_scenario, trigger_mu
from stmpc_verify.offline.lipschitz import lipschitz_constants, trigger_lognorm
from stmpc_verify.runtime.trigger import sample_instants, trigger_config

A_NORMAL = (-1.0, 4.0, -4.0, -1.0)   # A = [[-a, b], [-b, -a]], a = 1, b = 4: mu_I = -1


def _problem(bound: str = "lognorm", use: str = "computed"):
    a11, a12, a21, a22 = A_NORMAL
    data = {
        "schema": "stmpc-verify/scenario/1", "name": "toy-lognorm", "x0": [0.0, 0.0],
        "model": {"factory": "tests.offline.lipschitz.test_lipschitz:linear2",
                  "params": {"a11": a11, "a12": a12, "a21": a21, "a22": a22}},
        "trajectory": {"kind": "line", "params": {"vx": 0.5, "vy": 0.2}},
        "weights": {"Q": [1.0, 1.0], "R": [1.0, 1.0], "P": [1.0, 1.0]},
        "horizon": {"T": 0.5, "control_period": 0.1},
        "disturbance": {"eta": 0.5},
        "terminal": {"r": 0.5, "alpha": 0.9, "design": "given", "frame": "inertial"},
        "simulation": {"duration": 3.0},
        "trigger": {"bound": bound, "refined_wbar": False},
        "lipschitz": {"operating_set": "reference-box", "box_halfwidth": [1.0, 1.0],
                      "samples": 200, "evt_blocks": 10, "use": use, "paper_value": 1.0},
    }
    return build(scenario_from_data(data))


@pytest.fixture(scope="module")
def problem():
    return _problem()


def test_sound_mu_of_normal_linear_system_is_minus_a(problem) -> None:
    mu, ev, label = trigger_lognorm(problem, np.eye(2), "inertial")
    assert ev == "sound" and "sound" in label
    assert -1.0 <= mu <= -1.0 + 1e-6          # exact: lambda_max((A + A^T)/2) = -a
    # the P-norm Lipschitz constant of the same system is ||A|| = sqrt(17)
    d = design_from_scenario(problem)
    assert d.bound == "lognorm" and d.mu == pytest.approx(mu) and d.growth == d.mu
    # the B&B spends its budget on mu for this form; L_P and l2 stay sound (>= exact)
    assert d.L >= math.sqrt(17.0) * (1 - 1e-12)
    rep = lipschitz_constants(problem, np.eye(2), "inertial")
    for q in ("l2", "LP"):
        assert rep.value(q, "sound", "set") >= math.sqrt(17.0) * (1 - 1e-12), q


def test_lognorm_needs_computed_mu() -> None:
    with pytest.raises(ScenarioError, match="trigger.bound"):
        trigger_mu(_problem(use="paper"), np.eye(2), "inertial")
    bare = Design(P=np.eye(2), K=np.zeros((2, 2)), frame="inertial", r=0.5, d=0.45, T=0.5,
                  L=1.0, L_evidence="sound", L_source="x", eta=0.1, wbar_gain=1.0,
                  bound="lognorm")
    with pytest.raises(ValueError, match="mu"):
        _ = bare.theta


def test_design_data_roundtrip_keeps_mu(problem) -> None:
    d = design_from_scenario(problem)
    back = Design.from_data(d.to_data())
    assert back.mu == d.mu and back.mu_evidence == "sound" and back.growth == d.growth
    assert back.theta == pytest.approx(d.theta) and back.delta_min == pytest.approx(d.delta_min)


def _worst_error(a: float, b: float, w: float, times: np.ndarray) -> np.ndarray:
    """``||e(t)||`` of ``e' = A e + n``, ``e(0) = 0``, under the disturbance that pushes
    ``||e||`` up fastest: ``n = w e / ||e||`` (for normal ``A`` the rotation part leaves the
    norm alone, so ``d||e||/dt = -a ||e|| + w``): ``||e(t)|| = w (1 - e^{-a t}) / a``.
    Integrated numerically (RK4 on the 2-d system) to stay independent of the formula."""
    A = np.array([[-a, b], [-b, -a]])
    assert np.all(np.isfinite(times)) and times.max() < 10.0
    out, x, t, h = [], np.array([1e-12, 0.0]), 0.0, 1e-4
    for tk in times:
        while t < tk - 1e-12:
            def f(z: np.ndarray) -> np.ndarray:
                return A @ z + w * z / np.linalg.norm(z)
            hs = min(h, tk - t)
            k1 = f(x)
            k2 = f(x + hs / 2 * k1)
            k3 = f(x + hs / 2 * k2)
            k4 = f(x + hs * k3)
            x, t = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + hs
        out.append(float(np.linalg.norm(x)))
    return np.array(out)


def test_trigger_on_lognorm_design_keeps_measured_error_below_threshold(problem) -> None:
    """Measured check: the worst-case error at every instant the lognorm trigger samples is
    at most theta; at the first sample it equals theta (the bound is sharp here)."""
    d = design_from_scenario(problem)
    cfg = trigger_config(d, delta_s=1e-3)
    assert 0.05 < d.delta_min < d.T      # the worst case does reach theta inside T
    first = sample_instants(cfg, np.zeros(1))[0]
    assert first.kind == "sample"
    t1 = first.steps * cfg.delta_s
    e1 = _worst_error(1.0, 4.0, d.wbar, np.array([t1]))[0]
    assert e1 <= cfg.theta * (1 + 1e-6)
    # continuous first crossing of the worst case equals delta_min (sharp)
    e_dm = _worst_error(1.0, 4.0, d.wbar, np.array([d.delta_min]))[0]
    assert e_dm == pytest.approx(cfg.theta, rel=1e-5)


def test_trigger_with_too_small_mu_samples_too_late(problem) -> None:
    """Broken variant: the same design with mu below the true log-norm samples after the
    worst-case error has passed its threshold."""
    d = design_from_scenario(problem)
    bad = d.replace(mu=d.mu - 1.0)
    cfg = trigger_config(bad, delta_s=1e-3)
    first = sample_instants(cfg, np.zeros(1))[0]
    assert first.kind == "sample"
    t1 = first.steps * cfg.delta_s
    e1 = _worst_error(1.0, 4.0, bad.wbar, np.array([t1]))[0]
    assert e1 > cfg.theta * 1.01


def test_focus_on_mu_stays_sound_on_falcon() -> None:
    """Soundness of the focused refinement on the AUV: every quantity's bound is at least
    its sampled maximum (a focused bound below a sampled value would be a bug)."""
    from stmpc_verify import load_problem

    p = load_problem("paper-case1-tuned")
    p = build(p.scenario.with_updates({"trigger.bound": "lognorm", "lipschitz.samples": 200}))
    P = np.diag([5e3, 7e3, 150.0, 120.0, 390.0, 2.2])
    rep = lipschitz_constants(p, P, "reference", max_boxes=300)
    for q in ("l2", "LP", "mu"):
        assert rep.value(q, "sound", "set") >= rep.value(q, "sampled", "set"), q
