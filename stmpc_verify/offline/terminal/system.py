"""The error system the terminal engines work on (docs/math.md §3, 5.4).

Every engine of :mod:`stmpc_verify.offline.terminal` (linearisation, LQR, SDP, region evidence) acts
on a :class:`TerminalSystem`: the nominal error dynamics ``de/dt = F(e, u_e, t)`` *in the design
frame*, the frame-expressed state weight ``Q_e(t)``, the input weight ``R``, the feed-forward
``u_d(t)`` and the input bounds. It is built from a :class:`~stmpc_verify.core.problem.Problem` by
:func:`terminal_system`, or directly from CasADi functions (the analytic-oracle tests build the
Chen-Allgoewer example this way).

Frames (docs/math.md §3):

* ``"inertial"``: ``e = x_e`` and ``F = f_e(x_e, u_e, 0; x_d(t), u_d(t))``, ``Q_e = Q``.
* ``"reference"``: ``e = T(x_d(t)) x_e`` with ``T`` orthogonal, so
  ``de/dt = Tdot T^T e + T f_e(T^T e, u_e, 0; t)`` and ``||x_e||_Q^2 = e^T (T Q T^T) e``.
  ``Tdot = dT/dt`` is taken by CasADi AD through ``model.frame_map`` and the reference.

The reference heading enters through the CasADi reference function, whose heading is *not*
unwrapped; this is exact for models in which the heading acts through ``sin``/``cos`` only
(the Falcon and every rigid-body model).
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.sound.graph import PreconditionError


class TerminalSystem:
    """Nominal error dynamics in the design frame plus weights and input data.

    Parameters
    ----------
    F : casadi.Function
        ``(e[nx], u_e[nu], t[1]) -> de/dt``, with ``F(0, 0, t) = 0``.
    Qe : casadi.Function
        ``t -> Q_e(t)`` (``nx x nx``), the state weight in frame coordinates.
    R : (nu, nu) array
        Input weight.
    u_d : casadi.Function
        ``t -> u_d(t)`` (``nu``), the feed-forward (zero for a regulation problem).
    u_lb, u_ub : (nu,) arrays
        Bounds on the absolute input ``u_d + u_e``.
    t_range : (float, float)
        Times over which the conditions must hold (``(0, 0)`` for a time-invariant system).
    frame : str
        Label of the coordinates of ``e``.
    name : str
        Label for messages.
    """

    def __init__(self, F: ca.Function, Qe: ca.Function, R: np.ndarray, u_d: ca.Function,
                 u_lb: np.ndarray, u_ub: np.ndarray, t_range: tuple[float, float],
                 frame: str = "inertial", name: str = "system") -> None:
        self.F = F
        self.Qe = Qe
        self.R = np.atleast_2d(np.asarray(R, float))
        self.u_d = u_d
        self.u_lb = np.asarray(u_lb, float).ravel()
        self.u_ub = np.asarray(u_ub, float).ravel()
        self.t_range = (float(t_range[0]), float(t_range[1]))
        self.frame = frame
        self.name = name
        if self.t_range[1] < self.t_range[0]:
            raise ScenarioError("simulation.duration", "time range of the terminal conditions "
                                "is empty")
        if self.R.shape != (self.nu, self.nu):
            raise ScenarioError("weights.R", f"shape {self.R.shape}, expected "
                                f"({self.nu}, {self.nu})")
        if self.u_lb.shape != (self.nu,) or self.u_ub.shape != (self.nu,):
            raise ScenarioError("inputs", f"input bounds must have {self.nu} entries")

    @property
    def nx(self) -> int:
        return int(self.F.size1_in(0))

    @property
    def nu(self) -> int:
        return int(self.F.size1_in(1))

    @property
    def time_invariant(self) -> bool:
        return self.t_range[0] == self.t_range[1]

    def times(self, n: int) -> np.ndarray:
        """``n`` equally spaced times over :attr:`t_range` (one if time-invariant)."""
        if self.time_invariant:
            return np.array([self.t_range[0]])
        return np.linspace(self.t_range[0], self.t_range[1], max(int(n), 2))

    # -- symbolic building blocks (built once per system) ------------------------------------
    @cached_property
    def _sym(self) -> dict:
        e = ca.SX.sym("e", self.nx)
        u = ca.SX.sym("u", self.nu)
        t = ca.SX.sym("t")
        return {"e": e, "u": u, "t": t}

    @cached_property
    def jacobians(self) -> ca.Function:
        """``(e, u, t) -> (dF/de, dF/du)``."""
        s = self._sym
        rhs = self.F(s["e"], s["u"], s["t"])
        return ca.Function("FJ", [s["e"], s["u"], s["t"]],
                           [ca.jacobian(rhs, s["e"]), ca.jacobian(rhs, s["u"])])

    @cached_property
    def closed_loop_terms(self) -> ca.Function:
        """``(e, t, P, K) -> V_dot + E`` for ``kappa = -K e``, ``V = e^T P e`` (docs/math.md §5.4,
        Assumption 2(2)): ``2 e^T P F(e, -K e, t) + e^T Q_e(t) e + (K e)^T R (K e)``."""
        s = self._sym
        e, t = s["e"], s["t"]
        P = ca.SX.sym("P", self.nx, self.nx)
        K = ca.SX.sym("K", self.nu, self.nx)
        u = -ca.mtimes(K, e)
        Vdot = 2 * ca.dot(ca.mtimes(P, e), self.F(e, u, t))
        E = ca.bilin(self.Qe(t), e, e) + ca.bilin(ca.DM(self.R), u, u)
        return ca.Function("VdotE", [e, t, ca.vec(P), ca.vec(K)], [Vdot + E],
                           ["e", "t", "P", "K"], ["VdotE"])

    def vdot_plus_e_map(self, n: int) -> ca.Function:
        """Vectorised :attr:`closed_loop_terms` over ``n`` columns (cached per ``n``)."""
        cache = self.__dict__.setdefault("_maps", {})
        if n not in cache:
            cache[n] = self.closed_loop_terms.map(n)
        return cache[n]

    def vdot_plus_e(self, E: np.ndarray, t: np.ndarray, P: np.ndarray,
                    K: np.ndarray) -> np.ndarray:
        """``V_dot + E`` at the columns of ``E`` (``nx x n``) and times ``t`` (``n``)."""
        E = np.asarray(E, float).reshape(self.nx, -1)
        n = E.shape[1]
        t = np.broadcast_to(np.asarray(t, float).ravel(), (n,))
        out = self.vdot_plus_e_map(n)(E, t[None, :], np.asarray(P, float).ravel(order="F"),
                                      np.asarray(K, float).ravel(order="F"))
        return np.array(out).ravel()

    def Q_at(self, t: float) -> np.ndarray:
        return np.array(self.Qe(t))

    def u_d_at(self, ts: np.ndarray) -> np.ndarray:
        """Feed-forward at times ``ts``: ``(nu, len(ts))``."""
        ts = np.atleast_1d(np.asarray(ts, float))
        return np.array(self.u_d.map(ts.size)(ts[None, :])).reshape(self.nu, ts.size)


def terminal_system(problem: Problem, frame: str | None = None) -> TerminalSystem:
    """The :class:`TerminalSystem` of a problem in ``frame`` (cached on the problem).

    The time range is ``[0, simulation.duration + T]`` (every terminal time a prediction made
    during the simulation can reach).
    """
    sc = problem.scenario
    frame = sc.terminal.frame if frame is None else frame
    if frame not in ("inertial", "reference"):
        raise ScenarioError("terminal.frame", f"unknown frame {frame!r} "
                            "(use 'inertial' or 'reference')")
    key = ("terminal-system", frame)
    if key in problem._cache:
        return problem._cache[key]
    m = problem.model
    xd_f, ud_f = problem.reference.functions
    t = ca.SX.sym("t")
    e = ca.SX.sym("e", m.nx)
    u = ca.SX.sym("u", m.nu)
    xd, ud = xd_f(t), ud_f(t)
    n0 = ca.DM.zeros(m.nx)
    Q = ca.DM(problem.Q)
    if frame == "inertial":
        rhs = problem.errors.f_e(e, u, n0, xd, ud)
        Qe = Q
    else:
        fr = problem.frame("reference")
        Tm = fr.matrix_sx(xd)
        Tdot = fr.rate_along_sx(xd, t)
        xe = ca.mtimes(Tm.T, e)
        rhs = ca.mtimes(Tdot, xe) + ca.mtimes(Tm, problem.errors.f_e(xe, u, n0, xd, ud))
        Qe = ca.mtimes([Tm, Q, Tm.T])
    F = ca.Function("F_e_" + frame, [e, u, t], [rhs], ["e", "u_e", "t"], ["edot"])
    Qf = ca.Function("Q_e_" + frame, [t], [Qe])
    ud_fun = ca.Function("u_d", [t], [ud])
    t_end = float(sc.simulation.duration + problem.T)
    sys = TerminalSystem(F, Qf, problem.R, ud_fun, m.u_lb, m.u_ub, (0.0, t_end), frame=frame,
                         name=sc.name)
    problem._cache[key] = sys
    return sys


def check_reference_solution(system: TerminalSystem) -> None:
    """Raise :class:`PreconditionError` unless ``F(0, 0, t) = 0`` at 11 sampled times: the
    reference solves the error system, so ``V_dot + E`` has zero value and gradient at
    ``e = 0`` (docs/sound-region.md §3, §10.1)."""
    ts = system.times(11)
    f0 = np.abs(np.array(system.F.map(ts.size)(np.zeros((system.nx, ts.size)),
                                                np.zeros((system.nu, ts.size)),
                                                ts[None, :]))).max()
    if not f0 <= 1e-8:
        raise PreconditionError(f"F(0, 0, t) = {f0:.3g} != 0: the reference is not a solution "
                                "of the error system")
