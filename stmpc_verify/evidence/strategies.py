"""Hypothesis strategies of the evidence suite (docs/evidence.md §2): initial error states in
and outside ``X_r`` and admissible disturbance signals (``||G w(t)|| <= eta`` at every instant).

Used by the property tests (``tests/property``) and by the falsifier's randomised search
(:mod:`stmpc_verify.evidence.falsify`), so both explore the same space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.evidence import signals
from stmpc_verify.evidence.signals import PiecewiseSignal


@dataclass(frozen=True)
class Space:
    """What to draw: the problem, the design, the plant's ``eta``, the run length and the
    range of ``||e(0)||_P / r`` (``rho_max``; values ``<= 1`` start inside ``X_r``)."""

    problem: Problem
    design: Design
    eta: float
    duration: float
    rho_max: float = 6.0
    box: tuple[list[float], list[float]] | None = None
    #: The scenario's initial state: when it lies outside ``X_r``, initial states are also
    #: drawn near it (docs/evidence.md §2); draws where the hard OCP is infeasible are rejected.
    near: np.ndarray | None = None


def initial_state(space: Space, rho: float, direction: np.ndarray) -> np.ndarray:
    """``x0 = x_d(0) + T(x_d)^T e`` with ``||e||_P = rho r`` along ``direction``; the
    inertial error clipped into ``space.box`` when one is given."""
    pb, d = space.problem, space.design
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    v = np.asarray(direction, float)
    nv = float(np.sqrt(max(v @ d.P @ v, 0.0)))
    if nv == 0.0:
        v, nv = np.eye(v.size)[0], float(np.sqrt(d.P[0, 0]))
    e = v * (rho * d.r / nv)
    xe = d.frame_matrix(pb, xd0).T @ e
    if space.box is not None:
        xe = np.clip(xe, space.box[0], space.box[1])
    return xd0 + xe


def near_state(space: Space, scale: float, direction: np.ndarray,
               spread: float = 0.1) -> np.ndarray | None:
    """``x0 = x_d(0) + T^T (scale e_0 + spread ||e_0||_P u)`` near the scenario's initial
    error ``e_0`` (``u`` along ``direction`` with ``||u||_P = 1``), clipped into the box;
    ``None`` when the scenario's ``x0`` is inside ``X_r`` (nothing to draw near)."""
    pb, d = space.problem, space.design
    if space.near is None:
        return None
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    T = d.frame_matrix(pb, xd0)
    e0 = T @ pb.errors.error(np.asarray(space.near, float), xd0)
    n0 = float(np.sqrt(max(e0 @ d.P @ e0, 0.0)))
    if n0 <= d.r:
        return None
    v = np.asarray(direction, float)
    nv = float(np.sqrt(max(v @ d.P @ v, 0.0)))
    u = v / nv if nv > 0 else np.zeros_like(v)
    xe = T.T @ (scale * e0 + spread * n0 * u)
    if space.box is not None:
        xe = np.clip(xe, space.box[0], space.box[1])
    return xd0 + xe


def x0_strategy(space: Space) -> st.SearchStrategy[np.ndarray]:
    """Initial states outside ``X_r`` (drawn first), inside it, near its boundary and, when
    the scenario's ``x0`` is outside ``X_r``, near that ``x0`` (scaled by ``[lo, 1]``,
    ``lo = max(0.5, 1.05 r / ||e_0||_P)`` so the scaled state stays outside ``X_r``, spread
    10 %; these exercise the OCP path, P1 and P3, on designs certified for that start). The
    hard OCP may be infeasible at a draw: the caller rejects it (bounded)."""
    nx = space.problem.model.nx
    unit = st.floats(-1.0, 1.0, allow_nan=False)
    vec = st.lists(unit, min_size=nx, max_size=nx)
    rho = st.one_of(st.floats(1.05, space.rho_max), st.floats(0.0, 1.0), st.floats(0.9, 1.0))
    ball = st.builds(lambda rho, v: initial_state(space, rho, np.array(v)), rho, vec)
    x_near = near_state(space, 1.0, np.zeros(nx))
    if x_near is None:
        return ball
    pb, d = space.problem, space.design
    xd0 = np.asarray(pb.reference.state(0.0), float).ravel()
    e0 = d.to_frame(pb, pb.errors.error(np.asarray(space.near, float), xd0), xd0)
    lo = min(1.0, max(0.5, 1.05 * d.r / float(np.sqrt(e0 @ d.P @ e0))))  # stay outside X_r
    near = st.builds(lambda s, v: near_state(space, s, np.array(v)), st.floats(lo, 1.0), vec)
    return st.one_of(near, ball)


def signal_strategy(space: Space) -> st.SearchStrategy[PiecewiseSignal]:
    """Piecewise constant with random switching times, bang-bang along the P-norm's worst
    direction, sinusoids, and zero."""
    pb, d, eta, dur = space.problem, space.design, space.eta, space.duration
    G = np.asarray(pb.model.G, float)
    nw = G.shape[1]
    h = pb.scenario.simulation.plant_step
    times = st.lists(st.floats(0.0, dur, allow_nan=False), min_size=0, max_size=8).map(
        lambda ts: np.unique(np.concatenate([[0.0], np.round(np.asarray(ts) / h) * h])))
    unit = st.floats(-1.0, 1.0, allow_nan=False)

    @st.composite
    def pw(draw: st.DrawFn) -> PiecewiseSignal:
        ts = draw(times)
        dirs = np.array([draw(st.lists(unit, min_size=nw, max_size=nw)) for _ in ts])
        radii = np.array([draw(st.floats(0.0, 1.0)) for _ in ts])
        return signals.piecewise(G, eta, ts, dirs, radii)

    @st.composite
    def bb(draw: st.DrawFn) -> PiecewiseSignal:
        ts = draw(times)
        sg = np.array([draw(st.sampled_from([1.0, -1.0])) for _ in ts])
        return signals.bang_bang(G, d.P, eta, ts, sg)

    sin = st.builds(lambda om, ph, v: signals.sinusoid(G, eta, dur, h, om, ph, np.array(v)),
                    st.floats(0.05, 20.0), st.floats(0.0, 2 * np.pi),
                    st.lists(unit, min_size=nw, max_size=nw).filter(lambda v: any(v)))
    return st.one_of(bb(), pw(), sin, st.just(signals.zero(G, eta)))


def example_strategy(space: Space) -> st.SearchStrategy[tuple[np.ndarray, PiecewiseSignal]]:
    return st.tuples(x0_strategy(space), signal_strategy(space))
