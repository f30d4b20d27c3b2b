"""Interval enclosures of a CasADi ``SX`` function: the one evaluator API of the sound levels
(docs/sound-region.md §6.1). :class:`Enclosure` evaluates many boxes per call, :func:`enclose`
one box. Both use the numpy engine (:mod:`.interval_np`); the mpmath engine
(:mod:`.interval_mp`) is the reference that the tests hold it against, selected only by
``Enclosure(f, "mpmath")`` (no scenario field reaches it)."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound.errors import IntervalDomainError
from stmpc_verify.offline.sound.interval_np import NumpyIntervalProgram, compile_numpy


class Enclosure:
    """Batched interval enclosures of an ``SX`` function (docs/sound-region.md §6.1).

    ``backend = "numpy"`` evaluates all boxes at once with
    :class:`stmpc_verify.offline.sound.interval_np.NumpyIntervalProgram`; ``"mpmath"`` is the
    reference, :class:`stmpc_verify.offline.sound.interval_mp.IntervalProgram` box by box. A box on
    which an operation leaves its domain is *failed*: its enclosure is ``[-inf, inf]`` and it is
    marked discontinuous, so it can never prove anything.
    """

    def __init__(self, f: ca.Function, backend: str = "numpy") -> None:
        if backend not in ("numpy", "mpmath"):
            raise ValueError(f"backend must be 'numpy' or 'mpmath', got {backend!r}")
        self.f, self.backend = f, backend
        self._np = NumpyIntervalProgram(f) if backend == "numpy" else None
        self._mp = None
        if backend == "mpmath":   # the reference (tests); imported only when asked for
            from stmpc_verify.offline.sound.interval_mp import compile_interval

            self._mp = compile_interval(f)

    def __call__(self, lo: list[np.ndarray], hi: list[np.ndarray]
                 ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], np.ndarray]:
        """Per output ``(L, U)`` of shape ``(n, rows, cols)``, per output the continuity flags,
        and the failed boxes, for ``n`` boxes (``lo[i]``, ``hi[i]`` of shape ``(n, numel)``)."""
        lo = [np.atleast_2d(np.asarray(a, float)) for a in lo]
        hi = [np.atleast_2d(np.asarray(b, float)) for b in hi]
        if self._np is not None:
            outs, cont, failed = self._np.evaluate(lo, hi)
        else:
            outs, cont, failed = self._mpmath(lo, hi)
        outs = [(L.copy(), U.copy()) for L, U in outs]
        for L, U in outs:
            bad = np.isnan(L) | np.isnan(U)
            failed = failed | bad.reshape(bad.shape[0], -1).any(axis=1)
        for (L, U), c in zip(outs, cont, strict=True):
            L[failed], U[failed], c[failed] = -np.inf, np.inf, False
        return outs, cont, failed

    def _mpmath(self, lo: list[np.ndarray], hi: list[np.ndarray]) -> tuple:
        n = lo[0].shape[0]
        mp = self._mp
        outs = [(np.full((n, r, c), np.nan), np.full((n, r, c), np.nan)) for r, c in
                mp.out_shapes]
        cont = [np.zeros((n, r, c), bool) for r, c in mp.out_shapes]
        failed = np.zeros(n, bool)
        for b in range(n):
            try:
                res, cb = mp.enclose_with_continuity([a[b] for a in lo], [a[b] for a in hi])
            except IntervalDomainError:
                failed[b] = True
                continue
            for i, ((L, U), c) in enumerate(zip(res, cb, strict=True)):
                outs[i][0][b], outs[i][1][b], cont[i][b] = L, U, c
        return outs, cont, failed

    def single(self, lo: list[np.ndarray], hi: list[np.ndarray]
               ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The enclosure of one box, shaped like each output (``inf`` where it failed)."""
        outs, _, _ = self([np.ravel(a)[None, :] for a in lo], [np.ravel(b)[None, :] for b in hi])
        return [(L[0], U[0]) for L, U in outs]


def as_enclosure(prog: Any) -> Enclosure:
    if isinstance(prog, Enclosure):
        return prog
    from stmpc_verify.offline.sound.interval_mp import IntervalProgram

    if isinstance(prog, IntervalProgram):
        return Enclosure(prog.f, "mpmath")
    return Enclosure(prog)


def enclose(f: ca.Function, lo: list[np.ndarray], hi: list[np.ndarray]
            ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Sound enclosure of every output of ``f`` over one box, by the numpy engine (the
    production evaluator; :func:`stmpc_verify.offline.sound.interval_mp.interval_eval` is its
    mpmath reference with the same contract).

    Parameters
    ----------
    f : casadi.Function
        ``SX`` function (compiled once per function object).
    lo, hi : list of numpy.ndarray
        Lower / upper bounds of each input (read column-major, as CasADi does).

    Returns
    -------
    list of (numpy.ndarray, numpy.ndarray)
        ``(L, U)`` per output, with the output's shape; ``L <= f(x) <= U`` on the box.

    Raises
    ------
    UnsupportedOperationError
        The function uses an operation without a sound rule.
    IntervalDomainError
        The box leaves an operation's domain.
    ValueError
        A bound is NaN or ``lo > hi``.
    """
    los = [np.ravel(np.asarray(a, float), order="F")[None, :] for a in lo]
    his = [np.ravel(np.asarray(b, float), order="F")[None, :] for b in hi]
    for a, b in zip(los, his, strict=True):
        if np.isnan(a).any() or np.isnan(b).any() or (a > b).any():
            raise ValueError("interval bounds must be numbers with lo <= hi")
    outs, _, failed = compile_numpy(f).evaluate(los, his)
    if failed[0] or any(np.isnan(L[0]).any() or np.isnan(U[0]).any() for L, U in outs):
        raise IntervalDomainError(f"the box leaves an operation's domain in {f.name()!r}")
    return [(L[0], U[0]) for L, U in outs]
