"""No tenant can starve the service (issue 24), against a real uvicorn and redis-server on
loopback: unauthenticated bodies are refused before they are read (the API's peak memory
stays flat), and /healthz keeps answering at once whatever clients hold open."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import AsyncExitStack
from pathlib import Path

import httpx
import pytest
import trimesh
from service_harness import ALICE, BOB, ENV, TOKENS, healthz_times
from support import running

from api.local import Service

pytestmark = pytest.mark.slow
MiB = 2**20
STREAMS = 200  # per owner: the cap of this service
BUILD_LIMIT = 1.0  # s: each costly upload of the flood holds a builder this long
JOB = {"problem": {"workspace": {"builtin": "mobile_platform"}}, "population": 6,
       "generations": 1, "seed": 1}  # fmt: skip


@pytest.fixture(scope="module")
def api_only(tmp_path_factory) -> Iterator[Service]:
    """redis-server and the API, no workers: jobs stay queued, their streams stay quiet."""
    env = {**ENV, "CRDESIGN_MAX_STREAMS_PER_OWNER": str(STREAMS),
           "CRDESIGN_BUILD_TIME_LIMIT": str(BUILD_LIMIT)}  # fmt: skip
    yield from running(Service(tmp_path_factory.mktemp("starve"), 0, tokens=TOKENS, extra_env=env))


def memory_kib(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM (peak RSS) of a process, KiB."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    fields = dict(line.split(":", 1) for line in lines)
    return {k: int(fields[k].split()[0]) for k in ("VmRSS", "VmHWM")}


def p99(samples: list[float]) -> float:
    return sorted(samples)[max(0, round(0.99 * len(samples)) - 1)]


def _send_body(port: int, path: str, size: int, statuses: list[str]) -> None:
    """POST size bytes to path without a token, as fast as the server takes them."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                  f"Content-Length: {size}\r\n\r\n".encode())  # fmt: skip
        chunk, sent = b"[" * (256 * 1024), 0
        try:
            while sent < size:
                s.sendall(chunk[: size - sent])
                sent += len(chunk)
        except OSError:
            pass  # the server answered and closed
        try:
            statuses.append(s.recv(4096).split(b"\r\n", 1)[0].decode())
        except OSError as exc:
            statuses.append(repr(exc))


def test_unauthenticated_bodies_are_refused_before_they_are_read(api_only):
    """Finding 4: 60 connections each sending nearly 8 MiB without a token to POST /healthz
    (and to a path that only starts like a public one) leave the API's peak RSS flat."""
    assert api_only.api is not None
    pid = api_only.api.pid
    before = memory_kib(pid)
    statuses: list[str] = []
    threads = [
        threading.Thread(target=_send_body, args=(api_only.api_port, path, 8 * MiB - 4096,
                                                  statuses))
        for path in ["/healthz", "/v1/builtinsZZ"] * 30
    ]  # fmt: skip
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    after = memory_kib(pid)
    grown = (after["VmHWM"] - before["VmRSS"]) / 1024
    print(f"\nunauthenticated flood: 60 x 8 MiB in {time.monotonic() - t0:.1f} s; API RSS "
          f"{before['VmRSS'] / 1024:.0f} MiB before, peak {after['VmHWM'] / 1024:.0f} MiB "
          f"(+{grown:.0f} MiB)")  # fmt: skip
    assert len(statuses) == 60
    assert all(s == "HTTP/1.1 401 Unauthorized" for s in statuses), statuses[:5]
    assert grown < 100


async def _timed_gets(c: httpx.AsyncClient, url: str, n: int, headers=None) -> list[float]:
    times = []
    for _ in range(n):
        t = time.perf_counter()
        r = await c.get(url, headers=headers)
        assert r.status_code == 200, r.text
        times.append(time.perf_counter() - t)
    return times


def test_idle_streams_hold_no_thread_and_are_capped_per_owner(api_only):
    """Finding 2: 400 open streams on quiet (queued) jobs, 200 of each owner, heartbeats
    every second: /healthz and GET job answer at once, and the owner's next stream gets
    429 with Retry-After."""
    url = api_only.url
    jobs = {}
    for name, h in (("alice", ALICE), ("bob", BOB)):
        r = httpx.post(f"{url}/v1/jobs", json=JOB, headers=h, timeout=60)
        assert r.status_code == 202, r.text
        jobs[name] = (r.json()["id"], h)

    async def run() -> dict[str, object]:
        limits = httpx.Limits(max_connections=None, max_keepalive_connections=None)
        async with (
            httpx.AsyncClient(limits=limits, timeout=60) as c,
            AsyncExitStack() as stack,
        ):
            t0 = time.perf_counter()
            opening = [
                stack.enter_async_context(c.stream("GET", f"{url}/v1/jobs/{jid}/events",
                                                   headers=h))
                for jid, h in jobs.values() for _ in range(STREAMS)
            ]  # fmt: skip
            streams = await asyncio.gather(*opening)
            opened = time.perf_counter() - t0
            await asyncio.sleep(2)  # every stream in its blocking read, heartbeats flowing
            async with httpx.AsyncClient(timeout=60) as probe:
                health = await _timed_gets(probe, f"{url}/healthz", 100)
                jid, h = jobs["alice"]
                job = await _timed_gets(probe, f"{url}/v1/jobs/{jid}", 20, headers=h)
                extra = await probe.get(f"{url}/v1/jobs/{jid}/events", headers=h)
            return {"statuses": [s.status_code for s in streams], "opened": opened,
                    "health": health, "job": job, "extra": extra}  # fmt: skip

    out = asyncio.run(run())
    health, job, extra = out["health"], out["job"], out["extra"]
    print(f"\n{2 * STREAMS} idle streams opened in {out['opened']:.2f} s; /healthz p50 "
          f"{sorted(health)[50] * 1000:.1f} ms, p99 {p99(health) * 1000:.1f} ms; GET job "
          f"p99 {p99(job) * 1000:.1f} ms")  # fmt: skip
    assert out["statuses"] == [200] * (2 * STREAMS)
    assert p99(health) < 1.0 and p99(job) < 1.0
    assert extra.status_code == 429, extra.text
    assert int(extra.headers["retry-after"]) > 0
    assert "event streams open" in extra.json()["detail"]
    # the slots come back when the streams close
    with httpx.stream("GET", f"{url}/v1/jobs/{jobs['alice'][0]}/events",
                      headers=ALICE, timeout=30) as r:  # fmt: skip
        assert r.status_code == 200


def slabs(n: int, x: float, y: float) -> bytes:
    """n stacked boxes x by y by 0.5 cm, 4 cm apart: a small file, a costly grid."""
    parts = [
        trimesh.creation.box(extents=(x, y, 0.5)).apply_translation((0, 0, 4.0 * i))
        for i in range(n)
    ]
    return trimesh.util.concatenate(parts).export(file_type="stl")


def _bob_submits(url: str, n: int) -> list[float]:
    times = []
    with httpx.Client(timeout=120) as c:
        for _ in range(n):
            t = time.perf_counter()
            r = c.post(f"{url}/v1/jobs", json=JOB, headers=BOB)
            times.append(time.perf_counter() - t)
            assert r.status_code == 202, r.text
            c.post(f"{url}/v1/jobs/{r.json()['id']}/cancel", headers=BOB)
    return times


def test_a_build_flood_leaves_health_and_the_other_owner_alone(api_only):
    """Finding 1: alice floods the builders, 6 clients uploading parts that take the whole
    build time limit for 10 s (each at most 100 requests, 0.2 s apart after a 429) and 40
    clients sending 2 jobs each; /healthz answers at once, bob's submissions take a
    builder at once, and alice's requests beyond her share are refused at once with 429
    and Retry-After."""
    url = api_only.url
    part = slabs(25, 4400, 30)  # about 1 s at pitch 1 cm alone, longer under the flood
    alone = _bob_submits(url, 5)
    stop = threading.Event()
    answers: list[tuple[str, int, float, str | None]] = []  # (kind, status, s, Retry-After)

    def flood(kind: str) -> None:
        with httpx.Client(timeout=120) as c:
            for _ in range(100 if kind == "upload" else 2):
                if stop.is_set():
                    return
                t = time.perf_counter()
                if kind == "upload":
                    r = c.post(f"{url}/v1/workspaces", files={"file": ("part.stl", part)},
                               data={"pitch": "1"}, headers=ALICE)  # fmt: skip
                else:
                    r = c.post(f"{url}/v1/jobs", json=JOB, headers=ALICE)
                answers.append((kind, r.status_code, time.perf_counter() - t,
                                r.headers.get("retry-after")))  # fmt: skip
                if r.status_code == 202:  # room for the next job: cancel it
                    c.post(f"{url}/v1/jobs/{r.json()['id']}/cancel", headers=ALICE)
                elif r.status_code == 429:
                    stop.wait(0.2)

    threads = [threading.Thread(target=flood, args=(k,), daemon=True)
               for k in ["upload"] * 6 + ["job"] * 40]  # fmt: skip
    for t in threads:
        t.start()
    time.sleep(0.5)  # the builders busy with alice's parts
    health: list[float] = []
    bob: list[float] = []
    t_end = time.monotonic() + 9.0
    with httpx.Client(timeout=120) as c:
        while time.monotonic() < t_end and len(bob) < 20:
            bob += _bob_submits(url, 1)
            for _ in range(10):
                t = time.perf_counter()
                assert c.get(f"{url}/healthz").status_code == 200
                health.append(time.perf_counter() - t)
                time.sleep(0.02)
    stop.set()
    for t in threads:
        t.join(BUILD_LIMIT * 10 + 60)
    refused = [a for a in answers if a[1] == 429]
    codes = sorted({a[1] for a in answers})
    print(f"\nbuild flood: alice {len(answers)} answers {codes}, {len(refused)} x 429 "
          f"(p99 {p99([a[2] for a in refused]) * 1000:.0f} ms); bob's submissions: alone "
          f"median {sorted(alone)[2] * 1000:.0f} ms, in the flood {len(bob)}, median "
          f"{sorted(bob)[len(bob) // 2] * 1000:.0f} ms, max {max(bob) * 1000:.0f} ms; "
          f"/healthz p99 {p99(health) * 1000:.1f} ms")  # fmt: skip
    assert refused and all(a[3] is not None and int(a[3]) >= 1 for a in refused)
    assert set(codes) <= {202, 422, 429}, codes  # no 503: the queue never filled
    assert p99([a[2] for a in refused]) < 1.0  # refused at once, not after a wait
    assert p99(health) < 1.0
    # bob never waits behind alice's builds (each holds a builder for the 1 s limit): his
    # submissions take about as long as alone, on a machine the flood keeps busy
    assert sorted(bob)[len(bob) // 2] < 2 * sorted(alone)[2] + 0.5
    assert max(bob) < 3.0


def test_a_paused_redis_gives_503_within_2_s_and_creates_nothing_later(api_only):
    """Finding 5: with the test's redis-server stopped (SIGSTOP), reads, a submission and
    /readyz answer 503 within 2 s (/healthz at once); the job submitted meanwhile is not
    created when Redis comes back."""
    url = api_only.url
    jid = httpx.post(f"{url}/v1/jobs", json=JOB, headers=ALICE, timeout=60).json()["id"]
    before = httpx.get(f"{url}/v1/jobs", headers=ALICE, timeout=10).json()["count"]
    calls = {
        "GET job": lambda c: c.get(f"{url}/v1/jobs/{jid}", headers=ALICE),
        "POST job": lambda c: c.post(f"{url}/v1/jobs", json=JOB, headers=ALICE),
        "cancel": lambda c: c.post(f"{url}/v1/jobs/{jid}/cancel", headers=ALICE),
        "readyz": lambda c: c.get(f"{url}/readyz"),
    }
    took: dict[str, float] = {}
    assert api_only.redis.proc is not None
    os.kill(api_only.redis.proc.pid, signal.SIGSTOP)
    try:
        with httpx.Client(timeout=30) as c:
            for name, call in calls.items():
                t = time.perf_counter()
                r = call(c)
                took[name] = time.perf_counter() - t
                assert r.status_code == 503, (name, r.text)
                if name == "readyz":
                    assert r.json()["redis"] is False
                else:
                    assert "unavailable" in r.json()["detail"] and r.headers["retry-after"]
            health = healthz_times(url, 20)
    finally:
        os.kill(api_only.redis.proc.pid, signal.SIGCONT)
    print("\nRedis paused: " + ", ".join(f"{k} 503 in {v:.2f} s" for k, v in took.items())
          + f"; /healthz p99 {p99(health) * 1000:.1f} ms")  # fmt: skip
    assert max(took.values()) < 2.0 and p99(health) < 1.0
    time.sleep(1.0)  # Redis runs what was sent to it meanwhile
    with httpx.Client(timeout=30) as c:
        assert c.get(f"{url}/v1/jobs", headers=ALICE).json()["count"] == before
        assert c.get(f"{url}/v1/jobs/{jid}", headers=ALICE).status_code == 200
