"""Liveness, readiness and Prometheus metrics (no token needed). Per-owner figures and the
workers' names (host names) are shown only to the metrics token (CRDESIGN_METRICS_TOKEN)."""

from __future__ import annotations

import asyncio
import secrets
from collections.abc import Iterator
from typing import Annotated, Any

import redis
from fastapi import APIRouter, Depends, Request, Response, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)

from api.deps import QuickReaderDep, SettingsDep, StoreDep
from api.schemas import Readiness
from worker import metrics
from worker.celery_app import app as celery
from worker.settings import Settings
from worker.states import FINAL
from worker.store import JobStore, P
from worker.streams import StreamReader

router = APIRouter(tags=["health"])
QUEUE = celery.conf.task_default_queue
_metrics_bearer = HTTPBearer(
    auto_error=False,
    scheme_name="MetricsToken",
    description="The metrics token, for per-owner figures and worker names (optional)",
)


async def operator(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_metrics_bearer)],
) -> bool:
    """Whether the caller gave the metrics token (any other token, or none, sees less)."""
    want = settings.metrics_token
    given = credentials.credentials if credentials else ""
    return want is not None and secrets.compare_digest(want.encode(), given.encode())


Operator = Annotated[bool, Depends(operator)]


@router.get("/healthz")
async def healthz() -> dict[str, str]:
    """The process answers (on the event loop: it waits for no thread and no Redis)."""
    return {"status": "ok"}


NOT_READY: dict[int | str, dict[str, Any]] = {503: {"model": Readiness, "description": "Not ready"}}


async def _readiness(reader: StreamReader, settings: Settings, full: bool) -> Readiness:
    """Whether Redis answered and the live workers, all within CRDESIGN_REDIS_TIMEOUT: a
    Redis paused or unresolvable, or one that stops answering between the reads, is down."""
    try:
        async with asyncio.timeout(settings.redis_timeout):
            up = await reader.ping()
            workers = await reader.workers() if up else []
    except (TimeoutError, redis.RedisError):
        up, workers = False, []
    return Readiness(redis=up, workers=len(workers), worker_names=workers if full else None)


@router.get("/readyz", responses=NOT_READY, response_model_exclude_none=True)
async def readyz(
    reader: QuickReaderDep, settings: SettingsDep, response: Response, full: Operator
) -> Readiness:
    """This API can serve: 200 when Redis answers within CRDESIGN_REDIS_TIMEOUT, whether
    or not a worker is up (finished results, uploads and submissions need Redis alone);
    503 otherwise. `workers` counts the live workers (their names only with the metrics
    token); /readyz/workers says whether there is one. Read over the async client: it
    waits for no thread."""
    ready = await _readiness(reader, settings, full)
    if not ready.redis:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return ready


@router.get("/readyz/workers", responses=NOT_READY, response_model_exclude_none=True)
async def workers_ready(
    reader: QuickReaderDep, settings: SettingsDep, response: Response, full: Operator
) -> Readiness:
    """Jobs can run: 200 when Redis answers and at least one worker's heartbeat is alive,
    503 otherwise (for an alert, not for the API's readiness probe)."""
    ready = await _readiness(reader, settings, full)
    if not (ready.redis and ready.workers):
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return ready


class _StoreCollector:
    """Job counts, queue depths, job and evaluation latencies, read from the store at every
    scrape (any API process reports the same numbers)."""

    def __init__(self, store: JobStore, owners: list[str] | None = None):
        self.store = store
        self.owners = owners  # None: no per-owner figures

    def collect(self) -> Iterator[Metric]:
        jobs = GaugeMetricFamily("crdesign_jobs", "Jobs by state.", labels=["state"])
        for state, n in self.store.jobs_by_state().items():
            jobs.add_metric([state], n)
        yield jobs
        totals = self.store.metrics()
        yield CounterMetricFamily(
            "crdesign_evaluations", "Design evaluations recorded.", totals.get("evaluations", 0)
        )
        yield CounterMetricFamily(
            "crdesign_evaluation_seconds",
            "Seconds spent in recorded evaluations.",
            totals.get("eval_seconds", 0.0),
        )
        yield from self._latencies(totals)
        broker, pending, leased = metrics.queue_depths(self.store, [QUEUE])
        depth = GaugeMetricFamily(
            "crdesign_queue_messages",
            "Messages in the broker's queue (Celery's list in Redis), by queue.",
            labels=["queue"],
        )
        for q, n in broker.items():
            depth.add_metric([q], n)
        yield depth
        yield GaugeMetricFamily(
            "crdesign_pending_messages",
            "Evaluation messages waiting in the store for their turn at the broker.",
            value=pending,
        )
        yield GaugeMetricFamily(
            "crdesign_leased_messages",
            "Evaluation messages handed to the broker and not yet done (queued or running).",
            value=leased,
        )
        names = self.store.workers()
        yield GaugeMetricFamily("crdesign_workers", "Workers alive.", value=len(names))
        if self.owners is not None:
            active = GaugeMetricFamily(
                "crdesign_owner_active_jobs", "Queued and running jobs by owner.", labels=["owner"]
            )
            pipe = self.store.r.pipeline()
            for owner in self.owners:
                pipe.scard(f"{P}owner:{owner}:active")
            for owner, n in zip(self.owners, pipe.execute(), strict=True):
                active.add_metric([owner], n)
            yield active
            live = GaugeMetricFamily(
                "crdesign_worker_up", "Workers alive, by name.", labels=["worker"]
            )
            for name in names:
                live.add_metric([name], 1)
            yield live

    @staticmethod
    def _latencies(totals: dict[str, float]) -> Iterator[Metric]:
        evals = HistogramMetricFamily(
            "crdesign_evaluation_duration_seconds", "Seconds of each recorded evaluation."
        )
        buckets, total, _ = metrics.histogram(
            totals, metrics.EVAL, metrics.EVAL_BUCKETS, "eval_seconds", "evaluations"
        )
        evals.add_metric([], buckets, total)
        yield evals
        wait = HistogramMetricFamily(
            "crdesign_job_queue_seconds", "Seconds from a job's creation to its start."
        )
        buckets, total, _ = metrics.histogram(
            totals, metrics.QUEUE_WAIT, metrics.QUEUE_WAIT_BUCKETS
        )
        wait.add_metric([], buckets, total)
        yield wait
        run = HistogramMetricFamily(
            "crdesign_job_run_seconds",
            "Seconds from a job's start to its end, by final state.",
            labels=["state"],
        )
        for state in FINAL:
            buckets, total, _ = metrics.histogram(
                totals, f"{metrics.RUN}:{state}", metrics.RUN_BUCKETS
            )
            run.add_metric([state], buckets, total)
        yield run


async def get_process_registry(request: Request) -> CollectorRegistry:
    registry: CollectorRegistry = request.app.state.process_registry
    return registry


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics_endpoint(
    store: StoreDep,
    settings: SettingsDep,
    full: Operator,
    process: Annotated[CollectorRegistry, Depends(get_process_registry)],
) -> Response:
    """Prometheus text format. From the store (every API process the same): jobs by state,
    queue depths, live workers, job queue-wait and run-time histograms, evaluation totals
    and their histogram; with the metrics token also the active jobs of each owner and the
    live workers by name. Of this API process: its HTTP requests by method, route template
    and status, and their durations; CPU, memory, open files, garbage collection."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_StoreCollector(store, _owners(settings) if full else None))
    return Response(
        generate_latest(registry) + generate_latest(process), media_type=CONTENT_TYPE_LATEST
    )


def _owners(settings: Settings) -> list[str]:
    return sorted(set(settings.api_tokens.values()))
