"""The model contract: plain data plus CasADi continuous-time dynamics.

A *model factory* is any callable ``factory(**params) -> Model``.  Built-in factories are
registered by name (``"falcon"``); a user model is named in the scenario as an import path
``"package.module:factory"`` and needs no change to the toolkit.

Contract honoured by every :class:`Model` (checked by :meth:`Model.validate`):

* ``f`` is a ``casadi.Function`` ``(x[nx], u[nu], w[nw]) -> xdot[nx]`` in continuous time.
  It must be built from CasADi ``SX`` or ``MX`` primitives so that derivatives, integrators,
  NLPs and interval bounds can be taken through its expression graph.
* The disturbance enters affinely through a constant channel ``G`` (``nx x nw``):
  ``f(x, u, w) = f(x, u, 0) + G w``.  The declared bound ``eta`` of a scenario bounds
  ``||G w||_2`` (docs/math.md §2: ``n = col(0, M^-1 n_r)``).
* ``u_lb``/``u_ub`` are the componentwise input bounds (the set ``U``).
* ``reference(p, t)`` (optional) maps a planar path ``p(t)`` (a 2x1 CasADi ``SX``
  expression in the scalar ``SX`` symbol ``t``) to the reference state ``x_d(t)`` and
  feed-forward ``u_d(t)`` as ``SX`` expressions such that ``dx_d/dt = f(x_d, u_d, 0)``.
  Derivatives of ``p`` must be taken by automatic differentiation (:func:`path_derivatives`).
  A model without a planar path (a pendulum, a tank, any textbook regulation problem) sets
  ``reference=None`` and gives its reference in the scenario instead, as a constant
  equilibrium: ``[trajectory] kind = "constant"``, ``x_eq = [...]``, ``u_eq = [...]``; the
  toolkit checks ``f(x_eq, u_eq, 0) = 0`` and that ``u_eq`` respects the input bounds.
* ``state_names``/``state_units`` (and the input ones) label every report, figure and
  tracking metric; use ``"-"`` for a dimensionless state.
* ``angle_states`` lists state indices whose error is wrapped to ``(-pi, pi]``.
* ``frame_map(x_d)`` (optional) returns an orthogonal ``nx x nx`` matrix ``T`` (CasADi
  expression) so that ``T (x - x_d)`` is the reference-frame error (docs/math.md §3).
* ``heading_index`` (optional) is the state index of the reference heading, whose reference
  value is unwrapped along the path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.errors import ScenarioError

ReferenceBuilder = Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX]]
FrameMap = Callable[[Any], Any]


@dataclass(frozen=True, eq=False)
class Model:
    """A continuous-time control model ``xdot = f(x, u, w)``.

    Attributes
    ----------
    name : str
        Short identifier.
    state_names, state_units, input_names, input_units, disturbance_names : tuple of str
        Labels for logs, reports and figures.
    f : casadi.Function
        ``(x, u, w) -> xdot``.
    G : numpy.ndarray
        Constant disturbance channel, ``nx x nw``.
    u_lb, u_ub : numpy.ndarray
        Componentwise input bounds.
    reference : callable or None
        ``(p, t) -> (x_d, u_d)`` from a planar path (see module docstring); ``None`` for a
        model used only with constant (regulation) references.
    angle_states : tuple of int
        Indices of angle states (errors wrapped to ``(-pi, pi]``).
    heading_index : int or None
        Index of the reference heading to unwrap along the path.
    frame_map : callable or None
        Reference-frame error map (optional).
    params : dict
        Resolved physical parameters (JSON-serialisable), recorded in certificates.
    """

    name: str
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    f: ca.Function
    G: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    reference: ReferenceBuilder | None = None
    angle_states: tuple[int, ...] = ()
    heading_index: int | None = None
    frame_map: FrameMap | None = None
    params: dict[str, float] = field(default_factory=dict)

    @property
    def nx(self) -> int:
        return int(self.f.size1_in(0))

    @property
    def nu(self) -> int:
        return int(self.f.size1_in(1))

    @property
    def nw(self) -> int:
        return int(self.f.size1_in(2))

    def with_input_bounds(self, lb: np.ndarray, ub: np.ndarray) -> Model:
        """Return a copy with other input bounds (scenario override)."""
        from dataclasses import replace

        return replace(self, u_lb=np.asarray(lb, float), u_ub=np.asarray(ub, float))

    def disturbance_basis(self) -> np.ndarray:
        """Orthonormal basis ``U`` of ``range(G)``: every ``n = G w`` equals ``U z`` with
        ``||z|| = ||n||`` (used for the sharpened ``w_bar``, docs/math.md §5.1)."""
        u, s, _ = np.linalg.svd(self.G, full_matrices=False)
        rank = int(np.sum(s > 1e-12 * max(1.0, s.max(initial=0.0))))
        return u[:, :rank]

    def validate(self, where: str = "model") -> Model:
        """Check the contract; raise :class:`ScenarioError` naming the broken part."""
        if not isinstance(self.f, ca.Function):
            raise ScenarioError(f"{where}.f", "must be a casadi.Function (x, u, w) -> xdot")
        if self.f.n_in() != 3 or self.f.n_out() != 1:
            raise ScenarioError(f"{where}.f", "must take (x, u, w) and return xdot")
        nx, nu, nw = self.nx, self.nu, self.nw
        for k in range(3):
            if self.f.size2_in(k) != 1:
                raise ScenarioError(f"{where}.f", f"input {k} must be a column vector")
        if self.f.size1_out(0) != nx or self.f.size2_out(0) != 1:
            raise ScenarioError(f"{where}.f", f"output must be a column of length nx={nx}")
        checks = {
            "state_names": (self.state_names, nx),
            "state_units": (self.state_units, nx),
            "input_names": (self.input_names, nu),
            "input_units": (self.input_units, nu),
            "disturbance_names": (self.disturbance_names, nw),
        }
        for key, (val, n) in checks.items():
            if len(val) != n:
                raise ScenarioError(f"{where}.{key}", f"has {len(val)} entries, expected {n}")
        G = np.asarray(self.G, float)
        if G.shape != (nx, nw):
            raise ScenarioError(f"{where}.G", f"shape {G.shape}, expected ({nx}, {nw})")
        for key, b in (("u_lb", self.u_lb), ("u_ub", self.u_ub)):
            b = np.asarray(b, float)
            if b.shape != (nu,):
                raise ScenarioError(f"{where}.{key}", f"shape {b.shape}, expected ({nu},)")
            if np.any(np.isnan(b)):
                raise ScenarioError(f"{where}.{key}", "contains NaN")
        if np.any(np.asarray(self.u_lb) >= np.asarray(self.u_ub)):
            raise ScenarioError(f"{where}.u_lb", "every lower input bound must be < upper bound")
        # Affine disturbance channel: df/dw == G at a few points.
        x = ca.SX.sym("x", nx)
        u = ca.SX.sym("u", nu)
        w = ca.SX.sym("w", nw)
        J = ca.Function("Jw", [x, u, w], [ca.jacobian(self.f(x, u, w), w)])
        rng = np.random.default_rng(0)
        for _ in range(3):
            Jw = np.array(J(rng.normal(size=nx), rng.normal(size=nu), rng.normal(size=nw)))
            if not np.allclose(Jw, G, atol=1e-9, rtol=1e-9):
                raise ScenarioError(f"{where}.G", "df/dw differs from G: disturbance must "
                                    "enter affinely through the constant channel G")
        for i in self.angle_states:
            if not 0 <= i < nx:
                raise ScenarioError(f"{where}.angle_states", f"index {i} out of range")
        if self.reference is not None and not callable(self.reference):
            raise ScenarioError(f"{where}.reference", "must be callable (p, t) -> (x_d, u_d) "
                                "or None (constant references only)")
        return self


def path_derivatives(p: ca.SX, t: ca.SX, order: int) -> list[ca.SX]:
    """``[p, p', p'', ...]`` up to ``order`` by CasADi automatic differentiation."""
    out = [p]
    for _ in range(order):
        out.append(ca.jacobian(out[-1], t))
    return out
