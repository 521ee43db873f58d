"""Jobs: submit, poll, cancel, resume, fetch the result (their events: api/routes/events.py)."""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from typing import Annotated, Any

import numpy as np
import pydantic
import redis
from fastapi import APIRouter, Header, HTTPException, Response, status
from fastapi.concurrency import run_in_threadpool

from api import results
from api.builds import BuildPool
from api.deps import (
    BuildsDep,
    JobId,
    Owner,
    SettingsDep,
    StoreDep,
    is_id,
    over_quota,
)
from api.schemas import CountPublic, JobCreate, JobPublic, JobsPublic, ResumeCreate
from core.spec import ProblemSpec
from core.workspace import Placement, Workspace
from worker import counts, jobs, logs, metrics
from worker.errors import BudgetExceeded, QuotaExceeded, WorkspaceGone
from worker.settings import Settings
from worker.store import JobStore

log = logging.getLogger("crdesign.api")
router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "No such job of the caller's"}}


def _owned(store: JobStore, owner: str, job_id: str) -> dict[str, Any]:
    job = store.owned_job(owner, job_id) if is_id(job_id) else None
    logs.note(job_id=job and job["id"])
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "job not found")
    return job


INFO_ONLY = ("children", "name")  # a range job's info that is no field of JobPublic


def _public(
    job: dict[str, Any],
    history: list[dict[str, Any]] | None = None,
    store: JobStore | None = None,
) -> JobPublic:
    """What clients see of a job; a range job's counts (and its progress, summed over
    them) are read from its children in the store."""
    spec = job["spec"]
    info = {k: v for k, v in job["info"].items() if k not in INFO_ONLY}
    kind = jobs.job_kind(spec, job["info"])
    run = {k: spec[k] for k in jobs.RUN_FIELDS}
    progress = {k: job[k] for k in ("generation", "evaluations_done", "evaluations_total")}
    if kind == "front":
        run["algorithm"] = jobs.FRONT_ALGORITHM
    per_count = None
    if kind == "counts" and store is not None:
        per_count = [_count(store, n, cid) for n, cid in sorted(counts.children(job).items())]
        progress = {k: sum(getattr(c, k) for c in per_count) for k in progress}
        run["generations"] = sum(c.generations for c in per_count)
    return JobPublic(
        id=job["id"],
        state=job["state"],
        **run,
        **info,
        created_at=datetime.fromtimestamp(job["created_at"], UTC),
        updated_at=datetime.fromtimestamp(job["updated_at"], UTC),
        **progress,
        best=job["best"] or None,  # {} until a feasible design turns up
        history=history or [],
        error=job["error"],
        front_size=job.get("front_size"),
        counts=per_count,
    )


def _count(store: JobStore, joints: int, cid: str) -> CountPublic:
    child = store.job(cid)
    if child is None:  # expired before its parent
        return CountPublic(
            joints=joints,
            id=cid,
            state=None,
            generation=0,
            generations=0,
            evaluations_done=0,
            evaluations_total=0,
        )
    return CountPublic(
        joints=joints,
        id=cid,
        state=child["state"],
        generation=child["generation"],
        generations=child["spec"]["generations"],
        evaluations_done=child["evaluations_done"],
        evaluations_total=child["evaluations_total"],
        best=child["best"] or None,
    )


def _unprocessable(message: str) -> HTTPException:
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, message)


async def _validated(
    spec: JobCreate, owner: str, store: JobStore, settings: Settings, builds: BuildPool
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the spec with its effective run settings, the job's info for clients), once
    everything a worker would refuse has been refused, before anything is created. The
    workspace is built in a build process (time and memory limits), not here."""
    block = spec.problem.workspace
    if block.id is not None:
        uploaded = await run_in_threadpool(store.workspace_summary, owner, block.id)
    else:
        uploaded = None
    if uploaded is not None:
        # stored with the job: the upload's placement and pitch for the fields left out
        try:
            block = jobs.with_upload_placement(block, uploaded)
        except pydantic.ValidationError as exc:
            raise _unprocessable(str(exc)) from exc
        problem = spec.problem.model_copy(update={"workspace": block})
        spec = spec.model_copy(update={"problem": problem})
    given = spec.model_dump(mode="json", exclude={"problem"})
    try:
        run, info = await builds.run(owner, _prepare, spec.problem, given, owner, settings)
    except ValueError as exc:
        raise _unprocessable(str(exc)) from exc
    return {**spec.model_dump(mode="json"), **run}, info


def _prepare(
    problem: ProblemSpec, given: dict[str, Any], owner: str, settings: Settings
) -> tuple[dict[str, Any], dict[str, Any]]:
    """jobs.prepare in a build process, reading the owner's uploads from the store itself."""
    store = JobStore.from_url(settings.redis_url, retention=settings.retention_seconds)

    def owned_workspace(
        wid: str, pitch: float, placement: Placement
    ) -> tuple[Workspace, np.ndarray | None]:
        return jobs.stored_workspace(
            store, wid, pitch, placement, owner=owner, max_targets=settings.max_targets
        )

    try:
        return jobs.prepare(
            problem,
            given,
            owned_workspace,
            settings,
            files=lambda wid: jobs.uploaded_file(store, wid, owner),
        )
    finally:
        store.r.close()


def _cause(exc: BaseException, kind: type[BaseException]) -> BaseException | None:
    """The exception of that kind in exc's chain of causes (the broker's client wraps
    Redis's errors in its own), or None."""
    seen: BaseException | None = exc
    while seen is not None and not isinstance(seen, kind):
        seen = seen.__cause__ or seen.__context__
    return seen


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    responses={
        409: {"description": "The Idempotency-Key names a job that has expired"},
        429: {
            "description": "The caller has as many queued or running jobs as allowed, or "
            "they use its compute budget"
        },
        503: {"description": "The job store is full or unreachable; nothing was created"},
    },
)
async def create_job(
    spec: JobCreate,
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    builds: BuildsDep,
    response: Response,
    idempotency_key: Annotated[
        str | None,
        Header(max_length=200, description="Retries with the same key return the same job."),
    ] = None,
) -> JobPublic:
    """Queue a job. Nothing is created unless the whole spec is valid (422 otherwise).

    A problem whose robot.joints is a joint-count range makes a range job: one ordinary job
    per count (its `counts`), each taking one of the owner's job slots (the range job none),
    and the per-count summary as the range job's result once they have all ended."""
    if spec.counts is not None:
        parent = await _create_range(spec, owner, store, settings, builds, idempotency_key)
        response.headers["Location"] = f"/v1/jobs/{parent['id']}"
        return _public(parent, store=store)
    # awaited on the event loop: the build; in a thread, only the short writes that follow
    spec_json, info = await _validated(spec, owner, store, settings, builds)
    job = await run_in_threadpool(_create, spec_json, info, owner, store, settings, idempotency_key)
    response.headers["Location"] = f"/v1/jobs/{job['id']}"
    return _public(job)


async def _create_range(
    spec: JobCreate,
    owner: str,
    store: JobStore,
    settings: Settings,
    builds: BuildPool,
    idempotency_key: str | None,
) -> dict[str, Any]:
    """A range job and its children, one per joint count, each validated and built as any
    job is before anything is created; all or nothing."""
    per_count = spec.counts or {}
    validated = {}
    for n, problem in per_count.items():
        one = spec.model_copy(update={"problem": problem})
        try:
            validated[n] = await _validated(one, owner, store, settings, builds)
        except HTTPException as exc:
            if exc.status_code == status.HTTP_422_UNPROCESSABLE_CONTENT:
                exc.detail = f"with {n} joints: {exc.detail}"
            raise
    return await run_in_threadpool(
        _create_children, spec, validated, owner, store, settings, idempotency_key
    )


def _create_children(
    spec: JobCreate,
    validated: dict[int, tuple[dict[str, Any], dict[str, Any]]],
    owner: str,
    store: JobStore,
    settings: Settings,
    idempotency_key: str | None,
) -> dict[str, Any]:
    limit = settings.max_jobs_per_owner
    need = len(validated)
    first_spec, first_info = validated[min(validated)]
    name = (spec.range_problem or {}).get("name") or "custom"
    parent_spec = {**first_spec, "problem": spec.range_problem}
    warnings = list(dict.fromkeys(w for _, info in validated.values() for w in info["warnings"]))
    parent_info = {
        "kind": "counts",
        "name": name,
        "children": [],
        "objective": first_info["objective"],
        "unit": first_info["unit"],
        "variables": [],
        "n_targets": first_info["n_targets"],
        "warnings": warnings,
    }
    if idempotency_key is not None:  # a retry: the range job made the first time
        old = store.idempotent_job(owner, idempotency_key)
        if old is not None:
            if old["spec"] != parent_spec:
                raise _unprocessable("this Idempotency-Key was used for a different job spec")
            return old
    active = store.active_count(owner)
    if limit and active + need > limit:
        raise over_quota(
            settings,
            f"a joint-count range of {need} counts runs {need} jobs, one per count; "
            f"{active} of your jobs are queued or running and the limit is {limit}: "
            "submit again when some have finished, or give a narrower range",
        )
    total = sum(s["population"] * s["generations"] for s, _ in validated.values())
    pid, created = store.create_job(
        owner,
        parent_spec,
        total=total,
        idempotency_key=idempotency_key,
        info=parent_info,
        counted=False,
    )
    parent = store.job(pid)
    if parent is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "the range job has expired; use a new key")
    if not created:
        return parent
    made: list[dict[str, Any]] = []
    try:
        for n, (one_spec, info) in sorted(validated.items()):
            child = _create(
                one_spec, {**info, "parent": pid, "joints": n}, owner, store, settings, None
            )
            made.append({"joints": n, "id": child["id"]})
    except BaseException:
        for c in made:  # all or nothing: a count refused takes the others with it
            store.delete_job(c["id"])
        store.delete_job(pid)
        raise
    store.update_job(pid, info={**parent_info, "children": made})
    job = store.job(pid)
    return job if job is not None else parent


def _create(
    spec_json: dict[str, Any],
    info: dict[str, Any],
    owner: str,
    store: JobStore,
    settings: Settings,
    idempotency_key: str | None,
) -> dict[str, Any]:
    """The validated job created (or the one of its idempotency key) and its start queued."""
    try:
        jid, created = store.create_job(
            owner,
            spec_json,
            total=spec_json["population"] * spec_json["generations"],
            idempotency_key=idempotency_key,
            info=info,
            max_active=settings.max_jobs_per_owner,
            work=jobs.job_work(spec_json, info),
            max_work=settings.max_owner_work,
        )
    except (QuotaExceeded, BudgetExceeded) as exc:
        raise over_quota(settings, str(exc)) from exc
    except WorkspaceGone as exc:
        raise _unprocessable(str(exc)) from exc
    logs.note(job_id=jid)
    job = store.job(jid)
    if job is None:  # expired between the two reads
        raise HTTPException(
            status.HTTP_409_CONFLICT, "the job of this Idempotency-Key has expired; use a new key"
        )
    if not created and job["spec"] != spec_json:
        raise _unprocessable("this Idempotency-Key was used for a different job spec")
    if created:
        try:
            results.send(settings, jid)
        except Exception as exc:  # the broker's own errors, whatever its client calls them
            store.delete_job(jid)  # a job nobody will start is not left behind
            full = _cause(exc, redis.OutOfMemoryError)
            if full is not None:  # Redis filled up between the job and its message
                raise full from exc
            raise HTTPException(
                status.HTTP_503_SERVICE_UNAVAILABLE,
                f"the job could not be queued ({type(exc).__name__}); nothing was created. "
                "Retry in a moment",
                headers={"Retry-After": "10"},
            ) from exc
    return job


@router.get("")
def list_jobs(owner: Owner, store: StoreDep) -> JobsPublic:
    """The caller's jobs, newest first (without their histories)."""
    jobs = [_public(j, store=store) for j in reversed(store.list_jobs(owner))]
    return JobsPublic(data=jobs, count=len(jobs))


@router.get("/{job_id}", responses=NOT_FOUND)
def read_job(job_id: JobId, owner: Owner, store: StoreDep) -> JobPublic:
    """A snapshot: state, progress, best design so far and the per-generation history."""
    job = _owned(store, owner, job_id)
    return _public(job, store.history(job_id), store)


@router.get(
    "/{job_id}/result",
    responses={
        **NOT_FOUND,
        409: {
            "description": "The job has not succeeded (a cancelled run's best so far: not yet "
            "certified, with Retry-After, or there is none)"
        },
    },
)
def read_result(
    job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep
) -> dict[str, Any]:
    """The result of a succeeded job: problem, settings, best design, history. A cancelled
    run's result is its best so far, certified as a finished run's best (generations_done
    says how far it got)."""
    return results.job_result(store, settings, _owned(store, owner, job_id))


@router.post(
    "/{job_id}/resume",
    status_code=status.HTTP_202_ACCEPTED,
    responses={
        **NOT_FOUND,
        409: {
            "description": "The job cannot be resumed (its kind or state, or its saved run "
            "is not ready or has expired)"
        },
        422: {"description": "generations missing or not more than the run has done"},
        429: {
            "description": "The caller has as many queued or running jobs as allowed, or "
            "they use its compute budget"
        },
    },
)
def resume_job(
    job_id: JobId,
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    response: Response,
    body: ResumeCreate | None = None,
    idempotency_key: Annotated[
        str | None,
        Header(max_length=200, description="Retries with the same key return the same job."),
    ] = None,
) -> JobPublic:
    """Continue a cancelled run or front from its last recorded generation, or run a
    succeeded one longer: a new job (resumed_from names this one) that takes the saved run
    (optimiser state or front search, history, evaluations) on to `generations` in all. Its
    result is the one an uninterrupted run of that many generations gives."""
    job = _owned(store, owner, job_id)
    kind, state = jobs.job_kind(job["spec"], job["info"]), job["state"]
    if kind not in ("run", "front"):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"a {kind} job cannot be resumed, only a single run or a front",
        )
    if state not in ("cancelled", "succeeded"):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"job is {state}; only a cancelled or succeeded {kind} can be resumed",
        )
    saved = store.saved_run(job_id)
    if saved is None and state == "cancelled" and store.unsettled(job_id):
        results.settle_soon(settings, store, job_id)
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "job is cancelled; its run is being saved: retry in a few seconds",
            headers={"Retry-After": "2"},
        )
    if saved is None and not (state == "cancelled" and job["generation"] == 0):
        days = settings.retention_days
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"the saved run of job {job_id} has expired (runs are kept {days:g} days); "
            "submit the problem again",
        )
    done = 0 if saved is None else len(saved["history"])
    wanted = None if body is None else body.generations
    if wanted is None and state == "succeeded":
        raise _unprocessable(f"give generations, the run's total: more than the {done} it has done")
    total = wanted or job["spec"]["generations"]
    if total <= done:
        raise _unprocessable(f"generations ({total}) must exceed the {done} this run has done")
    if total > settings.max_generations:
        raise _unprocessable(
            f"generations ({total}) is over this service's limit of {settings.max_generations}"
        )
    try:
        jobs.check_work(job["spec"]["population"], total, job["info"]["n_targets"], settings)
    except ValueError as exc:
        raise _unprocessable(str(exc)) from exc
    spec = {**job["spec"], "generations": total}
    info = {k: v for k, v in job["info"].items() if k not in ("parent", "joints", "children")}
    if saved is not None:  # else it was cancelled before it started: it starts afresh
        info["resumed_from"] = job_id
    new = _create(spec, info, owner, store, settings, idempotency_key)
    logs.note(job_id=new["id"])
    response.headers["Location"] = f"/v1/jobs/{new['id']}"
    return _public(new)


@router.post(
    "/{job_id}/cancel",
    status_code=status.HTTP_202_ACCEPTED,
    responses={**NOT_FOUND, 409: {"description": "The job has already finished"}},
)
def cancel_job(job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep) -> JobPublic:
    """Stop a queued or running job; evaluations in flight finish but count for nothing.
    A run keeps its best so far (GET .../result, once a worker has certified it) and can be
    resumed (POST .../resume).
    Cancelling a range job cancels its counts' jobs; cancelling one count's job leaves the
    others running (the range job's summary then leaves that count out)."""
    job = _owned(store, owner, job_id)
    cancelled = store.cancel(job_id)
    if cancelled:
        runs = [cid for cid in counts.children(job).values() if store.cancel(cid)]
        if jobs.job_kind(job["spec"], job["info"]) == "run":
            runs.append(job_id)
        for jid in runs:  # each started run's best so far, certified by a worker
            if store.unsettled(jid):
                results.settle_soon(settings, store, jid)
        if job["info"].get("parent"):
            counts.settle(store, job["info"]["parent"])
    if not cancelled:  # atomic: the job may finish at this very moment
        state = store.state(job_id)
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"job is {state}; only queued or running jobs can be cancelled",
        )
    ran = metrics.job_ended(store, job_id, "cancelled")
    public = read_job(job_id, owner, store)
    log.info(
        "job ended",
        extra={
            "state": "cancelled",
            "best_objective": _best(public),
            "evaluations": public.evaluations_done,
            "seconds": ran,
        },
    )
    return public


def _best(job: JobPublic) -> float | None:
    return None if job.best is None else job.best.objective
