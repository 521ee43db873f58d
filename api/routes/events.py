"""A job's events as Server-Sent Events: generations and state changes, replayed from the
start or after an event id, over the async Redis client (a quiet stream holds no thread)."""

from __future__ import annotations

import json
import logging
from collections.abc import AsyncIterator
from typing import Annotated, Any

import redis
from fastapi import APIRouter, Header, HTTPException, Query, status
from fastapi.responses import StreamingResponse

from api.deps import JobId, Owner, ReaderDep, SettingsDep, SlotsDep, is_id, over_quota
from api.streams import SlotStreamingResponse
from worker import logs
from worker.states import FINAL
from worker.streams import StreamReader

log = logging.getLogger("crdesign.api")
router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "No such job of the caller's"}}
STREAM_ID = r"^\d+(-\d+)?$"
U64 = 2**64 - 1  # a Redis stream id is two unsigned 64-bit numbers, milliseconds-sequence


def _event_id(value: str) -> str:
    """An event id (matching STREAM_ID) that Redis accepts as a stream id to read after:
    both parts within 64 bits, and not the largest id (nothing can come after it)."""
    ms, _, seq = value.partition("-")
    if int(ms) > U64 or int(seq or 0) > U64 or (int(ms), int(seq or 0)) == (U64, U64):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"event id {value[:50]!r} is out of range: an event id is two numbers below "
            f"2**64, MILLISECONDS-SEQUENCE, as the id of an event this stream sent",
        )
    return value


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={
        **NOT_FOUND,
        200: {
            "description": "Server-Sent Events: `generation` and `state` events; the stream "
            "ends after the state event of a finished job",
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
        },
        429: {"description": "The caller has as many event streams open as allowed"},
    },
)
async def job_events(
    job_id: JobId,
    owner: Owner,
    reader: ReaderDep,
    slots: SlotsDep,
    settings: SettingsDep,
    last_event_id: Annotated[str | None, Header(alias="Last-Event-ID", pattern=STREAM_ID)] = None,
    after: Annotated[
        str | None,
        Query(alias="last_event_id", pattern=STREAM_ID, description="As Last-Event-ID."),
    ] = None,
) -> StreamingResponse:
    """The job's events from the start, or after the given event id."""
    start = _event_id(last_event_id or after or "0-0")
    if not is_id(job_id) or await reader.owner(job_id) != owner:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "job not found")
    logs.note(job_id=job_id)
    if not slots.take(owner):
        raise over_quota(
            settings,
            f"you have {slots.limit} event streams open, the limit; close one (or poll "
            "GET /v1/jobs/{id}) and retry",
        )
    return SlotStreamingResponse(
        _event_stream(reader, job_id, start, settings.sse_heartbeat),
        slots=slots,
        owner=owner,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _event_stream(
    reader: StreamReader, job_id: str, after: str, heartbeat: float
) -> AsyncIterator[str]:
    # one blocking read of up to a heartbeat at a time, over the async client: a quiet
    # stream holds a socket, not a thread; Starlette cancels it when its client goes away
    block_ms = max(1, round(heartbeat * 1000))
    try:
        while True:
            batch = await reader.events(job_id, after)
            if not batch:
                if await reader.state(job_id) in FINAL:
                    return  # a finished job's history has been replayed: nothing more comes
                batch = await reader.events(job_id, after, block_ms=block_ms)
                if not batch:
                    yield ": ping\n\n"
                    continue
            for eid, kind, data in batch:
                yield f"id: {eid}\nevent: {kind}\ndata: {json.dumps(data)}\n\n"
                after = eid
                if kind == "state" and data.get("state") in FINAL:
                    return
    except redis.RedisError as exc:  # the store went away: the client resumes from `after`
        log.warning("event stream of %s ended: %s", job_id, exc)
