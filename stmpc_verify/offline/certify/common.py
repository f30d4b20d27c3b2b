"""Constants and small helpers shared by the certify stages."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Packages whose versions every certificate records.
VERSIONED = ("numpy", "scipy", "casadi", "cvxpy", "control", "clarabel", "scs", "pydantic",
             "mpmath", "matplotlib", "jinja2", "jsonschema")

#: Boundary points for the Theorem-1 check and how far outside X_r they are.
THEOREM1_SAMPLES = 6

THEOREM1_OUTSIDE = 1.02

#: (r, eta) map resolution.
MAP_R, MAP_ETA = 36, 36

#: Time grid for H4 and the frame-dependent eigenvalue bounds.
TIME_GRID = 2001

#: Smallest disturbance bound the eta_max search considers (below it: "no eta").
ETA_FLOOR = 1e-120


def rounded(a: Any, sig: int = 5) -> Any:
    """Plot data to ``sig`` significant digits (keeps the certificate small); non-finite
    numbers become ``None``."""
    if isinstance(a, np.ndarray | list | tuple):
        return [rounded(v, sig) for v in a]
    v = float(a)
    return float(f"{v:.{sig}g}") if math.isfinite(v) else None


def finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def seeds(seed: int, n: int) -> list[int]:
    """``n`` independent seeds spawned from ``seed`` (:class:`numpy.random.SeedSequence`)."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]
