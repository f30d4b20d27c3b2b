"""Closed-loop simulation: plant, disturbance, controller, log and summary (docs/math.md §7, 8).

The plant is the scenario's model integrated by classical RK4 at ``simulation.plant_step``
(``problem.plant_step``, one RK4 step per plant step), inputs held (zero-order hold) on each
plant step, the physical disturbance ``w = problem.disturbance(seed, eta)`` sampled at the start
of each plant step and held over it. Every controller runs on the same plant and the same
disturbance realisation for a given seed. The log format is documented in
:mod:`stmpc_verify.runtime.simlog`.

``summary.json`` keys (schema ``stmpc-verify/summary/1``; stable names):

* ``controller``, ``scenario`` (``name``, ``sha256``), ``seed``, ``eta`` (the plant's
  disturbance bound, also the design's declared ``eta``), ``disturbance_profile``, ``backend``,
  ``duration``, ``plant_step``, ``control_period``, ``sampling_period``;
* ``ocp_solves``: trigger instants at which an OCP was solved (a hard solve followed by the
  soft fallback counts once); ``nlp_calls``: hard + soft solver calls; ``backend_fallbacks``:
  fast-backend solves re-solved by IPOPT (:mod:`stmpc_verify.runtime.controllers.base`);
  ``solver_mode``: ``"converged"`` (default) or ``"rti"`` (real-time iteration);
  ``rti_solves``: trigger instants whose input came from a single, not converged, SQP
  iteration (``0`` unless ``solver_mode = "rti"``; such a run is no evidence for P1);
* ``samples``: instants at which the state was measured and transmitted (triggers included;
  ``stmpc``: ``t_k^i`` for ``i >= 0``; ``periodic``/``tube``: every control period; dual mode:
  every terminal-law update);
* ``t_enter_Xr``: first *sample* at which the measured ``||x_e||_P <= r`` (for ``stmpc`` and
  ``bound-stmpc`` the dual-mode switch); ``null`` if never;
* ``solves_before_Xr``: OCP solves at times ``< t_enter_Xr`` (all solves if never) -- the
  metric of the paper's Table 2; ``samples_before_Xr`` likewise;
* ``t_first_in_Xr``: first plant step with ``||x_e||_P <= r`` (between samples too);
* ``dual_mode_switch``: switch time or ``null`` (controllers without dual mode: ``null``);
* ``tracking``: ``position_rmse`` = ``sqrt(mean_j e_p(t_j)^2)`` and ``position_iae`` =
  ``int_0^duration e_p dt`` (trapezoid on the plant grid), ``e_p = sqrt(x_e^2 + y_e^2)``
  the Euclidean norm of the errors of the first two states (for the built-in path models
  the planar position, in m); ``max_position_error``, ``final_position_error``, ``final_V``;
  generic keys beside them, in the model's own names and units: ``position_states`` (the two
  states of ``e_p``), ``position_unit`` (their common unit, ``"mixed"`` if they differ) and
  ``per_state``: one entry per state with ``name``, ``unit``, ``rmse``, ``iae``, ``max_abs``,
  ``final`` of its error ``x_e,i``;
* ``peak_input``: ``max_j max_i |tau_i|``; ``peak_input_per_channel``;
* ``solve_time``: ``median``, ``max``, ``total`` wall seconds over solve instants;
* ``failures``: solve instants without a usable solution; ``soft_solves``: instants where the
  soft OCP supplied the input; ``slack_total``: sum of their L1 slacks; ``fallback_steps``;
* ``inter_trigger``: ``min``/``median``/``mean``/``max`` of ``t_{k+1} - t_k`` (s);
  ``samples_per_trigger``: ``min``/``median``/``mean``/``max``;
* ``controller_stats``: controller-specific counters (``grid_violations``, terminations...);
* ``design``: the design's data (P, K, r, d, L, ...) plus ``theta`` and ``delta_min``.

Non-finite numbers (``delta_min = inf`` when ``eta = 0``) are written as ``null``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from stmpc_verify.core.callbuf import BufferedCall, lru
from stmpc_verify.core.design import Design
from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.io import to_jsonable
from stmpc_verify.core.ocp import BACKENDS
from stmpc_verify.core.problem import Problem
from stmpc_verify.runtime.controllers import CONTROLLERS, RunContext, make_controller
from stmpc_verify.runtime.simlog import MODE_FALLBACK, SimLog
from stmpc_verify.runtime.trigger import grid_steps

SUMMARY_SCHEMA = "stmpc-verify/summary/1"

ProgressFn = Callable[[int, int], None]


@dataclass
class SimResult:
    """A finished run: the per-step log and the summary dictionary."""

    log: SimLog
    summary: dict[str, Any]
    design: Design
    #: Wall seconds of this run by component (not part of the summary; benchmarks/closed_loop.py):
    #: ``setup`` (options, reference, disturbance, controller), ``plant`` (plant integration),
    #: ``solver`` (OCP solves, the log's ``solve_time``), ``prediction`` (the nominal
    #: ``x_hat`` / ``z``), ``controller`` (the rest of the controllers: trigger rule, terminal
    #: law, logging, re-check of each solution, OCP lookup), ``loop`` (the plant loop),
    #: ``post`` (errors, ``V``, summary), ``total``.
    timing: dict[str, float] = field(default_factory=dict)


def check_options(problem: Problem, controller: str, duration: float | None,
                  eta: float | None, seed: int | None, backend: str | None
                  ) -> tuple[float, float, int, str]:
    """Validate run options; :class:`ScenarioError` naming the option on bad input."""
    if controller not in CONTROLLERS:
        raise ScenarioError("controller", f"unknown controller {controller!r} "
                            f"(known: {', '.join(CONTROLLERS)})")
    sc = problem.scenario
    dur = sc.simulation.duration if duration is None else float(duration)
    if not math.isfinite(dur) or dur <= 0:
        raise ScenarioError("duration", f"must be a finite number > 0, got {duration!r}")
    e = sc.disturbance.eta if eta is None else float(eta)
    if not math.isfinite(e) or e < 0:
        raise ScenarioError("eta", f"must be a finite number >= 0, got {eta!r}")
    sd = sc.seed if seed is None else seed
    if isinstance(sd, bool) or not isinstance(sd, int | np.integer) or sd < 0:
        raise ScenarioError("seed", f"must be an integer >= 0, got {seed!r}")
    be = sc.solver.backend if backend is None else backend
    if be not in BACKENDS:
        raise ScenarioError("backend", f"unknown OCP backend {be!r} (known: {', '.join(BACKENDS)})")
    return dur, e, int(sd), be


def simulate(problem: Problem, design: Design, controller: str = "stmpc", *,
             duration: float | None = None, eta: float | None = None, seed: int | None = None,
             backend: str | None = None, progress: ProgressFn | None = None,
             x0: np.ndarray | None = None, disturbance: Callable[[np.ndarray], Any] | None = None,
             trace: list | None = None, blocks: bool = True, rti: bool = False) -> SimResult:
    """Run one closed loop and return its log and summary.

    Parameters
    ----------
    problem : Problem
    design : Design
        Terminal ingredients and trigger constants (e.g. from a certificate).
    controller : str
        One of :data:`stmpc_verify.runtime.controllers.CONTROLLERS`.
    duration : float, optional
        Seconds (default ``simulation.duration``); a whole number of plant steps.
    eta : float, optional
        Disturbance bound of the plant (default ``disturbance.eta``); the design is re-derived
        with it (:meth:`Design.with_eta`) so the trigger uses the same declared bound.
    seed : int, optional
        Seed of the disturbance realisation (default the scenario's ``seed``).
    backend : str, optional
        OCP backend (default ``solver.backend``).
    progress : callable, optional
        ``progress(j, n)`` after each plant step.
    x0 : array, optional
        Initial state (default the scenario's ``x0``; used by the falsifier and ``--replay``).
    disturbance : callable, optional
        ``disturbance(ts) -> (nw, len(ts))`` replacing the scenario's profile (the caller
        guarantees ``||G w|| <= eta``; :mod:`stmpc_verify.evidence` checks it).
    trace : list, optional
        Inspection hook: the controller appends its solves and sampling decisions
        (:class:`stmpc_verify.runtime.controllers.RunContext`); the run itself is unchanged.
    blocks : bool
        Integrate the plant over the steps on which the controller holds its input in one
        call (:meth:`stmpc_verify.runtime.controllers.Controller.act_block`); ``False`` runs one
        plant step per call (the reference path; the log is bitwise the same).
    rti : bool
        Real-time iteration (fast backend only; :mod:`stmpc_verify.runtime.controllers.base`,
        docs/perf.md §6): its non-converged solutions are marked ``rti:`` in the log and
        counted in ``summary["rti_solves"]``; such a run is no evidence for a certificate.

    Returns
    -------
    SimResult
        The per-step log, the summary (``summary.json``) and the design used.

    Raises
    ------
    ScenarioError
        Bad options.
    SolverError
        If the plant state leaves the finite numbers.
    """
    t_start = time.perf_counter()
    dur, eta_, seed_, be = check_options(problem, controller, duration, eta, seed, backend)
    if rti and be != "fast":
        raise ScenarioError("rti", f"real-time iteration needs the fast backend, not {be!r}")
    design = design.with_eta(eta_)
    sc = problem.scenario
    h = sc.simulation.plant_step
    n = grid_steps(dur, h, "duration")
    m = grid_steps(problem.dt, h, "horizon.control_period")
    s = grid_steps(sc.trigger.sampling_period, h, "trigger.sampling_period")
    model = problem.model
    nx, nu, nw = model.nx, model.nu, model.nw

    ts = np.arange(n + 1) * h
    meta = {"controller": controller, "scenario": sc.name,
            "names": {"state": list(model.state_names), "input": list(model.input_names),
                      "disturbance": list(model.disturbance_names)},
            "units": {"state": list(model.state_units), "input": list(model.input_units)}}
    log = SimLog.empty(n, nx, nu, nw, meta)
    log.t[:] = ts
    log.x_d[:], log.u_d[:] = _reference_rows(problem, n, h)
    if disturbance is None:
        log.w[:] = _disturbance_rows(problem, seed_, eta_, n, h)
    else:
        log.w[:] = np.asarray(disturbance(ts)).reshape(nw, n + 1).T

    ctx = RunContext(problem=problem, design=design, log=log, h=h, m=m, s=s, n=n, backend=be,
                     soft_fallback=bool(sc.solver.soft), trace=trace, rti=bool(rti))
    ctrl = make_controller(controller, ctx)
    t_loop0 = time.perf_counter()
    held = ctx.held  # the plant's RK4, k held-input steps per call (bitwise k single steps)
    x = np.array(problem.x0 if x0 is None else x0, float).ravel()
    if x.shape != (nx,) or not np.all(np.isfinite(x)):
        raise ScenarioError("x0", f"must be {nx} finite numbers")
    t_plant = t_ctrl = 0.0
    t_loop = time.perf_counter()
    j = 0
    while j < n:
        log.x[j] = x
        t0 = time.perf_counter()
        u, k = ctrl.act_block(j, x, (n - j) if blocks else 1)
        t1 = time.perf_counter()
        log.u[j:j + k] = u
        X = held.run(x, u, log.w[j:j + k])
        t_plant += time.perf_counter() - t1
        t_ctrl += t1 - t0
        bad = ~np.all(np.isfinite(X), axis=1)
        if bad.any():
            jb = j + int(np.argmax(bad))
            raise SolverError("plant", "non-finite state", f"at t = {ts[jb + 1]:.3f} s "
                              f"with controller {controller!r}")
        log.x[j + 1:j + k] = X[:-1]
        x = X[-1]
        if progress is not None:
            for i in range(j + 1, j + k + 1):
                progress(i, n)
        j += k
    t_loop = time.perf_counter() - t_loop
    t0 = time.perf_counter()
    log.x[n] = x
    log.x_e[:] = problem.errors.error(log.x.T, log.x_d.T).T
    log.V[:] = v_values(problem, design, log.x_e, log.x_d)
    summary = summarize(log, problem, design, controller, ctrl.stats, seed=seed_, eta=eta_,
                        backend=be)
    summary["solver_mode"] = "rti" if rti else "converged"
    summary["rti_solves"] = int(ctrl.stats.get("rti_solves") or 0)
    solver = float(np.nansum(log.solve_time[log.trigger]))
    timing = {"setup": t_loop0 - t_start, "plant": t_plant, "solver": solver,
              "prediction": ctx.prediction_time,
              "controller": t_ctrl - solver - ctx.prediction_time,
              "loop": t_loop, "post": time.perf_counter() - t0}
    timing["total"] = time.perf_counter() - t_start
    return SimResult(log=log, summary=summary, design=design, timing=timing)


#: Runs whose reference / disturbance rows are kept per problem (the falsifier draws many).
_ROW_CACHE = 16


def _cached_rows(problem: Problem, kind: str, key: tuple, make: Callable[[], Any]) -> Any:
    """Per-problem LRU (:func:`stmpc_verify.core.callbuf.lru`) of arrays that depend only on
    ``key``; returned read-only, so a caller can copy but never change them."""
    def build() -> Any:
        hit = make()
        for a in hit if isinstance(hit, tuple) else (hit,):
            a.setflags(write=False)
        return hit
    return lru(problem._cache, f"simulate_rows_{kind}", key, build, _ROW_CACHE)


def _reference_rows(problem: Problem, n: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``x_d(t_j)`` and ``u_d(t_j)`` on the plant grid ``t_j = j h`` as rows (built once)."""
    def make() -> tuple[np.ndarray, np.ndarray]:
        ts = np.arange(n + 1) * h
        nx, nu = problem.model.nx, problem.model.nu
        return (np.asarray(problem.reference.state(ts)).reshape(nx, n + 1).T.copy(),
                np.asarray(problem.reference.input(ts)).reshape(nu, n + 1).T.copy())
    return _cached_rows(problem, "reference", (n, float(h)), make)


def _disturbance_rows(problem: Problem, seed: int, eta: float, n: int, h: float) -> np.ndarray:
    """The scenario's disturbance ``w(t_j)`` for ``seed`` and ``eta`` as rows (built once per
    ``(seed, eta, n, h)``: the profile's normalisation costs ~20 ms)."""
    def make() -> np.ndarray:
        ts = np.arange(n + 1) * h
        W = problem.disturbance(seed, eta)(ts)
        return np.asarray(W).reshape(problem.model.nw, n + 1).T.copy()
    return _cached_rows(problem, "disturbance", (int(seed), float(eta), n, float(h)), make)


def v_values(problem: Problem, design: Design, x_e: np.ndarray, x_d: np.ndarray) -> np.ndarray:
    """``V = ||T(x_d) x_e||_P^2`` row-wise (``T = I`` for the inertial frame); ``T(x_d) x_e``
    by the row map of :meth:`stmpc_verify.core.error.ErrorFrame.apply_rows` (the same function,
    evaluated through :class:`stmpc_verify.core.callbuf.BufferedCall`, built once per row count)."""
    fr = problem.frame(design.frame)
    if fr.inertial:
        E = np.asarray(x_e, float)
    else:
        rows = x_e.shape[0]

        def make() -> BufferedCall:
            xd = ca.SX.sym("x_d", problem.model.nx)
            xe = ca.SX.sym("x_e", problem.model.nx)
            return BufferedCall(ca.Function("frame_err", [xe, xd],
                                            [fr.apply_sx(xe, xd)]).map(rows))

        fn = lru(problem._cache, "frame_err_rows", (design.frame, rows), make)
        E = fn(np.asarray(x_e, float).T, np.asarray(x_d, float).T)[0].T
    return np.einsum("ij,jk,ik->i", E, design.P, E)


def _stats(v: np.ndarray) -> dict[str, float | None]:
    if v.size == 0:
        return {"min": None, "median": None, "mean": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "mean": float(v.mean()),
            "max": float(v.max())}


def summarize(log: SimLog, problem: Problem, design: Design, controller: str,
              controller_stats: dict[str, Any], *, seed: int, eta: float,
              backend: str) -> dict[str, Any]:
    """The run's ``summary.json`` dictionary from its log (keys in the module docstring)."""
    sc = problem.scenario
    r2 = design.r ** 2
    trig_t = log.t[log.trigger]
    samp = log.sample
    in_xr_sample = samp & (log.V <= r2)
    t_enter = float(log.t[np.argmax(in_xr_sample)]) if in_xr_sample.any() else None
    before = log.t < t_enter if t_enter is not None else np.ones_like(log.trigger)
    in_xr = log.V <= r2
    ep = log.position_error()
    solve_t = log.solve_time[log.trigger]
    u_used = log.u[:-1]
    # samples per trigger: samples in [t_k, t_{k+1}) for each trigger (last: to the end)
    idx = np.flatnonzero(log.trigger)
    edges = np.append(idx, log.t.size)
    spt = np.array([int(samp[edges[k]:edges[k + 1]].sum()) for k in range(idx.size)])
    dd = design.to_data()
    dd.update(theta=design.theta, delta_min=design.delta_min,
              delta_min_capped=min(design.delta_min, design.T))
    return json_safe({
        "schema": SUMMARY_SCHEMA,
        "controller": controller,
        "scenario": {"name": sc.name, "sha256": sc.sha256()},
        "seed": int(seed),
        "eta": float(eta),
        "disturbance_profile": sc.disturbance.profile,
        "backend": backend,
        "duration": float(log.t[-1]),
        "plant_step": float(sc.simulation.plant_step),
        "control_period": float(problem.dt),
        "sampling_period": float(sc.trigger.sampling_period),
        "ocp_solves": int(log.trigger.sum()),
        "nlp_calls": int(controller_stats.get("nlp_calls") or 0),
        "backend_fallbacks": int(controller_stats.get("backend_fallbacks") or 0),
        "samples": int(samp.sum()),
        "t_enter_Xr": t_enter,
        "solves_before_Xr": int(np.sum(log.trigger & before)),
        "samples_before_Xr": int(np.sum(samp & before)),
        "t_first_in_Xr": float(log.t[np.argmax(in_xr)]) if in_xr.any() else None,
        "dual_mode_switch": controller_stats.get("t_switch"),
        "tracking": {
            "position_rmse": float(np.sqrt(np.mean(ep ** 2))),
            "position_iae": float(np.trapezoid(ep, log.t)),
            "max_position_error": float(ep.max()),
            "final_position_error": float(ep[-1]),
            "final_V": float(log.V[-1]),
            **_generic_tracking(problem, log),
        },
        "peak_input": float(np.abs(u_used).max()),
        "peak_input_per_channel": [float(v) for v in np.abs(u_used).max(axis=0)],
        "solve_time": {"median": float(np.median(solve_t)) if solve_t.size else None,
                       "max": float(solve_t.max()) if solve_t.size else None,
                       "total": float(solve_t.sum())},
        "failures": int(log.failed.sum()),
        "soft_solves": int(log.soft.sum()),
        "slack_total": float(np.nansum(log.slack[log.soft])),
        "fallback_steps": int(np.sum(log.mode[:-1] == MODE_FALLBACK)),
        "inter_trigger": _stats(np.diff(trig_t)),
        "samples_per_trigger": _stats(spt.astype(float)),
        "controller_stats": {k: v for k, v in controller_stats.items()
                             if k not in ("t_switch", "nlp_calls", "backend_fallbacks",
                                          "rti_solves")},
        "design": dd,
    })


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats (e.g. ``delta_min = inf`` without disturbance) by ``None``
    so that summaries are strict JSON; numpy scalars become Python numbers."""
    return to_jsonable(obj, nonfinite="none")


def _generic_tracking(problem: Problem, log: SimLog) -> dict[str, Any]:
    """Tracking metrics in the model's own state names and units (beside the position keys)."""
    m = problem.model
    names, units = list(m.state_names), list(m.state_units)
    two = names[:2]
    unit = (units[0] if len(units) > 1 and units[0] == units[1] else "mixed") if units else "-"
    per = []
    for i, (nm, un) in enumerate(zip(names, units, strict=True)):
        e = log.x_e[:, i]
        per.append({"name": nm, "unit": un, "rmse": float(np.sqrt(np.mean(e ** 2))),
                    "iae": float(np.trapezoid(np.abs(e), log.t)),
                    "max_abs": float(np.abs(e).max()), "final": float(e[-1])})
    return {"position_states": two, "position_unit": unit, "per_state": per}
