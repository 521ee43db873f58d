"""The worker's store keeps finished jobs for the settings' retention: the default 30 days
reaches the keys' TTLs through worker.tasks, and so does an override."""

from __future__ import annotations

import pytest

from worker import tasks
from worker.settings import Settings
from worker.store import P

DAY = 86400
SPEC = {"problem": {"workspace": {"builtin": "mobile_platform"}}, "population": 4}


@pytest.fixture()
def worker_store(redis_server, monkeypatch):
    """worker.tasks.store() built from the settings this test gives it."""

    def make(**overrides):
        monkeypatch.delenv("CRDESIGN_RETENTION_DAYS", raising=False)
        monkeypatch.setattr(tasks, "settings", Settings(redis_url=redis_server.url, **overrides))
        tasks.store.cache_clear()
        s = tasks.store()
        s.r.flushdb()
        return s

    yield make
    tasks.store.cache_clear()


@pytest.mark.parametrize("days", [None, 0.5])
def test_a_job_the_worker_finishes_expires_after_the_retention(worker_store, days):
    s = worker_store() if days is None else worker_store(retention_days=days)
    jid, _ = s.create_job("alice", SPEC, total=4)
    assert s.cancel(jid)
    keys = list(s.r.scan_iter(f"{P}job:{jid}*"))
    want = (30.0 if days is None else days) * DAY
    assert keys and all(want - 60 < s.r.ttl(k) <= want for k in keys)


def test_retention_zero_keeps_finished_jobs(worker_store):
    s = worker_store(retention_days=0)
    jid, _ = s.create_job("alice", SPEC, total=4)
    assert s.cancel(jid)
    assert all(s.r.ttl(k) == -1 for k in s.r.scan_iter(f"{P}job:{jid}*"))
