"""The settings' wiring through the API: the retention default (30 days) becomes the TTL of a
finished job's keys, an override changes it, and the Content-Length pre-check refuses a body
over its cap before a single byte of it is read."""

from __future__ import annotations

import asyncio
import json

import pytest
import trimesh
from api_helpers import ALICE, TOKENS, submit

from api.guard import RequestGuard
from worker.settings import Settings
from worker.store import P

DAY = 86400


@pytest.fixture(autouse=True)
def default_retention(monkeypatch):
    monkeypatch.delenv("CRDESIGN_RETENTION_DAYS", raising=False)


def job_ttls(store, jid: str) -> dict[str, int]:
    return {k.decode(): store.r.ttl(k) for k in store.r.scan_iter(f"{P}job:{jid}*")}


def test_the_retention_default_is_thirty_days():
    s = Settings()
    assert s.retention_days == 30.0 and s.retention_seconds == 30 * DAY


@pytest.mark.parametrize("days", [None, 2.0])
def test_a_job_cancelled_over_the_api_expires_after_the_retention(make_client, store, days):
    client = make_client() if days is None else make_client(retention_days=days)
    jid = submit(client)["id"]
    assert all(t == -1 for t in job_ttls(store, jid).values())  # live: kept
    assert client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE).status_code == 202
    ttls = job_ttls(store, jid)
    want = (30.0 if days is None else days) * DAY
    assert ttls and all(want - 60 < t <= want for t in ttls.values()), ttls


def test_an_unused_upload_expires_after_the_retention(client, store):
    stl = trimesh.creation.box(extents=(30, 30, 30)).export(file_type="stl")
    r = client.post("/v1/workspaces", files={"file": ("box.stl", stl)}, headers=ALICE)
    assert r.status_code == 201, r.text
    assert 30 * DAY - 60 < store.r.ttl(f"{P}ws:{r.json()['id']}") <= 30 * DAY


def _guard_call(headers: list[tuple[bytes, bytes]], path: str = "/v1/jobs"):
    """Send one POST through RequestGuard alone; returns (messages sent, body reads)."""
    reads: list[int] = []
    sent: list[dict] = []

    async def app(scope, receive, send):  # pragma: no cover - must not be reached
        raise AssertionError("the application was called")

    async def receive():
        reads.append(1)
        return {"type": "http.request", "body": b"x" * 1024, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": path, "headers": headers}
    guard = RequestGuard(app, Settings(api_tokens=TOKENS, max_body_bytes=4096))
    asyncio.run(guard(scope, receive, send))
    return sent, reads


def test_a_declared_content_length_over_the_cap_is_refused_before_any_body_byte():
    auth = (b"authorization", ALICE["Authorization"].encode())
    sent, reads = _guard_call([auth, (b"content-length", b"4097")])
    assert reads == []  # nothing of the body was read
    assert sent[0]["status"] == 413
    assert json.loads(sent[1]["body"]) == {"detail": "request body exceeds the limit of 4096 bytes"}
    # without the declaration, the streaming cap refuses it only after reading past the cap
    sent, reads = _guard_call([auth])
    assert sent[0]["status"] == 413 and len(reads) == 5
