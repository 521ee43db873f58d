"""The HTTP API: create_app() builds the FastAPI app from the settings; `app` is the default."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import redis
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from api.routes import health, jobs, meta, web, workspaces
from worker.settings import Settings, get_settings
from worker.store import JobStore

DESCRIPTION = """Finds optimal designs of multi-joint continuum robots.

Upload a workspace STL (or use a built-in problem or a point list), submit a job, follow
it through `GET /v1/jobs/{id}` or the Server-Sent Events of `/v1/jobs/{id}/events`, then
fetch `/v1/jobs/{id}/result`. Every `/v1` call needs `Authorization: Bearer <token>`."""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    store = JobStore.from_url(settings.redis_url, retention=settings.retention_seconds, patience=2)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        store.r.close()

    app = FastAPI(title="crdesign", description=DESCRIPTION, version="0.1.0", lifespan=lifespan)
    app.state.settings = settings
    app.state.store = store
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(redis.RedisError, _store_error)
    app.include_router(health.router)
    app.include_router(meta.router)
    app.include_router(workspaces.router)
    app.include_router(jobs.router)
    app.include_router(web.router)
    return app


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    # FastAPI's own handler, except that inputs such as NaN (which Python's JSON parser
    # accepts) are echoed as strings: JSON has no NaN and the default would fail with a 500
    assert isinstance(exc, RequestValidationError)
    detail = _finite(jsonable_encoder(exc.errors()))
    return JSONResponse({"detail": detail}, status_code=422)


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


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return v


app = create_app()
