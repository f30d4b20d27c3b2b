"""The certify pipeline as a chain of stages: fail-fast and the progress callback."""

from __future__ import annotations

import pytest

from stmpc_verify import load_scenario
from stmpc_verify.offline.certify import FAIL_FAST_REASON, certify


@pytest.fixture(scope="module")
def fast_cert():  # noqa: ANN201
    events: list[tuple[str, float | None]] = []
    sc = load_scenario("paper-case1").with_updates(
        {"lipschitz.samples": 500, "lipschitz.subdivisions": 2})
    cert = certify(sc, fail_fast=True, progress=lambda s, t, sec: events.append((s, sec)))
    return cert, events


def test_fail_fast_stops_before_the_ocp_stages(fast_cert) -> None:  # noqa: ANN001
    """The paper's design fails closed-form checks (trigger.grid, A3): with fail_fast no OCP
    stage runs, the failing checks are on record and the rest is inconclusive, never holds."""
    cert, _ = fast_cert
    assert cert.verdict == "not-certified"
    assert "h5" not in cert.timings and "theorem1" not in cert.timings
    by = {c.id: c for c in cert.checks}
    assert by["trigger.grid"].verdict == "fails"
    skipped = [c for c in cert.checks if c.note == FAIL_FAST_REASON]
    assert skipped and all(c.verdict == "inconclusive" for c in skipped)
    assert "H5.toolkit" in {c.id for c in skipped}
    assert cert.solver_settings["fail_fast"] is True
    computed = {c.id for c in cert.checks if c.note != FAIL_FAST_REASON}
    assert {"lemma2.gronwall", "A3.sharp"} <= computed   # the probe's checks are kept as computed


def test_a_fail_fast_certificate_validates_and_renders(fast_cert, tmp_path) -> None:  # noqa: ANN001
    import json

    from stmpc_verify.core.certificate import validate_certificate_data
    from stmpc_verify.offline.certify import write_outputs

    cert, _ = fast_cert
    validate_certificate_data(json.loads(cert.to_json()))
    assert cert.quantities["eta_max"] is None
    path, pages = write_outputs(cert, tmp_path, tmp_path)
    assert path.exists() and (pages / "index.html").exists()


def test_progress_reports_start_and_end_of_every_stage(fast_cert) -> None:  # noqa: ANN001
    cert, events = fast_cert
    started = [s for s, sec in events if sec is None]
    ended = [s for s, sec in events if sec is not None]
    assert started == ended == [k for k in cert.timings if k != "total"]
    assert started[:3] == ["problem", "terminal", "lipschitz"]
