"""The branch-and-bound driver of the sound radius searches (docs/sound-region.md §6, §10.5):
the search frame, the initial cover of cube faces times time slabs, the heap refinement with
its leaf and time budgets, the split of a leaf, the pool of worker processes that evaluates the
leaves of a round, and the one ``inconclusive`` exit.

A leaf is any object with ``lo``, ``hi`` (a box of directions on one cube face), ``t0``,
``t1`` (a time slab), ``depth`` and ``r`` (the radius it proves), built as
``cls(lo, hi, t0, t1, depth)``."""

from __future__ import annotations

import heapq
import multiprocessing
import os
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.offline.sound.errors import IntervalDomainError, UnsupportedOperationError
from stmpc_verify.offline.sound.graph import PreconditionError


def search_frame(system: Any, P: np.ndarray, slabs: int | None,
                 slabs_per_s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The common start of both branch and bounds (``system``: a
    :class:`~stmpc_verify.offline.terminal.system.TerminalSystem`): ``P`` symmetrised, ``W = L^-T``
    (``P = L L^T``, so ``||e||_P = ||W^-1 e||``) and the number of initial time slabs
    (``slabs_per_s`` per second of reference; 1 if time-invariant)."""
    P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
    W = np.linalg.inv(np.linalg.cholesky(P)).T
    if slabs is None:
        t0, t1 = system.t_range
        slabs = 1 if system.time_invariant else max(1, int(np.ceil((t1 - t0) * slabs_per_s)))
    return P, W, int(slabs)


#: What makes a branch and bound ``inconclusive`` (never ``holds``): an operation the interval
#: evaluator cannot enclose, an enclosure outside its domain, or a failed precondition.
INCONCLUSIVE_ERRORS = (UnsupportedOperationError, IntervalDomainError,
                       PreconditionError)


def inconclusive(out: dict[str, Any], exc: Exception, tic: float) -> dict[str, Any]:
    """``out`` marked ``inconclusive`` with the reason ``exc`` (no radius)."""
    out.update(verdict="inconclusive", r=None, holds=False,
               reason=f"{type(exc).__name__}: {exc}", time=time.perf_counter() - tic)
    return out


def face_leaves(nx: int, edges: np.ndarray, leaf: Any) -> list[tuple[int, Any]]:
    """The initial cover of the branch and bounds (docs/sound-region.md §6, §10.5): each of the
    ``2 nx`` faces of the cube ``[-1, 1]^nx`` (``(i, leaf)`` with ``i`` the fixed coordinate)
    times each time slab between consecutive ``edges``; ``leaf(lo, hi, t0, t1, depth)``."""
    out: list[tuple[int, Any]] = []
    for i in range(nx):
        for sg in (-1.0, 1.0):
            lo, hi = -np.ones(nx), np.ones(nx)
            lo[i] = hi[i] = sg
            for j in range(edges.size - 1):
                out.append((i, leaf(lo, hi, float(edges[j]), float(edges[j + 1]), 0)))
    return out


def refine(heap: list, uid: int, r_target: float, batch: int, splittable: Any, split: Any,
           evaluate: Any, evals: int, max_evals: int, time_budget: float, tic: float
           ) -> tuple[int, int, str | None]:
    """The refinement loop of both branch and bounds (docs/sound-region.md §6, §10.5).

    ``heap`` holds ``(r, uid, face, leaf)``; while the smallest ``r`` is below ``r_target``,
    up to ``batch`` leaves below it that ``splittable(leaf, face)`` are split by
    ``split(leaf, face)`` into two children, which ``evaluate(children)`` gives their ``r``.
    Returns the leaf evaluations, the rounds and why it stopped (``None``: target proved).
    """
    rounds = 0
    while heap[0][0] < r_target:
        if evals >= max_evals or time.perf_counter() - tic > time_budget:
            return evals, rounds, (f"budget: {evals} leaf evaluations, "
                                   f"{time.perf_counter() - tic:.1f} s")
        if not splittable(heap[0][3], heap[0][2]):
            return evals, rounds, "the limiting leaf cannot be split further"
        popped, kept = [], []
        while heap and heap[0][0] < r_target and len(popped) < batch:
            item = heapq.heappop(heap)
            (popped if splittable(item[3], item[2]) else kept).append(item)
        for item in kept:
            heapq.heappush(heap, item)
        children = [(i, c) for _, _, i, lf in popped for c in split(lf, i)]
        evaluate([c for _, c in children])
        evals += len(children)
        rounds += 1
        for i, child in children:
            heapq.heappush(heap, (child.r, uid, i, child))
            uid += 1
    return evals, rounds, None


def cut_leaf(leaf: Any, j: int | None, at: float | None = None) -> tuple[Any, Any]:
    """The two children of a leaf (either bound's leaf class: ``(lo, hi, t0, t1, depth)``):
    its time slab halved (``j = None``) or its direction coordinate ``j`` cut at ``at``
    (default: the middle)."""
    cls, d = type(leaf), leaf.depth + 1
    if j is None:
        tm = 0.5 * (leaf.t0 + leaf.t1)
        return cls(leaf.lo, leaf.hi, leaf.t0, tm, d), cls(leaf.lo, leaf.hi, tm, leaf.t1, d)
    m = 0.5 * (leaf.lo[j] + leaf.hi[j]) if at is None else at
    hi1, lo2 = leaf.hi.copy(), leaf.lo.copy()
    hi1[j], lo2[j] = m, m
    return cls(leaf.lo, hi1, leaf.t0, leaf.t1, d), cls(lo2, leaf.hi, leaf.t0, leaf.t1, d)


#: Environment variable with the default number of worker processes (§10.5).
WORKERS_ENV = "STMPC_VERIFY_WORKERS"
#: Leaves per worker below which a round is evaluated in the calling process.
MIN_LEAVES_PER_WORKER = 128


def default_workers() -> int:
    """Worker processes of a branch and bound: ``$STMPC_VERIFY_WORKERS`` (default 1).

    Returns
    -------
    int

    Raises
    ------
    ScenarioError
        The variable is not an integer >= 1.
    """
    raw = os.environ.get(WORKERS_ENV, "1").strip() or "1"
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ScenarioError(WORKERS_ENV, f"must be an integer >= 1, got {raw!r}")
    return n


def usable_workers(workers: int) -> int:
    """``workers`` capped at the machine's cores, and 1 where this process cannot fork
    children (no ``fork`` start method, or a daemonic process such as a pool worker).

    Parameters
    ----------
    workers : int
        Requested count (>= 1).

    Returns
    -------
    int
    """
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return 1
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(int(workers), os.cpu_count() or 1))


#: This worker process's state (set by :func:`_init_worker` in each forked worker).
_WORKER_STATE: Any = None


def _init_worker(state: Any) -> None:
    """Worker start: the parent's state (inherited through the fork, not pickled); no
    floating-point warnings (a child must not write to a stream whose lock it inherited)."""
    global _WORKER_STATE
    _WORKER_STATE = state
    np.seterr(all="ignore")
    warnings.simplefilter("ignore")


def _worker_round(args: tuple) -> tuple[np.ndarray, ...]:
    evaluate, cls, fields, lo, hi, t0, t1, param = args
    leaves = [cls(a, b, c, d, 0) for a, b, c, d in zip(lo, hi, t0, t1, strict=True)]
    evaluate(_WORKER_STATE, leaves, param)
    return tuple(np.array([getattr(lf, f) for lf in leaves]) for f in fields)


class LeafPool:
    """The leaf evaluation of a round (docs/sound-region.md §10.5), in this process or on
    ``workers`` forked processes.

    ``evaluate(state, leaves, param)`` sets each leaf's ``fields`` from the leaf alone (each row
    of the batched arithmetic is computed on its own), so the result is the same for every
    number of workers; each worker keeps its own copy of ``state`` (a cache, inherited through
    the fork). ``used`` is the number of processes that evaluated rounds (1 until the pool
    starts); ``keys`` the time slabs of every leaf evaluated.

    Parameters
    ----------
    evaluate : callable
        A module-level function ``evaluate(state, leaves, param)``.
    state : object
        Its first argument.
    cls : type
        The leaf class, ``cls(lo, hi, t0, t1, depth)``.
    workers : int
        Requested processes (capped by :func:`usable_workers`).
    param : object
        Its third argument.
    fields : tuple of str
        The leaf attributes ``evaluate`` sets (copied back from the workers).
    """

    def __init__(self, evaluate: Callable[[Any, list, Any], None], state: Any, cls: type,
                 workers: int, param: Any = None, fields: tuple[str, ...] = ("r",)) -> None:
        self.evaluate, self.state, self.cls, self.param = evaluate, state, cls, param
        self.fields = tuple(fields)
        self.workers = usable_workers(workers)
        self.pool: Any = None
        self.used = 1
        self.keys: set[tuple[float, float]] = set()

    def serial(self, leaves: list) -> None:
        """Evaluate ``leaves`` in this process."""
        self.keys.update((lf.t0, lf.t1) for lf in leaves)
        self.evaluate(self.state, leaves, self.param)

    def __call__(self, leaves: list) -> None:
        if self.workers == 1 or len(leaves) < self.workers * MIN_LEAVES_PER_WORKER:
            self.serial(leaves)
            return
        self.keys.update((lf.t0, lf.t1) for lf in leaves)
        if self.pool is None:
            self.pool = ProcessPoolExecutor(self.workers,
                                            mp_context=multiprocessing.get_context("fork"),
                                            initializer=_init_worker, initargs=(self.state,))
            self.used = self.workers
        parts = [list(range(k, len(leaves), self.workers)) for k in range(self.workers)]
        args = [(self.evaluate, self.cls, self.fields,
                 np.array([leaves[i].lo for i in ix]), np.array([leaves[i].hi for i in ix]),
                 [leaves[i].t0 for i in ix], [leaves[i].t1 for i in ix], self.param)
                for ix in parts]
        # a worker that dies raises BrokenProcessPool here (an internal error, never a verdict)
        for ix, values in zip(parts, self.pool.map(_worker_round, args), strict=True):
            for f, col in zip(self.fields, values, strict=True):
                for i, v in zip(ix, col, strict=True):
                    setattr(leaves[i], f, v.item())

    def close(self) -> None:
        """Shut the worker processes down."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None
