"""Certificate data: :class:`Check`, :class:`Certificate` and the one verdict rule.

A certificate (schema ``stmpc-verify/certificate/1``, JSON Schema shipped as
``stmpc_verify/core/schemas/certificate-1.json``) records, for one resolved scenario, every
condition of the paper (docs/math.md §5) in its printed and its consistent form, each as a
:class:`Check` with the evidence level it reached. The certificate's ``verdict`` is decided by
:func:`certificate_verdict` alone, from the table :func:`required_checks`:

* ``certified``: every required check ``holds`` at (at least) its required evidence level;
* ``not-certified``: some required check ``fails``;
* ``inconclusive``: otherwise (a required check is missing, ``inconclusive``, or holds only at
  a weaker evidence level than required). ``inconclusive`` is never counted as ``holds``.

A certificate may carry an ``evidence`` section (the falsifier's record on the running
controller, :func:`stmpc_verify.evidence.attach.attach`; docs/evidence.md §4): a counterexample
found at the certified ``eta`` makes a ``certified`` verdict ``not-certified``.
"""

from __future__ import annotations

import json
import math
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from stmpc_verify.core.errors import ScenarioError

CERTIFICATE_SCHEMA = "stmpc-verify/certificate/1"

Verdict = Literal["holds", "fails", "inconclusive"]
CertVerdict = Literal["certified", "not-certified", "inconclusive"]
Form = Literal["paper", "consistent", "sharp", "toolkit"]
Sense = Literal[">=", "<=", ">", "<"]


class Evidence(StrEnum):
    """How strongly a check's verdict is backed (architecture: evidence levels are types).

    * ``sampled``: finitely many samples (a violation found is a real counterexample; a pass is
      only as good as the sample);
    * ``worst-case-search``: a local worst-case search (multi-start optimisation) found no
      violation, or an exact maximum in all but a dense one-dimensional grid;
    * ``sound``: a rigorous bound (interval arithmetic, remainder bound);
    * ``analytic``: a closed form evaluated exactly (in floating point) from inputs that are
      themselves at least this strong.
    """

    SAMPLED = "sampled"
    WORST_CASE = "worst-case-search"
    SOUND = "sound"
    ANALYTIC = "analytic"

    @property
    def rank(self) -> int:
        return _RANK[self]

    @classmethod
    def weakest(cls, *levels: Evidence) -> Evidence:
        """The weakest of several evidence levels (a conclusion is as strong as its weakest
        input)."""
        return min(levels, key=lambda e: e.rank)


_RANK = {Evidence.SAMPLED: 0, Evidence.WORST_CASE: 1, Evidence.SOUND: 2, Evidence.ANALYTIC: 2}


def _finite_or_none(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


class Check(BaseModel):
    """One evaluated condition.

    ``value sense threshold`` is the inequality checked; ``margin`` is signed so that a positive
    margin means the inequality holds (``value - threshold`` for ``>=``/``>``, ``threshold -
    value`` for ``<=``/``<``). Non-finite numbers are stored as ``null`` with the text in
    ``note``.
    """

    model_config = ConfigDict(extra="forbid")

    id: str = Field(description="unique id, '<condition>.<form>' e.g. 'A3.consistent'")
    condition: str = Field(description="the paper item, e.g. 'A3', 'H1', 'lemma2'")
    form: Form
    title: str
    equation: str = Field(description="where in the paper / spec, e.g. 'Assumption 3, Sec. 4.1'")
    formula: str
    value: float | None
    threshold: float | None
    sense: Sense
    margin: float | None
    verdict: Verdict
    evidence: Evidence
    method: str
    samples: int | None = None
    seed: int | None = None
    note: str = ""
    data: dict[str, Any] = Field(default_factory=dict)

    @field_validator("value", "threshold", "margin", mode="before")
    @classmethod
    def _finite(cls, v: Any) -> Any:
        return _finite_or_none(v) if isinstance(v, int | float) else v


def make_check(*, id: str, condition: str, form: Form, title: str, equation: str, formula: str,
               value: float, threshold: float, sense: Sense, evidence: Evidence, method: str,
               samples: int | None = None, seed: int | None = None, note: str = "",
               data: dict[str, Any] | None = None, rtol: float = 0.0,
               verdict: Verdict | None = None) -> Check:
    """Build a :class:`Check` from ``value sense threshold``.

    The verdict is ``holds`` when the inequality holds (with relative tolerance ``rtol`` on the
    threshold, for inequalities that hold with equality by construction), ``fails`` otherwise,
    and ``inconclusive`` when a number is NaN. ``verdict`` overrides (e.g. ``inconclusive``).
    """
    value, threshold = float(value), float(threshold)
    notes = [note] if note else []
    for name, v in (("value", value), ("threshold", threshold)):
        if math.isinf(v):
            notes.append(f"{name} = {'+' if v > 0 else '-'}inf")
    if sense in (">=", ">"):
        margin = value - threshold
    else:
        margin = threshold - value
    if math.isnan(value) or math.isnan(threshold):
        ok: Verdict = "inconclusive"
        margin = math.nan
    else:
        tol = rtol * abs(threshold) if math.isfinite(threshold) else 0.0
        if sense == ">=":
            holds = value >= threshold - tol
        elif sense == ">":
            holds = value > threshold - tol
        elif sense == "<=":
            holds = value <= threshold + tol
        else:
            holds = value < threshold + tol
        if math.isinf(value) and math.isinf(threshold) and value == threshold:
            holds = sense in (">=", "<=")
        ok = "holds" if holds else "fails"
        if math.isinf(margin) or math.isnan(margin):
            margin = math.inf if holds else -math.inf
    return Check(id=id, condition=condition, form=form, title=title, equation=equation,
                 formula=formula, value=value, threshold=threshold, sense=sense,
                 margin=margin, verdict=verdict or ok, evidence=evidence, method=method,
                 samples=samples, seed=seed, note="; ".join(notes), data=data or {})


def inconclusive_check(*, id: str, condition: str, form: Form, title: str, equation: str,
                       formula: str, sense: Sense, method: str, reason: str,
                       evidence: Evidence = Evidence.SAMPLED) -> Check:
    """A check that could not be evaluated (engine missing, solver failure...)."""
    return Check(id=id, condition=condition, form=form, title=title, equation=equation,
                 formula=formula, value=None, threshold=None, sense=sense, margin=None,
                 verdict="inconclusive", evidence=evidence, method=method, note=reason)


# -- the verdict rule --------------------------------------------------------------------------
def required_checks(bound: str = "gronwall") -> dict[str, Evidence]:
    """Which checks a ``certified`` verdict needs, and at which evidence level.

    The consistent forms (docs/math.md §5) of every condition the feasibility and stability proofs
    use, for the trigger bound form ``bound`` in use (``gronwall``, ``paper-linexp`` or
    ``paper-literal``). The paper's printed forms are reported beside them but are never
    required (several are vacuous or invalid, docs/math.md §5 [ERROR]).
    """
    reading = {"gronwall": "gronwall", "paper-linexp": "linexp",
               "paper-literal": "paper-literal", "lognorm": "lognorm"}[bound]
    W = Evidence.WORST_CASE
    # the lognorm form (docs/bound-forms.md §1) uses mu, not L: mu must bound the log-norm
    # (C1) on a set holding the segment between x and x_hat (C2)
    growth = ({"lipschitz.mu": W, "lipschitz.segment": Evidence.SAMPLED}
              if bound == "lognorm" else {"lipschitz.valid": W})
    return {
        **growth,                        # L (or mu) used by the trigger bounds the growth
        "lipschitz.set": Evidence.SAMPLED,   # ... on a set containing the reachable errors
        f"lemma1.{reading}": W,          # the inter-sample bound in use is valid
        # the threshold the trigger runs with delivers step (20)
        ("rule14.paper" if bound == "paper-literal" else "rule14.consistent"): W,
        "trigger.grid": W,               # min(delta_min, T) >= delta_s (sensor grid)
        f"lemma2.{reading}": W,          # delta_min > 0 (and a valid lower bound)
        "A2.structural": Evidence.SAMPLED,   # no input-blind direction violating A2
        "A2.region": W,                  # V_dot + E <= 0 on X_r (nonlinear)
        "A3.sharp": W,                   # c* min(delta_min, T) >= 2 ln(1/alpha)
        "H1.consistent": W,
        "H2.consistent": W,
        "H3.consistent": W,
        "H4.toolkit": W,
        "H5.toolkit": W,
        "theorem1.consistent": Evidence.SAMPLED,
    }


def certificate_verdict(checks: list[Check], bound: str = "gronwall",
                        evidence: dict[str, Any] | None = None
                        ) -> tuple[CertVerdict, list[str]]:
    """The certificate's verdict from its checks and its evidence section (the one rule; see
    module docstring): every counterexample on record at the certified ``eta``
    (``evidence.counterexamples[*].at_certified_eta``) is a failure.

    Returns
    -------
    verdict : {"certified", "not-certified", "inconclusive"}
    reasons : list of str
        One line per required check that is not satisfied (empty when certified).
    """
    by_id = {c.id: c for c in checks}
    failed, open_ = [], []
    for cid, level in required_checks(bound).items():
        c = by_id.get(cid)
        if c is None:
            open_.append(f"{cid}: missing")
        elif c.verdict == "fails":
            failed.append(f"{cid}: fails ({c.evidence.value}; {c.method})")
        elif c.verdict == "inconclusive":
            open_.append(f"{cid}: inconclusive ({c.note or c.method})")
        elif c.evidence.rank < level.rank:
            open_.append(f"{cid}: holds only at evidence '{c.evidence.value}', "
                         f"needs '{level.value}'")
    for cx in (evidence or {}).get("counterexamples", []):
        if cx.get("at_certified_eta"):
            failed.append(f"evidence.{cx['property']}: counterexample at the certified eta "
                          f"({cx.get('file') or 'no file'}; {cx.get('detail', '')})")
    if failed:
        return "not-certified", failed + open_
    if open_:
        return "inconclusive", open_
    return "certified", []


# -- the certificate ---------------------------------------------------------------------------
class Certificate(BaseModel):
    """A certificate file (schema ``stmpc-verify/certificate/1``)."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    schema_: Literal["stmpc-verify/certificate/1"] = Field(CERTIFICATE_SCHEMA, alias="schema")
    name: str
    verdict: CertVerdict
    verdict_reasons: list[str] = Field(default_factory=list)
    scenario: dict[str, Any]
    scenario_sha256: str
    versions: dict[str, str]
    solver_settings: dict[str, Any]
    seed: int
    timings: dict[str, float]
    quantities: dict[str, Any]
    checks: list[Check]
    notes: list[str] = Field(default_factory=list)
    evidence: dict[str, Any] | None = None

    def check(self, cid: str) -> Check:
        for c in self.checks:
            if c.id == cid:
                return c
        raise KeyError(cid)

    def to_data(self) -> dict[str, Any]:
        data = self.model_dump(mode="json", by_alias=True)
        if data.get("evidence") is None:
            data.pop("evidence", None)  # optional section: absent rather than null
        return data

    def to_json(self) -> str:
        """Indented JSON with arrays of numbers kept on one line (readable diffs, small
        files); NaN/inf are rejected."""
        return _dump(self.to_data(), 0) + "\n"

    @classmethod
    def from_data(cls, data: dict[str, Any]) -> Certificate:
        return cls.model_validate(data)


def _dump(obj: Any, level: int) -> str:
    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(str(k))}: {_dump(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list | tuple):
        if all(not isinstance(v, dict | list | tuple) for v in obj):
            return json.dumps(list(obj), allow_nan=False)
        return "[\n" + ",\n".join(inner + _dump(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False)


def certificate_schema() -> dict[str, Any]:
    """The shipped JSON Schema of certificate files."""
    text = resources.files("stmpc_verify.core").joinpath("schemas/certificate-1.json").read_text()
    return json.loads(text)


def validate_certificate_data(data: dict[str, Any]) -> None:
    """Validate plain data against the shipped JSON Schema.

    Raises
    ------
    ScenarioError
        Naming the first offending field.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(certificate_schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = ".".join(str(p) for p in e.absolute_path) or "certificate"
        raise ScenarioError(where, f"certificate does not match its schema: {e.message}")


def load_certificate(path: str | Path) -> Certificate:
    """Load and validate a certificate JSON file (schema and model).

    Parameters
    ----------
    path : str or Path
        The certificate file.

    Returns
    -------
    Certificate

    Raises
    ------
    ScenarioError
        Not a file, not UTF-8 JSON, or not a certificate (schema or model).
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError("certificate", f"{str(path)!r} is not a file")
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError("certificate", f"{path} is not a JSON text file: byte {exc.start} "
                            "is not UTF-8 (is it a binary file?)") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError("certificate", f"{path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ScenarioError("certificate", "top level must be an object")
    validate_certificate_data(data)
    return Certificate.from_data(data)
