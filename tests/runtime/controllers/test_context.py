"""``RunContext``'s maps at log rows (the frame matrices of a run, computed once) are bitwise
the design's own maps (:meth:`Design.norm_P`, :meth:`Design.kappa`, :meth:`Design.to_frame`)."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.runtime.controllers import RunContext
from stmpc_verify.runtime.simlog import SimLog
from tests.runtime.controllers.test_controllers import lqr_reference_design


@pytest.mark.parametrize("frame", ["reference", "inertial"])
def test_row_maps_equal_the_design_maps(frame: str) -> None:
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb).replace(frame=frame)
    n, nx = 60, pb.model.nx
    log = SimLog.empty(n, nx, pb.model.nu, pb.model.nw, {})
    ts = np.arange(n + 1) * 0.05
    log.x_d[:] = np.asarray(pb.reference.state(ts)).reshape(nx, n + 1).T
    ctx = RunContext(problem=pb, design=des, log=log, h=0.01, m=10, s=1, n=n,
                     backend="fast", soft_fallback=True)
    rng = np.random.default_rng(0)
    for j in range(0, n + 1, 7):
        xe = rng.normal(size=nx)
        xd = log.x_d[j]
        assert ctx.norm_P(j, xe) == des.norm_P(pb, xe, xd)
        assert np.array_equal(ctx.kappa(j, xe), des.kappa(pb, xe, xd))
        assert np.array_equal(ctx.to_frame(j, xe), des.to_frame(pb, xe, xd))
    if frame == "reference":  # the rows differ (the frame rotates along the path)
        assert not np.array_equal(ctx.frame_at(0), ctx.frame_at(30))


def test_error_equals_the_error_system() -> None:
    """The scalar wrap is bitwise numpy's (random values, multiples of pi, the wrap edges)."""
    pb = load_problem("paper-case1")
    des = lqr_reference_design(pb)
    log = SimLog.empty(2, pb.model.nx, pb.model.nu, pb.model.nw, {})
    ctx = RunContext(problem=pb, design=des, log=log, h=0.01, m=10, s=1, n=2,
                     backend="fast", soft_fallback=True)
    rng = np.random.default_rng(3)
    h = pb.model.heading_index
    specials = [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -0.0, 1e-300, 2 * np.pi,
                np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), 1e6, -1e6]
    for k in range(300):
        x, xd = rng.normal(scale=5.0, size=(2, pb.model.nx))
        if k < len(specials):
            x[h], xd[h] = specials[k], 0.0
        want = pb.errors.error(x, xd)
        got = ctx.error(x, xd)
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
