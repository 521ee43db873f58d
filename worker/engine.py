"""The service's generation loop, driven by events, and its recovery (docs/DEPLOY.md).

No step waits for another: ``start`` writes generation 0 and queues its evaluation messages;
each message evaluates a few designs, recording each result once, and the evaluation that
records a generation's last result ``finalize``s it: the Run records the generation, the
next generation's designs and messages are written in one atomic step. The Run's state lives
in Redis, so any process continues any job, and a re-delivered or duplicated step finds its
work done and does nothing.

Messages wait in the store until they get a turn at the broker (``release``): owners with
waiting work take turns, then their jobs, and only a few messages per worker process are
handed out at a time, so one owner's many jobs do not starve another's one. Each handed-out
message has a lease (job, generation, indices, the worker process running it, since when,
how many starts). The watchdog (worker.watchdog.sweep) sends a message again when its worker's
heartbeat has expired, or when it ran or waited much longer than the job's own evaluations
take; a message started ``max_attempts`` times without finishing (its worker died each time,
or its evaluation raised) fails its job with the reason. The functions take a ``Dispatch``
so that Celery stays in worker/tasks.py.
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import asdict
from typing import Any, Protocol

import numpy as np
import redis

from core.problem import Problem
from core.run import EvalRecord, Run, best_evaluation, evaluate_design, result_dict
from core.spec import ProblemSpec
from core.workspace import Placement, Workspace
from worker import counts, metrics
from worker.jobs import job_kind, job_settings, stored_workspace, uploaded_file
from worker.settings import Settings as ServiceSettings
from worker.states import FINAL
from worker.store import JobStore

log = logging.getLogger("crdesign.engine")

# (message id, job, generation, indices): one broker message
Message = tuple[str, str, int, list[int]]


class Dispatch(Protocol):
    def send(self, messages: list[Message]) -> None: ...

    def start(self, jid: str) -> None: ...


_PROBLEMS: OrderedDict[str, Problem] = OrderedDict()
_CACHE_SIZE = 8


def job_placement(spec: dict[str, Any]) -> Placement:
    """The placement of a job's workspace file, which the result records for an export."""
    return ProblemSpec.model_validate(spec["problem"]).workspace.placement()


def job_problem(store: JobStore, jid: str, spec: dict[str, Any]) -> Problem:
    """The job's Problem, built once per process (its samples are cached by core too)."""
    if jid in _PROBLEMS:
        _PROBLEMS.move_to_end(jid)
        return _PROBLEMS[jid]

    def resolver(
        wid: str, pitch: float, placement: Placement
    ) -> tuple[Workspace, np.ndarray | None]:
        # the API stored the block with the upload's placement filled in
        return stored_workspace(store, wid, pitch, placement)

    problem = ProblemSpec.model_validate(spec["problem"]).to_problem(
        resolver=resolver, allow_paths=False, files=lambda wid: uploaded_file(store, wid)
    )
    _PROBLEMS[jid] = problem
    while len(_PROBLEMS) > _CACHE_SIZE:
        _PROBLEMS.popitem(last=False)
    return problem


def chunks(indices: list[int], workers: int) -> list[list[int]]:
    """Split indices, in order, into about four chunks per worker process.

    Each message costs a few ms of broker round trips, so a message carries several designs;
    smaller messages at the end of a generation (guided sizes) measured worse. Results stay
    keyed and recorded per (job, generation, index): a message sent again redoes only what
    is missing.
    """
    size = max(1, math.ceil(len(indices) / (4 * max(1, workers))))
    return [indices[k : k + size] for k in range(0, len(indices), size)]


def pool_size(store: JobStore) -> int:
    """Worker processes with a live heartbeat (at least 1)."""
    return max(1, sum(int(w.get("concurrency", 1)) for w in store.live_workers().values()))


def _messages(store: JobStore, g: int, indices: list[int]) -> list[tuple[int, list[int]]]:
    return [(g, part) for part in chunks(indices, pool_size(store))]


def release(store: JobStore, dispatch: Dispatch, settings: ServiceSettings) -> None:
    """Hand waiting messages to the broker, fairly, up to a few per worker process."""
    messages = store.release(settings.dispatch_slack * pool_size(store))
    if messages:
        send(store, dispatch, messages)


def send(store: JobStore, dispatch: Dispatch, messages: list[Message]) -> None:
    """Hand leased messages to the broker. If it refuses (a full Redis), those not yet taken
    are marked unsent, for the watchdog's next pass to send again, and the error goes on."""
    try:
        dispatch.send(messages)
    except Exception:
        try:
            store.mark_unsent([m[0] for m in messages])
        except redis.RedisError:
            pass  # Redis is down too: the stall limit sends them again
        raise


# the Run of each job as this process last recorded it: the job's next record here takes
# over its optimiser (Run.from_state's live), which a rebuild from the saved state replays
# from the seed for a library optimiser, and its evaluations, which the store would send and
# parse whole; a process that did not record the generation before (another one did, or it
# restarted) reads and replays only what its Run lacks, or everything
_RUNS: OrderedDict[str, Run] = OrderedDict()


def _load(store: JobStore, jid: str) -> tuple[dict[str, Any], Problem, Run] | None:
    job = store.job(jid)
    if job is None:
        return None
    problem = job_problem(store, jid, job["spec"])
    kept = _RUNS.get(jid)
    state = store.load_run(jid, since=0 if kept is None else kept.generation)
    if kept is not None and state is not None and kept.generation > len(state["history"]):
        kept, state = None, store.load_run(jid)  # the store lost its last writes
    if state is None:
        run = Run(problem, job_settings(job["spec"]))
    else:
        run = Run.from_state(problem, state, live=None if kept is None else kept.optimizer)
        if kept is not None:
            run.evaluations[:0] = kept.evaluations
    return job, problem, run


def _keep(jid: str, run: Run | None) -> None:
    """Keep run for job jid's next generation (None: the job needs none)."""
    _RUNS.pop(jid, None)
    if run is not None:
        _RUNS[jid] = run
        while len(_RUNS) > _CACHE_SIZE:
            _RUNS.popitem(last=False)


def _fail(store: JobStore, jid: str, error: str) -> None:
    log.error("job %s failed: %s", jid, error, extra={"job_id": jid})
    if store.transition(
        jid, [("state", {"state": "failed", "error": error})], state="failed", error=error
    ):
        ended(store, jid, "failed")


def ended(store: JobStore, jid: str, state: str) -> None:
    """After job jid ended in state: its end line (state, best objective, evaluations,
    seconds since it started), its run time in the metrics, and the range job it is a count
    of, if any, brought up to date."""
    ran = metrics.job_ended(store, jid, state)
    job = store.job(jid) or {}
    best = job.get("best") or {}
    log.info(
        "job ended",
        extra={
            "job_id": jid,
            "owner": job.get("owner"),
            "state": state,
            "best_objective": best.get("objective"),
            "evaluations": job.get("evaluations_done"),
            "generations": job.get("generation"),
            "seconds": None if ran is None else round(ran, 3),
        },
    )
    parent = (job.get("info") or {}).get("parent")
    if parent:
        counts.settle(store, parent)


def _from_the_store(exc: BaseException) -> bool:
    """Whether exc is Redis's, raised by redis-py or wrapped by the broker's client (kombu's
    OperationalError, e.g. a full Redis refusing a message): not the job's fault, so its
    message is delivered again instead of the job failing."""
    from kombu.exceptions import OperationalError

    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, (redis.RedisError, OperationalError)):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def start(store: JobStore, jid: str, dispatch: Dispatch, settings: ServiceSettings) -> None:
    """Write generation 0 and queue its evaluations (a no-op once the job has started)."""
    job = store.job(jid)
    if job is None or job["state"] != "queued":
        return
    try:
        problem = job_problem(store, jid, job["spec"])
        run = _first_run(store, jid, job, problem)
        X = run.ask()
    except ValueError as exc:  # the API validates jobs; this catches what it could not see
        _fail(store, jid, _describe(exc))
        return
    t = time.time()
    now = repr(t)
    g = run.generation  # 0, or where the run it resumes stopped
    if store.commit(
        jid,
        job["owner"],
        ("state", "queued"),
        populations={g: X},
        run=run.to_state(evaluations=False),
        fields={
            "state": "running",
            "generation": g,
            "generation_started": now,
            "progress_at": now,
            "started_at": now,
            "evaluations_done": len(run.evaluations),
        },
        # a resumed run's earlier generations first, so that its stream shows the whole run
        events=[
            *(("generation", asdict(h)) for h in run.history),
            ("state", {"state": "running", "generation": g}),
        ],
        messages=_messages(store, g, list(range(len(X)))),
    ):
        waited = metrics.job_started(store, job, t)
        s = job["spec"]
        log.info(
            "job started",
            extra={
                "job_id": jid,
                "owner": job["owner"],
                "state": "running",
                "queued_seconds": round(waited, 3),
                "algorithm": s.get("algorithm"),
                "population": s.get("population"),
                "generations": s.get("generations"),
            },
        )
        release(store, dispatch, settings)


def _first_run(store: JobStore, jid: str, job: dict[str, Any], problem: Problem) -> Run:
    """A new job's Run: a fresh one, or, for a resume (info resumed_from), the saved run it
    continues with this job's generations, its earlier evaluations recorded as this job's.
    ValueError if that saved run has expired."""
    settings = job_settings(job["spec"])
    source = job["info"].get("resumed_from")
    if not source:
        return Run(problem, settings)
    saved = store.saved_run(source)
    if saved is None:
        raise ValueError(f"the saved state of job {source}, which this job resumes, has expired")
    run = Run.from_state(problem, saved)
    run.settings.generations = settings.generations
    store.seed_results(jid, saved["evaluations"])
    return run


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


def evaluate(
    store: JobStore, jid: str, g: int, i: int, dispatch: Dispatch, settings: ServiceSettings
) -> tuple[bool, bool]:
    """Evaluate design i of generation g, one that store.take found still to do, and record
    it once; finalise the generation if it was the last.

    Returns (whether this call stored the result: a duplicate delivery stores nothing,
    whether the job still runs: once it has ended, the rest of its message is left undone).
    Nothing is asked of the store before the evaluation: take checked the message's designs,
    and each record says whether the job has ended since (a round trip per design less).
    """
    spec = _cached(_SPECS, jid, lambda: store.spec(jid))
    X = _cached(_POPULATIONS, (jid, g), lambda: store.population(jid, g))
    if spec is None or X is None or i >= len(X):
        return False, False
    problem = job_problem(store, jid, spec)
    rec = evaluate_design(problem, g, i, X[i], job_settings(spec).mode)
    bucket = f"{metrics.EVAL}:le:{metrics.bound(rec.seconds, metrics.EVAL_BUCKETS)}"
    stored, count = store.record_result(jid, g, i, asdict(rec), bucket)
    if count == 0:  # the job has ended: nothing was recorded
        return False, False
    if count >= len(X):
        finalize(store, jid, g, dispatch, settings)
    return stored, True


def run_message(
    store: JobStore,
    mid: str,
    jid: str,
    g: int,
    indices: list[int],
    dispatch: Dispatch,
    holder: dict[str, Any],
    settings: ServiceSettings,
    timeouts: tuple[type[BaseException], ...] = (),
) -> int:
    """Run one evaluation message under its lease; returns how many results it stored.

    holder names the worker process (worker, instance, pid). Redis errors propagate (the
    message is delivered again); any other error of an evaluation counts as a failed
    attempt: the rest of the message is sent again, or after max_attempts the job fails
    with the error. timeouts are the exception types that mean the time limit was hit.
    """
    kind, todo, lease = store.take(mid, jid, g, indices, holder, settings.max_attempts)
    if kind == "poison":
        n = lease["attempts"]
        _fail(
            store,
            jid,
            f"generation {g}, design {todo[0]}: the worker process evaluating it "
            f"was lost in each of {n} attempts (the last on {lease.get('worker')}); it is not "
            "tried again",
        )
    if kind != "run":
        release(store, dispatch, settings)
        return 0
    stored = 0
    for k, i in enumerate(todo):
        try:
            done, running = evaluate(store, jid, g, i, dispatch, settings)
            stored += done
            if not running:
                break
        except redis.RedisError:
            raise
        except Exception as exc:
            if _from_the_store(exc):
                raise
            if isinstance(exc, timeouts):
                what = f"exceeded the time limit of {settings.eval_time_limit:g} s per message"
            else:
                what = _describe(exc)
            error = f"generation {g}, design {i}: {what}"
            log.exception("job %s %s (attempt %d)", jid, error, lease["attempts"])
            if lease["attempts"] >= settings.max_attempts:
                _fail(store, jid, f"{error} (in each of {lease['attempts']} attempts)")
            else:
                store.requeue_lease(mid, lease, error)
                send(store, dispatch, [(mid, jid, g, todo[k:])])
            return stored
    store.drop_lease(mid)
    release(store, dispatch, settings)
    return stored


# A finalise takes tens of ms; a process killed while holding the job's finalise lock blocks
# the job's next generation until the lock expires, so the lock lives seconds, not minutes
# (a second finalise of the same generation is refused by the commit's generation check).
FINALIZE_LOCK_TTL = 10.0


def finalize(
    store: JobStore,
    jid: str,
    g: int,
    dispatch: Dispatch,
    settings: ServiceSettings,
    wait: float = 2.0,
) -> bool:
    """Record generation g and queue g + 1 (or finish); whether this call did. Safe to call
    any number of times; waits up to `wait` s while another process holds the job's lock."""
    token = store.lock(f"finalize:{jid}", ttl=FINALIZE_LOCK_TTL)
    deadline = time.monotonic() + wait
    while token is None and time.monotonic() < deadline:
        time.sleep(0.1)
        token = store.lock(f"finalize:{jid}", ttl=FINALIZE_LOCK_TTL)
    if token is None:
        return False  # another process is finalising this job
    succeeded = False
    try:
        loaded = _load(store, jid)
        if loaded is None:
            return False
        job, problem, run = loaded
        if run.generation != g or job["state"] in FINAL:
            return False  # already recorded
        X = store.population(jid, g)
        results = store.results(jid, g)
        if X is None or len(results) < len(X):
            return False
        started = job["generation_started"]
        records = [EvalRecord(**results[i]) for i in range(len(X))]
        took = time.time() - started
        run.record(X, records, took)
        run.wall_seconds += took  # as run_local counts it: the generations' wall time
        h = run.history[-1]
        best = run.best_so_far()
        best_d = (
            None
            if best is None
            else {
                "x": best.x,
                "objective": best.objective,
                "reachability": best.reachability,
                "lengths": dict(zip(problem.robot.names, best.x, strict=True)),
            }
        )
        if run.done:
            _keep(jid, None)
            store.save_run(jid, run.to_state())  # for a run longer (POST .../resume)
            if store.transition(
                jid,
                [("generation", asdict(h)), ("state", {"state": "succeeded"})],
                # the sensitivity table and fingerprint follow (report_extras), unlocked
                result=result_dict(
                    run, best_evaluation(run), job_placement(job["spec"]), with_sensitivity=False
                ),
                history=run.to_state()["history"],
                generation=run.generation,
                best=best_d or {},
                state="succeeded",
            ):
                ended(store, jid, "succeeded")
                succeeded = True
            return True
        X_next = run.ask()
        now = repr(time.time())
        committed = store.commit(
            jid,
            job["owner"],
            ("generation", str(g)),
            populations={run.generation: X_next},
            run=run.to_state(evaluations=False),
            fields={
                "generation": run.generation,
                "best": best_d or {},
                "generation_started": now,
                "progress_at": now,
            },
            events=[("generation", asdict(h))],
            messages=_messages(store, run.generation, list(range(len(X_next)))),
            done=g,
        )
        _keep(jid, run if committed else None)
        if committed:
            release(store, dispatch, settings)
        return True
    except redis.RedisError:
        raise  # not the job's fault: the watchdog finishes the generation later
    except Exception as exc:  # a bug or bad data must fail the job, not loop forever
        if _from_the_store(exc):
            raise
        log.exception("job %s: generation %d could not be recorded", jid, g)
        _fail(store, jid, _describe(exc))
        return True
    finally:
        store.unlock(f"finalize:{jid}", token)
        if succeeded:
            report_extras(store, jid)


def report_extras(store: JobStore, jid: str) -> bool:
    """Add to a job's stored result (succeeded, or a cancelled run's best so far) what the
    in-process report has beside it: the best design's sensitivity table and the evaluator's
    fingerprint (2 n_free + 7 more evaluations, run after the finalise lock is released so
    that nothing waits for them).
    Whether they were added; a failure is logged and leaves the result as it was (the job has
    succeeded: its report then says the table and fingerprint were not recorded)."""
    from core.handoff.sensitivity import sensitivity
    from core.run.study import fingerprint

    try:
        job, result = store.job(jid), store.result(jid)
        best = None if result is None else result.get("best")
        if job is None or result is None or best is None:
            return False
        problem = job_problem(store, jid, job["spec"])
        mode = result["settings"]["mode"]
        extras = {
            "fingerprint": fingerprint(problem, mode),
            "sensitivity": sensitivity(problem, best["x"], mode),
        }
        return store.amend_result(jid, extras)
    except Exception:  # the job stays succeeded with the result it has
        log.exception("job %s: the sensitivity table and fingerprint were not added", jid)
        return False


def settle_cancelled(store: JobStore, jid: str) -> bool:
    """A cancelled run's best so far, certified as a finished run's best is (the same
    result, of the design evaluated afresh, with its sensitivity table and fingerprint),
    and its whole state saved for a resume; then the run state and per-generation records
    it was made from are deleted. Whether this call did it (once per job: a second call, or
    one for a job cancelled before it started, finds nothing to do)."""
    token = store.lock(f"settle:{jid}", ttl=120.0)
    if token is None:
        return False  # another process is at it
    try:
        job = store.job(jid)
        if job is None or job["state"] != "cancelled":
            return False
        if job_kind(job["spec"], job["info"]) != "run":
            return False
        state = store.load_run(jid)
        if state is None:
            return False  # settled already, or cancelled before it started
        if not state["history"]:  # cancelled during its first generation: no best so far
            store.settle_cancelled(jid, None, None)
            return True
        run = Run.from_state(job_problem(store, jid, job["spec"]), state)
        placement = job_placement(job["spec"])
        result = result_dict(run, best_evaluation(run), placement, with_sensitivity=False)
        store.settle_cancelled(jid, result, run.to_state())
    finally:
        store.unlock(f"settle:{jid}", token)
    report_extras(store, jid)
    return True
