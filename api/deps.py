"""Typed dependencies: the settings, the job store, the build processes and the caller (from
the bearer token). Those that do not block are async: they run on the event loop, so an
async route (the event stream, readiness) never waits for one of the shared threads."""

from __future__ import annotations

import re
import secrets
from collections.abc import Awaitable, Callable
from typing import Annotated, TypeVar

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.security.utils import get_authorization_scheme_param

from api.builds import BuildPool
from api.streams import StreamSlots
from core.spec import ID_PATTERN
from worker import logs
from worker.settings import Settings
from worker.store import JobStore
from worker.streams import StreamReader

T = TypeVar("T")


def _app_state(name: str, kind: type[T], doc: str = "") -> Callable[[Request], Awaitable[T]]:
    """A dependency that gives the app's state attribute name (a kind; set up by the app)."""

    async def get(request: Request) -> T:
        value: T = getattr(request.app.state, name)
        return value

    get.__name__ = get.__qualname__ = f"get_{name}"
    get.__doc__ = doc or f"The app's {name}."
    return get


get_settings = _app_state("settings", Settings)
get_store = _app_state("store", JobStore)
get_reader = _app_state(
    "stream_reader",
    StreamReader,
    "The async reads of the event streams (a blocking read waits up to a heartbeat).",
)
get_quick_reader = _app_state(
    "reader", StreamReader, "Async reads that answer within the Redis timeout (readiness)."
)
get_slots = _app_state("stream_slots", StreamSlots)


def new_builds(s: Settings) -> BuildPool:
    """The build processes and their queue, as the settings say."""
    return BuildPool(
        s.build_workers,
        s.build_time_limit,
        s.build_memory_mb,
        queue=s.build_queue,
        per_owner=s.build_queue_per_owner,
        running_per_owner=s.build_running_per_owner,
    )


async def get_builds(request: Request) -> BuildPool:
    """The app's build processes (started with the app, or at first use)."""
    state = request.app.state
    with state.builds_lock:
        if state.builds is None:
            state.builds = new_builds(state.settings)
        pool: BuildPool = state.builds
    return pool


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[JobStore, Depends(get_store)]
BuildsDep = Annotated[BuildPool, Depends(get_builds)]
ReaderDep = Annotated[StreamReader, Depends(get_reader)]
QuickReaderDep = Annotated[StreamReader, Depends(get_quick_reader)]
SlotsDep = Annotated[StreamSlots, Depends(get_slots)]

_bearer = HTTPBearer(auto_error=False, description="An API token: `Authorization: Bearer <token>`")


def owner_for(settings: Settings, authorization: str) -> str | None:
    """The owner of an Authorization header's bearer token; None for no known token."""
    scheme, token = get_authorization_scheme_param(authorization)
    given = token.encode() if scheme.lower() == "bearer" and token else b""
    return _owner(settings, given)


def _owner(settings: Settings, given: bytes) -> str | None:
    # compare with every token in constant time: response times must not leak prefixes
    owner = None
    for token, who in settings.api_tokens.items():
        if secrets.compare_digest(token.encode(), given):
            owner = who
    return owner


async def get_owner(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> str:
    """The owner the bearer token maps to; 401 without a known token."""
    owner = _owner(settings, credentials.credentials.encode() if credentials else b"")
    if owner is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "missing or invalid API token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    logs.note(owner=owner)  # for the request's log lines
    return owner


Owner = Annotated[str, Depends(get_owner)]

JobId = Annotated[str, Path(description="A job id (32 hex digits).")]
WorkspaceId = Annotated[str, Path(description="A workspace id (32 hex digits).")]
_ID = re.compile(ID_PATTERN.removeprefix("^").removesuffix("$"))


def over_quota(settings: Settings, detail: str) -> HTTPException:
    """The 429 of an owner at one of its quotas (jobs, uploads, event streams): what to do
    in detail, and when to retry in Retry-After (CRDESIGN_QUOTA_RETRY_AFTER)."""
    return HTTPException(
        status.HTTP_429_TOO_MANY_REQUESTS,
        detail,
        headers={"Retry-After": str(settings.quota_retry_after)},
    )


def is_id(value: str) -> bool:
    """Whether value can be a job or workspace id: checked before it reaches the store
    (whatever else a client puts in the path is simply not found)."""
    return _ID.fullmatch(value) is not None
