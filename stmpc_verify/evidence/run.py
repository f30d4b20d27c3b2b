"""One closed-loop example of the evidence suite: run the STMPC from ``x0`` under an
admissible signal and evaluate P1-P5 (docs/evidence.md §1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stmpc_verify.core.design import Design
from stmpc_verify.core.problem import Problem
from stmpc_verify.evidence.properties import PROPERTIES, RunEvidence, check_run
from stmpc_verify.evidence.signals import PiecewiseSignal
from stmpc_verify.runtime.simulate import SimResult, simulate


@dataclass
class Example:
    """A finished example: its inputs, the run and the properties' results."""

    x0: np.ndarray
    signal: PiecewiseSignal
    result: SimResult
    evidence: RunEvidence
    #: The controller's inspection trace of the run (solves, samples; ``simulate(trace=)``).
    trace: list = field(default_factory=list)


def run_example(problem: Problem, design: Design, x0: np.ndarray, signal: PiecewiseSignal,
                *, duration: float | None = None, backend: str | None = None,
                seed: int = 0, properties: tuple[str, ...] = PROPERTIES) -> Example:
    """Simulate the STMPC of ``design`` from ``x0`` under ``signal`` and check P1-P5.

    Parameters
    ----------
    problem : Problem
    design : Design
    x0 : (nx,) array
        Initial state.
    signal : PiecewiseSignal
        Admissible disturbance; ``signal.eta`` is the plant's declared bound (the design is
        re-derived with it, as in :func:`stmpc_verify.runtime.simulate.simulate`).
    duration : float, optional
        Run length (default the scenario's).
    backend : str, optional
        OCP backend (default the scenario's).
    seed : int
        Recorded in the summary (the signal carries the randomness).
    properties : tuple of str
        Which properties to evaluate.

    Returns
    -------
    Example
    """
    trace: list[dict] = []
    res = simulate(problem, design, "stmpc", duration=duration, eta=signal.eta, seed=seed,
                   backend=backend, x0=np.asarray(x0, float), disturbance=signal, trace=trace)
    be = res.summary["backend"]
    ev = check_run(problem, res.design, res, trace, backend=be, properties=properties)
    return Example(np.asarray(x0, float), signal, res, ev, trace)
