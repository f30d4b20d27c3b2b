"""Certified design search: ``stmpc-verify tune`` (issue 10; docs/tune.md).

* :mod:`.space`     -- the search space of the scenario's ``[tune]`` table;
* :mod:`.trial`     -- one trial in a worker (certify, cheap stages first; closed loop for
  survivors);
* :mod:`.executors` -- in-process, local processes, ``dask.distributed``;
* :mod:`.study`     -- the optuna study (SQLite storage, ask/tell, resume);
* :mod:`.outputs`   -- Pareto front, best design, limiting checks, files;
* :mod:`.command`   -- the CLI subcommand (imported here so that it registers).
"""

from __future__ import annotations

from . import command as _command  # noqa: F401  (registers the `tune` subcommand)
from .command import finish
from .space import SearchSpace
from .study import TuneRun, run_tune
from .trial import evaluate

__all__ = ["SearchSpace", "TuneRun", "evaluate", "finish", "run_tune"]
