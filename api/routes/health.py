"""Liveness, readiness and Prometheus metrics (no token needed)."""

from __future__ import annotations

from collections.abc import Iterator

import redis
from fastapi import APIRouter, Response, status
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric

from api.deps import StoreDep
from api.schemas import Readiness
from worker.store import JobStore

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"model": Readiness, "description": "Not ready"}})
def readyz(store: StoreDep, response: Response) -> Readiness:
    """Ready when Redis answers and at least one worker sent a heartbeat."""
    up = store.ping()
    try:
        workers = store.workers() if up else []
    except redis.RedisError:
        up, workers = False, []
    if not (up and workers):
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
    return Readiness(redis=up, workers=workers)


class _StoreCollector:
    """Job counts and evaluation totals, read from the store at every scrape (any API
    process reports the same numbers)."""

    def __init__(self, store: JobStore):
        self.store = store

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


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(store: StoreDep) -> Response:
    """Prometheus text format."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_StoreCollector(store))
    return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)
