"""``tube``: the tube-based MPC of [36] as docs/math.md §8 emulates it.

Exactly:

* a **nominal state** ``z`` starts at the measured ``x(0)`` and evolves by the nominal model
  (``w = 0``) with the plant's RK4 under the nominal input ``u_nom``;
* every control period ``dt`` the OCP (the same eqs. 6-10 as ``stmpc``, no extra tube
  tightening: [36]'s tightened sets are not recoverable, docs/math.md §1) is solved **from z**, and
  ``u_nom`` is its first input;
* the applied input is ``u = sat(u_nom - K T(x_d) (x - z))``, with ``K`` and the frame map of
  the design (the ancillary law is the terminal gain), the state measured every period, held
  for the period;
* no dual mode: it solves in every period of the run.

A failed nominal solve holds the fallback of :mod:`stmpc_verify.runtime.controllers.base` (computed
at ``z``) as ``u_nom`` for the period.
"""

from __future__ import annotations

import numpy as np

from stmpc_verify.runtime.controllers.base import Controller, RunContext
from stmpc_verify.runtime.simlog import MODE_FALLBACK


class TubeMPC(Controller):
    """Nominal MPC plus ancillary feedback every control period ([36], emulated)."""

    name = "tube"
    dual_mode = False

    def __init__(self, ctx: RunContext) -> None:
        super().__init__(ctx)
        self.z: np.ndarray | None = None
        self.u_nom: np.ndarray | None = None
        self.in_fallback = False

    def act(self, j: int, x: np.ndarray) -> np.ndarray:
        ctx, pb = self.ctx, self.ctx.problem
        if self.z is None:
            self.z = np.array(x, float)
        if j % ctx.m == 0:
            self.mark_sample(j)
            sol = self.solve(j, self.z)
            self.in_fallback = sol is None
            self.u_nom = self.fallback(j, self.z) if sol is None else self.plan.input(ctx, j)
            e = ctx.error(x, self.z)
            anc = -ctx.design.K @ ctx.to_frame(j, e)
            self.u_hold = np.clip(self.u_nom + anc, pb.model.u_lb, pb.model.u_ub)
        if self.in_fallback:
            ctx.log.mode[j] = MODE_FALLBACK
        assert self.u_nom is not None and self.u_hold is not None
        self.z = ctx.nominal_step(self.z, self.u_nom)
        return self.u_hold

    def act_block(self, j: int, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
        """:meth:`act` at ``j``, held to the next control instant; the nominal state ``z`` is
        advanced over the held steps in one call."""
        u = np.asarray(self.act(j, x), float)
        k = max(1, min(self.ctx.m - j % self.ctx.m, limit))
        if k > 1:
            assert self.z is not None and self.u_nom is not None
            self.z = self.ctx.nominal_step(self.z, self.u_nom, k - 1)
            if self.in_fallback:
                self.ctx.log.mode[j + 1:j + k] = MODE_FALLBACK
        return u, k
