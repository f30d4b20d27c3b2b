"""Terminal region ``X_r`` and its evidence (docs/math.md §5.4 Assumption 2, H4; §6).

``X_r = {e : e^T P e <= r^2}`` with the local law ``kappa(e) = -K e``. Two conditions:

* **H4** (input admissibility): ``u_d(t) + kappa(e)`` inside ``[u_lb, u_ub]`` on ``X_r`` for all
  ``t``. Closed form (:func:`input_radius`): ``max_{X_r} |K_j e| = r sqrt(K_j P^-1 K_j^T)``, so
  ``r_u = min_{j,t} min(u_ub,j - u_d,j(t), u_d,j(t) - u_lb,j) / sqrt(K_j P^-1 K_j^T)``.
  The minimum over ``t`` is taken on a dense grid refined by bounded scalar minimisation
  (label ``"dense-t-grid"``).
* **Assumption 2(2)**: ``V_dot + E <= 0`` on ``X_r`` for the *nonlinear* error dynamics,
  ``V = e^T P e``, ``E = ||x_e||_Q^2 + ||kappa||_R^2`` (:attr:`TerminalSystem.closed_loop_terms`),
  with time as an extra variable over the reference. Evidence in three labelled levels:

  - ``sampled``: seeded samples of the ellipsoid x time (half on the boundary, half inside,
    plus deterministic probes: the signed coordinate axes and eigenvectors of ``P`` scaled to
    the boundary, at several times);
  - ``worst-case-search``: multi-start local maximisation of ``(V_dot + E) / V`` (same sign
    as ``V_dot + E``; the origin is no attractor) with CasADi + IPOPT over
    ``{|z| <= 1} x [t0, t1]`` (``e = r L^-T z``, ``P = L L^T``), started from the best samples
    and from seeded random points;
  - ``sound``: a Hessian/interval argument. ``g = V_dot + E`` has ``g(0, t) = 0`` and
    ``grad_e g(0, t) = 0``, so ``g(e, t) = int_0^1 (1 - s) e^T H(s e, t) e ds`` with
    ``H = hess_e g``. If every ``H`` over the bounding box of ``X_r`` times a time slab is
    negative semidefinite then ``g <= 0`` on ``X_r``. The Hessian is enclosed with
    :func:`stmpc_verify.offline.sound.enclosure.enclose` (outward-rounded numpy intervals) on
    each time slab; an interval matrix ``[C - D, C + D]`` is NSD if ``lambda_max(C) + ||D||_2 <= 0``
    (padded for floating-point rounding of the eigenvalue). When the test fails, or the
    enclosure cannot be computed, the level says so (``inconclusive``), never ``holds``.
    When that box test fails, a branch and bound is the second sound proof (:func:`sound_bound`:
    the origin Taylor bound of :mod:`stmpc_verify.offline.terminal.region_taylor`,
    docs/sound-region.md §10, or the ray-wise bound of
    :mod:`stmpc_verify.offline.terminal.region_sound`, §2-§6, per ``terminal.sound_method``); it
    runs for a bare :class:`TerminalSystem` and for scenarios with ``terminal.region_evidence =
    "sound"`` (budgets ``terminal.sound_evals`` leaves and ``terminal.sound_budget`` seconds).

For each level the largest admissible ``r`` (not above the H4 radius) is found by bisection;
the max of ``g`` over nested ellipsoids is non-decreasing in ``r``.

The levels at one radius are :mod:`.region_levels`; this module combines them into the evidence
at ``r`` and the largest radius per level.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stmpc_verify.core.io import to_jsonable
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.terminal.region_levels import (
    LEVELS,
    _as_system,
    _chol,
    assumption2_sampled,
    assumption2_sound,
    assumption2_worst_case,
    input_radius,
)
from stmpc_verify.offline.terminal.system import TerminalSystem

#: Relative precision of the bisections on ``r``.
REL_TOL = 1e-2


#: Factor between the radii tried by the sound level.
SOUND_SHRINK = 0.1



def _seed(obj: Problem | TerminalSystem, seed: int | None) -> int:
    if seed is not None:
        return int(seed)
    return int(obj.scenario.seed) if isinstance(obj, Problem) else 0


# -- per-r evidence and the region -------------------------------------------------------------
def assumption2_evidence(problem: Problem | TerminalSystem, P: np.ndarray, K: np.ndarray,
                         frame: str | None, r: float, *, seed: int | None = None,
                         samples: int | None = None, starts: int | None = None,
                         levels: tuple[str, ...] = LEVELS,
                         sound_proved: dict[str, Any] | None = None
                         ) -> dict[str, dict[str, Any]]:
    """Assumption 2(2) at a *given* ``(P, K, r)``: evidence per level (module docstring).
    ``sound_proved``: a branch and bound record on the same ``P``, ``K`` to reuse at the sound
    level where its radius covers ``r`` (:func:`_sound_at`).

    Each entry has ``max_value`` (of ``V_dot + E`` found, for ``sound`` an upper bound on the
    Hessian's ``lambda_max``), ``holds`` (bool, when the level could decide) and the level's
    record (``argmax_e``/``argmax_t``, ``seed``, counts; samples and values for ``sampled``).
    ``sound`` has ``verdict`` ``holds``/``fails-test``/``inconclusive``.
    """
    system = _as_system(problem, frame)
    sd = _seed(problem, seed)
    ts = problem.scenario.terminal if isinstance(problem, Problem) else None
    n = samples if samples is not None else (ts.region_samples if ts else 4000)
    m = starts if starts is not None else (ts.worst_case_starts if ts else 16)
    out: dict[str, dict[str, Any]] = {}
    if "sampled" in levels or "worst-case-search" in levels:
        s = assumption2_sampled(system, P, K, r, n=n, seed=sd)
        if "sampled" in levels:
            out["sampled"] = s
        if "worst-case-search" in levels:
            order = np.argsort(s["values"])[::-1]
            out["worst-case-search"] = assumption2_worst_case(
                system, P, K, r, starts=m, seed=sd, init=(s["e"][:, order], s["t"][order]))
            if s["max_value"] > out["worst-case-search"]["max_value"]:
                w = out["worst-case-search"]
                w.update(max_value=s["max_value"], argmax_e=s["argmax_e"],
                         argmax_t=s["argmax_t"], holds=s["holds"])
    if "sound" in levels:
        out["sound"] = _sound_at(system, P, K, r, _budget(ts), ray=_ray_on(ts),
                                 max_evals=_evals(ts), method=_method(ts), proved=sound_proved)
    return out


def _budget(tsp: Any) -> float:
    return float(tsp.sound_budget) if tsp is not None else 20.0


def _evals(tsp: Any) -> int:
    """``terminal.sound_evals``: the leaf-evaluation budget of the sound branch and bound
    (deterministic, unlike the seconds of ``sound_budget``; docs/sound-region.md §8)."""
    n = getattr(tsp, "sound_evals", None) if tsp is not None else None
    return 10_000_000 if n is None else int(n)


#: What a certificate keeps of a sound branch and bound (docs/sound-region.md §8).
SOUND_RECORD_KEYS = ("bound", "fallback", "r", "r_target", "verdict", "leaves", "evals",
                     "orders", "limiting", "stopped", "reason", "time")


def _method(tsp: Any) -> str:
    """``terminal.sound_method`` (docs/sound-region.md §10.6): ``auto`` (default), ``taylor``
    or ``ray``."""
    return str(getattr(tsp, "sound_method", "auto")) if tsp is not None else "auto"


def sound_bound(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r: float,
                budget: float, max_evals: int = 10_000_000,
                method: str = "auto") -> dict[str, Any]:
    """The sound branch and bound for ``V_dot + E <= 0`` up to ``r``.

    ``method = "taylor"``: the origin Taylor bound of the smooth branches
    (:func:`.region_taylor.taylor_radius`, docs/sound-region.md §10); ``"ray"``: the ray-wise
    bound (:func:`.region_sound.sound_radius`, §2-§6); ``"auto"``: the Taylor bound, and the
    ray-wise one only when the Taylor bound's preconditions fail (``inconclusive``). Both
    are sound, so the fallback never turns a failed proof into a pass; the record says which
    ran (``bound``) and why (``fallback``).
    """
    from stmpc_verify.offline.terminal.region_sound import sound_radius
    from stmpc_verify.offline.terminal.region_taylor import taylor_radius

    if method not in ("auto", "taylor", "ray"):
        raise ValueError(f"sound method must be 'auto', 'taylor' or 'ray', got {method!r}")
    if method in ("auto", "taylor"):
        out = taylor_radius(system, P, K, r, time_budget=budget, max_evals=max_evals)
        out["bound"] = "taylor"
        if method == "taylor" or out["verdict"] != "inconclusive":
            return out
        ray = sound_radius(system, P, K, r, time_budget=budget, max_evals=max_evals)
        ray.update(bound="ray", fallback=f"origin Taylor bound inconclusive: {out['reason']}")
        return ray
    out = sound_radius(system, P, K, r, time_budget=budget, max_evals=max_evals)
    out["bound"] = "ray"
    return out


def _ray_on(tsp: Any) -> bool:
    """The sound branch and bound runs when the scenario asks for the sound level
    (``terminal.region_evidence = "sound"``) or for a bare :class:`TerminalSystem`."""
    return tsp is None or tsp.region_evidence == "sound"


def _sound_at(system: TerminalSystem, P: np.ndarray, K: np.ndarray, r: float,
              budget: float, ray: bool = True, max_evals: int = 10_000_000,
              method: str = "auto", proved: dict[str, Any] | None = None) -> dict[str, Any]:
    """``sound`` evidence at ``r``: the box-Hessian test, then the branch and bound of
    :func:`sound_bound` (docs/sound-region.md) when the first does not pass (either proof
    suffices). ``proved``: the record of a branch and bound that already ran on the same
    system, ``P`` and ``K`` (the radius search of :func:`terminal_region`); where it proved a
    radius ``>= r`` it is the proof at ``r`` and no second branch and bound runs (§8)."""
    rec = assumption2_sound(system, P, K, r)
    if rec.get("verdict") == "holds" or not ray:
        return rec
    if proved is not None and proved.get("r") is not None and float(proved["r"]) >= r:
        ray = {k: proved.get(k) for k in SOUND_RECORD_KEYS}
        ray.update(verdict="holds", holds=True,
                   reused=f"the radius search's branch and bound proved r = {proved['r']:.6g} "
                          f">= {r:.6g} on the same P, K (docs/sound-region.md §8)")
    else:
        ray = sound_bound(system, P, K, r, budget, max_evals, method)
    ray["box_hessian"] = {k: rec.get(k) for k in ("verdict", "max_value", "reason")}
    if ray["verdict"] == "inconclusive" and rec.get("verdict") != "inconclusive":
        ray["verdict"] = rec["verdict"]   # the box test decided "fails-test"
    ray["max_value"] = rec.get("max_value")
    return ray


@dataclass
class RegionResult:
    """Largest terminal radius per evidence level (docs/math.md §5.4)."""

    r_input: float
    r: dict[str, float | None]
    alpha: float | None
    d: dict[str, float | None]
    worst: dict[str, dict[str, Any]]
    sample_record: dict[str, Any]
    input: dict[str, Any]
    seed: int
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    method: str = ("terminal region: closed-form H4 radius; V_dot + E by seeded dense "
                   "sampling, multi-start IPOPT worst-case search, interval-Hessian sound test")

    @property
    def r_by_level(self) -> dict[str, float | None]:
        return dict(self.r)

    @property
    def n_samples(self) -> int:
        return int(self.sample_record.get("n", 0))

    @property
    def sample_points(self) -> np.ndarray | None:
        """Sample points ``(n, nx)`` of the sampled level (at its radius), for figures."""
        e = self.sample_record.get("e")
        return None if e is None else np.asarray(e).T

    @property
    def sample_values(self) -> np.ndarray | None:
        return self.sample_record.get("values")

    @property
    def worst_points(self) -> np.ndarray | None:
        pts = [w["argmax_e"] for w in self.worst.values() if w.get("argmax_e") is not None]
        return np.asarray(pts, float) if pts else None

    @property
    def worst_value(self) -> float | None:
        w = self.worst.get("worst-case-search") or self.worst.get("sampled")
        return None if w is None else float(w["max_value"])

    def best(self) -> tuple[float, str]:
        """``(r, level)``: the sound radius when one was found (> 0), else the worst-case one."""
        rs = self.r.get("sound")
        if rs is not None and rs > 0:
            return float(rs), "sound"
        return float(self.r["worst-case-search"] or 0.0), "worst-case-search"

    def to_data(self) -> dict[str, Any]:
        """Plain data; sample points are thinned to at most 400 (seeded choice) for figures."""
        rec = self.sample_record
        out = {"r_input": self.r_input, "r": self.r, "alpha": self.alpha, "d": self.d,
               "worst": _jsonable(self.worst), "input": _jsonable(self.input),
               "seed": self.seed, "timings": self.timings, "notes": self.notes,
               "method": self.method, "n_samples": self.n_samples}
        if rec.get("e") is not None:
            n = rec["e"].shape[1]
            idx = np.sort(np.random.default_rng(self.seed).choice(n, size=min(400, n),
                                                                  replace=False))
            out["plot"] = {"r": rec["r"], "e": rec["e"][:, idx].T.tolist(),
                           "t": rec["t"][idx].tolist(), "values": rec["values"][idx].tolist()}
        return out


def _jsonable(obj: Any) -> Any:
    return to_jsonable(obj)


def _bisect(holds, r_hi: float, r_lo_frac: float = 1e-4, rel_tol: float = REL_TOL,
            max_shrink: int = 40) -> tuple[float, dict | None]:
    """Largest ``r <= r_hi`` with ``holds(r)`` true: test ``r_hi``, shrink geometrically by 2
    until it holds, then bisect. Returns ``(r, record at r)``; ``r = 0`` if nothing holds down to
    ``r_lo_frac r_hi``."""
    ok, rec = holds(r_hi)
    if ok:
        return r_hi, rec
    bad = r_hi
    good, good_rec = None, None
    r = r_hi
    for _ in range(max_shrink):
        r *= 0.5
        if r < r_lo_frac * r_hi:
            return 0.0, None
        ok, rec = holds(r)
        if ok:
            good, good_rec = r, rec
            break
        bad = r
    if good is None:
        return 0.0, None
    while bad - good > rel_tol * good:
        mid = 0.5 * (good + bad)
        ok, rec = holds(mid)
        if ok:
            good, good_rec = mid, rec
        else:
            bad = mid
    return good, good_rec


def terminal_region(problem: Problem | TerminalSystem, P: np.ndarray, K: np.ndarray,
                    frame: str | None = None, *, alpha: float | None = None,
                    seed: int | None = None, samples: int | None = None,
                    starts: int | None = None, levels: tuple[str, ...] = LEVELS,
                    sound_trials: int = 4) -> RegionResult:
    """Largest ``r`` per evidence level such that H4 and Assumption 2(2) hold on ``X_r``.

    The H4 radius ``r_u`` caps every level. ``sampled`` and ``worst-case-search`` are bisected
    (the worst-case bracket starts at the sampled radius: its maxima dominate the sampled ones).
    ``sound`` tests the worst-case radius and ``sound_trials - 1`` radii shrunk by
    :data:`SOUND_SHRINK` each with the box-Hessian test, then runs the branch and bound of
    :func:`sound_bound` towards ``min(r_u, worst-case radius)``; the larger proved
    radius is the sound radius (a certified lower bound, not a bisection optimum), else ``None``.
    ``alpha`` (default: the scenario's) gives ``d = alpha r`` per level.
    """
    system = _as_system(problem, frame)
    sd = _seed(problem, seed)
    tsp = problem.scenario.terminal if isinstance(problem, Problem) else None
    n = samples if samples is not None else (tsp.region_samples if tsp else 4000)
    m = starts if starts is not None else (tsp.worst_case_starts if tsp else 16)
    if alpha is None and isinstance(problem, Problem):
        alpha = problem.alpha
    P, _ = _chol(P)
    K = np.atleast_2d(np.asarray(K, float))
    timings: dict[str, float] = {}
    tic = time.perf_counter()
    inp = input_radius(system, P, K)
    r_u = inp["r_u"]
    timings["input"] = time.perf_counter() - tic
    rs: dict[str, float | None] = {}
    worst: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    cache: dict = {}
    samples_rec: dict[str, Any] = {}
    if r_u <= 0:
        notes.append("the feed-forward leaves no input margin: no admissible region (H4)")
        return RegionResult(0.0, {lv: 0.0 for lv in levels}, alpha,
                            {lv: 0.0 for lv in levels}, {}, {}, inp, sd, timings, notes)


    tic = time.perf_counter()

    def sampled_holds(r: float):
        rec = assumption2_sampled(system, P, K, r, n=n, seed=sd, _cache=cache)
        return rec["holds"], rec

    r_s, rec_s = _bisect(sampled_holds, r_u)
    rs["sampled"] = r_s
    # Evidence at the reported radius (or at the smallest tested radius when none holds).
    if rec_s is None:
        rec_s = assumption2_sampled(system, P, K, r_u * 1e-4, n=n, seed=sd, _cache=cache)
    worst["sampled"] = {k: rec_s[k] for k in ("r", "max_value", "argmax_e", "argmax_t", "n",
                                               "seed")}
    # Samples at the H4 radius, for figures (ellipsoid projections with values).
    at_ru = assumption2_sampled(system, P, K, r_u if r_s == 0 else r_s, n=n, seed=sd,
                                _cache=cache)
    samples_rec = {"r": at_ru["r"], "e": at_ru["e"], "t": at_ru["t"],
                   "values": at_ru["values"], "seed": sd, "n": at_ru["n"]}
    timings["sampled"] = time.perf_counter() - tic

    if "worst-case-search" in levels:
        tic = time.perf_counter()

        def wc_holds(r: float):
            s = assumption2_sampled(system, P, K, r, n=n, seed=sd, _cache=cache)
            order = np.argsort(s["values"])[::-1]
            rec = assumption2_worst_case(system, P, K, r, starts=m, seed=sd,
                                         init=(s["e"][:, order], s["t"][order]))
            return rec["holds"] and s["holds"], rec

        if r_s > 0:
            r_w, rec_w = _bisect(wc_holds, r_s)
        else:
            r_w, rec_w = 0.0, None
        if rec_w is None:
            rec_w = wc_holds(max(r_s, r_u * 1e-4))[1]
        rs["worst-case-search"] = r_w
        worst["worst-case-search"] = {k: rec_w[k] for k in ("r", "max_value", "argmax_e",
                                                             "argmax_t", "starts", "seed")}
        worst["worst-case-search"]["statuses"] = sorted(set(rec_w["statuses"]))
        timings["worst-case-search"] = time.perf_counter() - tic

    if "sound" in levels:
        tic = time.perf_counter()
        r_try = rs.get("worst-case-search") or r_s
        rs["sound"] = None
        trials = []
        for _ in range(int(sound_trials)):
            if not r_try or r_try <= 0:
                break
            rec = assumption2_sound(system, P, K, r_try)
            trials.append({k: rec.get(k) for k in ("r", "verdict", "max_value", "worst_slab",
                                                   "reason")})
            if rec.get("verdict") == "holds":
                rs["sound"] = float(r_try)
                break
            if rec.get("verdict") == "inconclusive":
                break
            r_try *= SOUND_SHRINK
        r_cap = min(float(r_u), float(rs.get("worst-case-search") or r_s))
        ray = (sound_bound(system, P, K, r_cap, _budget(tsp), _evals(tsp), _method(tsp))
               if r_cap > 0 and _ray_on(tsp) else None)
        if ray is not None and ray.get("r") and ray["r"] > (rs["sound"] or 0.0):
            rs["sound"] = float(ray["r"])
        worst["sound"] = {"trials": trials, "method": "interval Hessian over the bounding "
                          "box of X_r, time slabs; branch and bound of the origin Taylor "
                          "bound or the ray-wise bound (docs/sound-region.md)",
                          "ray": None if ray is None else
                          {k: ray.get(k) for k in SOUND_RECORD_KEYS}}
        if rs["sound"] is None:
            notes.append("sound level: no radius passed the Hessian/interval test "
                         "(inconclusive, not a failure)")
        timings["sound"] = time.perf_counter() - tic
    ds = {k: (None if v is None or alpha is None else alpha * v) for k, v in rs.items()}
    return RegionResult(r_u, rs, alpha, ds, worst, samples_rec, inp, sd, timings, notes)
