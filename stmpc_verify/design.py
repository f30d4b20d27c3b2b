"""The design object both sides meet in: terminal ingredients plus trigger constants.

A :class:`Design` is plain data (numpy arrays and floats). It is produced offline (by
:mod:`stmpc_verify.terminal` and :mod:`stmpc_verify.lipschitz`, and stored in a certificate)
and consumed at run time (OCP constraint (10), trigger rule (14), dual-mode law ``kappa``).

Frames (spec sec. 3): ``P`` and ``K`` act on the error in ``frame`` coordinates,
``e = T(x_d) x_e`` for ``frame = "reference"`` (``T`` orthogonal, from the model's
``frame_map``), ``e = x_e`` for ``"inertial"``.  The terminal law is
``kappa(x_e) = -K e`` (python-control's sign convention, ``u = -K x``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from . import bounds
from .problem import Problem


@dataclass(frozen=True, eq=False)
class Design:
    """Terminal ingredients and trigger constants of one STMPC design.

    Attributes
    ----------
    P : (nx, nx) array
        Terminal weight, ``V(x_e) = ||e||_P^2``.
    K : (nu, nx) array
        Local law ``kappa(x_e) = -K e``.
    frame : {"inertial", "reference"}
    r, d : float
        ``X_r = {||e||_P <= r}``, ``d = alpha r`` (paper Assumption 2).
    L : float
        Lipschitz constant in the P-norm used by the trigger (``L_P``, spec sec. 5).
    L_source : str
        Where ``L`` comes from (``"paper"``, ``"sound"``, ``"sampled"``, ...).
    eta : float
        Declared disturbance bound ``||n||_2 <= eta``.
    wbar : float
        Bound on ``||n||_P`` (:func:`stmpc_verify.bounds.w_bar`).
    bound : str
        Trigger bound form (``gronwall``, ``paper-literal``, ``paper-linexp``).
    label : str
        Human label (``"paper P"``, ``"sdp"``...).
    mu, mu_evidence, mu_source : float or None, str or None, str
        One-sided Lipschitz constant (``P``-log-norm of the frame-corrected Jacobian over the
        operating set) for the ``lognorm`` form, its evidence level and its label
        (docs/bound-forms.md §1).
    """

    P: np.ndarray
    K: np.ndarray
    frame: str
    r: float
    d: float
    L: float
    L_source: str
    eta: float
    wbar: float
    bound: str = "gronwall"
    label: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    mu: float | None = None
    mu_evidence: str | None = None
    mu_source: str = ""

    def __post_init__(self) -> None:
        if self.bound == "lognorm" and (self.mu is None or not math.isfinite(self.mu)):
            raise ValueError("bound form 'lognorm' needs a finite mu (design.mu)")

    @property
    def growth(self) -> float:
        """The constant the bound form grows with: ``mu`` for ``lognorm``, else ``L``
        (docs/bound-forms.md §1)."""
        return float(self.mu) if self.bound == "lognorm" else self.L  # type: ignore[arg-type]

    @property
    def alpha(self) -> float:
        return self.d / self.r

    @property
    def lam_max_P(self) -> float:
        return float(np.linalg.eigvalsh(self.P).max())

    @property
    def theta(self) -> float:
        """Trigger threshold in the chosen reading (rule (14))."""
        if self.bound == "paper-literal":
            return bounds.threshold_paper(self.r, self.d, self.eta, self.lam_max_P, self.L,
                                          self.T)
        return bounds.threshold(self.r, self.d, self.growth, self.T)

    # T is stored in extra so the object stays plain data; set by make_design.
    @property
    def T(self) -> float:
        return float(self.extra["T"])

    @property
    def delta_min(self) -> float:
        """Lemma 2 in the chosen reading (uncapped)."""
        return bounds.delta_min(self.bound, r=self.r, d=self.d, L=self.growth, wbar=self.wbar,
                                T=self.T, eta=self.eta, lam_max_P=self.lam_max_P)

    # -- maps ---------------------------------------------------------------------------------
    def frame_matrix(self, problem: Problem, x_d: np.ndarray) -> np.ndarray:
        if self.frame == "inertial":
            return np.eye(problem.model.nx)
        return problem.errors.frame_matrix(x_d)

    def to_frame(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        return self.frame_matrix(problem, x_d) @ x_e

    def norm_P(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> float:
        """``||e||_P`` with ``e`` the error in the design's frame."""
        e = self.to_frame(problem, x_e, x_d)
        return math.sqrt(max(float(e @ self.P @ e), 0.0))

    def kappa(self, problem: Problem, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """``u_e = kappa(x_e) = -K e`` (not saturated; the caller saturates ``u_d + u_e``)."""
        return -self.K @ self.to_frame(problem, x_e, x_d)

    def norm_P_sx(self, problem: Problem, x_e, x_d):  # noqa: ANN001,ANN201 - CasADi
        """Symbolic ``||e||_P^2`` for the OCP (CasADi SX/MX)."""
        if self.frame == "inertial":
            e = x_e
        else:
            e = ca.mtimes(problem.model.frame_map(x_d), x_e)
        return ca.bilin(ca.DM(self.P), e, e)

    # -- data ---------------------------------------------------------------------------------
    def to_data(self) -> dict[str, Any]:
        return {
            "P": self.P.tolist(), "K": self.K.tolist(), "frame": self.frame, "r": self.r,
            "d": self.d, "alpha": self.alpha, "L": self.L, "L_source": self.L_source,
            "eta": self.eta, "wbar": self.wbar, "bound": self.bound, "label": self.label,
            "T": self.T, "mu": self.mu, "mu_evidence": self.mu_evidence,
            "mu_source": self.mu_source,
        }

    @classmethod
    def from_data(cls, data: dict[str, Any]) -> Design:
        return cls(P=np.asarray(data["P"], float), K=np.asarray(data["K"], float),
                   frame=data["frame"], r=float(data["r"]), d=float(data["d"]),
                   L=float(data["L"]), L_source=str(data["L_source"]), eta=float(data["eta"]),
                   wbar=float(data["wbar"]), bound=str(data.get("bound", "gronwall")),
                   label=str(data.get("label", "")), extra={"T": float(data["T"])},
                   mu=None if data.get("mu") is None else float(data["mu"]),
                   mu_evidence=data.get("mu_evidence"),
                   mu_source=str(data.get("mu_source", "")))


def make_design(problem: Problem, P: np.ndarray, K: np.ndarray, *, L: float, L_source: str,
                frame: str | None = None, eta: float | None = None, r: float | None = None,
                d: float | None = None, bound: str | None = None, label: str = "",
                mu: float | None = None, mu_evidence: str | None = None,
                mu_source: str = "") -> Design:
    """Assemble a :class:`Design` from terminal ingredients and a Lipschitz constant, filling
    the rest from the scenario (``w_bar`` per ``trigger.refined_wbar``)."""
    sc = problem.scenario
    eta = sc.disturbance.eta if eta is None else eta
    frame = sc.terminal.frame if frame is None else frame
    P = np.asarray(P, float)
    basis = problem.model.disturbance_basis() if sc.trigger.refined_wbar else None
    if basis is not None and frame == "reference":
        # n = G w lies in range(G); in frame coordinates the disturbance is T n. The sharper
        # bound is valid when T leaves range(G) pointwise fixed (AUV: T rotates positions only).
        ts = np.linspace(0.0, problem.scenario.simulation.duration + problem.T, 401)
        for xd in problem.reference.state(ts).T:
            if not np.allclose(problem.errors.frame_matrix(xd) @ basis, basis, atol=1e-12):
                basis = None
                break
    wbar = bounds.w_bar(P, eta, basis)
    return Design(P=P, K=np.asarray(K, float), frame=frame,
                  r=problem.r if r is None else r, d=problem.d if d is None else d,
                  L=float(L), L_source=L_source, eta=eta, wbar=wbar,
                  bound=sc.trigger.bound if bound is None else bound, label=label,
                  extra={"T": problem.T}, mu=mu, mu_evidence=mu_evidence, mu_source=mu_source)


def trigger_constant(problem: Problem, P: np.ndarray, frame: str,
                     seed: int | None = None) -> tuple[float, str]:
    """The Lipschitz constant the trigger uses and its label: the paper's value when
    ``lipschitz.use = "paper"``, else :func:`stmpc_verify.lipschitz.trigger_lipschitz`."""
    sc = problem.scenario
    if sc.lipschitz.use == "paper":
        return float(sc.lipschitz.paper_value), "paper"  # type: ignore[arg-type]
    from .lipschitz import trigger_lipschitz

    return trigger_lipschitz(problem, P, frame, seed=seed)


def trigger_mu(problem: Problem, P: np.ndarray, frame: str,
               seed: int | None = None) -> tuple[float | None, str | None, str]:
    """``(mu, evidence, label)`` for the ``lognorm`` bound form
    (:func:`stmpc_verify.lipschitz.trigger_lognorm`); ``(None, None, "")`` for the other
    forms.  ``lognorm`` with ``lipschitz.use = "paper"`` is bad input (the paper gives no
    log-norm)."""
    sc = problem.scenario
    if sc.trigger.bound != "lognorm":
        return None, None, ""
    if sc.lipschitz.use == "paper":
        from .errors import ScenarioError

        raise ScenarioError("trigger.bound", "'lognorm' needs a computed mu; the paper gives "
                            "none (set lipschitz.use = 'computed')")
    from .lipschitz import trigger_lognorm

    mu, label, ev = trigger_lognorm(problem, P, frame, seed=seed)
    return mu, ev, label


def design_from_terminal(problem: Problem, term: Any, L: float, L_source: str,
                         seed: int | None = None) -> Design:
    """Assemble the design from terminal ingredients (``P``, ``K``, ``frame``, ``label`` and
    the engine's radius ``r``, or ``None`` for the scenario's) and the trigger constant:
    ``d = alpha r`` with the scenario's ``alpha``; ``mu`` for the ``lognorm`` form
    (:func:`trigger_mu`)."""
    r = problem.r if getattr(term, "r", None) is None else float(term.r)
    mu, mu_ev, mu_src = trigger_mu(problem, term.P, term.frame, seed=seed)
    return make_design(problem, term.P, term.K, L=L, L_source=L_source, frame=term.frame,
                       r=r, d=problem.alpha * r, label=getattr(term, "label", ""),
                       mu=mu, mu_evidence=mu_ev, mu_source=mu_src)


def design_from_scenario(problem: Problem) -> Design:
    """The scenario's design, computed offline: terminal ingredients and Lipschitz constant.

    * ``terminal.design = "given"``: ``P`` from ``weights.P``, ``r`` and ``d`` from the scenario;
      ``K`` is the LQR gain of :func:`stmpc_verify.terminal.design_terminal`.
    * otherwise: ``P``, ``K`` and the region radius ``r`` computed by
      :func:`stmpc_verify.terminal.design_terminal`, ``d = alpha r`` with the scenario's ``alpha``.
    * ``L``: :func:`trigger_constant` (its label is kept in ``L_source``).
    """
    from .terminal import design_terminal

    term = design_terminal(problem)
    L, source = trigger_constant(problem, term.P, term.frame)
    return design_from_terminal(problem, term, L, source)
