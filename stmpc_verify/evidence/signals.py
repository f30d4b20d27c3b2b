"""Admissible disturbance signals for the evidence suite (docs/evidence.md §2).

Every signal the falsifier or the property tests feed the plant is **piecewise constant** on
given switching times (the plant samples ``w`` at the start of each plant step and holds it, so
this loses nothing) and satisfies ``||G w(t)||_2 <= eta`` at every instant: values are built
inside the ball and radially clipped once more on evaluation.  The same data (times, values)
is what a counterexample file stores, so a replay feeds the plant bit-identical inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Radial clip factor: a rescaled vector must not exceed eta after rounding.
_CLIP = 1.0 - 1e-14


@dataclass(frozen=True)
class PiecewiseSignal:
    """``w(t) = values[i]`` for ``times[i] <= t < times[i + 1]`` (last value held).

    Attributes
    ----------
    times : (k,) array
        Increasing switching times, ``times[0] = 0``.
    values : (k, nw) array
        Values, each with ``||G w|| <= eta``.
    G : (nx, nw) array
    eta : float
    kind : str
        How it was generated (``piecewise``, ``bang-bang``, ``sinusoid``, ``worst-case``...).
    """

    times: np.ndarray
    values: np.ndarray
    G: np.ndarray
    eta: float
    kind: str = "piecewise"

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(t, float))
        idx = np.clip(np.searchsorted(self.times, ts, side="right") - 1, 0, len(self.times) - 1)
        W = np.array(self.values[idx].T, float)
        norms = np.linalg.norm(self.G @ W, axis=0)
        over = norms > self.eta
        if np.any(over):
            W[:, over] *= self.eta / norms[over] * _CLIP
        return W[:, 0] if np.ndim(t) == 0 else W

    def peak(self) -> float:
        """``max_i ||G values[i]||`` (at most ``eta`` by construction)."""
        return float(np.max(np.linalg.norm(self.G @ self.values.T, axis=0), initial=0.0))

    def to_data(self) -> dict[str, Any]:
        return {"kind": self.kind, "eta": float(self.eta), "times": self.times.tolist(),
                "values": self.values.tolist()}

    @classmethod
    def from_data(cls, data: dict[str, Any], G: np.ndarray) -> PiecewiseSignal:
        return cls(times=np.asarray(data["times"], float),
                   values=np.asarray(data["values"], float).reshape(len(data["times"]), -1),
                   G=np.asarray(G, float), eta=float(data["eta"]), kind=str(data["kind"]))


def scale_to_ball(G: np.ndarray, w: np.ndarray, radius: float) -> np.ndarray:
    """``w`` rescaled so that ``||G w|| = radius`` (zero if ``G w = 0``)."""
    g = float(np.linalg.norm(G @ w))
    return np.zeros_like(w) if g == 0 else w * (radius / g) * _CLIP


def worst_direction(G: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The ``w`` with ``||G w|| = 1`` maximising ``||G w||_P`` (generalised eigenvector of
    ``(G^T P G, G^T G)``): the direction in which the disturbance grows the P-norm error
    fastest (docs/evidence.md §2)."""
    from scipy.linalg import eigh

    A, B = G.T @ P @ G, G.T @ G
    vals, vecs = eigh(A, B + 1e-15 * np.eye(B.shape[0]))
    return scale_to_ball(G, vecs[:, int(np.argmax(vals))], 1.0)


def piecewise(G: np.ndarray, eta: float, times: np.ndarray, dirs: np.ndarray,
              radii: np.ndarray) -> PiecewiseSignal:
    """Random piecewise-constant signal: direction ``dirs[i]``, ``||G w|| = radii[i] eta``."""
    vals = np.array([scale_to_ball(G, d, float(r) * eta) for d, r in zip(dirs, radii,
                                                                          strict=True)])
    return PiecewiseSignal(np.asarray(times, float), vals, G, eta, "piecewise")


def bang_bang(G: np.ndarray, P: np.ndarray, eta: float, times: np.ndarray,
              signs: np.ndarray) -> PiecewiseSignal:
    """``+-eta`` along :func:`worst_direction`, switching sign at ``times``."""
    w = worst_direction(G, P) * eta
    vals = np.array([float(np.sign(s) or 1.0) * w for s in signs])
    return PiecewiseSignal(np.asarray(times, float), vals, G, eta, "bang-bang")


def sinusoid(G: np.ndarray, eta: float, duration: float, step: float, omega: float,
             phase: float, direction: np.ndarray) -> PiecewiseSignal:
    """``eta sin(omega t + phase)`` along ``direction``, tabulated on the plant grid."""
    ts = np.arange(0.0, duration + step / 2, step)
    u = scale_to_ball(G, np.asarray(direction, float), 1.0)
    vals = (eta * np.sin(omega * ts + phase))[:, None] * u[None, :]
    return PiecewiseSignal(ts, vals, G, eta, "sinusoid")


def zero(G: np.ndarray, eta: float) -> PiecewiseSignal:
    return PiecewiseSignal(np.zeros(1), np.zeros((1, G.shape[1])), G, eta, "zero")
