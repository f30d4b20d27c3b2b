"""The shared layer: a :class:`Problem` built once from a :class:`Scenario`.

Holds the model (with scenario overrides), the reference, the error system, the weights, the
disturbance and the RK4 discretisations.  Both the offline (certificate) side and the runtime
side start from here; nothing in it is solver-specific.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from stmpc_verify.core.disturbance import Disturbance
from stmpc_verify.core.error import ErrorFrame, ErrorSystem
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.integrate import rk4_function
from stmpc_verify.core.models import Model, load_model
from stmpc_verify.core.paths import builtin_path, parse_expression
from stmpc_verify.core.reference import Reference
from stmpc_verify.core.scenario import Scenario, matrix


@dataclass
class Problem:
    """Everything numeric that a scenario describes, built and validated once."""

    scenario: Scenario
    model: Model
    reference: Reference
    errors: ErrorSystem
    Q: np.ndarray
    R: np.ndarray
    P_given: np.ndarray | None
    x0: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    # -- horizon ----------------------------------------------------------------------------
    @property
    def T(self) -> float:
        return self.scenario.horizon.T

    @property
    def dt(self) -> float:
        """Control (ZOH) period."""
        return self.scenario.horizon.control_period

    @property
    def N(self) -> int:
        return self.scenario.horizon.N

    @property
    def r(self) -> float:
        return float(self.scenario.terminal.r)  # type: ignore[arg-type]

    @property
    def d(self) -> float:
        return float(self.scenario.terminal.d)  # type: ignore[arg-type]

    @property
    def alpha(self) -> float:
        return float(self.scenario.terminal.alpha)  # type: ignore[arg-type]

    @property
    def eta(self) -> float:
        return self.scenario.disturbance.eta

    # -- discretisations ---------------------------------------------------------------------
    @cached_property
    def step(self) -> ca.Function:
        """RK4 over one control period (``substeps`` substeps), ``(x, u, w) -> x+``."""
        return rk4_function(self.model, self.dt, self.scenario.horizon.substeps)

    @cached_property
    def plant_step(self) -> ca.Function:
        """RK4 over one plant step (docs/math.md §8: h = 0.01 s), ``(x, u, w) -> x+``."""
        return rk4_function(self.model, self.scenario.simulation.plant_step, 1)

    def rollout(self, x0: np.ndarray, U: np.ndarray, grid: str = "control") -> np.ndarray:
        """Nominal (``w = 0``) states under the piecewise-constant inputs ``U`` (one row per
        control period, held over it).

        Parameters
        ----------
        x0 : ndarray
            Initial state.
        U : (N, nu) ndarray
            Inputs, one per control period.
        grid : {"control", "plant"}
            ``"control"``: one :attr:`step` per row, ``N + 1`` states; ``"plant"``:
            :attr:`plant_step` on the plant grid, ``N * dt / h + 1`` states.

        Returns
        -------
        ndarray
            States as rows.
        """
        w0 = np.zeros(self.model.nw)
        if grid == "control":
            step, per = self.step, 1
        elif grid == "plant":
            step = self.plant_step
            per = int(round(self.dt / self.scenario.simulation.plant_step))
        else:
            raise ValueError(f"grid must be 'control' or 'plant', got {grid!r}")
        xs = [np.asarray(x0, float).ravel()]
        for u in np.atleast_2d(U):
            for _ in range(per):
                xs.append(np.asarray(step(xs[-1], u, w0)).ravel())
        return np.array(xs)

    def disturbance(self, seed: int | None = None, eta: float | None = None) -> Disturbance:
        """The scenario's disturbance profile (seeded), optionally at another ``eta``."""
        ds = self.scenario.disturbance
        return Disturbance(
            G=self.model.G, eta=ds.eta if eta is None else eta, profile=ds.profile,
            direction=None if ds.direction is None else tuple(ds.direction),
            seed=self.scenario.seed if seed is None else seed,
            n_modes=ds.n_modes, max_frequency=ds.max_frequency)

    def frame(self, kind: str) -> ErrorFrame:
        """The :class:`~stmpc_verify.core.error.ErrorFrame` of ``kind`` (built once per problem)."""
        key = ("frame", kind)
        hit = self._cache.get(key)
        if hit is None:
            hit = self._cache[key] = ErrorFrame(self.model, kind)  # type: ignore[arg-type]
        return hit

    def error(self, x: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        """Tracking error ``x - x_d(t)`` with wrapped angles."""
        return self.errors.error(x, self.reference.state(t))


def _path(sc: Scenario, t: ca.SX) -> ca.SX:
    tr = sc.trajectory
    if tr.kind == "expr":
        return ca.vertcat(parse_expression(tr.x or "", t, tr.params, "trajectory.x"),
                          parse_expression(tr.y or "", t, tr.params, "trajectory.y"))
    return builtin_path(tr.kind, t, tr.params)


def build(sc: Scenario) -> Problem:
    """Build the :class:`Problem` of a scenario, checking everything that needs the model.

    Parameters
    ----------
    sc : Scenario
        A structurally validated scenario (:func:`stmpc_verify.core.scenario.load_scenario`).

    Returns
    -------
    Problem
        Model, reference, error system, weights and discretisations, built once.

    Raises
    ------
    ScenarioError
        For shapes that do not match the model, non-PD weights, bad bounds, bad paths.
    """
    model = load_model(sc.model.factory, sc.model.params, search_dir=sc.source_dir)
    nx, nu = model.nx, model.nu
    lb = model.u_lb if sc.inputs.lower is None else np.asarray(sc.inputs.lower, float)
    ub = model.u_ub if sc.inputs.upper is None else np.asarray(sc.inputs.upper, float)
    for key, b in (("inputs.lower", lb), ("inputs.upper", ub)):
        if b.shape != (nu,):
            raise ScenarioError(key, f"has {b.size} entries, expected {nu} (one per input)")
    if np.any(lb >= ub):
        i = int(np.argmax(lb >= ub))
        raise ScenarioError("inputs.lower", f"lower bound {lb[i]} >= upper bound {ub[i]} "
                            f"for input {model.input_names[i]!r}: infeasible input set")
    model = model.with_input_bounds(lb, ub)
    Q = matrix(sc.weights.Q, nx, "weights.Q")
    R = matrix(sc.weights.R, nu, "weights.R")
    P = None if sc.weights.P is None else matrix(sc.weights.P, nx, "weights.P")
    x0 = np.asarray(sc.x0, float)
    if x0.shape != (nx,):
        raise ScenarioError("x0", f"has {x0.size} entries, expected {nx} "
                            f"({', '.join(model.state_names)})")
    lp = sc.lipschitz
    for key in ("box_halfwidth", "box_lower", "box_upper"):
        val = getattr(lp, key)
        if val is not None and len(val) != nx:
            raise ScenarioError(f"lipschitz.{key}", f"has {len(val)} entries, expected {nx}")
    if lp.box_lower is not None and lp.box_upper is not None \
            and np.any(np.asarray(lp.box_lower) >= np.asarray(lp.box_upper)):
        raise ScenarioError("lipschitz.box_lower", "every lower bound must be < upper bound")
    bh = sc.terminal.box_halfwidth
    if bh is not None and len(bh) != nx:
        raise ScenarioError("terminal.box_halfwidth", f"has {len(bh)} entries, expected {nx}")
    if sc.disturbance.direction is not None and len(sc.disturbance.direction) != model.nw:
        raise ScenarioError("disturbance.direction",
                            f"has {len(sc.disturbance.direction)} entries, expected {model.nw}")
    if sc.terminal.frame == "reference" and model.frame_map is None:
        raise ScenarioError("terminal.frame", f"model {model.name!r} defines no reference-frame "
                            "map; use frame = 'inertial'")
    t = ca.SX.sym("t")
    t_max = sc.simulation.duration + sc.horizon.T + 1.0
    if sc.trajectory.kind == "constant":
        ref = Reference.constant(model, sc.trajectory.x_eq or [], sc.trajectory.u_eq or [],
                                 t, t_max)
    elif model.reference is None:
        raise ScenarioError("trajectory.kind", f"model {model.name!r} has no planar-path "
                            f"reference builder, so path kind {sc.trajectory.kind!r} cannot be "
                            "used; give a regulation problem: kind = 'constant' with x_eq, u_eq")
    else:
        ref = Reference(model, _path(sc, t), t, t_max)
    return Problem(scenario=sc, model=model, reference=ref, errors=ErrorSystem(model),
                   Q=Q, R=R, P_given=P, x0=x0)


def load_problem(ref: str) -> Problem:
    """Load a scenario (built-in name or path) and build its problem.

    Parameters
    ----------
    ref : str
        A built-in scenario name or a path to a ``.toml`` / ``.json`` file.

    Returns
    -------
    Problem
    """
    from stmpc_verify.core.scenario import load_scenario

    return build(load_scenario(ref))
