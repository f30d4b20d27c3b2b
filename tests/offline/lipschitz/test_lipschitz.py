"""Lipschitz constants l2, L_P, mu_P (stmpc_verify.offline.lipschitz; docs/math.md §5, 6)."""

from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import sqrtm

from stmpc_verify import ScenarioError, build, load_problem
from stmpc_verify.core.models import Model, path_derivatives
from stmpc_verify.core.scenario import scenario_from_data
from stmpc_verify.offline.lipschitz import LipschitzReport, lipschitz_constants, trigger_lipschitz
from stmpc_verify.offline.lipschitz.sampled import evt_estimate

# -- small models with known constants (import paths used by the scenarios below) ----------


def linear2(a11: float = -1.0, a12: float = 4.0, a21: float = 0.0, a22: float = -2.0) -> Model:
    """``xdot = A x + u + w`` (fully actuated, so any path is a reference)."""
    A = np.array([[a11, a12], [a21, a22]])
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 2)
    w = ca.SX.sym("w", 2)
    f = ca.Function("linear2", [x, u, w], [ca.DM(A) @ x + u + w])

    def reference(p: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        p0, p1 = path_derivatives(p, t, 1)
        return p0, p1 - ca.DM(A) @ p0

    return Model(name="linear2", state_names=("x1", "x2"), state_units=("-", "-"),
                 input_names=("u1", "u2"), input_units=("-", "-"),
                 disturbance_names=("w1", "w2"), f=f, G=np.eye(2), u_lb=-5 * np.ones(2),
                 u_ub=5 * np.ones(2), reference=reference)


def sine1() -> Model:
    """``xdot = sin(x) + u + w`` (scalar): Lipschitz constant ``sup |cos x|``."""
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    w = ca.SX.sym("w", 1)
    f = ca.Function("sine1", [x, u, w], [ca.sin(x) + u + w])

    def reference(p: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        p0, p1 = path_derivatives(p, t, 1)
        return p0[0], p1[0] - ca.sin(p0[0])

    return Model(name="sine1", state_names=("x",), state_units=("-",), input_names=("u",),
                 input_units=("-",), disturbance_names=("w",), f=f, G=np.eye(1),
                 u_lb=-np.ones(1), u_ub=np.ones(1), reference=reference)


def tanh1() -> Model:
    """``xdot = tanh(x) + u + w``: tanh has no interval rule, so no sound bound exists."""
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    w = ca.SX.sym("w", 1)
    f = ca.Function("tanh1", [x, u, w], [ca.tanh(x) + u + w])

    def reference(p: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        p0, p1 = path_derivatives(p, t, 1)
        return p0[0], p1[0] - ca.tanh(p0[0])

    return Model(name="tanh1", state_names=("x",), state_units=("-",), input_names=("u",),
                 input_units=("-",), disturbance_names=("w",), f=f, G=np.eye(1),
                 u_lb=-np.ones(1), u_ub=np.ones(1), reference=reference)


def _problem(factory: str, nx: int, nu: int, lipschitz: dict, trajectory: dict):
    data = {
        "schema": "stmpc-verify/scenario/1", "name": "toy", "x0": [0.0] * nx,
        "model": {"factory": factory}, "trajectory": trajectory,
        "weights": {"Q": [1.0] * nx, "R": [1.0] * nu},
        "terminal": {"r": 0.5, "alpha": 0.8, "design": "lqr", "frame": "inertial"},
        "simulation": {"duration": 3.0}, "lipschitz": lipschitz,
    }
    return build(scenario_from_data(data))


A_LIN = np.array([[-1.0, 4.0], [0.0, -2.0]])
P_LIN = np.array([[2.0, 0.5], [0.5, 1.0]])


@pytest.fixture(scope="module")
def linear_problem():
    return _problem("tests.offline.lipschitz.test_lipschitz:linear2", 2, 2,
                    {"operating_set": "reference-box", "box_halfwidth": [1.0, 2.0],
                     "samples": 200, "evt_blocks": 10},
                    {"kind": "line", "params": {"vx": 0.5, "vy": 0.2}})


@pytest.fixture(scope="module")
def case1():
    return load_problem("paper-case1")


# -- analytic oracles -----------------------------------------------------------------------

def test_linear_oracle_every_method(linear_problem):
    rep = lipschitz_constants(linear_problem, P_LIN, "inertial", max_boxes=50)
    W = np.real(sqrtm(P_LIN))
    M = W @ A_LIN @ np.linalg.inv(W)
    oracle = {"l2": np.linalg.norm(A_LIN, 2), "LP": np.linalg.norm(M, 2),
              "mu": np.linalg.eigvalsh(0.5 * (M + M.T)).max()}
    # hand check of the oracle itself: ||A||_2^2 = lambda_max(A^T A)
    assert oracle["l2"] == pytest.approx(np.sqrt(np.linalg.eigvalsh(A_LIN.T @ A_LIN).max()))
    for scope in ("set", "reference"):
        for q, v in oracle.items():
            assert rep.value(q, "sampled", scope) == pytest.approx(v, rel=1e-12)
            assert rep.value(q, "evt", scope) == pytest.approx(v, rel=1e-12)
            snd = rep.value(q, "sound", scope)
            assert v <= snd <= v + 1e-6 * (1 + abs(v)), (q, scope, snd, v)
    assert "degenerate" in rep.get("l2", "evt").note


@pytest.mark.parametrize("a, expected", [(1.0, 1.0), (0.3, 1.0)])
def test_sine_oracle_symmetric_box(a, expected):
    p = _problem("tests.offline.lipschitz.test_lipschitz:sine1", 1, 1,
                 {"operating_set": "absolute-box", "box_lower": [-a], "box_upper": [a],
                  "samples": 300, "evt_blocks": 10},
                 {"kind": "expr", "x": "0.1*sin(t)", "y": "t"})
    rep = lipschitz_constants(p, np.eye(1), "inertial", max_boxes=400)
    for q in ("l2", "LP", "mu"):  # P = 1: all three are sup |cos x| (mu: sup cos x)
        snd = rep.value(q, "sound")
        assert expected <= snd <= expected * 1.02
        assert rep.value(q, "sampled") <= expected
        assert rep.value(q, "sampled") > np.cos(a) - 1e-12


def test_sine_oracle_monotone_box():
    # On [0.5, 1.5] the slope cos x is largest at x = 0.5; with P = 4 nothing changes (scalar).
    p = _problem("tests.offline.lipschitz.test_lipschitz:sine1", 1, 1,
                 {"operating_set": "absolute-box", "box_lower": [0.5], "box_upper": [1.5],
                  "samples": 300, "evt_blocks": 10},
                 {"kind": "expr", "x": "0.1*sin(t)", "y": "t"})
    rep = lipschitz_constants(p, 4 * np.eye(1), "inertial", max_boxes=400)
    lf = np.cos(0.5)
    for q in ("l2", "LP", "mu"):
        assert lf <= rep.value(q, "sound") <= lf * 1.02
        assert rep.value(q, "sampled") <= lf
    # along the reference x_d = 0.1 sin t: sup cos(x_d) = 1 at t = 0
    assert 1.0 <= rep.value("l2", "sound", "reference") <= 1.02


def test_evt_recovers_uniform_endpoint():
    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 1.0, 5000)
    fit = evt_estimate(x, 50)
    assert fit["fit_ok"]
    assert fit["value"] == pytest.approx(1.0, abs=5e-3)
    assert fit["value"] >= fit["max_block_maximum"]


def test_evt_reports_a_poor_fit():
    # block maxima of a two-point distribution are not reverse-Weibull
    x = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5], 200)
    rng = np.random.default_rng(3)
    rng.shuffle(x)
    fit = evt_estimate(x, 100)
    assert not fit["fit_ok"] and fit["note"]


# -- the Falcon cases ------------------------------------------------------------------------

@pytest.mark.parametrize("frame", ["inertial", "reference"])
def test_case1_sound_not_below_sampled(case1, frame):
    rep = lipschitz_constants(case1, case1.P_given, frame, samples=600, max_boxes=500)
    for scope in ("set", "reference"):
        for q in ("l2", "LP", "mu"):
            snd = rep.value(q, "sound", scope)
            smp = rep.value(q, "sampled", scope)
            assert snd is not None, rep.get(q, "sound", scope).note
            assert snd >= smp, f"sound {q} on {scope} below a sampled value: a bug"
            lower = rep.get(q, "sound", scope).diagnostics["lower_used"]
            assert snd >= lower
    # docs/math.md §5: L_P <= l2 sqrt(lmax(P)/lmin(P)) = 10 l2 for the paper's P (sampled points)
    assert rep.value("LP", "sampled") <= 10 * rep.value("l2", "sound") + 1e-9
    # the frame map is orthogonal, so l2 of T J T^T equals l2 of J up to dT/dt T^T
    assert rep.frame == frame


def test_case1_report_is_json_and_round_trips(case1):
    rep = lipschitz_constants(case1, case1.P_given, "inertial", samples=300, max_boxes=200)
    text = json.dumps(rep.to_data())
    back = LipschitzReport.from_data(json.loads(text))
    assert back.to_data() == json.loads(text)
    d = rep.to_data()
    assert d["paper_value"] == 1.86
    assert len(d["profile"]["t"]) == len(d["profile"]["LP"]) > 10
    smp = rep.get("LP", "sampled")
    assert smp.seed is not None and smp.samples == 300
    assert rep.get("LP", "sound").kind == "upper-bound"
    assert rep.get("LP", "evt").kind == "estimate"
    assert smp.kind == "lower-estimate"
    # seeded: the same seed gives the same samples, another seed other samples
    again = lipschitz_constants(case1, case1.P_given, "inertial", samples=300,
                                methods=("sampled",))
    other = lipschitz_constants(case1, case1.P_given, "inertial", samples=300,
                                methods=("sampled",), seed=99)
    assert again.value("LP", "sampled") == smp.value
    assert other.value("LP", "sampled") != smp.value


def test_trigger_lipschitz_is_the_sound_bound(case1):
    L, evidence, label = trigger_lipschitz(case1, case1.P_given, "inertial")
    assert "sound" in label and "NOT" not in label and evidence.value == "sound"
    rep = lipschitz_constants(case1, case1.P_given, "inertial")
    assert L == rep.value("LP", "sound")
    assert L >= rep.value("LP", "sampled")
    assert trigger_lipschitz(case1, case1.P_given, "inertial") == (L, evidence, label)


def test_no_sound_rule_gives_a_labelled_estimate_not_a_bound():
    p = _problem("tests.offline.lipschitz.test_lipschitz:tanh1", 1, 1,
                 {"operating_set": "absolute-box", "box_lower": [-0.5], "box_upper": [0.5],
                  "samples": 500, "evt_blocks": 10},
                 {"kind": "expr", "x": "0.1*sin(t)", "y": "t"})
    rep = lipschitz_constants(p, np.eye(1), "inertial")
    snd = rep.get("LP", "sound")
    assert snd.value is None and "OP_TANH" in snd.note
    L, evidence, label = trigger_lipschitz(p, np.eye(1), "inertial")
    assert "NOT a bound" in label and not label.startswith("sound")
    assert evidence.value in ("extreme-value", "sampled")
    assert L in (rep.value("LP", "evt"), rep.value("LP", "sampled"))
    assert L >= rep.value("LP", "sampled")  # evt location >= the largest sample
    assert rep.value("LP", "sampled") <= 1.0  # sup |1 - tanh^2| = 1 at x = 0


# -- bad input ---------------------------------------------------------------------------

def test_bad_P_raises(case1):
    with pytest.raises(ScenarioError, match="^P: "):
        lipschitz_constants(case1, np.eye(5), "inertial")
    with pytest.raises(ScenarioError, match="positive definite"):
        lipschitz_constants(case1, -np.eye(6), "inertial")


def test_bad_frame_and_method_raise(case1, linear_problem):
    with pytest.raises(ScenarioError, match="^frame: "):
        lipschitz_constants(case1, case1.P_given, "body")
    with pytest.raises(ScenarioError, match="^methods: "):
        lipschitz_constants(case1, case1.P_given, "inertial", methods=("guess",))
    with pytest.raises(ScenarioError, match="terminal.frame"):
        lipschitz_constants(linear_problem, P_LIN, "reference")


def test_wrong_box_shape_raises_with_field(case1):
    sc = case1.scenario
    bad = sc.model_copy(update={"lipschitz": sc.lipschitz.model_copy(
        update={"box_halfwidth": [1.0, 2.0]})})
    prob = dataclasses.replace(case1, scenario=bad)
    with pytest.raises(ScenarioError, match="lipschitz.box_halfwidth.*expected 6"):
        lipschitz_constants(prob, case1.P_given, "inertial")
    absbad = sc.model_copy(update={"lipschitz": sc.lipschitz.model_copy(
        update={"operating_set": "absolute-box", "box_lower": [0.0] * 6,
                "box_upper": [1.0] * 5})})
    with pytest.raises(ScenarioError, match="lipschitz.box_upper"):
        lipschitz_constants(dataclasses.replace(case1, scenario=absbad), case1.P_given)


def test_default_halfwidth_is_stated(case1):
    sc = case1.scenario
    nobox = sc.model_copy(update={"lipschitz": sc.lipschitz.model_copy(
        update={"box_halfwidth": None})})
    rep = lipschitz_constants(dataclasses.replace(case1, scenario=nobox), case1.P_given,
                              methods=("sampled",), samples=50)
    assert any("default half-width" in n for n in rep.notes)
    assert rep.operating_set["z_upper"][1] == pytest.approx(max(1.25 * 0.5, 0.1))
