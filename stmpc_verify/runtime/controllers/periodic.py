"""``periodic``: the periodic MPC of [41] as docs/math.md §8 emulates it.

Every control period ``dt`` the state is measured, the OCP (the same eqs. 6-10 as ``stmpc``)
is solved from it, and the first input of the solution is held for one period. No dual mode:
it solves in every period of the run. A failed solve holds the fallback input of
:mod:`stmpc_verify.runtime.controllers.base` for the period.
"""

from __future__ import annotations

import numpy as np

from stmpc_verify.runtime.controllers.base import Controller
from stmpc_verify.runtime.simlog import MODE_FALLBACK


class PeriodicMPC(Controller):
    """Solve every control period, apply the first input ([41])."""

    name = "periodic"
    dual_mode = False

    def act(self, j: int, x: np.ndarray) -> np.ndarray:
        ctx = self.ctx
        if j % ctx.m == 0:
            self.mark_sample(j)
            sol = self.solve(j, x)
            self.in_fallback = sol is None
            self.u_hold = self.fallback(j, x) if sol is None else self.plan.input(ctx, j)
        if self.in_fallback:
            ctx.log.mode[j] = MODE_FALLBACK
        assert self.u_hold is not None
        return self.u_hold

    def act_block(self, j: int, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
        """:meth:`act` at ``j``, held to the next control instant."""
        u = np.asarray(self.act(j, x), float)
        k = max(1, min(self.ctx.m - j % self.ctx.m, limit))
        if self.in_fallback:
            self.ctx.log.mode[j + 1:j + k] = MODE_FALLBACK
        return u, k
