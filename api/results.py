"""A job's result as every route reads it, and the worker tasks the API sends: a job's
start, and the certifying of a cancelled run's best so far."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import HTTPException, status

from worker import logs
from worker.celery_app import app as celery
from worker.jobs import job_kind
from worker.settings import Settings
from worker.store import JobStore

log = logging.getLogger("crdesign.api")
START_TASK = "crdesign.start_job"
SETTLE_TASK = "crdesign.settle_cancelled"


def send(settings: Settings, job_id: str, task: str = START_TASK) -> None:
    """Send a task about job_id to the workers (the broker's errors propagate)."""
    # a connection to this app's Redis: worker.celery_app took its broker from the
    # environment at import time; within the API's Redis timeout, as the store's writes
    options = {
        **celery.conf.broker_transport_options,
        "socket_timeout": settings.redis_timeout,
        "socket_connect_timeout": settings.redis_timeout,
    }
    # the request's id goes with it: the worker's lines about the job carry it
    rid = (logs.CONTEXT.get() or {}).get("request_id")
    with celery.connection_for_write(settings.redis_url, transport_options=options) as conn:
        headers = {"request_id": rid} if rid else None
        celery.send_task(task, args=[job_id], connection=conn, headers=headers)


def settle_soon(settings: Settings, store: JobStore, job_id: str) -> None:
    """Ask a worker to certify a cancelled run's best so far (at most once in 10 s per job:
    each read of a result still missing asks again, in case the first message was lost)."""
    if store.lock(f"settle-sent:{job_id}", ttl=10.0) is None:
        return
    try:
        send(settings, job_id, SETTLE_TASK)
    except Exception as exc:  # the broker's own errors: the next read of the result asks again
        log.warning("job %s: the best so far could not be queued: %s", job_id, exc)


def job_result(store: JobStore, settings: Settings, job: dict[str, Any]) -> dict[str, Any]:
    """The job's result: a succeeded job's, or a cancelled run's best so far (certified as
    a finished run's best; generations_done says how far it got). 409 otherwise, saying
    why; with Retry-After while a worker is still certifying the best so far."""
    state, jid = job["state"], job["id"]
    partial = state == "cancelled" and job_kind(job["spec"], job["info"]) == "run"
    result = store.result(jid) if state == "succeeded" or partial else None
    if result is not None:
        return result
    if partial and store.unsettled(jid):
        settle_soon(settings, store, jid)
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "job is cancelled; its best so far is being certified: retry in a few seconds",
            headers={"Retry-After": "2"},
        )
    if partial:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "job is cancelled; it was cancelled before its first generation was recorded, so "
            "it has no best so far",
        )
    raise HTTPException(
        status.HTTP_409_CONFLICT, f"job is {state}; the result is ready when it has succeeded"
    )
