"""Every condition of the paper (docs/math.md §5), one small function per item and form.

Each function takes plain numbers (or arrays) and returns a
:class:`~stmpc_verify.core.certificate.Check`. Paper-form and consistent-form variants are separate
functions, chosen by name (paper form | consistent forms):

* Lemma 1: :func:`lemma1_paper_literal` | :func:`lemma1_linexp`, :func:`lemma1_gronwall`
* rule (14): :func:`rule14_paper` | :func:`rule14_consistent`
* Lemma 2: :func:`lemma2_paper_literal` | :func:`lemma2_gronwall`, :func:`lemma2_linexp`
* Assumption 3: :func:`assumption3_paper` | :func:`assumption3_consistent`,
  :func:`assumption3_sharp`
* H1, H2, H3: :func:`h1_paper`, :func:`h2_paper`, :func:`h3_paper` | :func:`h1_consistent`,
  :func:`h2_consistent`, :func:`h3_consistent`
* H4, H5 (toolkit only): :func:`h4_input_admissibility`, :func:`h5_initial_feasibility`
* Assumption 2 (toolkit only): :func:`lyapunov_structural`, :func:`lyapunov_region`
* Theorem 1: :func:`theorem1_paper` | :func:`theorem1_consistent`
* l_f: :func:`lipschitz_paper_value` | :func:`lipschitz_validity`,
  :func:`operating_set_containment` (the set of the constants contains the reachable errors)

:func:`closed_form_checks` evaluates every eta- and r-dependent closed form at once (the
certificate, the eta bisection and the (r, eta) map all go through it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from stmpc_verify.core.certificate import Check, Evidence, make_check
from stmpc_verify.offline.conditions.assumption2 import lyapunov_region, lyapunov_structural
from stmpc_verify.offline.conditions.assumption3 import (
    assumption3_consistent,
    assumption3_paper,
    assumption3_sharp,
)
from stmpc_verify.offline.conditions.feasibility import (
    h1_consistent,
    h1_paper,
    h2_consistent,
    h2_paper,
    h2_sup,
    h3_consistent,
    h3_paper,
    h4_input_admissibility,
    h5_initial_feasibility,
)
from stmpc_verify.offline.conditions.lemma1 import (
    lemma1_gronwall,
    lemma1_linexp,
    lemma1_lognorm,
    lemma1_paper_literal,
)
from stmpc_verify.offline.conditions.lemma2 import (
    lemma2_gronwall,
    lemma2_linexp,
    lemma2_lognorm,
    lemma2_paper_literal,
)
from stmpc_verify.offline.conditions.lipschitz import (
    lipschitz_paper_value,
    lipschitz_validity,
    lognorm_segment,
    lognorm_validity,
    operating_set_containment,
    reachable_radius,
)
from stmpc_verify.offline.conditions.rule14 import rule14_consistent, rule14_paper
from stmpc_verify.offline.conditions.theorem1 import (
    theorem1_consistent,
    theorem1_LQ,
    theorem1_paper,
)

__all__ = [
    "ClosedFormInputs", "closed_form_checks", "delta_min_readings",
    "lemma1_paper_literal", "lemma1_linexp", "lemma1_gronwall", "lemma1_lognorm",
    "lemma2_lognorm", "lognorm_validity", "lognorm_segment",
    "rule14_paper", "rule14_consistent",
    "lemma2_paper_literal", "lemma2_gronwall", "lemma2_linexp",
    "assumption3_paper", "assumption3_consistent", "assumption3_sharp",
    "h1_paper", "h1_consistent", "h2_paper", "h2_consistent", "h2_sup", "h3_paper",
    "h3_consistent", "h4_input_admissibility", "h5_initial_feasibility",
    "lyapunov_structural", "lyapunov_region",
    "theorem1_paper", "theorem1_consistent", "theorem1_LQ",
    "lipschitz_validity", "lipschitz_paper_value", "operating_set_containment",
    "reachable_radius", "grid_floor", "trigger_grid",
]

#: which Lemma-2 reading each trigger bound form uses
READING = {"gronwall": "gronwall", "paper-linexp": "linexp", "paper-literal": "paper-literal",
           "lognorm": "lognorm"}


@dataclass(frozen=True)
class ClosedFormInputs:
    """The numbers every closed-form condition needs (plain data).

    ``wbar_unit``: the design's ``w_bar`` per unit ``eta``; ``wneed_unit``: the largest
    ``||n||_P`` per unit ``||n||_2`` over the disturbance channel (what ``w_bar`` must cover).
    ``c = lam_min_Q / lam_max_P`` (paper's rate), ``c_star = lambda_min(P^-1 Q)``,
    ``lam_max_QP = lambda_max(P^-1 Q)``. ``lhs_taus``/``lhs``: Theorem-1 left side as a
    cumulative curve (``None`` when the OCP predictions are missing).
    """

    r: float
    d: float
    T: float
    eta: float
    L: float
    L_label: str
    L_evidence: Evidence
    lam_max_P: float
    lam_min_P: float
    lam_min_Q: float
    lam_max_Q: float
    c_star: float
    lam_max_QP: float
    wbar_unit: float
    wneed_unit: float
    bound: str = "gronwall"
    lhs_taus: np.ndarray | None = None
    lhs: np.ndarray | None = None
    lhs_samples: int | None = None
    lhs_seed: int | None = None
    lhs_reason: str = ""
    #: Sensor grid the trigger floors its instants to (0: continuous time).
    delta_s: float = 0.0
    #: Log-norm ``mu`` of the ``lognorm`` form, its label and evidence (None: not computed).
    mu: float | None = None
    mu_label: str = ""
    mu_evidence: Evidence | None = None

    @property
    def lognorm(self) -> bool:
        return self.bound == "lognorm"

    @property
    def growth(self) -> float:
        """The constant the bound form in use grows with (``mu`` for ``lognorm``, else ``L``;
        docs/bound-forms.md §1)."""
        return float(self.mu) if self.lognorm else self.L  # type: ignore[arg-type]

    @property
    def growth_evidence(self) -> Evidence:
        return (self.mu_evidence or Evidence.SAMPLED) if self.lognorm else self.L_evidence

    @property
    def growth_label(self) -> str:
        return f"mu: {self.mu_label}" if self.lognorm else self.L_label

    @property
    def alpha(self) -> float:
        return self.d / self.r

    @property
    def c(self) -> float:
        return self.lam_min_Q / self.lam_max_P

    @property
    def wbar(self) -> float:
        return self.wbar_unit * self.eta

    @classmethod
    def from_data(cls, d: dict) -> ClosedFormInputs:
        """The inputs recorded in a certificate (``quantities["closed_form_inputs"]``)."""
        kw = dict(d)
        kw["L_evidence"] = Evidence(kw["L_evidence"])
        if kw.get("mu_evidence") is not None:
            kw["mu_evidence"] = Evidence(kw["mu_evidence"])
        for k in ("lhs_taus", "lhs"):
            if kw.get(k) is not None:
                kw[k] = np.asarray(kw[k], float)
        return cls(**kw)

    def at(self, *, eta: float | None = None, r: float | None = None) -> ClosedFormInputs:
        """The same design at another ``eta`` and/or ``r`` (``d`` kept)."""
        return replace(self, eta=self.eta if eta is None else float(eta),
                       r=self.r if r is None else float(r))


def grid_floor(delta_min: float, T: float, delta_s: float) -> float:
    """``min(delta_min, T)`` floored to the sensor grid ``delta_s`` (docs/math.md §8: instants are
    floored, and termination may set ``t_{k+1} = t_k^1``); unchanged for ``delta_s = 0``."""
    x = min(delta_min, T)
    if delta_s <= 0 or x >= T:
        return x
    return math.floor(x / delta_s + 1e-9) * delta_s


def trigger_grid(*, delta_min: float, T: float, delta_s: float, evidence: Evidence,
                 L_label: str) -> Check:
    """The rule (14) can be honoured on the sensor grid: ``min(delta_min, T) >= delta_s``
    (docs/math.md §8; below it the first sample comes late and the bound of Lemma 1 is exceeded
    before it is checked)."""
    return make_check(
        id="trigger.grid", condition="rule14", form="toolkit",
        title="The trigger's first sampling interval fits the sensor grid",
        equation="rule (14), Lemma 2; docs/math.md §8", formula="min(delta_min, T) >= delta_s",
        value=min(delta_min, T), threshold=delta_s, sense=">=", evidence=evidence,
        method=f"closed form; L from {L_label}")


def delta_min_readings(inp: ClosedFormInputs) -> dict[str, float]:
    """``delta_min`` in every reading (uncapped), keyed like the certificate quantities."""
    out = {
        "paper-literal": float(lemma2_paper_literal(
            r=inp.r, d=inp.d, l_f=inp.L, eta=inp.eta, lam_max_P=inp.lam_max_P, T=inp.T,
            delta_consistent=0.0).data["delta_min"]),
        "gronwall": float(lemma2_gronwall(r=inp.r, d=inp.d, L=inp.L, wbar=inp.wbar,
                                          T=inp.T).data["delta_min"]),
        "paper-linexp": float(lemma2_linexp(r=inp.r, d=inp.d, L=inp.L, wbar=inp.wbar,
                                            T=inp.T).data["delta_min"]),
    }
    if inp.mu is not None:
        out["lognorm"] = float(lemma2_lognorm(r=inp.r, d=inp.d, mu=inp.mu, wbar=inp.wbar,
                                              T=inp.T).data["delta_min"])
    return out


def closed_form_checks(inp: ClosedFormInputs) -> list[Check]:
    """Every closed-form check (Lemma 1, rule (14), Lemma 2, A3, H1-H3, Theorem 1) for ``inp``.

    The paper forms use the same ``L`` as the consistent forms, so that a difference between
    the two is the formula's alone (the paper's ``l_f`` is checked separately by
    :func:`lipschitz_paper_value`).
    """
    ev, lab = inp.L_evidence, inp.L_label
    kw = dict(evidence=ev, L_label=lab)
    # the checks of the trigger in use take its growth constant (mu for lognorm) and evidence
    g = inp.growth
    kwg = dict(evidence=inp.growth_evidence, L_label=inp.growth_label)
    dms = delta_min_readings(inp)
    dm_paper = dms["paper-literal"]
    dm = dms[inp.bound]
    lam_qp = inp.lam_max_QP
    # The trigger floors its instants to the sensor grid and may terminate at t_k^1, so the
    # shortest inter-trigger time it guarantees is min(delta_min, T) floored to the grid; the
    # consistent conditions use that (the Lemma-2 checks report the continuous delta_min).
    dm_run = grid_floor(dm, inp.T, inp.delta_s)
    dl = min(dm_run, inp.T)
    dl_paper = min(dm_paper, inp.T)
    checks = [
        lemma1_paper_literal(L=inp.L, T=inp.T, lam_max_P=inp.lam_max_P,
                             wneed_unit=inp.wneed_unit, **kw),
        lemma1_linexp(L=inp.L, T=inp.T, wbar_unit=inp.wbar_unit, wneed_unit=inp.wneed_unit,
                      **kw),
        lemma1_gronwall(L=inp.L, T=inp.T, wbar_unit=inp.wbar_unit,
                        wneed_unit=inp.wneed_unit, **kw),
        rule14_paper(r=inp.r, d=inp.d, eta=inp.eta, lam_max_P=inp.lam_max_P, L=inp.L,
                     T=inp.T, **kw),
        rule14_consistent(r=inp.r, d=inp.d, L=g, T=inp.T, **kwg),
        lemma2_paper_literal(r=inp.r, d=inp.d, l_f=inp.L, eta=inp.eta,
                             lam_max_P=inp.lam_max_P, T=inp.T,
                             delta_consistent=dms["gronwall"], **kw),
        lemma2_gronwall(r=inp.r, d=inp.d, L=inp.L, wbar=inp.wbar, T=inp.T, **kw),
        lemma2_linexp(r=inp.r, d=inp.d, L=inp.L, wbar=inp.wbar, T=inp.T, **kw),
        assumption3_paper(lam_min_Q=inp.lam_min_Q, lam_max_P=inp.lam_max_P, alpha=inp.alpha,
                          delta_min_paper=dm_paper, **kw),
        assumption3_consistent(lam_min_Q=inp.lam_min_Q, lam_max_P=inp.lam_max_P,
                               alpha=inp.alpha, delta_min=dm_run, T=inp.T, **kwg),
        assumption3_sharp(c_star=inp.c_star, alpha=inp.alpha, delta_min=dm_run, T=inp.T,
                          **kwg),
        h1_paper(delta_min_paper=dm_paper, alpha=inp.alpha, T=inp.T, **kw),
        h1_consistent(delta_min=dm_run, alpha=inp.alpha, T=inp.T, **kwg),
        h2_paper(c=inp.c, delta_min_paper=dm_paper, alpha=inp.alpha, T=inp.T, **kw),
        h2_consistent(c_star=inp.c_star, delta_min=dm_run, alpha=inp.alpha, T=inp.T, **kwg),
        h3_paper(c=inp.c, r=inp.r, eta=inp.eta, lam_max_P=inp.lam_max_P),
        h3_consistent(c_star=inp.c_star, r=inp.r, wbar=inp.wbar),
        trigger_grid(delta_min=dm, T=inp.T, delta_s=inp.delta_s, **kwg),
    ]
    if inp.mu is not None:
        mkw = dict(evidence=inp.mu_evidence or Evidence.SAMPLED, mu_label=inp.mu_label)
        checks[3:3] = [lemma1_lognorm(mu=inp.mu, T=inp.T, wbar_unit=inp.wbar_unit,
                                      wneed_unit=inp.wneed_unit, **mkw)]
        checks.append(lemma2_lognorm(r=inp.r, d=inp.d, mu=inp.mu, wbar=inp.wbar, T=inp.T,
                                     **mkw))
    nan = float("nan")
    LQ = theorem1_LQ(lam_max_QP=lam_qp, r=inp.r, d=inp.d, T=inp.T, delta=dl) \
        if dl > 0 else nan
    LQ_paper = theorem1_LQ(lam_max_QP=lam_qp, r=inp.r, d=inp.d, T=inp.T, delta=dl_paper) \
        if dl_paper > 0 else nan
    reason = inp.lhs_reason if dl > 0 else "delta_min = 0: no inter-trigger time"
    taus, lhs = (inp.lhs_taus, inp.lhs) if dl > 0 else (None, None)
    checks.append(theorem1_paper(taus=taus, lhs=lhs, L_Q=LQ_paper, lam_max_Q=inp.lam_max_Q,
                                 lam_min_P=inp.lam_min_P, r=inp.r, d=inp.d, l_f=inp.L,
                                 delta_min_paper=dm_paper, T=inp.T, samples=inp.lhs_samples,
                                 seed=inp.lhs_seed, reason=reason))
    checks.append(theorem1_consistent(taus=taus, lhs=lhs, L_Q=LQ, lam_max_Q=inp.lam_max_Q,
                                      lam_min_P=inp.lam_min_P, r=inp.r, d=inp.d, L=g,
                                      delta_min=dm_run, T=inp.T, samples=inp.lhs_samples,
                                      seed=inp.lhs_seed, reason=reason,
                                      lognorm=inp.lognorm))
    return checks
