"""No tenant can starve the service (issue 24), against a real uvicorn and redis-server on
loopback: unauthenticated bodies are refused before they are read (the API's peak memory
stays flat), and /healthz keeps answering at once whatever clients hold open."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import AsyncExitStack
from pathlib import Path

import httpx
import pytest
from service_harness import ALICE, BOB, ENV, TOKENS

from api.local import Service

pytestmark = pytest.mark.slow
MiB = 2**20
STREAMS = 200  # per owner: the cap of this service
JOB = {"problem": {"workspace": {"builtin": "mobile_platform"}}, "population": 6,
       "generations": 1, "seed": 1}  # fmt: skip


@pytest.fixture(scope="module")
def api_only(tmp_path_factory) -> Iterator[Service]:
    """redis-server and the API, no workers: jobs stay queued, their streams stay quiet."""
    env = {**ENV, "CRDESIGN_MAX_STREAMS_PER_OWNER": str(STREAMS)}
    svc = Service(tmp_path_factory.mktemp("starve"), 0, tokens=TOKENS, extra_env=env)
    svc.start()
    yield svc
    svc.stop()


def memory_kib(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM (peak RSS) of a process, KiB."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    fields = dict(line.split(":", 1) for line in lines)
    return {k: int(fields[k].split()[0]) for k in ("VmRSS", "VmHWM")}


def p99(samples: list[float]) -> float:
    return sorted(samples)[max(0, round(0.99 * len(samples)) - 1)]


def healthz_times(url: str, n: int = 50) -> list[float]:
    times = []
    with httpx.Client(timeout=30) as c:
        for _ in range(n):
            t = time.perf_counter()
            assert c.get(f"{url}/healthz").status_code == 200
            times.append(time.perf_counter() - t)
    return times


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
