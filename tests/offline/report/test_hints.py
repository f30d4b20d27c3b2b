"""The report's "why not" lines (issue 11): units, meaning, parameter directions; the
directions are checked against the formulas of stmpc_verify.core.bounds, each with a broken
variant that the same check rejects."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stmpc_verify.core import bounds
from stmpc_verify.core.certificate import load_certificate
from stmpc_verify.offline.report.hints import (
    HINTS,
    by_construction,
    design_warnings,
    hint_for,
    num,
    why_lines,
)
from tests.paths import ROOT


def _cert(name: str = "paper-case1"):  # noqa: ANN202
    return load_certificate(ROOT / "certificates" / f"{name}.json")


def _with_q(cert, **q):  # noqa: ANN001,ANN202
    return cert.model_copy(update={"quantities": {**cert.quantities, **q}})


# -- directions against the formulas -----------------------------------------------------------
def _moves(f, kw: dict, name: str, sign: int, factor: float = 1.3) -> bool:  # noqa: ANN001
    """True when raising ``kw[name]`` by ``factor`` moves ``f`` in direction ``sign``."""
    lo = f(**kw)
    hi = f(**{**kw, name: kw[name] * factor})
    return (hi - lo) * sign >= -1e-12 * max(abs(lo), abs(hi), 1e-300)


POS = st.floats(1e-3, 1e2)


@given(r=POS, frac=st.floats(0.05, 0.95), L=st.floats(1e-2, 50), wbar=st.floats(1e-6, 10),
       T=st.floats(1e-2, 2))
def test_delta_min_directions_of_the_hints(r, frac, L, wbar, T) -> None:  # noqa: ANN001
    """The hints say: delta_min grows with r - d, falls with L, T and w_bar (eta)."""
    d = frac * r

    def dm(**k: float) -> float:
        return bounds.delta_min_gronwall(r=k["r"], d=k["d"], L=k["L"], wbar=k["wbar"], T=k["T"])

    kw = {"r": r, "d": d, "L": L, "wbar": wbar, "T": T}
    if not math.isfinite(dm(**kw)) or dm(**kw) <= 1e-300:
        return
    assert _moves(dm, kw, "r", +1)            # larger r at fixed d: larger r - d
    assert _moves(dm, kw, "d", -1, 1.01)      # larger d: smaller r - d
    assert _moves(dm, kw, "L", -1)
    assert _moves(dm, kw, "T", -1)
    assert _moves(dm, kw, "wbar", -1)


def test_direction_check_rejects_a_broken_formula() -> None:
    """Broken variant: a delta_min that grows with L is caught by the same check."""
    def broken(**k: float) -> float:
        return bounds.delta_min_gronwall(r=k["r"], d=k["d"], L=1.0 / k["L"], wbar=k["wbar"],
                                         T=k["T"])

    kw = {"r": 0.2, "d": 0.16, "L": 5.0, "wbar": 1e-3, "T": 0.7}
    assert not _moves(broken, kw, "L", -1)


def test_h3_and_theta_directions() -> None:
    """H3 (c* r >= 2 w_bar): larger r helps; rule (14) theta falls with L and T."""
    th = bounds.threshold
    kw = {"r": 0.2, "d": 0.16, "L": 5.0, "T": 0.7}
    assert _moves(lambda **k: th(k["r"], k["d"], k["L"], k["T"]), kw, "L", -1)
    assert _moves(lambda **k: th(k["r"], k["d"], k["L"], k["T"]), kw, "T", -1)
    assert "larger r" in HINTS["H3"].moves and "smaller eta" in HINTS["H3"].moves
    # the paper's rule (14): holds iff eta sqrt(lmax P) >= 1 -- larger eta helps
    tp = bounds.threshold_paper

    def paper_holds(eta: float, lam: float, L: float = 5.0, T: float = 0.7) -> bool:
        return tp(0.2, 0.16, eta, lam, L, T) * math.exp(L * T) <= 0.04 * (1 + 1e-12)

    assert not paper_holds(0.003, 10.0) and paper_holds(1.0, 10.0)   # larger eta helps
    assert paper_holds(0.5, 10.0) and not paper_holds(0.5, 1.0)      # larger lmax(P) helps
    assert paper_holds(0.5, 10.0, L=50.0, T=2.0)                     # L and T cancel
    assert "larger eta" in HINTS["rule14.paper"].moves


# -- the lines ----------------------------------------------------------------------------------
def test_why_lines_name_units_meaning_and_direction() -> None:
    cert = _cert()
    by_id = {c.id: c for c in cert.checks}
    (line,) = why_lines(cert, [by_id["trigger.grid"]])
    # the certificate's own value (1.495e-05 s for paper-case1), in the report's format
    assert f"{by_id['trigger.grid'].value:.3e} s < 0.01 s" in line
    for words in ("sensor period", "smaller L", "larger r - d", "shorter T"):
        assert words in line
    (a3,) = why_lines(cert, [by_id["A3.sharp"]])
    assert "floor" in a3 and "= 0 s" in a3          # the grid floor shown explicitly
    (t1,) = why_lines(cert, [by_id["theorem1.consistent"]])
    assert t1.startswith("`theorem1.consistent` inconclusive")


def test_every_required_check_has_a_hint() -> None:
    from stmpc_verify.core.certificate import required_checks

    for cid in required_checks("gronwall"):
        assert hint_for(cid) is not None, cid


def test_num_never_writes_a_dash() -> None:
    assert num(None) == "not computed" and num(math.inf) == "∞" and num(-math.inf) == "-∞"
    assert num(float("nan")).startswith("not computed")


def test_by_construction_only_for_self_comparisons() -> None:
    by_id = {c.id: c for c in _cert().checks}
    assert by_construction(by_id["lipschitz.valid"])          # L >= its own sound bound
    assert by_construction(by_id["lemma1.gronwall"])          # w_bar / w_n = 1
    moved = by_id["lipschitz.valid"].model_copy(update={"value": 30.0})
    assert not by_construction(moved)                        # broken variant: a real margin
    assert not any(by_construction(by_id[i]) for i in ("H3.consistent", "lemma2.gronwall"))


@pytest.mark.parametrize("q, scen, needle", [
    ({"x0_error_P": 0.0}, {}, "x0 is inside X_r"),
    ({"T": 0.1}, {"horizon": {"control_period": 0.1, "T": 0.1}}, "one-step horizon"),
    ({"eta_max": 1e-3, "eta": 3e-3}, {}, "above eta_max"),
    ({"r": 0.5}, {}, "r = 0.2, was replaced by the computed r = 0.5"),
    ({"eta_max": None}, {}, "no eta_max for this design: required checks outside the eta "
                            "search fail"),
    ({"eta_max": None, "eta_max_blockers": []}, {}, "no eta > 0 makes the closed-form"),
])
def test_design_warnings(q: dict, scen: dict, needle: str) -> None:
    base = _with_q(_cert(), x0_error_P=10.0, eta_max=1.0)
    assert not any(needle in w for w in design_warnings(base))   # absent without the cause
    cert = _with_q(base, **q)
    if scen:
        cert = cert.model_copy(update={"scenario": {**cert.scenario, **scen}})
    assert any(needle in w for w in design_warnings(cert)), design_warnings(cert)


@given(c=st.floats(1e-2, 1e3), d=st.floats(1e-3, 0.69), alpha=st.floats(0.05, 0.999))
def test_h2_and_a3_directions_of_the_hints(c, d, alpha) -> None:  # noqa: ANN001
    """H2's left side does not grow with the inter-trigger time or c*; A3's margin grows with
    delta and c* (the hints: 'longer inter-trigger time', 'larger c*', 'alpha closer to 1')."""
    from stmpc_verify.offline.conditions.assumption3 import assumption3_sharp
    from stmpc_verify.offline.conditions.feasibility import h2_consistent

    T = 0.7

    def h2(**k: float) -> float:
        return h2_consistent(c_star=k["c"], delta_min=k["d"], alpha=k["a"], T=T).value

    kw = {"c": c, "d": d, "a": alpha}
    assert _moves(h2, kw, "d", -1, 1.01) and _moves(h2, kw, "c", -1)

    def a3_margin(**k: float) -> float:
        ch = assumption3_sharp(c_star=k["c"], alpha=k["a"], delta_min=k["d"], T=T)
        return ch.value - ch.threshold

    assert _moves(a3_margin, kw, "d", +1, 1.01) and _moves(a3_margin, kw, "c", +1)
    if alpha * 1.0005 < 1:
        assert _moves(a3_margin, kw, "a", +1, 1.0005)


def test_h2_direction_check_rejects_a_broken_supremum() -> None:
    """Broken variant: a supremum that grows with delta fails the same check."""
    def broken(**k: float) -> float:
        return (0.7 + k["d"]) * math.exp(-k["c"] * 0.0)

    assert not _moves(broken, {"c": 1.0, "d": 0.1, "a": 0.8}, "d", -1, 1.01)


def test_capped_inter_trigger_time_reverses_the_T_direction() -> None:
    """With delta_min >= T the conditions use delta = T: A3's margin and H2's slack then grow
    with T, so the hint says 'a longer T' (and the uncapped hint's 'shorter T' would be wrong)."""
    from stmpc_verify.offline.conditions.assumption3 import assumption3_sharp
    from stmpc_verify.offline.conditions.feasibility import h2_consistent
    from stmpc_verify.offline.report.hints import moves_for

    def a3(**k: float) -> float:
        ch = assumption3_sharp(c_star=5.0, alpha=0.8, delta_min=10.0, T=k["T"])
        return ch.value - ch.threshold

    def h2_slack(**k: float) -> float:
        ch = h2_consistent(c_star=5.0, delta_min=10.0, alpha=0.8, T=k["T"])
        return ch.threshold - ch.value

    for T in (0.5, 1.0, 2.0):
        assert _moves(a3, {"T": T}, "T", +1) and _moves(h2_slack, {"T": T}, "T", +1)
    cert = _cert()
    by_id = {c.id: c for c in cert.checks}
    assert "shorter T" in moves_for(by_id["A3.sharp"], cert)          # delta_min << T
    q = dict(cert.quantities)
    q["delta_min"] = {k: {"value": 5.0, "capped": q["T"]} for k in q["delta_min"]}
    capped = cert.model_copy(update={"quantities": q})
    for cid in ("A3.sharp", "H2.consistent"):
        text = moves_for(by_id[cid], capped)
        assert "a longer T" in text and "shorter T" not in text
