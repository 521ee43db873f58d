"""Celery tasks: small, idempotent, taking ids; the logic is in worker.engine."""

from __future__ import annotations

import importlib
import logging
import os
import socket
import threading
import time
import uuid
from functools import cache

import redis
from celery.exceptions import SoftTimeLimitExceeded
from celery.signals import worker_process_init, worker_ready, worker_shutdown
from kombu.exceptions import OperationalError

from worker import counts, engine, front, logs, watchdog
from worker.celery_app import app, settings
from worker.jobs import job_kind
from worker.store import JobStore

log = logging.getLogger("crdesign.tasks")
RETRY = dict(
    autoretry_for=(redis.RedisError, OperationalError, OSError),
    retry_backoff=1,
    retry_backoff_max=30,
    retry_jitter=False,
    max_retries=settings.task_retries,
)
# this worker process; its pool's children inherit it. A lease names it, so a worker
# restarted under the same name does not pass for the one that held the lease.
INSTANCE = uuid.uuid4().hex[:12]


@cache
def store() -> JobStore:
    return JobStore.from_url(
        settings.redis_url, retention=settings.retention_seconds, patience=settings.redis_patience
    )


class CeleryDispatch:
    """engine.Dispatch over Celery messages; a message's task id is its lease id."""

    def send(self, messages: list[engine.Message]) -> None:
        with app.producer_or_acquire() as producer:
            for mid, jid, g, indices in messages:
                evaluate_some.apply_async(args=(jid, g, indices), task_id=mid, producer=producer)

    def start(self, jid: str) -> None:
        start_job.apply_async(args=(jid,))


DISPATCH = CeleryDispatch()


# a front job runs whole in one task (worker/front.py): far longer than an evaluation
# message's limits, so it has its own, a day
FRONT_TIME_LIMIT = 24 * 3600.0


@app.task(name="crdesign.start_job", bind=True, **RETRY)
def start_job(self, jid: str) -> None:
    # the id of the request that submitted the job (none when the watchdog sent it again)
    rid = getattr(self.request, "request_id", None) or (self.request.headers or {}).get(
        "request_id"
    )
    logs.begin(job_id=jid, request_id=rid)
    job = store().job(jid)
    kind = "run" if job is None else job_kind(job["spec"], job["info"])
    if kind == "front":
        run_front.apply_async(args=(jid,))
    elif kind == "counts":
        counts.settle(store(), jid)
    else:
        engine.start(store(), jid, DISPATCH, settings)


# acknowledged when it starts: the broker would send a day-long task again after its
# visibility timeout; a lost one is restarted by the watchdog (front.restart_lost)
@app.task(
    name="crdesign.run_front",
    acks_late=False,
    soft_time_limit=FRONT_TIME_LIMIT,
    time_limit=FRONT_TIME_LIMIT + 15,
    **RETRY,
)
def run_front(jid: str) -> None:
    s = store()
    logs.begin(job_id=jid)
    front.run_front_job(s, jid, lambda j, spec: engine.job_problem(s, j, spec))


@app.task(name="crdesign.settle_cancelled", **RETRY)
def settle_cancelled(jid: str) -> None:
    """A cancelled run's best so far certified and its state saved (sent by the API's
    cancel; sent again by a read of the result that finds it missing)."""
    logs.begin(job_id=jid)
    engine.settle_cancelled(store(), jid)


@app.task(name="crdesign.evaluate_some", bind=True)
def evaluate_some(self, jid: str, g: int, indices: list[int]) -> int:
    """Evaluations of one generation, each recorded as it finishes; returns how many."""
    logs.begin(job_id=jid, generation=g)
    holder = {"worker": self.request.hostname, "instance": INSTANCE, "pid": os.getpid()}
    return engine.run_message(
        store(),
        self.request.id,
        jid,
        g,
        indices,
        DISPATCH,
        holder,
        settings,
        timeouts=(SoftTimeLimitExceeded,),
    )


@worker_process_init.connect
def _warm_up(**_: object) -> None:
    # each pool process loads the compiled kernels before it takes its first task, and the
    # default optimiser's library, which a job's first generation record would import
    # (0.5-2 s, while no evaluation runs)
    from core.run import warm_up

    kernels = warm_up()
    t0 = time.perf_counter()
    importlib.import_module("cma")
    log.info("kernels loaded in %.2f s, cma in %.2f s", kernels, time.perf_counter() - t0)


# ----------------------------------------------------------------- heartbeat and watchdog
_stop = threading.Event()


def _beat(name: str, concurrency: int) -> None:
    s = JobStore.from_url(settings.redis_url)
    while True:
        try:
            s.heartbeat(name, settings.heartbeat_ttl, INSTANCE, concurrency)
        except redis.RedisError as exc:
            log.warning("heartbeat: %s", exc)
        if _stop.wait(settings.heartbeat_interval):
            return


def _watch() -> None:
    s = JobStore.from_url(settings.redis_url, retention=settings.retention_seconds)
    # heartbeats are judged only after Redis has answered for a whole heartbeat TTL: after
    # an outage, live workers need that long to renew theirs
    healthy_since = time.monotonic()
    while not _stop.wait(settings.watchdog_interval):
        try:
            token = s.lock("watchdog", ttl=settings.watchdog_interval)
            if token is None:
                continue  # another worker sweeps this round
            trusted = time.monotonic() - healthy_since >= settings.heartbeat_ttl
            for line in watchdog.sweep(s, DISPATCH, settings, leases=trusted):
                log.warning("watchdog: %s", line)
        # Redis restarting or full (the broker's client wraps its errors): next round
        except (redis.RedisError, OperationalError) as exc:
            healthy_since = time.monotonic()
            log.warning("watchdog: %s", exc)


_NAME: list[str] = []


@worker_ready.connect
def _start_watchdog(sender=None, **_: object) -> None:
    name = getattr(sender, "hostname", None) or f"worker@{socket.gethostname()}"
    controller = getattr(sender, "controller", None)
    concurrency = int(getattr(controller, "concurrency", None) or 1)
    _NAME.append(name)
    for target, args in ((_beat, (name, concurrency)), (_watch, ())):
        thread = threading.Thread(target=target, args=args, daemon=True, name=target.__name__)
        thread.start()


@worker_shutdown.connect
def _stop_watchdog(**_: object) -> None:
    _stop.set()
    for name in _NAME:  # a clean stop: whatever it still held is sent again at once
        try:
            JobStore.from_url(settings.redis_url).forget_worker(name, INSTANCE)
        except redis.RedisError:
            pass
