"""Every condition function against oracles computed by hand from the spec's formulas
(docs/math.md §5), and the mutations a reader might make (a dropped sqrt, minus sign or cap)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stmpc_verify.core.certificate import Evidence
from stmpc_verify.offline.certify import eta_max_closed_form
from stmpc_verify.offline.conditions import (
    ClosedFormInputs,
    assumption3_consistent,
    assumption3_paper,
    assumption3_sharp,
    closed_form_checks,
    h1_consistent,
    h1_paper,
    h2_consistent,
    h2_sup,
    h3_consistent,
    h3_paper,
    h4_input_admissibility,
    h5_initial_feasibility,
    lemma1_gronwall,
    lemma1_linexp,
    lemma1_paper_literal,
    lemma2_gronwall,
    lemma2_linexp,
    lemma2_paper_literal,
    lipschitz_paper_value,
    lipschitz_validity,
    lyapunov_region,
    lyapunov_structural,
    rule14_consistent,
    rule14_paper,
    theorem1_consistent,
    theorem1_LQ,
    theorem1_paper,
)

# The paper's Section-5 numbers (docs/math.md §4): lmin(Q) = 10, lmax(P) = 10, lmin(P) = 0.1,
# lmax(Q) = 1e4, T = 0.7, l_f = 1.86, d = 0.16, and r = 0.2 (alpha = 0.8).
LQ_MIN, LP_MAX, LP_MIN, LQ_MAX = 10.0, 10.0, 0.1, 1e4
T, LF, R_, D_ = 0.7, 1.86, 0.2, 0.16
ALPHA = D_ / R_


# -- Assumption 3 ---------------------------------------------------------------------------
def test_a3_paper_numbers_threshold():
    # c = 1, alpha = 0.8: A3 needs delta_min >= 2 ln(1.25) = 0.44628710...
    need = 2 * math.log(1.25)
    assert need == pytest.approx(0.4462871026284195, abs=1e-15)
    ok = assumption3_consistent(lam_min_Q=LQ_MIN, lam_max_P=LP_MAX, alpha=ALPHA,
                                delta_min=0.45, T=T)
    bad = assumption3_consistent(lam_min_Q=LQ_MIN, lam_max_P=LP_MAX, alpha=ALPHA,
                                 delta_min=0.44, T=T)
    assert ok.threshold == pytest.approx(need, rel=1e-14)
    assert ok.verdict == "holds" and bad.verdict == "fails"
    assert ok.value == pytest.approx(0.45) and ok.margin == pytest.approx(0.45 - need)


def test_a3_printed_form_is_vacuous_but_consistent_form_is_not():
    # lost minus: ln(alpha^2) lmax(P)/delta < 0 -> holds for any delta; the restored form fails
    p = assumption3_paper(lam_min_Q=LQ_MIN, lam_max_P=LP_MAX, alpha=ALPHA, delta_min_paper=0.01)
    assert p.verdict == "holds" and p.threshold < 0
    assert p.threshold == pytest.approx(math.log(0.64) * 10 / 0.01)
    assert p.data["restored_minus_holds"] is False
    c = assumption3_consistent(lam_min_Q=LQ_MIN, lam_max_P=LP_MAX, alpha=ALPHA,
                               delta_min=0.01, T=T)
    assert c.verdict == "fails"


def test_a3_uses_the_cap_at_T():
    # 2 ln(1/alpha) = 1 for alpha = e^-1/2; delta_min = 5 uncapped would hold (c = 1), but the
    # inter-trigger time is capped at T = 0.7 < 1
    a = math.exp(-0.5)
    c = assumption3_consistent(lam_min_Q=1.0, lam_max_P=1.0, alpha=a, delta_min=5.0, T=T)
    assert c.value == pytest.approx(T) and c.verdict == "fails"
    s = assumption3_sharp(c_star=2.0, alpha=a, delta_min=math.inf, T=T)
    assert s.value == pytest.approx(1.4) and s.verdict == "holds"


# -- Lemma 2 ----------------------------------------------------------------------------------
def test_lemma2_readings_against_hand_formulas():
    eta = 0.003
    wbar = math.sqrt(0.1) * eta     # refined w_bar for the paper's P (docs/math.md §5.1)
    theta = (R_ - D_) * math.exp(-LF * T)
    g = lemma2_gronwall(r=R_, d=D_, L=LF, wbar=wbar, T=T)
    assert g.value == pytest.approx(math.log(1 + LF * theta / wbar) / LF, rel=1e-12)
    # Lambert W: W(z) e^{W(z)} = z
    le = lemma2_linexp(r=R_, d=D_, L=LF, wbar=wbar, T=T)
    w = le.value * LF
    assert w * math.exp(w) == pytest.approx(LF * theta / wbar, rel=1e-10)
    assert 0 < le.value < g.value
    p = lemma2_paper_literal(r=R_, d=D_, l_f=LF, eta=eta, lam_max_P=LP_MAX, T=T,
                             delta_consistent=g.value)
    hand = math.log(1 + (R_ - D_) * LF / (eta**2 * math.sqrt(LP_MAX) * math.exp(LF * T))) / LF
    no_sqrt = math.log(1 + (R_ - D_) * LF / (eta**2 * LP_MAX * math.exp(LF * T))) / LF
    assert p.value == pytest.approx(hand, rel=1e-12)
    assert abs(p.value - no_sqrt) > 1e-3      # the oracle tells the sqrt apart
    # eta^2 overstates delta_min: not a valid lower bound for the consistent rule
    assert p.verdict == "fails" and p.value > g.value
    assert g.data["capped"] == pytest.approx(min(g.value, T))


def test_lemma2_zero_when_r_not_above_d():
    g = lemma2_gronwall(r=0.16, d=0.16, L=LF, wbar=1e-3, T=T)
    assert g.value == 0.0 and g.verdict == "fails"


# -- Lemma 1 ----------------------------------------------------------------------------------
def test_lemma1_paper_literal_ratio_at_T():
    wn = math.sqrt(0.1)
    c = lemma1_paper_literal(L=LF, T=T, lam_max_P=LP_MAX, wneed_unit=wn)
    hand = LP_MAX * LF * T / (wn * math.expm1(LF * T))
    assert c.value == pytest.approx(hand, rel=1e-9) and c.verdict == "holds"
    # with lmax(P) < 1 the printed eta lmax(P) tau falls below the true envelope
    small = lemma1_paper_literal(L=LF, T=T, lam_max_P=0.05, wneed_unit=math.sqrt(0.05))
    assert small.verdict == "fails"


def test_lemma1_consistent_readings_need_wbar_to_cover_the_channel():
    assert lemma1_gronwall(L=LF, T=T, wbar_unit=1.0, wneed_unit=1.0).verdict == "holds"
    assert lemma1_gronwall(L=LF, T=T, wbar_unit=0.9, wneed_unit=1.0).verdict == "fails"
    # linear-exp is tight as tau -> 0+: it needs w_bar >= w_n too
    assert lemma1_linexp(L=LF, T=T, wbar_unit=1.0, wneed_unit=1.0).verdict == "holds"
    assert lemma1_linexp(L=LF, T=T, wbar_unit=0.99, wneed_unit=1.0).verdict == "fails"


# -- rule (14) --------------------------------------------------------------------------------
def test_rule14_paper_threshold_fails_step20():
    c = rule14_paper(r=R_, d=D_, eta=0.003, lam_max_P=LP_MAX, L=LF, T=T)
    # theta_paper e^{LT} = (r - d) / (eta sqrt(lmax P)) = 0.04 / (0.003 sqrt 10) = 4.216...
    assert c.value == pytest.approx(0.04 / (0.003 * math.sqrt(10)), rel=1e-12)
    assert c.verdict == "fails"


def test_rule14_consistent():
    c = rule14_consistent(r=R_, d=D_, L=LF, T=T)
    assert c.value == pytest.approx(0.04 * math.exp(-LF * T)) and c.verdict == "holds"
    assert c.data["step20"] == pytest.approx(R_ - D_)
    assert rule14_consistent(r=0.15, d=D_, L=LF, T=T).verdict == "fails"


# -- H1 / H2 / H3 ------------------------------------------------------------------------------
def test_h1():
    assert h1_consistent(delta_min=0.15, alpha=0.8, T=T).verdict == "holds"   # >= 0.14
    assert h1_consistent(delta_min=0.13, alpha=0.8, T=T).verdict == "fails"
    assert h1_consistent(delta_min=math.inf, alpha=0.8, T=T).value == pytest.approx(T)
    assert h1_paper(delta_min_paper=0.13, alpha=0.8, T=T).verdict == "fails"


@pytest.mark.parametrize("c, delta", [(1.0, 0.5), (10.0, 0.5), (10.0, 0.1), (3.0, 0.7),
                                      (100.0, 0.05)])
def test_h2_supremum_matches_brute_force(c, delta):
    tau = np.linspace(0.0, delta, 200001)
    brute = np.max((T - delta + tau) * np.exp(-c * tau / 2))
    val, _ = h2_sup(delta, c, T)
    assert val == pytest.approx(brute, rel=1e-8)


@pytest.mark.parametrize("c", [0.5, 3.0, 10.0, 40.0])
def test_h2_shortest_interval_is_worst(c):
    d_lo = 0.1
    vals = [h2_sup(dl, c, T)[0] for dl in np.linspace(d_lo, T, 50)]
    assert max(vals) == pytest.approx(vals[0], rel=1e-12)


def test_h2_oracles():
    # c = 1 (2/c >= T): reduces to the A3 endpoint T e^{-c delta/2}
    c1 = h2_consistent(c_star=1.0, delta_min=0.5, alpha=0.8, T=T)
    assert c1.value == pytest.approx(T * math.exp(-0.25))
    assert c1.verdict == "holds"                   # 0.545 <= 0.56
    c2 = h2_consistent(c_star=1.0, delta_min=0.4, alpha=0.8, T=T)
    assert c2.verdict == "fails"                   # 0.7 e^-0.2 = 0.573 > 0.56
    # c = 10: tau* = 2/c - T + delta = 0 -> value T - delta (the H1 endpoint)
    c3 = h2_consistent(c_star=10.0, delta_min=0.5, alpha=0.8, T=T)
    assert c3.value == pytest.approx(0.2)


def test_h3_sign_and_scale():
    assert h3_consistent(c_star=2.0, r=0.2, wbar=0.2).verdict == "holds"   # 0.4 >= 0.4
    bad = h3_consistent(c_star=2.0, r=0.2, wbar=0.21)
    assert bad.verdict == "fails" and bad.margin == pytest.approx(0.4 - 0.42)
    p = h3_paper(c=1.0, r=0.2, eta=0.003, lam_max_P=10.0)
    assert p.threshold == pytest.approx(0.06) and p.verdict == "holds"


# -- H4 ---------------------------------------------------------------------------------------
def test_h4_scalar_oracle():
    # reach of kappa on {4 e^2 <= 1}: |2 e| <= 2 * 1/2 = 1
    kw = dict(K=np.array([[2.0]]), P=np.array([[4.0]]), r=1.0, u_lb=[-1000.0], u_ub=[1000.0])
    bad = h4_input_admissibility(tau_d=np.array([[999.5]]), **kw)
    assert bad.value == pytest.approx(0.5) and bad.verdict == "fails"
    ok = h4_input_admissibility(tau_d=np.array([[998.0], [-998.5]]), **kw)
    assert ok.value == pytest.approx(-0.5) and ok.verdict == "holds"


def test_h4_matches_brute_force_on_the_ellipsoid():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + 0.5 * np.eye(6)
    K = rng.normal(size=(3, 6))
    r = 0.7
    C = np.linalg.cholesky(P)
    z = rng.normal(size=(6, 200000))
    e = np.linalg.solve(C.T, z / np.linalg.norm(z, axis=0)) * r      # e^T P e = r^2
    reach = np.abs(K @ e).max(axis=1)
    c = h4_input_admissibility(tau_d=np.zeros((1, 3)), K=K, P=P, r=r, u_lb=-np.ones(3),
                               u_ub=np.ones(3))
    exact = np.asarray(c.data["kappa_reach"])
    assert np.all(reach <= exact * (1 + 1e-12))
    assert np.allclose(reach, exact, rtol=2e-2)


# -- H5 ---------------------------------------------------------------------------------------
def test_h5_logic():
    ok = h5_initial_feasibility(starts=[{"success": False, "status": "x", "violation": 1.0},
                                        {"success": True, "status": "ok", "violation": 1e-9}],
                                slack=None)
    assert ok.verdict == "holds"
    bad = h5_initial_feasibility(starts=[{"success": False, "status": "infeasible"}], slack=0.3)
    assert bad.verdict == "fails" and bad.value == pytest.approx(0.3)
    # a converged solve whose point violates the constraints does not count
    fake = h5_initial_feasibility(starts=[{"success": True, "status": "ok", "violation": 0.1}],
                                  slack=None)
    assert fake.verdict == "inconclusive"
    assert h5_initial_feasibility(starts=[], slack=None, reason="no OCP").verdict \
        == "inconclusive"


# -- Assumption 2 -------------------------------------------------------------------------------
def test_structural_counterexample_for_diagonal_P():
    # pure position error of the paper's P: V_dot = 0 for every input, E >= Q_11 eps^2 > 0
    cand = [{"t": 0.0, "direction": 0, "x_e": [0.01, 0, 0, 0, 0, 0], "vdot": 0.0,
             "vdot_spread": 0.0, "state_cost": 1e4 * 1e-4}]
    c = lyapunov_structural(cand)
    assert c.verdict == "fails" and c.evidence == Evidence.ANALYTIC
    assert c.value == pytest.approx(1.0)
    # V_dot depends on the input there: not a counterexample
    c2 = lyapunov_structural([{**cand[0], "vdot_spread": 0.3}])
    assert c2.verdict == "holds" and c2.evidence == Evidence.SAMPLED


def test_region_levels():
    ok = {"holds": True, "max_value": -1e-3, "n": 100, "seed": 1}
    bad = {"holds": False, "max_value": 0.5, "n": 100, "seed": 1}
    c = lyapunov_region(r=0.2, evidence={"sampled": ok, "worst-case-search": ok,
                                         "sound": {"verdict": "holds"}})
    assert c.verdict == "holds" and c.evidence == Evidence.SOUND
    c = lyapunov_region(r=0.2, evidence={"sampled": ok, "worst-case-search": ok,
                                         "sound": {"verdict": "fails-test"}})
    assert c.verdict == "holds" and c.evidence == Evidence.WORST_CASE   # no counterexample
    c = lyapunov_region(r=0.2, evidence={"sampled": ok, "worst-case-search": bad})
    assert c.verdict == "fails" and c.evidence == Evidence.WORST_CASE
    assert c.value == pytest.approx(0.5)
    c = lyapunov_region(r=0.2, evidence={"sampled": bad, "worst-case-search": bad})
    assert c.verdict == "fails" and c.evidence == Evidence.SAMPLED
    assert lyapunov_region(r=0.2, evidence=None).verdict == "inconclusive"
    only = lyapunov_region(r=0.2, evidence={"sampled": ok})
    assert only.verdict == "holds" and only.evidence == Evidence.SAMPLED


# -- Theorem 1 ----------------------------------------------------------------------------------
def test_theorem1_needs_the_sqrt_and_r2_minus_d2():
    taus = np.linspace(0, T, 71)
    lhs = 2.0 * taus
    LQ = theorem1_LQ(lam_max_QP=1000.0, r=R_, d=D_, T=T, delta=0.5)
    assert LQ == pytest.approx(2 * math.sqrt(1000) * (D_ * T / 0.5 + R_ - D_))
    c = theorem1_consistent(taus=taus, lhs=lhs, L_Q=LQ, lam_max_Q=LQ_MAX, lam_min_P=LP_MIN,
                            r=R_, d=D_, L=LF, delta_min=0.5, T=T)
    hand = (LQ * math.sqrt(LQ_MAX / LP_MIN) * (R_ - D_) / LF * (1 - math.exp(-LF * 0.2))
            + R_**2 - D_**2)
    assert c.threshold == pytest.approx(hand, rel=1e-12)
    assert c.value == pytest.approx(1.0)          # int_0^0.5 of the curve 2 tau
    p = theorem1_paper(taus=taus, lhs=lhs, L_Q=LQ, lam_max_Q=LQ_MAX, lam_min_P=LP_MIN, r=R_,
                       d=D_, l_f=LF, delta_min_paper=0.5, T=T)
    hand_p = (LQ * (LQ_MAX / LP_MIN) * (R_ - D_) / LF * (1 - math.exp(-LF * 0.2))
              + (R_ - D_)**2)
    assert p.threshold == pytest.approx(hand_p, rel=1e-12)
    assert p.threshold / c.threshold > 100       # the printed no-sqrt ratio is 1e5 vs 316
    # delta_min >= T: the first term vanishes, only r^2 - d^2 = 0.0144 remains
    big = theorem1_consistent(taus=taus, lhs=lhs, L_Q=LQ, lam_max_Q=LQ_MAX, lam_min_P=LP_MIN,
                              r=R_, d=D_, L=LF, delta_min=9.0, T=T)
    assert big.threshold == pytest.approx(R_**2 - D_**2) and big.verdict == "holds"
    assert theorem1_consistent(taus=None, lhs=None, L_Q=LQ, lam_max_Q=LQ_MAX, lam_min_P=LP_MIN,
                               r=R_, d=D_, L=LF, delta_min=0.5, T=T).verdict == "inconclusive"


# -- Lipschitz ----------------------------------------------------------------------------------
def test_lipschitz_validity():
    assert lipschitz_validity(L=1.0, source="x", sampled_max=2.0, sound=3.0).verdict == "fails"
    s = lipschitz_validity(L=3.0, source="sound", sampled_max=2.0, sound=3.0)
    assert s.verdict == "holds" and s.evidence == Evidence.SOUND
    m = lipschitz_validity(L=2.5, source="evt", sampled_max=2.0, sound=3.0)
    assert m.verdict == "holds" and m.evidence == Evidence.SAMPLED
    assert lipschitz_paper_value(l_f=1.86, sampled_max=18.6, sound=None).verdict == "fails"


# -- the bundle, eta_max and soundness ---------------------------------------------------------
def _inputs(**kw) -> ClosedFormInputs:
    base = dict(r=R_, d=D_, T=T, eta=0.003, L=LF, L_label="test", L_evidence=Evidence.SOUND,
                lam_max_P=LP_MAX, lam_min_P=LP_MIN, lam_min_Q=LQ_MIN, lam_max_Q=LQ_MAX,
                c_star=100.0, lam_max_QP=1000.0, wbar_unit=math.sqrt(0.1),
                wneed_unit=math.sqrt(0.1),
                lhs_taus=np.linspace(0, T, 71), lhs=5.0 * np.linspace(0, T, 71))
    base.update(kw)
    return ClosedFormInputs(**base)


def test_eta_max_h3_closed_form():
    inp = _inputs()
    got = eta_max_closed_form(inp, ["H3.consistent"])
    assert got == pytest.approx(100.0 * R_ / (2 * math.sqrt(0.1)), rel=1e-7)


def test_eta_max_a3_closed_form():
    # A3 (c*): delta_G(eta) = 2 ln(1/alpha)/c*  <=>  w_bar = L theta / (e^{L delta*} - 1)
    inp = _inputs(c_star=1.0)
    dstar = 2 * math.log(1 / ALPHA) / 1.0
    theta = (R_ - D_) * math.exp(-LF * T)
    hand = LF * theta / math.expm1(LF * dstar) / math.sqrt(0.1)
    got = eta_max_closed_form(inp, ["A3.sharp"])
    assert got == pytest.approx(hand, rel=1e-7)


def test_r_below_d_flips_the_threshold():
    inp = _inputs()
    by = {c.id: c for c in closed_form_checks(inp)}
    assert by["rule14.consistent"].verdict == "holds"
    by = {c.id: c for c in closed_form_checks(inp.at(r=0.9 * D_))}
    assert by["rule14.consistent"].verdict == "fails"
    assert by["lemma2.gronwall"].verdict == "fails"


def _scaled_P(inp: ClosedFormInputs, s: float) -> ClosedFormInputs:
    # P -> s P with r fixed: eigenvalues of P scale by s, those of P^-1 Q by 1/s, w_bar by sqrt s
    from dataclasses import replace

    return replace(inp, lam_max_P=s * inp.lam_max_P, lam_min_P=s * inp.lam_min_P,
                   c_star=inp.c_star / s, lam_max_QP=inp.lam_max_QP / s,
                   wbar_unit=inp.wbar_unit * math.sqrt(s), wneed_unit=inp.wneed_unit * math.sqrt(s))


def test_scaling_P_until_invalid_flips_the_closed_forms():
    ids = ["A3.sharp", "H1.consistent", "H2.consistent", "H3.consistent"]
    inp = _inputs(eta=0.01)
    by = {c.id: c for c in closed_form_checks(inp)}
    assert all(by[i].verdict == "holds" for i in ids)
    flipped = None
    for s in 2.0 ** np.arange(1, 30):
        by = {c.id: c for c in closed_form_checks(_scaled_P(inp, s))}
        if any(by[i].verdict == "fails" for i in ids):
            flipped = s
            break
    assert flipped is not None
    # A3 with c* = 100/s: fails once c* min(delta, T) < 2 ln(1/alpha)
    assert by["A3.sharp"].verdict == "fails" or by["H3.consistent"].verdict == "fails"


def test_growing_eta_flips_h3():
    inp = _inputs()
    lim = 100.0 * R_ / (2 * math.sqrt(0.1))
    by = {c.id: c for c in closed_form_checks(inp.at(eta=0.99 * lim))}
    assert by["H3.consistent"].verdict == "holds"
    by = {c.id: c for c in closed_form_checks(inp.at(eta=1.01 * lim))}
    assert by["H3.consistent"].verdict == "fails"


def test_every_check_records_its_evidence_and_inputs():
    for c in closed_form_checks(_inputs(L_evidence=Evidence.SAMPLED)):
        assert c.formula and c.equation and c.method
        if c.condition in ("lemma2", "A3", "H1", "H2", "rule14", "lemma1"):
            assert c.evidence == Evidence.SAMPLED, c.id


# -- the operating set of the Lipschitz constants ------------------------------------------------
def test_reachable_radius_by_hand() -> None:
    from stmpc_verify.offline.conditions import reachable_radius

    # node 1 of constraint (10): d N, plus the trigger margin r - d
    assert reachable_radius(0.2, 0.16, 7) == pytest.approx(0.16 * 7 + 0.04)
    assert reachable_radius(0.2, 0.16, 1) == pytest.approx(0.2)


def test_operating_set_containment_flips_at_the_ellipsoid_extent() -> None:
    from stmpc_verify.offline.conditions import operating_set_containment

    P = np.diag([4.0, 1.0])
    rho = 0.5
    extent = rho / np.sqrt(np.diag(P))  # [0.25, 0.5], the ellipsoid's half-widths
    frames = np.repeat(np.eye(2)[None], 3, axis=0)
    times = np.array([0.0, 1.0, 2.0])
    kw = dict(P=P, frames=frames, rho=rho, centers=np.zeros((3, 2)), x0_point=np.zeros(2),
              times=times)
    ok = operating_set_containment(lower=-1.01 * extent, upper=1.01 * extent, **kw)
    assert ok.verdict == "holds" and ok.value == pytest.approx(1 / 1.01)
    bad = operating_set_containment(lower=-extent, upper=np.array([0.25, 0.49]), **kw)
    assert bad.verdict == "fails" and bad.value == pytest.approx(0.5 / 0.49)
    # a rotation by 90 degrees swaps the extents: a box tight in the unrotated frame fails
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    rot = operating_set_containment(lower=-1.01 * extent, upper=1.01 * extent,
                                    **{**kw, "frames": np.array([np.eye(2), R, np.eye(2)])})
    assert rot.verdict == "fails"
    outside = operating_set_containment(lower=-2 * extent, upper=2 * extent,
                                        **{**kw, "x0_point": np.array([1.0, 0.0])})
    assert outside.verdict == "fails" and outside.data["initial_point_inside"] is False


# -- the sensor grid (docs/math.md §8: instants floored, termination may set t_{k+1} = t_k^1)
def test_grid_floor_by_hand() -> None:
    from stmpc_verify.offline.conditions import grid_floor

    assert grid_floor(0.0184, 0.05, 0.01) == pytest.approx(0.01)
    assert grid_floor(0.03, 0.05, 0.01) == pytest.approx(0.03)   # on the grid: kept
    assert grid_floor(0.9, 0.7, 0.01) == pytest.approx(0.7)      # capped at T
    assert grid_floor(0.0184, 0.05, 0.0) == pytest.approx(0.0184)  # continuous time
    assert grid_floor(0.004, 0.05, 0.01) == 0.0


def test_trigger_grid_check_and_flooring_reach_the_conditions() -> None:
    from stmpc_verify.offline.conditions import ClosedFormInputs, closed_form_checks

    base = dict(r=0.2, d=0.16, T=2.0, eta=0.003, L=1.86, L_label="t",
                L_evidence=Evidence.SOUND, lam_max_P=10, lam_min_P=0.1, lam_min_Q=10,
                lam_max_Q=1e4, c_star=100, lam_max_QP=1000, wbar_unit=math.sqrt(0.1),
                wneed_unit=math.sqrt(0.1))
    cont = {c.id: c for c in closed_form_checks(ClosedFormInputs(**base))}
    grid = {c.id: c for c in closed_form_checks(ClosedFormInputs(**base, delta_s=0.25))}
    dm = cont["lemma2.gronwall"].value
    assert 0.5 < dm < 0.75  # so that flooring to 0.25 gives 0.5
    # H1 uses the inter-trigger time the floored trigger guarantees
    assert grid["H1.consistent"].value == pytest.approx(0.5)
    assert cont["H1.consistent"].value == pytest.approx(dm)
    assert grid["trigger.grid"].verdict == "holds"
    coarse = {c.id: c for c in closed_form_checks(ClosedFormInputs(**base, delta_s=0.8))}
    assert coarse["trigger.grid"].verdict == "fails"


def test_eta_max_counts_the_sensor_grid_as_eta_dependent():
    """``trigger.grid`` (min(delta_min, T) >= delta_s) depends on eta through delta_min: it is
    one of the checks eta_max is searched over, and at eta_max it holds. Oracle: the Gronwall
    delta_min equals delta_s at w_bar = L theta / (e^{L delta_s} - 1)."""
    from stmpc_verify.offline.certify.eta_search import _eta_required

    assert "trigger.grid" in _eta_required("gronwall")
    delta_s = 0.01
    inp = _inputs(delta_s=delta_s)
    theta = (R_ - D_) * math.exp(-LF * T)
    hand = LF * theta / math.expm1(LF * delta_s) / math.sqrt(0.1)
    got = eta_max_closed_form(inp, ["trigger.grid"])
    assert got == pytest.approx(hand, rel=1e-7)
    at = {c.id: c for c in closed_form_checks(inp.at(eta=got))}
    assert at["trigger.grid"].verdict == "holds"
    above = {c.id: c for c in closed_form_checks(inp.at(eta=got * 1.01))}
    assert above["trigger.grid"].verdict == "fails"
