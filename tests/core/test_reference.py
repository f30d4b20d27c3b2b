"""References: x_d, tau_d satisfy the nominal model along every built-in path (docs/math.md §3)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import falcon, load_model
from stmpc_verify.core.paths import builtin_path, parse_expression
from stmpc_verify.core.reference import Reference
from tests.paths import DATA

PATHS = [
    ("sine", {"a": 2.0, "b": 0.28}),
    ("figure-eight", {"sign": 1.0}),
    ("figure-eight", {"sign": -1.0}),
    ("line", {"vx": 0.3, "vy": -0.4}),
    ("circle", {"radius": 3.0, "omega": 0.15}),
]


def _ref(model, kind, params, t_max=60.0):  # noqa: ANN001,ANN202
    t = ca.SX.sym("t")
    return Reference(model, builtin_path(kind, t, params), t, t_max)


def _residual(model, ref, ts):  # noqa: ANN001,ANN202
    X, U, D = ref.state(ts), ref.input(ts), ref.derivative(ts)
    F = np.array(model.f.map(ts.size)(X, U, np.zeros((model.nw, ts.size))))
    return np.abs(D - F).max()


@pytest.mark.parametrize("kind, params", PATHS)
def test_reference_satisfies_nominal_model(kind: str, params: dict) -> None:
    m = falcon()
    ref = _ref(m, kind, params)
    ts = np.linspace(0, 60, 3001)
    assert _residual(m, ref, ts) < 1e-8


@pytest.mark.parametrize("kind, params", PATHS)
def test_reference_derivative_matches_finite_difference(kind: str, params: dict) -> None:
    """Independent of AD: central differences of the (unwrapped) x_d(t) against f(x_d, tau_d)."""
    m = falcon()
    ref = _ref(m, kind, params)
    ts = np.linspace(0.5, 59.5, 400)
    h = 1e-5
    fd = (ref.state(ts + h) - ref.state(ts - h)) / (2 * h)
    F = np.array(m.f.map(ts.size)(ref.state(ts), ref.input(ts), np.zeros((3, ts.size))))
    assert np.abs(fd - F).max() < 1e-6


def test_case1_envelopes_match_spec() -> None:
    ref = _ref(falcon(), "sine", {"a": 2.0, "b": 0.28})
    ts = np.linspace(0, 60, 6001)
    U, X = ref.input(ts), ref.state(ts)
    np.testing.assert_allclose(np.abs(U).max(axis=1), [116.2, 44.5, 27.8], atol=0.06)
    assert X[3].min() == pytest.approx(0.28, abs=1e-3)
    assert X[3].max() == pytest.approx(0.626, abs=1e-3)
    assert X[2, 0] == pytest.approx(np.arctan2(0.56, 0.28))


def test_heading_is_unwrapped_on_figure_eight() -> None:
    ref = _ref(falcon(), "figure-eight", {"sign": 1.0}, t_max=80.0)
    ts = np.linspace(0, 80, 8001)
    psi = ref.state(ts)[2]
    assert np.abs(np.diff(psi)).max() < 0.05
    assert psi.max() - psi.min() > np.pi  # crosses +-pi without a jump


def test_user_path_expression() -> None:
    m = falcon()
    t = ca.SX.sym("t")
    p = ca.vertcat(parse_expression("0.3*t", t), parse_expression("A*sin(w*t) + 1", t,
                                                                   {"A": 1.5, "w": 0.2}))
    ref = Reference(m, p, t, 30.0)
    assert _residual(m, ref, np.linspace(0, 30, 1001)) < 1e-8


@pytest.mark.parametrize("text, match", [
    ("__import__('os').system('true')", "unsupported syntax"),
    ("t.real", "unsupported syntax"),
    ("foo * t", "unknown name 'foo'"),
    ("sin(t", "cannot parse"),
    ("open('x')", "unsupported syntax"),
])
def test_expression_parser_rejects_unsafe_input(text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse_expression(text, ca.SX.sym("t"))


def test_zero_speed_is_rejected_with_time() -> None:
    m = falcon()
    t = ca.SX.sym("t")
    p = ca.vertcat(parse_expression("(t - 2.5)**3 + t - t", t), parse_expression("0", t))
    with pytest.raises(ScenarioError, match=r"speed reaches 0 at t = 2\.500"):
        Reference(m, p, t, 10.0)


def test_user_model_reference() -> None:
    m = load_model("tests.toy_models:damped_point")
    ref = _ref(m, "circle", {"radius": 2.0, "omega": 0.2})
    assert _residual(m, ref, np.linspace(0, 40, 801)) < 1e-8


# -- constant (regulation) references (issue 11) ------------------------------------------------
def _vdp_scenario(**traj: object):  # noqa: ANN202
    import tomllib

    from stmpc_verify.core.scenario import scenario_from_data

    here = DATA / "regulation"
    data = tomllib.loads((here / "vdp-regulation.toml").read_text())
    data["trajectory"].update(traj)
    return scenario_from_data(data, source_dir=here)


def test_constant_reference_is_the_equilibrium() -> None:
    from stmpc_verify.core.problem import build

    pb = build(_vdp_scenario())
    ts = np.linspace(0.0, 30.0, 7)
    assert pb.reference.is_constant
    np.testing.assert_allclose(pb.reference.state(ts), np.tile([[0.5], [0.0]], (1, 7)))
    np.testing.assert_allclose(pb.reference.input(2.0), [0.5])
    np.testing.assert_allclose(pb.reference.derivative(ts), 0.0)
    xdot = np.array(pb.model.f(pb.reference.state(1.0), pb.reference.input(1.0), 0.0))
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)


@pytest.mark.parametrize("traj, field, needle", [
    ({"u_eq": [0.4]}, "trajectory.x_eq", "not an equilibrium"),   # broken: f(x_eq, u_eq) != 0
    ({"x_eq": [0.5]}, "trajectory.x_eq", "expected 2"),
    ({"u_eq": [3.0], "x_eq": [3.0, 0.0]}, "trajectory.u_eq", "outside the input bounds"),
    ({"kind": "circle", "x_eq": None, "u_eq": None}, "trajectory.kind", "no planar-path"),
    ({"x_eq": None}, "trajectory", "needs both"),
])
def test_constant_reference_bad_input(traj: dict, field: str, needle: str) -> None:
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import scenario_from_data

    if any(v is None for v in traj.values()):
        import tomllib

        here = DATA / "regulation"
        data = tomllib.loads((here / "vdp-regulation.toml").read_text())
        for k, v in traj.items():
            if v is None:
                data["trajectory"].pop(k, None)
            else:
                data["trajectory"][k] = v
        with pytest.raises(ScenarioError, match=needle) as err:
            build(scenario_from_data(data, source_dir=here))
    else:
        with pytest.raises(ScenarioError, match=needle) as err:
            build(_vdp_scenario(**traj))
    assert err.value.field.startswith(field)


def test_zero_speed_check_still_applies_to_paths() -> None:
    from stmpc_verify.core.problem import build
    from stmpc_verify.core.scenario import load_scenario

    with pytest.raises(ScenarioError, match="speed reaches 0"):
        build(load_scenario("paper-case1").with_updates(
            {"trajectory.kind": "expr", "trajectory.x": "1", "trajectory.y": "0",
             "trajectory.params": {}}))
