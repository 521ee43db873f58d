"""The API's Redis client gives up within its timeout: retries of a refused connection stop
when the time is spent, and a plain TCP URL resolves its host within the timeout (TLS and
Unix-socket URLs keep redis-py's own connection classes)."""

from __future__ import annotations

import time

import pytest
import redis
import redis.connection

from worker.deadline import BoundedConnection
from worker.store import JobStore


def test_a_refused_connection_is_retried_within_the_timeout_only():
    store = JobStore.from_url("redis://127.0.0.1:1/0", patience=30, timeout=0.6)
    t = time.perf_counter()
    with pytest.raises(redis.ConnectionError):
        store.r.get("x")
    took = time.perf_counter() - t
    assert 0.25 <= took < 1.1, took  # retried every 0.25 s, not for the 30 s of patience


def test_an_unresolvable_host_fails_at_once():
    store = JobStore.from_url("redis://redis.invalid:6379/0", patience=0, timeout=1.0)
    t = time.perf_counter()
    with pytest.raises(redis.ConnectionError):
        store.r.get("x")
    assert time.perf_counter() - t < 1.5


@pytest.mark.parametrize(
    "url, kind",
    [("redis://127.0.0.1:6379/0", BoundedConnection),
     ("rediss://127.0.0.1:6379/0", redis.connection.SSLConnection),
     ("unix:///tmp/redis.sock", redis.connection.UnixDomainSocketConnection)],
)  # fmt: skip
def test_the_connection_class_of_each_scheme(url, kind):
    pool = JobStore.from_url(url, timeout=1.0).r.connection_pool
    assert pool.connection_class is kind
    worker = JobStore.from_url(url).r.connection_pool  # the workers: no deadline
    assert worker.connection_class is not BoundedConnection
