"""Reference trajectory ``x_d(t)``, feed-forward ``u_d(t)`` (docs/math.md §3).

Two kinds:

* a planar path: built once from the model's reference builder and the path; derivatives by
  CasADi AD; the heading reference is unwrapped along the path and a path whose speed reaches
  zero is rejected (heading and feed-forward undefined there);
* a constant equilibrium (regulation, :meth:`Reference.constant`): ``x_d = x_eq``,
  ``u_d = u_eq`` with ``f(x_eq, u_eq, 0) = 0`` checked (no speed check: there is no path).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import Model

#: Grid step used to unwrap the heading and to scan for zero speed.
_SCAN_STEP = 0.005
#: An equilibrium is accepted when ``|f_i(x_eq, u_eq, 0)| <= EQ_TOL * (1 + |x_eq|_inf)``.
EQ_TOL = 1e-8


@dataclass
class Reference:
    """Reference state and feed-forward input along a planar path.

    Parameters
    ----------
    model : Model
    path : casadi.SX or None
        2x1 path expression in the symbol ``t``; ``None`` for a constant reference (use
        :meth:`constant`).
    t : casadi.SX
        The time symbol.
    t_max : float
        Horizon over which the path is scanned (zero speed, heading unwrap); queries beyond
        it extend the scan.
    """

    model: Model
    path: ca.SX
    t: ca.SX
    t_max: float
    x_eq: np.ndarray | None = None
    u_eq: np.ndarray | None = None
    _xd: ca.Function = field(init=False, repr=False)
    _ud: ca.Function = field(init=False, repr=False)
    _dxd: ca.Function = field(init=False, repr=False)
    _grid: np.ndarray = field(init=False, repr=False)
    _psi_unwrapped: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.path is None:
            if self.x_eq is None or self.u_eq is None:
                raise ValueError("a Reference needs a path or (x_eq, u_eq)")
            x_d = ca.SX(ca.DM(np.asarray(self.x_eq, float))) + 0 * self.t
            u_d = ca.SX(ca.DM(np.asarray(self.u_eq, float))) + 0 * self.t
            self._speed = None
        else:
            x_d, u_d = self.model.reference(self.path, self.t)
            self._speed = ca.Function("speed", [self.t],
                                      [ca.norm_2(ca.jacobian(self.path, self.t))])
        self._xd = ca.Function("x_d", [self.t], [x_d])
        self._ud = ca.Function("u_d", [self.t], [u_d])
        self._dxd = ca.Function("dx_d", [self.t], [ca.jacobian(x_d, self.t)])
        self._scan(self.t_max)

    @property
    def is_constant(self) -> bool:
        """True for a regulation problem (constant equilibrium reference)."""
        return self.path is None

    @classmethod
    def constant(cls, model: Model, x_eq: list[float] | np.ndarray,
                 u_eq: list[float] | np.ndarray, t: ca.SX, t_max: float) -> Reference:
        """A regulation reference ``x_d = x_eq``, ``u_d = u_eq`` (docs/math.md §3).

        Raises
        ------
        ScenarioError
            ``trajectory.x_eq``/``u_eq`` of the wrong length, ``u_eq`` outside the input
            bounds, or ``f(x_eq, u_eq, 0) != 0`` (not an equilibrium; the residual of the
            worst state is named with its unit).
        """
        x = np.asarray(x_eq, float)
        u = np.asarray(u_eq, float)
        if x.shape != (model.nx,):
            raise ScenarioError("trajectory.x_eq", f"has {x.size} entries, expected {model.nx} "
                                f"({', '.join(model.state_names)})")
        if u.shape != (model.nu,):
            raise ScenarioError("trajectory.u_eq", f"has {u.size} entries, expected {model.nu} "
                                f"({', '.join(model.input_names)})")
        out = (u < model.u_lb) | (u > model.u_ub)
        if np.any(out):
            i = int(np.argmax(out))
            raise ScenarioError("trajectory.u_eq", f"{model.input_names[i]} = {u[i]:g} "
                                f"{model.input_units[i]} is outside the input bounds "
                                f"[{model.u_lb[i]:g}, {model.u_ub[i]:g}]")
        res = np.array(model.f(x, u, np.zeros(model.nw)), float).ravel()
        tol = EQ_TOL * (1.0 + float(np.max(np.abs(x), initial=0.0)))
        if not np.all(np.isfinite(res)) or np.max(np.abs(res)) > tol:
            i = int(np.argmax(np.where(np.isfinite(res), np.abs(res), np.inf)))
            unit = model.state_units[i]
            rate = ("1/s" if unit in ("", "-") else
                    f"{unit}^2" if unit.endswith("/s") else f"{unit}/s")
            raise ScenarioError("trajectory.x_eq", f"(x_eq, u_eq) is not an equilibrium: "
                                f"f(x_eq, u_eq, 0) = {res[i]:.3g} {rate} in "
                                f"d{model.state_names[i]}/dt (tolerance {tol:.1e})")
        return cls(model, None, t, t_max, x_eq=x, u_eq=u)

    # -- scanning -------------------------------------------------------------------------
    def _scan(self, t_max: float) -> None:
        n = int(np.ceil(t_max / _SCAN_STEP)) + 1
        grid = np.linspace(0.0, max(t_max, _SCAN_STEP), max(n, 2))
        if self._speed is not None:  # zero-speed check: path-based references only
            speed = np.array(self._speed.map(grid.size)(grid)).ravel()
            self._check_speed(grid, speed)
        self._grid = grid
        h = self.model.heading_index
        if h is not None:
            raw = np.array(self._xd.map(grid.size)(grid))[h]
            self._psi_unwrapped = np.unwrap(raw)
        self.t_max = float(grid[-1])

    def _check_speed(self, grid: np.ndarray, speed: np.ndarray) -> None:
        from scipy.optimize import minimize_scalar

        if not np.all(np.isfinite(speed)):
            k = int(np.argmax(~np.isfinite(speed)))
            raise ScenarioError("trajectory", f"path is not finite at t = {grid[k]:.4g} s")
        scale = max(float(speed.max()), 1e-12)
        # Local minima of the sampled speed, refined by bounded scalar minimisation.
        idx = [0, grid.size - 1] + [i for i in range(1, grid.size - 1)
                                    if speed[i] <= speed[i - 1] and speed[i] <= speed[i + 1]]
        for i in idx:
            lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            tmin, smin = grid[i], speed[i]
            if hi > lo:
                res = minimize_scalar(lambda s: float(self._speed(s)), bounds=(lo, hi),
                                      method="bounded", options={"xatol": 1e-10})
                if res.fun < smin:
                    tmin, smin = float(res.x), float(res.fun)
            if smin <= 1e-6 * scale or smin <= 1e-9:
                raise ScenarioError(
                    "trajectory",
                    f"path speed reaches 0 at t = {tmin:.4f} s (|p_d'| = {smin:.2e}); the "
                    "reference heading and feed-forward are undefined there",
                )

    def _ensure(self, t: np.ndarray) -> None:
        tm = float(np.max(t)) if np.size(t) else 0.0
        if tm > self.t_max:
            self._scan(max(tm, 2 * self.t_max))
        if np.size(t) and float(np.min(t)) < 0:
            raise ScenarioError("t", "reference is defined for t >= 0 only")

    # -- evaluation -----------------------------------------------------------------------
    def state(self, t: float | np.ndarray) -> np.ndarray:
        """``x_d(t)``; shape ``(nx,)`` for scalar ``t``, ``(nx, len(t))`` for an array."""
        ts = np.atleast_1d(np.asarray(t, float))
        self._ensure(ts)
        X = np.array(self._xd.map(ts.size)(ts)).reshape(self.model.nx, ts.size)
        h = self.model.heading_index
        if h is not None:
            guess = np.interp(ts, self._grid, self._psi_unwrapped)
            X[h] += 2 * np.pi * np.round((guess - X[h]) / (2 * np.pi))
        return X[:, 0] if np.ndim(t) == 0 else X

    def input(self, t: float | np.ndarray) -> np.ndarray:
        """Feed-forward ``u_d(t)``; shapes as :meth:`state`."""
        ts = np.atleast_1d(np.asarray(t, float))
        U = np.array(self._ud.map(ts.size)(ts)).reshape(self.model.nu, ts.size)
        return U[:, 0] if np.ndim(t) == 0 else U

    def derivative(self, t: float | np.ndarray) -> np.ndarray:
        """``dx_d/dt`` by automatic differentiation; shapes as :meth:`state`."""
        ts = np.atleast_1d(np.asarray(t, float))
        D = np.array(self._dxd.map(ts.size)(ts)).reshape(self.model.nx, ts.size)
        return D[:, 0] if np.ndim(t) == 0 else D

    @property
    def functions(self) -> tuple[ca.Function, ca.Function]:
        """The CasADi functions ``(x_d(t), u_d(t))`` (heading *not* unwrapped)."""
        return self._xd, self._ud
