"""Sampled constants and the Wood-Zhang extreme-value estimate (docs/math.md §6).

Samples are *local slopes*: at a random point ``(t, z, u)`` of the operating set the matrix
``A`` (see :mod:`.sets`) is evaluated and its ``l2`` / ``LP`` / ``mu`` value taken.  Each is the
supremum over directions of the difference quotients ``|f(x + h d) - f(x)| / |h d|`` as
``h -> 0``, so every sample, and their maximum, is a **lower** estimate of the constant.

Extreme-value estimate (G.R. Wood, B.P. Zhang, "Estimation of the Lipschitz constant of a
function", J. Global Optim. 8:91-103, 1996 -- our candidate for the paper's [39], unconfirmed;
docs/math.md §1): the samples are split into blocks, the block maxima are fitted
with a reverse Weibull distribution (:data:`scipy.stats.weibull_max`, maximum likelihood), and
its location (the upper end of its support) is the estimate.  The fit is judged by a
Kolmogorov-Smirnov test of the maxima against the fitted law (p-value optimistic because the
parameters were fitted on the same maxima); ``fit_ok`` is false when ``p < 0.05``, the fit
failed, or the maxima are degenerate.  It is an *estimate*, neither bound.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from stmpc_verify.core.problem import Problem
from stmpc_verify.offline.lipschitz.norms import QUANTITIES, Weighting, point_values
from stmpc_verify.offline.lipschitz.sets import MatrixFunction, OperatingSet

#: KS p-value below which the reverse-Weibull fit is reported as poor.
EVT_MIN_PVALUE = 0.05


@dataclass
class SampleSet:
    """Seeded samples of the three quantities over the set or along the reference."""

    scope: str
    seed: int
    t: np.ndarray
    values: dict[str, np.ndarray]
    argmax: dict[str, dict[str, Any]]
    seconds: float

    @property
    def n(self) -> int:
        return int(self.t.size)


def draw_samples(problem: Problem, mf: MatrixFunction, oset: OperatingSet, wt: Weighting,
                 n: int, seed: int, *, along: bool, chunk: int = 2000) -> SampleSet:
    """Evaluate the quantities at ``n`` seeded uniform points.

    ``along=False``: ``t``, ``z``, ``u`` uniform in the operating set.  ``along=True``: ``t``
    uniform, ``z = 0`` (for an absolute box the reference state must lie in it: ``z = x_d(t)``)
    and ``u = u_d(t)``.
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    nx, nu = problem.model.nx, problem.model.nu
    ts = rng.uniform(*oset.t_range, size=n)
    vals: dict[str, list[np.ndarray]] = {q: [] for q in QUANTITIES}
    zs, us = [], []
    for s in range(0, n, chunk):
        tc = ts[s:s + chunk]
        k = tc.size
        xd = problem.reference.state(tc).reshape(nx, k)
        ud = problem.reference.input(tc).reshape(nu, k)
        if along:
            z = np.zeros((nx, k)) if oset.kind == "reference-box" else xd.copy()
            u = ud.copy()
        else:
            z = rng.uniform(oset.z_lower[:, None], oset.z_upper[:, None], size=(nx, k))
            u = rng.uniform(oset.u_lower[:, None], oset.u_upper[:, None], size=(nu, k))
        A = mf.evaluate(z, u, xd, ud)
        pv = point_values(A, wt)
        for q in QUANTITIES:
            vals[q].append(pv[q])
        zs.append(z)
        us.append(u)
    values = {q: np.concatenate(v) for q, v in vals.items()}
    Z = np.concatenate(zs, axis=1)
    U = np.concatenate(us, axis=1)
    argmax = {}
    for q in QUANTITIES:
        i = int(np.argmax(values[q]))
        argmax[q] = {"t": float(ts[i]), "z": Z[:, i].tolist(), "u": U[:, i].tolist()}
    return SampleSet(scope="reference" if along else "set", seed=seed, t=ts, values=values,
                     argmax=argmax, seconds=time.perf_counter() - t0)


def evt_estimate(samples: np.ndarray, blocks: int) -> dict[str, Any]:
    """Wood-Zhang reverse-Weibull estimate of ``sup`` from i.i.d. samples.

    Parameters
    ----------
    samples : numpy.ndarray
        The sampled local slopes (in draw order).
    blocks : int
        Number of blocks; the block size is ``len(samples) // blocks`` (a remainder is
        dropped).

    Returns
    -------
    dict
        ``value`` (the fitted location, or ``None`` when no fit), ``fit_ok``, ``ks_pvalue``,
        ``shape``, ``scale``, ``blocks``, ``block_size``, ``max_block_maximum``, ``note``.
    """
    x = np.asarray(samples, float)
    size = x.size // blocks
    out: dict[str, Any] = {"blocks": int(blocks), "block_size": int(size), "value": None,
                           "fit_ok": False, "ks_pvalue": None, "shape": None, "scale": None,
                           "max_block_maximum": None, "note": ""}
    if size < 2:
        out["note"] = f"too few samples ({x.size}) for {blocks} blocks"
        return out
    maxima = x[: size * blocks].reshape(blocks, size).max(axis=1)
    mmax = float(maxima.max())
    out["max_block_maximum"] = mmax
    spread = float(maxima.max() - maxima.min())
    if spread <= 1e-12 * max(1.0, abs(mmax)):
        out.update(value=mmax, note="degenerate: all block maxima equal (constant slope); "
                   "estimate = that value, no fit")
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            c, loc, scale = stats.weibull_max.fit(maxima)
        except Exception as exc:  # noqa: BLE001 - scipy raises several types on failure
            out["note"] = f"reverse-Weibull fit failed: {exc}"
            return out
        ks = stats.kstest(maxima, "weibull_max", args=(c, loc, scale))
    ok = bool(np.isfinite(loc) and c > 0 and scale > 0 and loc >= mmax - 1e-12 * abs(mmax)
              and ks.pvalue >= EVT_MIN_PVALUE)
    note = "" if ok else (f"poor fit (KS p = {ks.pvalue:.3g} < {EVT_MIN_PVALUE})"
                          if ks.pvalue < EVT_MIN_PVALUE else "fit outside its valid range")
    if loc > mmax + 10 * max(spread, 1e-12):
        ok = False
        note = (note + "; " if note else "") + "location far above the sampled maxima"
    out.update(value=float(max(loc, mmax)), fit_ok=ok, ks_pvalue=float(ks.pvalue),
               shape=float(c), scale=float(scale), note=note)
    return out
