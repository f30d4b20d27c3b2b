"""The reach scenarios (issue 9): every field that differs from the paper's case is listed
in ``[assumptions]``; Case II keeps the paper's x0; the shipped certificates are certified at
the scenario's eta and record the log-norm design."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stmpc_verify.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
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
