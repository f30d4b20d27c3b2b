"""Reach-design search: scenario variants along the (horizon, initial offset) trade-off.

docs/bound-forms.md §7.1. A *reach variant* of a scenario keeps its model, reference, weights
and disturbance shape, and changes only the design levers of a one-step (``N = 1``) design:

* the horizon ``T`` (= ``horizon.control_period``),
* the initial state at a fraction ``f`` of the paper's offset,
  ``x0 = x_d(0) + f (x0_paper - x_d(0))`` (:func:`fraction_x0`),
* ``terminal.alpha`` by the scenario's own rule ``alpha = exp(-c* delta_s / 2)``
  (:func:`alpha_rule`; A3 then holds with ``delta_min = delta_s``),
* ``lipschitz.box_halfwidth`` as the exact bounding box of the reachable-error ellipsoid
  ``{||e||_P <= r + d (N - 1)}`` over the reference rotations, + 2 % (:func:`ellipsoid_box`;
  the ``lipschitz.set`` check verifies it).

``alpha`` and the box depend on the design (``c*``, ``P``, ``r``), the design does not depend
on ``x0``: :func:`largest_fraction` bisects ``f`` with the certify pipeline's own H5 stage
(same seed) and the ``x0``-in-box condition on a fixed design; the caller confirms the result
with a full ``certify`` run (``scripts/reach_search.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem, build
from stmpc_verify.core.scenario import Scenario
from stmpc_verify.offline.conditions.lipschitz import ellipsoid_extents as extents

#: Relative margin of the Lipschitz box over the exact ellipsoid extents.
BOX_MARGIN = 0.02
#: Time-grid points for the ellipsoid extents (the ``lipschitz.set`` check uses
#: :data:`stmpc_verify.offline.certify.lipschitz_stage.SET_TIMES`).
BOX_TIMES = 4001


def fraction_x0(problem: Problem, paper_x0: np.ndarray, f: float) -> list[float]:
    """``x_d(0) + f (x0_paper - x_d(0))`` (the reach scenarios' initial state).

    Parameters
    ----------
    problem : Problem
        Any problem of the scenario (supplies the reference ``x_d``).
    paper_x0 : array
        The paper's initial state.
    f : float
        Fraction of the paper's initial offset, ``0 <= f <= 1``.

    Returns
    -------
    list of float
    """
    xd0 = np.asarray(problem.reference.state(np.array([0.0]))).reshape(-1)
    return [float(v) for v in xd0 + f * (np.asarray(paper_x0, float) - xd0)]


def alpha_rule(c_star: float, delta_s: float, decimals: int = 6) -> float:
    """``alpha = exp(-c* delta_s / 2)`` rounded up to ``decimals`` (the reach scenarios' rule:
    Assumption 3, docs/math.md §7, holds with ``delta_min = delta_s``).

    Parameters
    ----------
    c_star : float
        ``lambda_min(P^-1 Q)`` of the design.
    delta_s : float
        The sensor period ``trigger.sampling_period``.
    decimals : int
        Rounding of the shipped value.

    Returns
    -------
    float
    """
    # rounded *up*: a rounded-down alpha would need delta_min > delta_s in Assumption 3
    scale = 10.0 ** decimals
    return math.ceil(math.exp(-c_star * delta_s / 2.0) * scale * (1 - 1e-15)) / scale


def ellipsoid_extents(problem: Problem, design: Design, rho: float,
                      n_times: int = BOX_TIMES) -> np.ndarray:
    """Half-extents ``max_t rho sqrt((T(t)^T P^-1 T(t))_ii)`` of the error ellipsoid
    ``{||T(t) x_e||_P <= rho}`` over the reference rotations ``T(t) = T(x_d(t))``, the
    maximum over ``n_times`` points of ``[0, simulation.duration + T]`` (exact per point; the
    ``lipschitz.set`` check verifies the box; docs/bound-forms.md §7.1).

    Parameters
    ----------
    problem : Problem
    design : Design
        Supplies ``P`` and the frame.
    rho : float
        P-norm radius (``r + d (N - 1)``, :func:`stmpc_verify.offline.conditions.lipschitz.
        reachable_radius`).
    n_times : int
        Points of the time grid.

    Returns
    -------
    numpy.ndarray
        ``(nx,)`` half-extents.
    """
    from stmpc_verify.offline.certify.lipschitz_stage import reference_frames

    _, _, frames = reference_frames(problem, design, n_times)
    return extents(design.P, frames, rho).max(axis=0)


def ellipsoid_box(problem: Problem, design: Design, rho: float, *,
                  margin: float = BOX_MARGIN, digits: int = 4) -> list[float]:
    """``lipschitz.box_halfwidth``: :func:`ellipsoid_extents` ``x (1 + margin)``, rounded
    *up* to ``digits`` significant digits (the box never shrinks below the margin).

    Returns
    -------
    list of float
    """
    ext = ellipsoid_extents(problem, design, rho) * (1.0 + margin)
    out = []
    for v in ext:
        scale = 10.0 ** (digits - 1 - math.floor(math.log10(v)))
        out.append(float(math.ceil(v * scale * (1 - 1e-12)) / scale))
    return out


def reach_variant(base: Scenario, *, T: float, x0: list[float] | None = None,
                  alpha: float | None = None, box: list[float] | None = None,
                  eta: float | None = None, name: str | None = None) -> Scenario:
    """The one-step (``N = 1``) variant of ``base`` with horizon ``T = control_period``.

    Parameters
    ----------
    base : Scenario
    T : float
        Horizon and control period (a whole number of plant steps; checked by
        :func:`stmpc_verify.core.problem.build`).
    x0, alpha, box, eta : optional
        ``x0``, ``terminal.alpha``, ``lipschitz.box_halfwidth``, ``disturbance.eta``
        (unchanged when ``None``).
    name : str, optional
        Scenario name (default ``base.name``).

    Returns
    -------
    Scenario
    """
    up: dict[str, Any] = {"horizon.T": float(T), "horizon.control_period": float(T)}
    if x0 is not None:
        up["x0"] = [float(v) for v in x0]
    if alpha is not None:   # r is the toolkit's initial value; d follows (d = alpha r)
        up["terminal.alpha"] = float(alpha)
        up["terminal.d"] = float(alpha) * float(base.terminal.r)
    if box is not None:
        up["lipschitz.box_halfwidth"] = [float(v) for v in box]
    if eta is not None:
        up["disturbance.eta"] = float(eta)
    if name is not None:
        up["name"] = name
    return base.with_updates(up)


def x0_in_box(problem: Problem, box: list[float]) -> bool:
    """Whether the initial error ``x0 - x_d(0)`` lies in the reference box ``|z_i| <= h_i``
    (the ``x0`` part of ``lipschitz.set``).

    Parameters
    ----------
    problem : Problem
        Supplies ``x0`` and the reference.
    box : list of float
        Half-widths ``h``.

    Returns
    -------
    bool
    """
    e0 = problem.error(problem.x0, 0.0)
    return bool(np.all(np.abs(e0) <= np.asarray(box, float)))


def h5_holds(problem: Problem, design: Design, seed: int) -> tuple[bool, dict[str, Any]]:
    """The certify pipeline's H5 stage (hard OCP feasible at ``x0``, multi-start) on a fixed
    design, with the seed ``certify(seed=seed)`` gives it.

    Returns
    -------
    (bool, dict)
        Verdict ``holds`` and the check's data (feasible starts, slack).
    """
    from stmpc_verify.offline.certify.common import seeds
    from stmpc_verify.offline.certify.h5_stage import h5_checks

    chk = h5_checks(problem, design, seeds(seed, 3)[1]).checks[-1]
    return chk.verdict == "holds", {"value": chk.value, "data": chk.data}


def largest_fraction(ok: Callable[[int], bool], hi: int, lo: int = 0) -> int:
    """Largest integer ``k`` in ``[lo, hi]`` with ``ok(k)``, by bisection, assuming ``ok`` is
    monotone (true up to a switch, false after it); ``ok(lo)`` is assumed true.

    Parameters
    ----------
    ok : callable
        Predicate on the integer step (e.g. ``f = k / 1000``).
    hi, lo : int
        Bracket.

    Returns
    -------
    int
        ``lo`` if ``ok`` fails everywhere above it.
    """
    if ok(hi):
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def fraction_variant_ok(base: Scenario, design: Design, *, T: float, paper_x0: np.ndarray,
                        box: list[float], alpha: float, seed: int
                        ) -> Callable[[float], tuple[bool, dict[str, Any]]]:
    """A predicate ``f -> (ok, info)``: ``x0`` at fraction ``f`` lies in the box and H5 holds
    there (:func:`h5_holds`) for the fixed ``design``.

    Parameters
    ----------
    base : Scenario
        The scenario the variants are built from (:func:`reach_variant`).
    design : Design
        The fixed design (it does not depend on ``x0``).
    T : float
        Horizon and control period.
    paper_x0 : numpy.ndarray
        The paper's initial state.
    box : list of float
        ``lipschitz.box_halfwidth`` of the variants.
    alpha : float
        ``terminal.alpha`` of the variants.
    seed : int
        The ``certify`` seed whose H5 stage is reproduced.

    Returns
    -------
    callable
        ``f -> (bool, dict)``.
    """
    ref_problem = build(reach_variant(base, T=T, alpha=alpha, box=box))

    def check(f: float) -> tuple[bool, dict[str, Any]]:
        x0 = fraction_x0(ref_problem, paper_x0, f)
        pb = build(reach_variant(base, T=T, x0=x0, alpha=alpha, box=box))
        inside = x0_in_box(pb, box)
        if not inside:
            return False, {"f": f, "x0_in_box": False}
        ok, info = h5_holds(pb, design, seed)
        return ok, {"f": f, "x0_in_box": True, "h5": ok, **info}

    return check
