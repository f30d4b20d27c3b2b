"""Batched interval enclosures of a CasADi ``SX`` function: the one evaluator API of the
sound levels (docs/sound-region.md §6.1). The numpy engine (:mod:`.interval_np`) evaluates
many boxes per call; the mpmath engine (:mod:`.interval_mp`) is the reference, box by box."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.offline.sound import interval_mp as interval
from stmpc_verify.offline.sound.interval_np import NumpyIntervalProgram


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
        self._mp = interval.compile_interval(f) if backend == "mpmath" else None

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
            except interval.IntervalDomainError:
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
    if isinstance(prog, interval.IntervalProgram):
        return Enclosure(prog.f, "mpmath")
    return Enclosure(prog)
