"""``terminal.region_evidence = "sound"`` (docs/sound-region.md §6): a pass of A2.region below
the sound level becomes inconclusive, a sound pass and a fail are kept."""

from __future__ import annotations

import pytest

from stmpc_verify.core.certificate import Evidence
from stmpc_verify.offline.certify.region_stage import require_level
from stmpc_verify.offline.conditions import lyapunov_region


def _check(sound_verdict: str, wcs_holds: bool = True):  # noqa: ANN202
    ev = {"sampled": {"holds": True, "max_value": -1.0, "n": 10, "seed": 0},
          "worst-case-search": {"holds": wcs_holds, "max_value": -0.5 if wcs_holds else 0.1},
          "sound": {"verdict": sound_verdict}}
    return lyapunov_region(r=0.7, evidence=ev)


def test_worst_case_pass_is_inconclusive_when_sound_is_required() -> None:
    chk = _check("fails-test")
    assert chk.verdict == "holds" and chk.evidence == Evidence.WORST_CASE
    assert require_level(chk, "worst-case-search") is chk
    req = require_level(chk, "sound")
    assert req.verdict == "inconclusive"
    assert "region_evidence" in req.note


@pytest.mark.parametrize("sound, wcs, verdict", [("holds", True, "holds"),
                                                 ("fails-test", False, "fails")])
def test_sound_pass_and_fail_are_kept(sound: str, wcs: bool, verdict: str) -> None:
    chk = _check(sound, wcs)
    assert require_level(chk, "sound").verdict == verdict
