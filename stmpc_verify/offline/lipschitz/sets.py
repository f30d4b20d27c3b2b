"""The operating set and the Jacobian-type matrix whose norms are the Lipschitz constants.

docs/math.md §5 (two constants ``l_2`` and ``L_P``) and §6 (computed "over the declared
operating set and along each reference").

Parameter space
---------------
Every point of the operating set is a parameter vector ``(t, z, u)``:

* ``reference-box``: ``x = x_d(t) + z`` with ``|z_i| <= box_halfwidth_i``;
* ``absolute-box``: ``x = z`` with ``box_lower <= z <= box_upper``;

with ``t`` in ``[0, simulation.duration + T]`` and the input ``u`` in ``[u_lb, u_ub]``.
"Along the reference" is ``x = x_d(t)`` (``z = 0`` for a reference box) and ``u = u_d(t)``.
Without ``box_halfwidth`` the reference box defaults to
``max(DEFAULT_HALFWIDTH_GROWTH |x0 - x_d(0)|_i, DEFAULT_HALFWIDTH_FLOOR)`` (stated in the notes).

Matrix
------
The matrix ``A(z, u, x_d, u_d)`` is, for ``frame = "inertial"``, ``J_x f(x, u, 0)``; for
``frame = "reference"`` it is the Jacobian of the dynamics in the moving coordinates
``e = T(x_d(t)) x``::

    A = dT/dt T^T + T J_x f(x, u, 0) T^T,   dT/dt = sum_j dT/dx_d,j * f_j(x_d, u_d, 0)

(``T`` orthogonal by the model contract; checked at sample points).  For two states driven by
the same input, ``d/dt T (x1 - x2) = A~ T (x1 - x2)`` with ``A~`` averaged over the segment, so
``sup ||W A W^-1||_2`` over the (per-``t`` convex) set is the ``P``-norm Lipschitz constant with
``W^T W = P``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.sound.enclosure import enclose
from stmpc_verify.offline.sound.errors import IntervalDomainError

#: Default reference-box half-width when ``lipschitz.box_halfwidth`` is not given:
#: ``max(DEFAULT_HALFWIDTH_GROWTH * |x0 - x_d(0)|_i, DEFAULT_HALFWIDTH_FLOOR)`` (angles wrapped).
DEFAULT_HALFWIDTH_GROWTH = 1.25
DEFAULT_HALFWIDTH_FLOOR = 0.1

FRAMES = ("inertial", "reference")


@dataclass(frozen=True, eq=False)
class OperatingSet:
    """The declared operating set in parameter coordinates ``(t, z, u)``.

    Attributes
    ----------
    kind : {"reference-box", "absolute-box"}
    z_lower, z_upper : numpy.ndarray
        Box of ``z`` (the error for ``reference-box``, the state for ``absolute-box``).
    u_lower, u_upper : numpy.ndarray
        Input box.
    t_range : tuple of float
        ``(0, simulation.duration + T)``.
    notes : tuple of str
        Defaults that were applied (stated in every report).
    """

    kind: str
    z_lower: np.ndarray
    z_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    t_range: tuple[float, float]
    notes: tuple[str, ...] = ()

    def to_data(self) -> dict[str, Any]:
        return {"kind": self.kind, "z_lower": self.z_lower.tolist(),
                "z_upper": self.z_upper.tolist(), "u_lower": self.u_lower.tolist(),
                "u_upper": self.u_upper.tolist(), "t_range": list(self.t_range),
                "notes": list(self.notes)}


def operating_set(problem: Problem) -> OperatingSet:
    """The operating set declared by ``problem.scenario.lipschitz`` (docs/math.md §6).

    Raises
    ------
    ScenarioError
        For boxes of the wrong length, non-positive half-widths or ``lower >= upper``.
    """
    sc = problem.scenario
    lp = sc.lipschitz
    nx = problem.model.nx
    t_range = (0.0, float(sc.simulation.duration + problem.T))
    notes: list[str] = []
    if lp.operating_set == "reference-box":
        if lp.box_halfwidth is None:
            e0 = problem.error(problem.x0, 0.0)
            h = np.maximum(DEFAULT_HALFWIDTH_GROWTH * np.abs(e0), DEFAULT_HALFWIDTH_FLOOR)
            notes.append(
                "lipschitz.box_halfwidth not given: default half-width max("
                f"{DEFAULT_HALFWIDTH_GROWTH} |x0 - x_d(0)|_i, {DEFAULT_HALFWIDTH_FLOOR}) = "
                + np.array2string(h, precision=4, separator=", "))
        else:
            h = np.asarray(lp.box_halfwidth, float)
            if h.shape != (nx,):
                raise ScenarioError("lipschitz.box_halfwidth",
                                    f"has {h.size} entries, expected {nx}")
        if not np.all(np.isfinite(h)) or np.any(h <= 0):
            raise ScenarioError("lipschitz.box_halfwidth", "entries must be finite and > 0")
        zl, zu = -h, h
    else:
        if lp.box_lower is None or lp.box_upper is None:
            raise ScenarioError("lipschitz.box_lower", "absolute-box needs box_lower and "
                                "box_upper")
        zl = np.asarray(lp.box_lower, float)
        zu = np.asarray(lp.box_upper, float)
        for key, b in (("lipschitz.box_lower", zl), ("lipschitz.box_upper", zu)):
            if b.shape != (nx,):
                raise ScenarioError(key, f"has {b.size} entries, expected {nx}")
            if not np.all(np.isfinite(b)):
                raise ScenarioError(key, "entries must be finite")
        if np.any(zl >= zu):
            raise ScenarioError("lipschitz.box_lower", "every lower bound must be < upper bound")
    ul = np.asarray(problem.model.u_lb, float)
    uu = np.asarray(problem.model.u_ub, float)
    if not (np.all(np.isfinite(ul)) and np.all(np.isfinite(uu))):
        raise ScenarioError("inputs.lower", "the Lipschitz constants need a bounded input set")
    return OperatingSet(kind=lp.operating_set, z_lower=zl, z_upper=zu, u_lower=ul,
                        u_upper=uu, t_range=t_range, notes=tuple(notes))


@dataclass(eq=False)
class MatrixFunction:
    """``A(z, u, x_d, u_d)`` for one (operating-set kind, frame), built once (CasADi ``SX``).

    Attributes
    ----------
    fun : casadi.Function
        ``(z, u, x_d, u_d) -> A`` (``nx x nx``).
    z_dims, u_dims : list of int
        Components of ``z`` / ``u`` that ``A`` depends on (only these are subdivided).
    xd_dims, ud_dims : list of int
        Components of ``x_d`` / ``u_d`` that ``A`` depends on.
    time_dependent : bool
        Whether ``A`` depends on ``x_d`` or ``u_d`` (else the time axis is not subdivided).
    """

    problem: Problem
    kind: str
    frame: str
    fun: ca.Function = field(init=False, repr=False)
    z_dims: list[int] = field(init=False)
    u_dims: list[int] = field(init=False)
    xd_dims: list[int] = field(init=False)
    ud_dims: list[int] = field(init=False)
    time_dependent: bool = field(init=False)
    _maps: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ScenarioError("frame", f"unknown frame {self.frame!r} (known: "
                                f"{', '.join(FRAMES)})")
        m = self.problem.model
        nx, nu = m.nx, m.nu
        z = ca.SX.sym("z", nx)
        u = ca.SX.sym("u", nu)
        xd = ca.SX.sym("x_d", nx)
        ud = ca.SX.sym("u_d", nu)
        w0 = ca.DM.zeros(m.nw)
        xs = ca.SX.sym("xs", nx)
        jac = ca.Function("jac_x", [xs, u], [ca.jacobian(m.f(xs, u, w0), xs)])
        x = xd + z if self.kind == "reference-box" else z
        J = jac(x, u)
        if self.frame == "inertial":
            A = J
        else:
            fr = self.problem.frame("reference")
            T = ca.SX(fr.matrix_sx(xd))
            Tdot = fr.rate_sx(xd, m.f(xd, ud, w0))
            A = Tdot @ T.T + T @ J @ T.T
            self._T = ca.Function("T", [xd], [T])
        self.fun = ca.Function(f"A_{self.kind.replace('-', '_')}_{self.frame}", [z, u, xd, ud], [A],
                               ["z", "u", "x_d", "u_d"], ["A"])
        self.z_dims = [i for i in range(nx) if ca.depends_on(A, z[i])]
        self.u_dims = [i for i in range(nu) if ca.depends_on(A, u[i])]
        self.xd_dims = [i for i in range(nx) if ca.depends_on(A, xd[i])]
        self.ud_dims = [i for i in range(nu) if ca.depends_on(A, ud[i])]
        self.time_dependent = bool(self.xd_dims or self.ud_dims)

    # -- numeric -----------------------------------------------------------------------
    def evaluate(self, z: np.ndarray, u: np.ndarray, xd: np.ndarray,
                 ud: np.ndarray) -> np.ndarray:
        """``A`` at ``n`` points (inputs shaped ``(dim, n)``); returns ``(n, nx, nx)``."""
        n = z.shape[1]
        nx = self.problem.model.nx
        if n not in self._maps:
            self._maps[n] = self.fun.map(n)
        out = np.array(self._maps[n](z, u, xd, ud))
        return out.reshape(nx, nx, n, order="F").transpose(2, 0, 1)

    def check_contract(self, rng: np.random.Generator, oset: OperatingSet) -> list[str]:
        """Numerical checks of the assumptions the enclosures rely on; returns notes.

        * ``T`` orthogonal (frame ``reference``);
        * ``A`` 2 pi-periodic in the heading of ``x_d``: the reference's CasADi function
          returns the *wrapped* heading, so the interval enclosure of ``x_d(t)`` uses the wrapped
          branch while samples use the unwrapped one; both give the same ``A`` only if ``A``
          is 2 pi-periodic in that component (true for the Falcon: heading enters through
          sin / cos only).

        Raises
        ------
        ValueError
            If a check fails (the sound bound is then unavailable, never silently wrong).
        """
        p = self.problem
        h = p.model.heading_index
        notes = []
        ts = rng.uniform(*oset.t_range, size=4)
        xd = p.reference.state(ts)
        ud = p.reference.input(ts)
        z = rng.uniform(oset.z_lower[:, None], oset.z_upper[:, None], size=(p.model.nx, 4))
        u = rng.uniform(oset.u_lower[:, None], oset.u_upper[:, None], size=(p.model.nu, 4))
        if self.frame == "reference":
            for k in range(4):
                T = np.array(self._T(xd[:, k]))
                if not np.allclose(T @ T.T, np.eye(p.model.nx), atol=1e-10):
                    raise ValueError("frame_map is not orthogonal at the sampled x_d(t)")
        if h is not None:
            xd2 = xd.copy()
            xd2[h] += 2 * np.pi
            A1 = self.evaluate(z, u, xd, ud)
            A2 = self.evaluate(z, u, xd2, ud)
            if not np.allclose(A1, A2, rtol=1e-9, atol=1e-9 * (1 + np.abs(A1).max())):
                raise ValueError("A is not 2 pi-periodic in the reference heading; the "
                                 "wrapped heading of the reference function cannot be used")
            notes.append("x_d(t) is enclosed from the reference's CasADi function (heading not "
                         "unwrapped; a slice crossing the branch cut encloses the heading by "
                         "[-pi, pi]); valid because A was checked 2 pi-periodic in the heading")
        return notes


class ReferenceEnclosure:
    """Interval enclosures of ``x_d(t)``, ``u_d(t)`` over time slices (cached per slice).

    Two enclosures, both by :func:`stmpc_verify.offline.sound.enclosure.enclose` on CasADi
    functions built from the reference's own ``SX`` functions:

    * *natural*: ``x_d([t0, t1])`` evaluated directly;
    * *centred* (mean-value form): ``x_d(t_m) + x_d'([t0, t1]) [t0 - t_m, t1 - t_m]``, tight for
      short slices.

    Every component except the heading is continuous on a slice (the path speed is > 0, checked
    by :class:`stmpc_verify.core.reference.Reference`), so both enclosures are valid and are
    intersected.  The heading of the reference function is the wrapped ``atan2`` branch: the
    centred form then encloses a *continuous lift* of the heading (the wrapped value at
    ``t_m`` plus the integral of its rate) and the natural one the wrapped branch (``[-pi, pi]``
    when the slice crosses the cut).  They enclose different lifts, so they are not intersected:
    the narrower one is used, which is valid because ``A`` was checked 2 pi-periodic in the
    heading (:meth:`MatrixFunction.check_contract`).
    """

    def __init__(self, problem: Problem, need_u: bool = True) -> None:
        self.xd_fun, self.ud_fun = problem.reference.functions
        self.need_u = need_u
        self._u_dummy = np.zeros(problem.model.nu)
        self.heading = problem.model.heading_index
        self.centred = {}
        for name, fun in (("x", self.xd_fun), ("u", self.ud_fun)):
            key = ("centred-reference", name)   # owned by the problem: built once per problem
            g = problem._cache.get(key)
            if g is None:
                tm = ca.SX.sym("t_m")
                s = ca.SX.sym("s")
                tau = ca.SX.sym("tau")
                ds = ca.substitute(ca.jacobian(fun(tm), tm), tm, s)
                g = ca.Function(f"centred_{name}", [tm, s, tau], [fun(tm) + ds * tau])
                problem._cache[key] = g
            self.centred[name] = g
        self._cache: dict[tuple[float, float], tuple[np.ndarray, ...]] = {}

    def _one(self, name: str, fun: ca.Function, t0: float, t1: float,
             heading: int | None) -> tuple[np.ndarray, np.ndarray]:
        try:
            lo, hi = self._one_raw(name, fun, t0, t1, heading)
        except IntervalDomainError:  # unknown on this slice: unbounded (split further)
            n = fun.numel_out(0)
            return np.full(n, -np.inf), np.full(n, np.inf)
        return np.where(np.isnan(lo), -np.inf, lo), np.where(np.isnan(hi), np.inf, hi)

    def _one_raw(self, name: str, fun: ca.Function, t0: float, t1: float,
                 heading: int | None) -> tuple[np.ndarray, np.ndarray]:
        (nl, nh), = enclose(fun, [np.array([t0])], [np.array([t1])])
        nl, nh = nl.ravel(), nh.ravel()
        if t1 <= t0:
            return nl, nh
        tm = 0.5 * (t0 + t1)
        a = np.nextafter(t0 - tm, -np.inf)
        b = np.nextafter(t1 - tm, np.inf)
        (cl, ch), = enclose(self.centred[name], [np.array([tm]), np.array([t0]), np.array([a])],
                            [np.array([tm]), np.array([t1]), np.array([b])])
        cl, ch = cl.ravel(), ch.ravel()
        lo, hi = np.maximum(nl, cl), np.minimum(nh, ch)
        if heading is not None:
            if (ch[heading] - cl[heading]) < (nh[heading] - nl[heading]):
                lo[heading], hi[heading] = cl[heading], ch[heading]
            else:
                lo[heading], hi[heading] = nl[heading], nh[heading]
        return lo, hi

    def __call__(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]:
        """``(xd_lo, xd_hi, ud_lo, ud_hi)`` enclosing ``x_d(t)``, ``u_d(t)`` on ``[t0, t1]``
        (``u_d`` only if ``need_u``; else zeros, for matrices that do not depend on it)."""
        key = (t0, t1)
        hit = self._cache.get(key)
        if hit is None:
            xl, xh = self._one("x", self.xd_fun, t0, t1, self.heading)
            if self.need_u:
                ul, uh = self._one("u", self.ud_fun, t0, t1, None)
            else:  # the caller's matrix does not depend on u_d: any value will do
                ul = uh = self._u_dummy
            hit = (xl, xh, ul, uh)
            if len(self._cache) < 200_000:
                self._cache[key] = hit
        return hit




def matrix_function(problem: Problem, kind: str, frame: str) -> MatrixFunction:
    """The :class:`MatrixFunction` of a problem (built once per problem, kind and frame, and
    owned by the problem's cache)."""
    key = ("matrix-function", kind, frame)
    mf = problem._cache.get(key)
    if mf is None:
        mf = problem._cache[key] = MatrixFunction(problem, kind, frame)
    return mf

