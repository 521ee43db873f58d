"""The worker tests' store: a JobStore on the session's real redis-server, emptied, with one
live worker heartbeat (w@test, 2 processes)."""

import pytest
import redis

from worker.store import JobStore


@pytest.fixture()
def store(redis_server):
    s = JobStore(redis.Redis.from_url(redis_server.url), retention=3600)
    s.r.flushdb()
    s.heartbeat("w@test", 60, "i-alive", concurrency=2)
    return s
