"""System-test settings for the local service (api.local): tokens; recovery as deployed."""

from __future__ import annotations

import time
from pathlib import Path

import httpx

from api.local import Service

TOKENS = {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}
ALICE = {"Authorization": "Bearer tok-alice-0123456789"}
BOB = {"Authorization": "Bearer tok-bob-0123456789ab"}
# the heartbeat, watchdog and stall settings are the defaults a deployment runs with
ENV = {
    "CRDESIGN_SSE_HEARTBEAT": "1",
    "CRDESIGN_MAX_POPULATION": "200",
}


def make_service(workdir: Path, n_workers: int = 2) -> Service:
    return Service(workdir, n_workers, tokens=TOKENS, extra_env=ENV)


def healthz_times(url: str, n: int, timeout: float = 30, pause: float = 0.0) -> list[float]:
    """Seconds each of n GET /healthz took (each a 200), over one connection, so that they
    time the server and not the client's set-up; pause seconds after each."""
    times = []
    with httpx.Client(timeout=timeout) as c:
        for _ in range(n):
            t = time.perf_counter()
            assert c.get(f"{url}/healthz").status_code == 200
            times.append(time.perf_counter() - t)
            if pause:
                time.sleep(pause)
    return times
