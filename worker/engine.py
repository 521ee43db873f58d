"""The service's generation loop, driven by events, on top of core.runner.Run (docs/METHOD.md).

No step waits for another: ``start`` writes generation 0 and dispatches its evaluations;
each ``evaluate`` records one result (idempotently) and the one that records a generation's
last result ``finalize``s it: the Run records the generation, the next generation's designs
are written and dispatched. The Run's state lives in Redis, so any process continues any
job, and a re-delivered or duplicated step finds its work done and does nothing. The
watchdog re-dispatches evaluations of a generation that made no progress for a while and
finishes generations whose finaliser died. The functions take a ``Dispatch`` so that Celery
stays in worker/tasks.py.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from dataclasses import asdict
from typing import Any, Protocol

from core.problem import Problem
from core.report import best_evaluation, result_dict
from core.runner import EvalRecord, Run, evaluate_design
from core.spec import ProblemSpec
from worker.jobs import job_settings
from worker.states import FINAL
from worker.store import JobStore

log = logging.getLogger("crdesign.engine")


class Dispatch(Protocol):
    def evaluations(self, jid: str, g: int, indices: list[int]) -> None: ...

    def start(self, jid: str) -> None: ...


_PROBLEMS: OrderedDict[str, Problem] = OrderedDict()
_CACHE_SIZE = 8


def job_problem(store: JobStore, jid: str, spec: dict[str, Any]) -> Problem:
    """The job's Problem, built once per process (its samples are cached by core too)."""
    if jid in _PROBLEMS:
        _PROBLEMS.move_to_end(jid)
        return _PROBLEMS[jid]

    def resolver(wid: str, pitch: float):
        ws = store.workspace(wid)
        if ws is None:
            raise ValueError(f"workspace {wid} not found")
        return ws

    problem = ProblemSpec.model_validate(spec["problem"]).to_problem(
        resolver=resolver, allow_paths=False
    )
    _PROBLEMS[jid] = problem
    while len(_PROBLEMS) > _CACHE_SIZE:
        _PROBLEMS.popitem(last=False)
    return problem


def _load(store: JobStore, jid: str) -> tuple[dict[str, Any], Problem, Run] | None:
    job = store.job(jid)
    if job is None:
        return None
    problem = job_problem(store, jid, job["spec"])
    state = store.load_run(jid)
    if state is None:
        run = Run(problem, job_settings(job["spec"]))
    else:
        run = Run.from_state(problem, state)
    return job, problem, run


def _fail(store: JobStore, jid: str, exc: Exception) -> None:
    log.exception("job %s failed", jid)
    store.transition(
        jid, [("state", {"state": "failed", "error": str(exc)})], state="failed",
        error=f"{type(exc).__name__}: {exc}",
    )  # fmt: skip


def start(store: JobStore, jid: str, dispatch: Dispatch) -> None:
    """Write generation 0 and dispatch its evaluations (a no-op once the job has started)."""
    job = store.job(jid)
    if job is None or job["state"] in FINAL or store.load_run(jid, evaluations=False):
        return
    try:
        problem = job_problem(store, jid, job["spec"])
        run = Run(problem, job_settings(job["spec"]))
        X = run.ask()
    except ValueError as exc:  # the API validates jobs; this catches what it could not see
        _fail(store, jid, exc)
        return
    # designs before the run state: a run state of generation g implies its designs exist
    store.put_population(jid, 0, X)
    store.save_run(jid, run.to_state(evaluations=False))
    store.update_job(jid, state="running", generation=0, generation_started=repr(time.time()))
    store.touch(jid)
    store.add_event(jid, "state", {"state": "running", "generation": 0})
    dispatch.evaluations(jid, 0, list(range(len(X))))


# a job's spec and a generation's designs never change once written: each worker process
# keeps the ones it is working on instead of reading and parsing them for every task
_SPECS: OrderedDict[str, dict[str, Any]] = OrderedDict()
_POPULATIONS: OrderedDict[tuple[str, int], Any] = OrderedDict()


def _cached(cache: OrderedDict, key: Any, load: Any) -> Any:
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = load()
    if value is not None:
        cache[key] = value
        while len(cache) > 4 * _CACHE_SIZE:
            cache.popitem(last=False)
    return value


def evaluate(store: JobStore, jid: str, g: int, i: int, dispatch: Dispatch) -> bool:
    """Evaluate design i of generation g once; finalise the generation if it was the last.

    Returns whether this call stored the result (a duplicate delivery stores nothing).
    """
    runnable, done, count = store.before_evaluation(jid, g, i)
    if not runnable:
        return False
    spec = _cached(_SPECS, jid, lambda: store.spec(jid))
    X = _cached(_POPULATIONS, (jid, g), lambda: store.population(jid, g))
    if spec is None or X is None or i >= len(X):
        return False
    stored = False
    if not done:
        problem = job_problem(store, jid, spec)
        rec = evaluate_design(problem, g, i, X[i], job_settings(spec).mode)
        stored, count = store.record_result(jid, g, i, asdict(rec))
    if count >= len(X):
        finalize(store, jid, g, dispatch)
    return stored


def finalize(store: JobStore, jid: str, g: int, dispatch: Dispatch) -> None:
    """Record generation g and dispatch g + 1 (or finish). Safe to call any number of times."""
    token = None
    for _ in range(20):  # a sweep may hold the lock for a moment: wait for it briefly
        token = store.lock(f"finalize:{jid}", ttl=120)
        if token is not None:
            break
        time.sleep(0.1)
    if token is None:
        return  # another process is finalising this job
    try:
        loaded = _load(store, jid)
        if loaded is None:
            return
        job, problem, run = loaded
        if run.generation != g or job["state"] in FINAL:
            return  # already recorded
        X = store.population(jid, g)
        results = store.results(jid, g)
        if X is None or len(results) < len(X):
            return
        started = job["generation_started"]
        records = [EvalRecord(**results[i]) for i in range(len(X))]
        run.record(X, records, time.time() - started)
        h = run.history[-1]
        best = run.best_so_far()
        best_d = None if best is None else {
            "x": best.x, "objective": best.objective, "reachability": best.reachability,
            "lengths": dict(zip(problem.robot.names, best.x, strict=True)),
        }  # fmt: skip
        if run.done:
            store.save_run(jid, run.to_state(evaluations=False))
            store.put_result(jid, result_dict(run, best_evaluation(run)))
            store.transition(
                jid, [("generation", asdict(h)), ("state", {"state": "succeeded"})],
                generation=run.generation, best=best_d or {}, state="succeeded",
            )  # fmt: skip
            return
        cancelled = store.cancel_requested(jid)
        X_next = None if cancelled else run.ask()
        if X_next is not None:
            store.put_population(jid, run.generation, X_next)
        store.save_run(jid, run.to_state(evaluations=False))
        store.update_job(
            jid, generation=run.generation, best=best_d or {},
            generation_started=repr(time.time()),
        )  # fmt: skip
        store.touch(jid)
        store.add_event(jid, "generation", asdict(h))
        if X_next is not None:
            dispatch.evaluations(jid, run.generation, list(range(len(X_next))))
    except Exception as exc:  # a bug or bad data must fail the job, not loop forever
        _fail(store, jid, exc)
    finally:
        store.unlock(f"finalize:{jid}", token)


def sweep(store: JobStore, dispatch: Dispatch, stall_seconds: float) -> list[str]:
    """Watchdog pass over active jobs; returns what it did (for logs and tests)."""
    did = []
    now = time.time()
    for jid in store.active_jobs():
        job = store.job(jid)
        if job is None or job["state"] in FINAL:
            continue
        stalled = now - max(store.progress_at(jid), job["created_at"]) > stall_seconds
        state = store.load_run(jid, evaluations=False)
        if state is None:
            if stalled:
                dispatch.start(jid)
                store.touch(jid)
                did.append(f"{jid}: start")
            continue
        g = len(state["history"])
        X = store.population(jid, g)
        if X is None:
            continue
        have = store.results(jid, g).keys()
        missing = [i for i in range(len(X)) if i not in have]
        if not missing:
            finalize(store, jid, g, dispatch)
            did.append(f"{jid}: finalize {g}")
        elif stalled and not store.cancel_requested(jid):
            dispatch.evaluations(jid, g, missing)
            store.touch(jid)
            did.append(f"{jid}: redispatch {g} x{len(missing)}")
    return did
