"""What a failing check means and which parameter moves it (the report's "why not" lines).

One entry per check id (:data:`HINTS`): the unit of its value and threshold, its meaning in
words, and the parameters that move it, with the direction. The directions are read off the
formulas (docs/math.md §5, the functions in :mod:`stmpc_verify.core.bounds` and
:mod:`stmpc_verify.offline.conditions`):

* Lemma 2: ``delta_min = (1/L) ln(1 + g)``, ``g = L (r - d) e^{-L T} / w_bar``, grows
  with ``r - d`` and falls with ``T`` and ``w_bar = c_w eta``; it falls with ``L`` too:
  ``g' = g (1 - L T) / L``, so ``L^2 d(delta)/dL = g (1 - L T)/(1 + g) - ln(1 + g)
  <= g/(1 + g) - ln(1 + g) <= 0``;
* rule (14): ``theta = (r - d) e^{-L T}`` grows with ``r - d``, falls with ``L`` and ``T``;
* A3: ``c min(delta, T) >= 2 ln(1/alpha)``: the left side grows with ``c`` (``lmin(Q)/lmax(P)``
  or ``c* = lmin(P^-1 Q)``) and with ``delta`` (Lemma 2); the right side falls as ``alpha -> 1``
  (but ``d = alpha r`` then grows and ``r - d`` shrinks, which lowers ``delta_min``);
* H1: ``min(delta, T) >= (1 - alpha) T``; H2: ``sup_[0, d] (T - d + tau) e^{-c tau/2} <= alpha T``
  (``d`` here the shortest inter-trigger time): both easier with larger ``delta`` and ``alpha``.
  The H2 supremum does not grow with ``d``: for ``d' > d`` every term on ``[0, d]`` drops by
  ``(d' - d) e^{-c tau/2}``, and on the added range ``[d, d']`` the terms stay below
  ``T e^{-c d/2}``, the old term at ``tau = d``; it falls with ``c`` (each term does);
* H3: ``c* r >= 2 w_bar``: larger ``r``, larger ``c*``, smaller ``eta``;
* ``trigger.grid``: ``min(delta_min, T) >= delta_s``: as Lemma 2.

The model-dependent checks (Lipschitz set, Assumption 2, H4, H5) move with the region
``r`` and the design of ``P, K``; their hints say so in words.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from stmpc_verify.core.certificate import Certificate, Check
from stmpc_verify.core.evidence_text import number

__all__ = ["Hint", "HINTS", "hint_for", "why_lines", "by_construction", "design_warnings",
           "grid_floor_note", "grid_floored", "lqr_convention", "moves_for", "num", "unit_of",
           "worst_input",
           "name_states"]

#: The moves of delta_min (Lemma 2), shared by the checks that need a longer inter-trigger time.
_DELTA = "smaller L (smaller Lipschitz box), larger r - d, shorter T, smaller eta"


@dataclass(frozen=True)
class Hint:
    """Unit of value/threshold, meaning in words, parameters and directions."""

    unit: str
    meaning: str
    moves: str


HINTS: dict[str, Hint] = {
    "lipschitz.valid": Hint(
        "1/s", "the trigger's L must be at least the sound upper bound of the model's "
               "Lipschitz constant on the operating set",
        "use the sound L (`lipschitz.use`), or a smaller operating box"),
    "lipschitz.paper": Hint(
        "1/s", "the paper's l_f is below slopes of f_e actually sampled on the operating set: "
               "it is not a Lipschitz constant of this model",
        "use the computed L (`lipschitz.use`) instead of the paper's value"),
    "lipschitz.set": Hint(
        "- (extent / room)", "the predicted trajectories (tube of radius r + d (N - 1) around "
        "the reference) and x0 must stay inside the box on which L was computed",
        "larger `lipschitz.box_halfwidth` (raises L), or smaller r and d, or a shorter horizon "
        "(fewer steps N)"),
    "A2.structural": Hint(
        "V/s", "Assumption 2 fails where the input cannot act: along those directions "
               "V_dot + ||x_e||_Q^2 > 0 for every terminal law",
        "a P designed for the model (`terminal.design` = lqr or sdp) instead of a given "
        "diagonal P; smaller Q"),
    "A2.region": Hint(
        "V/s", "the terminal cost does not decrease by the stage cost everywhere in X_r "
               "(Assumption 2, a counterexample point was found)",
        "smaller r (region), `terminal.design` = sdp, smaller Q or larger R"),
    "H4": Hint(
        "input units", "the local law u_d + kappa(x_e) leaves the input bounds somewhere in X_r",
        "smaller r, larger R (smaller gain K), wider input bounds"),
    "H5": Hint(
        "- (L1 slack)", "the OCP has no feasible point at t_0 from the scenario's x0 (the soft "
                        "OCP needs the slack shown to reach X_r)",
        "longer horizon T, larger r (larger terminal set), wider input bounds"),
    "lemma1.paper-literal": Hint(
        "- (ratio)", "the paper's printed Lemma-1 bound is below the true inter-sample "
                     "deviation (informational: the consistent form is used)",
        "none: a property of the printed formula"),
    "lemma1": Hint(
        "- (ratio)", "the inter-sample bound used by the trigger must cover the worst "
                     "disturbance effect",
        "a larger w_bar (the refined w_bar is exact), or another `trigger.bound`"),
    "rule14.paper": Hint(
        "P-norm", "the paper's printed threshold does not fit in r - d: theta_paper e^{L T} = "
                  "(r - d) / (eta sqrt(lmax(P))) <= r - d holds only when eta sqrt(lmax(P)) >= 1 "
                  "(informational: the printed rule divides by eta)",
        "larger eta or larger lmax(P); r - d, L and T cancel out"),
    "rule14": Hint(
        "P-norm", "the trigger threshold theta = (r - d) e^{-L T} must be positive",
        "larger r - d, smaller L, shorter T"),
    "lemma2": Hint("s", "the guaranteed minimum inter-trigger time delta_min", _DELTA),
    "trigger.grid": Hint(
        "s", "the guaranteed inter-trigger time is shorter than one sensor period, so the "
             "trigger cannot schedule its next sample on the grid", _DELTA),
    "A3": Hint(
        "- (dimensionless)", "Assumption 3: the cost decay over one inter-trigger time must "
        "beat the terminal-set shrink alpha",
        "longer inter-trigger time (" + _DELTA + "); larger c or c* (larger lmin(Q) relative to "
        "P); alpha closer to 1 (with r fixed this raises d = alpha r and shortens delta_min)"),
    "H1": Hint(
        "s", "the inter-trigger time must be at least (1 - alpha) T",
        "longer inter-trigger time (" + _DELTA + "); alpha closer to 1"),
    "H2": Hint(
        "s", "the value function must decay between two triggers",
        "longer inter-trigger time (" + _DELTA + "); larger c*; alpha closer to 1"),
    "H3": Hint(
        "P-norm/s", "X_r must be robustly invariant: the decay c* r must dominate 2 w_bar",
        "larger r, larger c* (P better matched to Q), smaller eta"),
    "theorem1": Hint(
        "- (cost)", "Theorem 1: the optimal cost must decrease from points just outside X_r by "
        "more than the disturbance can add",
        "a longer inter-trigger time delta (the left side integrates over [0, delta], the right "
        "side's factor 1 - e^{-L (T - delta)} shrinks); a smaller right side "
        "L_Q sqrt(lmax(Q)/lmin(P)) (r - d) / L (note: a larger r - d raises it)"),
}


def hint_for(check_id: str) -> Hint | None:
    """The hint of ``check_id``: exact id first, then its prefix (``"H4.toolkit"`` -> ``"H4"``)."""
    if check_id in HINTS:
        return HINTS[check_id]
    return HINTS.get(check_id.split(".")[0])


def num(v: Any, digits: int = 4) -> str:
    """A number for prose and tables: ``∞`` for infinity, ``not computed`` for a missing value
    (:func:`stmpc_verify.core.evidence_text.number` for floats)."""
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "not computed (NaN)" if math.isnan(v) else number(v, digits)
    return "not computed" if v is None else str(v)


def name_states(text: str | None, cert: Certificate) -> str | None:
    """Replace state indices (``coordinate 4``) by the state's name and unit."""
    if not text:
        return text
    names = cert.quantities.get("state_names") or []
    units = cert.quantities.get("state_units") or [""] * len(names)

    def sub(m: re.Match[str]) -> str:
        i = int(m.group(1))
        if 0 <= i < len(names):
            return f"state {names[i]} ({units[i] or '-'})"
        return m.group(0)

    return re.sub(r"coordinate (\d+)", sub, text)


def worst_input(c: Check, cert: Certificate) -> str | None:
    """For H4: "input <name> (<unit>) at t = ... s", the input and time of the largest excess."""
    i = c.data.get("input") if c.data else None
    names = cert.quantities.get("input_names") or []
    if i is None:
        return None
    units = cert.quantities.get("input_units") or []
    name = names[i] if i < len(names) else f"#{i}"
    unit = f" ({units[i]})" if i < len(units) else ""
    t = c.data.get("t")
    return f"input {name}{unit}" + ("" if t is None else f" at t = {num(float(t))} s")


def unit_of(c: Check, cert: Certificate) -> str:
    """The unit of a check's value and threshold (``"-"`` prefixed: dimensionless kinds)."""
    h = hint_for(c.id)
    if h is None:
        return "n/a"
    if h.unit == "input units":
        i = c.data.get("input") if c.data else None
        units = cert.quantities.get("input_units") or []
        if i is not None and i < len(units):
            return units[i]
    return h.unit


_NEG = {">=": "<", ">": "<=", "<=": ">", "<": ">=", "=": "!="}


def by_construction(c: Check) -> bool:
    """True for a check that compares a quantity with itself (``L >= its own sound bound``,
    ``w_bar / w_n = 1`` when ``w_bar`` is ``w_n``): it holds by construction, and is shown as
    such, not counted among the checks that passed."""
    if c.verdict != "holds" or c.value is None or c.threshold is None:
        return False
    if c.id == "lipschitz.valid":
        return c.value == c.threshold
    if c.id == "lemma1.gronwall":
        return c.value == c.threshold == 1.0
    return False


def grid_floored(c: Check, cert: Certificate) -> tuple[float, float, float, float] | None:
    """``(delta_min, T, delta_s, floor)`` for a check evaluated at the grid-floored
    inter-trigger time ``floor_(delta_s)(min(delta_min, T))`` (the consistent A3, H1, H2 and
    Theorem-1 forms, docs/math.md §8.1); ``None`` for the others."""
    if c.condition not in ("A3", "H1", "H2", "theorem1") or c.form == "paper":
        return None
    from stmpc_verify.offline.conditions import grid_floor

    q = cert.quantities
    inp = q.get("closed_form_inputs", {})
    bound = q.get("design", {}).get("bound", "gronwall")
    key = bound if bound in ("paper-linexp", "paper-literal") else "gronwall"
    dm = q.get("delta_min", {}).get(key, {}).get("value")
    ds, T = inp.get("delta_s"), q.get("T")
    if dm is None or ds is None or T is None:
        return None
    return float(dm), float(T), float(ds), grid_floor(float(dm), float(T), float(ds))


def grid_floor_note(c: Check, cert: Certificate) -> str | None:
    """For the checks evaluated at the grid-floored inter-trigger time, the floor in numbers."""
    g = grid_floored(c, cert)
    if g is None:
        return None
    dm, T, ds, fl = g
    return (f"delta = floor_(delta_s)(min(delta_min, T)) = floor_{num(ds)} s(min({num(dm)} s, "
            f"{num(T)} s)) = {num(fl)} s (the trigger's instants are on the {num(ds)} s grid)")


#: Moves of A3 and H2 when the inter-trigger time is capped at T (delta_min >= T): then
#: A3 reads c* T >= 2 ln(1/alpha) and H2 sup_[0, T] tau e^{-c* tau/2} <= alpha T, i.e.
#: T >= 2 / (e c* alpha) when T > 2/c*: both ease with a longer T, not a shorter one.
_CAPPED = {
    "A3": "here delta is capped at T (delta_min >= T), so: a longer T (while delta_min stays "
          "above it), larger c or c* (larger lmin(Q) relative to P), alpha closer to 1",
    "H2": "here delta is capped at T (delta_min >= T), so: a longer T (while delta_min stays "
          "above it), larger c*, alpha closer to 1",
}


def moves_for(c: Check, cert: Certificate) -> str:
    """The parameter moves of ``c``: its hint's, or, for A3/H2 evaluated at the cap
    ``delta = T``, the capped moves (:data:`_CAPPED`; a shorter T would not help there)."""
    h = hint_for(c.id)
    if h is None:
        return "n/a"
    g = grid_floored(c, cert)
    if g is not None and c.condition in _CAPPED and g[0] >= g[1]:
        return _CAPPED[c.condition]
    return h.moves


def why_lines(cert: Certificate, checks: list[Check], short: bool = False,
              moves: bool = True) -> list[str]:
    """One line per failing or inconclusive check: value and threshold with units, the
    meaning, and which parameter moves it in which direction (``short``: without the
    meaning and the grid-floor note, for the terminal; ``moves=False``: value and threshold
    only, for a consequence shown under its root)."""
    out = []
    for c in checks:
        h = hint_for(c.id)
        u = unit_of(c, cert)
        unit = "" if u.startswith("-") or u in ("n/a", "input units") else f" {u}"
        if c.verdict == "inconclusive" or c.value is None or c.threshold is None:
            head = f"`{c.id}` inconclusive"
            if c.value is not None or c.threshold is not None:
                head += f" ({num(c.value)}{unit} {c.sense} {num(c.threshold)}{unit})"
            reason = c.note or "not evaluated"
            line = f"{head}: {reason}"
        else:
            neg = _NEG.get(c.sense, "vs")
            line = f"`{c.id}` fails: {num(c.value)}{unit} {neg} {num(c.threshold)}{unit}"
            if h and h.unit.startswith("-"):
                line += f" ({h.unit[3:-1] if h.unit.startswith('- (') else 'dimensionless'})"
            if c.id == "lipschitz.set" and c.note:
                line += f" ({name_states(c.note, cert)})"
            if c.condition == "H4" and worst_input(c, cert):
                line += f" (worst: {worst_input(c, cert)})"
        mv = moves_for(c, cert)
        if h and short and moves:
            line += f"; moves it: {mv}"
        elif h and moves:
            line += f" -- {h.meaning}. Moves it: {mv}."
        floor = None if short else grid_floor_note(c, cert)
        if floor:
            line += f" Evaluated at {floor}."
        out.append(line)
    return out


def lqr_convention(cert: Certificate) -> str | None:
    """The LQR terminal P's convention (it is (1 + rho) times the Riccati solution)."""
    method = cert.quantities.get("terminal", {}).get("method")
    if method not in ("lqr", "lqr-scheduled"):
        return None
    from stmpc_verify.offline.terminal.sdp import COST_MARGIN

    rho = COST_MARGIN
    which = ("the mean of the Riccati solutions P_i at the reference samples (each solving"
             if method == "lqr-scheduled" else "the Riccati solution (solving")
    return (f"P convention (terminal design {method!r}): P = (1 + rho) P_ric = {1 + rho:g} P_ric "
            f"with rho = {rho:g}, where P_ric is {which} (A - BK)^T P + P (A - BK) + Q + "
            "K^T R K = 0 of its linearisation). P_ric makes V_dot + ||x_e||_Q^2 "
            "+ ||kappa||_R^2 exactly 0 at the design point, so Assumption 2 would have no "
            f"margin; scaling by {1 + rho:g} (the Riccati solution of the weights "
            f"{1 + rho:g} Q, {1 + rho:g} R, same gain K) gives V_dot + E = -rho E there and room "
            "for the nonlinearity elsewhere (stmpc_verify/offline/terminal/lqr.py, "
            "terminal/__init__.py)")


def design_warnings(cert: Certificate) -> list[str]:
    """Degenerate designs, for the report's first screen."""
    q, sc = cert.quantities, cert.scenario
    out = []
    e0 = q.get("x0_error_P")
    r = q.get("r")
    if e0 is not None and r is not None and e0 <= r:
        out.append(f"x0 is inside X_r (||x0 - x_d(0)||_P = {num(e0)} <= r = {num(r)}): the "
                   "STMPC starts on the terminal law and never solves its OCP, so the OCP "
                   "conditions (H5, Theorem 1) say nothing about this run")
    T = q.get("T")
    dt = sc.get("horizon", {}).get("control_period")
    if T is not None and dt and round(float(T) / float(dt)) == 1:
        out.append(f"one-step horizon: T = {num(T)} s = one control period ({num(dt)} s); the "
                   "OCP optimises a single input and the next trigger comes at most one "
                   "control period later")
    eta, eta_max = q.get("eta"), q.get("eta_max")
    if eta is not None and eta_max is not None and eta > eta_max:
        out.append(f"the scenario's eta = {num(eta)} is above eta_max = {num(eta_max)} of this "
                   "design: no certificate at this disturbance bound")
    elif eta is not None and eta_max is None and q.get("eta_max_blockers"):
        out.append("no eta_max for this design: required checks outside the eta search fail "
                   f"at the design as given (scenario eta = {num(eta)}; see 'What blocks "
                   "eta_max')")
    elif eta is not None and eta_max is None:
        out.append(f"no eta > 0 makes the closed-form checks hold for this design (scenario "
                   f"eta = {num(eta)})")
    r_file = sc.get("terminal", {}).get("r")
    if r_file is not None and r is not None and not math.isclose(float(r_file), float(r),
                                                                 rel_tol=1e-9):
        out.append(f"the radius given in the file, r = {num(float(r_file), 6)}, was replaced "
                   f"by the computed r = {num(float(r), 6)} (terminal design "
                   f"{q.get('terminal', {}).get('method')!r}); every check uses the computed one")
    return out
