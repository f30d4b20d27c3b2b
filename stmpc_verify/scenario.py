"""Scenario files: TOML validated into typed, hashable objects (pydantic).

A scenario argument is everywhere either a built-in name (``paper-case1``) or a path to a
``.toml`` (or ``.json``) file.  :func:`load_scenario` parses and validates its structure
(unknown keys, types, NaN/inf, signs, the horizon grid) by pydantic; the parts that need the
model (shapes, positive definiteness, the path's speed) are checked once, by
:func:`stmpc_verify.problem.build`, which every command calls before using a scenario. This
module builds nothing and imports nothing that does. Every failure is a
:class:`~stmpc_verify.errors.ScenarioError` naming the field.

Size: over 400 lines because the schema is one pydantic model tree (one class per table) whose
validators refer to each other; splitting it would scatter the field documentation.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import ScenarioError
from .scenario_tune import TuneSpec

SCENARIO_SCHEMA = "stmpc-verify/scenario/1"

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
        from .paths import BUILTIN_PATH_PARAMS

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


class Scenario(_Strict):
    """A complete, validated problem description (plain data)."""

    schema_: str = Field(SCENARIO_SCHEMA, alias="schema")
    name: str = Field("scenario", min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    description: str = ""
    model: ModelSpec = Field(default_factory=ModelSpec)
    trajectory: TrajectorySpec = Field(default_factory=TrajectorySpec)
    x0: list[float]
    weights: WeightsSpec
    horizon: HorizonSpec = Field(default_factory=HorizonSpec)
    inputs: InputsSpec = Field(default_factory=InputsSpec)
    disturbance: DisturbanceSpec = Field(default_factory=DisturbanceSpec)
    terminal: TerminalSpec
    lipschitz: LipschitzSpec = Field(default_factory=LipschitzSpec)
    trigger: TriggerSpec = Field(default_factory=TriggerSpec)
    solver: SolverSpec = Field(default_factory=SolverSpec)
    simulation: SimulationSpec = Field(default_factory=SimulationSpec)
    seed: int = Field(0, ge=0)
    tune: TuneSpec | None = Field(None, description="search space of `stmpc-verify tune` "
                                  "(stmpc_verify.scenario_tune; absent: its defaults)")
    assumptions: dict[str, str] = Field(
        default_factory=dict,
        description="field path -> why the value is our assumption (not from the paper)")

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)
    #: Folder of the scenario file (searched first for a user model ``module:factory``); not
    #: part of the data or the hash.
    _source_dir: str | None = PrivateAttr(None)

    @property
    def source_dir(self) -> str | None:
        """Folder of the file the scenario was loaded from (``None`` for built-ins/data)."""
        return self._source_dir

    def __eq__(self, other: object) -> bool:
        """Equal when the data are equal (where the file was loaded from does not count)."""
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.to_data() == other.to_data()

    __hash__ = None  # type: ignore[assignment]  # mutable pydantic model, as before

    @field_validator("schema_")
    @classmethod
    def _schema(cls, v: str) -> str:
        if v != SCENARIO_SCHEMA:
            raise ValueError(f"unsupported schema {v!r}, expected {SCENARIO_SCHEMA!r}")
        return v

    @model_validator(mode="after")
    def _cross(self) -> Scenario:
        if self.terminal.design == "given" and self.weights.P is None:
            raise ValueError("terminal.design = 'given' needs weights.P")
        if self.simulation.plant_step > self.horizon.control_period:
            raise ValueError("simulation.plant_step must not exceed horizon.control_period")
        ratio = self.horizon.control_period / self.simulation.plant_step
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError("horizon.control_period must be a whole number of plant steps")
        for key in self.assumptions:
            if not _has_field(self, key):
                raise ValueError(f"assumptions: {key!r} names no field of the scenario")
        return self

    # -- conveniences ------------------------------------------------------------------------
    def to_data(self) -> dict[str, Any]:
        """The resolved scenario as plain JSON data (``None`` fields dropped)."""
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)

    def sha256(self) -> str:
        """Hash of the canonical JSON of the resolved scenario."""
        blob = json.dumps(self.to_data(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_data())

    def with_updates(self, updates: dict[str, Any]) -> Scenario:
        """A new structurally validated scenario with dotted-path updates, e.g.
        ``{"disturbance.eta": 0.01}`` (the model-dependent checks run in
        :func:`stmpc_verify.problem.build`).

        Parameters
        ----------
        updates : dict
            Dotted field path -> new value.

        Returns
        -------
        Scenario
        """
        data = self.to_data()
        for path, value in updates.items():
            node = data
            keys = path.split(".")
            for k in keys[:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = value
        return scenario_from_data(data, source=f"{self.name} (updated)",
                                  source_dir=self._source_dir)


def _has_field(sc: BaseModel, dotted: str) -> bool:
    node: Any = sc
    for part in dotted.split("."):
        if isinstance(node, BaseModel):
            fields = {(f.alias or k): k for k, f in type(node).model_fields.items()}
            if part not in fields:
                return False
            node = getattr(node, fields[part])
        elif isinstance(node, dict):
            if part not in node:
                return False
            node = node[part]
        else:
            return False
    return True


def _format_loc(loc: tuple[Any, ...]) -> str:
    parts = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        else:
            if str(p) in ("list[float]", "list[list[float]]", "function-after[_whole_number()]"):
                continue
            if str(p).startswith(("function-", "list[")):
                continue
            parts.append(("." if parts else "") + ("schema" if p == "schema_" else str(p)))
    return "".join(parts)


def _first_error(exc: ValidationError) -> ScenarioError:
    errs = exc.errors()
    # Prefer the most specific error (longest location) of the union branches.
    e = max(errs, key=lambda x: len(x.get("loc", ())))
    loc = _format_loc(tuple(e.get("loc", ())))
    msg = e.get("msg", "invalid value")
    if e.get("type") == "extra_forbidden":
        msg = "unknown key"
    elif e.get("type") == "finite_number":
        msg = "must be a finite number (NaN and inf are not allowed)"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    return ScenarioError(loc or "scenario", msg)


def scenario_from_data(data: dict[str, Any], source: str = "<data>",
                       source_dir: str | Path | None = None) -> Scenario:
    """Validate plain data into a :class:`Scenario`: structure, types, shapes and every rule
    that needs no model. The checks that need the model (its dimensions, the reference's
    speed, the frame map) run once, in :func:`stmpc_verify.problem.build`, which every
    command calls before it uses a scenario; this module imports nothing that builds one.

    ``source_dir`` (the scenario file's folder) is searched first for a user model module
    when the problem is built.
    """
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        raise _first_error(exc) from None
    sc._source_dir = None if source_dir is None else str(Path(source_dir).resolve())
    _check_sizes(sc)
    return sc


def _check_sizes(sc: Scenario) -> None:
    """Huge finite numbers and grids that would not fit in memory are bad input."""
    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{path}[{i}]")
        elif isinstance(node, float) and abs(node) > MAGNITUDE_LIMIT:
            raise ScenarioError(path, f"{node:g} exceeds the accepted magnitude "
                                f"{MAGNITUDE_LIMIT:g} (far beyond a physical value; products "
                                "of such numbers overflow a float)")

    walk({k: v for k, v in sc.to_data().items() if k != "assumptions"}, "")
    N = sc.horizon.T / sc.horizon.control_period
    if N > MAX_HORIZON_STEPS:
        raise ScenarioError("horizon.T", f"{N:.0f} control periods; at most "
                            f"{MAX_HORIZON_STEPS} (the OCP would not fit in memory)")
    steps = sc.simulation.duration / sc.simulation.plant_step
    if steps > MAX_PLANT_STEPS:
        raise ScenarioError("simulation.duration", f"{steps:.3g} plant steps; at most "
                            f"{MAX_PLANT_STEPS:g} (the log would not fit in memory)")


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions."""
    out = {}
    for entry in sorted(resources.files("stmpc_verify.scenarios").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = str(data.get("description", "")).strip().splitlines()[0] \
                if data.get("description") else ""
    return out


def _read_file(path: Path) -> dict[str, Any]:
    """Parse a scenario file: bad input (not UTF-8, empty, not TOML/JSON) is a ScenarioError."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(path), f"not a text scenario file: byte {exc.start} is not "
                            "UTF-8 (is it a binary file?)") from None
    except OSError as exc:
        raise ScenarioError(str(path), f"cannot read the file: {exc.strerror}") from None
    if not text.strip():
        raise ScenarioError(str(path), "the scenario file is empty")
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        kind = "JSON" if path.suffix == ".json" else "TOML"
        raise ScenarioError(str(path), f"not valid {kind}: {exc}") from None
    if not isinstance(data, dict):
        raise ScenarioError(str(path), "a scenario must be a table/object at the top level")
    if not data:
        raise ScenarioError(str(path), "the scenario file is empty (only comments)")
    return data


def load_scenario(ref: str | Path) -> Scenario:
    """Load a scenario by built-in name or file path, structurally validated (the
    model-dependent checks run in :func:`stmpc_verify.problem.build`).

    Parameters
    ----------
    ref : str or Path
        A built-in scenario name (``stmpc-verify scenarios``) or a ``.toml`` / ``.json`` path.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        The name is neither built in nor a file, or the file is not a valid scenario.
    """
    ref_s = str(ref)
    builtins = builtin_scenarios()
    if ref_s in builtins:
        data = tomllib.loads(
            resources.files("stmpc_verify.scenarios").joinpath(f"{ref_s}.toml").read_text())
        return scenario_from_data(data, source=ref_s)
    path = Path(ref_s)
    if not path.exists():
        raise ScenarioError("scenario", f"{ref_s!r} is neither a built-in scenario "
                            f"({', '.join(builtins)}) nor an existing file")
    if path.is_dir():
        raise ScenarioError("scenario", f"{ref_s!r} is a directory, expected a .toml file")
    return scenario_from_data(_read_file(path), source=ref_s, source_dir=path.parent)


def matrix(spec: MatrixSpec, n: int, field: str, *, pd: bool = True) -> np.ndarray:
    """A weight matrix from its diagonal or full form, checked for shape, symmetry and PD.

    Raises
    ------
    ScenarioError
        Naming ``field`` for a wrong shape, asymmetry or a non-positive-definite matrix.
    """
    try:
        a = np.asarray(spec, dtype=float)
    except ValueError:
        raise ScenarioError(field, "rows of different lengths (a full matrix needs equal "
                            "rows; a list of numbers is its diagonal)") from None
    if a.ndim == 1:
        if a.size != n:
            raise ScenarioError(field, f"diagonal has {a.size} entries, expected {n}")
        a = np.diag(a)
    elif a.ndim != 2 or a.shape != (n, n):
        raise ScenarioError(field, f"shape {a.shape}, expected ({n}, {n}) or a diagonal of {n}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(field, "must be finite (NaN and inf are not allowed)")
    if not np.allclose(a, a.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise ScenarioError(field, "must be symmetric")
    if pd:
        lam = np.linalg.eigvalsh(a)
        if lam.min() <= 0:
            raise ScenarioError(field, f"must be positive definite (smallest eigenvalue "
                                f"{lam.min():.3g})")
    return a
