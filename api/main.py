"""The HTTP API: create_app() builds the FastAPI app from the settings; `app` is the default."""

from __future__ import annotations

import json
import math
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import redis
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from api import guard
from api.builds import BuildBusy, BuildQuota
from api.deps import new_builds
from api.routes import docs, events, exports, health, jobs, meta, web, workspaces
from api.schemas import ErrorPublic
from api.streams import StreamSlots
from api.telemetry import Telemetry, process_registry
from worker.settings import Settings, get_settings
from worker.store import JobStore
from worker.streams import StreamReader

DESCRIPTION = """Finds optimal designs of multi-joint continuum robots.

Upload a workspace STL (or use a built-in problem or a point list), submit a job, follow
it through `GET /v1/jobs/{id}` or the Server-Sent Events of `/v1/jobs/{id}/events`, then
fetch `/v1/jobs/{id}/result`. Every `/v1` call needs `Authorization: Bearer <token>`.

Limits: a request body of at most `CRDESIGN_MAX_BODY_BYTES` (an upload
`CRDESIGN_MAX_UPLOAD_BYTES`), else 413; a workspace built within `CRDESIGN_BUILD_TIME_LIMIT`
seconds and `CRDESIGN_BUILD_MEMORY_MB` MiB, else 422; ids are 32 hexadecimal digits."""
EXCERPT = 100  # characters of an offending input a 422 shows
MSG = 500  # characters of a message
MAX_ERRORS = 20  # errors a 422 lists
Responses = dict[int | str, dict[str, Any]]
UNPARSABLE: Responses = {
    400: {
        "model": ErrorPublic,
        "description": "A body that cannot be parsed (not UTF-8, nested too deep)",
    }
}
UNAUTHORIZED: Responses = {401: {"model": ErrorPublic, "description": "No known bearer token"}}
TOO_LARGE: Responses = {413: {"model": ErrorPublic, "description": "The body is over its limit"}}
REFUSED: Responses = {
    422: {
        "model": ErrorPublic,
        "description": "Refused: malformed, out of range, or a workspace that cannot be built",
    }
}
BUSY: Responses = {
    429: {
        "model": ErrorPublic,
        "description": "The caller has as many workspace builds "
        "running or waiting as allowed (or as many jobs, or event streams)",
    },
    503: {
        "model": ErrorPublic,
        "description": "The queue of workspace builds is full, or "
        "the job store is unavailable; nothing was created",
    },
}


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    # a hung, paused or unresolvable Redis: 503 within redis_timeout (a refused connection,
    # as in a restart, is retried that long)
    store = JobStore.from_url(
        settings.redis_url,
        retention=settings.retention_seconds,
        patience=settings.redis_timeout,
        timeout=settings.redis_timeout,
    )
    # a stream's blocking read waits up to a heartbeat; readiness answers within redis_timeout
    # (each waiting stream holds a connection: as many as Redis's default maxclients)
    stream_reader = StreamReader.from_url(
        settings.redis_url, settings.sse_heartbeat + settings.redis_timeout, connections=10_000
    )
    reader = StreamReader.from_url(settings.redis_url, timeout=settings.redis_timeout)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        with app.state.builds_lock:  # their processes start now, not at the first upload
            if app.state.builds is None:
                app.state.builds = new_builds(settings)
        yield
        store.r.close()
        await stream_reader.close()
        await reader.close()
        with app.state.builds_lock:
            if app.state.builds is not None:
                app.state.builds.close()
                app.state.builds = None

    app = FastAPI(
        title="crdesign",
        description=DESCRIPTION,
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,  # served by api.routes.docs, from this package
    )
    app.state.settings = settings
    app.state.store = store
    app.state.stream_reader = stream_reader
    app.state.reader = reader
    app.state.stream_slots = StreamSlots(settings.max_streams_per_owner)
    app.state.builds = None
    app.state.builds_lock = threading.Lock()
    guard.install(app, settings)
    app.state.process_registry = process_registry()
    app.add_middleware(Telemetry, registry=app.state.process_registry)  # outermost
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(redis.RedisError, _store_error)
    app.add_exception_handler(BuildBusy, _busy)
    app.include_router(docs.router)
    app.include_router(health.router)
    # every refusal a /v1 route can give, with the body it has
    refusals = {**UNPARSABLE, **UNAUTHORIZED, **TOO_LARGE, **REFUSED, **BUSY}
    app.include_router(meta.router, responses=UNAUTHORIZED)
    app.include_router(workspaces.router, responses=refusals)
    app.include_router(jobs.router, responses=refusals)
    app.include_router(events.router, responses=refusals)
    app.include_router(exports.router, responses=refusals)
    app.include_router(exports.compare_router, responses=refusals)
    app.include_router(web.router)
    return app


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    # FastAPI's own handler, except that an offending input is shown as a short excerpt
    # (a client's megabytes are not echoed back), and inputs such as NaN (which Python's
    # JSON parser accepts) as strings: JSON has no NaN and the default would fail with a 500
    assert isinstance(exc, RequestValidationError)
    errors = [
        {
            **e,
            **{
                k: _excerpt(e[k], MSG if k == "msg" else EXCERPT)
                for k in ("input", "msg", "ctx")
                if k in e
            },
        }
        for e in exc.errors()[:MAX_ERRORS]
    ]
    detail = _encodable(jsonable_encoder(errors))
    return JSONResponse({"detail": detail}, status_code=422)


def _excerpt(v: Any, limit: int) -> Any:
    """v itself when short, else the start of its text (JSON for containers) and "…"."""
    if isinstance(v, dict) and len(v) <= 5 and all(isinstance(k, str) for k in v):
        return {k: _excerpt(x, limit) for k, x in v.items()}  # e.g. ctx, each value alone
    if v is None or isinstance(v, bool | float) or (isinstance(v, int) and abs(v) < 2**63):
        return v
    if isinstance(v, str):
        return v if len(v) <= limit else v[:limit] + "…"
    head, cut = _head(v)
    text = json.dumps(jsonable_encoder(head), default=repr)
    if not cut and len(text) <= limit:
        return v
    return text[:limit] + "…"


def _head(v: Any, depth: int = 0) -> tuple[Any, bool]:
    """(the first items of every (nested) container, whether anything was left out)."""
    n = 10
    if isinstance(v, dict | list | tuple) and depth >= 8:
        return "…", True
    if isinstance(v, dict):
        items = [(str(k), _head(x, depth + 1)) for k, x in list(v.items())[:n]]
        return {k: h for k, (h, _) in items}, len(v) > n or any(c for _, (_, c) in items)
    if isinstance(v, list | tuple):
        heads = [_head(x, depth + 1) for x in v[:n]]
        return [h for h, _ in heads], len(v) > n or any(c for _, c in heads)
    if isinstance(v, str | bytes):
        return v[:EXCERPT], len(v) > EXCERPT
    return v, False


async def _busy(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, BuildBusy)
    code = 429 if isinstance(exc, BuildQuota) else 503
    return JSONResponse(
        {"detail": str(exc)}, status_code=code, headers={"Retry-After": str(exc.retry_after)}
    )


async def _store_error(request: Request, exc: Exception) -> JSONResponse:
    # every write of a request is one atomic step: a refused one has written nothing
    if isinstance(exc, redis.OutOfMemoryError):
        detail = (
            "the job store is full (Redis reached its maxmemory); nothing was written. "
            "Retry later: finished jobs expire, or ask the operator for more memory"
        )
    elif isinstance(exc, redis.ConnectionError | redis.TimeoutError | redis.BusyLoadingError):
        detail = "the job store (Redis) is unavailable; nothing was written. Retry in a moment"
    else:
        raise exc
    return JSONResponse({"detail": detail}, status_code=503, headers={"Retry-After": "10"})


def _encodable(v: Any) -> Any:
    """v with what JSON in UTF-8 cannot hold spelled out: NaN and infinities as strings, a
    lone surrogate (JSON's "\\ud800", which Python decodes but cannot encode) as the text
    \\ud800, so a 422 about it is still a 422 and not a 500 without the security headers."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, str):
        return v.encode("utf-8", "backslashreplace").decode("utf-8")
    if isinstance(v, dict):
        return {_encodable(k): _encodable(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_encodable(x) for x in v]
    return v


app = create_app()
