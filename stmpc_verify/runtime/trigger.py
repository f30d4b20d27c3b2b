"""Self-trigger rule (14) and the sampling termination rule (docs/math.md §5.2, 8).

Pure functions, no solver and no plant: the controllers in :mod:`stmpc_verify.runtime.controllers`
call them after every OCP solve and at every sampling instant.

Time is kept on the **sensor grid** ``delta_s = trigger.sampling_period`` as integer step
counts relative to the last trigger ``t_k`` (so ``s = t_k + steps * delta_s``); the horizon
``T`` must be a whole number of sensor steps.  At a sampling instant ``t_k^i`` with measured
error ``e_i = ||x(t_k^i) - x_hat(t_k^i; t_k)||_P`` (``e_0 = 0``):

1. the continuous-time next instant ``t_k^i + tau`` with ``tau = inf{tau > 0 : B(tau) >= theta}``
   comes from :func:`stmpc_verify.core.bounds.next_sample_interval` (constant threshold) or from a
   root of ``B(tau) - theta(s)`` (time-varying threshold, docs/math.md §5.2 "optional");
2. it is **floored** to the sensor grid (docs/math.md §8: flooring keeps the bound conservative);
3. termination [RECON]: if ``i >= 1`` and (``tau < epsilon_s`` or the floored interval is 0),
   the next trigger is *now*, ``t_{k+1} = t_k^i``; if the floored instant reaches
   ``t_k + T``, ``t_{k+1} = t_k + T`` (the cap);
4. at ``i = 0`` a floored interval of 0 (``delta_min < delta_s``) cannot be honoured on the
   grid: the next sample is taken one grid step later and the decision is flagged
   ``grid_violation`` (the bound is then exceeded between samples; the simulator counts it).

``epsilon_s`` defaults to ``min(delta_s, delta_min / 2)`` (docs/math.md §8); it must be smaller
than ``delta_min`` or ``i = 0`` could terminate (Zeno).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import brentq

from stmpc_verify.core import bounds
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError

#: Tolerance (relative to one grid step) when flooring a continuous time to the sensor grid.
GRID_TOL = 1e-9


@dataclass(frozen=True)
class TriggerConfig:
    """Constants of the trigger rule for one design.

    Attributes
    ----------
    form : str
        Bound form (``gronwall``, ``paper-literal``, ``paper-linexp``, ``lognorm``).
    theta : float
        Constant threshold (rule (14)) in the chosen reading.
    L, wbar, eta, lam_max_P : float
        Growth constant of the bound form (the P-norm Lipschitz constant, or the log-norm
        ``mu`` for ``lognorm``: ``design.growth``), ``||n||_P`` bound, ``eta`` and
        ``lambda_max(P)``.
    r, d, T : float
        Terminal radius, terminal-constraint level, horizon.
    delta_s : float
        Sensor grid step.
    T_steps : int
        ``T / delta_s`` (integer).
    epsilon : float
        Termination epsilon ``epsilon_s``.
    delta_min : float
        Lemma 2 in the chosen reading (uncapped).
    time_varying : bool
        Use ``theta(s) = (r - d) e^{-L (t_k + T - s)}`` instead of ``theta``.
    """

    form: str
    theta: float
    L: float
    wbar: float
    eta: float
    lam_max_P: float
    r: float
    d: float
    T: float
    delta_s: float
    T_steps: int
    epsilon: float
    delta_min: float
    time_varying: bool = False


def grid_steps(length: float, step: float, field: str) -> int:
    """``length / step`` as an integer; :class:`ScenarioError` naming ``field`` if it is not one."""
    if not (math.isfinite(length) and math.isfinite(step)) or step <= 0:
        raise ScenarioError(field, f"{length} / {step} is not a finite positive ratio")
    n = round(length / step)
    if n < 1 or abs(n * step - length) > 1e-9 * max(1.0, abs(length)):
        raise ScenarioError(field, f"{length} s is not a whole multiple of the grid step "
                            f"{step} s")
    return int(n)


def default_epsilon(delta_s: float, delta_min: float) -> float:
    """``epsilon_s = min(delta_s, delta_min / 2)`` (docs/math.md §8, "sufficiently proximate")."""
    return min(delta_s, delta_min / 2.0)


def trigger_config(design: Design, *, delta_s: float, epsilon: float | None = None,
                   threshold: str = "constant") -> TriggerConfig:
    """Collect the trigger constants of ``design`` (docs/math.md §5.2, 8).

    Raises
    ------
    ScenarioError
        If ``T`` is not a multiple of ``delta_s``, if ``epsilon >= delta_min``, or if the
        time-varying threshold is requested with the ``paper-literal`` form (undefined there).
    """
    T_steps = grid_steps(design.T, delta_s, "trigger.sampling_period")
    dmin = design.delta_min
    if not dmin > 0:
        raise ScenarioError("terminal.r", f"delta_min = {dmin} <= 0 (needs r > d): the trigger "
                            "rule has no positive inter-sample time")
    eps = default_epsilon(delta_s, dmin) if epsilon is None else float(epsilon)
    if not 0 < eps < dmin:
        raise ScenarioError("trigger.epsilon", f"epsilon_s = {eps} must lie in (0, delta_min = "
                            f"{dmin:.6g}) or i = 0 could terminate (Zeno)")
    if threshold not in ("constant", "time-varying"):
        raise ScenarioError("trigger.threshold", f"unknown threshold {threshold!r}")
    tv = threshold == "time-varying"
    if tv and design.bound == "paper-literal":
        raise ScenarioError("trigger.threshold", "the time-varying threshold is defined for the "
                            "consistent forms only (gronwall, paper-linexp), not paper-literal")
    return TriggerConfig(form=design.bound, theta=design.theta, L=design.growth, wbar=design.wbar,
                         eta=design.eta, lam_max_P=design.lam_max_P, r=design.r, d=design.d,
                         T=design.T, delta_s=float(delta_s), T_steps=T_steps, epsilon=eps,
                         delta_min=dmin, time_varying=tv)


def _bound(cfg: TriggerConfig, e0: float, tau: float) -> float:
    """Lemma-1 bound of the configured form (:mod:`stmpc_verify.core.bounds`)."""
    if cfg.form == "gronwall":
        return float(bounds.lemma1_bound_gronwall(e0, tau, cfg.L, cfg.wbar))
    if cfg.form == "paper-linexp":
        return float(bounds.lemma1_bound_linexp(e0, tau, cfg.L, cfg.wbar))
    if cfg.form == "lognorm":
        return float(bounds.lemma1_bound_lognorm(e0, tau, cfg.L, cfg.wbar))
    return float(bounds.lemma1_bound_paper(e0, tau, cfg.L, cfg.eta, cfg.lam_max_P))


def continuous_interval(cfg: TriggerConfig, e_i: float, s_i: float) -> float:
    """``tau = t_k^{i+1} - t_k^i`` in continuous time (rule (14), docs/math.md §5.2).

    Parameters
    ----------
    e_i : float
        Measured ``||x(t_k^i) - x_hat(t_k^i; t_k)||_P``.
    s_i : float
        ``t_k^i - t_k`` (only used by the time-varying threshold).

    Returns
    -------
    float
        ``0`` if the bound already reaches the threshold, ``inf`` if it never does (no
        disturbance, zero error); with the time-varying threshold, ``inf`` also when the
        crossing lies beyond ``t_k + T``.
    """
    if not cfg.time_varying:
        return bounds.next_sample_interval(e_i, cfg.theta, cfg.L, cfg.wbar, cfg.form,  # type: ignore[arg-type]
                                           eta=cfg.eta, lam_max_P=cfg.lam_max_P)

    def g(tau: float) -> float:
        return _bound(cfg, e_i, tau) - bounds.threshold_time_varying(cfg.r, cfg.d, cfg.L, cfg.T,
                                                                      s_i + tau)

    if g(0.0) >= 0:
        return 0.0
    hi = cfg.T - s_i
    if hi <= 0 or g(hi) < 0:
        return math.inf
    return float(brentq(g, 0.0, hi, xtol=1e-14, rtol=1e-12))


Kind = Literal["sample", "trigger"]


@dataclass(frozen=True)
class Decision:
    """What to do after sampling instant ``t_k^i``.

    Attributes
    ----------
    kind : {"sample", "trigger"}
        Take sample ``i + 1`` at ``steps``, or trigger (solve the OCP) at ``steps``.
    steps : int
        Sensor steps after ``t_k`` of the next event (``t_{k+1} = t_k^i`` gives the current
        ``s_i`` steps; the cap gives ``T_steps``).
    tau : float
        The continuous interval before flooring.
    reason : str
        ``"sample"``, ``"proximate"`` (``epsilon_s`` rule), ``"cap"`` (``t_k + T``).
    grid_violation : bool
        ``True`` when ``i = 0`` and the interval is shorter than one sensor step.
    """

    kind: Kind
    steps: int
    tau: float
    reason: str
    grid_violation: bool = False


def decide(cfg: TriggerConfig, e_i: float, i: int, steps_i: int) -> Decision:
    """Next sampling instant or trigger after sample ``i`` at ``t_k + steps_i delta_s``.

    Implements rule (14) with flooring and the termination rule (docs/math.md §5.2 [RECON],
    §8); see the module docstring.
    """
    if i < 0 or steps_i < 0 or steps_i > cfg.T_steps:
        raise ValueError(f"bad sample index i={i}, steps_i={steps_i}")
    s_i = steps_i * cfg.delta_s
    tau = continuous_interval(cfg, e_i, s_i)
    if math.isinf(tau):
        return Decision("trigger", cfg.T_steps, tau, "cap")
    k = int(math.floor(tau / cfg.delta_s + GRID_TOL))
    if i >= 1 and (tau < cfg.epsilon or k == 0):
        return Decision("trigger", steps_i, tau, "proximate")
    violation = False
    if k == 0:  # i == 0: cannot sample before the bound is exceeded on this grid
        k, violation = 1, True
    nxt = steps_i + k
    if nxt >= cfg.T_steps:
        return Decision("trigger", cfg.T_steps, tau, "cap", violation)
    return Decision("sample", nxt, tau, "sample", violation)


def sample_instants(cfg: TriggerConfig, errors: np.ndarray | None = None) -> list[Decision]:
    """The sequence of decisions after one trigger for given measured errors (for tests and
    reports): ``errors[i]`` is ``e_i`` at the ``i``-th sample (``errors[0]`` must be 0);
    missing entries are taken as 0 (no disturbance)."""
    out: list[Decision] = []
    i, steps = 0, 0
    errs = [0.0] if errors is None else [float(v) for v in errors]
    while True:
        e = errs[i] if i < len(errs) else 0.0
        dec = decide(cfg, e, i, steps)
        out.append(dec)
        if dec.kind == "trigger":
            return out
        i, steps = i + 1, dec.steps


# -- dual mode (docs/math.md §8) ---------------------------------------------------------
def enters_terminal_set(norm_P_xe: float, r: float) -> bool:
    """Dual-mode switch test on the **measured** error: ``||x_e||_P <= r`` (docs/math.md §8; the
    paper's line 1 tests the predicted error, the measured one is the implementable choice)."""
    return bool(norm_P_xe <= r)


def terminal_input(u_d: np.ndarray, kappa: np.ndarray, u_lb: np.ndarray,
                   u_ub: np.ndarray) -> np.ndarray:
    """``tau = tau_d + kappa(x_e)`` saturated componentwise to ``[u_lb, u_ub]``
    (docs/math.md §8)."""
    return np.clip(np.asarray(u_d, float) + np.asarray(kappa, float), u_lb, u_ub)
