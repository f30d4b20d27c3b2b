"""The per-step closed-loop log and its file format.

One row per plant step ``j = 0..n`` at ``t_j = j h`` (``h = simulation.plant_step``). Row ``j``
holds the state *at* ``t_j`` and what happens *on* ``[t_j, t_j + h)``.

Files written by :meth:`SimLog.save` into a folder:

``log.npz``
    ``numpy.load(path)`` (no pickles: every array is numeric, boolean or fixed-width unicode).
    Arrays (``n + 1`` rows each):

    =================  ============  ==========================================================
    key                shape         meaning
    =================  ============  ==========================================================
    ``t``              (n+1,)        time (s)
    ``x``              (n+1, nx)     plant state ``x(t_j)``
    ``x_d``            (n+1, nx)     reference state ``x_d(t_j)``
    ``x_e``            (n+1, nx)     tracking error ``x - x_d`` (heading wrapped)
    ``u``              (n+1, nu)     input applied on ``[t_j, t_j + h)`` (last row NaN)
    ``u_d``            (n+1, nu)     feed-forward ``tau_d(t_j)``
    ``w``              (n+1, nw)     physical disturbance held on ``[t_j, t_j + h)``
    ``V``              (n+1,)        ``||x_e||_P^2`` (design ``P``, design frame)
    ``trigger``        (n+1,) bool   an OCP was solved at ``t_j`` (from the measured state;
                                     ``tube``: from its nominal state)
    ``sample``         (n+1,) bool   the state was measured / transmitted at ``t_j``
    ``mode``           (n+1,) int8   on ``[t_j, t_j + h)``: 0 OCP input, 1 terminal law
                                     (dual mode), 2 fallback after a failed solve
    ``e_sample``       (n+1,)        ``||x - x_hat||_P`` measured at ``stmpc`` samples, NaN
                                     elsewhere
    ``solver_status``  (n+1,) str    solver status at triggers (``"hard:..|soft:.."`` when
                                     the soft OCP was tried), ``""`` elsewhere
    ``solve_time``     (n+1,)        wall seconds of the solve(s) at ``t_j`` (NaN elsewhere);
                                     the *only* column that differs between identical runs
    ``iterations``     (n+1,) int    solver iterations (hard + soft), -1 elsewhere
    ``slack``          (n+1,)        total L1 slack of the soft OCP (0 hard, NaN no solve)
    ``soft``           (n+1,) bool   the soft OCP supplied the input sequence
    ``failed``         (n+1,) bool   no usable solution at this trigger (counted failure)
    ``meta``           ()  str       JSON: names of states / inputs / disturbances, controller
    =================  ============  ==========================================================

``log.csv``
    The same data, one column per scalar (``x_<state>``, ``x_d_<state>``, ``x_e_<state>``,
    ``u_<input>``, ``u_d_<input>``, ``w_<disturbance>``, then the scalar columns above), for
    ``pandas.read_csv(path)``.

Use :func:`load_log` to read either back into a :class:`SimLog`.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stmpc_verify.core.io import atomic_write_text, atomic_write_with

MODE_OCP, MODE_TERMINAL, MODE_FALLBACK = 0, 1, 2
MODE_NAMES = {MODE_OCP: "ocp", MODE_TERMINAL: "terminal", MODE_FALLBACK: "fallback"}

_VECTORS = ("x", "x_d", "x_e", "u", "u_d", "w")
_SCALARS = ("V", "trigger", "sample", "mode", "e_sample", "solver_status", "solve_time",
            "iterations", "slack", "soft", "failed")
#: Columns compared by :meth:`SimLog.equal_except_timing` (all but wall-clock time).
DETERMINISTIC = ("t",) + _VECTORS + tuple(s for s in _SCALARS if s != "solve_time")


@dataclass
class SimLog:
    """Per-plant-step closed-loop log (see the module docstring for every field)."""

    t: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    x_e: np.ndarray
    u: np.ndarray
    u_d: np.ndarray
    w: np.ndarray
    V: np.ndarray
    trigger: np.ndarray
    sample: np.ndarray
    mode: np.ndarray
    e_sample: np.ndarray
    solver_status: np.ndarray
    solve_time: np.ndarray
    iterations: np.ndarray
    slack: np.ndarray
    soft: np.ndarray
    failed: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def empty(cls, n_steps: int, nx: int, nu: int, nw: int, meta: dict[str, Any]) -> SimLog:
        """Allocate a log for ``n_steps`` plant steps (``n_steps + 1`` rows)."""
        m = n_steps + 1
        nan = np.nan
        return cls(t=np.zeros(m), x=np.full((m, nx), nan), x_d=np.full((m, nx), nan),
                   x_e=np.full((m, nx), nan), u=np.full((m, nu), nan),
                   u_d=np.full((m, nu), nan), w=np.full((m, nw), nan), V=np.full(m, nan),
                   trigger=np.zeros(m, bool), sample=np.zeros(m, bool),
                   mode=np.zeros(m, np.int8), e_sample=np.full(m, nan),
                   solver_status=np.full(m, "", dtype="<U160"), solve_time=np.full(m, nan),
                   iterations=np.full(m, -1, np.int64), slack=np.full(m, nan),
                   soft=np.zeros(m, bool), failed=np.zeros(m, bool), meta=dict(meta))

    # -- derived ----------------------------------------------------------------------------
    @property
    def trigger_times(self) -> np.ndarray:
        return self.t[self.trigger]

    @property
    def sample_times(self) -> np.ndarray:
        return self.t[self.sample]

    def position_error(self) -> np.ndarray:
        """Euclidean position error ``sqrt(x_e[0]^2 + x_e[1]^2)`` per row (the first two
        states are the planar position for every built-in path-following model)."""
        return np.hypot(self.x_e[:, 0], self.x_e[:, 1])

    def equal_except_timing(self, other: SimLog) -> bool:
        """Bitwise equality of every deterministic column (all but ``solve_time``)."""
        for k in DETERMINISTIC:
            a, b = getattr(self, k), getattr(other, k)
            if a.shape != b.shape or not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                return False
        return True

    # -- files ------------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        d = {k: getattr(self, k) for k in ("t",) + _VECTORS + _SCALARS}
        d["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        return d

    def csv_text(self) -> str:
        """The log as CSV text (header line of column names)."""
        names = self.meta.get("names", {})
        cols: list[str] = ["t"]
        data: list[np.ndarray] = [self.t]
        for key, group in (("x", "state"), ("x_d", "state"), ("x_e", "state"), ("u", "input"),
                           ("u_d", "input"), ("w", "disturbance")):
            arr = getattr(self, key)
            labels = names.get(group) or [str(i) for i in range(arr.shape[1])]
            for i in range(arr.shape[1]):
                cols.append(f"{key}_{labels[i]}")
                data.append(arr[:, i])
        buf = io.StringIO()
        buf.write(",".join(cols + list(_SCALARS)) + "\n")
        num = np.column_stack(data)
        for j in range(self.t.size):
            row = [repr(float(v)) for v in num[j]]
            row += [repr(float(self.V[j])), str(int(self.trigger[j])), str(int(self.sample[j])),
                    str(int(self.mode[j])), repr(float(self.e_sample[j])),
                    _csv_str(str(self.solver_status[j])), repr(float(self.solve_time[j])),
                    str(int(self.iterations[j])), repr(float(self.slack[j])),
                    str(int(self.soft[j])), str(int(self.failed[j]))]
            buf.write(",".join(row) + "\n")
        return buf.getvalue()

    def save(self, folder: str | Path) -> dict[str, Path]:
        """Write ``log.npz`` and ``log.csv`` into ``folder`` (atomically)."""
        folder = Path(folder)
        arrays = self.arrays()
        npz = atomic_write_with(folder / "log.npz",
                                lambda p: _savez(p, arrays))
        csv = atomic_write_text(folder / "log.csv", self.csv_text())
        return {"npz": npz, "csv": csv}


def _savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _csv_str(s: str) -> str:
    return '"' + s.replace('"', "'") + '"' if ("," in s or '"' in s) else s


def load_log(path: str | Path) -> SimLog:
    """Read a log written by :meth:`SimLog.save` (a folder, or the ``log.npz`` file)."""
    path = Path(path)
    if path.is_dir():
        path = path / "log.npz"
    with np.load(path, allow_pickle=False) as z:
        kw = {k: z[k] for k in ("t",) + _VECTORS + _SCALARS}
        meta = json.loads(str(z["meta"]))
    return SimLog(**kw, meta=meta)
