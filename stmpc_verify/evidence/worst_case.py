"""The optimisation-based worst case of the falsifier (docs/evidence.md §7).

From a nominal run (``w = 0``; its plan and trigger instants come from the trace hook), CasADi
(``Opti`` with IPOPT) maximises, over piecewise-constant disturbance sequences with
``||G w_b|| <= eta`` on every block, one of

* **P5** -- ``||x_e(t)||_P - r`` at a later instant, or the excess of ``tau_d + kappa(x_e)``
  over an input bound at a terminal-law update, with ``kappa`` evaluated and held over each
  control period from the dual-mode switch, exactly as the runtime applies it;
* **P1** -- constraint (10) of the feasibility candidate (shifted plan, then
  ``tau_d + kappa``, rolled out with the OCP's discretisation from the *true* state) at a
  control node of the plan, subject to Lemma 3's premise on the measured error there;
* **P2** -- ``||x(s) - x_hat(s; t_k)||_P`` minus the design's Lemma-1 bound from ``t_k``,
  at a plant step of the first sampling interval (the inputs are the plan's, open loop).

The plant model is the simulator's own one-step RK4 (:attr:`Problem.plant_step`), so the
optimiser's prediction is exact as long as the closed loop takes the same decisions. The
optimiser only **proposes** a disturbance: a counterexample counts only if the full closed-loop
replay (:func:`stmpc_verify.evidence.run.run_example`, the same simulation and property checks
as the random search) violates the property; both the predicted and the replayed excess are
recorded.

The targets and their ``Opti`` transcription are :mod:`.worst_case_nlp`; this module holds the
starts and the proposal / replay bookkeeping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.problem import Problem
from stmpc_verify.evidence.properties import lemma1_bound
from stmpc_verify.evidence.run import Example, run_example
from stmpc_verify.evidence.signals import PiecewiseSignal, zero
from stmpc_verify.evidence.worst_case_nlp import (
    OUTSIDE_RHO,
    Target,
    _build,
    _excess,
    targets,
)

#: Properties the optimiser targets (P2r, P3 and P4 are decided by the trigger's bookkeeping,
#: not by a state excursion the disturbance can maximise).
WORST_CASE_PROPERTIES: tuple[str, ...] = ("P1", "P2", "P5")
#: IPOPT iteration cap of one start (the result is only a proposal, replayed in any case).
MAX_ITER = 60




@dataclass
class StartResult:
    """One start: the target, the optimiser's predicted excess and the replayed one."""

    target: Target
    predicted: float
    replayed: float | None
    status: str
    signal: PiecewiseSignal | None = None
    example: Example | None = None

    def to_data(self) -> dict[str, Any]:
        t = self.target
        return {"mode": t.mode, "t0": t.j0 * t.info.get("h", 0.0),
                "t1": t.j1 * t.info.get("h", 0.0), "node": t.node,
                "predicted_excess": self.predicted, "replayed_excess": self.replayed,
                "status": self.status}


def _start_value(f: ca.Function, G: np.ndarray, nb: int, rng: np.random.Generator,
                 first: bool, direction: np.ndarray | None = None) -> np.ndarray:
    """Initial ``V``: the first start follows the objective's gradient at ``V = 0`` (the
    first-order maximiser over each block's ball; for a zero gradient, a random direction);
    the others are uniform draws in the ball."""
    nw = G.shape[1]
    M = G.T @ G + 1e-12 * np.eye(nw)
    if first and direction is not None:
        return np.repeat(np.asarray(direction, float)[:, None], nb, axis=1) * 0.999
    if first:
        Vs = ca.MX.sym("V", nw, nb)
        g = np.asarray(ca.Function("g", [Vs], [ca.gradient(f(Vs), Vs)])(np.zeros((nw, nb))))
        if np.linalg.norm(g) > 0:
            out = np.zeros((nw, nb))
            for b in range(nb):
                v = np.linalg.solve(M, g[:, b])
                nv = math.sqrt(max(float(v @ M @ v), 0.0))
                out[:, b] = v / nv if nv > 0 else 0.0
            return out * 0.999
    out = rng.standard_normal((nw, nb))
    for b in range(nb):
        nv = math.sqrt(max(float(out[:, b] @ M @ out[:, b]), 0.0))
        out[:, b] *= (rng.uniform() ** (1.0 / nw)) / nv if nv > 0 else 0.0
    return out * 0.999


def optimise(pb: Problem, design: Design, ex: Example, tg: Target, eta: float,
             rng: np.random.Generator, *, first: bool = False, block: int | None = None
             ) -> tuple[PiecewiseSignal, float, str]:
    """Maximise the target's excess over the disturbance (one start).

    Parameters
    ----------
    pb, design : Problem, Design
    ex : Example
        The nominal run (its log and trace).
    tg : Target
    eta : float
        Disturbance bound.
    rng : numpy.random.Generator
        The start's generator (initial guess).
    first : bool
        Start from the linearised maximiser instead of a random draw.
    block : int, optional
        Plant steps per disturbance block (default: one control period for windows longer
        than 50 plant steps, else one plant step).

    Returns
    -------
    signal : PiecewiseSignal
        The proposed disturbance over the whole run (zero outside the window).
    predicted : float
        The target's excess under that signal, by the optimiser's model.
    status : str
        IPOPT's return status (a failed solve still proposes its last iterate).
    """
    h = ex.result.log.t[1] - ex.result.log.t[0]
    m = round(pb.dt / h)
    if block is None:
        block = m if tg.j1 - tg.j0 > 50 else 1
    G = np.asarray(pb.model.G, float)
    opti, V, f, kind, thr, nb = _build(pb, design, ex, tg, eta, block)
    direction = _p2_direction(pb, design, ex.result.log.x_d[tg.j0]) if tg.prop == "P2" \
        else None
    opti.set_initial(V, _start_value(f, G, nb, rng, first, direction))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": MAX_ITER, "tol": 1e-8})
    try:
        s = opti.solve()
        Vv, status = np.asarray(s.value(V), float), "Solve_Succeeded"
    except RuntimeError:
        Vv = np.asarray(opti.debug.value(V), float)
        status = str(opti.stats().get("return_status", "failed"))
    Vv = Vv.reshape(pb.model.nw, nb)
    for b in range(nb):  # back inside the ball exactly (IPOPT may sit 1e-8 outside)
        g = float(np.linalg.norm(G @ Vv[:, b]))
        if g > 1.0:
            Vv[:, b] /= g
    Vv *= 1.0 - 1e-12
    predicted = _excess(kind, thr, float(f(Vv)))
    # plant step j samples w(j h): switching times at half steps are robust to rounding
    base = np.asarray(ex.signal.values[0], float)  # the nominal run's constant signal
    times = np.concatenate([[0.0], (tg.j0 + block * np.arange(nb) - 0.5) * h,
                            [(tg.j1 - 0.5) * h]])
    vals = np.vstack([base, (eta * Vv).T, base])
    if tg.j0 == 0:
        times, vals = times[1:], vals[1:]
        times[0] = 0.0
    return PiecewiseSignal(times, vals, G, eta, "worst-case"), predicted, status


def nominal(pb: Problem, design: Design, x0: np.ndarray, eta: float, duration: float,
            backend: str | None, worst: bool = True) -> Example:
    """The nominal run whose plan and trigger instants the optimiser starts from: under the
    constant disturbance ``eta`` along the P-norm's worst direction (``worst``; it makes the
    trigger fire as it would under a worst case, so more solves and instants ``t_{k+1}`` to
    target), else ``w = 0``. The optimised window replaces it between ``j0`` and ``j1``."""
    G = np.asarray(pb.model.G, float)
    if worst and eta > 0:
        xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
        w = _p2_direction(pb, design, xd0) * eta
        sig = PiecewiseSignal(np.zeros(1), w[None, :], G, eta, "worst-direction")
    else:
        sig = zero(G, eta)
    return run_example(pb, design, x0, sig, duration=duration, backend=backend,
                       properties=())


def worst_case_search(pb: Problem, design: Design, prop: str, eta: float, x0s: list[np.ndarray],
                      starts: int, seed: int, duration: float, backend: str | None = None
                      ) -> list[StartResult]:
    """``starts`` seeded starts of the optimiser for ``prop``, each replayed in closed loop.

    Parameters
    ----------
    pb, design : Problem, Design
    prop : {"P1", "P2", "P5"}
    eta : float
    x0s : list of arrays
        Candidate initial states (the first: the scenario's); the starts cycle through those
        whose nominal run has a target: the first start of a state takes the target nearest
        violation and the linearised maximiser, later ones a target and a point drawn with the
        start's generator.
    starts : int
        Number of starts (each: one optimisation and one closed-loop replay).
    seed : int
        Root of ``SeedSequence(seed).spawn(starts)`` (one generator per start).
    duration : float
        Run length.
    backend : str, optional
        OCP backend.

    Returns
    -------
    list of StartResult
        In start order; stops after the first start whose replay violates ``prop``.

    Raises
    ------
    ScenarioError
        ``prop`` is not one the optimiser targets.
    """
    if prop not in WORST_CASE_PROPERTIES:
        raise ScenarioError("--method", f"the worst case targets {WORST_CASE_PROPERTIES}, "
                            f"not {prop}")
    gens = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(starts)]
    runs: dict[int, tuple[Example | None, list[Target]]] = {}

    def run_of(k: int) -> tuple[Example | None, list[Target]]:
        if k not in runs:
            try:
                ex0 = nominal(pb, design, x0s[k], eta, duration, backend)
            except ScenarioError:
                runs[k] = (None, [])
            else:
                runs[k] = (ex0, targets(pb, design, ex0, prop))
        return runs[k]

    out: list[StartResult] = []
    k = -1
    for i in range(starts):
        # the next initial state whose nominal run has a target (cycling; none: stop)
        for _ in range(len(x0s)):
            k = (k + 1) % len(x0s)
            ex0, tgs = run_of(k)
            if tgs:
                break
        else:
            break
        assert ex0 is not None
        first = all(r.example is None or not np.array_equal(r.example.x0, x0s[k])
                    for r in out)
        rng = gens[i]
        if not first:
            tg = tgs[int(rng.integers(len(tgs)))]
        elif prop == "P5" and k >= 1:  # an input-worst start state: push that input further
            tg = next((t for t in tgs if t.mode == "input" and t.node == (k - 1) // 2
                       and t.sign == (1.0 if (k - 1) % 2 == 0 else -1.0)), tgs[0])
        else:
            tg = _best_nominal(tgs, ex0, pb, design)
        sig, pred, status = optimise(pb, design, ex0, tg, eta, rng, first=first)
        ex = run_example(pb, design, x0s[k], sig, duration=duration, backend=backend,
                         properties=(prop,))
        rep = ex.evidence.results[prop]
        out.append(StartResult(tg, pred, rep.excess, status, sig, ex))
        if rep.violated:
            break
    return out


def _best_nominal(tgs: list[Target], ex: Example, pb: Problem, design: Design) -> Target:
    """The target closest to violation in the nominal run (a start's default target); for P2
    the plant step where a constant disturbance along the P-norm's worst direction comes
    closest to the bound."""
    log = ex.result.log
    if tgs[0].prop == "P5":
        st = [t for t in tgs if t.mode == "state"]
        return max(st, key=lambda t: float(log.V[t.j1])) if st else tgs[0]
    if tgs[0].prop == "P2":
        h = log.t[1] - log.t[0]
        j0 = tgs[0].j0
        w = _p2_direction(pb, design, log.x_d[j0]) * ex.signal.eta
        x = np.array(log.x[j0], float)
        xh = np.array(log.x[j0], float)
        w0 = np.zeros(pb.model.nw)
        best, arg = -math.inf, tgs[-1]
        by_j1 = {t.j1: t for t in tgs}
        for j in range(j0, max(by_j1) ):
            x = np.asarray(pb.plant_step(x, log.u[j], w)).ravel()
            xh = np.asarray(pb.plant_step(xh, log.u[j], w0)).ravel()
            if j + 1 in by_j1:
                B = float(np.atleast_1d(lemma1_bound(design, 0.0, np.array([(j + 1 - j0) * h])))[0])
                v = design.norm_P(pb, x - xh, log.x_d[j + 1]) - B
                if v > best:
                    best, arg = v, by_j1[j + 1]
        return arg
    return max(tgs, key=lambda t: t.node == t.info["sol"].u.shape[0])


def _p2_direction(pb: Problem, design: Design, xd: np.ndarray) -> np.ndarray:
    """The ``w`` with ``||G w|| = 1`` maximising ``||T(x_d) G w||_P``."""
    from stmpc_verify.evidence.signals import worst_direction

    T = design.frame_matrix(pb, xd)
    return worst_direction(np.asarray(pb.model.G, float), T.T @ design.P @ T)


def initial_states(pb: Problem, design: Design, prop: str, x0: np.ndarray,
                   box: tuple[list[float], list[float]] | None = None,
                   rho: float = 0.99) -> list[np.ndarray]:
    """The optimiser's initial states: the scenario's ``x0`` (for P1 and P2, when it is inside
    ``X_r`` and so solves no OCP, followed by states at ``2 r`` along the eigenvectors of ``P``,
    stiffest first); for P5 followed by the states on
    ``rho`` times the boundary of ``X_r`` where ``tau_d + kappa`` is closest to each input
    bound (``e = +-rho r P^{-1} k_i / ||k_i||_{P^{-1}}``, ``k_i`` the i-th row of ``K``;
    the first-order worst case of H4), clipped into the certificate's box."""
    out = [np.asarray(x0, float)]
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    T = design.frame_matrix(pb, xd0)
    if prop != "P5":
        e0 = T @ pb.errors.error(out[0], xd0)
        if float(e0 @ design.P @ e0) > design.r ** 2:
            return out
        # x0 inside X_r solves no OCP: start outside, at 2 r along P's eigenvectors
        _, vecs = np.linalg.eigh(design.P)
        for v in vecs.T[::-1]:
            xe = T.T @ (OUTSIDE_RHO * design.r * v / math.sqrt(float(v @ design.P @ v)))
            if box is not None:
                xe = np.clip(xe, box[0], box[1])
            out.append(xd0 + xe)
        return out
    Pinv = np.linalg.inv(design.P)
    for k in design.K:
        v = Pinv @ k
        nv = math.sqrt(max(float(k @ v), 1e-300))
        for sg in (1.0, -1.0):
            xe = T.T @ (sg * rho * design.r * v / nv)
            if box is not None:
                xe = np.clip(xe, box[0], box[1])
            out.append(xd0 + xe)
    return out
