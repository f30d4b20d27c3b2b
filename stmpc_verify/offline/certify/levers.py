"""The lever table (issue 9; docs/bound-forms.md §6.1): ``eta_max`` of a design with its reach
levers added one at a time to the same design without them.

A *lever* is a set of scenario fields (:data:`LEVERS`). A design *uses* a lever when one of
those fields differs from the scenario default (for ``terminal.design``: when it names the
lever's design). The *baseline* is the design with every lever it uses set back to the
defaults; each further row is the baseline plus one lever (its fields as in the design); the
last row is the design itself. Everything else (model, path, x0, weights, horizon, alpha, the
boxes, eta, seed) is the design's in every row, so a row differs from the baseline only in the
named lever. Each row is one :func:`~stmpc_verify.offline.certify.certify` run; a certificate whose
scenario hash equals a row's is reused instead of a new run (the shipped ``certificates/``).

Lever 6 (the SDP solver ladder with scaling and the SCS fallback) has no field: it is always
on, and a row names the rung that solved it in its certificate (``quantities.terminal``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stmpc_verify.core.errors import ScenarioError, SolverError
from stmpc_verify.core.scenario import Scenario

#: Schema of ``levers.json``.
LEVERS_SCHEMA = "stmpc-verify/levers/1"


@dataclass(frozen=True)
class Lever:
    """One lever of issue 9: the scenario fields that carry it.

    Attributes
    ----------
    key : str
        Short name (row label).
    title : str
        What it is, with its section of the mathematics documents.
    fields : tuple of str
        Dotted scenario fields; the lever is used when one differs from its default.
    choices : dict
        Dotted field -> the values of it that belong to the lever (the lever is used when the
        field has one of them; the baseline sets it back to the default); other values of
        such a field (e.g. the paper's bound forms, the LQR designs) are the design's own
        choice and stay.
    """

    key: str
    title: str
    fields: tuple[str, ...]
    choices: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def all_fields(self) -> tuple[str, ...]:
        """``fields`` and the fields of ``choices``."""
        return (*self.fields, *self.choices)


#: The levers of issue 9 that scenario fields carry, in the issue's order.
LEVERS: tuple[Lever, ...] = (
    Lever("lognorm", "lever 1: the log-norm trigger bound (Lemma 1 with mu, "
                     "docs/bound-forms.md §1)", (), {"trigger.bound": ("lognorm",)}),
    Lever("codesign", "lever 2: metric co-designed for a small log-norm "
                      "(docs/metric-codesign.md)",
          ("terminal.codesign_mu", "terminal.codesign_tradeoff", "terminal.codesign_samples"),
          {"terminal.design": ("lognorm-codesign",)}),
    Lever("radius", "lever 3: radius selection (bisection, kappa-shifted design; "
                    "docs/bound-forms.md §5)",
          ("terminal.radius_rule", "terminal.kappa_shift"),
          {"terminal.design": ("chen-allgower",)}),
    Lever("sound-region", "lever 4: Assumption 2 on X_r at the sound level "
                          "(docs/sound-region.md §8, §10)",
          ("terminal.region_evidence", "terminal.sound_method", "terminal.sound_evals",
           "terminal.sound_budget")),
    Lever("sound-bounds", "lever 5: tighter sound L and mu (branch-and-bound budget, kink "
                          "branches; docs/sound-bounds.md §5-§7)",
          ("lipschitz.sound_boxes", "lipschitz.kink_branches")),
)


def _get(data: dict[str, Any], dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _defaults(sc: Scenario) -> dict[str, Any]:
    """The resolved data of a scenario with every lever field at its default."""
    out: dict[str, Any] = {}
    for lever in LEVERS:
        for f in lever.all_fields():
            section, name = f.split(".")
            spec = type(getattr(sc, section)).model_fields[name]
            out[f] = spec.get_default(call_default_factory=True)
    return out


def used_levers(sc: Scenario) -> list[Lever]:
    """The levers ``sc`` uses: a field that differs from its default, or a ``terminal.design``
    of the lever (module docstring).

    Parameters
    ----------
    sc : Scenario

    Returns
    -------
    list of Lever
        In the order of :data:`LEVERS`.
    """
    data, dflt = sc.to_data(), _defaults(sc)
    return [lv for lv in LEVERS
            if any(_get(data, f) != dflt[f] for f in lv.fields)
            or any(_get(data, f) in vals for f, vals in lv.choices.items())]


def _reverted(data: dict[str, Any], dflt: dict[str, Any], lever: Lever) -> dict[str, Any]:
    """Updates that set ``lever`` back to the defaults ``dflt`` in the scenario data ``data``."""
    up = {f: dflt[f] for f in lever.fields}
    up.update({f: dflt[f] for f, vals in lever.choices.items() if _get(data, f) in vals})
    return up


def lever_rows(sc: Scenario) -> list[tuple[str, list[str], Scenario]]:
    """The rows of the lever table of ``sc`` (module docstring): ``(label, levers, scenario)``
    for the baseline, the baseline plus each used lever, and ``sc`` itself (only ``sc`` when
    it uses no lever; no separate one-lever row when it uses one).

    Parameters
    ----------
    sc : Scenario
        The design.

    Returns
    -------
    list of (str, list of str, Scenario)
    """
    used = used_levers(sc)
    if not used:
        return [("design (uses no lever)", [], sc)]
    data, dflt = sc.to_data(), _defaults(sc)
    ups: dict[str, dict[str, Any]] = {lv.key: _reverted(data, dflt, lv) for lv in used}

    def variant(suffix: str, keep: Lever | None) -> Scenario:
        updates: dict[str, Any] = {}
        assumptions = dict(sc.assumptions)
        for lv in used:
            if lv is keep:
                continue
            for f, v in ups[lv.key].items():
                updates[f] = v
                assumptions[f] = (f"lever table ({lv.key}): set back to the default "
                                  f"{v!r} (the design has {_get(data, f)!r})")
        return sc.with_updates({**updates, "name": f"{sc.name}.{suffix}",
                                "assumptions": assumptions})

    rows = [("baseline: the design without " + ", ".join(lv.key for lv in used), [],
             variant("baseline", None))]
    if len(used) > 1:
        rows += [(f"baseline + {lv.key}", [lv.key], variant(lv.key, lv)) for lv in used]
    rows.append(("the design (every lever)", [lv.key for lv in used], sc))
    return rows


def _binding(per_check: dict[str, Any]) -> str | None:
    vals = {k: v for k, v in per_check.items() if isinstance(v, (int, float))}
    return min(vals, key=vals.get) if vals else None


def row_record(label: str, levers: list[str], sc: Scenario, cert: Any, seconds: float | None,
               source: str) -> dict[str, Any]:
    """What the table keeps of one row's certificate.

    Parameters
    ----------
    label : str
        Row label.
    levers : list of str
        Keys of the levers the row adds to the baseline.
    sc : Scenario
        The row's scenario.
    cert : Certificate
        Its certificate.
    seconds : float or None
        Wall time of the certify run (of the original run for a reused certificate; None
        when it did not record one).
    source : str
        ``"certify"`` or where the reused certificate came from.

    Returns
    -------
    dict
        Verdict, declared eta, ``eta_max`` (all required checks and closed forms only), the
        binding check, blockers, ``r`` and its level, the bound form and its constant.
    """
    q = cert.quantities
    dz = q.get("design") or {}
    region = (q.get("region") or {})
    bound = dz.get("bound")
    const, ev = ((dz.get("mu"), dz.get("mu_evidence")) if bound == "lognorm"
                 else (dz.get("L"), dz.get("L_evidence")))
    return {"label": label, "levers": levers, "scenario": sc.name,
            "scenario_sha256": sc.sha256(), "source": source, "seconds": seconds,
            "verdict": cert.verdict, "eta": q.get("eta"), "eta_max": q.get("eta_max"),
            "eta_max_closed_form": q.get("eta_max_closed_form"),
            "binding": _binding(q.get("eta_max_per_check") or {}),
            "blockers": list(q.get("eta_max_blockers") or []),
            "r": q.get("r"), "r_level": region.get("r_level"),
            "bound": bound, "constant": const, "constant_evidence": ev,
            "versions": dict(getattr(cert, "versions", {}) or {})}


def _reuse(sc: Scenario, reuse: Path | None) -> tuple[Any, str | None]:
    """``(certificate, text)``: the certificate ``reuse/<name>.json`` and the row's source
    when it can be read and its scenario hash is ``sc``'s, else ``None`` and why not
    (``None`` when there is no such file)."""
    if reuse is None:
        return None, None
    path = Path(reuse) / f"{sc.name}.json"
    if not path.is_file():
        return None, None
    from stmpc_verify.core.certificate import load_certificate

    try:
        cert = load_certificate(path)
    except (OSError, ValueError) as exc:     # ScenarioError is a ValueError
        return None, f"{path} not reused: {exc}"
    if cert.scenario_sha256 != sc.sha256():
        return None, f"{path} not reused: another scenario hash"
    return cert, f"reused {path}"


def _run_row(label: str, levers: list[str], sc: Scenario, reuse: Path | None
             ) -> dict[str, Any]:
    from stmpc_verify.offline.certify.pipeline import certify

    tic = time.perf_counter()
    cert, text = _reuse(sc, reuse)
    if cert is not None:
        total = cert.timings.get("total")
        return row_record(label, levers, sc, cert, None if total is None else float(total),
                          str(text))
    try:
        cert = certify(sc)
    except (ScenarioError, SolverError) as exc:
        rec = {"label": label, "levers": levers, "scenario": sc.name,
               "scenario_sha256": sc.sha256(), "source": "certify",
               "seconds": time.perf_counter() - tic, "verdict": "error",
               "error": f"{type(exc).__name__}: {exc}"}
    else:
        rec = row_record(label, levers, sc, cert, time.perf_counter() - tic, "certify")
    if text:
        rec["note"] = text
    return rec


def lever_table(sc: Scenario, *, reuse: Path | None = None, jobs: int = 1,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Certify every row of :func:`lever_rows` (in parallel over ``jobs`` processes).

    Parameters
    ----------
    sc : Scenario
        The design.
    reuse : Path, optional
        A folder of certificates (``<name>.json``) to reuse where the scenario hash matches.
    jobs : int
        Worker processes (joblib); 1 runs in this process.
    progress : callable, optional
        ``progress(text)`` once per finished row.

    Returns
    -------
    dict
        Plain data (schema :data:`LEVERS_SCHEMA`): ``rows``, the levers and whether the
        design uses them, and ``scenarios`` (the TOML of every row's scenario, with the
        reverted fields in its ``[assumptions]``).

    Raises
    ------
    ScenarioError
        ``jobs < 1``, or the design's own row cannot be certified (bad input).
    """
    from stmpc_verify.offline.certify.pipeline import versions

    if jobs < 1:
        raise ScenarioError("--jobs", f"must be >= 1, got {jobs}")
    rows = lever_rows(sc)
    tic = time.perf_counter()
    if jobs == 1 or len(rows) == 1:
        recs = []
        for label, lv, s in rows:
            recs.append(_run_row(label, lv, s, reuse))
            if progress:
                progress(f"{label}: {recs[-1]['verdict']}")
    else:
        from joblib import Parallel, delayed

        recs = list(Parallel(n_jobs=min(jobs, len(rows)))(
            delayed(_run_row)(label, lv, s, reuse) for label, lv, s in rows))
        if progress:
            for r in recs:
                progress(f"{r['label']}: {r['verdict']}")
    design = recs[-1]
    if design["verdict"] == "error":
        # the design itself cannot be certified as given: that is not a lever table
        raise ScenarioError("scenario", f"{sc.name} cannot be certified: {design['error']}")
    used = {k for _, lv, _ in rows for k in lv}
    return {"schema": LEVERS_SCHEMA, "design": sc.name, "scenario_sha256": sc.sha256(),
            "seed": sc.seed, "versions": versions(), "rows": recs,
            "scenarios": {s.name: s.to_toml() for _, _, s in rows},
            "levers": [{"key": lv.key, "title": lv.title, "fields": list(lv.all_fields()),
                        "used": lv.key in used} for lv in LEVERS],
            "seconds": time.perf_counter() - tic}


def _g(v: Any, fmt: str = ".4g") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def lever_markdown(data: dict[str, Any], compare: dict[str, Any] | None = None) -> str:
    """The lever table as markdown.

    Parameters
    ----------
    data : dict
        The output of :func:`lever_table`.
    compare : dict, optional
        The design's ``compare.json`` (checked by the caller to carry the same scenario hash)
        for the closed-loop rows.

    Returns
    -------
    str
    """
    lines = [f"# Lever table: `{data['design']}`", "",
             f"Scenario sha256 `{data['scenario_sha256']}`; seed {data['seed']}. Each row is "
             "one certify run of the design with the levers named in the first column "
             "(every other field is the design's; docs/bound-forms.md §6.1). `eta_max` is the "
             "largest eta at which every required check holds; the binding check is the one "
             "with the smallest ceiling; `eta_max` of the closed forms leaves out the checks "
             "that do not depend on eta (H5: a feasible OCP at x0, the Lipschitz set), so it "
             "shows what a bound form buys where such a check blocks the row; the verdict is "
             "at the design's declared eta.", "",
             "| row | r (level) | trigger bound: constant (evidence) | eta_max | eta_max of the "
             "closed forms | binding check | verdict at eta | source |",
             "|---|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        if r["verdict"] == "error":
            lines.append(f"| {r['label']} | – | – | – | – | – | error: {r['error']} | "
                         f"{r['source']} |")
            continue
        eta_max = _g(r["eta_max"])
        if r["eta_max"] is None and r["blockers"]:
            eta_max = "none (" + ", ".join(r["blockers"]) + ")"
        lines.append(f"| {r['label']} | {_g(r['r'])} ({r['r_level'] or '–'}) | "
                     f"{r['bound']}: {_g(r['constant'])} ({r['constant_evidence'] or '–'}) | "
                     f"{eta_max} | {_g(r['eta_max_closed_form'])} | {r['binding'] or '–'} | "
                     f"{r['verdict']} at {_g(r['eta'])} | "
                     f"{r['source']} |")
    ver = data.get("versions") or {}
    for r in data["rows"]:
        if r.get("note"):
            lines.append(f"\n{r['label']}: {r['note']}.")
        rv = r.get("versions") or {}
        diff = sorted(k for k in rv if k in ver and rv[k] != ver[k])
        if diff:
            lines.append(f"\n{r['label']}: certified with other package versions than this "
                         "table (" + ", ".join(f"{k} {rv[k]} against {ver[k]}" for k in diff)
                         + ").")
    lines += ["", "Every row's scenario is in `levers.json` (`scenarios`): write one to a file "
              "and run `stmpc-verify certify` on it to check the row.", "", "Levers:", ""]
    for lv in data["levers"]:
        state = "used" if lv["used"] else "not used by this design"
        lines.append(f"- `{lv['key']}` ({state}): {lv['title']}; fields "
                     + ", ".join(f"`{f}`" for f in lv["fields"]))
    lines.append("- lever 6 (SDP solver ladder: scaling, regularised Clarabel, SCS): always "
                 "on, no field; the certificate names the rung that solved the LMIs.")
    if compare is not None:
        lines += ["", "Closed loop of the design (`stmpc-verify compare`, same scenario hash; "
                  "the paper's Table 2: 30 / 74 / 180 / 180 solves):", "",
                  "| controller | OCP solves | solves before X_r | failures | soft solves |",
                  "|---|---|---|---|---|"]
        for name, c in compare["controllers"].items():
            lines.append(f"| `{name}` | {c['ocp_solves']} | {c['solves_before_Xr']} | "
                         f"{c.get('failures', '–')} | {c.get('soft_solves', '–')} |")
    return "\n".join(lines) + "\n"
