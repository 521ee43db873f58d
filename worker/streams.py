"""The API's asynchronous reads of the job store (event streams, readiness) over
redis.asyncio: a stream waiting for its job's next event holds a socket, not a thread."""

from __future__ import annotations

from typing import Any

import redis
import redis.asyncio
import redis.asyncio.retry
from redis.backoff import NoBackoff

from worker.store import P, decode_events


class StreamReader:
    """What the API's event streams and readiness read, over redis.asyncio: a stream waiting
    for its job's next event holds a socket, not one of the API's threads."""

    def __init__(self, client: Any):
        self.r: Any = client

    @classmethod
    def from_url(cls, url: str, timeout: float, connections: int = 100) -> StreamReader:
        """timeout: seconds any command may take (a blocking read's own wait included);
        connections: how many may be open at once (each waiting stream holds one)."""
        # no retries: a stream that fails ends (its client resumes), readiness says no
        client = redis.asyncio.Redis.from_url(
            url,
            socket_timeout=timeout,
            socket_connect_timeout=timeout,
            max_connections=connections,
            retry=redis.asyncio.retry.Retry(NoBackoff(), 0),
        )
        return cls(client)

    async def owner(self, jid: str) -> str | None:
        o = await self.r.hget(f"{P}job:{jid}", "owner")
        return None if o is None else str(o.decode())

    async def state(self, jid: str) -> str | None:
        s = await self.r.hget(f"{P}job:{jid}", "state")
        return None if s is None else str(s.decode())

    async def events(
        self, jid: str, after: str = "0-0", block_ms: int | None = None, count: int = 100
    ) -> list[tuple[str, str, dict[str, Any]]]:
        """As JobStore.events."""
        key = f"{P}job:{jid}:events"
        if block_ms is None:
            raw = await self.r.xrange(key, min=f"({after}" if after != "0-0" else "-", count=count)
        else:
            got = await self.r.xread({key: after}, count=count, block=block_ms)
            raw = got[0][1] if got else []
        return decode_events(raw)

    async def ping(self) -> bool:
        try:
            return bool(await self.r.ping())
        except redis.RedisError:
            return False

    async def workers(self) -> list[str]:
        """The names of the workers whose heartbeat has not expired (as JobStore.workers,
        without dropping the expired names)."""
        names = sorted(n.decode() for n in await self.r.smembers(f"{P}workers"))
        values = await self.r.mget([f"{P}worker:{n}" for n in names]) if names else []
        return [n for n, v in zip(names, values, strict=True) if v is not None]

    async def close(self) -> None:
        await self.r.aclose()
