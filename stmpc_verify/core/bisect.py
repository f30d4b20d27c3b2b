"""Geometric bisection on a monotone predicate, shared by the ``eta_max`` search of the
certificate and the ``eta_falsified`` search of the falsifier."""

from __future__ import annotations

import math
from collections.abc import Callable


def geometric_bisect(ok: Callable[[float], bool], lo: float, hi: float, iters: int,
                     rtol: float | None = None) -> tuple[float, float]:
    """Shrink ``[lo, hi]`` around the switch of ``ok`` by bisection in ``log``.

    Parameters
    ----------
    ok : callable
        Monotone predicate, true at ``lo`` and false at ``hi`` (the caller checked both).
    lo, hi : float
        Positive bracket, ``lo < hi``.
    iters : int
        Most bisection steps.
    rtol : float, optional
        Stop once ``hi / lo < 1 + rtol``.

    Returns
    -------
    (float, float)
        The final bracket: ``ok(lo)`` holds and ``ok(hi)`` does not.
    """
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if rtol is not None and hi / lo < 1 + rtol:
            break
    return lo, hi
