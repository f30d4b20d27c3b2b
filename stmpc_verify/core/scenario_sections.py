"""The tables of a scenario file, one pydantic model per table (``[model]``, ``[trajectory]``,
``[weights]``, ``[horizon]``, ``[inputs]``, ``[disturbance]``, ``[terminal]``, ``[lipschitz]``,
``[trigger]``, ``[solver]``, ``[simulation]``), with their field documentation and the limits
that keep a scenario in memory and in the float range; the scenario itself is
:class:`stmpc_verify.core.scenario.Scenario`."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

MatrixSpec = list[float] | list[list[float]]


#: Largest accepted ``disturbance.eta``: a bound on ``||G w||_2`` in the units of ``dx/dt``
#: (for the Falcon AUV m/s^2 and rad/s^2). 1e6 is far beyond any physical disturbance, and
#: above about 1e154 the closed forms (``eta**2`` in Lemma 2) overflow a float.
ETA_LIMIT = 1e6


#: Largest magnitude accepted for any number of a scenario: far beyond any physical value,
#: and its square (weights, norms) still fits a float (1e200 < 1.8e308).
MAGNITUDE_LIMIT = 1e100


#: Largest OCP horizon N = T / control_period and simulation length duration / plant_step
#: (beyond them the transcription or the log would not fit in memory: bad input, not a crash).
MAX_HORIZON_STEPS = 10_000


MAX_PLANT_STEPS = 10_000_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


class ModelSpec(_Strict):
    """Which model: a built-in name or ``package.module:factory``, plus parameter overrides."""

    factory: str = "falcon"
    params: dict[str, float] = Field(default_factory=dict)


class TrajectorySpec(_Strict):
    """The reference: a planar path (docs/math.md §3, §7) or a constant equilibrium (regulation).

    ``kind = "constant"`` is a regulation problem: the reference is the equilibrium
    ``x_d(t) = x_eq`` with input ``u_d(t) = u_eq``, checked when the problem is built to satisfy
    ``f(x_eq, u_eq, 0) = 0`` and ``u_eq`` inside the input bounds; it needs no planar path
    and no reference builder in the model (the zero-speed check applies to paths only).
    """

    kind: Literal["sine", "figure-eight", "line", "circle", "expr", "constant"] = "sine"
    params: dict[str, float] = Field(default_factory=dict)
    x: str | None = Field(None, description="x_d(t) expression (kind = 'expr')")
    y: str | None = Field(None, description="y_d(t) expression (kind = 'expr')")
    x_eq: list[float] | None = Field(None, description="equilibrium state (kind = 'constant')")
    u_eq: list[float] | None = Field(None, description="equilibrium input (kind = 'constant')")

    @model_validator(mode="after")
    def _expr_fields(self) -> TrajectorySpec:
        from stmpc_verify.core.paths import BUILTIN_PATH_PARAMS

        if self.kind == "constant":
            if self.x_eq is None or self.u_eq is None:
                raise ValueError("kind 'constant' (regulation) needs both 'x_eq' (equilibrium "
                                 "state) and 'u_eq' (its input)")
            if self.params or self.x is not None or self.y is not None:
                raise ValueError("kind 'constant' takes only 'x_eq' and 'u_eq' (no params, "
                                 "no 'x'/'y')")
            return self
        if self.x_eq is not None or self.u_eq is not None:
            raise ValueError(f"'x_eq'/'u_eq' are only for kind 'constant', not {self.kind!r}")
        if self.kind == "expr":
            if not self.x or not self.y:
                raise ValueError("kind 'expr' needs both 'x' and 'y' expressions in t")
        else:
            if self.x is not None or self.y is not None:
                raise ValueError(f"'x'/'y' expressions are only for kind 'expr', not {self.kind!r}")
            allowed = BUILTIN_PATH_PARAMS[self.kind]
            for key in self.params:
                if key not in allowed:
                    raise ValueError(f"unknown parameter {key!r} for path {self.kind!r} "
                                     f"(known: {', '.join(allowed)})")
        return self


class WeightsSpec(_Strict):
    """Stage weights ``Q``, ``R`` and an optional terminal weight ``P`` (paper eq. (6)).

    A matrix is given either as its diagonal (a list) or in full (a list of rows).
    """

    Q: MatrixSpec
    R: MatrixSpec
    P: MatrixSpec | None = None


class HorizonSpec(_Strict):
    """Prediction horizon and OCP grid (docs/math.md §4, 8)."""

    T: float = Field(0.7, gt=0, description="prediction horizon (s)")
    control_period: float = Field(0.1, gt=0, description="ZOH / OCP grid period (s)")
    substeps: int = Field(10, ge=1, description="RK4 substeps per control period")

    @model_validator(mode="after")
    def _whole_number(self) -> HorizonSpec:
        n = self.T / self.control_period
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
            raise ValueError(f"T = {self.T} is not a whole number of control periods "
                             f"({self.control_period}); T / control_period = {n:.6g}")
        return self

    @property
    def N(self) -> int:
        return int(round(self.T / self.control_period))


class InputsSpec(_Strict):
    """Input bounds overriding the model's (componentwise, the set U)."""

    lower: list[float] | None = None
    upper: list[float] | None = None


class DisturbanceSpec(_Strict):
    """Declared bound ``eta`` on ``||n||_2`` and the profile used in simulation
    (docs/math.md §8)."""

    eta: float = Field(0.003, ge=0,
                       description="bound on ||G w||_2 (units of dx/dt); at most ETA_LIMIT")
    profile: Literal["sinusoidal", "constant", "random", "none"] = "sinusoidal"
    direction: list[float] | None = None
    n_modes: int = Field(4, ge=1)
    max_frequency: float = Field(1.0, gt=0)

    @field_validator("eta")
    @classmethod
    def _eta_limit(cls, v: float) -> float:
        if v > ETA_LIMIT:
            raise ValueError(f"{v:g} is above the accepted limit {ETA_LIMIT:g} (a bound on "
                             "||G w||_2 in the units of dx/dt; larger values are not physical "
                             "and overflow the closed forms)")
        return v


class TerminalSpec(_Strict):
    """Terminal ingredients (docs/math.md §5.4, 6): region ``X_r``, ``d = alpha r``, design method.

    Give two of ``r``, ``alpha``, ``d`` (all three must be consistent).
    """

    r: float | None = Field(None, gt=0)
    alpha: float | None = Field(None, gt=0, lt=1)
    d: float | None = Field(None, gt=0)
    design: Literal["given", "lqr", "lqr-scheduled", "sdp", "chen-allgower",
                    "lognorm-codesign"] = "sdp"
    codesign_mu: float | None = Field(
        None, description="lognorm-codesign: target P-log-norm mu of the frame-corrected "
        "Jacobian samples (docs/metric-codesign.md §2); default from codesign_tradeoff")
    # None = default (0.1 / 200), so that scenarios without the co-design keep their hash
    codesign_tradeoff: float | None = Field(
        None, ge=0, le=1, description="lognorm-codesign without codesign_mu: mu target = "
        "mu_min + tradeoff (mu_free - mu_min) (0: smallest mu, 1: the plain SDP's mu; "
        "default 0.1)")
    codesign_samples: int | None = Field(None, ge=1, description="lognorm-codesign: seeded "
                                         "Jacobian samples of the operating set in the "
                                         "log-norm LMIs (default 200)")
    kappa_shift: float | None = Field(None, gt=0, description="chen-allgower: the shift k of "
                                      "(A_K + k I)^T P + P (A_K + k I) = -(Q + K^T R K); "
                                      "default half of -max Re lambda(A_K)")
    radius_rule: Literal["safety", "bisection"] = Field(
        "safety", description="design radius from the worst-case-search radius: 0.9 x it, "
        "then halving (safety) or geometric bisection to 1 % (bisection), each trial "
        "re-checked at the worst-case-search level with independent seeds")
    frame: Literal["inertial", "reference"] = "reference"
    objective: Literal["decay", "min-lambda-max", "max-region"] = "max-region"
    sdp_solver: Literal["CLARABEL", "SCS"] = "CLARABEL"
    reference_samples: int = Field(60, ge=1, description="linearisation points along x_d")
    box_vertices: bool = Field(False, description="SDP: also linearise at the vertices of "
                               "the error box terminal.box_halfwidth (frame coordinates)")
    box_halfwidth: list[float] | None = Field(
        None, description="half-widths of the error box whose vertices the SDP covers")
    region_samples: int = Field(4000, ge=10)
    worst_case_starts: int = Field(16, ge=1)
    region_evidence: Literal["worst-case-search", "sound"] = Field(
        "worst-case-search", description="evidence level Assumption 2(2) on X_r must reach "
        "(A2.region); 'sound' = a branch and bound of docs/sound-region.md")
    sound_method: Literal["auto", "taylor", "ray"] = Field(
        "auto", description="sound branch and bound: 'taylor' = origin Taylor bound of the "
        "smooth branches (docs/sound-region.md §10), 'ray' = ray-wise bound (§2-§6), 'auto' = "
        "taylor, and ray only where taylor's preconditions fail")
    sound_budget: float = Field(20.0, gt=0, le=3600, description="seconds for the sound "
                                "level's branch and bound (docs/sound-region.md §6)")
    sound_evals: int | None = Field(None, ge=1, description="leaf evaluations for the sound "
                                    "level's branch and bound: a budget that does not depend "
                                    "on the machine (docs/sound-region.md §8); the seconds of "
                                    "sound_budget stay a cap (a Taylor leaf costs about 1/100 "
                                    "of a ray leaf)")

    @model_validator(mode="after")
    def _two_of_three(self) -> TerminalSpec:
        r, a, d = self.r, self.alpha, self.d
        given = sum(v is not None for v in (r, a, d))
        if given < 2:
            raise ValueError("give two of r, alpha, d (d = alpha * r)")
        if r is None:
            self.r = d / a  # type: ignore[operator]
        elif a is None:
            self.alpha = d / r  # type: ignore[operator]
        elif d is None:
            self.d = a * r
        elif not math.isclose(d, a * r, rel_tol=1e-9):
            raise ValueError(f"inconsistent: d = {d} but alpha * r = {a * r}")
        if not 0 < self.alpha < 1:  # type: ignore[operator]
            raise ValueError(f"alpha = d / r = {self.alpha:.6g} must lie in (0, 1)")
        if self.box_vertices:
            if self.design not in ("sdp", "lognorm-codesign"):
                raise ValueError("box_vertices applies to design = 'sdp' or "
                                 "'lognorm-codesign' only")
            if self.box_halfwidth is None:
                raise ValueError("box_vertices = true needs box_halfwidth")
        if self.box_halfwidth is not None and any(h <= 0 for h in self.box_halfwidth):
            raise ValueError("box_halfwidth entries must be > 0")
        return self


class LipschitzSpec(_Strict):
    """Lipschitz-constant settings (docs/math.md §5, 6)."""

    paper_value: float | None = Field(None, gt=0, description="l_f printed in the paper")
    operating_set: Literal["reference-box", "absolute-box"] = "reference-box"
    box_halfwidth: list[float] | None = Field(
        None, description="half-widths of the error box around x_d (reference-box)")
    box_lower: list[float] | None = None
    box_upper: list[float] | None = None
    samples: int = Field(2000, ge=10)
    evt_blocks: int = Field(50, ge=5)
    subdivisions: int = Field(4, ge=1, description="boxes per dimension for the sound bound")
    sound_boxes: int | None = Field(None, ge=10, description="evaluation budget of the sound "
                                    "branch and bound over the set (default 5000; 3000 with "
                                    "the mpmath evaluator)")
    kink_branches: bool = Field(
        False, description="sound bound: also bound the smooth branches of |.| on boxes at a "
        "kink (docs/sound-bounds.md §7); 0-4 % tighter on the shipped designs, the lipschitz "
        "stage about 1.8x slower")
    use: Literal["computed", "paper"] = Field(
        "computed", description="which L the trigger and conditions use")

    @model_validator(mode="after")
    def _box(self) -> LipschitzSpec:
        if self.operating_set == "absolute-box" and (self.box_lower is None
                                                     or self.box_upper is None):
            raise ValueError("absolute-box needs box_lower and box_upper")
        if self.box_halfwidth is not None and any(h <= 0 for h in self.box_halfwidth):
            raise ValueError("box_halfwidth entries must be > 0")
        if self.use == "paper" and self.paper_value is None:
            raise ValueError("use = 'paper' needs paper_value")
        return self


class TriggerSpec(_Strict):
    """Self-triggering rule (docs/math.md §5.2, 8)."""

    bound: Literal["gronwall", "paper-literal", "paper-linexp", "lognorm"] = "gronwall"
    sampling_period: float = Field(0.01, gt=0, description="sensor grid delta_s (s)")
    epsilon: float | None = Field(None, gt=0, description="termination epsilon_s; "
                                  "default min(delta_s, delta_min / 2)")
    threshold: Literal["constant", "time-varying"] = "constant"
    refined_wbar: bool = Field(True, description="use w_bar = sqrt(lmax(P_nn)) eta "
                               "(disturbance only in range(G))")


class SolverSpec(_Strict):
    """OCP solver settings (docs/math.md §4, 8)."""

    backend: Literal["ipopt", "fatrop", "sqp", "fast"] = "ipopt"
    tol: float = Field(1e-8, gt=0)
    max_iter: int = Field(200, ge=1)
    slack_weight: float = Field(1e6, gt=0)
    soft: bool = Field(True, description="fall back to the exact-L1 soft OCP when infeasible")
    starts: int = Field(8, ge=1, description="multi-start count for the H5 feasibility check")


class SimulationSpec(_Strict):
    """Closed-loop simulation settings."""

    duration: float = Field(18.0, gt=0)
    plant_step: float = Field(0.01, gt=0)
