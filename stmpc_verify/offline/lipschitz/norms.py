"""Matrix norms behind the three constants (docs/math.md §5): ``l_2``, ``L_P`` and ``mu_P``.

With ``W = P^{1/2}`` (so ``||x||_P = ||W x||_2``):

* ``l2(A) = ||A||_2``;
* ``LP(A) = ||W A W^{-1}||_2`` (induced ``P``-norm; ``LP <= l2 sqrt(lmax(P)/lmin(P))``);
* ``mu(A) = lambda_max((M + M^T)/2)``, ``M = W A W^{-1}`` (the ``P``-log-norm, one-sided
  Lipschitz constant).

For an interval matrix ``A in [A_c - A_r, A_c + A_r]`` (mid-radius form), with
``M_c = W A_c W^-1``, ``M_r = |W| A_r |W^-1|`` (so ``|W A W^-1 - M_c| <= M_r`` entrywise) and
``S_c, S_r`` their symmetric parts, each bound is the smaller of two valid ones::

    l2 <= min(||A_c|| + ||A_r||,  || |A_c| + A_r ||)
    LP <= min(||M_c|| + ||M_r||,  || |M_c| + M_r ||)
    mu <= min(lambda_max(S_c) + ||S_r||,  || |S_c| + S_r ||,  LP)

(``||B||_2 <= || |B| ||_2 <= ||C||_2`` for ``|B| <= C`` entrywise, Weyl's inequality for the
symmetric part, and ``mu(M) <= ||M||``).  They are evaluated in floating point; the rounding
of the 6x6 products, SVD and eigenvalue routines (backward errors of order
``n eps ||.||_F``, about ``1e-15`` relative) is covered by adding :data:`ROUNDING_MARGIN`
``* (||M_c||_F + ||M_r||_F)``, and the factor ``W`` (computed, not exact) by
:attr:`Weighting.inflation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.scenario import matrix

#: Relative margin covering floating-point rounding in the norm bounds (see module docstring).
ROUNDING_MARGIN = 1e-9

QUANTITIES = ("l2", "LP", "mu")


@dataclass(frozen=True, eq=False)
class Weighting:
    """``W = P^{1/2}``, ``W^{-1}``, their absolute values and the factor residual ``rho``."""

    P: np.ndarray
    W: np.ndarray
    Winv: np.ndarray
    absW: np.ndarray
    absWinv: np.ndarray
    rho: float

    @property
    def inflation(self) -> float:
        """``c`` with ``L_P <= c L_{P'}``, ``P' = W^T W`` the computed factor's matrix:
        ``|z^T (P' - P) z| <= rho z^T P z`` gives norm equivalence with ratio
        ``sqrt((1 + rho) / (1 - rho))``."""
        return float(np.sqrt((1 + self.rho) / (1 - self.rho)))

    @property
    def cond(self) -> float:
        """An upper bound of ``||W||_2 ||W^-1||_2`` (the computed norms times ``1 + 1e-9``)."""
        return float(np.linalg.norm(self.W, 2) * np.linalg.norm(self.Winv, 2) * (1 + 1e-9))


def weighting(P: np.ndarray, nx: int) -> Weighting:
    """Symmetric square root of ``P`` (checked: symmetric positive definite, shape ``nx``).

    Raises
    ------
    ScenarioError
        ``"P"`` for a wrong shape, asymmetry, a matrix that is not positive definite, or one
        too ill-conditioned for the factor to be trusted.
    """
    P = matrix(np.asarray(P, float).tolist(), nx, "P")
    lam, V = np.linalg.eigh(P)
    W = (V * np.sqrt(lam)) @ V.T
    W = 0.5 * (W + W.T)
    Winv = (V / np.sqrt(lam)) @ V.T
    Winv = 0.5 * (Winv + Winv.T)
    rho = float(np.linalg.norm(W.T @ W - P, 2) / lam.min())
    rho = rho * (1 + 1e-6) + 1e-15  # the residual itself is rounded
    inv_res = float(np.linalg.norm(W @ Winv - np.eye(nx), 2))
    if rho >= 1e-6 or inv_res >= 1e-10:
        raise ScenarioError("P", "too ill-conditioned to factor reliably (factor residual "
                            f"{rho:.2e} of lambda_min, inverse residual {inv_res:.2e})")
    return Weighting(P=P, W=W, Winv=Winv, absW=np.abs(W), absWinv=np.abs(Winv), rho=rho)


def point_values(A: np.ndarray, wt: Weighting) -> dict[str, np.ndarray]:
    """``l2``, ``LP``, ``mu`` at each matrix of a stack ``A`` (``(n, nx, nx)``)."""
    A = np.asarray(A, float)
    M = wt.W @ A @ wt.Winv
    S = 0.5 * (M + np.swapaxes(M, 1, 2))
    return {"l2": np.linalg.norm(A, 2, axis=(1, 2)),
            "LP": np.linalg.norm(M, 2, axis=(1, 2)),
            "mu": np.linalg.eigvalsh(S)[:, -1]}


def spectral_norm(X: np.ndarray) -> np.ndarray:
    """``||X||_2`` of each matrix of a stack as ``sqrt(lambda_max(X^T X))`` (cheaper than an
    SVD; the largest eigenvalue of the Gram matrix is computed to a few ulp of ``||X||^2``, far
    inside :data:`ROUNDING_MARGIN`)."""
    G = np.swapaxes(X, -1, -2) @ X
    lam = np.linalg.eigvalsh(0.5 * (G + np.swapaxes(G, -1, -2)))[..., -1]
    return np.sqrt(np.maximum(lam, 0.0))


def interval_bounds(lo: np.ndarray, hi: np.ndarray, wt: Weighting) -> dict[str, np.ndarray]:
    """Upper bounds of ``l2``, ``LP``, ``mu`` over interval matrices ``[lo, hi]`` (stacks
    ``(n, nx, nx)``); ``inf`` where an entry is unbounded."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    finite = np.all(np.isfinite(lo) & np.isfinite(hi), axis=(1, 2))
    lo = np.where(np.isfinite(lo), lo, 0.0)
    hi = np.where(np.isfinite(hi), hi, 0.0)
    Ac = 0.5 * (lo + hi)
    Ar = np.maximum(hi - Ac, Ac - lo)
    Ar = np.maximum(Ar, 0.0) * (1 + 1e-15)
    Mc = wt.W @ Ac @ wt.Winv
    Mr = wt.absW @ Ar @ wt.absWinv
    Sc = 0.5 * (Mc + np.swapaxes(Mc, 1, 2))
    Sr = 0.5 * (Mr + np.swapaxes(Mr, 1, 2))
    fro = lambda X: np.sqrt(np.sum(X * X, axis=(1, 2)))  # noqa: E731
    m_a = ROUNDING_MARGIN * (fro(Ac) + fro(Ar))
    m_m = ROUNDING_MARGIN * (fro(Mc) + fro(Mr))
    nrm = spectral_norm
    # mid-radius and magnitude bounds; both valid, the smaller is kept
    l2 = np.minimum(nrm(Ac) + nrm(Ar), nrm(np.abs(Ac) + Ar)) + m_a
    LPp = np.minimum(nrm(Mc) + nrm(Mr), nrm(np.abs(Mc) + Mr)) + m_m  # in the P' = W^T W norm
    mup = np.minimum(np.linalg.eigvalsh(Sc)[:, -1] + nrm(Sr), nrm(np.abs(Sc) + Sr))
    mup = np.minimum(mup, LPp) + m_m  # mu <= ||M||
    LP = LPp * wt.inflation
    # mu_P(A) = max_z z^T P A z / z^T P z; with P' = P + E, ||E|| <= rho lambda_min(P):
    # mu_P <= mu_P' (1 +- rho) + rho ||A||_2, bounded by |mu_P'| rho + rho l2.
    mu = mup + wt.rho * (np.abs(mup) + l2)
    inf = np.full(lo.shape[0], np.inf)
    return {"l2": np.where(finite, l2, inf), "LP": np.where(finite, LP, inf),
            "mu": np.where(finite, mu, inf)}

