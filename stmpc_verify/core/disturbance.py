"""Bounded disturbance profiles (docs/math.md §8).

Every profile returns the physical disturbance ``w(t)`` (for the AUV ``n_r``, in N / Nm);
the state-space disturbance is ``n = G w`` and every profile guarantees ``||G w(t)||_2 <= eta``
*by construction*: the shape is scaled from a dense-grid maximum and then radially clipped, so
no draw can exceed ``eta``.

Profiles:

* ``sinusoidal`` (default): ``rho * [sin(0.5 t) + 0.5, cos(0.3 t), 0.1 sin(0.25 t)]`` for a
  3-channel model (docs/math.md §8), or ``sin(w_i t + phi_i)`` with fixed ``w_i, phi_i`` per
  channel for others; ``rho`` scaled so that ``max ||G w|| = eta``.
* ``constant``: a constant current ``w = c * direction`` with ``||G w|| = eta``.
* ``random``: a seeded random smooth signal (sum of random sinusoids), scaled and clipped.
* ``none``: zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stmpc_verify.core.errors import ScenarioError

PROFILES = ("sinusoidal", "constant", "random", "none")
#: Smallest positive eta accepted (below it, subnormal rounding could break ||G w|| <= eta).
ETA_MIN = 1e-200


@dataclass
class Disturbance:
    """A disturbance realisation ``w(t)`` with ``||G w(t)||_2 <= eta`` for every ``t``.

    Parameters
    ----------
    G : numpy.ndarray
        Disturbance channel (``nx x nw``).
    eta : float
        Declared bound on ``||G w||_2`` (``>= 0``).
    profile : str
        One of :data:`PROFILES`.
    direction : sequence of float, optional
        For ``constant``: direction of ``w`` (default: first channel).
    seed : int
        For ``random``: the seed of ``numpy.random.default_rng``.
    n_modes : int
        For ``random``: number of sinusoids per channel.
    max_frequency : float
        For ``random``: largest angular frequency (rad/s).
    """

    G: np.ndarray
    eta: float
    profile: str = "sinusoidal"
    direction: tuple[float, ...] | None = None
    seed: int = 0
    n_modes: int = 4
    max_frequency: float = 1.0
    _scale: float = field(init=False, default=0.0)
    _amp: np.ndarray = field(init=False, repr=False, default=None)  # type: ignore[assignment]
    _freq: np.ndarray = field(init=False, repr=False, default=None)  # type: ignore[assignment]
    _phase: np.ndarray = field(init=False, repr=False, default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.G = np.asarray(self.G, float)
        nw = self.G.shape[1]
        if not np.isfinite(self.eta) or self.eta < 0:
            raise ScenarioError("disturbance.eta", f"must be finite and >= 0, got {self.eta}")
        if 0 < self.eta < ETA_MIN:
            raise ScenarioError("disturbance.eta", f"{self.eta:.3g} is below {ETA_MIN:g}: too "
                                "small for the bound to survive floating-point rounding; use 0")
        if self.profile not in PROFILES:
            raise ScenarioError("disturbance.profile",
                                f"unknown profile {self.profile!r} (known: {', '.join(PROFILES)})")
        if self.profile == "constant":
            d = np.zeros(nw) if self.direction is None else np.asarray(self.direction, float)
            if self.direction is None:
                d[0] = 1.0
            if d.shape != (nw,) or not np.all(np.isfinite(d)):
                raise ScenarioError("disturbance.direction", f"must be {nw} finite numbers")
            g = np.linalg.norm(self.G @ d)
            if g == 0:
                raise ScenarioError("disturbance.direction", "G @ direction is zero")
            self._amp = d / g
        elif self.profile == "random":
            rng = np.random.default_rng(self.seed)
            self._freq = rng.uniform(0.05, self.max_frequency, size=(nw, self.n_modes))
            self._phase = rng.uniform(0, 2 * np.pi, size=(nw, self.n_modes))
            self._amp = rng.uniform(-1, 1, size=(nw, self.n_modes))
        if self.profile in ("sinusoidal", "random"):
            grid = np.linspace(0.0, 400.0, 80001)
            peak = float(np.max(np.linalg.norm(self.G @ self._shape(grid), axis=0)))
            self._scale = 0.0 if peak == 0 else self.eta / peak

    def _shape(self, t: np.ndarray) -> np.ndarray:
        nw = self.G.shape[1]
        t = np.atleast_1d(t)
        if self.profile == "sinusoidal":
            if nw == 3:
                return np.vstack([np.sin(0.5 * t) + 0.5, np.cos(0.3 * t), 0.1 * np.sin(0.25 * t)])
            k = np.arange(nw)[:, None]
            return np.sin((0.5 - 0.1 * k) * t[None, :] + 0.7 * k)
        # random
        return np.einsum("ij,ijk->ik", self._amp,
                         np.sin(self._freq[:, :, None] * t[None, None, :]
                                + self._phase[:, :, None]))

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        """``w(t)``; shape ``(nw,)`` for scalar ``t`` or ``(nw, len(t))``."""
        ts = np.atleast_1d(np.asarray(t, float))
        nw = self.G.shape[1]
        if self.profile == "none" or self.eta == 0:
            W = np.zeros((nw, ts.size))
        elif self.profile == "constant":
            W = np.repeat((self.eta * self._amp)[:, None], ts.size, axis=1)
        else:
            W = self._scale * self._shape(ts)
        # Radial clip: ||G w|| <= eta holds whatever the shape did between grid points.
        norms = np.linalg.norm(self.G @ W, axis=0)
        over = norms > self.eta
        if np.any(over):
            # (1 - 1e-14): the rescaled vector must not exceed eta after rounding either.
            W[:, over] *= self.eta / norms[over] * (1 - 1e-14)
        return W[:, 0] if np.ndim(t) == 0 else W

    def state_disturbance(self, t: float | np.ndarray) -> np.ndarray:
        """``n(t) = G w(t)`` (state-derivative units)."""
        return self.G @ self(t)
