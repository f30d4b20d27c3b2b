"""The solution record of one OCP solve, its warm-start shift and the independent numpy
re-check of every constraint (paper eqs. (7)-(10); docs/math.md §4, §8).

A solution is *used* (by a controller, or as evidence by a certificate check) only when
``success`` is true: the solver reported convergence **and** :func:`violation` found every
constraint satisfied within :data:`FEAS_TOL`.  A warm start is only a guess.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.callbuf import BufferedCall
from stmpc_verify.core.errors import ScenarioError

#: Tolerance of the independent (numpy) feasibility check of a returned solution:
#: dynamics residual (inf-norm, state units), input bounds and constraint (10) (P-norm units).
FEAS_TOL = 1e-6


@dataclass
class OCPSolution:
    """Result of one OCP solve.

    Attributes
    ----------
    success : bool
        Solver converged and the constraints hold in the numpy check (:func:`violation`;
        in soft mode (10) relaxed by the returned slacks).
    status : str
        The solver's own status string (``"fast:<status>>ipopt:<status>"`` after a fallback).
    backend : str
        The backend whose solution this is (``"ipopt"`` after a fallback).
    t0 : float
        Time of the measured state.
    cost : float
        Optimal objective (with the slack penalty in soft mode).
    u : (N, nu) array
        Absolute inputs ``tau = tau_d + u_e``, piecewise constant on the grid.
    x : (N+1, nx) array
        Predicted absolute states at the grid points, ``x[0]`` the measured state.
    slack : float
        Total L1 slack on (10) (0.0 for the hard OCP).
    iterations : int
    solve_time : float
        Wall seconds of the solver call(s) (the fast attempt plus the fallback, if any).
    dt : float
        Grid period (used by :meth:`shifted`).
    slacks : (N,) array
        Per-node slacks ``s_1..s_N`` in P-norm units, by how much (10) is exceeded at each node
        (zeros for the hard OCP).
    lam_g, lam_x : array or None
        Multipliers (NLP ordering), used to warm-start the SQP backends.
    violation : float
        Largest violation found by the numpy check (dynamics, bounds, (10)), >= 0.
    fallback_from : str or None
        The backend that failed before this solution was computed by IPOPT (``"fast"``), or
        ``None`` when no fallback happened.
    """

    success: bool
    status: str
    backend: str
    t0: float
    cost: float
    u: np.ndarray
    x: np.ndarray
    slack: float
    iterations: int
    solve_time: float
    dt: float = 0.0
    slacks: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lam_g: np.ndarray | None = field(default=None, repr=False)
    lam_x: np.ndarray | None = field(default=None, repr=False)
    violation: float = 0.0
    fallback_from: str | None = None
    _stage_g: tuple[int, ...] = field(default=(), repr=False)
    _stage_w: tuple[int, ...] = field(default=(), repr=False)

    def shifted(self, steps: int) -> OCPSolution:
        """Warm-start guess for a solve ``steps`` grid points later.

        States, inputs, slacks and multipliers are shifted by ``steps`` nodes; the freed tail
        repeats the last input and state (a guess only: the next solve re-optimises it).

        Parameters
        ----------
        steps : int
            Grid points to shift by, ``0 <= steps <= N``.

        Returns
        -------
        OCPSolution
            The shifted guess.

        Raises
        ------
        ScenarioError
            If ``steps`` is negative or larger than the horizon ``N``.
        """
        N = self.u.shape[0]
        if not 0 <= int(steps) <= N or int(steps) != steps:
            raise ScenarioError("steps", f"must be an integer in [0, N = {N}], got {steps!r}")
        k = int(steps)
        if k == 0:
            return replace(self)
        u = np.vstack([self.u[k:], np.repeat(self.u[-1:], k, axis=0)])
        x = np.vstack([self.x[k:], np.repeat(self.x[-1:], k, axis=0)])
        s = np.concatenate([self.slacks[k:], np.repeat(self.slacks[-1:], k)]) \
            if self.slacks.size else self.slacks
        lam_g = _shift_stages(self.lam_g, self._stage_g, k) if self._stage_g else None
        lam_x = _shift_stages(self.lam_x, self._stage_w, k) if self._stage_w else None
        return replace(self, t0=self.t0 + k * self.dt, u=u, x=x, slacks=s, lam_g=lam_g,
                       lam_x=lam_x)


def _shift_stages(v: np.ndarray | None, sizes: tuple[int, ...], k: int) -> np.ndarray | None:
    """Shift a stage-structured vector (``sizes`` per stage) by ``k`` stages.

    Stages of equal size are shifted into each other; a stage whose source has another size
    keeps its own values."""
    if v is None:
        return None
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    out = v.copy()
    for j in range(len(sizes)):
        src = min(j + k, len(sizes) - 1)
        if sizes[src] == sizes[j]:
            out[offs[j]:offs[j + 1]] = v[offs[src]:offs[src + 1]]
    return out


def violation(problem: Any, design: Any, X: np.ndarray, U: np.ndarray, S: np.ndarray,
              x: np.ndarray, xd: np.ndarray, bound10: np.ndarray, soft: bool,
              maps: CheckMaps | None = None) -> float:
    """Largest violation of the OCP's constraints by ``(X, U, S)``, checked in numpy.

    Initial state, dynamics (``problem.step`` with ``w = 0``, paper eq. (7)), input bounds
    (eq. (9)) and constraint (10) (``||T(x_d) x_e||_P`` with the design's ``P`` and frame,
    against ``bound10``, with the slacks ``S`` in soft mode); docs/math.md §4.  The dynamics
    of the ``N`` intervals are one call of ``problem.step`` mapped over the horizon and the
    frame errors one call of ``ErrorFrame.apply_rows`` (the same functions, column-wise;
    :class:`CheckMaps`).

    Parameters
    ----------
    problem : Problem
    design : Design
    X : (N+1, nx) array
    U : (N, nu) array
    S : (N,) array
        Per-node slacks in P-norm units (ignored unless ``soft``).
    x : (nx,) array
        Measured state.
    xd : (nx, N+1) array
        Reference window.
    bound10 : (N,) array
        Right-hand side of (10) at ``j = 1..N``.
    soft : bool
    maps : CheckMaps, optional
        The mapped functions (built here if not given).

    Returns
    -------
    float
        ``max(0, largest violation)``, ``inf`` if any residual is not finite.
    """
    N = U.shape[0]
    model = problem.model
    maps = maps or CheckMaps(problem, design.frame, N)
    E = np.asarray(problem.errors.error(X[1:].T, xd[:, 1:]), float)  # (nx, N), angles wrapped
    gap, E = maps(X, U, E, xd)
    v = [float(np.abs(X[0] - x).max()), float(np.abs(gap).max()),
         float(np.max(U - model.u_ub[None, :], initial=0.0)),
         float(np.max(model.u_lb[None, :] - U, initial=0.0))]
    q = np.einsum("ij,ik,kj->j", E, np.asarray(design.P, float), E)
    nrm = np.sqrt(np.maximum(q, 0.0))
    allowed = bound10 + (np.maximum(S, 0.0) if soft else 0.0)
    v.append(float(np.max(nrm - allowed, initial=-np.inf)))
    if soft:
        v.append(float(np.max(-S, initial=0.0)))
    return float(max(max(v), 0.0)) if np.all(np.isfinite(v)) else float("inf")


class CheckMaps:
    """``problem.step`` over the ``N`` intervals and the design's frame map
    (:meth:`stmpc_verify.core.error.ErrorFrame.apply_sx`) at the ``N`` nodes of a horizon, in one
    CasADi call, for :func:`violation` (owned by the OCP that uses it).

    Parameters
    ----------
    problem : Problem
    frame : {"inertial", "reference"}
    N : int
    """

    def __init__(self, problem: Any, frame: str, N: int) -> None:
        model = problem.model
        nx, nu, nw, N = model.nx, model.nu, model.nw, int(N)
        X = ca.MX.sym("X", nx, N + 1)
        U = ca.MX.sym("U", nu, N)
        E = ca.MX.sym("E", nx, N)
        XD = ca.MX.sym("XD", nx, N + 1)
        gap = X[:, 1:] - problem.step.map(N)(X[:, :-1], U, ca.DM.zeros(nw, N))
        xe = ca.SX.sym("x_e", nx)
        xs = ca.SX.sym("x_d", nx)
        fr = ca.Function("frame", [xe, xs], [problem.frame(frame).apply_sx(xe, xs)])
        ef = fr.map(N)(E, XD[:, 1:])
        z = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(E), ca.vec(XD))
        self._fn = ca.Function("ocp_check", [z], [ca.horzcat(gap, ef)])
        self._call = BufferedCall(self._fn)  # no DM conversion (bitwise the same numbers)
        self._N, self._nx = N, nx

    def __call__(self, X: np.ndarray, U: np.ndarray, E: np.ndarray, xd: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Dynamics gaps ``x_{j+1} - step(x_j, u_j, 0)`` and frame errors ``T(x_d) x_e``,
        both ``(nx, N)``."""
        z = np.concatenate([X.ravel(), U.ravel(), E.ravel(order="F"), xd.ravel(order="F")])
        out = self._call(z)[0]
        return out[:, :self._N], out[:, self._N:]
