"""The optuna study of one tune: ask/tell driver over an executor (docs/tune.md §4).

Only this driver talks to the storage ``sqlite:///DIR/study.db``; workers evaluate. A trial is
told only after its certificate is on disk (``DIR/trials/NNNN.json``), so a run interrupted at
any point (Ctrl-C, SIGKILL, a lost worker) loses no finished trial: ``--resume`` reloads the
study, marks the trials that were in flight as failed and re-queues their parameters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stmpc_verify.core.errors import ScenarioError
from stmpc_verify.core.io import atomic_write_json
from stmpc_verify.core.scenario import Scenario
from stmpc_verify.tune.executors import make_executor
from stmpc_verify.tune.space import SearchSpace
from stmpc_verify.tune.trial import evaluate

STUDY_NAME = "stmpc-verify-tune"
DESIGN_OBJECTIVES = (("ocp_solves", "minimize"), ("position_rmse", "minimize"),
                     ("delta_min", "maximize"))
ETA_OBJECTIVES = (("log10_eta_max", "maximize"),)
#: Trial-result keys kept in the storage (the certificate goes to DIR/trials/).
KEPT = ("feasible", "constraint", "objectives", "failed", "failed_at_declared_eta", "error",
        "verdict", "eta_max", "eta_max_closed_form",
        "eta_max_blockers", "delta_min", "summary", "stage_times", "seconds")

ProgressFn = Callable[[dict[str, Any]], None]


class InternalTrialError(RuntimeError):
    """A worker raised an unexpected exception (a bug, exit status 3)."""


@dataclass
class TuneRun:
    """What a finished (or interrupted) run leaves: the study and its context."""

    study: Any
    space: SearchSpace
    mode: str
    out: Path
    seed: int
    executor: str
    workers: int
    new_trials: int
    wall_seconds: float
    notes: list[str] = field(default_factory=list)


def objectives_of(mode: str) -> tuple[tuple[str, str], ...]:
    return ETA_OBJECTIVES if mode == "maximise-eta" else DESIGN_OBJECTIVES


def _sampler(kind: str, seed: int, budget: int) -> Any:
    import optuna

    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed,
                                             population_size=max(4, min(50, budget // 2)))
    # constraints: Trial.set_constraint (optuna >= 5; the samplers read trial.constraints)
    return optuna.samplers.TPESampler(seed=seed,
                                      n_startup_trials=max(3, min(10, budget // 3)))


def _box_base(scenario: Scenario) -> list[float] | None:
    lp = scenario.lipschitz
    if lp.operating_set != "reference-box":
        return None
    if lp.box_halfwidth is not None:
        return list(lp.box_halfwidth)
    from stmpc_verify.core.problem import build
    from stmpc_verify.offline.lipschitz.sets import (
        DEFAULT_HALFWIDTH_FLOOR,
        DEFAULT_HALFWIDTH_GROWTH,
    )

    pb = build(scenario)
    e0 = pb.error(pb.x0, 0.0)
    return np.maximum(DEFAULT_HALFWIDTH_GROWTH * np.abs(e0), DEFAULT_HALFWIDTH_FLOOR).tolist()


def make_space(scenario: Scenario) -> SearchSpace:
    """The search space of ``scenario`` with the bound forms certify offers now."""
    from stmpc_verify.core.bounds import BOUND_FORMS

    spec_box = scenario.tune is not None and scenario.tune.lipschitz_box_scale is not None
    return SearchSpace(scenario, tuple(BOUND_FORMS),
                       box_base=_box_base(scenario) if spec_box else None)


def open_study(scenario: Scenario, out: Path, *, mode: str, seed: int, budget: int,
               resume: bool, sampler: str) -> Any:
    """Create (or with ``resume`` reload) the study in ``out/study.db``.

    Raises
    ------
    ScenarioError
        ``--resume`` without a study, a study of another scenario or mode, or an existing
        study without ``--resume``.
    """
    import optuna

    db = out / "study.db"
    if resume and not db.exists():
        raise ScenarioError("--resume", f"no study to resume in {db}")
    if not resume and db.exists():
        raise ScenarioError("--out", f"{db} exists: pass --resume to continue it, or "
                            "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    # each resume draws from its own stream: SeedSequence(seed, finished trials)
    n_prev = 0
    if resume:
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
        n_prev = len(study.trials)
        attrs = study.user_attrs
        if attrs.get("scenario_sha256") != scenario.sha256() or attrs.get("mode") != mode:
            raise ScenarioError("--resume", f"{db} holds a study of another scenario or mode "
                                f"({attrs.get('scenario_name')!r}, {attrs.get('mode')!r})")
    sampler_seed = int(np.random.SeedSequence([seed, n_prev]).generate_state(1)[0])
    study = optuna.create_study(
        study_name=STUDY_NAME, storage=storage, load_if_exists=resume,
        directions=[d for _k, d in objectives_of(mode)],
        sampler=_sampler(sampler, sampler_seed, budget))
    if not resume:
        study.set_user_attr("scenario_sha256", scenario.sha256())
        study.set_user_attr("scenario_name", scenario.name)
        study.set_user_attr("mode", mode)
        study.set_user_attr("seed", seed)
    seeds = dict(study.user_attrs.get("sampler_seeds", {}))
    seeds[str(n_prev)] = sampler_seed
    study.set_user_attr("sampler_seeds", seeds)
    return study


def _requeue_unfinished(study: Any) -> list[int]:
    """Trials left RUNNING by an interrupted driver: marked failed, parameters re-queued."""
    from optuna.trial import TrialState

    lost = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for t in lost:
        study.tell(t.number, state=TrialState.FAIL)
        keep = {k: v for k, v in t.user_attrs.items() if k == "start"}
        study.enqueue_trial(dict(t.params), user_attrs={**keep, "requeued_from": t.number})
    return [t.number for t in lost]


def run_tune(scenario: Scenario, out: Path, *, budget: int, jobs: int = 1,
             dask_scheduler: str | None = None, resume: bool = False,
             maximise_eta: bool = False, seed: int = 0,
             enqueue: list[dict[str, Any]] | None = None,
             progress: ProgressFn | None = None) -> TuneRun:
    """Run (or continue) the study until ``budget`` trials have finished in total.

    Parameters
    ----------
    scenario : Scenario
        The user's scenario; its ``[tune]`` table is the search space.
    out : Path
        Output folder (``study.db``, ``trials/``).
    budget : int
        Finished trials wanted in total (a resumed run counts the earlier ones).
    jobs : int
        Local worker processes (1: in this process).
    dask_scheduler : str, optional
        Address of an existing ``dask.distributed`` scheduler (overrides ``jobs``).
    resume, maximise_eta, seed
        See ``stmpc-verify tune --help``.
    enqueue : list of dict, optional
        Parameter points evaluated first (after the user's own design).
    progress : callable, optional
        Called with a dict after every finished trial.

    Returns
    -------
    TuneRun
        The study (every finished trial in its storage), the space and the run's context.

    Raises
    ------
    ScenarioError
        Bad input (budget, scheduler address, search space, storage).
    InternalTrialError
        A worker raised an unexpected exception.
    """
    from optuna.trial import TrialState

    if budget < 1:
        raise ScenarioError("--budget", f"must be >= 1, got {budget}")
    if jobs < 1:
        raise ScenarioError("--jobs", f"must be >= 1, got {jobs}")
    mode = "maximise-eta" if maximise_eta else "design"
    space = make_space(scenario)
    spec = space.spec
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise ScenarioError("tune", "needs optuna: pip install 'stmpc-verify[tune]'") from None
    executor = make_executor(jobs, dask_scheduler)  # an unreachable scheduler fails here
    t0 = time.perf_counter()
    notes: list[str] = []
    try:
        study = open_study(scenario, out, mode=mode, seed=seed, budget=budget, resume=resume,
                           sampler=spec.sampler)
        if resume:
            lost = _requeue_unfinished(study)
            if lost:
                notes.append(f"resumed: trials {lost} were in flight, re-queued")
        else:
            start = space.start()
            if start is None:
                notes.append("the scenario's own design lies outside the search space")
            else:
                study.enqueue_trial(space.distributions_params(start),
                                    user_attrs={"start": True})
        for p in enqueue or []:
            study.enqueue_trial(space.distributions_params(p))
        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        remaining = max(0, budget - done)
        base = scenario.to_data()
        keys = [k for k, _d in objectives_of(mode)]
        (out / "trials").mkdir(exist_ok=True)
        in_flight: dict[Any, tuple[Any, float]] = {}
        submitted = new = 0
        while submitted < remaining or in_flight:
            while len(in_flight) < executor.workers and submitted < remaining:
                trial = study.ask()
                params = space.suggest(trial)
                trial.set_user_attr("params", params)
                fut = executor.submit(evaluate, base, space.updates(params), mode)
                in_flight[fut] = (trial, time.perf_counter())
                submitted += 1
            finished, _pending = executor.wait_one(list(in_flight))
            for fut in finished:
                trial, t_sub = in_flight.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:
                    study.tell(trial, state=TrialState.FAIL)
                    raise InternalTrialError(f"trial {trial.number}: {exc!r}") from exc
                cert = res.pop("certificate", None)
                if cert is not None:
                    atomic_write_json(out / "trials" / f"{trial.number:04d}.json", cert)
                scen = res.pop("scenario", None)
                if scen is not None:
                    atomic_write_json(out / "trials" / f"{trial.number:04d}-scenario.json",
                                      scen)
                trial.set_user_attr("result", {k: res.get(k) for k in KEPT})
                trial.set_user_attr("constraint", float(res["constraint"]))
                trial.set_constraint("required_checks", float(res["constraint"]))
                trial.set_user_attr("wall", time.perf_counter() - t_sub)
                study.tell(trial, [float(res["objectives"][k]) for k in keys])
                new += 1
                if progress is not None:
                    progress(_progress_data(study, budget, keys, mode, t0, new, remaining))
    except BaseException:  # Ctrl-C, bad storage, a worker's bug: stop the workers, re-raise
        executor.close(cancel=True)
        raise
    executor.close()
    return TuneRun(study=study, space=space, mode=mode, out=out, seed=seed,
                   executor=executor.name, workers=executor.workers, new_trials=new,
                   wall_seconds=time.perf_counter() - t0, notes=notes)


def _progress_data(study: Any, budget: int, keys: list[str], mode: str, t0: float, new: int,
                   remaining: int) -> dict[str, Any]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    feas = [t for t in trials if t.user_attrs.get("result", {}).get("feasible")]
    best = None
    if feas:
        if mode == "maximise-eta":
            b = max(feas, key=lambda t: t.values[0])
            best = f"eta_max {10 ** b.values[0]:.3g}"
        else:
            b = min(feas, key=lambda t: (t.values[0], t.values[1]))
            best = f"{int(b.values[0])} solves, rmse {b.values[1]:.3g}"
    el = time.perf_counter() - t0
    eta = el / new * (remaining - new) if new else math.nan
    return {"done": len(trials), "budget": budget, "feasible": len(feas), "best": best,
            "elapsed": el, "eta_seconds": eta}
