"""Error coordinates (docs/math.md §3): heading wrap, f_e, frame map."""

from __future__ import annotations

import numpy as np
import pytest

from stmpc_verify import load_problem
from stmpc_verify.core.error import wrap_angle


@pytest.mark.parametrize("a, want", [(0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi),
                                     (3 * np.pi / 2, -np.pi / 2), (7.0, 7.0 - 2 * np.pi)])
def test_wrap(a: float, want: float) -> None:
    assert wrap_angle(a) == pytest.approx(want)


def test_error_wraps_heading_and_f_e_vanishes_on_reference() -> None:
    p = load_problem("paper-case1")
    xd = p.reference.state(2.0)
    x = xd.copy()
    x[2] += 2 * np.pi + 0.1
    np.testing.assert_allclose(p.error(x, 2.0), [0, 0, 0.1, 0, 0, 0], atol=1e-12)
    fe = p.errors.f_e(np.zeros(6), np.zeros(3), np.zeros(6), xd, p.reference.input(2.0))
    np.testing.assert_allclose(np.array(fe).ravel(), 0, atol=1e-14)


def test_frame_matrix_is_orthogonal_and_rotates_position() -> None:
    p = load_problem("paper-case1")
    xd = p.reference.state(0.0)
    T = p.frame("reference").matrix(xd)
    np.testing.assert_allclose(T @ T.T, np.eye(6), atol=1e-14)
    # the position error along the path heading becomes a pure along-track error
    e = np.zeros(6)
    e[:2] = [np.cos(xd[2]), np.sin(xd[2])]
    np.testing.assert_allclose(T @ e, [1, 0, 0, 0, 0, 0], atol=1e-14)
