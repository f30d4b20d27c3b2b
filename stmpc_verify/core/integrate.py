"""Fixed-step RK4 with substeps under zero-order-hold inputs (CasADi), for plant and prediction.

The same discretisation is used for the plant (docs/math.md §8: h = 0.01 s) and for the nominal
prediction that feeds the sampling error, so integrator mismatch never looks like disturbance.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from stmpc_verify.core.callbuf import BufferedCall
from stmpc_verify.core.models import Model


def rk4_step_expr(f: ca.Function, x, u, w, h: float, substeps: int):  # noqa: ANN001,ANN201
    """One ZOH step of length ``h`` with ``substeps`` classical RK4 substeps (symbolic)."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(x, u, w)
        k2 = f(x + dt / 2 * k1, u, w)
        k3 = f(x + dt / 2 * k2, u, w)
        k4 = f(x + dt * k3, u, w)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def rk4_function(model: Model, h: float, substeps: int = 1) -> ca.Function:
    """``F(x, u, w) -> x(t + h)`` by RK4, ``u`` and ``w`` held constant over the step."""
    return _rk4_cached(model, float(h), int(substeps))


@lru_cache(maxsize=64)
def _rk4_cached(model: Model, h: float, substeps: int) -> ca.Function:
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    w = ca.SX.sym("w", model.nw)
    xn = rk4_step_expr(model.f, x, u, w, h, substeps)
    return ca.Function("rk4", [x, u, w], [xn], ["x", "u", "w"], ["x_next"])


def one_vector(f: ca.Function) -> ca.Function:
    """``f`` with its vector inputs stacked into one (``f(x, u, w)`` as ``g([x; u; w])``).

    CasADi's Python binding converts each numpy argument separately (~10 us each); the plant
    step of the closed loop is called once per plant step.

    Parameters
    ----------
    f : casadi.Function
        Vector inputs, first output used.

    Returns
    -------
    casadi.Function
    """
    z = ca.MX.sym("z", sum(f.size1_in(i) for i in range(f.n_in())))
    args, k = [], 0
    for i in range(f.n_in()):
        args.append(z[k:k + f.size1_in(i)])
        k += f.size1_in(i)
    return ca.Function(f"{f.name()}_z", [z], [f(*args)[0] if f.n_out() > 1 else f(*args)])


class HeldSteps:
    """``k`` plant steps in one CasADi call, the input held over all of them.

    The closed loop (:func:`stmpc_verify.runtime.simulate.simulate`) holds an input over several
    plant steps whenever the controller does not need the state in between (a held terminal-law
    input, an open-loop input over its control period). Calling the one-step function ``k``
    times costs ``k`` numpy<->CasADi round trips (~20 us each, far more than the RK4 itself);
    ``F.mapaccum(k)`` evaluates the *same* one-step function ``k`` times inside one call, so
    the states are bitwise those of ``k`` single calls (tests/core/test_integrate.py). The call
    goes through CasADi's low-overhead buffer interface (:class:`stmpc_verify.core.callbuf.
    BufferedCall`: no DM conversion; ~4 us against ~20 us per call).

    Parameters
    ----------
    step : casadi.Function
        ``F(x, u, w) -> x+`` (e.g. :attr:`stmpc_verify.core.problem.Problem.plant_step`).
    """

    def __init__(self, step: ca.Function) -> None:
        self.step = step
        self.nx, self.nu, self.nw = (step.size1_in(i) for i in range(3))
        self._fns: dict[int, ca.Function] = {}
        self._bufs: dict[int, BufferedCall] = {}

    def function(self, k: int) -> ca.Function:
        """``G_k([x; u; w_0; ...; w_{k-1}]) -> [x_1 ... x_k]`` (``nx x k``), built once per k."""
        fn = self._fns.get(k)
        if fn is None:
            nx, nu, nw = self.nx, self.nu, self.nw
            z = ca.MX.sym("z", nx + nu + nw * k)
            acc = self.step.mapaccum(f"{self.step.name()}_acc{k}", k)
            xs = acc(z[:nx], ca.repmat(z[nx:nx + nu], 1, k), ca.reshape(z[nx + nu:], nw, k))
            fn = self._fns[k] = ca.Function(f"{self.step.name()}_held{k}", [z], [xs])
        return fn

    def _buffer(self, k: int) -> BufferedCall:
        hit = self._bufs.get(k)
        if hit is None:
            hit = self._bufs[k] = BufferedCall(self.function(k))
        return hit

    def run(self, x: np.ndarray, u: np.ndarray, W: np.ndarray) -> np.ndarray:
        """States after each of the ``k = len(W)`` steps from ``x`` under ``u``, as ``(k, nx)``.

        Parameters
        ----------
        x : (nx,) ndarray
            State at the start.
        u : (nu,) ndarray
            Input held over the ``k`` steps.
        W : (k, nw) ndarray
            Disturbance of each step (zeros for the nominal model).

        Returns
        -------
        ndarray
            Row ``i`` is the state after step ``i + 1`` (a new array).
        """
        W = np.asarray(W, float).reshape(-1, self.nw)
        z = np.concatenate([np.asarray(x, float).ravel(), np.asarray(u, float).ravel(), W.ravel()])
        return np.ascontiguousarray(self._buffer(W.shape[0])(z)[0].T)  # column i: x_{i+1}
