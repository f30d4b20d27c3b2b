"""Certified design search: ``stmpc-verify tune`` (issue 10; docs/tune.md).

* :mod:`.space`     -- the search space of the scenario's ``[tune]`` table;
* :mod:`.trial`     -- one trial in a worker (certify, cheap stages first; closed loop for
  survivors);
* :mod:`.executors` -- in-process, local processes, ``dask.distributed``;
* :mod:`.study`     -- the optuna study (SQLite storage, ask/tell, resume);
* :mod:`.outputs`   -- Pareto front, best design, limiting checks, files;
* :mod:`.finish`    -- the best design and the outputs of a finished run.

The subcommand is :mod:`stmpc_verify.cli.tune`.
"""

from __future__ import annotations

from stmpc_verify.tune.finish import finish
from stmpc_verify.tune.space import SearchSpace
from stmpc_verify.tune.study import TuneRun, run_tune
from stmpc_verify.tune.trial import evaluate

__all__ = ["SearchSpace", "TuneRun", "evaluate", "finish", "run_tune"]
