"""Outward rounding of float64 bounds: the one place where the sound levels step a lower bound
down and an upper bound up (docs/sound-bounds.md §4, docs/sound-region.md §10.4)."""

from __future__ import annotations

import numpy as np


def down(x: np.ndarray) -> np.ndarray:
    """The next float below ``x`` (a lower bound rounded outward by one ulp)."""
    return np.nextafter(x, -np.inf)


def up(x: np.ndarray) -> np.ndarray:
    """The next float above ``x`` (an upper bound rounded outward by one ulp)."""
    return np.nextafter(x, np.inf)


def padded_down(x: np.ndarray, pad: float) -> np.ndarray:
    """``x`` lowered by the relative pad ``pad`` and one ulp."""
    return np.nextafter(x - pad * np.abs(x), -np.inf)


def padded_up(x: np.ndarray, pad: float) -> np.ndarray:
    """``x`` raised by the relative pad ``pad`` and one ulp."""
    return np.nextafter(x + pad * np.abs(x), np.inf)


def centre_radius(L: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and outward radius of the enclosure ``[L, U]``: ``[L, U]`` lies in
    ``centre +- radius``."""
    return 0.5 * (L + U), np.nextafter(0.5 * (U - L), np.inf)
