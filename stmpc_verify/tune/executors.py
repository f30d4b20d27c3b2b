"""Where trials run: in this process, in local worker processes, or on a Dask cluster.

All three offer ``submit(fn, *args) -> future`` and ``wait_one(futures) -> (done, pending)``.
Only the driver talks to the optuna storage (ask/tell, docs/tune.md §4); workers receive plain
data and return plain data, so nothing unpicklable crosses a process boundary.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from collections.abc import Callable
from typing import Any

from stmpc_verify.core.errors import ScenarioError

#: Thread-count variables set to 1 for local worker processes (inherited at spawn).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Seconds to wait for a Dask scheduler before calling its address bad input.
DASK_CONNECT_TIMEOUT = 3.0


class SerialExecutor:
    """Runs each trial at submission, in the driver process (``--jobs 1``)."""

    name = "serial"
    workers = 1

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001 -- re-raised by .result() in the driver
            fut.set_exception(exc)
        return fut

    def wait_one(self, futures: list[Any]) -> tuple[list[Any], list[Any]]:
        return list(futures), []

    def close(self, cancel: bool = False) -> None:
        pass


def _warm_worker() -> None:
    """Import the trial's modules once when a worker process starts."""
    from stmpc_verify.offline.certify import certify  # noqa: F401
    from stmpc_verify.runtime.simulate import simulate  # noqa: F401


class LocalExecutor:
    """``jobs`` worker processes (``spawn``: no forked CasADi/IPOPT state)."""

    name = "local"

    def __init__(self, jobs: int) -> None:
        self.workers = jobs
        # one BLAS/OpenMP thread per worker process (as dask's nanny does), unless the user
        # set them: N processes x N threads would oversubscribe the cores
        for var in THREAD_VARS:
            os.environ.setdefault(var, "1")
        self.pool = cf.ProcessPoolExecutor(max_workers=jobs, initializer=_warm_worker,
                                           mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self.pool.submit(fn, *args)

    def wait_one(self, futures: list[Any]) -> tuple[list[Any], list[Any]]:
        done, pending = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
        return list(done), list(pending)

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskExecutor:
    """Trials on an existing ``dask.distributed`` scheduler at ``address``.

    Raises
    ------
    ScenarioError
        ``--dask-scheduler``: unreachable within :data:`DASK_CONNECT_TIMEOUT` seconds.
    """

    name = "dask"

    def __init__(self, address: str, timeout: float = DASK_CONNECT_TIMEOUT) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError("--dask-scheduler", "needs dask.distributed: pip install "
                                "'stmpc-verify[dask]'") from None

        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise ScenarioError("--dask-scheduler", f"cannot reach {address!r} within "
                                f"{timeout:g} s ({type(exc).__name__})") from None
        info = self.client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1))
                                  for w in info.get("workers", {}).values()))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        # pure=False: the same parameters submitted twice (a resumed trial) run twice
        return self.client.submit(fn, *args, pure=False)

    def wait_one(self, futures: list[Any]) -> tuple[list[Any], list[Any]]:
        from distributed import wait

        with self.client.as_current():  # wait() uses the current client
            done, pending = wait(futures, return_when="FIRST_COMPLETED")
        return list(done), list(pending)

    def close(self, cancel: bool = False) -> None:
        self.client.close()


def make_executor(jobs: int, dask_scheduler: str | None) -> Any:
    """The executor for ``--jobs`` / ``--dask-scheduler``."""
    if dask_scheduler:
        return DaskExecutor(dask_scheduler)
    if jobs <= 1:
        return SerialExecutor()
    return LocalExecutor(jobs)
