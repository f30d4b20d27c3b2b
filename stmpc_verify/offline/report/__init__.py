"""Reports of a certificate: markdown and a self-contained HTML page (figures embedded).

:func:`render_report` writes ``index.md`` (with the figures as PNG files beside it) and
``index.html`` (the same PNGs embedded as base64) from the certificate alone; the templates are
``report/templates/index.md.j2`` and ``index.html.j2`` (jinja2); both carry the same content.

The first screen holds the verdict, the degenerate-design warnings and, for every failing or
inconclusive required check and every eta_max blocker, one line with value and threshold in
units, the meaning and the parameters that move it (:mod:`stmpc_verify.offline.report.hints`).
Numbers: ``∞`` for infinity, ``not computed`` for a missing value, ``n/a`` where a quantity
does not apply. Checks that hold by construction are shown so and not counted as passed.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import Any

from stmpc_verify.core.certificate import Certificate, Check, required_checks
from stmpc_verify.core.io import atomic_write_bytes, atomic_write_text
from stmpc_verify.offline.report.doclinks import doc_links, write_excerpts
from stmpc_verify.offline.report.figures import all_figures
from stmpc_verify.offline.report.hints import (
    by_construction,
    design_warnings,
    grid_floor_note,
    grid_floored,
    hint_for,
    lqr_convention,
    moves_for,
    name_states,
    unit_of,
    why_lines,
)
from stmpc_verify.offline.report.hints import num as fmt
from stmpc_verify.offline.report.roots import FIXED, root_entries
from stmpc_verify.offline.report.templating import environment

#: What the report cites besides its checks: how the amounts of the root causes are read.
AMOUNTS_CITATION = "docs/math.md §5.7"

__all__ = ["render_report", "check_rows", "fmt"]

#: Order of the conditions in the table and their display names.
CONDITIONS = [
    ("lipschitz", "Lipschitz constant l_f / L_P"),
    ("lemma1", "Lemma 1: inter-sample bound"),
    ("rule14", "Rule (14): trigger threshold"),
    ("lemma2", "Lemma 2: delta_min"),
    ("A2", "Assumption 2: Lyapunov inequality for P"),
    ("A3", "Assumption 3"),
    ("H1", "H1: inter-trigger time vs (23)"),
    ("H2", "H2: decay between triggers"),
    ("H3", "H3: robust invariance of X_r"),
    ("H4", "H4: input admissibility on X_r"),
    ("H5", "H5: OCP feasible at t_0"),
    ("theorem1", "Theorem 1: cost decrease near X_r"),
]

_MARK = {"holds": "holds", "fails": "FAILS", "inconclusive": "inconclusive"}


def _cell(c: Check, required: dict[str, Any], cert: Certificate) -> dict[str, Any]:
    req = required.get(c.id)
    h = hint_for(c.id)
    unit = unit_of(c, cert)
    u = "" if unit.startswith("-") or unit in ("n/a", "input units") else f" {unit}"
    construction = by_construction(c)
    floored = grid_floored(c, cert)
    margin = "n/a" if c.value is None or c.threshold is None else fmt(c.margin, 3)
    return {"id": c.id, "form": c.form, "verdict": c.verdict,
            "mark": "holds by construction" if construction else _MARK[c.verdict],
            "by_construction": construction,
            "text": f"{fmt(c.value)}{u} {c.sense} {fmt(c.threshold)}{u} (margin {margin})"
                    + ("" if floored is None else
                       f"; at delta = {fmt(floored[3])} s, min(delta_min, T) floored to the "
                       f"{fmt(floored[2])} s grid"),
            "unit": unit, "meaning": h.meaning if h else "n/a",
            "moves": moves_for(c, cert),
            "evidence": c.evidence.value, "required": None if req is None else req.value,
            "title": c.title, "formula": c.formula, "margin": margin,
            "method": c.method, "note": name_states(c.note, cert), "equation": c.equation,
            "samples": c.samples, "seed": c.seed, "floor": grid_floor_note(c, cert)}


def check_rows(cert: Certificate) -> list[dict[str, Any]]:
    """One row per paper item: its paper-form checks beside its consistent-form checks."""
    bound = cert.quantities.get("design", {}).get("bound", "gronwall")
    required = required_checks(bound)
    rows = []
    seen = set()
    for cond, name in CONDITIONS + [(c.condition, c.condition) for c in cert.checks]:
        if cond in seen:
            continue
        cs = [c for c in cert.checks if c.condition == cond]
        if not cs:
            continue
        seen.add(cond)
        rows.append({"condition": cond, "name": name,
                     "paper": [_cell(c, required, cert) for c in cs if c.form == "paper"],
                     "consistent": [_cell(c, required, cert) for c in cs if c.form != "paper"]})
    return rows


def evidence_basis(cert: Certificate) -> list[dict[str, Any]]:
    """What the verdict rests on: the required checks grouped by the evidence level they
    reached (so a ``certified`` verdict never reads stronger than what was checked)."""
    from stmpc_verify.core.certificate import required_checks

    bound = cert.quantities.get("design", {}).get("bound", "gronwall")
    by_id = {c.id: c for c in cert.checks}
    groups: dict[str, list[str]] = {}
    for cid in required_checks(bound):
        c = by_id.get(cid)
        level = c.evidence.value if c is not None else "missing"
        groups.setdefault(level, []).append(cid)
    meaning = {"analytic": "exact / closed form", "sound": "rigorous bound",
               "worst-case-search": "multi-start local search: strong evidence, not a proof",
               "sampled": "seeded sampling: evidence, not a proof", "missing": "not evaluated"}
    order = ["analytic", "sound", "worst-case-search", "sampled", "missing"]
    return [{"level": k, "meaning": meaning.get(k, ""), "ids": groups[k]}
            for k in sorted(groups, key=lambda k: order.index(k) if k in order else 99)]


def _context(cert: Certificate) -> dict[str, Any]:
    q = cert.quantities
    lip = q.get("lipschitz", {})
    lip_rows = []
    for k, lab in (("l2", "l_2"), ("LP", "L_P"), ("mu", "mu_P")):
        d = lip.get(k, {})
        lip_rows.append({"name": lab, **{m: fmt(d.get(m)) for m in (
            "sampled_set", "evt_set", "sound_set", "sampled_reference", "evt_reference",
            "sound_reference")}})
    inf_dm = q.get("eta") == 0  # delta_min is stored as null when infinite (eta = 0)

    def dm_text(v: Any) -> str:
        return "∞ (eta = 0)" if v is None and inf_dm else fmt(v)

    dms = [{"reading": k, "value": dm_text(v.get("value")), "capped": dm_text(v.get("capped"))}
           for k, v in q.get("delta_min", {}).items()]
    if q.get("eta_max") is not None:
        eta_max_text = fmt(q["eta_max"])
    elif q.get("eta_max_blockers"):
        eta_max_text = "none: blocked by the checks listed under 'What blocks eta_max'"
    else:
        eta_max_text = "none: no finite eta_max (not computed)"
    scenario = cert.scenario
    bound = q.get("design", {}).get("bound", "gronwall")
    req_ids = set(required_checks(bound))
    by_id = {c.id: c for c in cert.checks}
    failing = [c for c in cert.checks if c.id in req_ids and c.verdict != "holds"]
    blockers = [by_id[i] for i in q.get("eta_max_blockers") or [] if i in by_id]
    names = q.get("state_names") or []
    units = q.get("state_units") or ["not given"] * len(names)
    inames = q.get("input_names") or []
    iunits = q.get("input_units") or ["not given"] * len(inames)
    constructed = [c.id for c in cert.checks if by_construction(c)]
    basis = [{**b, "shown": ", ".join(i + (" (by construction)" if i in constructed else "")
                                      for i in b["ids"])} for b in evidence_basis(cert)]
    roots = root_entries(cert, failing)
    above = {i for rc in roots for i in rc["ids"]}
    return {"cert": cert, "q": q, "rows": check_rows(cert), "basis": basis,
            "why": roots, "fixed": FIXED,
            "blockers": why_lines(cert, [b for b in blockers if b.id not in above]) + [
                b for b in q.get("eta_max_blockers") or [] if b not in by_id],
            "blockers_above": [b.id for b in blockers if b.id in above],
            "warnings": design_warnings(cert), "lqr_note": lqr_convention(cert),
            "states": list(zip(names, units, strict=False)),
            "inputs": list(zip(inames, iunits, strict=False)),
            "constructed": constructed, "eta_max_text": eta_max_text,
            "lip_rows": lip_rows,
            "lip_used": lip.get("used", {}), "lip_paper": lip.get("paper"), "dms": dms,
            "scenario": scenario, "assumptions": scenario.get("assumptions", {}),
            "timings": cert.timings, "fmt": fmt,
            "n_holds": sum(c.verdict == "holds" and not by_construction(c)
                           for c in cert.checks),
            "n_construction": len(constructed),
            "n_fails": sum(c.verdict == "fails" for c in cert.checks),
            "n_open": sum(c.verdict == "inconclusive" for c in cert.checks)}


def with_labels(cert: Certificate) -> Certificate:
    """The certificate with state/input names and units in ``quantities`` (certificates
    written before they were recorded: taken from a built-in model; a user model is not
    imported for labels, its names stay as recorded)."""
    q = cert.quantities
    if q.get("state_units") and q.get("input_names"):
        return cert
    from stmpc_verify.core.models import BUILTIN_MODELS

    mspec = cert.scenario.get("model", {})
    factory = BUILTIN_MODELS.get(mspec.get("factory", ""))
    if factory is None:
        return cert
    m = factory(**mspec.get("params", {}))
    labels = {"state_names": list(m.state_names), "state_units": list(m.state_units),
              "input_names": list(m.input_names), "input_units": list(m.input_units)}
    return cert.model_copy(update={"quantities": {**labels, **{
        k: v for k, v in q.items() if k not in labels or v}}})


def render_report(cert: Certificate, out_dir: str | Path) -> Path:
    """Write ``out_dir/index.md``, ``out_dir/index.html`` and the figure PNGs atomically.

    Returns the directory."""
    cert = with_labels(cert)
    out = Path(out_dir)
    names = None
    figs = all_figures(cert, names)
    ctx = _context(cert)
    cells = [c for row in ctx["rows"] for c in row["paper"] + row["consistent"]]
    # the cited sections travel with the report (out/docs/); each check links its section
    written = write_excerpts([c["equation"] for c in cells] + [AMOUNTS_CITATION], out)
    for c in cells:
        c["links"] = doc_links(c["equation"], written)
    ctx["amounts_links"] = doc_links(AMOUNTS_CITATION, written)
    md_figs = []
    html_figs = []
    for stem, (caption, png) in figs.items():
        atomic_write_bytes(out / f"{stem}.png", png)
        md_figs.append({"file": f"{stem}.png", "caption": caption})
        html_figs.append({"data": base64.b64encode(png).decode("ascii"), "caption": caption})
    env = environment()
    atomic_write_text(out / "index.md", env.get_template("index.md.j2").render(
        figures=md_figs, **ctx))
    atomic_write_text(out / "index.html", env.get_template("index.html.j2").render(
        figures=html_figs, **ctx))
    return out
