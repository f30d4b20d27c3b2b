"""The symbolic transcriptions of the falsifier's worst case (docs/evidence.md §7): the targets
of P1, P2 and P5 on a nominal run, and the CasADi ``Opti`` problem that maximises one of them
over piecewise-constant disturbances with ``||G w_b|| <= eta``; the search that drives it is
:mod:`.worst_case`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.evidence.properties import lemma1_bound
from stmpc_verify.evidence.run import Example

#: ``||e(0)||_P / r`` of the P1/P2 initial states when the scenario's ``x0`` is inside X_r.
OUTSIDE_RHO = 2.0


#: Terminal-phase window of P5 (control periods after the switch).
P5_PERIODS = 10


@dataclass
class Target:
    """What one start maximises: plant steps ``j0..j1`` carry the optimised disturbance."""

    prop: str
    mode: str          # "state" | "input" (P5), "c10" (P1), "growth" (P2)
    j0: int
    j1: int
    node: int = 0      # P1: candidate node; P5 input: component
    sign: float = 1.0  # P5 input: +1 upper bound, -1 lower bound
    info: dict[str, Any] = field(default_factory=dict)


def _error_sx(pb: Problem, x, xd):  # noqa: ANN001,ANN202 - CasADi
    """Symbolic ``x - x_d`` with the angle states wrapped smoothly (as ``ErrorSystem.error``)."""
    from stmpc_verify.core.error import wrap_angle_sx

    e = x - ca.DM(xd)
    if not pb.model.angle_states:
        return e
    parts = [wrap_angle_sx(e[i]) if i in pb.model.angle_states else e[i]
             for i in range(pb.model.nx)]
    return ca.vertcat(*parts)


def _pnorm2(pb: Problem, design: Design, xe, xd):  # noqa: ANN001,ANN202 - CasADi
    """Symbolic ``||T(x_d) x_e||_P^2`` (``x_d`` numeric)."""
    e = ca.mtimes(ca.DM(design.frame_matrix(pb, xd)), xe)
    return ca.bilin(ca.DM(design.P), e, e)


def _kappa_sx(pb: Problem, design: Design, x, t: float):  # noqa: ANN001,ANN202 - CasADi
    """Symbolic ``tau_d(t) + kappa(x_e)`` (unsaturated) at time ``t``."""
    xd = np.asarray(pb.reference.state(t), float).ravel()
    ud = np.asarray(pb.reference.input(t), float).ravel()
    Kt = design.K @ design.frame_matrix(pb, xd)
    return ca.DM(ud) - ca.mtimes(ca.DM(Kt), _error_sx(pb, x, xd))


def targets(pb: Problem, design: Design, ex: Example, prop: str) -> list[Target]:
    """Every instant of the nominal run ``ex`` the optimiser can target for ``prop``."""
    log, h = ex.result.log, ex.result.log.t[1] - ex.result.log.t[0]
    n, m = log.t.size - 1, round(pb.dt / h)
    s = round(pb.scenario.trigger.sampling_period / h)
    trace = ex.trace
    out: list[Target] = []
    info = {"h": h}
    if prop == "P5":
        sw = ex.result.summary.get("dual_mode_switch")
        if sw is None:
            return out
        j0 = int(round(sw / h))
        for p in range(1, P5_PERIODS + 1):
            j1 = j0 + p * m
            if j1 > n:
                break
            out.append(Target("P5", "state", j0, j1, info=info))
            for i in range(pb.model.nu):
                for sg in (1.0, -1.0):
                    out.append(Target("P5", "input", j0, j1, node=i, sign=sg, info=info))
        return out
    solves = [r for r in trace if r["kind"] == "solve"]
    for k, a in enumerate(solves):
        sol = a["sol"]
        if sol is None or a["soft"]:
            continue
        ja = a["j"]
        if prop == "P2":
            first = next((r for r in trace if r["kind"] == "sample" and r["jk"] == ja
                          and r["i"] == 0), None)
            if first is None:
                continue
            j_next = min(ja + first["next_steps"] * s, n, ja + round(design.T / h))
            out += [Target("P2", "growth", ja, j1, info=dict(info, sol=sol))
                    for j1 in range(ja + 1, j_next + 1)]
        elif prop == "P1":
            b = solves[k + 1] if k + 1 < len(solves) else None
            sw = ex.result.summary.get("dual_mode_switch")
            j_end = b["j"] if b is not None else (n if sw is None else int(round(sw / h)))
            N = sol.u.shape[0]
            qs = [q for q in range(ja + m, min(j_end, ja + N * m) + 1, m) if q <= n]
            if b is not None and (b["j"] - ja) % m != 0 and b["j"] <= n:
                qs.append(b["j"])  # t_{k+1} off the control grid: the exact candidate
            for q in qs:
                mode = "c10" if (q - ja) % m == 0 else "c10x"
                out += [Target("P1", mode, ja, q, node=jn, info=dict(info, sol=sol))
                        for jn in range(1, N + 1)]
    return out


def _build(pb: Problem, design: Design, ex: Example, tg: Target, eta: float, block: int):  # noqa: ANN202,C901,PLR0915
    """The Opti problem of one target: ``(opti, V, objective expression, scale, nominal)``."""
    log = ex.result.log
    h = log.t[1] - log.t[0]
    m = round(pb.dt / h)
    nw = pb.model.nw
    G = np.asarray(pb.model.G, float)
    nb = max(1, math.ceil((tg.j1 - tg.j0) / block))
    opti = ca.Opti()
    V = opti.variable(nw, nb)  # w = eta V, ||G v_b|| <= 1
    for b in range(nb):
        opti.subject_to(ca.sumsqr(ca.mtimes(ca.DM(G), V[:, b])) <= 1.0)
    step = pb.plant_step
    lb, ub = ca.DM(pb.model.u_lb), ca.DM(pb.model.u_ub)
    x = ca.DM(log.x[tg.j0])
    u_hold = None
    u_at_j1 = None
    for j in range(tg.j0, tg.j1):
        w = eta * V[:, (j - tg.j0) // block]
        if tg.prop == "P5":
            if (j - tg.j0) % m == 0:
                u_hold = ca.fmin(ca.fmax(_kappa_sx(pb, design, x, j * h), lb), ub)
            u = u_hold
        else:
            u = ca.DM(log.u[j])  # the plan's inputs, open loop until the next event
        x = step(x, u, w)
    xd1 = log.x_d[tg.j1]
    if tg.prop == "P5" and tg.mode == "state":
        q = _pnorm2(pb, design, _error_sx(pb, x, xd1), xd1)
        kind = "quad"
        thr = design.r
    elif tg.prop == "P5":
        u_at_j1 = _kappa_sx(pb, design, x, tg.j1 * h)
        bnd = pb.model.u_ub[tg.node] if tg.sign > 0 else -pb.model.u_lb[tg.node]
        q = tg.sign * u_at_j1[tg.node] - bnd
        kind, thr = "lin", 0.0
    elif tg.prop == "P2":
        xh = ca.DM(ex_xhat(pb, log, tg.j0, tg.j1))
        q = _pnorm2(pb, design, x - xh, log.x_d[tg.j1])
        kind = "quad"
        thr = float(np.atleast_1d(lemma1_bound(design, 0.0, np.array([(tg.j1 - tg.j0) * h])))[0])
    else:  # P1: the candidate from the true state at the control node j1
        sol = tg.info["sol"]
        N, dt = sol.u.shape[0], sol.dt
        xh = ca.DM(ex_xhat(pb, log, tg.j0, tg.j1))
        lim = (design.r - design.d) * math.exp(-design.growth
                                               * (sol.t0 + design.T - tg.j1 * h))
        opti.subject_to(_pnorm2(pb, design, x - xh, log.x_d[tg.j1]) <= lim ** 2)
        t_next, t_end = tg.j1 * h, sol.t0 + N * dt
        X = x
        w0 = ca.DM.zeros(nw)
        # on the control grid the OCP's discretisation (candidate()); off the grid plant
        # steps with kappa updated every step (candidate_exact())
        n_steps, ds, stepper = ((tg.node, dt, pb.step) if tg.mode == "c10"
                                else (tg.node * m, h, step))
        for q_ in range(n_steps):
            sq = t_next + q_ * ds
            if sq < t_end - 1e-9 * ds:  # the plan's remaining inputs, then kappa
                kk = int(math.floor((sq - sol.t0) / dt + 1e-9))
                U = ca.DM(np.clip(sol.u[kk], pb.model.u_lb, pb.model.u_ub))
            else:
                U = _kappa_sx(pb, design, X, sq)
            X = stepper(X, U, w0)
        xdn = np.asarray(pb.reference.state(t_next + tg.node * dt), float).ravel()
        q = _pnorm2(pb, design, _error_sx(pb, X, xdn), xdn)
        kind, thr = "quad", design.d * N / tg.node
    f = ca.Function("wc_obj", [V], [q])
    q0 = float(f(np.zeros((nw, nb))))
    if kind == "quad":
        scale = eta * (2.0 * math.sqrt(max(q0, 0.0)) + eta)
    else:
        scale = eta
    scale = max(scale, 1e-300)
    opti.minimize(-(q - q0) / scale)
    return opti, V, f, kind, thr, nb


def ex_xhat(pb: Problem, log, j0: int, j1: int) -> np.ndarray:  # noqa: ANN001
    """Nominal prediction ``x_hat(t_{j1}; t_{j0})`` under the logged inputs."""
    w0 = np.zeros(pb.model.nw)
    x = np.array(log.x[j0], float)
    for q in range(j0, j1):
        x = np.asarray(pb.plant_step(x, log.u[q], w0)).ravel()
    return x


def _excess(kind: str, thr: float, q: float) -> float:
    return (math.sqrt(max(q, 0.0)) - thr) if kind == "quad" else q - thr
