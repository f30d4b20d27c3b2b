"""Kink-aware bounds: the smooth branches of ``|.|`` on boxes that cross a kink
(docs/sound-bounds.md §7).

``A`` of a model with ``|a| a`` damping contains ``|a_k|`` and ``sign(a_k)`` (the derivative of
``|a| a`` is ``2 |a|``, which CasADi emits as ``a sign(a) + |a|``).  Replacing every ``|a_k|``
by ``sigma_k a_k`` and every ``sign(a_k)`` by ``sigma_k`` gives, for each constant sign pattern
``sigma in {-1, +1}^K``, a matrix function ``A_sigma`` that is smooth where ``A``'s other
operations are, and equals ``A`` on the closed set ``H_sigma = {sigma_k a_k >= 0 for all k}``
wherever ``A`` is continuous (docs/sound-bounds.md §7.1).  The ``H_sigma`` cover the box, so

    sup_B q(A) <= max_sigma sup_{box(B ∩ H_sigma)} q(A_sigma)

for every quantity ``q`` (a supremum over points).  When every kink argument ``a_k`` is affine
in the box variables (checked symbolically; true for ``a = x_d + z`` of a velocity), the
bounding box of ``B ∩ H_sigma`` is computed by propagating the linear constraints (§7.2), and
each branch is bounded by the centred form of :mod:`.centred` with its second-order remainder,
valid because ``A_sigma`` is smooth on the whole box (§7.3).
"""

from __future__ import annotations

import hashlib
import itertools

import casadi as ca
import numpy as np

from stmpc_verify.offline.lipschitz.centred import CentredMatrix, centred_bounds
from stmpc_verify.offline.lipschitz.norms import Weighting
from stmpc_verify.offline.lipschitz.sets import MatrixFunction

#: At most this many kink arguments are branched (``2^K`` patterns per box).
MAX_KINKS = 6
#: Relative outward margin of the constraint propagation and of the argument enclosures
#: (covers the rounding of the affine forms, about ``m`` ulp; docs/sound-bounds.md §7.2).
PROPAGATION_MARGIN = 1e-10
#: Built branch functions kept per process (by content hash; oldest dropped first).
CACHE_SIZE = 16
_CACHE: dict[str, KinkBranches] = {}


class KinkBranches:
    """The smooth branches ``A_sigma`` of a matrix function and their bounds on boxes
    (docs/sound-bounds.md §7).

    Parameters
    ----------
    fun : casadi.Function
        ``SX`` function of vector inputs with one square output (``A``).
    variables : list of (int, int)
        ``(input index, component)`` of the box variables, as for :class:`.CentredMatrix`.

    Attributes
    ----------
    enabled : bool
        ``False`` (and :meth:`bounds` returns ``inf``) when ``A`` has no kink, more than
        :data:`MAX_KINKS`, or a kink argument that is not affine, or constant, in the
        variables (docs/sound-bounds.md §7.1-§7.2).
    reason : str
        Why it is disabled (empty if enabled).
    alpha, beta : numpy.ndarray
        ``a = alpha @ v + beta`` (``(K, m)``, ``(K,)``).
    """

    def __init__(self, fun: ca.Function, variables: list[tuple[int, int]]) -> None:
        self.vars = list(variables)
        self.enabled, self.reason = False, ""
        # the sound region's tracer (imported here: the terminal package is heavy to import)
        from stmpc_verify.offline.sound.graph import PreconditionError, rebuild

        try:
            ins, out, sig, args, _ = rebuild(fun, "branch")
        except PreconditionError as exc:  # fmin, fmax, floor, ...: no smooth branches known
            self.K, self.reason = 0, f"the tracer refuses A: {exc}"
            return
        self.K = len(sig)
        if not sig:
            self.reason = "no fabs or sign in A"
            return
        if self.K > MAX_KINKS:
            self.reason = f"{self.K} kinks > MAX_KINKS = {MAX_KINKS}"
            return
        allin = ca.vertcat(*[ca.vec(x) for x in ins])
        a = ca.vertcat(*args)
        # affine: the Jacobian in all inputs is constant (then a(w) = a(0) + J w exactly) and
        # has no column outside the box variables
        J = ca.jacobian(a, allin)
        if ca.depends_on(a, ca.vertcat(*sig)) or ca.depends_on(J, allin):
            self.reason = "a kink argument is not affine in the box variables"
            return
        zero = [ca.DM.zeros(x.sparsity()) for x in ins]
        Jn = np.array(ca.DM(ca.Function("kink_jac", ins, [J])(*zero)), float)
        offs = np.cumsum([0] + [x.numel() for x in ins])
        cols = [int(offs[a_] + i) for a_, i in self.vars]
        if np.any(np.delete(Jn, cols, axis=1) != 0):
            self.reason = "a kink argument depends on inputs outside the box variables"
            return
        self.alpha = Jn[:, cols].reshape(self.K, len(self.vars))
        self.beta = np.array(ca.DM(ca.Function("kink_at0", ins, [a])(*zero)),
                             float).reshape(self.K)
        if not np.all(np.any(self.alpha != 0, axis=1)):
            self.reason = "a kink argument does not depend on the box variables"
            return
        # arguments c1 v_i + c2 v_j or c1 v_i + b with c a power of two >= 1: the products
        # are exact (no underflow), the rounded sum of two floats has the sign of the exact
        # sum, so no margin is needed to decide crossing (docs/sound-bounds.md §7.2)
        pow2 = ((np.abs(np.frexp(self.alpha)[0]) == 0.5) & (np.abs(self.alpha) >= 1)) \
            | (self.alpha == 0)
        self.exact = (np.all(pow2, axis=1)
                      & (np.count_nonzero(self.alpha, axis=1) + (self.beta != 0) <= 2))
        sigma = ca.SX.sym("sigma", self.K)
        body = ca.substitute(out, ca.vertcat(*sig), sigma)
        self.cm = CentredMatrix(ca.Function("A_branch", [*ins, sigma], [body]), self.vars)
        self.patterns = np.array(list(itertools.product((-1.0, 1.0), repeat=self.K)), float)
        self.enabled = True

    @classmethod
    def from_matrix_function(cls, mf: MatrixFunction) -> KinkBranches:
        """For ``A(z, u, x_d, u_d)`` of :mod:`.sets`: the variables ``A`` depends on.

        Built once per content (the serialised CasADi function and the variables; a
        process-wide cache of :data:`CACHE_SIZE` entries), since problems that differ only
        in their operating set share ``A``."""
        variables = ([(0, i) for i in mf.z_dims] + [(1, i) for i in mf.u_dims]
                     + [(2, i) for i in mf.xd_dims] + [(3, i) for i in mf.ud_dims])
        key = hashlib.sha256((mf.fun.serialize() + repr(variables)).encode()).hexdigest()
        kb = _CACHE.get(key)
        if kb is None:
            kb = cls(mf.fun, variables)
            while len(_CACHE) >= CACHE_SIZE:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[key] = kb
        return kb

    def _var_box(self, lo: list[np.ndarray], hi: list[np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray]:
        return (np.stack([lo[a][:, i] for a, i in self.vars], axis=1),
                np.stack([hi[a][:, i] for a, i in self.vars], axis=1))

    def arg_ranges(self, lo: list[np.ndarray], hi: list[np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Enclosures ``(n, K)`` of the kink arguments on the boxes: outward margin, except
        for the arguments :attr:`exact` (docs/sound-bounds.md §7.2), whose end points are
        computed by one correctly rounded addition and so have the exact sign."""
        vl, vh = self._var_box(lo, hi)
        al, ah = _affine_range(self.alpha, self.beta, vl, vh)
        for k in np.nonzero(self.exact)[0]:
            b0 = np.full(vl.shape[0], self.beta[k])
            terms_l, terms_h = [b0], [b0]
            for j in np.nonzero(self.alpha[k])[0]:
                c = self.alpha[k, j]
                a_, b_ = c * vl[:, j], c * vh[:, j]       # exact: c = +-2^k, k >= 0
                terms_l.append(np.minimum(a_, b_))
                terms_h.append(np.maximum(a_, b_))
            al[:, k] = sum(terms_l[1:], terms_l[0])
            ah[:, k] = sum(terms_h[1:], terms_h[0])
        return al, ah

    def kink_points(self, pts: list[np.ndarray], lo: list[np.ndarray], hi: list[np.ndarray]
                    ) -> list[np.ndarray]:
        """Points of the boxes moved onto the kinks (lower estimates of the supremum, which
        sits on a kink for the damping ``|a| a``): for each kink, the first box variable of
        ``z`` or ``u`` in its argument is solved for ``a_k = 0`` and clipped to the box.

        ``pts``, ``lo``, ``hi``: per input ``(z, u, x_d, u_d)`` arrays ``(n, dim)`` (the bounds
        are used for ``z`` and ``u`` only).  Returns new point arrays (each a point of its box).
        """
        pts = [x.copy() for x in pts]
        for k in range(self.K if self.enabled else 0):
            j = next((j for j, (a, _) in enumerate(self.vars)
                      if a in (0, 1) and self.alpha[k, j] != 0), None)
            if j is None:
                continue
            a, i = self.vars[j]
            v = np.stack([pts[b][:, c] for b, c in self.vars], axis=1)
            val = v @ self.alpha[k] + self.beta[k]
            pts[a][:, i] = np.clip(pts[a][:, i] - val / self.alpha[k, j], lo[a][:, i],
                                   hi[a][:, i])
        return pts

    def shrink(self, vl: np.ndarray, vh: np.ndarray, sigma: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Bounding box (outward) of ``box ∩ {sigma_k a_k >= 0}`` per row (§7.2): two passes of
        interval propagation of each linear constraint onto each of its variables."""
        vl, vh = vl.copy(), vh.copy()
        for _ in range(2):
            for k in range(self.K):
                c = sigma[:, k:k + 1] * self.alpha[k]                       # (n, m)
                terms_hi = np.maximum(c * vl, c * vh)                        # max of c_i v_i
                b = sigma[:, k] * self.beta[k]
                total = b + np.sum(terms_hi, axis=1)
                scale = np.abs(b) + np.sum(np.abs(terms_hi), axis=1)
                for j in np.nonzero(self.alpha[k])[0]:
                    rest = total - terms_hi[:, j]                            # max over i != j
                    bound = -rest / c[:, j]
                    marg = PROPAGATION_MARGIN * (scale / np.abs(c[:, j]) + np.abs(bound)) \
                        + np.finfo(float).tiny
                    vl[:, j] = np.where(c[:, j] > 0, np.maximum(vl[:, j], bound - marg), vl[:, j])
                    vh[:, j] = np.where(c[:, j] < 0, np.minimum(vh[:, j], bound + marg), vh[:, j])
        return vl, vh

    def bounds(self, lo: list[np.ndarray], hi: list[np.ndarray], usable: np.ndarray,
               wt: Weighting, quantities: tuple[str, ...], vertex_dims: int
               ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Branch bounds (§7.3) on the boxes ``usable`` (``A`` continuous there) that cross or
        touch a kink; ``inf`` elsewhere.

        Returns
        -------
        bounds : dict
            ``q -> (n,)``: ``max`` over the non-empty branches of their centred bounds.
        score : numpy.ndarray
            ``(n, m)`` split score (entrywise maximum over the branches).
        crossing : numpy.ndarray
            ``(n, K)``: the kink argument may change sign on the box.
        """
        n, m = lo[0].shape[0], len(self.vars)
        out = {q: np.full(n, np.inf) for q in quantities}
        score = np.zeros((n, m))
        if not self.enabled:
            return out, score, np.zeros((n, 0), bool)
        al, ah = self.arg_ranges(lo, hi)
        crossing = (al < 0) & (ah > 0)
        # boxes that touch a kink too: there the derivative's sign reaches its jump, so the
        # form of §3 has only the first-order model, while the one branch is smooth
        touching = (al <= 0) & (ah >= 0)
        rows = np.nonzero(usable & np.any(touching, axis=1))[0]
        if not rows.size:
            return out, score, crossing
        fixed = np.where(al >= 0, 1.0, -1.0)[rows]                         # sign where fixed
        cr = crossing[rows]
        P = self.patterns
        # pattern p applies to box r if it agrees with every fixed sign
        ok = np.all(cr[:, None, :] | (P[None] == fixed[:, None, :]), axis=2)   # (r, 2^K)
        bi, pi = np.nonzero(ok)
        box = rows[bi]
        sigma = P[pi]
        vl, vh = self._var_box([x[box] for x in lo], [x[box] for x in hi])
        sl, sh = self.shrink(vl, vh, sigma)
        empty = np.any(sl > sh, axis=1)
        sl, sh = np.minimum(sl, sh), np.maximum(sl, sh)
        blo = [x[box].copy() for x in lo]
        bhi = [x[box].copy() for x in hi]
        for j, (a, i) in enumerate(self.vars):
            blo[a][:, i], bhi[a][:, i] = sl[:, j], sh[:, j]
        enc = self.cm.enclose(blo + [sigma], bhi + [sigma])
        b, sc = centred_bounds(enc, wt, quantities, vertex_dims)
        for q in quantities:
            val = np.where(empty, -np.inf, b[q])
            res = np.full(n, -np.inf)
            np.maximum.at(res, box, val)
            # the H_sigma cover the box, so some branch is non-empty; if rounding made them all
            # look empty, the box keeps the bound inf (no claim)
            out[q][rows] = np.where(res[rows] > -np.inf, res[rows], np.inf)
        sc = np.where(empty[:, None], 0.0, sc)
        np.maximum.at(score, box, sc)
        return out, score, crossing


def _affine_range(alpha: np.ndarray, beta: np.ndarray, vl: np.ndarray, vh: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``beta + alpha @ v`` over the boxes ``[vl, vh]`` (``(n, m)``), widened outward."""
    pos, neg = alpha.T.clip(min=0), alpha.T.clip(max=0)
    lo = beta[None] + vl @ pos + vh @ neg
    hi = beta[None] + vh @ pos + vl @ neg
    mag = np.abs(beta)[None] + np.maximum(np.abs(vl), np.abs(vh)) @ np.abs(alpha).T
    marg = PROPAGATION_MARGIN * mag + np.finfo(float).tiny
    return lo - marg, hi + marg
