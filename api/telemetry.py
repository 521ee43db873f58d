"""The outermost ASGI middleware: every request gets a request id (the client's
X-Request-ID when it is a short printable token, else a new one), returned in the response's
X-Request-ID and carried by every log line of the request; and it is counted and timed for
/metrics, by method, route template (not the raw path: ids would make a series per job)
and status. These HTTP figures are this process's own (each API process reports its
requests since it started), as are the process metrics next to them."""

from __future__ import annotations

import os
import re
import time
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.gc_collector import GCCollector
from prometheus_client.platform_collector import PlatformCollector
from prometheus_client.process_collector import ProcessCollector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from worker import logs

HEADER = b"x-request-id"
_GIVEN = re.compile(rb"[A-Za-z0-9._:@/+=-]{1,128}")
METHODS = {"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"}
BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)


def process_registry() -> CollectorRegistry:
    """A registry of this process's figures: its CPU, memory and open files, Python's
    garbage collector and version, and (once Telemetry is built on it) its requests."""
    registry = CollectorRegistry(auto_describe=True)
    ProcessCollector(registry=registry)
    PlatformCollector(registry=registry)
    GCCollector(registry=registry)
    return registry


class Telemetry:
    def __init__(self, app: ASGIApp, registry: CollectorRegistry):
        self.app = app
        self.requests = Counter(
            "crdesign_http_requests",
            "HTTP requests answered by this API process.",
            ["method", "route", "status"],
            registry=registry,
        )
        self.seconds = Histogram(
            "crdesign_http_request_duration_seconds",
            "Seconds from a request's arrival to its response's end, by this API process "
            "(an event stream: its whole life).",
            ["method", "route"],
            registry=registry,
            buckets=BUCKETS,
        )
        # each label set's children, looked up once (labels() takes a lock and validates)
        self._children: dict[tuple[str, str, int], tuple[Any, Any]] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        given = dict(scope["headers"]).get(HEADER, b"")
        rid = given.decode() if _GIVEN.fullmatch(given) else os.urandom(16).hex()
        logs.begin(request_id=rid)
        status = 500  # what the client gets if the app fails before it answers

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                headers = [h for h in message.get("headers", []) if h[0].lower() != HEADER]
                message = {**message, "headers": [*headers, (HEADER, rid.encode())]}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            method = scope["method"] if scope["method"] in METHODS else "other"
            key = (method, route, status)
            children = self._children.get(key)
            if children is None:
                children = (
                    self.requests.labels(method, route, str(status)),
                    self.seconds.labels(method, route),
                )
                self._children[key] = children
            children[0].inc()
            children[1].observe(time.perf_counter() - t0)
