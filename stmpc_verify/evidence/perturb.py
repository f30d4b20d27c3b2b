"""Perturbed certified designs for the evidence suite (docs/evidence.md §8).

A perturbation of a certified design changes the radius ``r`` and the declared disturbance
bound ``eta`` only (``P``, ``K``, ``d``, ``T``, the Lipschitz constants and the frame are the
certificate's), and is accepted only where its certification is **established**:

* ``max(d, r / 1.02) < r' <= r``: every required check that is not a closed form is
  monotone in ``r`` and independent of ``eta`` (Assumption 2 and H4 hold on the smaller
  set ``X_{r'}``, the Lipschitz set check's ellipsoid shrinks, H5 and the OCP do not
  involve ``r``), so the certificate's verdicts carry over; Theorem 1's sampled left-hand
  side (OCP predictions from states at ``1.02 r``) stays "just outside" ``X_{r'}`` only
  for ``r' >= r / 1.02`` (docs/evidence.md §8);
* the closed-form checks (Lemma 1, rule (14), Lemma 2, trigger grid, A3, H1-H3, Theorem 1)
  are **recomputed** at ``(r', eta')`` from the certificate's closed-form inputs, and the
  certificate's verdict rule (:func:`stmpc_verify.core.certificate.certificate_verdict`) must give
  ``certified`` on the updated check list.

Anything else is refused with :class:`PerturbationRefused`.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import strategies as st

from stmpc_verify.core.certificate import Certificate, certificate_verdict
from stmpc_verify.core.design import Design
from stmpc_verify.offline.conditions import closed_form_checks

#: Theorem 1's left-hand side is sampled from states at this multiple of the certified ``r``.
THEOREM1_SHELL = 1.02


class PerturbationRefused(ValueError):
    """A perturbation whose certification could not be established."""


def perturbed_design(cert: Certificate, r: float, eta: float) -> Design:
    """The certificate's design at ``(r, eta)``, if that design is certified.

    Parameters
    ----------
    cert : Certificate
        A ``certified`` certificate.
    r : float
        New radius, ``d < r <= `` the certificate's ``r``.
    eta : float
        New declared disturbance bound, ``> 0``.

    Returns
    -------
    Design
        ``P``, ``K``, ``d`` of the certificate, with ``r`` and ``eta`` replaced.

    Raises
    ------
    PerturbationRefused
        If the certificate is not certified, the threshold is time-varying, ``r`` is outside
        that range, or a recomputed closed-form check fails.
    """
    from stmpc_verify.offline.certify.closed_forms import inputs_from_data

    if cert.verdict != "certified":
        raise PerturbationRefused(f"certificate {cert.name!r} is {cert.verdict}, not certified")
    q: dict[str, Any] = cert.quantities
    design = Design.from_data(q["design"])
    if (cert.scenario.get("trigger") or {}).get("threshold") == "time-varying":
        raise PerturbationRefused("the time-varying threshold's closed forms are not proved")
    r, eta = float(r), float(eta)
    lo = max(design.d, design.r / THEOREM1_SHELL)
    if not (math.isfinite(r) and lo < r <= design.r):
        raise PerturbationRefused(f"r' = {r:.6g} outside (max(d, r/{THEOREM1_SHELL}), r] = "
                                  f"({lo:.6g}, {design.r:.6g}] (only a smaller X_r keeps A2, "
                                  f"H4 and lipschitz.set; Theorem 1 was sampled at "
                                  f"{THEOREM1_SHELL} r)")
    if not (math.isfinite(eta) and eta > 0):
        raise PerturbationRefused(f"eta' = {eta!r} must be a finite number > 0")
    inp = inputs_from_data(q["closed_form_inputs"]).at(eta=eta, r=r)
    fresh = {c.id: c for c in closed_form_checks(inp)}
    checks = [fresh.get(c.id, c) for c in cert.checks]
    verdict, reasons = certificate_verdict(checks, design.bound, None)
    if verdict != "certified":
        raise PerturbationRefused(f"(r', eta') = ({r:.6g}, {eta:.6g}) is {verdict}: "
                                  f"{'; '.join(reasons)[:300]}")
    return design.replace(r=r, eta=eta)


def perturbation_strategy(cert: Certificate, rel_r: float = 0.5,
                          decades: float = 2.0) -> st.SearchStrategy[Design]:
    """Certified perturbations of ``cert``'s design: ``r' = lo + s (r - lo)``,
    ``lo = max(d, r / 1.02)``, ``s`` in ``[1 - rel_r, 1]`` (or exactly 1), and ``eta'``
    log-uniform in ``[eta_max 10^-decades, eta_max]``;
    draws that :func:`perturbed_design` refuses are filtered out (bounded by hypothesis's
    filter health check), so every design drawn is certified.

    Parameters
    ----------
    cert : Certificate
        A ``certified`` certificate with a finite ``eta_max``.
    rel_r : float
        Largest relative decrease of ``r - lo``.
    decades : float
        Range of ``eta'`` below ``eta_max`` (decades).

    Returns
    -------
    hypothesis strategy of Design
    """
    d0 = Design.from_data(cert.quantities["design"])
    eta_max = cert.quantities.get("eta_max")
    if not eta_max or not math.isfinite(float(eta_max)):
        raise PerturbationRefused(f"certificate {cert.name!r} has no finite eta_max")
    lg = math.log10(float(eta_max))
    lo = max(d0.d, d0.r / THEOREM1_SHELL)

    def make(s: float, le: float) -> Design | None:
        try:
            return perturbed_design(cert, lo + s * (d0.r - lo), 10.0 ** le)
        except PerturbationRefused:
            return None

    return st.builds(make, st.one_of(st.just(1.0), st.floats(1.0 - rel_r, 1.0)),
                     st.floats(lg - decades, lg)).filter(lambda d: d is not None)
