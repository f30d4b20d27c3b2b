"""The Lipschitz constant the trigger uses (Lemma 1, docs/math.md §5, §6).

A sampled slope ``||f(a) - f(b)||_P / ||a - b||_P`` is a lower bound on the true constant, so a
constant below the largest sampled slope is not a Lipschitz constant (a definite failure).
"""

from __future__ import annotations

import math

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence, inconclusive_check, make_check

_EQ = "Lemma 1 (l_f), [39]; docs/math.md §5, §6"


def lipschitz_validity(*, L: float, source: str, sampled_max: float | None,
                       sound: float | None, samples: int | None = None,
                       seed: int | None = None) -> Check:
    """The trigger's ``L`` is a Lipschitz constant of ``f_e`` in the P-norm on the operating
    set: ``L >= sampled slope`` (necessary), ``L >= sound bound`` (sufficient)."""
    title = "L used by the trigger is a P-norm Lipschitz constant on the operating set"
    if sampled_max is None:
        return inconclusive_check(id="lipschitz.valid", condition="lipschitz",
                                  form="toolkit", title=title, equation=_EQ,
                                  formula="L >= max sampled slope", sense=">=",
                                  method="lipschitz report",
                                  reason="no sampled Lipschitz estimate available")
    if L < sampled_max:
        return make_check(id="lipschitz.valid", condition="lipschitz", form="toolkit",
                          title=title, equation=_EQ, formula="L >= max sampled slope",
                          value=L, threshold=sampled_max, sense=">=",
                          evidence=Evidence.SAMPLED, method=f"L from {source}",
                          samples=samples, seed=seed,
                          note="a sampled slope exceeds L: L is not a Lipschitz constant")
    if sound is not None and L >= sound * (1 - 1e-12):
        return make_check(id="lipschitz.valid", condition="lipschitz", form="toolkit",
                          title=title, equation=_EQ, formula="L >= sound upper bound",
                          value=L, threshold=sound, sense=">=", evidence=Evidence.SOUND,
                          method=f"L from {source}", samples=samples, seed=seed, rtol=1e-12,
                          data={"sampled_max": sampled_max})
    return make_check(id="lipschitz.valid", condition="lipschitz", form="toolkit",
                      title=title, equation=_EQ, formula="L >= max sampled slope",
                      value=L, threshold=sampled_max, sense=">=", evidence=Evidence.SAMPLED,
                      method=f"L from {source}", samples=samples, seed=seed,
                      note=("" if sound is None else
                            f"below the sound bound {sound:.4g}: validity only sampled"),
                      data={"sound": sound})


def lipschitz_paper_value(*, l_f: float, sampled_max: float | None,
                          sound: float | None) -> Check:
    """The paper's ``l_f = 1.86`` read as ``L_P`` (the paper uses it in exponents that multiply
    P-norms, docs/math.md §5) against the toolkit's constants."""
    title = "The paper's l_f is a P-norm Lipschitz constant"
    if sampled_max is None:
        return inconclusive_check(id="lipschitz.paper", condition="lipschitz", form="paper",
                                  title=title, equation=_EQ, formula="l_f >= max sampled L_P",
                                  sense=">=", method="lipschitz report",
                                  reason="no sampled Lipschitz estimate available")
    ev = Evidence.SOUND if (sound is not None and l_f >= sound) else Evidence.SAMPLED
    return make_check(id="lipschitz.paper", condition="lipschitz", form="paper", title=title,
                      equation=_EQ, formula="l_f >= max sampled slope of f_e in the P-norm",
                      value=l_f, threshold=sampled_max, sense=">=", evidence=ev,
                      method="paper value vs sampled L_P", data={"sound": sound})


def reachable_radius(r: float, d: float, N: int) -> float:
    """P-norm radius of the error set the closed loop can reach at OCP grid nodes once the
    first OCP is feasible: ``||x_e(s_j)||_P <= d N / j + (r - d) <= r + d (N - 1)``
    (constraint (10) at node ``j >= 1`` plus the trigger margin ``(r - d)`` of step (20);
    ``X_r`` itself (radius ``r``) is robustly invariant under ``kappa`` by H3)."""
    return r + d * (N - 1)


def ellipsoid_extents(P: np.ndarray, frames: np.ndarray, rho: float) -> np.ndarray:
    """Half-extents ``rho sqrt((T^T P^-1 T)_ii)`` of the inertial image ``T^T e`` of the
    P-ellipsoid ``{||e||_P <= rho}`` along each coordinate, for every frame ``T`` (exact per
    frame; constraint (10), docs/math.md §5).

    Parameters
    ----------
    P : (nx, nx) array
    frames : (n_t, nx, nx) array
        ``T(t)``.
    rho : float

    Returns
    -------
    (n_t, nx) array
    """
    Pinv = np.linalg.inv(P)
    return np.array([rho * np.sqrt(np.clip(np.diag(T.T @ Pinv @ T), 0, None)) for T in frames])


def operating_set_containment(*, P: np.ndarray, frames: np.ndarray, rho: float,
                              lower: np.ndarray, upper: np.ndarray, centers: np.ndarray,
                              x0_point: np.ndarray, times: np.ndarray) -> Check:
    """The Lipschitz constants hold on the operating set only: the set must contain the errors
    the proofs apply them to (docs/math.md §5: Lemma 1 is a bound on ``x(s) - x_hat(s)`` inside the
    set).  Checks, for every time ``t`` of the grid, that the inertial image ``T(t)^T e`` of the
    P-ellipsoid ``{||e||_P <= rho}`` (``rho`` from :func:`reachable_radius`), centred at
    ``centers[t]``, lies in ``[lower, upper]``, and that the initial point does.

    The extent of the ellipsoid along coordinate ``i`` is exact,
    ``rho sqrt((T^T P^-1 T)_ii)``; the check is ``sampled`` because it covers the grid times
    and the constraint-(10) nodes, not the excursions between nodes.

    Parameters
    ----------
    frames : (n_t, nx, nx) array
        ``T(t)`` (identity for the inertial frame).
    lower, upper : (nx,) or (n_t, nx) arrays
        The box (error box for a ``reference-box`` set, absolute box otherwise).
    centers : (n_t, nx) array
        Zero for a ``reference-box`` set, ``x_d(t)`` for an ``absolute-box`` set.
    x0_point : (nx,) array
        The initial error (``reference-box``) or initial state (``absolute-box``).
    """
    ext = ellipsoid_extents(P, frames, rho)
    lo = np.broadcast_to(lower, ext.shape)
    hi = np.broadcast_to(upper, ext.shape)
    room_hi, room_lo = hi - centers, centers - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.maximum(np.where(room_hi > 0, ext / room_hi, np.inf),
                           np.where(room_lo > 0, ext / room_lo, np.inf))
    worst = float(np.max(ratio))
    k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    lo0, hi0 = np.asarray(lo[0]), np.asarray(hi[0])
    x0_in = bool(np.all(x0_point >= lo0) and np.all(x0_point <= hi0))
    value = worst if x0_in else max(worst, math.inf)
    note = (f"worst coordinate {int(i)} at t = {float(times[k]):.3g} s "
            f"(extent {float(ext[k, i]):.4g})")
    if not x0_in:
        note += "; the initial point lies outside the operating set"
    return make_check(
        id="lipschitz.set", condition="lipschitz", form="toolkit",
        title="The operating set of the Lipschitz constants contains the reachable errors",
        equation="Lemma 1 (l_f on a set), constraint (10), step (20); docs/math.md §5",
        formula="max_t,i rho sqrt((T^T P^-1 T)_ii) / room_i(t) <= 1, rho = r + d (N - 1), "
                "and x(t_0) in the set",
        value=value, threshold=1.0, sense="<=", evidence=Evidence.SAMPLED,
        method=f"exact ellipsoid extents on a {len(times)}-point time grid; constraint-(10) "
               "nodes only (excursions between nodes not covered)",
        samples=len(times), note=note,
        data={"rho": rho, "initial_point_inside": x0_in})


_EQ_MU = "Lemma 1 with a log-norm; docs/bound-forms.md §1"


def lognorm_validity(*, mu: float | None, source: str, sampled_max: float | None,
                     sound: float | None, samples: int | None = None,
                     seed: int | None = None) -> Check:
    """The ``mu`` of the ``lognorm`` form bounds the ``P``-log-norm of the frame-corrected
    Jacobian on the operating set (docs/bound-forms.md §1, condition (C1)): ``mu >= sampled
    maximum`` (necessary, else a definite failure), ``mu >= sound bound`` (sufficient)."""
    title = "mu used by the trigger bounds the P-log-norm of the Jacobian on the operating set"
    formula = "mu >= sup mu_P(A) (sound bound; sampled maximum is necessary)"
    if mu is None or sampled_max is None:
        return inconclusive_check(id="lipschitz.mu", condition="lipschitz", form="toolkit",
                                  title=title, equation=_EQ_MU, formula=formula, sense=">=",
                                  method="lipschitz report",
                                  reason="no mu or no sampled log-norm estimate available")
    if mu < sampled_max:
        return make_check(id="lipschitz.mu", condition="lipschitz", form="toolkit",
                          title=title, equation=_EQ_MU, formula="mu >= max sampled mu_P(A)",
                          value=mu, threshold=sampled_max, sense=">=",
                          evidence=Evidence.SAMPLED, method=f"mu from {source}",
                          samples=samples, seed=seed,
                          note="a sampled log-norm exceeds mu: mu is not a bound")
    if sound is not None and mu >= sound - 1e-12 * max(1.0, abs(sound)):
        return make_check(id="lipschitz.mu", condition="lipschitz", form="toolkit",
                          title=title, equation=_EQ_MU, formula="mu >= sound upper bound",
                          value=mu, threshold=sound, sense=">=", evidence=Evidence.SOUND,
                          method=f"mu from {source}", samples=samples, seed=seed,
                          rtol=1e-12, data={"sampled_max": sampled_max})
    return make_check(id="lipschitz.mu", condition="lipschitz", form="toolkit", title=title,
                      equation=_EQ_MU, formula="mu >= max sampled mu_P(A)", value=mu,
                      threshold=sampled_max, sense=">=", evidence=Evidence.SAMPLED,
                      method=f"mu from {source}", samples=samples, seed=seed,
                      note=("" if sound is None else
                            f"below the sound bound {sound:.4g}: validity only sampled"),
                      data={"sound": sound})


#: Operating-set kinds that are convex in ``x`` at every ``t`` (boxes).
CONVEX_SET_KINDS = ("reference-box", "absolute-box")


def lognorm_segment(*, kind: str, set_check: Check) -> Check:
    """The log-norm bound integrates ``mu_P`` along the segment between ``x`` and ``x_hat``
    (docs/bound-forms.md §1, condition (C2)): it holds when the set is convex in ``x`` at each
    ``t`` and holds both end points.  The end points are covered by ``lipschitz.set``
    (``set_check``); convexity by the set's kind.  Anything else is ``inconclusive``."""
    title = "The segment between x and x_hat stays in the set on which mu was bounded"
    formula = "operating set convex in x for each t, and lipschitz.set holds"
    if kind not in CONVEX_SET_KINDS:
        return inconclusive_check(id="lipschitz.segment", condition="lipschitz",
                                  form="toolkit", title=title, equation=_EQ_MU,
                                  formula=formula, sense="<=", method="set kind",
                                  reason=f"operating set kind {kind!r} is not known to be "
                                         "convex; the segment may leave it")
    if set_check.verdict != "holds":
        return inconclusive_check(id="lipschitz.segment", condition="lipschitz",
                                  form="toolkit", title=title, equation=_EQ_MU,
                                  formula=formula, sense="<=", method="lipschitz.set",
                                  reason="the end points are not shown to lie in the set "
                                         f"(lipschitz.set is {set_check.verdict})")
    return make_check(id="lipschitz.segment", condition="lipschitz", form="toolkit",
                      title=title, equation=_EQ_MU, formula=formula,
                      value=set_check.value, threshold=1.0, sense="<=",
                      evidence=set_check.evidence,
                      method=f"{kind} is a box (convex); end points by lipschitz.set",
                      data={"kind": kind})
