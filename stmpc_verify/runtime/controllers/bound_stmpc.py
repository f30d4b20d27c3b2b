"""``bound-stmpc``: the STMPC of [31] as docs/math.md §8 emulates it.

A worst-case-bound self-trigger with **no intermediate sampling**: after a solve at ``t_k`` the
open-loop sequence is applied until ``t_{k+1} = t_k + min(delta_min, T)``, floored to the
control grid (at least one control period; a ``delta_min`` shorter than one period is counted
as ``grid_violations``). ``delta_min`` is Lemma 2 in the design's bound form
(:attr:`stmpc_verify.core.design.Design.delta_min`). The state is measured only at triggers; the
dual-mode switch (same ``X_r`` and terminal law as ``stmpc``) is tested there.
"""

from __future__ import annotations

import math

import numpy as np

from stmpc_verify.runtime.controllers.base import Controller, RunContext
from stmpc_verify.runtime.controllers.stmpc import held_until_event
from stmpc_verify.runtime.simlog import MODE_FALLBACK


class BoundSTMPC(Controller):
    """Fixed worst-case inter-trigger time ``min(delta_min, T)`` ([31], emulated)."""

    name = "bound-stmpc"
    dual_mode = True

    def __init__(self, ctx: RunContext) -> None:
        super().__init__(ctx)
        dmin = ctx.design.delta_min
        interval = min(dmin, ctx.problem.T)
        q = int(math.floor(interval / ctx.problem.dt + 1e-9))
        self.stats.update(delta_min=dmin, interval=None, grid_violations=0)
        if q < 1:
            q = 1
            self.stats["grid_violations"] = 1
        self.q = q
        self.stats["interval"] = q * ctx.problem.dt
        self.next_j = 0
        self.in_fallback = False

    def act(self, j: int, x: np.ndarray) -> np.ndarray:
        ctx = self.ctx
        if self.terminal:
            return self.terminal_act(j, x)
        if j == self.next_j:
            if self.check_switch(j, x):
                return self.terminal_act(j, x)
            sol = self.solve(j, x)
            self.in_fallback = sol is None
            if sol is None:
                self.u_hold = self.fallback(j, x)
                self.next_j = j + ctx.m
            else:
                self.next_j = j + self.q * ctx.m
        if self.in_fallback:
            ctx.log.mode[j] = MODE_FALLBACK
            assert self.u_hold is not None
            return self.u_hold
        assert self.plan is not None
        u = self.plan.input(ctx, j)
        assert u is not None
        return u

    def act_block(self, j: int, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
        """:meth:`act` at ``j``, held to the next trigger or the end of the open-loop input's
        control period."""
        u = np.asarray(self.act(j, x), float)
        return u, held_until_event(self, j, limit)
