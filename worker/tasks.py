"""Celery tasks: small, idempotent, taking ids; the logic is in worker.engine."""

from __future__ import annotations

import logging
import math
import socket
import threading
from functools import cache

import redis
from celery.signals import worker_process_init, worker_ready, worker_shutdown

from worker import engine
from worker.celery_app import app, settings
from worker.store import JobStore

log = logging.getLogger("crdesign.tasks")
RETRY = dict(
    autoretry_for=(redis.RedisError, OSError),
    retry_backoff=1,
    retry_backoff_max=30,
    retry_jitter=False,
    max_retries=settings.task_retries,
)


@cache
def store() -> JobStore:
    return JobStore.from_url(settings.redis_url)


class CeleryDispatch:
    """engine.Dispatch over Celery messages.

    A message carries several indices of one generation (about four messages per live
    worker) because each message costs a few ms of broker round trips. Smaller messages at
    the end of a generation (guided sizes) measured worse: more messages. Results stay
    keyed and recorded per (job, generation, index): a redelivered or lost message redoes
    only what is missing.
    """

    def evaluations(self, jid: str, g: int, indices: list[int]) -> None:
        with app.producer_or_acquire() as producer:
            for part in chunks(indices, len(store().workers())):
                evaluate_some.apply_async(args=(jid, g, part), producer=producer)

    def start(self, jid: str) -> None:
        start_job.apply_async(args=(jid,))


def chunks(indices: list[int], workers: int) -> list[list[int]]:
    """Split indices, in order, into about four chunks per worker."""
    size = max(1, math.ceil(len(indices) / (4 * max(1, workers))))
    return [indices[k : k + size] for k in range(0, len(indices), size)]


DISPATCH = CeleryDispatch()


@app.task(name="crdesign.start_job", **RETRY)
def start_job(jid: str) -> None:
    engine.start(store(), jid, DISPATCH)


@app.task(name="crdesign.evaluate_some", **RETRY)
def evaluate_some(jid: str, g: int, indices: list[int]) -> int:
    """Evaluations of one generation, each recorded as it finishes; returns how many."""
    return sum(engine.evaluate(store(), jid, g, i, DISPATCH) for i in indices)


@worker_process_init.connect
def _warm_up(**_: object) -> None:
    # each pool process loads the compiled kernels before it takes its first task
    from core.runner import warm_up

    log.info("kernels loaded in %.2f s", warm_up())


# ----------------------------------------------------------------- watchdog and heartbeat
_stop = threading.Event()


def _watch(name: str) -> None:
    s = JobStore.from_url(settings.redis_url)
    while not _stop.wait(settings.watchdog_interval):
        try:
            s.heartbeat(name, settings.heartbeat_ttl)
            token = s.lock("watchdog", ttl=settings.watchdog_interval)
            if token is None:
                continue  # another worker sweeps this round
            for line in engine.sweep(s, DISPATCH, settings.stall_seconds):
                log.warning("watchdog: %s", line)
        except redis.RedisError as exc:  # Redis restarting: try again next round
            log.warning("watchdog: %s", exc)


@worker_ready.connect
def _start_watchdog(sender=None, **_: object) -> None:
    name = getattr(sender, "hostname", None) or f"worker@{socket.gethostname()}"
    try:
        JobStore.from_url(settings.redis_url).heartbeat(name, settings.heartbeat_ttl)
    except redis.RedisError:
        pass
    threading.Thread(target=_watch, args=(name,), daemon=True, name="crdesign-watchdog").start()


@worker_shutdown.connect
def _stop_watchdog(**_: object) -> None:
    _stop.set()
