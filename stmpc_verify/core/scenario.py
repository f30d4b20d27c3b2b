"""Scenario files: TOML validated into typed, hashable objects (pydantic).

A scenario argument is everywhere either a built-in name (``paper-case1``) or a path to a
``.toml`` (or ``.json``) file.  :func:`load_scenario` parses and validates its structure
(unknown keys, types, NaN/inf, signs, the horizon grid) by pydantic; the parts that need the
model (shapes, positive definiteness, the path's speed) are checked once, by
:func:`stmpc_verify.core.problem.build`, which every command calls before using a scenario. This
module builds nothing and imports nothing that does. Every failure is a
:class:`~stmpc_verify.core.errors.ScenarioError` naming the field.

The tables are :mod:`.scenario_sections`; this module holds the scenario, its hash, TOML round
trip and loading.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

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

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.scenario_sections import (  # noqa: F401 (re-exported)
    ETA_LIMIT,
    MAGNITUDE_LIMIT,
    MAX_HORIZON_STEPS,
    MAX_PLANT_STEPS,
    DisturbanceSpec,
    HorizonSpec,
    InputsSpec,
    LipschitzSpec,
    MatrixSpec,
    ModelSpec,
    SimulationSpec,
    SolverSpec,
    TerminalSpec,
    TrajectorySpec,
    TriggerSpec,
    WeightsSpec,
    _Strict,
)
from stmpc_verify.core.scenario_tune import TuneSpec

SCENARIO_SCHEMA = "stmpc-verify/scenario/1"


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
                                  "(stmpc_verify.core.scenario_tune; absent: its defaults)")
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
        :func:`stmpc_verify.core.problem.build`).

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
    speed, the frame map) run once, in :func:`stmpc_verify.core.problem.build`, which every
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
    folder = resources.files("stmpc_verify.core.scenarios")
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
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
    model-dependent checks run in :func:`stmpc_verify.core.problem.build`).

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
            resources.files("stmpc_verify.core.scenarios").joinpath(f"{ref_s}.toml").read_text())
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
