"""The design record both sides meet in: terminal ingredients plus trigger constants.

A :class:`Design` is plain, frozen, serialisable data (numpy arrays, floats, strings and enums).
The offline side produces it (:mod:`stmpc_verify.offline.design`, stored in a certificate);
the runtime consumes it (OCP constraint (10), trigger rule (14), the dual-mode law ``kappa``)
and never needs anything of the offline side to do so.

Frames (docs/math.md §3): ``P`` and ``K`` act on the error in ``frame`` coordinates,
``e = T(x_d) x_e`` for ``frame = "reference"`` (``T`` orthogonal, from the model's
``frame_map``; one implementation, :class:`stmpc_verify.core.error.ErrorFrame`), ``e = x_e`` for
``"inertial"``.  The terminal law is ``kappa(x_e) = -K e`` (python-control's sign
convention, ``u = -K x``).

This module imports only the shared layer (``bounds``, ``error``, ``problem``); importing it
loads nothing of the offline side (``terminal/``, ``lipschitz/``, ``conditions/``,
``interval``, ``certify``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core import bounds
from stmpc_verify.core.problem import Problem

FRAMES: tuple[str, ...] = ("inertial", "reference")


class ConstantEvidence(StrEnum):
    """Where a constant of the design (the trigger's ``L`` or ``mu``) comes from.

    * ``paper``: a value the user (or the paper) asserts; no evidence behind it;
    * ``sampled``: the largest sampled slope (a lower estimate, **not** a bound);
    * ``extreme-value``: an extreme-value (reverse Weibull) estimate of the supremum, **not** a
      bound;
    * ``sound``: a rigorous upper bound (interval branch and bound).

    :attr:`check_level` is the evidence level a check computed from the constant can reach
    (:class:`stmpc_verify.core.certificate.Evidence` values): ``sound`` only for a sound constant.
    """

    PAPER = "paper"
    SAMPLED = "sampled"
    EXTREME_VALUE = "extreme-value"
    SOUND = "sound"

    @property
    def check_level(self) -> str:
        """``"sound"`` for a sound constant, else ``"sampled"``."""
        return "sound" if self is ConstantEvidence.SOUND else "sampled"


@dataclass(frozen=True, eq=False)
class Design:
    """Terminal ingredients and trigger constants of one STMPC design (plain data).

    Attributes
    ----------
    P : (nx, nx) ndarray
        Terminal weight, ``V(x_e) = ||e||_P^2``.
    K : (nu, nx) ndarray
        Local law ``kappa(x_e) = -K e``.
    frame : {"inertial", "reference"}
        Coordinates of ``e`` (docs/math.md §3).
    r, d : float
        ``X_r = {||e||_P <= r}``, ``d = alpha r`` (paper Assumption 2).
    T : float
        Prediction horizon in seconds.
    L : float
        Lipschitz constant in the P-norm used by the trigger (``L_P``, docs/math.md §5).
    L_evidence : ConstantEvidence
        What backs ``L``.
    L_source : str
        Human-readable provenance of ``L`` (method, boxes, frame).
    eta : float
        Declared disturbance bound ``||n||_2 <= eta``.
    wbar_gain : float
        ``w_bar / eta``: the bound on ``||n||_P`` per unit ``eta`` (:func:`bounds.w_bar` is
        linear in ``eta``), so :meth:`with_eta` needs no model.
    bound : str
        Trigger bound form, one of :data:`stmpc_verify.core.bounds.BOUND_FORMS`.
    label : str
        Human label (``"paper P"``, ``"sdp"`` ...).
    mu : float or None
        One-sided Lipschitz constant (log-norm) in the P-norm, for bound forms that use it.
    mu_evidence : ConstantEvidence or None
        What backs ``mu``.
    """

    P: np.ndarray
    K: np.ndarray
    frame: str
    r: float
    d: float
    T: float
    L: float
    L_evidence: ConstantEvidence
    L_source: str
    eta: float
    wbar_gain: float
    bound: str = "gronwall"
    label: str = ""
    mu: float | None = None
    mu_evidence: ConstantEvidence | None = None

    def __post_init__(self) -> None:
        P, K = _frozen(self.P), _frozen(self.K)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "L_evidence", ConstantEvidence(self.L_evidence))
        if self.mu_evidence is not None:
            object.__setattr__(self, "mu_evidence", ConstantEvidence(self.mu_evidence))
        for name in ("r", "d", "T", "L", "eta", "wbar_gain"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.mu is not None:
            object.__setattr__(self, "mu", float(self.mu))
        if self.frame not in FRAMES:
            raise ValueError(f"Design.frame must be one of {FRAMES}, got {self.frame!r}")
        if self.bound not in bounds.BOUND_FORMS:
            raise ValueError(f"Design.bound must be one of {bounds.BOUND_FORMS}, "
                             f"got {self.bound!r}")
        if P.ndim != 2 or P.shape[0] != P.shape[1] or K.ndim != 2 or K.shape[1] != P.shape[0]:
            raise ValueError(f"Design: P must be (nx, nx) and K (nu, nx); got {P.shape}, "
                             f"{K.shape}")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        """``d / r``."""
        return self.d / self.r

    @property
    def wbar(self) -> float:
        """Bound on ``||n||_P`` for the declared ``eta`` (docs/math.md §5.1)."""
        return self.wbar_gain * self.eta

    @property
    def lam_max_P(self) -> float:
        """Largest eigenvalue of ``P``."""
        return float(np.linalg.eigvalsh(self.P).max())

    @property
    def growth(self) -> float:
        """The growth constant the bound form uses: ``mu`` for log-norm forms, else ``L``."""
        if self.bound in bounds.LOGNORM_FORMS:
            if self.mu is None:
                raise ValueError(f"bound form {self.bound!r} needs Design.mu")
            return self.mu
        return self.L

    @property
    def theta(self) -> float:
        """Trigger threshold in the design's reading (rule (14); docs/math.md §5.2)."""
        if self.bound == "paper-literal":
            return bounds.threshold_paper(self.r, self.d, self.eta, self.lam_max_P, self.L,
                                          self.T)
        return bounds.threshold(self.r, self.d, self.growth, self.T)

    @property
    def delta_min(self) -> float:
        """Lemma 2 in the design's reading (uncapped; docs/math.md §5.3)."""
        return bounds.delta_min(self.bound, r=self.r, d=self.d, L=self.growth, wbar=self.wbar,
                                T=self.T, eta=self.eta, lam_max_P=self.lam_max_P)

    def with_eta(self, eta: float) -> Design:
        """The same design with another declared disturbance bound (``w_bar`` rescaled).

        Parameters
        ----------
        eta : float
            New bound on ``||n||_2``.

        Returns
        -------
        Design
            ``self`` when ``eta`` is unchanged, else a new record.
        """
        eta = float(eta)
        if eta == self.eta:
            return self
        return dataclasses.replace(self, eta=eta)

    def replace(self, **changes: Any) -> Design:
        """A copy with some fields changed (:func:`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)

    # -- maps ---------------------------------------------------------------------------------
    def frame_matrix(self, problem: Problem, x_d: np.ndarray) -> np.ndarray:
        """``T(x_d)`` of the design's frame (identity for ``inertial``)."""
        return problem.frame(self.frame).matrix(x_d)

    def to_frame(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``e = T(x_d) x_e``."""
        return problem.frame(self.frame).apply(x_e, x_d)

    def norm_P(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> float:
        """``||e||_P`` with ``e`` the error in the design's frame."""
        e = self.to_frame(problem, x_e, x_d)
        return math.sqrt(max(float(e @ self.P @ e), 0.0))

    def kappa(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``u_e = kappa(x_e) = -K e`` (not saturated; the caller saturates ``u_d + u_e``)."""
        return -self.K @ self.to_frame(problem, x_e, x_d)

    def norm_P_sx(self, problem: Problem, x_e, x_d):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``||e||_P^2`` for the OCP (CasADi SX/MX)."""
        e = problem.frame(self.frame).apply_sx(x_e, x_d)
        return ca.bilin(ca.DM(self.P), e, e)

    # -- data ---------------------------------------------------------------------------------
    def to_data(self) -> dict[str, Any]:
        """JSON-ready dictionary; derived values (``alpha``, ``wbar``, ``theta``) included for
        readers and ignored by :meth:`from_data`."""
        return {
            "P": self.P.tolist(), "K": self.K.tolist(), "frame": self.frame, "r": self.r,
            "d": self.d, "alpha": self.alpha, "T": self.T, "L": self.L,
            "L_evidence": self.L_evidence.value, "L_source": self.L_source,
            "eta": self.eta, "wbar_gain": self.wbar_gain, "wbar": self.wbar,
            "bound": self.bound, "label": self.label, "mu": self.mu,
            "mu_evidence": None if self.mu_evidence is None else self.mu_evidence.value,
        }

    @classmethod
    def from_data(cls, data: dict[str, Any]) -> Design:
        """Inverse of :meth:`to_data`.

        Records written before ``wbar_gain`` and ``L_evidence`` existed are read too:
        ``wbar_gain = wbar / eta`` (refused at ``eta = 0``, where it is undetermined) and the
        evidence from the ``L_source`` label.

        Parameters
        ----------
        data : dict
            From :meth:`to_data` (or a certificate's ``quantities.design``).

        Returns
        -------
        Design
        """
        eta = float(data["eta"])
        gain = data.get("wbar_gain")
        if gain is None:
            if not eta > 0:
                raise ValueError("a record without wbar_gain issued at eta = 0 does not "
                                 "determine w_bar; recompute wbar_gain from P (wbar_gain())")
            gain = float(data["wbar"]) / eta
        ev = data.get("L_evidence")
        if ev is None:
            ev = legacy_evidence(str(data.get("L_source", "")))
        return cls(P=np.asarray(data["P"], float), K=np.asarray(data["K"], float),
                   frame=str(data["frame"]), r=float(data["r"]), d=float(data["d"]),
                   T=float(data["T"]), L=float(data["L"]), L_evidence=ConstantEvidence(ev),
                   L_source=str(data.get("L_source", "")), eta=eta, wbar_gain=float(gain),
                   bound=str(data.get("bound", "gronwall")), label=str(data.get("label", "")),
                   mu=None if data.get("mu") is None else float(data["mu"]),
                   mu_evidence=(None if data.get("mu_evidence") is None
                                else ConstantEvidence(data["mu_evidence"])))

    def to_json(self) -> str:
        """Canonical JSON text (sorted keys) of :meth:`to_data`."""
        return json.dumps(self.to_data(), sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> Design:
        """Inverse of :meth:`to_json`."""
        return cls.from_data(json.loads(text))

    def content_hash(self) -> str:
        """sha256 of :meth:`to_json`: equal for equal designs, usable as a cache key."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    def ocp_key(self) -> str:
        """sha256 of the fields the OCP is built from (``P``, ``K``, ``frame``, ``d``): designs
        that differ only in trigger constants or ``eta`` share one OCP."""
        data = {"P": self.P.tolist(), "K": self.K.tolist(), "frame": self.frame, "d": self.d}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _frozen(a: Any) -> np.ndarray:
    """A read-only float array: ``a`` itself when it already is one, else a frozen copy."""
    arr = np.asarray(a, dtype=float)
    if arr.flags.writeable:
        arr = arr.copy()
        arr.setflags(write=False)
    return arr


def legacy_evidence(label: str) -> ConstantEvidence:
    """Evidence of ``L`` in records that carry only its label (certificates written before the
    ``L_evidence`` field): ``sound ...`` -> sound, ``paper`` -> paper, ``evt ...`` ->
    extreme-value, anything else -> sampled."""
    s = label.lower()
    if s.startswith("sound"):
        return ConstantEvidence.SOUND
    if s.startswith("paper"):
        return ConstantEvidence.PAPER
    if s.startswith("evt"):
        return ConstantEvidence.EXTREME_VALUE
    return ConstantEvidence.SAMPLED


def make_design(problem: Problem, P: np.ndarray, K: np.ndarray, *, L: float, L_source: str,
                L_evidence: ConstantEvidence | str | None = None, frame: str | None = None,
                eta: float | None = None, r: float | None = None, d: float | None = None,
                bound: str | None = None, label: str = "", mu: float | None = None,
                mu_evidence: ConstantEvidence | str | None = None) -> Design:
    """Assemble a :class:`Design` from terminal ingredients and trigger constants, filling the
    rest from the scenario.

    ``w_bar`` follows ``trigger.refined_wbar`` (docs/math.md §5.1): with it, the bound uses the
    range of the disturbance channel when the frame map leaves that range fixed along the
    reference (checked on 401 times).

    Parameters
    ----------
    problem : Problem
        The built problem (scenario, model, reference).
    P, K : ndarray
        Terminal weight and local gain.
    L : float
        Trigger Lipschitz constant ``L_P``.
    L_source : str
        Its provenance label.
    L_evidence : ConstantEvidence or str, optional
        What backs ``L`` (default: read from ``L_source``, :func:`legacy_evidence`).
    frame, eta, r, d, bound : optional
        Default to the scenario's values.
    label : str
        Human label.
    mu, mu_evidence : optional
        Log-norm constant for log-norm bound forms.

    Returns
    -------
    Design
    """
    sc = problem.scenario
    eta = sc.disturbance.eta if eta is None else eta
    frame = sc.terminal.frame if frame is None else frame
    P = np.asarray(P, float)
    return Design(P=P, K=np.asarray(K, float), frame=frame,
                  r=problem.r if r is None else r, d=problem.d if d is None else d,
                  T=problem.T, L=float(L),
                  L_evidence=(legacy_evidence(L_source) if L_evidence is None
                              else ConstantEvidence(L_evidence)),
                  L_source=L_source, eta=eta, wbar_gain=wbar_gain(problem, P, frame),
                  bound=sc.trigger.bound if bound is None else bound, label=label,
                  mu=mu, mu_evidence=mu_evidence)


def wbar_gain(problem: Problem, P: np.ndarray, frame: str) -> float:
    """``w_bar`` per unit ``eta`` for ``P`` in ``frame`` (docs/math.md §5.1; the refined form
    when ``trigger.refined_wbar`` holds and the frame leaves the channel's range fixed).

    Parameters
    ----------
    problem : Problem
    P : ndarray
        Terminal weight.
    frame : str
        Error frame.

    Returns
    -------
    float
        ``w_bar / eta``.
    """
    sc = problem.scenario
    basis = problem.model.disturbance_basis() if sc.trigger.refined_wbar else None
    if basis is not None and frame == "reference":
        # n = G w lies in range(G); in frame coordinates the disturbance is T n. The sharper
        # bound is valid when T leaves range(G) pointwise fixed (AUV: T rotates positions only).
        fr = problem.frame(frame)
        ts = np.linspace(0.0, sc.simulation.duration + problem.T, 401)
        for xd in problem.reference.state(ts).T:
            if not np.allclose(fr.matrix(xd) @ basis, basis, atol=1e-12):
                basis = None
                break
    return bounds.w_bar(P, 1.0, basis)
