"""scripts/a2_direction_free.py (docs/sound-region.md §9): the sampled crossing radius on
matrix functions whose crossing is known in closed form."""

from __future__ import annotations

import importlib.util

import casadi as ca
import numpy as np

from tests.paths import ROOT

_PATH = ROOT / "scripts" / "a2_direction_free.py"
_SPEC = importlib.util.spec_from_file_location("a2_direction_free", _PATH)
a2 = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(a2)


def _matrix(level: float) -> ca.Function:
    """``M(e) = diag(|z|^2 - level, -1)`` with ``z = W^-1 e``: negative definite exactly for
    ``||e||_P < sqrt(level)``."""
    e, t = ca.SX.sym("e", 2), ca.SX.sym("t")
    z = ca.mtimes(ca.DM(np.linalg.inv(_W)), e)
    return ca.Function("m", [e, t], [ca.diag(ca.vertcat(ca.dot(z, z) - level, -1.0))])


_W = np.array([[0.5, 0.1], [0.0, 2.0]])


def test_crossing_matches_the_closed_form() -> None:
    r = a2.crossing(_matrix(0.49), _W, (0.0, 1.0), 2.0, 400, 0)
    assert abs(r - 0.7) < 2.0 / 2 ** 12 + 1e-12


def test_crossing_is_zero_or_the_cap_at_the_ends() -> None:
    assert a2.crossing(_matrix(-0.1), _W, (0.0, 1.0), 2.0, 100, 0) == 0.0
    assert a2.crossing(_matrix(9.0), _W, (0.0, 1.0), 2.0, 100, 0) == 2.0


def test_direction_dependent_matrix_is_crossed_from_above() -> None:
    """``M(e) = diag(z_2^2 - 0.49, -1)`` is positive only in a cone around the ``z_2`` axis;
    the uniform directions find the crossing 0.7 from above (sampling can only over-estimate),
    and a sampler that only looks along ``z_1`` (the broken variant) never finds it."""
    e, t = ca.SX.sym("e", 2), ca.SX.sym("t")
    z = ca.mtimes(ca.DM(np.linalg.inv(_W)), e)
    f = ca.Function("m", [e, t], [ca.diag(ca.vertcat(z[1] ** 2 - 0.49, -1.0))])
    r = a2.crossing(f, _W, (0.0, 1.0), 2.0, 400, 0)
    assert 0.7 - 1e-9 <= r <= 0.72

    class AlongZ1:
        def __init__(self, seed: int) -> None:
            self.g = np.random.default_rng(seed)

        def normal(self, size: tuple) -> np.ndarray:
            out = np.zeros(size)
            out[0] = 1.0
            return out

        def uniform(self, a: float, b: float, n: int) -> np.ndarray:
            return self.g.uniform(a, b, n)

    broken = max(a2.sampled_max(f, _W, (0.0, 1.0), rho, 400, AlongZ1(0))
                 for rho in (0.8, 1.0, 2.0))
    assert broken < 0 < a2.sampled_max(f, _W, (0.0, 1.0), 0.8, 400, np.random.default_rng(0))
