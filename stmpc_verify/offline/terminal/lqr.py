"""LQR terminal ingredients (docs/math.md §5.4, 6; issue 3 item 1): python-control's ``lqr``.

* :func:`lqr_gain`: ``K, P`` of one linearisation (``kappa = -K e``, ``P`` the Riccati
  solution, so ``(A - B K)^T P + P (A - B K) + Q + K^T R K = 0``).
* :func:`lqr_single`: one gain for the whole reference, computed on the *average*
  linearisation over the reference samples (a representative point that does not favour any
  part of the path; the region evidence then checks it at every time).
* :func:`lqr_schedule`: the gain schedule ``t_i -> (K_i, P_i)`` along the reference.
* :func:`chen_allgower_P`: the terminal weight of Chen & Allgoewer (Automatica 34(10), 1998,
  Lemma 1): ``(A_K + k I)^T P + P (A_K + k I) = -(Q + K^T R K)``.
"""

from __future__ import annotations

import control
import numpy as np

from stmpc_verify.core.errors import SolverError
from stmpc_verify.offline.terminal.linearize import linearizations
from stmpc_verify.offline.terminal.system import TerminalSystem


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray,
             R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time LQR by :func:`control.lqr`.

    Returns
    -------
    K : (nu, nx) array
        Gain of ``u = -K x``.
    P : (nx, nx) array
        Stabilising solution of the algebraic Riccati equation.

    Raises
    ------
    SolverError
        When python-control finds no stabilising solution (``(A, B)`` not stabilisable,
        ``(A, Q)`` with unobservable modes on the imaginary axis, ...).
    """
    Q = np.asarray(Q, float)
    R = np.atleast_2d(np.asarray(R, float))
    Q, R = 0.5 * (Q + Q.T), 0.5 * (R + R.T)   # frame-rotated weights carry round-off asymmetry
    try:
        K, P, _ = control.lqr(np.asarray(A, float), np.asarray(B, float), Q, R)
    except Exception as exc:  # python-control raises ValueError/ControlArgument/LinAlgError
        raise SolverError("control.lqr", type(exc).__name__, str(exc)) from exc
    K, P = np.asarray(K, float), np.asarray(P, float)
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)) or np.linalg.eigvalsh(P).min() <= 0:
        raise SolverError("control.lqr", "not-positive-definite",
                          "the Riccati solution is not positive definite")
    return K, P


def lqr_single(system: TerminalSystem, n_samples: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """One LQR gain for the whole reference, on the average linearisation.

    ``A_bar, B_bar, Q_bar`` are the means of ``A(t_i), B(t_i), Q_e(t_i)`` over ``n_samples``
    equally spaced reference times; ``(K, P) = lqr(A_bar, B_bar, Q_bar, R)``.
    """
    ts = system.times(n_samples)
    As, Bs, Qs = linearizations(system, ts)
    A, B, Q = np.mean(As, axis=0), np.mean(Bs, axis=0), np.mean(Qs, axis=0)
    K, P = lqr_gain(A, B, 0.5 * (Q + Q.T), system.R)
    return K, P, {"point": "average linearisation", "samples": int(ts.size)}


def lqr_schedule(system: TerminalSystem, n_samples: int) -> dict:
    """Gain schedule along the reference: ``K_i, P_i = lqr(A(t_i), B(t_i), Q_e(t_i), R)``.

    Returns
    -------
    dict
        ``t`` (times), ``K`` (list of gains), ``P`` (list of Riccati solutions).
    """
    ts = system.times(n_samples)
    As, Bs, Qs = linearizations(system, ts)
    Ks, Ps = [], []
    for A, B, Q in zip(As, Bs, Qs, strict=True):
        K, P = lqr_gain(A, B, 0.5 * (Q + Q.T), system.R)
        Ks.append(K)
        Ps.append(P)
    return {"t": ts, "K": Ks, "P": Ps}


def chen_allgower_P(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                    kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain and the Chen-Allgoewer terminal weight (Automatica 1998, Lemma 1).

    ``K`` is the LQR gain, ``A_K = A - B K``; ``P`` solves the Lyapunov equation
    ``(A_K + kappa I)^T P + P (A_K + kappa I) = -(Q + K^T R K)``, which needs
    ``kappa < -max Re lambda(A_K)``.
    """
    K, _ = lqr_gain(A, B, Q, R)
    AK = np.asarray(A, float) - np.asarray(B, float) @ K
    shift = float(np.max(np.linalg.eigvals(AK).real))
    if not kappa < -shift:
        raise SolverError("control.lyap", "kappa-too-large",
                          f"kappa = {kappa} must be < -max Re lambda(A_K) = {-shift:.6g}")
    Acl = AK + kappa * np.eye(AK.shape[0])
    Qs = np.asarray(Q, float) + K.T @ np.atleast_2d(R) @ K
    # control.lyap(A, Q) solves A X + X A^T + Q = 0; pass A = Acl^T.
    P = np.asarray(control.lyap(Acl.T, Qs), float)
    return K, 0.5 * (P + P.T)
