"""The reach-search helpers (stmpc_verify/offline/reach.py, docs/bound-forms.md §7.1):
variant building, the x0 fraction, the alpha rule, the ellipsoid box (checked by the
certify pipeline's own ``lipschitz.set`` check, with a broken variant that must fail it),
the integer bisection and the H5 predicate."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import build
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.conditions import operating_set_containment
from stmpc_verify.offline.reach import (
    alpha_rule,
    ellipsoid_box,
    ellipsoid_extents,
    fraction_variant_ok,
    fraction_x0,
    largest_fraction,
    reach_variant,
    x0_in_box,
)
from tests.paths import ROOT

BASE = "paper-case1-reach"


@pytest.fixture(scope="module")
def base():  # noqa: ANN201
    return load_scenario(BASE)


@pytest.fixture(scope="module")
def problem(base):  # noqa: ANN001, ANN201
    return build(base)


def _design(P: np.ndarray, r: float = 1.5, alpha: float = 0.99) -> Design:
    nx = P.shape[0]
    return Design(P=P, K=np.zeros((3, nx)), frame="reference", r=r, d=alpha * r, T=0.05,
                  L=1.0, L_evidence="sampled", L_source="test", eta=0.0, wbar_gain=1.0)


def test_fraction_x0_interpolates_between_reference_and_paper(problem) -> None:  # noqa: ANN001
    paper = np.asarray(load_scenario("paper-case1").x0)
    xd0 = np.asarray(problem.reference.state(np.array([0.0]))).ravel()
    assert np.allclose(fraction_x0(problem, paper, 0.0), xd0, atol=1e-15)
    assert np.allclose(fraction_x0(problem, paper, 1.0), paper, atol=1e-15)
    # 7 % of the offset in y (0.5 m) is 0.035 m
    assert fraction_x0(problem, paper, 0.07)[1] == pytest.approx(0.035, abs=1e-15)


def test_alpha_rule() -> None:
    # exp(-0.02509 * 0.01 / 2) = 0.99987455...
    assert alpha_rule(0.02509, 0.01) == 0.999875
    assert alpha_rule(0.02509, 0.01, decimals=9) == pytest.approx(
        math.exp(-0.02509 * 0.005), abs=1e-9)
    assert alpha_rule(0.05, 0.01) < alpha_rule(0.02509, 0.01)


def test_reach_variant_changes_only_its_levers(base) -> None:  # noqa: ANN001
    box = [0.05, 0.05, 0.3, 0.3, 0.2, 1.6]
    v = reach_variant(base, T=0.04, x0=[0.0, 0.01, 1.1, 0.63, 0.0, 0.0], alpha=0.9999,
                      box=box, eta=1e-4)
    pb = build(v)
    assert pb.T == pytest.approx(0.04) and pb.dt == pytest.approx(0.04) and pb.N == 1
    assert v.x0 == [0.0, 0.01, 1.1, 0.63, 0.0, 0.0]
    assert v.terminal.alpha == 0.9999 and v.lipschitz.box_halfwidth == box
    assert v.disturbance.eta == 1e-4
    a, b = base.to_data(), v.to_data()
    changed = {k for k in a if a[k] != b[k]}
    assert changed == {"x0", "horizon", "terminal", "lipschitz", "disturbance"}
    assert {k for k in a["terminal"] if a["terminal"][k] != b["terminal"][k]} == {"alpha", "d"}
    assert b["terminal"]["d"] == pytest.approx(0.9999 * a["terminal"]["r"], rel=1e-12)
    assert reach_variant(base, T=base.horizon.T).to_data() == base.to_data()   # no change


def test_ellipsoid_extents_oracle_diagonal_P(problem) -> None:  # noqa: ANN001
    """For a diagonal P the non-rotated coordinates extend rho / sqrt(P_ii) exactly, and the
    rotated position pair lies between the two axis extents."""
    p = np.array([4.0, 9.0, 16.0, 25.0, 36.0, 49.0])
    ext = ellipsoid_extents(problem, _design(np.diag(p)), rho=2.0)
    assert np.allclose(ext[2:], 2.0 / np.sqrt(p[2:]), rtol=1e-14)
    assert 2.0 / 3.0 - 1e-12 <= ext[0] <= 1.0 + 1e-12
    assert 2.0 / 3.0 - 1e-12 <= ext[1] <= 1.0 + 1e-12
    # the reference heading turns, so the position extents exceed the smaller axis
    assert ext[0] > 2.0 / 3.0 + 1e-3 and ext[1] > 2.0 / 3.0 + 1e-3


def _containment(problem, design, box):  # noqa: ANN001, ANN202
    times = np.linspace(0.0, problem.scenario.simulation.duration + problem.T, 401)
    xd = problem.reference.state(times).T
    frames = np.array([design.frame_matrix(problem, x) for x in xd])
    h = np.asarray(box)
    return operating_set_containment(P=design.P, frames=frames, rho=design.r, lower=-h,
                                     upper=h, centers=np.zeros_like(xd),
                                     x0_point=np.zeros(6), times=times)


def test_ellipsoid_box_passes_lipschitz_set_and_a_shrunk_box_fails(problem) -> None:  # noqa: ANN001
    rng = np.random.default_rng(0)
    M = rng.normal(size=(6, 6))
    P = M @ M.T + 6 * np.eye(6)
    d = _design(P)
    box = ellipsoid_box(problem, d, d.r)
    good = _containment(problem, d, box)
    assert good.verdict == "holds" and good.value <= 1 / 1.02 + 1e-9
    # rounded up to 4 significant digits
    assert all(abs(v * 10 ** (3 - math.floor(math.log10(v))) % 1) < 1e-6 for v in box)
    # broken variant: the extents without the margin, shrunk by 1 %, must fail the check
    bad = _containment(problem, d, ellipsoid_box(problem, d, d.r, margin=-0.01))
    assert bad.verdict == "fails" and bad.value > 1.0


def test_x0_in_box(base) -> None:  # noqa: ANN001
    pb = build(base)
    e0 = np.abs(pb.error(pb.x0, 0.0))
    assert x0_in_box(pb, list(e0 + 1e-9 + 1e-3))
    assert not x0_in_box(pb, [max(v, 1e-3) for v in 0.9 * e0])


def test_largest_fraction_bisects() -> None:
    calls: list[int] = []

    def ok(k: int) -> bool:
        calls.append(k)
        return k <= 37

    assert largest_fraction(ok, 1000) == 37
    assert len(calls) <= 12            # bisection, not a grid of 1000
    assert largest_fraction(lambda k: True, 50) == 50
    assert largest_fraction(lambda k: k == 0, 50) == 0


def test_h5_predicate_on_the_reach_design(base, problem) -> None:  # noqa: ANN001
    """H5 holds with x0 on the reference and fails at the paper's x0 (N = 1, docs/bound-forms.md
    §7: node 1 alone needs N >= 23 there); an x0 outside the box is rejected before any OCP."""
    cert = json.loads((ROOT / "certificates" / f"{BASE}.json").read_text())
    d = Design.from_data(cert["quantities"]["design"])
    paper = np.asarray(load_scenario("paper-case1").x0)
    box = list(base.lipschitz.box_halfwidth)
    ok = fraction_variant_ok(base, d, T=base.horizon.T, paper_x0=paper, box=box,
                             alpha=base.terminal.alpha, seed=0)
    at0, info0 = ok(0.0)
    assert at0 and info0["h5"]
    far, info = ok(1.0)
    assert not far and info == {"f": 1.0, "x0_in_box": False}
    big = [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    ok_big = fraction_variant_ok(base, d, T=base.horizon.T, paper_x0=paper, box=big,
                                 alpha=base.terminal.alpha, seed=0)
    res, info = ok_big(1.0)
    assert not res and info["x0_in_box"] and info["h5"] is False


def test_shipped_reach_scenario_follows_its_rules(base, problem) -> None:  # noqa: ANN001
    """paper-case1-reach's x0 is the 0.073 fraction of the paper's offset and lies in its
    box (docs/bound-forms.md §7.1); its alpha and box are the rules applied to the design of
    its certificate (c*, P and r do not depend on x0 or the box)."""
    paper = np.asarray(load_scenario("paper-case1").x0)
    assert np.allclose(base.x0, fraction_x0(problem, paper, 0.073), rtol=0, atol=1e-15)
    assert x0_in_box(problem, list(base.lipschitz.box_halfwidth))
    assert not x0_in_box(problem, [0.99 * h for h in base.lipschitz.box_halfwidth][:1]
                         + [0.0365 * 0.99] + list(base.lipschitz.box_halfwidth)[2:])
    cert = json.loads((ROOT / "certificates" / f"{BASE}.json").read_text())
    q = cert["quantities"]
    d = Design.from_data(q["design"])
    assert alpha_rule(q["c_star"], base.trigger.sampling_period) == base.terminal.alpha
    assert ellipsoid_box(problem, d, d.r) == list(base.lipschitz.box_halfwidth)
