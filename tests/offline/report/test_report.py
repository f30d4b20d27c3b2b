"""Reports: markdown + self-contained HTML from a certificate alone (verdict first, the paper's
form beside the consistent form, every figure embedded)."""

from __future__ import annotations

import base64
import math
import re

import numpy as np

from stmpc_verify.core.certificate import (
    CERTIFICATE_SCHEMA,
    Certificate,
    Evidence,
    certificate_verdict,
)
from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.offline.conditions import ClosedFormInputs, closed_form_checks
from stmpc_verify.offline.report import check_rows, fmt, render_report


def _cert() -> Certificate:
    sc = load_scenario("paper-case1")
    inp = ClosedFormInputs(r=0.2, d=0.16, T=0.7, eta=0.003, L=1.86, L_label="test",
                           L_evidence=Evidence.SAMPLED, lam_max_P=10, lam_min_P=0.1,
                           lam_min_Q=10, lam_max_Q=1e4, c_star=100, lam_max_QP=1000,
                           wbar_unit=math.sqrt(0.1), wneed_unit=math.sqrt(0.1))
    checks = closed_form_checks(inp)
    verdict, reasons = certificate_verdict(checks)
    P = np.diag([10.0, 10.0, 1.0, 0.1, 0.1, 0.1])
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 6)) * 0.01
    r_grid, e_grid = np.linspace(0.161, 0.3, 5), np.logspace(-5, -1, 4)
    holds = {k: (rng.uniform(size=(4, 5)) > 0.5).astype(int).tolist()
             for k in ("A3.sharp", "H1.consistent", "H2.consistent", "H3.consistent",
                       "H4.toolkit", "A2.region")}
    q = {"P": P.tolist(), "K": np.ones((3, 6)).tolist(), "r": 0.2, "alpha": 0.8, "d": 0.16,
         "eta": 0.003, "T": 0.7, "eta_max": None, "eta_max_closed_form": 0.01, "c": 1.0,
         "c_star": 100.0, "wbar": 1e-3, "frame": "reference", "eig_P": sorted(np.diag(P)),
         "paper_P": P.tolist(), "state_names": ["x", "y", "psi", "u", "v", "r"],
         "design": {"label": "test", "bound": "gronwall"},
         "lipschitz": {"l2": {"sampled_set": 1.0}, "LP": {"sampled_set": 2.0, "sound_set": 3},
                       "mu": {}, "used": {"value": 3.0, "source": "sound"}, "paper": 1.86,
                       "profile": {"t": [0, 1, 2], "LP": [1, 2, 1], "l2": [1, 1, 1],
                                   "mu": [0, 0.5, 0]}},
         "delta_min": {"gronwall": {"value": 0.5, "capped": 0.5}},
         "delta_min_curve": {"eta": [1e-4, 1e-3, 1e-2], "gronwall": [1.0, 0.5, 0.1],
                             "paper-linexp": [0.9, 0.4, 0.05], "paper-literal": [3, 2, 1]},
         "rmap": {"r": r_grid.tolist(), "eta": e_grid.tolist(), "holds": holds},
         "region": {"plot_points": pts.tolist(), "plot_values": (pts[:, 0]).tolist(),
                    "worst_points": pts[:2].tolist()}}
    return Certificate(schema=CERTIFICATE_SCHEMA, name="report-test", verdict=verdict,
                       verdict_reasons=reasons, scenario=sc.to_data(),
                       scenario_sha256=sc.sha256(), versions={"numpy": np.__version__},
                       solver_settings={}, seed=0, timings={"total": 1.0}, quantities=q,
                       checks=checks)


def test_report_files_and_verdict_first(tmp_path):
    cert = _cert()
    out = render_report(cert, tmp_path / "rep")
    md = (out / "index.md").read_text()
    html = (out / "index.html").read_text()
    lines = [ln for ln in md.splitlines() if ln.strip()]
    assert lines[0] == "# Certificate: report-test"
    assert lines[1].startswith(f"**Verdict: {cert.verdict.upper()}**")
    # the verdict precedes the check table in the page too
    assert html.index(cert.verdict.upper()) < html.index("<h2>Checks")
    for stem in ("fig-rmap", "fig-delta-min", "fig-lipschitz", "fig-ellipsoid", "fig-eig-P"):
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({stem}.png)" in md


def test_html_is_self_contained(tmp_path):
    out = render_report(_cert(), tmp_path / "rep")
    html = (out / "index.html").read_text()
    srcs = re.findall(r'src="([^"]+)"', html)
    assert len(srcs) == 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    png = base64.b64decode(srcs[0].split(",", 1)[1])
    assert png[:4] == b"\x89PNG"
    assert "http://" not in html and "https://" not in html and "<link" not in html


def test_paper_form_beside_consistent_form():
    rows = {r["condition"]: r for r in check_rows(_cert())}
    a3 = rows["A3"]
    assert [c["id"] for c in a3["paper"]] == ["A3.paper"]
    assert {c["id"] for c in a3["consistent"]} == {"A3.consistent", "A3.sharp"}
    assert all(c["form"] != "paper" for c in rows["lemma2"]["consistent"])
    # every check of the certificate appears exactly once
    ids = [c["id"] for r in rows.values() for c in r["paper"] + r["consistent"]]
    assert sorted(ids) == sorted(c.id for c in _cert().checks)


def test_fmt():
    # issue 11: never "-" (it meant infinite, missing and not applicable at once)
    assert fmt(None) == "not computed" and fmt(math.inf) == "∞" and fmt(0.0) == "0"
    assert fmt(-math.inf) == "-∞"
    assert fmt(0.44628) == "0.4463" and fmt(1.5e-8) == "1.500e-08"


def test_report_states_what_the_verdict_rests_on(tmp_path):
    """Every required check is listed under the evidence level it reached (or 'missing')."""
    from stmpc_verify.core.certificate import required_checks
    from stmpc_verify.offline.report import evidence_basis

    cert = _cert()
    basis = evidence_basis(cert)
    listed = [cid for b in basis for cid in b["ids"]]
    assert sorted(listed) == sorted(required_checks("gronwall"))
    by_id = {c.id: c for c in cert.checks}
    for b in basis:
        for cid in b["ids"]:
            want = by_id[cid].evidence.value if cid in by_id else "missing"
            assert b["level"] == want
    md = (render_report(cert, tmp_path / "rep") / "index.md").read_text()
    assert "What the verdict rests on" in md and "**missing** (not evaluated)" in md
