"""``stmpc``: this paper's self-triggered MPC, Algorithm 1 (docs/math.md §5.2, 8).

At a trigger ``t_k`` the state is measured; if ``||x_e||_P <= r`` the controller switches to
the terminal law for good (dual mode), else it solves the OCP and applies the open-loop
sequence. Between triggers it samples the state at the instants ``t_k^i`` of rule (14)
(:func:`stmpc_verify.runtime.trigger.decide`): at each sample the measured prediction error
``e_i = ||x(t_k^i) - x_hat(t_k^i; t_k)||_P`` (``x_hat``: the nominal model under the same
inputs, integrated with the plant's RK4 at the plant step) sets the next sample, until the
termination rule sets the next trigger ``t_{k+1}`` (``= t_k^i`` when two instants are
"sufficiently proximate", ``= t_k + T`` at the cap). Each sample also tests the dual-mode switch
on the measured error.

A failed solve (see :mod:`stmpc_verify.runtime.controllers.base`) holds the fallback input for one
control period and triggers again.
"""

from __future__ import annotations

import numpy as np

from stmpc_verify.runtime.controllers.base import Controller, RunContext
from stmpc_verify.runtime.simlog import MODE_FALLBACK
from stmpc_verify.runtime.trigger import TriggerConfig, decide, grid_steps, trigger_config


def held_until_event(ctrl: Controller, j: int, limit: int) -> int:
    """Plant steps (``1 <= k <= limit``) the input of an event-driven controller, just
    computed by ``act`` at ``j``, stays held: to the next terminal-law update in dual mode,
    to the next solve attempt ``ctrl.next_j`` in fallback (logging ``mode = 2`` on the held
    rows), else to the next trigger or the end of the open-loop input's control period.

    Parameters
    ----------
    ctrl : Controller
        The controller (with the attribute ``next_j``, its next event).
    j : int
        Plant step.
    limit : int
        Largest ``k`` the caller accepts.

    Returns
    -------
    int
        ``k``.
    """
    if limit <= 1:
        return 1
    if ctrl.terminal:
        return ctrl.terminal_hold(j, limit)
    ctx, next_j = ctrl.ctx, ctrl.next_j  # type: ignore[attr-defined]
    if ctrl.in_fallback:
        k = min(next_j - j, limit)
        ctx.log.mode[j + 1:j + k] = MODE_FALLBACK
        return k
    assert ctrl.plan is not None
    end = ctrl.plan.j0 + ctx.m * ((j - ctrl.plan.j0) // ctx.m + 1)  # input changes there
    return max(1, min(end, next_j, j + limit) - j)


class STMPC(Controller):
    """Self-triggered MPC with adaptive sampling (Algorithm 1)."""

    name = "stmpc"
    dual_mode = True

    def __init__(self, ctx: RunContext) -> None:
        super().__init__(ctx)
        tr = ctx.problem.scenario.trigger
        self.cfg: TriggerConfig = trigger_config(ctx.design, delta_s=tr.sampling_period,
                                                 epsilon=tr.epsilon, threshold=tr.threshold)
        grid_steps(tr.sampling_period, ctx.h, "trigger.sampling_period")
        self.next_j = 0
        self.next_kind = "trigger"
        self.jk = 0
        self.i = 0
        self.x_hat: np.ndarray | None = None
        self.in_fallback = False
        self.stats.update(grid_violations=0, proximate_terminations=0, cap_terminations=0)

    def act(self, j: int, x: np.ndarray) -> np.ndarray:
        if self.terminal:
            return self.terminal_act(j, x)
        if j == self.next_j:
            if self.next_kind == "trigger":
                self._trigger(j, x)
            else:
                self._sample(j, x)
            if self.terminal:
                return self.terminal_act(j, x)
        if self.in_fallback:
            self.ctx.log.mode[j] = MODE_FALLBACK
            assert self.u_hold is not None
            return self.u_hold
        assert self.plan is not None and self.x_hat is not None
        u = self.plan.input(self.ctx, j)
        assert u is not None, "trigger schedule ran past the horizon"
        self.x_hat = self.ctx.nominal_step(self.x_hat, u)
        return u

    def act_block(self, j: int, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
        """:meth:`act` at ``j``, then the steps up to the next event (sample, trigger, terminal
        law update) or the end of the open-loop input's control period, whichever is first;
        the prediction ``x_hat`` is advanced over them in one call."""
        u = np.asarray(self.act(j, x), float)
        open_loop = limit > 1 and not self.terminal and not self.in_fallback
        k = held_until_event(self, j, limit)
        if open_loop and k > 1:
            assert self.x_hat is not None
            self.x_hat = self.ctx.nominal_step(self.x_hat, u, k - 1)
        return u, k

    # -- events -----------------------------------------------------------------------------
    def _trigger(self, j: int, x: np.ndarray) -> None:
        if self.check_switch(j, x):
            return
        sol = self.solve(j, x)
        if sol is None:
            self.in_fallback = True
            self.u_hold = self.fallback(j, x)
            self.next_j, self.next_kind = j + self.ctx.m, "trigger"
            return
        self.in_fallback = False
        self.jk, self.i, self.x_hat = j, 0, np.array(x, float)
        self.ctx.log.e_sample[j] = 0.0
        dec = decide(self.cfg, 0.0, 0, 0)
        self._record(j, 0.0, dec)
        self._schedule(dec)

    def _sample(self, j: int, x: np.ndarray) -> None:
        if self.check_switch(j, x):
            return
        ctx = self.ctx
        assert self.x_hat is not None
        e = ctx.norm_P(j, ctx.error(x, self.x_hat))
        ctx.log.e_sample[j] = e
        self.i += 1
        steps_i = (j - self.jk) // ctx.s
        dec = decide(self.cfg, e, self.i, steps_i)
        self._record(j, e, dec)
        if dec.kind == "trigger" and dec.steps == steps_i:
            self.stats["proximate_terminations"] += 1  # type: ignore[operator]
            self._trigger(j, x)
        else:
            self._schedule(dec)

    def _record(self, j: int, e: float, dec) -> None:  # noqa: ANN001
        """Inspection hook (``ctx.trace``): the sample, its measured error and the decision."""
        if self.ctx.trace is not None:
            self.ctx.trace.append({"kind": "sample", "jk": self.jk, "j": j, "i": self.i,
                                   "e": float(e), "next_steps": dec.steps, "tau": dec.tau,
                                   "next_kind": dec.kind, "reason": dec.reason,
                                   "grid_violation": dec.grid_violation, "cfg": self.cfg})

    def _schedule(self, dec) -> None:  # noqa: ANN001
        if dec.grid_violation:
            self.stats["grid_violations"] += 1  # type: ignore[operator]
        if dec.kind == "trigger" and dec.reason == "cap":
            self.stats["cap_terminations"] += 1  # type: ignore[operator]
        self.next_j = self.jk + dec.steps * self.ctx.s
        self.next_kind = dec.kind
