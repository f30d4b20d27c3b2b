"""Lipschitz constants of the dynamics over the operating set (docs/math.md §5, 6).

Three constants of ``x -> f(x, u, 0)`` (docs/math.md §5, "two Lipschitz constants must be kept
apart"):

* ``l2``  = sup ``||J||_2``                 (2-norm Lipschitz constant ``l_2``),
* ``LP``  = sup ``||P^1/2 J P^-1/2||_2``    (``P``-norm constant ``L_P``, used by the trigger),
* ``mu``  = sup ``mu_P(J)``                 (``P``-log-norm, one-sided Lipschitz constant),

with ``J`` the Jacobian in the chosen error frame (:mod:`.sets`), each by three labelled
methods: ``sampled`` (seeded maximum: a lower estimate), ``evt`` (Wood-Zhang reverse-Weibull
estimate, :mod:`.sampled`) and ``sound`` (an upper bound by interval branch and bound,
:mod:`.sound`), both over the declared set and along the reference.

Public API: :func:`lipschitz_constants`, :func:`trigger_lipschitz` and
:func:`trigger_lognorm` (the ``mu`` of the ``lognorm`` bound form, docs/bound-forms.md §1).

Size: over 400 lines because the report records (:class:`Estimate`, :class:`LipschitzReport`)
and the two selection rules of the trigger's constants share one cache and one key; the
computations themselves are in the submodules.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from stmpc_verify.core.design import ConstantEvidence
from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.io import to_jsonable
from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.lipschitz.norms import QUANTITIES, point_values, weighting
from stmpc_verify.offline.lipschitz.sampled import draw_samples, evt_estimate
from stmpc_verify.offline.lipschitz.sets import FRAMES, matrix_function, operating_set
from stmpc_verify.offline.lipschitz.sound import sound_bounds
from stmpc_verify.offline.sound.errors import UnsupportedOperationError

__all__ = ["Estimate", "LipschitzReport", "lipschitz_constants", "refinement_focus",
           "trigger_lipschitz", "trigger_lognorm",
           "METHODS", "QUANTITIES"]

METHODS = ("sampled", "evt", "sound")
SCOPES = ("set", "reference")

#: Default evaluation budgets of the sound branch and bound (leaf enclosures).
MAX_BOXES_SET = 3000
MAX_BOXES_REFERENCE = 600
#: Default evaluator of the sound bound (docs/sound-bounds.md §4-§5); ``"mpmath"`` is the
#: reference evaluator (natural enclosures, one box at a time).
SOUND_EVALUATOR = "centred"
#: Default set budget of the centred evaluator (docs/sound-bounds.md §5-§6).
MAX_BOXES_SET_CENTRED = 5000
#: Requested tightness of the sound bound relative to the best lower value.
SOUND_RTOL = 0.02
#: Points of the deterministic time grid of the profile along the reference.
PROFILE_POINTS = 400

_KIND = {"sampled": "lower-estimate", "evt": "estimate", "sound": "upper-bound"}


@dataclass
class Estimate:
    """One value of one quantity by one method on one scope.

    Attributes
    ----------
    quantity : {"l2", "LP", "mu"}
    method : {"sampled", "evt", "sound"}
    scope : {"set", "reference"}
    value : float or None
        ``None`` when the method could not produce a value (``note`` says why).
    kind : {"lower-estimate", "estimate", "upper-bound"}
    label : str
        Human-readable method label.
    samples, seed : int or None
    diagnostics : dict
        Fit diagnostics (evt) or branch-and-bound diagnostics (sound).
    seconds : float
    note : str
    """

    quantity: str
    method: str
    scope: str
    value: float | None
    kind: str
    label: str
    samples: int | None = None
    seed: int | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    note: str = ""

    def to_data(self) -> dict[str, Any]:
        return {"quantity": self.quantity, "method": self.method, "scope": self.scope,
                "value": self.value, "kind": self.kind, "label": self.label,
                "samples": self.samples, "seed": self.seed,
                "diagnostics": _jsonable(self.diagnostics), "seconds": self.seconds,
                "note": self.note}

    @classmethod
    def from_data(cls, d: dict[str, Any]) -> Estimate:
        return cls(**d)


@dataclass
class LipschitzReport:
    """All constants for one problem, ``P`` and frame (JSON via :meth:`to_data`).

    ``seed`` is the root seed; each estimate records the child seed (``SeedSequence.spawn``) of
    the samples it used.
    """

    scenario: str
    scenario_sha256: str
    frame: str
    P: np.ndarray
    operating_set: dict[str, Any]
    estimates: list[Estimate]
    profile: dict[str, list[float]]
    paper_value: float | None
    timings: dict[str, float]
    notes: list[str]
    seed: int = 0

    def get(self, quantity: str, method: str, scope: str = "set") -> Estimate:
        """The estimate of ``quantity`` by ``method`` on ``scope``."""
        for e in self.estimates:
            if (e.quantity, e.method, e.scope) == (quantity, method, scope):
                return e
        raise KeyError(f"no {quantity!r} by {method!r} on {scope!r} in this report")

    def value(self, quantity: str, method: str, scope: str = "set") -> float | None:
        return self.get(quantity, method, scope).value

    def table(self) -> list[dict[str, Any]]:
        """Rows ``{quantity, scope, sampled, evt, sound}`` for reports."""
        rows = []
        for scope in SCOPES:
            for q in QUANTITIES:
                row: dict[str, Any] = {"quantity": q, "scope": scope}
                for e in self.estimates:
                    if e.quantity == q and e.scope == scope:
                        row[e.method] = e.value
                rows.append(row)
        return rows

    def to_data(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "scenario_sha256": self.scenario_sha256,
                "frame": self.frame, "P": np.asarray(self.P).tolist(),
                "operating_set": _jsonable(self.operating_set),
                "estimates": [e.to_data() for e in self.estimates],
                "profile": _jsonable(self.profile), "paper_value": self.paper_value,
                "timings": dict(self.timings), "notes": list(self.notes), "seed": self.seed}

    @classmethod
    def from_data(cls, d: dict[str, Any]) -> LipschitzReport:
        return cls(scenario=d["scenario"], scenario_sha256=d["scenario_sha256"],
                   frame=d["frame"], P=np.asarray(d["P"], float),
                   operating_set=d["operating_set"],
                   estimates=[Estimate.from_data(e) for e in d["estimates"]],
                   profile=d["profile"], paper_value=d["paper_value"], timings=d["timings"],
                   notes=list(d["notes"]), seed=int(d["seed"]))


def _jsonable(x: Any) -> Any:
    return to_jsonable(x, nonfinite="string", str_keys=True)


def _check_frame(frame: str) -> None:
    if frame not in FRAMES:
        raise ScenarioError("frame", f"unknown frame {frame!r} (known: {', '.join(FRAMES)})")


def lipschitz_constants(problem: Problem, P: np.ndarray, frame: str = "inertial", *,
                        methods: tuple[str, ...] = METHODS, seed: int | None = None,
                        samples: int | None = None, subdivisions: int | None = None,
                        max_boxes: int | None = None,
                        rtol: float = SOUND_RTOL) -> LipschitzReport:
    """``l2``, ``LP`` and ``mu`` over the operating set and along the reference (docs/math.md §6).

    Parameters
    ----------
    problem : Problem
        Supplies the model, reference and ``scenario.lipschitz`` (operating set, ``samples``,
        ``evt_blocks``, ``subdivisions``).
    P : (nx, nx) array
        Weight of the ``P``-norm (in ``frame`` coordinates).
    frame : {"inertial", "reference"}
        Error coordinates (docs/math.md §3).
    methods : tuple of str
        Any of ``"sampled"``, ``"evt"``, ``"sound"``.  ``sampled`` is always computed (the
        other two use its samples).
    seed : int, optional
        Sampling seed (default ``problem.scenario.seed``), recorded in every estimate.
    samples, subdivisions, max_boxes : int, optional
        Overrides of ``lipschitz.samples``, ``lipschitz.subdivisions`` and the sound budget
        (``lipschitz.sound_boxes`` or :data:`MAX_BOXES_SET`; along the reference
        :data:`MAX_BOXES_REFERENCE`).
    rtol : float
        Tightness at which the sound refinement stops.

    Returns
    -------
    LipschitzReport
        A fresh copy; the computation is cached per process by scenario hash, frame, ``P`` and
        settings, so a repeated call (e.g. by :func:`trigger_lipschitz`) is instant.

    Raises
    ------
    ScenarioError
        Bad ``P`` (field ``"P"``), unknown ``frame`` / ``methods``, bad operating-set boxes.
    """
    _check_frame(frame)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ScenarioError("methods", f"unknown method {bad[0]!r} (known: {', '.join(METHODS)})")
    sc = problem.scenario
    lp = sc.lipschitz
    wt = weighting(P, problem.model.nx)
    seed = sc.seed if seed is None else int(seed)
    if seed < 0:
        raise ScenarioError("seed", "must be >= 0")
    n = lp.samples if samples is None else int(samples)
    subdiv = lp.subdivisions if subdivisions is None else int(subdivisions)
    if n < 10:
        raise ScenarioError("lipschitz.samples", "needs at least 10 samples")
    if subdiv < 1:
        raise ScenarioError("lipschitz.subdivisions", "must be >= 1")
    key = (sc.sha256(), frame, np.ascontiguousarray(wt.P).tobytes(), tuple(methods), seed, n,
           subdiv, max_boxes, float(rtol), SOUND_EVALUATOR)
    hit = _REPORT_CACHE.get(key)
    if hit is None:
        hit = _compute(problem, wt, frame, methods, seed, n, subdiv, max_boxes, rtol)
        _REPORT_CACHE[key] = hit
    return copy.deepcopy(hit)


#: Reports computed in this process, keyed by scenario hash, frame, P and settings.
_REPORT_CACHE: dict[tuple, LipschitzReport] = {}


def _compute(problem: Problem, wt, frame: str, methods: tuple[str, ...], seed: int,  # noqa: ANN001
             n: int, subdiv: int, max_boxes: int | None, rtol: float) -> LipschitzReport:
    timings: dict[str, float] = {}
    t_all = time.perf_counter()
    sc = problem.scenario
    lp = sc.lipschitz
    nx = problem.model.nx
    oset = operating_set(problem)
    t = time.perf_counter()
    mf = matrix_function(problem, oset.kind, frame)
    timings["build"] = time.perf_counter() - t
    notes = list(oset.notes)
    notes.append(f"frame {frame!r}: " + (
        "A = J_x f(x, u, 0)" if frame == "inertial" else
        "A = dT/dt T^T + T J_x f T^T, the Jacobian in reference-frame coordinates e = T(x_d) x"))
    if oset.kind == "reference-box":
        notes.append("operating set: x = x_d(t) + z with z in the box of inertial errors "
                     "(lipschitz.box_halfwidth), t in [0, simulation.duration + T], u in "
                     "[u_lb, u_ub]; 'reference' scope: z = 0, u = u_d(t)")
    notes.append("sampled/evt use local slopes (matrix norms of A at random points), each a "
                 "limit of difference quotients, hence lower estimates")
    ss = np.random.SeedSequence(seed)
    s_set, s_ref, s_chk = (int(c.generate_state(1)[0]) for c in ss.spawn(3))
    estimates: list[Estimate] = []
    sample_sets = {}
    for scope, along, sd in (("set", False, s_set), ("reference", True, s_ref)):
        smp = draw_samples(problem, mf, oset, wt, n, sd, along=along)
        sample_sets[scope] = smp
        timings[f"sampled_{scope}"] = smp.seconds
        for q in QUANTITIES:
            estimates.append(Estimate(
                quantity=q, method="sampled", scope=scope, value=float(smp.values[q].max()),
                kind=_KIND["sampled"], label=f"sampled maximum of {n} seeded points (lower "
                "estimate)", samples=n, seed=sd, diagnostics={"argmax": smp.argmax[q]},
                seconds=smp.seconds))
        if "evt" in methods:
            t = time.perf_counter()
            for q in QUANTITIES:
                fit = evt_estimate(smp.values[q], lp.evt_blocks)
                estimates.append(Estimate(
                    quantity=q, method="evt", scope=scope, value=fit.pop("value"),
                    kind=_KIND["evt"], label="Wood-Zhang reverse-Weibull location "
                    "(estimate, not a bound)", samples=n, seed=sd, diagnostics=fit,
                    note=fit["note"]))
            timings[f"evt_{scope}"] = time.perf_counter() - t
    if "sound" in methods:
        try:
            notes += mf.check_contract(np.random.default_rng(s_chk), oset)
            contract_error = None
        except ValueError as exc:
            contract_error = str(exc)
        for scope, along in (("set", False), ("reference", True)):
            default = lp.sound_boxes or (MAX_BOXES_SET_CENTRED if SOUND_EVALUATOR == "centred"
                                         else MAX_BOXES_SET)
            budget = (max_boxes if max_boxes is not None else
                      (default if not along else MAX_BOXES_REFERENCE))
            est = _sound_estimates(problem, mf, oset, wt, along, scope, sample_sets[scope],
                                   subdiv, budget, rtol, contract_error)
            estimates += est
            timings[f"sound_{scope}"] = est[0].seconds
    # Profile along the reference on a deterministic grid (for plots).
    t = time.perf_counter()
    tg = np.linspace(*oset.t_range, PROFILE_POINTS)
    xd = problem.reference.state(tg).reshape(nx, tg.size)
    ud = problem.reference.input(tg).reshape(problem.model.nu, tg.size)
    z = np.zeros_like(xd) if oset.kind == "reference-box" else xd.copy()
    pv = point_values(mf.evaluate(z, ud.copy(), xd, ud), wt)
    profile = {"t": tg.tolist(), **{q: pv[q].tolist() for q in QUANTITIES}}
    timings["profile"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_all
    return LipschitzReport(scenario=sc.name, scenario_sha256=sc.sha256(), frame=frame,
                           P=wt.P, operating_set=oset.to_data(), estimates=estimates,
                           profile=profile, paper_value=lp.paper_value, timings=timings,
                           notes=notes, seed=seed)


def refinement_focus(bound: str) -> tuple[str, ...]:
    """The quantities the sound branch and bound refines for a trigger bound form.

    The ``lognorm`` form uses ``mu`` only (docs/bound-forms.md §1); the other forms use
    ``L_P``, and ``mu`` is refined too because it decides what a ``lognorm`` variant of the
    design would get; ``l2`` is only reported (docs/sound-bounds.md §5).  The others stay
    sound upper bounds on the same leaves, only looser.

    Parameters
    ----------
    bound : str
        ``trigger.bound`` of the scenario.

    Returns
    -------
    tuple of str
    """
    return ("mu",) if bound == "lognorm" else ("LP", "mu")


def _sound_estimates(problem: Problem, mf, oset, wt, along: bool, scope: str, smp,  # noqa: ANN001
                     subdiv: int, budget: int, rtol: float,
                     contract_error: str | None) -> list[Estimate]:
    label = ("sound upper bound (interval branch and bound, vectorised numpy intervals with "
             "outward rounding, centred forms with vertex enumeration; docs/sound-bounds.md)"
             if SOUND_EVALUATOR == "centred" else
             "sound upper bound (interval branch and bound with mpmath.iv, mid-radius / "
             "magnitude norm bounds)")
    t = time.perf_counter()
    reason = contract_error
    res = None
    # along the reference (cheap: time is the only axis) every quantity is refined
    focus = refinement_focus(problem.scenario.trigger.bound) if not along else None
    if reason is None:
        try:
            res = sound_bounds(problem, mf, oset, wt, along=along,
                               lower={q: float(smp.values[q].max()) for q in QUANTITIES},
                               subdivisions=subdiv, max_boxes=budget, rtol=rtol,
                               focus=focus, evaluator=SOUND_EVALUATOR,
                               kinks=bool(problem.scenario.lipschitz.kink_branches))
        except UnsupportedOperationError as exc:
            reason = f"no sound interval rule: {exc}"
    secs = time.perf_counter() - t
    if res is not None and res.kink_branches:
        label += "; smooth branches of |.| on boxes at a kink (docs/sound-bounds.md §7)"
    out = []
    for q in QUANTITIES:
        if res is None:
            out.append(Estimate(quantity=q, method="sound", scope=scope, value=None,
                                kind=_KIND["sound"], label=label, seconds=secs,
                                note=f"unavailable: {reason}"))
            continue
        v = res.values[q]
        note = "" if res.converged[q] else (
            f"refinement budget ({budget} boxes) spent before the bound came within "
            f"rtol = {rtol} of the lower value; the bound is valid but loose")
        if not np.isfinite(v):
            note = "enclosure unbounded on part of the set; no finite sound bound"
        out.append(Estimate(quantity=q, method="sound", scope=scope,
                            value=float(v) if np.isfinite(v) else None, kind=_KIND["sound"],
                            label=label, diagnostics=res.diagnostics(q), seconds=secs,
                            note=note))
    return out


# -- the constant the trigger uses -------------------------------------------------------
class TriggerConstant(NamedTuple):
    """The trigger's Lipschitz constant: value, what backs it, and a readable label."""

    value: float
    evidence: ConstantEvidence
    label: str


def trigger_lipschitz(problem: Problem, P: np.ndarray, frame: str, *,
                      seed: int | None = None) -> TriggerConstant:
    """The ``P``-norm Lipschitz constant ``L_P`` the trigger should use, and its label.

    The sound upper bound over the operating set (docs/math.md §5.1: ``L = L_P``) when it can be
    had; otherwise the extreme-value estimate when its fit is good, else the sampled maximum
    -- the label then says that it is **not** a bound.  Computed by
    :func:`lipschitz_constants` (cached per process on the scenario hash, ``P``, frame and
    seed, default ``problem.scenario.seed``) and :func:`trigger_constant_from_report`.

    Returns
    -------
    TriggerConstant
        ``L_P``, its :class:`~stmpc_verify.core.design.ConstantEvidence`, and a label such as
        ``"sound (interval B&B over reference-box, 1234 boxes)"``.
    """
    _check_frame(frame)
    wt = weighting(P, problem.model.nx)
    seed = problem.scenario.seed if seed is None else int(seed)
    return trigger_constant_from_report(lipschitz_constants(problem, wt.P, frame, seed=seed),
                                        frame)


def trigger_constant_from_report(rep: LipschitzReport, frame: str) -> TriggerConstant:
    """The trigger's ``L_P`` from a computed :class:`LipschitzReport`: the sound bound over the
    operating set when there is one, else the extreme-value estimate when its fit is good, else
    the sampled maximum (the last two labelled as **not** bounds).

    Parameters
    ----------
    rep : LipschitzReport
        From :func:`lipschitz_constants`.
    frame : str
        The frame the report was computed in (for the label).

    Returns
    -------
    TriggerConstant
    """
    return _constant_from_report(rep, "LP", frame, "")


def _constant_from_report(rep: LipschitzReport, q: str, frame: str,
                          name: str) -> TriggerConstant:
    """The selection rule shared by ``L_P`` and ``mu``: the sound bound over the set, else a
    well-fitted extreme-value estimate, else the sampled maximum (the last two labelled as
    **not** bounds); ``name`` ("" or "mu") goes into the label."""
    pre, of = (f" {name}", f" of {name}") if name else ("", "")
    snd = rep.get(q, "sound", "set")
    smp = rep.get(q, "sampled", "set")
    if snd.value is not None:
        return TriggerConstant(
            float(snd.value), ConstantEvidence.SOUND,
            f"sound{pre} (interval branch and bound over the {rep.operating_set['kind']}, "
            f"{snd.diagnostics.get('boxes_evaluated')} boxes, frame {frame}; sampled lower "
            f"value {smp.value:.4g})")
    evt = rep.get(q, "evt", "set")
    if evt.value is not None and evt.diagnostics.get("fit_ok"):
        return TriggerConstant(float(evt.value), ConstantEvidence.EXTREME_VALUE,
                               f"evt estimate{of}, NOT a bound (sound unavailable: "
                               f"{snd.note}; frame {frame})")
    return TriggerConstant(float(smp.value), ConstantEvidence.SAMPLED,  # type: ignore[arg-type]
                           f"sampled maximum{of}, NOT a bound (sound unavailable: "
                           f"{snd.note}; frame {frame})")


def trigger_lognorm(problem: Problem, P: np.ndarray, frame: str, *,
                    seed: int | None = None) -> TriggerConstant:
    """The one-sided Lipschitz constant ``mu`` the ``lognorm`` bound form uses: the sound
    upper bound of ``sup mu_P(A)`` over the operating set (docs/bound-forms.md §1, (C1)), else
    the EVT estimate (good fit) or the sampled maximum, labelled as **not** a bound.

    ``A`` is the frame-corrected Jacobian of :mod:`.sets`; the operating set is a box, convex
    in ``x`` at each ``t``, which the log-norm form of Lemma 1 needs for the segment between
    ``x`` and ``x_hat`` (docs/bound-forms.md §1, (C2)).  Cached with
    :func:`lipschitz_constants`.

    Returns
    -------
    TriggerConstant
        ``mu`` (either sign), its evidence and its label.
    """
    _check_frame(frame)
    wt = weighting(P, problem.model.nx)
    seed = problem.scenario.seed if seed is None else int(seed)
    return lognorm_from_report(lipschitz_constants(problem, wt.P, frame, seed=seed), frame)


def lognorm_from_report(rep: LipschitzReport, frame: str) -> TriggerConstant:
    """``mu`` for the ``lognorm`` form from a computed report (see :func:`trigger_lognorm`)."""
    return _constant_from_report(rep, "mu", frame, "mu")
