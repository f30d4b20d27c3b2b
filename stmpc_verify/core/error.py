"""Tracking-error system (docs/math.md §3; paper eqs. (4)-(5)).

``x_e = x - x_d`` with angle errors wrapped to ``(-pi, pi]``;
``f_e(x_e, u_e, n; t) = f(x_d + x_e, u_d + u_e, 0) - f(x_d, u_d, 0) + n``.
Optionally the reference-frame error ``e = T(x_d) x_e`` (docs/math.md §3, "Frame remark").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.models import Model

Frame = Literal["inertial", "reference"]


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap to ``(-pi, pi]``."""
    w = np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi
    w = np.where(w == -np.pi, np.pi, w)
    return w if np.ndim(a) else float(w)


def wrap_angle_sx(a):  # noqa: ANN001,ANN201 - CasADi symbolic
    """Smooth symbolic wrap ``atan2(sin a, cos a)``."""
    return ca.atan2(ca.sin(a), ca.cos(a))


@dataclass
class ErrorSystem:
    """Error coordinates and error dynamics for a model.

    Attributes
    ----------
    f_e : casadi.Function
        ``(x_e, u_e, n, x_d, u_d) -> dx_e/dt`` in inertial error coordinates, where ``n`` is
        the *state-space* disturbance (``n = G w``). The reference enters as parameters so the
        same function serves every reference point.
    """

    model: Model
    f_e: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = self.model
        xe = ca.SX.sym("x_e", m.nx)
        ue = ca.SX.sym("u_e", m.nu)
        n = ca.SX.sym("n", m.nx)
        xd = ca.SX.sym("x_d", m.nx)
        ud = ca.SX.sym("u_d", m.nu)
        w0 = ca.DM.zeros(m.nw)
        rhs = m.f(xd + xe, ud + ue, w0) - m.f(xd, ud, w0) + n
        self.f_e = ca.Function("f_e", [xe, ue, n, xd, ud], [rhs],
                               ["x_e", "u_e", "n", "x_d", "u_d"], ["xedot"])

    def error(self, x: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``x - x_d`` with angle states wrapped; works column-wise on ``(nx, k)`` arrays."""
        e = np.asarray(x, float) - np.asarray(x_d, float)
        for i in self.model.angle_states:
            e[i] = wrap_angle(e[i])
        return e


class ErrorFrame:
    """The map from the inertial error to the design-frame error, ``e = T(x_d) x_e``
    (docs/math.md §3, "Frame remark"): the one implementation used by the OCP, the trigger,
    the simulator, the terminal system and the Lipschitz sets.

    ``T`` is the model's ``frame_map`` for ``kind = "reference"`` (orthogonal, so
    ``T^{-1} = T^T``) and the identity for ``"inertial"``.

    Parameters
    ----------
    model : Model
        The model; needs ``frame_map`` for ``kind = "reference"``.
    kind : {"inertial", "reference"}
        The frame.

    Raises
    ------
    ScenarioError
        ``terminal.frame``: the reference frame was asked of a model without a frame map.
    """

    def __init__(self, model: Model, kind: Frame) -> None:
        if kind not in ("inertial", "reference"):
            raise ScenarioError("terminal.frame", f"unknown frame {kind!r} "
                                "(known: inertial, reference)")
        if kind == "reference" and model.frame_map is None:
            raise ScenarioError("terminal.frame", f"model {model.name!r} defines no "
                                "reference-frame map; use frame = 'inertial'")
        self.model = model
        self.kind = kind
        self._rows: ca.Function | None = None
        self._matrix: ca.Function | None = None

    @property
    def inertial(self) -> bool:
        """True for the identity map."""
        return self.kind == "inertial"

    # -- symbolic ---------------------------------------------------------------------------
    def matrix_sx(self, x_d):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``T(x_d)``."""
        if self.inertial:
            return ca.SX.eye(self.model.nx)
        return self.model.frame_map(x_d)

    def apply_sx(self, x_e, x_d):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``T(x_d) x_e``."""
        if self.inertial:
            return x_e
        return ca.mtimes(self.model.frame_map(x_d), x_e)

    def rate_sx(self, x_d, x_d_dot):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``dT/dt = (dT/dx_d) x_d_dot`` for a symbol ``x_d`` moving at ``x_d_dot``."""
        nx = self.model.nx
        if self.inertial:
            return ca.SX.zeros(nx, nx)
        T = self.model.frame_map(x_d)
        return ca.reshape(ca.jtimes(ca.vec(T), x_d, x_d_dot), nx, nx)

    def rate_along_sx(self, x_d_expr, t):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``d/dt T(x_d(t))`` for an expression ``x_d(t)`` in the symbol ``t``."""
        nx = self.model.nx
        if self.inertial:
            return ca.SX.zeros(nx, nx)
        T = self.model.frame_map(x_d_expr)
        return ca.reshape(ca.jacobian(ca.vec(T), t), nx, nx)

    # -- numeric ----------------------------------------------------------------------------
    def matrix(self, x_d: np.ndarray) -> np.ndarray:
        """``T(x_d)`` as an array."""
        if self.inertial:
            return np.eye(self.model.nx)
        if self._matrix is None:  # one CasADi function, built once (the map in DM costs ~0.1 ms)
            xd = ca.SX.sym("x_d", self.model.nx)
            self._matrix = ca.Function("frame_matrix", [xd], [self.model.frame_map(xd)])
        return np.asarray(self._matrix(np.asarray(x_d, float)))

    def apply(self, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``T(x_d) x_e`` for one error vector."""
        if self.inertial:
            return np.asarray(x_e, float)
        return self.matrix(x_d) @ np.asarray(x_e, float)

    def inverse(self, e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``x_e = T(x_d)^T e`` (``T`` is orthogonal)."""
        if self.inertial:
            return np.asarray(e, float)
        return self.matrix(x_d).T @ np.asarray(e, float)

    def apply_rows(self, X_e: np.ndarray, X_d: np.ndarray) -> np.ndarray:
        """Row-wise ``T(x_d_j) x_e_j`` for ``(k, nx)`` arrays (one CasADi map, built once)."""
        if self.inertial:
            return np.asarray(X_e, float)
        if self._rows is None:
            xd = ca.SX.sym("x_d", self.model.nx)
            xe = ca.SX.sym("x_e", self.model.nx)
            self._rows = ca.Function("frame_err", [xe, xd], [self.apply_sx(xe, xd)])
        X_e = np.asarray(X_e, float)
        return np.asarray(self._rows.map(X_e.shape[0])(X_e.T, np.asarray(X_d, float).T)).T
