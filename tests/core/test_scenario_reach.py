"""The reach scenarios (issue 9): every field that differs from the paper's case is listed
in ``[assumptions]``; Case II keeps the paper's x0; the shipped certificates are certified at
the scenario's eta and record the log-norm design."""

from __future__ import annotations

import json

import pytest

from stmpc_verify.core.scenario import load_scenario
from tests.paths import ROOT

#: Fields that are the toolkit's bookkeeping, not a change of the user's problem.
NOT_A_CHANGE = {"name", "description", "assumptions", "terminal.r", "terminal.d"}


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and k != "params":
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


@pytest.mark.parametrize("case,suffix", [("paper-case1", "-reach"), ("paper-case2", "-reach"),
                                         ("paper-case1", "-sound"), ("paper-case2", "-offset")])
def test_every_change_from_the_paper_is_an_assumption(case: str, suffix: str) -> None:
    paper, reach = load_scenario(case), load_scenario(f"{case}{suffix}")
    a, b = _flat(paper.to_data()), _flat(reach.to_data())
    changed = {k for k in set(a) | set(b) if a.get(k) != b.get(k)
               and not k.startswith("assumptions.")} - NOT_A_CHANGE
    listed = set(reach.assumptions)
    missing = sorted(k for k in changed if k not in listed)
    assert not missing, f"{case}{suffix} changes {missing} without an [assumptions] entry"
    assert reach.trigger.bound == "lognorm"


def test_case2_reach_keeps_the_paper_x0() -> None:
    assert load_scenario("paper-case2-reach").x0 == load_scenario("paper-case2").x0


@pytest.mark.parametrize("case", ["paper-case1-reach", "paper-case2-reach", "paper-case1-sound",
                                  "paper-case2-offset"])
def test_shipped_reach_certificate(case: str) -> None:
    path = ROOT / "certificates" / f"{case}.json"
    if not path.exists():
        pytest.skip(f"{path.name} not generated yet (stmpc-verify certify-audit)")
    cert = json.loads(path.read_text())
    sc = load_scenario(case)
    assert cert["scenario_sha256"] == sc.sha256(), "certificate is stale"
    assert cert["verdict"] == "certified"
    q = cert["quantities"]
    assert q["design"]["bound"] == "lognorm" and q["design"]["mu_evidence"] == "sound"
    assert q["eta"] < q["eta_max"]
    by = {c["id"]: c for c in cert["checks"]}
    for cid in ("lipschitz.mu", "lipschitz.segment", "lemma1.lognorm", "lemma2.lognorm",
                "H5.toolkit"):
        assert by[cid]["verdict"] == "holds", cid


def test_sound_design_rests_on_the_sound_level() -> None:
    """paper-case1-sound (docs/bound-forms.md §7.3): A2.region holds at the sound level at the
    design radius, which is the branch and bound's proved radius, and x0 starts outside X_r."""
    path = ROOT / "certificates" / "paper-case1-sound.json"
    if not path.exists():
        pytest.skip(f"{path.name} not generated yet (stmpc-verify certify-audit)")
    cert = json.loads(path.read_text())
    q = cert["quantities"]
    assert load_scenario("paper-case1-sound").terminal.region_evidence == "sound"
    assert q["region"]["r_level"] == "sound" and q["region"]["required_level"] == "sound"
    by = {c["id"]: c for c in cert["checks"]}
    assert by["A2.region"]["verdict"] == "holds" and by["A2.region"]["evidence"] == "sound"
    assert q["r"] <= q["region"]["r_by_level"]["sound"] * (1 + 1e-12)
    assert q["x0_error_P"] > q["r"]


# --- paper-case2-offset (docs/bound-forms.md §7.4) -----------------------------------------
#: The searched fraction of the paper's initial offset (scripts/reach_search.py, T = 0.02 s).
OFFSET_F = 0.336


@pytest.fixture(scope="module")
def offset_certified():  # noqa: ANN201
    """The shipped certificate of paper-case2-offset (issued for the scenario as it is now) and
    its problem; that certify reproduces it is the deep-tier test below."""
    from stmpc_verify.core.certificate import load_certificate
    from stmpc_verify.core.problem import build

    sc = load_scenario("paper-case2-offset")
    cert = load_certificate(ROOT / "certificates" / "paper-case2-offset.json")
    assert cert.scenario_sha256 == sc.sha256(), "certificate is stale (certify-audit)"
    return sc, build(sc), cert


@pytest.mark.slow
def test_certify_reproduces_the_shipped_case2_offset_certificate(offset_certified) -> None:  # noqa: ANN001
    """A fresh certify of paper-case2-offset (~25 s) gives the shipped certificate's verdict,
    radius, eta_max and every check's verdict (the default tier covers the same for
    paper-case1 in tests/cli/test_certify_cli.py)."""
    import math

    from stmpc_verify.offline.certify import certify

    sc, _, shipped = offset_certified
    fresh = certify(sc, seed=0)
    assert fresh.verdict == shipped.verdict == "certified"
    for key in ("r", "eta_max", "eta"):
        assert math.isclose(fresh.quantities[key], shipped.quantities[key], rel_tol=1e-9), key
    assert [(c.id, c.verdict) for c in fresh.checks] == [(c.id, c.verdict)
                                                         for c in shipped.checks]


def test_case2_offset_x0_is_the_searched_fraction() -> None:
    """x0 = x_d(0) + 0.336 (x0_paper - x_d(0)), off the reference and inside the box; the
    box's own limit on the fraction (heading half-width) lies below 0.375."""
    import numpy as np

    from stmpc_verify.core.problem import build
    from stmpc_verify.offline.reach import fraction_x0, reach_variant, x0_in_box

    sc = load_scenario("paper-case2-offset")
    pb = build(sc)
    paper = np.asarray(load_scenario("paper-case2").x0)
    assert np.allclose(sc.x0, fraction_x0(pb, paper, OFFSET_F), rtol=0, atol=1e-15)
    assert not np.allclose(sc.x0, fraction_x0(pb, paper, 0.0))
    box = list(sc.lipschitz.box_halfwidth)
    assert x0_in_box(pb, box)
    far = build(reach_variant(sc, T=sc.horizon.T, x0=fraction_x0(pb, paper, 0.375)))
    assert not x0_in_box(far, box)


def test_case2_offset_is_certified_and_uses_the_mpc(offset_certified) -> None:  # noqa: ANN001
    """The shipped design is certified at its eta (half eta_max, below the H3 ceiling),
    its alpha and box are the rules applied to its own design, x0 starts outside X_r and
    the STMPC closed loop solves >= 1 hard OCP before X_r with no soft or failed solve."""
    import math

    from stmpc_verify.core.design import Design
    from stmpc_verify.offline.conditions.lipschitz import reachable_radius
    from stmpc_verify.offline.reach import alpha_rule, ellipsoid_box
    from stmpc_verify.runtime.simulate import simulate

    sc, pb, cert = offset_certified
    q = cert.quantities
    assert cert.verdict == "certified", cert.verdict_reasons
    assert math.isclose(q["eta"], q["eta_max"] / 2, rel_tol=1e-3)
    assert q["eta_max"] <= q["eta_max_per_check"]["H3.consistent"]
    d = Design.from_data(q["design"])
    assert d.bound == "lognorm" and d.mu_evidence == "sound"
    assert alpha_rule(q["c_star"], sc.trigger.sampling_period, decimals=7) == sc.terminal.alpha
    assert ellipsoid_box(pb, d, reachable_radius(d.r, d.d, pb.N)) == list(
        sc.lipschitz.box_halfwidth)
    assert q["x0_error_P"] > q["r"]
    s = simulate(pb, d, "stmpc").summary
    assert s["solves_before_Xr"] >= 1 and s["soft_solves"] == 0 and s["failures"] == 0


def test_case2_offset_broken_variants(offset_certified) -> None:  # noqa: ANN001
    """Broken variants of the two claims: one grid step beyond the searched fraction H5
    fails on the certified design, and from x_d(0) the closed loop solves no OCP before
    X_r (paper-case2-tuned's behaviour), so the 'uses the MPC' assertion fails there."""
    import numpy as np

    from stmpc_verify.core.design import Design
    from stmpc_verify.offline.reach import fraction_variant_ok, fraction_x0
    from stmpc_verify.runtime.simulate import simulate

    sc, pb, cert = offset_certified
    d = Design.from_data(cert.quantities["design"])
    paper = np.asarray(load_scenario("paper-case2").x0)
    ok = fraction_variant_ok(sc, d, T=sc.horizon.T, paper_x0=paper,
                             box=list(sc.lipschitz.box_halfwidth), alpha=sc.terminal.alpha,
                             seed=0)
    at, _ = ok(OFFSET_F)
    beyond, info = ok(OFFSET_F + 0.001)
    assert at and not beyond and info["x0_in_box"] and info["h5"] is False
    s = simulate(pb, d, "stmpc", x0=np.asarray(fraction_x0(pb, paper, 0.0))).summary
    assert s["solves_before_Xr"] == 0


@pytest.mark.parametrize("case", ["paper-case1", "paper-case1-reach", "paper-case2-reach",
                                  "paper-case1-sound", "paper-case2-offset"])
def test_shipped_comparison_and_lever_reports_are_current(case: str) -> None:
    """The shipped ``reports/compare-NAME`` and ``reports/levers-NAME`` were made from the
    scenario as it is now (a field added with a default changes the hash: re-run them), and
    the lever table's last row is the shipped certificate's ``eta_max``."""
    sc = load_scenario(case)
    compare = json.loads((ROOT / "reports" / f"compare-{case}" / "compare.json").read_text())
    assert compare["scenario"]["sha256"] == sc.sha256(), "comparison report is stale"
    if case == "paper-case1":
        paper_lf = ROOT / "reports" / "compare-paper-case1" / "paper-lf" / "compare.json"
        lf = sc.with_updates({"lipschitz.use": "paper"})
        assert json.loads(paper_lf.read_text())["scenario"]["sha256"] == lf.sha256()
        return
    levers = json.loads((ROOT / "reports" / f"levers-{case}" / "levers.json").read_text())
    assert levers["scenario_sha256"] == sc.sha256(), "lever table is stale"
    cert = json.loads((ROOT / "certificates" / f"{case}.json").read_text())
    last = levers["rows"][-1]
    assert last["scenario_sha256"] == cert["scenario_sha256"]
    assert last["eta_max"] == cert["quantities"]["eta_max"]
