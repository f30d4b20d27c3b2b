"""The certify stages are functions from typed inputs to frozen results
(:mod:`stmpc_verify.offline.certify.results`): each runs alone on the toy design, its result
cannot be changed after the fact, and the pipeline's certificate is the merge of the stages'
results in order."""

from __future__ import annotations

import dataclasses

import pytest

from stmpc_verify.offline.certify.closed_forms import closed_forms
from stmpc_verify.offline.certify.lipschitz_stage import lipschitz_report, set_checks
from stmpc_verify.offline.certify.results import StageResult, merged
from stmpc_verify.offline.certify.terminal_stage import frame_constants, terminal_ingredients
from stmpc_verify.offline.design import design_from_terminal


@pytest.fixture(scope="module")
def stages(toy):  # noqa: ANN001, ANN201
    _, pb, _ = toy
    term = terminal_ingredients(pb)
    lip = lipschitz_report(pb, term.term, 0)
    design = design_from_terminal(pb, term.term, lip.L, lip.evidence, lip.source,
                                  mu=lip.mu, mu_evidence=lip.mu_evidence)
    fc = frame_constants(pb, design)
    cf = closed_forms(pb, design, fc, {"reason": "no OCP in this test"}, lip.mu_source)
    return pb, term, lip, design, fc, cf


def test_each_stage_runs_alone_and_returns_its_own_part(stages) -> None:  # noqa: ANN001
    pb, term, lip, design, fc, cf = stages
    assert set(term.quantities) == {"terminal"} and term.checks == ()
    assert set(lip.quantities) == {"lipschitz"}
    assert [c.id for c in lip.checks] == ["lipschitz.valid"]
    assert lip.L == pytest.approx(design.L) and lip.L > 0
    assert [c.id for c in set_checks(pb, design, lip.report).checks] == ["lipschitz.set"]
    assert fc.lam_min_P <= fc.lam_max_P and fc.times.shape[0] == fc.u_d.shape[0]
    assert set(cf.quantities) == {"closed_form_inputs"}
    ids = {c.id for c in cf.checks}
    assert {"rule14.consistent", "lemma2.gronwall", "H1.consistent", "trigger.grid"} <= ids
    # without an OCP the Theorem-1 checks cannot hold
    assert all(c.verdict != "holds" for c in cf.checks if c.id.startswith("theorem1"))


def test_stage_results_are_frozen(stages) -> None:  # noqa: ANN001
    _, term, lip, _, fc, _ = stages
    with pytest.raises(dataclasses.FrozenInstanceError):
        lip.L = 0.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        fc.c_star = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        term.quantities["terminal"] = None  # type: ignore[index]
    assert isinstance(lip.checks, tuple)


def test_merge_keeps_the_order_of_the_stages(stages) -> None:  # noqa: ANN001
    _, term, lip, _, _, cf = stages
    checks, quantities, notes = merged([term, lip, StageResult(notes=["n1"]), cf])
    assert [c.id for c in checks] == [c.id for c in lip.checks + cf.checks]
    assert list(quantities) == ["terminal", "lipschitz", "closed_form_inputs"]
    assert notes == ["n1"]
    # a later stage's quantity of the same key replaces an earlier one's
    _, q, _ = merged([StageResult(quantities={"a": 1}), StageResult(quantities={"a": 2})])
    assert q == {"a": 2}
