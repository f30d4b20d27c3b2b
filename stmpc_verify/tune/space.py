"""The search space of one tune: dimensions from the ``[tune]`` table (docs/tune.md §2).

A trial's parameters are a flat dict (``R_scale``, ``T_periods``, ``alpha``, ``design``, ...);
:meth:`SearchSpace.updates` turns them into the dotted scenario updates of
:meth:`stmpc_verify.core.scenario.Scenario.with_updates`, plus one ``[assumptions]`` entry per
changed field, so that each trial scenario says what the tune changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.scenario import Scenario
from stmpc_verify.core.scenario_tune import TuneSpec

#: The fields of the user's problem; the tune changes them only when ``[tune]`` opens them.
USER_FIELDS = {"eta": "disturbance.eta", "x0": "x0"}


@dataclass(frozen=True)
class Dim:
    """One dimension: ``kind`` is ``float`` (``log`` scale or not), ``int`` or ``cat``."""

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()

    @property
    def fixed(self) -> bool:
        if self.kind == "cat":
            return len(self.choices) == 1
        return self.low == self.high

    def value_if_fixed(self) -> Any:
        return self.choices[0] if self.kind == "cat" else (
            int(self.low) if self.kind == "int" else self.low)

    def contains(self, v: Any) -> bool:
        if self.kind == "cat":
            return v in self.choices
        return self.low - 1e-12 * abs(self.low) <= v <= self.high + 1e-12 * abs(self.high)


def _scale_matrix(spec: list, s: float) -> list:
    return (np.asarray(spec, float) * s).tolist()


class SearchSpace:
    """The dimensions of ``scenario``'s ``[tune]`` table and how a point changes the scenario.

    Parameters
    ----------
    scenario : Scenario
        The user's scenario (its ``tune`` table, or the defaults of
        :class:`~stmpc_verify.core.scenario_tune.TuneSpec`).
    bound_forms : sequence of str
        Trigger bound forms certify offers (``stmpc_verify.core.bounds.BOUND_FORMS`` at run time).
    box_base : sequence of float, optional
        Lipschitz box half-widths that ``lipschitz_box_scale`` multiplies (the scenario's or
        the default derived from ``x0``).

    Raises
    ------
    ScenarioError
        ``tune``: when every dimension is fixed (nothing to search).
    """

    def __init__(self, scenario: Scenario, bound_forms: tuple[str, ...],
                 box_base: list[float] | None = None) -> None:
        self.base = scenario
        spec = scenario.tune or TuneSpec()
        self.spec = spec
        self.box_base = box_base
        sc = scenario
        n_sc = sc.horizon.N
        dims = [Dim("R_scale", "float", *spec.R_scale, log=True)]
        if spec.Q_scale is not None:
            dims.append(Dim("Q_scale", "float", *spec.Q_scale, log=True))
        tp = spec.T_periods or [1, n_sc]
        dims.append(Dim("T_periods", "int", float(tp[0]), float(tp[1])))
        a_lo, a_hi = spec.alpha
        if "alpha" not in spec.model_fields_set:  # the default range holds the user's alpha
            a_lo, a_hi = min(a_lo, sc.terminal.alpha), max(a_hi, sc.terminal.alpha)
        dims.append(Dim("alpha", "float", a_lo, a_hi))
        designs = tuple(d for d in spec.designs if d != "given" or sc.weights.P is not None)
        if not designs:
            raise ScenarioError("tune.designs", "only 'given', but the scenario has no weights.P")
        dims.append(Dim("design", "cat", choices=designs))
        if "sdp" in designs:
            dims.append(Dim("sdp_objective", "cat",
                            choices=tuple(spec.sdp_objectives or [sc.terminal.objective])))
        dims.append(Dim("frame", "cat", choices=tuple(spec.frames or [sc.terminal.frame])))
        forms = tuple(spec.bounds or bound_forms)
        unknown = [b for b in forms if b not in bound_forms]
        if unknown:
            raise ScenarioError("tune.bounds", f"unknown bound form {unknown[0]!r} "
                                f"(known: {', '.join(bound_forms)})")
        dims.append(Dim("bound", "cat", choices=forms))
        dims.append(Dim("sampling_period", "cat", choices=tuple(
            spec.sampling_periods or [sc.trigger.sampling_period])))
        if spec.lipschitz_box_scale is not None:
            if box_base is None:
                raise ScenarioError("tune.lipschitz_box_scale",
                                    "needs a reference-box operating set")
            dims.append(Dim("box_scale", "float", *spec.lipschitz_box_scale, log=True))
        if spec.eta is not None:
            dims.append(Dim("eta", "float", *spec.eta, log=spec.eta[0] > 0))
        if spec.x0 is not None:
            for i, x in enumerate(spec.x0):
                if len(x) != len(sc.x0):
                    raise ScenarioError(f"tune.x0[{i}]", f"has {len(x)} entries, expected "
                                        f"{len(sc.x0)}")
            dims.append(Dim("x0_index", "cat", choices=tuple(range(len(spec.x0)))))
        self.dims = dims
        if all(d.fixed for d in dims):
            raise ScenarioError("tune", "every dimension of the search space is fixed: "
                                "nothing to tune")

    # -- the user's fields -----------------------------------------------------------------
    @property
    def opened(self) -> dict[str, str]:
        """User fields the table opens (``{"disturbance.eta": "[lo, hi]"}``), else empty."""
        out = {}
        if self.spec.eta is not None:
            out["disturbance.eta"] = f"searched in {self.spec.eta} (user's value " \
                                     f"{self.base.disturbance.eta:g})"
        if self.spec.x0 is not None:
            out["x0"] = f"chosen among {len(self.spec.x0)} candidates (user's x0 " \
                        f"{self.base.x0})"
        return out

    # -- points ------------------------------------------------------------------------------
    def suggest(self, trial: Any) -> dict[str, Any]:
        """Draw a point from an optuna trial (fixed dimensions are recorded, not drawn)."""
        p: dict[str, Any] = {}
        for d in self.dims:
            if d.name == "sdp_objective" and p.get("design") != "sdp":
                continue
            if d.fixed:
                p[d.name] = d.value_if_fixed()
            elif d.kind == "float":
                p[d.name] = trial.suggest_float(d.name, d.low, d.high, log=d.log)
            elif d.kind == "int":
                p[d.name] = trial.suggest_int(d.name, int(d.low), int(d.high))
            else:
                p[d.name] = trial.suggest_categorical(d.name, list(d.choices))
        return p

    def start(self) -> dict[str, Any] | None:
        """The user's own design as a point, or ``None`` when it lies outside the space."""
        sc = self.base
        p: dict[str, Any] = {"R_scale": 1.0, "Q_scale": 1.0, "T_periods": sc.horizon.N,
                             "alpha": sc.terminal.alpha, "design": sc.terminal.design,
                             "sdp_objective": sc.terminal.objective,
                             "frame": sc.terminal.frame, "bound": sc.trigger.bound,
                             "sampling_period": sc.trigger.sampling_period, "box_scale": 1.0,
                             "eta": sc.disturbance.eta, "x0_index": None}
        out = {}
        for d in self.dims:
            if d.name == "sdp_objective" and out.get("design") != "sdp":
                continue
            if d.name == "x0_index":
                idx = [i for i, x in enumerate(self.spec.x0 or []) if
                       np.allclose(x, sc.x0)]
                if not idx:
                    return None
                p[d.name] = idx[0]
            if not d.contains(p[d.name]):
                return None
            out[d.name] = p[d.name]
        return out

    def distributions_params(self, params: dict[str, Any]) -> dict[str, Any]:
        """The drawn (non-fixed) part of ``params``, as optuna stores it."""
        names = {d.name for d in self.dims if not d.fixed}
        return {k: v for k, v in params.items() if k in names}

    def updates(self, params: dict[str, Any], note: str = "stmpc-verify tune") -> dict[str, Any]:
        """Dotted scenario updates for ``params`` plus the ``[assumptions]`` entries."""
        sc = self.base
        up: dict[str, Any] = {}
        if not math.isclose(params.get("R_scale", 1.0), 1.0):
            up["weights.R"] = _scale_matrix(sc.weights.R, params["R_scale"])
        if not math.isclose(params.get("Q_scale", 1.0), 1.0):
            up["weights.Q"] = _scale_matrix(sc.weights.Q, params["Q_scale"])
        k = int(params.get("T_periods", sc.horizon.N))
        if k != sc.horizon.N:
            up["horizon.T"] = float(np.round(k * sc.horizon.control_period, 12))
        if not math.isclose(params.get("alpha", sc.terminal.alpha), sc.terminal.alpha):
            up["terminal.alpha"] = float(params["alpha"])
            up["terminal.d"] = None
        for key, field, cur in (("design", "terminal.design", sc.terminal.design),
                                ("sdp_objective", "terminal.objective", sc.terminal.objective),
                                ("frame", "terminal.frame", sc.terminal.frame),
                                ("bound", "trigger.bound", sc.trigger.bound),
                                ("sampling_period", "trigger.sampling_period",
                                 sc.trigger.sampling_period)):
            if key in params and params[key] != cur:
                up[field] = params[key]
        if "box_scale" in params and not math.isclose(params["box_scale"], 1.0):
            up["lipschitz.box_halfwidth"] = [float(h * params["box_scale"])
                                             for h in self.box_base]  # type: ignore[union-attr]
        if "eta" in params and params["eta"] != sc.disturbance.eta:
            up["disturbance.eta"] = float(params["eta"])
        if params.get("x0_index") is not None:
            x = [float(v) for v in self.spec.x0[params["x0_index"]]]  # type: ignore[index]
            if not np.allclose(x, sc.x0):
                up["x0"] = x
        notes = dict(sc.assumptions)
        for field in up:
            if field == "terminal.d":
                continue
            who = "OPENED by [tune] (the user's problem)" if field in USER_FIELDS.values() \
                else "tuned"
            notes[field] = f"{who}: {note}"
        if up:
            up["assumptions"] = notes
        return up
