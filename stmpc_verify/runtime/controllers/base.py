"""What every closed-loop controller shares: the run context, the solve-with-fallback policy
and the terminal law.

A controller is called by :func:`stmpc_verify.runtime.simulate.simulate` with ``act_block(j, x,
limit)`` and returns the input held on ``[t_j, t_j + k h)`` and the number ``k`` of plant steps
(``1 <= k <= limit``) over which neither the input changes nor the controller needs the state:
the simulator integrates those ``k`` steps in one call
(:class:`stmpc_verify.core.integrate.HeldSteps`). ``act(j, x)`` is the one-step form (``k = 1``);
``act_block(j, x, 1)`` is exactly it, and a run with blocks gives the same log bit for bit as a run
of single steps (tests/runtime/test_simulate_blocks.py). A controller may use the plant state ``x``
only at the instants it marks as samples in the log (``log.sample[j] = True``): that is the
information pattern of a sampled / self-triggered loop.

**Failed-solve policy** (:meth:`Controller.solve`, same for every controller):

1. solve the hard OCP (eqs. 6-10) warm-started from the shifted previous solution;
2. if it fails and ``solver.soft`` is true, solve the exact-L1 soft OCP (docs/math.md §8) from
   the same guess; a successful soft solve is *used* and logged (``soft = True``, its
   ``slack`` > 0 means "H5 / constraint (10) violated at this instant");
   after a solve whose slack exceeded :data:`SLACK_TOL` the next solve tries the soft OCP
   first (a hard OCP that is infeasible costs IPOPT its full iteration budget): if its slack
   is still positive it is used without a hard attempt, otherwise the hard OCP is solved from
   it and used if it succeeds (the zero-slack soft solution is used only if it does not);
3. if that fails too (or ``solver.soft`` is false), the solve is a **failure**: it is logged
   (``failed = True``), counted in the summary, and never applied. The controller holds for
   one control period (``mode = 2``) the previous successful sequence's input at ``t_j`` if
   that sequence still covers ``t_j``, else the terminal law ``tau_d + kappa(x_e)``
   (saturated) from the current measurement, and retries the solve at the next control
   instant.

**Real-time iteration** (``simulate(..., rti=True)``, ``stmpc-verify simulate --rti``; the
fast backend only; docs/perf.md §6): a trigger that has a previous solution to shift takes
*one* SQP iteration of the hard OCP from that shift (:data:`stmpc_verify.core.ocp.RTI_LEVERS`) and
uses its iterate, converged or not; only the first solve, a solve after a failure and a solve
after a soft solution go through the converged policy above. Every such trigger is marked
``rti:<status>`` in ``solver_status`` and counted in the summary's ``rti_solves``. Certificate
checks never use it (they build their own converged OCPs), and an RTI run is no evidence
for the certified properties.

**Backend fallback** (``solver.backend = "fast"``): a fast solve that fails is solved again by
IPOPT from the same guess (:meth:`stmpc_verify.core.ocp.OCP.solve`) whenever it is the last solve
the policy above would try: the soft solve, a hard solve without ``solver.soft``, and the hard
solve after a soft solve that failed. A failed fast hard solve that the soft OCP follows is
not re-solved (the soft solve decides; a zero-slack soft solution is the hard solution). Each
fallback shows in the log's ``solver_status`` (``fast:<status>>ipopt:<status>``) and is counted
in the summary's ``backend_fallbacks``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.callbuf import BufferedCall, lru
from stmpc_verify.core.design import Design
from stmpc_verify.core.integrate import HeldSteps
from stmpc_verify.core.ocp import OCP, RTI_LEVERS, OCPSolution, get_ocp
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.simlog import MODE_TERMINAL, SimLog
from stmpc_verify.runtime.trigger import enters_terminal_set, terminal_input

#: A soft solution with total slack at or below this is feasible for the hard OCP (to the
#: OCP's own feasibility tolerance, P-norm units).
SLACK_TOL = 1e-6


@dataclass
class RunContext:
    """Everything a controller needs during one run.

    Attributes
    ----------
    problem, design : Problem, Design
    log : SimLog
        The log being filled (row ``j`` is plant step ``j``).
    h : float
        Plant step.
    m : int
        Plant steps per control period (``dt / h``).
    s : int
        Plant steps per sensor step (``delta_s / h``).
    n : int
        Number of plant steps of the run.
    backend : str
        OCP backend.
    soft_fallback : bool
        Try the soft OCP after a failed hard solve.
    """

    problem: Problem
    design: Design
    log: SimLog
    h: float
    m: int
    s: int
    n: int
    backend: str
    soft_fallback: bool
    #: Inspection hook: when a list, controllers append one dict per solve and per sampling
    #: decision (read by :mod:`stmpc_verify.evidence`; it never changes what they do).
    trace: list | None = None
    #: Real-time iteration (module docstring, docs/perf.md §6): a trigger with a previous
    #: solution takes one SQP iteration from its shift (not converged, counted).
    rti: bool = False
    _ocps: dict[bool | str, OCP] = field(default_factory=dict, repr=False)
    _frames: Any = field(default=None, repr=False)
    #: Wall seconds spent in the nominal prediction (``x_hat``, ``z``) of this run.
    prediction_time: float = 0.0

    def ocp(self, soft: bool) -> OCP:
        if soft not in self._ocps:
            self._ocps[soft] = get_ocp(self.problem, self.design, self.backend, soft=soft)
        return self._ocps[soft]

    def ocp_rti(self) -> OCP:
        """The hard OCP of the fast backend with :data:`stmpc_verify.core.ocp.RTI_LEVERS` (one SQP
        iteration, no fallback): a separate cache entry from the converged solver."""
        if "rti" not in self._ocps:
            self._ocps["rti"] = get_ocp(self.problem, self.design, "fast", soft=False,
                                        fast=RTI_LEVERS)
        return self._ocps["rti"]

    def time(self, j: int) -> float:
        return j * self.h

    @property
    def held(self) -> HeldSteps:
        """The plant's one-step RK4 as :class:`~stmpc_verify.core.integrate.HeldSteps`, built once
        per problem (kept in the problem's own cache, keyed by the plant step)."""
        return lru(self.problem._cache, "held_steps", float(self.h),
                   lambda: HeldSteps(self.problem.plant_step))

    def nominal_step(self, x: np.ndarray, u: np.ndarray, k: int = 1) -> np.ndarray:
        """``k`` plant steps of the *nominal* model (``w = 0``) with the plant's RK4 under the
        held input ``u`` (docs/math.md §8: the same integrator for the plant and for the
        prediction ``x_hat``); returns the state after the ``k``-th step."""
        t0 = time.perf_counter()
        out = self.held.run(x, u, np.zeros((k, self.problem.model.nw)))[-1]
        self.prediction_time += time.perf_counter() - t0
        return out

    # -- the design's maps at the log rows (T(x_d(t_j)) computed once per run) ------------------
    def frame_at(self, j: int) -> np.ndarray | None:
        """``T(x_d(t_j))`` of the design's frame (``None`` for ``inertial``), all rows of the
        run evaluated at once by one mapped call of the frame's own ``T(x_d)``
        (:meth:`stmpc_verify.core.error.ErrorFrame.matrix_sx`), bitwise the per-row matrices."""
        fr = self.problem.frame(self.design.frame)
        if fr.inertial:
            return None
        if self._frames is None:
            nx, rows = self.problem.model.nx, self.log.x_d.shape[0]
            xd = ca.SX.sym("x_d", nx)
            fn = lru(self.problem._cache, "frame_matrix_rows", (self.design.frame, rows),
                     lambda: BufferedCall(ca.Function("T", [xd], [fr.matrix_sx(xd)]).map(rows)))
            flat = fn(self.log.x_d.T)[0]  # (nx, nx * rows): T_j in columns j nx .. j nx + nx
            self._frames = np.ascontiguousarray(flat.reshape(nx, rows, nx).transpose(1, 0, 2))
        return self._frames[j]

    def error(self, x: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``x - x_d`` with angle states wrapped to ``(-pi, pi]``: the one-vector case of
        :meth:`stmpc_verify.core.error.ErrorSystem.error` in scalar arithmetic (the same
        operations: Python's float ``%`` is numpy's ``mod``), bitwise equal to it."""
        e = np.asarray(x, float) - np.asarray(x_d, float)
        for i in self.problem.model.angle_states:
            w = (float(e[i]) + math.pi) % (2 * math.pi) - math.pi
            e[i] = math.pi if w == -math.pi else w
        return e

    def to_frame(self, j: int, x_e: np.ndarray) -> np.ndarray:
        """``e = T(x_d(t_j)) x_e`` (:meth:`stmpc_verify.core.design.Design.to_frame` at row
        ``j``)."""
        T = self.frame_at(j)
        return np.asarray(x_e, float) if T is None else T @ np.asarray(x_e, float)

    def norm_P(self, j: int, x_e: np.ndarray) -> float:
        """``||T(x_d(t_j)) x_e||_P`` (:meth:`stmpc_verify.core.design.Design.norm_P` at row
        ``j``)."""
        e = self.to_frame(j, x_e)
        return math.sqrt(max(float(e @ self.design.P @ e), 0.0))

    def kappa(self, j: int, x_e: np.ndarray) -> np.ndarray:
        """``-K T(x_d(t_j)) x_e`` (:meth:`stmpc_verify.core.design.Design.kappa` at row ``j``)."""
        return -self.design.K @ self.to_frame(j, x_e)


@dataclass
class Plan:
    """An open-loop input sequence from a successful solve at plant step ``j0``; its inputs
    are applied clipped to ``U`` (removing the solver's ~1e-8 bound relaxation)."""

    sol: OCPSolution
    j0: int

    def input(self, ctx: RunContext, j: int) -> np.ndarray | None:
        """The planned input at plant step ``j`` (``None`` beyond the horizon)."""
        k = (j - self.j0) // ctx.m
        if 0 <= k < self.sol.u.shape[0]:
            # clip away the solver's bound relaxation (IPOPT: ~1e-8) so U holds exactly
            return np.clip(self.sol.u[k], ctx.problem.model.u_lb, ctx.problem.model.u_ub)
        return None

    def warm(self, ctx: RunContext, j: int) -> OCPSolution | None:
        """Shifted solution as the warm start of a solve at plant step ``j``."""
        k = (j - self.j0) // ctx.m
        if 0 <= k <= self.sol.u.shape[0]:
            return self.sol.shifted(k)
        return None


class Controller:
    """Base class: logging helpers, solve-with-fallback, terminal law."""

    name = "base"
    #: Whether this controller stops solving once the measured error is in ``X_r``.
    dual_mode = False

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        self.plan: Plan | None = None
        #: Extra counters reported in the summary (controller specific).
        self.stats: dict[str, float | int | None] = {}
        self.terminal = False
        self.j_switch: int | None = None
        self.u_hold: np.ndarray | None = None
        self.in_fallback = False
        #: Try the soft OCP first (set after a solve that needed slack; see module docstring).
        self.soft_first = False
        #: Real-time iteration may start from the plan: the last solve succeeded with the
        #: hard OCP (or was itself an RTI iterate).
        self.rti_ready = False

    # -- dual mode --------------------------------------------------------------------------
    def check_switch(self, j: int, x: np.ndarray) -> bool:
        """Measure ``x`` at ``t_j`` (a sample) and switch permanently to the terminal law if
        ``||x_e||_P <= r`` (dual mode, docs/math.md §8). Returns ``True`` on switching."""
        ctx = self.ctx
        self.mark_sample(j)
        nrm = ctx.norm_P(j, ctx.error(x, ctx.log.x_d[j]))
        if self.dual_mode and enters_terminal_set(nrm, ctx.design.r):
            self.terminal = True
            self.j_switch = j
            self.stats["t_switch"] = ctx.time(j)
            self.u_hold = self.terminal_law(j, x)
            return True
        return False

    def terminal_act(self, j: int, x: np.ndarray) -> np.ndarray:
        """Dual mode: the terminal law, evaluated (a sample) every control period from the
        switch instant and held in between (``mode = 1``)."""
        assert self.j_switch is not None
        if (j - self.j_switch) % self.ctx.m == 0 and j != self.j_switch:
            self.mark_sample(j)
            self.u_hold = self.terminal_law(j, x)
        self.ctx.log.mode[j] = MODE_TERMINAL
        assert self.u_hold is not None
        return self.u_hold

    def terminal_hold(self, j: int, limit: int) -> int:
        """Dual mode after :meth:`terminal_act` at ``j``: the held terminal input lasts to the
        next control instant after the switch; logs ``mode = 1`` on the held rows."""
        assert self.j_switch is not None
        m = self.ctx.m
        k = min(m - (j - self.j_switch) % m, limit)
        self.ctx.log.mode[j + 1:j + k] = MODE_TERMINAL
        return k

    # -- to implement ---------------------------------------------------------------------
    def act(self, j: int, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def act_block(self, j: int, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
        """The input at plant step ``j`` and the number of plant steps ``k`` (``1 <= k <=
        limit``) it is held for without the controller needing the state (module docstring).

        Parameters
        ----------
        j : int
            Plant step.
        x : ndarray
            Plant state at ``t_j`` (used only at samples).
        limit : int
            Largest ``k`` the caller accepts (the steps left in the run, or 1).

        Returns
        -------
        tuple of (ndarray, int)
            The input and ``k``; the controller has done (logged, predicted) everything the
            ``k`` single calls of :meth:`act` would have done. Default: ``(act(j, x), 1)``.
        """
        return np.asarray(self.act(j, x), float), 1

    # -- helpers ----------------------------------------------------------------------------
    def mark_sample(self, j: int) -> None:
        self.ctx.log.sample[j] = True

    def terminal_law(self, j: int, x: np.ndarray) -> np.ndarray:
        """``tau_d(t_j) + kappa(x_e(t_j))`` saturated to ``U`` (docs/math.md §8)."""
        ctx, pb = self.ctx, self.ctx.problem
        xd, ud = ctx.log.x_d[j], ctx.log.u_d[j]
        return terminal_input(ud, ctx.kappa(j, ctx.error(x, xd)), pb.model.u_lb, pb.model.u_ub)

    def solve(self, j: int, x: np.ndarray) -> OCPSolution | None:
        """Solve at plant step ``j`` from state ``x`` with the failed-solve policy of the module
        docstring; logs the trigger and returns the used solution (``None`` on failure)."""
        ctx, log = self.ctx, self.ctx.log
        t = ctx.time(j)
        warm = None if self.plan is None else self.plan.warm(ctx, j)
        if ctx.rti and warm is not None and self.rti_ready:
            used = self._solve_rti(j, x, t, warm)
            if used is not None:
                return used
        parts: list[str] = []
        cost = [0.0, 0]

        def run(soft: bool, guess: OCPSolution | None, last: bool) -> OCPSolution:
            # fast backend: IPOPT re-solves a failed fast solve only when the policy has no
            # other solve left to try (``last``), see the module docstring
            sol = ctx.ocp(soft).solve(x, t, guess, fallback=last)
            parts.append(f"{'soft' if soft else 'hard'}:{sol.status}")
            self.stats["nlp_calls"] = int(self.stats.get("nlp_calls") or 0) + 1
            if sol.fallback_from is not None:
                self.stats["backend_fallbacks"] = \
                    int(self.stats.get("backend_fallbacks") or 0) + 1
            cost[0] += sol.solve_time
            cost[1] += max(sol.iterations, 0)
            return sol

        used: OCPSolution | None = None
        ssol: OCPSolution | None = None
        hsol_ok = [False]
        if self.soft_first and ctx.soft_fallback:
            ssol = run(True, warm, True)
            if ssol.success and ssol.slack > SLACK_TOL:
                used = ssol  # (10) still needs relaxing: the hard OCP is not tried
            else:
                hsol = run(False, ssol if ssol.success else warm, not ssol.success)
                hsol_ok[0] = hsol.success
                used = hsol if hsol.success else (ssol if ssol.success else None)
        else:
            hsol = run(False, warm, not ctx.soft_fallback)
            hsol_ok[0] = hsol.success
            if hsol.success:
                used = hsol
            elif ctx.soft_fallback:
                ssol = run(True, warm, True)
                used = ssol if ssol.success else None
        log.trigger[j] = True
        log.solver_status[j] = "|".join(parts)[:160]
        log.solve_time[j] = cost[0]
        log.iterations[j] = cost[1]
        is_soft = used is not None and used is ssol
        if ctx.trace is not None:
            ctx.trace.append({"kind": "solve", "j": j, "x": np.array(x, float), "sol": used,
                              "soft": is_soft, "hard_success": hsol_ok[0]})
        self.rti_ready = used is not None and not is_soft
        if used is None:
            log.failed[j] = True
            return None
        log.soft[j] = is_soft
        log.slack[j] = used.slack
        self.soft_first = is_soft and used.slack > SLACK_TOL
        self.plan = Plan(used, j)
        return used

    def _solve_rti(self, j: int, x: np.ndarray, t: float, warm: OCPSolution
                   ) -> OCPSolution | None:
        """Real-time iteration: one SQP iteration from the shifted previous solution. Its
        iterate is used whenever it is finite (converged or not): the trigger's status reads
        ``rti:<status>`` and the summary counts it in ``rti_solves``. A solver error or a
        non-finite iterate returns ``None`` and the converged policy solves instead."""
        ctx, log = self.ctx, self.ctx.log
        sol = ctx.ocp_rti().solve(x, t, warm, fallback=False)
        self.stats["nlp_calls"] = int(self.stats.get("nlp_calls") or 0) + 1
        if sol.iterations < 0 or not (np.all(np.isfinite(sol.u)) and np.all(np.isfinite(sol.x))):
            return None
        self.stats["rti_solves"] = int(self.stats.get("rti_solves") or 0) + 1
        log.trigger[j] = True
        log.solver_status[j] = f"rti:{sol.status}"[:160]
        log.solve_time[j] = sol.solve_time
        log.iterations[j] = sol.iterations
        log.slack[j] = 0.0
        if ctx.trace is not None:
            ctx.trace.append({"kind": "solve", "j": j, "x": np.array(x, float), "sol": sol,
                              "soft": False, "hard_success": False, "rti": True})
        self.plan = Plan(sol, j)
        return sol

    def fallback(self, j: int, x: np.ndarray) -> np.ndarray:
        """Input to hold after a failed solve at ``t_j``: the previous plan's input at ``t_j``
        if the plan still covers it, else the terminal law from the measurement at ``t_j``.
        The caller holds it for one control period and logs ``mode = 2``."""
        if self.plan is not None:
            u = self.plan.input(self.ctx, j)
            if u is not None:
                return np.array(u, float)
        return self.terminal_law(j, x)
