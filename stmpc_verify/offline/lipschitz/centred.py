"""Centred (linearised mean-value) norm bounds on a batch of boxes (docs/sound-bounds.md §2-§3).

For a box ``B`` of the variables ``v`` that ``A`` depends on (error ``z``, input ``u``, and
the reference values ``x_d``, ``u_d`` enclosed over the box's time slice), with centre ``c``
and ``delta = v - c``::

    A(v) = A(c) + sum_k delta_k D_k(c) + E(v),
    |E(v)_ij| <= R_ij = sum_k |delta_k|max * max|D_k(B) - D_k(c)|_ij      (§2)

``D_k = dA/dv_k`` enclosed over ``B`` by the numpy interval evaluator
(:mod:`stmpc_verify.offline.sound.interval_np`); ``A(c)`` and ``D_k(c)`` are enclosed on the
degenerate box ``[c, c]`` (their rounding radius is added to ``R``).  ``mu_P``, ``||.||_P`` and
``||.||_2`` are convex in the matrix, so the supremum of the linear part over the box is attained at
a vertex of the ``delta`` box (§3): it is computed exactly at the ``2^V`` vertices of the ``V``
variables with the largest effect; the other variables' linear terms and ``E`` are added by
the triangle inequality, ``||W X W^-1|| <= || |W| |X| |W^-1| ||`` (§3).  The remainder is
quadratic in the box width, so branch and bound converges to the true supremum.

An entry of ``A`` that is not continuous on a box (a ``sign`` / ``atan2`` it depends on
reaches its jump) is not linearised: its ``D_k`` are set to 0 and ``R_ij`` is its natural
enclosure's distance from the centre value (§2, last paragraph).
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

from stmpc_verify.offline.lipschitz.norms import (
    ROUNDING_MARGIN,
    Weighting,
    interval_bounds,
    spectral_norm,
)
from stmpc_verify.offline.lipschitz.sets import MatrixFunction, ReferenceEnclosure
from stmpc_verify.offline.sound.interval_np import compile_numpy
from stmpc_verify.offline.sound.rounding import down as _down
from stmpc_verify.offline.sound.rounding import up as _up

#: Variables whose vertices are enumerated exactly (``2^V`` matrices per box).
VERTEX_DIMS = 5


def _lmax_sym(S: np.ndarray) -> np.ndarray:
    return np.linalg.eigvalsh(S)[..., -1]


def _nan_any(L: np.ndarray, U: np.ndarray) -> np.ndarray:
    return np.any(np.isnan(L) | np.isnan(U), axis=(1, 2))


def _fro(X: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(X * X, axis=(-1, -2)))


class CentredMatrix:
    """A square matrix function ``A(inputs)`` and its derivatives with respect to chosen
    scalar input components (docs/sound-bounds.md §2).

    Parameters
    ----------
    fun : casadi.Function
        ``SX`` function of one or more vector inputs with one ``nx x nx`` output.
    variables : list of (int, int)
        ``(input index, component)`` of each differentiation variable ``v_k`` (every
        component the output depends on must be listed, or held fixed by a degenerate box).

    Attributes
    ----------
    vars : list of (int, int)
    """

    def __init__(self, fun: ca.Function, variables: list[tuple[int, int]]) -> None:
        syms = [ca.SX.sym(f"in{i}", fun.size1_in(i), fun.size2_in(i))
                for i in range(fun.n_in())]
        A = fun(*syms)
        nx = A.shape[0]
        self.vars = list(variables)
        outs = [A] + [ca.jacobian(ca.vec(A), syms[a][i]).reshape((nx, nx))
                      for a, i in self.vars]
        self.nx = nx
        self.fun = ca.Function("A_and_dA", syms, [ca.horzcat(*outs)])
        self.prog = compile_numpy(self.fun)
        # second derivatives H_kl = d D_k / d v_l, every ordered pair (no symmetry assumed;
        # docs/sound-bounds.md §2, (2b))
        self.pairs = [(k, m) for k in range(len(self.vars)) for m in range(len(self.vars))]
        hess = [ca.jacobian(ca.vec(outs[1 + k]), syms[self.vars[m][0]][self.vars[m][1]])
                .reshape((nx, nx)) for k, m in self.pairs]
        self.hfun = ca.Function("d2A", syms, [ca.horzcat(*hess)] if hess else [ca.SX(nx, 0)])
        self.hprog = compile_numpy(self.hfun)

    @classmethod
    def from_matrix_function(cls, mf: MatrixFunction) -> CentredMatrix:
        """For ``A(z, u, x_d, u_d)`` of :mod:`.sets`: the variables ``A`` depends on."""
        return cls(mf.fun, [(0, i) for i in mf.z_dims] + [(1, i) for i in mf.u_dims]
                   + [(2, i) for i in mf.xd_dims] + [(3, i) for i in mf.ud_dims])

    def _split(self, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, nx = L.shape[0], self.nx
        X = L.reshape(n, nx, len(self.vars) + 1, nx).transpose(0, 2, 1, 3)
        return X[:, 0], X[:, 1:]

    def enclose(self, lo: list[np.ndarray], hi: list[np.ndarray]) -> dict[str, np.ndarray]:
        """Natural and centre enclosures of ``A`` and ``D_k`` on a batch of boxes.

        Returns a dict with ``Al, Ah`` (natural ``A``), ``cont`` (continuity of ``A``'s
        entries), ``Dl, Dh`` (``(n, m, nx, nx)``), ``Ac, Arad`` (centre value and its rounding
        radius), ``Dc`` (centre derivatives), ``dmax`` (``(n, m)`` largest ``|delta_k|``) and
        ``failed``.
        """
        (LU,), (C,), failed = self._eval(lo, hi)
        Al, Dl = self._split(LU[0])
        Ah, Dh = self._split(LU[1])
        cont = self._split(C)[0]
        mid = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
        (cl, ch), _, cfail = self._eval_plain(mid)
        Acl, Dcl = self._split(cl)
        Ach, Dch = self._split(ch)
        dmax = np.zeros((lo[0].shape[0], len(self.vars)))
        for k, (a, i) in enumerate(self.vars):
            dmax[:, k] = np.maximum(_up(hi[a][:, i] - mid[a][:, i]),
                                    _up(mid[a][:, i] - lo[a][:, i]))
        Ac = 0.5 * (Acl + Ach)
        # second-order remainder where every D_k entry is continuous on the box
        n, nx, npair = lo[0].shape[0], self.nx, len(self.pairs)
        dcont = np.all(self._split(C)[1], axis=1)
        RT = np.full((n, nx, nx), np.inf)
        if npair:
            (hl, hh), = self.hprog.evaluate(lo, hi)[0]
            Hm = np.maximum(np.abs(hl), np.abs(hh)).reshape(n, nx, npair, nx)
            w = np.array([0.5 * dmax[:, k] * dmax[:, m] for k, m in self.pairs]).T
            RT = _up(np.einsum("np,nipj->nij", w, Hm) * (1 + 8 * np.finfo(float).eps))
        else:
            RT = np.zeros((n, nx, nx))
        RT = np.where(dcont & np.isfinite(RT), RT, np.inf)
        return {"Al": Al, "Ah": Ah, "cont": cont, "Dl": Dl, "Dh": Dh, "Ac": Ac, "RT": RT,
                "Arad": _up(np.maximum(Ach - Ac, Ac - Acl)), "Dc": 0.5 * (Dcl + Dch),
                "dmax": dmax,
                # a box fails only if A (or its centre value) does; a derivative that cannot
                # be enclosed only disables the linear model of the entries it feeds (§2)
                "failed": _nan_any(Al, Ah) | _nan_any(Acl, Ach)}

    def _eval(self, lo, hi):  # noqa: ANN001,ANN202
        res, conts, failed = self.prog.evaluate(lo, hi)
        return (res[0],), (conts[0],), failed

    def _eval_plain(self, mid):  # noqa: ANN001,ANN202
        res, conts, failed = self.prog.evaluate(mid, mid)
        return res[0], conts[0], failed


def centred_bounds(enc: dict[str, np.ndarray], wt: Weighting, quantities: tuple[str, ...],
                   vertex_dims: int = VERTEX_DIMS, remainder: bool = True
                   ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Upper bounds of ``l2``, ``LP``, ``mu`` per box from :meth:`CentredMatrix.enclose`
    (docs/sound-bounds.md §3), intersected with the natural mid-radius bounds of
    :func:`.norms.interval_bounds` (both valid).

    Parameters
    ----------
    enc : dict
        From :meth:`CentredMatrix.enclose`.
    wt : Weighting
    quantities : tuple of str
        Quantities that get the centred form (the others get the natural bound only).
    vertex_dims : int
        Number of variables whose vertices are enumerated.
    remainder : bool
        Add the remainder ``R`` (always ``True``; ``False`` exists only so that the tests can
        show that dropping it gives bounds below attained values).

    Returns
    -------
    bounds : dict
        ``q -> (n,)`` array; ``inf`` on failed or unbounded boxes.
    score : numpy.ndarray
        ``(n, m)``: how much each variable's width contributes to the bound (split score).
    """
    nat = interval_bounds(enc["Al"], enc["Ah"], wt)
    if not quantities:
        width = enc["dmax"] * _fro(np.maximum(enc["Dh"] - enc["Dc"], enc["Dc"] - enc["Dl"]))
        return nat, np.where(np.isfinite(width), width, np.inf)
    n = enc["Ac"].shape[0]
    bad = enc["failed"] | ~np.all(np.isfinite(enc["Al"]) & np.isfinite(enc["Ah"])
                                  & np.isfinite(enc["Ac"]), axis=(1, 2))

    def clean(X):  # noqa: ANN001,ANN202
        return np.where(np.isfinite(X), X, 0.0)
    dfin = np.isfinite(enc["Dl"]) & np.isfinite(enc["Dh"]) & np.isfinite(enc["Dc"])
    Ac, Dc = clean(enc["Ac"]), clean(enc["Dc"])
    Dl, Dh, Al, Ah = clean(enc["Dl"]), clean(enc["Dh"]), clean(enc["Al"]), clean(enc["Ah"])
    cont = enc["cont"]
    dmax = enc["dmax"]
    # §2: remainder of the linearisation, entrywise; a derivative entry without a finite
    # enclosure makes the remainder of its entry huge (so the natural model is used there),
    # unless its variable does not vary on the box (d_k = 0: 0 * 1e300 = 0)
    Ddev = np.where(dfin, np.maximum(Dh - Dc, Dc - Dl), 1e300)
    Dc = np.where(dfin, Dc, 0.0)
    RT = np.where(np.all(dfin, axis=1), enc["RT"], np.inf)  # (2b) needs every D_k bounded
    R = enc["Arad"] + np.minimum(np.einsum("nk,nkij->nij", dmax, Ddev), RT)
    # per entry, the natural model (midpoint of the natural enclosure, its half-width) where
    # the linear one does not help (e.g. at a kink of |.|, where D_k(B) - D_k(c) is of order
    # one) or is not valid (the entry is not continuous on the box)
    Amid = 0.5 * (Al + Ah)
    Rnat = _up(np.maximum(Ah - Amid, Amid - Al))
    # the linear part is handled exactly at the vertices: compare the remainders only
    use_lin = cont & (R <= Rnat)
    Ac = np.where(use_lin, Ac, Amid)
    R = np.where(use_lin, R, Rnat)
    Dc = np.where(use_lin[:, None], Dc, 0.0)
    # split score per variable: its share of the remainder (linear entries) or of the range
    # (natural entries), plus its linear term when that goes to the triangle inequality
    Dmag = np.maximum(np.abs(Dl), np.abs(Dh))
    score = dmax * _fro(np.where(use_lin[:, None], Ddev, Dmag))
    if not remainder:
        R = np.zeros_like(R)
    R = _up(R * (1 + 4 * np.finfo(float).eps))
    # §3: vertex variables by effect, the rest by the triangle inequality (entrywise)
    m = Dc.shape[1]
    V = min(vertex_dims, m)
    effect = dmax * _fro(np.abs(Dc))
    order = np.argsort(-effect, axis=1)
    rows = np.arange(n)[:, None]
    vsel = order[:, :V]
    rest = order[:, V:]
    R = R + np.einsum("nk,nkij->nij", dmax[rows, rest], np.abs(Dc[rows, rest]))
    score[rows, rest] += effect[rows, rest]
    Dv = Dc[rows, vsel] * dmax[rows, vsel][..., None, None]      # (n, V, nx, nx)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=V)), float).reshape(2 ** V, V)
    verts = Ac[:, None] + np.einsum("sv,nvij->nsij", signs, Dv)   # (n, 2^V, nx, nx)
    W, Wi = wt.W, wt.Winv
    out = dict(nat)
    mag = np.abs(Ac) + np.sum(np.abs(Dv), axis=1) + R
    # the vertices use dmax symmetrically (|delta_k| <= dmax_k): a superset of the box
    if "l2" in quantities:
        l2v = np.max(spectral_norm(verts), axis=1) + spectral_norm(R)
        l2c = l2v + ROUNDING_MARGIN * _fro(mag)
        out["l2"] = np.minimum(nat["l2"], np.where(bad, np.inf, l2c))
    # ||W X W^-1|| for |X| <= R: the magnitude bound, or cond(W) ||R|| (docs/sound-bounds.md §3)
    Rw = np.minimum(spectral_norm(wt.absW @ R @ wt.absWinv), wt.cond * spectral_norm(R))
    margin = ROUNDING_MARGIN * _fro(wt.absW @ mag @ wt.absWinv)
    Mv = W @ verts @ Wi
    if "LP" in quantities:
        LPp = np.max(spectral_norm(Mv), axis=1) + Rw + margin
        out["LP"] = np.minimum(nat["LP"], np.where(bad, np.inf, LPp * wt.inflation))
    if "mu" in quantities:
        mup = np.max(_lmax_sym(0.5 * (Mv + np.swapaxes(Mv, -1, -2))), axis=1) + Rw + margin
        # ||A||_2 <= || |A| ||_F <= ||mag||_F for the rho term (docs/sound-bounds.md §3)
        mu = mup + wt.rho * (np.abs(mup) + _up(_fro(mag) * (1 + 1e-12)))
        out["mu"] = np.minimum(nat["mu"], np.where(bad, np.inf, mu))
    return out, np.where(bad[:, None], np.inf, score)


class VectorReference:
    """Enclosures of ``x_d``, ``u_d`` over a batch of time slices: the vectorised
    :class:`.sets.ReferenceEnclosure` (natural and centred forms intersected; the heading takes
    the narrower of the two lifts, valid because ``A`` is checked 2 pi-periodic in it)."""

    def __init__(self, problem, need_u: bool) -> None:  # noqa: ANN001
        self.ref = ReferenceEnclosure(problem, need_u=need_u)
        self.need_u = need_u
        self.nu = problem.model.nu
        self.progs = {"x": (compile_numpy(self.ref.xd_fun), compile_numpy(self.ref.centred["x"])),
                      "u": (compile_numpy(self.ref.ud_fun), compile_numpy(self.ref.centred["u"]))}

    def _one(self, name: str, t0: np.ndarray, t1: np.ndarray, heading: int | None
             ) -> tuple[np.ndarray, np.ndarray]:
        nat, cen = self.progs[name]
        (nl, nh), = nat.evaluate([t0[:, None]], [t1[:, None]])[0]
        nl, nh = nl.reshape(t0.size, -1), nh.reshape(t0.size, -1)
        tm = 0.5 * (t0 + t1)
        a, b = _down(t0 - tm), _up(t1 - tm)
        (cl, ch), = cen.evaluate([tm[:, None], t0[:, None], a[:, None]],
                                 [tm[:, None], t1[:, None], b[:, None]])[0]
        cl, ch = cl.reshape(t0.size, -1), ch.reshape(t0.size, -1)
        lo, hi = np.fmax(nl, cl), np.fmin(nh, ch)
        if heading is not None:
            use_c = (ch[:, heading] - cl[:, heading]) < (nh[:, heading] - nl[:, heading])
            lo[:, heading] = np.where(use_c, cl[:, heading], nl[:, heading])
            hi[:, heading] = np.where(use_c, ch[:, heading], nh[:, heading])
        bad = np.isnan(lo) | np.isnan(hi)
        return np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)

    def __call__(self, t0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(xd_lo, xd_hi, ud_lo, ud_hi)``, each ``(n, dim)``, for slices ``[t0, t1]``."""
        t0, t1 = np.asarray(t0, float), np.asarray(t1, float)
        xl, xh = self._one("x", t0, t1, self.ref.heading)
        if self.need_u:
            ul, uh = self._one("u", t0, t1, None)
        else:
            ul = uh = np.zeros((t0.size, self.nu))
        return xl, xh, ul, uh
