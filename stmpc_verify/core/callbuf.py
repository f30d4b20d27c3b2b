"""Low-overhead numeric evaluation of CasADi functions from numpy (the runtime's hot paths).

Calling a :class:`casadi.Function` with numpy arguments converts each argument to a ``DM`` and
the result back (``DM.full`` goes through a Python list of the nonzeros: ~20 us for a state
vector, ~10 ms for a ``6 x 10000`` matrix). :meth:`casadi.Function.buffer` binds preallocated
numpy arrays to the function's inputs and outputs instead and evaluates with no conversion;
the arithmetic is the function's own, so the numbers are bitwise those of an ordinary call
(tests/core/test_callbuf.py).
"""

from __future__ import annotations

import threading
from typing import Any

import casadi as ca
import numpy as np


class BufferedCall:
    """``fn(*args)`` through preallocated buffers; dense inputs, outputs dense or sparse
    (returned dense, structural zeros as ``0.0`` as ``DM.full`` gives them).

    Parameters
    ----------
    fn : casadi.Function
        The function (dense inputs and outputs).
    """

    def __init__(self, fn: ca.Function) -> None:
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"input {i} of {fn.name()} is not dense")
        #: per output: ``None`` (dense, column-major nonzeros) or the (row, col) of each nonzero
        self._nz: list[tuple[np.ndarray, np.ndarray] | None] = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            if sp.is_dense():
                self._nz.append(None)
            else:
                r, c = sp.get_triplet()
                self._nz.append((np.asarray(r, int), np.asarray(c, int)))
        self.fn = fn
        self._fb, self._call = fn.buffer()
        self._in = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._shape_out = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._in):
            self._fb.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._fb.set_res(i, memoryview(a))
        self._lock = threading.Lock()  # one set of buffers per instance

    def __reduce__(self) -> tuple[Any, tuple[ca.Function]]:
        """Pickle the function only; the buffers are rebuilt on load."""
        return (BufferedCall, (self.fn,))

    def __call__(self, *args: Any) -> list[np.ndarray]:
        """Evaluate; each argument in the function's shape (a vector may be 1-D).

        Parameters
        ----------
        *args : array_like
            One per input, read in column-major order (as CasADi stores a matrix).

        Returns
        -------
        list of ndarray
            Each output as a new dense ``(size1, size2)`` array (C-contiguous).
        """
        with self._lock:
            for buf, a in zip(self._in, args, strict=True):
                buf[:] = np.asarray(a, float).ravel(order="F")
            self._call()
            res = []
            for o, s, nz in zip(self._out, self._shape_out, self._nz, strict=True):
                if nz is None:
                    res.append(np.array(o.reshape(s, order="F"), order="C"))  # always a copy
                else:
                    d = np.zeros(s)
                    d[nz] = o
                    res.append(d)
            return res


def lru(cache: dict, name: str, key: Any, make: Any, size: int = 16) -> Any:
    """``cache[name][key]``, built by ``make()`` on a miss; at most ``size`` keys per ``name``
    (least recently used dropped). ``cache`` is a per-problem dict (``Problem._cache``), so
    entries live and die with the problem and are keyed on content, never on identity.

    Parameters
    ----------
    cache : dict
    name : str
    key : hashable
    make : callable
        ``make() -> value``.
    size : int, optional

    Returns
    -------
    object
    """
    store = cache.setdefault(("lru", name), {})
    hit = store.pop(key, None)
    if hit is None:
        hit = make()
    store[key] = hit  # most recent last
    while len(store) > size:
        store.pop(next(iter(store)))
    return hit
