"""The Dask path evaluates the same designs as the local path (same seed, fixed points),
on a real ``dask.distributed.LocalCluster`` with worker processes."""

from __future__ import annotations

from pathlib import Path

import pytest

from stmpc_verify.core.scenario import load_scenario
from stmpc_verify.tune import run_tune
from stmpc_verify.tune.outputs import trial_rows

TOY = "tests/data/toy-tune.toml"
POINT = {"R_scale": 0.5, "T_periods": 1, "alpha": 0.98, "design": "lqr",
         "bound": "paper-linexp"}


def _summary(run) -> dict[int, tuple]:  # noqa: ANN001
    return {r["number"]: (r["params"], r["feasible"], r["verdict"],
                          sorted(f["id"] for f in r["failed"]), r["objectives"])
            for r in trial_rows(run)}


def test_dask_path_equals_local_path(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    sc = load_scenario(TOY)
    local = run_tune(sc, tmp_path / "local", budget=2, jobs=1, seed=3, enqueue=[POINT])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        dask = run_tune(sc, tmp_path / "dask", budget=2, seed=3, enqueue=[POINT],
                        dask_scheduler=cluster.scheduler_address)
    assert dask.executor == "dask" and dask.workers == 2
    a, b = _summary(local), _summary(dask)
    assert set(a) == set(b) == {0, 1}
    for n in a:
        pa, fa, va, ida, oa = a[n]
        pb, fb, vb, idb, ob = b[n]
        assert pa == pb and fa == fb and va == vb and ida == idb
        assert oa == pytest.approx(ob, rel=1e-9)
    assert a[1][0]["R_scale"] == 0.5  # the fixed point was evaluated, not a sampled one
