"""The service's metrics that live in Redis, so that every API process reports the same
numbers: histograms of the jobs' queue wait (created to started) and run time (started to
ended, by final state) and of the evaluations' seconds, each observed once by the process
that saw the event, and the depths of the queues, read at each scrape.

A histogram is fields of the store's metrics hash: ``{name}:le:{bound}`` counts the
observations in that bucket alone (not cumulative), ``{name}:sum`` and ``{name}:count``;
the evaluations' sum and count are the older ``eval_seconds`` and ``evaluations``."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from worker.store import JobStore, P

KEY = f"{P}metrics"
QUEUE_WAIT = "job_queue_seconds"
RUN = "job_run_seconds"
EVAL = "eval"
QUEUE_WAIT_BUCKETS = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, 3600.0)
RUN_BUCKETS = (1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0, 21600.0)
EVAL_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0)
# kombu's Redis transport keeps a queue's messages of priority p > 0 in "{queue}\x06\x16{p}"
PRIORITY_SEPARATOR, PRIORITY_STEPS = "\x06\x16", (0, 3, 6, 9)


def bound(value: float, buckets: Sequence[float]) -> str:
    """The name of the bucket value falls in: its upper bound, or +Inf."""
    for b in buckets:
        if value <= b:
            return repr(float(b))
    return "+Inf"


def observe(store: JobStore, name: str, value: float, buckets: Sequence[float]) -> None:
    pipe = store.r.pipeline(transaction=False)
    pipe.hincrby(KEY, f"{name}:le:{bound(value, buckets)}", 1)
    pipe.hincrbyfloat(KEY, f"{name}:sum", value)
    pipe.hincrby(KEY, f"{name}:count", 1)
    pipe.execute()


def job_started(store: JobStore, job: dict[str, Any], now: float) -> float:
    """Record the queue wait of a job that has just started; returns it."""
    waited = max(0.0, now - job["created_at"])
    observe(store, QUEUE_WAIT, waited, QUEUE_WAIT_BUCKETS)
    return waited


def job_ended(store: JobStore, jid: str, state: str) -> float | None:
    """Record the run time of a job that has just ended in `state` (None, and nothing
    recorded, for one that never started: a job cancelled while queued)."""
    started = store.r.hget(f"{P}job:{jid}", "started_at")
    if started is None:
        return None
    ran = max(0.0, time.time() - float(started))
    observe(store, f"{RUN}:{state}", ran, RUN_BUCKETS)
    return ran


def histogram(
    raw: dict[str, float],
    name: str,
    buckets: Sequence[float],
    sum_key: str | None = None,
    count_key: str | None = None,
) -> tuple[list[tuple[str, float]], float, float]:
    """(cumulative buckets as prometheus_client wants them, sum, count) from the hash."""
    out, total = [], 0.0
    for b in [*map(float, buckets), math.inf]:
        key = "+Inf" if b == math.inf else repr(b)
        total += raw.get(f"{name}:le:{key}", 0.0)
        out.append(("+Inf" if b == math.inf else f"{b:g}", total))
    count = raw.get(count_key or f"{name}:count", total)
    out[-1] = ("+Inf", count)  # (it holds any observation made before there were buckets)
    return out, raw.get(sum_key or f"{name}:sum", 0.0), count


def queue_depths(store: JobStore, queues: Sequence[str]) -> tuple[dict[str, int], int, int]:
    """(messages in each broker queue, messages waiting in the store for a turn at the
    broker, leased messages: handed to the broker or running), in one round trip."""
    active = [i.decode() for i in store.r.smembers(f"{P}jobs:active")]
    pipe = store.r.pipeline(transaction=False)
    for q in queues:
        for p in PRIORITY_STEPS:
            pipe.llen(q if p == 0 else f"{q}{PRIORITY_SEPARATOR}{p}")
    for jid in active:
        pipe.llen(f"{P}job:{jid}:pending")
    pipe.hlen(f"{P}leases")
    out = pipe.execute()
    n = len(PRIORITY_STEPS)
    broker = {q: sum(out[k * n : (k + 1) * n]) for k, q in enumerate(queues)}
    return broker, sum(out[len(queues) * n : -1]), out[-1]
