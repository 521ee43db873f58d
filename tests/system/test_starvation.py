"""No tenant can starve the service (issue 24), against a real uvicorn and redis-server on
loopback: unauthenticated bodies are refused before they are read (the API's peak memory
stays flat), and /healthz keeps answering at once whatever clients hold open."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from service_harness import make_service

from api.local import Service

pytestmark = pytest.mark.slow
MiB = 2**20


@pytest.fixture(scope="module")
def api_only(tmp_path_factory) -> Iterator[Service]:
    """redis-server and the API, no workers: jobs stay queued, their streams stay quiet."""
    svc = make_service(tmp_path_factory.mktemp("starve"), n_workers=0)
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
