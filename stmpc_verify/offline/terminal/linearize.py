"""Linearisation of the error dynamics along the reference (docs/math.md §3, 5.4).

For ``frame = "reference"`` the Jacobians include the frame-rotation term:
``A = T A_x T^T + Tdot T^T``, ``B = T B_x`` (``A_x``, ``B_x`` the inertial Jacobians at
``x_e = 0``, ``u_e = 0`` along ``x_d(t)``, ``u_d(t)``).
"""

from __future__ import annotations

import numpy as np

from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.terminal.system import TerminalSystem, terminal_system


def linearize_system(system: TerminalSystem, t: float,
                     e: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B) = (dF/de, dF/du)`` at error ``e`` (default 0), ``u_e = 0`` and time ``t``."""
    e0 = np.zeros(system.nx) if e is None else np.asarray(e, float)
    A, B = system.jacobians(e0, np.zeros(system.nu), float(t))
    return np.array(A), np.array(B)


def linearize_error(problem: Problem, t: float,
                    frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Linearised error dynamics ``de/dt = A e + B u_e`` at the reference point ``t``.

    Parameters
    ----------
    problem : Problem
    t : float
        Time on the reference.
    frame : {"inertial", "reference"}, optional
        Default: ``terminal.frame`` of the scenario.

    Returns
    -------
    A : (nx, nx) array
    B : (nx, nu) array
    """
    return linearize_system(terminal_system(problem, frame), t)


def linearizations(system: TerminalSystem, ts: np.ndarray,
                   points: list[np.ndarray] | None = None
                   ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Linearisations ``A_i, B_i`` and weights ``Q_e(t_i)`` at the times ``ts`` and, when
    ``points`` is given, at each error state in ``points`` at each time (box vertices)."""
    As, Bs, Qs = [], [], []
    pts = [None] if points is None else [None, *points]
    for t in np.atleast_1d(ts):
        Qt = system.Q_at(float(t))
        for p in pts:
            A, B = linearize_system(system, float(t), p)
            As.append(A)
            Bs.append(B)
            Qs.append(Qt)
    return As, Bs, Qs
